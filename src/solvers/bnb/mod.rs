//! `bnb`: spatial branch-and-bound over the speeds, certifying how far its plan is from
//! the optimum (`formulations/CONVEX.md`, section "Spatial branch-and-bound").
//!
//! A node is a box of speed intervals `r_l in [a_l, b_l]` (made consistent with the rate
//! limits, [`crate::solvers::relaxation::SpeedBox`]); its bound is the optimum of the
//! relaxation LP over the plans of the box ([`crate::solvers::relaxation::RelaxationLp`],
//! one LP pattern for the whole tree, values rewritten in place), which is at least the
//! value of every plan whose speeds lie in the box. Search is best-bound first: the
//! open node of the largest bound is split at one step (by default the widest interval,
//! the earliest on ties; [`Branching`]), at the whole number inside the interval nearest
//! its middle, else the middle.
//! Incumbents are the LP plans of every node made feasible and scored on the true model,
//! and the plans of local solvers (`lbfgs-adjoint`, `spg-speed` by default) started from
//! the start plan, the root's LP plan and every node plan that improves the incumbent.
//! A node whose bound does not exceed the incumbent's value is closed. Anytime: at every
//! moment there is an incumbent, a certified bound (the largest bound of an open or
//! closed node, at least the incumbent) and a gap. Deterministic: no randomness, ties
//! of the bound go to the older node. With two threads ([`BnbSettings::threads`]) the two
//! children of a node are solved at once, the lower one always by the root's LP and the
//! upper one by a second LP, so the tree is the same with one thread or two.

mod node;
mod search;

use std::time::Instant;

use serde::{Deserialize, Serialize};

pub use node::{choose_step, split_point, Node};
pub use search::{certify, rank_loads, relative_gap, GAP_FLOOR};

use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// Which step a node is split at.
#[derive(Clone, Copy, Debug, Default, Deserialize, Serialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Branching {
    /// The widest speed interval, the earliest step on ties (default: measured to close
    /// tiny instances in far fewer nodes, see `formulations/CONVEX.md`).
    #[default]
    Widest,
    /// The step whose LP solution is furthest from the true products and weights
    /// ([`crate::solvers::relaxation::RelaxationLp::violation`]).
    Violation,
}

/// Settings of `bnb`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BnbSettings {
    /// Relative gap at which the search stops (dimensionless; see [`relative_gap`]).
    pub gap: f64,
    /// Most nodes branched.
    pub max_nodes: usize,
    /// Intervals narrower than this are not split (volumes per step).
    pub min_width: f64,
    /// The branching rule.
    pub branching: Branching,
    /// Clarabel's gap and feasibility tolerance (every node bound is a weak-duality
    /// bound, valid at any tolerance).
    pub tol: f64,
    /// Relative safety margin added to every LP bound for rounding.
    pub margin: f64,
    /// Local solvers that propose incumbents (registry names).
    pub local: Vec<String>,
    /// Iteration budget of each local solve.
    pub local_iterations: usize,
    /// Most wall time of each local solve (s).
    pub local_time_s: f64,
    /// Run the local solvers from every node plan that improves the incumbent.
    pub local_on_improvement: bool,
    /// Rounds of reduced-cost tightening of each node's speeds (each a re-solve when the
    /// box shrank; default 0, off: not yet measured at paper scale since a fix).
    pub tighten_rounds: usize,
    /// Optimization-based bound tightening at the root: the speeds of the first this
    /// many steps, two LPs each with the cutoff `J >= incumbent`
    /// ([`crate::solvers::relaxation::RelaxationLp::obbt`]), then the root LP again over
    /// the shrunk box (default 0, off).
    pub obbt_steps: usize,
    /// Optimization-based bound tightening of station loads at the root (after
    /// `obbt_steps`): this many loads whose proportional-picking envelopes are the
    /// loosest (the most overpicked at the root LP's optimum, then the widest part of
    /// their interval above the station's capacity, see [`rank_loads`]), two LPs each with the cutoff `J >= incumbent`
    /// ([`crate::solvers::relaxation::RelaxationLp::obbt_loads`]); the cut intervals then
    /// enter the state bounds of the root and of every node (default 0, off).
    pub obbt_loads: usize,
    /// Threads solving node LPs: 1, or 2 (the two children of a node solved at once, each
    /// on its own LP; the same nodes, bounds and plans as with 1, only sooner).
    pub threads: usize,
}

impl Default for BnbSettings {
    fn default() -> Self {
        BnbSettings {
            gap: 1e-3,
            max_nodes: 100_000,
            min_width: 1e-6,
            branching: Branching::Widest,
            tol: 1e-5,
            margin: 1e-6,
            local: vec!["lbfgs-adjoint".into(), "spg-speed".into()],
            local_iterations: 200,
            local_time_s: 5.0,
            local_on_improvement: true,
            tighten_rounds: 0,
            obbt_steps: 0,
            obbt_loads: 0,
            threads: 2,
        }
    }
}

impl BnbSettings {
    /// Checks every setting's range; errors name `solver.bnb.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        use super::check;
        check::closed_open("bnb", "gap", self.gap, 0.0, 1.0)?;
        check::count("bnb", "max_nodes", self.max_nodes, 0, 100_000_000)?;
        check::closed_open("bnb", "min_width", self.min_width, 0.0, 1e3)?;
        check::open("bnb", "tol", self.tol, 0.0, 1e-2)?;
        check::finite_at_least("bnb", "margin", self.margin, 0.0)?;
        check::count("bnb", "local_iterations", self.local_iterations, 1, 1_000_000)?;
        check::count("bnb", "tighten_rounds", self.tighten_rounds, 0, 100)?;
        check::count("bnb", "obbt_steps", self.obbt_steps, 0, 100_000)?;
        check::count("bnb", "obbt_loads", self.obbt_loads, 0, 1_000_000)?;
        check::count("bnb", "threads", self.threads, 1, 2)?;
        check::closed_open("bnb", "local_time_s", self.local_time_s, 0.0, 86_400.0)?;
        for name in &self.local {
            if name == "bnb" || name == "relaxation" {
                return Err(crate::error::Error::invalid("solver.bnb.local", format!("`{name}` is not a local solver")));
            }
            super::build(name, &super::Settings::new())
                .map_err(|_| crate::error::Error::invalid("solver.bnb.local", format!("`{name}` is not a solver")))?;
        }
        Ok(())
    }
}

/// What a certification found.
#[derive(Clone, Debug, Serialize)]
pub struct Certificate {
    /// The incumbent plan `u_0..u_{T-1}` (volumes per step per step).
    pub plan: Vec<f64>,
    /// Its value on the true model ($).
    pub value: f64,
    /// Certified upper bound on the optimum ($); `None` if the root LP was not solved.
    pub bound: Option<f64>,
    /// [`relative_gap`] of the incumbent below the bound.
    pub gap: Option<f64>,
    /// Nodes branched.
    pub nodes: usize,
    /// Nodes left open.
    pub open: usize,
    /// Wall time (s).
    pub seconds: f64,
    /// The root relaxation's bound ($).
    pub root_bound: Option<f64>,
    /// Time of the root LP (s).
    pub root_seconds: f64,
    /// Clarabel's interior-point iterations over every LP.
    pub lp_iterations: u64,
    /// Size of the LP: variables, rows, nonzeros.
    pub lp_size: (usize, usize, usize),
    /// LPs solved: node LPs, re-solves and the bound-tightening LPs.
    pub lps: usize,
    /// Of which the root's optimization-based bound-tightening LPs (speeds and loads).
    pub obbt_lps: usize,
    /// Station loads whose interval the root's load tightening shrank.
    pub loads_shrunk: usize,
    /// `converged` (gap reached or tree exhausted), `time-limit` or `iteration-limit`
    /// (the node budget).
    pub status: Status,
}

/// The state of a running search, reported after every node.
#[derive(Clone, Copy, Debug)]
pub struct Progress {
    /// Nodes branched.
    pub nodes: usize,
    /// Nodes open.
    pub open: usize,
    /// Certified bound ($).
    pub bound: f64,
    /// Incumbent value ($).
    pub value: f64,
    /// Time since the start (s).
    pub seconds: f64,
}

/// The branch-and-bound solver.
#[derive(Clone, Debug, Default)]
pub struct Bnb {
    /// Settings.
    pub settings: BnbSettings,
    /// The certificate of the last solve.
    pub last: Option<Certificate>,
}

impl Bnb {
    /// From registry settings.
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: BnbSettings = super::parse_settings("bnb", settings)?;
        s.validate()?;
        Ok(Bnb { settings: s, last: None })
    }
}

impl Solver for Bnb {
    fn name(&self) -> &str {
        "bnb"
    }

    /// Runs [`certify`] within the budget (its iterations count LP solves; nodes from
    /// the settings); the report's bound is the certified bound, its iterations the
    /// nodes branched.
    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let cert = certify(problem, start, budget, &self.settings, None);
        let mut ws = problem.workspace();
        let mut rep = SolveReport::scored(problem, cert.plan.clone(), cert.status.clone(), t0.elapsed(), &mut ws);
        rep.iterations = cert.nodes;
        rep.bound = cert.bound.map(|b| b.max(rep.value));
        self.last = Some(cert);
        rep
    }
}
