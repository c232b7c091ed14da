//! The controllers without a solve, as [`Controller`]s: a constant speed
//! ([`ConstantController`], also the best constant speed in hindsight) and the per-station
//! feedback rule on the estimate ([`LocalController`]).

use super::controller::{Command, Controller, LineReport};
use super::fallback::{chain, FallbackAction, FallbackUse};
use super::sensing::Sensing;
use super::settings::ControllerSettings;
use super::speed::{finish, reference_speed};
use crate::error::Result;
use crate::formulation::Formulation;
use crate::model::Model;
use crate::solvers::budget::{Clock, WallClock};
use crate::solvers::local_target;

/// Holds one speed: the line starts at it, and each step heads back to it within the rate
/// limits should the measured speed differ. Ignores the camera.
pub struct ConstantController {
    model: Model,
    target: f64,
    cmd: Command,
}

impl ConstantController {
    /// A controller holding `r` (control volumes per step; clamped to the speed bounds) on
    /// the belt of `f`.
    pub fn new(f: &Formulation, r: f64) -> Self {
        let model = f.model();
        let target = r.clamp(model.belt.r_min, model.belt.r_max);
        ConstantController { cmd: Command::hold(target, 0), model, target }
    }
}

impl Controller for ConstantController {
    fn initial_speed(&self) -> Option<f64> {
        Some(self.target)
    }

    fn step(&mut self, report: &LineReport<'_>) -> &Command {
        let (r, fault) = reference_speed(&self.model.belt, report.speed, self.cmd.speed);
        self.cmd.fallback = fault.map(|reason| FallbackUse { reason, action: FallbackAction::Hold });
        let u = if fault.is_some() { 0.0 } else { self.target - r };
        finish(&mut self.cmd, &self.model, r, u);
        &self.cmd
    }
}

/// The per-station feedback rule ([`local_target`]) on the estimate: each step, the speed
/// at which no station in front of its estimated load would be over capacity, approached
/// within the rate limits. On a fault it uses the rule on the predicted estimate, or holds
/// when the estimate is out of range.
pub struct LocalController {
    model: Model,
    mean: Vec<f64>,
    sensing: Sensing,
    cmd: Command,
    clock: Box<dyn Clock + Send>,
}

impl LocalController {
    /// The local rule on the belt of `f`, behind the estimator of `settings`.
    pub fn new(f: &Formulation, settings: &ControllerSettings) -> Result<Self> {
        let sensing = Sensing::new(f, settings)?;
        Ok(LocalController {
            model: f.model(),
            mean: f.mean_infeed(settings.mean_steps_for(f).max(1))?,
            cmd: Command::hold(sensing.last_command, 0),
            sensing,
            clock: Box::new(WallClock::start()),
        })
    }
}

impl Controller for LocalController {
    fn step(&mut self, report: &LineReport<'_>) -> &Command {
        let t0 = self.clock.elapsed();
        self.cmd.fallback = None;
        let sensed = self.sensing.sense(&self.model.belt, report, &self.mean);
        let t1 = self.clock.elapsed();
        let local = sensed.estimate_ok.then(|| local_target(&self.model, &self.sensing.x_hat) - sensed.r);
        let u = match sensed.fault {
            None => local.unwrap_or(0.0),
            Some(reason) => {
                let (u, action) = chain(&mut [], &mut 0, local);
                self.cmd.fallback = Some(FallbackUse { reason, action });
                u
            }
        };
        let t2 = self.clock.elapsed();
        finish(&mut self.cmd, &self.model, sensed.r, u);
        self.sensing.commanded(self.cmd.speed);
        self.cmd.timings.estimate_s = t1.saturating_sub(t0).as_secs_f64();
        self.cmd.timings.solve_s = t2.saturating_sub(t1).as_secs_f64();
        self.cmd.timings.step_s = self.clock.elapsed().saturating_sub(t0).as_secs_f64();
        &self.cmd
    }
}
