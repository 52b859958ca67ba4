//! `rowguard suite` as a user runs it: the real binary on a small fresh suite, its files,
//! the names results.json promises, and determinism under a seed.

use std::path::{Path, PathBuf};
use std::process::Command;

#[path = "support/cli.rs"]
mod cli;

fn run_suite(out: &Path, seed: &str) -> serde_json::Value {
    let status = Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args([
            "suite",
            "--seed",
            seed,
            "--scenarios",
            "9",
            "--no-progress",
            "--out",
        ])
        .arg(out)
        .output()
        .unwrap();
    assert!(
        status.status.success(),
        "stdout: {}\nstderr: {}",
        String::from_utf8_lossy(&status.stdout),
        String::from_utf8_lossy(&status.stderr)
    );
    serde_json::from_str(&std::fs::read_to_string(out.join("results.json")).unwrap()).unwrap()
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rowguard-suite-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Removes the wall-clock fields, which may differ between runs.
fn without_timing(mut v: serde_json::Value) -> serde_json::Value {
    if let Some(planners) = v["planners"].as_object_mut() {
        for p in planners.values_mut() {
            for part in [None, Some("adversarial"), Some("normal")] {
                let m = match part {
                    None => &mut *p,
                    Some(k) => &mut p[k],
                };
                if let Some(o) = m.as_object_mut() {
                    for k in [
                        "processing_time_s",
                        "p99_processing_time_s",
                        "real_time_fraction",
                        "belief_update_s",
                    ] {
                        o.remove(k);
                    }
                }
            }
        }
    }
    v
}

#[test]
fn writes_every_output_with_the_promised_names() {
    let out = dir("a");
    let r = run_suite(&out, "7");
    for f in [
        "table.md",
        "results.json",
        "steps.csv",
        "radar.svg",
        "processing_time.svg",
        "heatmap.svg",
        "decision_timeline.svg",
        "trajectories.svg",
        "reliability.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing");
    }
    assert_eq!(r["seed"], "7");
    assert_eq!(r["scenarios"], 9);
    for p in ["fsm", "qmdp", "pomcp", "despot"] {
        let m = &r["planners"][p];
        for k in [
            "action_accuracy",
            "intent_accuracy",
            "collision_free_rate",
            "flow_efficiency",
            "time_to_completion_s",
            "processing_time_s",
            "throughput",
            "real_time_fraction",
            "near_miss_recovery",
            "ece",
        ] {
            assert!(m.get(k).is_some(), "{p}.{k} missing");
        }
        for k in [
            "action_accuracy",
            "collision_free_rate",
            "flow_efficiency",
            "real_time_fraction",
            "ece",
        ] {
            let x = m[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{p}.{k} = {x} is not a fraction");
        }
    }
    assert_eq!(r["per_scenario"].as_array().unwrap().len(), 9);
    // Adversarial scenarios come first: 3 of 9.
    let adv: Vec<bool> = r["per_scenario"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["adversarial"].as_bool().unwrap())
        .collect();
    assert_eq!(
        adv,
        [true, true, true, false, false, false, false, false, false]
    );
    let csv = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    assert!(header.starts_with("scenario,adversarial,planner,step,time_s,scored,true_action,chosen_action,confidence,latency_s"));
    assert!(csv.lines().count() > 9 * 4);
    let table = std::fs::read_to_string(out.join("table.md")).unwrap();
    assert!(table.contains("| Metric | FSM | QMDP | POMCP | DESPOT |"));
}

#[test]
fn the_same_seed_gives_the_same_numbers() {
    let a = without_timing(run_suite(&dir("b"), "11"));
    let b = without_timing(run_suite(&dir("c"), "11"));
    assert_eq!(a["planners"], b["planners"]);
    assert_eq!(a["per_scenario"], b["per_scenario"]);
    let c = without_timing(run_suite(&dir("d"), "12"));
    assert_ne!(a["per_scenario"], c["per_scenario"]);
}

#[test]
fn bad_arguments_are_refused_with_a_reason() {
    let out = Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args(["suite", "--planners", "fsm,astar"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("unknown planner \"astar\""));
    let out = Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args(["suite", "--seed", "paper61"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("neither \"paper60\" nor a number"));
}

/// The suite's exploration constant is checked as validate's is: by the parser, before
/// any scenario runs, with the usage code and the flag named.
#[test]
fn an_absurd_exploration_constant_is_refused_before_the_suite_runs() {
    cli::refused_naming_the_flag(
        &["suite", "--planners", "pomcp"],
        "--pomcp-exploration",
        &["-1", "nan", "inf", "1e9", "wide"],
    );
}

/// `rowguard suite` offers every research reading under the flag the library names it by
/// (the tracing examples parse the same names).
#[test]
fn suite_offers_every_research_reading_by_its_flag() {
    let help = Command::new(env!("CARGO_BIN_EXE_rowguard"))
        .args(["suite", "--help"])
        .output()
        .unwrap();
    assert!(help.status.success());
    let help = String::from_utf8_lossy(&help.stdout);
    for reading in rowguard::eval::suite::ResearchReading::ALL {
        assert!(
            help.contains(reading.flag()),
            "{} missing from `rowguard suite --help`",
            reading.flag()
        );
    }
}
