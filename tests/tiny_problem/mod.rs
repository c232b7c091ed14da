//! The tiny test problem shared by the solver and gradient tests.

use lcv::instance::{Instance, INSTANCE_SCHEMA};
use lcv::model::{Belt, Economics, InfeedMode, Model, State, Station};
use lcv::mpc::Problem;

/// Two materials, 16 volumes, a valuable one with a tight station, a surge in the forecast,
/// horizon 12.
pub fn tiny(r0: f64, surge: f64) -> Problem {
    let model = Model {
        materials: vec!["gold".into(), "sand".into()],
        belt: Belt {
            volumes: 16,
            stations: vec![
                Station { name: "g".into(), material: 0, first: 6, end: 10, capacity: 0.5 },
                Station { name: "s".into(), material: 1, first: 10, end: 14, capacity: 2.0 },
            ],
            infeed_mode: InfeedMode::Hopper,
            r_min: 0.5,
            r_max: 2.5,
            u_min: -0.25,
            u_max: 0.25,
        },
        economics: Economics { price: vec![1.0, 0.05], opportunity_cost: vec![0.5, 0.05], tipping_fee: 0.0 },
        dx_m: 0.25,
        dt_s: 1.0,
    };
    let mut x = vec![0.0; 32];
    for j in 0..16 {
        x[j] = 0.1 + 0.02 * j as f64 + if (3..6).contains(&j) { surge } else { 0.0 };
        x[16 + j] = 1.0;
    }
    let forecast: Vec<Vec<f64>> = (0..12).map(|l| vec![if (2..5).contains(&l) { surge } else { 0.1 }, 1.0]).collect();
    let inst = Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: "tiny".into(),
        model,
        start: State { x, r: r0 },
        horizon: 12,
        forecast,
        terminal: None,
        start_variance: None,
    };
    inst.validate().unwrap();
    Problem::new(inst)
}

/// The best plan "speed `a`, then speed `c` from step `k`" over a grid of 21 speeds and
/// every switching step (each speed reached as fast as the rate limits allow): a brute
/// force the solvers' optimum on a tiny problem is checked against.
#[allow(dead_code)] // Not every test crate that shares the tiny problem uses it.
pub fn two_speed_brute_force(p: &Problem) -> f64 {
    let b = &p.instance.model.belt;
    let t = p.n_vars();
    let mut ws = p.workspace();
    let speeds: Vec<f64> = (0..=20).map(|k| b.r_min + (b.r_max - b.r_min) * k as f64 / 20.0).collect();
    let mut best = f64::NEG_INFINITY;
    let mut plan = vec![0.0; t];
    for &a in &speeds {
        for &c in &speeds {
            for k in 0..t {
                let mut r = p.instance.start.r;
                for (l, u) in plan.iter_mut().enumerate() {
                    let target = if l < k { a } else { c };
                    *u = if l + 1 == t { 0.0 } else { (target - r).clamp(b.u_min, b.u_max) };
                    r = b.next_speed(r, *u);
                }
                best = best.max(p.value(&plan, &mut ws));
            }
        }
    }
    best
}
