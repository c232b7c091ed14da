//! The LP's rows (equalities, then inequalities), the pattern of rows fixed at the first
//! solve, and the widening of interval bounds before they enter the LP.

use super::cols::Cols;
use super::objective::cost_rows;
use super::sink::Sink;
use crate::model::InfeedMode;
use crate::mpc::Problem;
use crate::solvers::relaxation::intervals::{share_bounds, weight_bounds, StateBounds};
use crate::solvers::scp::lin::Layout;

/// Relative widening of every interval bound before it enters the LP, so that a box
/// shrunk to a point (where the bounds pin the true trajectory) keeps a strict interior
/// despite rounding (dimensionless).
const WIDEN: f64 = 1e-9;

/// [`weight_bounds`] widened inside `[0, 1]`.
#[inline]
pub(super) fn widen_weights((lo, hi): (f64, f64)) -> (f64, f64) {
    ((lo - WIDEN).max(0.0), (hi + WIDEN).min(1.0))
}

/// `[lo, hi]` widened by [`WIDEN`].
#[inline]
pub(crate) fn widen(lo: f64, hi: f64) -> (f64, f64) {
    (lo - WIDEN * (1.0 + lo.abs()), hi + WIDEN * (1.0 + hi.abs()))
}

/// Which rows the LP's pattern holds, fixed at its first solve. Rows left out are implied
/// there (`formulations/CONVEX.md`, "Rows left out"); leaving a row out anywhere else only
/// loosens a node's bound, never invalidates it.
#[derive(Clone, Debug, Default)]
pub(crate) struct Pattern {
    /// Per step `l = 1..T-1` and shift: whether the two McCormick rows of `z = w x` that
    /// use `w`'s upper bound are emitted (left out when that bound is 1 or 0).
    upper: Vec<bool>,
    /// Whether the bounds of the states `x_l`, `l < T`, are emitted (implied by the
    /// McCormick rows and `sum_s z = x` when the weights' lower bounds sum below 1).
    state_rows: bool,
}

impl Pattern {
    /// The pattern of the box `sb`.
    pub(crate) fn of(c: &Cols, sb: &StateBounds) -> Self {
        let mut upper = Vec::with_capacity(c.nd * c.ns());
        for l in 1..=c.nd {
            let (rl, rh) = sb.r[l];
            for s in c.s_lo..=c.s_hi {
                let (_, wh) = widen_weights(weight_bounds(s, rl, rh));
                upper.push(wh > 0.0 && wh < 1.0);
            }
        }
        Pattern { upper, state_rows: true }
    }
}

/// Every row of the LP into `sink`, equalities first; returns the number of equalities.
pub(super) fn emit_rows(p: &Problem, lay: &Layout, c: &Cols, pat: &Pattern, sb: &StateBounds, sink: &mut Sink) -> usize {
    emit_eq(p, lay, c, sink, &|_, _, _| None);
    let n_eq = sink.row;
    emit_ineq(p, lay, c, pat, sb, sink);
    n_eq
}

/// The equality rows of one belt's block into `sink`. `inflow(l, k, j)` is the column, if
/// any, of a further infeed of tracked material `k` into volume `j` at step `l >= 1` that
/// the transport row adds (a network's inflow from other belts).
pub(crate) fn emit_eq(p: &Problem, lay: &Layout, c: &Cols, sink: &mut Sink, inflow: &dyn Fn(usize, usize, usize) -> Option<usize>) {
    let model = &p.instance.model;
    let belt = &model.belt;
    let metered = belt.infeed_mode == InfeedMode::Metered;
    let (n, m, t) = (lay.n, lay.m, lay.t);
    let (s_lo, s_hi, na) = (c.s_lo, c.s_hi, c.na);
    let r0 = p.instance.start.r;
    let (s0, f0) = (r0.floor() as usize, r0 - r0.floor());
    // --- equalities ---
    sink.family("speed as a convex combination (sum w = 1, sum s w = r, sum a = 1)");
    for l in 1..t {
        if na > 0 {
            for j in 0..na {
                sink.e(c.a(l, j), 1.0);
            }
            sink.end(1.0);
        }
        for s in s_lo..=s_hi {
            sink.e(c.w(l, s), 1.0);
        }
        sink.end(1.0);
        for s in s_lo..=s_hi {
            sink.e(c.w(l, s), s as f64);
        }
        sink.e(c.r(l), -1.0);
        sink.end(0.0);
    }
    for (k, &i) in lay.tracked.iter().enumerate() {
        let q0 = p.inflow()[i];
        // Upstream density of the known first step (DESIGN.md section 2).
        let up0 = belt.infeed_mode.feed(r0, q0).0;
        for j in 0..m {
            let src = |d: usize| if j >= d { p.instance.start.x[i * m + j - d] } else { up0 };
            let mut v = (1.0 - f0) * src(s0) + if f0 > 0.0 { f0 * src(s0 + 1) } else { 0.0 };
            if metered && r0 == 0.0 && j == 0 {
                v += q0;
            }
            sink.family("exact first step (xt_0)");
            sink.e(c.xt(0, k, j), 1.0);
            sink.end(v);
        }
        for l in 1..t {
            let q = p.inflow()[l * n + i];
            for j in 0..m {
                sink.family("sum_s z = x");
                for s in s_lo..=s_hi {
                    sink.e(c.z(l, s, k, j), 1.0);
                }
                sink.e(c.x(l, k, j), -1.0);
                sink.end(0.0);
                sink.family("transport (xt from z and the infeed)");
                sink.e(c.xt(l, k, j), 1.0);
                for s in s_lo..=s_hi {
                    if j >= s {
                        sink.e(c.z(l, s, k, j - s), -1.0);
                    } else if !metered {
                        sink.e(c.w(l, s), -q);
                    }
                }
                if j < na {
                    sink.e(c.a(l, j), -q);
                }
                if let Some(y) = inflow(l, k, j) {
                    sink.e(y, -1.0);
                }
                sink.end(0.0);
            }
        }
        sink.family("mass balance (x_{l+1} = xt - picks)");
        for l in 0..t {
            for j in 0..m {
                sink.e(c.x(l + 1, k, j), 1.0);
                sink.e(c.xt(l, k, j), -1.0);
                for st in lay.covering(i, j) {
                    sink.e(c.p(l, st, lay.stations[st].1, j), 1.0);
                }
                sink.end(0.0);
            }
        }
    }
}

/// The inequality rows of one belt's block into `sink` (after every block's equalities),
/// the operating costs' cuts last.
pub(crate) fn emit_ineq(p: &Problem, lay: &Layout, c: &Cols, pat: &Pattern, sb: &StateBounds, sink: &mut Sink) {
    let belt = &p.instance.model.belt;
    let (n, m, t) = (lay.n, lay.m, lay.t);
    let nm = n * m;
    let (s_lo, s_hi, na) = (c.s_lo, c.s_hi, c.na);
    let r0 = p.instance.start.r;
    // --- inequalities (`A x <= b`) ---
    for l in 1..t {
        let (rl, rh) = sb.r[l];
        sink.family("weight and speed bounds");
        for s in s_lo..=s_hi {
            let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
            sink.e(c.w(l, s), -1.0);
            sink.end(-wl);
            sink.e(c.w(l, s), 1.0);
            sink.end(wh);
        }
        sink.e(c.r(l), 1.0);
        sink.end(rh);
        sink.e(c.r(l), -1.0);
        sink.end(-rl);
        sink.family("metered shares (bounds, McCormick of a r)");
        for j in 0..na {
            // v = a r = sum_{s > j} w_s, a in [a_lo, a_hi], r in [rl, rh].
            let (alo, ahi) = share_bounds(j, rl, rh);
            let (a, r) = (c.a(l, j), c.r(l));
            sink.e(a, 1.0);
            sink.end(ahi);
            sink.e(a, -1.0);
            sink.end(-alo);
            let v = |sink: &mut Sink, sign: f64| {
                for s in s_lo.max(j + 1)..=s_hi {
                    sink.e(c.w(l, s), sign);
                }
            };
            // v >= alo r + rl a - alo rl,  v >= ahi r + rh a - ahi rh
            sink.e(r, alo);
            sink.e(a, rl);
            v(sink, -1.0);
            sink.end(alo * rl);
            sink.e(r, ahi);
            sink.e(a, rh);
            v(sink, -1.0);
            sink.end(ahi * rh);
            // v <= ahi r + rl a - ahi rl,  v <= alo r + rh a - alo rh
            sink.e(r, -ahi);
            sink.e(a, -rl);
            v(sink, 1.0);
            sink.end(-ahi * rl);
            sink.e(r, -alo);
            sink.e(a, -rh);
            v(sink, 1.0);
            sink.end(-alo * rh);
        }
    }
    sink.family("rate limits");
    for l in 0..c.nd {
        // u_min <= r_{l+1} - r_l <= u_max
        let (mut b1, mut b2) = (belt.u_max, -belt.u_min);
        sink.e(c.r(l + 1), 1.0);
        if l == 0 {
            b1 += r0;
        } else {
            sink.e(c.r(l), -1.0);
        }
        sink.end(b1);
        sink.e(c.r(l + 1), -1.0);
        if l == 0 {
            b2 -= r0;
        } else {
            sink.e(c.r(l), 1.0);
        }
        sink.end(b2);
    }
    for (k, &i) in lay.tracked.iter().enumerate() {
        for l in 1..=t {
            let (rl, rh) = if l < t { sb.r[l] } else { (0.0, 0.0) };
            for j in 0..m {
                let (xl, xh) = widen(sb.lo[l * nm + i * m + j], sb.hi[l * nm + i * m + j]);
                let x = c.x(l, k, j);
                sink.family("state bounds (x in [lo, hi])");
                if l == t || pat.state_rows {
                    sink.e(x, 1.0);
                    sink.end(xh);
                    sink.e(x, -1.0);
                    sink.end(-xl);
                }
                if l < t {
                    for s in s_lo..=s_hi {
                        let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
                        let (z, w) = (c.z(l, s, k, j), c.w(l, s));
                        // McCormick on z = w x, w in [wl, wh], x in [xl, xh].
                        sink.family("McCormick of z = w x with w's lower bound");
                        sink.e(x, wl);
                        sink.e(w, xl);
                        sink.e(z, -1.0);
                        sink.end(wl * xl);
                        if pat.upper[(l - 1) * c.ns() + s - s_lo] {
                            sink.family("McCormick of z = w x with w's upper bound");
                            sink.e(x, wh);
                            sink.e(w, xh);
                            sink.e(z, -1.0);
                            sink.end(wh * xh);
                            sink.e(z, 1.0);
                            sink.e(x, -wh);
                            sink.e(w, -xl);
                            sink.end(-wh * xl);
                        }
                        sink.family("McCormick of z = w x with w's lower bound");
                        sink.e(z, 1.0);
                        sink.e(x, -wl);
                        sink.e(w, -xh);
                        sink.end(-wl * xh);
                    }
                }
            }
        }
    }
    let n_st = lay.stations.len();
    for l in 0..t {
        let mut off = l * c.per_pick;
        for (st, s) in lay.stations.iter().enumerate() {
            sink.family("pick bounds and station totals");
            for j in s.1..s.2 {
                let (plo, phi) = widen(sb.pick[off].0, sb.pick[off].1);
                off += 1;
                let col = c.p(l, st, s.1, j);
                sink.e(col, -1.0);
                sink.end(-plo);
                sink.e(col, 1.0);
                sink.end(phi);
            }
            let (tlo, thi) = widen(sb.pick_total[l * n_st + st].0, sb.pick_total[l * n_st + st].1);
            for j in s.1..s.2 {
                sink.e(c.p(l, st, s.1, j), 1.0);
            }
            sink.end(thi.min(s.3));
            for j in s.1..s.2 {
                sink.e(c.p(l, st, s.1, j), -1.0);
            }
            sink.end(-tlo);
        }
        sink.family("proportional picking (M, McCormick of pi M)");
        for (st, s) in lay.stations.iter().enumerate() {
            proportional_pick_rows(lay, c, sb, l, st, s, sink);
        }
        sink.family("picks within the carried content");
        for (k, &i) in lay.tracked.iter().enumerate() {
            if !lay.targeted[i] {
                continue;
            }
            let (a, b) = lay.window[i];
            for j in a..b {
                let mut any = false;
                for st in lay.covering(i, j) {
                    sink.e(c.p(l, st, lay.stations[st].1, j), 1.0);
                    any = true;
                }
                if any {
                    sink.e(c.xt(l, k, j), -1.0);
                    sink.end(0.0);
                }
            }
        }
    }
    cost_rows(p, c, sb, sink);
}

/// The proportional rule of station `st` at step `l` as McCormick envelopes. With `c_j`
/// what the station sees in volume `j` (the step's content minus the picks of the
/// stations listed before it), its load `L = sum_j c_j` and `M = max(L, gamma)`, the rule
/// picks `pi_j = c_j min(1, gamma / L)`, that is `pi_j M = gamma c_j` exactly. `M` is
/// relaxed to its convex hull over `L in [L_lo, L_hi]` (`M >= L`, `M >= gamma`, below the
/// secant), and the product `pi_j M` by its envelopes over `pi_j in [p_lo, p_hi]`,
/// `M in [M_lo, M_hi]`; the error of both shrinks with the square of the box.
fn proportional_pick_rows(lay: &Layout, c: &Cols, sb: &StateBounds, l: usize, st: usize, s: &(usize, usize, usize, f64), sink: &mut Sink) {
    let (mat, first, end, cap) = *s;
    let k = lay.tracked.iter().position(|&i| i == mat).expect("a targeted material is tracked");
    let mm = c.mm(l, st);
    // c_j as entries: xt_j minus the picks of the earlier stations of the same material
    // covering j (coefficient `f`).
    let seen = |sink: &mut Sink, j: usize, f: f64| {
        sink.e(c.xt(l, k, j), f);
        for (o, so) in lay.stations[..st].iter().enumerate() {
            if so.0 == mat && so.1 <= j && j < so.2 {
                sink.e(c.p(l, o, so.1, j), -f);
            }
        }
    };
    let (llo, lhi) = widen(sb.load[l * c.n_st + st].0, sb.load[l * c.n_st + st].1);
    let (llo, lhi) = (llo.max(0.0), lhi.max(0.0));
    let (mlo, mhi) = (llo.max(cap), lhi.max(cap));
    // M >= L
    for j in first..end {
        seen(sink, j, 1.0);
    }
    sink.e(mm, -1.0);
    sink.end(0.0);
    // M >= gamma
    sink.e(mm, -1.0);
    sink.end(-cap);
    // M <= M_lo + slope (L - L_lo)
    let slope = if lhi - llo > 1e-12 { (mhi - mlo) / (lhi - llo) } else { 0.0 };
    sink.e(mm, 1.0);
    for j in first..end {
        seen(sink, j, -slope);
    }
    sink.end(if slope > 0.0 { mlo - slope * llo } else { mhi });
    let off = l * c.per_pick + c.pick_off[st];
    for j in first..end {
        let (plo, phi) = widen(sb.pick[off + j - first].0, sb.pick[off + j - first].1);
        let p = c.p(l, st, first, j);
        // gamma c_j = pi_j M, pi in [plo, phi], M in [mlo, mhi]:
        // >= plo M + mlo pi - plo mlo,  >= phi M + mhi pi - phi mhi
        // <= phi M + mlo pi - phi mlo,  <= plo M + mhi pi - plo mhi
        for (a_m, a_p, rhs, sign) in
            [(plo, mlo, plo * mlo, 1.0), (phi, mhi, phi * mhi, 1.0), (phi, mlo, phi * mlo, -1.0), (plo, mhi, plo * mhi, -1.0)]
        {
            // sign = 1: a_m M + a_p pi - gamma c_j <= rhs;  sign = -1: gamma c_j - a_m M - a_p pi <= -rhs
            sink.e(mm, sign * a_m);
            sink.e(p, sign * a_p);
            seen(sink, j, -sign * cap);
            sink.end(sign * rhs);
        }
    }
}

/// The load station `st` sees at step `l` as the LP writes it, into `terms` as `(column,
/// coefficient)`: `sum_j c_j` with `c_j = xt_l[k][j]` minus the picks of the stations listed
/// before it of the same material covering `j` (the left side of `M >= L` in
/// [`proportional_pick_rows`]).
pub(super) fn load_terms(lay: &Layout, c: &Cols, l: usize, st: usize, terms: &mut Vec<(usize, f64)>) {
    let (mat, first, end, _) = lay.stations[st];
    let Some(k) = lay.tracked.iter().position(|&i| i == mat) else { return };
    for j in first..end {
        terms.push((c.xt(l, k, j), 1.0));
        for (o, so) in lay.stations[..st].iter().enumerate() {
            if so.0 == mat && so.1 <= j && j < so.2 {
                terms.push((c.p(l, o, so.1, j), -1.0));
            }
        }
    }
}
