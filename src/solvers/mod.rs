//! Every planning method, behind the [`crate::mpc::Solver`] trait, and the registry that
//! builds them by name with settings (DESIGN.md section 6).
//!
//! Usage: [`build`] a solver by one of the names of [`SOLVERS`] with a JSON object of
//! settings (each solver rejects fields it does not know; every solver also takes
//! `starts`, see [`MultiStart`]), then call its `solve`.

mod baselines;
pub mod bnb;
pub mod budget;
mod constant;
pub mod external;
pub mod global;
mod lbfgsb;
mod multistart;
pub mod newton_cg;
mod panoc;
pub mod pqn;
pub mod quasi_newton;
pub mod relaxation;
pub mod scp;
pub(crate) mod spg;

pub use baselines::{local_target, maximise_1d, maximise_1d_within, BestConstant, LocalRule, Maximum};
pub use constant::ConstantSpeed;
pub use global::{Global, GlobalSettings};
pub use lbfgsb::Lbfgsb;
pub use multistart::MultiStart;
pub use newton_cg::{NewtonCg, NewtonCgSettings};
pub use panoc::Panoc;
pub use pqn::{Pqn, PqnSettings};
pub use quasi_newton::QuasiNewton;
pub use spg::{Spg, SpgSettings};

/// The solver the MPC uses when none is named.
pub const DEFAULT_SOLVER: &str = "lbfgs-adjoint";

use crate::error::{Error, Result};
use crate::mpc::Solver;

/// Solver settings as given in a suite or formulation: a JSON object whose fields each
/// solver reads into its own settings struct (unknown fields rejected by that struct).
pub type Settings = serde_json::Map<String, serde_json::Value>;

/// Solvers that take a `move_blocks` setting (see [`crate::mpc::blocking`]).
pub const MOVE_BLOCKING: &[&str] = &["lbfgsb"];

/// Names [`build`] accepts, with a one-line description each.
pub const SOLVERS: &[(&str, &str)] = &[
    ("constant", "hold the current speed (or ramp to `speed_r` and hold it)"),
    ("bfgs-fd", "the paper: forward-difference gradient, BFGS, Armijo backtracking, box projection"),
    ("bfgs-adjoint", "BFGS on the exact adjoint gradient, box projection"),
    ("lbfgs-adjoint", "L-BFGS on the exact adjoint gradient, box projection (default)"),
    ("panoc", "OpEn's PANOC on the adjoint gradient over the box of speed changes"),
    ("lbfgsb", "rcompat-lbfgsb's L-BFGS-B (R's optim semantics) on the adjoint gradient over the box of speed changes"),
    ("spg-speed", "spectral projected gradient over the speeds in the rate-limit polytope (exact projection), adjoint speed derivatives"),
    (
        "pqn-speed",
        "projected limited-memory quasi-Newton over the speeds in the rate-limit polytope (inner projected gradient on the model)",
    ),
    ("pqn-smooth", "pqn-speed on a smooth reading of J (integer speeds and loads at capacity rounded), then polished on the true J"),
    ("best-constant", "the best fixed speed over the horizon (grid + golden section)"),
    ("local", "per-station feedback: the slowest speed at which no station overflows"),
    ("scp-qp", "sequential convex programming, condensed QP subproblems in a box trust region (Clarabel)"),
    ("scp-qp-speed", "scp-qp warmed up by pqn-speed, trial speeds realised by the exact projection onto the rate-limit polytope"),
    ("scp-socp", "sequential convex programming, SOCP subproblems in a ball trust region (Clarabel)"),
    ("scp-risk", "scp-socp maximising the value minus kappa standard deviations from the start variance"),
    ("external", "a command in any language speaking the lcv-external/1 protocol on stdin/stdout (settings: command, timeout_s, time)"),
    ("relaxation", "McCormick relaxation of the whole problem: a certified upper bound and a feasible plan"),
    ("newton-cg", "trust-region Newton-CG over the speeds on exact Hessian-vector products (forward-over-adjoint), polytope projection"),
    ("global", "multistart (constant, ramp, optionally relaxation starts) and iterated local search around an inner solver, anytime"),
    ("bnb", "spatial branch-and-bound over the speed intervals on the relaxation: incumbent, certified bound, gap"),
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

/// Builds a solver by its registered name with `settings`. Every solver also accepts
/// `starts` (extra constant-speed starts, see [`MultiStart`]).
pub fn build(name: &str, settings: &Settings) -> Result<Box<dyn Solver>> {
    let mut own = settings.clone();
    match own.remove("starts") {
        None => build_one(name, &own),
        Some(v) => {
            let k = v.as_u64().ok_or_else(|| Error::invalid(format!("solver.{name}.starts"), format!("{v} is not a count")))?;
            if k > 64 {
                return Err(Error::invalid(format!("solver.{name}.starts"), format!("{k}: at most 64")));
            }
            Ok(Box::new(MultiStart::new(build_one(name, &own)?, k as usize)))
        }
    }
}

fn build_one(name: &str, settings: &Settings) -> Result<Box<dyn Solver>> {
    match name {
        "constant" => Ok(Box::new(ConstantSpeed::from_settings(settings)?)),
        "bfgs-fd" => Ok(Box::new(QuasiNewton::bfgs_fd(settings)?)),
        "bfgs-adjoint" => Ok(Box::new(QuasiNewton::bfgs_adjoint(settings)?)),
        "lbfgs-adjoint" => Ok(Box::new(QuasiNewton::lbfgs_adjoint(settings)?)),
        "panoc" => Ok(Box::new(Panoc::from_settings(settings)?)),
        "lbfgsb" => Ok(Box::new(Lbfgsb::from_settings(settings)?)),
        "spg-speed" => Ok(Box::new(Spg::from_settings(settings)?)),
        "pqn-speed" => Ok(Box::new(Pqn::from_settings(settings)?)),
        "pqn-smooth" => Ok(Box::new(Pqn::smooth_from_settings(settings)?)),
        "best-constant" => Ok(Box::new(BestConstant::from_settings(settings)?)),
        "local" => {
            if let Some(k) = settings.keys().next() {
                return Err(Error::invalid(format!("solver.local.{k}"), "`local` takes no settings"));
            }
            Ok(Box::new(LocalRule))
        }
        "scp-qp" => Ok(Box::new(scp::Scp::from_settings(name, scp::Variant::Qp, settings)?)),
        "scp-qp-speed" => Ok(Box::new(scp::Scp::speed_from_settings(settings)?)),
        "scp-socp" => Ok(Box::new(scp::Scp::from_settings(name, scp::Variant::Socp, settings)?)),
        "scp-risk" => Ok(Box::new(scp::Scp::from_settings(name, scp::Variant::Risk, settings)?)),
        "relaxation" => Ok(Box::new(relaxation::Relaxation::from_settings(settings)?)),
        "external" => Ok(Box::new(external::External::from_settings(settings)?)),
        "global" => Ok(Box::new(Global::from_settings(settings)?)),
        "newton-cg" => Ok(Box::new(NewtonCg::from_settings(settings)?)),
        "bnb" => Ok(Box::new(bnb::Bnb::from_settings(settings)?)),
        _ => Err(Error::invalid(
            "solver",
            format!("`{name}` is not a solver; known: {}", SOLVERS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")),
        )),
    }
}

/// Range checks of solver settings, shared by every settings struct's `validate()`: each
/// error names the field as `solver.NAME.FIELD`.
pub(crate) mod check {
    use crate::error::{Error, Result};

    /// Largest limited memory (pairs) any solver accepts: far beyond any use, and small
    /// enough that its buffers (`2 * memory * T` numbers) stay modest.
    pub const MAX_MEMORY: usize = 1000;

    fn bad(solver: &str, field: &str, why: String) -> Error {
        Error::invalid(format!("solver.{solver}.{field}"), why)
    }

    /// A count in `[lo, hi]`.
    pub fn count(solver: &str, field: &str, v: usize, lo: usize, hi: usize) -> Result<()> {
        if (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(bad(solver, field, format!("{v} must be in [{lo}, {hi}]")))
        }
    }

    /// A finite number `>= lo`.
    pub fn finite_at_least(solver: &str, field: &str, v: f64, lo: f64) -> Result<()> {
        if v.is_finite() && v >= lo {
            Ok(())
        } else {
            Err(bad(solver, field, format!("{v} must be a finite number >= {lo}")))
        }
    }

    /// A finite number `> lo`.
    pub fn finite_above(solver: &str, field: &str, v: f64, lo: f64) -> Result<()> {
        if v.is_finite() && v > lo {
            Ok(())
        } else {
            Err(bad(solver, field, format!("{v} must be a finite number > {lo}")))
        }
    }

    /// A number in the open interval `(lo, hi)`.
    pub fn open(solver: &str, field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
        if v > lo && v < hi {
            Ok(())
        } else {
            Err(bad(solver, field, format!("{v} must be in ({lo}, {hi})")))
        }
    }

    /// A number in the half-open interval `[lo, hi)`.
    pub fn closed_open(solver: &str, field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
        if v >= lo && v < hi {
            Ok(())
        } else {
            Err(bad(solver, field, format!("{v} must be in [{lo}, {hi})")))
        }
    }
}
