//! Random small instances and reference searches shared by the convex tests.
#![allow(dead_code)]

use lcv::instance::{Instance, INSTANCE_SCHEMA};
use lcv::model::{Belt, Economics, InfeedMode, Model, State, Station};
use lcv::mpc::{Budget, Problem};
use lcv::rng::Stream;

/// The solvers' default iteration budget (200) with no effective time limit: a test
/// never depends on the machine's speed.
pub fn budget() -> Budget {
    Budget { max_iterations: 200, max_time: std::time::Duration::from_secs(3600) }
}

/// A random small instance: `n` materials, `m` volumes, horizon `t`, one or two
/// stations per material, random prices, infeed, start and (sometimes) terminal prices.
pub fn random_instance(seed: u64, n: usize, m: usize, t: usize) -> Instance {
    let mut g = Stream::new(seed, "convex-test");
    let r_min = 0.2 + 0.6 * g.uniform();
    let r_max = (r_min + 0.5 + 1.5 * g.uniform()).min(m as f64);
    let du = 0.1 + 0.4 * g.uniform();
    let mut stations = Vec::new();
    for i in 0..n {
        let k = 1 + usize::from(g.bernoulli(0.3));
        for _ in 0..k {
            let first = 1 + g.below(m - 2);
            let end = (first + 1 + g.below(3)).min(m);
            stations.push(Station { name: format!("s{i}"), material: i, first, end, capacity: 0.3 + 1.5 * g.uniform() });
        }
    }
    let price: Vec<f64> = (0..n).map(|_| 0.2 + g.uniform()).collect();
    let opportunity_cost: Vec<f64> = price.iter().map(|p| p * (0.5 + g.uniform())).collect();
    let model = Model {
        materials: (0..n).map(|i| format!("mat{i}")).collect(),
        belt: Belt { volumes: m, stations, infeed_mode: InfeedMode::Hopper, r_min, r_max, u_min: -du, u_max: du },
        economics: Economics { price, opportunity_cost, tipping_fee: if g.bernoulli(0.5) { 0.05 * g.uniform() } else { 0.0 } },
        dx_m: 0.25,
        dt_s: 1.0,
    };
    let x: Vec<f64> = (0..n * m).map(|_| 1.5 * g.uniform()).collect();
    let r = r_min + (r_max - r_min) * g.uniform();
    let forecast: Vec<Vec<f64>> = (0..t).map(|_| (0..n).map(|_| 1.5 * g.uniform()).collect()).collect();
    let terminal = if g.bernoulli(0.3) { Some((0..n * m).map(|_| g.uniform() - 0.5).collect()) } else { None };
    let inst = Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: format!("random-{seed}"),
        model,
        start: State { x, r },
        horizon: t,
        forecast,
        terminal,
        start_variance: None,
    };
    inst.validate().expect("random instance is valid");
    inst
}

/// [`random_instance`] with a metered feeder: the forecast is read as units per step.
pub fn random_metered_instance(seed: u64, n: usize, m: usize, t: usize) -> Instance {
    let mut inst = random_instance(seed, n, m, t);
    inst.model.belt.infeed_mode = InfeedMode::Metered;
    inst.validate().expect("random metered instance is valid");
    inst
}

/// Plans that ramp as fast as allowed to speed `a` for the first `split` steps, then to `b`.
pub fn two_level_plan(p: &Problem, a: f64, b: f64, split: usize) -> Vec<f64> {
    let belt = &p.instance.model.belt;
    let mut r = p.instance.start.r;
    let mut u = vec![0.0; p.n_vars()];
    for (l, du) in u.iter_mut().enumerate() {
        let target = if l < split { a } else { b };
        *du = (target - r).clamp(belt.u_min, belt.u_max);
        r = belt.next_speed(r, *du);
    }
    p.sanitize(&mut u);
    u
}

/// Brute force over a grid of two-level piecewise-constant plans: (best value, best plan, all values).
pub fn grid_search(p: &Problem, levels: usize) -> (f64, Vec<f64>, Vec<f64>) {
    let belt = &p.instance.model.belt;
    let mut ws = p.workspace();
    let mut best = (f64::NEG_INFINITY, vec![]);
    let mut all = Vec::new();
    let t = p.n_vars();
    for ia in 0..levels {
        for ib in 0..levels {
            for split in [t / 3, 2 * t / 3] {
                let lv = |k: usize| belt.r_min + (belt.r_max - belt.r_min) * k as f64 / (levels - 1) as f64;
                let u = two_level_plan(p, lv(ia), lv(ib), split);
                let v = p.value(&u, &mut ws);
                all.push(v);
                if v > best.0 {
                    best = (v, u);
                }
            }
        }
    }
    (best.0, best.1, all)
}

/// A reference local solver standing in for `bfgs-fd` until it is merged: projected
/// gradient ascent over the speeds with forward-difference gradients and backtracking,
/// from several starts (the grid's best and holding the speed).
pub fn reference_multistart(p: &Problem, starts: &[Vec<f64>], iters: usize) -> f64 {
    let mut ws = p.workspace();
    let mut best = f64::NEG_INFINITY;
    for s in starts {
        let mut u = s.clone();
        p.sanitize(&mut u);
        let mut v = p.value(&u, &mut ws);
        let mut step = 0.1;
        for _ in 0..iters {
            let h = 1e-6;
            let mut g = vec![0.0; u.len()];
            for k in 0..u.len().saturating_sub(1) {
                let mut w = u.clone();
                w[k] += h;
                g[k] = (p.value(&w, &mut ws) - v) / h;
            }
            let gn = g.iter().map(|x| x * x).sum::<f64>().sqrt();
            if gn < 1e-12 {
                break;
            }
            let mut improved = false;
            while step > 1e-8 {
                let mut w: Vec<f64> = u.iter().zip(&g).map(|(a, b)| a + step * b / gn).collect();
                p.sanitize(&mut w);
                let vw = p.value(&w, &mut ws);
                if vw > v {
                    u = w;
                    v = vw;
                    step *= 2.0;
                    improved = true;
                    break;
                }
                step *= 0.5;
            }
            if !improved {
                break;
            }
        }
        best = best.max(v);
    }
    best
}

/// `count` random plans of `p` from the stream `g` (each change uniform in the rate
/// limits).
pub fn random_plans(p: &Problem, g: &mut Stream, count: usize) -> Vec<Vec<f64>> {
    let b = &p.instance.model.belt;
    (0..count)
        .map(|_| {
            let mut u: Vec<f64> = (0..p.n_vars()).map(|_| b.u_min + (b.u_max - b.u_min) * g.uniform()).collect();
            p.sanitize(&mut u);
            u
        })
        .collect()
}
