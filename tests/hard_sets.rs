//! The hard instance sets: the shipped files are what the documented draw gives, have the
//! documented ranges, and carry best-known plans no plain local solve beats; the harness
//! measures gaps against best-known values and bounds, with per-profile time limits.

use std::time::Duration;

use lcv::harness::suite::Profile;
use lcv::harness::{Table, OPEN_LOOP_COLUMNS};
use lcv::model::InfeedMode;
use lcv::mpc::{Budget, Problem};
use lcv::paper::hard_sets::{draw_instance, HARD_SET_FILES, HARD_SET_SEED, MAX_HORIZON, SET_SIZE};
use lcv::paper::timing_set::TimingSet;
use lcv::report::summarise_open_loop;
use lcv::solvers::{build, Settings};

fn shipped() -> Vec<(TimingSet, InfeedMode)> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("benchmarks/instances");
    HARD_SET_FILES
        .iter()
        .zip([InfeedMode::Hopper, InfeedMode::Metered])
        .map(|(f, mode)| {
            let p = dir.join(f);
            (TimingSet::from_json_str(&std::fs::read_to_string(&p).unwrap(), &p.display().to_string()).unwrap(), mode)
        })
        .collect()
}

/// The instances of the shipped files are a fresh draw from the documented seed, and a draw
/// is a function of the seed alone.
#[test]
fn the_shipped_instances_are_what_a_fresh_draw_gives() {
    for (set, mode) in shipped() {
        assert_eq!(set.entries.len(), SET_SIZE, "{}", set.name);
        for (j, e) in set.entries.iter().enumerate() {
            let fresh = draw_instance(HARD_SET_SEED, &set.name, mode, j).unwrap();
            assert!(e.instance == fresh, "{} entry {j} differs from a fresh draw", set.name);
            assert!(draw_instance(HARD_SET_SEED + 1, &set.name, mode, j).unwrap() != fresh, "another seed, another instance");
        }
    }
}

/// The documented ranges: 2-4 materials, 40-80 volumes, `r_max` in [2.0, 2.8], `r_min` in
/// [0.3, 0.5] or 0 for every fourth entry, `|u| <= 0.25`, `T = min(ceil(m / r_min), 220)`,
/// one station per material, and a surge: some material's forecast peaks at least 1.8
/// times its median (a x2-x4 surge times a lognormal factor of CV 0.2; noise alone peaks near 1.6).
#[test]
fn the_shipped_instances_have_the_documented_ranges() {
    let mut zero_r_min = 0;
    for (set, mode) in shipped() {
        for (j, e) in set.entries.iter().enumerate() {
            let i = &e.instance;
            let b = &i.model.belt;
            let (n, m) = (i.model.n_materials(), b.volumes);
            let at = format!("{} entry {j}", set.name);
            assert!((2..=4).contains(&n) && (40..=80).contains(&m), "{at}: n {n}, m {m}");
            assert_eq!(b.infeed_mode, mode, "{at}");
            assert!((2.0..=2.8).contains(&b.r_max), "{at}: r_max {}", b.r_max);
            if j % 4 == 3 {
                assert_eq!(b.r_min, 0.0, "{at}");
                zero_r_min += 1;
                assert_eq!(i.horizon, MAX_HORIZON, "{at}");
            } else {
                assert!((0.3..=0.5).contains(&b.r_min), "{at}: r_min {}", b.r_min);
                assert_eq!(i.horizon, ((m as f64 / b.r_min).ceil() as usize).min(MAX_HORIZON), "{at}");
            }
            assert!(b.u_max <= 0.25 && b.u_max >= 0.15 && b.u_min == -b.u_max, "{at}: u {} {}", b.u_min, b.u_max);
            let mut targeted: Vec<usize> = b.stations.iter().map(|s| s.material).collect();
            targeted.sort_unstable();
            assert_eq!(targeted, (0..n).collect::<Vec<_>>(), "{at}: one station per material");
            let surge = (0..n)
                .map(|k| {
                    let mut col: Vec<f64> = i.forecast.iter().map(|row| row[k]).collect();
                    let peak = col.iter().copied().fold(0.0, f64::max);
                    col.sort_by(f64::total_cmp);
                    peak / col[col.len() / 2]
                })
                .fold(0.0, f64::max);
            assert!(surge >= 1.8, "{at}: the strongest forecast peak is only {surge:.2} x its median");
            assert!(i.start.r >= b.r_min && i.start.r <= b.r_max);
            assert!(e.start.iter().all(|u| *u == 0.0), "{at}: the start is the hold plan");
        }
    }
    assert_eq!(zero_r_min, 6);
}

/// Every best-known value is its plan's score (checked on load), at least the hold plan's
/// and at least what a fresh `lbfgs-adjoint` and `spg-speed` solve from the hold plan reach.
#[test]
fn best_known_plans_beat_plain_local_solves() {
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(10) };
    for (set, _) in shipped() {
        for (j, e) in set.entries.into_iter().enumerate() {
            let known = e.best_known.clone().expect("every hard entry has a best-known plan");
            assert!(!known.method.is_empty() && known.seconds > 0.0);
            let p = Problem::new(e.instance);
            let mut ws = p.workspace();
            assert_eq!(p.value(&known.plan, &mut ws), known.value, "{} entry {j}: the plan scores its value", set.name);
            let hold = vec![0.0; p.n_vars()];
            assert!(known.value >= p.value(&hold, &mut ws), "{} entry {j}", set.name);
            for name in ["lbfgs-adjoint", "spg-speed"] {
                let rep = build(name, &Settings::new()).unwrap().solve(&p, &hold, &budget);
                assert!(known.value >= rep.value, "{} entry {j}: {name} reaches {} above best_known {}", set.name, rep.value, known.value);
            }
        }
    }
}

/// One row of a hand-made results table: (instance, solver, value, time, best_known, known_bound).
fn row(job: usize, inst: &str, solver: &str, value: f64, time: f64, known: &str, bound: &str) -> Vec<String> {
    let mut cells: Vec<String> = OPEN_LOOP_COLUMNS.iter().map(|_| String::new()).collect();
    for (k, (name, _)) in OPEN_LOOP_COLUMNS.iter().enumerate() {
        cells[k] = match *name {
            "job" => job.to_string(),
            "instance" => inst.into(),
            "solver" => solver.into(),
            "status" => "converged".into(),
            "value" => value.to_string(),
            "time_s" | "solver_time_s" => time.to_string(),
            "best_known" => known.into(),
            "known_bound" => bound.into(),
            "seed" | "step" | "materials" | "volumes" | "horizon" | "rep" | "iterations" | "evaluations" | "gradient_evaluations" => {
                "1".into()
            }
            _ => String::new(),
        };
    }
    cells
}

/// Gaps worked out by hand: on A the best-known 10 is above both solvers' values (so it is
/// the reference), on B the solver `y` beats the best-known 8 (so `y`'s value is); A's own
/// bound 12 is the certified bound. A profile's time limit makes a slow solve fail.
#[test]
fn the_report_measures_gaps_against_best_known_values_and_bounds() {
    let mut t = Table::new(OPEN_LOOP_COLUMNS);
    for (job, r) in [
        row(0, "A", "x", 9.0, 0.010, "10", "12"),
        row(1, "A", "y", 9.9, 0.500, "10", "12"),
        row(2, "B", "x", 8.0, 0.010, "8", ""),
        row(3, "B", "y", 8.8, 0.010, "8", ""),
    ]
    .into_iter()
    .enumerate()
    {
        assert_eq!(r[0], job.to_string());
        t.insert(r).unwrap();
    }
    let fast = Profile { name: "fast".into(), gap_tol: 0.05, bound_gap_tol: None, time_limit_s: Some(0.02) };
    let any = Profile { name: "any".into(), gap_tol: 0.05, bound_gap_tol: None, time_limit_s: None };
    let ol = summarise_open_loop(&t, &["x".into(), "y".into()], 1.0, 1e-6, vec![fast, any]).unwrap();
    let close = |a: f64, b: f64| (a - b).abs() < 1e-12;
    let (a, b) = (&ol.instances[0], &ol.instances[1]);
    assert!(close(a.best, 10.0) && a.best_known == Some(10.0) && a.bound == Some(12.0));
    assert!(close(b.best, 8.8) && b.best_known == Some(8.0) && b.bound.is_none());
    let c = |p: usize, s: usize| ol.cells[p][s].as_ref().unwrap();
    assert!(close(c(0, 0).gap_best, 0.1) && close(c(0, 0).gap_known.unwrap(), 0.1) && close(c(0, 0).gap_bound.unwrap(), 0.25));
    assert!(close(c(0, 1).gap_best, 0.01) && close(c(0, 1).gap_known.unwrap(), 0.01));
    assert!(close(c(1, 0).gap_best, 0.8 / 8.8) && close(c(1, 0).gap_known.unwrap(), 0.0));
    assert!(close(c(1, 1).gap_best, 0.0) && close(c(1, 1).gap_known.unwrap(), -0.1));
    // Profile `fast` (20 ms): y on A is within 5 % but took 0.5 s.
    assert_eq!(ol.success(0), vec![vec![false, false], vec![false, true]]);
    assert_eq!(ol.success(1), vec![vec![false, true], vec![false, true]]);
    // A table written before the two columns existed loads with them empty: no best-known.
    let mut old = Table::new(OPEN_LOOP_COLUMNS);
    let mut r = row(0, "A", "x", 9.0, 0.01, "", "");
    r.truncate(OPEN_LOOP_COLUMNS.len() - 2);
    old.insert(r).unwrap();
    let ol = summarise_open_loop(&old, &["x".into()], 1.0, 1e-6, vec![]).unwrap();
    assert!(ol.instances[0].best_known.is_none() && ol.cells[0][0].as_ref().unwrap().gap_known.is_none());
}
