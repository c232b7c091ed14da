//! The working memory of one solve ([`Buffers`]): the plan, its gradient and bounds, and the
//! BFGS or L-BFGS memory with its direction and update.

use super::{Count, GradientKind, Memory};
use crate::model::Workspace;
use crate::mpc::gradient::{gradient_of_recorded, value_and_gradient, GradWorkspace};
use crate::mpc::Problem;
use crate::solvers::budget::{Clock, Meter, StallTest};

/// Finite-difference rollouts between two reads of the clock inside one gradient of
/// [`Buffers::value_grad`] (a gradient is `T` rollouts: on a long horizon, seconds).
pub(super) const FD_CHECK_EVERY: usize = 8;

/// The vectors and memory of one solve, allocated once per horizon and reused.
#[derive(Clone, Debug)]
pub(super) struct Buffers {
    pub(super) t: usize,
    pub(super) ws: Workspace,
    pub(super) gw: GradWorkspace,
    pub(super) u: Vec<f64>,
    pub(super) g: Vec<f64>,
    pub(super) d: Vec<f64>,
    pub(super) un: Vec<f64>,
    pub(super) gn: Vec<f64>,
    pub(super) lo: Vec<f64>,
    pub(super) hi: Vec<f64>,
    pub(super) h: Vec<f64>,
    pub(super) hy: Vec<f64>,
    pub(super) s_hist: Vec<f64>,
    pub(super) y_hist: Vec<f64>,
    pub(super) rho: Vec<f64>,
    pub(super) alpha: Vec<f64>,
    pub(super) n_pairs: usize,
    pub(super) head: usize,
    pub(super) best: Vec<f64>,
    pub(super) pert: Vec<f64>,
    /// The stall test over the last `stall_window` iterations.
    pub(super) stall: StallTest,
    /// `Some(J(un))` when `gw` holds the recorded forward pass of `un` (the line search's
    /// accepted trial), so its gradient needs the reverse sweep only.
    pub(super) recorded: Option<f64>,
    /// `s` and `y` of the full-memory update (`T` each).
    pub(super) sv: Vec<f64>,
    pub(super) yv: Vec<f64>,
    /// The bracketed line search's scratch: a trial's recorded pass and the best passing
    /// trial so far.
    pub(super) gw_try: GradWorkspace,
    pub(super) un_pass: Vec<f64>,
}

pub(super) use crate::mpc::gradient::dot;

impl Buffers {
    /// `f = -J` at `self.un` into `self.gn` (gradient of `f`); returns `f`. The
    /// finite-difference gradient reads `meter`'s clock every [`FD_CHECK_EVERY`] rollouts:
    /// `Err(f)` when the deadline passed inside it (`self.gn` then incomplete).
    pub(super) fn value_grad<C: Clock>(
        &mut self,
        problem: &Problem,
        kind: GradientKind,
        fd_step: f64,
        c: &mut Count,
        meter: &Meter<C>,
    ) -> Result<f64, f64> {
        c.gradients += 1;
        match kind {
            GradientKind::Adjoint => {
                let v = if let Some(v) = self.recorded.take() {
                    // The line search's accepted trial: its pass is recorded, sweep only.
                    gradient_of_recorded(problem, &mut self.gw, &mut self.gn);
                    v
                } else {
                    c.evaluations += 1;
                    value_and_gradient(problem, &self.un, &mut self.gw, &mut self.gn)
                };
                self.gn.iter_mut().for_each(|g| *g = -*g);
                Ok(-v)
            }
            GradientKind::ForwardDifference => {
                let f0 = -problem.value(&self.un, &mut self.ws);
                c.evaluations += 1;
                for k in 0..self.t {
                    if k > 0 && k % FD_CHECK_EVERY == 0 && meter.out_of_time() {
                        return Err(f0);
                    }
                    let keep = self.un[k];
                    // Step inward at the upper bound so the probe stays feasible.
                    let h = if keep + fd_step > self.hi[k] && keep - fd_step >= self.lo[k] { -fd_step } else { fd_step };
                    self.un[k] = keep + h;
                    let fk = -problem.value(&self.un, &mut self.ws);
                    self.un[k] = keep;
                    self.gn[k] = (fk - f0) / h;
                    c.evaluations += 1;
                }
                Ok(f0)
            }
        }
    }

    pub(super) fn clear_memory(&mut self) {
        self.n_pairs = 0;
        self.head = 0;
        if !self.h.is_empty() {
            self.h.fill(0.0);
        }
    }

    /// `d = -H g` with the memory; `scale` is `H0 = scale I` for L-BFGS and an empty BFGS.
    pub(super) fn direction(&mut self, memory: Memory, scale: f64) {
        let t = self.t;
        match memory {
            Memory::Full if self.n_pairs > 0 => {
                for i in 0..t {
                    self.d[i] = -dot(&self.h[i * t..(i + 1) * t], &self.g);
                }
            }
            Memory::Full => self.d.iter_mut().zip(&self.g).for_each(|(d, g)| *d = -scale * g),
            Memory::Limited(k) => {
                self.d.iter_mut().zip(&self.g).for_each(|(d, g)| *d = -g);
                let np = self.n_pairs;
                for j in 0..np {
                    let idx = (self.head + k - 1 - j) % k;
                    let s = &self.s_hist[idx * t..(idx + 1) * t];
                    let a = self.rho[idx] * dot(s, &self.d);
                    self.alpha[idx] = a;
                    let y = &self.y_hist[idx * t..(idx + 1) * t];
                    self.d.iter_mut().zip(y).for_each(|(d, y)| *d -= a * y);
                }
                self.d.iter_mut().for_each(|d| *d *= scale);
                for j in (0..np).rev() {
                    let idx = (self.head + k - 1 - j) % k;
                    let y = &self.y_hist[idx * t..(idx + 1) * t];
                    let b = self.rho[idx] * dot(y, &self.d);
                    let s = &self.s_hist[idx * t..(idx + 1) * t];
                    let a = self.alpha[idx];
                    self.d.iter_mut().zip(s).for_each(|(d, s)| *d += (a - b) * s);
                }
            }
        }
    }

    /// Stores the pair `s = un - u`, `y = gn - g` if it satisfies the curvature condition;
    /// returns `s.y / y.y` (the L-BFGS scaling) when it does.
    pub(super) fn update(&mut self, memory: Memory) -> Option<f64> {
        let t = self.t;
        let (mut sy, mut ss, mut yy) = (0.0, 0.0, 0.0);
        for k in 0..t {
            let s = self.un[k] - self.u[k];
            let y = self.gn[k] - self.g[k];
            sy += s * y;
            ss += s * s;
            yy += y * y;
        }
        if sy.partial_cmp(&(1e-10 * (ss * yy).sqrt())) != Some(std::cmp::Ordering::Greater) || yy == 0.0 {
            return None;
        }
        let rho = 1.0 / sy;
        match memory {
            Memory::Full => {
                if self.n_pairs == 0 {
                    // H0 = (s.y / y.y) I before the first update (Shanno-Phua scaling).
                    let g0 = sy / yy;
                    self.h.fill(0.0);
                    (0..t).for_each(|i| self.h[i * t + i] = g0);
                }
                // H+ = H - rho (s Hy' + Hy s') + (rho^2 y'Hy + rho) s s', row by row as
                // `row += a Hy + b s` with `a = -rho s_i`, `b = c s_i - rho (Hy)_i`: plain
                // slice arithmetic, and every long sum through `dot`.
                for k in 0..t {
                    self.sv[k] = self.un[k] - self.u[k];
                    self.yv[k] = self.gn[k] - self.g[k];
                }
                for i in 0..t {
                    self.hy[i] = dot(&self.h[i * t..(i + 1) * t], &self.yv);
                }
                let yhy = dot(&self.yv, &self.hy);
                let c = rho * rho * yhy + rho;
                for i in 0..t {
                    let (a, b) = (-rho * self.sv[i], c * self.sv[i] - rho * self.hy[i]);
                    let row = &mut self.h[i * t..(i + 1) * t];
                    for ((h, hy), sj) in row.iter_mut().zip(&self.hy).zip(&self.sv) {
                        *h += a * hy + b * sj;
                    }
                }
                self.n_pairs = 1;
            }
            Memory::Limited(k) => {
                let idx = self.head;
                for j in 0..t {
                    self.s_hist[idx * t + j] = self.un[j] - self.u[j];
                    self.y_hist[idx * t + j] = self.gn[j] - self.g[j];
                }
                self.rho[idx] = rho;
                self.head = (self.head + 1) % k;
                self.n_pairs = (self.n_pairs + 1).min(k);
            }
        }
        Some(sy / yy)
    }
}
