//! Interval bounds of the relaxation: the speed interval of every step (the reachable
//! set intersected with a branch-and-bound node's box, made consistent with the rate
//! limits), and the states and picks over every plan whose speeds lie in those
//! intervals (DESIGN.md section 2.5, `formulations/CONVEX.md`).
//!
//! Every map of a step is monotone in the state, and for fixed source values the
//! transported content is piecewise linear in the speed with breakpoints at the whole
//! numbers. So over `r` in `[a, b]` the content of a volume lies between the least value
//! of the interpolation of the sources' lower bounds at `a`, `b` and the whole numbers
//! between them, and the largest value of the interpolation of their upper bounds there.
//! At a point interval the bounds are the true trajectory, which is what lets
//! branch-and-bound close its gap.

#![allow(clippy::needless_range_loop)] // index-heavy numeric code reads clearer with indices

use crate::model::{discharged, Belt, InfeedMode};
use crate::mpc::Problem;

/// Speed interval `[lo, hi]` of every step `l = 0..T` (volumes per step); `r_0` is the
/// start's speed.
#[derive(Clone, Debug, PartialEq)]
pub struct SpeedBox {
    /// `(lo, hi)` of each step.
    pub r: Vec<(f64, f64)>,
}

impl SpeedBox {
    /// The reachable set: `r_l in [max(r_min, r_0 + l u_min), min(r_max, r_0 + l u_max)]`.
    pub fn reachable(p: &Problem) -> Self {
        let b = &p.instance.model.belt;
        let r0 = p.instance.start.r;
        let t = p.n_vars();
        let r = (0..t).map(|l| ((r0 + l as f64 * b.u_min).max(b.r_min).min(r0), (r0 + l as f64 * b.u_max).min(b.r_max).max(r0))).collect();
        let mut sb = SpeedBox { r };
        sb.r[0] = (r0, r0);
        sb
    }

    /// Intersects step `l`'s interval with `[lo, hi]` (a branch).
    pub fn restrict(&mut self, l: usize, lo: f64, hi: f64) {
        let (a, b) = self.r[l];
        self.r[l] = (a.max(lo), b.min(hi));
    }

    /// Makes the intervals consistent with the rate limits `u_min <= r_{l+1} - r_l <=
    /// u_max` (a forward then a backward pass: on a chain of difference constraints that
    /// leaves every point of every interval on some feasible speed path). Returns false
    /// when an interval is empty (no plan has its speeds in the box).
    pub fn propagate(&mut self, p: &Problem) -> bool {
        let b = &p.instance.model.belt;
        let t = self.r.len();
        for l in 1..t {
            let (plo, phi) = self.r[l - 1];
            let (lo, hi) = self.r[l];
            self.r[l] = (lo.max(plo + b.u_min), hi.min(phi + b.u_max));
        }
        for l in (0..t.saturating_sub(1)).rev() {
            let (nlo, nhi) = self.r[l + 1];
            let (lo, hi) = self.r[l];
            self.r[l] = (lo.max(nlo - b.u_max), hi.min(nhi - b.u_min));
        }
        self.r.iter().all(|(lo, hi)| lo <= hi)
    }

    /// Whether the speeds `r_0..r_{T-1}` lie in the box (within `tol`).
    pub fn contains(&self, r: &[f64], tol: f64) -> bool {
        r.iter().zip(&self.r).all(|(v, (lo, hi))| *v >= lo - tol && *v <= hi + tol)
    }
}

/// Bounds of the hat weight `w_s(r) = max(0, 1 - |r - s|)` of shift `s` over `r` in
/// `[a, b]`: the weight the interpolated shift gives `s` (it is unimodal, so its least
/// value is at an end and its largest at `s` if inside, else at an end).
pub fn weight_bounds(s: usize, a: f64, b: f64) -> (f64, f64) {
    let hat = |r: f64| (1.0 - (r - s as f64).abs()).max(0.0);
    let lo = hat(a).min(hat(b));
    let hi = if (a..=b).contains(&(s as f64)) { 1.0 } else { hat(a).max(hat(b)) };
    (lo, hi)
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
pub fn share_bounds(j: usize, rl: f64, rh: f64) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for r in [rl, rh, j as f64, j as f64 + 1.0, 1.0] {
        if r >= rl && r <= rh {
            let a = metered_share(j, r);
            lo = lo.min(a);
            hi = hi.max(a);
        }
    }
    (lo, hi)
}

/// Bounds `[lo, hi]` of the post-pick state before each step over every plan in a
/// [`SpeedBox`] (`(T+1) * n*m` each), of each station's per-volume picks and of its
/// total pick per step.
#[derive(Clone, Debug, Default)]
pub struct StateBounds {
    /// Lower bounds (units), step-major, material-major inside a step.
    pub lo: Vec<f64>,
    /// Upper bounds (units).
    pub hi: Vec<f64>,
    /// Speed interval `[r_lo, r_hi]` of each step `l = 0..T` (volumes per step).
    pub r: Vec<(f64, f64)>,
    /// Per-volume picks `(lo, hi)` (units), step-major, then station by station over
    /// the station's volumes (`T * sum_k |alpha_k|`).
    pub pick: Vec<(f64, f64)>,
    /// Total pick `(lo, hi)` of each station and step (`T * stations`, units).
    pub pick_total: Vec<(f64, f64)>,
    /// Load `(lo, hi)` each station sees at each step (`T * stations`, units): what is in
    /// its volumes after the stations listed before it picked.
    pub load: Vec<(f64, f64)>,
}

/// Interval propagation of DESIGN.md section 2 over all reachable plans.
pub fn state_bounds(p: &Problem) -> StateBounds {
    let mut sb = SpeedBox::reachable(p);
    sb.propagate(p);
    let mut out = StateBounds::default();
    state_bounds_in(p, &sb, &mut out);
    out
}

/// Candidate speeds of `[a, b]` where a piecewise-linear function of `r` with breakpoints
/// at whole numbers takes its extremes: `a`, `b` and the whole numbers between.
fn candidates(a: f64, b: f64, out: &mut Vec<f64>) {
    out.clear();
    out.push(a);
    let mut k = a.floor() + 1.0;
    while k < b {
        out.push(k);
        k += 1.0;
    }
    if b > a {
        out.push(b);
    }
}

/// Interval propagation over the plans in `sb` (already [`SpeedBox::propagate`]d), into
/// `out` (reusing its memory).
pub fn state_bounds_in(p: &Problem, sb: &SpeedBox, out: &mut StateBounds) {
    state_bounds_clamped(p, sb, None, out);
}

/// [`state_bounds_in`] with each station's load at each step also cut to `loads` (`T *
/// stations` intervals, units, as [`StateBounds::load`]; for instance from
/// [`super::RelaxationLp::obbt_loads`]): the picks and the states after every cut load are
/// propagated from the cut interval, so the later steps tighten too. Returns false when a
/// cut leaves a load's interval empty (no plan of the box has its loads in `loads`); the
/// bounds are then still written, with that load at the cut's lower end.
pub fn state_bounds_clamped(p: &Problem, sb: &SpeedBox, loads: Option<&[(f64, f64)]>, out: &mut StateBounds) -> bool {
    let model = &p.instance.model;
    let (n, t) = (model.n_materials(), p.n_vars());
    let mut scratch = BoundsScratch::default();
    bounds_begin(&model.belt, n, &p.instance.start.x, sb, t, out, &mut scratch);
    let mut nonempty = true;
    for l in 0..t {
        let q = &p.inflow()[l * n..(l + 1) * n];
        nonempty &= bounds_step_clamped(&model.belt, n, l, q, q, loads, out, &mut scratch);
    }
    nonempty
}

/// Working memory of [`bounds_step`].
#[derive(Clone, Debug, Default)]
pub(crate) struct BoundsScratch {
    tlo: Vec<f64>,
    thi: Vec<f64>,
    cand: Vec<f64>,
}

/// Sizes `out` for `t` steps of `belt` (`n` materials) from the start content `x0` over
/// the speeds of `sb`, and sets the bounds before step 0 to `x0`.
pub(crate) fn bounds_begin(belt: &Belt, n: usize, x0: &[f64], sb: &SpeedBox, t: usize, out: &mut StateBounds, scratch: &mut BoundsScratch) {
    let m = belt.volumes;
    let nm = n * m;
    let per_pick: usize = belt.stations.iter().map(|s| s.end - s.first).sum();
    out.lo.clear();
    out.lo.resize((t + 1) * nm, 0.0);
    out.hi.clear();
    out.hi.resize((t + 1) * nm, 0.0);
    out.pick.clear();
    out.pick.resize(t * per_pick, (0.0, 0.0));
    out.pick_total.clear();
    out.pick_total.resize(t * belt.stations.len(), (0.0, 0.0));
    out.load.clear();
    out.load.resize(t * belt.stations.len(), (0.0, 0.0));
    out.r.clear();
    out.r.extend_from_slice(&sb.r);
    out.lo[..nm].copy_from_slice(x0);
    out.hi[..nm].copy_from_slice(x0);
    scratch.tlo.clear();
    scratch.tlo.resize(nm, 0.0);
    scratch.thi.clear();
    scratch.thi.resize(nm, 0.0);
    scratch.cand.clear();
    scratch.cand.reserve(m + 2);
}

/// One step `l` of the interval propagation ([`bounds_begin`] first, then the steps in
/// order): the bounds before step `l + 1`, and the step's picks and loads, from those
/// before step `l` with the step's infeed of each material in `[q_lo, q_hi]` (per-step
/// units as [`Belt::step`] takes them; equal ends for a known infeed).
pub(crate) fn bounds_step(belt: &Belt, n: usize, l: usize, q_lo: &[f64], q_hi: &[f64], out: &mut StateBounds, scratch: &mut BoundsScratch) {
    bounds_step_clamped(belt, n, l, q_lo, q_hi, None, out, scratch);
}

/// [`bounds_step`] with the step's loads cut to `loads` (`T * stations`, see
/// [`state_bounds_clamped`]); false when a cut interval is empty.
#[allow(clippy::too_many_arguments)]
fn bounds_step_clamped(
    belt: &Belt,
    n: usize,
    l: usize,
    q_lo: &[f64],
    q_hi: &[f64],
    loads: Option<&[(f64, f64)]>,
    out: &mut StateBounds,
    scratch: &mut BoundsScratch,
) -> bool {
    let mut nonempty = true;
    let b = belt;
    let m = b.volumes;
    let nm = n * m;
    let per_pick: usize = b.stations.iter().map(|s| s.end - s.first).sum();
    let BoundsScratch { tlo, thi, cand } = scratch;
    let metered = b.infeed_mode == InfeedMode::Metered;
    {
        let (ra, rb) = out.r[l];
        candidates(ra, rb, cand);
        let (xlo, rest) = out.lo[l * nm..].split_at_mut(nm);
        let (xhi, _) = out.hi[l * nm..].split_at_mut(nm);
        let _ = rest;
        for i in 0..n {
            let (qa, qb) = (q_lo[i], q_hi[i]);
            // The source of the interpolation left of volume 0: the hopper's density
            // (metered: the feed is added apart, by its share).
            let (up_lo, up_hi) = if metered { (0.0, 0.0) } else { (qa, qb) };
            for j in 0..m {
                let (mut a, mut c) = (f64::INFINITY, f64::NEG_INFINITY);
                for &r in cand.iter() {
                    let s = r.floor() as isize;
                    let f = r - s as f64;
                    let src = |d: isize, v: &[f64], up: f64| {
                        let k = j as isize - d;
                        if k < 0 {
                            up
                        } else {
                            v[i * m + k as usize]
                        }
                    };
                    let g = |v: &[f64], up: f64| (1.0 - f) * src(s, v, up) + if f > 0.0 { f * src(s + 1, v, up) } else { 0.0 };
                    a = a.min(g(xlo, up_lo));
                    c = c.max(g(xhi, up_hi));
                }
                if metered {
                    let (alo, ahi) = share_bounds(j, ra, rb);
                    a += qa * alo;
                    c += qb * ahi;
                }
                tlo[i * m + j] = a.max(0.0);
                thi[i * m + j] = c.max(0.0);
            }
        }
        let mut off = l * per_pick;
        for (k, st) in b.stations.iter().enumerate() {
            let base = st.material * m;
            let mut load_lo: f64 = (st.first..st.end).map(|j| tlo[base + j]).sum();
            let mut load_hi: f64 = (st.first..st.end).map(|j| thi[base + j]).sum();
            if let Some(&(cl, ch)) = loads.and_then(|v| v.get(l * b.stations.len() + k)) {
                load_lo = load_lo.max(cl);
                load_hi = load_hi.min(ch);
                if load_lo > load_hi {
                    nonempty = false;
                    load_hi = load_lo;
                }
            }
            // Left on the belt: `x max(0, 1 - gamma / load)`, nondecreasing in the load;
            // picked per volume: `x min(1, gamma / load)`, nonincreasing in it.
            let keep = |load: f64| if load > st.capacity { 1.0 - st.capacity / load } else { 0.0 };
            let take = |load: f64| if load > st.capacity { st.capacity / load } else { 1.0 };
            let (keep_lo, keep_hi) = (keep(load_lo), keep(load_hi));
            let (take_lo, take_hi) = (take(load_hi), take(load_lo));
            for j in st.first..st.end {
                out.pick[off] = (tlo[base + j] * take_lo, thi[base + j] * take_hi);
                off += 1;
                tlo[base + j] *= keep_lo;
                thi[base + j] *= keep_hi;
            }
            out.pick_total[l * b.stations.len() + k] = (load_lo.min(st.capacity), load_hi.min(st.capacity));
            out.load[l * b.stations.len() + k] = (load_lo, load_hi);
        }
        out.lo[(l + 1) * nm..(l + 2) * nm].copy_from_slice(tlo);
        out.hi[(l + 1) * nm..(l + 2) * nm].copy_from_slice(thi);
    }
    nonempty
}

/// Bounds `(lo, hi)` of what `belt` discharges of material `i` in step `l` over the
/// plans of `out` (after [`bounds_step`] of step `l - 1`): the discharge is monotone in
/// the content and piecewise linear in the speed with breakpoints at whole numbers, so its
/// extremes are at the candidates of the step's speed interval, on the content's bounds.
pub(crate) fn discharge_bounds(belt: &Belt, n: usize, l: usize, i: usize, out: &StateBounds, cand: &mut Vec<f64>) -> (f64, f64) {
    let m = belt.volumes;
    let nm = n * m;
    let (ra, rb) = out.r[l];
    candidates(ra, rb, cand);
    let xlo = &out.lo[l * nm + i * m..l * nm + (i + 1) * m];
    let xhi = &out.hi[l * nm + i * m..l * nm + (i + 1) * m];
    let (mut a, mut c) = (f64::INFINITY, f64::NEG_INFINITY);
    for &r in cand.iter() {
        let s = r.floor() as usize;
        let f = r - s as f64;
        a = a.min(discharged(xlo, s, f));
        c = c.max(discharged(xhi, s, f));
    }
    (a.max(0.0), c.max(0.0))
}
