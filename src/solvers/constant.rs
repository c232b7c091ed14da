//! `constant`: the constant-speed baseline as a solver.

use std::time::Instant;

use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// Ramps to a target speed as fast as the rate limits allow and holds it; with no
/// target, holds the current speed.
#[derive(Clone, Debug, Default)]
pub struct ConstantSpeed {
    /// Target speed (volumes per step); `None` holds the current one.
    pub target_r: Option<f64>,
}

impl ConstantSpeed {
    /// Holds the current speed.
    pub fn hold() -> Self {
        ConstantSpeed { target_r: None }
    }

    /// Ramps to `r` and holds it.
    pub fn at(r: f64) -> Self {
        ConstantSpeed { target_r: Some(r) }
    }

    /// From settings: optional `speed_r` (volumes per step), a finite number `>= 0`
    /// (whether it is within the problem's `[r_min, r_max]` is checked at solve time).
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct S {
            #[serde(default)]
            speed_r: Option<f64>,
        }
        let s: S = super::parse_settings("constant", settings)?;
        if let Some(r) = s.speed_r {
            super::check::finite_at_least("constant", "speed_r", r, 0.0)?;
        }
        Ok(ConstantSpeed { target_r: s.speed_r })
    }

    /// Why the target is not a speed of `problem` (outside `[r_min, r_max]`, beyond a
    /// relative rounding tolerance of 1e-9), or `None` when it is (or holds the speed).
    pub fn check_target(&self, problem: &Problem) -> Option<String> {
        let b = &problem.instance.model.belt;
        let r = self.target_r?;
        let tol = 1e-9 * b.r_max.abs().max(1.0);
        let inside = r.is_finite() && r >= b.r_min - tol && r <= b.r_max + tol;
        (!inside)
            .then(|| format!("solver.constant.speed_r: {r} is outside the belt's speeds [{}, {}] (volumes per step)", b.r_min, b.r_max))
    }

    /// The plan of speed changes for `problem`.
    pub fn plan(&self, problem: &Problem) -> Vec<f64> {
        let mut plan = vec![0.0; problem.n_vars()];
        self.fill(problem, &mut plan);
        plan
    }

    /// Writes the plan of speed changes for `problem` into `plan` (no allocation; its
    /// length is the horizon).
    pub fn fill(&self, problem: &Problem, plan: &mut [f64]) {
        let belt = &problem.instance.model.belt;
        let mut r = problem.instance.start.r;
        let target = self.target_r.unwrap_or(r).clamp(belt.r_min, belt.r_max);
        for du in plan.iter_mut() {
            *du = (target - r).clamp(belt.u_min, belt.u_max);
            r = belt.next_speed(r, *du);
        }
    }
}

impl Solver for ConstantSpeed {
    fn name(&self) -> &str {
        "constant"
    }

    /// A target outside the problem's speeds gives [`Status::InvalidInput`] naming
    /// `solver.constant.speed_r`, with the plan that ramps to the nearest speed limit.
    fn solve(&mut self, problem: &Problem, start: &[f64], _budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let mut ws = problem.workspace();
        let plan = self.plan(problem);
        let status = self.check_target(problem).map_or(Status::Converged, Status::InvalidInput);
        SolveReport::scored(problem, plan, status, t0.elapsed(), &mut ws)
    }
}
