//! Solvers on tiny instances against brute force, and their plans inside the bounds.

use std::time::Duration;

mod tiny_problem;

use tiny_problem::tiny;

use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::model::Station;
use lcv::mpc::{Budget, Problem};
use lcv::solvers::{build, Settings, SOLVERS};

/// Settings asking for `k` extra constant-speed starts (the landscape is multimodal).
fn starts(k: u64) -> Settings {
    let mut s = Settings::new();
    s.insert("starts".into(), serde_json::json!(k));
    s
}

#[test]
fn optimisers_reach_the_brute_force_optimum() {
    let budget = Budget { max_iterations: 500, max_time: Duration::from_secs(10) };
    for (r0, surge) in [(1.0, 2.0), (2.0, 0.2), (0.7, 3.0), (1.5, 1.0)] {
        let p = tiny(r0, surge);
        let best = tiny_problem::two_speed_brute_force(&p);
        let hold = p.value(&[0.0; 12], &mut p.workspace());
        assert!(best > hold + 1e-3, "the instance must reward acting ({best} vs hold {hold})");
        for name in ["bfgs-fd", "bfgs-adjoint", "lbfgs-adjoint", "panoc", "lbfgsb", "spg-speed"] {
            let mut s = build(name, &starts(5)).unwrap();
            let rep = s.solve(&p, &[0.0; 12], &budget);
            assert!(rep.status.is_ok(), "{name}: {:?}", rep.status);
            // PANOC (box only, no clamp normalisation) stalls in the flat regions the speed
            // clamp creates; measured 0.5 % short on one case, so it gets 1 %.
            let tol = if name == "panoc" { 1e-2 } else { 1e-6 };
            assert!(rep.value >= best - tol * best.abs(), "{name} at r0={r0}, surge={surge}: {} below the grid optimum {best}", rep.value);
        }
    }
}

#[test]
fn every_solver_stays_inside_the_bounds() {
    let budget = Budget { max_iterations: 5, max_time: Duration::from_secs(3600) };
    for (name, at, speed) in [("paper-2mat", 200, 0.12), ("paper-3mat", 500, 0.48), ("paper-4mat", 90, 0.3)] {
        let f = Formulation::load(name).unwrap();
        let p = Problem::new(snapshot(&f, at, speed, 11, Forecast::Mean).unwrap());
        let b = &p.instance.model.belt;
        // A wild start outside the bounds must be projected, never returned as is.
        let start: Vec<f64> = (0..p.n_vars()).map(|k| if k % 3 == 0 { 5.0 } else { -5.0 }).collect();
        // `external` needs a command; `bnb` solves several paper-scale LPs (tests/certify.rs).
        for (solver, _) in SOLVERS.iter().filter(|(n, _)| !matches!(*n, "external" | "bnb")) {
            let mut s = build(solver, &Settings::new()).unwrap();
            let rep = s.solve(&p, &start, &budget);
            assert_eq!(rep.plan.len(), p.n_vars(), "{solver}");
            for (k, u) in rep.plan.iter().enumerate() {
                assert!(u.is_finite() && *u >= b.u_min && *u <= b.u_max, "{solver}: u[{k}] = {u} outside [{}, {}]", b.u_min, b.u_max);
            }
            assert_eq!(*rep.plan.last().unwrap(), 0.0, "{solver}");
            let v = p.value(&rep.plan, &mut p.workspace());
            assert!((v - rep.value).abs() <= 1e-12 * v.abs().max(1.0), "{solver}: reported {} but scores {v}", rep.value);
        }
    }
}

#[test]
fn unknown_solver_and_bad_settings_are_named() {
    let e = build("nope", &Settings::new()).err().unwrap().to_string();
    assert!(e.contains("solver") && e.contains("nope"), "{e}");
    let mut s = Settings::new();
    s.insert("armijo".into(), serde_json::json!(1));
    let e = build("lbfgs-adjoint", &s).err().unwrap().to_string();
    assert!(e.contains("lbfgs-adjoint") && e.contains("armijo"), "{e}");
}

#[test]
fn stall_test_stops_a_solve_that_gains_too_little() {
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap());
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(10) };
    let hold = vec![0.0; p.n_vars()];
    let solve = |json: &str| {
        let settings: Settings = serde_json::from_str(json).unwrap();
        build("lbfgs-adjoint", &settings).unwrap().solve(&p, &hold, &budget)
    };
    // Window 1 with a tolerance no gain can meet: the test fires at the second iteration.
    let stalled = solve(r#"{"stall_window": 1, "stall_tol": 1e9}"#);
    assert_eq!(stalled.iterations, 2);
    assert_eq!(stalled.status, lcv::mpc::Status::Stalled);
    // Off, the same solve runs on and ends with at least as good a plan.
    let free = solve(r#"{"stall_window": 0}"#);
    assert!(free.iterations > 2, "{} iterations", free.iterations);
    assert!(free.value >= stalled.value - 1e-12, "{} vs {}", free.value, stalled.value);
}

/// `lbfgsb` (the external L-BFGS-B): a zero time budget ends at the start plan with
/// `TimeLimit`; an iteration budget of 1 returns a plan at least as good as the start,
/// inside the bounds; bad settings are named.
#[test]
fn lbfgsb_budgets_and_settings() {
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap());
    let hold = vec![0.0; p.n_vars()];
    let v_hold = p.value(&hold, &mut p.workspace());
    let mut s = build("lbfgsb", &Settings::new()).unwrap();
    let none = s.solve(&p, &hold, &Budget { max_iterations: 200, max_time: Duration::ZERO });
    assert_eq!(none.status, lcv::mpc::Status::TimeLimit);
    assert_eq!(none.value, v_hold);
    let one = s.solve(&p, &hold, &Budget { max_iterations: 1, max_time: Duration::from_secs(10) });
    assert!(one.status.is_ok(), "{:?}", one.status);
    assert!(one.value >= v_hold, "{} < hold {v_hold}", one.value);
    let full = s.solve(&p, &hold, &Budget { max_iterations: 200, max_time: Duration::from_secs(10) });
    assert!(full.value > one.value, "200 iterations {} vs 1 iteration {}", full.value, one.value);
    let mut bad = Settings::new();
    bad.insert("memory".into(), serde_json::json!(0));
    let e = build("lbfgsb", &bad).err().unwrap().to_string();
    assert!(e.contains("lbfgsb.memory"), "{e}");
}

/// Seeding (`seed`): from the hold plan `auto` starts the iterations at the best plan of the
/// coarse constant-speed search (recomputed here with `maximise_1d` and the same grid),
/// from any other start it keeps the start; `always` seeds that one too; `never` never.
/// With no iterations allowed, the returned plan is the start the iterations would take.
#[test]
fn seeding_starts_from_the_best_constant_speed_when_it_is_worth_more() {
    use lcv::solvers::quasi_newton::{SEED_GRID, SEED_REFINE};
    use lcv::solvers::{maximise_1d, ConstantSpeed};
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 600, 0.15, 2, Forecast::Mean).unwrap());
    let mut ws = p.workspace();
    let b = &p.instance.model.belt;
    let (r, v_seed, _) =
        maximise_1d(b.r_min, b.r_max, SEED_GRID, SEED_REFINE, |r| p.value(&ConstantSpeed::at(r).plan(&p), &mut p.workspace()));
    let hold = vec![0.0; p.n_vars()];
    let v_hold = p.value(&hold, &mut ws);
    assert!(v_seed > v_hold * 1.01, "the instance must reward the seed: {v_seed} vs hold {v_hold}");
    let mut nudged = hold.clone();
    nudged[0] = 1e-3;
    let v_nudged = p.value(&nudged, &mut ws);
    let none = Budget { max_iterations: 0, max_time: Duration::from_secs(10) };
    let solve = |seed: &str, start: &[f64]| {
        let settings: Settings = serde_json::from_str(&format!(r#"{{"seed": "{seed}"}}"#)).unwrap();
        build("lbfgs-adjoint", &settings).unwrap().solve(&p, start, &none)
    };
    let auto = solve("auto", &hold);
    assert!((auto.value - v_seed).abs() <= 1e-12 * v_seed.abs(), "auto from hold: {} vs seed {v_seed}", auto.value);
    assert!((p.speeds(&auto.plan).last().unwrap() - r).abs() <= 1e-9, "the seed plan ramps to the searched speed {r}");
    assert_eq!(solve("never", &hold).value, v_hold);
    assert_eq!(solve("auto", &nudged).value, v_nudged);
    assert!((solve("always", &nudged).value - v_seed.max(v_nudged)).abs() <= 1e-12 * v_seed.abs());
    // `bfgs-fd` is the paper's method: it never seeds unless asked.
    assert_eq!(build("bfgs-fd", &Settings::new()).unwrap().solve(&p, &hold, &none).value, v_hold);
    let e = build("lbfgs-adjoint", &serde_json::from_str(r#"{"seed": "sometimes"}"#).unwrap()).err().unwrap().to_string();
    assert!(e.contains("lbfgs-adjoint") && e.contains("sometimes") && e.contains("always"), "{e}");
}

/// One solver object on two problems of the same sizes (materials, volumes, horizon) but
/// other stations: a fourth station, and other capacities and prices. Each solve must be
/// scored on its own problem: the reported value equals a fresh rollout of the returned
/// plan, and the second solve matches that of a new solver object.
#[test]
fn a_solver_reused_on_a_problem_with_other_stations_scores_it_on_its_own() {
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 300, f.initial_speed_m_s(), 2, Forecast::Mean).unwrap());
    let mut p2 = p.clone();
    let m = &mut p2.instance.model;
    let extra = Station { name: "extra".into(), material: 1, first: 30, end: 34, capacity: 0.5 * m.belt.stations[1].capacity };
    m.belt.stations.push(extra);
    m.belt.stations[0].capacity *= 0.5;
    m.economics.price[2] *= 2.0;
    let budget = Budget { max_iterations: 30, max_time: Duration::from_secs(10) };
    // Every registered solver but the relaxation (seconds per solve at this size).
    // `external` needs a command (tests/external_solver.rs).
    for name in SOLVERS.iter().map(|(n, _)| *n).filter(|n| !matches!(*n, "relaxation" | "external" | "bnb")) {
        let mut s = build(name, &Settings::new()).unwrap();
        let start = vec![0.0; p.n_vars()];
        let r1 = s.solve(&p, &start, &budget);
        let r2 = s.solve(&p2, &start, &budget);
        let fresh = build(name, &Settings::new()).unwrap().solve(&p2, &start, &budget);
        for (r, q) in [(&r1, &p), (&r2, &p2)] {
            let v = q.value(&r.plan, &mut q.workspace());
            assert!((r.value - v).abs() <= 1e-9 * v.abs().max(1.0), "{name}: reported {} vs rollout {v}", r.value);
        }
        assert_eq!(r2.plan, fresh.plan, "{name}: the reused solver solved p2 as a new one does");
    }
}
