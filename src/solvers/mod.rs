//! Every planning method, behind the [`crate::mpc::Solver`] trait, and the registry that
//! builds them by name with settings.

mod constant;
pub mod relaxation;
pub mod scp;

pub use constant::ConstantSpeed;

use crate::error::{Error, Result};
use crate::mpc::Solver;

/// Solver settings as given in a suite or formulation: a JSON object whose fields each
/// solver reads into its own settings struct (unknown fields rejected by that struct).
pub type Settings = serde_json::Map<String, serde_json::Value>;

/// Names [`build`] accepts, with a one-line description each.
pub const SOLVERS: &[(&str, &str)] = &[
    ("constant", "hold the current speed (or ramp to `speed_r` and hold it)"),
    ("scp-qp", "sequential convex programming, condensed QP subproblems in a box trust region (Clarabel)"),
    ("scp-socp", "sequential convex programming, SOCP subproblems in a ball trust region (Clarabel)"),
    ("scp-risk", "scp-socp maximising the value minus kappa standard deviations from the start variance"),
    ("relaxation", "McCormick relaxation of the whole problem: a certified upper bound and a feasible plan"),
];

/// Parses a solver's settings struct from `settings`, naming the solver in errors.
pub fn parse_settings<T: serde::de::DeserializeOwned>(solver: &str, settings: &Settings) -> Result<T> {
    serde_json::from_value(serde_json::Value::Object(settings.clone()))
        .map_err(|e| Error::invalid(format!("solver.{solver}"), e.to_string()))
}

/// Builds a solver by its registered name with default settings.
pub fn by_name(name: &str) -> Result<Box<dyn Solver>> {
    build(name, &Settings::new())
}

/// Builds a solver by its registered name with `settings`.
pub fn build(name: &str, settings: &Settings) -> Result<Box<dyn Solver>> {
    match name {
        "constant" => Ok(Box::new(ConstantSpeed::from_settings(settings)?)),
        "scp-qp" => Ok(Box::new(scp::Scp::from_settings(name, scp::Variant::Qp, settings)?)),
        "scp-socp" => Ok(Box::new(scp::Scp::from_settings(name, scp::Variant::Socp, settings)?)),
        "scp-risk" => Ok(Box::new(scp::Scp::from_settings(name, scp::Variant::Risk, settings)?)),
        "relaxation" => Ok(Box::new(relaxation::Relaxation::from_settings(settings)?)),
        _ => Err(Error::invalid(
            "solver",
            format!("`{name}` is not a solver; known: {}", SOLVERS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")),
        )),
    }
}
