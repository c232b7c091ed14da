//! Results are never lost or mixed, and every bad path exits 2: a killed `lcv bench` leaves
//! a directory that names its suite, a merge counts each shard's rows, no output overwrites
//! an input, a run directory is written whole, temporaries are unique per writer, and a
//! directory or binary file given as a file (or a file given as a directory) is bad input.

mod cli_util;

use std::path::Path;
use std::process::{Command, Stdio};

use cli_util::{exe, lcv_out as lcv, s, tmp};

/// Asserts exit 2, a message naming every one of `names`, and no panic.
fn assert_bad(r: &(i32, String, String), names: &[&str], case: &str) {
    let (code, _, err) = r;
    assert_eq!(*code, 2, "{case}: {err}");
    for n in names {
        assert!(err.contains(n), "{case}: `{err}` does not name `{n}`");
    }
    assert!(!err.contains("panicked"), "{case}: {err}");
}

/// Four rows: two instances x two solvers, one repetition.
const SUITE_A: &str = r#"
name = "a"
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

/// Data rows of a results CSV (header excluded).
fn data_rows(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("results.csv")).unwrap().lines().skip(1).map(str::to_string).collect()
}

#[test]
fn a_killed_bench_leaves_a_directory_that_names_its_suite() {
    let d = tmp("killed");
    // A slow suite: 40 solves of the paper's BFGS with finite differences.
    let slow = d.join("slow.toml");
    std::fs::write(
        &slow,
        "name = \"slow\"\ntime_limit_s = 30.0\n[[instances]]\nname = \"p3\"\nformulation = \"paper-3mat\"\n\
         random_steps = { min = 50, max = 400, count = 40 }\n[[solvers]]\nname = \"bfgs-fd\"\n",
    )
    .unwrap();
    let other = d.join("a.toml");
    std::fs::write(&other, SUITE_A).unwrap();
    let out = d.join("out");
    let mut child =
        Command::new(exe()).args(["bench", "--suite", s(&slow), "--out", s(&out)]).stderr(Stdio::null()).spawn().expect("starts");
    // Kill it once it has written its first row (or when it has ended on its own).
    let mut polls = 0;
    loop {
        let rows = std::fs::read_to_string(out.join("results.csv")).map_or(0, |t| t.lines().count().saturating_sub(1));
        if rows >= 1 || child.try_wait().unwrap().is_some() {
            break;
        }
        polls += 1;
        assert!(polls < 12_000, "no row after {polls} polls");
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    let _ = child.kill();
    let _ = child.wait();
    // Whatever the moment of the kill, a directory with rows has a meta.json of its suite.
    let meta = lcv::harness::read_meta(&out).expect("meta.json written before the first row");
    let suite = lcv::harness::Suite::load(s(&slow)).unwrap();
    assert_eq!(meta.suite_hash, lcv::harness::suite_hash(&suite));
    assert_eq!(meta.jobs, Some(40));
    let before = std::fs::read_to_string(out.join("results.csv")).unwrap();
    // Another suite into the same directory is refused and leaves the rows alone.
    let r = lcv(&["bench", "--suite", s(&other), "--out", s(&out)]);
    assert_bad(&r, &["--out", "another suite"], "another suite");
    assert_eq!(std::fs::read_to_string(out.join("results.csv")).unwrap(), before);
    // The same suite resumes, with --limit so the test stays short.
    let r = lcv(&["bench", "--suite", s(&slow), "--out", s(&out), "--limit", "1"]);
    assert_eq!(r.0, 0, "{}", r.2);
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn rows_without_a_meta_json_are_not_adopted() {
    let d = tmp("nometa");
    let a = d.join("a.toml");
    std::fs::write(&a, SUITE_A).unwrap();
    let b = d.join("b.toml");
    std::fs::write(&b, SUITE_A.replace("name = \"a\"", "name = \"b\"").replace("steps = [60, 90]", "steps = [60, 120]")).unwrap();
    // What a killed run of an older build left: rows, no meta.json.
    let full = d.join("full");
    assert_eq!(lcv(&["bench", "--suite", s(&a), "--out", s(&full), "--limit", "2"]).0, 0);
    let old = d.join("old");
    std::fs::create_dir_all(&old).unwrap();
    std::fs::copy(full.join("results.csv"), old.join("results.csv")).unwrap();
    let r = lcv(&["bench", "--suite", s(&b), "--out", s(&old)]);
    assert_bad(&r, &["--out", "meta.json"], "rows without meta");
    assert!(!old.join("meta.json").exists());
    // A meta.json of another suite: refused too.
    let r = lcv(&["bench", "--suite", s(&b), "--out", s(&full)]);
    assert_bad(&r, &["--out", "another suite"], "meta of another suite");
    // Rows of job numbers the suite does not have (written by hand, or by another shard
    // count) under this suite's meta are refused, not merged into the results.
    let mut text = std::fs::read_to_string(full.join("results.csv")).unwrap();
    let last = text.lines().last().unwrap().to_string();
    text.push_str(&last.replacen(last.split(',').next().unwrap(), "7", 1));
    text.push('\n');
    std::fs::write(full.join("results.csv"), text).unwrap();
    let r = lcv(&["bench", "--suite", s(&a), "--out", s(&full)]);
    assert_bad(&r, &["--out", "job 7"], "foreign row");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn merge_counts_rows_and_never_overwrites_a_shard() {
    let d = tmp("merge");
    let a = d.join("a.toml");
    std::fs::write(&a, SUITE_A).unwrap();
    let (s1, s2) = (d.join("s1"), d.join("s2"));
    for (k, dir) in [(1, &s1), (2, &s2)] {
        let r = lcv(&["bench", "--suite", s(&a), "--out", s(dir), "--shard", &format!("{k}/2")]);
        assert_eq!(r.0, 0, "{}", r.2);
    }
    // Four pairs round robin over two shards: two rows each.
    assert_eq!((data_rows(&s1).len(), data_rows(&s2).len()), (2, 2));
    let merged = d.join("merged");
    let r = lcv(&["bench", "merge", "--out", s(&merged), s(&s1), s(&s2)]);
    assert_eq!(r.0, 0, "{}", r.2);
    assert_eq!(data_rows(&merged).len(), 4);
    // --out is one of the shards (spelt differently): refused, the shard untouched.
    let before = std::fs::read_to_string(s1.join("results.csv")).unwrap();
    let same = format!("{}/./", s(&s1));
    let r = lcv(&["bench", "merge", "--out", &same, s(&s1), s(&s2)]);
    assert_bad(&r, &["--out", "overwrite"], "merge into a shard");
    assert_eq!(std::fs::read_to_string(s1.join("results.csv")).unwrap(), before);
    assert!(!s1.join("report.md").exists());
    // A shard with a row deleted still says complete; the merge counts its rows.
    let mut lines: Vec<&str> = before.lines().collect();
    lines.pop();
    std::fs::write(s1.join("results.csv"), lines.join("\n") + "\n").unwrap();
    assert!(lcv::harness::read_meta(&s1).unwrap().runs.last().unwrap().complete);
    let r = lcv(&["bench", "merge", "--out", s(&d.join("m2")), s(&s1), s(&s2)]);
    assert_bad(&r, &["merge", "s1", "1 rows of its 2"], "row deleted");
    // A row of shard 2 copied into shard 1 (right count, wrong rows): refused.
    let stolen = data_rows(&s2)[0].clone();
    std::fs::write(s1.join("results.csv"), lines.join("\n") + "\n" + &stolen + "\n").unwrap();
    let r = lcv(&["bench", "merge", "--out", s(&d.join("m3")), s(&s1), s(&s2)]);
    assert_bad(&r, &["merge", "s1", "not a row of shard 1/2"], "foreign row");
    // --out is a file.
    let file = d.join("file");
    std::fs::write(&file, "x").unwrap();
    let r = lcv(&["bench", "merge", "--out", s(&file), s(&s1), s(&s2)]);
    assert_bad(&r, &["--out", "not a directory"], "merge into a file");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn outputs_never_overwrite_inputs() {
    let d = tmp("inout");
    // infeed: --out is the formulation file, or the recorded CSV the formulation reads.
    let csv = d.join("infeed.csv");
    assert_eq!(lcv(&["infeed", "--hours", "0.02", "--out", s(&csv)]).0, 0);
    let form = d.join("f.toml");
    let text = lcv::formulation::builtin("paper-3mat").unwrap().replace("source = \"generated\"", "source = \"csv\"\ncsv = \"infeed.csv\"");
    std::fs::write(&form, &text).unwrap();
    let csv_before = std::fs::read_to_string(&csv).unwrap();
    let r = lcv(&["infeed", "--formulation", s(&form), "--hours", "0.01", "--out", s(&form)]);
    assert_bad(&r, &["--out", "--formulation"], "infeed over its formulation");
    let via = format!("{}/../{}/infeed.csv", s(&d), d.file_name().unwrap().to_str().unwrap());
    let r = lcv(&["infeed", "--formulation", s(&form), "--hours", "0.01", "--out", &via]);
    assert_bad(&r, &["--out", "infeed.csv"], "infeed over the recorded infeed");
    assert_eq!(std::fs::read_to_string(&form).unwrap(), text);
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), csv_before);
    // simulate: --trace or --detections-out over the recorded infeed.
    let r = lcv(&["simulate", "--formulation", s(&form), "--hours", "0.01", "--trace", &via]);
    assert_bad(&r, &["--trace", "infeed.csv"], "simulate trace over the recorded infeed");
    let r = lcv(&["simulate", "--formulation", s(&form), "--hours", "0.01", "--estimate", "--detections-out", s(&csv)]);
    assert_bad(&r, &["--detections-out", "infeed.csv"], "simulate detections over the recorded infeed");
    assert_eq!(std::fs::read_to_string(&csv).unwrap(), csv_before);
    // A new output beside the inputs is fine.
    let r = lcv(&["infeed", "--formulation", s(&form), "--hours", "0.01", "--out", s(&d.join("copy.csv"))]);
    assert_eq!(r.0, 0, "{}", r.2);

    // snapshot: --out is the formulation.
    let r = lcv(&["snapshot", "--formulation", s(&form), "--at-step", "5", "--out", s(&form)]);
    assert_bad(&r, &["--out", "--formulation"], "snapshot over its formulation");

    // estimate: --out or --report is the detection log, the speeds, or each other.
    let log = d.join("log.jsonl");
    std::fs::copy(format!("{}/tests/fixtures/paper3-items.jsonl", env!("CARGO_MANIFEST_DIR")), &log).unwrap();
    let log_before = std::fs::read(&log).unwrap();
    let speeds = d.join("speeds.csv");
    std::fs::write(&speeds, "time_s,speed_m_s\n0,0.5\n").unwrap();
    let r = lcv(&["estimate", "--detections", s(&log), "--out", s(&log)]);
    assert_bad(&r, &["--out", "--detections"], "estimate over its log");
    let r = lcv(&["estimate", "--detections", s(&log), "--speeds", s(&speeds), "--out", "-", "--report", s(&speeds)]);
    assert_bad(&r, &["--report", "--speeds"], "report over the speeds");
    let est = d.join("est.csv");
    let r = lcv(&["estimate", "--detections", s(&log), "--out", s(&est), "--report", s(&est)]);
    assert_bad(&r, &["--report", "--out"], "report over the estimate");
    assert_eq!(std::fs::read(&log).unwrap(), log_before);
    assert!(!est.exists());
    let _ = std::fs::remove_dir_all(d);
}

/// Rows of `steps.csv` (header excluded) and the steps of `log.json`.
fn run_files(dir: &Path) -> (usize, usize, String) {
    let csv = std::fs::read_to_string(dir.join("steps.csv")).unwrap();
    let log: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("log.json")).unwrap()).unwrap();
    (csv.lines().count() - 1, log["steps"].as_array().unwrap().len(), log["controller"].as_str().unwrap_or_default().to_string())
}

#[test]
fn a_run_directory_is_written_whole() {
    let d = tmp("run");
    let out = d.join("out");
    // 0.02 h of 1 s steps: 72 steps.
    let r = lcv(&["run", "--controller", "constant:0.5", "--hours", "0.02", "--out", s(&out)]);
    assert_eq!(r.0, 0, "{}", r.2);
    let (rows, steps, first) = run_files(&out);
    assert_eq!((rows, steps), (72, 72));
    // What killed writers leave: an older build's temporaries inside the directory, a
    // staging directory beside it, and a steps.csv of another run.
    std::fs::write(out.join("log.json.4242.tmp"), "{").unwrap();
    std::fs::write(out.join("steps.csv"), "step\n0\n").unwrap();
    let stage = d.join(".out.4242.0.tmp");
    std::fs::create_dir_all(&stage).unwrap();
    std::fs::write(stage.join("log.json"), "{").unwrap();
    let r = lcv(&["run", "--controller", "local", "--hours", "0.01", "--out", s(&out)]);
    assert_eq!(r.0, 0, "{}", r.2);
    let (rows, steps, second) = run_files(&out);
    assert_eq!((rows, steps), (36, 36), "both files of the second run");
    assert_ne!(first, second);
    let mut names: Vec<String> = std::fs::read_dir(&out).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["log.json", "steps.csv"]);
    let beside: Vec<String> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(beside, ["out"], "no staging directory left beside it");
    // A directory holding anything else is refused before the run (the bad --controller
    // would fail later), and left alone.
    let mine = d.join("mine");
    std::fs::create_dir_all(&mine).unwrap();
    std::fs::write(mine.join("notes.txt"), "keep").unwrap();
    let r = lcv(&["run", "--controller", "mpc:no-such-solver", "--out", s(&mine)]);
    assert_bad(&r, &["--out", "notes.txt"], "run into a directory of other files");
    assert_eq!(std::fs::read_to_string(mine.join("notes.txt")).unwrap(), "keep");
    // --out is a file: refused before the run.
    let file = d.join("file");
    std::fs::write(&file, "x").unwrap();
    let r = lcv(&["run", "--controller", "mpc:no-such-solver", "--out", s(&file)]);
    assert_bad(&r, &["--out", "not a directory"], "run into a file");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn temporaries_are_unique_per_writer() {
    let d = tmp("writers");
    let target = d.join("shared.txt");
    // Eight threads of one process write the same file: each write must land whole.
    let handles: Vec<_> = (0..8u8)
        .map(|t| {
            let target = target.clone();
            std::thread::spawn(move || {
                let body = vec![b'a' + t; 64 * 1024];
                for _ in 0..40 {
                    lcv::io::write_atomic(&target, &body).expect("write");
                }
            })
        })
        .collect();
    for h in handles {
        h.join().unwrap();
    }
    let text = std::fs::read(&target).unwrap();
    assert_eq!(text.len(), 64 * 1024);
    assert!(text.iter().all(|&b| b == text[0]), "one writer's bytes, not a mix");
    let names: Vec<String> = std::fs::read_dir(&d).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names, ["shared.txt"], "no temporary left");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn paths_of_the_wrong_kind_exit_2() {
    let d = tmp("kinds");
    let dir = d.join("a-directory");
    std::fs::create_dir_all(&dir).unwrap();
    let garbage = d.join("garbage.bin");
    std::fs::write(&garbage, [0xff_u8, 0xfe, 0x00, 0x81, 0xc3, 0x28]).unwrap();
    let file = d.join("plain.txt");
    std::fs::write(&file, "x").unwrap();
    let under_file = format!("{}/x.csv", s(&file));
    let merged = d.join("m");
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        // Inputs that are directories or binary data.
        (vec!["solve", "--instance", s(&dir)], vec!["a-directory"]),
        (vec!["solve", "--instance", s(&garbage)], vec!["garbage.bin", "UTF-8"]),
        (vec!["rollout", "--instance", s(&garbage), "--controls", s(&file)], vec!["garbage.bin"]),
        (vec!["validate", s(&garbage)], vec!["garbage.bin"]),
        (vec!["validate", s(&dir)], vec!["a-directory"]),
        (vec!["infeed", "--formulation", s(&dir), "--out", "-"], vec!["a-directory"]),
        (vec!["infeed", "--formulation", s(&garbage), "--out", "-"], vec!["garbage.bin"]),
        (vec!["bench", "--suite", s(&dir), "--out", s(&d)], vec!["a-directory"]),
        (vec!["bench", "--suite", s(&garbage), "--out", s(&d)], vec!["garbage.bin"]),
        (vec!["simulate", "--speed-profile", s(&garbage)], vec!["garbage.bin"]),
        (vec!["estimate", "--detections", s(&garbage), "--format", "jsonl", "--out", "-"], vec!["garbage.bin"]),
        (vec!["report", s(&file)], vec!["plain.txt", "not a directory"]),
        (vec!["report", s(&dir)], vec!["meta.json"]),
        (vec!["bench", "merge", "--out", s(&merged), s(&file)], vec!["plain.txt"]),
        // Outputs that are directories, or under a file.
        (vec!["infeed", "--hours", "0.01", "--out", s(&dir)], vec!["--out", "a-directory"]),
        (vec!["infeed", "--hours", "0.01", "--out", &under_file], vec!["--out", "plain.txt"]),
        (vec!["snapshot", "--at-step", "5", "--out", s(&dir)], vec!["--out", "a-directory"]),
        (vec!["estimate", "--detections", s(&garbage), "--out", s(&dir)], vec!["--out", "a-directory"]),
        // A directory output that is a file.
        (vec!["bench", "--suite", "benchmarks/paper-scale.toml", "--out", s(&file)], vec!["--out", "plain.txt"]),
        (vec!["run", "--hours", "0.01", "--out", &under_file], vec!["--out", "plain.txt"]),
    ];
    for (args, names) in &cases {
        let r = Command::new(exe()).args(args).current_dir(env!("CARGO_MANIFEST_DIR")).output().unwrap();
        let r = (r.status.code().unwrap_or(-1), String::new(), String::from_utf8_lossy(&r.stderr).into_owned());
        assert_bad(&r, names, &args.join(" "));
    }
    assert!(!dir.join("x.csv").exists() && std::fs::read_dir(&dir).unwrap().next().is_none(), "nothing written into the directory");
    let _ = std::fs::remove_dir_all(d);
}

#[test]
fn solve_list_prints_every_registered_solver() {
    let (code, help, _) = lcv(&["solve", "--help"]);
    assert_eq!(code, 0);
    assert!(help.contains("--list"));
    let (code, out, err) = lcv(&["solve", "--list"]);
    assert_eq!(code, 0, "{err}");
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), lcv::solvers::SOLVERS.len());
    for ((name, what), line) in lcv::solvers::SOLVERS.iter().zip(&lines) {
        let mut words = line.splitn(2, ' ');
        assert_eq!(words.next(), Some(*name));
        assert_eq!(words.next().map(str::trim), Some(*what));
    }
    // Every listed name is one `--solver` accepts; `external` needs its command.
    for name in lines.iter().filter_map(|l| l.split_whitespace().next()) {
        match lcv::solvers::by_name(name) {
            Ok(_) => assert_ne!(name, "external"),
            Err(lcv::Error::Invalid { field, .. }) => assert_eq!((name, field.as_str()), ("external", "solver.external.command")),
            Err(e) => panic!("{name}: {e}"),
        }
    }
    // Without --list, --instance is still required (a usage error, exit 2).
    let (code, _, err) = lcv(&["solve"]);
    assert_eq!(code, 2);
    assert!(err.contains("--instance"), "{err}");
}
