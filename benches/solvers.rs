//! Per-solve time of every solver at paper scale (n = 3, m = 40, T = 100) on the same
//! instances, and the ratio to `bfgs-fd`; then criterion timings of the gradient and of
//! the default solver. Run: `cargo bench --bench solvers`.
//!
//! The instances: `paper-3mat` snapshots at 20 steps (60, 180, ..., 2340) of a run at
//! speeds cycling through 0.15, 0.3, 0.45 m/s, seed 1, mean forecast; every solver starts
//! from the hold plan (u = 0) with a budget of 200 iterations and 10 s.

use std::time::Duration;

use criterion::{black_box, Criterion};
use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::gradient::{value_and_gradient, GradWorkspace};
use lcv::mpc::{Budget, Problem};
use lcv::solvers::{build, Settings};

fn instances() -> Vec<Problem> {
    let f = Formulation::load("paper-3mat").expect("built-in");
    (0..20)
        .map(|k| {
            let speed = [0.15, 0.3, 0.45][k % 3];
            Problem::new(snapshot(&f, 60 + 120 * k, speed, 1, Forecast::Mean).expect("snapshot"))
        })
        .collect()
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    let k = ((q * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[k - 1]
}

fn table(probs: &[Problem]) {
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(10) };
    let names = ["bfgs-fd", "bfgs-adjoint", "lbfgs-adjoint", "panoc", "best-constant", "local"];
    let mut rows = Vec::new();
    for name in names {
        let mut s = build(name, &Settings::new()).expect("registered");
        let (mut times, mut values) = (Vec::new(), Vec::new());
        for p in probs {
            let rep = s.solve(p, &vec![0.0; p.n_vars()], &budget);
            times.push(rep.wall_time.as_secs_f64() * 1e3);
            values.push(rep.value);
        }
        rows.push((name, times, values));
    }
    let ref_med = quantile(&mut rows[0].1.clone(), 0.5);
    let ref_vals = rows[0].2.clone();
    println!("| solver | median (ms) | p95 (ms) | bfgs-fd median / median | mean value gap to bfgs-fd | worst gap |");
    println!("|---|---|---|---|---|---|");
    for (name, mut times, values) in rows {
        let gaps: Vec<f64> = values.iter().zip(&ref_vals).map(|(v, r)| 100.0 * (v - r) / r.abs().max(1e-12)).collect();
        let med = quantile(&mut times, 0.5);
        println!(
            "| {name} | {med:.3} | {:.3} | {:.1}x | {:+.3} % | {:+.3} % |",
            quantile(&mut times, 0.95),
            ref_med / med,
            gaps.iter().sum::<f64>() / gaps.len() as f64,
            gaps.iter().cloned().fold(f64::INFINITY, f64::min)
        );
    }
}

fn main() {
    let probs = instances();
    table(&probs);
    let mut c = Criterion::default().configure_from_args().sample_size(20);
    let p = &probs[5];
    let mut gw = GradWorkspace::new(p);
    let mut g = vec![0.0; p.n_vars()];
    let u = vec![0.01; p.n_vars()];
    c.bench_function("adjoint value+gradient (n=3, m=40, T=100)", |b| b.iter(|| value_and_gradient(p, black_box(&u), &mut gw, &mut g)));
    let mut ws = p.workspace();
    c.bench_function("rollout (n=3, m=40, T=100)", |b| b.iter(|| p.value(black_box(&u), &mut ws)));
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(10) };
    let mut s = build("lbfgs-adjoint", &Settings::new()).expect("registered");
    c.bench_function("lbfgs-adjoint solve", |b| b.iter(|| s.solve(p, &vec![0.0; p.n_vars()], &budget).value));
    c.final_summary();
}
