//! The joint solver and the closed loop of the network controllers: the solver's plan is
//! feasible, scored right and no worse than its start; closed-loop runs repeat to the bit.

use lcv::mpc::Budget;
use lcv::network::control::{best_constant, run, CentralMpc, ConstantSpeeds, DistributedMpc, LocalRules, NetController};
use lcv::network::gradient::{value_recorded, NetGradWorkspace};
use lcv::network::net_value_and_gradient;
use lcv::network::speed::NetSpeedSolver;
use lcv::network::{net_rollout, solve, NetPlant, NetProblem, NetWorkspace, NetworkSpec};

fn load(name: &str) -> NetworkSpec {
    NetworkSpec::load(&format!("formulations/{name}.toml")).unwrap()
}

/// The 2-belt network after 200 steps at the initial speeds, with the mean forecast.
fn problem() -> NetProblem {
    let spec = load("network-2belt");
    let m = spec.model();
    let (n, nb) = (m.n_materials(), m.n_belts());
    let ext = spec.infeed(200, 2);
    let mut plant = NetPlant::new(&m, m.initial_state());
    let mut e = vec![0.0; nb * n];
    for k in 0..200 {
        for b in 0..nb {
            e[b * n..(b + 1) * n].copy_from_slice(&ext[b][k * n..(k + 1) * n]);
        }
        plant.advance(&e, &vec![0.0; nb]);
    }
    let t = spec.mpc.horizon_steps;
    let mean = spec.mean_infeed();
    let mut fx = vec![0.0; nb * t * n];
    for b in 0..nb {
        for k in 0..t {
            fx[(b * t + k) * n..(b * t + k + 1) * n].copy_from_slice(&mean[b]);
        }
    }
    NetProblem { model: m, start: plant.state, ext: fx, horizon: t }
}

#[test]
fn the_joint_solve_is_feasible_scored_right_and_improves() {
    let p = problem();
    let mut ws = NetWorkspace::new(&p.model, p.horizon);
    let hold = vec![0.0; p.n_vars()];
    let v0 = net_rollout(&p.model, &p.start, &hold, &p.ext, &mut ws);
    let rep = solve(&p, &hold, &Budget { max_iterations: 60, max_time: std::time::Duration::from_secs(600) });
    let (lo, hi) = p.model.bounds(p.horizon);
    for (j, u) in rep.plan.iter().enumerate() {
        assert!(*u >= lo[j] && *u <= hi[j], "variable {j}: {u} outside [{}, {}]", lo[j], hi[j]);
    }
    let v = net_rollout(&p.model, &p.start, &rep.plan, &p.ext, &mut ws);
    assert!((v - rep.value).abs() <= 1e-9 * v.abs().max(1.0), "reported {} vs rollout {v}", rep.value);
    assert!(v > v0 + 1e-3 * v0.abs(), "the solve gains over holding the speeds: {v} vs {v0}");
    assert!(rep.iterations >= 1 && rep.iterations <= 60);
    // Better than every constant change applied to all belts from the same start (an
    // independent search on a coarse grid).
    for g in 0..=10 {
        let u: Vec<f64> = (0..p.n_vars())
            .map(|j| {
                let b = &p.model.belts[j / p.horizon].belt;
                if j % p.horizon < 20 {
                    b.u_min + (b.u_max - b.u_min) * g as f64 / 10.0
                } else {
                    0.0
                }
            })
            .collect();
        let vg = net_rollout(&p.model, &p.start, &u, &p.ext, &mut ws);
        assert!(v >= vg - 1e-9, "grid point {g}: {vg} beats the solve {v}");
    }
}

#[test]
fn the_speed_space_solve_is_feasible_scored_right_and_matches_lbfgs() {
    let p = problem();
    let t = p.horizon;
    let mut ws = NetWorkspace::new(&p.model, t);
    let hold = vec![0.0; p.n_vars()];
    let v0 = net_rollout(&p.model, &p.start, &hold, &p.ext, &mut ws);
    let budget = |it: usize| Budget { max_iterations: it, max_time: std::time::Duration::from_secs(600) };
    let mut speed = NetSpeedSolver::new(&p);
    let rep = speed.solve(&p, &hold, &budget(300));
    // Within every belt's rate limits and speed range, the last change held.
    for (b, nb) in p.model.belts.iter().enumerate() {
        let mut r = p.start.belts[b].r;
        for k in 0..t {
            let u = rep.plan[b * t + k];
            assert!(u >= nb.belt.u_min - 1e-12 && u <= nb.belt.u_max + 1e-12, "belt {b} step {k}: {u}");
            r += u;
            assert!(r >= nb.belt.r_min - 1e-9 && r <= nb.belt.r_max + 1e-9, "belt {b} step {k}: speed {r}");
        }
        assert_eq!(rep.plan[b * t + t - 1], 0.0);
    }
    let v = net_rollout(&p.model, &p.start, &rep.plan, &p.ext, &mut ws);
    assert!((v - rep.value).abs() <= 1e-9 * v.abs().max(1.0), "reported {} vs rollout {v}", rep.value);
    assert!(v > v0 + 1e-3 * v0.abs(), "gains over holding: {v} vs {v0}");
    // Both solvers given a long budget reach about the same value (the problem is not
    // concave: within 1 % of each other).
    let lbfgs = solve(&p, &hold, &budget(300));
    assert!((v - lbfgs.value).abs() <= 0.01 * lbfgs.value.abs(), "speed space {v} vs L-BFGS {}", lbfgs.value);
    // A warm start at its own answer keeps it (no worse).
    let again = speed.solve(&p, &rep.plan, &budget(5));
    assert!(again.value >= rep.value - 1e-9 * rep.value.abs());
}

/// The speed derivatives of the network adjoint against central differences in one speed:
/// raising `r_{b,k}` alone is raising `u_{b,k-1}` and lowering `u_{b,k}` by as much.
#[test]
fn the_speed_derivatives_match_central_differences() {
    let mut p = problem();
    // Wear on, so that the direct terms of both neighbouring changes are exercised.
    p.model.wear_per_m_s2 = 5.0;
    let t = p.horizon;
    let nv = p.n_vars();
    let u: Vec<f64> = (0..nv)
        .map(|j| if j % t + 1 < t { 0.3 * p.model.belts[j / t].belt.u_max * (((j * 7) % 5) as f64 - 2.0) / 2.0 } else { 0.0 })
        .collect();
    let mut gw = NetGradWorkspace::new(&p.model, t);
    let mut g = vec![0.0; nv];
    net_value_and_gradient(&p.model, &p.start, &u, &p.ext, &mut gw, &mut g);
    let dr = gw.speed_derivatives().to_vec();
    let mut fw = NetGradWorkspace::new(&p.model, t);
    let h = 1e-7;
    let mut worst: f64 = 0.0;
    let scale = dr.iter().fold(0.0f64, |a, v| a.max(v.abs()));
    for b in 0..p.model.n_belts() {
        for k in 1..t {
            let mut up = u.clone();
            let mut dn = u.clone();
            up[b * t + k - 1] += h;
            dn[b * t + k - 1] -= h;
            up[b * t + k] -= h;
            dn[b * t + k] += h;
            let fd = (value_recorded(&p.model, &p.start, &up, &p.ext, &mut fw) - value_recorded(&p.model, &p.start, &dn, &p.ext, &mut fw))
                / (2.0 * h);
            worst = worst.max((fd - dr[b * t + k]).abs());
        }
    }
    assert!(scale > 0.0 && worst <= 1e-5 * scale, "worst {worst:e} against {scale:e}");
}

#[test]
fn closed_loop_runs_repeat_to_the_bit() {
    let spec = load("network-mrf");
    let m = spec.model();
    let steps = 120;
    let mean = spec.mean_infeed();
    let once = |seed: u64, which: usize| {
        let ext = spec.infeed(steps, seed);
        let mut c: Box<dyn NetController> = match which {
            0 => Box::new(CentralMpc::new(&m, &mean, 30, 5)),
            1 => Box::new(DistributedMpc::new(&m, &mean, 30, 5)),
            _ => Box::new(LocalRules::new(&m)),
        };
        let r = run(&m, &ext, steps, c.as_mut());
        (r.profit, r.speeds)
    };
    for which in 0..3 {
        let (a, sa) = once(7, which);
        let (b, sb) = once(7, which);
        assert_eq!(a.to_bits(), b.to_bits(), "controller {which}");
        assert_eq!(sa, sb);
        let (c, _) = once(8, which);
        assert_ne!(a.to_bits(), c.to_bits(), "another seed, another infeed");
    }
}

#[test]
fn best_constant_is_no_worse_than_the_twin() {
    let spec = load("network-2belt");
    let m = spec.model();
    let steps = 300;
    let ext = spec.infeed(steps, 5);
    let twin = run(&m, &ext, steps, &mut ConstantSpeeds::twin(&m)).profit;
    let (r, v) = best_constant(&m, &ext, steps, 5, 2);
    assert!(v >= twin, "{v} vs {twin}");
    let again = run(&m, &ext, steps, &mut ConstantSpeeds::new(&m, &r, "x")).profit;
    assert_eq!(again.to_bits(), v.to_bits());
}
