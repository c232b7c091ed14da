//! `relaxation`: a convex relaxation of the whole MPC problem whose optimum is an upper
//! bound on the value of every feasible plan (DESIGN.md section 6, `formulations/CONVEX.md`).
//!
//! The speed of each step is written as a convex combination `w_{l,s}` of the integer
//! shifts (`sum_s w = 1`, `sum_s s w = r_l`); the products `z = w_{l,s} x_l[j]` are bounded
//! by McCormick envelopes with state bounds from interval propagation over every
//! reachable speed; picking is relaxed to `0 <= pick <= content`, `sum <= capacity`. Every
//! true trajectory is feasible for this linear program, so its optimum bounds `J` from
//! above. The returned plan is the relaxation's speeds made feasible and scored on the
//! true model (or the start plan, whichever is better).

#![allow(clippy::needless_range_loop)] // index-heavy assembly reads clearer with indices

use std::time::Instant;

use clarabel::solver::SupportedConeT;
use serde::Deserialize;

use super::budget::Meter;
use super::scp::lin::{plan_of, Layout};
use super::scp::sparse::{clarabel_settings, Assembly, Conic};
use crate::model::InfeedMode;
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// Settings of `relaxation`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RelaxationSettings {
    /// Clarabel's gap and feasibility tolerance.
    pub tol: f64,
    /// Relative safety margin added to the bound for the solver's tolerance.
    pub margin: f64,
    /// The LP gets at least this much time whatever the solve's budget (s; default 0:
    /// the budget's time left is Clarabel's time limit). A bound is not a real-time
    /// controller and the paper-scale LP takes 10-50 s, so a suite that wants bounds at
    /// that scale within a short budget asks for more here (`benchmarks/paper-scale.toml`
    /// sets 600).
    pub min_time_s: f64,
}

/// Largest [`RelaxationSettings::min_time_s`] (s): a day.
pub const MAX_MIN_TIME_S: f64 = 86_400.0;

impl RelaxationSettings {
    /// Checks every setting's range; errors name `solver.relaxation.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        use super::check;
        check::open("relaxation", "tol", self.tol, 0.0, 1e-2)?;
        check::finite_at_least("relaxation", "margin", self.margin, 0.0)?;
        check::closed_open("relaxation", "min_time_s", self.min_time_s, 0.0, MAX_MIN_TIME_S)
    }
}

impl Default for RelaxationSettings {
    fn default() -> Self {
        RelaxationSettings { tol: 1e-8, margin: 1e-6, min_time_s: 0.0 }
    }
}

/// The relaxation solver.
#[derive(Clone, Debug, Default)]
pub struct Relaxation {
    /// Settings.
    pub settings: RelaxationSettings,
    /// Size of the last LP: variables, rows, nonzeros.
    pub size: (usize, usize, usize),
    /// Time inside Clarabel in the last solve (s).
    pub conic_seconds: f64,
}

impl Relaxation {
    /// From registry settings.
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: RelaxationSettings = super::parse_settings("relaxation", settings)?;
        s.validate()?;
        Ok(Relaxation { settings: s, ..Default::default() })
    }
}

/// Bounds `[lo, hi]` of the post-pick state before each step over every reachable speed
/// plan (`(T+1) * n*m` each), and the reachable speed interval of each step.
pub struct StateBounds {
    /// Lower bounds (units).
    pub lo: Vec<f64>,
    /// Upper bounds (units).
    pub hi: Vec<f64>,
    /// Reachable speeds `[r_lo, r_hi]` of each step `l = 0..T`.
    pub r: Vec<(f64, f64)>,
}

/// Interval propagation of DESIGN.md section 2 over all plans.
pub fn state_bounds(p: &Problem) -> StateBounds {
    let model = &p.instance.model;
    let b = &model.belt;
    let (n, m, t) = (model.n_materials(), model.n_volumes(), p.n_vars());
    let nm = n * m;
    let mut lo = vec![0.0; (t + 1) * nm];
    let mut hi = vec![0.0; (t + 1) * nm];
    lo[..nm].copy_from_slice(&p.instance.start.x);
    hi[..nm].copy_from_slice(&p.instance.start.x);
    let r0 = p.instance.start.r;
    let r: Vec<(f64, f64)> = (0..t).map(|l| ((r0 + l as f64 * b.u_min).max(b.r_min), (r0 + l as f64 * b.u_max).min(b.r_max))).collect();
    let mut tlo = vec![0.0; nm];
    let mut thi = vec![0.0; nm];
    for l in 0..t {
        let (rl, rh) = r[l];
        let (s_lo, s_hi) = (rl.floor() as isize, rh.ceil() as isize);
        for i in 0..n {
            let q = p.inflow()[l * n + i];
            for j in 0..m {
                // Sources on the belt, and whether the infeed can be one.
                let (mut a, mut c) = (f64::INFINITY, f64::NEG_INFINITY);
                let mut fed = false;
                for src in j as isize - s_hi..=j as isize - s_lo {
                    if src < 0 {
                        fed = true;
                        continue;
                    }
                    a = a.min(lo[l * nm + i * m + src as usize]);
                    c = c.max(hi[l * nm + i * m + src as usize]);
                }
                let (a, c) = match b.infeed_mode {
                    // The infeed density is one more source of the interpolation.
                    InfeedMode::Hopper if fed => (a.min(q), c.max(q)),
                    InfeedMode::Hopper => (a, c),
                    // What the belt brings (weights at most 1, all of them on the belt
                    // only when the feed cannot reach `j`) plus the feed's share.
                    InfeedMode::Metered => {
                        let (alo, ahi) = share_bounds(j, rl, rh);
                        let belt_lo = if fed { 0.0 } else { a };
                        (belt_lo + q * alo, c.max(0.0) + q * ahi)
                    }
                };
                tlo[i * m + j] = a.max(0.0);
                thi[i * m + j] = c.max(0.0);
            }
        }
        for st in &b.stations {
            let base = st.material * m;
            let load_hi: f64 = (st.first..st.end).map(|j| thi[base + j]).sum();
            let keep = if load_hi > st.capacity { 1.0 - st.capacity / load_hi } else { 0.0 };
            for j in st.first..st.end {
                thi[base + j] *= keep;
                tlo[base + j] = (tlo[base + j] - st.capacity).max(0.0);
            }
        }
        lo[(l + 1) * nm..(l + 2) * nm].copy_from_slice(&tlo);
        hi[(l + 1) * nm..(l + 2) * nm].copy_from_slice(&thi);
    }
    StateBounds { lo, hi, r }
}

/// Share of a metered step's feed `q` that lands in volume `j` at speed `r` (DESIGN.md
/// section 2: density `q / r` over the first `r` volumes, all of `q` in volume 0 at
/// `r <= 1`): `min(1, max(0, r - j)) / r`.
pub fn metered_share(j: usize, r: f64) -> f64 {
    if r <= 1.0 {
        return if j == 0 { 1.0 } else { 0.0 };
    }
    (r - j as f64).clamp(0.0, 1.0) / r
}

/// Bounds of [`metered_share`] over `r` in `[rl, rh]`: it is monotone between the points
/// `j` and `j + 1`, so its extremes are at the ends of the interval or at those points.
fn share_bounds(j: usize, rl: f64, rh: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in [rl, rh, j as f64, j as f64 + 1.0] {
        if r >= rl && r <= rh {
            let a = metered_share(j, r);
            lo = lo.min(a);
            hi = hi.max(a);
        }
    }
    (lo, hi)
}

/// The relaxation's optimum and speeds.
pub struct Bound {
    /// Upper bound on `J` ($), including the tolerance margin.
    pub bound: f64,
    /// The relaxation's speeds `r_0..r_{T-1}` (volumes per step).
    pub r: Vec<f64>,
    /// Clarabel's status.
    pub status: clarabel::solver::SolverStatus,
}

impl Relaxation {
    /// Builds and solves the relaxation of `p`; `None` if Clarabel fails.
    pub fn bound(&mut self, p: &Problem, time_limit_s: f64) -> Option<Bound> {
        let model = &p.instance.model;
        let belt = &model.belt;
        let metered = belt.infeed_mode == InfeedMode::Metered;
        let econ = &model.economics;
        let lay = Layout::new(p);
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let nm = n * m;
        let nd = t.saturating_sub(1);
        let sb = state_bounds(p);
        let s_lo = belt.r_min.floor() as usize;
        let s_hi = (belt.r_max.ceil() as usize).min(m);
        let ns = s_hi - s_lo + 1;
        let tr = &lay.tracked;
        let ntr = tr.len();
        // columns
        let c_r = |l: usize| l - 1;
        let w0 = nd;
        let c_w = |l: usize, s: usize| w0 + (l - 1) * ns + (s - s_lo);
        let x0c = w0 + nd * ns;
        let c_x = |l: usize, k: usize, j: usize| x0c + ((l - 1) * ntr + k) * m + j; // l = 1..=T
        let xt0 = x0c + t * ntr * m;
        let c_xt = |l: usize, k: usize, j: usize| xt0 + (l * ntr + k) * m + j; // l = 0..T-1
        let z0 = xt0 + t * ntr * m;
        let c_z = |l: usize, s: usize, k: usize, j: usize| z0 + (((l - 1) * ns + (s - s_lo)) * ntr + k) * m + j; // l = 1..T-1
        let per_pick: usize = lay.stations.iter().map(|s| s.2 - s.1).sum();
        let pick_off: Vec<usize> = lay
            .stations
            .iter()
            .scan(0, |acc, s| {
                let o = *acc;
                *acc += s.2 - s.1;
                Some(o)
            })
            .collect();
        let p0 = z0 + nd * ns * ntr * m;
        let c_p = |l: usize, k: usize, j: usize| p0 + l * per_pick + pick_off[k] + (j - lay.stations[k].1);
        // Metered infeed: the share `a_{l,j}` of `q_l` that lands in volume `j`, for the
        // volumes a step can reach (`j < ceil(r_max)`), steps 1..T-1.
        let na = if metered { (belt.r_max.ceil() as usize).clamp(1, m) } else { 0 };
        let a0 = p0 + t * per_pick;
        let c_a = |l: usize, j: usize| a0 + (l - 1) * na + j;
        let ncols = a0 + nd * na;
        let slot = |i: usize| tr.iter().position(|&v| v == i);
        // Exact first step: transport at r_0 of the known start.
        let r0 = p.instance.start.r;
        let (s0, f0) = (r0.floor() as usize, r0 - r0.floor());
        let mut asm = Assembly::new();
        // Count rows: run the emission twice (first only counting).
        let mut rows_needed = 0usize;
        for pass in 0..2 {
            let mut eq = 0usize;
            let mut ineq_rows: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
            let mut eq_rows: Vec<(Vec<(usize, f64)>, f64)> = Vec::new();
            let counting = pass == 0;
            let mut push_eq = |e: Vec<(usize, f64)>, b: f64| {
                eq += 1;
                if !counting {
                    eq_rows.push((e, b));
                }
            };
            for l in 1..t {
                if na > 0 {
                    push_eq((0..na).map(|j| (c_a(l, j), 1.0)).collect(), 1.0);
                }
                push_eq((s_lo..=s_hi).map(|s| (c_w(l, s), 1.0)).collect(), 1.0);
                let mut e: Vec<(usize, f64)> = (s_lo..=s_hi).map(|s| (c_w(l, s), s as f64)).collect();
                e.push((c_r(l), -1.0));
                push_eq(e, 0.0);
            }
            for (k, &i) in tr.iter().enumerate() {
                let q0 = p.inflow()[i];
                // Upstream density of the known first step (DESIGN.md section 2).
                let up0 = belt.infeed_mode.feed(r0, q0).0;
                for j in 0..m {
                    let src = |d: usize| if j >= d { p.instance.start.x[i * m + j - d] } else { up0 };
                    let mut v = (1.0 - f0) * src(s0) + if f0 > 0.0 { f0 * src(s0 + 1) } else { 0.0 };
                    if metered && r0 == 0.0 && j == 0 {
                        v += q0;
                    }
                    push_eq(vec![(c_xt(0, k, j), 1.0)], v);
                }
                for l in 1..t {
                    let q = p.inflow()[l * n + i];
                    for j in 0..m {
                        let mut e: Vec<(usize, f64)> = (s_lo..=s_hi).map(|s| (c_z(l, s, k, j), 1.0)).collect();
                        e.push((c_x(l, k, j), -1.0));
                        push_eq(e, 0.0);
                        let mut e = vec![(c_xt(l, k, j), 1.0)];
                        for s in s_lo..=s_hi {
                            if j >= s {
                                e.push((c_z(l, s, k, j - s), -1.0));
                            } else if !metered {
                                e.push((c_w(l, s), -q));
                            }
                        }
                        if j < na {
                            e.push((c_a(l, j), -q));
                        }
                        push_eq(e, 0.0);
                    }
                }
                for l in 0..t {
                    for j in 0..m {
                        let mut e = vec![(c_x(l + 1, k, j), 1.0), (c_xt(l, k, j), -1.0)];
                        for st in lay.covering(i, j) {
                            e.push((c_p(l, st, j), 1.0));
                        }
                        push_eq(e, 0.0);
                    }
                }
            }
            let mut ineq = 0usize;
            let mut push = |e: Vec<(usize, f64)>, b: f64| {
                ineq += 1;
                if !counting {
                    ineq_rows.push((e, b));
                }
            };
            for l in 1..t {
                let (rl, rh) = sb.r[l];
                for s in s_lo..=s_hi {
                    push(vec![(c_w(l, s), -1.0)], 0.0);
                    if (s as f64) < rl.floor() || (s as f64) > rh.ceil() {
                        push(vec![(c_w(l, s), 1.0)], 0.0);
                    }
                }
                push(vec![(c_r(l), 1.0)], rh);
                push(vec![(c_r(l), -1.0)], -rl);
                for j in 0..na {
                    // v = a r = sum_{s > j} w_s, a in [a_lo, a_hi], r in [rl, rh].
                    let (alo, ahi) = share_bounds(j, rl, rh);
                    push(vec![(c_a(l, j), 1.0)], ahi);
                    push(vec![(c_a(l, j), -1.0)], -alo);
                    let v = |sign: f64| (s_lo.max(j + 1)..=s_hi).map(move |s| (c_w(l, s), sign));
                    let (a, r) = (c_a(l, j), c_r(l));
                    // v >= alo r + rl a - alo rl,  v >= ahi r + rh a - ahi rh
                    push([(r, alo), (a, rl)].into_iter().chain(v(-1.0)).collect(), alo * rl);
                    push([(r, ahi), (a, rh)].into_iter().chain(v(-1.0)).collect(), ahi * rh);
                    // v <= ahi r + rl a - ahi rl,  v <= alo r + rh a - alo rh
                    push([(r, -ahi), (a, -rl)].into_iter().chain(v(1.0)).collect(), -ahi * rl);
                    push([(r, -alo), (a, -rh)].into_iter().chain(v(1.0)).collect(), -alo * rh);
                }
            }
            for l in 0..nd {
                // u_l = r_{l+1} - r_l
                let mut e = vec![(c_r(l + 1), 1.0)];
                let mut e2 = vec![(c_r(l + 1), -1.0)];
                let (mut b1, mut b2) = (belt.u_max, -belt.u_min);
                if l == 0 {
                    b1 += r0;
                    b2 -= r0;
                } else {
                    e.push((c_r(l), -1.0));
                    e2.push((c_r(l), 1.0));
                }
                push(e, b1);
                push(e2, b2);
            }
            for (k, &i) in tr.iter().enumerate() {
                for l in 1..=t {
                    for j in 0..m {
                        let lo = sb.lo[l * nm + i * m + j];
                        let hi = sb.hi[l * nm + i * m + j];
                        push(vec![(c_x(l, k, j), 1.0)], hi);
                        push(vec![(c_x(l, k, j), -1.0)], -lo);
                        if l < t {
                            for s in s_lo..=s_hi {
                                let (z, w, x) = (c_z(l, s, k, j), c_w(l, s), c_x(l, k, j));
                                push(vec![(w, lo), (z, -1.0)], 0.0); // z >= lo w
                                push(vec![(x, 1.0), (w, hi), (z, -1.0)], hi); // z >= x + hi w - hi
                                push(vec![(z, 1.0), (w, -hi)], 0.0); // z <= hi w
                                push(vec![(z, 1.0), (x, -1.0), (w, -lo)], -lo); // z <= x + lo w - lo
                            }
                        }
                    }
                }
            }
            for l in 0..t {
                for (st, s) in lay.stations.iter().enumerate() {
                    for j in s.1..s.2 {
                        push(vec![(c_p(l, st, j), -1.0)], 0.0);
                    }
                    push((s.1..s.2).map(|j| (c_p(l, st, j), 1.0)).collect(), s.3);
                }
                for (k, &i) in tr.iter().enumerate() {
                    if !lay.targeted[i] {
                        continue;
                    }
                    let (a, b) = lay.window[i];
                    for j in a..b {
                        let cov: Vec<usize> = lay.covering(i, j).collect();
                        if cov.is_empty() {
                            continue;
                        }
                        let mut e: Vec<(usize, f64)> = cov.iter().map(|&st| (c_p(l, st, j), 1.0)).collect();
                        e.push((c_xt(l, k, j), -1.0));
                        push(e, 0.0);
                    }
                }
            }
            if counting {
                rows_needed = eq + ineq;
                continue;
            }
            asm.begin(rows_needed, ncols);
            for (row, (e, b)) in eq_rows.iter().chain(ineq_rows.iter()).enumerate() {
                for &(c, v) in e {
                    asm.a(row, c, v);
                }
                asm.b[row] = *b;
            }
            // objective: value coefficients, q = -c
            for l in 0..t {
                for (st, s) in lay.stations.iter().enumerate() {
                    for j in s.1..s.2 {
                        asm.q[c_p(l, st, j)] -= econ.price[s.0];
                    }
                }
                let phi: f64 = p.inflow()[l * n..(l + 1) * n].iter().sum();
                if metered {
                    // A metered feeder delivers `q` whatever the speed.
                    asm.constant += econ.tipping_fee * phi;
                } else if l == 0 {
                    asm.constant += econ.tipping_fee * phi * r0;
                } else {
                    asm.q[c_r(l)] -= econ.tipping_fee * phi;
                }
            }
            for (k, &i) in tr.iter().enumerate() {
                if lay.targeted[i] {
                    let o = econ.opportunity_cost[i];
                    // step 0 discharge: exact
                    let x0 = &p.instance.start.x[i * m..(i + 1) * m];
                    let out: f64 = (0..m)
                        .map(|j| x0[j] * ((1.0 - f0) * f64::from(u8::from(j + s0 >= m)) + f0 * f64::from(u8::from(j + s0 + 1 >= m))))
                        .sum();
                    asm.constant -= o * out;
                    for l in 1..t {
                        for s in s_lo..=s_hi {
                            for j in m.saturating_sub(s)..m {
                                asm.q[c_z(l, s, k, j)] += o;
                            }
                        }
                    }
                }
                if let Some(w) = &p.instance.terminal {
                    for j in 0..m {
                        asm.q[c_x(t, k, j)] -= w[i * m + j];
                    }
                }
            }
            let _ = slot;
            asm.finish();
            let cones = vec![SupportedConeT::ZeroConeT(eq), SupportedConeT::NonnegativeConeT(ineq)];
            self.size = (ncols, rows_needed, asm.nnz());
            let mut conic = Conic::new(cones, clarabel_settings(self.settings.tol, 200, time_limit_s, true));
            let res = conic.solve(&asm, time_limit_s);
            self.conic_seconds = res.seconds;
            if !res.usable() {
                return None;
            }
            let primal = asm.constant - res.obj;
            let dual = asm.constant - res.obj_dual;
            let raw = primal.max(dual);
            // AlmostSolved means Clarabel's reduced tolerances (about 1e-4 relative) were met.
            let margin = if res.status == clarabel::solver::SolverStatus::AlmostSolved {
                self.settings.margin.max(1e-4)
            } else {
                self.settings.margin
            };
            let bound = raw + margin * (1.0 + raw.abs());
            let mut r = vec![r0; t];
            for l in 1..t {
                r[l] = conic.x[c_r(l)];
            }
            return Some(Bound { bound, r, status: res.status });
        }
        None
    }
}

impl Solver for Relaxation {
    fn name(&self) -> &str {
        "relaxation"
    }

    /// Clarabel's time limit is the budget's time left, or `min_time_s` if that is more;
    /// when it runs out the start plan is returned with [`Status::TimeLimit`] (no bound).
    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let t0 = Instant::now();
        let meter = Meter::start(budget);
        let mut ws = problem.workspace();
        let mut start_plan = start.to_vec();
        if start_plan.len() != problem.n_vars() {
            start_plan = vec![0.0; problem.n_vars()];
        }
        problem.sanitize(&mut start_plan);
        let start_value = problem.value(&start_plan, &mut ws);
        let limit = meter.time_left().as_secs_f64().max(self.settings.min_time_s);
        let Some(b) = self.bound(problem, limit) else {
            let status = if meter.elapsed().as_secs_f64() >= limit {
                Status::TimeLimit
            } else {
                Status::NumericalFailure("clarabel did not solve the relaxation; start plan returned".into())
            };
            return SolveReport::scored(problem, start_plan, status, t0.elapsed(), &mut ws);
        };
        let plan = plan_of(problem, &b.r);
        let v = problem.value(&plan, &mut ws);
        let chosen = if v >= start_value { plan } else { start_plan };
        let mut rep = SolveReport::scored(problem, chosen, Status::Converged, t0.elapsed(), &mut ws);
        rep.evaluations = 3;
        rep.iterations = 1;
        rep.bound = Some(b.bound);
        rep
    }
}
