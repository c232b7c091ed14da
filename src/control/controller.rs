//! The [`Controller`] seam: one control step takes what the line reports ([`LineReport`]:
//! the time stamp, the measured belt speed, the camera's frame or measurement vector) and
//! returns a [`Command`] (the speed for the next step, the solve's status, the plan, the
//! timings, and the fallback used, if any). The plant, simulated or real, stays outside:
//! the simulated closed loop ([`crate::control::run`]), `lcv run`, `lcv paper` and the
//! benchmark harness drive a [`Controller`] from a [`crate::control::SimulatedLine`], an
//! embedder from its own line.

use crate::mpc::{Problem, Status};
use crate::perception::Frame;

use super::fallback::FallbackUse;

/// What the camera reported of the belt after the step that just ended.
#[derive(Clone, Copy, Debug)]
pub enum Measurement<'a> {
    /// Nothing arrived this step (a dropped frame). Expected at the first step, when no
    /// step has ended yet; a fault afterwards.
    Missing,
    /// The detections of one camera frame (boxes in pixels or belt metres, as
    /// [`Frame::coords`] says).
    Frame(&'a Frame),
    /// A measurement vector of the camera window's quantities (`n * lambda`, units,
    /// material-major), as the `quantities` camera model measures them.
    Vector(&'a [f64]),
    /// The true binned state (`n * m`, units, material-major) and the true infeed of the
    /// step just taken (per material, per-step units): simulation only, for the truth
    /// observer and the oracle MPC.
    Truth {
        /// The true state.
        state: &'a [f64],
        /// The true infeed of the step just taken.
        infeed: &'a [f64],
    },
}

/// What the line reports at one control step.
#[derive(Clone, Copy, Debug)]
pub struct LineReport<'a> {
    /// Time of the report (s since the start of the run).
    pub time_s: f64,
    /// Measured belt speed now, at which the belt runs during the coming step (control
    /// volumes per step; [`crate::model::Model::r_from_speed`] converts m/s).
    pub speed: f64,
    /// What the camera saw after the step that just ended.
    pub measurement: Measurement<'a>,
}

/// Wall times of one control step (s), read from the controller's clock except the
/// solve's, which the solver reports.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Timings {
    /// The estimator's update (prediction and measurement update) (s).
    pub estimate_s: f64,
    /// The solve (or the rule's computation) as the solver reports it (s); 0 without one.
    pub solve_s: f64,
    /// The whole control step (s).
    pub step_s: f64,
}

/// What a control step returns. The speed is always finite and within the belt's speed
/// bounds, and, from a measured speed within the bounds, reached by a change within the
/// rate limits.
#[derive(Clone, Debug, PartialEq)]
pub struct Command {
    /// The speed change applied, `u_k` (control volumes per step, per step), within
    /// `[u_min, u_max]`.
    pub speed_change: f64,
    /// The speed to run the next step at, `clamp(r + u_k, r_min, r_max)` (control
    /// volumes per step), `r` the measured speed.
    pub speed: f64,
    /// [`Command::speed`] in m/s.
    pub speed_m_s: f64,
    /// How this step's solve ended; `None` when no solve ran (rules, or a fault before it).
    pub status: Option<Status>,
    /// Iterations of this step's solve (0 without one).
    pub iterations: usize,
    /// The fallback used and why; `None` when the command is the controller's own decision.
    pub fallback: Option<FallbackUse>,
    /// The plan the command follows, `u_0..u_{T-1}` (control volumes per step, per step):
    /// this step's solve, or the previous plan shifted; empty for controllers without a plan.
    pub plan: Vec<f64>,
    /// Wall times of the step.
    pub timings: Timings,
}

impl Command {
    /// A command holding speed `r` (control volumes per step), with room for a plan of
    /// `horizon` steps.
    pub fn hold(r: f64, horizon: usize) -> Self {
        Command {
            speed_change: 0.0,
            speed: r,
            speed_m_s: 0.0,
            status: None,
            iterations: 0,
            fallback: None,
            plan: vec![0.0; horizon],
            timings: Timings::default(),
        }
    }
}

/// One controller of a sorting line: each step, a [`LineReport`] in, a [`Command`] out.
/// Everything a step needs is allocated when the controller is made; what a step still
/// allocates is not the controllers' own: the plan a [`crate::mpc::Solver`] returns, and
/// the Kalman filter's matrix products (nalgebra's packing buffers, about four per step
/// on paper-3mat), as `tests/control_alloc.rs` counts.
///
/// ```
/// use lcv::control::{Controller, ControllerSettings, LineReport, Measurement, MpcController};
/// use lcv::formulation::Formulation;
///
/// let f = Formulation::load("paper-2mat")?;
/// let mut ctrl = MpcController::from_name(&f, "lbfgs-adjoint", &Default::default(), &ControllerSettings::default())?;
/// let r = f.model().r_from_speed(0.3);
/// // The first step: no frame yet.
/// let cmd = ctrl.step(&LineReport { time_s: 0.0, speed: r, measurement: Measurement::Missing });
/// let belt = &f.model().belt;
/// assert!(cmd.speed >= belt.r_min && cmd.speed <= belt.r_max);
/// assert!((cmd.speed - r).abs() <= belt.u_max.max(-belt.u_min) + 1e-12);
/// assert!(cmd.fallback.is_none() && cmd.status.is_some());
/// # Ok::<(), lcv::Error>(())
/// ```
pub trait Controller: Send {
    /// The speed the line should start at (control volumes per step), for a controller that
    /// sets one (a constant speed); `None` leaves the line's own.
    fn initial_speed(&self) -> Option<f64> {
        None
    }

    /// One control step on what the line reports.
    fn step(&mut self, report: &LineReport<'_>) -> &Command;

    /// The MPC problem and warm start the last step solved, for controllers that solve one
    /// and did at that step.
    fn posed(&self) -> Option<(&Problem, &[f64])> {
        None
    }
}
