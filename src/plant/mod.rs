//! Plants: what simulates the real line. The controller never reads a plant's state
//! directly; it sees what a camera reports (see the estimation modules).
//!
//! Usage: [`build`] a plant of a formulation (the LCV model itself, [`LcvPlant`], or
//! discrete items, [`ItemPlant`]), then call [`Plant::step`] with the speed and the
//! step's infeed; [`Plant::binned_state`] gives the true state per control volume, for
//! scoring an estimate.

pub(crate) mod items;
mod lcv;

pub use items::{Item, ItemPlant};
pub use lcv::LcvPlant;

use crate::model::{Model, StepAccount};

/// A simulated sorting line advanced one step at a time.
pub trait Plant: Send {
    /// The LCV model the plant is described by (geometry, stations, prices).
    fn model(&self) -> &Model;

    /// Advances one step at speed `r` (volumes per step) with infeed `inflow` (per-step
    /// units, one per material); returns what happened.
    fn step(&mut self, r: f64, inflow: &[f64]) -> &StepAccount;

    /// The true quantity per material and volume (material-major `n*m`), binned as the
    /// LCV state means it.
    fn binned_state(&self, out: &mut [f64]);

    /// The discrete items on the belt, for plants that have them (the camera detects
    /// them); `None` for plants that only have quantities.
    fn items(&self) -> Option<&[Item]> {
        None
    }
}

use crate::error::Result;
use crate::formulation::{Formulation, PlantKind};

/// The plant of `kind` for a formulation, starting from its initial state.
pub fn build(f: &Formulation, kind: PlantKind, seed: u64) -> Result<Box<dyn Plant>> {
    match kind {
        PlantKind::Lcv => Ok(Box::new(LcvPlant::new(f.model(), &f.initial_state()))),
        PlantKind::Items => {
            ItemPlant::check(f)?;
            Ok(Box::new(ItemPlant::new(f, seed)))
        }
    }
}
