//! Criterion benchmarks of the convex solvers: `cargo bench --bench convex`.
//!
//! Paper scale (`paper-3mat`, n = 3, m = 40, T = 100) for the SCP solvers, cold (from
//! holding the speed) and warm (the next step from the shifted plan); the relaxation on
//! `lab-2mat` (its paper-scale LP takes seconds, see `benches/convex_figures.rs`).

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use lcv::formulation::{Forecast, Formulation};
use lcv::instance::snapshot;
use lcv::mpc::{Budget, Problem, Solver};
use lcv::solvers::relaxation::Relaxation;
use lcv::solvers::scp::{Scp, ScpSettings, Variant};

fn bench(c: &mut Criterion) {
    let f = Formulation::load("paper-3mat").unwrap();
    let p0 = Problem::new(snapshot(&f, 120, 0.3, f.seed, Forecast::Mean).unwrap());
    let p1 = Problem::new(snapshot(&f, 121, 0.3, f.seed, Forecast::Mean).unwrap());
    let budget = Budget { max_iterations: 200, max_time: Duration::from_secs(5) };
    let hold = vec![0.0; p0.n_vars()];
    let mut g = c.benchmark_group("convex");
    g.sample_size(10);
    for variant in [Variant::Qp, Variant::Socp] {
        let mut s = Scp::new(variant, ScpSettings::default());
        let first = s.solve(&p0, &hold, &budget);
        let warm = Problem::shift_plan(&first.plan);
        g.bench_function(format!("{}-cold-paper3", s.name()), |b| b.iter(|| s.solve(&p0, &hold, &budget).value));
        g.bench_function(format!("{}-warm-paper3", s.name()), |b| b.iter(|| s.solve(&p1, &warm, &budget).value));
    }
    let lab = Formulation::load("lab-2mat").unwrap();
    let pl = Problem::new(snapshot(&lab, 40, lab.initial_speed_m_s(), lab.seed, Forecast::Mean).unwrap());
    let hold_l = vec![0.0; pl.n_vars()];
    let mut r = Relaxation::default();
    g.bench_function("relaxation-lab2", |b| b.iter(|| r.solve(&pl, &hold_l, &budget).bound));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
