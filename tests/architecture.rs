//! The structure docs/ARCHITECTURE.md describes, checked on the source: each folder of
//! `src/` imports only from the floors below it (so there is no import circle), and no
//! function outside tests runs over 120 lines.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

/// Each top-level module of `src/` and the modules it may import from.
const MAY_IMPORT: &[(&str, &[&str])] = &[
    ("rng", &[]),
    ("fonts", &[]),
    ("intersection", &[]),
    ("sensors", &["intersection", "rng"]),
    ("pomdp", &["intersection", "rng"]),
    ("belief", &["pomdp", "rng"]),
    ("fusion", &["sensors", "intersection", "rng"]),
    ("perception", &["sensors", "pomdp", "intersection"]),
    ("planners", &["pomdp", "belief", "intersection", "rng"]),
    ("safety", &["sensors", "pomdp", "intersection"]),
    (
        "pipeline",
        &[
            "safety",
            "fusion",
            "perception",
            "planners",
            "sensors",
            "pomdp",
            "belief",
            "intersection",
            "rng",
        ],
    ),
    (
        "service",
        &[
            "fonts",
            "pipeline",
            "safety",
            "fusion",
            "perception",
            "planners",
            "sensors",
            "pomdp",
            "belief",
            "intersection",
            "rng",
        ],
    ),
    (
        "sim",
        &["sensors", "pomdp", "belief", "intersection", "rng"],
    ),
    (
        "eval",
        &[
            "fonts",
            "service",
            "sim",
            "pipeline",
            "safety",
            "fusion",
            "perception",
            "planners",
            "sensors",
            "pomdp",
            "belief",
            "intersection",
            "rng",
        ],
    ),
];

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).expect("readable source folder") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            rust_files(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

/// The source of `path` up to its test module, without comment lines.
fn production_code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).expect("readable source");
    let end = text.find("#[cfg(test)]").unwrap_or(text.len());
    text[..end]
        .lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .collect::<Vec<_>>()
        .join("\n")
}

/// The top-level module a file of `src/` belongs to (`None` for the crate root and bins).
fn floor_of(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).ok()?;
    let first = rel.components().next()?.as_os_str().to_str()?;
    let name = first.trim_end_matches(".rs");
    (!matches!(name, "lib" | "main")).then(|| name.to_string())
}

/// The modules a piece of code names as `crate::NAME`.
fn crate_imports(code: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut rest = code;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        let name: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_')
            .collect();
        out.insert(name);
    }
    out
}

#[test]
fn every_folder_imports_only_from_the_floors_below() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let allowed: BTreeMap<&str, &[&str]> = MAY_IMPORT.iter().copied().collect();
    let mut files = Vec::new();
    rust_files(&src, &mut files);
    let mut wrong = Vec::new();
    let mut seen = BTreeSet::new();
    for file in &files {
        let Some(floor) = floor_of(&src, file) else {
            continue;
        };
        seen.insert(floor.clone());
        let Some(may) = allowed.get(floor.as_str()) else {
            wrong.push(format!(
                "{}: `{floor}` is not a known floor",
                file.display()
            ));
            continue;
        };
        for import in crate_imports(&production_code(file)) {
            if import != floor && !may.contains(&import.as_str()) {
                wrong.push(format!("{}: {floor} imports {import}", file.display()));
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "imports against the floors:\n{}",
        wrong.join("\n")
    );
    let listed: BTreeSet<String> = allowed.keys().map(|k| k.to_string()).collect();
    assert_eq!(
        seen, listed,
        "every floor has code and every folder is a floor"
    );
}

#[test]
fn the_floor_table_itself_has_no_circle() {
    // Every floor may import only floors listed before it.
    for (i, (floor, may)) in MAY_IMPORT.iter().enumerate() {
        for m in *may {
            let j = MAY_IMPORT.iter().position(|(f, _)| f == m);
            assert!(
                j.is_some_and(|j| j < i),
                "{floor} may import {m}, which is not below it"
            );
        }
    }
}

/// The length in lines of each function of `code` (brace-matched from its `fn` line).
fn function_lengths(code: &str) -> Vec<(usize, String, usize)> {
    let lines: Vec<&str> = code.lines().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < lines.len() {
        let t = lines[i].trim_start();
        let is_fn = [
            "fn ",
            "pub fn ",
            "pub(crate) fn ",
            "async fn ",
            "pub async fn ",
        ]
        .iter()
        .any(|p| t.starts_with(p));
        if !is_fn {
            i += 1;
            continue;
        }
        let name: String = t
            .split("fn ")
            .nth(1)
            .unwrap_or("")
            .chars()
            .take_while(|c| c.is_alphanumeric() || *c == '_')
            .collect();
        let (mut depth, mut opened, mut j) = (0i32, false, i);
        while j < lines.len() {
            for c in lines[j].chars() {
                match c {
                    '{' => {
                        depth += 1;
                        opened = true;
                    }
                    '}' => depth -= 1,
                    _ => {}
                }
            }
            if (opened && depth == 0) || (!opened && lines[j].trim_end().ends_with(';')) {
                break;
            }
            j += 1;
        }
        out.push((i + 1, name, j - i + 1));
        i = if opened { j + 1 } else { i + 1 };
    }
    out
}

#[test]
fn no_function_outside_tests_runs_over_120_lines() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for dir in ["src", "clients/loadgen/src", "examples", "benches"] {
        rust_files(&root.join(dir), &mut files);
    }
    let mut long = Vec::new();
    for file in &files {
        let text = std::fs::read_to_string(file).expect("readable source");
        let end = text.find("#[cfg(test)]").unwrap_or(text.len());
        for (line, name, length) in function_lengths(&text[..end]) {
            if length > 120 {
                long.push(format!("{}:{line} {name}: {length} lines", file.display()));
            }
        }
    }
    assert!(
        long.is_empty(),
        "functions over 120 lines:\n{}",
        long.join("\n")
    );
}

#[test]
fn the_checks_see_what_they_check() {
    // The scanners find what they must, so that the tests above cannot pass vacuously.
    assert_eq!(
        crate_imports("use crate::pomdp::Pomdp;\nlet x = crate::rng::child_rng(1, 2);"),
        ["pomdp", "rng"].iter().map(|s| s.to_string()).collect()
    );
    let code = "fn short() {\n    1;\n}\n\npub fn long() {\n".to_string()
        + &"    let x = 1;\n".repeat(130)
        + "}\n";
    let lengths = function_lengths(&code);
    assert_eq!(lengths[0], (1, "short".to_string(), 3));
    assert_eq!(lengths[1], (5, "long".to_string(), 132));
}
