//! Running the `lcv` binary in the command-line tests (`cli_core`, `cli_exit_codes`,
//! `cli_hostile`, `harness_cli`, `input_limits`, `results_integrity`): exit code and output,
//! a fresh temporary directory per case, and the check that bad input exits 2 naming its
//! field.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

/// The binary under test.
pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_lcv")
}

/// Runs `lcv args`: exit code (-1 when killed by a signal), stdout, stderr.
pub fn lcv_out(args: &[&str]) -> (i32, String, String) {
    let out = Command::new(exe()).args(args).output().expect("run lcv");
    (out.status.code().unwrap_or(-1), String::from_utf8_lossy(&out.stdout).into_owned(), String::from_utf8_lossy(&out.stderr).into_owned())
}

/// Runs `lcv args`: exit code and stderr.
pub fn lcv(args: &[&str]) -> (i32, String) {
    let (code, _, err) = lcv_out(args);
    (code, err)
}

/// A fresh, empty temporary directory for case `name` of this test process.
pub fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcv-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A path as `&str` (the tests' paths are UTF-8).
pub fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// Exit 2, `field` named on stderr, no panic.
pub fn exits_2_naming(args: &[&str], field: &str) {
    let (code, err) = lcv(args);
    assert_eq!(code, 2, "{args:?}: {err}");
    assert!(err.contains(field), "{args:?}: `{field}` not named in {err}");
    assert!(!err.contains("panicked"), "{args:?}: {err}");
}

/// [`exits_2_naming`], and the file `kept` (an input of the command) is left as it was.
pub fn exits_2_leaving(args: &[&str], field: &str, kept: &Path) {
    let before = std::fs::read_to_string(kept).unwrap();
    exits_2_naming(args, field);
    assert_eq!(std::fs::read_to_string(kept).unwrap(), before, "{args:?} changed {}", kept.display());
}
