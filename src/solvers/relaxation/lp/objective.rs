//! The LP's objective: the value of picks, discharge and infeed, and the operating costs as
//! epigraph columns above tangent cuts.

use super::cols::{Cols, Pricing};
use super::rows::widen;
use super::sink::Sink;
use crate::model::InfeedMode;
use crate::mpc::{OperatingCosts, Problem};
use crate::solvers::relaxation::intervals::StateBounds;
use crate::solvers::scp::lin::Layout;
use crate::solvers::scp::sparse::Assembly;

/// The objective of one belt's block into `asm` (`q = -value coefficients`, the constant of
/// the exact first step), priced by `pricing`, with the operating costs of `p` over the
/// speeds of `sb`.
pub(crate) fn objective(p: &Problem, lay: &Layout, c: &Cols, pricing: &Pricing, sb: &StateBounds, asm: &mut Assembly) {
    {
        let model = &p.instance.model;
        let econ = &model.economics;
        let metered = model.belt.infeed_mode == InfeedMode::Metered;
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let r0 = p.instance.start.r;
        let (s0, f0) = (r0.floor() as usize, r0 - r0.floor());
        for l in 0..t {
            for (st, s) in lay.stations.iter().enumerate() {
                for j in s.1..s.2 {
                    asm.q[c.p(l, st, s.1, j)] -= pricing.station[st];
                }
            }
            let phi: f64 = p.inflow()[l * n..(l + 1) * n].iter().sum();
            if !pricing.tipping {
                continue;
            }
            if metered {
                // A metered feeder delivers `q` whatever the speed.
                asm.constant += econ.tipping_fee * phi;
            } else if l == 0 {
                asm.constant += econ.tipping_fee * phi * r0;
            } else {
                asm.q[c.r(l)] -= econ.tipping_fee * phi;
            }
        }
        for (k, &i) in lay.tracked.iter().enumerate() {
            if lay.targeted[i] {
                let o = pricing.loss[i];
                // Step 0's discharge is exact.
                let x0 = &p.instance.start.x[i * m..(i + 1) * m];
                let out: f64 = (0..m)
                    .map(|j| x0[j] * ((1.0 - f0) * f64::from(u8::from(j + s0 >= m)) + f0 * f64::from(u8::from(j + s0 + 1 >= m))))
                    .sum();
                asm.constant -= o * out;
                for l in 1..t {
                    for s in c.s_lo..=c.s_hi {
                        for j in m.saturating_sub(s)..m {
                            asm.q[c.z(l, s, k, j)] += o;
                        }
                    }
                }
            }
            if let Some(w) = &p.instance.terminal {
                for j in 0..m {
                    asm.q[c.x(t, k, j)] -= w[i * m + j];
                }
            }
        }
    }
    if let Some(costs) = p.costs() {
        cost_objective(costs, p.instance.start.r, c, sb, asm);
    }
}

/// Tangent cuts per step of each convex cost (energy, wear) in the LP.
const COST_CUTS: usize = 7;

/// The `COST_CUTS` points spread over `[a, b]` (all `a` when `b <= a`).
#[inline]
fn cut_point(a: f64, b: f64, q: usize) -> f64 {
    if b > a {
        a + (b - a) * q as f64 / (COST_CUTS - 1) as f64
    } else {
        a
    }
}

/// Range of the speed change `r_l - r_{l-1}` over the box: within the rate limits and the
/// two steps' intervals.
fn change_range(u_min: f64, u_max: f64, sb: &StateBounds, l: usize) -> (f64, f64) {
    let (a, b) = sb.r[l];
    let (pa, pb) = sb.r[l - 1];
    let (lo, hi) = ((a - pb).max(u_min), (b - pa).min(u_max));
    if lo <= hi {
        (lo, hi)
    } else {
        (u_min, u_max)
    }
}

/// The operating costs' part of the objective: the energy of step 0 (at the known `r0`) as
/// a constant; of steps `1..T-1` as its epigraph column `E_l` (a quadratic term), as the
/// linear cost itself (none) or as its secant over the step's speeds (a concave one,
/// which lies below it there); the wear of each change as its epigraph column `W_l`.
fn cost_objective(costs: &OperatingCosts, r0: f64, c: &Cols, sb: &StateBounds, asm: &mut Assembly) {
    let [e0, e1, e2] = costs.energy;
    asm.constant -= costs.energy(r0).0;
    for l in 1..=c.nd {
        if let Some(ec) = c.e0 {
            asm.q[ec + l - 1] += 1.0;
        } else if e2 == 0.0 {
            asm.q[c.r(l)] += e1;
            asm.constant -= e0;
        } else {
            let (a, b) = sb.r[l];
            let slope = if b - a > 1e-12 { (costs.energy(b).0 - costs.energy(a).0) / (b - a) } else { 0.0 };
            asm.q[c.r(l)] += slope;
            asm.constant -= costs.energy(a).0 - slope * a;
        }
        if let Some(wc) = c.wr0 {
            asm.q[wc + l - 1] += 1.0;
        }
    }
}

/// The tangent cuts of the convex costs (after every other row): `E_l >= e(r_p) + e'(r_p)
/// (r_l - r_p)` at `COST_CUTS` points of the step's speed interval, and `W_l >= w (2 d_p
/// d - d_p^2)` with `d = r_l - r_{l-1}` at as many points of its range; each intercept
/// lowered by `1e-12 (1 + |value|)` for rounding. The true costs satisfy them (a convex
/// function lies above its tangents).
pub(super) fn cost_rows(p: &Problem, c: &Cols, sb: &StateBounds, sink: &mut Sink) {
    let Some(costs) = p.costs() else { return };
    let belt = &p.instance.model.belt;
    let r0 = p.instance.start.r;
    if let Some(ec) = c.e0 {
        sink.family("energy tangent cuts (E >= e(r_p) + e'(r_p)(r - r_p))");
        for l in 1..=c.nd {
            let (a, b) = sb.r[l];
            for q in 0..COST_CUTS {
                let rp = cut_point(a, b, q);
                let (e, de) = costs.energy(rp);
                // de r - E <= de rp - e
                sink.e(c.r(l), de);
                sink.e(ec + l - 1, -1.0);
                sink.end(de * rp - e + 1e-12 * (1.0 + e.abs()));
            }
        }
    }
    if let Some(wc) = c.wr0 {
        sink.family("wear tangent cuts (W >= w (2 d_p d - d_p^2))");
        let w = costs.wear;
        for l in 1..=c.nd {
            let (a, b) = change_range(belt.u_min, belt.u_max, sb, l);
            for q in 0..COST_CUTS {
                let dp = cut_point(a, b, q);
                // 2 w dp (r_l - r_{l-1}) - W <= w dp^2
                let g = 2.0 * w * dp;
                let mut rhs = w * dp * dp + 1e-12 * (1.0 + w * dp * dp);
                sink.e(c.r(l), g);
                if l == 1 {
                    rhs += g * r0;
                } else {
                    sink.e(c.r(l - 1), -g);
                }
                sink.e(wc + l - 1, -1.0);
                sink.end(rhs);
            }
        }
    }
}

/// The box of the cost columns over the true costs: `E_l` between the least and largest
/// energy over the step's speeds, `W_l` over its change's range.
pub(super) fn cost_box(p: &Problem, c: &Cols, sb: &StateBounds, lo: &mut [f64], hi: &mut [f64]) {
    let Some(costs) = p.costs() else { return };
    let belt = &p.instance.model.belt;
    if let Some(ec) = c.e0 {
        let [_, e1, e2] = costs.energy;
        for l in 1..=c.nd {
            let (a, b) = sb.r[l];
            let mut pts = [a, b, a];
            if e2 != 0.0 {
                pts[2] = (-e1 / (2.0 * e2)).clamp(a, b);
            }
            let vals = pts.map(|r| costs.energy(r).0);
            let (vl, vh) = widen(vals.iter().fold(f64::INFINITY, |x, v| x.min(*v)), vals.iter().fold(f64::NEG_INFINITY, |x, v| x.max(*v)));
            lo[ec + l - 1] = vl;
            hi[ec + l - 1] = vh;
        }
    }
    if let Some(wc) = c.wr0 {
        for l in 1..=c.nd {
            let (a, b) = change_range(belt.u_min, belt.u_max, sb, l);
            let least = if a <= 0.0 && b >= 0.0 { 0.0 } else { a.abs().min(b.abs()) };
            let most = a.abs().max(b.abs());
            let (vl, vh) = widen(costs.wear * least * least, costs.wear * most * most);
            lo[wc + l - 1] = vl;
            hi[wc + l - 1] = vh;
        }
    }
}
