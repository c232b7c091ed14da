//! A speed-space solver of the joint network problem: the spectral projected gradient
//! method of the single belt's `spg-speed` (Birgin, Martinez and Raydan, 2000) over every
//! belt's speeds `r_{b,1..T-1}` (volumes per step), each belt's in its own rate-limit
//! polytope ([`SpeedPolytope`]: speed limits, and `u_min <= r_{b,k} - r_{b,k-1} <= u_max`),
//! the last change of each belt held at 0 (it reaches no step).
//!
//! The polytope is a product of one polytope per belt, so the exact projection is the
//! single-belt projection ([`SpeedPolytope::project`]) on each belt's block. The gradient
//! is the network adjoint's speed derivatives ([`NetGradWorkspace::speed_derivatives`]);
//! inside the polytope the speed clamp never acts, so a plan on a speed bound keeps its
//! gradient (in the speed changes it would be held at 0). Each iteration takes
//! `d = P(r + lambda g) - r`, accepts `r + alpha d` by a non-monotone Armijo test against
//! the worst of the last 10 values (`alpha` shrunk by safeguarded quadratic
//! interpolation), and sets `lambda = <s, s> / -<s, y>` clamped to `[1e-10, 1e10]`. It
//! stops when `|P(r + g) - r|_inf <= 1e-7`, when the best value gained less than `1e-6
//! max(1, |J|)` over 10 iterations, when a line search finds no gain, or on the budget;
//! it returns the best plan seen, as speed changes (belt-major `B*T`, like [`NetSolver`]).
//!
//! [`NetSolver`]: super::solver::NetSolver

use std::collections::VecDeque;

use super::gradient::{gradient_of_recorded, value_recorded, NetGradWorkspace};
use super::solver::{NetProblem, NetSolveReport};
use crate::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use crate::mpc::Budget;
use crate::solvers::budget::{stop_status, Meter};
use crate::solvers::spg::Ascent;

/// Values remembered by the non-monotone Armijo test.
const MEMORY: usize = 10;
/// Armijo constant.
const ARMIJO: f64 = 1e-4;
/// Stationarity tolerance on `|P(r + g) - r|_inf` (volumes per step).
const TOL: f64 = 1e-7;
/// Range of the spectral step ((volumes per step)^2 per $).
const LAMBDA: (f64, f64) = (1e-10, 1e10);
/// Spectral step after a step along which `J` was not concave.
const NONCONCAVE_LAMBDA: f64 = 1e3;
/// Stall test: iterations and relative gain.
const STALL: (usize, f64) = (10, 1e-6);

/// Memory of the speed-space solver for one network and horizon (allocated once, reused
/// across the solves of a closed loop).
#[derive(Clone, Debug)]
pub struct NetSpeedSolver {
    horizon: usize,
    gw: NetGradWorkspace,
    proj: ProjectionWorkspace,
    /// Plan in speed changes (`B*T`) and its gradient (scratch).
    u: Vec<f64>,
    u_grad: Vec<f64>,
    /// Speeds `B*(T-1)`: iterate, trial, point to project, projection, direction, gradients,
    /// best.
    r: Vec<f64>,
    trial: Vec<f64>,
    y: Vec<f64>,
    p: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    g_trial: Vec<f64>,
    best: Vec<f64>,
    recent: VecDeque<f64>,
    history: VecDeque<f64>,
}

impl NetSpeedSolver {
    /// A solver for `problem`'s sizes.
    pub fn new(problem: &NetProblem) -> Self {
        let t = problem.horizon;
        let nv = problem.model.n_belts() * t.saturating_sub(1);
        NetSpeedSolver {
            horizon: t,
            gw: NetGradWorkspace::new(&problem.model, t),
            proj: ProjectionWorkspace::default(),
            u: vec![0.0; problem.n_vars()],
            u_grad: vec![0.0; problem.n_vars()],
            r: vec![0.0; nv],
            trial: vec![0.0; nv],
            y: vec![0.0; nv],
            p: vec![0.0; nv],
            d: vec![0.0; nv],
            g: vec![0.0; nv],
            g_trial: vec![0.0; nv],
            best: vec![0.0; nv],
            recent: VecDeque::with_capacity(MEMORY),
            history: VecDeque::with_capacity(STALL.0 + 1),
        }
    }

    /// Maximises `J` from the plan `start` (speed changes, belt-major `B*T`; its speeds are
    /// projected onto the polytope) within `budget`.
    pub fn solve(&mut self, p: &NetProblem, start: &[f64], budget: &Budget) -> NetSolveReport {
        let mut meter = Meter::start(budget);
        let t = p.horizon;
        if t != self.horizon || start.len() != p.n_vars() {
            *self = NetSpeedSolver::new(p);
        }
        let polys: Vec<SpeedPolytope> = p
            .model
            .belts
            .iter()
            .zip(&p.start.belts)
            .map(|(b, s)| SpeedPolytope {
                r0: s.r.clamp(b.belt.r_min, b.belt.r_max),
                r_min: b.belt.r_min,
                r_max: b.belt.r_max,
                u_min: b.belt.u_min.min(0.0),
                u_max: b.belt.u_max.max(0.0),
            })
            .collect();
        let n1 = t.saturating_sub(1);
        let mut converged = n1 == 0;
        let mut stop = None;
        let mut value;
        if n1 == 0 {
            self.u.fill(0.0);
            value = value_recorded(&p.model, &p.start, &self.u, &p.ext, &mut self.gw);
        } else {
            for (b, poly) in polys.iter().enumerate() {
                poly.speeds_of(&start[b * t..b * t + n1], &mut self.y[b * n1..(b + 1) * n1]);
            }
            project(&polys, n1, &self.y, &mut self.r, &mut self.proj);
            value = evaluate(p, &polys, &self.r, &mut self.u, &mut self.u_grad, &mut self.gw, &mut self.g);
            self.recent.clear();
            self.recent.push_back(value);
            self.history.clear();
            self.history.push_back(value);
            self.best.copy_from_slice(&self.r);
            let mut best_value = value;
            let first = self.stationarity(&polys, n1);
            let mut lambda = if first > 0.0 { (1.0 / first).clamp(LAMBDA.0, LAMBDA.1) } else { 1.0 };
            converged = first <= TOL;
            while !converged {
                if let Err(limit) = meter.next_iteration() {
                    stop = Some(limit);
                    break;
                }
                for ((y, r), g) in self.y.iter_mut().zip(&self.r).zip(&self.g) {
                    *y = r + lambda * g;
                }
                project(&polys, n1, &self.y, &mut self.p, &mut self.proj);
                let mut gd = 0.0;
                for (((d, q), r), g) in self.d.iter_mut().zip(&self.p).zip(&self.r).zip(&self.g) {
                    *d = q - r;
                    gd += g * *d;
                }
                if gd <= 0.0 {
                    converged = true;
                    break;
                }
                let worst = self.recent.iter().fold(f64::INFINITY, |m, v| m.min(*v));
                let search = Ascent { value, worst, slope: gd, armijo: ARMIJO };
                let (r, d, u, u_grad, gw, g_trial) = (&self.r, &self.d, &mut self.u, &mut self.u_grad, &mut self.gw, &mut self.g_trial);
                let accepted = search.run(r, d, &mut self.trial, &meter, &mut stop, |x| evaluate(p, &polys, x, u, u_grad, gw, g_trial));
                let Some(v) = accepted else {
                    break;
                };
                let (mut ss, mut sy) = (0.0, 0.0);
                for (((x, r), gn), g) in self.trial.iter().zip(&self.r).zip(&self.g_trial).zip(&self.g) {
                    let s = x - r;
                    ss += s * s;
                    sy -= s * (gn - g);
                }
                lambda = if sy > 0.0 { (ss / sy).clamp(LAMBDA.0, LAMBDA.1) } else { NONCONCAVE_LAMBDA };
                std::mem::swap(&mut self.r, &mut self.trial);
                std::mem::swap(&mut self.g, &mut self.g_trial);
                value = v;
                if self.recent.len() == MEMORY {
                    self.recent.pop_front();
                }
                self.recent.push_back(v);
                if v > best_value {
                    best_value = v;
                    self.best.copy_from_slice(&self.r);
                }
                if self.history.len() > STALL.0 {
                    self.history.pop_front();
                }
                self.history.push_back(best_value);
                if self.history.len() > STALL.0 && best_value - self.history[0] < STALL.1 * best_value.abs().max(1.0) {
                    break;
                }
                converged = self.stationarity(&polys, n1) <= TOL;
            }
            // The best speeds as speed changes, the last change of each belt at 0.
            for (b, poly) in polys.iter().enumerate() {
                poly.changes_of(&self.best[b * n1..(b + 1) * n1], &mut self.u[b * t..b * t + n1]);
                self.u[b * t + n1] = 0.0;
            }
            value = value_recorded(&p.model, &p.start, &self.u, &p.ext, &mut self.gw);
        }
        let status = stop_status(converged, stop);
        NetSolveReport { plan: self.u.clone(), value, status, iterations: meter.iterations(), time: meter.elapsed() }
    }

    /// `|P(r + g) - r|_inf` (uses `y` and `p` as scratch).
    fn stationarity(&mut self, polys: &[SpeedPolytope], n1: usize) -> f64 {
        for ((y, r), g) in self.y.iter_mut().zip(&self.r).zip(&self.g) {
            *y = r + g;
        }
        project(polys, n1, &self.y, &mut self.p, &mut self.proj);
        self.p.iter().zip(&self.r).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
    }
}

/// The projection onto the product of the belts' polytopes: each belt's block of `n1`
/// speeds by its own polytope.
fn project(polys: &[SpeedPolytope], n1: usize, y: &[f64], out: &mut [f64], ws: &mut ProjectionWorkspace) {
    for (b, poly) in polys.iter().enumerate() {
        poly.project(&y[b * n1..(b + 1) * n1], &mut out[b * n1..(b + 1) * n1], ws);
    }
}

/// `J` at the speeds `r` (belt-major, `r_1..r_{T-1}` of each belt) and `dJ/dr` into `g`;
/// `u` (the speeds as changes) and `u_grad` are scratch.
fn evaluate(
    p: &NetProblem,
    polys: &[SpeedPolytope],
    r: &[f64],
    u: &mut [f64],
    u_grad: &mut [f64],
    gw: &mut NetGradWorkspace,
    g: &mut [f64],
) -> f64 {
    let t = p.horizon;
    let n1 = t - 1;
    for (b, poly) in polys.iter().enumerate() {
        poly.changes_of(&r[b * n1..(b + 1) * n1], &mut u[b * t..b * t + n1]);
        u[b * t + n1] = 0.0;
    }
    let v = value_recorded(&p.model, &p.start, u, &p.ext, gw);
    gradient_of_recorded(&p.model, &p.ext, gw, u_grad);
    let dr = gw.speed_derivatives();
    for b in 0..polys.len() {
        g[b * n1..(b + 1) * n1].copy_from_slice(&dr[b * t + 1..b * t + t]);
    }
    v
}
