//! Kept plans (`lcv bench --keep-plans`) and their fold into the hard sets' best-known
//! plans (`lcv paper --fold-best-known`): every row's plan is kept with the value the
//! harness scored, a run killed mid-line still reads, and a fold takes a kept plan only
//! where its own score on the true model beats the entry's best-known value.

use std::path::{Path, PathBuf};
use std::time::Duration;

use lcv::harness::{self, PlanRecord, RunOptions, Suite};
use lcv::model::{InfeedMode, Workspace};
use lcv::mpc::{Budget, Problem};
use lcv::paper::fold::fold_best_known;
use lcv::paper::hard_sets::{draw_instance, HARD_SET_FILES};
use lcv::paper::timing_set::{BestKnown, TimingEntry, TimingSet};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("lcv-kept-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

const SUITE: &str = r#"
name = "kept"
seed = 4
repetitions = 2
time_limit_s = 3600.0
max_iterations = 5
[[instances]]
name = "p2"
formulation = "paper-2mat"
steps = [40]
seed_count = 2
[[solvers]]
name = "constant"
label = "hold"
[[solvers]]
name = "lbfgs-adjoint"
"#;

#[test]
fn every_row_keeps_its_plan_and_a_cut_last_line_still_reads() {
    let suite = Suite::from_toml_str(SUITE, "kept.toml").unwrap();
    let dir = tmp("run");
    let st = harness::run_suite(&suite, &dir, &RunOptions { keep_plans: true, ..Default::default() }).unwrap();
    assert_eq!(st.rows_written, 8);
    let plans = harness::read_plans(&dir).unwrap();
    assert_eq!(plans.len(), 8);
    let jobs = suite.instance_jobs().unwrap();
    let (recs, _) = harness::table::parse_csv(&std::fs::read_to_string(dir.join("results.csv")).unwrap());
    let col = |name: &str| recs[0].iter().position(|c| c == name).unwrap();
    for (rec, row) in plans.iter().zip(&recs[1..]) {
        assert_eq!(rec.job.to_string(), row[col("job")]);
        assert_eq!(rec.solver, row[col("solver")]);
        assert_eq!(
            rec.instance_hash.as_deref().unwrap(),
            harness::instance_hash(&jobs.iter().find(|j| j.id == rec.instance).unwrap().build().unwrap())
        );
        assert_eq!(rec.value, row[col("value")].parse::<f64>().unwrap());
        // The plan scores its recorded value on a fresh build of its instance.
        let ij = jobs.iter().find(|j| j.id == rec.instance).unwrap();
        let inst = ij.build().unwrap();
        assert_eq!(rec.plan.len(), inst.horizon);
        let v = inst.score(&rec.plan, &mut Workspace::new(&inst.model));
        approx::assert_relative_eq!(v, rec.value, max_relative = 1e-12);
        if rec.solver == "hold" {
            assert!(rec.plan.iter().all(|&u| u == 0.0));
        }
    }
    // lbfgs-adjoint's plans are not the hold plan's.
    assert!(plans.iter().filter(|r| r.solver == "lbfgs-adjoint").all(|r| r.plan.iter().any(|&u| u != 0.0)));

    // A resumed run adds no plan; a run killed while writing a line loses only that line.
    let st = harness::run_suite(&suite, &dir, &RunOptions { keep_plans: true, ..Default::default() }).unwrap();
    assert_eq!(st.rows_written, 0);
    assert_eq!(harness::read_plans(&dir).unwrap().len(), 8);
    let path = dir.join(harness::PLANS_FILE);
    let text = std::fs::read_to_string(&path).unwrap();
    std::fs::write(&path, &text[..text.len() - 20]).unwrap();
    assert_eq!(harness::read_plans(&dir).unwrap().len(), 7);
    // A run killed while writing a plan, then resumed: the torn line is cut off before the
    // new records are appended (here the torn record's row was written, so it is not
    // re-run: 4 + 3 records).
    let part = tmp("part");
    let opts = |limit| RunOptions { keep_plans: true, limit, ..Default::default() };
    harness::run_suite(&suite, &part, &opts(Some(5))).unwrap();
    let ppath = part.join(harness::PLANS_FILE);
    let ptext = std::fs::read_to_string(&ppath).unwrap();
    std::fs::write(&ppath, &ptext[..ptext.len() - 20]).unwrap();
    let st = harness::run_suite(&suite, &part, &opts(None)).unwrap();
    assert_eq!(st.rows_written, 3);
    let resumed = harness::read_plans(&part).unwrap();
    assert_eq!(resumed.len(), 7);
    assert_eq!(resumed.iter().map(|r| r.job).collect::<Vec<_>>(), vec![0, 1, 2, 3, 5, 6, 7]);
    // A bad line in the middle is an error naming the line.
    let mut lines: Vec<&str> = text.lines().collect();
    lines[2] = "{\"job\": 2, \"oops\"";
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
    let err = harness::read_plans(&dir).unwrap_err().to_string();
    assert!(err.contains("line 3"), "{err}");
}

/// A one-entry hard set of entry `j` whose best-known plan is `plan`.
fn one_entry_set(name: &str, mode: InfeedMode, j: usize, plan: impl Fn(&Problem) -> Vec<f64>) -> (TimingSet, f64) {
    let inst = draw_instance(18, name, mode, j).unwrap();
    let problem = Problem::new(inst.clone());
    let plan = plan(&problem);
    let value = inst.score(&plan, &mut Workspace::new(&inst.model));
    let mut entry = TimingEntry::new(inst.clone(), vec![0.0; inst.horizon]);
    entry.best_known = Some(BestKnown { value, plan, method: "test".into(), seconds: 1.0, seed: 7 });
    (TimingSet::new(name, "a test set", vec![entry]), value)
}

fn write_plans(dir: &Path, recs: &[PlanRecord]) {
    std::fs::create_dir_all(dir).unwrap();
    let text: String = recs.iter().map(|r| serde_json::to_string(r).unwrap() + "\n").collect();
    std::fs::write(dir.join(harness::PLANS_FILE), text).unwrap();
}

fn solve(p: &Problem, name: &str, iterations: usize) -> Vec<f64> {
    let budget = Budget { max_iterations: iterations, max_time: Duration::from_secs(60) };
    lcv::solvers::build(name, &lcv::solvers::Settings::new()).unwrap().solve(p, &vec![0.0; p.n_vars()], &budget).plan
}

#[test]
fn a_fold_takes_only_a_better_plan_by_its_own_score() {
    let dir = tmp("sets");
    std::fs::create_dir_all(&dir).unwrap();
    // Hopper entry 2: best known is the hold plan, which a short solve beats.
    let (hopper, hold_value) = one_entry_set("hard-hopper", InfeedMode::Hopper, 2, |p| vec![0.0; p.n_vars()]);
    // Metered entry 2: best known from a long solve, which no kept plan beats.
    let (metered, _) = one_entry_set("hard-metered", InfeedMode::Metered, 2, |p| solve(p, "pqn-speed", 1000));
    std::fs::write(dir.join(HARD_SET_FILES[0]), hopper.to_json()).unwrap();
    std::fs::write(dir.join(HARD_SET_FILES[1]), metered.to_json()).unwrap();
    let metered_text = std::fs::read_to_string(dir.join(HARD_SET_FILES[1])).unwrap();

    let h = &hopper.entries[0].instance;
    let hp = Problem::new(h.clone());
    let better = solve(&hp, "lbfgs-adjoint", 10);
    let better_value = h.score(&better, &mut Workspace::new(&h.model));
    assert!(better_value > hold_value + 1e-6, "{better_value} against {hold_value}");
    let rec = |inst: &lcv::instance::Instance, solver: &str, value: f64, plan: Vec<f64>| PlanRecord {
        job: 0,
        instance: format!("x/{}", inst.name),
        formulation: inst.name.clone(),
        instance_hash: Some(harness::instance_hash(inst)),
        solver: solver.into(),
        rep: 0,
        value,
        time_s: 0.5,
        plan,
    };
    let mut other = h.clone();
    other.forecast[0][0] += 1.0;
    let other_plan = solve(&Problem::new(other.clone()), "pqn-speed", 1000);
    // Outside the rate limits: a step of 10 volumes per step in the first speed change.
    let mut wild = better.clone();
    wild[0] = 10.0;
    let m = &metered.entries[0].instance;
    let recs = vec![
        rec(h, "good", better_value, better.clone()),
        // A recorded value is not trusted: this plan is the hold plan.
        rec(h, "liar", 1e9, vec![0.0; h.horizon]),
        rec(h, "short", 1e9, vec![0.0; h.horizon - 1]),
        rec(h, "wild", 1e9, wild),
        rec(m, "weak", 1e9, solve(&Problem::new(m.clone()), "lbfgs-adjoint", 3)),
        // The same name, another instance (one more unit of infeed at the first step): not
        // this entry's plan, however good.
        rec(&other, "impostor", 1e9, other_plan),
    ];
    let run = tmp("run-plans");
    write_plans(&run, &recs);
    let files: Vec<PathBuf> = HARD_SET_FILES.iter().map(|f| dir.join(f)).collect();
    let changed = fold_best_known(&files, std::slice::from_ref(&run)).unwrap();
    assert_eq!(changed.len(), 1, "{changed:?}");
    assert_eq!(changed[0].entry, h.name);
    assert!(changed[0].method.starts_with("good (rep 0) in "), "{}", changed[0].method);
    assert_eq!(changed[0].before, Some(hold_value));

    // The file reads back (its load checks the value against a fresh score) with a plan
    // at least as good as the kept one; the polish may only add to it.
    let text = std::fs::read_to_string(dir.join(HARD_SET_FILES[0])).unwrap();
    let set = TimingSet::from_json_str(&text, "folded").unwrap();
    let known = set.entries[0].best_known.as_ref().unwrap();
    let rescored = h.score(&known.plan, &mut Workspace::new(&h.model));
    assert_eq!(known.value, rescored);
    assert_eq!(known.value, changed[0].after);
    assert!(known.value >= better_value);
    assert_eq!(known.seed, 7);
    assert!(known.seconds >= 1.5);
    assert!(set.description.contains("--fold-best-known"));
    // The metered set had nothing better: not rewritten.
    assert_eq!(std::fs::read_to_string(dir.join(HARD_SET_FILES[1])).unwrap(), metered_text);

    // A second fold of the same plans changes nothing.
    assert!(fold_best_known(&files, std::slice::from_ref(&run)).unwrap().is_empty());
    // A results directory without kept plans is an error naming it.
    let empty = tmp("empty");
    write_plans(&empty, &[]);
    let err = fold_best_known(&files, &[empty]).unwrap_err().to_string();
    assert!(err.contains("--plans"), "{err}");

    // A `/1` set (no best-known plans) takes the best kept plan of each entry it has one
    // for, and becomes `/2`; the liar's recorded value is again ignored.
    let bare = TimingSet::new("bare", "no best known", vec![TimingEntry::new(h.clone(), vec![0.0; h.horizon])]);
    assert_eq!(bare.schema, "lcv-timing-set/1");
    let bare_path = dir.join("bare.json");
    std::fs::write(&bare_path, bare.to_json()).unwrap();
    // The plans as an older build wrote them (no instance hash): matched by name.
    let legacy = tmp("legacy-plans");
    let mut old = recs[..2].to_vec();
    old.iter_mut().for_each(|r| r.instance_hash = None);
    write_plans(&legacy, &old);
    assert!(!std::fs::read_to_string(legacy.join(harness::PLANS_FILE)).unwrap().contains("instance_hash"));
    let changed = fold_best_known(std::slice::from_ref(&bare_path), &[legacy]).unwrap();
    assert_eq!(changed.len(), 1);
    assert_eq!(changed[0].before, None);
    assert!(changed[0].method.starts_with("good "), "{}", changed[0].method);
    let set = TimingSet::from_json_str(&std::fs::read_to_string(&bare_path).unwrap(), "bare").unwrap();
    assert_eq!(set.schema, "lcv-timing-set/2");
    assert!(set.entries[0].best_known.as_ref().unwrap().value >= better_value);
}
