//! SCP on the joint network problem: the subproblem's linear model against the true
//! network rollout (first order, error shrinking like eps^2) and against the adjoint
//! gradient, on a 2-belt network with a station-stream edge, a recirculation edge and
//! energy and wear costs on; the solver never worse than its start, within the bounds,
//! deterministic. (The one-belt network's subproblems against the single belt's, in all
//! three forms, are in `network_scp_condensed.rs`.)

use std::time::Duration;

use lcv::model::Economics;
use lcv::mpc::speed_space::ProjectionWorkspace;
use lcv::mpc::{Budget, Problem};
use lcv::network::control::{run, CentralMpc, CentralSolver};
use lcv::network::scp::{realise, NetNominal, NetScpSettings, NetScpSolver, NetSubproblem};
use lcv::network::{
    net_rollout, net_value_and_gradient, Edge, Energy, NetBelt, NetGradWorkspace, NetModel, NetProblem, NetWorkspace, Source,
};
use lcv::solvers::scp::lin::{plan_of, Layout, Nominal};
use lcv::solvers::scp::{Form, Subproblem, Trust};

mod net_scp_util;
use net_scp_util::{belt, check_net_scp, one_belt_fed, problem_fed, st, wavy_plan, Feed};

/// The shared problem with this file's forecast.
fn problem(model: &NetModel, t: usize, warm: usize) -> NetProblem {
    problem_fed(model, t, warm, Feed::Steady)
}

/// The shared one-belt pair with this file's forecast.
fn one_belt(costs: bool) -> (NetProblem, Problem) {
    one_belt_fed(costs, Feed::Steady)
}

/// Two belts, three materials (0 and 1 targeted, 2 not): belt 0's discharge goes to belt 1
/// (80 %, 1 step), belt 0's station on material 1 passes half its picks to belt 1 (no
/// delay), belt 1's discharge returns 30 % to belt 0 (2 steps).
fn two_belts(costs: bool) -> NetModel {
    let energy = Energy { kw_idle: 0.4, kw_per_m_s: 1.0, kw_per_m_s2: 3.0 };
    let belts = vec![
        NetBelt {
            name: "a".into(),
            belt: belt(12, vec![st(0, 3, 5, 0.6), st(1, 6, 8, 0.5)]),
            dx_m: 0.5,
            r_initial: 1.3,
            energy: energy.clone(),
        },
        NetBelt { name: "b".into(), belt: belt(10, vec![st(1, 2, 4, 0.7), st(0, 5, 7, 0.3)]), dx_m: 0.5, r_initial: 1.3, energy },
    ];
    let edges = vec![
        Edge { source: Source::Discharge(0), to: 1, fraction: vec![0.8; 3], delay: 1 },
        Edge { source: Source::Station(0, 1), to: 1, fraction: vec![0.5; 3], delay: 0 },
        Edge { source: Source::Discharge(1), to: 0, fraction: vec![0.3; 3], delay: 2 },
    ];
    let econ = Economics { price: vec![0.5, 0.3, 0.0], opportunity_cost: vec![0.2, 0.4, 0.0], tipping_fee: 0.01 };
    let (elec, wear) = if costs { (2.0, 0.8) } else { (0.0, 0.0) };
    NetModel::new(vec!["x".into(), "y".into(), "z".into()], belts, edges, vec![], econ, 1.0, elec, wear, vec![0, 1])
}

/// The subproblem's predicted value at the fixed deviation `d` (the region shrunk to it).
fn predict(sub: &mut NetSubproblem, d: &[f64]) -> f64 {
    sub.set_region(Some(d), 1e-10);
    let r = sub.solve(60.0);
    assert!(r.value.is_finite(), "{:?}", r.conic.status);
    r.value
}

#[test]
fn the_linear_model_is_first_order_exact_and_has_the_adjoint_slope() {
    let model = two_belts(true);
    assert!(model.has_costs());
    let t = 14;
    let nd = t - 1;
    let p = problem(&model, t, 40);
    let plan = wavy_plan(&p);
    let mut nom = NetNominal::new(&p);
    nom.compute(&p, &plan);
    let mut ws = NetWorkspace::new(&model, t);
    let j0 = net_rollout(&model, &p.start, &plan, &p.ext, &mut ws);
    assert_eq!(nom.value, j0, "the nominal pass is the rollout");
    // The adjoint's speed derivatives (independent of the subproblem).
    let mut gw = NetGradWorkspace::new(&model, t);
    let mut g = vec![0.0; p.n_vars()];
    net_value_and_gradient(&model, &p.start, &plan, &p.ext, &mut gw, &mut g);
    let dr = gw.speed_derivatives().to_vec();
    let mut sub = NetSubproblem::new(&p, 1e-10, 200);
    sub.assemble(&p, &nom, 1.0, 0.0);
    // The model at d = 0 is the true value.
    let zero = vec![0.0; 2 * nd];
    let v0 = predict(&mut sub, &zero);
    assert!((v0 - j0).abs() <= 1e-6 * (1.0 + j0.abs()), "model at 0: {v0} vs J {j0}");
    // A direction within the rate limits (changes of at most 0.02 per step).
    let dir: Vec<f64> = (0..2 * nd).map(|k| 0.4 * ((k as f64) * 1.3).cos() + if k < nd { 0.3 } else { -0.2 }).collect();
    let slope: f64 = (0..2).map(|b| (0..nd).map(|l| dr[b * t + l + 1] * dir[b * nd + l]).sum::<f64>()).sum();
    let mut errs = Vec::new();
    let mut proj = ProjectionWorkspace::default();
    let mut trial = vec![0.0; p.n_vars()];
    for eps in [0.04, 0.02, 0.01] {
        let d: Vec<f64> = dir.iter().map(|v| eps * v).collect();
        let pred = predict(&mut sub, &d) - j0;
        realise(&p, &nom, &d, &mut trial, &mut proj);
        let actual = net_rollout(&model, &p.start, &trial, &p.ext, &mut ws) - j0;
        let err = (pred - actual).abs();
        // The model's slope is the adjoint's: pred / eps -> slope, the difference O(eps).
        assert!((pred / eps - slope).abs() <= eps * slope.abs().max(1.0), "eps {eps}: {pred} vs {slope} eps");
        errs.push((eps, err, pred, actual));
    }
    eprintln!("{errs:?}, slope {slope}");
    for w in errs.windows(2) {
        // Halving eps cuts the error about four times (second order), allow 2.5.
        assert!(w[1].1 <= w[0].1 / 2.5 + 1e-9, "errors {errs:?}");
    }
    assert!(errs[2].1 <= 0.05 * errs[2].3.abs(), "first-order agreement {errs:?}");
}

#[test]
fn the_solver_improves_stays_feasible_and_repeats() {
    let model = two_belts(true);
    let t = 14;
    let p = problem(&model, t, 40);
    let start = wavy_plan(&p);
    let mut ws = NetWorkspace::new(&model, t);
    let j0 = net_rollout(&model, &p.start, &start, &p.ext, &mut ws);
    let budget = Budget { max_iterations: 30, max_time: Duration::from_secs(600) };
    for warmup in [false, true] {
        let settings = NetScpSettings { warmup, ..Default::default() };
        check_net_scp(&model, &p, &start, j0, &mut ws, settings, &budget, &format!("warm-up {warmup}"));
    }
    // Bad settings name the field.
    let bad = NetScpSettings { radius_min: 0.0, ..Default::default() };
    match NetScpSolver::new(bad) {
        Err(lcv::Error::Invalid { field, .. }) => assert_eq!(field, "network_scp.radius_min"),
        other => panic!("expected an invalid field, got {:?}", other.err()),
    }
}

#[test]
fn the_centralized_mpc_runs_each_solver_and_defaults_to_lbfgs() {
    let model = two_belts(true);
    let (nb, n) = (model.n_belts(), model.n_materials());
    let steps = 12;
    let ext: Vec<Vec<f64>> =
        (0..nb).map(|b| (0..steps * n).map(|j| if b == 0 { 0.6 + 0.1 * ((j / n) as f64).sin() } else { 0.0 }).collect()).collect();
    let mean: Vec<Vec<f64>> = (0..nb).map(|b| vec![if b == 0 { 0.6 } else { 0.0 }; n]).collect();
    let go = |c: &mut CentralMpc| run(&model, &ext, steps, c);
    let default = go(&mut CentralMpc::new(&model, &mean, 10, 5));
    let lbfgs = go(&mut CentralMpc::with_solver(&model, &mean, 10, 5, CentralSolver::Lbfgs));
    assert_eq!(default.profit.to_bits(), lbfgs.profit.to_bits(), "the default is L-BFGS");
    assert_eq!(default.speeds, lbfgs.speeds);
    for which in [CentralSolver::Speed, CentralSolver::Scp] {
        let a = go(&mut CentralMpc::with_solver(&model, &mean, 10, 5, which));
        let b = go(&mut CentralMpc::with_solver(&model, &mean, 10, 5, which));
        assert!(a.profit.is_finite() && a.balance_error <= 1e-9, "{which:?}");
        assert_eq!(a.profit.to_bits(), b.profit.to_bits(), "{which:?} repeats to the bit");
        for (k, v) in a.speeds.iter().enumerate() {
            let nb = &model.belts[k / steps];
            assert!(*v >= model.speed_m_s(k / steps, nb.belt.r_min) - 1e-12 && *v <= model.speed_m_s(k / steps, nb.belt.r_max) + 1e-12);
        }
    }
    assert_eq!(CentralSolver::parse("scp", "f").unwrap(), CentralSolver::Scp);
    assert_eq!(CentralSolver::Scp.name(), "scp");
    match CentralSolver::parse("newton", "--central-solver") {
        Err(lcv::Error::Invalid { field, .. }) => assert_eq!(field, "--central-solver"),
        other => panic!("expected an invalid field, got {other:?}"),
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_lcv"))
        .args(["network", "--central-solver", "newton", "--out", "/tmp/lcv-network-scp-bad"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--central-solver"));
}

/// Single-belt SCP with operating costs: the subproblem's predicted gain of its step (in a
/// box of radius eps, no proximal term) equals the true change of `Problem::value` to first
/// order, the error shrinking like eps^2 and far below the costs' own change, in the exact
/// forms; the nominal value is the true value with costs.
#[test]
fn single_belt_scp_subproblems_carry_the_operating_costs() {
    let (_, sp) = one_belt(true);
    let (_, plain) = one_belt(false);
    let plan = {
        let t = sp.n_vars();
        (0..t).map(|k| if k == t - 1 { 0.0 } else { 0.03 * (k as f64 * 0.7).sin() }).collect::<Vec<f64>>()
    };
    let mut ws = sp.workspace();
    let j = sp.value(&plan, &mut ws);
    assert!(j < plain.value(&plan, &mut ws), "the costs are charged");
    let lay = Layout::new(&sp);
    let mut nom = Nominal::default();
    nom.compute(&sp, &lay, &sp.speeds(&plan), &mut ws);
    assert!((nom.value - j).abs() <= 1e-12 * (1.0 + j.abs()), "nominal {} vs J {j}", nom.value);
    for form in [Form::FullState, Form::Condensed] {
        let mut errs = Vec::new();
        for eps in [0.04, 0.02, 0.01] {
            let mut sub = Subproblem::new(lay.clone(), form, Trust::Box { weight: 0.0 }, 0, 1e-10, true).with_wear();
            sub.assemble(&sp, &nom, eps, None);
            let r = sub.solve(60.0);
            assert!(r.value.is_finite(), "{form:?}: {:?}", r.conic.status);
            let mut rt = nom.r.clone();
            rt[1..].iter_mut().zip(&r.d).for_each(|(a, d)| *a += d);
            let actual = sp.value(&plan_of(&sp, &rt), &mut ws) - j;
            let pred = r.value - j;
            assert!(actual > 0.0, "{form:?} eps {eps}: the step gains ({actual})");
            let err = (pred - actual).abs();
            // The costs' own change along the step is far above the error: a model without
            // them would miss the true change by about that much.
            let c = sp.costs().unwrap();
            let dcost = c.of_speeds(&sp.speeds(&plan_of(&sp, &rt))) - c.of_speeds(&nom.r);
            assert!(dcost.abs() > 10.0 * err, "{form:?} eps {eps}: cost change {dcost} vs error {err}");
            errs.push((eps, err, pred, actual));
        }
        for w in errs.windows(2) {
            assert!(w[1].1 <= w[0].1 / 2.5 + 1e-12, "{form:?}: errors {errs:?}");
        }
        assert!(errs[2].1 <= 0.05 * errs[2].3, "{form:?}: first-order agreement {errs:?}");
    }
}

#[test]
fn single_belt_scp_solvers_run_with_costs_and_never_lose() {
    let (_, sp) = one_belt(true);
    let start = vec![0.0; sp.n_vars()];
    let mut ws = sp.workspace();
    let j0 = sp.value(&start, &mut ws);
    let budget = Budget { max_iterations: 30, max_time: Duration::from_secs(600) };
    for name in ["scp-qp", "scp-socp", "scp-risk", "scp-qp-speed"] {
        let mut settings = lcv::solvers::Settings::new();
        settings.insert("warmup".into(), serde_json::json!("none"));
        for form in ["delay", "condensed", "full-state"] {
            settings.insert("form".into(), serde_json::json!(form));
            let rep = lcv::solvers::build(name, &settings).unwrap().solve(&sp, &start, &budget);
            assert!(rep.status.is_ok(), "{name} {form}: {:?}", rep.status);
            assert_eq!(rep.value, sp.value(&rep.plan, &mut ws), "{name} {form}: scored with the costs");
            assert!(rep.value > j0, "{name} {form}: {} from {j0}", rep.value);
        }
    }
}

#[test]
fn short_horizons_and_odd_starts_do_not_panic() {
    let model = two_belts(true);
    for t in [1usize, 2] {
        let p = problem(&model, t, 10);
        let mut ws = NetWorkspace::new(&model, t);
        // A start of the wrong length with a NaN: read as holding the speeds where missing.
        let start = vec![f64::NAN, 5.0];
        for warmup in [false, true] {
            let mut s = NetScpSolver::new(NetScpSettings { warmup, ..Default::default() }).unwrap();
            let rep = s.solve(&p, &start, &Budget { max_iterations: 5, max_time: Duration::from_secs(60) });
            assert_eq!(rep.plan.len(), p.n_vars());
            assert!(rep.value.is_finite());
            assert_eq!(rep.value, net_rollout(&model, &p.start, &rep.plan, &p.ext, &mut ws));
            let (lo, hi) = model.bounds(t);
            assert!(rep.plan.iter().zip(lo.iter().zip(&hi)).all(|(u, (l, h))| u >= l && u <= h));
        }
    }
}
