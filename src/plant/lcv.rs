//! The LCV model used as the plant.

use super::Plant;
use crate::model::{Model, State, StepAccount, Workspace};

/// The LCV step model as a plant: the state the model predicts is the truth.
#[derive(Clone, Debug)]
pub struct LcvPlant {
    model: Model,
    ws: Workspace,
}

impl LcvPlant {
    /// A plant of `model` starting from `start` (its speed is ignored: the caller drives).
    pub fn new(model: Model, start: &State) -> Self {
        let mut ws = Workspace::new(&model);
        ws.x.copy_from_slice(&start.x);
        LcvPlant { model, ws }
    }

    /// The current true state (material-major `n*m`).
    pub fn x(&self) -> &[f64] {
        &self.ws.x
    }
}

impl Plant for LcvPlant {
    fn model(&self) -> &Model {
        &self.model
    }

    fn step(&mut self, r: f64, inflow: &[f64]) -> &StepAccount {
        self.ws.step(&self.model, r, inflow);
        &self.ws.acc
    }

    fn binned_state(&self, out: &mut [f64]) {
        out.copy_from_slice(&self.ws.x);
    }
}
