//! Criterion micro-benchmarks of the model: one step and one rollout at
//! (materials, volumes, horizon) = (3, 40, 100), (4, 100, 200), (8, 1000, 500), with the
//! throughput in material-volume-steps (criterion's `elem/s`; ns per material-volume-step
//! = 1e9 / that), and one solve of every registered solver on a paper-3mat instance.
//!
//! `cargo bench --bench model` (all), `cargo bench --bench model -- rollout` (a group).

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use lcv::model::{rollout, Belt, Economics, InfeedMode, Model, State, Station, Workspace};
use lcv::rng::Stream;

/// A belt of `n` materials and `m` volumes, one station per material (each a tenth of the
/// belt, spread along it), speeds `m/100 ..= m/20` volumes per step like paper-3mat.
fn model(n: usize, m: usize) -> Model {
    let w = (m / 10).max(1);
    let stations = (0..n)
        .map(|i| {
            let first = (m / 5 + i * (m * 7 / 10) / n.max(1)).min(m - w);
            Station { name: format!("s{i}"), material: i, first, end: first + w, capacity: 0.8 }
        })
        .collect();
    let scale = m as f64 / 40.0;
    Model {
        materials: (0..n).map(|i| format!("mat{i}")).collect(),
        belt: Belt {
            volumes: m,
            stations,
            infeed_mode: InfeedMode::Hopper,
            r_min: 0.4 * scale,
            r_max: 2.0 * scale,
            u_min: -0.08 * scale,
            u_max: 0.08 * scale,
        },
        economics: Economics { price: (0..n).map(|i| 0.01 + 0.01 * i as f64).collect(), opportunity_cost: vec![0.01; n], tipping_fee: 0.0 },
        dx_m: 0.25,
        dt_s: 1.0,
    }
}

struct Case {
    model: Model,
    start: State,
    u: Vec<f64>,
    inflow: Vec<f64>,
}

fn case(n: usize, m: usize, t: usize) -> Case {
    let model = model(n, m);
    let mut s = Stream::new(1, "bench-model");
    let start = State { x: (0..n * m).map(|_| 2.0 * s.uniform()).collect(), r: 1.3 * m as f64 / 40.0 };
    let b = &model.belt;
    let u = (0..t).map(|_| b.u_min + (b.u_max - b.u_min) * s.uniform()).collect();
    let inflow = (0..t * n).map(|_| 1.0 + s.uniform()).collect();
    Case { model, start, u, inflow }
}

const SIZES: &[(usize, usize, usize)] = &[(3, 40, 100), (4, 100, 200), (8, 1000, 500)];

fn step(c: &mut Criterion) {
    let mut g = c.benchmark_group("step");
    for &(n, m, t) in SIZES {
        let cs = case(n, m, t);
        let mut ws = Workspace::new(&cs.model);
        ws.x.copy_from_slice(&cs.start.x);
        let r = cs.start.r;
        g.throughput(Throughput::Elements((n * m) as u64));
        g.bench_function(BenchmarkId::from_parameter(format!("n{n}-m{m}")), |b| {
            b.iter(|| black_box(ws.step(&cs.model, black_box(r), &cs.inflow[..n])));
        });
    }
    g.finish();
}

fn rollouts(c: &mut Criterion) {
    let mut g = c.benchmark_group("rollout");
    for &(n, m, t) in SIZES {
        let cs = case(n, m, t);
        let mut ws = Workspace::new(&cs.model);
        g.throughput(Throughput::Elements((n * m * t) as u64));
        g.bench_function(BenchmarkId::from_parameter(format!("n{n}-m{m}-T{t}")), |b| {
            b.iter(|| black_box(rollout(&cs.model, &cs.start, black_box(&cs.u), &cs.inflow, None, &mut ws)));
        });
    }
    g.finish();
}

/// One solve of every registered solver on a paper-3mat snapshot (n 3, m 40, T 100).
fn solves(c: &mut Criterion) {
    let f = lcv::formulation::Formulation::load("paper-3mat").expect("built-in");
    let inst = lcv::instance::snapshot(&f, 900, f.initial_speed_m_s(), 1, f.mpc.forecast).expect("snapshot");
    let p = lcv::mpc::Problem::new(inst);
    let budget = lcv::mpc::Budget::default();
    let start = vec![0.0; p.n_vars()];
    let mut g = c.benchmark_group("solve");
    g.sample_size(10);
    // `external` needs a command to run.
    for (name, _) in lcv::solvers::SOLVERS.iter().filter(|(n, _)| *n != "external") {
        let mut s = lcv::solvers::by_name(name).expect("registered");
        g.bench_function(BenchmarkId::from_parameter(name), |b| b.iter(|| black_box(s.solve(&p, &start, &budget).value)));
    }
    g.finish();
}

criterion_group!(benches, step, rollouts, solves);
criterion_main!(benches);
