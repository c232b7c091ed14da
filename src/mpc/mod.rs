//! The MPC problem of one solve (DESIGN.md section 5) and the [`Solver`] trait every
//! method implements, so the harness, the closed loop and an embedding controller treat
//! all methods alike.
//!
//! The decision variables are the speed changes `u_0..u_{T-1}` (volumes per step per
//! step), boxed by `[u_min, u_max]`; `u_{T-1}` reaches no step value. A line of several
//! belts would make this a longer flat vector with the same kind of bounds; solvers see
//! only [`Problem::n_vars`], [`Problem::lower`], [`Problem::upper`] and
//! [`Problem::value`] (plus gradients, where a solver needs them).
//!
//! Usage: make a [`Problem`] from an [`Instance`] (or from a
//! closed-loop step, [`build`]), build a solver with [`crate::solvers::build`], and call
//! [`Solver::solve`] with a start plan and a [`Budget`]; the [`SolveReport`] holds the plan,
//! its value on the true model and the status.

pub mod blocking;
pub mod build;
pub mod costs;
pub mod gradient;
pub mod hessian;
pub mod smooth;
pub mod speed_space;
pub mod status;

use std::time::Duration;

use serde::Serialize;

use crate::instance::Instance;
use crate::model::{rollout, Workspace};
pub use costs::OperatingCosts;
pub use status::{Status, StatusKind};

/// One MPC solve: the instance, with the forecast flattened once.
#[derive(Clone, Debug)]
pub struct Problem {
    /// The instance (model, start state, horizon, forecast, terminal prices).
    pub instance: Instance,
    inflow: Vec<f64>,
    costs: Option<OperatingCosts>,
}

impl Problem {
    /// The problem of a validated instance.
    pub fn new(instance: Instance) -> Self {
        let inflow = instance.forecast_flat();
        Problem { instance, inflow, costs: None }
    }

    /// Sets the operating costs of the objective (energy, wear; `None`: off, the default).
    pub fn set_costs(&mut self, costs: Option<OperatingCosts>) {
        self.costs = costs;
    }

    /// The operating costs in the objective, if any.
    pub fn costs(&self) -> Option<&OperatingCosts> {
        self.costs.as_ref()
    }

    /// Number of decision variables (`T` speed changes).
    pub fn n_vars(&self) -> usize {
        self.instance.horizon
    }

    /// Lower bound of every speed change `u_min`.
    pub fn lower(&self) -> f64 {
        self.instance.model.belt.u_min
    }

    /// Upper bound of every speed change `u_max`.
    pub fn upper(&self) -> f64 {
        self.instance.model.belt.u_max
    }

    /// The forecast infeed, step-major (`T*n`).
    pub fn inflow(&self) -> &[f64] {
        &self.inflow
    }

    /// Replaces the start state and speed (closed loop: the new estimate), without allocating.
    pub fn set_start(&mut self, x: &[f64], r: f64) {
        self.instance.start.x.copy_from_slice(x);
        self.instance.start.r = r;
    }

    /// Replaces the forecast with `rows` (step-major `T*n`), without allocating.
    pub fn set_forecast_flat(&mut self, flat: &[f64]) {
        let n = self.instance.model.n_materials();
        for (row, src) in self.instance.forecast.iter_mut().zip(flat.chunks_exact(n)) {
            row.copy_from_slice(src);
        }
        self.inflow.copy_from_slice(flat);
    }

    /// A workspace sized for this problem.
    pub fn workspace(&self) -> Workspace {
        Workspace::new(&self.instance.model)
    }

    /// `J(u)` on the true model ($), less the operating costs when set. `u` must have
    /// [`Self::n_vars`] entries.
    pub fn value(&self, u: &[f64], ws: &mut Workspace) -> f64 {
        let i = &self.instance;
        let v = rollout(&i.model, &i.start, u, &self.inflow, i.terminal.as_deref(), ws);
        match &self.costs {
            None => v,
            Some(c) => v - self.cost_of_plan(c, u),
        }
    }

    /// The operating costs of plan `u` ($), as [`OperatingCosts::of_speeds`] of its
    /// speeds, without allocating.
    fn cost_of_plan(&self, c: &OperatingCosts, u: &[f64]) -> f64 {
        let b = &self.instance.model.belt;
        let mut r = self.instance.start.r;
        let mut total = 0.0;
        for (k, du) in u.iter().enumerate() {
            total += c.energy(r).0;
            if k + 1 < u.len() {
                let next = b.next_speed(r, *du);
                total += c.wear * (next - r) * (next - r);
                r = next;
            }
        }
        total
    }

    /// The speeds `r_0..r_{T-1}` a plan produces (volumes per step).
    pub fn speeds(&self, u: &[f64]) -> Vec<f64> {
        let b = &self.instance.model.belt;
        let mut r = self.instance.start.r;
        u.iter()
            .map(|du| {
                let now = r;
                r = b.next_speed(r, *du);
                now
            })
            .collect()
    }

    /// Projects a plan into the bounds, replaces non-finite entries by 0 and sets the last
    /// (ineffective) change to 0: what every solver returns passes through this.
    pub fn sanitize(&self, u: &mut [f64]) {
        let (lo, hi) = (self.lower(), self.upper());
        for v in u.iter_mut() {
            *v = if v.is_finite() { v.clamp(lo, hi) } else { 0.0 };
        }
        if let Some(last) = u.last_mut() {
            *last = 0.0;
        }
    }

    /// The plan shifted by one step for the next solve (warm start): drop `u_0`, append
    /// a hold (0).
    pub fn shift_plan(u: &[f64]) -> Vec<f64> {
        let mut s: Vec<f64> = u.iter().skip(1).copied().collect();
        s.push(0.0);
        s
    }
}

/// Limits of one solve.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Budget {
    /// Most iterations of the solver's main loop.
    pub max_iterations: usize,
    /// Most wall time; a controller must answer before its step ends.
    pub max_time: Duration,
}

impl Default for Budget {
    fn default() -> Self {
        Budget { max_iterations: 200, max_time: Duration::from_millis(500) }
    }
}

/// What a solver returns.
#[derive(Clone, Debug, Serialize)]
pub struct SolveReport {
    /// The plan `u_0..u_{T-1}` (sanitized: inside the bounds, `u_{T-1} = 0`).
    pub plan: Vec<f64>,
    /// Its value `J` scored on the true model ($).
    pub value: f64,
    /// How the solve ended.
    pub status: Status,
    /// Iterations of the main loop.
    pub iterations: usize,
    /// Objective evaluations (rollouts), including those inside gradients.
    pub evaluations: usize,
    /// Gradient evaluations.
    pub gradient_evaluations: usize,
    /// Wall time of the solve.
    #[serde(serialize_with = "ser_secs")]
    pub wall_time: Duration,
    /// An upper bound on the optimum, for solvers that certify one ($).
    pub bound: Option<f64>,
}

fn ser_secs<S: serde::Serializer>(d: &Duration, s: S) -> std::result::Result<S::Ok, S::Error> {
    s.serialize_f64(d.as_secs_f64())
}

impl SolveReport {
    /// A report for `plan`: sanitizes it and scores it on the true model.
    pub fn scored(problem: &Problem, mut plan: Vec<f64>, status: Status, wall_time: Duration, ws: &mut Workspace) -> Self {
        problem.sanitize(&mut plan);
        let value = problem.value(&plan, ws);
        SolveReport { plan, value, status, iterations: 0, evaluations: 1, gradient_evaluations: 0, wall_time, bound: None }
    }

    /// The report of a solve refused because `start` does not have one entry per variable
    /// of `problem` (`InvalidInput`, the zero plan scored), or `None` when it does.
    pub fn wrong_start(problem: &Problem, start: &[f64], wall_time: Duration) -> Option<Self> {
        let t = problem.n_vars();
        (start.len() != t).then(|| {
            let why = format!("start plan of {} entries for {t} variables", start.len());
            SolveReport::scored(problem, vec![0.0; t], Status::InvalidInput(why), wall_time, &mut problem.workspace())
        })
    }
}

/// A method that plans speed changes for an MPC [`Problem`].
///
/// `&mut self` lets a solver keep working memory across the solves of a closed loop
/// (allocated once, reused every control step).
pub trait Solver: Send {
    /// The name it is registered under (`bfgs-fd`, `scp-qp`, ...).
    fn name(&self) -> &str;

    /// Solves from the starting plan `start` (length [`Problem::n_vars`]; any other length
    /// is refused with [`Status::InvalidInput`], see [`SolveReport::wrong_start`]) within
    /// `budget`.
    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport;
}
