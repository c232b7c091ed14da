//! The network SCP subproblem in condensed form (`NetForm::Condensed`) against independent
//! routes: a one-belt network against the single belt's subproblem in each form
//! (full state, condensed, delay: the same predicted value and step), and on two-belt networks (a recirculation edge and a
//! station-stream edge; a line with materials passing through belts that do not pick
//! them, a discharge that feeds nothing) against the full-state form (the same optimum:
//! they maximise the same linearised value); the delay form's model at `d = 0` is the
//! true value. The solver with the condensed or the delay form never loses, stays
//! feasible and repeats.

use std::time::Duration;

use lcv::model::{Economics, Station};
use lcv::mpc::{Budget, Problem};
use lcv::network::scp::{NetForm, NetNominal, NetScpSettings, NetScpSolver, NetSubproblem, E_FACTOR};
use lcv::network::{net_rollout, Edge, Energy, NetBelt, NetModel, NetProblem, NetWorkspace, Source};
use lcv::solvers::scp::lin::{Layout, Nominal};
use lcv::solvers::scp::{Form, Subproblem, Trust};

mod net_scp_util;
use net_scp_util::{belt, check_net_scp, one_belt_fed, problem_fed, st, wavy_plan, Feed};

/// The shared problem with this file's forecast.
fn problem(model: &NetModel, t: usize, warm: usize) -> NetProblem {
    problem_fed(model, t, warm, Feed::Varying)
}

/// The shared one-belt pair with this file's forecast.
fn one_belt(costs: bool) -> (NetProblem, Problem) {
    one_belt_fed(costs, Feed::Varying)
}

fn energy(costs: bool) -> Energy {
    if costs {
        Energy { kw_idle: 0.4, kw_per_m_s: 1.0, kw_per_m_s2: 3.0 }
    } else {
        Energy { kw_idle: 0.0, kw_per_m_s: 0.0, kw_per_m_s2: 0.0 }
    }
}

fn net(belts: Vec<(usize, Vec<Station>)>, edges: Vec<Edge>, costs: bool) -> NetModel {
    let order = (0..belts.len()).collect();
    let belts = belts
        .into_iter()
        .enumerate()
        .map(|(k, (m, s))| NetBelt { name: format!("b{k}"), belt: belt(m, s), dx_m: 0.5, r_initial: 1.3, energy: energy(costs) })
        .collect();
    let econ = Economics { price: vec![0.5, 0.3, 0.4], opportunity_cost: vec![0.2, 0.4, 0.1], tipping_fee: 0.01 };
    let (elec, wear) = if costs { (2.0, 0.8) } else { (0.0, 0.0) };
    NetModel::new(vec!["x".into(), "y".into(), "z".into()], belts, edges, vec![], econ, 1.0, elec, wear, order)
}

/// Two belts (materials 0 and 1 targeted on both, 2 on none): belt 0's discharge goes to
/// belt 1 (80 %, 1 step), belt 0's station on material 1 passes half its picks to belt 1
/// (no delay), belt 1's discharge returns 30 % to belt 0 (2 steps).
fn recirculating(costs: bool) -> NetModel {
    net(
        vec![(12, vec![st(0, 3, 5, 0.6), st(1, 6, 8, 0.5)]), (10, vec![st(1, 2, 4, 0.7), st(0, 5, 7, 0.3)])],
        vec![
            Edge { source: Source::Discharge(0), to: 1, fraction: vec![0.8; 3], delay: 1 },
            Edge { source: Source::Station(0, 1), to: 1, fraction: vec![0.5; 3], delay: 0 },
            Edge { source: Source::Discharge(1), to: 0, fraction: vec![0.3; 3], delay: 2 },
        ],
        costs,
    )
}

/// A line of two belts: belt 0 picks materials 0 and 2 (1 passes through it), belt 1 picks
/// 0 and 1 (2 passes through it) and its discharge feeds nothing; belt 0's discharge goes
/// to belt 1 (90 %, 1 step) and its station on material 2 passes 40 % of its picks on
/// (1 step).
fn line(costs: bool) -> NetModel {
    net(
        vec![(12, vec![st(0, 2, 4, 0.5), st(2, 5, 7, 0.3)]), (11, vec![st(1, 3, 5, 0.6), st(0, 6, 8, 0.4)])],
        vec![
            Edge { source: Source::Discharge(0), to: 1, fraction: vec![0.9; 3], delay: 1 },
            Edge { source: Source::Station(0, 1), to: 1, fraction: vec![0.4; 3], delay: 1 },
        ],
        costs,
    )
}

#[test]
fn condensed_and_full_state_have_the_same_optimum() {
    for (name, build) in [("recirculating", recirculating as fn(bool) -> NetModel), ("line", line)] {
        for costs in [false, true] {
            let model = build(costs);
            assert_eq!(model.has_costs(), costs);
            let t = 16;
            let p = problem(&model, t, 40);
            let plan = wavy_plan(&p);
            let mut nom = NetNominal::new(&p);
            nom.compute(&p, &plan);
            let j = nom.value;
            let mut full = NetSubproblem::with_form(&p, NetForm::FullState, 1e-10, 200);
            let mut cond = NetSubproblem::with_form(&p, NetForm::Condensed, 1e-10, 200);
            assert_eq!(cond.form(), NetForm::Condensed);
            // The delay form approximates the dependence on earlier speeds, but at d = 0 it
            // is the true network trajectory too.
            let mut delay = NetSubproblem::with_form(&p, NetForm::Delay, 1e-10, 200);
            delay.assemble(&p, &nom, 1e-9, 0.0);
            delay.set_region(None, 1e-9);
            let v0 = delay.solve(60.0).value;
            assert!((v0 - j).abs() <= 1e-6 * (1.0 + j.abs()), "{name} costs {costs}: delay at 0 {v0} vs J {j}");
            for (radius, weight) in [(1e-9, 0.0), (0.05, 0.0), (0.2, 0.5), (1.0, 2.0)] {
                full.assemble(&p, &nom, radius, weight);
                cond.assemble(&p, &nom, radius, weight);
                full.set_region(None, radius);
                cond.set_region(None, radius);
                let a = full.solve(60.0);
                let b = cond.solve(60.0);
                assert!(a.value.is_finite() && b.value.is_finite(), "{name}: {:?} {:?}", a.conic.status, b.conic.status);
                if radius < 1e-6 {
                    // d = 0: the model is the true network trajectory.
                    assert!((b.value - j).abs() <= 1e-6 * (1.0 + j.abs()), "{name} costs {costs}: condensed at 0 {} vs J {j}", b.value);
                } else {
                    assert!(a.value > j + 1e-6, "{name}: the region {radius} holds a better model point");
                }
                assert!(
                    (a.value - b.value).abs() <= 1e-6 * (1.0 + j.abs()),
                    "{name} costs {costs} radius {radius}: full state {} vs condensed {}",
                    a.value,
                    b.value
                );
                if weight > 0.0 {
                    // A positive proximal weight makes the optimal deviation unique.
                    for (x, y) in a.d.iter().zip(&b.d) {
                        assert!((x - y).abs() <= 1e-4, "{name} costs {costs} radius {radius}: d {x} vs {y}");
                    }
                }
            }
            let (fv, _, _) = full.size();
            let (cv, _, _) = cond.size();
            assert!(cv < fv, "{name}: condensed {cv} columns, full state {fv}");
        }
    }
}

#[test]
fn a_one_belt_network_has_the_single_belt_subproblems() {
    for costs in [false, true] {
        let (np, sp) = one_belt(costs);
        let t = np.horizon;
        let plan = wavy_plan(&np);
        let mut ws = sp.workspace();
        let j = sp.value(&plan, &mut ws);
        let lay = Layout::new(&sp);
        let mut snom = Nominal::default();
        snom.compute(&sp, &lay, &sp.speeds(&plan), &mut ws);
        let mut nom = NetNominal::new(&np);
        nom.compute(&np, &plan);
        let mut nws = NetWorkspace::new(&np.model, t);
        let jn = net_rollout(&np.model, &np.start, &plan, &np.ext, &mut nws);
        if costs {
            // The costs are summed in another order.
            assert!((jn - j).abs() <= 1e-12 * j.abs(), "the one-belt network is the belt: {jn} vs {j}");
        } else {
            assert_eq!(jn, j, "the one-belt network is the belt");
        }
        for (form, net_form) in
            [(Form::FullState, NetForm::FullState), (Form::Condensed, NetForm::Condensed), (Form::Delay, NetForm::Delay)]
        {
            let mut net = NetSubproblem::with_form(&np, net_form, 1e-9, 200);
            for (radius, weight) in [(0.05, 0.0), (0.2, 0.5), (1.0, 2.0)] {
                let mut single = Subproblem::new(lay.clone(), form, Trust::Box { weight }, 0, 1e-9, true);
                if form == Form::Delay {
                    single.e_factor = E_FACTOR;
                }
                if costs {
                    single = single.with_wear();
                }
                single.assemble(&sp, &snom, radius, None);
                let a = single.solve(60.0);
                net.assemble(&np, &nom, radius, weight);
                net.set_region(None, radius);
                let b = net.solve(60.0);
                assert!(a.value.is_finite() && b.value.is_finite());
                assert!(a.value > j, "the region {radius} holds a better model point");
                assert!(
                    (a.value - b.value).abs() <= 1e-6 * (1.0 + j.abs()),
                    "{form:?} costs {costs}, radius {radius}: single {} vs network {}",
                    a.value,
                    b.value
                );
                if weight > 0.0 {
                    // A positive proximal weight makes the optimal deviation unique.
                    for (x, y) in a.d.iter().zip(&b.d) {
                        assert!((x - y).abs() <= 1e-4, "{form:?} costs {costs}, radius {radius}: d {x} vs {y}");
                    }
                }
            }
        }
    }
}

#[test]
fn the_condensed_solver_improves_stays_feasible_and_repeats() {
    for build in [recirculating as fn(bool) -> NetModel, line] {
        let model = build(true);
        let t = 14;
        let p = problem(&model, t, 40);
        let start = wavy_plan(&p);
        let mut ws = NetWorkspace::new(&model, t);
        let j0 = net_rollout(&model, &p.start, &start, &p.ext, &mut ws);
        let budget = Budget { max_iterations: 30, max_time: Duration::from_secs(600) };
        for (warmup, form) in [(false, NetForm::Condensed), (true, NetForm::Condensed), (false, NetForm::Delay), (true, NetForm::Delay)] {
            let settings = NetScpSettings { warmup, form, ..Default::default() };
            check_net_scp(&model, &p, &start, j0, &mut ws, settings, &budget, &format!("{form:?}, warm-up {warmup}"));
            // The full-state form from the same start: the same subproblems, so (within the
            // solver's tolerance) the same path; at least as good a value is not guaranteed,
            // but both improve.
            let full = NetScpSettings { warmup, form: NetForm::FullState, ..Default::default() };
            let rf = NetScpSolver::new(full).unwrap().solve(&p, &start, &budget);
            assert!(rf.value >= j0);
        }
    }
    assert_eq!(NetForm::parse("condensed"), Some(NetForm::Condensed));
    assert_eq!(NetForm::parse(NetForm::FullState.name()), Some(NetForm::FullState));
    assert_eq!(NetForm::parse(NetForm::Delay.name()), Some(NetForm::Delay));
    assert_eq!(NetForm::parse("state"), None);
}
