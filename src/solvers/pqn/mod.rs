//! `pqn-speed`: a projected quasi-Newton method (Schmidt, van den Berg, Friedlander and
//! Murphy, 2009) over the speeds `r_1..r_{T-1}` in the rate-limit polytope of
//! [`crate::mpc::speed_space`].
//!
//! The method minimises `f = -J`. Each iteration builds the limited-memory BFGS model
//! `q(z) = f(r) + g . (z - r) + (z - r) . B (z - r) / 2` (compact form of Byrd, Nocedal and
//! Schnabel, 1994, from the last `memory` steps `s` and gradient changes `y` whose
//! curvature `s . y` is positive) and takes the projected gradient point
//! `c = P(r - g / theta)` (`theta` the model's scaling from the newest pair, `y.y / s.y` or,
//! with `scaling = "step"`, `s.y / s.s`; `P` the exact projection). The face
//! of the polytope `c` lies on fixes the active constraints: speeds on a bound, and runs of
//! speeds joined by active rate limits, which move together. The model's minimiser on that
//! face (one unknown per free run, by the Sherman-Morrison-Woodbury formula on the compact
//! form) is projected back onto the polytope, optionally refined by `inner` projected
//! gradient steps on the model (projections and products with `B` only), and the search
//! runs along `d = z - r` (feasible for steps up to 1): a non-monotone Armijo test against
//! the worst of the last `nonmonotone` values, backtracking by safeguarded quadratic
//! interpolation, trial points by the recording forward pass only (the reverse sweep runs
//! at the accepted one). Without stored pairs the step is a projected gradient step. It
//! stops when the length of `c - r` bounds the stationarity measure below `tol`, on the
//! stall test of the quasi-Newton solvers, when the line search finds no gain, or on the
//! budget, and returns the best iterate. Working memory is allocated once per problem size
//! and reused across solves.
//!
//! With `smooth > 0` (the solver `pqn-smooth`) the iterations first run on the smooth
//! reading of `J` of [`crate::mpc::smooth`], whose gradient does not jump at integer
//! speeds and loads at capacity, so the method is not stopped at a kink where no one-sided
//! direction gains; then, with `polish`, they go on from the best smooth iterate on the true
//! `J` with the rest of the budget (a fresh model and stall test). The plan returned is
//! always scored on the true model.
//!
//! Usage: `lcv::solvers::build("pqn-speed", &settings)` with the fields of
//! [`PqnSettings`].

use serde::Deserialize;

use super::budget::{Limit, Meter, StallTest};
use super::spg::{evaluate, finish};
use crate::mpc::gradient::{gradient_of_recorded, value_recorded, GradWorkspace};
use crate::mpc::smooth::SmoothWorkspace;
use crate::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use crate::mpc::{Budget, Problem, SolveReport, Solver};

mod model;
use model::{dot, Model};

/// The longest limited-memory model `memory` may ask for (step pairs).
const MAX_MEMORY: usize = 100;

/// Settings of [`Pqn`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PqnSettings {
    /// Stop when a bound on `|P(r + dJ/dr) - r|_2` (hence on the inf-norm) is below this
    /// (volumes per step).
    pub tol: f64,
    /// Step pairs kept by the limited-memory model.
    pub memory: usize,
    /// Projected-gradient steps on the model after the face step (0: none).
    pub inner: usize,
    /// Values of `f` the Armijo test compares with (the worst of the last `nonmonotone`
    /// accepted ones; 1 makes the search monotone).
    pub nonmonotone: usize,
    /// Armijo constant: accept when the gain is at least `armijo * alpha * (predicted slope)`.
    pub armijo: f64,
    /// Stall test: stop when the best value of the last `stall_window` iterations rose by
    /// less than `stall_tol * max(1, |J|)` (0 turns it off).
    pub stall_window: usize,
    /// Relative gain over `stall_window` iterations below which the solve stops.
    pub stall_tol: f64,
    /// Cheaper face steps: the model's middle matrix from `W'W` less the fixed and joined
    /// speeds when most speeds are free alone (the device of L-BFGS-B), and no second
    /// projection of a face step that stays in the polytope. The same steps to rounding,
    /// about 8 % fewer instructions per solve at paper scale; off by default because
    /// rounding moves the iterates and so the published `pqn-speed` values slightly.
    pub gram_face: bool,
    /// Half-width of the rounding of integer speeds (volumes per step, in `[0, 0.5)`; 0:
    /// off, the default).
    /// When on, the solve first follows the smooth reading of `J` of
    /// [`crate::mpc::smooth`] across the kinks, then (with `polish`) the true `J` from where
    /// that phase stopped, with the rest of the budget.
    pub smooth: f64,
    /// Half-width of the rounding of station loads at capacity (a fraction of the
    /// capacity, in `(0, 1)`).
    pub smooth_load: f64,
    /// After the smooth phase, go on with the true `J` (else the smooth phase's plan is
    /// returned, scored on the true model, with the smooth phase's status).
    pub polish: bool,
    /// How the model's scaling `theta` (a curvature, $ per (volume per step)^2) follows the
    /// newest pair: `gradient` (the default) or `step` (`pqn-smooth`'s default).
    pub scaling: Scaling,
    /// Weight `rho` of a proximal term: the solve maximises `J - (rho / 2) |r - r_start|^2`
    /// ($ per (volume per step)^2; `r_start` the start plan's speeds), so a plan moves from
    /// its warm start only as far as the gain pays for (0: off, the default). The reported
    /// value is the plan's `J`.
    pub proximal: f64,
}

/// How the limited-memory model scales its identity part from the newest pair `(s, y)`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Scaling {
    /// `theta = y.y / s.y` (Nocedal and Wright's choice for L-BFGS): the curvature the
    /// gradient change sees, near the largest, so steps in unexplored directions are short.
    Gradient,
    /// `theta = s.y / s.s` (the first step length of Barzilai and Borwein): the mean
    /// curvature along the step, at most the other, so steps along the flat directions that
    /// a warm start leaves are longer.
    Step,
}

impl Default for PqnSettings {
    fn default() -> Self {
        PqnSettings {
            tol: 1e-7,
            memory: 8,
            inner: 0,
            nonmonotone: 4,
            armijo: 1e-4,
            stall_window: 5,
            stall_tol: 1e-5,
            gram_face: false,
            smooth: 0.0,
            smooth_load: 0.01,
            polish: true,
            scaling: Scaling::Gradient,
            proximal: 0.0,
        }
    }
}

impl PqnSettings {
    /// Checks every field's range; errors name `solver.pqn-speed.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        self.validate_as("pqn-speed")
    }

    /// [`Self::validate`] for the registered solver `name` (`pqn-speed` or `pqn-smooth`),
    /// which the errors name.
    fn validate_as(&self, name: &str) -> crate::Result<()> {
        use super::check;
        check::finite_above(name, "tol", self.tol, 0.0)?;
        check::count(name, "memory", self.memory, 1, MAX_MEMORY)?;
        check::count(name, "inner", self.inner, 0, 1000)?;
        check::count(name, "nonmonotone", self.nonmonotone, 1, 100)?;
        check::open(name, "armijo", self.armijo, 0.0, 1.0)?;
        check::count(name, "stall_window", self.stall_window, 0, 1000)?;
        check::finite_at_least(name, "stall_tol", self.stall_tol, 0.0)?;
        // The rounding bands around two integers must not meet (at most three shifts act).
        check::closed_open(name, "smooth", self.smooth, 0.0, 0.5)?;
        check::open(name, "smooth_load", self.smooth_load, 0.0, 1.0)?;
        check::finite_at_least(name, "proximal", self.proximal, 0.0)?;
        Ok(())
    }
}

/// Working memory for one problem size.
#[derive(Clone, Debug)]
struct Buffers {
    horizon: usize,
    gw: GradWorkspace,
    proj: ProjectionWorkspace,
    model: Model,
    /// A plan in speed changes (`T`) for the rollouts, and its `u`-gradient (scratch).
    u: Vec<f64>,
    u_grad: Vec<f64>,
    /// Speeds: iterate, trial, model minimiser, a point to project, its projection,
    /// direction; `f`-gradients at the iterate and trial; the inner model gradient, `B (z -
    /// r)`, `B dz`, the inner direction; step and gradient change.
    r: Vec<f64>,
    trial: Vec<f64>,
    z: Vec<f64>,
    y: Vec<f64>,
    p: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    g_trial: Vec<f64>,
    gq: Vec<f64>,
    bv: Vec<f64>,
    bdz: Vec<f64>,
    dz: Vec<f64>,
    sk: Vec<f64>,
    yk: Vec<f64>,
    best: Vec<f64>,
    /// The last accepted values of `f` before the current one (the non-monotone test).
    recent: std::collections::VecDeque<f64>,
    /// Free blocks of the current face (index ranges).
    blocks: Vec<(usize, usize)>,
    stall: StallTest,
    /// The smooth objective's memory (setting `smooth`), and whether the current phase
    /// follows it.
    smooth: Option<SmoothWorkspace>,
    smooth_on: bool,
    /// The proximal term's weight and centre (the start's speeds; setting `proximal`).
    prox: f64,
    anchor: Vec<f64>,
}

impl Buffers {
    fn new(problem: &Problem, memory: usize, gram: bool, scaling: Scaling) -> Self {
        let t = problem.n_vars();
        let n = t.saturating_sub(1);
        let v = || vec![0.0; n];
        Buffers {
            horizon: t,
            gw: GradWorkspace::new(problem),
            proj: ProjectionWorkspace::default(),
            model: Model::new(n, memory, gram, scaling),
            u: vec![0.0; t],
            u_grad: vec![0.0; t],
            r: v(),
            trial: v(),
            z: v(),
            y: v(),
            p: v(),
            d: v(),
            g: v(),
            g_trial: v(),
            gq: v(),
            bv: v(),
            bdz: v(),
            dz: v(),
            sk: v(),
            yk: v(),
            best: v(),
            recent: std::collections::VecDeque::with_capacity(100),
            blocks: Vec::with_capacity(n),
            stall: StallTest::new(0, 0.0),
            smooth: None,
            smooth_on: false,
            prox: 0.0,
            anchor: v(),
        }
    }
}

/// The projected quasi-Newton solver over speeds.
#[derive(Clone, Debug)]
pub struct Pqn {
    /// Its settings.
    pub settings: PqnSettings,
    /// Its registered name: `pqn-speed`, or `pqn-smooth` (smoothing on by default).
    name: &'static str,
    buffers: Option<Buffers>,
}

/// Smoothing widths of `pqn-smooth` when its settings name none: integer speeds over
/// +-0.2 volumes per step, loads over +-5 % of capacity. Within 0.1 % of `best_known` on
/// every frozen paper-scale timing solve and on 20 of the 24 hard instances from the hold
/// plan (`benchmarks/results/timing-sets-smooth/`, `hard-sets-smooth/`).
pub const SMOOTH_DEFAULTS: (f64, f64) = (0.2, 0.05);

/// `pqn-smooth`'s stall tolerance when its settings name none (`pqn-speed`: 1e-5): on the
/// smooth reading the iterations do not zigzag at kinks, and this stops them 20 % sooner
/// with the same plans within 0.1 % of `best_known` (`benchmarks/README.md`).
pub const SMOOTH_STALL_TOL: f64 = 2e-5;

impl Default for Pqn {
    /// `pqn-speed` with its default settings.
    fn default() -> Self {
        Pqn { settings: PqnSettings::default(), name: "pqn-speed", buffers: None }
    }
}

impl Pqn {
    /// From settings (fields of [`PqnSettings`]), range-checked.
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: PqnSettings = super::parse_settings("pqn-speed", settings)?;
        s.validate()?;
        Ok(Pqn { settings: s, name: "pqn-speed", buffers: None })
    }

    /// `pqn-smooth`: the same method with the smoothing widths of [`SMOOTH_DEFAULTS`], the
    /// stall tolerance [`SMOOTH_STALL_TOL`], the cheaper face step (`gram_face`) and the
    /// step scaling ([`Scaling::Step`]) unless `settings` sets them (`smooth = 0` turns the
    /// smoothing off); errors name `solver.pqn-smooth.FIELD`.
    pub fn smooth_from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let mut own = settings.clone();
        own.entry("smooth").or_insert(serde_json::json!(SMOOTH_DEFAULTS.0));
        own.entry("smooth_load").or_insert(serde_json::json!(SMOOTH_DEFAULTS.1));
        own.entry("stall_tol").or_insert(serde_json::json!(SMOOTH_STALL_TOL));
        own.entry("gram_face").or_insert(serde_json::json!(true));
        own.entry("scaling").or_insert(serde_json::json!("step"));
        let s: PqnSettings = super::parse_settings("pqn-smooth", &own)?;
        s.validate_as("pqn-smooth")?;
        Ok(Pqn { settings: s, name: "pqn-smooth", buffers: None })
    }
}

/// `f = -J` (plus the proximal term) at the iterate and its gradient, into `g`.
fn eval_f(problem: &Problem, poly: &SpeedPolytope, b: &mut Buffers) -> f64 {
    let f = if let Some(sw) = b.smooth.as_mut().filter(|_| b.smooth_on) {
        let v = sw.value(problem, &b.r);
        sw.gradient(problem);
        for (g, d) in b.g.iter_mut().zip(&sw.speed_derivatives()[1..]) {
            *g = -d;
        }
        -v
    } else {
        let g = &mut b.g;
        let v = evaluate(problem, poly, &b.r, &mut b.u, &mut b.u_grad, &mut b.gw, g);
        for gk in g.iter_mut() {
            *gk = -*gk;
        }
        -v
    };
    f + proximal(b.prox, &b.anchor, &b.r, Some(&mut b.g))
}

/// `(rho / 2) |r - anchor|^2`, and `rho (r - anchor)` added to `grad` if given (0 and
/// nothing added when `rho = 0`).
fn proximal(rho: f64, anchor: &[f64], r: &[f64], grad: Option<&mut [f64]>) -> f64 {
    if rho == 0.0 {
        return 0.0;
    }
    let mut sq = 0.0;
    for (x, a) in r.iter().zip(anchor) {
        sq += (x - a) * (x - a);
    }
    if let Some(g) = grad {
        for ((gk, x), a) in g.iter_mut().zip(r).zip(anchor) {
            *gk += rho * (x - a);
        }
    }
    0.5 * rho * sq
}

/// `f = -J` (plus the proximal term) at the trial point by the recording forward pass
/// alone; a following [`trial_gradient`] gives its gradient (the sweep is paid only at
/// accepted points).
fn trial_value(problem: &Problem, poly: &SpeedPolytope, b: &mut Buffers) -> f64 {
    let prox = proximal(b.prox, &b.anchor, &b.trial, None);
    if let Some(sw) = b.smooth.as_mut().filter(|_| b.smooth_on) {
        return -sw.value(problem, &b.trial) + prox;
    }
    let t = b.u.len();
    poly.changes_of(&b.trial, &mut b.u[..t - 1]);
    b.u[t - 1] = 0.0;
    -value_recorded(problem, &b.u, &mut b.gw) + prox
}

/// The gradient of `f` (with the proximal term) at the trial point of the last
/// [`trial_value`], into `g_trial`.
fn trial_gradient(problem: &Problem, b: &mut Buffers) {
    let d = match b.smooth.as_mut().filter(|_| b.smooth_on) {
        Some(sw) => {
            sw.gradient(problem);
            sw.speed_derivatives()
        }
        None => {
            gradient_of_recorded(problem, &mut b.gw, &mut b.u_grad);
            b.gw.speed_derivatives()
        }
    };
    for (g, d) in b.g_trial.iter_mut().zip(&d[1..]) {
        *g = -d;
    }
    proximal(b.prox, &b.anchor, &b.trial, Some(&mut b.g_trial));
}

/// `|P(r - g) - r|_inf` (uses `y` and `p` as scratch).
fn stationarity(poly: &SpeedPolytope, b: &mut Buffers) -> f64 {
    for ((yk, rk), gk) in b.y.iter_mut().zip(&b.r).zip(&b.g) {
        *yk = rk - gk;
    }
    poly.project(&b.y, &mut b.p, &mut b.proj);
    b.p.iter().zip(&b.r).fold(0.0f64, |m, (a, c)| m.max((a - c).abs()))
}

/// The free blocks of the face of the polytope that `c` lies on: runs of consecutive speeds
/// joined by active rate limits, leaving out those that touch a speed bound or hang from
/// the current speed `r0` by an active rate limit (fixed on the face). Within `tol`.
fn free_blocks(poly: &SpeedPolytope, c: &[f64], tol: f64, blocks: &mut Vec<(usize, usize)>) {
    blocks.clear();
    let (mut start, mut fixed) = (0, false);
    let mut prev = poly.r0;
    for (k, &x) in c.iter().enumerate() {
        let diff = x - prev;
        let linked = (diff - poly.u_max).abs() <= tol || (diff - poly.u_min).abs() <= tol;
        let bound = (x - poly.r_min).abs() <= tol || (x - poly.r_max).abs() <= tol;
        if k == 0 {
            fixed = linked || bound;
        } else if linked {
            fixed |= bound;
        } else {
            if !fixed {
                blocks.push((start, k));
            }
            start = k;
            fixed = bound;
        }
        prev = x;
    }
    if !fixed && !c.is_empty() {
        blocks.push((start, c.len()));
    }
}

/// The model's step: the projected gradient point `c = P(r - lambda g)` (its face is the
/// active set), the model's minimiser on that face from `c`, projected back onto the
/// polytope, then `inner` projected-gradient iterations on the model from there (spectral
/// step lengths, the exact step along each direction). Leaves the point in `b.z`.
///
/// Returns `|c - r|_2 / min(lambda, 1)`, a bound on the stationarity measure
/// `|P(r - g) - r|_2` (the projected step's length grows with `lambda` and its length over
/// `lambda` shrinks), so the solve can stop without a projection of its own.
fn model_step(poly: &SpeedPolytope, b: &mut Buffers, inner: usize, lambda: f64) -> f64 {
    for ((yk, rk), gk) in b.y.iter_mut().zip(&b.r).zip(&b.g) {
        *yk = rk - lambda * gk;
    }
    poly.project(&b.y, &mut b.z, &mut b.proj);
    let mut cauchy = 0.0;
    for ((dz, z), r) in b.dz.iter_mut().zip(&b.z).zip(&b.r) {
        *dz = z - r;
        cauchy += *dz * *dz;
    }
    let measure = cauchy.sqrt() / lambda.min(1.0);
    b.model.times(&b.dz, &mut b.bv);
    for ((gq, g), bv) in b.gq.iter_mut().zip(&b.g).zip(&b.bv) {
        *gq = g + bv;
    }
    free_blocks(poly, &b.z, 1e-9 * (1.0 + poly.r_max.abs()), &mut b.blocks);
    if !b.blocks.is_empty() && b.model.reduced_step(&b.blocks, &b.gq, &mut b.dz) {
        for ((yk, z), dz) in b.y.iter_mut().zip(&b.z).zip(&b.dz) {
            *yk = z + dz;
        }
        // With `gram_face`, a face step inside the polytope is its own projection.
        if b.model.gram && poly.contains(&b.y, 0.0) {
            b.z.copy_from_slice(&b.y);
        } else {
            poly.project(&b.y, &mut b.z, &mut b.proj);
        }
        if inner > 0 {
            for ((dz, z), r) in b.dz.iter_mut().zip(&b.z).zip(&b.r) {
                *dz = z - r;
            }
            b.model.times(&b.dz, &mut b.bv);
            for ((gq, g), bv) in b.gq.iter_mut().zip(&b.g).zip(&b.bv) {
                *gq = g + bv;
            }
        }
    }
    let mut lambda = lambda;
    for _ in 0..inner {
        for ((yk, zk), gk) in b.y.iter_mut().zip(&b.z).zip(&b.gq) {
            *yk = zk - lambda * gk;
        }
        poly.project(&b.y, &mut b.p, &mut b.proj);
        let mut step = 0.0f64;
        for ((dz, p), z) in b.dz.iter_mut().zip(&b.p).zip(&b.z) {
            *dz = p - z;
            step = step.max(dz.abs());
        }
        if step <= 1e-12 {
            break;
        }
        b.model.times(&b.dz, &mut b.bdz);
        let (slope, curv, dd) = (dot(&b.gq, &b.dz), dot(&b.dz, &b.bdz), dot(&b.dz, &b.dz));
        if slope >= 0.0 {
            break;
        }
        let alpha = if curv > 0.0 { (-slope / curv).min(1.0) } else { 1.0 };
        for ((z, dz), (bv, bdz)) in b.z.iter_mut().zip(&b.dz).zip(b.bv.iter_mut().zip(&b.bdz)) {
            *z += alpha * dz;
            *bv += alpha * bdz;
        }
        for ((gq, g), bv) in b.gq.iter_mut().zip(&b.g).zip(&b.bv) {
            *gq = g + bv;
        }
        lambda = if curv > 0.0 { dd / curv } else { 1e3 * lambda };
    }
    measure
}

impl Solver for Pqn {
    fn name(&self) -> &str {
        self.name
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let mut meter = Meter::start(budget);
        let t = problem.n_vars();
        if let Some(refused) = SolveReport::wrong_start(problem, start, meter.elapsed()) {
            return refused;
        }
        let (memory, gram, scaling) = (self.settings.memory, self.settings.gram_face, self.settings.scaling);
        if self.buffers.as_ref().is_none_or(|b| b.horizon != t || b.model.cap != memory || b.model.gram != gram) {
            self.buffers = Some(Buffers::new(problem, memory, gram, scaling));
        }
        let st = self.settings.clone();
        let b = self.buffers.as_mut().expect("buffers were just made");
        b.model.scaling = scaling;
        let poly = SpeedPolytope::of(problem);
        let (mut evaluations, mut gradients) = (0, 0);
        let mut converged = t < 2;
        let mut stop: Option<Limit> = None;
        if t >= 2 {
            poly.speeds_of(&start[..t - 1], &mut b.y);
            let y = std::mem::take(&mut b.y);
            poly.project(&y, &mut b.r, &mut b.proj);
            b.y = y;
            b.prox = st.proximal;
            b.anchor.copy_from_slice(&b.r);
            b.smooth_on = st.smooth > 0.0;
            if b.smooth_on {
                // Memory of another size is made anew by its first value.
                let sw = b.smooth.get_or_insert_with(|| SmoothWorkspace::new(problem, st.smooth, st.smooth_load));
                (sw.eps, sw.eps_load) = (st.smooth, st.smooth_load);
            }
            let phases = if b.smooth_on && st.polish { 2 } else { 1 };
            for phase in 0..phases {
                if phase == 1 {
                    if stop.is_some() {
                        break;
                    }
                    // The polish: the true `J` from the smooth phase's best iterate.
                    b.smooth_on = false;
                    b.r.copy_from_slice(&b.best);
                }
                (converged, stop) = descend(problem, &poly, b, &st, &mut meter, &mut evaluations, &mut gradients);
            }
        }
        finish(problem, &poly, &b.best, (converged, stop), &meter, evaluations, gradients)
    }
}

/// Projected quasi-Newton iterations from `b.r` on the objective of the current phase
/// (`b.smooth_on`) until convergence, a stall or the budget: `(converged, stop)`. The best
/// iterate of the phase is left in `b.best`.
fn descend(
    problem: &Problem,
    poly: &SpeedPolytope,
    b: &mut Buffers,
    st: &PqnSettings,
    meter: &mut Meter,
    evaluations: &mut usize,
    gradients: &mut usize,
) -> (bool, Option<Limit>) {
    let mut stop: Option<Limit> = None;
    let mut f = eval_f(problem, poly, b);
    *evaluations += 1;
    *gradients += 1;
    b.best.copy_from_slice(&b.r);
    let mut best_f = f;
    b.stall.reset(st.stall_window, st.stall_tol);
    b.recent.clear();
    let first = stationarity(poly, b);
    let lambda0 = if first > 0.0 { 1.0 / first } else { 1.0 };
    b.model.clear(1.0 / lambda0);
    let mut converged = first <= st.tol;
    while !converged {
        if let Err(limit) = meter.next_iteration() {
            stop = Some(limit);
            break;
        }
        let lambda = 1.0 / b.model.theta;
        if model_step(poly, b, st.inner, lambda) <= st.tol {
            converged = true;
            break;
        }
        let mut gd = 0.0;
        for (((d, z), r), g) in b.d.iter_mut().zip(&b.z).zip(&b.r).zip(&b.g) {
            *d = z - r;
            gd += g * *d;
        }
        if gd >= 0.0 {
            if b.model.len == 0 {
                converged = true;
                break;
            }
            // The model lost its way: forget it and take a gradient step.
            b.model.clear(b.model.theta);
            continue;
        }
        let worst = b.recent.iter().fold(f, |m, v| m.max(*v));
        let mut alpha = 1.0;
        let accepted = loop {
            for ((x, r), d) in b.trial.iter_mut().zip(&b.r).zip(&b.d) {
                *x = r + alpha * d;
            }
            let v = trial_value(problem, poly, b);
            *evaluations += 1;
            if v.is_finite() && v <= worst + st.armijo * alpha * gd {
                break Some(v);
            }
            if alpha < 1e-10 {
                break None;
            }
            if let Err(limit) = meter.check_time() {
                stop = Some(limit);
                break None;
            }
            let rise = if v.is_finite() { v - f } else { f64::INFINITY };
            let a_q = -0.5 * gd * alpha * alpha / (rise - gd * alpha);
            alpha = if a_q.is_finite() && a_q >= 0.1 * alpha && a_q <= 0.5 * alpha { a_q } else { 0.5 * alpha };
        };
        if accepted.is_some() {
            trial_gradient(problem, b);
            *gradients += 1;
        }
        let Some(v) = accepted else {
            if stop.is_none() && b.model.len > 0 {
                // No gain along the model's direction: retry from a gradient step.
                b.model.clear(b.model.theta);
                continue;
            }
            break;
        };
        for (((sk, yk), (x, r)), (gn, g)) in
            b.sk.iter_mut().zip(b.yk.iter_mut()).zip(b.trial.iter().zip(&b.r)).zip(b.g_trial.iter().zip(&b.g))
        {
            *sk = x - r;
            *yk = gn - g;
        }
        let (sk, yk) = (std::mem::take(&mut b.sk), std::mem::take(&mut b.yk));
        b.model.push(&sk, &yk);
        b.sk = sk;
        b.yk = yk;
        std::mem::swap(&mut b.r, &mut b.trial);
        std::mem::swap(&mut b.g, &mut b.g_trial);
        f = v;
        if b.recent.len() + 1 >= st.nonmonotone {
            b.recent.pop_front();
        }
        if st.nonmonotone > 1 {
            b.recent.push_back(v);
        }
        if f < best_f {
            best_f = f;
            b.best.copy_from_slice(&b.r);
        }
        if b.stall.stalled(meter.iterations(), best_f) {
            break;
        }
    }
    (converged, stop)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn free_blocks_of_a_hand_face() {
        let poly = SpeedPolytope { r0: 1.0, r_min: 0.5, r_max: 2.0, u_min: -0.2, u_max: 0.1 };
        // r1 = r0 + u_max (hangs from r0: fixed), r2 free, r3 = r2 + u_max (joined), r4 on
        // r_max... then r5 free again, r6 = r5 - 0.2 (joined).
        let c = [1.1, 1.15, 1.25, 2.0, 1.9, 1.7];
        let mut blocks = Vec::new();
        free_blocks(&poly, &c, 1e-12, &mut blocks);
        assert_eq!(blocks, vec![(1, 3), (4, 6)]);
    }

    #[test]
    fn settings_out_of_range_are_named() {
        for (field, value) in [
            ("tol", serde_json::json!(0.0)),
            ("memory", serde_json::json!(0)),
            ("nonmonotone", serde_json::json!(0)),
            ("armijo", serde_json::json!(1.0)),
        ] {
            let mut s = crate::solvers::Settings::new();
            s.insert(field.into(), value);
            let e = Pqn::from_settings(&s).unwrap_err().to_string();
            assert!(e.contains(&format!("solver.pqn-speed.{field}")), "{field}: {e}");
        }
    }
}
