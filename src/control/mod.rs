//! Closed-loop control: plant -> camera -> filter -> controller -> plant, and the step log
//! every closed-loop run produces (DESIGN.md section 5).
//!
//! Usage: describe a run with [`RunConfig::new`] (formulation, [`ControllerSpec`], steps,
//! seed; then set its plant, observer or solver settings), and [`run`] it for a [`RunLog`]
//! (profit rate, average speed, solve times); [`run_many`] runs several in parallel.

mod closed_loop;
mod log;
mod observer;

pub use closed_loop::{best_constant_speed, run, run_capturing, run_many, CapturedSolve, ControllerSpec, RunConfig};
pub use log::{RunLog, StepLog};
pub use observer::{build_observer, Observer, ObserverKind, TruthObserver};
