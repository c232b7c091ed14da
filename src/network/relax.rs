//! The convex relaxation of the joint network problem: an upper bound on the value of
//! every feasible plan of all belts (issue 17), built from the single-belt relaxation's
//! pieces ([`crate::solvers::relaxation`], `formulations/CONVEX.md`, section "Network
//! relaxation").
//!
//! Each belt is one block of the single-belt LP (speeds as convex combinations of the
//! integer shifts, McCormick envelopes of the products with interval state bounds,
//! proportional picking relaxed, energy and wear as tangent-cut epigraphs), priced as the
//! network prices it: a station's picks at the price of what is sold (not passed on), a
//! targeted material's discharge at the opportunity cost of what leaves the line. What
//! arrives over an edge from a stream of step 1 or later is an LP column `v`, tied by an
//! equality to the source's discharge (its products past the last volume) or to the
//! station's picks, times the edge's fraction; its split over the first volumes by the
//! metered shares is `y_j = v a_j`, relaxed by McCormick envelopes. What arrives from
//! before the horizon, from step 0 (exact: every belt's speed is known there) and from
//! outside is data. The interval propagation runs step by step over the belts in the
//! network's order, so every edge, a recirculation included, gets its inflow bounds from
//! its source's bounds of an earlier step (or of the same step, for a zero-delay edge from
//! an earlier belt): no fixed point and no loose bound are needed.
//!
//! The bound is the weak-duality bound of Clarabel's dual point, as for one belt, so it is
//! valid whatever Clarabel's status. The relaxation's speeds, made feasible, are scored
//! on the true model as a plan.
//!
//! Usage: `net_relaxation_bound(&problem, &NetRelaxSettings::default())`.

#![allow(clippy::needless_range_loop)] // index-heavy assembly reads clearer with indices

use std::time::Instant;

use clarabel::solver::SolverStatus;

use super::model::{net_rollout, NetModel, NetPlant, NetWorkspace, Source};
use super::solver::NetProblem;
use crate::error::{Error, Result};
use crate::instance::{Instance, INSTANCE_SCHEMA};
use crate::model::{InfeedMode, Model};
use crate::mpc::{OperatingCosts, Problem};
use crate::solvers::relaxation::intervals::{
    bounds_begin, bounds_step, discharge_bounds, share_bounds, BoundsScratch, SpeedBox, StateBounds,
};
use crate::solvers::relaxation::ipm::Ipm;
use crate::solvers::relaxation::lp::{block_box, cols_of, emit_eq, emit_ineq, objective, widen, Cols, Pattern, Pricing, Sink};
use crate::solvers::scp::lin::{plan_of, Layout};
use crate::solvers::scp::sparse::{clarabel_settings, Assembly};

/// Most LP columns the relaxation builds (a larger network or horizon is refused).
pub const MAX_COLUMNS: usize = 20_000_000;

/// Settings of [`net_relaxation_bound`].
#[derive(Clone, Debug, PartialEq)]
pub struct NetRelaxSettings {
    /// Clarabel's gap and feasibility tolerance, in `(0, 1e-2)` (the bound is valid at any).
    pub tol: f64,
    /// Relative safety margin added to the bound for rounding (>= 0).
    pub margin: f64,
    /// Clarabel's time limit (s, > 0); a solve stopped by it returns a valid, looser bound.
    pub time_limit_s: f64,
    /// Clarabel's iteration limit (>= 1).
    pub max_iterations: u32,
}

impl Default for NetRelaxSettings {
    fn default() -> Self {
        NetRelaxSettings { tol: 1e-8, margin: 1e-6, time_limit_s: 600.0, max_iterations: 200 }
    }
}

/// What [`net_relaxation_bound`] returns.
#[derive(Clone, Debug)]
pub struct NetBound {
    /// Upper bound on the value of every feasible plan ($), margin included.
    pub bound: f64,
    /// Clarabel's status (the bound is valid whatever it is).
    pub status: SolverStatus,
    /// Clarabel's interior-point iterations.
    pub iterations: u32,
    /// Time inside Clarabel (s).
    pub conic_seconds: f64,
    /// Time of the whole call: bounds, assembly, solve, scoring (s).
    pub seconds: f64,
    /// Size of the LP: variables, rows, nonzeros.
    pub size: (usize, usize, usize),
    /// The relaxation's speeds, belt-major `B*T` (volumes per step).
    pub speeds: Vec<f64>,
    /// Those speeds made a feasible plan (belt-major speed changes).
    pub plan: Vec<f64>,
    /// The plan's value on the true model ([`net_rollout`], $).
    pub plan_value: f64,
}

/// One belt's block: its single-belt problem (data infeed), layout, columns, pricing and
/// bounds.
struct Part {
    p: Problem,
    lay: Layout,
    cols: Cols,
    pricing: Pricing,
    sb: StateBounds,
    pattern: Pattern,
}

/// An edge's stream that reaches belt `b` at step `l` from a step `>= 1` of its source.
#[derive(Clone, Copy, Debug)]
struct Arrival {
    edge: usize,
    /// The source's step.
    from_step: usize,
}

/// The inflow column `v` of tracked material `k` into belt `b` at step `l`, then its
/// shares `y_j` (`j < na`), and its bounds.
#[derive(Clone, Debug)]
struct Inflow {
    b: usize,
    l: usize,
    k: usize,
    col: usize,
    lo: f64,
    hi: f64,
    arrivals: Vec<Arrival>,
}

fn check(p: &NetProblem, s: &NetRelaxSettings) -> Result<()> {
    let model = &p.model;
    let (nb, n, t) = (model.n_belts(), model.n_materials(), p.horizon);
    if !(s.tol > 0.0 && s.tol < 1e-2) {
        return Err(Error::invalid("tol", format!("{} is outside (0, 0.01)", s.tol)));
    }
    if !(s.margin.is_finite() && s.margin >= 0.0) {
        return Err(Error::invalid("margin", format!("{} must be a finite number >= 0", s.margin)));
    }
    if !(s.time_limit_s.is_finite() && s.time_limit_s > 0.0) {
        return Err(Error::invalid("time_limit_s", format!("{} must be a finite number > 0", s.time_limit_s)));
    }
    if s.max_iterations == 0 {
        return Err(Error::invalid("max_iterations", "must be at least 1"));
    }
    if t == 0 {
        return Err(Error::invalid("horizon", "must be at least 1 step"));
    }
    if nb == 0 {
        return Err(Error::invalid("belts", "the network has no belt"));
    }
    if p.ext.len() != nb.saturating_mul(t).saturating_mul(n) {
        return Err(Error::invalid("ext", format!("{} values, expected belts x horizon x materials = {}", p.ext.len(), nb * t * n)));
    }
    if let Some((k, v)) = p.ext.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
        return Err(Error::invalid(format!("ext[{k}]"), format!("{v} must be finite and >= 0")));
    }
    if p.start.belts.len() != nb || p.start.pending.len() != model.edges.len() {
        return Err(Error::invalid("start", "one state per belt and one queue per edge expected"));
    }
    let mut cols = 0usize;
    for (b, nbelt) in model.belts.iter().enumerate() {
        let belt = &nbelt.belt;
        if belt.infeed_mode != InfeedMode::Metered {
            return Err(Error::invalid(format!("belts[{b}].infeed_mode"), "the network relaxation needs metered belts"));
        }
        let st = &p.start.belts[b];
        if st.x.len() != n * belt.volumes || !(st.r >= belt.r_min && st.r <= belt.r_max) {
            return Err(Error::invalid(format!("start.belts[{b}]"), "wrong size, or speed outside [r_min, r_max]"));
        }
        if let Some((j, v)) = st.x.iter().enumerate().find(|(_, v)| !(v.is_finite() && **v >= 0.0)) {
            return Err(Error::invalid(format!("start.belts[{b}].x[{j}]"), format!("{v} must be finite and >= 0")));
        }
        // Shifts x tracked x volumes x steps dominate the columns.
        let ns = belt.r_max.ceil() as usize - belt.r_min.floor() as usize + 2;
        cols = cols.saturating_add(ns.saturating_mul(n + 1).saturating_mul(belt.volumes + 2).saturating_mul(t));
    }
    for (e, edge) in model.edges.iter().enumerate() {
        if p.start.pending[e].len() != edge.delay * n {
            return Err(Error::invalid(
                format!("start.pending[{e}]"),
                format!("{} values, expected delay x materials", p.start.pending[e].len()),
            ));
        }
    }
    if cols > MAX_COLUMNS {
        return Err(Error::invalid("horizon", format!("the relaxation would need about {cols} columns, more than {MAX_COLUMNS}")));
    }
    Ok(())
}

/// The known infeed of every belt and step (`B` vectors of `T*n`): external, what was in
/// transit at the start, and what arrives from step 0 (exact: simulated at the start
/// speeds).
fn data_inflow(p: &NetProblem) -> Vec<Vec<f64>> {
    let model = &p.model;
    let (nb, n, t) = (model.n_belts(), model.n_materials(), p.horizon);
    let mut plant = NetPlant::new(model, p.start.clone());
    let ext0: Vec<f64> = (0..nb).flat_map(|b| p.ext[b * t * n..(b * t + 1) * n].iter().copied()).collect();
    plant.advance(&ext0, &vec![0.0; nb]);
    let acc = &plant.account.belts;
    let mut data: Vec<Vec<f64>> = (0..nb).map(|b| p.ext[b * t * n..(b + 1) * t * n].to_vec()).collect();
    for b in 0..nb {
        for l in 0..t {
            for &e in &model.in_edges[b] {
                let edge = &model.edges[e];
                let q = &mut data[b][l * n..(l + 1) * n];
                if l < edge.delay {
                    q.iter_mut().zip(&p.start.pending[e][l * n..(l + 1) * n]).for_each(|(a, v)| *a += v);
                } else if l == edge.delay {
                    match edge.source {
                        Source::Discharge(s) => {
                            q.iter_mut().zip(&acc[s].discharged).zip(&edge.fraction).for_each(|((a, v), f)| *a += f * v)
                        }
                        Source::Station(s, st) => {
                            let i = model.belts[s].belt.stations[st].material;
                            q[i] += edge.fraction[i] * acc[s].picked[st];
                        }
                    }
                }
            }
        }
    }
    data
}

/// Belt `b`'s single-belt problem with infeed `data` and its costs.
fn belt_problem(model: &NetModel, p: &NetProblem, b: usize, data: &[f64]) -> Problem {
    let nbelt = &model.belts[b];
    let n = model.n_materials();
    let inst = Instance {
        schema: INSTANCE_SCHEMA.into(),
        name: nbelt.name.clone(),
        model: Model {
            materials: model.materials.clone(),
            belt: nbelt.belt.clone(),
            economics: model.economics.clone(),
            dx_m: nbelt.dx_m,
            dt_s: model.dt_s,
        },
        start: p.start.belts[b].clone(),
        horizon: p.horizon,
        forecast: data.chunks_exact(n).map(<[f64]>::to_vec).collect(),
        terminal: None,
        start_variance: None,
    };
    let mut prob = Problem::new(inst);
    let e = &nbelt.energy;
    let (kw, elec) = if model.electricity_per_kwh > 0.0 && !e.is_zero() {
        ([e.kw_idle, e.kw_per_m_s, e.kw_per_m_s2], model.electricity_per_kwh)
    } else {
        ([0.0; 3], 0.0)
    };
    prob.set_costs(OperatingCosts::new(elec, kw, model.wear_per_m_s2, nbelt.dx_m, model.dt_s));
    prob
}

/// The upper bound of the network problem `p` (see the module doc), with Clarabel's
/// figures and the relaxation's plan. Errors name the bad field (sizes, settings, a
/// hopper-fed belt, an LP beyond [`MAX_COLUMNS`]) or say that Clarabel returned no point.
pub fn net_relaxation_bound(p: &NetProblem, settings: &NetRelaxSettings) -> Result<NetBound> {
    let t0 = Instant::now();
    check(p, settings)?;
    let model = &p.model;
    let (nb, n, t) = (model.n_belts(), model.n_materials(), p.horizon);
    let tracked: Vec<usize> = (0..n).filter(|&i| model.targeted[i]).collect();
    let data = data_inflow(p);
    // Blocks, speed boxes.
    let mut parts: Vec<Part> = Vec::with_capacity(nb);
    let mut base = 0;
    let mut scratch: Vec<BoundsScratch> = Vec::with_capacity(nb);
    for b in 0..nb {
        let prob = belt_problem(model, p, b, &data[b]);
        let mut lay = Layout::new(&prob);
        lay.tracked.clone_from(&tracked);
        lay.targeted.clone_from(&model.targeted);
        let cols = cols_of(&prob, &lay, base);
        base = cols.ncols;
        let econ = &model.economics;
        let pricing = Pricing {
            station: model.belts[b]
                .belt
                .stations
                .iter()
                .enumerate()
                .map(|(k, s)| econ.price[s.material] * (1.0 - model.passed_station[b][k]))
                .collect(),
            loss: (0..n).map(|i| econ.opportunity_cost[i] * (1.0 - model.passed_discharge[b][i])).collect(),
            tipping: false,
        };
        let mut speeds = SpeedBox::reachable(&prob);
        speeds.propagate(&prob);
        let mut sb = StateBounds::default();
        let mut sc = BoundsScratch::default();
        bounds_begin(&prob.instance.model.belt, n, &prob.instance.start.x, &speeds, t, &mut sb, &mut sc);
        scratch.push(sc);
        parts.push(Part { p: prob, lay, cols, pricing, sb, pattern: Pattern::default() });
    }
    // Inflow columns: tracked material k of belt b at step l >= 1 with an arrival from a
    // step >= 1 of its source.
    let mut inflows: Vec<Inflow> = Vec::new();
    let mut inflow_at: Vec<Vec<Option<usize>>> = vec![vec![None; t * tracked.len()]; nb];
    for b in 0..nb {
        let na = parts[b].cols.n_shares();
        for l in 1..t {
            for (k, &i) in tracked.iter().enumerate() {
                let arrivals: Vec<Arrival> = model.in_edges[b]
                    .iter()
                    .filter(|&&e| {
                        let edge = &model.edges[e];
                        let carries = match edge.source {
                            Source::Discharge(_) => true,
                            Source::Station(s, st) => model.belts[s].belt.stations[st].material == i,
                        };
                        l > edge.delay && carries && edge.fraction[i] > 0.0
                    })
                    .map(|&e| Arrival { edge: e, from_step: l - model.edges[e].delay })
                    .collect();
                if !arrivals.is_empty() {
                    inflow_at[b][l * tracked.len() + k] = Some(inflows.len());
                    inflows.push(Inflow { b, l, k, col: base, lo: 0.0, hi: 0.0, arrivals });
                    base += 1 + na;
                }
            }
        }
    }
    let ncols = base;
    // Interval propagation, step by step over the belts in order.
    let mut cand = Vec::new();
    let (mut qlo, mut qhi) = (vec![0.0; n], vec![0.0; n]);
    for l in 0..t {
        for &b in &model.order {
            qlo.copy_from_slice(&data[b][l * n..(l + 1) * n]);
            qhi.copy_from_slice(&qlo);
            for (k, &i) in tracked.iter().enumerate() {
                let Some(v) = inflow_at[b][l * tracked.len() + k] else { continue };
                let (mut lo, mut hi) = (0.0, 0.0);
                for a in &inflows[v].arrivals {
                    let edge = &model.edges[a.edge];
                    let f = edge.fraction[i];
                    let (sl, sh) = match edge.source {
                        Source::Discharge(s) => discharge_bounds(&model.belts[s].belt, n, a.from_step, i, &parts[s].sb, &mut cand),
                        Source::Station(s, st) => parts[s].sb.pick_total[a.from_step * model.belts[s].belt.stations.len() + st],
                    };
                    lo += f * sl;
                    hi += f * sh;
                }
                inflows[v].lo = lo;
                inflows[v].hi = hi;
                qlo[i] += lo;
                qhi[i] += hi;
            }
            // Untracked materials' bounds do not enter the LP; their arrivals are left out.
            let part = &mut parts[b];
            bounds_step(&part.p.instance.model.belt, n, l, &qlo, &qhi, &mut part.sb, &mut scratch[b]);
        }
    }
    for part in &mut parts {
        part.pattern = Pattern::of(&part.cols, &part.sb);
    }
    // Assembly: count, then fill.
    let mut counting = Sink::counting();
    let n_eq = emit_all(model, &parts, &inflows, &inflow_at, tracked.len(), &mut counting);
    let n_rows = counting.row;
    let mut asm = Assembly::new();
    asm.begin(n_rows, ncols);
    let mut sink = Sink::filling(&mut asm);
    emit_all(model, &parts, &inflows, &inflow_at, tracked.len(), &mut sink);
    for part in &parts {
        objective(&part.p, &part.lay, &part.cols, &part.pricing, &part.sb, &mut asm);
    }
    asm.constant += model.economics.tipping_fee * p.ext.iter().sum::<f64>();
    asm.finish();
    let (mut lo, mut hi) = (vec![0.0; ncols], vec![0.0; ncols]);
    for part in &parts {
        block_box(&part.p, &part.lay, &part.cols, &part.sb, &mut lo, &mut hi);
    }
    for v in &inflows {
        let (vl, vh) = widen(v.lo, v.hi);
        lo[v.col] = vl;
        hi[v.col] = vh;
        let (rl, rh) = parts[v.b].sb.r[v.l];
        for j in 0..parts[v.b].cols.n_shares() {
            let (al, ah) = share_bounds(j, rl, rh);
            let c = [vl * al, vl * ah, vh * al, vh * ah];
            lo[v.col + 1 + j] = c.iter().fold(f64::INFINITY, |x, y| x.min(*y));
            hi[v.col + 1 + j] = c.iter().fold(f64::NEG_INFINITY, |x, y| x.max(*y));
        }
    }
    let size = (ncols, n_rows, asm.nnz());
    let st = clarabel_settings(settings.tol, settings.max_iterations, settings.time_limit_s, false);
    let mut ipm = Ipm::new(n_eq, n_rows, st);
    let res = ipm.solve(&asm, &lo, &hi, settings.time_limit_s);
    let Some(safe) = res.safe_min else {
        return Err(Error::Failed(format!("clarabel returned no finite dual point ({:?})", res.status)));
    };
    let raw = asm.constant - safe;
    let mut bound = raw + settings.margin * (1.0 + raw.abs());
    if res.status == SolverStatus::Solved && res.obj_dual.is_finite() {
        // As for one belt (`RelaxationLp::solve`): the converged dual objective with a
        // margin of ten tolerances when that is the tighter.
        let dual = asm.constant - res.obj_dual;
        bound = bound.min(dual + settings.margin.max(10.0 * settings.tol) * (1.0 + dual.abs()));
    }
    // The relaxation's speeds as a plan.
    let mut speeds = vec![0.0; nb * t];
    let mut plan = vec![0.0; nb * t];
    for (b, part) in parts.iter().enumerate() {
        let r = &mut speeds[b * t..(b + 1) * t];
        r[0] = part.p.instance.start.r;
        for l in 1..t {
            let x = ipm.x.get(part.cols.r(l)).copied().unwrap_or(r[0]);
            r[l] = if x.is_finite() { x.clamp(part.sb.r[l].0, part.sb.r[l].1) } else { part.sb.r[l].0 };
        }
        plan[b * t..(b + 1) * t].copy_from_slice(&plan_of(&part.p, r));
    }
    let mut ws = NetWorkspace::new(model, t);
    let plan_value = net_rollout(model, &p.start, &plan, &p.ext, &mut ws);
    Ok(NetBound {
        bound,
        status: res.status,
        iterations: res.iterations,
        conic_seconds: res.seconds,
        seconds: t0.elapsed().as_secs_f64(),
        size,
        speeds,
        plan,
        plan_value,
    })
}

/// Every row of the network LP into `sink`: the blocks' equalities, the inflow
/// equalities, the blocks' inequalities, the inflow shares' envelopes. Returns the
/// number of equalities.
fn emit_all(model: &NetModel, parts: &[Part], inflows: &[Inflow], inflow_at: &[Vec<Option<usize>>], ntr: usize, sink: &mut Sink) -> usize {
    for (b, part) in parts.iter().enumerate() {
        let at = &inflow_at[b];
        let na = part.cols.n_shares();
        let y = |l: usize, k: usize, j: usize| -> Option<usize> {
            let v = at[l * ntr + k]?;
            (j < na).then(|| inflows[v].col + 1 + j)
        };
        emit_eq(&part.p, &part.lay, &part.cols, sink, &y);
    }
    sink.family("network inflow (v = fraction x source stream, sum_j y_j = v)");
    for v in inflows {
        let i = parts[v.b].lay.tracked[v.k];
        sink.e(v.col, 1.0);
        for a in &v.arrivals {
            let edge = &model.edges[a.edge];
            let f = edge.fraction[i];
            match edge.source {
                Source::Discharge(s) => {
                    let c = &parts[s].cols;
                    let m = parts[s].lay.m;
                    let (s_lo, s_hi) = c.shifts();
                    for sh in s_lo..=s_hi {
                        for j in m.saturating_sub(sh)..m {
                            sink.e(c.z(a.from_step, sh, v.k, j), -f);
                        }
                    }
                }
                Source::Station(s, st) => {
                    let c = &parts[s].cols;
                    let (_, first, end, _) = parts[s].lay.stations[st];
                    for j in first..end {
                        sink.e(c.p(a.from_step, st, first, j), -f);
                    }
                }
            }
        }
        sink.end(0.0);
        for j in 0..parts[v.b].cols.n_shares() {
            sink.e(v.col + 1 + j, 1.0);
        }
        sink.e(v.col, -1.0);
        sink.end(0.0);
    }
    let n_eq = sink.row;
    for part in parts {
        emit_ineq(&part.p, &part.lay, &part.cols, &part.pattern, &part.sb, sink);
    }
    sink.family("McCormick of the inflow shares y_j = v a_j");
    for v in inflows {
        let c = &parts[v.b].cols;
        let (rl, rh) = parts[v.b].sb.r[v.l];
        let (vl, vh) = widen(v.lo, v.hi);
        for j in 0..c.n_shares() {
            let (al, ah) = share_bounds(j, rl, rh);
            let (y, vc, a) = (v.col + 1 + j, v.col, c.a(v.l, j));
            // y >= al v + vl a - al vl,  y >= ah v + vh a - ah vh
            for (av, aa, rhs) in [(al, vl, al * vl), (ah, vh, ah * vh)] {
                sink.e(vc, av);
                sink.e(a, aa);
                sink.e(y, -1.0);
                sink.end(rhs);
            }
            // y <= ah v + vl a - ah vl,  y <= al v + vh a - al vh
            for (av, aa, rhs) in [(ah, vl, ah * vl), (al, vh, al * vh)] {
                sink.e(y, 1.0);
                sink.e(vc, -av);
                sink.e(a, -aa);
                sink.end(-rhs);
            }
        }
    }
    n_eq
}
