//! Checks of the `rowguard` command line shared by the CLI tests.

use std::process::Command;

/// Runs `rowguard ARGS FLAG=BAD` for each of `bad` and asserts that each exits with the
/// usage code, 2, and a message naming `flag`: refused by the parser, before any work.
pub fn refused_naming_the_flag(args: &[&str], flag: &str, bad: &[&str]) {
    for bad in bad {
        let out = Command::new(env!("CARGO_BIN_EXE_rowguard"))
            .args(args)
            .arg(format!("{flag}={bad}"))
            .output()
            .unwrap();
        assert_eq!(out.status.code(), Some(2), "{flag}={bad}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(flag), "{flag}={bad}: {err}");
    }
}
