//! Formulation files: the TOML a user edits, its validation, and its resolution into the
//! per-step [`Model`](crate::model::Model), initial [`State`](crate::model::State) and infeed (schema in `formulations/README.md`).
//!
//! Usage: [`Formulation::load`] takes a path or a built-in name (`paper-3mat`, ...) and
//! validates it (a bad field is an `Error::invalid` naming it); then `model()`,
//! `initial_state()` and `infeed_series(steps, seed)` give what the simulation needs.

mod builtin;
mod perception;
mod resolve;
mod schema;

pub use builtin::{builtin, builtin_names, DEFAULT_FORMULATION};
pub use perception::*;
pub use schema::*;

use crate::error::{Error, Result};

/// Largest number of control volumes of a belt.
pub const MAX_VOLUMES: usize = 100_000;
/// Largest number of materials.
pub const MAX_MATERIALS: usize = 64;
/// Largest number of stations.
pub const MAX_STATIONS: usize = 1_024;
/// Largest `materials * volumes * horizon`: a stored predicted trajectory of this many
/// f64 values takes 400 MB, so a typo cannot allocate gigabytes.
pub const MAX_STATE_HORIZON: usize = 50_000_000;
/// Largest drive power figure (kW, kW per m/s, kW per (m/s)^2).
pub const MAX_KW: f64 = 1e4;
/// Largest number of simulated steps in one run (about 116 days at 1 s).
pub const MAX_STEPS: usize = 10_000_000;

/// Largest belt length (m): ten kilometres, beyond any conveyor of a sorting plant.
pub const MAX_LENGTH_M: f64 = 1e4;
/// Largest time step (s): one hour.
pub const MAX_STEP_S: f64 = 3600.0;
/// Largest belt speed (m/s); sorting belts run below 5 m/s.
pub const MAX_SPEED_M_S: f64 = 100.0;
/// Largest acceleration or deceleration of the belt (m/s^2), about 10 g.
pub const MAX_ACCEL_M_S2: f64 = 100.0;
/// Largest magnitude of a price, opportunity cost or tipping fee ($/unit).
pub const MAX_PRICE: f64 = 1e6;
/// Largest mean infeed: per metre of belt (hopper) or per minute (metered), and the
/// largest station capacity (units per minute).
pub const MAX_RATE: f64 = 1e6;
/// Largest coefficient of variation of an infeed fluctuation or drift.
pub const MAX_CV: f64 = 10.0;
/// Largest duration of any time constant or time of a formulation (s): about 31.7 years.
pub const MAX_DURATION_S: f64 = 1e9;
/// Largest expected number of surge starts per hour (one a second).
pub const MAX_SURGES_PER_HOUR: f64 = 3600.0;
/// Largest duration of one surge (s): one day.
pub const MAX_SURGE_DURATION_S: f64 = 86_400.0;
/// Largest expected number of surges on at once (`rate_per_hour * duration_s / 3600`):
/// the generator keeps the active surges in a list.
pub const MAX_CONCURRENT_SURGES: f64 = 1000.0;
/// Largest peak relative increase of a surge (101 times the mean at the peak).
pub const MAX_SURGE_INTENSITY: f64 = 100.0;
/// Largest iteration budget of one solve.
pub const MAX_ITERATIONS: usize = 10_000_000;
/// Largest wall-time budget of one solve (ms): about 11.6 days.
pub const MAX_TIME_MS: f64 = 1e9;
/// Smallest MPC solve budget (ms): a microsecond.
pub const MIN_TIME_MS: f64 = 1e-3;
/// Largest quantity of one material in one control volume, or entering in one step, in an
/// MPC instance (units): a belt of [`MAX_LENGTH_M`] at [`MAX_RATE`] per metre holds 1e10.
pub const MAX_QUANTITY: f64 = 1e12;

/// A number for an error message: as written when moderate, in exponent form when huge
/// or tiny (so `1e300` does not print 301 digits).
pub(crate) fn show(v: f64) -> String {
    if v == 0.0 || !v.is_finite() || (1e-6..1e15).contains(&v.abs()) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

impl Formulation {
    /// Parses and validates a formulation from TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let mut f: Formulation =
            toml::from_str(text).map_err(|e| Error::parse(origin, e.message().to_string() + &span_note(text, e.span())))?;
        f.origin = origin.to_string();
        f.validate()?;
        Ok(f)
    }

    /// Loads a formulation by path (a regular file of at most
    /// [`crate::io::MAX_FORMULATION_BYTES`]), or by the name of a built-in one (`paper-3mat`).
    pub fn load(name_or_path: &str) -> Result<Self> {
        let path = std::path::Path::new(name_or_path);
        if path.exists() {
            let text = crate::io::read_text_limited(path, crate::io::MAX_FORMULATION_BYTES)?;
            let mut f = Self::from_toml_str(&text, name_or_path)?;
            f.base_dir = path.parent().map(|p| p.to_path_buf());
            return Ok(f);
        }
        match builtin(name_or_path) {
            Some(text) => Self::from_toml_str(text, name_or_path),
            None => Err(Error::invalid(
                "formulation",
                format!("`{name_or_path}` is neither a file nor a built-in formulation ({})", builtin_names().join(", ")),
            )),
        }
    }

    /// This formulation with the keys of `overrides` replacing those of its `[mpc]`
    /// section (a closed-loop suite's controller compares formulations this way: horizon,
    /// forecast, terminal value, move blocking, solver budget), checked as a whole again.
    /// Errors name the field (`mpc.horizon_steps`, or `mpc` for an unknown key).
    pub fn with_mpc_overrides(&self, overrides: &toml::Table) -> Result<Self> {
        let toml::Value::Table(mut table) = toml::Value::try_from(&self.mpc).map_err(|e| Error::invalid("mpc", e.to_string()))? else {
            return Err(Error::invalid("mpc", "the section is not a table"));
        };
        for (k, v) in overrides {
            table.insert(k.clone(), v.clone());
        }
        let mut f = self.clone();
        f.mpc = toml::Value::Table(table).try_into().map_err(|e: toml::de::Error| Error::invalid("mpc", e.message().to_string()))?;
        f.validate()?;
        Ok(f)
    }

    /// The embedded default formulation (`paper-3mat`).
    pub fn default_builtin() -> Self {
        Self::load(DEFAULT_FORMULATION).expect("the embedded default formulation is valid")
    }
}

/// " (line L, column C)" for a byte span of `text`, or nothing.
fn span_note(text: &str, span: Option<std::ops::Range<usize>>) -> String {
    match span {
        Some(s) if s.start <= text.len() => {
            let before = &text[..s.start];
            let line = before.matches('\n').count() + 1;
            let col = s.start - before.rfind('\n').map_or(0, |p| p + 1) + 1;
            format!(" (line {line}, column {col})")
        }
        _ => String::new(),
    }
}
