//! Baselines as solvers: `best-constant` (the best fixed speed over the horizon) and
//! `local` (a per-station feedback rule, the distributed practice the paper argues
//! against).

use std::time::Instant;

use super::budget::Meter;
use super::ConstantSpeed;
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// The best constant target speed over the horizon: a grid of `grid` speeds over
/// `[r_min, r_max]`, then golden-section refinement around the best grid point. Each
/// candidate ramps to its speed as fast as the rate limits allow.
#[derive(Clone, Debug)]
pub struct BestConstant {
    /// Grid points (at least 2).
    pub grid: usize,
    /// Golden-section iterations after the grid.
    pub refine: usize,
}

/// Most grid points of `best-constant` (each one rollout).
pub const MAX_GRID: usize = 100_000;
/// Most golden-section steps of `best-constant` (100 shrink the bracket by 1e-21).
pub const MAX_REFINE: usize = 1000;

impl BestConstant {
    /// From settings: `grid` (default 17, in `[2, MAX_GRID]`), `refine` (default 20, at
    /// most `MAX_REFINE`).
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        #[derive(serde::Deserialize)]
        #[serde(deny_unknown_fields)]
        struct S {
            #[serde(default = "g")]
            grid: usize,
            #[serde(default = "rf")]
            refine: usize,
        }
        fn g() -> usize {
            17
        }
        fn rf() -> usize {
            20
        }
        let s: S = super::parse_settings("best-constant", settings)?;
        super::check::count("best-constant", "grid", s.grid, 2, MAX_GRID)?;
        super::check::count("best-constant", "refine", s.refine, 0, MAX_REFINE)?;
        Ok(BestConstant { grid: s.grid, refine: s.refine })
    }
}

/// Maximises `value(r)` over `[lo, hi]` by a grid of `grid` points (at least 2) and
/// `refine` golden-section steps in the bracket of the best point; returns `(r, value,
/// evaluations)`.
pub fn maximise_1d(lo: f64, hi: f64, grid: usize, refine: usize, value: impl FnMut(f64) -> f64) -> (f64, f64, usize) {
    let m = maximise_1d_within(lo, hi, grid, refine, value, || false);
    (m.r, m.value, m.evaluations)
}

/// The outcome of [`maximise_1d_within`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Maximum {
    /// The best point evaluated (`lo` when none was).
    pub r: f64,
    /// Its value (`-inf` when no point was evaluated).
    pub value: f64,
    /// Evaluations of the function.
    pub evaluations: usize,
    /// Whether the whole grid and refinement ran (`stop` never said yes).
    pub complete: bool,
}

/// [`maximise_1d`], asking `stop` before every evaluation after the first grid point and
/// ending with the best point so far when it says yes (the deadline of a solve).
pub fn maximise_1d_within(
    lo: f64,
    hi: f64,
    grid: usize,
    refine: usize,
    mut value: impl FnMut(f64) -> f64,
    mut stop: impl FnMut() -> bool,
) -> Maximum {
    if hi <= lo {
        return Maximum { r: lo, value: value(lo), evaluations: 1, complete: true };
    }
    let grid = grid.max(2);
    let h = (hi - lo) / (grid - 1) as f64;
    let (mut best_r, mut best_v) = (lo, f64::NEG_INFINITY);
    let mut evals = 0;
    let partial = |r, value, evaluations| Maximum { r, value, evaluations, complete: false };
    for k in 0..grid {
        if k > 0 && stop() {
            return partial(best_r, best_v, evals);
        }
        let r = lo + h * k as f64;
        let v = value(r);
        evals += 1;
        if v > best_v {
            best_v = v;
            best_r = r;
        }
    }
    let (mut a, mut b) = ((best_r - h).max(lo), (best_r + h).min(hi));
    let phi = 0.5 * (5f64.sqrt() - 1.0);
    let (mut c, mut d) = (b - phi * (b - a), a + phi * (b - a));
    if stop() {
        return partial(best_r, best_v, evals);
    }
    let (mut vc, mut vd) = (value(c), value(d));
    evals += 2;
    for _ in 0..refine {
        if stop() {
            break;
        }
        if vc > vd {
            b = d;
            d = c;
            vd = vc;
            c = b - phi * (b - a);
            vc = value(c);
        } else {
            a = c;
            c = d;
            vc = vd;
            d = a + phi * (b - a);
            vd = value(d);
        }
        evals += 1;
    }
    for (r, v) in [(c, vc), (d, vd)] {
        if v > best_v {
            best_v = v;
            best_r = r;
        }
    }
    Maximum { r: best_r, value: best_v, evaluations: evals, complete: evals == grid + 2 + refine }
}

impl Solver for BestConstant {
    fn name(&self) -> &str {
        "best-constant"
    }

    /// The grid and refinement are the method's whole effort (`grid + refine + 2`
    /// rollouts, reported as iterations): the iteration budget does not cut them, the
    /// deadline does (checked before every rollout after the first; the best speed so far
    /// is returned with [`Status::TimeLimit`]).
    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let meter = Meter::start(budget);
        let mut ws = problem.workspace();
        let b = &problem.instance.model.belt;
        let mut plan = vec![0.0; problem.n_vars()];
        let found = super::maximise_1d_within(
            b.r_min,
            b.r_max,
            self.grid,
            self.refine,
            |r| {
                ConstantSpeed::at(r).fill(problem, &mut plan);
                problem.value(&plan, &mut ws)
            },
            || meter.out_of_time(),
        );
        let status = if found.complete { Status::Converged } else { Status::TimeLimit };
        let plan = ConstantSpeed::at(found.r).plan(problem);
        let mut rep = SolveReport::scored(problem, plan, status, t0.elapsed(), &mut ws);
        rep.evaluations = found.evaluations + 1;
        rep.iterations = found.evaluations;
        rep
    }
}

/// Per-station feedback: each station asks for the speed at which the material coming
/// into it equals its capacity, `r_s = capacity_s / density_s` with `density_s` the
/// station's current load per volume (from the estimate it is given); the belt runs at the
/// slowest request (no station overflows), within `[r_min, r_max]`, reached as fast as the
/// rate limits allow. Prices play no part: a cheap station can slow the whole belt.
#[derive(Clone, Debug, Default)]
pub struct LocalRule;

impl LocalRule {
    /// The speed the rule asks for at the problem's start state.
    pub fn target(problem: &Problem) -> f64 {
        local_target(&problem.instance.model, &problem.instance.start.x)
    }
}

/// The speed (volumes per step) the [`LocalRule`] asks for when the belt holds `x`
/// (material-major `n*m`, units).
pub fn local_target(model: &crate::model::Model, x: &[f64]) -> f64 {
    {
        let m = model.n_volumes();
        let mut target = model.belt.r_max;
        for st in &model.belt.stations {
            let load: f64 = x[st.material * m + st.first..st.material * m + st.end].iter().sum();
            let density = load / (st.end - st.first) as f64;
            if density > 0.0 {
                target = target.min(st.capacity / density);
            }
        }
        target.clamp(model.belt.r_min, model.belt.r_max)
    }
}

impl Solver for LocalRule {
    fn name(&self) -> &str {
        "local"
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], _budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        let mut ws = problem.workspace();
        let plan = ConstantSpeed::at(Self::target(problem)).plan(problem);
        SolveReport::scored(problem, plan, Status::Converged, t0.elapsed(), &mut ws)
    }
}
