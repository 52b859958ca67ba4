//! The `rowguard` command line: `validate` checks the planners on the reference problems.

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use rowguard::eval::validate::{self, ValidateOptions};
use std::path::PathBuf;
use std::process::ExitCode;

/// Right-of-way decisions for unsignalised intersections.
#[derive(Parser, Debug)]
#[command(name = "rowguard", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run every planner on the reference problems (Tiger, RockSample) and compare the mean
    /// discounted return with published values; exits 1 if a judged case fails.
    Validate {
        /// CI-sized run: fewer episodes, smaller budgets, wider (stated) tolerances.
        #[arg(long)]
        quick: bool,
        /// Also write the report as JSON to this path.
        #[arg(long, value_name = "PATH")]
        json: Option<PathBuf>,
        /// Override the number of episodes of every case.
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1_000_000))]
        episodes: Option<u64>,
        /// Only run cases whose id (problem/planner) contains this text.
        #[arg(long, value_name = "TEXT")]
        only: Option<String>,
        /// Top-level seed of the run.
        #[arg(long, default_value_t = 2026)]
        seed: u64,
        /// Worker threads (default: all cores).
        #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=1024))]
        jobs: Option<u64>,
        /// Hide the progress bar.
        #[arg(long)]
        no_progress: bool,
    },
}

fn main() -> ExitCode {
    match run() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}

fn run() -> Result<ExitCode> {
    let cli = Cli::parse();
    match cli.command {
        Command::Validate {
            quick,
            json,
            episodes,
            only,
            seed,
            jobs,
            no_progress,
        } => {
            let mut options = ValidateOptions {
                quick,
                episodes: episodes.map(|n| n as usize),
                filter: only,
                seed,
                ..ValidateOptions::default()
            };
            if let Some(j) = jobs {
                options.jobs = j as usize;
            }
            let report = validate::run(&options, !no_progress)?;
            println!("{}", report.table());
            if let Some(path) = json {
                let text = serde_json::to_string_pretty(&report)?;
                std::fs::write(&path, text)
                    .with_context(|| format!("writing {}", path.display()))?;
            }
            if report.passed() {
                println!("all judged cases pass");
                Ok(ExitCode::SUCCESS)
            } else {
                let failed: Vec<&str> = report
                    .results
                    .iter()
                    .filter(|r| r.passed == Some(false))
                    .map(|r| r.id.as_str())
                    .collect();
                println!("failed: {}", failed.join(", "));
                Ok(ExitCode::FAILURE)
            }
        }
    }
}
