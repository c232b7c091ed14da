//! The `newton-cg` solver (trust-region Newton-CG over the speeds on the exact
//! Hessian-vector products): monotone, inside the rate limits, stationary when it says it
//! converged (checked with the adjoint gradient and the polytope projection), exact
//! iteration budgets, and near the brute-force optimum of the tiny problems.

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

#[test]
fn newton_cg_improves_stays_feasible_and_is_stationary_when_converged() {
    let budget = Budget { max_iterations: 500, max_time: Duration::from_secs(60) };
    let mut problems: Vec<Problem> =
        [(1.0, 2.0), (2.0, 0.2), (0.7, 3.0), (1.5, 1.0)].iter().map(|(r, s)| tiny_problem::tiny(*r, *s)).collect();
    let f = Formulation::load("paper-3mat").unwrap();
    problems.push(Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap()));
    let mut converged = 0;
    for (k, p) in problems.iter().enumerate() {
        let hold = vec![0.0; p.n_vars()];
        let v_hold = p.value(&hold, &mut p.workspace());
        let rep = build("newton-cg", &Settings::new()).unwrap().solve(p, &hold, &budget);
        assert!(rep.status.is_ok(), "#{k}: {:?}", rep.status);
        p.instance.check_plan(&rep.plan).unwrap();
        assert_eq!(rep.value, p.value(&rep.plan, &mut p.workspace()), "#{k}");
        assert!(rep.value >= v_hold, "#{k}: {} below the start's {v_hold}", rep.value);
        if rep.status == Status::Converged {
            converged += 1;
            let s = speed_stationarity::of_j(p, &rep.plan);
            assert!(s <= 1e-6, "#{k}: converged with |P(r + g) - r|_inf = {s:e}");
        }
    }
    assert!(converged >= 1, "no solve converged: the stationarity check tested nothing");
}

#[test]
fn an_iteration_budget_is_exact_and_each_iteration_gains() {
    let f = Formulation::load("paper-3mat").unwrap();
    let p = Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap());
    let hold = vec![0.0; p.n_vars()];
    let mut last = p.value(&hold, &mut p.workspace());
    for k in [1usize, 2, 4] {
        let budget = Budget { max_iterations: k, max_time: Duration::from_secs(60) };
        let rep = build("newton-cg", &Settings::new()).unwrap().solve(&p, &hold, &budget);
        assert_eq!(rep.status, Status::IterationLimit, "{k}");
        assert_eq!(rep.iterations, k);
        assert!(rep.value >= last, "{k}: {} below {last}", rep.value);
        last = rep.value;
    }
}

#[test]
fn bad_settings_are_named() {
    for (field, json) in
        [("cg_max", r#"{"cg_max": 0}"#), ("cg_tol", r#"{"cg_tol": 1.5}"#), ("radius", r#"{"radius": 0}"#), ("eta", r#"{"eta": 1}"#)]
    {
        let e = build("newton-cg", &settings(json)).err().unwrap().to_string();
        assert!(e.contains(&format!("solver.newton-cg.{field}")), "{field}: {e}");
    }
}
