//! `lbfgsb`: L-BFGS-B from outside the toolkit (crate `rcompat-lbfgsb`, a pure-Rust
//! implementation of R's `optim(method = "L-BFGS-B")`) on the same cost `-J` and exact
//! adjoint gradient as `lbfgs-adjoint`, with the box `[u_min, u_max]` handled by its
//! generalised Cauchy point and subspace minimisation instead of our projection.
//!
//! The crate takes the value and the gradient as two closures; it asks for both at the
//! same point, so the value is computed with the adjoint's recording forward pass and
//! the gradient at that point then costs the reverse sweep only. The crate has no wall
//! time limit: past the budget's deadline the value closure returns NaN, which ends the
//! run with an error, and the best plan evaluated so far is returned with
//! [`Status::TimeLimit`]. R's codes map to statuses: 0 (converged) to `Converged`,
//! 1 (iteration limit) to `IterationLimit`, 52 (the line search found no decrease, the
//! usual end at a kink of `J`) to `Converged` with the best plan evaluated: it is a
//! stationary point as far as the method can tell, as when our own line search gives up.
//!
//! With `move_blocks` ([`crate::mpc::blocking`]) the crate works on one variable per
//! block: each evaluation expands the block vector into the per-step plan, and the
//! gradient is reduced to the blocks; the start plan is replaced by its block means.
//!
//! Usage: [`crate::solvers::build`] with the name `lbfgsb` and the fields of
//! [`LbfgsbSettings`] (R's `lmm`, `factr`, `pgtol`, and `move_blocks`) as settings; the
//! defaults are R's. It
//! stops earlier than `lbfgs-adjoint`, which in closed loop costs profit, so
//! `lbfgs-adjoint` stays the MPC's default solver (measurements in `benchmarks/README.md`,
//! section "Measurement notes").

use std::cell::RefCell;
use std::time::Instant;

use super::budget::Meter;

use rcompat_lbfgsb::{optim_lbfgsb_with_gradient, Bounds, OptimControl};
use serde::Deserialize;

use crate::mpc::blocking::MoveBlocks;
use crate::mpc::gradient::{gradient_of_recorded, value_and_gradient, value_recorded, GradWorkspace};
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// Settings of `lbfgsb` (R's controls of the same names, and move blocking).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LbfgsbSettings {
    /// Limited-memory pairs (`lmm`; 8, as `lbfgs-adjoint`'s `memory`).
    pub memory: usize,
    /// Stop when one iteration reduces `f` by less than `factr` machine epsilons,
    /// relative (`factr`; R's default 1e7, about 2.2e-9).
    pub factr: f64,
    /// Stop when the projected gradient's largest entry is below this ($ per volume/step
    /// per step; `pgtol`; 0, R's default: off).
    pub pgtol: f64,
    /// Move blocking: lengths (steps) of the blocks over which the speed change is held,
    /// the last extended to the horizon's end (see [`crate::mpc::blocking`]); empty: one
    /// variable per step.
    pub move_blocks: Vec<usize>,
}

impl LbfgsbSettings {
    /// Checks every setting's range; errors name `solver.lbfgsb.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        let s = self;
        super::check::count("lbfgsb", "memory", s.memory, 1, super::check::MAX_MEMORY)?;
        super::check::finite_at_least("lbfgsb", "factr", s.factr, 0.0)?;
        super::check::finite_at_least("lbfgsb", "pgtol", s.pgtol, 0.0)?;
        if !s.move_blocks.is_empty() {
            crate::mpc::blocking::validate_lengths("solver.lbfgsb.move_blocks", &s.move_blocks)?;
        }
        Ok(())
    }
}

impl Default for LbfgsbSettings {
    fn default() -> Self {
        LbfgsbSettings { memory: 8, factr: 1e7, pgtol: 0.0, move_blocks: Vec::new() }
    }
}

/// L-BFGS-B over the box of speed changes.
pub struct Lbfgsb {
    settings: LbfgsbSettings,
}

impl Lbfgsb {
    /// From settings (`memory`, `factr`, `pgtol`).
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: LbfgsbSettings = super::parse_settings("lbfgsb", settings)?;
        s.validate()?;
        Ok(Lbfgsb { settings: s })
    }
}

/// State shared by the two closures.
struct Shared {
    gw: GradWorkspace,
    /// The per-step plan of the point being evaluated, and its gradient (move blocking).
    u: Vec<f64>,
    g: Vec<f64>,
    /// The point whose forward pass `gw` holds (valid once `has_recorded`).
    recorded: Vec<f64>,
    has_recorded: bool,
    /// The best point evaluated and its `J`.
    best: Vec<f64>,
    best_value: f64,
    evaluations: usize,
    gradients: usize,
    out_of_time: bool,
}

impl Shared {
    /// Counts an evaluation of `J` at the per-step plan `self.u` and keeps it if it is the
    /// best so far.
    fn offer(&mut self, j: f64) {
        self.evaluations += 1;
        if j > self.best_value {
            self.best_value = j;
            self.best.copy_from_slice(&self.u);
        }
    }
}

impl Solver for Lbfgsb {
    fn name(&self) -> &str {
        "lbfgsb"
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let meter = Meter::start(budget);
        let t = problem.n_vars();
        // One variable per block (per step without move blocking).
        let blocks =
            if self.settings.move_blocks.is_empty() { MoveBlocks::per_step(t) } else { MoveBlocks::new(&self.settings.move_blocks, t) };
        let n = blocks.len();
        let mut lo = vec![problem.lower(); n];
        let mut hi = vec![problem.upper(); n];
        // `u_{T-1}` reaches no step value: a block of it alone is held at 0.
        if n > 0 && blocks.steps(n - 1).len() == 1 {
            lo[n - 1] = 0.0;
            hi[n - 1] = 0.0;
        }
        let mut u: Vec<f64> = start.to_vec();
        u.resize(t, 0.0);
        problem.sanitize(&mut u);
        let mut x0 = vec![0.0; n];
        blocks.restrict(&u, &mut x0);
        if !self.settings.move_blocks.is_empty() {
            x0.iter_mut().zip(lo.iter().zip(&hi)).for_each(|(x, (l, h))| *x = x.clamp(*l, *h));
            blocks.expand(&x0, &mut u);
        }
        let mut ws = problem.workspace();
        let v0 = problem.value(&u, &mut ws);
        let shared = RefCell::new(Shared {
            gw: GradWorkspace::new(problem),
            u: u.clone(),
            g: vec![0.0; t],
            recorded: vec![0.0; n],
            has_recorded: false,
            best: u.clone(),
            best_value: v0,
            evaluations: 1,
            gradients: 0,
            out_of_time: false,
        });
        let value = |x: &[f64]| -> f64 {
            let mut s = shared.borrow_mut();
            if meter.out_of_time() {
                s.out_of_time = true;
                return f64::NAN;
            }
            let sh = &mut *s;
            blocks.expand(x, &mut sh.u);
            let j = value_recorded(problem, &sh.u, &mut sh.gw);
            sh.recorded.copy_from_slice(x);
            sh.has_recorded = true;
            sh.offer(j);
            -j
        };
        let gradient = |x: &[f64]| -> Vec<f64> {
            let mut s = shared.borrow_mut();
            let sh = &mut *s;
            let mut g = vec![0.0; x.len()];
            if sh.has_recorded && sh.recorded.as_slice() == x {
                gradient_of_recorded(problem, &mut sh.gw, &mut sh.g);
            } else {
                blocks.expand(x, &mut sh.u);
                let j = value_and_gradient(problem, &sh.u, &mut sh.gw, &mut sh.g);
                sh.offer(j);
            }
            blocks.reduce(&sh.g, &mut g);
            sh.gradients += 1;
            g.iter_mut().for_each(|v| *v = -*v);
            g
        };
        let mut control = OptimControl::default_for_dimension(n);
        control.maxit = budget.max_iterations.max(1);
        control.lmm = self.settings.memory;
        control.factr = self.settings.factr;
        control.pgtol = self.settings.pgtol;
        let outcome = Bounds::new(lo, hi).and_then(|b| optim_lbfgsb_with_gradient(x0, b, value, gradient, control));
        let sh = shared.into_inner();
        let iterations = outcome.as_ref().map_or(sh.gradients, |r| r.counts.gradient);
        let status = match &outcome {
            Ok(r) if r.convergence == 1 => Status::IterationLimit,
            Ok(_) => Status::Converged,
            // Past the deadline our NaN ends the run (as the initial or a later value).
            Err(_) if sh.out_of_time => Status::TimeLimit,
            Err(e) => Status::NumericalFailure(format!("lbfgsb: {e}")),
        };
        // The best point evaluated (the crate's answer is among them).
        let mut rep = SolveReport::scored(problem, sh.best, status, t0.elapsed(), &mut ws);
        // The crate does not report iterations; each of its iterations takes one gradient.
        rep.iterations = iterations;
        rep.evaluations = sh.evaluations + 1;
        rep.gradient_evaluations = sh.gradients;
        rep.wall_time = t0.elapsed();
        rep
    }
}
