//! `relaxation` with operating costs (energy `e0 + e1 r + e2 r^2` per step, wear
//! `w (r_k - r_{k-1})^2`, `lcv::mpc::costs`): the bound, which counts them by tangent cuts,
//! dominates the value of every plan tried with the costs subtracted, and is lowered by at
//! least the energy of step 0 (paid at the known start speed by every plan).

mod convex_util;

use convex_util::{budget, grid_search, random_instance, random_metered_instance, reference_multistart};
use lcv::mpc::{OperatingCosts, Problem, Solver};
use lcv::rng::Stream;
use lcv::solvers::relaxation::Relaxation;

fn random_plans(p: &Problem, seed: u64, count: usize) -> Vec<Vec<f64>> {
    let mut g = Stream::new(seed, "cost-plans");
    let b = &p.instance.model.belt;
    (0..count)
        .map(|k| {
            let mut u: Vec<f64> = (0..p.n_vars())
                .map(|_| {
                    if k % 3 == 0 {
                        if g.bernoulli(0.5) {
                            b.u_min
                        } else {
                            b.u_max
                        }
                    } else {
                        b.u_min + (b.u_max - b.u_min) * g.uniform()
                    }
                })
                .collect();
            p.sanitize(&mut u);
            u
        })
        .collect()
}

#[test]
fn bound_with_costs_dominates_every_plan() {
    for seed in 0..24u64 {
        let (n, m, t) = (1 + seed as usize % 3, 4 + seed as usize % 4, 3 + seed as usize % 5);
        let inst = if seed % 2 == 0 { random_metered_instance(seed, n, m, t) } else { random_instance(seed, n, m, t) };
        let mut g = Stream::new(seed, "costs");
        // Per step 0.05-0.3 $ of energy at r = 1 (quadratic term on three in four), wear of
        // 0.3-3 $ per (volume per step)^2: a visible share of values of a few $.
        let e2 = if seed % 4 == 3 { 0.0 } else { 0.2 * g.uniform() };
        let costs = OperatingCosts { energy: [0.05 * g.uniform(), 0.05 * g.uniform(), e2], wear: 0.3 + 2.7 * g.uniform() };
        let plain = Problem::new(inst.clone());
        let mut p = Problem::new(inst);
        p.set_costs(Some(costs.clone()));
        let hold = vec![0.0; p.n_vars()];
        let rep = Relaxation::default().solve(&p, &hold, &budget());
        let bound = rep.bound.expect("the relaxation solves");
        let mut ws = p.workspace();
        // Its own plan is scored with the costs.
        assert_eq!(rep.value, p.value(&rep.plan, &mut ws), "seed {seed}");
        let (grid_best, grid_plan, all) = grid_search(&p, 5);
        for v in all {
            assert!(v <= bound, "seed {seed}: grid plan {v} above bound {bound}");
        }
        for u in random_plans(&p, seed, 60) {
            let v = p.value(&u, &mut ws);
            assert!(v <= bound, "seed {seed}: random plan {v} above bound {bound}");
        }
        let local = reference_multistart(&p, &[grid_plan, hold.clone(), rep.plan.clone()], 30);
        assert!(local <= bound, "seed {seed}: local optimum {local} above bound {bound}");
        assert!(grid_best <= bound && rep.value <= bound);
        // Without costs the bound is higher by at least step 0's energy.
        let free = Relaxation::default().solve(&plain, &hold, &budget()).bound.unwrap();
        let e0 = costs.energy(p.instance.start.r).0;
        assert!(bound <= free - e0 + 1e-6 * (1.0 + free.abs()), "seed {seed}: with costs {bound}, without {free}, step-0 energy {e0}");
    }
}
