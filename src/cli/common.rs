//! Pieces shared by several subcommands.

use crate::error::Result;
use crate::formulation::{Formulation, DEFAULT_FORMULATION};

/// Loads `--formulation` (a path or a built-in name), or the embedded default.
pub fn load_formulation(arg: &Option<String>) -> Result<Formulation> {
    Formulation::load(arg.as_deref().unwrap_or(DEFAULT_FORMULATION))
}

/// Number of steps in `hours` of simulated time, bounded by [`crate::formulation::MAX_STEPS`]
/// ([`crate::stats::steps_for_hours`] for the option `--hours`).
pub fn steps_for_hours(f: &Formulation, hours: f64) -> Result<usize> {
    crate::stats::steps_for_hours(f.belt.step_s, hours, "--hours")
}

/// Writes `text` to `path` atomically, or to stdout for `-`.
pub fn write_out(path: &str, text: &str) -> Result<()> {
    if path == "-" {
        print!("{text}");
        Ok(())
    } else {
        crate::io::write_atomic(path, text.as_bytes())
    }
}

/// Serialises to pretty JSON (infallible for the toolkit's own types).
pub fn to_json<T: serde::Serialize>(v: &T) -> String {
    serde_json::to_string_pretty(v).expect("serialisable") + "\n"
}
