//! Determinism across processes: the same command with the same seed, run twice as two
//! separate processes of the binary, writes the same numbers (timing columns aside).

use std::path::{Path, PathBuf};
use std::process::Command;

fn lcv(args: &[&str]) -> (i32, Vec<u8>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_lcv")).args(args).output().expect("run lcv");
    (out.status.code().unwrap_or(-1), out.stdout, String::from_utf8_lossy(&out.stderr).into_owned())
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcv-determinism-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `text` (CSV) without the columns named in `drop`.
fn without(text: &str, drop: &[&str]) -> Vec<Vec<String>> {
    let (recs, partial) = lcv::harness::table::parse_csv(text);
    assert!(!partial);
    let keep: Vec<bool> = recs[0].iter().map(|c| !drop.contains(&c.as_str())).collect();
    assert!(keep.iter().any(|k| !k) || drop.is_empty(), "no column of {drop:?} in {:?}", recs[0]);
    recs.iter().map(|r| r.iter().zip(&keep).filter(|(_, k)| **k).map(|(c, _)| c.clone()).collect()).collect()
}

#[test]
fn simulate_with_the_filter_is_the_same_in_two_processes() {
    let args = ["simulate", "--formulation", "lab-2mat", "--plant", "items", "--hours", "0.02", "--seed", "7", "--estimate", "--json"];
    let (c1, a, e1) = lcv(&args);
    let (c2, b, e2) = lcv(&args);
    assert_eq!((c1, c2), (0, 0), "{e1}{e2}");
    assert!(a.len() > 100);
    assert_eq!(a, b, "two processes, same seed: the same JSON byte for byte");
    // Another seed gives other numbers (the comparison can fail).
    let mut other = args;
    other[8] = "8";
    let (_, c, _) = lcv(&other);
    assert_ne!(a, c);
}

#[test]
fn closed_loop_mpc_run_is_the_same_in_two_processes() {
    let d = tmp("run");
    // paper-2mat with an iteration budget only, so no solve depends on the machine's speed.
    let text = lcv::formulation::builtin("paper-2mat").unwrap().replacen("[mpc]\n", "[mpc]\nmax_time_ms = 3600000.0\n", 1);
    assert!(text.contains("max_time_ms = 3600000.0"));
    let form = d.join("f.toml");
    std::fs::write(&form, text).unwrap();
    let run = |out: &Path| {
        let (code, _, err) = lcv(&[
            "run",
            "--formulation",
            form.to_str().unwrap(),
            "--controller",
            "mpc:lbfgs-adjoint",
            "--hours",
            "0.01",
            "--seed",
            "5",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "{err}");
        without(&std::fs::read_to_string(out.join("steps.csv")).unwrap(), &["solve_time_s"])
    };
    let (a, b) = (run(&d.join("a")), run(&d.join("b")));
    assert_eq!(a.len(), 1 + 36, "header and 36 steps of 1 s");
    assert_eq!(a, b);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn bench_results_are_the_same_in_two_processes() {
    let d = tmp("bench");
    let suite = d.join("s.toml");
    std::fs::write(
        &suite,
        "name = \"det\"\ntime_limit_s = 3600.0\n[[instances]]\nname = \"p2\"\nformulation = \"paper-2mat\"\nsteps = [60]\nseed_count = 2\n[[solvers]]\nname = \"lbfgs-adjoint\"\n[[solvers]]\nname = \"constant\"\n",
    )
    .unwrap();
    let bench = |out: &Path| {
        let (code, _, err) = lcv(&["bench", "--suite", suite.to_str().unwrap(), "--out", out.to_str().unwrap()]);
        assert_eq!(code, 0, "{err}");
        without(&std::fs::read_to_string(out.join("results.csv")).unwrap(), lcv::harness::TIMING_COLUMNS)
    };
    let (a, b) = (bench(&d.join("a")), bench(&d.join("b")));
    assert_eq!(a.len(), 1 + 2 * 2, "header and 2 seeds x 2 solvers");
    assert_eq!(a, b);
    let _ = std::fs::remove_dir_all(d);
}
