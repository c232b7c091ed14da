//! The network relaxation's certified bound against the best plan the network solvers find
//! (issue 17): bound, gap, LP size, Clarabel's iterations and time on the shipped networks
//! (`formulations/network-2belt.toml`, `network-mrf.toml`) and on chains of 1 and 2 belts
//! like `network_scaling`'s.
//!
//! Each problem starts from the plant after a warm-up of 300 steps at the initial speeds
//! (the spec's generated infeed, seed 7; the chains' constant feed), with the mean infeed
//! as forecast. The best plan is the best of projected L-BFGS over the speed changes
//! (`NetSolver`) and the spectral projected gradient over the speeds (`NetSpeedSolver`),
//! 2000 iterations each, from holding the speeds and from the relaxation's own plan, and
//! that plan itself; the gap is `(bound - best) / |bound|`.
//!
//! `cargo run --release --example network_bound [-- OUT_DIR [T1,T2,..] [NAME,..]]` writes
//! `results.csv` and `README.md` to `OUT_DIR` (default
//! `benchmarks/results/network-bound`); the horizons of the shipped networks default to
//! 30 and 60 steps; `NAME,..` keeps only the cases of those names (`network-2belt`,
//! `network-mrf`, `chain-1`, `chain-2`; default `all`). A fourth argument `scp` also runs
//! the network SCP (`NetScpSolver`, default settings: condensed, L-BFGS warm-up) from the
//! best plan with a budget of 200 iterations, counts its plan in the best, and adds the
//! columns `scp_value` and `scp_s`.

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use lcv::mpc::Budget;
use lcv::network::relax::{net_relaxation_bound, NetRelaxSettings};
use lcv::network::scp::{NetScpSettings, NetScpSolver};
use lcv::network::solver::NetSolver;
use lcv::network::speed::NetSpeedSolver;
use lcv::network::{NetModel, NetPlant, NetProblem, NetworkSpec};

mod common;
use common::chain;

/// The plant after `warm` steps at the initial speeds with external infeed `feed(k)`
/// (`B*n`, belt-major), and the problem of horizon `t` with the mean infeed `mean` (`B`
/// rows of `n`).
fn problem(model: &NetModel, warm: usize, feed: impl Fn(usize) -> Vec<f64>, mean: &[Vec<f64>], t: usize) -> NetProblem {
    let nb = model.n_belts();
    let n = model.n_materials();
    let mut plant = NetPlant::new(model, model.initial_state());
    for k in 0..warm {
        plant.advance(&feed(k), &vec![0.0; nb]);
    }
    let mut ext = vec![0.0; nb * t * n];
    for b in 0..nb {
        for k in 0..t {
            ext[(b * t + k) * n..(b * t + k + 1) * n].copy_from_slice(&mean[b]);
        }
    }
    NetProblem { model: model.clone(), start: plant.state.clone(), ext, horizon: t }
}

fn load() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}

fn main() {
    let out = std::env::args().nth(1).unwrap_or_else(|| "benchmarks/results/network-bound".into());
    let horizons: Vec<usize> =
        std::env::args().nth(2).map(|s| s.split(',').filter_map(|v| v.parse().ok()).collect()).unwrap_or_else(|| vec![30, 60]);
    let only: Option<Vec<String>> = std::env::args().nth(3).filter(|s| s != "all").map(|s| s.split(',').map(str::to_string).collect());
    let with_scp = std::env::args().nth(4).as_deref() == Some("scp");
    let mut cases: Vec<(String, NetProblem)> = Vec::new();
    for name in ["network-2belt", "network-mrf"] {
        let spec = NetworkSpec::load(&format!("formulations/{name}.toml")).expect("shipped network");
        let model = spec.model();
        let (nb, n) = (model.n_belts(), model.n_materials());
        let warm = 300;
        let gen = spec.infeed(warm, 7);
        let feed = |k: usize| (0..nb).flat_map(|b| gen[b][k * n..(k + 1) * n].iter().copied()).collect::<Vec<f64>>();
        for &t in &horizons {
            cases.push((name.to_string(), problem(&model, warm, feed, &spec.mean_infeed(), t)));
        }
    }
    for belts in [1usize, 2] {
        let model = chain(belts);
        let mut mean = vec![vec![0.0; 4]; belts];
        mean[0].fill(0.6);
        let flat: Vec<f64> = mean.iter().flatten().copied().collect();
        cases.push((format!("chain-{belts}"), problem(&model, 300, |_| flat.clone(), &mean, 50)));
    }
    if let Some(only) = &only {
        cases.retain(|(name, _)| only.contains(name));
    }
    let mut csv = String::from(
        "instance,belts,materials,volumes,horizon,plan_vars,lp_vars,lp_rows,lp_nnz,bound,status,clarabel_iterations,clarabel_s,total_s,relaxation_plan_value,lbfgs_hold_value,lbfgs_hold_iterations,lbfgs_relax_value,speed_hold_value,speed_relax_value,best_value,gap_pct,load",
    );
    csv += if with_scp { ",scp_value,scp_s\n" } else { "\n" };
    let mut md = String::from("# Network relaxation: certified bound and gap\n\n");
    md += "`cargo run --release --example network_bound` (`examples/network_bound.rs`). Each problem starts from the plant \
           after 300 steps at the initial speeds (the spec's generated infeed, seed 7; the chains' constant feed of 0.6 per \
           material onto the first belt), the forecast is the mean infeed, energy costs on as shipped (wear off in both specs). \
           The bound is `lcv::network::relax::net_relaxation_bound` (default settings: Clarabel tolerance 1e-8, at most 200 \
           iterations); best is the best of projected L-BFGS over the speed changes (`NetSolver`) and the spectral projected \
           gradient over the speeds (`NetSpeedSolver`), 2000 iterations each, from holding the speeds and from the \
           relaxation's plan, and that plan; gap = (bound - best) / |bound|. Times are wall times on 2 cores \
           shared with other sessions; the load (1, 5, 15 min, before / after the bound; the run itself keeps one core busy) is given next to each.\n\n";
    if with_scp {
        md += "With `scp`: the network SCP (`NetScpSolver`, default settings) also runs from the best of those plans with a \
               budget of 200 iterations, and its plan counts in the best (`scp_value`, `scp_s` in `results.csv`).\n\n";
    }
    md += "| instance | belts | volumes | T | LP vars / rows / nnz | bound ($) | status | Clarabel it | Clarabel (s) | relaxation plan ($) | L-BFGS from hold ($) | speed-space from hold ($) | best ($) | gap | load |\n";
    md += "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for (name, p) in &cases {
        let model = &p.model;
        let vols: Vec<String> = model.belts.iter().map(|b| b.belt.volumes.to_string()).collect();
        let load_before = load();
        let t0 = Instant::now();
        let r = match net_relaxation_bound(p, &NetRelaxSettings { time_limit_s: 1800.0, ..NetRelaxSettings::default() }) {
            Ok(r) => r,
            Err(e) => {
                println!("{name} T {}: {e}", p.horizon);
                continue;
            }
        };
        let total = t0.elapsed().as_secs_f64();
        let budget = Budget { max_iterations: 2000, max_time: Duration::from_secs(600) };
        let mut solver = NetSolver::new(p);
        let hold = solver.solve(p, &vec![0.0; p.n_vars()], &budget);
        let from_relax = solver.solve(p, &r.plan, &budget);
        let mut speed = NetSpeedSolver::new(p);
        let speed_hold = speed.solve(p, &vec![0.0; p.n_vars()], &budget);
        let speed_relax = speed.solve(p, &r.plan, &budget);
        let speed_best = speed_hold.value.max(speed_relax.value);
        let mut best = hold.value.max(from_relax.value).max(r.plan_value).max(speed_best);
        let scp = with_scp.then(|| {
            let plans = [
                (&hold.plan, hold.value),
                (&from_relax.plan, from_relax.value),
                (&speed_hold.plan, speed_hold.value),
                (&speed_relax.plan, speed_relax.value),
            ];
            let start = plans.iter().max_by(|a, b| a.1.total_cmp(&b.1)).map(|x| x.0.clone()).unwrap_or_else(|| r.plan.clone());
            let mut solver = NetScpSolver::new(NetScpSettings::default()).expect("default settings");
            solver.solve(p, &start, &Budget { max_iterations: 200, max_time: Duration::from_secs(600) })
        });
        if let Some(s) = &scp {
            best = best.max(s.value);
        }
        let gap = 100.0 * (r.bound - best) / r.bound.abs();
        let status = format!("{:?}", r.status);
        let ld = format!("{load_before} / {}", load());
        println!(
            "{name} T {}: bound {:.6} ({status}, {} it, {:.1} s; LP {:?}), relaxation plan {:.6}, L-BFGS {:.6} ({} it) / {:.6}, speed-space {:.6} / {:.6}, gap {gap:.3} %, load {ld}",
            p.horizon,
            r.bound,
            r.iterations,
            r.conic_seconds,
            r.size,
            r.plan_value,
            hold.value,
            hold.iterations,
            from_relax.value,
            speed_hold.value,
            speed_relax.value
        );
        if let Some(s) = &scp {
            println!("{name} T {}: SCP from the best plan {:.6} in {:.1} s", p.horizon, s.value, s.time.as_secs_f64());
        }
        let _ = write!(
            csv,
            "{name},{},{},{},{},{},{},{},{},{},{status},{},{:.3},{:.3},{},{},{},{},{},{},{},{:.4},{}",
            model.n_belts(),
            model.n_materials(),
            vols.join("+"),
            p.horizon,
            p.n_vars(),
            r.size.0,
            r.size.1,
            r.size.2,
            r.bound,
            r.iterations,
            r.conic_seconds,
            total,
            r.plan_value,
            hold.value,
            hold.iterations,
            from_relax.value,
            speed_hold.value,
            speed_relax.value,
            best,
            gap,
            ld.replace(',', " ")
        );
        match &scp {
            Some(s) => {
                let _ = writeln!(csv, ",{},{:.3}", s.value, s.time.as_secs_f64());
            }
            None => csv.push('\n'),
        }
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} / {} / {} | {:.6} | {status} | {} | {:.1} | {:.6} | {:.6} | {:.6} | {:.6} | {gap:.3} % | {ld} |",
            model.n_belts(),
            vols.join(" + "),
            p.horizon,
            r.size.0,
            r.size.1,
            r.size.2,
            r.bound,
            r.iterations,
            r.conic_seconds,
            r.plan_value,
            hold.value,
            speed_hold.value,
            best,
        );
    }
    std::fs::create_dir_all(&out).unwrap();
    std::fs::write(format!("{out}/results.csv"), csv).unwrap();
    std::fs::write(format!("{out}/README.md"), md).unwrap();
}
