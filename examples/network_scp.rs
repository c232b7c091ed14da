//! SCP on the joint network problem ([`NetScpSolver`]) in its two subproblem forms
//! (full state and condensed, [`NetForm`]) against the network's projected L-BFGS
//! ([`NetSolver`], the closed loop's solver): value, time and iterations on
//! `formulations/network-2belt.toml` and `network-mrf.toml` (their horizon, mean feed) and on
//! chains of 1, 2, 5 and 10 belts built as `examples/network_scaling.rs` builds them
//! (100 volumes, 4 materials, horizon 50).
//!
//! The start state is the plant after 300 steps at the initial speeds with the mean feed;
//! every solve starts from holding the speeds. L-BFGS runs with 20 iterations (the closed
//! loop's budget) and 200; SCP with the same budgets (its L-BFGS warm-up gets the budget,
//! then SCP gets it again), one solve each, within a deadline per solve (`FULL_SECONDS` for
//! the full-state form, `CONDENSED_SECONDS` for the condensed one). The full-state form is
//! run on the formulations and on chains of at most `MAX_CHAIN` belts; longer chains get the
//! size of its first subproblem only.
//!
//! `cargo run --release --example network_scp [-- OUT_DIR [MAX_CHAIN [CASE]]]` writes
//! `results.csv` and `README.md` to `OUT_DIR` (default `benchmarks/results/network-scp`);
//! `MAX_CHAIN` defaults to 2; `CASE` runs only the case of that name (for a quick look).

use std::fmt::Write as _;
use std::time::{Duration, Instant};

use lcv::mpc::Budget;
use lcv::network::scp::{NetForm, NetNominal, NetScpSettings, NetScpSolver, NetSubproblem};
use lcv::network::solver::NetSolver;
use lcv::network::{NetModel, NetPlant, NetProblem, NetworkSpec};

mod common;
use common::chain;

/// The problem of `model` over `t` steps with the constant external feed `mean` (per belt
/// and material), from the plant after 300 steps at the initial speeds.
fn problem(model: &NetModel, mean: &[Vec<f64>], t: usize) -> NetProblem {
    let (nb, n) = (model.n_belts(), model.n_materials());
    let e: Vec<f64> = mean.iter().flatten().copied().collect();
    let mut plant = NetPlant::new(model, model.initial_state());
    for _ in 0..300 {
        plant.advance(&e, &vec![0.0; nb]);
    }
    let mut ext = vec![0.0; nb * t * n];
    for (b, m) in mean.iter().enumerate() {
        for k in 0..t {
            ext[(b * t + k) * n..(b * t + k + 1) * n].copy_from_slice(m);
        }
    }
    NetProblem { model: model.clone(), start: plant.state.clone(), ext, horizon: t }
}

/// Deadline of one full-state SCP solve (s): beyond it the solve returns its best plan so
/// far with status `TimeLimit`.
const FULL_SECONDS: u64 = 60;

/// Deadline of one condensed SCP solve (s).
const CONDENSED_SECONDS: u64 = 60;

struct Row {
    case: String,
    belts: usize,
    vars: usize,
    solver: &'static str,
    budget: usize,
    value: f64,
    ms: f64,
    iterations: usize,
    scp_iterations: usize,
    accepted: usize,
    qp: (usize, usize, usize),
    conic_ms: f64,
    conic_iterations: usize,
    status: String,
}

fn main() {
    let mut args = std::env::args().skip(1);
    let out = args.next().unwrap_or_else(|| "benchmarks/results/network-scp".into());
    let max_chain: usize = args.next().map_or(2, |s| s.parse().expect("MAX_CHAIN is a number"));
    let only = args.next();
    let load_start = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load_start = load_start.split_whitespace().take(3).collect::<Vec<_>>().join(" ");
    let mut cases: Vec<(String, NetModel, Vec<Vec<f64>>, usize)> = Vec::new();
    for name in ["network-2belt", "network-mrf"] {
        let spec = NetworkSpec::load(&format!("formulations/{name}.toml")).expect("shipped network");
        cases.push((name.to_string(), spec.model(), spec.mean_infeed(), spec.mpc.horizon_steps));
    }
    for belts in [1usize, 2, 5, 10] {
        let model = chain(belts);
        let mut mean = vec![vec![0.0; 4]; belts];
        mean[0].fill(0.6);
        cases.push((format!("chain-{belts}"), model, mean, 50));
    }
    let mut rows = Vec::new();
    let mut sizes = Vec::new();
    for (case, model, mean, t) in &cases {
        if only.as_ref().is_some_and(|o| o != case) {
            continue;
        }
        let p = problem(model, mean, *t);
        let hold = vec![0.0; p.n_vars()];
        let full = !(case.starts_with("chain-") && model.n_belts() > max_chain);
        if !full {
            // The size of the full-state form's first subproblem only.
            let mut nom = NetNominal::new(&p);
            nom.compute(&p, &hold);
            let mut sub = NetSubproblem::new(&p, 1e-4, 100);
            sub.assemble(&p, &nom, 0.3, 0.0);
            println!("{case}: full-state SCP not run; its subproblem has {:?} (variables, rows, nonzeros)", sub.size());
            sizes.push((case.clone(), model.n_belts(), p.n_vars(), sub.size()));
        }
        for iters in [20usize, 200] {
            let budget = Budget { max_iterations: iters, max_time: Duration::from_secs(600) };
            // L-BFGS: median of 5 solves.
            let mut times = Vec::new();
            let mut rep = None;
            for _ in 0..5 {
                let t0 = Instant::now();
                rep = Some(NetSolver::new(&p).solve(&p, &hold, &budget));
                times.push(t0.elapsed().as_secs_f64() * 1e3);
            }
            times.sort_by(f64::total_cmp);
            let rep = rep.expect("solved");
            rows.push(Row {
                case: case.clone(),
                belts: model.n_belts(),
                vars: p.n_vars(),
                solver: "lbfgs",
                budget: iters,
                value: rep.value,
                ms: times[2],
                iterations: rep.iterations,
                scp_iterations: 0,
                accepted: 0,
                qp: (0, 0, 0),
                conic_ms: 0.0,
                conic_iterations: 0,
                status: format!("{:?}", rep.status),
            });
            // SCP in each form: one solve (the subproblem's pattern is built inside it).
            let mut forms = vec![(NetForm::Condensed, "scp-condensed", CONDENSED_SECONDS)];
            if full {
                forms.insert(0, (NetForm::FullState, "scp-full-state", FULL_SECONDS));
            }
            let n_forms = forms.len();
            for (form, solver, secs) in forms {
                let mut scp = NetScpSolver::new(NetScpSettings { form, ..NetScpSettings::default() }).expect("valid settings");
                let t0 = Instant::now();
                let rep = scp.solve(&p, &hold, &Budget { max_time: Duration::from_secs(secs), ..budget });
                let ms = t0.elapsed().as_secs_f64() * 1e3;
                let s = &scp.stats;
                rows.push(Row {
                    case: case.clone(),
                    belts: model.n_belts(),
                    vars: p.n_vars(),
                    solver,
                    budget: iters,
                    value: rep.value,
                    ms,
                    iterations: rep.iterations,
                    scp_iterations: s.iterations,
                    accepted: s.accepted,
                    qp: s.size,
                    conic_ms: s.conic_seconds * 1e3,
                    conic_iterations: s.conic_iterations,
                    status: format!("{:?}", rep.status),
                });
            }
            for r in &rows[rows.len() - 1 - n_forms..] {
                println!(
                    "{:<14} {:>2} belts {:>5} vars {:<5} budget {:>3}: J {:.6} in {:.1} ms ({} it, scp {} it / {} accepted, qp {:?}, clarabel {:.1} ms, {} ipm it) {}",
                    r.case, r.belts, r.vars, r.solver, r.budget, r.value, r.ms, r.iterations, r.scp_iterations, r.accepted, r.qp, r.conic_ms, r.conic_iterations, r.status
                );
            }
        }
    }
    let load = std::fs::read_to_string("/proc/loadavg").unwrap_or_default();
    let load = load.split_whitespace().take(3).collect::<Vec<_>>().join(" ");
    let mut csv = String::from(
        "case,belts,vars,solver,iterations_budget,value,ms,iterations,scp_iterations,accepted,qp_vars,qp_rows,qp_nnz,conic_ms,status\n",
    );
    for r in &rows {
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{:.3},{},{},{},{},{},{},{:.3},{}",
            r.case,
            r.belts,
            r.vars,
            r.solver,
            r.budget,
            r.value,
            r.ms,
            r.iterations,
            r.scp_iterations,
            r.accepted,
            r.qp.0,
            r.qp.1,
            r.qp.2,
            r.conic_ms,
            r.status
        );
    }
    let mut md = String::from("# SCP on the joint network problem against projected L-BFGS\n\n");
    let _ = write!(
        md,
        "`cargo run --release --example network_scp` (load average {load} at the end of the run: the times are wall times on a \
         shared 2-core machine). The start state is the plant after 300 steps at the initial speeds with the mean feed; every \
         solve starts from holding the speeds. `lbfgs` is the network's projected L-BFGS (`NetSolver`, the closed loop's \
         solver; median of 5 solves), `scp` is `NetScpSolver` with default settings (its L-BFGS warm-up with the budget, \
         then up to the budget of SCP iterations, within a deadline of {FULL_SECONDS} s; one solve). The formulations use their own horizon (150 steps) and mean \
         feed; the chains are those of `examples/network_scaling.rs` (100 volumes, 4 materials, horizon 50). QP: variables, \
         rows and nonzeros of the full-state subproblem.\n\n"
    );
    md += "| case | belts | variables | solver | budget | J ($) | time (ms) | iterations | SCP it / accepted | QP vars / rows / nnz | Clarabel (ms) | status |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n";
    for r in &rows {
        let (scp, qp, conic) = if r.solver != "lbfgs" {
            (
                format!("{} / {}", r.scp_iterations, r.accepted),
                format!("{} / {} / {}", r.qp.0, r.qp.1, r.qp.2),
                format!("{:.1}", r.conic_ms),
            )
        } else {
            ("".into(), "".into(), "".into())
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {:.6} | {:.1} | {} | {} | {} | {} | {} |",
            r.case, r.belts, r.vars, r.solver, r.budget, r.value, r.ms, r.iterations, scp, qp, conic, r.status
        );
    }
    if !sizes.is_empty() {
        md += "\nLonger chains, SCP not run (`MAX_CHAIN` = ";
        let _ = write!(md, "{max_chain}");
        md += "): the size of its first subproblem (from holding the speeds). The factorisation's front holds every belt's \
               state of one step and every earlier speed deviation, so its time grows much faster than the size (see \
               `formulations/CONVEX.md`, \"SCP on a network\").\n\n| case | belts | variables | QP vars / rows / nnz |\n| --- | --- | --- | --- |\n";
        for (case, belts, vars, (a, b, c)) in &sizes {
            let _ = writeln!(md, "| {case} | {belts} | {vars} | {a} / {b} / {c} |");
        }
    }
    std::fs::create_dir_all(&out).expect("output directory");
    std::fs::write(format!("{out}/results.csv"), csv).expect("write results.csv");
    std::fs::write(format!("{out}/README.md"), md).expect("write README.md");
}
