//! `global`: a globalisation layer around any registered solver (the *inner* solver), with
//! a wall-time budget: multistart, then iterated local search (ILS), anytime.
//!
//! 1. **Starts.** The inner solver runs from the given start, from `constant_starts`
//!    constant-speed plans (each ramps as fast as the rate limits allow to a speed evenly
//!    spaced over `[r_min, r_max]`, both ends included) and from `ramp_starts` ramps (the
//!    speed moves linearly from the current one to a speed evenly spaced over
//!    `[r_min, r_max]`, reached at the horizon's end), best start first by the start's own
//!    value (one rollout each), so a short budget is spent on the most promising; then, with
//!    `relaxation_start`, from the plan of the convex relaxation (`relaxation`, slow: off by
//!    default). The best plan is the incumbent. With `race_iterations = k > 0` the starts
//!    race instead: each runs for at most `k` iterations, and only the best of them goes on,
//!    from where it stopped, with the rest of the iteration budget (a start that finished
//!    within `k` is not resumed). Cheaper than solving every start to the end when the
//!    basins are told apart early.
//! 2. **Iterated local search.** Each of `rounds` rounds perturbs the incumbent's speeds
//!    `r_1..r_{T-1}` by a raised-cosine bump over a random window (start uniform over the
//!    horizon, length uniform in `[T/10, T/2]`), of random sign and amplitude
//!    `perturbation * (r_max - r_min) * a`, `a` log-uniform in `[1/2, 2]`; projects the
//!    result onto the rate-limit polytope ([`crate::mpc::speed_space`]), solves from it with
//!    the inner solver, and keeps the result when it is better than the incumbent.
//! 3. **Anytime.** Every inner solve gets the time left (and `max_iterations` of the budget
//!    for its own iterations); when the deadline passes, the incumbent is returned with
//!    [`Status::TimeLimit`]. The deadline is the budget's `max_time`, or `time_ms` when
//!    that is shorter. After all rounds the status is [`Status::IterationLimit`] (the
//!    search's own budget of rounds; ILS has no convergence test).
//!
//! Deterministic for a `seed` (a ChaCha8 stream of [`crate::rng`]) as long as the deadline
//! does not cut the search. The reported iterations, evaluations and gradient evaluations
//! are the sums over every inner solve. Working memory of the perturbation is allocated
//! once per solve.

use serde::Deserialize;

use super::budget::Meter;
use super::{ConstantSpeed, Settings};
use crate::error::{Error, Result};
use crate::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};
use crate::rng::Stream;

/// Largest `rounds`, `constant_starts` and `ramp_starts` accepted.
pub const MAX_ROUNDS: usize = 1_000_000;

/// Settings of [`Global`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct GlobalSettings {
    /// The inner solver (a registered name other than `global`); default `pqn-speed`, which
    /// within 20 ms reached 99.5 % of the best-known value on more hard instances than
    /// `spg-speed` (and far more than `lbfgs-adjoint`) inside the same search, and 99.9 %
    /// on all within 1 s, as `spg-speed` does (`benchmarks/hard-sets.toml`).
    pub inner: String,
    /// Its settings.
    pub inner_settings: Settings,
    /// Constant-speed starts (ramp fast to a speed, hold it).
    pub constant_starts: usize,
    /// Linear-ramp starts (reach a speed at the horizon's end).
    pub ramp_starts: usize,
    /// Also start from the convex relaxation's plan (seconds per solve at paper scale).
    pub relaxation_start: bool,
    /// Iterations each start runs before only the best goes on (0: every start is solved
    /// to the end).
    pub race_iterations: usize,
    /// Rounds of iterated local search after the starts.
    pub rounds: usize,
    /// Amplitude of a perturbation, as a fraction of the speed range `r_max - r_min`.
    pub perturbation: f64,
    /// Wall-time budget of the whole search (ms); the solve's budget when shorter.
    pub time_ms: Option<f64>,
    /// Seed of the perturbations.
    pub seed: u64,
}

impl Default for GlobalSettings {
    fn default() -> Self {
        GlobalSettings {
            inner: "pqn-speed".into(),
            inner_settings: Settings::new(),
            constant_starts: 5,
            ramp_starts: 2,
            relaxation_start: false,
            race_iterations: 0,
            rounds: 30,
            perturbation: 0.15,
            time_ms: None,
            seed: 1,
        }
    }
}

impl GlobalSettings {
    /// Checks every field; errors name `solver.global.FIELD`.
    pub fn validate(&self) -> Result<()> {
        let bad = |f: &str, why: String| Err(Error::invalid(format!("solver.global.{f}"), why));
        if self.inner == "global" {
            return bad("inner", "`global` cannot be its own inner solver".into());
        }
        for (f, v) in [
            ("constant_starts", self.constant_starts),
            ("ramp_starts", self.ramp_starts),
            ("rounds", self.rounds),
            ("race_iterations", self.race_iterations),
        ] {
            super::check::count("global", f, v, 0, MAX_ROUNDS)?;
        }
        if !(self.perturbation.is_finite() && self.perturbation > 0.0 && self.perturbation <= 1.0) {
            return bad("perturbation", format!("{} must be in (0, 1] (a fraction of the speed range)", self.perturbation));
        }
        if let Some(t) = self.time_ms {
            if !(0.0..=1e9).contains(&t) {
                return bad("time_ms", format!("{t} must be a number of milliseconds in [0, 1e9]"));
            }
        }
        Ok(())
    }
}

/// The global layer: multistart and iterated local search around an inner solver.
pub struct Global {
    /// Its settings.
    pub settings: GlobalSettings,
    inner: Box<dyn Solver>,
    relaxation: Option<Box<dyn Solver>>,
}

impl Global {
    /// From settings (fields of [`GlobalSettings`]), range-checked; the inner solver is
    /// built here, so its name and settings are checked too (errors name
    /// `solver.global.inner` or `solver.global.inner_settings`).
    pub fn from_settings(settings: &Settings) -> Result<Self> {
        let s: GlobalSettings = super::parse_settings("global", settings)?;
        s.validate()?;
        let inner = super::build(&s.inner, &s.inner_settings).map_err(|e| match e {
            Error::Invalid { field, reason } if field == "solver" => Error::invalid("solver.global.inner", reason),
            other => other.in_field(|f| format!("solver.global.inner_settings ({f})")),
        })?;
        let relaxation = if s.relaxation_start { Some(super::by_name("relaxation")?) } else { None };
        Ok(Global { settings: s, inner, relaxation })
    }
}

/// The plan that moves the speed linearly from `r0` to `target`, reached at step `T - 1`
/// (each change within the rate limits; the last change, which reaches no step, 0), written
/// to `plan`.
pub fn ramp_plan(problem: &Problem, target: f64, plan: &mut [f64]) {
    let b = &problem.instance.model.belt;
    let t = plan.len();
    let r0 = problem.instance.start.r;
    let mut r = r0;
    for (k, du) in plan.iter_mut().enumerate() {
        let want = r0 + (target - r0) * (k + 1) as f64 / (t.max(2) - 1) as f64;
        *du = (want.clamp(b.r_min, b.r_max) - r).clamp(b.u_min, b.u_max);
        r = b.next_speed(r, *du);
    }
    if let Some(last) = plan.last_mut() {
        *last = 0.0;
    }
}

/// Memory of the perturbation step (speeds `r_1..r_{T-1}`), allocated once per solve.
struct Perturb {
    poly: SpeedPolytope,
    r: Vec<f64>,
    y: Vec<f64>,
    proj: ProjectionWorkspace,
    plan: Vec<f64>,
}

impl Perturb {
    fn new(problem: &Problem) -> Self {
        let n = problem.n_vars().saturating_sub(1);
        Perturb {
            poly: SpeedPolytope::of(problem),
            r: vec![0.0; n],
            y: vec![0.0; n],
            proj: ProjectionWorkspace::default(),
            plan: vec![0.0; problem.n_vars()],
        }
    }

    /// `self.plan` becomes `incumbent` with its speeds bumped (see the module doc) and
    /// projected onto the polytope.
    fn apply(&mut self, incumbent: &[f64], size: f64, rng: &mut Stream) {
        let n = self.r.len();
        self.plan.fill(0.0);
        if n == 0 {
            return;
        }
        self.poly.speeds_of(&incumbent[..n], &mut self.r);
        let len = ((n as f64 / 10.0) + rng.uniform() * (n as f64 * 0.4)).max(1.0);
        let first = rng.uniform() * n as f64 - 0.5 * len;
        let sign = if rng.bernoulli(0.5) { 1.0 } else { -1.0 };
        let amp = sign * size * (self.poly.r_max - self.poly.r_min) * 2f64.powf(2.0 * rng.uniform() - 1.0);
        for (k, (y, r)) in self.y.iter_mut().zip(&self.r).enumerate() {
            let s = (k as f64 - first) / len;
            let w = if (0.0..=1.0).contains(&s) { 0.5 - 0.5 * (std::f64::consts::TAU * s).cos() } else { 0.0 };
            *y = r + amp * w;
        }
        self.poly.project(&self.y, &mut self.r, &mut self.proj);
        self.poly.changes_of(&self.r, &mut self.plan[..n]);
    }
}

/// Running totals of the inner solves and the incumbent.
struct Search {
    best: SolveReport,
    iterations: usize,
    evaluations: usize,
    gradients: usize,
}

impl Search {
    fn absorb(&mut self, rep: SolveReport) -> bool {
        self.iterations += rep.iterations;
        self.evaluations += rep.evaluations;
        self.gradients += rep.gradient_evaluations;
        let better = rep.value.is_finite() && (rep.value > self.best.value || !self.best.value.is_finite());
        if better {
            self.best = rep;
        }
        better
    }
}

impl Solver for Global {
    fn name(&self) -> &str {
        "global"
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let st = self.settings.clone();
        let mut budget = *budget;
        if let Some(ms) = st.time_ms {
            budget.max_time = budget.max_time.min(std::time::Duration::from_secs_f64(ms / 1e3));
        }
        let meter = Meter::start(&budget);
        let t = problem.n_vars();
        if let Some(refused) = SolveReport::wrong_start(problem, start, meter.elapsed()) {
            return refused;
        }
        let iters = budget.max_iterations;
        let mut ws = problem.workspace();
        let first = SolveReport::scored(problem, start.to_vec(), Status::TimeLimit, meter.elapsed(), &mut ws);
        let mut search = Search { best: first, iterations: 0, evaluations: 1, gradients: 0 };
        let mut timed_out = false;
        // The start plans: the given one, constant speeds, ramps; solved best first (by
        // their own value, one rollout each), so a short budget goes to the most promising.
        let b = &problem.instance.model.belt;
        let spaced = |j: usize, k: usize| b.r_min + (b.r_max - b.r_min) * if k > 1 { j as f64 / (k - 1) as f64 } else { 0.5 };
        let mut starts: Vec<(f64, Vec<f64>)> = Vec::with_capacity(1 + st.constant_starts + st.ramp_starts);
        starts.push((search.best.value, search.best.plan.clone()));
        for j in 0..st.constant_starts {
            starts.push((0.0, ConstantSpeed::at(spaced(j, st.constant_starts)).plan(problem)));
        }
        for j in 0..st.ramp_starts {
            let mut plan = vec![0.0; t];
            ramp_plan(problem, spaced(j, st.ramp_starts), &mut plan);
            starts.push((0.0, plan));
        }
        for (v, plan) in starts.iter_mut().skip(1) {
            *v = problem.value(plan, &mut ws);
            search.evaluations += 1;
        }
        // Stable: among equal values the earlier (the given start first) stays first.
        starts.sort_by(|a, b| b.0.total_cmp(&a.0));
        let race = st.race_iterations > 0 && starts.len() > 1 && st.race_iterations < iters;
        let per_start = if race { st.race_iterations } else { iters };
        // The leader of a race: the best start's report after its first `per_start` iterations.
        let mut leader: Option<SolveReport> = None;
        for (j, (_, plan)) in starts.iter().enumerate() {
            if j > 0 && meter.out_of_time() {
                timed_out = true;
                break;
            }
            let rep = self.inner.solve(problem, plan, &meter.remaining(per_start));
            if race && rep.value.is_finite() && leader.as_ref().is_none_or(|l| rep.value > l.value) {
                leader = Some(rep.clone());
            }
            search.absorb(rep);
        }
        if let Some(lead) = leader.filter(|l| l.status == Status::IterationLimit && !timed_out && !meter.out_of_time()) {
            let rep = self.inner.solve(problem, &lead.plan, &meter.remaining(iters - per_start));
            search.absorb(rep);
        }
        // The relaxation's plan, last (slow).
        if let Some(relax) = self.relaxation.as_mut().filter(|_| !timed_out && !meter.out_of_time()) {
            let rep = relax.solve(problem, start, &meter.remaining(iters));
            let plan = rep.plan.clone();
            search.absorb(rep);
            if !meter.out_of_time() {
                let rep = self.inner.solve(problem, &plan, &meter.remaining(iters));
                search.absorb(rep);
            }
        }
        // Iterated local search around the incumbent.
        let mut rng = Stream::new(st.seed, "global-ils");
        let mut perturb = Perturb::new(problem);
        for _ in 0..st.rounds {
            if timed_out || meter.out_of_time() {
                timed_out = true;
                break;
            }
            perturb.apply(&search.best.plan, st.perturbation, &mut rng);
            let rep = self.inner.solve(problem, &perturb.plan, &meter.remaining(iters));
            search.absorb(rep);
        }
        timed_out |= meter.out_of_time();
        let mut best = search.best;
        best.status = if timed_out { Status::TimeLimit } else { Status::IterationLimit };
        best.iterations = search.iterations;
        best.evaluations = search.evaluations;
        best.gradient_evaluations = search.gradients;
        best.bound = None;
        best.wall_time = meter.elapsed();
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn settings_out_of_range_are_named() {
        for (field, value) in [
            ("perturbation", serde_json::json!(0.0)),
            ("perturbation", serde_json::json!(1.5)),
            ("time_ms", serde_json::json!(-1.0)),
            ("rounds", serde_json::json!(2_000_000)),
            ("inner", serde_json::json!("global")),
            ("inner", serde_json::json!("nope")),
            ("bogus", serde_json::json!(1)),
        ] {
            let mut s = Settings::new();
            s.insert(field.into(), value);
            let e = Global::from_settings(&s).err().expect("rejected").to_string();
            assert!(e.contains("solver.global") && e.contains(field), "{field}: {e}");
        }
        let mut s = Settings::new();
        s.insert("inner_settings".into(), serde_json::json!({"memory": 0}));
        let e = Global::from_settings(&s).err().expect("rejected").to_string();
        assert!(e.contains("solver.global.inner_settings") && e.contains("memory"), "{e}");
    }
}
