//! `lcv infeed`: the infeed realisation of a formulation as CSV.

use super::common::{check_output, infeed_csv_input, load_formulation, steps_for_hours, write_out};
use crate::error::Result;
use crate::infeed::write_csv;

/// Arguments of `lcv infeed`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Formulation file or built-in name; default `paper-3mat`.
    #[arg(long)]
    pub formulation: Option<String>,
    /// Simulated time (h).
    #[arg(long, default_value_t = 1.0)]
    pub hours: f64,
    /// Seed; default the formulation's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output CSV (`-` for stdout), in the formulation's units (per metre or per minute).
    #[arg(long, default_value = "-")]
    pub out: String,
}

/// Generates and writes the series.
pub fn run(a: Args) -> Result<()> {
    check_output("--out", &a.out, &[("--formulation", a.formulation.as_deref())])?;
    let f = load_formulation(&a.formulation)?;
    check_output("--out", &a.out, &[("the formulation's infeed.csv", infeed_csv_input(&f).as_deref())])?;
    let steps = steps_for_hours(&f, a.hours)?;
    let series = f.infeed_series(steps, a.seed.unwrap_or(f.seed))?;
    let names: Vec<String> = f.materials.iter().map(|m| m.name.clone()).collect();
    write_out(&a.out, &write_csv(&series, &names, f.infeed_scale(), f.belt.step_s))
}
