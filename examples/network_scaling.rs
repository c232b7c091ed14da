//! Scaling of the network model: rollout, gradient and centralized solve time for chains of
//! 1, 2, 5 and 10 belts of 100 volumes and 4 materials (issue 17's benchmark).
//!
//! Each belt has two stations; belt `b`'s discharge feeds belt `b+1` (90 %, 2 steps) and
//! the last belt's discharge returns 30 % to the first (10 steps), so the recirculation and
//! the delays are exercised. The start state is the plant after 300 steps at the initial
//! speeds; the solve is the closed loop's (20 iterations of projected L-BFGS) from holding
//! the speeds (cold) and from the previous plan shifted one step (warm). The speed-space
//! solver (spectral projected gradient over the speeds, [`NetSpeedSolver`]) is measured the
//! same way, on value and time, at 20 iterations and at 200.
//!
//! `cargo run --release --example network_scaling [-- OUT_DIR]` writes `results.csv` and
//! `report.md` to `OUT_DIR` (default `benchmarks/results/network-scaling`).

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use lcv::mpc::Budget;
use lcv::network::gradient::NetGradWorkspace;
use lcv::network::solver::NetSolver;
use lcv::network::speed::NetSpeedSolver;
use lcv::network::{net_rollout, net_value_and_gradient, NetPlant, NetProblem, NetWorkspace};

mod common;
use common::chain;

/// One solver's row of the speed-space comparison: belts, variables, solver, iteration
/// budget, then value, time (ms) and iterations cold and warm.
type CmpRow = (usize, usize, &'static str, usize, f64, f64, usize, f64, f64, usize);

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let k = v.len();
    if k % 2 == 1 {
        v[k / 2]
    } else {
        0.5 * (v[k / 2 - 1] + v[k / 2])
    }
}

fn time_it(reps: usize, mut f: impl FnMut()) -> f64 {
    (0..reps)
        .map(|_| {
            let t0 = Instant::now();
            f();
            t0.elapsed().as_secs_f64()
        })
        .collect::<Vec<_>>()
        .pipe(median)
}

trait Pipe: Sized {
    fn pipe<R>(self, f: impl FnOnce(Self) -> R) -> R {
        f(self)
    }
}
impl<T> Pipe for T {}

fn main() {
    let out = std::env::args().nth(1).unwrap_or_else(|| "benchmarks/results/network-scaling".into());
    let t = 50;
    let n = 4;
    let mut csv = String::from(
        "belts,volumes,materials,horizon,vars,rollout_ms,gradient_ms,solve_cold_ms,solve_warm_ms,cold_iterations,warm_iterations\n",
    );
    let mut cmp_csv =
        String::from("belts,vars,solver,iterations_budget,cold_value,cold_ms,cold_iterations,warm_value,warm_ms,warm_iterations\n");
    let mut cmp_rows: Vec<CmpRow> = Vec::new();
    let mut rows = Vec::new();
    for belts in [1usize, 2, 5, 10] {
        let model = chain(belts);
        // Feed 1.2 units per step of each material onto the first belt.
        let mut plant = NetPlant::new(&model, model.initial_state());
        let mut e = vec![0.0; belts * n];
        e[..n].fill(0.6);
        for _ in 0..300 {
            plant.advance(&e, &vec![0.0; belts]);
        }
        let mut ext = vec![0.0; belts * t * n];
        for k in 0..t {
            ext[k * n..(k + 1) * n].fill(0.6);
        }
        let p = NetProblem { model: model.clone(), start: plant.state.clone(), ext, horizon: t };
        let nv = p.n_vars();
        let u: Vec<f64> = (0..nv).map(|j| 0.01 * ((j % 7) as f64 - 3.0) / 3.0).collect();
        let mut ws = NetWorkspace::new(&model, t);
        let mut gw = NetGradWorkspace::new(&model, t);
        let mut g = vec![0.0; nv];
        let reps = 31;
        let roll = time_it(reps, || {
            std::hint::black_box(net_rollout(&model, &p.start, &u, &p.ext, &mut ws));
        });
        let grad = time_it(reps, || {
            std::hint::black_box(net_value_and_gradient(&model, &p.start, &u, &p.ext, &mut gw, &mut g));
        });
        let budget = Budget { max_iterations: 20, max_time: Duration::from_secs(60) };
        let mut solver = NetSolver::new(&p);
        let hold = vec![0.0; nv];
        let mut cold_it = Vec::new();
        let cold = time_it(11, || {
            let r = solver.solve(&p, &hold, &budget);
            cold_it.push(r.iterations as f64);
        });
        let first = solver.solve(&p, &hold, &budget).plan;
        let mut warm_start = first.clone();
        for block in warm_start.chunks_exact_mut(t) {
            block.copy_within(1.., 0);
            block[t - 1] = 0.0;
        }
        // The next step's problem: the plant advanced by the plan's first changes.
        let mut next = plant.clone();
        let u0: Vec<f64> = (0..belts).map(|b| first[b * t]).collect();
        next.advance(&e, &u0);
        let p2 = NetProblem { start: next.state.clone(), ..p.clone() };
        let mut warm_it = Vec::new();
        let warm = time_it(11, || {
            let r = solver.solve(&p2, &warm_start, &budget);
            warm_it.push(r.iterations as f64);
        });
        // Both solvers, each from the same cold start and from its own previous plan shifted.
        for iters in [20usize, 200] {
            let budget = Budget { max_iterations: iters, max_time: Duration::from_secs(60) };
            for name in ["pqn-lbfgs (u)", "spg-speed (r)"] {
                let speed = name.starts_with("spg");
                let mut lb = NetSolver::new(&p);
                let mut sp = NetSpeedSolver::new(&p);
                let mut go = |q: &NetProblem, start: &[f64]| if speed { sp.solve(q, start, &budget) } else { lb.solve(q, start, &budget) };
                let mut cold_rep = None;
                let cold_ms = time_it(5, || cold_rep = Some(go(&p, &hold))) * 1e3;
                let cold_rep = cold_rep.expect("timed at least once");
                let mut ws0 = cold_rep.plan.clone();
                for block in ws0.chunks_exact_mut(t) {
                    block.copy_within(1.., 0);
                    block[t - 1] = 0.0;
                }
                let u0: Vec<f64> = (0..belts).map(|b| cold_rep.plan[b * t]).collect();
                let mut nx = plant.clone();
                nx.advance(&e, &u0);
                let q2 = NetProblem { start: nx.state.clone(), ..p.clone() };
                let mut warm_rep = None;
                let warm_ms = time_it(5, || warm_rep = Some(go(&q2, &ws0))) * 1e3;
                let warm_rep = warm_rep.expect("timed at least once");
                let _ = writeln!(
                    cmp_csv,
                    "{belts},{nv},{name},{iters},{},{cold_ms:.3},{},{},{warm_ms:.3},{}",
                    cold_rep.value, cold_rep.iterations, warm_rep.value, warm_rep.iterations
                );
                println!(
                    "{belts:>2} belts, {name}, {iters} it: cold {:.6} in {cold_ms:.2} ms ({} it), warm {:.6} in {warm_ms:.2} ms ({} it)",
                    cold_rep.value, cold_rep.iterations, warm_rep.value, warm_rep.iterations
                );
                cmp_rows.push((
                    belts,
                    nv,
                    name,
                    iters,
                    cold_rep.value,
                    cold_ms,
                    cold_rep.iterations,
                    warm_rep.value,
                    warm_ms,
                    warm_rep.iterations,
                ));
            }
        }
        let row = (belts, nv, roll * 1e3, grad * 1e3, cold * 1e3, warm * 1e3, median(cold_it), median(warm_it));
        let _ = writeln!(csv, "{belts},100,4,{t},{nv},{:.4},{:.4},{:.3},{:.3},{},{}", row.2, row.3, row.4, row.5, row.6, row.7);
        println!(
            "{belts:>2} belts: rollout {:.3} ms, gradient {:.3} ms, solve cold {:.2} ms ({} it), warm {:.2} ms ({} it)",
            row.2, row.3, row.4, row.6, row.5, row.7
        );
        rows.push(row);
    }
    let mut md = String::from("# Network scaling: rollout, gradient and centralized solve\n\n");
    md += "`cargo run --release --example network_scaling` (chains of belts of 100 volumes x 4 materials, two stations each, \
           90 % of each discharge to the next belt after 2 steps, 30 % of the last one back to the first after 10 steps; \
           horizon 50 steps; the solve is 20 iterations of projected L-BFGS, as in the closed loop; medians of 31 timings \
           (11 for the solves)).\n\n";
    md += "| belts | variables | rollout (ms) | gradient (ms) | solve cold (ms) | solve warm (ms) | iterations cold / warm |\n| --- | --- | --- | --- | --- | --- | --- |\n";
    for r in &rows {
        let _ = writeln!(md, "| {} | {} | {:.3} | {:.3} | {:.2} | {:.2} | {} / {} |", r.0, r.1, r.2, r.3, r.4, r.5, r.6, r.7);
    }
    md +=
        "\n## Speed space against speed changes\n\nThe same problems solved by projected L-BFGS over the speed changes (`NetSolver`, the \
           closed loop's) and by the spectral projected gradient over the speeds (`NetSpeedSolver`, each belt's speeds \
           projected onto its rate-limit polytope), with budgets of 20 and 200 iterations, cold (from holding the \
           speeds) and warm (the next step's problem, from the solver's own plan shifted); value J ($) and median \
           time of 5 solves.\n\n";
    md += "| belts | solver | iterations | cold J | cold (ms) | cold it | warm J | warm (ms) | warm it |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for r in &cmp_rows {
        let _ = writeln!(md, "| {} | {} | {} | {:.5} | {:.2} | {} | {:.5} | {:.2} | {} |", r.0, r.2, r.3, r.4, r.5, r.6, r.7, r.8, r.9);
    }
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(format!("{out}/speed_space.csv"), cmp_csv).unwrap();
    std::fs::write(format!("{out}/results.csv"), csv).unwrap();
    std::fs::write(format!("{out}/report.md"), md).unwrap();
}
