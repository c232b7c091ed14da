//! The settings of the quasi-Newton solvers and the choices they make by value (gradient,
//! memory, seeding).

use serde::Deserialize;

/// How the gradient is computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GradientKind {
    /// Forward differences, one rollout per variable (the paper).
    ForwardDifference,
    /// Reverse mode: one forward rollout and one backward sweep.
    Adjoint,
}

/// Inverse-Hessian memory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Memory {
    /// A dense `T x T` inverse Hessian.
    Full,
    /// The last `k` pairs `(s, y)` (L-BFGS two-loop recursion).
    Limited(usize),
}

/// Settings of the quasi-Newton solvers; every constant of the method is here.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QnSettings {
    /// Armijo constant `c1` (the usual textbook value 1e-4).
    pub armijo_c1: f64,
    /// Backtracking factor of the step (halving).
    pub backtrack: f64,
    /// Most backtracking steps per iteration; 40 halvings reach 1e-12 of the first step.
    /// With `bracket`, the exponents `0..max_backtracks` of the step searched.
    pub max_backtracks: usize,
    /// Projected-gradient tolerance, relative to the rate range `u_max - u_min`.
    pub pg_tol: f64,
    /// Relative improvement of `f` below which an iteration counts as converged.
    pub ftol: f64,
    /// Forward-difference step (volumes per step per step): `sqrt(machine epsilon)`
    /// times the rate range, the classic choice for forward differences.
    pub fd_step: f64,
    /// Stall test: stop when the last `stall_window` iterations together improved `f` by
    /// less than `stall_tol * max(1, |f|)` (0 turns it off; off by default for `bfgs-fd`,
    /// the paper's method). At a kink of `J` (a station exactly at capacity, a speed on its
    /// limit) the quasi-Newton steps zigzag with tiny gains that the per-iteration `ftol`
    /// test never catches. Default 10. A closed-loop solve continues the last one, so a
    /// longer window (or none) earns more profit for more solve time; 10 keeps `lcv paper`
    /// within its time target. Where solve time is free, 0 is the better choice.
    pub stall_window: usize,
    /// Relative improvement over `stall_window` iterations below which the solve stops.
    pub stall_tol: f64,
    /// L-BFGS memory (pairs); ignored by the full-memory solvers. Default 8, the fastest of
    /// the memories measured on the cold timing instances.
    pub memory: usize,
    /// Cut every change to what the speed limits let through (see [`super::project`]). Off by
    /// default: on the paper's instances it stalls where the plan reaches the top speed,
    /// though it escapes the flat regions of small instances.
    pub normalise: bool,
    /// Backtrack to the minimiser of a quadratic model of the line (safeguarded to
    /// `[a/10, a/2]`) instead of plain halving. Off by default: it is no faster on the
    /// paper-scale timing instances and gives slightly worse plans.
    pub interpolate: bool,
    /// Extra solves from nearby plans (the best plan with its first quarter shifted up or
    /// down by a quarter of the rate range), the best kept: a way out of capacity kinks.
    pub restarts: usize,
    /// When to seed the solve with the best constant-speed plan (see [`Seed`]).
    pub seed: Seed,
    /// Search the step's exponent by brackets ([`super::bracket_exponent`]): the full step, then
    /// every third exponent until a trial passes, then bisection between the last failure
    /// and that pass. It takes halving's step whenever the trials fail below some exponent
    /// and pass from it on, in fewer trials when many halvings are needed (at a capacity
    /// kink the first passing step can be 2^-30 or smaller, or none of 40 pass). On by
    /// default for `bfgs-adjoint` and `lbfgs-adjoint` (it needs the adjoint's recorded
    /// trials); `bfgs-fd` halves, as the paper does.
    pub bracket: bool,
}

/// Seeding a solve with the best constant speed: a coarse one-dimensional search over
/// constant-speed plans (each ramping to its speed as fast as the rate limits allow: a
/// grid of [`SEED_GRID`] speeds over `[r_min, r_max]`, then [`SEED_REFINE`] golden-section
/// steps: [`SEED_GRID`]` + `[`SEED_REFINE`]` + 3` rollouts with the start's own), and the quasi-Newton
/// iterations start from that plan when it is worth more than the given start.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Seed {
    /// Only when the start is the hold plan (every change 0: the caller has no plan, as in
    /// a first solve or a cold start). The default of `bfgs-adjoint` and `lbfgs-adjoint`.
    #[default]
    Auto,
    /// Before every solve (also from a shifted previous plan).
    Always,
    /// Never: the given start as it is (the paper's method, `bfgs-fd`).
    Never,
}

/// Grid points of the seeding search (see [`Seed`]).
pub const SEED_GRID: usize = 7;
/// Golden-section steps of the seeding search (see [`Seed`]).
pub const SEED_REFINE: usize = 5;

/// Most line-search trials per iteration ([`QnSettings::max_backtracks`]): halving 1000
/// times reaches 1e-301 of the first step.
pub const MAX_BACKTRACKS: usize = 1000;
/// Longest stall window ([`QnSettings::stall_window`]; its ring is allocated per solver).
pub const MAX_STALL_WINDOW: usize = 10_000;
/// Most restarts ([`QnSettings::restarts`]).
pub const MAX_RESTARTS: usize = 100;

impl QnSettings {
    /// Checks every setting's range; errors name `solver.NAME.FIELD` (`name` is the
    /// registered name). `memory` is checked whatever the solver (the full-memory ones
    /// ignore it): at most `MAX_MEMORY` (1000).
    pub fn validate(&self, name: &str) -> crate::Result<()> {
        use crate::solvers::check;
        let s = self;
        check::open(name, "armijo_c1", s.armijo_c1, 0.0, 1.0)?;
        check::open(name, "backtrack", s.backtrack, 0.0, 1.0)?;
        check::count(name, "max_backtracks", s.max_backtracks, 1, MAX_BACKTRACKS)?;
        check::finite_at_least(name, "pg_tol", s.pg_tol, 0.0)?;
        check::finite_at_least(name, "ftol", s.ftol, 0.0)?;
        check::open(name, "fd_step", s.fd_step, 0.0, 1.0)?;
        check::count(name, "stall_window", s.stall_window, 0, MAX_STALL_WINDOW)?;
        check::finite_at_least(name, "stall_tol", s.stall_tol, 0.0)?;
        check::count(name, "memory", s.memory, 0, check::MAX_MEMORY)?;
        check::count(name, "restarts", s.restarts, 0, MAX_RESTARTS)
    }
}

impl Default for QnSettings {
    fn default() -> Self {
        QnSettings {
            armijo_c1: 1e-4,
            backtrack: 0.5,
            max_backtracks: 40,
            pg_tol: 1e-9,
            ftol: 1e-10,
            fd_step: f64::EPSILON.sqrt(),
            memory: 8,
            stall_window: 10,
            stall_tol: 1e-6,
            restarts: 0,
            seed: Seed::Auto,
            normalise: false,
            interpolate: false,
            bracket: true,
        }
    }
}
