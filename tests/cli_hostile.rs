//! Hostile input to the newest commands, one test per finding of the audit: each case
//! exited with a panic, an abort, a status other than 2, an error naming no flag, or
//! wrote over an input. Every case must now exit 2 naming the flag or field, and leave
//! its inputs as they were.

mod cli_util;

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use cli_util::{exits_2_leaving, exits_2_naming, lcv, s, tmp};

/// Runs `args` and asserts it succeeded.
fn ok(args: &[&str]) {
    let (code, err) = lcv(args);
    assert_eq!(code, 0, "{args:?}: {err}");
}

/// An instance of paper-2mat (horizon 100) written to `dir/inst.json`.
fn instance(dir: &Path) -> PathBuf {
    let p = dir.join("inst.json");
    ok(&["snapshot", "--formulation", "paper-2mat", "--at-step", "10", "--out", s(&p)]);
    p
}

/// A one-entry timing set of [`instance`] (`dir/set.json`) and a results directory of
/// `lcv bench --keep-plans` on it (`dir/run`).
fn set_and_plans(dir: &Path) -> (PathBuf, PathBuf) {
    let inst: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(instance(dir)).unwrap()).unwrap();
    let set = serde_json::json!({"schema": "lcv-timing-set/1", "name": "one", "description": "d",
        "entries": [{"instance": inst, "start": vec![0.0; 100]}]});
    std::fs::write(dir.join("set.json"), set.to_string()).unwrap();
    let suite = "name = \"one\"\ntime_limit_s = 5.0\nmax_iterations = 5\n[[instances]]\nname = \"t\"\ntiming_set = \"set.json\"\n\
                 [[solvers]]\nname = \"lbfgs-adjoint\"\n";
    std::fs::write(dir.join("suite.toml"), suite).unwrap();
    ok(&["bench", "--suite", s(&dir.join("suite.toml")), "--out", s(&dir.join("run")), "--keep-plans", "--no-report"]);
    (dir.join("set.json"), dir.join("run"))
}

/// Shards 1/2 and 2/2 of a two-row suite, in `dir/s1` and `dir/s2`.
fn shards(dir: &Path) -> (PathBuf, PathBuf) {
    let suite = "name = \"m\"\ntime_limit_s = 60.0\n[[instances]]\nname = \"p2\"\nformulation = \"paper-2mat\"\nsteps = [60, 90]\n\
                 [[solvers]]\nname = \"constant\"\n";
    std::fs::write(dir.join("m.toml"), suite).unwrap();
    for k in 1..=2 {
        ok(&["bench", "--suite", s(&dir.join("m.toml")), "--out", s(&dir.join(format!("s{k}"))), "--shard", &format!("{k}/2")]);
    }
    (dir.join("s1"), dir.join("s2"))
}

#[test]
fn merge_checks_the_shard_and_row_count_of_meta_json() {
    // Before: k = 0 or k > n panicked on an index, n = 1e15 aborted allocating, jobs = 1e15 looped.
    let d = tmp("meta");
    let (s1, s2) = shards(&d);
    let meta: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(s1.join("meta.json")).unwrap()).unwrap();
    let bad = d.join("bad");
    std::fs::create_dir_all(&bad).unwrap();
    std::fs::copy(s1.join("results.csv"), bad.join("results.csv")).unwrap();
    for (k, n, jobs, field) in
        [(0, 2, 2, "shard"), (3, 2, 2, "shard"), (1, 1_000_000_000_000_000u64, 2, "shard"), (1, 2, 1u64 << 50, "jobs")]
    {
        let mut m = meta.clone();
        m["shard"] = serde_json::json!({"k": k, "n": n});
        m["jobs"] = serde_json::json!(jobs);
        std::fs::write(bad.join("meta.json"), m.to_string()).unwrap();
        exits_2_naming(&["bench", "merge", "--out", s(&d.join("merged")), s(&bad), s(&s2)], &format!("meta.json: {field}"));
    }
}

#[test]
fn merge_never_writes_over_a_directory_that_is_not_an_earlier_merge() {
    // Before: the merge wrote its results.csv (and report) into any existing directory.
    let d = tmp("mergeout");
    let (s1, s2) = shards(&d);
    let other = d.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("results.csv"), "keep\n").unwrap();
    exits_2_naming(&["bench", "merge", "--out", s(&other), s(&s1), s(&s2)], "--out");
    assert_eq!(std::fs::read_to_string(other.join("results.csv")).unwrap(), "keep\n");
    // A whole run of the suite is not a merge either; an earlier merge may be redone.
    ok(&["bench", "--suite", s(&d.join("m.toml")), "--out", s(&d.join("whole")), "--no-report"]);
    let before = std::fs::read_to_string(d.join("whole/meta.json")).unwrap();
    exits_2_naming(&["bench", "merge", "--out", s(&d.join("whole")), s(&s1), s(&s2)], "--out");
    assert_eq!(std::fs::read_to_string(d.join("whole/meta.json")).unwrap(), before);
    ok(&["bench", "merge", "--out", s(&d.join("merged")), s(&s1), s(&s2)]);
    ok(&["bench", "merge", "--out", s(&d.join("merged")), s(&s1), s(&s2)]);
}

#[test]
fn solve_bounds_its_time_budget() {
    // Before: 1e300 ms panicked converting to a Duration.
    let d = tmp("solve");
    exits_2_naming(&["solve", "--instance", s(&instance(&d)), "--solver", "constant", "--max-time-ms", "1e300"], "--max-time-ms");
}

#[test]
fn replay_refuses_a_rate_that_makes_a_wait_unrepresentable() {
    // Before: a tiny --rate panicked converting the second frame's wait to a Duration.
    let mut server = Command::new(env!("CARGO_BIN_EXE_lcv"))
        .args(["serve", "--listen", "127.0.0.1:0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(server.stdout.as_mut().unwrap()).read_line(&mut first).unwrap();
    let addr = first.trim().strip_prefix("listening on ").unwrap().to_string();
    let log = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/paper3-items.jsonl");
    let (code, err) = lcv(&["replay", "--connect", &addr, "--detections", log, "--rate", "1e-300"]);
    let _ = server.kill();
    let _ = server.wait();
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--rate") && !err.contains("panicked"), "{err}");
}

/// A copy of paper-2mat reading its infeed from `dir/infeed.csv`; returns the formulation.
fn csv_formulation(dir: &Path) -> PathBuf {
    ok(&["infeed", "--formulation", "paper-2mat", "--hours", "0.05", "--out", s(&dir.join("infeed.csv"))]);
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/formulations/paper-2mat.toml")).unwrap();
    let f = dir.join("f.toml");
    std::fs::write(&f, text.replacen("source = \"generated\"", "source = \"csv\"\ncsv = \"infeed.csv\"", 1)).unwrap();
    f
}

#[test]
fn snapshot_never_writes_over_the_formulations_infeed_csv() {
    // Before: exit 0, the recorded infeed replaced by the instance.
    let d = tmp("snapcsv");
    let f = csv_formulation(&d);
    let csv = d.join("infeed.csv");
    exits_2_leaving(&["snapshot", "--formulation", s(&f), "--at-step", "5", "--out", s(&csv)], "--out", &csv);
}

#[test]
fn soak_never_writes_over_its_inputs() {
    // Before: exit 0, the formulation (or its infeed.csv) replaced by the summary.
    let d = tmp("soak");
    let f = csv_formulation(&d);
    for input in [f.clone(), d.join("infeed.csv")] {
        exits_2_leaving(&["soak", "--formulation", s(&f), "--hours", "0.005", "--out", s(&input)], "--out", &input);
    }
}

#[test]
fn estimate_never_writes_into_a_yolo_label_directory() {
    // Before: exit 0, a label file of the input replaced by the estimate CSV.
    let d = tmp("yolo");
    let labels = d.join("labels");
    std::fs::create_dir_all(&labels).unwrap();
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/paper3-items-yolo");
    for e in std::fs::read_dir(&src).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), labels.join(e.file_name())).unwrap();
    }
    let target = labels.join("frame_000001.txt");
    exits_2_leaving(&["estimate", "--detections", s(&labels), "--format", "yolo", "--out", s(&target)], "--out", &target);
}

#[test]
fn fold_reads_every_set_before_rewriting_any() {
    // Before: the first set was rewritten, then the second (an instance) failed to parse.
    let d = tmp("foldall");
    let (set, run) = set_and_plans(&d);
    let inst = d.join("inst.json");
    exits_2_leaving(&["paper", "--fold-best-known", s(&set), "--fold-best-known", s(&inst), "--plans", s(&run)], "--fold-best-known", &set);
    let again = d.join(".").join("set.json");
    exits_2_leaving(&["paper", "--fold-best-known", s(&set), "--fold-best-known", s(&again), "--plans", s(&run)], "given twice", &set);
}

#[test]
fn fold_names_plans_for_a_results_directory_without_kept_plans() {
    // Before: `DIR/plans.jsonl: No such file or directory`, naming no flag.
    let d = tmp("foldplans");
    let (set, run) = set_and_plans(&d);
    std::fs::remove_file(run.join("plans.jsonl")).unwrap();
    exits_2_naming(&["paper", "--fold-best-known", s(&set), "--plans", s(&run)], "--plans");
}

#[test]
fn certify_and_solve_say_which_document_they_were_given() {
    // Before: `unknown field ...` parse errors that named neither --entry nor the schema.
    let d = tmp("docs");
    let inst = instance(&d);
    let set = concat!(env!("CARGO_MANIFEST_DIR"), "/benchmarks/instances/hard-hopper.json");
    exits_2_naming(&["certify", "--instance", set, "--quiet"], "--entry");
    exits_2_naming(&["certify", "--instance", s(&inst), "--entry", "0", "--quiet"], "--entry");
    exits_2_naming(&["solve", "--instance", set], "lcv-timing-set/2");
}

#[test]
fn certify_names_the_flags_it_was_given() {
    // Before: `solver.bnb.obbt_steps`, `solver.bnb.local`: settings the user never typed.
    let d = tmp("flags");
    let inst = instance(&d);
    exits_2_naming(&["certify", "--instance", s(&inst), "--obbt-steps", "1000000", "--quiet"], "--obbt-steps:");
    exits_2_naming(&["certify", "--instance", s(&inst), "--local", "nope", "--quiet"], "--local:");
}

#[test]
fn bench_refuses_keep_plans_on_a_closed_loop_suite() {
    // Before: exit 0, no plan kept and nothing said.
    let d = tmp("keepcl");
    let suite = concat!(env!("CARGO_MANIFEST_DIR"), "/benchmarks/closed-loop.toml");
    exits_2_naming(&["bench", "--suite", suite, "--out", s(&d.join("out")), "--keep-plans", "--limit", "0"], "--keep-plans");
}

#[test]
fn network_and_paper_name_out_when_it_is_a_file() {
    // Before: `FILE: File exists (os error 17)`.
    let d = tmp("netout");
    std::fs::write(d.join("file"), "x").unwrap();
    let file = s(&d.join("file")).to_string();
    exits_2_naming(&["network", "--formulation", "network-2belt", "--runs", "1", "--hours", "0.001", "--out", &file], "--out");
    exits_2_naming(&["paper", "--runs", "1", "--hours", "0.001", "--materials", "2", "--no-timings", "--quiet", "--out", &file], "--out");
}

#[test]
fn simulate_trace_and_detections_out_may_not_be_one_file() {
    // Before: exit 0, the trace written over the detection log just written.
    let d = tmp("simout");
    let p = d.join("out.csv");
    let args = ["simulate", "--formulation", "paper-2mat", "--plant", "items", "--hours", "0.01", "--trace", s(&p), "--detections-out"];
    exits_2_naming(&[&args[..], &[s(&p)]].concat(), "--detections-out");
}

#[test]
fn freezing_hard_sets_checks_its_files_before_the_search() {
    // Before: all 24 entries were searched, then the write failed naming `output`.
    let d = tmp("freeze");
    std::fs::write(d.join("file"), "x").unwrap();
    let (code, err) = lcv(&["paper", "--freeze-hard-sets", s(&d.join("file")), "--hard-search-seconds", "0.001"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("--freeze-hard-sets") && !err.contains("J ="), "{err}");
}

#[test]
fn certify_refuses_an_instance_whose_relaxation_cannot_fit() {
    // Before: a valid instance of 1 x 250 x 801 entries built an LP of gigabytes (5e7 aborted).
    let d = tmp("bigcert");
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(instance(&d)).unwrap()).unwrap();
    let (m, t) = (250, 801);
    for key in ["materials", "economics.price", "economics.opportunity_cost"] {
        let a = key.split('.').fold(&mut v["model"], |o, k| &mut o[k]);
        a.as_array_mut().unwrap().truncate(1);
    }
    v["model"]["belt"]["volumes"] = m.into();
    v["model"]["belt"]["stations"].as_array_mut().unwrap().truncate(1);
    v["start"]["x"] = vec![0.1; m].into();
    v["horizon"] = t.into();
    v["forecast"] = vec![vec![0.5]; t].into();
    v["terminal"] = serde_json::Value::Null;
    let p = d.join("big.json");
    std::fs::write(&p, v.to_string()).unwrap();
    ok(&["solve", "--instance", s(&p), "--solver", "constant"]);
    exits_2_naming(&["certify", "--instance", s(&p), "--time-s", "1", "--max-nodes", "0", "--local", "none", "--quiet"], "--instance");
}

#[test]
fn serve_init_reads_no_device_or_huge_file() {
    // Before: the file was read whole (17 MiB here; /dev/zero until memory ran out).
    let d = tmp("serveinit");
    let big = d.join("big.toml");
    std::fs::write(&big, vec![b'#'; 17 << 20]).unwrap();
    // One server per file: /dev/zero is only tried once the big file is refused.
    for f in [s(&big), "/dev/zero"] {
        let mut child = Command::new(env!("CARGO_BIN_EXE_lcv")).arg("serve").stdin(Stdio::piped()).stdout(Stdio::piped()).spawn().unwrap();
        let line = serde_json::json!({"type": "init", "protocol": 1, "formulation": f}).to_string() + "\n";
        std::io::Write::write_all(child.stdin.as_mut().unwrap(), line.as_bytes()).unwrap();
        drop(child.stdin.take());
        let out = child.wait_with_output().unwrap();
        let reply: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(reply["type"], "error", "{reply}");
        assert!(reply["error"].as_str().unwrap().starts_with("formulation: "), "{reply}");
    }
}

#[test]
fn a_resume_may_not_switch_keep_plans() {
    // Before: exit 0 either way, plans.jsonl silently missing the rows of the other runs.
    let d = tmp("resumekeep");
    let suite = d.join("k.toml");
    std::fs::write(&suite, "name = \"k\"\ntime_limit_s = 60.0\n[[instances]]\nname = \"p2\"\nformulation = \"paper-2mat\"\nsteps = [60, 90]\n[[solvers]]\nname = \"constant\"\n").unwrap();
    let (with, without) = (d.join("with"), d.join("without"));
    ok(&["bench", "--suite", s(&suite), "--out", s(&with), "--keep-plans", "--limit", "1"]);
    ok(&["bench", "--suite", s(&suite), "--out", s(&without), "--limit", "1"]);
    exits_2_naming(&["bench", "--suite", s(&suite), "--out", s(&with)], "--keep-plans");
    exits_2_naming(&["bench", "--suite", s(&suite), "--out", s(&without), "--keep-plans"], "--keep-plans");
    ok(&["bench", "--suite", s(&suite), "--out", s(&with), "--keep-plans"]);
    assert_eq!(std::fs::read_to_string(with.join("plans.jsonl")).unwrap().lines().count(), 2);
}

/// An instance of paper-2mat cut to 1 material, 1 station, `m` volumes and horizon `t`,
/// written to `dir/NAME.json` (valid: within the size limit of instances).
fn one_material(dir: &Path, name: &str, m: usize, t: usize) -> PathBuf {
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(instance(dir)).unwrap()).unwrap();
    for key in ["materials", "economics.price", "economics.opportunity_cost"] {
        let a = key.split('.').fold(&mut v["model"], |o, k| &mut o[k]);
        a.as_array_mut().unwrap().truncate(1);
    }
    v["model"]["belt"]["volumes"] = m.into();
    v["model"]["belt"]["stations"].as_array_mut().unwrap().truncate(1);
    v["start"]["x"] = vec![0.1; m].into();
    v["horizon"] = t.into();
    v["forecast"] = vec![vec![0.5]; t].into();
    v["terminal"] = serde_json::Value::Null;
    let p = dir.join(format!("{name}.json"));
    std::fs::write(&p, v.to_string()).unwrap();
    p
}

#[test]
fn convex_solvers_refuse_an_instance_they_cannot_fit() {
    // Before: 1 x 5000 x 10000 made the SCP solvers allocate some 14-80 GB and the
    // relaxation about 5 GB: each aborted (exit 134).
    let d = tmp("bigsolve");
    let p = one_material(&d, "big", 5000, 10_000);
    for solver in ["scp-qp", "scp-qp-speed", "scp-socp", "scp-risk", "relaxation", "bnb"] {
        let (code, err) = lcv(&["solve", "--instance", s(&p), "--solver", solver, "--max-time-ms", "60000"]);
        assert_eq!(code, 2, "{solver}: {err}");
        assert!(err.contains("--instance") && err.contains("beyond the limit") && !err.contains("panicked"), "{solver}: {err}");
    }
}

#[test]
fn committed_timing_sets_are_well_inside_the_convex_solvers_limits() {
    use lcv::solvers::relaxation::{lp_entries, MAX_LP_ENTRIES};
    use lcv::solvers::scp::{Scp, ScpSettings, Variant, MAX_SCP_ENTRIES};
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/benchmarks/instances");
    let mut n = 0;
    let (mut lp_max, mut scp_max) = (0, 0);
    for e in std::fs::read_dir(dir).unwrap() {
        let path = e.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let set = lcv::paper::timing_set::TimingSet::from_json_str(&text, s(&path)).unwrap();
        for entry in set.entries {
            let p = lcv::mpc::Problem::new(entry.instance);
            lp_max = lp_max.max(lp_entries(&p));
            for v in [Variant::Qp, Variant::Socp, Variant::Risk] {
                scp_max = scp_max.max(Scp::new(v, ScpSettings::default()).memory_entries(&p));
            }
            n += 1;
        }
    }
    assert!(n >= 24, "{n} entries");
    eprintln!("{n} entries: relaxation LP {lp_max} of {MAX_LP_ENTRIES}, SCP {scp_max} of {MAX_SCP_ENTRIES}");
    // "Well inside": a factor 2 of headroom at least.
    assert!(lp_max < MAX_LP_ENTRIES / 2, "{lp_max}");
    assert!(scp_max < MAX_SCP_ENTRIES / 2, "{scp_max}");
}

#[test]
fn input_files_are_regular_files_of_bounded_size() {
    // Before: /dev/zero was read until memory ran out; a 17 MiB formulation was read whole.
    let d = tmp("devread");
    let big = d.join("big.toml");
    std::fs::write(&big, vec![b'#'; 17 << 20]).unwrap();
    let big = s(&big);
    for (args, named) in [
        (vec!["validate", "/dev/zero"], "/dev/zero"),
        (vec!["validate", big], big),
        (vec!["solve", "--instance", "/dev/zero"], "/dev/zero"),
        (vec!["network", "--formulation", "/dev/zero", "--runs", "1"], "/dev/zero"),
        (vec!["simulate", "--formulation", big, "--hours", "0.01"], big),
    ] {
        exits_2_naming(&args, &format!("{named}: "));
    }
}

#[test]
fn files_a_formulation_or_a_label_directory_names_are_checked_too() {
    // Before: a formulation's infeed CSV and the label files of a YOLO directory were read
    // with `read_to_string`: /dev/zero was read until memory ran out.
    let d = tmp("devread2");
    let f = d.join("f.toml");
    let base = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("formulations/paper-2mat.toml")).unwrap();
    let text = base.replace("source = \"generated\"", "source = \"csv\"\ncsv = \"/dev/zero\"");
    assert_ne!(text, base, "the fixture's infeed source line moved");
    std::fs::write(&f, text).unwrap();
    exits_2_naming(&["simulate", "--formulation", s(&f), "--hours", "0.01"], "/dev/zero: ");
    let labels = d.join("labels");
    std::fs::create_dir_all(&labels).unwrap();
    std::os::unix::fs::symlink("/dev/zero", labels.join("frame_000001.txt")).unwrap();
    exits_2_naming(
        &["estimate", "--detections", s(&labels), "--format", "yolo", "--formulation", "paper-3mat", "--out", s(&d.join("e.csv"))],
        "frame_000001.txt: ",
    );
}

#[test]
fn bench_writes_only_into_a_new_empty_or_resumed_directory() {
    // Before: exit 0, results.csv, meta.json and report.md written among the files of `--out`.
    let d = tmp("benchout");
    let suite = d.join("m.toml");
    std::fs::write(&suite, "name = \"m\"\ntime_limit_s = 60.0\n[[instances]]\nname = \"p2\"\nformulation = \"paper-2mat\"\nsteps = [60]\n[[solvers]]\nname = \"constant\"\n").unwrap();
    let busy = d.join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("notes.txt"), "keep").unwrap();
    exits_2_naming(&["bench", "--suite", s(&suite), "--out", s(&busy)], "--out");
    let names: Vec<_> = std::fs::read_dir(&busy).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names, ["notes.txt"]);
    // An empty directory is fine, and so is its resume.
    let empty = d.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    ok(&["bench", "--suite", s(&suite), "--out", s(&empty)]);
    assert!(empty.join("report.md").is_file());
    ok(&["bench", "--suite", s(&suite), "--out", s(&empty)]);
}

#[test]
fn merge_refuses_shards_of_which_only_some_kept_plans() {
    // Before: exit 0, a plans.jsonl holding the plans of shard 1 only.
    let d = tmp("mergeplans");
    let suite = "name = \"m\"\ntime_limit_s = 60.0\n[[instances]]\nname = \"p2\"\nformulation = \"paper-2mat\"\nsteps = [60, 90]\n\
                 [[solvers]]\nname = \"constant\"\n";
    std::fs::write(d.join("m.toml"), suite).unwrap();
    let m = s(&d.join("m.toml")).to_string();
    ok(&["bench", "--suite", &m, "--out", s(&d.join("s1")), "--shard", "1/2", "--keep-plans"]);
    ok(&["bench", "--suite", &m, "--out", s(&d.join("s2")), "--shard", "2/2"]);
    let (s1, s2, out) = (d.join("s1"), d.join("s2"), d.join("merged"));
    for pair in [[s(&s1), s(&s2)], [s(&s2), s(&s1)]] {
        exits_2_naming(&["bench", "merge", "--out", s(&out), pair[0], pair[1]], &format!("{}: shard 2/2", s(&s2)));
        assert!(!out.exists());
    }
}

#[test]
fn bfgs_refuses_a_horizon_whose_dense_matrix_cannot_fit() {
    // Before: 1 x 30 x 200000 made bfgs-fd allocate a 200000 x 200000 matrix (320 GB) and abort.
    let d = tmp("bigbfgs");
    let p = one_material(&d, "long", 30, 200_000);
    for solver in ["bfgs-fd", "bfgs-adjoint"] {
        let (code, err) = lcv(&["solve", "--instance", s(&p), "--solver", solver, "--max-time-ms", "1000"]);
        assert_eq!(code, 2, "{solver}: {err}");
        assert!(err.contains("--instance") && err.contains("BFGS matrix") && !err.contains("panicked"), "{solver}: {err}");
    }
}

#[test]
fn bench_rows_of_an_instance_too_large_for_a_solver_say_invalid_input() {
    // Before: the bench process aborted (exit 134) on the first such row.
    let d = tmp("bigbench");
    let inst: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(one_material(&d, "big", 5000, 10_000)).unwrap()).unwrap();
    let set = serde_json::json!({"schema": "lcv-timing-set/2", "name": "big", "description": "d",
        "entries": [{"instance": inst, "start": vec![0.0; 10_000]}]});
    std::fs::write(d.join("set.json"), set.to_string()).unwrap();
    let solvers = ["scp-qp", "scp-socp", "relaxation", "bnb"];
    let suite = format!(
        "name = \"big\"\ntime_limit_s = 5.0\nmax_iterations = 5\n[[instances]]\nname = \"b\"\ntiming_set = \"set.json\"\n{}",
        solvers.iter().map(|n| format!("[[solvers]]\nname = \"{n}\"\n")).collect::<String>()
    );
    std::fs::write(d.join("suite.toml"), suite).unwrap();
    ok(&["bench", "--suite", s(&d.join("suite.toml")), "--out", s(&d.join("run")), "--no-report"]);
    let csv = std::fs::read_to_string(d.join("run/results.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), solvers.len(), "{csv}");
    for (row, solver) in rows.iter().zip(solvers) {
        assert!(row.contains(&format!(",{solver},")) && row.contains(",invalid-input,") && row.contains("beyond the limit"), "{row}");
    }
}
