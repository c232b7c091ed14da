//! The observer seam: what the controller is allowed to know about the belt. The closed
//! loop hands the controller only what an [`Observer`] returns.

use crate::error::Result;
use crate::estimation::CameraEstimator;
use crate::formulation::Formulation;
use crate::plant::Plant;

/// Turns what the plant shows into an estimate of the LCV state.
pub trait Observer: Send {
    /// After the plant stepped at speed `r` (volumes per step) with forecast infeed
    /// `infeed_forecast` (per material, per-step units), returns the estimate (`n*m`, units).
    fn observe(&mut self, plant: &dyn Plant, r: f64, infeed_forecast: &[f64]) -> &[f64];
    /// Diagonal of the estimate's covariance (`n*m`, units^2), if known.
    fn variance(&self) -> Option<Vec<f64>> {
        None
    }
    /// The last estimated infeed per material (per-step units), for the `persistence` and
    /// `blend` forecasts.
    fn last_infeed(&self) -> Option<&[f64]> {
        None
    }
    /// The true infeed of the step just taken (per-step units). Only observers that may
    /// see the truth (the [`TruthObserver`]) use it; a camera ignores it.
    fn tell_true_infeed(&mut self, _infeed: &[f64]) {}
}

/// Reads the true binned state of the plant: for `oracle-mpc`, and the default until the
/// camera and Kalman filter are wired in.
#[derive(Clone, Debug)]
pub struct TruthObserver {
    x: Vec<f64>,
    last: Vec<f64>,
    seen: bool,
}

impl TruthObserver {
    /// An observer for `n` materials and `m` volumes.
    pub fn new(n: usize, m: usize) -> Self {
        TruthObserver { x: vec![0.0; n * m], last: vec![0.0; n], seen: false }
    }
}

impl Observer for TruthObserver {
    fn observe(&mut self, plant: &dyn Plant, _r: f64, _infeed_forecast: &[f64]) -> &[f64] {
        plant.binned_state(&mut self.x);
        &self.x
    }

    fn variance(&self) -> Option<Vec<f64>> {
        Some(vec![0.0; self.x.len()])
    }

    fn last_infeed(&self) -> Option<&[f64]> {
        self.seen.then_some(&self.last[..])
    }

    fn tell_true_infeed(&mut self, infeed: &[f64]) {
        self.last.copy_from_slice(infeed);
        self.seen = true;
    }
}

/// Which observer a closed loop uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObserverKind {
    /// The true binned state ([`TruthObserver`]).
    #[default]
    Truth,
    /// Camera detections and the Kalman filter (the estimation issue).
    Camera,
}

impl std::str::FromStr for ObserverKind {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "truth" => Ok(ObserverKind::Truth),
            "camera" => Ok(ObserverKind::Camera),
            _ => Err(format!("`{s}`: expected `truth` or `camera`")),
        }
    }
}

/// The camera, measurement vector and Kalman filter of `crate::estimation` as an observer:
/// the controller sees the filter's estimate, never the plant's state.
pub struct CameraObserver(pub CameraEstimator);

impl Observer for CameraObserver {
    fn observe(&mut self, plant: &dyn Plant, r: f64, infeed_forecast: &[f64]) -> &[f64] {
        self.0.step(plant, r, infeed_forecast)
    }

    fn variance(&self) -> Option<Vec<f64>> {
        Some(self.0.variance())
    }

    fn last_infeed(&self) -> Option<&[f64]> {
        Some(self.0.last_infeed())
    }
}

/// The observer of `kind` for formulation `f` and `seed`.
pub fn build_observer(kind: ObserverKind, f: &Formulation, seed: u64) -> Result<Box<dyn Observer>> {
    match kind {
        ObserverKind::Truth => Ok(Box::new(TruthObserver::new(f.materials.len(), f.belt.volumes))),
        ObserverKind::Camera => Ok(Box::new(CameraObserver(CameraEstimator::new(f, seed)?))),
    }
}
