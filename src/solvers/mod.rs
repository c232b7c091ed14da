//! Every planning method, behind the [`crate::mpc::Solver`] trait, and the registry that
//! builds them by name.

mod constant;

pub use constant::ConstantSpeed;

use crate::error::{Error, Result};
use crate::mpc::Solver;

/// Names [`by_name`] accepts, with a one-line description each.
pub const SOLVERS: &[(&str, &str)] = &[("constant", "hold the current speed (or ramp to a target speed and hold it)")];

/// Builds a solver by its registered name.
pub fn by_name(name: &str) -> Result<Box<dyn Solver>> {
    match name {
        "constant" => Ok(Box::new(ConstantSpeed::hold())),
        _ => Err(Error::invalid(
            "solver",
            format!("`{name}` is not a solver; known: {}", SOLVERS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")),
        )),
    }
}
