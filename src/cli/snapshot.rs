//! `lcv snapshot`: an MPC instance from a simulation at a given step.

use super::common::{load_formulation, to_json, write_out};
use crate::error::{Error, Result};
use crate::forecast::{forecast, ForecastInputs};
use crate::formulation::{Forecast, MAX_STEPS};
use crate::instance::{Instance, INSTANCE_SCHEMA};
use crate::model::State;
use crate::plant::{LcvPlant, Plant};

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

/// Builds the instance of a formulation at step `at_step` of a constant-speed run.
pub fn snapshot(f: &crate::formulation::Formulation, at_step: usize, speed_m_s: f64, seed: u64, kind: Forecast) -> Result<Instance> {
    if at_step > MAX_STEPS {
        return Err(Error::invalid("--at-step", format!("{at_step} is beyond the limit {MAX_STEPS}")));
    }
    let model = f.model();
    let horizon = f.horizon();
    let infeed = f.infeed_series(at_step + horizon, seed)?;
    let r = model.r_from_speed(speed_m_s);
    let mut plant = LcvPlant::new(model.clone(), &f.initial_state());
    for k in 0..at_step {
        plant.step(r, infeed.at(k));
    }
    let mean = f.mean_infeed(at_step + horizon)?;
    let last = if at_step > 0 { infeed.at(at_step - 1).to_vec() } else { mean.clone() };
    let inputs = ForecastInputs {
        mean: &mean,
        last: &last,
        truth: Some((&infeed, at_step)),
        blend_steps: f.mpc.blend_s.unwrap_or(30.0) / model.dt_s,
    };
    Ok(Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: format!("{}@step{at_step}", f.name),
        terminal: f.terminal_weights(&model),
        start: State { x: plant.x().to_vec(), r },
        horizon,
        forecast: forecast(kind, &inputs, horizon),
        model,
    })
}

/// Writes the instance.
pub fn run(a: Args) -> Result<()> {
    let f = load_formulation(&a.formulation)?;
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
