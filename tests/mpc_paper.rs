//! `lcv paper` on a short experiment, `lcv run` and `lcv solve` end to end.

use std::process::Command;

fn lcv(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_lcv")).args(args).output().expect("lcv runs")
}

#[test]
fn paper_writes_every_output() {
    let dir = std::env::temp_dir().join(format!("lcv-paper-test-{}", std::process::id()));
    let out =
        lcv(&["paper", "--runs", "2", "--hours", "0.03", "--materials", "2,3", "--quiet", "--no-timings", "--out", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for name in [
        "README.md",
        "table.md",
        "table.csv",
        "table.json",
        "table.tex",
        "runs.csv",
        "fig_profit_rates.svg",
        "fig_stations_2mat.svg",
        "fig_speed_3mat.svg",
        "fig_value_3mat.svg",
    ] {
        let p = dir.join(name);
        assert!(p.exists() && std::fs::metadata(&p).unwrap().len() > 100, "{name} missing or empty");
    }
    // The JSON table agrees with the per-run CSV: the mean MPC rate of 2 materials.
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("table.json")).unwrap()).unwrap();
    let mean = json["rows"][0]["mpc_mean"].as_f64().unwrap();
    let runs = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    let rates: Vec<f64> = runs
        .lines()
        .skip(1)
        .filter(|l| l.starts_with("2,") && l.contains(",mpc:"))
        .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
        .collect();
    assert_eq!(rates.len(), 2);
    assert!((mean - (rates[0] + rates[1]) / 2.0).abs() < 1e-9 * mean.abs().max(1.0));
    // Without --oracle there is no oracle column value and no oracle run.
    assert!(json["rows"][0]["oracle_mean"].is_null());
    assert!(!runs.contains("oracle-mpc"));
    // A time is reported (no assertion on its size: that is the machine's).
    assert!(json["protocol_time_s"].as_f64().is_some_and(|t| t.is_finite() && t >= 0.0));
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn paper_oracle_runs_only_when_asked_and_are_timed_apart() {
    let dir = std::env::temp_dir().join(format!("lcv-paper-oracle-{}", std::process::id()));
    let out = lcv(&[
        "paper",
        "--runs",
        "2",
        "--hours",
        "0.02",
        "--materials",
        "2",
        "--quiet",
        "--no-timings",
        "--oracle",
        "--out",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("table.json")).unwrap()).unwrap();
    let runs = std::fs::read_to_string(dir.join("runs.csv")).unwrap();
    let oracle: Vec<f64> =
        runs.lines().filter(|l| l.contains(",oracle-mpc:")).map(|l| l.split(',').nth(3).unwrap().parse().unwrap()).collect();
    assert_eq!(oracle.len(), 2);
    let mean = json["rows"][0]["oracle_mean"].as_f64().unwrap();
    assert!((mean - (oracle[0] + oracle[1]) / 2.0).abs() < 1e-9 * mean.abs().max(1.0));
    let (total, protocol, extra) =
        (json["wall_time_s"].as_f64().unwrap(), json["protocol_time_s"].as_f64().unwrap(), json["oracle_time_s"].as_f64().unwrap());
    // The oracle's time is kept apart from the protocol's: both reported, and (one clock,
    // nested intervals) the parts fit in the whole whatever the machine's speed.
    assert!(protocol >= 0.0 && extra >= 0.0 && protocol + extra <= total + 1e-6, "{protocol} + {extra} vs {total}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_input_is_named_with_exit_code_2() {
    for (args, field) in [
        (vec!["paper", "--runs", "0", "--out", "/tmp/never"], "--runs"),
        (vec!["paper", "--materials", "7", "--out", "/tmp/never-lcv"], "--materials"),
        (vec!["run", "--controller", "mpc:nope"], "solver"),
        (vec!["run", "--controller", "constant:9"], "--controller"),
        (vec!["run", "--observer", "eyes", "--hours", "0.01"], "--observer"),
        (vec!["run", "--settings", "[1]"], "--settings"),
    ] {
        let out = lcv(&args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(field), "{args:?}: {err}");
    }
}

#[test]
fn solve_prints_value_status_iterations_time() {
    let dir = std::env::temp_dir().join(format!("lcv-solve-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let inst = dir.join("i.json");
    let out = lcv(&["snapshot", "--formulation", "paper-2mat", "--at-step", "100", "--out", inst.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = lcv(&["solve", "--instance", inst.to_str().unwrap(), "--solver", "lbfgs-adjoint", "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let rep: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(rep["value"].as_f64().unwrap().is_finite());
    // The status as its edge string (`lcv::mpc::Status`'s Display): a good finish (this
    // solve ends on the stall test).
    let status: lcv::mpc::Status = rep["status"].as_str().unwrap().parse().unwrap();
    assert!(status.is_ok(), "{status}");
    // The printed value is the plan's score on the true model (`lcv rollout` agrees).
    let plan = dir.join("plan.csv");
    let csv: String = std::iter::once("u".to_string())
        .chain(rep["plan"].as_array().unwrap().iter().map(|v| format!("{}", v.as_f64().unwrap())))
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(&plan, csv + "\n").unwrap();
    let out = lcv(&["rollout", "--instance", inst.to_str().unwrap(), "--controls", plan.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let scored: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let j = scored["total"].as_f64().or_else(|| scored["value"].as_f64()).expect("rollout reports J");
    let v = rep["value"].as_f64().unwrap();
    assert!((j - v).abs() <= 1e-9 * v.abs().max(1.0), "solve says {v}, rollout scores {j}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--freeze-timing-sets` writes the two sets (and runs nothing else); they load, the warm
/// one with its closed-loop start plans.
#[test]
fn paper_freezes_the_timing_sets() {
    let dir = std::env::temp_dir().join(format!("lcv-freeze-test-{}", std::process::id()));
    let out = lcv(&["paper", "--freeze-timing-sets", dir.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let read = |f: &str| std::fs::read_to_string(dir.join(f)).unwrap();
    let cold = lcv::paper::timing_set::TimingSet::from_json_str(&read("paper-3mat-cold.json"), "cold").unwrap();
    let warm = lcv::paper::timing_set::TimingSet::from_json_str(&read("paper-3mat-warm.json"), "warm").unwrap();
    assert_eq!((cold.entries.len(), warm.entries.len()), (20, 60));
    assert!(cold.entries.iter().all(|e| e.start.iter().all(|u| *u == 0.0)), "cold starts are the hold plan");
    assert!(warm.entries.iter().filter(|e| e.start.iter().any(|u| *u != 0.0)).count() > 30, "warm starts are closed-loop plans");
    assert!(!dir.join("README.md").exists(), "nothing else is run");
    let _ = std::fs::remove_dir_all(&dir);
}
