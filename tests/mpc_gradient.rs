//! The adjoint gradient against central differences on random instances.

use lcv::formulation::{Forecast, Formulation, Terminal};
use lcv::instance::snapshot;
use lcv::mpc::gradient::{value_and_gradient, GradWorkspace};
use lcv::mpc::Problem;
use lcv::rng::Stream;

fn random_problem(name: &str, seed: u64, terminal: bool, metered: bool) -> Problem {
    let mut f = Formulation::load(name).unwrap();
    if terminal {
        f.mpc.terminal = Terminal::Expected;
    }
    if metered {
        f.infeed.mode = lcv::model::InfeedMode::Metered;
        for m in &mut f.materials {
            m.infeed_per_min = m.infeed_per_m.take().map(|d| d * 18.0);
        }
        f.infeed.tipping_fee = 0.001;
    }
    let mut s = Stream::new(seed, "grad-instance");
    let at = 50 + s.below(400);
    let speed = f.belt.speed_min_m_s + (f.belt.speed_max_m_s - f.belt.speed_min_m_s) * s.uniform();
    Problem::new(snapshot(&f, at, speed, seed, Forecast::Oracle).unwrap())
}

/// Checks every component where the central differences at `h` and `h/4` agree (no kink
/// crossed inside the stencil): relative error at most 1e-6 of the gradient's scale.
fn check(p: &Problem, seed: u64) -> (usize, usize) {
    let t = p.n_vars();
    let b = &p.instance.model.belt;
    let mut s = Stream::new(seed, "grad-plan");
    // Small random plans that keep the speed inside its limits most of the time.
    let u: Vec<f64> = (0..t).map(|_| 0.4 * (b.u_min + (b.u_max - b.u_min) * s.uniform())).collect();
    let mut gw = GradWorkspace::new(p);
    let mut g = vec![0.0; t];
    let v = value_and_gradient(p, &u, &mut gw, &mut g);
    let mut ws = p.workspace();
    assert!((v - p.value(&u, &mut ws)).abs() <= 1e-10 * v.abs().max(1.0));
    let scale = g.iter().fold(0.0f64, |a, x| a.max(x.abs())).max(1e-12);
    let cd = |k: usize, h: f64, ws: &mut lcv::model::Workspace| {
        let mut up = u.clone();
        up[k] += h;
        let mut dn = u.clone();
        dn[k] -= h;
        (p.value(&up, ws) - p.value(&dn, ws)) / (2.0 * h)
    };
    let (mut checked, mut smooth) = (0, 0);
    for (k, gk) in g.iter().enumerate() {
        let h = 1e-6;
        let (a, c) = (cd(k, h, &mut ws), cd(k, h / 4.0, &mut ws));
        checked += 1;
        if (a - c).abs() > 1e-7 * scale {
            continue; // a kink inside the stencil
        }
        smooth += 1;
        let err = (gk - a).abs() / scale;
        assert!(err <= 1e-6, "component {k}: adjoint {gk} vs central difference {a} (rel. err {err:.2e})");
    }
    (checked, smooth)
}

#[test]
fn adjoint_matches_central_differences() {
    let mut total = (0, 0);
    for (i, (name, term, metered)) in [
        ("paper-2mat", false, false),
        ("paper-3mat", false, false),
        ("paper-3mat", true, false),
        ("paper-4mat", false, false),
        ("lab-2mat", true, false),
        ("paper-3mat", false, true),
    ]
    .into_iter()
    .enumerate()
    {
        for seed in 0..3u64 {
            let p = random_problem(name, 100 * i as u64 + seed, term, metered);
            let (c, s) = check(&p, seed);
            total.0 += c;
            total.1 += s;
        }
    }
    // Kinks are rare: almost every component must have been checked.
    assert!(total.1 as f64 >= 0.9 * total.0 as f64, "only {} of {} components were smooth", total.1, total.0);
}

#[test]
fn recorded_pass_then_sweep_equals_the_one_call_gradient() {
    use lcv::mpc::gradient::{gradient_of_recorded, value_recorded};
    for seed in 1..4 {
        let p = random_problem("paper-3mat", seed, seed == 2, seed == 3);
        let t = p.n_vars();
        let b = &p.instance.model.belt;
        let mut s = Stream::new(seed, "recorded-plan");
        let u: Vec<f64> = (0..t).map(|_| b.u_min + (b.u_max - b.u_min) * s.uniform()).collect();
        let other: Vec<f64> = u.iter().map(|v| 0.5 * v).collect();
        let mut gw = GradWorkspace::new(&p);
        let (mut g1, mut g2) = (vec![0.0; t], vec![0.0; t]);
        let v1 = value_and_gradient(&p, &u, &mut gw, &mut g1);
        // Another plan's pass in between, then the recorded pass of `u` and its sweep.
        let _ = value_recorded(&p, &other, &mut gw);
        let v2 = value_recorded(&p, &u, &mut gw);
        gradient_of_recorded(&p, &mut gw, &mut g2);
        assert_eq!(v1, v2);
        assert_eq!(g1, g2);
        // And the value is the core rollout's.
        let v0 = p.value(&u, &mut p.workspace());
        assert!((v2 - v0).abs() <= 1e-10 * v0.abs().max(1.0), "{v2} vs {v0}");
    }
}
