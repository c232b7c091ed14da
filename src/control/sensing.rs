//! The first half of a control step that every estimating controller shares: check the
//! measured speed, feed the estimator the frame of the step that ended, check the
//! estimate. Allocated once; each step only overwrites.

use super::controller::{LineReport, Measurement};
use super::estimator::{in_range, Estimator};
use super::fallback::FallbackReason;
use super::settings::ControllerSettings;
use super::speed::reference_speed;
use crate::error::Result;
use crate::formulation::Formulation;
use crate::model::Belt;

/// What one step sensed.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Sensed {
    /// The speed the step starts from (control volumes per step).
    pub r: f64,
    /// The first fault of the inputs (speed, measurement, estimate), if any.
    pub fault: Option<FallbackReason>,
    /// Whether the estimate is in range (the local rule may use it).
    pub estimate_ok: bool,
}

/// The estimator and the bookkeeping around it.
pub(crate) struct Sensing {
    pub est: Estimator,
    /// The estimate the step decides on (`n * m`, units).
    pub x_hat: Vec<f64>,
    /// Steps taken so far.
    pub k: usize,
    /// Speed of the step that is running (control volumes per step): the speed of the step
    /// that will have ended at the next report.
    running: f64,
    /// The last commanded speed (control volumes per step).
    pub last_command: f64,
    last_frame_s: f64,
    max_frame_age_s: f64,
    estimate_limit: f64,
}

impl Sensing {
    /// The sensing of formulation `f` with `settings`; the estimate starts at the
    /// formulation's initial state.
    pub(crate) fn new(f: &Formulation, settings: &ControllerSettings) -> Result<Self> {
        let start = f.initial_state();
        Ok(Sensing {
            est: Estimator::new(settings.observer, f)?,
            x_hat: start.x,
            k: 0,
            running: start.r,
            last_command: start.r,
            last_frame_s: f64::NEG_INFINITY,
            max_frame_age_s: settings.max_frame_age_for(f),
            estimate_limit: settings.estimate_limit,
        })
    }

    /// Senses `report`; `mean` is the infeed forecast the filter predicts with.
    pub(crate) fn sense(&mut self, belt: &Belt, report: &LineReport<'_>, mean: &[f64]) -> Sensed {
        let first = self.k == 0;
        let (r, speed_fault) = reference_speed(belt, report.speed, self.last_command);
        let fault = self.est.ingest(report, self.running, mean, first, &mut self.last_frame_s, self.max_frame_age_s);
        if !(first && matches!(report.measurement, Measurement::Missing)) {
            self.x_hat.copy_from_slice(self.est.estimate());
        }
        self.running = r;
        let estimate_ok = in_range(&self.x_hat, self.estimate_limit);
        let fault = fault.or(speed_fault).or((!estimate_ok).then_some(FallbackReason::EstimateOutOfRange));
        Sensed { r, fault, estimate_ok }
    }

    /// Ends the step with the commanded speed (control volumes per step).
    pub(crate) fn commanded(&mut self, speed: f64) {
        self.last_command = speed;
        self.k += 1;
    }
}
