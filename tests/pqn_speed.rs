//! The `pqn-speed` solver (projected L-BFGS over the speeds): near the brute-force optimum
//! of the tiny problems, inside the rate limits, stationary when it says it converged
//! (checked with the adjoint gradient and the polytope projection), exact iteration
//! budgets, and deterministic.

use std::time::Duration;

mod speed_stationarity;
mod tiny_problem;

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::{Budget, Problem, Status};
use lcv::solvers::{build, Settings};

fn settings(json: &str) -> Settings {
    serde_json::from_str(json).unwrap()
}

/// `solver` with five extra starts reaches the brute-force optimum of the four tiny problems.
fn assert_reaches_the_brute_force_optimum(solver: &str) {
    let budget = Budget { max_iterations: 500, max_time: Duration::from_secs(60) };
    for (r0, surge) in [(1.0, 2.0), (2.0, 0.2), (0.7, 3.0), (1.5, 1.0)] {
        let p = tiny_problem::tiny(r0, surge);
        let best = tiny_problem::two_speed_brute_force(&p);
        let rep = build(solver, &settings(r#"{"starts": 5}"#)).unwrap().solve(&p, &[0.0; 12], &budget);
        assert!(rep.status.is_ok(), "{solver}: {:?}", rep.status);
        assert!(rep.value >= best - 1e-6 * best.abs(), "{solver}, r0={r0}, surge={surge}: {} below the grid optimum {best}", rep.value);
    }
}

#[test]
fn reaches_the_brute_force_optimum_of_the_tiny_problems() {
    assert_reaches_the_brute_force_optimum("pqn-speed");
}

#[test]
fn improves_stays_feasible_and_is_stationary_when_converged() {
    let budget = Budget { max_iterations: 500, max_time: Duration::from_secs(60) };
    let mut problems: Vec<Problem> =
        [(1.0, 2.0), (2.0, 0.2), (0.7, 3.0), (1.5, 1.0)].iter().map(|(r, s)| tiny_problem::tiny(*r, *s)).collect();
    let f = Formulation::load("paper-3mat").unwrap();
    problems.push(Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap()));
    let mut converged = 0;
    // No stall test, so a solve ends on the first-order test (or the budget).
    let s = settings(r#"{"stall_window": 0, "tol": 1e-6}"#);
    for (k, p) in problems.iter().enumerate() {
        let hold = vec![0.0; p.n_vars()];
        let v_hold = p.value(&hold, &mut p.workspace());
        let rep = build("pqn-speed", &s).unwrap().solve(p, &hold, &budget);
        assert!(rep.status.is_ok(), "#{k}: {:?}", rep.status);
        p.instance.check_plan(&rep.plan).unwrap();
        assert_eq!(rep.value, p.value(&rep.plan, &mut p.workspace()), "#{k}");
        assert!(rep.value >= v_hold, "#{k}: {} below the start's {v_hold}", rep.value);
        if rep.status == Status::Converged {
            converged += 1;
            let st = speed_stationarity::of_j(p, &rep.plan);
            assert!(st <= 1e-6, "#{k}: converged with |P(r + g) - r|_inf = {st:e}");
        }
    }
    assert!(converged >= 1, "no solve converged: the stationarity check tested nothing");
}

#[test]
fn an_iteration_budget_is_exact_and_the_solve_is_deterministic() {
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap());
    let hold = vec![0.0; p.n_vars()];
    let mut last = p.value(&hold, &mut p.workspace());
    let mut solver = build("pqn-speed", &Settings::new()).unwrap();
    for k in [1usize, 2, 4, 8] {
        let budget = Budget { max_iterations: k, max_time: Duration::from_secs(60) };
        let rep = solver.solve(&p, &hold, &budget);
        assert_eq!(rep.status, Status::IterationLimit, "{k}");
        assert_eq!(rep.iterations, k);
        assert!(rep.value >= last, "{k}: {} below {last}", rep.value);
        last = rep.value;
        // A fresh solver and the reused one (its buffers kept) give the same plan, bit for bit.
        let again = build("pqn-speed", &Settings::new()).unwrap().solve(&p, &hold, &budget);
        assert_eq!(again.plan, rep.plan, "{k}");
    }
}

#[test]
fn the_proximal_term_holds_the_plan_near_its_start() {
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap());
    let hold = vec![0.0; p.n_vars()];
    let budget = Budget { max_iterations: 500, max_time: Duration::from_secs(60) };
    let solve = |json: &str| build("pqn-speed", &settings(json)).unwrap().solve(&p, &hold, &budget);
    // Off, it is the plain solver to the bit.
    assert_eq!(solve(r#"{"proximal": 0.0}"#).plan, solve("{}").plan);
    // Converged, the plan is stationary for `J - (rho / 2) |r - r_start|^2`, not for `J`.
    let mut problems: Vec<Problem> =
        [(1.0, 2.0), (2.0, 0.2), (0.7, 3.0), (1.5, 1.0)].iter().map(|(r, s)| tiny_problem::tiny(*r, *s)).collect();
    problems.push(p.clone());
    let (mut converged, mut pulled) = (0, 0);
    for (k, q) in problems.iter().enumerate() {
        let start = vec![0.0; q.n_vars()];
        for rho in [0.05, 0.5] {
            let s = settings(&format!(r#"{{"proximal": {rho}, "stall_window": 0, "tol": 1e-6}}"#));
            let rep = build("pqn-speed", &s).unwrap().solve(q, &start, &budget);
            assert_eq!(rep.value, q.value(&rep.plan, &mut q.workspace()), "#{k}: the report gives the plan's J");
            if rep.status == Status::Converged {
                converged += 1;
                let st = speed_stationarity::stationarity(q, &rep.plan, &start, rho);
                assert!(st <= 1e-6, "#{k}, rho {rho}: |P(r + g - rho (r - a)) - r|_inf = {st:e}");
                pulled += usize::from(speed_stationarity::of_j(q, &rep.plan) > 1e-4);
            }
        }
    }
    assert!(converged >= 2 && pulled >= 1, "{converged} converged, {pulled} away from J's stationary points");
    let rep = solve(r#"{"proximal": 0.05}"#);
    // The heavier the term, the nearer the start: at 1e6 the plan barely moves.
    let moved = |u: &[f64]| u.iter().map(|x| x.abs()).fold(0.0f64, f64::max);
    let free = solve(r#"{"stall_window": 0, "tol": 1e-6}"#);
    assert!(moved(&rep.plan) < moved(&free.plan), "{} against {}", moved(&rep.plan), moved(&free.plan));
    assert!(moved(&solve(r#"{"proximal": 1e6}"#).plan) < 1e-5);
}

#[test]
fn bad_settings_are_named() {
    for (field, json) in [
        ("inner", r#"{"inner": 5000}"#),
        ("stall_tol", r#"{"stall_tol": -1}"#),
        ("memory", r#"{"memory": 101}"#),
        ("proximal", r#"{"proximal": -0.1}"#),
    ] {
        let e = build("pqn-speed", &settings(json)).err().unwrap().to_string();
        assert!(e.contains(&format!("solver.pqn-speed.{field}")), "{field}: {e}");
    }
}

#[test]
fn pqn_smooth_reaches_the_brute_force_optimum_and_is_true_stationary_after_its_polish() {
    assert_reaches_the_brute_force_optimum("pqn-smooth");
    let budget = Budget { max_iterations: 500, max_time: Duration::from_secs(60) };
    // The polish runs on the true J: when it converges, the plan is stationary there.
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap());
    let hold = vec![0.0; p.n_vars()];
    let rep = build("pqn-smooth", &settings(r#"{"stall_window": 0, "tol": 1e-6}"#)).unwrap().solve(&p, &hold, &budget);
    p.instance.check_plan(&rep.plan).unwrap();
    assert_eq!(rep.value, p.value(&rep.plan, &mut p.workspace()));
    if rep.status == Status::Converged {
        let st = speed_stationarity::of_j(&p, &rep.plan);
        assert!(st <= 1e-6, "converged with |P(r + g) - r|_inf = {st:e}");
    }
}

/// Warm timing entry 18 (`benchmarks/instances/paper-3mat-warm.json`): its start plan sits at
/// a kink of J where `pqn-speed`'s first line search finds no gain (0.29 % below the
/// best-known value); the smooth reading leads `pqn-smooth` off it.
#[test]
fn pqn_smooth_leaves_a_kink_where_pqn_speed_stops() {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/benchmarks/instances/paper-3mat-warm.json")).unwrap();
    let set = lcv::paper::timing_set::TimingSet::from_json_str(&text, "warm").unwrap();
    let e = &set.entries[18];
    let p = Problem::new(e.instance.clone());
    let best = e.best_known.as_ref().unwrap().value;
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(60) };
    let plain = build("pqn-speed", &Settings::new()).unwrap().solve(&p, &e.start, &budget);
    let smooth = build("pqn-smooth", &Settings::new()).unwrap().solve(&p, &e.start, &budget);
    let gap = |v: f64| (best - v) / best.abs();
    assert!(plain.iterations <= 2 && gap(plain.value) > 2e-3, "pqn-speed: {} iterations, gap {:e}", plain.iterations, gap(plain.value));
    assert!(gap(smooth.value) < 1e-3, "pqn-smooth: gap {:e}", gap(smooth.value));
    // Without the polish the plan is the smooth phase's, which is also within 0.1 % here.
    let unpolished = build("pqn-smooth", &settings(r#"{"polish": false}"#)).unwrap().solve(&p, &e.start, &budget);
    assert!(gap(unpolished.value) < 1e-3, "unpolished: gap {:e}", gap(unpolished.value));
    // `smooth = 0` with pqn-speed's stall test, face step and scaling is pqn-speed itself,
    // to the bit.
    let off = build("pqn-smooth", &settings(r#"{"smooth": 0, "stall_tol": 1e-5, "gram_face": false, "scaling": "gradient"}"#))
        .unwrap()
        .solve(&p, &e.start, &budget);
    assert_eq!(off.plan, plain.plan);
}

#[test]
fn pqn_smooth_bad_settings_are_named() {
    for (field, json) in [("smooth", r#"{"smooth": -0.1}"#), ("smooth_load", r#"{"smooth_load": 0}"#), ("memory", r#"{"memory": 0}"#)] {
        let e = build("pqn-smooth", &settings(json)).err().unwrap().to_string();
        assert!(e.contains(&format!("solver.pqn-smooth.{field}")), "{field}: {e}");
    }
    // A scaling that does not exist is named with the two that do.
    let e = build("pqn-smooth", &settings(r#"{"scaling": "diagonal"}"#)).err().unwrap().to_string();
    assert!(e.contains("solver.pqn-smooth") && e.contains("diagonal") && e.contains("gradient") && e.contains("step"), "{e}");
}
