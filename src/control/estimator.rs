//! The controller's estimator: what it knows of the belt, from what the line reports.
//! Behind a camera it is the Kalman filter of [`crate::estimation`] fed with the frame's
//! detections or the measurement vector; in simulation it may read the truth.

use std::slice;

use super::controller::{LineReport, Measurement};
use super::fallback::FallbackReason;
use super::observer::ObserverKind;
use crate::error::Result;
use crate::estimation::CameraEstimator;
use crate::formulation::Formulation;
use crate::perception::Frame;

/// The estimate of the belt a controller decides on.
pub(crate) enum Estimator {
    /// Camera measurements through the extended Kalman filter.
    Camera(Box<CameraEstimator>),
    /// The true binned state, and the true infeed of the last step once one was reported.
    Truth { x: Vec<f64>, last: Vec<f64>, seen: bool },
}

/// Whether every number of a frame (time stamp, boxes, scores) is finite.
fn frame_is_finite(fr: &Frame) -> bool {
    fr.time_s.is_finite() && fr.detections.iter().all(|d| d.score.is_finite() && d.bbox.iter().all(|v| v.is_finite()))
}

impl Estimator {
    /// The estimator of `kind` for formulation `f`.
    pub(crate) fn new(kind: ObserverKind, f: &Formulation) -> Result<Self> {
        let (n, m) = (f.materials.len(), f.belt.volumes);
        Ok(match kind {
            ObserverKind::Truth => Estimator::Truth { x: vec![0.0; n * m], last: vec![0.0; n], seen: false },
            // The filter's own camera is never used: frames come from the line.
            ObserverKind::Camera => Estimator::Camera(Box::new(CameraEstimator::new(f, 0)?)),
        })
    }

    /// Takes the measurement of the step that ended (run at speed `r_prev`, control volumes
    /// per step; the filter predicts it with the forecast `mean`). `first`: no step has
    /// ended yet, nothing is predicted and a missing frame is no fault. `last_frame_s` is the
    /// time of the last frame used, updated here. Returns the fault, if the measurement
    /// was not usable (the filter then only predicts).
    pub(crate) fn ingest(
        &mut self,
        report: &LineReport<'_>,
        r_prev: f64,
        mean: &[f64],
        first: bool,
        last_frame_s: &mut f64,
        max_frame_age_s: f64,
    ) -> Option<FallbackReason> {
        let m = report.measurement;
        if first && matches!(m, Measurement::Missing) {
            return None;
        }
        match self {
            Estimator::Camera(est) => {
                let fault = match m {
                    Measurement::Missing => Some(FallbackReason::MissingFrame),
                    Measurement::Frame(fr) if !frame_is_finite(fr) => Some(FallbackReason::BadMeasurement),
                    Measurement::Frame(fr) if fr.time_s <= *last_frame_s || (report.time_s - fr.time_s).abs() > max_frame_age_s => {
                        Some(FallbackReason::StaleFrame)
                    }
                    Measurement::Frame(fr) => {
                        *last_frame_s = fr.time_s;
                        est.step_frames(r_prev, mean, slice::from_ref(fr));
                        return None;
                    }
                    Measurement::Vector(z) if z.len() == est.space().len() && z.iter().all(|v| v.is_finite()) => {
                        est.step_vector(r_prev, mean, z);
                        return None;
                    }
                    Measurement::Vector(_) | Measurement::Truth { .. } => Some(FallbackReason::BadMeasurement),
                };
                est.step_frames(r_prev, mean, &[]);
                fault
            }
            Estimator::Truth { x, last, seen } => match m {
                Measurement::Truth { state, infeed }
                    if state.len() == x.len() && infeed.len() == last.len() && state.iter().chain(infeed).all(|v| v.is_finite()) =>
                {
                    last.copy_from_slice(infeed);
                    *seen = true;
                    x.copy_from_slice(state);
                    None
                }
                Measurement::Missing => Some(FallbackReason::MissingFrame),
                _ => Some(FallbackReason::BadMeasurement),
            },
        }
    }

    /// The estimate (`n * m`, units, material-major).
    pub(crate) fn estimate(&self) -> &[f64] {
        match self {
            Estimator::Camera(est) => est.estimate(),
            Estimator::Truth { x, .. } => x,
        }
    }

    /// The estimate's variance into `out` (`n * m`, units^2): the filter's diagonal, or 0
    /// for the truth.
    pub(crate) fn variance_into(&self, out: &mut [f64]) {
        match self {
            Estimator::Camera(est) => est.filter().variance_into(out),
            Estimator::Truth { .. } => out.iter_mut().for_each(|v| *v = 0.0),
        }
    }

    /// The last estimated infeed per material (per-step units), for the `persistence` and
    /// `blend` forecasts; `None` before the truth reported one.
    pub(crate) fn last_infeed(&self) -> Option<&[f64]> {
        match self {
            Estimator::Camera(est) => Some(est.last_infeed()),
            Estimator::Truth { last, seen, .. } => seen.then_some(&last[..]),
        }
    }
}

/// Whether every entry of an estimate is finite and within `[-limit, limit]` (units).
pub(crate) fn in_range(x: &[f64], limit: f64) -> bool {
    x.iter().all(|v| v.is_finite() && v.abs() <= limit)
}
