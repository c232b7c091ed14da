//! `lcv snapshot`: an MPC instance from a simulation at a given step.

use super::common::{check_output, infeed_csv_input, load_formulation, to_json, write_out};
use crate::error::{Error, Result};
use crate::formulation::Forecast;
use crate::instance::snapshot;

/// Arguments of `lcv snapshot`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Formulation file or built-in name; default `paper-3mat`.
    #[arg(long)]
    pub formulation: Option<String>,
    /// Step at which the state is taken (the plant runs this many steps first).
    #[arg(long)]
    pub at_step: usize,
    /// Constant speed of the run up to the snapshot (m/s); default the initial speed.
    #[arg(long)]
    pub speed: Option<f64>,
    /// Seed; default the formulation's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Forecast (`mean`, `persistence`, `blend`, `zero`, `oracle`); default the formulation's.
    #[arg(long, value_parser = parse_forecast)]
    pub forecast: Option<Forecast>,
    /// Output JSON (`-` for stdout).
    #[arg(long, default_value = "-")]
    pub out: String,
}

/// Parses a forecast name.
pub fn parse_forecast(s: &str) -> std::result::Result<Forecast, String> {
    serde_json::from_value(serde_json::Value::String(s.to_string()))
        .map_err(|_| format!("`{s}`: expected mean, persistence, blend, zero or oracle"))
}

/// Writes the instance.
pub fn run(a: Args) -> Result<()> {
    check_output("--out", &a.out, &[("--formulation", a.formulation.as_deref())])?;
    let f = load_formulation(&a.formulation)?;
    check_output("--out", &a.out, &[("the formulation's infeed.csv", infeed_csv_input(&f).as_deref())])?;
    let v = a.speed.unwrap_or_else(|| f.initial_speed_m_s());
    if !(v.is_finite() && v >= f.belt.speed_min_m_s && v <= f.belt.speed_max_m_s) {
        return Err(Error::invalid(
            "--speed",
            format!("{v} m/s is outside the belt's [{}, {}]", f.belt.speed_min_m_s, f.belt.speed_max_m_s),
        ));
    }
    let inst = snapshot(&f, a.at_step, v, a.seed.unwrap_or(f.seed), a.forecast.unwrap_or(f.mpc.forecast))?;
    write_out(&a.out, &to_json(&inst))
}
