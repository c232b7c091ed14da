//! Infeed: the material entering the belt, step by step (DESIGN.md sections 2 and 7).
//!
//! Every source produces an [`InfeedSeries`] in per-step units: for a hopper the density
//! `phi` (units per control volume of belt length), for a metered feeder `q` (units per
//! step). Three sources: the MRF-like [`generator`], a piecewise [`Schedule`] and a
//! recorded CSV ([`read_csv`]).
//!
//! Usage: a formulation draws its own (`Formulation::infeed_series(steps, seed)`, the same
//! series for the same seed); [`InfeedSeries::at`] gives one step's values per material.

pub mod generator;
mod recorded;

pub use generator::{GeneratorParams, SurgeParams};
pub use recorded::{read_csv, read_csv_str, write_csv, Schedule};

/// Infeed per step and material, step-major, in per-step units.
#[derive(Clone, Debug, PartialEq)]
pub struct InfeedSeries {
    /// Number of materials.
    pub n: usize,
    /// `values[k*n + i]`: infeed of material `i` at step `k`.
    pub values: Vec<f64>,
}

impl InfeedSeries {
    /// A series of `steps` steps, all zero.
    pub fn zeros(n: usize, steps: usize) -> Self {
        InfeedSeries { n, values: vec![0.0; n * steps] }
    }

    /// Number of steps.
    pub fn steps(&self) -> usize {
        self.values.len() / self.n.max(1)
    }

    /// Infeed of every material at step `k`.
    pub fn at(&self, k: usize) -> &[f64] {
        &self.values[k * self.n..(k + 1) * self.n]
    }

    /// Steps `from..from+len` as one step-major slice, the last step repeated past the end.
    pub fn window(&self, from: usize, len: usize) -> Vec<f64> {
        let last = self.steps().saturating_sub(1);
        (0..len).flat_map(|l| self.at((from + l).min(last)).iter().copied()).collect()
    }

    /// Sample mean of each material over the whole series.
    pub fn mean(&self) -> Vec<f64> {
        let mut m = vec![0.0; self.n];
        for row in self.values.chunks_exact(self.n) {
            m.iter_mut().zip(row).for_each(|(a, b)| *a += b);
        }
        let k = self.steps().max(1) as f64;
        m.iter_mut().for_each(|a| *a /= k);
        m
    }
}
