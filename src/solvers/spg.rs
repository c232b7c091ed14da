//! `spg-speed`: the spectral projected gradient method (Birgin, Martínez and Raydan, 2000)
//! over the speeds `r_1..r_{T-1}` in the rate-limit polytope of [`crate::mpc::speed_space`].
//!
//! Each iteration takes the projected step `d = P(r + lambda g) - r` along the adjoint's
//! speed derivatives `g = dJ/dr` (the clamp never acts inside the polytope, so a plan on a
//! speed bound keeps its gradient), accepts `r + alpha d` by a non-monotone Armijo test
//! against the worst of the last `memory` values, shrinking `alpha` by safeguarded
//! quadratic interpolation, and sets the next spectral step
//! `lambda = <s, s> / -<s, y>` (ascent form; `s` the step, `y` the gradient change),
//! clamped to `[lambda_min, lambda_max]`. It stops when the projected gradient step
//! `|P(r + g) - r|_inf` falls below `tol`, when the best value stalls (as the quasi-Newton
//! solvers' stall test), or on the budget, and returns the best iterate (the non-monotone
//! test lets an iterate fall below it). Working memory is allocated
//! once per problem size and reused across solves.

use serde::Deserialize;

use super::budget::{stop_status, Limit, Meter, StallTest};
use crate::mpc::gradient::{value_and_gradient, GradWorkspace};
use crate::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use crate::mpc::{Budget, Problem, SolveReport, Solver};

/// The spectral step taken after a step along which `J` was not concave (`-<s, y> <= 0`,
/// where the Barzilai-Borwein quotient has no meaning): large, so the projection decides
/// how far the next trial goes ((volumes per step)^2 per $).
const NONCONCAVE_LAMBDA: f64 = 1e3;

/// Settings of [`Spg`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct SpgSettings {
    /// Stop when `|P(r + g) - r|_inf` is below this (volumes per step).
    pub tol: f64,
    /// Values remembered by the non-monotone test (1 makes it monotone).
    pub memory: usize,
    /// Armijo constant: accept when the gain is at least `armijo * alpha <g, d>`.
    pub armijo: f64,
    /// Smallest and largest spectral step ((volumes per step)^2 per $).
    pub lambda_min: f64,
    /// See `lambda_min`.
    pub lambda_max: f64,
    /// Stall test: stop when the best value of the last `stall_window` iterations rose by
    /// less than `stall_tol * max(1, |J|)` (0 turns it off).
    pub stall_window: usize,
    /// Relative gain over `stall_window` iterations below which the solve stops.
    pub stall_tol: f64,
}

impl Default for SpgSettings {
    fn default() -> Self {
        SpgSettings { tol: 1e-7, memory: 10, armijo: 1e-4, lambda_min: 1e-10, lambda_max: 1e10, stall_window: 10, stall_tol: 1e-6 }
    }
}

impl SpgSettings {
    /// Checks every field's range; errors name `solver.spg-speed.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |f: &str, why: String| Err(crate::Error::invalid(format!("solver.spg-speed.{f}"), why));
        if !(self.tol.is_finite() && self.tol > 0.0) {
            return bad("tol", format!("{} must be a positive number", self.tol));
        }
        if !(1..=100).contains(&self.memory) {
            return bad("memory", format!("{} must be between 1 and 100", self.memory));
        }
        if !(self.armijo > 0.0 && self.armijo < 1.0) {
            return bad("armijo", format!("{} must lie in (0, 1)", self.armijo));
        }
        if !(self.lambda_min > 0.0 && self.lambda_min < self.lambda_max && self.lambda_max.is_finite()) {
            return bad("lambda_max", format!("need 0 < lambda_min ({}) < lambda_max ({}) < inf", self.lambda_min, self.lambda_max));
        }
        if self.stall_window > 1000 {
            return bad("stall_window", format!("{} must be at most 1000", self.stall_window));
        }
        if !(self.stall_tol.is_finite() && self.stall_tol >= 0.0) {
            return bad("stall_tol", format!("{} must be a finite number >= 0", self.stall_tol));
        }
        Ok(())
    }
}

/// Working memory for one problem size.
#[derive(Clone, Debug)]
struct Buffers {
    horizon: usize,
    gw: GradWorkspace,
    proj: ProjectionWorkspace,
    /// A plan in speed changes (`T`) for the rollouts, and its `u`-gradient (unused here).
    u: Vec<f64>,
    u_grad: Vec<f64>,
    /// Speeds `r_1..r_{T-1}`: the iterate, a trial point, a point to project and its
    /// projection; the direction; the gradients at the iterate and at the trial point.
    r: Vec<f64>,
    trial: Vec<f64>,
    y: Vec<f64>,
    p: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    g_trial: Vec<f64>,
    /// The last `memory` accepted values ($), oldest first.
    recent: std::collections::VecDeque<f64>,
    /// The best speeds seen (the non-monotone iterates may fall below them) and the stall test.
    best: Vec<f64>,
    stall: StallTest,
}

impl Buffers {
    fn new(problem: &Problem, memory: usize) -> Self {
        let t = problem.n_vars();
        let n = t.saturating_sub(1);
        Buffers {
            horizon: t,
            gw: GradWorkspace::new(problem),
            proj: ProjectionWorkspace::default(),
            u: vec![0.0; t],
            u_grad: vec![0.0; t],
            r: vec![0.0; n],
            trial: vec![0.0; n],
            y: vec![0.0; n],
            p: vec![0.0; n],
            d: vec![0.0; n],
            g: vec![0.0; n],
            g_trial: vec![0.0; n],
            recent: std::collections::VecDeque::with_capacity(memory),
            best: vec![0.0; n],
            stall: StallTest::new(0, 0.0),
        }
    }
}

/// The spectral projected gradient solver over speeds.
#[derive(Clone, Debug, Default)]
pub struct Spg {
    /// Its settings.
    pub settings: SpgSettings,
    buffers: Option<Buffers>,
}

impl Spg {
    /// From settings (fields of [`SpgSettings`]), range-checked.
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: SpgSettings = super::parse_settings("spg-speed", settings)?;
        s.validate()?;
        Ok(Spg { settings: s, buffers: None })
    }
}

/// `J` at the speeds `r` (`r_1..r_{T-1}`, the last change held at 0) and `dJ/dr` into `g`;
/// `u` and `u_grad` are scratch of length `T`. Shared by the speed-space solvers.
#[allow(clippy::too_many_arguments)]
pub(super) fn evaluate(
    problem: &Problem,
    poly: &SpeedPolytope,
    r: &[f64],
    u: &mut [f64],
    u_grad: &mut [f64],
    gw: &mut GradWorkspace,
    g: &mut [f64],
) -> f64 {
    let t = u.len();
    poly.changes_of(r, &mut u[..t - 1]);
    u[t - 1] = 0.0;
    let v = value_and_gradient(problem, u, gw, u_grad);
    g.copy_from_slice(&gw.speed_derivatives()[1..]);
    v
}

/// `|P(r + g) - r|_inf`, the stationarity measure (uses `y` and `p` as scratch).
fn projected_gradient_norm(
    poly: &SpeedPolytope,
    r: &[f64],
    g: &[f64],
    y: &mut [f64],
    p: &mut [f64],
    proj: &mut ProjectionWorkspace,
) -> f64 {
    for ((yk, rk), gk) in y.iter_mut().zip(r).zip(g) {
        *yk = rk + gk;
    }
    poly.project(y, p, proj);
    p.iter().zip(r).fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
}

impl Solver for Spg {
    fn name(&self) -> &str {
        "spg-speed"
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let mut meter = Meter::start(budget);
        let t = problem.n_vars();
        if let Some(refused) = SolveReport::wrong_start(problem, start, meter.elapsed()) {
            return refused;
        }
        if self.buffers.as_ref().is_none_or(|b| b.horizon != t) {
            self.buffers = Some(Buffers::new(problem, self.settings.memory));
        }
        let st = &self.settings;
        let b = self.buffers.as_mut().expect("buffers were just made");
        let poly = SpeedPolytope::of(problem);
        let mut evaluations = 0;
        let mut converged = t < 2;
        let mut stop: Option<Limit> = None;
        if t >= 2 {
            // The start's speeds, projected (a start outside the rate limits is moved in).
            poly.speeds_of(&start[..t - 1], &mut b.y);
            poly.project(&b.y, &mut b.r, &mut b.proj);
            let mut value = evaluate(problem, &poly, &b.r, &mut b.u, &mut b.u_grad, &mut b.gw, &mut b.g);
            evaluations += 1;
            b.recent.clear();
            b.recent.push_back(value);
            b.best.copy_from_slice(&b.r);
            let mut best_value = value;
            b.stall.reset(st.stall_window, st.stall_tol);
            let first = projected_gradient_norm(&poly, &b.r, &b.g, &mut b.y, &mut b.p, &mut b.proj);
            let mut lambda = if first > 0.0 { (1.0 / first).clamp(st.lambda_min, st.lambda_max) } else { 1.0 };
            converged = first <= st.tol;
            while !converged {
                if let Err(limit) = meter.next_iteration() {
                    stop = Some(limit);
                    break;
                }
                // Direction: d = P(r + lambda g) - r.
                for ((y, r), g) in b.y.iter_mut().zip(&b.r).zip(&b.g) {
                    *y = r + lambda * g;
                }
                poly.project(&b.y, &mut b.p, &mut b.proj);
                let mut gd = 0.0;
                for (((d, p), r), g) in b.d.iter_mut().zip(&b.p).zip(&b.r).zip(&b.g) {
                    *d = p - r;
                    gd += g * *d;
                }
                if gd <= 0.0 {
                    converged = true;
                    break;
                }
                let worst = b.recent.iter().fold(f64::INFINITY, |m, v| m.min(*v));
                let search = Ascent { value, worst, slope: gd, armijo: st.armijo };
                let accepted = search.run(&b.r, &b.d, &mut b.trial, &meter, &mut stop, |x| {
                    evaluations += 1;
                    evaluate(problem, &poly, x, &mut b.u, &mut b.u_grad, &mut b.gw, &mut b.g_trial)
                });
                let Some(v) = accepted else {
                    break;
                };
                // Spectral step from s = trial - r and the gradient change (ascent form).
                let (mut ss, mut sy) = (0.0, 0.0);
                for (((x, r), gn), g) in b.trial.iter().zip(&b.r).zip(&b.g_trial).zip(&b.g) {
                    let s = x - r;
                    ss += s * s;
                    sy -= s * (gn - g);
                }
                lambda = if sy > 0.0 { (ss / sy).clamp(st.lambda_min, st.lambda_max) } else { st.lambda_max.min(NONCONCAVE_LAMBDA) };
                std::mem::swap(&mut b.r, &mut b.trial);
                std::mem::swap(&mut b.g, &mut b.g_trial);
                value = v;
                if b.recent.len() == st.memory {
                    b.recent.pop_front();
                }
                b.recent.push_back(v);
                if v > best_value {
                    best_value = v;
                    b.best.copy_from_slice(&b.r);
                }
                if b.stall.stalled(meter.iterations(), -best_value) {
                    break;
                }
                converged = projected_gradient_norm(&poly, &b.r, &b.g, &mut b.y, &mut b.p, &mut b.proj) <= st.tol;
            }
        }
        // Stopped by neither test nor budget: the stall test, or a line search that found no
        // gain down to a step of 1e-12.
        finish(problem, &poly, &b.best, (converged, stop), &meter, evaluations, evaluations)
    }
}

/// The non-monotone Armijo backtracking of a projected ascent along a feasible direction
/// `d` from `r` (both speed-space solvers, on one belt and on a network): trial points
/// `r + alpha d` from `alpha = 1`, accepted when their value is at least
/// `worst + armijo * alpha * slope`; `alpha` shrinks by safeguarded quadratic interpolation
/// of the gain (into `[alpha / 10, alpha / 2]`).
pub(crate) struct Ascent {
    /// The value at `r`.
    pub value: f64,
    /// The reference of the non-monotone test (the worst of the recent values).
    pub worst: f64,
    /// The slope `g . d` (positive).
    pub slope: f64,
    /// The Armijo constant.
    pub armijo: f64,
}

impl Ascent {
    /// Runs the search: each trial point is written to `trial` and scored by `eval`.
    /// Returns the accepted value (its point left in `trial`), or `None` when `alpha` fell
    /// below 1e-12 or the meter ran out of time (then `stop` is set).
    pub(crate) fn run(
        &self,
        r: &[f64],
        d: &[f64],
        trial: &mut [f64],
        meter: &Meter,
        stop: &mut Option<Limit>,
        mut eval: impl FnMut(&[f64]) -> f64,
    ) -> Option<f64> {
        let (gd, mut alpha) = (self.slope, 1.0);
        loop {
            for ((x, r), d) in trial.iter_mut().zip(r).zip(d) {
                *x = r + alpha * d;
            }
            let v = eval(trial);
            if v.is_finite() && v >= self.worst + self.armijo * alpha * gd {
                return Some(v);
            }
            if alpha < 1e-12 {
                return None;
            }
            if let Err(limit) = meter.check_time() {
                *stop = Some(limit);
                return None;
            }
            let drop = if v.is_finite() { self.value - v } else { f64::INFINITY };
            let a_q = 0.5 * gd * alpha * alpha / (drop + gd * alpha);
            alpha = if a_q.is_finite() && a_q >= 0.1 * alpha && a_q <= 0.5 * alpha { a_q } else { 0.5 * alpha };
        }
    }
}

/// The report of a speed-space solve: the best speeds `best` (`r_1..r_{T-1}`) as a plan
/// scored on the true model, the status from the convergence flag and the budget limit
/// that stopped it (neither: stalled), the meter's iterations and time, and the counts
/// (`evaluations` plus the final scoring).
pub(super) fn finish(
    problem: &Problem,
    poly: &SpeedPolytope,
    best: &[f64],
    (converged, stop): (bool, Option<Limit>),
    meter: &Meter,
    evaluations: usize,
    gradients: usize,
) -> SolveReport {
    let t = problem.n_vars();
    let mut ws = problem.workspace();
    let mut plan = vec![0.0; t];
    if t >= 2 {
        poly.changes_of(best, &mut plan[..t - 1]);
    }
    let mut rep = SolveReport::scored(problem, plan, stop_status(converged, stop), meter.elapsed(), &mut ws);
    rep.iterations = meter.iterations();
    rep.evaluations = evaluations + 1;
    rep.gradient_evaluations = gradients;
    rep
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_out_of_range_are_named() {
        for (field, value) in [
            ("tol", serde_json::json!(0.0)),
            ("memory", serde_json::json!(0)),
            ("armijo", serde_json::json!(1.5)),
            ("lambda_max", serde_json::json!(1e-20)),
        ] {
            let mut s = crate::solvers::Settings::new();
            s.insert(field.into(), value);
            let e = Spg::from_settings(&s).unwrap_err().to_string();
            assert!(e.contains(&format!("solver.spg-speed.{field}")), "{field}: {e}");
        }
    }
}
