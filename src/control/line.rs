//! A simulated sorting line for a [`crate::control::Controller`]: the plant (the LCV
//! model or discrete items), its true infeed, and the camera that watches it. Each step it
//! reports what a real line would ([`SimulatedLine::report`]: the time, the belt speed, the
//! camera's frame or measurement vector) and runs one step at the commanded speed
//! ([`SimulatedLine::advance`]).

use super::controller::{LineReport, Measurement};
use super::observer::ObserverKind;
use crate::error::Result;
use crate::formulation::{Formulation, PlantKind};
use crate::infeed::InfeedSeries;
use crate::model::StepAccount;
use crate::perception::{Camera, Coords, Frame};
use crate::plant::Plant;

/// What the line's camera produced after the last step.
enum Seen {
    /// Nothing yet (before the first step).
    Nothing,
    /// A frame of detections.
    Frame,
    /// A measurement vector.
    Vector,
    /// The truth.
    Truth,
}

/// The plant, its infeed and its camera.
pub struct SimulatedLine {
    plant: Box<dyn Plant>,
    camera: Option<Camera>,
    infeed: InfeedSeries,
    frame: Frame,
    z: Vec<f64>,
    truth: Vec<f64>,
    acc: StepAccount,
    seen: Seen,
    k: usize,
    r: f64,
    dt_s: f64,
}

impl SimulatedLine {
    /// The line of formulation `f` for `steps` steps with `seed`: its own plant kind, a
    /// camera, the formulation's initial speed.
    pub fn new(f: &Formulation, steps: usize, seed: u64) -> Result<Self> {
        let infeed = f.infeed_series(steps + f.horizon(), seed)?;
        SimulatedLine::with(f, f.plant, ObserverKind::Camera, seed, infeed, f.initial_state().r)
    }

    /// The line of formulation `f`: plant `kind` and camera (or, for
    /// [`ObserverKind::Truth`], a report of the true state) seeded by `seed`, the true
    /// `infeed` (per step, at least one), starting at speed `r0` (control volumes per step).
    pub fn with(f: &Formulation, kind: PlantKind, observer: ObserverKind, seed: u64, infeed: InfeedSeries, r0: f64) -> Result<Self> {
        if infeed.steps() == 0 || infeed.at(0).len() != f.materials.len() {
            return Err(crate::Error::invalid("infeed", "needs at least one step, one value per material"));
        }
        let plant = crate::plant::build(f, kind, seed)?;
        let camera = match observer {
            ObserverKind::Camera => {
                f.check_filter_size()?;
                Some(Camera::new(f, seed))
            }
            ObserverKind::Truth => None,
        };
        let z = camera.as_ref().map_or(0, |c| c.space().len());
        Ok(SimulatedLine {
            plant,
            camera,
            infeed,
            frame: Frame::default(),
            z: vec![0.0; z],
            truth: vec![0.0; f.materials.len() * f.belt.volumes],
            acc: StepAccount::new(f.materials.len(), f.model().belt.stations.len()),
            seen: Seen::Nothing,
            k: 0,
            r: r0,
            dt_s: f.belt.step_s,
        })
    }

    /// The report at the current step: the time (s), the speed (control volumes per step),
    /// and what the camera saw after the last step (nothing before the first).
    pub fn report(&self) -> LineReport<'_> {
        let measurement = match self.seen {
            Seen::Nothing => Measurement::Missing,
            Seen::Frame => Measurement::Frame(&self.frame),
            Seen::Vector => Measurement::Vector(&self.z),
            Seen::Truth => Measurement::Truth { state: &self.truth, infeed: self.infeed_at(self.k - 1) },
        };
        LineReport { time_s: self.k as f64 * self.dt_s, speed: self.r, measurement }
    }

    /// The true infeed of step `k` (its last step past the series' end).
    fn infeed_at(&self, k: usize) -> &[f64] {
        self.infeed.at(k.min(self.infeed.steps().saturating_sub(1)))
    }

    /// The speed of the current step (control volumes per step).
    pub fn speed(&self) -> f64 {
        self.r
    }

    /// The true quantity per material and volume now (material-major `n*m`, units), for
    /// checks such as mass balance; a real line has no such thing.
    pub fn true_state(&self, out: &mut [f64]) {
        self.plant.binned_state(out);
    }

    /// Steps run so far.
    pub fn steps_run(&self) -> usize {
        self.k
    }

    /// Runs the current step at the current speed with the true infeed (past the series'
    /// end, its last step again), lets the camera look at the belt, and sets `next_speed`
    /// (control volumes per step) for the next step. Returns what happened in the step.
    pub fn advance(&mut self, next_speed: f64) -> &StepAccount {
        let k = self.k.min(self.infeed.steps().saturating_sub(1));
        let acc = self.plant.step(self.r, self.infeed.at(k));
        copy_account(&mut self.acc, acc);
        self.k += 1;
        self.r = next_speed;
        self.seen = match self.camera.as_mut() {
            None => {
                self.plant.binned_state(&mut self.truth);
                Seen::Truth
            }
            Some(cam) if cam.sees_items(self.plant.as_ref()) => {
                cam.frame(self.plant.as_ref(), self.k as u64, self.k as f64 * self.dt_s, Coords::Belt, &mut self.frame);
                Seen::Frame
            }
            Some(cam) => {
                cam.quantities(self.plant.as_ref(), &mut self.z);
                Seen::Vector
            }
        };
        &self.acc
    }
}

/// Copies `src` into `dst` (of the same sizes) without allocating.
fn copy_account(dst: &mut StepAccount, src: &StepAccount) {
    dst.infeed.copy_from_slice(&src.infeed);
    dst.load.copy_from_slice(&src.load);
    dst.picked.copy_from_slice(&src.picked);
    dst.discharged.copy_from_slice(&src.discharged);
    dst.missed.copy_from_slice(&src.missed);
    dst.value = src.value;
}
