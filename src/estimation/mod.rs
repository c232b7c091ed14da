//! Estimation: the controller's view of the belt. A camera frame becomes the measurement
//! vector, and an extended Kalman filter on the LCV step model ([`Ekf`]) keeps an estimate
//! of every volume (DESIGN.md section 4). [`CameraEstimator`] puts camera and filter
//! together over a plant; [`evaluate`] scores the estimate against the plant's truth.
//!
//! Usage: [`CameraEstimator::new`] from a formulation and a seed, then once per step
//! [`CameraEstimator::step`] with the plant (or [`CameraEstimator::step_frames`] with
//! recorded frames), the speed and the infeed forecast; it returns the estimate, and
//! [`CameraEstimator::variance`] its diagonal variance.

mod ekf;
mod evaluate;

pub use ekf::Ekf;
pub use evaluate::{evaluate, EstimationReport};

use crate::error::Result;
use crate::formulation::{Formulation, InfeedSource};
use crate::perception::{Camera, Coords, Frame, MeasurementSpace, Reject, Rejections};
use crate::plant::Plant;

/// Coefficient of variation of the infeed around its forecast: `[estimation] infeed_cv`,
/// or from the generator `sqrt((1 + cv^2)(1 + drift_cv^2) - 1)`, or 0.5 for recorded or
/// scheduled infeed.
pub fn infeed_cv(f: &Formulation) -> f64 {
    f.estimation_spec().infeed_cv.unwrap_or_else(|| match f.infeed.source {
        InfeedSource::Generated => ((1.0 + f.infeed.cv.powi(2)) * (1.0 + f.infeed.drift_cv.powi(2)) - 1.0).sqrt(),
        _ => 0.5,
    })
}

/// Upper tail `P(Z > x)` of the standard normal (Abramowitz and Stegun 7.1.26, error < 2e-7).
pub fn normal_sf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erfc = poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * erfc
    } else {
        1.0 - 0.5 * erfc
    }
}

/// Camera + measurement vector + EKF over a plant: the controller's view of the belt.
///
/// Detection-based measurement vectors are corrected for the detector's recall and
/// false positives as configured in `[camera]` (`miss_rate`, `false_positives_per_frame`,
/// the score distributions and threshold): `z' = (z - fp p_f / (n lambda)) / ((1 -
/// miss_rate) p_t)`, `p_t`, `p_f` the fractions of true and false detections scoring above
/// the threshold, so that `E[z'] = H x`.
#[derive(Clone, Debug)]
pub struct CameraEstimator {
    camera: Camera,
    space: MeasurementSpace,
    ekf: Ekf,
    z: Vec<f64>,
    frame: Frame,
    infeed_var: Vec<f64>,
    /// Detector recall `1 - miss_rate` and false-positive share per visible volume.
    recall: f64,
    fp_share: f64,
    /// `(C^T)^-1` of the class confusion `C` (n x n row-major), if one is configured.
    unconfuse: Option<Vec<f64>>,
    zc: Vec<f64>,
    rejections: Rejections,
    steps: u64,
    dt: f64,
    /// Metres per second per volume per step (`dx / dt`).
    speed_scale: f64,
    /// Keep every frame taken (for writing detection logs).
    pub record: bool,
    /// Frames taken so far when [`CameraEstimator::record`] is set.
    pub frames: Vec<Frame>,
    /// Coordinates of recorded frames.
    pub coords: Coords,
}

impl CameraEstimator {
    /// Built from a formulation (camera window, Q, R, forecast variance) and a seed. The
    /// estimate starts at the formulation's initial state (an empty belt) with
    /// `[estimation] initial_var`.
    pub fn new(f: &Formulation, seed: u64) -> Result<Self> {
        f.check_filter_size()?;
        let model = f.model();
        let space = MeasurementSpace::from_formulation(f);
        let lambda = space.lambda;
        let cam = f.camera_spec();
        // Fraction of detections with mean score `mu` that pass the threshold.
        let pass = |mu: f64| {
            if cam.score_sd > 0.0 {
                normal_sf((cam.score_threshold - mu) / cam.score_sd)
            } else {
                f64::from(u8::from(mu >= cam.score_threshold))
            }
        };
        let spec = f.estimation_spec();
        let cv = infeed_cv(f);
        let mean = f.mean_infeed((3600.0 / f.belt.step_s).ceil() as usize)?;
        let mut ekf = Ekf::new(&model, &spec, &f.initial_state().x, spec.initial_var, space.lambda);
        let arrival: Vec<f64> = (0..model.n_materials()).map(|i| spec.infeed_var_per_unit.unwrap_or_else(|| f.item_size(i).3)).collect();
        ekf.set_arrival_var(&arrival);
        ekf.set_infeed(&mean);
        Ok(CameraEstimator {
            camera: Camera::new(f, seed),
            z: vec![0.0; space.len()],
            ekf,
            frame: Frame::default(),
            infeed_var: mean.iter().map(|v| (cv * v).powi(2)).collect(),
            space,
            recall: ((1.0 - cam.miss_rate) * pass(cam.score_true_mean)).max(1e-3),
            fp_share: cam.false_positives_per_frame * pass(cam.score_false_mean) / (f.materials.len() * lambda) as f64,
            unconfuse: cam.confusion.as_ref().and_then(|c| {
                let n = c.len();
                nalgebra::DMatrix::from_fn(n, n, |a, b| c[b][a]).try_inverse().map(|m| m.transpose().as_slice().to_vec())
            }),
            zc: vec![0.0; f.materials.len()],
            rejections: Rejections::default(),
            steps: 0,
            dt: f.belt.step_s,
            speed_scale: f.dx_m() / f.belt.step_s,
            record: false,
            frames: Vec::new(),
            coords: Coords::Pixel,
        })
    }

    /// Call after the plant has stepped at speed `r` (volumes/step) with the forecast infeed
    /// `infeed_forecast` (per-step units, one per material): predicts with the model,
    /// takes a camera frame of the plant, updates. Returns the estimate (material-major n*m).
    pub fn step(&mut self, plant: &dyn Plant, r: f64, infeed_forecast: &[f64]) -> &[f64] {
        self.ekf.predict(r, infeed_forecast, &self.infeed_var);
        self.steps += 1;
        self.z.iter_mut().for_each(|v| *v = 0.0);
        if self.camera.sees_items(plant) {
            let coords = if self.record { self.coords } else { Coords::Belt };
            self.camera.frame(plant, self.steps, self.steps as f64 * self.dt, coords, &mut self.frame);
            self.space.accumulate(&self.frame, &mut self.z, &mut self.rejections);
            self.correct_detections();
            if self.record {
                self.frame.speed_m_s = Some(r * self.speed_scale);
                self.frames.push(self.frame.clone());
            }
        } else {
            self.camera.quantities(plant, &mut self.z);
        }
        self.apply(None);
        self.ekf.x()
    }

    /// Predicts one step at speed `r` with the forecast `infeed_forecast`, then updates once
    /// with the mean measurement vector of the frames given (a camera faster than the step
    /// sees the same items several times: their frames are not independent measurements, so
    /// they are averaged and `R` is kept). No frame: prediction only. For recorded logs.
    pub fn step_frames(&mut self, r: f64, infeed_forecast: &[f64], frames: &[Frame]) -> &[f64] {
        self.ekf.predict(r, infeed_forecast, &self.infeed_var);
        self.steps += 1;
        if frames.is_empty() {
            return self.ekf.x();
        }
        self.z.iter_mut().for_each(|v| *v = 0.0);
        for fr in frames {
            self.space.accumulate(fr, &mut self.z, &mut self.rejections);
        }
        let k = frames.len() as f64;
        self.z.iter_mut().for_each(|v| *v /= k);
        self.correct_detections();
        self.apply(frames.last());
        self.ekf.x()
    }

    /// Predicts one step at speed `r` (control volumes per step) with the forecast
    /// `infeed_forecast`, then updates with a measurement vector `z` of the window's
    /// quantities (`n * lambda`, units, material-major), as the `quantities` camera model
    /// measures them. `z` of another length: prediction only.
    pub fn step_vector(&mut self, r: f64, infeed_forecast: &[f64], z: &[f64]) -> &[f64] {
        self.ekf.predict(r, infeed_forecast, &self.infeed_var);
        self.steps += 1;
        if z.len() != self.z.len() {
            return self.ekf.x();
        }
        self.z.copy_from_slice(z);
        self.apply(None);
        self.ekf.x()
    }

    /// With a confusion matrix `C`, the reported shares per volume are `C^T` times the true
    /// ones: they are unmixed by `(C^T)^-1`.
    fn correct_detections(&mut self) {
        for v in &mut self.z {
            *v = (*v - self.fp_share) / self.recall;
        }
        if let Some(u) = &self.unconfuse {
            let (n, l) = (self.zc.len(), self.space.lambda);
            for a in 0..l {
                for (i, o) in self.zc.iter_mut().enumerate() {
                    *o = (0..n).map(|k| u[i * n + k] * self.z[k * l + a]).sum();
                }
                for (i, v) in self.zc.iter().enumerate() {
                    self.z[i * l + a] = *v;
                }
            }
        }
    }

    fn apply(&mut self, frame: Option<&Frame>) {
        let refused = self.ekf.update(self.space.first, self.space.lambda, &self.z);
        if refused > 0 {
            let at = frame.map_or(self.steps, |f| f.frame);
            self.rejections
                .reject(Reject::Numerical, || format!("frame {at}: update of {refused} material(s) refused (not positive definite)"));
        }
    }

    /// Current estimate (n*m).
    pub fn estimate(&self) -> &[f64] {
        self.ekf.x()
    }

    /// The diagonal of the estimate's covariance (n*m, units^2).
    pub fn variance(&self) -> Vec<f64> {
        self.ekf.variance()
    }

    /// The last estimated infeed per material (for a `persistence` forecast); the long-run
    /// mean before the first step.
    pub fn last_infeed(&self) -> &[f64] {
        self.ekf.infeed()
    }

    /// Counts of rejected detections and why (for the run's report).
    pub fn rejections(&self) -> &Rejections {
        &self.rejections
    }

    /// The filter itself (covariance blocks, for tests and reports).
    pub fn filter(&self) -> &Ekf {
        &self.ekf
    }

    /// The measurement geometry.
    pub fn space(&self) -> &MeasurementSpace {
        &self.space
    }

    /// Counts rejections found outside the estimator (e.g. while reading a log).
    pub fn add_rejections(&mut self, r: &Rejections) {
        self.rejections.merge(r);
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn normal_tail_matches_known_values() {
        for (x, want) in [(0.0, 0.5), (1.0, 0.158_655_254), (-1.0, 0.841_344_746), (3.5, 2.326_29e-4), (1.959_964, 0.025)] {
            assert!((super::normal_sf(x) - want).abs() < 2e-7, "{x}: {}", super::normal_sf(x));
        }
    }
}
