//! The lab study (`lcv paper --lab`): the hopper schedules, a short run of the whole study
//! through the command, and its bad arguments.

use std::process::Command;

use lcv::paper::lab::{lab_schedule, MIX_CAN_SHARE, MIX_HOLD_S, MIX_TOTAL_PER_M};

const EXE: &str = env!("CARGO_BIN_EXE_lcv");

#[test]
fn schedules_cover_the_run_within_the_documented_ranges_and_follow_the_seed() {
    for seed in [7u64, 8, 36] {
        let s = lab_schedule(seed, 5.0);
        assert_eq!(s[0].start_s, 0.0);
        // Every segment but the last holds 30-90 s, and the last starts before 300 s.
        for w in s.windows(2) {
            let hold = w[1].start_s - w[0].start_s;
            assert!((MIX_HOLD_S.0..=MIX_HOLD_S.1).contains(&hold), "hold {hold}");
        }
        assert!(s.last().unwrap().start_s < 300.0);
        assert!(s.len() >= 4 && s.len() <= 11, "{} segments", s.len());
        for seg in &s {
            let total = seg.infeed[0] + seg.infeed[1];
            assert!((MIX_TOTAL_PER_M.0..=MIX_TOTAL_PER_M.1).contains(&total), "total {total}");
            let share = seg.infeed[0] / total;
            assert!((MIX_CAN_SHARE.0..=MIX_CAN_SHARE.1).contains(&share), "share {share}");
        }
        assert_eq!(s, lab_schedule(seed, 5.0));
    }
    assert_ne!(lab_schedule(7, 5.0), lab_schedule(8, 5.0));
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("lcv-lab-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn a_short_study_writes_every_output_and_its_runs_add_up() {
    let out = tmp("short");
    let o = Command::new(EXE)
        .args(["paper", "--lab", "--runs", "2", "--lab-minutes", "0.5", "--lab-variant-runs", "1", "--quiet", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "table.md",
        "table.csv",
        "table.json",
        "table.tex",
        "runs.csv",
        "schedules.csv",
        "fig_profit_rate.svg",
        "fig_speed.svg",
        "fig_can_load.svg",
        "README.md",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(out.join("table.json")).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    // Protocol on both plants, then the three variants on the item plant.
    let cases: Vec<(String, String)> =
        rows.iter().map(|r| (r["plant"].as_str().unwrap().to_string(), r["variant"].as_str().unwrap().to_string())).collect();
    assert_eq!(cases[0], ("items".into(), "rig".into()));
    assert_eq!(cases[1], ("lcv".into(), "rig".into()));
    assert_eq!(cases.len(), 5);
    // The table's means are the means of the per-run profit rates in runs.csv.
    let runs = std::fs::read_to_string(out.join("runs.csv")).unwrap();
    for (plant, k) in [("items", 0), ("lcv", 1)] {
        for (ctrl, col) in [("mpc", "mpc_mean"), ("constant-twin", "twin_mean"), ("best-constant", "best_mean")] {
            let xs: Vec<f64> = runs
                .lines()
                .skip(1)
                .filter(|l| l.starts_with(&format!("{plant},")) && l.split(',').nth(2) == Some(ctrl))
                .map(|l| l.split(',').nth(3).unwrap().parse().unwrap())
                .collect();
            assert_eq!(xs.len(), 2);
            let mean = xs.iter().sum::<f64>() / 2.0;
            approx::assert_relative_eq!(rows[k]["row"][col].as_f64().unwrap(), mean, max_relative = 1e-12);
        }
    }
    // The twin runs at the MPC run's average speed.
    for line in runs.lines().skip(1).filter(|l| l.contains(",mpc,")) {
        let c: Vec<&str> = line.split(',').collect();
        let twin = runs.lines().find(|l| l.starts_with(&format!("{},{},constant-twin,", c[0], c[1]))).unwrap();
        let tw: Vec<&str> = twin.split(',').collect();
        approx::assert_relative_eq!(c[4].parse::<f64>().unwrap(), tw[4].parse::<f64>().unwrap(), max_relative = 1e-9);
    }
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(readme.contains("lcv paper --lab --out paper/lab/"), "{readme}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn bad_lab_arguments_exit_2_naming_the_option() {
    for (args, field) in [
        (vec!["--lab-minutes", "0"], "--lab-minutes"),
        (vec!["--lab-minutes", "nan"], "--lab-minutes"),
        (vec!["--runs", "0"], "--runs"),
        (vec!["--lab-variant-runs", "100000"], "--lab-variant-runs"),
        (vec!["--solver", "magic"], "solver"),
    ] {
        let out = tmp("bad");
        let o = Command::new(EXE).args(["paper", "--lab", "--quiet", "--out"]).arg(&out).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(field), "{args:?}: {err}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
    }
    // Options of the simulated experiment do not apply to the lab study.
    let o = Command::new(EXE).args(["paper", "--lab", "--sweep"]).output().unwrap();
    assert_eq!(o.status.code(), Some(2));
}
