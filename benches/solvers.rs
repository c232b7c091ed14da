//! Per-solve time of every solver at paper scale (n = 3, m = 40, T = 100) on the same
//! instances and the ratio to `bfgs-fd` (the table `lcv paper` also writes), then criterion
//! timings of the rollout, the adjoint gradient and the default solver.
//! Run: `cargo bench --bench solvers`.

use std::time::Duration;

use criterion::{black_box, Criterion};
use lcv::mpc::gradient::{value_and_gradient, GradWorkspace};
use lcv::mpc::Budget;
use lcv::paper::{instances, solver_timings, timing_markdown};
use lcv::solvers::{build, Settings};

fn main() {
    let rows = solver_timings(lcv::paper::TIMED_SOLVERS).expect("built-in instances");
    print!("{}", timing_markdown(&rows));
    let probs = instances().expect("built-in instances");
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
