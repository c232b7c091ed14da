//! The line searches along the projected path: halving (the paper's) and the bracketed
//! search of the step's exponent (the adjoint solvers').

use super::memory::Buffers;
use super::{project, Count, GradientKind, QuasiNewton};
use crate::mpc::gradient::{diff_dot, value_recorded};
use crate::mpc::Problem;
use crate::solvers::budget::{Clock, Meter};

impl QuasiNewton {
    /// Restricts the direction `b.d` to the free set: a variable at a bound whose gradient
    /// pushes outward is held (`d_k = 0`), and so is the last change, which reaches no step.
    pub(super) fn face(&self, b: &mut Buffers) {
        let t = b.t;
        for k in 0..t {
            let held = (b.u[k] <= b.lo[k] && b.g[k] > 0.0) || (b.u[k] >= b.hi[k] && b.g[k] < 0.0);
            if held || k + 1 == t {
                b.d[k] = 0.0;
            }
        }
    }

    /// The trial `P(u + a d)` into `b.un`: whether it passes the Armijo test against `f`,
    /// its `f`, and the test's linear term `g.(P(u + a d) - u)`. The adjoint solvers record
    /// its pass in `b.gw_try` and keep a passing trial (its pass swapped into `b.gw`, its
    /// plan in `b.un_pass`, its `J` in `b.recorded`), so its gradient costs the sweep only.
    pub(super) fn trial(&self, problem: &Problem, b: &mut Buffers, a: f64, f: f64, c: &mut Count) -> (bool, f64, f64) {
        let s = &self.settings;
        for k in 0..b.t {
            b.un[k] = b.u[k] + a * b.d[k];
        }
        project(problem, s.normalise, &mut b.un, &mut b.lo, &mut b.hi);
        c.evaluations += 1;
        let adjoint = self.gradient == GradientKind::Adjoint;
        let v = if adjoint { value_recorded(problem, &b.un, &mut b.gw_try) } else { problem.value(&b.un, &mut b.ws) };
        let (fn_, lin) = (-v, diff_dot(&b.g, &b.un, &b.u));
        let pass = fn_ <= f + s.armijo_c1 * lin && fn_ <= f;
        if pass && adjoint {
            std::mem::swap(&mut b.gw, &mut b.gw_try);
            b.un_pass.copy_from_slice(&b.un);
            b.recorded = Some(v);
        }
        (pass, fn_, lin)
    }

    /// Plain backtracking, `a = 1, 1/2, 1/4, ...` (or, with `interpolate`, the minimiser of
    /// a quadratic model of the line); the first passing trial is left in `b.un`. The
    /// deadline is checked before every trial.
    pub(super) fn backtracking_search<C: Clock>(
        &self,
        problem: &Problem,
        b: &mut Buffers,
        f: f64,
        c: &mut Count,
        meter: &Meter<C>,
    ) -> Search {
        let s = &self.settings;
        let mut a = 1.0;
        for _ in 0..s.max_backtracks {
            if meter.out_of_time() {
                return Search::OutOfTime(None);
            }
            let (pass, fn_, lin) = self.trial(problem, b, a, f, c);
            if pass {
                return Search::Accepted;
            }
            a = if s.interpolate && lin < 0.0 {
                // Minimiser of the quadratic through f(u), its slope `lin / a` and
                // f(P(u + a d)), kept within [a/10, a/2].
                let slope = lin / a;
                let q = -slope * a * a / (2.0 * (fn_ - f - slope * a));
                if q.is_finite() {
                    q.clamp(0.1 * a, 0.5 * a)
                } else {
                    a * s.backtrack
                }
            } else {
                a * s.backtrack
            };
        }
        Search::NoDecrease
    }

    /// The line search over the exponents of the step (see [`bracket_exponent`]); the
    /// accepted trial is left in `b.un`, its pass in `b.gw`. The deadline is checked before
    /// every trial; once it has passed every further probe fails without a rollout, and
    /// the best passing trial so far (if any) comes with [`Search::OutOfTime`].
    pub(super) fn bracketed_search<C: Clock>(&self, problem: &Problem, b: &mut Buffers, f: f64, c: &mut Count, meter: &Meter<C>) -> Search {
        let Some(last) = self.settings.max_backtracks.checked_sub(1) else {
            return Search::NoDecrease;
        };
        b.recorded = None;
        let factor = self.settings.backtrack;
        let mut late = false;
        let found = bracket_exponent(last, |e| {
            if late || meter.out_of_time() {
                late = true;
                return false;
            }
            self.trial(problem, b, factor.powi(e as i32), f, c).0
        });
        let passed = b.recorded.map(|v| -v);
        if passed.is_some() {
            b.un.copy_from_slice(&b.un_pass);
        }
        match (late, found, passed) {
            (true, _, p) => Search::OutOfTime(p),
            (false, Some(_), Some(_)) => Search::Accepted,
            _ => Search::NoDecrease,
        }
    }
}

/// How a line search ended.
pub(super) enum Search {
    /// A trial passed (the plan in `b.un`).
    Accepted,
    /// No trial passed.
    NoDecrease,
    /// The deadline passed during the search; `f` of a trial that had passed by then (the
    /// plan in `b.un`).
    OutOfTime(Option<f64>),
}

/// Exponents tried one by one before the bracketing starts (see [`bracket_exponent`]).
pub const BRACKET_PLAIN: usize = 1;
/// Exponents between two probes of the bracketing (see [`bracket_exponent`]).
pub const BRACKET_STRIDE: usize = 3;

/// The smallest exponent `e` in `0..=last` whose trial passes, found by brackets: the first
/// [`BRACKET_PLAIN`] exponents in turn, then every [`BRACKET_STRIDE`]-th (and `last`) until
/// a trial passes, then bisection between the last failure and that pass; `None` when no
/// probe passes. When the trials fail below some `j` and pass from `j` on, as along a
/// descent direction, the answer is `j`, halving's step; then it costs about
/// `1 + j / 3 + 2` trials against halving's `j + 1` (for `j` = 30, 13 against 31; all 40
/// failing, 14 against 40). The trials must be called in the order given: the caller keeps
/// the last passing one.
pub fn bracket_exponent(last: usize, mut passes: impl FnMut(usize) -> bool) -> Option<usize> {
    for e in 0..BRACKET_PLAIN.min(last + 1) {
        if passes(e) {
            return Some(e);
        }
    }
    if last < BRACKET_PLAIN {
        return None;
    }
    let mut lo = BRACKET_PLAIN - 1;
    let mut hi = None;
    while lo < last {
        let e = (lo + BRACKET_STRIDE).min(last);
        if passes(e) {
            hi = Some(e);
            break;
        }
        lo = e;
    }
    let mut hi = hi?;
    while hi - lo > 1 {
        let mid = (lo + hi) / 2;
        if passes(mid) {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    Some(hi)
}
