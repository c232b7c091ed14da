//! Multi-start globalisation for any solver: the setting `starts = k` (any solver) also
//! solves from `k` constant-speed plans (ramps to speeds evenly spaced over
//! `[r_min, r_max]`, both ends included) and keeps the best plan. The landscape of `J` has
//! genuine local optima (DESIGN.md section 5), so starts matter.
//!
//! The starts share the deadline of the solve (each gets the time left); each gets the
//! whole iteration budget, as its own solve would. When the deadline passes before every
//! start has run, the best plan so far is returned with [`Status::TimeLimit`].

use std::time::Instant;

use super::budget::Meter;
use super::ConstantSpeed;
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// A solver run from the given start and from `starts` constant-speed plans.
pub struct MultiStart {
    inner: Box<dyn Solver>,
    starts: usize,
}

impl MultiStart {
    /// Wraps `inner` with `starts` extra constant-speed starts.
    pub fn new(inner: Box<dyn Solver>, starts: usize) -> Self {
        MultiStart { inner, starts }
    }
}

impl Solver for MultiStart {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let meter = Meter::start(budget);
        let mut best = self.inner.solve(problem, start, budget);
        let (mut it, mut ev, mut gr) = (best.iterations, best.evaluations, best.gradient_evaluations);
        let b = &problem.instance.model.belt;
        for j in 0..self.starts {
            if meter.out_of_time() {
                if best.status.is_ok() {
                    best.status = Status::TimeLimit;
                }
                break;
            }
            let w = if self.starts > 1 { j as f64 / (self.starts - 1) as f64 } else { 0.5 };
            let plan = ConstantSpeed::at(b.r_min + w * (b.r_max - b.r_min)).plan(problem);
            let rep = self.inner.solve(problem, &plan, &meter.remaining(budget.max_iterations));
            it += rep.iterations;
            ev += rep.evaluations;
            gr += rep.gradient_evaluations;
            if rep.value > best.value {
                best = rep;
            }
        }
        best.iterations = it;
        best.evaluations = ev;
        best.gradient_evaluations = gr;
        best.wall_time = t0.elapsed();
        best
    }
}
