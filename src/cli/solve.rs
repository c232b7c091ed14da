//! `lcv solve`: one MPC instance solved by a named solver.

use std::time::Duration;

use super::common::to_json;
use crate::error::{Error, Result};
use crate::instance::Instance;
use crate::mpc::{Budget, Problem};

/// Largest `--max-time-ms`: one day (ms).
pub const MAX_TIME_MS: f64 = 86_400_000.0;

/// Arguments of `lcv solve`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Instance JSON (from `lcv snapshot`).
    #[arg(long, required_unless_present = "list")]
    pub instance: Option<String>,
    /// Print the solver names with a one-line description each, and exit.
    #[arg(long, conflicts_with = "instance")]
    pub list: bool,
    /// Solver name (see `lcv solve --list`).
    #[arg(long, default_value = crate::solvers::DEFAULT_SOLVER)]
    pub solver: String,
    /// Solver settings as a JSON object, e.g. '{"restarts": 2}'.
    #[arg(long)]
    pub settings: Option<String>,
    /// Iteration budget.
    #[arg(long, default_value_t = 200)]
    pub max_iterations: usize,
    /// Wall-time budget (ms).
    #[arg(long, default_value_t = 60_000.0)]
    pub max_time_ms: f64,
    /// Print the whole report (with the plan) as JSON.
    #[arg(long)]
    pub json: bool,
}

/// The registered solvers, one a line: name, then its description (`crate::solvers::SOLVERS`).
pub fn solver_list() -> String {
    let width = crate::solvers::SOLVERS.iter().map(|(n, _)| n.len()).max().unwrap_or(0);
    crate::solvers::SOLVERS.iter().map(|(n, d)| format!("{n:<width$}  {d}\n")).collect()
}

/// Solves and prints value, status, iterations, time and the bound if any. A solver that
/// refuses the instance ([`crate::mpc::Status::InvalidInput`]) is bad input naming `--instance`.
pub fn run(a: Args) -> Result<()> {
    if a.list {
        print!("{}", solver_list());
        return Ok(());
    }
    let path = a.instance.as_deref().ok_or_else(|| Error::invalid("--instance", "missing: give the instance JSON"))?;
    let text = crate::io::read_text(path)?;
    let inst = Instance::from_json_str(&text, path)?;
    let settings = match &a.settings {
        Some(s) => match serde_json::from_str::<serde_json::Value>(s) {
            Ok(serde_json::Value::Object(m)) => m,
            _ => return Err(Error::invalid("--settings", "must be a JSON object")),
        },
        None => crate::solvers::Settings::new(),
    };
    if !(a.max_time_ms.is_finite() && a.max_time_ms > 0.0 && a.max_time_ms <= MAX_TIME_MS) {
        return Err(Error::invalid(
            "--max-time-ms",
            format!("{} must be in (0, {MAX_TIME_MS}] ms", crate::formulation::show(a.max_time_ms)),
        ));
    }
    let mut solver = crate::solvers::build(&a.solver, &settings)?;
    let problem = Problem::new(inst);
    let budget = Budget { max_iterations: a.max_iterations.max(1), max_time: Duration::from_secs_f64(a.max_time_ms / 1000.0) };
    let start = vec![0.0; problem.n_vars()];
    let rep = solver.solve(&problem, &start, &budget);
    if let crate::mpc::Status::InvalidInput(why) = &rep.status {
        // The solver refused the instance (too large for it, or out of its settings' range).
        return Err(Error::invalid("--instance", format!("{} refused {path}: {why}", a.solver)));
    }
    if a.json {
        print!("{}", to_json(&rep));
        return Ok(());
    }
    println!("solver      {}", a.solver);
    println!("value       {:.6} $", rep.value);
    println!("status      {}", rep.status);
    println!("iterations  {}", rep.iterations);
    println!("evaluations {} ({} gradients)", rep.evaluations, rep.gradient_evaluations);
    println!("time        {:.3} ms", rep.wall_time.as_secs_f64() * 1e3);
    if let Some(b) = rep.bound {
        println!("bound       {b:.6} $ (gap {:.3} %)", 100.0 * (b - rep.value) / b.abs().max(1e-12));
    }
    Ok(())
}
