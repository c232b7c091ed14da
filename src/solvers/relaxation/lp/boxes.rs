//! The box of every column over the true lifted trajectories of a node's plans (the safe
//! bound's `L`, `U`).

use super::cols::Cols;
use super::objective::cost_box;
use super::rows::{widen, widen_weights};
use crate::mpc::Problem;
use crate::solvers::relaxation::intervals::{share_bounds, weight_bounds, StateBounds};
use crate::solvers::scp::lin::Layout;

/// The box `[lo, hi]` of every column over the true lifted trajectories of the plans in
/// `sb` (the safe bound's `L`, `U`, [`crate::solvers::relaxation::ipm`]): the same widened interval bounds the
/// rows use, products by the corners of their factors' boxes, `xt` as `x_{l+1}` plus
/// the picks covering the volume.
pub(super) fn column_box(p: &Problem, lay: &Layout, c: &Cols, sb: &StateBounds, lo: &mut Vec<f64>, hi: &mut Vec<f64>) {
    lo.clear();
    lo.resize(c.ncols, 0.0);
    hi.clear();
    hi.resize(c.ncols, 0.0);
    block_box(p, lay, c, sb, lo, hi);
}

/// [`column_box`] of one belt's block into `lo`, `hi` (indexed by absolute column, at
/// least `c.ncols` long).
pub(crate) fn block_box(p: &Problem, lay: &Layout, c: &Cols, sb: &StateBounds, lo: &mut [f64], hi: &mut [f64]) {
    let (n, m, t) = (lay.n, lay.m, lay.t);
    let nm = n * m;
    cost_box(p, c, sb, lo, hi);
    for l in 1..t {
        let (rl, rh) = sb.r[l];
        lo[c.r(l)] = rl;
        hi[c.r(l)] = rh;
        for s in c.s_lo..=c.s_hi {
            let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
            lo[c.w(l, s)] = wl;
            hi[c.w(l, s)] = wh;
        }
        for j in 0..c.na {
            let (alo, ahi) = share_bounds(j, rl, rh);
            lo[c.a(l, j)] = alo;
            hi[c.a(l, j)] = ahi;
        }
    }
    for (k, &i) in lay.tracked.iter().enumerate() {
        for l in 1..=t {
            for j in 0..m {
                let (xl, xh) = widen(sb.lo[l * nm + i * m + j], sb.hi[l * nm + i * m + j]);
                lo[c.x(l, k, j)] = xl;
                hi[c.x(l, k, j)] = xh;
                if l < t {
                    let (rl, rh) = sb.r[l];
                    for s in c.s_lo..=c.s_hi {
                        let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
                        let corners = [wl * xl, wl * xh, wh * xl, wh * xh];
                        let z = c.z(l, s, k, j);
                        lo[z] = corners.iter().fold(f64::INFINITY, |a, v| a.min(*v));
                        hi[z] = corners.iter().fold(f64::NEG_INFINITY, |a, v| a.max(*v));
                    }
                }
            }
        }
    }
    for l in 0..t {
        let mut off = l * c.per_pick;
        for (st, s) in lay.stations.iter().enumerate() {
            for j in s.1..s.2 {
                let (plo, phi) = widen(sb.pick[off].0, sb.pick[off].1);
                off += 1;
                lo[c.p(l, st, s.1, j)] = plo;
                hi[c.p(l, st, s.1, j)] = phi;
            }
            let (llo, lhi) = widen(sb.load[l * c.n_st + st].0, sb.load[l * c.n_st + st].1);
            let (llo, lhi) = (llo.max(0.0), lhi.max(0.0));
            lo[c.mm(l, st)] = llo.max(s.3);
            hi[c.mm(l, st)] = lhi.max(s.3);
        }
        for (k, &i) in lay.tracked.iter().enumerate() {
            for j in 0..m {
                let (mut a, mut b) = (lo[c.x(l + 1, k, j)], hi[c.x(l + 1, k, j)]);
                for st in lay.covering(i, j) {
                    let col = c.p(l, st, lay.stations[st].1, j);
                    a += lo[col];
                    b += hi[col];
                }
                lo[c.xt(l, k, j)] = a;
                hi[c.xt(l, k, j)] = b;
            }
        }
    }
}
