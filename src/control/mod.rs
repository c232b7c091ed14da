//! Closed-loop control: the [`Controller`] seam between a sorting line and its controller
//! (what the line reports in, a speed command out), the controllers ([`MpcController`]
//! with its deadline and fallback chain, [`ConstantController`], [`LocalController`]), a
//! simulated line to drive them ([`SimulatedLine`]), and the simulated closed loop with the
//! step log every run produces (DESIGN.md section 5).
//!
//! Usage, embedded: make an [`MpcController`] from a formulation, then once per step call
//! [`Controller::step`] with a [`LineReport`] (the time, the measured belt speed, the
//! camera's frame or measurement vector) and apply [`Command::speed`]. Usage, simulated:
//! describe a run with [`RunConfig::new`] (formulation, [`ControllerSpec`], steps, seed;
//! then set its plant, observer or solver settings), and [`run`] it for a [`RunLog`]
//! (profit rate, average speed, solve times, fallbacks); [`run_many`] runs several in
//! parallel (feature `parallel`).

mod closed_loop;
mod controller;
mod estimator;
pub mod fallback;
mod line;
mod log;
mod mpc_controller;
mod observer;
pub mod protocol;
mod rules;
mod sensing;
mod settings;
mod speed;

#[cfg(feature = "parallel")]
pub use closed_loop::run_many;
pub use closed_loop::{best_constant_speed, build_controller, run, run_capturing, CapturedSolve, ControllerSpec, RunConfig};
pub use controller::{Command, Controller, LineReport, Measurement, Timings};
pub use fallback::{FallbackAction, FallbackReason, FallbackUse};
pub use line::SimulatedLine;
pub use log::{RunLog, StepLog};
pub use mpc_controller::MpcController;
pub use observer::ObserverKind;
pub use rules::{ConstantController, LocalController};
pub use settings::ControllerSettings;
