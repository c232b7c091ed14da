//! `panoc`: OpEn's PANOC (crate `optimization_engine`) on the same cost (`-J`) and exact
//! adjoint gradient, with the box `[u_min, u_max]` as its constraint set: a peer solver
//! from outside the toolkit.

use std::cell::RefCell;
use std::time::Instant;

use super::budget::Meter;

use optimization_engine::constraints::Rectangle;
use optimization_engine::core::ExitStatus;
use optimization_engine::panoc::{PANOCCache, PANOCOptimizer};
use optimization_engine::SolverError;
use serde::Deserialize;

use crate::mpc::gradient::{value_and_gradient, GradWorkspace};
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// Settings of `panoc`.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PanocSettings {
    /// Tolerance on the fixed-point residual, relative to the rate range.
    pub tolerance: f64,
    /// L-BFGS memory of PANOC.
    pub memory: usize,
}

impl PanocSettings {
    /// Checks every setting's range; errors name `solver.panoc.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        super::check::open("panoc", "tolerance", self.tolerance, 0.0, 1.0)?;
        super::check::count("panoc", "memory", self.memory, 1, super::check::MAX_MEMORY)
    }
}

impl Default for PanocSettings {
    fn default() -> Self {
        PanocSettings { tolerance: 1e-6, memory: 8 }
    }
}

/// PANOC over the box of speed changes.
pub struct Panoc {
    settings: PanocSettings,
    cache: Option<(usize, f64, PANOCCache<f64>)>,
}

impl Panoc {
    /// From settings (`tolerance`, `memory`).
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: PanocSettings = super::parse_settings("panoc", settings)?;
        s.validate()?;
        Ok(Panoc { settings: s, cache: None })
    }
}

impl Solver for Panoc {
    fn name(&self) -> &str {
        "panoc"
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let meter = Meter::start(budget);
        let t = problem.n_vars();
        let belt = &problem.instance.model.belt;
        let tol = self.settings.tolerance * (belt.u_max - belt.u_min).max(1e-12);
        let mut cache = match self.cache.take() {
            Some((n, tl, c)) if n == t && tl == tol => c,
            _ => PANOCCache::new(t, tol, self.settings.memory),
        };
        let mut lo = vec![belt.u_min; t];
        let mut hi = vec![belt.u_max; t];
        lo[t - 1] = 0.0;
        hi[t - 1] = 0.0;
        let mut u: Vec<f64> = start.iter().map(|v| if v.is_finite() { *v } else { 0.0 }).collect();
        u.resize(t, 0.0);
        problem.sanitize(&mut u);
        let ws = RefCell::new(problem.workspace());
        let gw = RefCell::new(GradWorkspace::new(problem));
        let evals = RefCell::new((0usize, 0usize));
        let status = {
            let bounds = Rectangle::new(Some(&lo), Some(&hi));
            let cost = |x: &[f64], c: &mut f64| -> Result<(), SolverError> {
                *c = -problem.value(x, &mut ws.borrow_mut());
                evals.borrow_mut().0 += 1;
                Ok(())
            };
            let grad = |x: &[f64], g: &mut [f64]| -> Result<(), SolverError> {
                value_and_gradient(problem, x, &mut gw.borrow_mut(), g);
                g.iter_mut().for_each(|v| *v = -*v);
                let mut e = evals.borrow_mut();
                e.0 += 1;
                e.1 += 1;
                Ok(())
            };
            let p = optimization_engine::Problem::new(&bounds, grad, cost);
            let left = meter.time_left();
            let mut opt = PANOCOptimizer::new(p, &mut cache).with_max_iter(budget.max_iterations.max(1)).with_max_duration(left);
            opt.solve(&mut u)
        };
        self.cache = Some((t, tol, cache));
        let (st, iters) = match status {
            Ok(s) if s.has_converged() => (Status::Converged, s.iterations()),
            Ok(s) if s.exit_status() == ExitStatus::NotConvergedOutOfTime => (Status::TimeLimit, s.iterations()),
            Ok(s) => (Status::IterationLimit, s.iterations()),
            Err(e) => {
                u = start.to_vec();
                u.resize(t, 0.0);
                (Status::NumericalFailure(format!("panoc: {e:?}")), 0)
            }
        };
        let (ne, ng) = *evals.borrow();
        let mut rep = SolveReport::scored(problem, u, st, t0.elapsed(), &mut ws.borrow_mut());
        rep.iterations = iters;
        rep.evaluations = ne + 1;
        rep.gradient_evaluations = ng;
        rep.wall_time = t0.elapsed();
        rep
    }
}
