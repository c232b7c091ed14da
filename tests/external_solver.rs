//! The `external` solver (protocol `lcv-external/1`) against a stub script
//! (`tests/data/external_stub.py`): a good reply is scored on the true model, each kind of
//! bad reply is a failure naming the reason with the start plan returned, a hanging
//! command is killed at its timeout, and the harness ranks it beside native solvers.

use std::time::{Duration, Instant};

use approx::assert_relative_eq;
use lcv::formulation::{Forecast, Formulation};
use lcv::mpc::{Budget, Problem, StatusKind};
use lcv::solvers::{build, Settings};

const STUB: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/external_stub.py");

fn settings(mode: &str, extra: serde_json::Value) -> Settings {
    let mut s = serde_json::json!({"command": ["python3", STUB, mode]}).as_object().unwrap().clone();
    if let serde_json::Value::Object(m) = extra {
        s.extend(m);
    }
    s
}

fn problem() -> Problem {
    let f = Formulation::load("paper-2mat").unwrap();
    Problem::new(lcv::instance::snapshot(&f, 30, 0.3, 2, Forecast::Mean).unwrap())
}

/// A start plan inside the bounds that is not the hold plan.
fn start(p: &Problem) -> Vec<f64> {
    let mut u: Vec<f64> = (0..p.n_vars()).map(|k| if k % 3 == 0 { p.upper() } else { 0.5 * p.lower() }).collect();
    p.sanitize(&mut u);
    u
}

#[test]
fn a_good_reply_is_scored_on_the_true_model() {
    let p = problem();
    let mut s = build("external", &settings("hold", serde_json::json!({}))).unwrap();
    let rep = s.solve(&p, &start(&p), &Budget::default());
    assert_eq!(rep.status.kind(), StatusKind::Converged, "{}", rep.status);
    assert_eq!(rep.plan, vec![0.0; p.n_vars()]);
    assert_relative_eq!(rep.value, p.value(&vec![0.0; p.n_vars()], &mut p.workspace()), max_relative = 1e-15);
    assert_eq!(rep.iterations, 7);
    // Process time by default: at least the interpreter's start, not the reported 0.25 s.
    assert!(rep.wall_time > Duration::ZERO && rep.wall_time != Duration::from_secs_f64(0.25));
    let mut r = build("external", &settings("hold", serde_json::json!({"time": "reported"}))).unwrap();
    assert_eq!(r.solve(&p, &start(&p), &Budget::default()).wall_time, Duration::from_secs_f64(0.25));
    // The start plan comes back with the command's bound.
    let mut b = build("external", &settings("start", serde_json::json!({}))).unwrap();
    let rep = b.solve(&p, &start(&p), &Budget::default());
    assert_eq!(rep.plan, start(&p));
    assert_eq!(rep.bound, Some(1e9));
}

#[test]
fn every_bad_reply_fails_with_its_reason_and_the_start_plan() {
    let p = problem();
    for (mode, why) in [
        ("echo-bad", "entries for a horizon"),
        ("outside", "is outside"),
        ("nan", "not {\"plan\""),
        ("garbage", "not {\"plan\""),
        ("crash", "deliberate failure"),
        ("status", "reported `numerical-failure`"),
    ] {
        let mut s = build("external", &settings(mode, serde_json::json!({}))).unwrap();
        let rep = s.solve(&p, &start(&p), &Budget::default());
        assert_eq!(rep.status.kind(), StatusKind::NumericalFailure, "{mode}: {}", rep.status);
        assert!(rep.status.to_string().contains(why), "{mode}: {}", rep.status);
        if mode != "status" {
            assert_eq!(rep.plan, start(&p), "{mode}");
        }
        assert_relative_eq!(rep.value, p.value(&rep.plan, &mut p.workspace()), max_relative = 1e-15);
    }
    // A program that does not exist.
    let mut s = build("external", &serde_json::json!({"command": ["/nonexistent/solver"]}).as_object().unwrap().clone()).unwrap();
    let rep = s.solve(&p, &start(&p), &Budget::default());
    assert!(rep.status.to_string().contains("cannot start"), "{}", rep.status);
}

#[test]
fn a_hanging_command_is_killed_at_its_timeout() {
    let p = problem();
    let mut s = build("external", &settings("hang", serde_json::json!({"timeout_s": 0.5}))).unwrap();
    let t0 = Instant::now();
    let rep = s.solve(&p, &start(&p), &Budget::default());
    let took = t0.elapsed();
    assert!(rep.status.to_string().contains("timed out"), "{}", rep.status);
    assert!(took < Duration::from_secs(10), "took {took:?}");
    assert_eq!(rep.plan, start(&p));
}

#[test]
fn settings_are_checked_naming_the_field() {
    let bad = |v: serde_json::Value| match build("external", v.as_object().unwrap()) {
        Err(lcv::Error::Invalid { field, .. }) => field,
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("accepted {v}"),
    };
    assert_eq!(bad(serde_json::json!({})), "solver.external.command");
    assert_eq!(bad(serde_json::json!({"command": []})), "solver.external.command");
    assert_eq!(bad(serde_json::json!({"command": ["x"], "timeout_s": -1})), "solver.external.timeout_s");
    assert_eq!(bad(serde_json::json!({"command": ["x"], "time": "cpu"})), "solver.external");
    assert_eq!(bad(serde_json::json!({"command": ["x"], "colour": 1})), "solver.external");
}

#[test]
fn the_harness_ranks_an_external_solver_beside_native_ones() {
    let dir = std::env::temp_dir().join(format!("lcv-external-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let suite = format!(
        r#"name = "external"
description = "stub"
kind = "open-loop"
seed = 1
repetitions = 1
time_limit_s = 5.0
max_iterations = 50

[[instances]]
name = "snap"
formulation = "paper-2mat"
steps = [30]
speed_m_s = 0.3

[[solvers]]
name = "constant"

[[solvers]]
name = "external"
label = "stub-hold"
settings = {{ command = ["python3", "{STUB}", "hold"] }}

[[solvers]]
name = "external"
label = "stub-crash"
settings = {{ command = ["python3", "{STUB}", "crash"] }}
"#
    );
    let path = dir.join("suite.toml");
    std::fs::write(&path, suite).unwrap();
    let out = dir.join("out");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_lcv"))
        .args(["bench", "--suite", path.to_str().unwrap(), "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let csv = std::fs::read_to_string(out.join("results.csv")).unwrap();
    let hold = csv.lines().find(|l| l.contains("stub-hold")).expect("a stub-hold row");
    let constant = csv.lines().find(|l| l.contains(",constant,")).expect("a constant row");
    assert!(hold.contains("converged"), "{hold}");
    // Holding the speed is the constant solver's plan too: the same value.
    let header: Vec<&str> = csv.lines().next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == "value").unwrap();
    assert_eq!(hold.split(',').nth(col), constant.split(',').nth(col));
    let crash = csv.lines().find(|l| l.contains("stub-crash")).expect("a stub-crash row");
    assert!(crash.contains("numerical-failure"), "{crash}");
    let _ = std::fs::remove_dir_all(&dir);
}
