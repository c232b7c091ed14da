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

mod line_search;
mod memory;
mod settings;

use std::time::Instant;

use super::budget::{Clock, Limit, Meter};
use crate::mpc::gradient::GradWorkspace;
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};
use crate::solvers::budget::StallTest;
use line_search::Search;
pub use line_search::{bracket_exponent, BRACKET_PLAIN, BRACKET_STRIDE};
use memory::{dot, Buffers};
pub use settings::{GradientKind, Memory, QnSettings, Seed, MAX_BACKTRACKS, MAX_RESTARTS, MAX_STALL_WINDOW, SEED_GRID, SEED_REFINE};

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

impl QuasiNewton {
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
        let mut f = match b.value_grad(problem, self.gradient, s.fd_step * range, c, meter) {
            Ok(f) => f,
            // The deadline passed inside the first gradient: the (projected) start stays.
            Err(f) => return (f, End::Limit(Limit::Time)),
        };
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
            let fnew = match b.value_grad(problem, self.gradient, s.fd_step * range, c, meter) {
                Ok(v) => v,
                Err(fnew) => {
                    // The deadline passed inside the gradient at the accepted trial: keep
                    // the trial (better than `u`), without its gradient.
                    std::mem::swap(&mut b.u, &mut b.un);
                    f = fnew;
                    break End::Limit(Limit::Time);
                }
            };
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

/// Most entries of the dense inverse-Hessian approximation of `bfgs-fd` and
/// `bfgs-adjoint` (`T^2` for a horizon of `T` steps): 2^27, 1 GiB, a horizon of 11,585
/// steps. A longer horizon is refused with [`Status::InvalidInput`] before any
/// allocation (the L-BFGS solvers have no such limit).
pub const MAX_DENSE_ENTRIES: usize = 1 << 27;

impl QuasiNewton {
    /// [`Solver::solve`] with the budget metered by `meter` (any [`Clock`]: tests inject
    /// one to reach the deadline at a chosen moment).
    pub fn solve_metered<C: Clock>(&mut self, problem: &Problem, start: &[f64], meter: &mut Meter<C>) -> SolveReport {
        let t0 = Instant::now();
        let t = problem.n_vars();
        if self.memory == Memory::Full && t.saturating_mul(t) > MAX_DENSE_ENTRIES {
            let mut ws = problem.workspace();
            let why = format!("a horizon of {t} steps needs a {t} x {t} BFGS matrix, beyond the limit of {MAX_DENSE_ENTRIES} entries");
            return SolveReport::scored(problem, vec![0.0; t], Status::InvalidInput(why), t0.elapsed(), &mut ws);
        }
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let mut b = self.buffers(problem);
        let mut c = Count::default();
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

    /// A deadline already past at the first read of the clock stops `bfgs-fd` inside its
    /// first finite-difference gradient: after [`memory::FD_CHECK_EVERY`] probes, not the
    /// `T` of a whole gradient (before, the whole gradient ran before the first check).
    #[test]
    fn bfgs_fd_checks_the_deadline_inside_a_gradient() {
        use crate::mpc::{Budget, Problem, Status};
        use crate::solvers::budget::Meter;
        use std::time::Duration;
        let f = crate::formulation::Formulation::load("paper-3mat").unwrap();
        let inst = crate::instance::snapshot(&f, 600, 0.3, 2, crate::formulation::Forecast::Mean).unwrap();
        let p = Problem::new(inst);
        let t = p.n_vars();
        assert!(t > 4 * super::memory::FD_CHECK_EVERY, "horizon {t}");
        let settings: crate::solvers::Settings = serde_json::from_str(r#"{"seed": "never"}"#).unwrap();
        let mut qn = super::QuasiNewton::bfgs_fd(&settings).unwrap();
        let budget = Budget { max_iterations: 200, max_time: Duration::from_millis(100) };
        let reads = std::cell::Cell::new(0usize);
        let clock = || {
            reads.set(reads.get() + 1);
            Duration::from_millis(100)
        };
        let start = vec![0.0; t];
        let rep = qn.solve_metered(&p, &start, &mut Meter::with_clock(&budget, clock));
        assert_eq!(rep.status, Status::TimeLimit);
        assert_eq!(reads.get(), 1, "the clock was read again after the deadline");
        // The value at the start, FD_CHECK_EVERY probes, and the report's own scoring.
        assert_eq!(rep.evaluations, 1 + super::memory::FD_CHECK_EVERY + 1);
        assert_eq!(rep.plan, start);
    }

    #[test]
    fn diff_dot_matches_the_plain_sum() {
        for n in [0usize, 1, 3, 4, 7, 100, 101] {
            let g: Vec<f64> = (0..n).map(|k| (k as f64 * 0.37).sin()).collect();
            let a: Vec<f64> = (0..n).map(|k| 1.0 + (k as f64 * 0.11).cos()).collect();
            let b: Vec<f64> = (0..n).map(|k| (k as f64 * 0.05).sin()).collect();
            let plain: f64 = (0..n).map(|k| g[k] * (a[k] - b[k])).sum();
            assert!((crate::mpc::gradient::diff_dot(&g, &a, &b) - plain).abs() <= 1e-12 * (1.0 + plain.abs()), "n = {n}");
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
