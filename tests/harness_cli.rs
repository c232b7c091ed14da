//! The `lcv bench` / `lcv report` binary: malformed suites exit 2 naming the field; the
//! shipped suites are valid; a run, a report and a merge from the command line.

mod cli_util;

use std::path::PathBuf;

use cli_util::{lcv_out as lcv, tmp};

const GOOD: &str = r#"
name = "cli"
time_limit_s = 2.0
[[instances]]
name = "p2"
formulation = "paper-2mat"
steps = [60, 90]
[[solvers]]
name = "constant"
[[solvers]]
name = "constant"
label = "fast"
settings = { speed_r = 1.8 }
"#;

#[test]
fn malformed_suites_exit_2_naming_the_field() {
    let d = tmp("bad");
    let cases: &[(&str, &str)] = &[
        (&GOOD.replace("time_limit_s = 2.0", "time_limit_s = -1.0"), "time_limit_s"),
        (&GOOD.replace("steps = [60, 90]", ""), "instances[0].steps"),
        (&GOOD.replace("formulation = \"paper-2mat\"", ""), "instances[0].formulation"),
        (&GOOD.replace("label = \"fast\"", "label = \"constant\""), "solvers[1].label"),
        (&GOOD.replace("name = \"constant\"\nlabel", "name = \"no-such-solver\"\nlabel"), "solvers[1]"),
        (&GOOD.replace("speed_r = 1.8", "speed = 1.8"), "solvers[1]"),
        (&GOOD.replace("time_limit_s = 2.0", "time_limit_s = 2.0\nrepetitons = 3"), "repetitons"),
        (&GOOD.replace("formulation = \"paper-2mat\"", "formulation = \"no-such-formulation\""), "instances[0].formulation"),
        (&(GOOD.to_string() + "[[profiles]]\nname = \"p\"\ngap_tol = -0.1\n"), "profiles[0].gap_tol"),
        ("name = \"cl\"\nkind = \"closed-loop\"\ntime_limit_s = 1.0\n", "closed_loop"),
    ];
    for (k, (text, field)) in cases.iter().enumerate() {
        let p = d.join(format!("bad{k}.toml"));
        std::fs::write(&p, text).unwrap();
        let (code, _, err) = lcv(&["bench", "--suite", p.to_str().unwrap(), "--out", d.join(format!("out{k}")).to_str().unwrap()]);
        assert_eq!(code, 2, "case {k}: {err}");
        assert!(err.contains(field), "case {k}: `{err}` does not name `{field}`");
        assert!(!err.contains("panicked"), "{err}");
    }
    let (code, _, err) = lcv(&["bench", "--suite", d.join("absent.toml").to_str().unwrap(), "--out", "x"]);
    assert_eq!(code, 2, "{err}");
    let p = d.join("good.toml");
    std::fs::write(&p, GOOD).unwrap();
    let (code, _, err) = lcv(&["bench", "--suite", p.to_str().unwrap(), "--out", d.join("o").to_str().unwrap(), "--shard", "3/2"]);
    assert_eq!(code, 2);
    assert!(err.contains("--shard"), "{err}");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn shipped_suites_are_valid() {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("benchmarks");
    let mut seen = 0;
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            let s = lcv::harness::Suite::load(p.to_str().unwrap()).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
            if s.kind == lcv::harness::SuiteKind::OpenLoop {
                let jobs = s.instance_jobs().unwrap_or_else(|e| panic!("{}: {e}", p.display()));
                assert!(!jobs.is_empty());
            }
            seen += 1;
        }
    }
    assert!(seen >= 3, "paper-scale, closed-loop and scaling");
    let s = lcv::harness::Suite::load(dir.join("paper-scale.toml").to_str().unwrap()).unwrap();
    assert_eq!(s.instance_jobs().unwrap().len(), 18);
    let sc = lcv::harness::Suite::load(dir.join("scaling.toml").to_str().unwrap()).unwrap();
    assert_eq!(sc.instance_jobs().unwrap().len(), 26);
    // The paper-scale instances build (snapshots at the paper's size).
    let first = &s.instance_jobs().unwrap()[0];
    let inst = first.build().unwrap();
    assert_eq!((inst.model.n_materials(), inst.model.n_volumes(), inst.horizon), (2, 40, 100));
}

#[test]
fn run_report_shard_merge_from_the_command_line() {
    let d = tmp("run");
    let p = d.join("good.toml");
    std::fs::write(&p, GOOD).unwrap();
    let (ps, out) = (p.to_str().unwrap(), d.join("whole"));
    let (code, _, err) = lcv(&["bench", "--suite", ps, "--out", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(out.join("report.md").exists() && out.join("results.json").exists());
    let (code, stdout, err) = lcv(&["report", out.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(stdout.contains("report.md") && stdout.contains("perf_profile_default.svg"));
    // A time-boxed run (--limit) resumed by the same command ends with the same rows.
    let boxed = d.join("boxed");
    let (code, _, err) = lcv(&["bench", "--suite", ps, "--out", boxed.to_str().unwrap(), "--limit", "3"]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("incomplete") && !boxed.join("report.md").exists(), "{err}");
    let (code, _, err) = lcv(&["bench", "--suite", ps, "--out", boxed.to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    assert!(err.contains("1 rows written, 3 already done"), "{err}");
    let ids = |dir: &PathBuf| -> Vec<String> {
        std::fs::read_to_string(dir.join("results.csv"))
            .unwrap()
            .lines()
            .map(|l| l.split(',').take(15).collect::<Vec<_>>().join(","))
            .collect()
    };
    assert_eq!(ids(&boxed), ids(&out));
    for k in 1..=2 {
        let (code, _, err) =
            lcv(&["bench", "--suite", ps, "--out", d.join(format!("s{k}")).to_str().unwrap(), "--shard", &format!("{k}/2")]);
        assert_eq!(code, 0, "{err}");
    }
    let merged = d.join("merged");
    let (code, _, err) =
        lcv(&["bench", "merge", "--out", merged.to_str().unwrap(), d.join("s1").to_str().unwrap(), d.join("s2").to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    // The merged rows are the unsharded rows, cell by cell, but for the timing columns.
    let untimed = |dir: &PathBuf| -> Vec<Vec<String>> {
        let (recs, partial) = lcv::harness::table::parse_csv(&std::fs::read_to_string(dir.join("results.csv")).unwrap());
        assert!(!partial, "{}", dir.display());
        let timing: Vec<bool> = recs[0].iter().map(|c| lcv::harness::TIMING_COLUMNS.contains(&c.as_str())).collect();
        assert!(timing.iter().any(|t| *t), "the table has timing columns");
        recs.iter().map(|r| r.iter().zip(&timing).filter(|(_, t)| !**t).map(|(c, _)| c.clone()).collect()).collect()
    };
    let (m, w) = (untimed(&merged), untimed(&out));
    assert_eq!(w.len(), 1 + 2 * 2, "header and 2 instances x 2 solvers");
    assert_eq!(m, w);
    // A closed-loop suite runs through the control module's closed loop.
    let cl = d.join("cl.toml");
    std::fs::write(
        &cl,
        "name = \"cl\"\nkind = \"closed-loop\"\ntime_limit_s = 1.0\n[closed_loop]\nformulations = [\"paper-2mat\"]\nhours = 0.01\ncontrollers = [{ name = \"local\" }]\n",
    )
    .unwrap();
    let (code, _, err) = lcv(&["bench", "--suite", cl.to_str().unwrap(), "--out", d.join("cl").to_str().unwrap()]);
    assert_eq!(code, 0, "{err}");
    let csv = std::fs::read_to_string(d.join("cl").join("closed_loop.csv")).unwrap();
    assert!(csv.lines().any(|l| l.contains(",local,")), "{csv}");
    let _ = std::fs::remove_dir_all(d);
}
