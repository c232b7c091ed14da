//! Closed-loop control: plant -> camera -> filter -> controller -> plant, and the step log
//! every closed-loop run produces.

mod log;

pub use log::{RunLog, StepLog};
