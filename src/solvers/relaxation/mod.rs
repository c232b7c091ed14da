//! `relaxation`: a convex relaxation of the whole MPC problem whose optimum is an upper
//! bound on the value of every feasible plan (DESIGN.md section 6, `formulations/CONVEX.md`).
//!
//! The speed of each step is written as a convex combination `w_{l,s}` of the integer
//! shifts (`sum_s w = 1`, `sum_s s w = r_l`, each weight within the range of its hat
//! weight over the step's speed interval); the products `z = w_{l,s} x_l[j]` are bounded
//! by McCormick envelopes with state bounds from interval propagation over the speed
//! intervals ([`intervals`]); picking is relaxed to per-volume picks within their
//! propagated bounds and McCormick envelopes of the proportional rule. Every true
//! trajectory is feasible for this linear program ([`lp`]), so its optimum bounds `J`
//! from above; the bound reported is a weak-duality bound from Clarabel's dual point
//! ([`ipm`]), valid whatever the solver's tolerance or status. A problem's operating
//! costs ([`Problem::costs`]) enter as epigraph columns above tangent cuts of the energy
//! and the wear, so they lower the bound and keep it valid. The same LP over a box of speed intervals is the node bound of the
//! branch-and-bound [`crate::solvers::bnb`]. The returned plan is the relaxation's
//! speeds made feasible and scored on the true model (or the start plan, whichever is
//! better).

#[cfg(feature = "highs")]
pub mod highs_lp;
pub mod intervals;
pub mod ipm;
pub mod lp;

use std::time::Instant;

use serde::Deserialize;

use super::budget::Meter;
use super::scp::lin::plan_of;
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};
pub use intervals::{
    metered_share, share_bounds, state_bounds, state_bounds_clamped, state_bounds_in, weight_bounds, SpeedBox, StateBounds,
};
pub use lp::{LpSolution, RelaxationLp};

/// Settings of `relaxation`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RelaxationSettings {
    /// Clarabel's gap and feasibility tolerance (the bound stays valid at any tolerance;
    /// a looser one is faster and a little looser).
    pub tol: f64,
    /// Relative safety margin added to the bound for rounding.
    pub margin: f64,
    /// The LP gets at least this much time whatever the solve's budget (s; default 0:
    /// the budget's time left is Clarabel's time limit, and a solve stopped by it still
    /// returns a valid, looser bound). A suite that wants converged bounds at paper
    /// scale within a short budget asks for more here (`benchmarks/paper-scale.toml`).
    pub min_time_s: f64,
}

/// Largest [`RelaxationSettings::min_time_s`] (s): a day.
pub const MAX_MIN_TIME_S: f64 = 86_400.0;

impl RelaxationSettings {
    /// Checks every setting's range; errors name `solver.relaxation.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        use super::check;
        check::open("relaxation", "tol", self.tol, 0.0, 1e-2)?;
        check::finite_at_least("relaxation", "margin", self.margin, 0.0)?;
        check::closed_open("relaxation", "min_time_s", self.min_time_s, 0.0, MAX_MIN_TIME_S)
    }
}

impl Default for RelaxationSettings {
    fn default() -> Self {
        RelaxationSettings { tol: 1e-8, margin: 1e-6, min_time_s: 0.0 }
    }
}

/// Largest relaxation LP `relaxation` and `bnb` build, in the estimate of
/// [`lp_entries`]: 2e9. Above it a (valid) problem is refused with
/// [`Status::InvalidInput`] before any allocation. The committed hard sets' largest LP
/// (378k columns, 1.9k per step) scores 7.2e8 and peaks at 1.2 GB of memory in
/// `lcv solve --solver relaxation` (`bnb` holds up to three LPs of the same size: the
/// root's and two children's).
pub const MAX_LP_ENTRIES: usize = 2_000_000_000;

/// A cheap estimate of the relaxation LP's memory of `p` (entries of 8 bytes), from its
/// column layout alone: columns `C` times (columns per step + 16). The LP's rows and
/// nonzeros grow with `C` (a few each per column); Clarabel's factor of its KKT system,
/// which couples each step with the next only, fills within about one step's columns of
/// each column. Saturating.
pub fn lp_entries(p: &Problem) -> usize {
    let lay = super::scp::lin::Layout::new(p);
    let cols = lp::cols_of(p, &lay, 0).ncols;
    cols.saturating_mul((cols / lay.t.max(1)).saturating_add(16))
}

/// `Err(reason)` when [`lp_entries`] of `p` is above [`MAX_LP_ENTRIES`].
pub fn check_size(p: &Problem) -> Result<(), String> {
    let need = lp_entries(p);
    if need > MAX_LP_ENTRIES {
        let model = &p.instance.model;
        return Err(format!(
            "{} x {} x {} (materials x volumes x horizon): the relaxation LP needs about {need} entries, beyond the limit {MAX_LP_ENTRIES}",
            model.n_materials(),
            model.n_volumes(),
            p.n_vars()
        ));
    }
    Ok(())
}

/// The relaxation solver.
#[derive(Clone, Debug, Default)]
pub struct Relaxation {
    /// Settings.
    pub settings: RelaxationSettings,
    /// Size of the last LP: variables, rows, nonzeros.
    pub size: (usize, usize, usize),
    /// Time inside Clarabel in the last solve (s).
    pub conic_seconds: f64,
    /// Clarabel's interior-point iterations in the last solve.
    pub iterations: u32,
}

impl Relaxation {
    /// From registry settings.
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: RelaxationSettings = super::parse_settings("relaxation", settings)?;
        s.validate()?;
        Ok(Relaxation { settings: s, ..Default::default() })
    }
}

/// The relaxation's optimum and speeds.
pub struct Bound {
    /// Upper bound on `J` ($), including the tolerance margin.
    pub bound: f64,
    /// The relaxation's speeds `r_0..r_{T-1}` (volumes per step).
    pub r: Vec<f64>,
    /// Clarabel's status.
    pub status: clarabel::solver::SolverStatus,
}

impl Relaxation {
    /// Builds and solves the root relaxation of `p` (every reachable plan); `None` if
    /// Clarabel fails.
    pub fn bound(&mut self, p: &Problem, time_limit_s: f64) -> Option<Bound> {
        let mut sb = SpeedBox::reachable(p);
        sb.propagate(p);
        let mut bounds = StateBounds::default();
        state_bounds_in(p, &sb, &mut bounds);
        let mut lp = RelaxationLp::new(p, self.settings.tol, self.settings.margin);
        let sol = lp.solve(p, &bounds, time_limit_s);
        self.size = lp.size();
        let sol = sol?;
        self.conic_seconds = sol.seconds;
        self.iterations = sol.iterations;
        Some(Bound { bound: sol.bound, r: sol.r, status: sol.status })
    }
}

impl Solver for Relaxation {
    fn name(&self) -> &str {
        "relaxation"
    }

    /// Clarabel's time limit is the budget's time left, or `min_time_s` if that is more;
    /// when it runs out the start plan is returned with [`Status::TimeLimit`] (no bound).
    /// A problem beyond [`MAX_LP_ENTRIES`] gets the start plan with
    /// [`Status::InvalidInput`].
    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let meter = Meter::start(budget);
        let mut ws = problem.workspace();
        let mut start_plan = start.to_vec();
        problem.sanitize(&mut start_plan);
        if let Err(why) = check_size(problem) {
            return SolveReport::scored(problem, start_plan, Status::InvalidInput(why), t0.elapsed(), &mut ws);
        }
        let start_value = problem.value(&start_plan, &mut ws);
        let limit = meter.time_left().as_secs_f64().max(self.settings.min_time_s);
        let Some(b) = self.bound(problem, limit) else {
            let status = if meter.elapsed().as_secs_f64() >= limit {
                Status::TimeLimit
            } else {
                Status::NumericalFailure("clarabel did not solve the relaxation; start plan returned".into())
            };
            return SolveReport::scored(problem, start_plan, status, t0.elapsed(), &mut ws);
        };
        let plan = plan_of(problem, &b.r);
        let v = problem.value(&plan, &mut ws);
        let chosen = if v >= start_value { plan } else { start_plan };
        // The bound is valid at any iterate (`ipm`); the status says whether Clarabel
        // converged or ran out of time or iterations first.
        let status = match b.status {
            clarabel::solver::SolverStatus::MaxTime => Status::TimeLimit,
            clarabel::solver::SolverStatus::MaxIterations => Status::IterationLimit,
            _ => Status::Converged,
        };
        let mut rep = SolveReport::scored(problem, chosen, status, t0.elapsed(), &mut ws);
        rep.evaluations = 3;
        rep.iterations = 1;
        rep.bound = Some(b.bound);
        rep
    }
}
