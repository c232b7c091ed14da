//! The settings every controller of [`crate::control`] shares: the estimator, the
//! per-step deadline, and the thresholds of the fallback chain.

use std::time::Duration;

use super::observer::ObserverKind;
use crate::formulation::Formulation;

/// How a controller estimates, and when it falls back.
#[derive(Clone, Debug, PartialEq)]
pub struct ControllerSettings {
    /// The estimator: camera + Kalman filter (the default), or the truth (simulation).
    pub observer: ObserverKind,
    /// Wall-time deadline of one control step. The solve gets what is left of it, less a
    /// tenth of the deadline kept for the work after it, as its time budget (at most the
    /// formulation's `mpc.max_time_ms`); a step that ends past the deadline falls back
    /// (`solve-late`): a solver that ignores its budget cannot be cut off inside the step,
    /// but its plan is not used. `None` (the default): no deadline, so that a
    /// simulated run does not depend on the machine's speed.
    pub deadline: Option<Duration>,
    /// Largest distance between a frame's time stamp and the report's (s); an older (or
    /// later) frame is stale. `None` (the default): one step of the formulation.
    pub max_frame_age_s: Option<f64>,
    /// Largest plausible magnitude of an estimate entry (units per control volume); beyond
    /// it, or non-finite, the estimate is out of range. Default 1e6.
    pub estimate_limit: f64,
    /// Steps over which the long-run mean infeed of a schedule or recorded infeed is taken
    /// (the run's length in simulation); default one hour of steps.
    pub mean_steps: Option<usize>,
}

impl ControllerSettings {
    /// The largest frame age for formulation `f` (s).
    pub(crate) fn max_frame_age_for(&self, f: &Formulation) -> f64 {
        self.max_frame_age_s.unwrap_or(f.belt.step_s)
    }

    /// The step count over which the mean infeed is taken for formulation `f`.
    pub(crate) fn mean_steps_for(&self, f: &Formulation) -> usize {
        self.mean_steps.unwrap_or_else(|| (3600.0 / f.belt.step_s).ceil() as usize)
    }
}

impl Default for ControllerSettings {
    /// Camera, no deadline, frames at most one step old, estimate entries within 1e6 units.
    fn default() -> Self {
        ControllerSettings { observer: ObserverKind::Camera, deadline: None, max_frame_age_s: None, estimate_limit: 1e6, mean_steps: None }
    }
}
