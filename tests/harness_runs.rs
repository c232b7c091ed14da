//! Runs of small suites: resume after a kill, shards + merge, independent scoring of
//! plans, closed-loop metrics through the runner seam.

use std::path::{Path, PathBuf};
use std::time::Instant;

use lcv::control::{RunLog, StepLog};
use lcv::harness::{self, ClosedLoopJob, RunOptions, Shard, Suite, TIMING_COLUMNS};
use lcv::mpc::{Budget, Problem, SolveReport, Solver, Status};
use lcv::plant::{LcvPlant, Plant};
use lcv::rng::Stream;
use lcv::solvers::Settings;

/// Random search over plans: `samples` plans of uniform speed changes from a seeded
/// stream, keeping the best (plus the start).
struct RandomSearch {
    seed: u64,
    samples: usize,
}

impl Solver for RandomSearch {
    fn name(&self) -> &str {
        "random-search"
    }
    fn solve(&mut self, p: &Problem, start: &[f64], _b: &Budget) -> SolveReport {
        let t0 = Instant::now();
        let mut ws = p.workspace();
        let mut rng = Stream::new(self.seed, "random-search");
        let mut best = start.to_vec();
        p.sanitize(&mut best);
        let mut best_v = p.value(&best, &mut ws);
        let mut u = vec![0.0; p.n_vars()];
        for _ in 0..self.samples {
            u.iter_mut().for_each(|v| *v = p.lower() + (p.upper() - p.lower()) * rng.uniform());
            p.sanitize(&mut u);
            let v = p.value(&u, &mut ws);
            if v > best_v {
                best_v = v;
                best.copy_from_slice(&u);
            }
        }
        let mut r = SolveReport::scored(p, best, Status::Converged, t0.elapsed(), &mut ws);
        r.iterations = self.samples;
        r.evaluations = self.samples + 2;
        r
    }
}

/// Returns its start plan as it is, reporting its true score plus `bonus` ($): `echo`
/// (bonus 0) shows which start a job was given, `liar` (bonus 1) lies about its value.
struct Echo {
    name: &'static str,
    bonus: f64,
}

impl Solver for Echo {
    fn name(&self) -> &str {
        self.name
    }
    fn solve(&mut self, p: &Problem, start: &[f64], _b: &Budget) -> SolveReport {
        let mut ws = p.workspace();
        let mut r = SolveReport::scored(p, start.to_vec(), Status::Converged, Default::default(), &mut ws);
        r.value += self.bonus;
        r
    }
}

fn registry(name: &str, settings: &Settings) -> lcv::Result<Box<dyn Solver>> {
    match name {
        "echo" => Ok(Box::new(Echo { name: "echo", bonus: 0.0 })),
        "random-search" => {
            let samples = settings.get("samples").and_then(|v| v.as_u64()).unwrap_or(20) as usize;
            Ok(Box::new(RandomSearch { seed: 11, samples }))
        }
        "liar" => Ok(Box::new(Echo { name: "liar", bonus: 1.0 })),
        _ => lcv::solvers::build(name, settings),
    }
}

const SUITE: &str = r#"
name = "runs"
seed = 3
repetitions = 2
time_limit_s = 5.0

[[instances]]
name = "p3"
formulation = "paper-3mat"
random_steps = { count = 2, min = 30, max = 300 }
seed_count = 2

[[instances]]
name = "p2"
formulation = "paper-2mat"
steps = [120]
volumes = [20, 30]
horizon_steps = [40]

[[solvers]]
name = "constant"
label = "hold"

[[solvers]]
name = "constant"
label = "slow"
settings = { speed_r = 0.6 }

[[solvers]]
name = "random-search"
settings = { samples = 10 }
"#;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcv-harness-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn opts() -> RunOptions {
    RunOptions { solvers: registry, ..Default::default() }
}

/// The CSV with the timing columns blanked: what must agree between two runs.
fn untimed(dir: &Path, stem: &str) -> String {
    let text = std::fs::read_to_string(dir.join(format!("{stem}.csv"))).unwrap();
    let (recs, partial) = harness::table::parse_csv(&text);
    assert!(!partial);
    let header = &recs[0];
    let timing: Vec<usize> = header.iter().enumerate().filter(|(_, c)| TIMING_COLUMNS.contains(&c.as_str())).map(|(k, _)| k).collect();
    assert!(!timing.is_empty() || stem == "closed_loop");
    recs.iter()
        .map(|r| {
            r.iter()
                .enumerate()
                .map(|(k, c)| if timing.contains(&k) && recs[0] != *r { "" } else { c.as_str() })
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect::<Vec<_>>()
        .join("\n")
}

#[test]
fn killed_and_resumed_equals_uninterrupted() {
    let suite = Suite::from_toml_str(SUITE, "runs.toml").unwrap();
    let full = tmp("full");
    let st = harness::run_suite(&suite, &full, &opts()).unwrap();
    // 4 + 2 instances x 3 solvers x 2 repetitions.
    assert_eq!(st.rows_written, 36);
    assert!(st.complete);

    let part = tmp("part");
    let st = harness::run_suite(&suite, &part, &RunOptions { limit: Some(7), ..opts() }).unwrap();
    assert_eq!((st.rows_written, st.complete), (7, false));
    // Simulate a kill in the middle of writing a row: cut the file inside the last line.
    let csv = part.join("results.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    std::fs::write(&csv, &text[..text.len() - 9]).unwrap();
    let st = harness::run_suite(&suite, &part, &opts()).unwrap();
    assert_eq!(st.rows_skipped, 6, "six complete rows kept, the cut one redone");
    assert_eq!(st.rows_written, 30);
    assert!(st.complete);
    assert_eq!(untimed(&part, "results"), untimed(&full, "results"));
    // A third invocation has nothing left to do.
    let st = harness::run_suite(&suite, &part, &opts()).unwrap();
    assert_eq!((st.rows_written, st.rows_skipped), (0, 36));
    let meta = harness::read_meta(&part).unwrap();
    assert_eq!(meta.runs.len(), 3);
    // JSON mirrors the CSV: same rows, numbers as numbers.
    let json: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(part.join("results.json")).unwrap()).unwrap();
    assert_eq!(json.as_array().unwrap().len(), 36);
    assert!(json[0]["value"].is_f64() && json[0]["job"].as_u64() == Some(0));
    // Report from the results.
    let files = lcv::report::write_report(&part).unwrap();
    assert!(files.iter().any(|f| f.ends_with("scaling.svg")));
    let md = std::fs::read_to_string(part.join("report.md")).unwrap();
    let order = [
        "## Run",
        "## Ranking",
        "## Success rate by profile",
        "## Time",
        "## By instance set",
        "## Value gaps",
        "## Certified gaps",
        "## Performance profiles",
        "## Scaling",
        "## Failures",
    ];
    let pos: Vec<usize> = order.iter().map(|h| md.find(h).unwrap_or_else(|| panic!("no {h}"))).collect();
    assert!(pos.windows(2).all(|w| w[0] < w[1]));
    // Two sets: a line per set and solver, with the set's own instance count (2 seeds x 2
    // steps, and 2 volume counts).
    assert!(md.contains("| p3 | 4 | hold |") && md.contains("| p2 | 2 | random-search |"), "{md}");
    let tex = std::fs::read_to_string(part.join("ranking.tex")).unwrap();
    assert!(tex.contains("\\toprule") && tex.contains("random-search"));
    for d in [full, part] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn sharded_and_merged_equals_unsharded() {
    let suite = Suite::from_toml_str(SUITE, "runs.toml").unwrap();
    let full = tmp("unsharded");
    harness::run_suite(&suite, &full, &opts()).unwrap();
    let dirs: Vec<PathBuf> = (1..=4).map(|k| tmp(&format!("shard{k}"))).collect();
    let mut total = 0;
    for (k, d) in dirs.iter().enumerate() {
        let st = harness::run_suite(&suite, d, &RunOptions { shard: Shard { k: k + 1, n: 4 }, ..opts() }).unwrap();
        total += st.rows_written;
    }
    assert_eq!(total, 36);
    let merged = tmp("merged");
    let refs: Vec<&Path> = dirs.iter().map(|d| d.as_path()).collect();
    // A missing shard is refused.
    assert!(harness::merge(&refs[..3], &merged).is_err());
    harness::merge(&refs, &merged).unwrap();
    assert_eq!(untimed(&merged, "results"), untimed(&full, "results"));
    // Resuming with another shard in the same directory is refused.
    assert!(harness::run_suite(&suite, &dirs[0], &RunOptions { shard: Shard { k: 2, n: 4 }, ..opts() }).is_err());
    for d in dirs.into_iter().chain([full, merged]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// Values scored against hand values: the suite runs the hand-scored instance
/// `tests/data/hand-3step.json` (its README works the values out: holding r = 1 is worth
/// 2.1, the constant-speed plan to r = 0.5 is worth 2.05).
#[test]
fn values_are_scored_independently_and_liars_fail() {
    let dir = tmp("verify");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/data/hand-3step.json"), dir.join("hand.json")).unwrap();
    let text = r#"
name = "verify"
time_limit_s = 5.0
[[instances]]
name = "h"
files = ["hand.json"]
[[solvers]]
name = "constant"
settings = { speed_r = 0.5 }
[[solvers]]
name = "liar"
[[solvers]]
name = "random-search"
settings = { samples = 0 }
"#;
    std::fs::write(dir.join("verify.toml"), text).unwrap();
    let suite = Suite::load(dir.join("verify.toml").to_str().unwrap()).unwrap();
    let out = dir.join("out");
    harness::run_suite(&suite, &out, &opts()).unwrap();
    let t = lcv::harness::Table::open(&out, "results", harness::OPEN_LOOP_COLUMNS).unwrap();
    let rows: Vec<&Vec<String>> = t.rows().collect();
    assert_eq!(rows.len(), 3);
    let (cv, cs, cd) = (t.col("value").unwrap(), t.col("status").unwrap(), t.col("detail").unwrap());
    let value = |k: usize| rows[k][cv].parse::<f64>().unwrap();
    assert!((value(0) - 2.05).abs() < 1e-12, "constant to r = 0.5: {} vs 2.05 by hand", value(0));
    assert_eq!(rows[0][cs], "converged");
    // The liar's plan (hold) is scored at its true value and its solve marked rejected.
    assert_eq!(rows[1][cs], "rejected");
    assert!(rows[1][cd].contains("differs from the true-model score"), "{}", rows[1][cd]);
    assert!((value(1) - 2.1).abs() < 1e-12, "liar (hold): {} vs 2.1 by hand", value(1));
    // Random search with no samples returns the start plan: the hold value.
    assert!((value(2) - 2.1).abs() < 1e-12, "random search (hold): {} vs 2.1 by hand", value(2));
    let _ = std::fs::remove_dir_all(dir);
}

/// A stand-in closed-loop runner: constant speed (`speed_m_s`, default the initial speed)
/// on the LCV plant; `best-constant` tries 9 speeds and keeps the best.
fn fake_runner(job: &ClosedLoopJob<'_>) -> lcv::Result<RunLog> {
    let f = job.formulation;
    let run = |v: f64| -> RunLog {
        let model = f.model();
        let infeed = f.infeed_series(job.steps, job.seed).unwrap();
        let mut plant = LcvPlant::new(model.clone(), &f.initial_state());
        let r = model.r_from_speed(v);
        let steps = (0..job.steps)
            .map(|k| {
                let acc = plant.step(r, infeed.at(k));
                StepLog {
                    step: k,
                    speed_m_s: v,
                    loads: acc.load.clone(),
                    picked: acc.picked.clone(),
                    value: acc.value,
                    operating_cost: 0.0,
                    solve_time_s: if k % 10 == 0 { 2.0 * f.belt.step_s } else { 0.0 },
                    status: if k % 4 == 0 { "budget-reached".into() } else { "converged".into() },
                    iterations: k % 4,
                    fallback: None,
                }
            })
            .collect();
        RunLog { controller: job.controller.label(), formulation: f.name.clone(), seed: job.seed, dt_s: f.belt.step_s, steps }
    };
    match job.controller.name.as_str() {
        "constant" => Ok(run(job.controller.settings.get("speed_m_s").and_then(|v| v.as_f64()).unwrap_or_else(|| f.initial_speed_m_s()))),
        "best-constant" => {
            let (lo, hi) = (f.belt.speed_min_m_s, f.belt.speed_max_m_s);
            Ok((0..9).map(|k| run(lo + (hi - lo) * k as f64 / 8.0)).max_by(|a, b| a.profit_rate().total_cmp(&b.profit_rate())).unwrap())
        }
        other => Err(lcv::Error::invalid("controller", format!("`{other}` unknown to the fake runner"))),
    }
}

#[test]
fn closed_loop_metrics_through_the_runner_seam() {
    let text = r#"
name = "cl"
kind = "closed-loop"
time_limit_s = 1.0
[closed_loop]
formulations = ["paper-2mat"]
seeds = [5, 6]
hours = 0.05
controllers = [ { name = "constant", label = "slow", settings = { speed_m_s = 0.15 } }, { name = "constant", label = "fast", settings = { speed_m_s = 0.45 } } ]
"#;
    let suite = Suite::from_toml_str(text, "cl.toml").unwrap();
    let dir = tmp("cl");
    // Without a runner: a clear error.
    let e = harness::run_suite(&suite, &dir, &RunOptions::default()).unwrap_err();
    assert!(e.to_string().contains("not available in this build"), "{e}");
    let st = harness::run_suite(&suite, &dir, &RunOptions { closed_loop: Some(fake_runner), ..Default::default() }).unwrap();
    assert_eq!(st.rows_written, 6); // (best-constant, slow, fast) x 2 seeds
    let groups =
        lcv::report::summarise_closed_loop(&harness::Table::open(&dir, "closed_loop", harness::closed_loop::CLOSED_LOOP_COLUMNS).unwrap())
            .unwrap();
    let slow = groups.iter().find(|g| g.controller == "slow").unwrap();
    // A constant controller is its own twin: improvement 0 (up to the rounding of the
    // average speed, a sum of 180 equal values).
    assert!(slow.vs_twin.0.abs() < 1e-12 && slow.vs_twin.1.abs() < 1e-12, "{:?}", slow.vs_twin);
    // Best-constant is the best of a grid that contains neither 0.15 nor 0.45 exactly;
    // against itself it scores 0, and the profit rate is what the plant gave.
    let best = groups.iter().find(|g| g.controller == "best-constant").unwrap();
    assert_eq!(best.vs_best, (0.0, 0.0));
    let steps = harness::closed_loop::steps_for_hours(&lcv::formulation::Formulation::load("paper-2mat").unwrap(), 0.05).unwrap();
    assert_eq!(steps, 180);
    // Deadline misses: every 10th step takes two steps: 18 per run, 2 runs.
    assert_eq!(slow.deadline_misses, 36);
    assert_eq!(slow.statuses, "budget-reached=90;converged=270");
    // Iterations k % 4 over 180 steps: 0, 1, 2, 3 forty-five times each, mean 1.5.
    assert_eq!(slow.iterations_per_step, 1.5);
    assert!(slow.solve_max_s == 2.0 && slow.solve_median_s == 0.0);
    // 18 of 180 steps (10 %) take 2 s and the rest 0: the 95th and 99th percentiles are 2 s.
    assert!(slow.solve_p95_s == 2.0 && slow.solve_p99_s == 2.0, "{slow:?}");
    // The improvement vs best-constant is computed per seed: check seed 5 by hand.
    let t = harness::Table::open(&dir, "closed_loop", harness::closed_loop::CLOSED_LOOP_COLUMNS).unwrap();
    let (cc, cs, cp) = (t.col("controller").unwrap(), t.col("seed").unwrap(), t.col("profit_rate").unwrap());
    let p = |ctl: &str, seed: &str| t.rows().find(|r| r[cc] == ctl && r[cs] == seed).unwrap()[cp].parse::<f64>().unwrap();
    let imp: Vec<f64> = ["5", "6"].iter().map(|s| (p("fast", s) - p("best-constant", s)) / p("best-constant", s).abs()).collect();
    let fast = groups.iter().find(|g| g.controller == "fast").unwrap();
    assert!((fast.vs_best.0 - 0.5 * (imp[0] + imp[1])).abs() < 1e-12);
    assert!(fast.vs_best.0 <= 1e-12, "no constant speed beats the best of the grid by much");
    // Paired against the first listed controller ("slow"), seed by seed, by hand: the
    // mean of the two differences, their sample standard deviation over sqrt(2), the wins.
    let paired = lcv::report::paired_closed_loop(&t, "slow").unwrap();
    assert_eq!(paired.len(), 1, "only `fast`: neither the reference nor best-constant is paired");
    let d: Vec<f64> = ["5", "6"].iter().map(|s| (p("fast", s) - p("slow", s)) / p("slow", s).abs()).collect();
    let (m, sd) = (0.5 * (d[0] + d[1]), (d[0] - d[1]).abs() / 2f64.sqrt());
    let pf = &paired[0];
    assert_eq!((pf.controller.as_str(), pf.reference.as_str(), pf.seeds), ("fast", "slow", 2));
    assert!((pf.mean - m).abs() < 1e-12 && (pf.se - sd / 2f64.sqrt()).abs() < 1e-12, "{pf:?} vs mean {m} sd {sd}");
    assert_eq!(pf.wins, d.iter().filter(|x| **x > 0.0).count());
    assert!(d[0] != d[1], "the two seeds differ, so the standard error is not trivially 0");
    lcv::report::write_report(&dir).unwrap();
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    assert!(md.contains("## Profit rate") && md.contains("## Solve times") && md.contains("## Statuses") && md.contains("## Runs"));
    assert!(md.contains("## Paired against slow") && md.contains(&format!("{}/2 |", pf.wins)), "{md}");
    let tex = std::fs::read_to_string(dir.join("paired.tex")).unwrap();
    let line = format!("fast & paper-2mat & 2 & ${:.2} \\pm {:.2}$ & {}/2", 100.0 * m, 100.0 * sd / 2f64.sqrt(), pf.wins);
    assert!(tex.contains("vs slow") && tex.contains(&line), "{tex}\nmissing: {line}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A closed-loop table written before the trailing float columns `iterations_per_step` and
/// `solve_p99_s` existed loads with them empty (and is written back with them), and reports
/// them as missing; a header that differs otherwise is still refused, naming the file and
/// line.
#[test]
fn older_closed_loop_tables_load_with_the_new_column_empty() {
    let cols = harness::closed_loop::CLOSED_LOOP_COLUMNS;
    let old: Vec<&str> = cols.iter().map(|c| c.0).take_while(|c| *c != "iterations_per_step").collect();
    assert_eq!(old.len() + 2, cols.len(), "the new columns are the last ones");
    let row = "0,paper-2mat,5,slow,180,1.5,0.15,1.5,0,2,2,18,converged=180,0.1";
    let dir = tmp("old-table");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("closed_loop.csv"), format!("{}\n{row}\n", old.join(","))).unwrap();
    let t = harness::Table::open(&dir, "closed_loop", cols).unwrap();
    assert_eq!(t.len(), 1);
    let r = t.rows().next().unwrap();
    assert_eq!((r.len(), r[t.col("iterations_per_step").unwrap()].as_str()), (cols.len(), ""));
    let g = lcv::report::summarise_closed_loop(&t).unwrap();
    assert!(g[0].iterations_per_step.is_nan() && g[0].solve_p99_s.is_nan() && g[0].profit.0 == 1.5, "{:?}", g[0]);
    let written = std::fs::read_to_string(dir.join("closed_loop.csv")).unwrap();
    assert!(
        written.lines().next().unwrap().ends_with(",time_s,iterations_per_step,solve_p99_s") && written.contains(&format!("{row},,\n")),
        "{written}"
    );
    // Another header is refused.
    std::fs::write(dir.join("closed_loop.csv"), format!("{}\n", old[..old.len() - 1].join(",") + ",seconds")).unwrap();
    let e = harness::Table::open(&dir, "closed_loop", cols).unwrap_err().to_string();
    assert!(e.contains("closed_loop.csv") && e.contains("line 1"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

/// Writes `dir/s.toml`, a suite of one instance set (named `set`, its source given by the
/// line `source`) and one solver, runs it into `dir/out`; the suite's path and the results.
fn run_single_set(dir: &Path, set: &str, source: &str, solver: &str) -> (PathBuf, harness::Table) {
    let suite_path = dir.join("s.toml");
    let text =
        format!("name = \"single\"\ntime_limit_s = 1.0\n[[instances]]\nname = \"{set}\"\n{source}\n[[solvers]]\nname = \"{solver}\"\n");
    std::fs::write(&suite_path, text).unwrap();
    let suite = Suite::load(suite_path.to_str().unwrap()).unwrap();
    let out = dir.join("out");
    harness::run_suite(&suite, &out, &opts()).unwrap();
    (suite_path.clone(), harness::Table::open(&out, "results", harness::OPEN_LOOP_COLUMNS).unwrap())
}

#[test]
fn instance_files_relative_to_the_suite() {
    let dir = tmp("files");
    std::fs::create_dir_all(dir.join("inst")).unwrap();
    let f = lcv::formulation::Formulation::load("lab-2mat").unwrap();
    let inst = lcv::instance::snapshot(&f, 50, f.initial_speed_m_s(), 9, f.mpc.forecast).unwrap();
    std::fs::write(dir.join("inst/a.json"), serde_json::to_string(&inst).unwrap()).unwrap();
    let (suite_path, t) = run_single_set(&dir, "f", "files = [\"inst/a.json\"]", "constant");
    let row = t.rows().next().unwrap();
    let mut ws = lcv::model::Workspace::new(&inst.model);
    assert_eq!(row[t.col("value").unwrap()].parse::<f64>().unwrap(), inst.score(&vec![0.0; inst.horizon], &mut ws));
    assert_eq!(row[t.col("instance").unwrap()], "f/inst/a.json");
    // A missing file is named.
    std::fs::write(&suite_path, std::fs::read_to_string(&suite_path).unwrap().replace("a.json", "b.json")).unwrap();
    let suite = Suite::load(suite_path.to_str().unwrap()).unwrap();
    let e = suite.instance_jobs().unwrap_err();
    assert!(e.to_string().starts_with("instances[0].files[0]") && e.exit_code() == 2, "{e}");
    let _ = std::fs::remove_dir_all(dir);
}

/// A `timing_set` (a file relative to the suite, or an embedded set by name): each job is
/// one entry, and every solver starts from the entry's own start plan.
#[test]
fn timing_sets_give_each_solver_the_entry_start() {
    use lcv::paper::timing_set::{TimingEntry, TimingSet};
    let dir = tmp("timing-set");
    std::fs::create_dir_all(&dir).unwrap();
    let f = lcv::formulation::Formulation::load("lab-2mat").unwrap();
    let inst = lcv::instance::snapshot(&f, 50, f.initial_speed_m_s(), 9, f.mpc.forecast).unwrap();
    let t = inst.horizon;
    let b = &inst.model.belt;
    let mut start: Vec<f64> = (0..t).map(|k| if k < t / 2 { b.u_max } else { 0.0 }).collect();
    start[t - 1] = 0.0;
    let set = TimingSet::new("tiny", "a test", vec![TimingEntry::new(inst.clone(), start.clone())]);
    std::fs::write(dir.join("set.json"), set.to_json()).unwrap();
    let (suite_path, tab) = run_single_set(&dir, "w", "timing_set = \"set.json\"", "echo");
    let row = tab.rows().next().unwrap();
    let mut ws = lcv::model::Workspace::new(&inst.model);
    let (from_start, from_hold) = (inst.score(&start, &mut ws), inst.score(&vec![0.0; t], &mut ws));
    assert!((from_start - from_hold).abs() > 1e-6, "the test needs a start worth another value than the hold plan");
    assert_eq!(row[tab.col("value").unwrap()].parse::<f64>().unwrap(), from_start);
    assert_eq!(row[tab.col("instance").unwrap()], "w/tiny/0");
    // The embedded warm set by name: its 60 entries with their start plans.
    let s2 = Suite::from_toml_str(
        "name = \"ts2\"\ntime_limit_s = 1.0\n[[instances]]\nname = \"w\"\ntiming_set = \"paper-3mat-warm\"\n[[solvers]]\nname = \"echo\"\n",
        "ts2.toml",
    )
    .unwrap();
    let jobs = s2.instance_jobs().unwrap();
    let shipped = lcv::paper::warm_instances().unwrap();
    assert_eq!(jobs.len(), shipped.len());
    assert!(jobs.iter().zip(&shipped).all(|(j, (p, st))| j.start_plan(p.n_vars()) == *st && j.build().unwrap() == p.instance));
    // Two sources in one set, and a broken set file, are named.
    let e = Suite::from_toml_str(
        "name = \"x\"\ntime_limit_s = 1.0\n[[instances]]\nname = \"w\"\nformulation = \"paper-3mat\"\nsteps = [10]\ntiming_set = \"paper-3mat-warm\"\n[[solvers]]\nname = \"echo\"\n",
        "x.toml",
    )
    .unwrap_err();
    assert!(e.to_string().contains("instances[0]") && e.exit_code() == 2, "{e}");
    std::fs::write(dir.join("set.json"), "{\"schema\": \"lcv-timing-set/1\"}").unwrap();
    let suite = Suite::load(suite_path.to_str().unwrap()).unwrap();
    let e = suite.instance_jobs().unwrap_err().to_string();
    assert!(e.contains("instances[0].timing_set") && e.contains("set.json"), "{e}");
    let _ = std::fs::remove_dir_all(dir);
}
