//! Fixtures shared by the network SCP tests: belts, stations, a warmed-up problem with a
//! forecast, a plan away from the integer speeds, and one belt posed both as a network
//! and as a single-belt problem.
#![allow(dead_code)]

use lcv::instance::{Instance, INSTANCE_SCHEMA};
use lcv::model::{Belt, Economics, InfeedMode, Model, State, Station};
use lcv::mpc::{Budget, OperatingCosts, Problem};
use lcv::network::scp::{NetScpSettings, NetScpSolver};
use lcv::network::{net_rollout, Energy, NetBelt, NetModel, NetPlant, NetProblem, NetWorkspace};

/// The forecast of the third material: steady at 0.5, or varying around it.
#[derive(Clone, Copy, Debug)]
pub enum Feed {
    /// 0.5 per step.
    Steady,
    /// `0.5 + 0.2 cos(k / 2)` at step `k`.
    Varying,
}

/// A metered belt of `m` volumes with speeds 0.5-1.8 and rate limits of 0.1 volumes per
/// step per step.
pub fn belt(m: usize, stations: Vec<Station>) -> Belt {
    Belt { volumes: m, stations, infeed_mode: InfeedMode::Metered, r_min: 0.5, r_max: 1.8, u_min: -0.1, u_max: 0.1 }
}

/// A station picking `material` from volumes `first..end` up to `capacity` per step.
pub fn st(material: usize, first: usize, end: usize, capacity: f64) -> Station {
    Station { name: format!("s{material}-{first}"), material, first, end, capacity }
}

/// The network after `warm` steps of feed at the initial speeds, horizon `t`.
pub fn problem_fed(model: &NetModel, t: usize, warm: usize, feed: Feed) -> NetProblem {
    let (nb, n) = (model.n_belts(), model.n_materials());
    let mut e = vec![0.0; nb * n];
    e[..n].copy_from_slice(&[0.9, 0.7, 0.5]);
    let mut plant = NetPlant::new(model, model.initial_state());
    for _ in 0..warm {
        plant.advance(&e, &vec![0.0; nb]);
    }
    let mut ext = vec![0.0; nb * t * n];
    for k in 0..t {
        let third = match feed {
            Feed::Steady => 0.5,
            Feed::Varying => 0.5 + 0.2 * (0.5 * k as f64).cos(),
        };
        ext[k * n..(k + 1) * n].copy_from_slice(&[0.9 + 0.1 * (k as f64).sin(), 0.7, third]);
    }
    NetProblem { model: model.clone(), start: plant.state.clone(), ext, horizon: t }
}

/// A plan whose speeds stay between 1.15 and 1.45 (away from the integer speeds, where
/// the transport has a kink).
pub fn wavy_plan(p: &NetProblem) -> Vec<f64> {
    let t = p.horizon;
    (0..p.n_vars()).map(|j| if j % t == t - 1 { 0.0 } else { 0.03 * ((j % t) as f64 * 0.7 + (j / t) as f64).sin() }).collect()
}

/// One belt alone as a network and as a single-belt problem (metered, same stations,
/// prices and limits; with `costs`, the same energy and wear costs in both).
pub fn one_belt_fed(costs: bool, feed: Feed) -> (NetProblem, Problem) {
    let b = belt(14, vec![st(0, 3, 6, 0.5), st(1, 7, 9, 0.4), st(0, 8, 10, 0.3)]);
    let econ = Economics { price: vec![0.5, 0.3, 0.0], opportunity_cost: vec![0.2, 0.4, 0.0], tipping_fee: 0.01 };
    let (elec, kw, wear) = if costs { (100.0, [0.4, 1.0, 3.0], 5.0) } else { (0.0, [0.0; 3], 0.0) };
    let energy = Energy { kw_idle: kw[0], kw_per_m_s: kw[1], kw_per_m_s2: kw[2] };
    let nb = NetBelt { name: "one".into(), belt: b.clone(), dx_m: 0.5, r_initial: 1.3, energy };
    let model = NetModel::new(vec!["x".into(), "y".into(), "z".into()], vec![nb], vec![], vec![], econ.clone(), 1.0, elec, wear, vec![0]);
    let t = 12;
    let mut np = problem_fed(&model, t, 30, feed);
    np.start.belts[0].r = 1.25;
    let n = 3;
    let forecast: Vec<Vec<f64>> = (0..t).map(|k| np.ext[k * n..(k + 1) * n].to_vec()).collect();
    let instance = Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: "one-belt".into(),
        model: Model { materials: model.materials.clone(), belt: b, economics: econ, dx_m: 0.5, dt_s: 1.0 },
        start: State { x: np.start.belts[0].x.clone(), r: 1.25 },
        horizon: t,
        forecast,
        terminal: None,
        start_variance: None,
    };
    instance.validate().unwrap();
    let mut sp = Problem::new(instance);
    sp.set_costs(OperatingCosts::new(elec, kw, wear, 0.5, 1.0));
    assert_eq!(sp.costs().is_some(), costs);
    (np, sp)
}

/// Asserts that `plan` (speed changes, belt-major) keeps every belt of `p` within its rate
/// limits and, from its start speed, within its speed limits; `what` names the case.
pub fn assert_within_limits(p: &NetProblem, plan: &[f64], what: &str) {
    let t = p.horizon;
    for (b, nb) in p.model.belts.iter().enumerate() {
        let mut r = p.start.belts[b].r;
        for k in 0..t {
            let u = plan[b * t + k];
            assert!(u >= nb.belt.u_min && u <= nb.belt.u_max, "{what}, belt {b} step {k}: change {u}");
            let next = r + u;
            assert!(
                next >= nb.belt.r_min - 1e-12 && next <= nb.belt.r_max + 1e-12,
                "{what}, belt {b} step {k}: speed {next}, plan {:?}",
                &plan[b * t..(b + 1) * t]
            );
            r = next;
        }
    }
}

/// One network SCP solve of `p` from `start` (worth `j0`) with `settings`, checked: no
/// worse than the start, scored by the rollout, a success status, a gain by SCP alone
/// when not warmed up, inside the speed and rate limits, and deterministic (a fresh
/// solver and the same one again give the same plan). `what` names the case in failures.
#[allow(clippy::too_many_arguments)]
pub fn check_net_scp(
    model: &NetModel,
    p: &NetProblem,
    start: &[f64],
    j0: f64,
    ws: &mut NetWorkspace,
    settings: NetScpSettings,
    budget: &Budget,
    what: &str,
) {
    let mut a = NetScpSolver::new(settings.clone()).unwrap();
    let ra = a.solve(p, start, budget);
    assert!(ra.value >= j0, "{what}: {} < start {j0}", ra.value);
    assert_eq!(ra.value, net_rollout(model, &p.start, &ra.plan, &p.ext, ws), "{what}: scored by the rollout");
    assert!(ra.status.is_ok(), "{what}: {:?}", ra.status);
    if !settings.warmup {
        assert!(a.stats.accepted >= 1 && ra.value > j0 + 1e-6, "{what}: SCP alone gains: {} from {j0}", ra.value);
    }
    assert_within_limits(p, &ra.plan, what);
    let rb = NetScpSolver::new(settings).unwrap().solve(p, start, budget);
    assert_eq!(ra.plan, rb.plan, "{what}: a fresh solver");
    let rc = a.solve(p, start, budget);
    assert_eq!(ra.plan, rc.plan, "{what}: the same solver again");
}
