//! The LCV state `X_k = [x^0, ..., x^{n-1}, r]`.

use serde::{Deserialize, Serialize};

/// State of one belt: quantities per material and volume, and the current speed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct State {
    /// Quantities, material-major: `x[i*m + j]` is material `i` in volume `j` (units).
    pub x: Vec<f64>,
    /// Current speed `r` (volumes per step); it moves the belt during the next step.
    pub r: f64,
}

impl State {
    /// An empty belt of `n` materials and `m` volumes at speed `r`.
    pub fn empty(n: usize, m: usize, r: f64) -> Self {
        State { x: vec![0.0; n * m], r }
    }

    /// Total quantity of material `i` on the belt (units).
    pub fn total(&self, i: usize, m: usize) -> f64 {
        self.x[i * m..(i + 1) * m].iter().sum()
    }
}
