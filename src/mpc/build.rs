//! Building the MPC problem of a closed-loop step from a formulation and an estimate
//! (DESIGN.md section 5): horizon, bounds, terminal value, the configured forecast.
//! Everything is allocated once; each step only overwrites the start and the forecast.

use crate::error::Result;
use crate::forecast::{fill_row, ForecastInputs};
use crate::formulation::{Forecast, Formulation};
use crate::infeed::InfeedSeries;
use crate::instance::{Instance, INSTANCE_SCHEMA};
use crate::model::{Model, State};

use super::{Budget, OperatingCosts, Problem};

/// The closed loop's iteration budget per solve when the formulation sets none
/// (`mpc.max_iterations`): 120, against the open-loop default of [`Budget::default`]. The
/// default solver earns the same in closed loop with it as with 200 (paired over 40 seeds)
/// and its slowest solves take about two thirds of the time; the measurement is in
/// `benchmarks/results/default-solver`.
pub const MPC_MAX_ITERATIONS: usize = 120;

/// What every MPC solve of one closed-loop run shares.
#[derive(Clone, Debug)]
pub struct MpcSetup {
    /// The resolved model.
    pub model: Model,
    /// Horizon `T` (steps).
    pub horizon: usize,
    /// The forecast kind.
    pub forecast: Forecast,
    /// Long-run mean infeed per material (per-step units).
    pub mean: Vec<f64>,
    /// Time constant of the `blend` forecast (steps).
    pub blend_steps: f64,
    /// Terminal prices per unit of `x_T` ($/unit), if the formulation asks for them.
    pub terminal: Option<Vec<f64>>,
    /// Budget of one solve.
    pub budget: Budget,
    /// Operating costs in the objective (`[costs]`, `[belt] energy`), `None` when off.
    pub costs: Option<OperatingCosts>,
}

impl MpcSetup {
    /// The setup of formulation `f`; `steps` is the run length (the mean of a schedule or
    /// CSV source is taken over it).
    pub fn from_formulation(f: &Formulation, steps: usize) -> Result<Self> {
        let model = f.model();
        let horizon = f.horizon();
        let mut budget = Budget { max_iterations: MPC_MAX_ITERATIONS, ..Budget::default() };
        if let Some(i) = f.mpc.max_iterations {
            budget.max_iterations = i.max(1);
        }
        if let Some(ms) = f.mpc.max_time_ms {
            budget.max_time = std::time::Duration::from_secs_f64(ms / 1000.0);
        }
        Ok(MpcSetup {
            terminal: f.terminal_weights(&model),
            mean: f.mean_infeed(steps.max(1))?,
            blend_steps: f.mpc.blend_s.unwrap_or(30.0) / model.dt_s,
            forecast: f.mpc.forecast,
            horizon,
            budget,
            costs: OperatingCosts::from_formulation(f),
            model,
        })
    }

    /// A problem of this setup on an empty belt at speed `r` with the mean forecast; the
    /// closed loop then updates it in place with [`Problem::set_start`] and
    /// [`Self::forecast_into`].
    pub fn problem(&self, name: &str, r: f64) -> Problem {
        let (n, m) = (self.model.n_materials(), self.model.n_volumes());
        let mut p = Problem::new(Instance {
            schema: INSTANCE_SCHEMA.into(),
            name: name.into(),
            model: self.model.clone(),
            start: State::empty(n, m, r),
            horizon: self.horizon,
            forecast: vec![self.mean.clone(); self.horizon],
            terminal: self.terminal.clone(),
            start_variance: None,
        });
        p.set_costs(self.costs.clone());
        p
    }

    /// Writes the forecast of `kind` (step-major `T*n`) into `out`: `last` is the last
    /// estimated infeed, `truth` the true series and the step the horizon starts at (only
    /// `oracle` reads it; without it `oracle` falls back to `mean`).
    pub fn forecast_into(&self, kind: Forecast, last: &[f64], truth: Option<(&InfeedSeries, usize)>, out: &mut [f64]) {
        let input = ForecastInputs { mean: &self.mean, last, truth, blend_steps: self.blend_steps };
        for (l, row) in out.chunks_exact_mut(self.mean.len()).enumerate() {
            fill_row(kind, &input, l, row);
        }
    }
}
