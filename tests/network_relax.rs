//! The network relaxation (`lcv::network::relax`): its bound dominates the true value of
//! every plan tried (random, constant, L-BFGS, a brute-force grid), a one-belt network's
//! bound is the single-belt relaxation's, and disconnected belts add.

use lcv::error::Error;
use lcv::instance::{Instance, INSTANCE_SCHEMA};
use lcv::model::{Belt, Economics, InfeedMode, Model, State, Station};
use lcv::mpc::{Budget, OperatingCosts, Problem};
use lcv::network::relax::{net_relaxation_bound, NetRelaxSettings};
use lcv::network::{net_rollout, solve, Edge, Energy, NetBelt, NetModel, NetProblem, NetState, NetWorkspace, Source};
use lcv::rng::Stream;
use lcv::solvers::relaxation::Relaxation;

/// A random metered belt of `m` volumes over `n` materials with one or two stations.
fn belt(rng: &mut Stream, n: usize, m: usize, stop: bool) -> Belt {
    let r_min = if stop { 0.0 } else { 0.3 + 0.5 * rng.uniform() };
    let r_max = (r_min + 0.4 + 1.2 * rng.uniform()).min(m as f64);
    let du = 0.1 + 0.4 * rng.uniform();
    let stations = (0..1 + rng.below(2))
        .map(|k| {
            let first = rng.below(m - 1);
            let end = (first + 1 + rng.below(2)).min(m);
            Station { name: format!("s{k}"), material: rng.below(n), first, end, capacity: 0.2 + 0.8 * rng.uniform() }
        })
        .collect();
    Belt { volumes: m, stations, infeed_mode: InfeedMode::Metered, r_min, r_max, u_min: -du, u_max: du }
}

/// A random network of `nb` belts: belt 0 fed from outside, belt `b` discharging into
/// `b + 1`, a station's picks of the last belt into belt 0 or 1 and a recirculation of
/// the last belt's discharge into belt 0 (delays at least 1), costs when `costs`.
fn network(seed: u64, nb: usize, costs: bool) -> NetProblem {
    let mut rng = Stream::new(seed, "network-relax");
    let n = 2 + rng.below(2);
    let t = 3 + rng.below(4);
    let belts: Vec<NetBelt> = (0..nb)
        .map(|b| {
            let m = 4 + rng.below(3);
            let stop = rng.bernoulli(0.2);
            let belt = belt(&mut rng, n, m, stop);
            let r_initial = belt.r_min + rng.uniform() * (belt.r_max - belt.r_min);
            let energy = Energy {
                kw_idle: 0.3,
                kw_per_m_s: 1.0 + rng.uniform(),
                kw_per_m_s2: if rng.bernoulli(0.7) { 3.0 * rng.uniform() } else { 0.0 },
            };
            NetBelt { name: format!("b{b}"), belt, dx_m: 60.0, r_initial, energy }
        })
        .collect();
    let frac = |rng: &mut Stream| (0..n).map(|_| if rng.bernoulli(0.2) { 1.0 } else { rng.uniform() }).collect::<Vec<f64>>();
    let mut edges: Vec<Edge> =
        (0..nb - 1).map(|b| Edge { source: Source::Discharge(b), to: b + 1, fraction: frac(&mut rng), delay: rng.below(3) }).collect();
    let last = nb - 1;
    let st = rng.below(belts[last].belt.stations.len());
    edges.push(Edge { source: Source::Station(last, st), to: rng.below(nb.min(2)), fraction: frac(&mut rng), delay: 1 + rng.below(2) });
    edges.push(Edge { source: Source::Discharge(last), to: 0, fraction: frac(&mut rng), delay: 1 + rng.below(3) });
    let price: Vec<f64> = (0..n).map(|_| 0.5 + rng.uniform()).collect();
    let econ = Economics { opportunity_cost: price.iter().map(|p| 0.5 * p).collect(), price, tipping_fee: 0.1 * rng.uniform() };
    let (elec, wear) = if costs { (0.5 + 1.5 * rng.uniform(), 0.5 + 2.5 * rng.uniform()) } else { (0.0, 0.0) };
    // Volumes of 60 m stepped every 60 s (1 m/s per volume per step) make the energy
    // (about 0.1 $ a step) and the wear (up to about 0.5 $ a change) a visible share of
    // the value.
    let model = NetModel::new((0..n).map(|i| format!("m{i}")).collect(), belts, edges, vec![], econ, 60.0, elec, wear, (0..nb).collect());
    let mut start = model.initial_state();
    for s in &mut start.belts {
        s.x.iter_mut().for_each(|v| *v = 0.4 * rng.uniform());
    }
    for q in &mut start.pending {
        q.iter_mut().for_each(|v| *v = 0.3 * rng.uniform());
    }
    let ext = (0..nb * t * n)
        .map(|k| {
            if k < t * n {
                0.8 * rng.uniform()
            } else if rng.bernoulli(0.3) {
                0.3 * rng.uniform()
            } else {
                0.0
            }
        })
        .collect();
    NetProblem { model, start, ext, horizon: t }
}

fn value(p: &NetProblem, u: &[f64]) -> f64 {
    let mut ws = NetWorkspace::new(&p.model, p.horizon);
    net_rollout(&p.model, &p.start, u, &p.ext, &mut ws)
}

fn settings() -> NetRelaxSettings {
    NetRelaxSettings { time_limit_s: 60.0, ..NetRelaxSettings::default() }
}

/// The plans a bound must dominate: random, constant changes, the L-BFGS optimum.
fn plans(p: &NetProblem, seed: u64) -> Vec<Vec<f64>> {
    let (lo, hi) = p.model.bounds(p.horizon);
    let mut rng = Stream::new(seed, "plans");
    let mut out: Vec<Vec<f64>> = (0..40).map(|_| lo.iter().zip(&hi).map(|(a, b)| a + (b - a) * rng.uniform()).collect()).collect();
    for c in [0.0, 0.25, 0.5, 0.75, 1.0] {
        out.push(lo.iter().zip(&hi).map(|(a, b)| a + (b - a) * c).collect());
    }
    // Bang-bang: each belt to one end.
    for _ in 0..10 {
        out.push(lo.iter().zip(&hi).map(|(a, b)| if rng.bernoulli(0.5) { *a } else { *b }).collect());
    }
    let start = vec![0.0; p.n_vars()];
    out.push(solve(p, &start, &Budget { max_iterations: 300, max_time: std::time::Duration::from_secs(30) }).plan);
    out
}

#[test]
fn bound_dominates_random_constant_and_lbfgs_plans() {
    let mut checked = 0;
    for seed in 0..16u64 {
        let nb = 2 + (seed as usize % 2);
        let costs = seed % 4 >= 2;
        let p = network(seed, nb, costs);
        let r = net_relaxation_bound(&p, &settings()).expect("the relaxation solves");
        // The report's plan is scored on the true model.
        let own = value(&p, &r.plan);
        assert_eq!(own, r.plan_value, "seed {seed}");
        for (k, u) in plans(&p, seed).iter().chain(std::iter::once(&r.plan)).enumerate() {
            let v = value(&p, u);
            assert!(r.bound >= v, "seed {seed} plan {k}: bound {} below the value {v} (costs {costs}, {nb} belts)", r.bound);
            checked += 1;
        }
    }
    assert!(checked > 16 * 50);
}

/// Belt 0 of `network(seed, ..)` alone, as a single-belt metered problem (infeed the
/// external feed), and as a one-belt network; costs when `costs`.
fn one_belt(seed: u64, costs: bool) -> (NetProblem, Problem) {
    let p = network(seed, 2, costs);
    let m0 = &p.model;
    let t = p.horizon;
    let n = m0.n_materials();
    let b = m0.belts[0].clone();
    let model = NetModel::new(
        m0.materials.clone(),
        vec![b.clone()],
        vec![],
        vec![],
        m0.economics.clone(),
        m0.dt_s,
        m0.electricity_per_kwh,
        m0.wear_per_m_s2,
        vec![0],
    );
    let ext = p.ext[..t * n].to_vec();
    let start = NetState { belts: vec![p.start.belts[0].clone()], pending: vec![] };
    let inst = Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: "belt0".into(),
        model: Model {
            materials: m0.materials.clone(),
            belt: b.belt.clone(),
            economics: m0.economics.clone(),
            dx_m: b.dx_m,
            dt_s: m0.dt_s,
        },
        start: State { x: start.belts[0].x.clone(), r: start.belts[0].r },
        horizon: t,
        forecast: ext.chunks_exact(n).map(<[f64]>::to_vec).collect(),
        terminal: None,
        start_variance: None,
    };
    inst.validate().expect("valid instance");
    let mut single = Problem::new(inst);
    let e = &b.energy;
    single.set_costs(OperatingCosts::new(
        m0.electricity_per_kwh,
        [e.kw_idle, e.kw_per_m_s, e.kw_per_m_s2],
        m0.wear_per_m_s2,
        b.dx_m,
        m0.dt_s,
    ));
    (NetProblem { model, start, ext, horizon: t }, single)
}

#[test]
fn one_belt_network_bound_is_the_single_belt_bound() {
    for seed in 0..8u64 {
        let costs = seed % 2 == 1;
        let (net, single) = one_belt(seed, costs);
        let nb = net_relaxation_bound(&net, &settings()).expect("network relaxation");
        let sb = Relaxation::default().bound(&single, 60.0).expect("single-belt relaxation");
        let tol = 1e-6 * (1.0 + sb.bound.abs());
        assert!((nb.bound - sb.bound).abs() <= tol, "seed {seed} costs {costs}: network {} single {}", nb.bound, sb.bound);
        // The same plan scores the same on both models (costs included).
        let mut ws = single.workspace();
        let mut u = nb.plan.clone();
        single.sanitize(&mut u);
        let vs = single.value(&u, &mut ws);
        assert!((vs - nb.plan_value).abs() <= 1e-9 * (1.0 + vs.abs()), "seed {seed}: {vs} vs {}", nb.plan_value);
    }
}

#[test]
fn disconnected_belts_add() {
    for seed in 0..6u64 {
        let (a, _) = one_belt(seed, seed % 2 == 0);
        let (b, _) = one_belt(seed + 100, seed % 2 == 0);
        // Same materials count is needed: draw until they match.
        if a.model.n_materials() != b.model.n_materials() || a.horizon != b.horizon {
            continue;
        }
        // One economy for both: `belts` without edges, with a's prices and costs.
        let unlinked = |belts: Vec<NetBelt>| {
            let order = (0..belts.len()).collect();
            let m = &a.model;
            NetModel::new(
                m.materials.clone(),
                belts,
                vec![],
                vec![],
                m.economics.clone(),
                m.dt_s,
                m.electricity_per_kwh,
                m.wear_per_m_s2,
                order,
            )
        };
        let mut belts = a.model.belts.clone();
        belts.extend(b.model.belts.iter().cloned());
        let model = unlinked(belts);
        // b's problem re-priced with a's prices, costs as a's.
        let b_alone = NetProblem { model: unlinked(b.model.belts.clone()), ..b.clone() };
        // Targeted materials are network-wide: make both belts target the same set so
        // that each alone prices its discharge as the pair does.
        if model.targeted != a.model.targeted || model.targeted != b_alone.model.targeted {
            continue;
        }
        let start = NetState { belts: vec![a.start.belts[0].clone(), b.start.belts[0].clone()], pending: vec![] };
        let mut ext = a.ext.clone();
        ext.extend_from_slice(&b.ext);
        let pair = NetProblem { model, start, ext, horizon: a.horizon };
        let both = net_relaxation_bound(&pair, &settings()).unwrap().bound;
        let sum = net_relaxation_bound(&a, &settings()).unwrap().bound + net_relaxation_bound(&b_alone, &settings()).unwrap().bound;
        assert!((both - sum).abs() <= 1e-6 * (1.0 + sum.abs()), "seed {seed}: pair {both}, sum {sum}");
        return;
    }
    panic!("no pair of matching belts drawn");
}

/// A two-belt line small enough to search: belt A (3 volumes, one station) discharges
/// into belt B (4 volumes, one station) after one step; B's discharge returns 40 % to A
/// after two steps. T = 5, so each belt has 4 effective changes.
fn tiny(costs: bool) -> NetProblem {
    let belt = |m: usize, st: Station| Belt {
        volumes: m,
        stations: vec![st],
        infeed_mode: InfeedMode::Metered,
        r_min: 0.5,
        r_max: 1.5,
        u_min: -0.5,
        u_max: 0.5,
    };
    let a = NetBelt {
        name: "A".into(),
        belt: belt(3, Station { name: "a".into(), material: 0, first: 1, end: 2, capacity: 0.3 }),
        dx_m: 60.0,
        r_initial: 1.0,
        energy: Energy { kw_idle: 0.2, kw_per_m_s: 1.0, kw_per_m_s2: 4.0 },
    };
    let b = NetBelt {
        name: "B".into(),
        belt: belt(4, Station { name: "b".into(), material: 1, first: 2, end: 4, capacity: 0.25 }),
        dx_m: 60.0,
        r_initial: 0.8,
        energy: Energy { kw_idle: 0.2, kw_per_m_s: 1.5, kw_per_m_s2: 2.0 },
    };
    let model = NetModel::new(
        vec!["x".into(), "y".into()],
        vec![a, b],
        vec![
            Edge { source: Source::Discharge(0), to: 1, fraction: vec![1.0, 1.0], delay: 1 },
            Edge { source: Source::Discharge(1), to: 0, fraction: vec![0.4, 0.4], delay: 2 },
        ],
        vec![],
        Economics { price: vec![1.0, 2.0], opportunity_cost: vec![0.5, 1.0], tipping_fee: 0.0 },
        60.0,
        if costs { 1.0 } else { 0.0 },
        if costs { 1.0 } else { 0.0 },
        vec![0, 1],
    );
    let mut start = model.initial_state();
    start.belts[0].x = vec![0.2, 0.5, 0.1, 0.3, 0.0, 0.4];
    start.belts[1].x = vec![0.1, 0.1, 0.2, 0.0, 0.3, 0.2, 0.4, 0.1];
    start.pending[0] = vec![0.2, 0.3];
    start.pending[1] = vec![0.1, 0.0, 0.05, 0.1];
    let t = 5;
    let ext = (0..2 * t * 2).map(|k| if k < t * 2 { [0.4, 0.3][k % 2] } else { 0.0 }).collect();
    NetProblem { model, start, ext, horizon: t }
}

#[test]
fn tiny_network_bound_is_above_a_grid_optimum() {
    let mut bounds = Vec::new();
    for costs in [false, true] {
        let p = tiny(costs);
        let t = p.horizon;
        let levels = [-0.5, -0.25, 0.0, 0.25, 0.5];
        // u_{T-1} of each belt reaches no step (and costs no wear at 0): 2 x 4 free changes.
        let mut u = vec![0.0; 2 * t];
        let mut best = f64::NEG_INFINITY;
        let mut ws = NetWorkspace::new(&p.model, t);
        let dims = 2 * (t - 1);
        let total = levels.len().pow(dims as u32);
        for code in 0..total {
            let mut c = code;
            for d in 0..dims {
                let (b, k) = (d / (t - 1), d % (t - 1));
                u[b * t + k] = levels[c % levels.len()];
                c /= levels.len();
            }
            best = best.max(net_rollout(&p.model, &p.start, &u, &p.ext, &mut ws));
        }
        let r = net_relaxation_bound(&p, &settings()).unwrap();
        assert!(r.bound >= best, "costs {costs}: bound {} below the grid optimum {best}", r.bound);
        assert!(r.plan_value <= r.bound);
        bounds.push(r.bound);
    }
    // Costs are counted: every plan pays at least the energy of step 0 at the start
    // speeds (1.0 and 0.8 volumes per step: 1 and 0.8 m/s), at 1 $/kWh over 60 s:
    // (0.2 + 1 + 4) / 60 + (0.2 + 1.5 x 0.8 + 2 x 0.64) / 60 = 0.1453 $.
    let step0 = (0.2 + 1.0 + 4.0) / 60.0 + (0.2 + 1.5 * 0.8 + 2.0 * 0.64) / 60.0;
    assert!(bounds[1] <= bounds[0] - step0 + 1e-6, "with costs {} without {}", bounds[1], bounds[0]);
}

#[test]
fn bad_input_names_the_field() {
    let mut p = tiny(false);
    p.ext.pop();
    let e = net_relaxation_bound(&p, &settings()).unwrap_err();
    assert!(matches!(&e, Error::Invalid { field, .. } if field == "ext"), "{e}");
    let mut p = tiny(false);
    p.model.belts[1].belt.infeed_mode = InfeedMode::Hopper;
    let e = net_relaxation_bound(&p, &settings()).unwrap_err();
    assert!(matches!(&e, Error::Invalid { field, .. } if field == "belts[1].infeed_mode"), "{e}");
    let e = net_relaxation_bound(&tiny(false), &NetRelaxSettings { tol: 0.0, ..settings() }).unwrap_err();
    assert!(matches!(&e, Error::Invalid { field, .. } if field == "tol"), "{e}");
    let mut p = tiny(false);
    p.horizon = 0;
    p.ext.clear();
    let e = net_relaxation_bound(&p, &settings()).unwrap_err();
    assert!(matches!(&e, Error::Invalid { field, .. } if field == "horizon"), "{e}");
}
