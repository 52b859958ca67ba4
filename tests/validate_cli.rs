//! The `rowguard validate` command as a user runs it: the real binary, its table, its JSON
//! and its exit codes.

use std::process::Command;

#[path = "support/cli.rs"]
mod cli;

fn rowguard() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rowguard"))
}

#[test]
fn validate_writes_a_table_and_json_and_passes_tiger_qmdp() {
    let dir = std::env::temp_dir().join(format!("rowguard-validate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("report.json");
    let out = rowguard()
        .args([
            "validate",
            "--quick",
            "--only",
            "tiger/qmdp",
            "--no-progress",
            "--json",
        ])
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "stdout: {stdout}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("tiger/qmdp"));
    assert!(
        stdout.contains("19.16"),
        "the reference is printed beside the result"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let row = &report["results"][0];
    assert_eq!(row["id"], "tiger/qmdp");
    assert_eq!(row["episodes"], 2000);
    assert_eq!(row["passed"], true);
    let mean = row["mean"].as_f64().unwrap();
    assert!((mean - 19.157).abs() < 1.5, "{mean}");
    assert!(row["std_error"].as_f64().unwrap() > 0.0);
    // Every episode's return is in the report, and the judged mean is theirs.
    let returns: Vec<f64> = row["episode_returns"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| r.as_f64().unwrap())
        .collect();
    assert_eq!(returns.len(), 2000);
    let theirs = returns.iter().sum::<f64>() / returns.len() as f64;
    assert!((theirs - mean).abs() < 1e-9, "{theirs} vs {mean}");
    assert_eq!(
        row["tree_nodes_per_step"].as_f64(),
        Some(0.0),
        "QMDP has no tree"
    );
}

#[test]
fn same_seed_same_numbers_other_seed_other_numbers() {
    let run = |seed: &str| {
        let out = rowguard()
            .args([
                "validate",
                "--only",
                "tiger/pomcp",
                "--episodes",
                "6",
                "--no-progress",
                "--quick",
                "--seed",
                seed,
            ])
            .output()
            .unwrap();
        let s = String::from_utf8_lossy(&out.stdout).to_string();
        s.lines()
            .find(|l| l.contains("tiger/pomcp "))
            .unwrap()
            .split('|')
            .nth(3)
            .unwrap()
            .to_string()
    };
    assert_eq!(run("5"), run("5"));
    assert_ne!(run("5"), run("6"));
}

#[test]
fn unknown_case_is_a_clear_error() {
    let out = rowguard()
        .args(["validate", "--only", "no-such-case"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("no validation case matches \"no-such-case\""),
        "{err}"
    );
}

#[test]
fn zero_episodes_is_refused_by_the_parser() {
    let out = rowguard()
        .args(["validate", "--episodes", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--episodes"));
}

/// The JSON report's first row of a quick run of `case` with `extra` flags.
fn report_row(case: &str, extra: &[&str]) -> serde_json::Value {
    // Tests run in parallel, several on one case: each call gets its own folder.
    static CALLS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let call = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!(
        "rowguard-validate-{}-{}-{call}",
        case.replace('/', "-"),
        std::process::id()
    ));
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("report.json");
    let out = rowguard()
        .args(["validate", "--quick", "--only", case, "--episodes", "2"])
        .args(["--no-progress", "--json"])
        .arg(&json)
        .args(extra)
        .output()
        .unwrap();
    assert!(
        out.status.code().is_some_and(|c| c <= 1),
        "stderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    report["results"][0].clone()
}

#[test]
fn simulations_and_depth_from_the_command_line_replace_the_cases_own() {
    let own = report_row("tiger/pomcp", &[]);
    let row = report_row("tiger/pomcp", &["--simulations", "37", "--depth", "3"]);
    assert_eq!(row["effort"]["simulations"], 37);
    assert_eq!(row["effort"]["depth"], 3);
    assert!(row["effort"]["time_per_move_s"].is_null());
    // POMCP runs exactly its simulation budget each decision (none is cut short here).
    assert_eq!(row["simulations_per_step"].as_f64(), Some(37.0));
    // POMCP's tree grows by about a history per simulation.
    assert!(
        row["tree_nodes_per_step"].as_f64().unwrap() >= 10.0,
        "{row}"
    );
    assert_ne!(own["effort"]["simulations"], 37);
    assert_ne!(own["simulations_per_step"], row["simulations_per_step"]);
}

#[test]
fn a_time_per_move_replaces_the_trial_budget() {
    let row = report_row("tiger/despot", &["--time-per-move", "0.005"]);
    assert_eq!(row["effort"]["time_per_move_s"].as_f64(), Some(0.005));
    assert!(row["effort"]["simulations"].is_null(), "{row}");
    assert!(
        row["simulations_per_step"].as_f64().unwrap() >= 1.0,
        "{row}"
    );
    // With a cap as well, the cap holds.
    let capped = report_row(
        "tiger/despot",
        &["--time-per-move", "5", "--simulations", "4"],
    );
    assert_eq!(capped["effort"]["simulations"], 4);
    assert!(
        capped["simulations_per_step"].as_f64().unwrap() <= 4.0,
        "{capped}"
    );
}

#[test]
fn an_exploration_constant_from_the_command_line_is_recorded() {
    let own = report_row("tiger/pomcp", &[]);
    let row = report_row("tiger/pomcp", &["--pomcp-exploration", "0"]);
    assert!(own["effort"]["exploration"].is_null(), "{own}");
    assert_eq!(row["effort"]["exploration"].as_f64(), Some(0.0));
    // (That the case's POMCP gets it is `the_effort_sets_pomcps_constants`.)
}

/// Each of `bad` given to `flag` of `validate` is refused with the usage code, naming it.
fn refused_naming_the_flag(flag: &str, bad: &[&str]) {
    cli::refused_naming_the_flag(&["validate", "--only", "tiger/pomcp"], flag, bad);
}

#[test]
fn an_absurd_exploration_constant_is_refused_naming_the_flag() {
    refused_naming_the_flag("--pomcp-exploration", &["-1", "nan", "inf", "1e9", "wide"]);
}

/// DESPOT's rows carry its root bound gap, over all steps and after each episode's first
/// decision; POMCP, which has no bounds, carries none.
#[test]
fn despot_reports_its_root_bound_gap() {
    let despot = report_row("tiger/despot", &[]);
    let per_step = despot["bound_gap_per_step"].as_f64().unwrap();
    let first = despot["first_bound_gap"].as_f64().unwrap();
    assert!(per_step.is_finite() && per_step >= 0.0, "{despot}");
    assert!(first.is_finite() && first >= 0.0, "{despot}");
    let pomcp = report_row("tiger/pomcp", &[]);
    assert!(pomcp["bound_gap_per_step"].is_null(), "{pomcp}");
    assert!(pomcp["first_bound_gap"].is_null(), "{pomcp}");
}

#[test]
fn a_prior_value_from_the_command_line_is_recorded() {
    let own = report_row("tiger/pomcp", &[]);
    let row = report_row("tiger/pomcp", &["--pomcp-prior-value=-2.5"]);
    assert!(own["effort"]["prior_value"].is_null(), "{own}");
    assert_eq!(row["effort"]["prior_value"].as_f64(), Some(-2.5));
    // (That the case's POMCP gets it is `the_effort_sets_pomcps_constants`.)
}

#[test]
fn an_absurd_prior_value_is_refused_naming_the_flag() {
    refused_naming_the_flag(
        "--pomcp-prior-value",
        &["nan", "-inf", "1e9", "-1e7", "ten"],
    );
}

#[test]
fn an_absurd_time_per_move_is_refused_naming_the_flag() {
    refused_naming_the_flag("--time-per-move", &["0", "-1", "nan", "inf", "1e9", "soon"]);
}
