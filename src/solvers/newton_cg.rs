//! `newton-cg`: a trust-region Newton method over the speeds `r_1..r_{T-1}` in the
//! rate-limit polytope of [`crate::mpc::speed_space`], on the exact Hessian-vector products
//! of [`crate::mpc::hessian`].
//!
//! Each iteration maximises the quadratic model `g . d + d . H d / 2` within `|d|_2 <= Delta`
//! by Steihaug's truncated conjugate gradients (stopping at negative curvature, at the
//! trust region's edge, at a relative residual of `cg_tol`, or after `cg_max` products),
//! with the speeds on a speed bound whose gradient pushes outward held fixed; then it
//! projects `r + d` onto the polytope and accepts the trial when `J` rose by at least
//! `eta` times the model's predicted gain. The radius grows (x2) after a good step that
//! reached the edge and shrinks to a quarter of the step after a poor one. When the radius
//! has shrunk below `1e-10` the iteration takes a projected gradient step instead
//! (backtracking from a step of one volume per step along `g`). It stops when
//! `|P(r + g) - r|_inf` falls below `tol`, on the stall test of the quasi-Newton solvers,
//! or on the budget, and returns the best iterate. Working memory is allocated once per
//! problem size.

use serde::Deserialize;

use super::budget::{Limit, Meter, StallTest};
use super::spg::{evaluate, finish};
use crate::mpc::gradient::GradWorkspace;
use crate::mpc::hessian::{gradient_and_hvp, HessWorkspace};
use crate::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use crate::mpc::{Budget, Problem, SolveReport, Solver};

/// Trust-region updates (the textbook rule, Nocedal and Wright, Algorithm 4.1): below
/// this ratio of actual to predicted gain the radius shrinks.
const POOR_RATIO: f64 = 0.25;
/// Above this ratio, with the step at the edge, the radius grows.
const GOOD_RATIO: f64 = 0.75;
/// A step this close to the radius counts as at its edge.
const AT_EDGE: f64 = 0.99;
/// Factor of a shrink (of the radius, and of the fallback gradient step).
const SHRINK: f64 = 0.25;
/// Factor of a growth.
const GROW: f64 = 2.0;
/// Radius (relative to the speed range) below which a projected gradient step is tried.
const MIN_RADIUS: f64 = 1e-10;

/// Settings of [`NewtonCg`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct NewtonCgSettings {
    /// Stop when `|P(r + g) - r|_inf` is below this (volumes per step).
    pub tol: f64,
    /// Most Hessian-vector products per iteration.
    pub cg_max: usize,
    /// Relative residual `|res| / |g|` at which the inner CG stops.
    pub cg_tol: f64,
    /// First trust radius, as a fraction of `(r_max - r_min) sqrt(T - 1)`.
    pub radius: f64,
    /// Least ratio of the true to the predicted gain for a step to be accepted.
    pub eta: f64,
    /// Stall test: stop when the value of the last `stall_window` iterations rose by less
    /// than `stall_tol * max(1, |J|)` (0 turns it off).
    pub stall_window: usize,
    /// Relative gain over `stall_window` iterations below which the solve stops.
    pub stall_tol: f64,
}

impl Default for NewtonCgSettings {
    fn default() -> Self {
        NewtonCgSettings { tol: 1e-7, cg_max: 20, cg_tol: 0.1, radius: 0.1, eta: 1e-4, stall_window: 10, stall_tol: 1e-6 }
    }
}

impl NewtonCgSettings {
    /// Checks every field's range; errors name `solver.newton-cg.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        use super::check;
        check::finite_above("newton-cg", "tol", self.tol, 0.0)?;
        check::count("newton-cg", "cg_max", self.cg_max, 1, 10_000)?;
        check::open("newton-cg", "cg_tol", self.cg_tol, 0.0, 1.0)?;
        check::open("newton-cg", "radius", self.radius, 0.0, 1e6)?;
        check::open("newton-cg", "eta", self.eta, 0.0, 1.0)?;
        check::count("newton-cg", "stall_window", self.stall_window, 0, 1000)?;
        check::finite_at_least("newton-cg", "stall_tol", self.stall_tol, 0.0)
    }
}

/// Working memory for one problem size.
#[derive(Clone, Debug)]
struct Buffers {
    horizon: usize,
    gw: GradWorkspace,
    hw: HessWorkspace,
    proj: ProjectionWorkspace,
    u: Vec<f64>,
    u_grad: Vec<f64>,
    /// Speeds (iterate, trial), gradients (iterate, trial), CG vectors, scratch.
    r: Vec<f64>,
    trial: Vec<f64>,
    g: Vec<f64>,
    g_trial: Vec<f64>,
    z: Vec<f64>,
    hz: Vec<f64>,
    res: Vec<f64>,
    p: Vec<f64>,
    hp: Vec<f64>,
    scratch: Vec<f64>,
    y: Vec<f64>,
    free: Vec<bool>,
    stall: StallTest,
}

impl Buffers {
    fn new(problem: &Problem) -> Self {
        let t = problem.n_vars();
        let n = t.saturating_sub(1);
        let v = || vec![0.0; n];
        Buffers {
            horizon: t,
            gw: GradWorkspace::new(problem),
            hw: HessWorkspace::new(problem),
            proj: ProjectionWorkspace::default(),
            u: vec![0.0; t],
            u_grad: vec![0.0; t],
            r: v(),
            trial: v(),
            g: v(),
            g_trial: v(),
            z: v(),
            hz: v(),
            res: v(),
            p: v(),
            hp: v(),
            scratch: v(),
            y: v(),
            free: vec![true; n],
            stall: StallTest::new(0, 0.0),
        }
    }
}

/// The trust-region Newton-CG solver over speeds.
#[derive(Clone, Debug, Default)]
pub struct NewtonCg {
    /// Its settings.
    pub settings: NewtonCgSettings,
    buffers: Option<Buffers>,
}

impl NewtonCg {
    /// From settings (fields of [`NewtonCgSettings`]), range-checked.
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: NewtonCgSettings = super::parse_settings("newton-cg", settings)?;
        s.validate()?;
        Ok(NewtonCg { settings: s, buffers: None })
    }
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// The `tau >= 0` with `|z + tau p|_2 = radius` (`|z| <= radius`).
fn to_edge(z: &[f64], p: &[f64], radius: f64) -> f64 {
    let (pp, zp, zz) = (dot(p, p), dot(z, p), dot(z, z));
    if pp <= 0.0 {
        return 0.0;
    }
    let disc = (zp * zp + pp * (radius * radius - zz)).max(0.0);
    (-zp + disc.sqrt()) / pp
}

impl Solver for NewtonCg {
    fn name(&self) -> &str {
        "newton-cg"
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let mut meter = Meter::start(budget);
        let t = problem.n_vars();
        if let Some(refused) = SolveReport::wrong_start(problem, start, meter.elapsed()) {
            return refused;
        }
        if self.buffers.as_ref().is_none_or(|b| b.horizon != t) {
            self.buffers = Some(Buffers::new(problem));
        }
        let st = &self.settings;
        let b = self.buffers.as_mut().expect("buffers were just made");
        let belt = &problem.instance.model.belt;
        let poly = SpeedPolytope::of(problem);
        let (mut evaluations, mut products) = (0usize, 0usize);
        let mut converged = t < 2;
        let mut stop: Option<Limit> = None;
        if t >= 2 {
            let n = t - 1;
            poly.speeds_of(&start[..n], &mut b.y);
            poly.project(&b.y, &mut b.r, &mut b.proj);
            let mut value = evaluate(problem, &poly, &b.r, &mut b.u, &mut b.u_grad, &mut b.gw, &mut b.g);
            evaluations += 1;
            let scale = (belt.r_max - belt.r_min).max(1e-9) * (n as f64).sqrt();
            let mut radius = st.radius * scale;
            b.stall.reset(st.stall_window, st.stall_tol);
            let edge_tol = 1e-9 * (1.0 + belt.r_max);
            loop {
                // Stationarity: |P(r + g) - r|_inf.
                for ((y, r), g) in b.y.iter_mut().zip(&b.r).zip(&b.g) {
                    *y = r + g;
                }
                poly.project(&b.y, &mut b.scratch, &mut b.proj);
                if b.scratch.iter().zip(&b.r).fold(0.0f64, |m, (a, c)| m.max((a - c).abs())) <= st.tol {
                    converged = true;
                    break;
                }
                if let Err(limit) = meter.next_iteration() {
                    stop = Some(limit);
                    break;
                }
                for ((f, r), g) in b.free.iter_mut().zip(&b.r).zip(&b.g) {
                    *f = !((*r <= belt.r_min + edge_tol && *g < 0.0) || (*r >= belt.r_max - edge_tol && *g > 0.0));
                }
                // Steihaug CG on the model g.d + d.H d / 2 over the free speeds.
                b.z.fill(0.0);
                b.hz.fill(0.0);
                for ((res, g), f) in b.res.iter_mut().zip(&b.g).zip(&b.free) {
                    *res = if *f { *g } else { 0.0 };
                }
                b.p.copy_from_slice(&b.res);
                let g_norm = dot(&b.res, &b.res).sqrt();
                let mut rr = g_norm * g_norm;
                for _ in 0..st.cg_max {
                    if meter.check_time().is_err() {
                        break;
                    }
                    gradient_and_hvp(problem, &b.r, &b.p, &mut b.hw, &mut b.scratch, &mut b.hp);
                    products += 1;
                    for (h, f) in b.hp.iter_mut().zip(&b.free) {
                        if !*f {
                            *h = 0.0;
                        }
                    }
                    // Curvature of the minimised -model along p.
                    let kappa = -dot(&b.p, &b.hp);
                    let alpha = rr / kappa;
                    let z_next_norm = if kappa > 0.0 {
                        b.z.iter().zip(&b.p).map(|(z, p)| (z + alpha * p).powi(2)).sum::<f64>().sqrt()
                    } else {
                        f64::INFINITY
                    };
                    if kappa <= 0.0 || z_next_norm >= radius {
                        let tau = to_edge(&b.z, &b.p, radius);
                        for (((z, hz), p), hp) in b.z.iter_mut().zip(b.hz.iter_mut()).zip(&b.p).zip(&b.hp) {
                            *z += tau * p;
                            *hz += tau * hp;
                        }
                        break;
                    }
                    for (((z, hz), p), hp) in b.z.iter_mut().zip(b.hz.iter_mut()).zip(&b.p).zip(&b.hp) {
                        *z += alpha * p;
                        *hz += alpha * hp;
                    }
                    for (res, hp) in b.res.iter_mut().zip(&b.hp) {
                        *res += alpha * hp;
                    }
                    let rr_next = dot(&b.res, &b.res);
                    if rr_next.sqrt() <= st.cg_tol * g_norm {
                        break;
                    }
                    let beta = rr_next / rr;
                    rr = rr_next;
                    for (p, res) in b.p.iter_mut().zip(&b.res) {
                        *p = res + beta * *p;
                    }
                }
                let predicted = dot(&b.g, &b.z) + 0.5 * dot(&b.z, &b.hz);
                let step = dot(&b.z, &b.z).sqrt();
                // Trial: the projection of r + z.
                for ((y, r), z) in b.y.iter_mut().zip(&b.r).zip(&b.z) {
                    *y = r + z;
                }
                poly.project(&b.y, &mut b.trial, &mut b.proj);
                let v = evaluate(problem, &poly, &b.trial, &mut b.u, &mut b.u_grad, &mut b.gw, &mut b.g_trial);
                evaluations += 1;
                let gain = v - value;
                let ratio = if predicted > 0.0 { gain / predicted } else { f64::NEG_INFINITY };
                let accepted = v.is_finite() && gain > 0.0 && ratio >= st.eta;
                if ratio < POOR_RATIO || !accepted {
                    radius = SHRINK * step.min(radius);
                } else if ratio > GOOD_RATIO && step >= AT_EDGE * radius {
                    radius = (GROW * radius).min(scale);
                }
                if accepted {
                    std::mem::swap(&mut b.r, &mut b.trial);
                    std::mem::swap(&mut b.g, &mut b.g_trial);
                    value = v;
                } else if radius < MIN_RADIUS * scale {
                    // A projected gradient step, backtracking from one volume per step.
                    let gmax = b.g.iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    let mut lambda = if gmax > 0.0 { 1.0 / gmax } else { 0.0 };
                    let mut moved = false;
                    while lambda * gmax > 1e-12 {
                        for ((y, r), g) in b.y.iter_mut().zip(&b.r).zip(&b.g) {
                            *y = r + lambda * g;
                        }
                        poly.project(&b.y, &mut b.trial, &mut b.proj);
                        let v = evaluate(problem, &poly, &b.trial, &mut b.u, &mut b.u_grad, &mut b.gw, &mut b.g_trial);
                        evaluations += 1;
                        if v.is_finite() && v > value {
                            std::mem::swap(&mut b.r, &mut b.trial);
                            std::mem::swap(&mut b.g, &mut b.g_trial);
                            value = v;
                            moved = true;
                            break;
                        }
                        if let Err(limit) = meter.check_time() {
                            stop = Some(limit);
                            break;
                        }
                        lambda *= SHRINK;
                    }
                    if !moved {
                        break;
                    }
                    radius = st.radius * scale;
                }
                if stop.is_some() || b.stall.stalled(meter.iterations(), -value) {
                    break;
                }
            }
        }
        // Each product costs about two evaluations and one gradient.
        finish(problem, &poly, &b.r, (converged, stop), &meter, evaluations + 2 * products, evaluations + products)
    }
}
