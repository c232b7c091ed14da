//! `lcv soak`: a long closed loop with injected faults (`crate::soak`), checked every step;
//! exits 1 if any check failed, after writing the summary.

use std::time::Duration;

use crate::error::{Error, Result};
use crate::formulation::Formulation;
use crate::soak::{run as run_soak, FaultRates, SoakConfig};

/// Arguments of `lcv soak`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Formulation file or built-in name (its item plant and camera are used).
    #[arg(long, default_value = "paper-3mat")]
    pub formulation: String,
    /// Simulated hours.
    #[arg(long, default_value_t = 24.0)]
    pub hours: f64,
    /// Seed of the line and of the fault schedule; default the formulation's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// The MPC's solver.
    #[arg(long, default_value = crate::solvers::DEFAULT_SOLVER)]
    pub solver: String,
    /// The controller's per-step deadline (ms); the hanging solver sleeps twice as long.
    #[arg(long, default_value_t = 200.0)]
    pub deadline_ms: f64,
    /// Write the summary (JSON) here as well as printing it.
    #[arg(long)]
    pub out: Option<String>,
}

/// Runs the soak and prints (and writes) its summary.
pub fn run(a: Args) -> Result<()> {
    if !(a.deadline_ms.is_finite() && a.deadline_ms > 0.0 && a.deadline_ms <= 60_000.0) {
        return Err(Error::invalid("--deadline-ms", format!("{} must be in (0, 60000] ms", a.deadline_ms)));
    }
    if let Some(out) = &a.out {
        crate::io::check_output_file("--out", out, &[("--formulation", &a.formulation)])?;
    }
    crate::solvers::by_name(&a.solver)?;
    let f = Formulation::load(&a.formulation)?;
    if let (Some(out), Some(csv)) = (&a.out, super::common::infeed_csv_input(&f)) {
        crate::io::check_output_file("--out", out, &[("the formulation's infeed.csv", &csv)])?;
    }
    let cfg = SoakConfig {
        seed: a.seed.unwrap_or(f.seed),
        formulation: f,
        hours: a.hours,
        solver: a.solver,
        deadline: Duration::from_secs_f64(a.deadline_ms / 1e3),
        rates: FaultRates::default(),
    };
    let s = run_soak(&cfg)?;
    let text = serde_json::to_string_pretty(&s).expect("serialisable") + "\n";
    if let Some(out) = &a.out {
        crate::io::write_atomic(out, text.as_bytes())?;
    }
    print!("{text}");
    let growth = match (s.rss_kb_per_hour.first(), s.rss_kb_per_hour.last()) {
        (Some(a), Some(b)) => b.saturating_sub(*a),
        _ => 0,
    };
    if s.unanswered_faults > 0 || s.bad_commands > 0 || s.max_mass_balance_error > 1e-9 || growth > 64 * 1024 {
        return Err(Error::Failed(format!(
            "soak checks failed: {} unanswered faults, {} bad commands, mass balance error {:e}, memory growth {growth} kB",
            s.unanswered_faults, s.bad_commands, s.max_mass_balance_error
        )));
    }
    Ok(())
}
