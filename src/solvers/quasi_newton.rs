//! Projected quasi-Newton single shooting over the speed changes `u`: `bfgs-fd` (the
//! paper's solver), `bfgs-adjoint` and `lbfgs-adjoint` (DESIGN.md section 6).
//!
//! One loop, two parts chosen by value: the gradient (forward differences or the adjoint
//! of [`crate::mpc::gradient`]) and the memory (full inverse-Hessian BFGS or L-BFGS). The
//! loop minimises `f = -J`:
//!
//! 1. free set: a variable at a bound whose gradient pushes it outward is held;
//! 2. direction `d = -H g` on the free set (`-g` when that is not a descent direction, and
//!    the memory is then cleared);
//! 3. backtracking along the projected path `P(u + a d)`, `a = 1, 1/2, 1/4, ...`, ended by
//!    the Armijo condition `f(P(u + a d)) <= f(u) + c1 g.(P(u + a d) - u)` (the adjoint
//!    solvers search the exponent of `a` by brackets instead, for the same step; see
//!    `bracket` in [`QnSettings`]);
//! 4. BFGS update with `s = u+ - u`, `y = g+ - g`, skipped when the curvature condition
//!    `s.y > 1e-10 |s| |y|` fails.
//!
//! Stops when the projected gradient step `|P(u - g) - u|_inf` falls below `pg_tol` times
//! the rate range, when one iteration improves `f` by less than `ftol * max(1, |f|)`, when
//! the last `stall_window` iterations together improved it by less than
//! `stall_tol * max(1, |f|)` (not for `bfgs-fd`; reported as [`Status::Stalled`]), or on
//! the budget (a [`Meter`]: checked at every iteration and before every line-search trial
//! and seeding rollout, so a solve stops at the first check past its deadline with the
//! best plan so far). The line search scores
//! its trials with the adjoint's recording forward pass, so the accepted trial's gradient
//! costs the reverse sweep only.
//!
//! Seeding (`seed`, see [`Seed`]): before the iterations, `bfgs-adjoint` and `lbfgs-adjoint`
//! try the best plan of a coarse search over constant speeds (15 rollouts) when the start
//! is the hold plan, and start from it when it is worth more; `seed = "always"` seeds from
//! any start, `seed = "never"` not at all. `bfgs-fd` does not seed: it is the paper's method.
//!
//! Bounds are handled by projection onto the box `[u_min, u_max]` (the paper). DESIGN.md
//! section 5 notes that the clamp of `r` makes `J` flat in `u_k` wherever a speed bound is
//! active; these solvers keep the box on `u` and do not reparametrise by the speeds
//! (`normalise` cuts each change to what the speed limits let through).
//!
//! Usage: [`crate::solvers::build`] with the name `bfgs-fd`, `bfgs-adjoint` or
//! `lbfgs-adjoint` and any field of [`QnSettings`] as a setting (or
//! [`QuasiNewton::lbfgs_adjoint`] and its siblings directly); every constant of the method
//! is one of those fields. The measurements behind the defaults, and the variants measured
//! and dropped, are in `benchmarks/README.md` (section "Measurement notes").

use std::time::Instant;

use serde::Deserialize;

use super::budget::{Clock, Limit, Meter, StallTest};
use crate::model::Workspace;
use crate::mpc::gradient::{diff_dot, gradient_of_recorded, value_and_gradient, value_recorded, GradWorkspace};
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// How the gradient is computed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GradientKind {
    /// Forward differences, one rollout per variable (the paper).
    ForwardDifference,
    /// Reverse mode: one forward rollout and one backward sweep.
    Adjoint,
}

/// Inverse-Hessian memory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Memory {
    /// A dense `T x T` inverse Hessian.
    Full,
    /// The last `k` pairs `(s, y)` (L-BFGS two-loop recursion).
    Limited(usize),
}

/// Settings of the quasi-Newton solvers; every constant of the method is here.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct QnSettings {
    /// Armijo constant `c1` (the usual textbook value 1e-4).
    pub armijo_c1: f64,
    /// Backtracking factor of the step (halving).
    pub backtrack: f64,
    /// Most backtracking steps per iteration; 40 halvings reach 1e-12 of the first step.
    /// With `bracket`, the exponents `0..max_backtracks` of the step searched.
    pub max_backtracks: usize,
    /// Projected-gradient tolerance, relative to the rate range `u_max - u_min`.
    pub pg_tol: f64,
    /// Relative improvement of `f` below which an iteration counts as converged.
    pub ftol: f64,
    /// Forward-difference step (volumes per step per step): `sqrt(machine epsilon)`
    /// times the rate range, the classic choice for forward differences.
    pub fd_step: f64,
    /// Stall test: stop when the last `stall_window` iterations together improved `f` by
    /// less than `stall_tol * max(1, |f|)` (0 turns it off; off by default for `bfgs-fd`,
    /// the paper's method). At a kink of `J` (a station exactly at capacity, a speed on its
    /// limit) the quasi-Newton steps zigzag with tiny gains that the per-iteration `ftol`
    /// test never catches. Default 10. A closed-loop solve continues the last one, so a
    /// longer window (or none) earns more profit for more solve time; 10 keeps `lcv paper`
    /// within its time target. Where solve time is free, 0 is the better choice.
    pub stall_window: usize,
    /// Relative improvement over `stall_window` iterations below which the solve stops.
    pub stall_tol: f64,
    /// L-BFGS memory (pairs); ignored by the full-memory solvers. Default 8, the fastest of
    /// the memories measured on the cold timing instances.
    pub memory: usize,
    /// Cut every change to what the speed limits let through (see [`project`]). Off by
    /// default: on the paper's instances it stalls where the plan reaches the top speed,
    /// though it escapes the flat regions of small instances.
    pub normalise: bool,
    /// Backtrack to the minimiser of a quadratic model of the line (safeguarded to
    /// `[a/10, a/2]`) instead of plain halving. Off by default: it is no faster on the
    /// paper-scale timing instances and gives slightly worse plans.
    pub interpolate: bool,
    /// Extra solves from nearby plans (the best plan with its first quarter shifted up or
    /// down by a quarter of the rate range), the best kept: a way out of capacity kinks.
    pub restarts: usize,
    /// When to seed the solve with the best constant-speed plan (see [`Seed`]).
    pub seed: Seed,
    /// Search the step's exponent by brackets ([`bracket_exponent`]): the full step, then
    /// every third exponent until a trial passes, then bisection between the last failure
    /// and that pass. It takes halving's step whenever the trials fail below some exponent
    /// and pass from it on, in fewer trials when many halvings are needed (at a capacity
    /// kink the first passing step can be 2^-30 or smaller, or none of 40 pass). On by
    /// default for `bfgs-adjoint` and `lbfgs-adjoint` (it needs the adjoint's recorded
    /// trials); `bfgs-fd` halves, as the paper does.
    pub bracket: bool,
}

/// Seeding a solve with the best constant speed: a coarse one-dimensional search over
/// constant-speed plans (each ramping to its speed as fast as the rate limits allow: a
/// grid of [`SEED_GRID`] speeds over `[r_min, r_max]`, then [`SEED_REFINE`] golden-section
/// steps: [`SEED_GRID`]` + `[`SEED_REFINE`]` + 3` rollouts with the start's own), and the quasi-Newton
/// iterations start from that plan when it is worth more than the given start.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Seed {
    /// Only when the start is the hold plan (every change 0: the caller has no plan, as in
    /// a first solve or a cold start). The default of `bfgs-adjoint` and `lbfgs-adjoint`.
    #[default]
    Auto,
    /// Before every solve (also from a shifted previous plan).
    Always,
    /// Never: the given start as it is (the paper's method, `bfgs-fd`).
    Never,
}

/// Grid points of the seeding search (see [`Seed`]).
pub const SEED_GRID: usize = 7;
/// Golden-section steps of the seeding search (see [`Seed`]).
pub const SEED_REFINE: usize = 5;

/// Most line-search trials per iteration ([`QnSettings::max_backtracks`]): halving 1000
/// times reaches 1e-301 of the first step.
pub const MAX_BACKTRACKS: usize = 1000;
/// Longest stall window ([`QnSettings::stall_window`]; its ring is allocated per solver).
pub const MAX_STALL_WINDOW: usize = 10_000;
/// Most restarts ([`QnSettings::restarts`]).
pub const MAX_RESTARTS: usize = 100;

impl QnSettings {
    /// Checks every setting's range; errors name `solver.NAME.FIELD` (`name` is the
    /// registered name). `memory` is checked whatever the solver (the full-memory ones
    /// ignore it): at most `MAX_MEMORY` (1000).
    pub fn validate(&self, name: &str) -> crate::Result<()> {
        use super::check;
        let s = self;
        check::open(name, "armijo_c1", s.armijo_c1, 0.0, 1.0)?;
        check::open(name, "backtrack", s.backtrack, 0.0, 1.0)?;
        check::count(name, "max_backtracks", s.max_backtracks, 1, MAX_BACKTRACKS)?;
        check::finite_at_least(name, "pg_tol", s.pg_tol, 0.0)?;
        check::finite_at_least(name, "ftol", s.ftol, 0.0)?;
        check::open(name, "fd_step", s.fd_step, 0.0, 1.0)?;
        check::count(name, "stall_window", s.stall_window, 0, MAX_STALL_WINDOW)?;
        check::finite_at_least(name, "stall_tol", s.stall_tol, 0.0)?;
        check::count(name, "memory", s.memory, 0, check::MAX_MEMORY)?;
        check::count(name, "restarts", s.restarts, 0, MAX_RESTARTS)
    }
}

impl Default for QnSettings {
    fn default() -> Self {
        QnSettings {
            armijo_c1: 1e-4,
            backtrack: 0.5,
            max_backtracks: 40,
            pg_tol: 1e-9,
            ftol: 1e-10,
            fd_step: f64::EPSILON.sqrt(),
            memory: 8,
            stall_window: 10,
            stall_tol: 1e-6,
            restarts: 0,
            seed: Seed::Auto,
            normalise: false,
            interpolate: false,
            bracket: true,
        }
    }
}

/// A projected quasi-Newton solver (see the module documentation).
#[derive(Clone, Debug)]
pub struct QuasiNewton {
    name: &'static str,
    gradient: GradientKind,
    memory: Memory,
    /// The settings.
    pub settings: QnSettings,
    mem: Option<Buffers>,
}

#[derive(Clone, Debug)]
struct Buffers {
    t: usize,
    ws: Workspace,
    gw: GradWorkspace,
    u: Vec<f64>,
    g: Vec<f64>,
    d: Vec<f64>,
    un: Vec<f64>,
    gn: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    h: Vec<f64>,
    hy: Vec<f64>,
    s_hist: Vec<f64>,
    y_hist: Vec<f64>,
    rho: Vec<f64>,
    alpha: Vec<f64>,
    n_pairs: usize,
    head: usize,
    best: Vec<f64>,
    pert: Vec<f64>,
    /// The stall test over the last `stall_window` iterations.
    stall: StallTest,
    /// `Some(J(un))` when `gw` holds the recorded forward pass of `un` (the line search's
    /// accepted trial), so its gradient needs the reverse sweep only.
    recorded: Option<f64>,
    /// `s` and `y` of the full-memory update (`T` each).
    sv: Vec<f64>,
    yv: Vec<f64>,
    /// The bracketed line search's scratch: a trial's recorded pass and the best passing
    /// trial so far.
    gw_try: GradWorkspace,
    un_pass: Vec<f64>,
}

/// Counters of one solve (its iterations are counted by the [`Meter`]).
#[derive(Default)]
struct Count {
    evaluations: usize,
    gradients: usize,
}

impl QuasiNewton {
    /// A solver named `name` with the given parts and settings.
    pub fn new(name: &'static str, gradient: GradientKind, memory: Memory, settings: QnSettings) -> Self {
        QuasiNewton { name, gradient, memory, settings, mem: None }
    }

    /// `bfgs-fd`: the paper's solver (forward differences, full BFGS, box projection).
    pub fn bfgs_fd(settings: &super::Settings) -> crate::Result<Self> {
        let mut s: QnSettings = super::parse_settings("bfgs-fd", settings)?;
        s.validate("bfgs-fd")?;
        s.memory = 0;
        if !settings.contains_key("stall_window") {
            s.stall_window = 0;
        }
        if !settings.contains_key("seed") {
            s.seed = Seed::Never;
        }
        if s.bracket && settings.contains_key("bracket") {
            return Err(crate::Error::invalid(
                "solver.bfgs-fd.bracket",
                "the paper's solver halves its step; the bracketed search needs the adjoint's recorded trials",
            ));
        }
        s.bracket = false;
        Ok(Self::new("bfgs-fd", GradientKind::ForwardDifference, Memory::Full, s))
    }

    /// `bfgs-adjoint`: full BFGS on the exact gradient.
    pub fn bfgs_adjoint(settings: &super::Settings) -> crate::Result<Self> {
        let s: QnSettings = super::parse_settings("bfgs-adjoint", settings)?;
        s.validate("bfgs-adjoint")?;
        Ok(Self::new("bfgs-adjoint", GradientKind::Adjoint, Memory::Full, s))
    }

    /// `lbfgs-adjoint`: L-BFGS on the exact gradient (the default solver).
    pub fn lbfgs_adjoint(settings: &super::Settings) -> crate::Result<Self> {
        let s: QnSettings = super::parse_settings("lbfgs-adjoint", settings)?;
        s.validate("lbfgs-adjoint")?;
        if s.memory == 0 {
            return Err(crate::Error::invalid("solver.lbfgs-adjoint.memory", "must be at least 1"));
        }
        let m = s.memory;
        Ok(Self::new("lbfgs-adjoint", GradientKind::Adjoint, Memory::Limited(m), s))
    }

    fn buffers(&mut self, problem: &Problem) -> Buffers {
        let t = problem.n_vars();
        match self.mem.take() {
            Some(b) if b.t == t && b.ws.fits(&problem.instance.model) => b,
            _ => {
                let k = match self.memory {
                    Memory::Limited(k) => k,
                    Memory::Full => 0,
                };
                Buffers {
                    t,
                    ws: problem.workspace(),
                    gw: GradWorkspace::new(problem),
                    u: vec![0.0; t],
                    g: vec![0.0; t],
                    d: vec![0.0; t],
                    un: vec![0.0; t],
                    gn: vec![0.0; t],
                    lo: vec![0.0; t],
                    hi: vec![0.0; t],
                    h: if self.memory == Memory::Full { vec![0.0; t * t] } else { Vec::new() },
                    hy: vec![0.0; t],
                    s_hist: vec![0.0; k * t],
                    y_hist: vec![0.0; k * t],
                    rho: vec![0.0; k],
                    alpha: vec![0.0; k],
                    n_pairs: 0,
                    head: 0,
                    best: vec![0.0; t],
                    pert: vec![0.0; t],
                    stall: StallTest::default(),
                    recorded: None,
                    sv: vec![0.0; t],
                    yv: vec![0.0; t],
                    gw_try: GradWorkspace::new(problem),
                    un_pass: vec![0.0; t],
                }
            }
        }
    }
}

/// Projects `u` in place onto the box and fills the bounds `lo`, `hi` of each variable.
/// The last change reaches no step value: held at 0. With `normalise`, each change is
/// also cut to what the speed limits let through (`r_min - r_k <= u_k <= r_max - r_k`
/// along the plan): the same speeds, hence the same `J`, but no change wasted beyond a
/// bound, where the clamp would make `J` flat in it.
pub fn project(problem: &Problem, normalise: bool, u: &mut [f64], lo: &mut [f64], hi: &mut [f64]) {
    let b = &problem.instance.model.belt;
    let t = u.len();
    let mut r = problem.instance.start.r;
    for k in 0..t {
        let (l, h) = if k + 1 == t { (0.0, 0.0) } else { (b.u_min, b.u_max) };
        lo[k] = l;
        hi[k] = h;
        let mut v = if u[k].is_finite() { u[k].clamp(l, h) } else { 0.0 };
        if normalise {
            // The speeds along the plan, a chain of dependent clamps: only when needed.
            v = v.clamp((b.r_min - r).min(0.0), (b.r_max - r).max(0.0));
            r = b.next_speed(r, v);
        }
        u[k] = v;
    }
}

/// `a . b` with four independent accumulators: the dense BFGS products are sums of `T`
/// terms, and one running sum would be a chain of `T` dependent additions.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ac, bc) = (a.chunks_exact(4), b.chunks_exact(4));
    let rest: f64 = ac.remainder().iter().zip(bc.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ac.zip(bc) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest
}

impl Buffers {
    /// `f = -J` at `self.un` into `self.gn` (gradient of `f`); returns `f`.
    fn value_grad(&mut self, problem: &Problem, kind: GradientKind, fd_step: f64, c: &mut Count) -> f64 {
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
                -v
            }
            GradientKind::ForwardDifference => {
                let f0 = -problem.value(&self.un, &mut self.ws);
                c.evaluations += 1 + self.t;
                for k in 0..self.t {
                    let keep = self.un[k];
                    // Step inward at the upper bound so the probe stays feasible.
                    let h = if keep + fd_step > self.hi[k] && keep - fd_step >= self.lo[k] { -fd_step } else { fd_step };
                    self.un[k] = keep + h;
                    let fk = -problem.value(&self.un, &mut self.ws);
                    self.un[k] = keep;
                    self.gn[k] = (fk - f0) / h;
                }
                f0
            }
        }
    }

    fn clear_memory(&mut self) {
        self.n_pairs = 0;
        self.head = 0;
        if !self.h.is_empty() {
            self.h.fill(0.0);
        }
    }

    /// `d = -H g` with the memory; `scale` is `H0 = scale I` for L-BFGS and an empty BFGS.
    fn direction(&mut self, memory: Memory, scale: f64) {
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
    fn update(&mut self, memory: Memory) -> Option<f64> {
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

impl QuasiNewton {
    /// Restricts the direction `b.d` to the free set: a variable at a bound whose gradient
    /// pushes outward is held (`d_k = 0`), and so is the last change, which reaches no step.
    fn face(&self, b: &mut Buffers) {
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
    fn trial(&self, problem: &Problem, b: &mut Buffers, a: f64, f: f64, c: &mut Count) -> (bool, f64, f64) {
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
    fn backtracking_search<C: Clock>(&self, problem: &Problem, b: &mut Buffers, f: f64, c: &mut Count, meter: &Meter<C>) -> Search {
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
    fn bracketed_search<C: Clock>(&self, problem: &Problem, b: &mut Buffers, f: f64, c: &mut Count, meter: &Meter<C>) -> Search {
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

    /// One local solve from `b.u`, its iterations counted by `meter`; leaves the result in
    /// `b.u` and returns `f = -J` there and how it ended.
    fn local_solve<C: Clock>(&self, problem: &Problem, b: &mut Buffers, meter: &mut Meter<C>, c: &mut Count) -> (f64, End) {
        let s = &self.settings;
        let belt = &problem.instance.model.belt;
        let range = (belt.u_max - belt.u_min).max(1e-300);
        let t = b.t;
        project(problem, s.normalise, &mut b.u, &mut b.lo, &mut b.hi);
        b.un.copy_from_slice(&b.u);
        b.recorded = None;
        b.stall.reset(s.stall_window, s.stall_tol);
        let mut f = b.value_grad(problem, self.gradient, s.fd_step * range, c);
        b.g.copy_from_slice(&b.gn);
        b.clear_memory();
        let mut scale = 0.0;
        let mut it = 0;
        let end = loop {
            if let Err(limit) = meter.next_iteration() {
                break End::Limit(limit);
            }
            it += 1;
            // Free set and projected-gradient test.
            let mut pg = 0.0f64;
            for k in 0..t {
                let step = (b.u[k] - b.g[k]).clamp(b.lo[k], b.hi[k]) - b.u[k];
                pg = pg.max(step.abs());
            }
            if pg <= s.pg_tol * range {
                break End::Converged;
            }
            let gmax = b.g.iter().fold(0.0f64, |a, g| a.max(g.abs())).max(1e-300);
            if scale == 0.0 {
                // First step: the largest change is half the rate range.
                scale = 0.5 * range / gmax;
            }
            b.direction(self.memory, scale);
            self.face(b);
            let gd = dot(&b.g, &b.d);
            if gd.partial_cmp(&0.0) != Some(std::cmp::Ordering::Less) {
                b.clear_memory();
                b.d.iter_mut().zip(&b.g).for_each(|(d, g)| *d = -scale * g);
                self.face(b);
            }
            // Backtracking along the projected path, ended by Armijo; the bracketed search
            // replaces plain halving (not the interpolating variant).
            let search = if s.bracket && self.gradient == GradientKind::Adjoint && !s.interpolate {
                self.bracketed_search(problem, b, f, c, meter)
            } else {
                self.backtracking_search(problem, b, f, c, meter)
            };
            match search {
                Search::Accepted => {}
                Search::NoDecrease => {
                    b.recorded = None;
                    // No decrease along the quasi-Newton path: one steepest-descent try left
                    // when memory was in use, else a stationary point for this method.
                    if b.n_pairs > 0 {
                        b.clear_memory();
                        scale = 0.5 * range / gmax;
                        project(problem, s.normalise, &mut b.u, &mut b.lo, &mut b.hi);
                        continue;
                    }
                    project(problem, s.normalise, &mut b.u, &mut b.lo, &mut b.hi);
                    break End::Converged;
                }
                Search::OutOfTime(passed) => {
                    // Time ran out inside the line search: keep a passing trial (better
                    // than `u`), without its gradient.
                    b.recorded = None;
                    if let Some(fnew) = passed {
                        std::mem::swap(&mut b.u, &mut b.un);
                        f = fnew;
                    }
                    break End::Limit(Limit::Time);
                }
            }
            let fnew = b.value_grad(problem, self.gradient, s.fd_step * range, c);
            if let Some(g0) = b.update(self.memory) {
                if let Memory::Limited(_) = self.memory {
                    scale = g0;
                }
            }
            let improvement = f - fnew;
            std::mem::swap(&mut b.u, &mut b.un);
            std::mem::swap(&mut b.g, &mut b.gn);
            f = fnew;
            if improvement <= s.ftol * f.abs().max(1.0) {
                break End::Converged;
            }
            if b.stall.stalled(it, f) {
                break End::Stalled;
            }
        };
        project(problem, s.normalise, &mut b.u, &mut b.lo, &mut b.hi);
        (f, end)
    }
}

/// How a line search ended.
enum Search {
    /// A trial passed (the plan in `b.un`).
    Accepted,
    /// No trial passed.
    NoDecrease,
    /// The deadline passed during the search; `f` of a trial that had passed by then (the
    /// plan in `b.un`).
    OutOfTime(Option<f64>),
}

/// How a local solve ended.
#[derive(Clone, Copy, Debug, PartialEq)]
enum End {
    /// The projected-gradient or `ftol` test, or no decrease along steepest descent.
    Converged,
    /// The stall test.
    Stalled,
    /// The budget.
    Limit(Limit),
}

impl From<End> for Status {
    fn from(e: End) -> Status {
        match e {
            End::Converged => Status::Converged,
            End::Stalled => Status::Stalled,
            End::Limit(l) => l.into(),
        }
    }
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

/// Replaces `b.u` by the best constant-speed plan of the coarse search of [`Seed`] when
/// that plan is worth more; returns the rollouts spent and whether the search ran to the
/// end (false: the deadline passed during it).
fn seed_with_best_constant<C: Clock>(problem: &Problem, b: &mut Buffers, meter: &Meter<C>) -> (usize, bool) {
    let belt = &problem.instance.model.belt;
    let (ws, pert) = (&mut b.ws, &mut b.pert);
    let value = |r: f64| {
        super::ConstantSpeed::at(r).fill(problem, pert);
        problem.value(pert, ws)
    };
    let found = super::maximise_1d_within(belt.r_min, belt.r_max, SEED_GRID, SEED_REFINE, value, || meter.out_of_time());
    let (r, v, evals) = (found.r, found.value, found.evaluations);
    b.un.copy_from_slice(&b.u);
    problem.sanitize(&mut b.un);
    if v > problem.value(&b.un, &mut b.ws) {
        super::ConstantSpeed::at(r).fill(problem, &mut b.u);
    }
    (evals + 1, found.complete)
}

impl Solver for QuasiNewton {
    fn name(&self) -> &str {
        self.name
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        self.solve_metered(problem, start, &mut Meter::start(budget))
    }
}

impl QuasiNewton {
    /// [`Solver::solve`] with the budget metered by `meter` (any [`Clock`]: tests inject
    /// one to reach the deadline at a chosen moment).
    pub fn solve_metered<C: Clock>(&mut self, problem: &Problem, start: &[f64], meter: &mut Meter<C>) -> SolveReport {
        let t0 = Instant::now();
        let mut b = self.buffers(problem);
        let mut c = Count::default();
        if start.len() != b.t {
            let mut ws = problem.workspace();
            let why = format!("start plan of {} entries for {} variables", start.len(), b.t);
            let mut rep = SolveReport::scored(problem, vec![0.0; b.t], Status::InvalidInput(why), t0.elapsed(), &mut ws);
            rep.wall_time = t0.elapsed();
            self.mem = Some(b);
            return rep;
        }
        b.u.copy_from_slice(start);
        let seeded = match self.settings.seed {
            Seed::Never => false,
            Seed::Always => true,
            Seed::Auto => start.iter().all(|v| *v == 0.0),
        };
        let mut seed_complete = true;
        if seeded {
            let (evals, complete) = seed_with_best_constant(problem, &mut b, meter);
            c.evaluations += evals;
            seed_complete = complete;
        }
        let (mut best_f, mut end) = if seed_complete {
            self.local_solve(problem, &mut b, meter, &mut c)
        } else {
            // The deadline passed while seeding: the seeded (or given) plan, projected.
            project(problem, self.settings.normalise, &mut b.u, &mut b.lo, &mut b.hi);
            (f64::INFINITY, End::Limit(Limit::Time))
        };
        b.best.copy_from_slice(&b.u);
        let belt = &problem.instance.model.belt;
        let quarter = (b.t / 4).max(1);
        for j in 0..self.settings.restarts {
            if matches!(end, End::Limit(_)) {
                break;
            }
            if let Err(limit) = meter.next_iteration_allowed() {
                end = End::Limit(limit);
                break;
            }
            let delta = if j % 2 == 0 { 0.25 } else { -0.25 } * (belt.u_max - belt.u_min) * (1 + j / 2) as f64;
            b.pert.copy_from_slice(&b.best);
            b.pert[..quarter].iter_mut().for_each(|v| *v += delta);
            b.u.copy_from_slice(&b.pert);
            let (f, e) = self.local_solve(problem, &mut b, meter, &mut c);
            if f < best_f {
                best_f = f;
                end = e;
                b.best.copy_from_slice(&b.u);
            }
        }
        let plan = b.best.clone();
        let mut rep = SolveReport::scored(problem, plan, end.into(), t0.elapsed(), &mut b.ws);
        rep.iterations = meter.iterations();
        rep.evaluations = c.evaluations + 1;
        rep.gradient_evaluations = c.gradients;
        rep.wall_time = t0.elapsed();
        self.mem = Some(b);
        rep
    }
}

#[cfg(test)]
mod tests {
    use super::dot;

    #[test]
    fn diff_dot_matches_the_plain_sum() {
        for n in [0usize, 1, 3, 4, 7, 100, 101] {
            let g: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin()).collect();
            let a: Vec<f64> = (0..n).map(|k| 1.0 + (k as f64 * 0.11).cos()).collect();
            let b: Vec<f64> = (0..n).map(|k| (k as f64 * 0.05).sin()).collect();
            let plain: f64 = (0..n).map(|k| g[k] * (a[k] - b[k])).sum();
            assert!((super::diff_dot(&g, &a, &b) - plain).abs() <= 1e-12 * (1.0 + plain.abs()), "n = {n}");
        }
    }

    /// Against halving, by brute force: for every threshold `j` (trials fail below it and
    /// pass from it on, or never pass) the bracket finds `j`, in no more trials once `j` is
    /// past 3, and each call it makes is to a new exponent. On a non-monotone pattern it
    /// still returns an exponent whose trial passed.
    #[test]
    fn bracket_finds_halvings_step_in_fewer_trials() {
        let last = 39;
        for j in (0..=last).map(Some).chain([None]) {
            let mut calls = Vec::new();
            let got = super::bracket_exponent(last, |e| {
                calls.push(e);
                j.is_some_and(|j| e >= j)
            });
            assert_eq!(got, j, "threshold {j:?}");
            let halving = j.map_or(last + 1, |j| j + 1);
            if j.is_none_or(|j| j > 3) {
                assert!(calls.len() <= halving, "threshold {j:?}: {} trials against {halving}", calls.len());
            }
            let mut seen = calls.clone();
            seen.sort_unstable();
            seen.dedup();
            assert_eq!(seen.len(), calls.len(), "threshold {j:?}: an exponent tried twice: {calls:?}");
        }
        assert_eq!(super::bracket_exponent(39, |_| false), None);
        // Passes only at 5 and 20: a probe at 21, 24, ... misses 5 but the answer passes.
        let pass = |e: usize| e == 5 || e >= 20;
        let got = super::bracket_exponent(39, pass).unwrap();
        assert!(pass(got), "{got}");
        // No exponents at all, or only the first.
        assert_eq!(super::bracket_exponent(0, |_| false), None);
        assert_eq!(super::bracket_exponent(0, |e| e == 0), Some(0));
    }

    /// `bfgs-fd` is the paper's method: it halves, and asking it to bracket is an error
    /// that names the field; the adjoint solvers bracket by default.
    #[test]
    fn only_the_adjoint_solvers_bracket() {
        let mut on = crate::solvers::Settings::new();
        on.insert("bracket".into(), true.into());
        let e = super::QuasiNewton::bfgs_fd(&on).unwrap_err().to_string();
        assert!(e.contains("solver.bfgs-fd.bracket"), "{e}");
        let mut off = crate::solvers::Settings::new();
        off.insert("bracket".into(), false.into());
        assert!(!super::QuasiNewton::bfgs_fd(&off).unwrap().settings.bracket);
        assert!(!super::QuasiNewton::bfgs_fd(&Default::default()).unwrap().settings.bracket);
        assert!(super::QuasiNewton::lbfgs_adjoint(&Default::default()).unwrap().settings.bracket);
        assert!(super::QuasiNewton::bfgs_adjoint(&Default::default()).unwrap().settings.bracket);
    }

    #[test]
    fn dot_matches_the_plain_sum() {
        for n in [0usize, 1, 3, 4, 7, 100, 101] {
            let a: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin()).collect();
            let b: Vec<f64> = (0..n).map(|k| 1.0 + (k as f64 * 0.11).cos()).collect();
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!((dot(&a, &b) - plain).abs() <= 1e-12 * (1.0 + plain.abs()), "n = {n}");
        }
        // Unequal lengths: the common prefix.
        assert_eq!(dot(&[1.0, 2.0, 3.0], &[4.0, 5.0]), 14.0);
    }
}
