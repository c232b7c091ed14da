//! `scp-qp`, `scp-socp` and `scp-risk`: sequential convex programming with Clarabel
//! (DESIGN.md section 6, `formulations/CONVEX.md`).
//!
//! Each iteration linearises the transport around the current plan's true trajectory,
//! relaxes picking to linear constraints on per-volume picks, and solves one sparse
//! conic subproblem inside a trust region on the speeds: a box with a proximal term
//! (`scp-qp`) or a ball (`scp-socp`). The step is accepted by the ratio of the true
//! improvement (scored on the nonlinear model by [`Problem::value`]) to the predicted
//! one, and the region grows or shrinks accordingly. By default an `lbfgs-adjoint` solve
//! runs first and SCP starts from its plan ([`Warmup`]). The problem's operating costs
//! ([`Problem::costs`]) are in every subproblem's objective exactly: the energy of each
//! step's speed on the speed deviations' diagonal of `P`, the wear of each change on one
//! extra column per change ([`Subproblem::with_wear`]); without costs the subproblems are
//! those of before, to the bit.

pub mod lin;
pub mod risk;
pub mod sparse;
pub mod subproblem;

use std::time::Instant;

use serde::Deserialize;

use super::budget::Meter;
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};
use lin::{plan_of, Layout, Nominal};
pub use subproblem::{Form, RiskTerm, Subproblem, Trust};

/// Settings of the SCP solvers (all optional in a suite or formulation).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct ScpSettings {
    /// Initial trust radius on each speed deviation (volumes per step).
    pub radius: f64,
    /// The solve stops when the radius falls below this (volumes per step).
    pub radius_min: f64,
    /// Largest trust radius (volumes per step).
    pub radius_max: f64,
    /// Proximal weight of `scp-qp`, relative: `weight = prox * |J| / (T-1)` ($ per (volume/step)^2).
    pub prox: f64,
    /// Clarabel's gap and feasibility tolerance.
    pub tol: f64,
    /// Smallest ratio of true to predicted improvement for accepting a step.
    pub accept: f64,
    /// Stop when the predicted improvement is below `rel_tol * (1 + |J|)`.
    pub rel_tol: f64,
    /// `scp-risk` only: how many standard deviations of the value are subtracted.
    pub kappa: f64,
    /// Start each solve from the trust radius the previous solve ended with (times 4, at
    /// most `radius`): the closed-loop warm start of the region.
    pub keep_radius: bool,
    /// Extra SCP runs from constant-speed plans spread over `[r_min, r_max]`; the best plan
    /// of all runs is returned (0: only the given start).
    pub extra_starts: usize,
    /// Clarabel's interior-point iteration limit per subproblem.
    pub ipm_max_iter: u32,
    /// Stop after an accepted step that was well predicted (ratio > 0.9) and ended inside
    /// the region (shorter than half the radius).
    pub interior_stop: bool,
    /// Stop after an accepted step whose true gain was at most `gain_stop * rel_tol *
    /// (1 + |J|)` (0: off). Default 2: with the warm-up it saves solve time in closed loop
    /// at the same profit (see `formulations/CONVEX.md`).
    pub gain_stop: f64,
    /// Picks: `station` (one per station and step, nominal proportions, exact at the
    /// linearisation point) or `volume` (one per volume: the looser relaxation).
    pub picks: Picks,
    /// Delay form: also bound the cumulative displacement `e_l = sum d` by
    /// `e_factor * radius` (volumes; 0: off), where the linearised arrivals stay valid.
    pub e_factor: f64,
    /// Subproblem variables: `delay` (fast, upstream as a delay line), `condensed`
    /// (exact condensed) or `full-state` (reference).
    pub form: FormName,
    /// A shooting solve before the SCP iterations (see [`Warmup`]).
    pub warmup: Warmup,
    /// Realise each trial's speeds `r_bar + d` by the exact Euclidean projection onto the
    /// rate-limit polytope ([`crate::mpc::speed_space`]) instead of the greedy clamp of
    /// [`lin::plan_of`] (the two agree when `d` meets every constraint, as the subproblem's
    /// rows ask, up to the conic solver's tolerance). On in `scp-qp-speed`.
    pub project: bool,
}

/// What runs before the SCP iterations: their linearisation point is then the warm-up's
/// plan instead of the start (section "Warm-up" of `formulations/CONVEX.md`).
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Warmup {
    /// Nothing: SCP from the start plan.
    None,
    /// `lbfgs-adjoint` (default settings, the same budget) from the start plan, then SCP
    /// from its plan: the shooting solver does the cheap part of the ascent (a few
    /// milliseconds), the convex subproblems the rest. The default.
    #[default]
    LbfgsAdjoint,
    /// `pqn-speed` (default settings, the same budget): the speed-space quasi-Newton
    /// solver, the warm-up of `scp-qp-speed`.
    PqnSpeed,
}

/// Pick variables of the subproblem.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum Picks {
    /// One per station and step.
    Station,
    /// One per station volume and step.
    Volume,
}

/// Name of a subproblem form in settings.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FormName {
    /// [`Form::Delay`].
    Delay,
    /// [`Form::Condensed`].
    Condensed,
    /// [`Form::FullState`].
    FullState,
}

/// Most extra SCP runs ([`ScpSettings::extra_starts`]).
pub const MAX_EXTRA_STARTS: usize = 64;
/// Most interior-point iterations per subproblem ([`ScpSettings::ipm_max_iter`]).
pub const MAX_IPM_ITER: u32 = 10_000;

/// Most entries (8-byte numbers or indices) the SCP solvers allocate for one problem, as
/// estimated by [`Scp::memory_entries`]: 2^27, 1 GiB. A larger (valid) problem is refused
/// with [`Status::InvalidInput`] before any allocation; the committed hard sets' largest
/// entry needs about 9 million.
pub const MAX_SCP_ENTRIES: usize = 1 << 27;

impl ScpSettings {
    /// Checks every setting's range; errors name `solver.NAME.FIELD` (`name` is the
    /// registered name: `scp-qp`, `scp-socp`, `scp-risk`).
    pub fn validate(&self, name: &str) -> crate::Result<()> {
        use super::check;
        let s = self;
        check::finite_above(name, "radius", s.radius, 0.0)?;
        check::finite_above(name, "radius_max", s.radius_max, 0.0)?;
        if !(s.radius_min.is_finite() && s.radius_min > 0.0 && s.radius_min <= s.radius && s.radius <= s.radius_max) {
            return Err(crate::Error::invalid(format!("solver.{name}.radius_min"), "need 0 < radius_min <= radius <= radius_max"));
        }
        check::finite_at_least(name, "prox", s.prox, 0.0)?;
        check::open(name, "tol", s.tol, 0.0, 1e-2)?;
        check::closed_open(name, "accept", s.accept, 0.0, 1.0)?;
        check::finite_at_least(name, "rel_tol", s.rel_tol, 0.0)?;
        check::finite_at_least(name, "kappa", s.kappa, 0.0)?;
        check::count(name, "extra_starts", s.extra_starts, 0, MAX_EXTRA_STARTS)?;
        check::count(name, "ipm_max_iter", s.ipm_max_iter as usize, 1, MAX_IPM_ITER as usize)?;
        check::finite_at_least(name, "gain_stop", s.gain_stop, 0.0)?;
        check::finite_at_least(name, "e_factor", s.e_factor, 0.0)
    }
}

impl Default for ScpSettings {
    fn default() -> Self {
        ScpSettings {
            radius: 0.3,
            radius_min: 1e-2,
            radius_max: 2.0,
            prox: 0.1,
            tol: 1e-4,
            accept: 0.05,
            rel_tol: 1e-3,
            kappa: 1.0,
            picks: Picks::Station,
            form: FormName::Delay,
            interior_stop: true,
            gain_stop: 2.0,
            ipm_max_iter: 100,
            keep_radius: false,
            extra_starts: 0,
            e_factor: 10.0,
            warmup: Warmup::LbfgsAdjoint,
            project: false,
        }
    }
}

/// Which SCP variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    /// Box trust region with proximal term: a QP per iteration.
    Qp,
    /// Ball trust region: an SOCP per iteration.
    Socp,
    /// Ball trust region and the value minus `kappa` standard deviations (start variance).
    Risk,
}

/// Counters of the last solve, for benchmarks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ScpStats {
    /// Outer iterations (subproblems solved with the trust region).
    pub iterations: usize,
    /// Accepted steps.
    pub accepted: usize,
    /// Clarabel solves (including the reference solves at `d = 0`).
    pub conic_solves: usize,
    /// Clarabel interior-point iterations, summed.
    pub conic_iterations: usize,
    /// Time inside Clarabel (s).
    pub conic_seconds: f64,
    /// Time of the warm-up solve (s; 0 without one).
    pub warmup_seconds: f64,
    /// Total time of the solve (s).
    pub total_seconds: f64,
    /// Variables, rows and nonzeros of the subproblem.
    pub size: (usize, usize, usize),
}

/// The SCP solver (all three variants).
pub struct Scp {
    /// Variant.
    pub variant: Variant,
    /// Settings.
    pub settings: ScpSettings,
    /// Variables of the subproblem (the condensed one unless testing).
    pub form: Form,
    /// Counters of the last solve.
    pub stats: ScpStats,
    sub: Option<Subproblem>,
    last_radius: Option<f64>,
    nom: Nominal,
    trial: Nominal,
    warm: Option<Box<dyn Solver>>,
    /// The registered name (`scp-qp`, `scp-qp-speed`, `scp-socp`, `scp-risk`).
    name: &'static str,
}

impl Scp {
    /// A solver of `variant` with `settings`.
    pub fn new(variant: Variant, settings: ScpSettings) -> Self {
        let form = match settings.form {
            FormName::Delay => Form::Delay,
            FormName::Condensed => Form::Condensed,
            FormName::FullState => Form::FullState,
        };
        let warm = match settings.warmup {
            Warmup::None => None,
            Warmup::LbfgsAdjoint => {
                Some(Box::new(super::QuasiNewton::lbfgs_adjoint(&super::Settings::new()).expect("default settings are valid"))
                    as Box<dyn Solver>)
            }
            Warmup::PqnSpeed => Some(Box::new(super::Pqn::default()) as Box<dyn Solver>),
        };
        let name = match variant {
            Variant::Qp if settings.project => "scp-qp-speed",
            Variant::Qp => "scp-qp",
            Variant::Socp => "scp-socp",
            Variant::Risk => "scp-risk",
        };
        Scp {
            variant,
            settings,
            form,
            stats: ScpStats::default(),
            sub: None,
            last_radius: None,
            nom: Nominal::default(),
            trial: Nominal::default(),
            warm,
            name,
        }
    }

    /// `scp-qp-speed`: `scp-qp` with the speed-space warm-up `pqn-speed` and trials
    /// realised by the exact projection onto the rate-limit polytope (settings as
    /// `scp-qp`'s; `warmup` and `project` default to `pqn-speed` and true).
    pub fn speed_from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let mut own = super::Settings::new();
        own.insert("warmup".into(), serde_json::json!("pqn-speed"));
        own.insert("project".into(), serde_json::json!(true));
        own.extend(settings.clone());
        Self::from_settings("scp-qp-speed", Variant::Qp, &own)
    }

    /// From registry settings; `name` is the registered name.
    pub fn from_settings(name: &str, variant: Variant, settings: &super::Settings) -> crate::Result<Self> {
        let s: ScpSettings = super::parse_settings(name, settings)?;
        s.validate(name)?;
        Ok(Scp::new(variant, s))
    }

    /// Radius scale of the trust region: 1 for the box, `sqrt(T-1)` for the ball, so one
    /// `radius` setting means a comparable region for both.
    fn radius_scale(&self, t: usize) -> f64 {
        match self.variant {
            Variant::Qp => 1.0,
            _ => ((t.max(2) - 1) as f64).sqrt(),
        }
    }

    fn trust(&self, weight: f64) -> Trust {
        match self.variant {
            Variant::Qp => Trust::Box { weight },
            _ => Trust::Ball,
        }
    }
}

/// The plan `u` of the speeds nearest to `r_1..r_{T-1}` (Euclidean) inside the rate-limit
/// polytope (the exact projection of [`crate::mpc::speed_space`]), `u_{T-1} = 0`.
fn projected_plan_of(p: &Problem, r: &[f64]) -> Vec<f64> {
    let poly = crate::mpc::speed_space::SpeedPolytope::of(p);
    let t = r.len();
    let mut u = vec![0.0; t];
    if t >= 2 {
        let y: Vec<f64> = r[1..].iter().map(|x| if x.is_finite() { *x } else { p.instance.start.r }).collect();
        let mut x = vec![0.0; t - 1];
        poly.project(&y, &mut x, &mut crate::mpc::speed_space::ProjectionWorkspace::default());
        poly.changes_of(&x, &mut u[..t - 1]);
    }
    p.sanitize(&mut u);
    u
}

impl Scp {
    /// Estimated entries (8-byte numbers or indices) one solve of `p` allocates, from its
    /// layout: the nominal and trial trajectories and the column map (each `(T+1) n m`);
    /// the upstream sensitivities (`(T+1) a (T-1)` per tracked material whose window
    /// starts at volume `a`; all forms but the full-state one); the subproblem's columns
    /// and nonzeros (the condensed form's upstream rows are dense in the `T-1` speed
    /// deviations); the risk term's `(T-1)` derivatives per uncertain start entry.
    /// Saturating: a product that overflows counts as `usize::MAX`.
    pub fn memory_entries(&self, p: &Problem) -> usize {
        let lay = Layout::new(p);
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let nd = t.saturating_sub(1);
        let mul = |a: usize, b: usize| a.saturating_mul(b);
        let states = mul(mul(t + 1, n), m);
        let mut total = mul(3, states);
        let mut cols = 0usize;
        let mut dense = 0usize;
        for &i in &lay.tracked {
            let (a, b) = match self.form {
                Form::FullState => (0, m),
                Form::Condensed | Form::Delay => lay.window[i],
            };
            let a = a.min(m);
            cols = cols.saturating_add(mul(t, b.saturating_sub(a)));
            if self.form != Form::FullState {
                total = total.saturating_add(mul(mul(t + 1, a), nd));
            }
            if self.form == Form::Condensed && a > 0 {
                // Rows of the window's first `smax` volumes reach upstream: one entry per
                // earlier step each (row, column and value in the assembly).
                dense = dense.saturating_add(mul(mul(lay.smax.min(b - a.min(b)), t), nd));
            }
        }
        let picks: usize = lay.stations.iter().map(|s| s.2 - s.1).sum();
        cols = cols.saturating_add(mul(t, picks)).saturating_add(mul(2, nd));
        // Each column carries a few nonzeros (transport weights, picks): row, column and
        // value in the assembly and again in the compressed matrix.
        total = total.saturating_add(mul(mul(cols, lay.smax + 4), 6)).saturating_add(mul(dense, 6));
        if self.variant == Variant::Risk {
            let unc = p.instance.start_variance.as_ref().map_or(0, |v| v.iter().filter(|x| **x > 0.0).count());
            total = total.saturating_add(mul(mul(unc, nd), 4));
        }
        total
    }

    /// `Err(reason)` when [`Scp::memory_entries`] of `p` is above [`MAX_SCP_ENTRIES`].
    fn check_size(&self, p: &Problem) -> Result<(), String> {
        let need = self.memory_entries(p);
        if need > MAX_SCP_ENTRIES {
            let model = &p.instance.model;
            return Err(format!(
                "{} x {} x {} (materials x volumes x horizon) needs about {need} entries, beyond the limit {MAX_SCP_ENTRIES} ({} GiB)",
                model.n_materials(),
                model.n_volumes(),
                p.n_vars(),
                (MAX_SCP_ENTRIES * 8) >> 30
            ));
        }
        Ok(())
    }
}

impl Solver for Scp {
    fn name(&self) -> &str {
        self.name
    }

    /// The warm-up, the SCP run and each extra start share the deadline (each gets the
    /// time left, which also bounds every Clarabel solve); each gets the whole iteration
    /// budget.
    /// A problem beyond [`MAX_SCP_ENTRIES`] gets the (sanitised) start plan with
    /// [`Status::InvalidInput`], before any allocation or warm-up.
    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        if let Some(refused) = SolveReport::wrong_start(problem, start, t0.elapsed()) {
            return refused;
        }
        if let Err(why) = self.check_size(problem) {
            let mut plan = start.to_vec();
            problem.sanitize(&mut plan);
            let mut ws = problem.workspace();
            return SolveReport::scored(problem, plan, Status::InvalidInput(why), t0.elapsed(), &mut ws);
        }
        let meter = Meter::start(budget);
        let mut best = match self.warm.as_mut() {
            Some(qn) => {
                let w = qn.solve(problem, start, &meter.remaining(budget.max_iterations));
                let left = meter.remaining(budget.max_iterations);
                let warmup_seconds = t0.elapsed().as_secs_f64();
                let mut rep = self.solve_from(problem, &w.plan, &left);
                self.stats.warmup_seconds = warmup_seconds;
                rep.iterations += w.iterations;
                rep.evaluations += w.evaluations;
                rep.gradient_evaluations += w.gradient_evaluations;
                rep.wall_time = t0.elapsed();
                rep
            }
            None => self.solve_from(problem, start, budget),
        };
        let k = self.settings.extra_starts;
        if k > 0 {
            // Globalisation: also start from constant-speed plans spread over the speed range.
            let b = &problem.instance.model.belt;
            let (mut iters, mut evals) = (best.iterations, best.evaluations);
            for s in 0..k {
                if meter.out_of_time() {
                    if best.status.is_ok() {
                        best.status = Status::TimeLimit;
                    }
                    break;
                }
                let target = b.r_min + (b.r_max - b.r_min) * (s as f64 + 0.5) / k as f64;
                let plan = super::ConstantSpeed::at(target).plan(problem);
                let rep = self.solve_from(problem, &plan, &meter.remaining(budget.max_iterations));
                iters += rep.iterations;
                evals += rep.evaluations;
                if rep.value > best.value {
                    best = rep;
                }
            }
            best.iterations = iters;
            best.evaluations = evals;
            best.wall_time = t0.elapsed();
        }
        best
    }
}

impl Scp {
    /// One SCP run from the plan `start`. The deadline is checked before every
    /// subproblem (also the retries at a smaller radius) and passed to Clarabel as its
    /// time limit; a subproblem that fails once time is up ends the run with
    /// [`Status::TimeLimit`] and the best plan so far.
    fn solve_from(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        let mut meter = Meter::start(budget);
        let mut ws = problem.workspace();
        let t = problem.n_vars();
        let mut plan = start.to_vec();
        if plan.len() != t {
            plan = vec![0.0; t];
        }
        problem.sanitize(&mut plan);
        self.stats = ScpStats::default();
        if t < 2 {
            let mut rep = SolveReport::scored(problem, plan, Status::Converged, t0.elapsed(), &mut ws);
            rep.iterations = 0;
            return rep;
        }
        let lay = Layout::new(problem);
        let risk = self.variant == Variant::Risk && problem.instance.start_variance.is_some();
        let risk_rows = if risk { risk::rows(problem) } else { 0 };
        let st = self.settings.clone();
        let r0 = problem.speeds(&plan);
        self.nom.compute(problem, &lay, &r0, &mut ws);
        let weight = st.prox * self.nom.value.abs().max(1e-9) / (t - 1) as f64;
        let wear = problem.costs().is_some_and(|c| c.wear != 0.0);
        let rebuild = match &self.sub {
            Some(s) => {
                s.layout != lay
                    || s.form != self.form
                    || matches!(s.trust, Trust::Box { .. }) != matches!(self.trust(weight), Trust::Box { .. })
                    || s.risk_rows() != risk_rows
                    || s.station_picks() != (st.picks == Picks::Station)
                    || (s.e_factor > 0.0) != (st.e_factor > 0.0)
                    || s.has_wear() != wear
            }
            None => true,
        };
        if rebuild {
            let sub = Subproblem::new(lay.clone(), self.form, self.trust(weight), risk_rows, st.tol, st.picks == Picks::Station);
            self.sub = Some(if wear { sub.with_wear() } else { sub });
        }
        let mut sub = self.sub.take().expect("built above");
        // In the region's own units (the ball's radius is scaled by sqrt(T-1)).
        sub.e_factor = st.e_factor / self.radius_scale(t);
        sub.ipm_max_iter = st.ipm_max_iter;
        sub.trust = self.trust(weight);
        let mut evaluations = 1;
        let kappa = if risk { st.kappa } else { 0.0 };
        let mut cur_obj = self.nom.value - if risk { kappa * risk::std_of(problem, &self.nom.r, &mut ws) } else { 0.0 };
        let scale = self.radius_scale(t);
        // In a closed loop the next solve starts from the region the last one ended with
        // (times 4, at most the initial radius).
        let mut radius = match (st.keep_radius, self.last_radius) {
            (true, Some(r)) => (4.0 * r).clamp(st.radius_min * scale * 2.0, st.radius * scale),
            _ => st.radius * scale,
        };
        let mut best_value = self.nom.value;
        let status;
        let mut model0: Option<f64> = None;
        let mut risk_term = RiskTerm::default();
        loop {
            if let Err(limit) = meter.next_iteration() {
                status = limit.into();
                break;
            }
            if model0.is_none() {
                if risk {
                    risk_term = risk::term(problem, &self.nom, st.kappa, &mut ws);
                    evaluations += 2 * t;
                }
                sub.assemble(problem, &self.nom, radius, risk.then_some(&risk_term));
                self.stats.size = (sub.n_vars(), sub.n_rows(), sub.nnz());
                if st.picks == Picks::Station {
                    // With station picks the model is exact at d = 0 (up to picking less
                    // than the rule would, never better), so its value there is J.
                    model0 = Some(cur_obj);
                    sub.set_radius(radius);
                } else {
                    // Reference: the model's value at d = 0 (a tiny region).
                    sub.set_radius(1e-7);
                    let r = sub.solve(meter.time_left().as_secs_f64());
                    self.stats.conic_solves += 1;
                    self.stats.conic_iterations += r.conic.iterations as usize;
                    self.stats.conic_seconds += r.conic.seconds;
                    model0 = Some(if r.value.is_finite() { r.value } else { cur_obj });
                    sub.set_radius(radius);
                    if meter.out_of_time() {
                        status = Status::TimeLimit;
                        break;
                    }
                }
            } else {
                sub.set_radius(radius);
            }
            let r = sub.solve(meter.time_left().as_secs_f64());
            self.stats.conic_solves += 1;
            self.stats.conic_iterations += r.conic.iterations as usize;
            self.stats.conic_seconds += r.conic.seconds;
            if !r.value.is_finite() {
                if meter.out_of_time() {
                    // Clarabel was most likely cut by its time limit.
                    status = Status::TimeLimit;
                    break;
                }
                // Retry in a smaller region (the next iteration, after the budget check).
                radius *= 0.25;
                if radius < st.radius_min * scale {
                    let why = format!("clarabel: {:?} at every trust radius; best plan so far returned", r.conic.status);
                    status = Status::NumericalFailure(why);
                    break;
                }
                continue;
            }
            let pred = r.value - model0.unwrap_or(cur_obj);
            if pred <= st.rel_tol * (1.0 + cur_obj.abs()) {
                status = Status::Converged;
                break;
            }
            // Trial speeds: r_bar + d, realised through the clamped plan.
            let mut rt = self.nom.r.clone();
            rt[1..].iter_mut().zip(&r.d).for_each(|(a, d)| *a += d);
            let trial_plan = if self.settings.project { projected_plan_of(problem, &rt) } else { plan_of(problem, &rt) };
            let rt = problem.speeds(&trial_plan);
            self.trial.compute(problem, &lay, &rt, &mut ws);
            evaluations += 1;
            let trial_obj = self.trial.value - if risk { kappa * risk::std_of(problem, &self.trial.r, &mut ws) } else { 0.0 };
            let actual = trial_obj - cur_obj;
            let ratio = actual / pred;
            // Step length in the region's own norm.
            let mut step = match self.variant {
                Variant::Qp => r.d.iter().fold(0.0f64, |a, v| a.max(v.abs())),
                _ => r.d.iter().map(|v| v * v).sum::<f64>().sqrt(),
            };
            if sub.e_factor > 0.0 && self.form == Form::Delay {
                // The displacement bound counts too: the step in units of the d radius.
                let mut e = 0.0f64;
                for v in &r.d {
                    e += v;
                    step = step.max(e.abs() / sub.e_factor);
                }
            }
            if actual > 0.0 && ratio >= st.accept {
                std::mem::swap(&mut self.nom, &mut self.trial);
                plan = trial_plan;
                best_value = self.nom.value;
                cur_obj = trial_obj;
                self.stats.accepted += 1;
                model0 = None;
                if st.gain_stop > 0.0 && actual <= st.gain_stop * st.rel_tol * (1.0 + cur_obj.abs()) {
                    // The step was accepted but gained little: another linearisation
                    // would most likely gain as little (the `gain_stop` setting).
                    status = Status::Converged;
                    break;
                }
                if ratio > 0.9 && step < 0.5 * radius && st.interior_stop {
                    // The model's optimum is inside the region and the model was right:
                    // a new linearisation would predict (almost) nothing more.
                    status = Status::Converged;
                    break;
                }
                if ratio > 0.75 && step > 0.8 * radius {
                    radius = (2.0 * radius).min(st.radius_max * scale);
                } else if ratio < 0.25 {
                    radius *= 0.5;
                }
            } else {
                radius = 0.5 * radius.min(step.max(st.radius_min * scale));
            }
            if radius < st.radius_min * scale {
                status = Status::Converged;
                break;
            }
        }
        let iterations = meter.iterations();
        self.last_radius = Some(radius);
        self.sub = Some(sub);
        let mut rep = SolveReport::scored(problem, plan, status, t0.elapsed(), &mut ws);
        debug_assert!((rep.value - best_value).abs() <= 1e-9 * (1.0 + best_value.abs()));
        rep.iterations = iterations;
        rep.evaluations = evaluations + 1;
        self.stats.iterations = iterations;
        self.stats.total_seconds = t0.elapsed().as_secs_f64();
        rep
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formulation::{Forecast, Formulation};
    use crate::instance::snapshot;

    fn paper_problem() -> Problem {
        let f = Formulation::load("paper-3mat").unwrap();
        Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap())
    }

    /// Inside the polytope the projection and the greedy clamp give the same plan; outside,
    /// the projection's speeds are feasible and no farther from the asked speeds than the
    /// clamp's (the clamp's are feasible too, so the nearest point is at least as near).
    #[test]
    fn projected_realisation_agrees_inside_and_is_nearer_outside() {
        let p = paper_problem();
        let t = p.n_vars();
        let b = &p.instance.model.belt;
        let r0 = p.instance.start.r;
        let inside: Vec<f64> = (0..t).map(|l| r0 + 0.5 * b.u_max * (l as f64 * 0.3).sin()).map(|x| x.clamp(b.r_min, b.r_max)).collect();
        let mut ok = inside.clone();
        ok[0] = r0;
        // Keep every change within the limits (the sine's steps are at most half of u_max).
        let (a, c) = (projected_plan_of(&p, &ok), plan_of(&p, &ok));
        for (x, y) in a.iter().zip(&c) {
            assert!((x - y).abs() <= 1e-12, "{x} vs {y}");
        }
        let wild: Vec<f64> = (0..t).map(|l| if l % 7 < 3 { 9.0 } else { -3.0 }).collect();
        let (a, c) = (projected_plan_of(&p, &wild), plan_of(&p, &wild));
        p.instance.check_plan(&a).unwrap();
        let dist = |u: &[f64]| {
            let r = p.speeds(u);
            r[1..t].iter().zip(&wild[1..]).map(|(x, y)| (x - y) * (x - y)).sum::<f64>()
        };
        assert!(dist(&a) <= dist(&c) + 1e-9, "{} > {}", dist(&a), dist(&c));
    }

    #[test]
    fn the_speed_variant_is_named_and_improves_on_its_start() {
        let p = paper_problem();
        let hold = vec![0.0; p.n_vars()];
        let mut s = Scp::speed_from_settings(&crate::solvers::Settings::new()).unwrap();
        assert_eq!(s.name(), "scp-qp-speed");
        assert!(s.settings.project && s.settings.warmup == Warmup::PqnSpeed);
        let rep = s.solve(&p, &hold, &Budget { max_iterations: 50, max_time: std::time::Duration::from_secs(60) });
        p.instance.check_plan(&rep.plan).unwrap();
        assert!(rep.value >= p.value(&hold, &mut p.workspace()));
        assert_eq!(rep.value, p.value(&rep.plan, &mut p.workspace()));
    }
}
