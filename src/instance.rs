//! MPC instances: one planning problem as a self-contained JSON document, so a plan can
//! be scored, shared and solved by outside tools (schema in `formulations/README.md`).
//!
//! Usage: [`snapshot`] a simulation at a step, or read a document with
//! [`Instance::from_json_str`]; [`Instance::score`] rolls a plan out on the true model
//! (`lcv snapshot`, `lcv rollout`).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::forecast::{forecast, ForecastInputs};
use crate::formulation::{show, Forecast, Formulation, MAX_PRICE, MAX_QUANTITY, MAX_STEPS};
use crate::model::{rollout, rollout_traced, Model, RolloutTrace, State, Workspace};
use crate::plant::{LcvPlant, Plant};

/// Version tag of the instance schema.
pub const INSTANCE_SCHEMA: &str = "lcv-instance/1";

/// One MPC problem in per-step units (DESIGN.md section 5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Instance {
    /// Always [`INSTANCE_SCHEMA`].
    pub schema: String,
    /// Where it came from (`paper-3mat@step120`).
    pub name: String,
    /// The resolved model.
    pub model: Model,
    /// State at the start of the horizon (estimate or truth) and current speed.
    pub start: State,
    /// Horizon `T` (steps).
    pub horizon: usize,
    /// Infeed forecast: `T` rows of one value per material (per-step units).
    pub forecast: Vec<Vec<f64>>,
    /// Terminal price per unit of `x_T` (material-major `n*m`), if any ($/unit).
    #[serde(default)]
    pub terminal: Option<Vec<f64>>,
    /// Variance of each entry of `start.x` (units^2, material-major `n*m`) when the start
    /// is an estimate: the diagonal of the filter's covariance, for risk-aware solvers.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub start_variance: Option<Vec<f64>>,
}

impl Instance {
    /// Checks sizes, ranges and finiteness; errors name the field.
    pub fn validate(&self) -> Result<()> {
        if self.schema != INSTANCE_SCHEMA {
            return Err(Error::invalid("schema", format!("`{}`, expected `{INSTANCE_SCHEMA}`", self.schema)));
        }
        self.model.validate("model")?;
        self.check_magnitudes()?;
        let (n, nm) = (self.model.n_materials(), self.model.state_len());
        if self.start.x.len() != nm {
            return Err(Error::invalid("start.x", format!("{} values, expected materials x volumes = {nm}", self.start.x.len())));
        }
        if let Some((j, v)) = self.start.x.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0 && **v <= MAX_QUANTITY)) {
            return Err(Error::invalid(format!("start.x[{j}]"), format!("{} must be finite, >= 0 and at most {MAX_QUANTITY:e}", show(*v))));
        }
        let b = &self.model.belt;
        if !(self.start.r >= b.r_min && self.start.r <= b.r_max) {
            return Err(Error::invalid("start.r", format!("{} is outside [{}, {}]", self.start.r, b.r_min, b.r_max)));
        }
        if self.horizon == 0 || self.forecast.len() != self.horizon {
            return Err(Error::invalid(
                "forecast",
                format!("{} rows for horizon {} (need one per step, horizon >= 1)", self.forecast.len(), self.horizon),
            ));
        }
        if n.saturating_mul(self.model.n_volumes()).saturating_mul(self.horizon) > crate::formulation::MAX_STATE_HORIZON {
            return Err(Error::invalid(
                "horizon",
                format!("materials x volumes x horizon exceeds {}", crate::formulation::MAX_STATE_HORIZON),
            ));
        }
        for (l, row) in self.forecast.iter().enumerate() {
            if row.len() != n {
                return Err(Error::invalid(format!("forecast[{l}]"), format!("{} values, expected {n}", row.len())));
            }
            if let Some((i, v)) = row.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0 && **v <= MAX_QUANTITY)) {
                return Err(Error::invalid(
                    format!("forecast[{l}][{i}]"),
                    format!("{} must be finite, >= 0 and at most {MAX_QUANTITY:e}", show(*v)),
                ));
            }
        }
        if let Some(v) = &self.start_variance {
            if v.len() != nm {
                return Err(Error::invalid("start_variance", format!("{} values, expected {nm}", v.len())));
            }
            let hi = MAX_QUANTITY * MAX_QUANTITY;
            if let Some((j, x)) = v.iter().enumerate().find(|(_, x)| !(x.is_finite() && **x >= 0.0 && **x <= hi)) {
                return Err(Error::invalid(
                    format!("start_variance[{j}]"),
                    format!("{} must be finite, >= 0 and at most {hi:e}", show(*x)),
                ));
            }
        }
        if let Some(t) = &self.terminal {
            if t.len() != nm {
                return Err(Error::invalid("terminal", format!("{} values, expected {nm}", t.len())));
            }
            if let Some((j, v)) = t.iter().enumerate().find(|(_, v)| !(v.is_finite() && v.abs() <= MAX_PRICE)) {
                return Err(Error::invalid(
                    format!("terminal[{j}]"),
                    format!("{} is not a finite price within [-{MAX_PRICE:e}, {MAX_PRICE:e}]", show(*v)),
                ));
            }
        }
        Ok(())
    }

    /// The plausible ranges of the model's prices and capacities (the formulation's, see
    /// `formulations/README.md`): prices within [`MAX_PRICE`] $/unit, capacities at most
    /// [`MAX_QUANTITY`] per step.
    fn check_magnitudes(&self) -> Result<()> {
        let e = &self.model.economics;
        let prices = e.price.iter().enumerate().map(|(i, v)| (format!("model.economics.price[{i}]"), *v));
        let costs = e.opportunity_cost.iter().enumerate().map(|(i, v)| (format!("model.economics.opportunity_cost[{i}]"), *v));
        for (field, v) in prices.chain(costs).chain([("model.economics.tipping_fee".to_string(), e.tipping_fee)]) {
            if v.abs() > MAX_PRICE {
                return Err(Error::invalid(
                    field,
                    format!("{} is outside the plausible range [-{MAX_PRICE:e}, {MAX_PRICE:e}] $/unit", show(v)),
                ));
            }
        }
        for (k, st) in self.model.belt.stations.iter().enumerate() {
            if st.capacity > MAX_QUANTITY {
                return Err(Error::invalid(
                    format!("model.belt.stations[{k}].capacity"),
                    format!("{} per step is beyond the plausible limit {MAX_QUANTITY:e}", show(st.capacity)),
                ));
            }
        }
        Ok(())
    }

    /// Parses and validates an instance from JSON; `origin` names it in errors (a document
    /// of another schema, e.g. a timing set, is named as such).
    pub fn from_json_str(text: &str, origin: &str) -> Result<Self> {
        let inst: Instance = serde_json::from_str(text).map_err(|e| match schema_of(text) {
            Some(s) if s != INSTANCE_SCHEMA => {
                Error::invalid("schema", format!("{origin} is a `{s}` document, not an instance (`{INSTANCE_SCHEMA}`)"))
            }
            _ => Error::parse(origin, e),
        })?;
        inst.validate()?;
        Ok(inst)
    }

    /// The forecast as one step-major slice (`T*n`).
    pub fn forecast_flat(&self) -> Vec<f64> {
        self.forecast.iter().flatten().copied().collect()
    }

    /// Checks a plan `u` (one speed change per step) against the instance.
    pub fn check_plan(&self, u: &[f64]) -> Result<()> {
        if u.len() != self.horizon {
            return Err(Error::invalid("controls", format!("{} speed changes for horizon {}", u.len(), self.horizon)));
        }
        let b = &self.model.belt;
        if let Some((l, v)) = u.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= b.u_min - 1e-12 && **v <= b.u_max + 1e-12)) {
            return Err(Error::invalid(format!("controls[{l}]"), format!("{v} is outside [{}, {}]", b.u_min, b.u_max)));
        }
        Ok(())
    }

    /// Scores `u` on the true model: the objective `J` ($).
    pub fn score(&self, u: &[f64], ws: &mut Workspace) -> f64 {
        rollout(&self.model, &self.start, u, &self.forecast_flat(), self.terminal.as_deref(), ws)
    }

    /// Scores `u` and records every step.
    pub fn score_traced(&self, u: &[f64]) -> RolloutTrace {
        let mut ws = Workspace::new(&self.model);
        rollout_traced(&self.model, &self.start, u, &self.forecast_flat(), self.terminal.as_deref(), &mut ws)
    }
}

/// The `schema` tag of a JSON document (`lcv-instance/1`, `lcv-timing-set/2`, ...), if it
/// is an object with a string `schema`: tells a user which document was given where
/// another was expected.
pub fn schema_of(text: &str) -> Option<String> {
    #[derive(Deserialize)]
    struct Tag {
        schema: String,
    }
    serde_json::from_str::<Tag>(text).ok().map(|t| t.schema)
}

/// The instance of formulation `f` at step `at_step` of a run at constant speed
/// `speed_m_s` on the infeed of `seed`, with the forecast `kind` (the truth for `oracle`).
pub fn snapshot(f: &Formulation, at_step: usize, speed_m_s: f64, seed: u64, kind: Forecast) -> Result<Instance> {
    if at_step > MAX_STEPS {
        return Err(Error::invalid("at_step", format!("{at_step} is beyond the limit {MAX_STEPS}")));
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
    let inst = Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: format!("{}@step{at_step}", f.name),
        terminal: f.terminal_weights(&model),
        start: State { x: plant.x().to_vec(), r },
        horizon,
        forecast: forecast(kind, &inputs, horizon),
        start_variance: None,
        model,
    };
    let plausible = |v: &f64| v.is_finite() && v.abs() <= MAX_QUANTITY;
    if !(inst.start.x.iter().all(plausible) && inst.forecast.iter().flatten().all(plausible)) {
        return Err(Error::Failed(format!(
            "the snapshot of {} at step {at_step} has a quantity that is not finite or beyond {MAX_QUANTITY:e}",
            f.name
        )));
    }
    Ok(inst)
}
