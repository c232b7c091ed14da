//! Sequential convex programming on the joint network problem (`formulations/CONVEX.md`,
//! section "SCP on a network"): the single belt's `scp-qp` on every belt at once, the
//! belts coupled by the transfer flows.
//!
//! Each iteration linearises every belt's transport around the nominal network trajectory
//! of the current plan ([`NetNominal`]), relaxes picking to linear constraints on each
//! station's pick (split over its volumes by the linearised proportional rule, exact at
//! the nominal point), and couples the belts by one equality per belt, step and targeted
//! material: the infeed is the external feed, plus what was in transit at the start, plus
//! each in-edge's fraction of its source's (linearised) discharge or picked stream `delay`
//! steps earlier. The decision variables are every belt's speed deviations `d_{b,l} =
//! r_{b,l} - r_bar_{b,l}` (`l = 1..T-1`). The subproblem ([`NetSubproblem`]) has two exact
//! forms ([`NetForm`], setting `form`) with the same optimum: the condensed form (the default),
//! which per belt and material carries only the contents of its stations' window and the
//! infeed (upstream of the window by forward sensitivities in the belt's speed deviations
//! and infeed, downstream by forward sensitivities of the discharge when it feeds another
//! belt and by an adjoint when it does not), and the full-state form, which carries the
//! content of every volume of every targeted material (the reference); and the delay form,
//! the condensed one with earlier speed deviations through the cumulative displacement
//! (sparser, approximate, not faster on the benchmarks). The operating
//! costs are in the objective exactly (energy convex quadratic in the speed, wear
//! quadratic in the speed changes). Trust region and acceptance are those of `scp-qp`: a box `|d| <= radius` with
//! the proximal term `prox |J| / (B (T-1)) / 2 |d|^2`, the trial speeds `r_bar + d`
//! projected per belt onto its rate-limit polytope and scored by [`net_rollout`], accepted
//! when the ratio of the true to the predicted gain is at least `accept`.
//!
//! Usage: [`NetScpSolver::new`] with [`NetScpSettings`], then [`NetScpSolver::solve`] from
//! a plan (speed changes, belt-major `B*T`) within a [`Budget`]. By default the network's
//! projected L-BFGS ([`NetSolver`]) runs first with the same budget and SCP starts from its
//! plan; the best plan found is returned, within the speed and rate limits, scored by
//! [`net_rollout`].

mod nominal;
mod sub;

pub use nominal::NetNominal;
pub use sub::{NetForm, NetSubResult, NetSubproblem, E_FACTOR};

use super::model::{net_rollout, NetWorkspace};
use super::solver::{NetProblem, NetSolveReport, NetSolver};
use crate::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use crate::mpc::{Budget, Status};
use crate::solvers::budget::Meter;

/// Settings of [`NetScpSolver`] (the meaning of `scp-qp`'s settings of the same names).
#[derive(Clone, Debug, PartialEq)]
pub struct NetScpSettings {
    /// Initial trust radius on each speed deviation (volumes per step).
    pub radius: f64,
    /// The solve stops when the radius falls below this (volumes per step).
    pub radius_min: f64,
    /// Largest trust radius (volumes per step).
    pub radius_max: f64,
    /// Proximal weight, relative: `weight = prox |J| / (B (T-1))` ($ per (volume/step)^2).
    pub prox: f64,
    /// Clarabel's gap and feasibility tolerance.
    pub tol: f64,
    /// Smallest ratio of true to predicted gain for accepting a step.
    pub accept: f64,
    /// Stop when the predicted gain is below `rel_tol (1 + |J|)`.
    pub rel_tol: f64,
    /// Stop after an accepted step whose true gain was at most `gain_stop rel_tol (1 + |J|)`
    /// (0: off).
    pub gain_stop: f64,
    /// Stop after an accepted step that was well predicted (ratio > 0.9) and ended inside
    /// the region (shorter than half the radius).
    pub interior_stop: bool,
    /// Clarabel's interior-point iteration limit per subproblem.
    pub ipm_max_iter: u32,
    /// Run the network L-BFGS solver ([`NetSolver`]) first and start from its plan.
    pub warmup: bool,
    /// The subproblem's variables ([`NetForm`]).
    pub form: NetForm,
}

impl Default for NetScpSettings {
    fn default() -> Self {
        NetScpSettings {
            radius: 0.3,
            radius_min: 1e-2,
            radius_max: 2.0,
            prox: 0.1,
            tol: 1e-4,
            accept: 0.05,
            rel_tol: 1e-3,
            gain_stop: 2.0,
            interior_stop: true,
            ipm_max_iter: 100,
            warmup: true,
            form: NetForm::Condensed,
        }
    }
}

impl NetScpSettings {
    /// Checks every setting's range; errors name `network_scp.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        let bad = |f: &str, why: &str| Err(crate::Error::invalid(format!("network_scp.{f}"), why.to_string()));
        let s = self;
        if !(s.radius_min.is_finite()
            && s.radius_min > 0.0
            && s.radius_min <= s.radius
            && s.radius <= s.radius_max
            && s.radius_max.is_finite())
        {
            return bad("radius_min", "need 0 < radius_min <= radius <= radius_max, all finite");
        }
        if !(s.prox.is_finite() && s.prox >= 0.0) {
            return bad("prox", "must be a finite number >= 0");
        }
        if !(s.tol > 0.0 && s.tol < 1e-2) {
            return bad("tol", "must be in (0, 0.01)");
        }
        if !(s.accept >= 0.0 && s.accept < 1.0) {
            return bad("accept", "must be in [0, 1)");
        }
        if !(s.rel_tol.is_finite() && s.rel_tol >= 0.0) {
            return bad("rel_tol", "must be a finite number >= 0");
        }
        if !(s.gain_stop.is_finite() && s.gain_stop >= 0.0) {
            return bad("gain_stop", "must be a finite number >= 0");
        }
        if !(1..=crate::solvers::scp::MAX_IPM_ITER).contains(&s.ipm_max_iter) {
            return bad("ipm_max_iter", "must be in 1..=10000");
        }
        Ok(())
    }
}

/// Counters of the last solve, for benchmarks.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NetScpStats {
    /// SCP iterations (subproblems solved), without the warm-up's.
    pub iterations: usize,
    /// Accepted steps.
    pub accepted: usize,
    /// Iterations of the warm-up solve.
    pub warmup_iterations: usize,
    /// Value of the warm-up's plan ($; NaN without a warm-up).
    pub warmup_value: f64,
    /// Time of the warm-up (s).
    pub warmup_seconds: f64,
    /// Clarabel interior-point iterations, summed.
    pub conic_iterations: usize,
    /// Time inside Clarabel (s).
    pub conic_seconds: f64,
    /// Variables, rows and nonzeros of the subproblem.
    pub size: (usize, usize, usize),
}

/// SCP on the joint network problem; memory kept across solves of one problem size.
pub struct NetScpSolver {
    /// Settings.
    pub settings: NetScpSettings,
    /// Counters of the last solve.
    pub stats: NetScpStats,
    /// The warm-up solver and the number of variables it was made for.
    warm: Option<(usize, NetSolver)>,
    sub: Option<NetSubproblem>,
    nom: NetNominal,
    ws: Option<NetWorkspace>,
    proj: ProjectionWorkspace,
}

impl NetScpSolver {
    /// A solver with `settings` (checked by [`NetScpSettings::validate`]).
    pub fn new(settings: NetScpSettings) -> crate::Result<Self> {
        settings.validate()?;
        Ok(NetScpSolver {
            settings,
            stats: NetScpStats::default(),
            warm: None,
            sub: None,
            nom: NetNominal::default(),
            ws: None,
            proj: ProjectionWorkspace::default(),
        })
    }

    /// Maximises `J` from the plan `start` (speed changes, belt-major `B*T`, clamped to the
    /// box) within `budget`: the warm-up (when on) and the SCP iterations share the
    /// deadline and each gets the whole iteration budget. Returns the best plan found;
    /// `iterations` counts the warm-up's and SCP's.
    pub fn solve(&mut self, p: &NetProblem, start: &[f64], budget: &Budget) -> NetSolveReport {
        let mut meter = Meter::start(budget);
        let t = p.horizon;
        let nv = p.n_vars();
        let nd = t.saturating_sub(1);
        self.stats = NetScpStats { warmup_value: f64::NAN, ..Default::default() };
        let (lo, hi) = p.model.bounds(t);
        let mut plan: Vec<f64> =
            (0..nv).map(|j| start.get(j).copied().filter(|v| v.is_finite()).unwrap_or(0.0).clamp(lo[j], hi[j])).collect();
        if self.ws.as_ref().is_none_or(|w| w.horizon() != t) || self.nom.horizon != t || self.nom.r.len() != nv {
            self.ws = Some(NetWorkspace::new(&p.model, t));
            self.nom = NetNominal::new(p);
        }
        let mut ws = self.ws.take().expect("set above");
        realised(p, &mut plan);
        let mut best_value = net_rollout(&p.model, &p.start, &plan, &p.ext, &mut ws);
        let mut warm_iterations = 0;
        if self.settings.warmup {
            if self.warm.as_ref().is_none_or(|w| w.0 != nv) {
                self.warm = Some((nv, NetSolver::new(p)));
            }
            let warm = &mut self.warm.as_mut().expect("set above").1;
            let w = warm.solve(p, &plan, &meter.remaining(budget.max_iterations));
            warm_iterations = w.iterations;
            self.stats.warmup_iterations = w.iterations;
            self.stats.warmup_value = w.value;
            self.stats.warmup_seconds = w.time.as_secs_f64();
            let mut wp = w.plan;
            realised(p, &mut wp);
            let wv = net_rollout(&p.model, &p.start, &wp, &p.ext, &mut ws);
            if wv >= best_value {
                plan = wp;
                best_value = wv;
            }
        }
        if nd == 0 {
            self.ws = Some(ws);
            let status = Status::Converged;
            return NetSolveReport { plan, value: best_value, status, iterations: warm_iterations, time: meter.elapsed() };
        }
        // The linearisation point: the plan with each belt's last change at 0 (it reaches no
        // step; with wear on it only costs), never worse than the plan.
        let mut cur = plan.clone();
        for b in 0..p.model.n_belts() {
            cur[b * t + nd] = 0.0;
        }
        self.nom.compute(p, &cur);
        if self.nom.value >= best_value {
            plan.copy_from_slice(&cur);
            best_value = self.nom.value;
        }
        let st = self.settings.clone();
        if self.sub.as_ref().is_none_or(|s| !s.fits(p) || s.form() != st.form) {
            self.sub = Some(NetSubproblem::with_form(p, st.form, st.tol, st.ipm_max_iter));
        }
        let mut sub = self.sub.take().expect("set above");
        let weight = st.prox * self.nom.value.abs().max(1e-9) / (p.model.n_belts() * nd) as f64;
        let mut radius = st.radius;
        let mut cur_obj = self.nom.value;
        let mut assembled = false;
        let mut trial = vec![0.0; nv];
        let status = loop {
            if let Err(limit) = meter.next_iteration() {
                break limit.into();
            }
            if !assembled {
                sub.assemble(p, &self.nom, radius, weight);
                self.stats.size = sub.size();
                assembled = true;
            }
            sub.set_region(None, radius);
            let r = sub.solve(meter.time_left().as_secs_f64());
            self.stats.iterations += 1;
            self.stats.conic_iterations += r.conic.iterations as usize;
            self.stats.conic_seconds += r.conic.seconds;
            if !r.value.is_finite() {
                if meter.out_of_time() {
                    break Status::TimeLimit;
                }
                radius *= 0.25;
                if radius < st.radius_min {
                    break Status::NumericalFailure(format!(
                        "clarabel: {:?} at every trust radius; best plan so far returned",
                        r.conic.status
                    ));
                }
                continue;
            }
            // With station picks the model is exact at d = 0, so its value there is J.
            let pred = r.value - cur_obj;
            if pred <= st.rel_tol * (1.0 + cur_obj.abs()) {
                break Status::Converged;
            }
            self.realise(p, &r.d, &mut trial);
            let trial_value = net_rollout(&p.model, &p.start, &trial, &p.ext, &mut ws);
            let actual = trial_value - cur_obj;
            let ratio = actual / pred;
            let mut step = r.d.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if st.form == NetForm::Delay {
                // The delay form's step length: also the largest displacement, in E_FACTOR.
                for db in r.d.chunks(nd) {
                    let mut e = 0.0f64;
                    for v in db {
                        e += v;
                        step = step.max(e.abs() / E_FACTOR);
                    }
                }
            }
            if actual > 0.0 && ratio >= st.accept {
                cur.copy_from_slice(&trial);
                self.nom.compute(p, &cur);
                cur_obj = self.nom.value;
                if cur_obj > best_value {
                    best_value = cur_obj;
                    plan.copy_from_slice(&cur);
                }
                self.stats.accepted += 1;
                assembled = false;
                if st.gain_stop > 0.0 && actual <= st.gain_stop * st.rel_tol * (1.0 + cur_obj.abs()) {
                    break Status::Converged;
                }
                if ratio > 0.9 && step < 0.5 * radius && st.interior_stop {
                    break Status::Converged;
                }
                if ratio > 0.75 && step > 0.8 * radius {
                    radius = (2.0 * radius).min(st.radius_max);
                } else if ratio < 0.25 {
                    radius *= 0.5;
                }
            } else {
                radius = 0.5 * radius.min(step.max(st.radius_min));
            }
            if radius < st.radius_min {
                break Status::Converged;
            }
        };
        self.sub = Some(sub);
        let value = net_rollout(&p.model, &p.start, &plan, &p.ext, &mut ws);
        debug_assert!((value - best_value).abs() <= 1e-9 * (1.0 + best_value.abs()));
        self.ws = Some(ws);
        let iterations = warm_iterations + self.stats.iterations;
        NetSolveReport { plan, value, status, iterations, time: meter.elapsed() }
    }

    /// The plan of the speeds `r_bar + d` of the current nominal, each belt's projected onto
    /// its rate-limit polytope, the last change of each belt at 0 (into `plan`).
    fn realise(&mut self, p: &NetProblem, d: &[f64], plan: &mut [f64]) {
        realise(p, &self.nom, d, plan, &mut self.proj);
    }
}

/// The plan (belt-major speed changes) of the speeds `r_bar + d` of `nom` (`d` belt-major
/// `B*(T-1)`, `l = 1..T-1`), each belt's speeds projected onto its rate-limit polytope
/// (the identity when `d` meets the subproblem's speed and rate rows), the last change of
/// each belt at 0.
pub fn realise(p: &NetProblem, nom: &NetNominal, d: &[f64], plan: &mut [f64], proj: &mut ProjectionWorkspace) {
    let t = p.horizon;
    let nd = t.saturating_sub(1);
    let mut y = vec![0.0; nd];
    let mut x = vec![0.0; nd];
    for (b, nb) in p.model.belts.iter().enumerate() {
        let belt = &nb.belt;
        let poly = SpeedPolytope {
            r0: p.start.belts[b].r.clamp(belt.r_min, belt.r_max),
            r_min: belt.r_min,
            r_max: belt.r_max,
            u_min: belt.u_min.min(0.0),
            u_max: belt.u_max.max(0.0),
        };
        for l in 0..nd {
            let v = nom.r[b * t + l + 1] + d[b * nd + l];
            y[l] = if v.is_finite() { v } else { nom.r[b * t + l + 1] };
        }
        poly.project(&y, &mut x, proj);
        poly.changes_of(&x, &mut plan[b * t..b * t + nd]);
        plan[b * t + nd] = 0.0;
        // Clamp against rounding: the box of the plan.
        for v in &mut plan[b * t..b * t + nd] {
            *v = v.clamp(belt.u_min, belt.u_max);
        }
    }
}

/// Rewrites the plan `u` (belt-major speed changes) as the changes between the speeds it
/// realises (each `r_{k+1} = clamp(r_k + u_k)`), so that `r_k + u_k` itself stays within the
/// speed limits; the speeds, and so the value, are the same up to rounding.
fn realised(p: &NetProblem, u: &mut [f64]) {
    let t = p.horizon;
    for (b, nb) in p.model.belts.iter().enumerate() {
        let mut r = p.start.belts[b].r;
        for v in &mut u[b * t..(b + 1) * t] {
            let next = nb.belt.next_speed(r, *v);
            *v = (next - r).clamp(nb.belt.u_min, nb.belt.u_max);
            r = next;
        }
    }
}

/// Solves `problem` from `start` within `budget` with default settings (a fresh solver).
pub fn solve(problem: &NetProblem, start: &[f64], budget: &Budget) -> NetSolveReport {
    NetScpSolver::new(NetScpSettings::default()).expect("default settings are valid").solve(problem, start, budget)
}
