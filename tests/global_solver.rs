//! The `global` solver: against brute force on a tiny problem, against each of its own
//! starts solved alone, deterministic for a seed, and anytime under a short budget.

use std::time::Duration;

mod tiny_problem;

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::{Budget, Problem, Status};
use lcv::solvers::global::ramp_plan;
use lcv::solvers::{build, ConstantSpeed, Settings};

fn settings(json: &str) -> Settings {
    serde_json::from_str(json).unwrap()
}

/// The tiny problem of the solver tests with its horizon cut to `t` steps.
fn short(r0: f64, surge: f64, t: usize) -> Problem {
    let mut inst = tiny_problem::tiny(r0, surge).instance;
    inst.horizon = t;
    inst.forecast.truncate(t);
    inst.validate().unwrap();
    Problem::new(inst)
}

/// The best plan of two grids, both feasible plans, so a lower bound on the optimum: every
/// plan whose free changes take one of 5 levels in `[u_min, u_max]` (5^(T-1) plans), and
/// every plan that ramps to one of 21 speeds, then switches to another of them at any step.
fn grid_optimum(p: &Problem) -> f64 {
    let b = &p.instance.model.belt;
    let t = p.n_vars();
    let mut ws = p.workspace();
    let levels = [b.u_min, 0.5 * b.u_min, 0.0, 0.5 * b.u_max, b.u_max];
    let mut plan = vec![0.0; t];
    let mut best = f64::NEG_INFINITY;
    let total = levels.len().pow((t - 1) as u32);
    for code in 0..total {
        let mut c = code;
        for u in plan.iter_mut().take(t - 1) {
            *u = levels[c % levels.len()];
            c /= levels.len();
        }
        best = best.max(p.value(&plan, &mut ws));
    }
    best.max(tiny_problem::two_speed_brute_force(p))
}

#[test]
fn global_reaches_the_grid_optimum_and_beats_each_of_its_starts() {
    let budget = Budget { max_iterations: 300, max_time: Duration::from_secs(60) };
    for (r0, surge) in [(1.0, 2.0), (2.0, 0.2), (0.7, 3.0), (1.5, 1.0)] {
        let p = short(r0, surge, 8);
        let t = p.n_vars();
        let grid = grid_optimum(&p);
        let hold = vec![0.0; t];
        let mut g =
            build("global", &settings(r#"{"inner": "lbfgs-adjoint", "rounds": 40, "constant_starts": 5, "ramp_starts": 3, "seed": 7}"#))
                .unwrap();
        let rep = g.solve(&p, &hold, &budget);
        assert_eq!(rep.status, Status::IterationLimit, "all rounds ran");
        p.instance.check_plan(&rep.plan).unwrap();
        assert_eq!(rep.value, p.value(&rep.plan, &mut p.workspace()));
        assert!(rep.value >= grid - 1e-6 * grid.abs(), "r0={r0} surge={surge}: global {} below the grid optimum {grid}", rep.value);
        // Each start solved alone by the inner solver.
        let b = &p.instance.model.belt;
        let mut starts = vec![hold.clone()];
        for j in 0..5 {
            starts.push(ConstantSpeed::at(b.r_min + (b.r_max - b.r_min) * j as f64 / 4.0).plan(&p));
        }
        for j in 0..3 {
            let mut plan = vec![0.0; t];
            ramp_plan(&p, b.r_min + (b.r_max - b.r_min) * j as f64 / 2.0, &mut plan);
            starts.push(plan);
        }
        for (j, s) in starts.iter().enumerate() {
            let local = build("lbfgs-adjoint", &Settings::new()).unwrap().solve(&p, s, &budget);
            assert!(
                rep.value >= local.value - 1e-12 * local.value.abs(),
                "start {j}: global {} below its local {}",
                rep.value,
                local.value
            );
        }
    }
}

#[test]
fn a_ramp_plan_reaches_its_target_at_the_horizon_end_within_the_rate_limits() {
    let p = short(1.0, 2.0, 8);
    let b = p.instance.model.belt.clone();
    for target in [b.r_min, 1.3, b.r_max] {
        let mut plan = vec![0.0; 8];
        ramp_plan(&p, target, &mut plan);
        p.instance.check_plan(&plan).unwrap();
        let r = p.speeds(&plan);
        // r_k = r0 + (target - r0) k / 7 wherever the rate limits allow it (here |step| <= 0.25).
        let r0 = p.instance.start.r;
        for (k, rk) in r.iter().enumerate() {
            let want = r0 + (target - r0) * k as f64 / 7.0;
            if ((target - r0) / 7.0).abs() <= b.u_max {
                assert!((rk - want).abs() < 1e-12, "target {target}: r_{k} = {rk}, want {want}");
            }
        }
        assert_eq!(plan[7], 0.0, "the last change reaches no step");
        if ((target - r0) / 7.0).abs() <= b.u_max {
            assert!((r[7] - target).abs() < 1e-12, "target {target}: ends at {}", r[7]);
        }
    }
}

fn paper_problem() -> Problem {
    let f = Formulation::load("paper-3mat").unwrap();
    Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap())
}

#[test]
fn global_is_deterministic_for_a_seed_and_search_rounds_only_add() {
    let p = paper_problem();
    let hold = vec![0.0; p.n_vars()];
    let budget = Budget { max_iterations: 60, max_time: Duration::from_secs(600) };
    let run = |json: &str| build("global", &settings(json)).unwrap().solve(&p, &hold, &budget);
    let a = run(r#"{"rounds": 6, "seed": 3}"#);
    let b = run(r#"{"rounds": 6, "seed": 3}"#);
    assert_eq!(a.status, Status::IterationLimit);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&a.plan), bits(&b.plan), "same seed, same plan");
    assert_eq!(a.value.to_bits(), b.value.to_bits());
    assert_eq!(a.evaluations, b.evaluations);
    // The same solver object solving again gives the same plan (no state leaks between solves).
    let mut g = build("global", &settings(r#"{"rounds": 6, "seed": 3}"#)).unwrap();
    let first = g.solve(&p, &hold, &budget);
    let again = g.solve(&p, &hold, &budget);
    assert_eq!(bits(&first.plan), bits(&again.plan));
    assert_eq!(bits(&first.plan), bits(&a.plan));
    // Rounds only accept improvements: more rounds never end lower than none.
    let none = run(r#"{"rounds": 0, "seed": 3}"#);
    assert!(a.value >= none.value, "{} < {}", a.value, none.value);
}

#[test]
fn a_short_time_budget_returns_a_feasible_plan_with_time_limit() {
    let p = paper_problem();
    let hold = vec![0.0; p.n_vars()];
    let v_hold = p.value(&hold, &mut p.workspace());
    for (json, budget_ms) in [(r#"{"rounds": 100000}"#, 5u64), (r#"{"rounds": 100000, "time_ms": 5}"#, 600_000), (r#"{}"#, 0)] {
        let budget = Budget { max_iterations: 200, max_time: Duration::from_millis(budget_ms) };
        let rep = build("global", &settings(json)).unwrap().solve(&p, &hold, &budget);
        assert_eq!(rep.status, Status::TimeLimit, "{json} in {budget_ms} ms");
        p.instance.check_plan(&rep.plan).unwrap();
        assert_eq!(*rep.plan.last().unwrap(), 0.0);
        assert_eq!(rep.value, p.value(&rep.plan, &mut p.workspace()));
        assert!(rep.value >= v_hold, "{json}: {} below the start's {v_hold}", rep.value);
        assert!(rep.wall_time < Duration::from_secs(2), "{json}: {:?} for a 5 ms budget", rep.wall_time);
    }
}

#[test]
fn the_inner_solver_and_its_settings_are_used() {
    let p = short(0.7, 3.0, 8);
    let hold = vec![0.0; 8];
    let budget = Budget { max_iterations: 100, max_time: Duration::from_secs(60) };
    // With `constant` as the inner solver and no starts or rounds, the result is the
    // inner's: the hold plan.
    let rep = build("global", &settings(r#"{"inner": "constant", "constant_starts": 0, "ramp_starts": 0, "rounds": 0}"#))
        .unwrap()
        .solve(&p, &hold, &budget);
    assert_eq!(rep.plan, hold);
    // A constant target as inner settings: every solve gives that plan.
    let rep = build(
        "global",
        &settings(r#"{"inner": "constant", "inner_settings": {"speed_r": 2.0}, "constant_starts": 0, "ramp_starts": 0, "rounds": 3}"#),
    )
    .unwrap()
    .solve(&p, &hold, &budget);
    // The incumbent starts as the start plan itself, so the better of the two comes back.
    let fast = ConstantSpeed::at(2.0).plan(&p);
    let mut ws = p.workspace();
    let want = if p.value(&fast, &mut ws) > p.value(&hold, &mut ws) { fast } else { hold };
    assert_eq!(rep.plan, want);
}

#[test]
fn a_race_resumes_only_the_leader_after_its_first_iterations() {
    let p = paper_problem();
    let t = p.n_vars();
    let hold = vec![0.0; t];
    let iters = 60;
    let budget = Budget { max_iterations: iters, max_time: Duration::from_secs(600) };
    let k = 6;
    let json = format!(r#"{{"constant_starts": 2, "ramp_starts": 0, "rounds": 0, "race_iterations": {k}}}"#);
    let rep = build("global", &settings(&json)).unwrap().solve(&p, &hold, &budget);
    // The same race run by hand: each start (the hold plan, r_min, r_max) for `k`
    // iterations of `pqn-speed`, then the best of them resumed from its plan with the rest.
    let b = &p.instance.model.belt;
    let starts = [hold.clone(), ConstantSpeed::at(b.r_min).plan(&p), ConstantSpeed::at(b.r_max).plan(&p)];
    let mut inner = build("pqn-speed", &Settings::new()).unwrap();
    let short_budget = Budget { max_iterations: k, ..budget };
    let laps: Vec<_> = starts.iter().map(|s| inner.solve(&p, s, &short_budget)).collect();
    let mut iterations: usize = laps.iter().map(|l| l.iterations).sum();
    assert!(laps.iter().all(|l| l.iterations <= k));
    let lead = laps.iter().max_by(|a, b| a.value.total_cmp(&b.value)).unwrap();
    assert_eq!(lead.status, Status::IterationLimit, "the leader is unfinished after {k} iterations");
    let rest = inner.solve(&p, &lead.plan, &Budget { max_iterations: iters - k, ..budget });
    iterations += rest.iterations;
    let best = laps.iter().map(|l| l.value).fold(rest.value, f64::max);
    assert_eq!(rep.value.to_bits(), best.to_bits(), "race {} against the hand-run {best}", rep.value);
    assert_eq!(rep.iterations, iterations);
    assert!(rest.value > lead.value, "resuming the leader pays: {} after {}", rest.value, lead.value);
    // Without the race every start runs to the end, in more iterations.
    let full = build("global", &settings(r#"{"constant_starts": 2, "ramp_starts": 0, "rounds": 0}"#)).unwrap().solve(&p, &hold, &budget);
    assert!(full.iterations > rep.iterations, "{} against {}", full.iterations, rep.iterations);
}
