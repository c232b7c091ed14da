//! The per-step account: what entered, was picked, left the belt, and what it was worth.

use serde::Serialize;

/// What happened in one step (DESIGN.md sections 2-3). Allocated once, overwritten each step.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct StepAccount {
    /// Quantity of each material that entered at the infeed (units).
    pub infeed: Vec<f64>,
    /// Load in front of each station after transport and infeed, before it picks (units).
    pub load: Vec<f64>,
    /// Quantity each station picked, `min(capacity, load)` (units).
    pub picked: Vec<f64>,
    /// Quantity of each material carried past the last volume (units).
    pub discharged: Vec<f64>,
    /// Discharged quantity of materials some station targets, 0 for the others (units).
    pub missed: Vec<f64>,
    /// Step value `R_k` ($).
    pub value: f64,
}

impl StepAccount {
    /// An account for `n` materials and `s` stations, all zero.
    pub fn new(n: usize, s: usize) -> Self {
        StepAccount {
            infeed: vec![0.0; n],
            load: vec![0.0; s],
            picked: vec![0.0; s],
            discharged: vec![0.0; n],
            missed: vec![0.0; n],
            value: 0.0,
        }
    }

    /// Total picked of material `i`, given the station-to-material map (units).
    pub fn picked_of(&self, i: usize, station_material: impl Iterator<Item = usize>) -> f64 {
        station_material.zip(&self.picked).filter(|(m, _)| *m == i).map(|(_, p)| p).sum()
    }
}
