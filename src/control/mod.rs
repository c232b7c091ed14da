//! Closed-loop control: plant -> camera -> filter -> controller -> plant, and the step log
//! every closed-loop run produces.

mod closed_loop;
mod log;
mod observer;

pub use closed_loop::{best_constant_speed, run, run_capturing, run_many, CapturedSolve, ControllerSpec, RunConfig};
pub use log::{RunLog, StepLog};
pub use observer::{build_observer, Observer, ObserverKind, TruthObserver};
