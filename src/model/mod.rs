//! The LCV step model (DESIGN.md sections 1-3): belt, stations, prices, one step and rollouts.
//!
//! Everything here is in *per-step units*: quantities in the formulation's unit (items or
//! kg), speeds `r` in control volumes per step, capacities per step. The conversion from
//! physical units (m, s, m/s, per minute) happens once, in [`crate::formulation`].
//!
//! Usage: get a [`Model`] and a start [`State`] from a formulation
//! (`Formulation::model`, `Formulation::initial_state`), then either step one belt with
//! [`Belt::step`] (it fills a [`StepAccount`] and returns the step value) or score a whole
//! plan of speed changes with [`rollout`] and a [`Workspace`] allocated once.

mod account;
mod belt;
mod rollout;
mod state;

pub use account::StepAccount;
pub(crate) use belt::{discharged, remaining_fraction};
pub use belt::{Belt, InfeedMode, Station};
pub use rollout::{rollout, rollout_traced, RolloutTrace, Workspace};
pub use state::State;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Prices of the value function of DESIGN.md section 3, per unit of quantity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Economics {
    /// `rho_i`: revenue per unit of sorted material `i` ($/unit).
    pub price: Vec<f64>,
    /// `o_i`: cost per unit of targeted material `i` that leaves the belt unsorted ($/unit).
    pub opportunity_cost: Vec<f64>,
    /// `tau`: revenue per unit of material taken in at the infeed ($/unit, tipping fee).
    pub tipping_fee: f64,
}

/// The complete resolved model of one sorting line in per-step units.
///
/// A line of several belts would hold several [`Belt`]s and transfers between them; the
/// solvers only ever see a flat control vector and its bounds (see `crate::mpc`), so they
/// would not change.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Model {
    /// Material names, index `i` of the state blocks.
    pub materials: Vec<String>,
    /// The belt: volumes, stations, infeed mode, speed bounds.
    pub belt: Belt,
    /// Prices of the step value.
    pub economics: Economics,
    /// Length of one control volume (m); for reporting speeds in m/s.
    pub dx_m: f64,
    /// Length of one time step (s).
    pub dt_s: f64,
}

impl Model {
    /// Number of materials `n`.
    pub fn n_materials(&self) -> usize {
        self.materials.len()
    }

    /// Number of control volumes `m`.
    pub fn n_volumes(&self) -> usize {
        self.belt.volumes
    }

    /// Length `n*m` of the material part of the state.
    pub fn state_len(&self) -> usize {
        self.n_materials() * self.n_volumes()
    }

    /// Whether some station targets material `i` (only targeted material can be "missed").
    pub fn is_targeted(&self, i: usize) -> bool {
        self.belt.stations.iter().any(|s| s.material == i)
    }

    /// Converts a belt speed in m/s to volumes per step.
    pub fn r_from_speed(&self, v_m_s: f64) -> f64 {
        v_m_s * self.dt_s / self.dx_m
    }

    /// Converts a speed in volumes per step to m/s.
    pub fn speed_from_r(&self, r: f64) -> f64 {
        r * self.dx_m / self.dt_s
    }

    /// Checks the invariants every step relies on; `prefix` names the enclosing document
    /// in errors (e.g. `"model"`).
    pub fn validate(&self, prefix: &str) -> Result<()> {
        let n = self.n_materials();
        let bad = |field: &str, reason: String| Err(Error::invalid(format!("{prefix}.{field}"), reason));
        if n == 0 {
            return bad("materials", "at least one material is required".into());
        }
        if !(self.dx_m.is_finite() && self.dx_m > 0.0) {
            return bad("dx_m", format!("{} must be a positive number", self.dx_m));
        }
        if !(self.dt_s.is_finite() && self.dt_s > 0.0) {
            return bad("dt_s", format!("{} must be a positive number", self.dt_s));
        }
        let e = &self.economics;
        if e.price.len() != n || e.opportunity_cost.len() != n {
            return bad("economics", format!("price and opportunity_cost need {n} entries, one per material"));
        }
        for (i, (&p, &o)) in e.price.iter().zip(&e.opportunity_cost).enumerate() {
            if !p.is_finite() {
                return bad(&format!("economics.price[{i}]"), format!("{p} is not a finite number"));
            }
            if !o.is_finite() {
                return bad(&format!("economics.opportunity_cost[{i}]"), format!("{o} is not a finite number"));
            }
        }
        if !e.tipping_fee.is_finite() {
            return bad("economics.tipping_fee", format!("{} is not a finite number", e.tipping_fee));
        }
        self.belt.validate(&format!("{prefix}.belt"), n)
    }
}
