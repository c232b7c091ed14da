//! Shared fixtures of the certification tests (`tests/certify.rs`,
//! `tests/certify_obbt_loads.rs`): random small instances (hopper, metered, a belt that may
//! stop), random and grid plans, and the brute force over a grid of plans.

#![allow(dead_code)]

use lcv::instance::Instance;
use lcv::mpc::Problem;
use lcv::rng::Stream;
use lcv::solvers::relaxation::{state_bounds_in, RelaxationLp, SpeedBox, StateBounds};

use super::convex_util::{random_instance, random_metered_instance, random_plans};

/// 40 random plans of `p`, then every plan whose first (up to 4) free changes lie on 5
/// evenly spaced levels of `[u_min, u_max]` (the rest held at 0).
pub fn random_and_grid_plans(p: &Problem, g: &mut Stream) -> Vec<Vec<f64>> {
    let mut plans = random_plans(p, g, 40);
    let b = &p.instance.model.belt;
    let k = 5usize;
    let free = p.n_vars().saturating_sub(1).min(4);
    for c in 0..k.pow(free as u32) {
        let mut u = vec![0.0; p.n_vars()];
        let mut c = c;
        for v in u.iter_mut().take(free) {
            *v = b.u_min + (b.u_max - b.u_min) * (c % k) as f64 / (k - 1) as f64;
            c /= k;
        }
        plans.push(u);
    }
    plans
}

/// A random instance: `n` materials, `m` volumes, horizon `t`; `mode` 0 hopper, 1
/// metered, 2 metered on a belt that may stop (`r_min = 0`).
pub fn instance(seed: u64, n: usize, m: usize, t: usize, mode: u8) -> Instance {
    let mut inst = if mode == 0 { random_instance(seed, n, m, t) } else { random_metered_instance(seed, n, m, t) };
    if mode == 2 {
        let b = &mut inst.model.belt;
        b.r_min = 0.0;
        inst.start.r = inst.start.r.min(b.r_max);
    }
    inst.validate().expect("valid");
    inst
}

/// The best value over a grid of plans: every free change `u_0..u_{T-2}` on `k` evenly
/// spaced levels of `[u_min, u_max]` (an independent route to the optimum: rollouts
/// only).
pub fn brute_force(p: &Problem, k: usize) -> f64 {
    let b = &p.instance.model.belt;
    let free = p.n_vars().saturating_sub(1);
    let mut ws = p.workspace();
    let mut u = vec![0.0; p.n_vars()];
    let mut best = f64::NEG_INFINITY;
    let total = k.pow(free as u32);
    for code in 0..total {
        let mut c = code;
        for v in u.iter_mut().take(free) {
            *v = b.u_min + (b.u_max - b.u_min) * (c % k) as f64 / (k - 1) as f64;
            c /= k;
        }
        best = best.max(p.value(&u, &mut ws));
    }
    best
}

/// The set-up of the bound-tightening soundness tests: the random small instance of
/// `seed` (1-2 materials, 3-6 volumes, 3-6 steps, the three modes in turn, drawn from
/// `base + seed`), its propagated root box and bounds, the root LP solved (and its
/// bound), the random and grid plans (stream `label`) with their values, and an
/// incumbent at the `num / den` quantile of those values (the 80th percentile makes the
/// cutoff `J >= incumbent` bite).
pub struct TighteningCase {
    pub p: Problem,
    pub t: usize,
    pub root: SpeedBox,
    pub bounds: StateBounds,
    pub lp: RelaxationLp,
    pub root_bound: f64,
    pub plans: Vec<Vec<f64>>,
    pub values: Vec<f64>,
    pub incumbent: f64,
}

pub fn tightening_case(base: u64, seed: u64, label: &str, (num, den): (usize, usize)) -> TighteningCase {
    let (n, m, t, mode) = (1 + (seed % 2) as usize, 3 + (seed % 4) as usize, 3 + (seed % 4) as usize, (seed % 3) as u8);
    let p = Problem::new(instance(base + seed, n, m, t, mode));
    let mut g = Stream::new(seed, label);
    let mut ws = p.workspace();
    let mut root = SpeedBox::reachable(&p);
    root.propagate(&p);
    let mut bounds = StateBounds::default();
    state_bounds_in(&p, &root, &mut bounds);
    let mut lp = RelaxationLp::new(&p, 1e-5, 1e-6);
    let root_bound = lp.solve(&p, &bounds, 60.0).expect("the root LP solves").bound;
    let plans = random_and_grid_plans(&p, &mut g);
    let values: Vec<f64> = plans.iter().map(|u| p.value(u, &mut ws)).collect();
    let mut sorted = values.clone();
    sorted.sort_by(f64::total_cmp);
    let incumbent = sorted[sorted.len() * num / den];
    TighteningCase { p, t, root, bounds, lp, root_bound, plans, values, incumbent }
}
