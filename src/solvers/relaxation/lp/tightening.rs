//! Bound tightening on the relaxation LP: optimization-based (OBBT) on the speeds and the
//! station loads, against an incumbent cutoff, and reduced-cost tightening of the speeds
//! after a solve (`formulations/CONVEX.md`).

use super::boxes::column_box;
use super::objective::objective;
use super::rows::{emit_rows, load_terms};
use super::sink::Sink;
use super::RelaxationLp;
use crate::mpc::Problem;
use crate::solvers::relaxation::intervals::StateBounds;
use crate::solvers::relaxation::ipm::Ipm;
use crate::solvers::scp::sparse::{clarabel_settings, Assembly};

/// The LP of [`RelaxationLp::obbt`]: the relaxation's rows and one more, `J >= incumbent`,
/// with its own Clarabel solver (the objective changes, the pattern does not).
pub(super) struct ObbtLp {
    asm: Assembly,
    conic: Ipm,
    /// Columns of the objective, the entries of the cutoff row (fixed at the first call).
    cut_cols: Vec<usize>,
    q: Vec<f64>,
}

/// What one [`RelaxationLp::obbt`] pass did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct ObbtOutcome {
    /// Speed intervals shrunk.
    pub shrunk: usize,
    /// LPs solved (two per step).
    pub lps: usize,
    /// Clarabel's interior-point iterations over those LPs.
    pub iterations: u64,
}

impl RelaxationLp {
    /// Optimization-based bound tightening of the speeds of `steps` for the plans worth
    /// at least `incumbent` ($) whose speeds lie in `sb`'s box: for each step two LPs over
    /// the relaxation's rows plus the cutoff `J >= incumbent` (minimise, then maximise
    /// `r_l`), each bounded by the weak-duality bound of its dual point ([`crate::solvers::relaxation::ipm`]),
    /// so an early stop only tightens less. Every such plan's lifted trajectory satisfies
    /// every row, so its `r_l` lies in the new interval. Shrinks `speeds` (to be
    /// [`crate::solvers::relaxation::SpeedBox::propagate`]d); `None` when an interval becomes empty (no plan of
    /// the box beats the incumbent). Uses the pattern of the first [`Self::solve`] (call
    /// it first); `time_limit_s` is shared by all the LPs.
    pub fn obbt(
        &mut self,
        p: &Problem,
        sb: &StateBounds,
        speeds: &mut crate::solvers::relaxation::SpeedBox,
        steps: &[usize],
        incumbent: f64,
        time_limit_s: f64,
    ) -> Option<ObbtOutcome> {
        let t0 = std::time::Instant::now();
        let mut out = ObbtOutcome::default();
        if self.conic.is_none() || speeds.r.len() != self.lay.t || !incumbent.is_finite() {
            return Some(out);
        }
        self.obbt_setup(p, sb, incumbent, time_limit_s);
        let mut terms = Vec::with_capacity(1);
        for &l in steps {
            if l == 0 || l >= self.lay.t {
                continue;
            }
            terms.clear();
            terms.push((self.cols.r(l), 1.0));
            let Some((lo, hi)) = self.obbt_range(&terms, time_limit_s - t0.elapsed().as_secs_f64(), &mut out) else {
                break;
            };
            let (a, b) = (speeds.r[l].0.max(lo), speeds.r[l].1.min(hi));
            if a > b {
                self.obbt_restore();
                return None;
            }
            if a > speeds.r[l].0 || b < speeds.r[l].1 {
                speeds.r[l] = (a, b);
                out.shrunk += 1;
            }
        }
        self.obbt_restore();
        Some(out)
    }

    /// Optimization-based bound tightening of station loads for the plans worth at least
    /// `incumbent` ($) whose speeds and states lie in `sb`: for each `(l, st)` of `loads`
    /// (step, station) two LPs over the relaxation's rows plus the cutoff `J >= incumbent`
    /// (minimise, then maximise the load `L = sum_j c_j` the station sees, written as the
    /// LP writes it: the carried contents `xt_l[k][j]` of its volumes minus the picks of
    /// the stations listed before it), each bounded by the weak-duality bound of its dual
    /// point ([`crate::solvers::relaxation::ipm`]) rounded outwards. Every such plan's lifted trajectory
    /// satisfies every row, so its load lies in the new interval. Cuts `intervals` (`T *
    /// stations`, units, indexed as [`StateBounds::load`]; to be passed to
    /// [`crate::solvers::relaxation::state_bounds_clamped`]); `None` when an interval becomes empty (no plan of
    /// the box beats the incumbent). Uses the pattern of the first [`Self::solve`] (call
    /// it first); `time_limit_s` is shared by all the LPs.
    #[allow(clippy::too_many_arguments)]
    pub fn obbt_loads(
        &mut self,
        p: &Problem,
        sb: &StateBounds,
        loads: &[(usize, usize)],
        intervals: &mut [(f64, f64)],
        incumbent: f64,
        time_limit_s: f64,
    ) -> Option<ObbtOutcome> {
        let t0 = std::time::Instant::now();
        let mut out = ObbtOutcome::default();
        let n_st = self.lay.stations.len();
        if self.conic.is_none() || intervals.len() != self.lay.t * n_st || !incumbent.is_finite() {
            return Some(out);
        }
        self.obbt_setup(p, sb, incumbent, time_limit_s);
        let mut terms = Vec::new();
        for &(l, st) in loads {
            if l >= self.lay.t || st >= n_st {
                continue;
            }
            terms.clear();
            load_terms(&self.lay, &self.cols, l, st, &mut terms);
            let Some((lo, hi)) = self.obbt_range(&terms, time_limit_s - t0.elapsed().as_secs_f64(), &mut out) else {
                break;
            };
            let cur = intervals[l * n_st + st];
            let (a, b) = (cur.0.max(lo), cur.1.min(hi));
            if a > b {
                self.obbt_restore();
                return None;
            }
            if a > cur.0 || b < cur.1 {
                intervals[l * n_st + st] = (a, b);
                out.shrunk += 1;
            }
        }
        self.obbt_restore();
        Some(out)
    }

    /// Writes the bound-tightening LP over `sb` (the relaxation's rows and the cutoff
    /// `J >= incumbent`) and the columns' box; its objective is set by [`Self::obbt_range`].
    fn obbt_setup(&mut self, p: &Problem, sb: &StateBounds, incumbent: f64, time_limit_s: f64) {
        column_box(p, &self.lay, &self.cols, sb, &mut self.col_lo, &mut self.col_hi);
        let (c, lay, n_rows, pricing) = (&self.cols, &self.lay, self.n_rows, &self.pricing);
        let ob = self.obbt.get_or_insert_with(|| {
            let st = clarabel_settings(self.tol, self.max_iter, time_limit_s, false);
            ObbtLp { asm: Assembly::new(), conic: Ipm::new(self.n_eq, n_rows + 1, st), cut_cols: Vec::new(), q: Vec::new() }
        });
        ob.asm.begin(n_rows + 1, c.ncols);
        let mut sink = Sink::filling(&mut ob.asm);
        emit_rows(p, lay, c, &self.pattern, sb, &mut sink);
        objective(p, lay, c, pricing, sb, &mut ob.asm);
        if ob.cut_cols.is_empty() {
            ob.cut_cols = (0..c.ncols).filter(|&k| ob.asm.q[k] != 0.0).collect();
        }
        // J = constant - q'x >= incumbent, with a rounding allowance in the plans' favour.
        for &k in &ob.cut_cols {
            let v = ob.asm.q[k];
            ob.asm.a(n_rows, k, v);
        }
        ob.asm.b[n_rows] = ob.asm.constant - incumbent + self.margin * (1.0 + incumbent.abs());
        ob.asm.finish();
        ob.q.clone_from(&ob.asm.q);
    }

    /// The range `[lo, hi]` of `sum_k a_k x_k` (`terms` as `(column, a_k)`) over the
    /// bound-tightening LP of the last [`Self::obbt_setup`]: two LPs, each bounded by its
    /// safe bound rounded outwards (an unbounded end when Clarabel returns no point).
    /// `None` when `time_left_s` runs out before the first.
    fn obbt_range(&mut self, terms: &[(usize, f64)], time_left_s: f64, out: &mut ObbtOutcome) -> Option<(f64, f64)> {
        let ob = self.obbt.as_mut()?;
        let t0 = std::time::Instant::now();
        let (mut a, mut b) = (f64::NEG_INFINITY, f64::INFINITY);
        for sign in [1.0, -1.0] {
            let left = time_left_s - t0.elapsed().as_secs_f64();
            if left <= 0.0 {
                return if sign > 0.0 { None } else { Some((a, b)) };
            }
            ob.asm.q.iter_mut().for_each(|v| *v = 0.0);
            for &(k, v) in terms {
                ob.asm.q[k] += sign * v;
            }
            let res = ob.conic.solve(&ob.asm, &self.col_lo, &self.col_hi, left);
            out.lps += 1;
            out.iterations += u64::from(res.iterations);
            let Some(v) = res.safe_min else { continue };
            // Rounding of the bound, on the safe side.
            let v = v - 1e-9 * (1.0 + v.abs());
            if sign > 0.0 {
                a = v;
            } else {
                b = -v;
            }
        }
        Some((a, b))
    }

    /// Puts the relaxation's objective back into the bound-tightening LP.
    fn obbt_restore(&mut self) {
        if let Some(ob) = self.obbt.as_mut() {
            ob.asm.q.clone_from(&ob.q);
        }
    }

    /// Reduced-cost bound tightening of the speeds after a solve over `sb`'s box, for
    /// the plans worth more than `incumbent` ($): with `g = bound - incumbent` (`bound`
    /// the last solve's, margin included) and the reduced cost `d` of a column whose box
    /// is `[L, U]`, every such plan has `d (x - L) < g` (`d > 0`) or `d (x - U) > -g`
    /// ([`crate::solvers::relaxation::ipm`]; the other columns at their best ends). Applied to `r_l`, and to
    /// the weights `w_{l,s}` as the speeds where the hat weight can be that small or large.
    /// Shrinks `speeds` (to be [`crate::solvers::relaxation::SpeedBox::propagate`]d); returns the number of
    /// steps shrunk, `None` when no plan of the box beats the incumbent.
    pub fn tighten(&self, speeds: &mut crate::solvers::relaxation::SpeedBox, bound: f64, incumbent: f64) -> Option<usize> {
        let Some(conic) = &self.conic else { return Some(0) };
        let d = conic.reduced_costs();
        let c = &self.cols;
        if d.len() != c.ncols || speeds.r.len() != self.lay.t {
            return Some(0);
        }
        let g = bound - incumbent;
        if !(g.is_finite()) {
            return Some(0);
        }
        if g <= 0.0 {
            return None;
        }
        // Rounding of the division, on the safe side.
        let g = g * (1.0 + 1e-9) + 1e-12;
        // The box of the safe bound (the columns' boxes cut to their one-entry rows).
        let (lo, hi) = conic.safe_box();
        if lo.len() != c.ncols {
            return Some(0);
        }
        let mut shrunk = 0;
        for l in 1..self.lay.t {
            let (a0, b0) = speeds.r[l];
            let (mut a, mut b) = (a0, b0);
            let k = c.r(l);
            if d[k] > 0.0 {
                b = b.min(lo[k] + g / d[k]);
            } else if d[k] < 0.0 {
                a = a.max(hi[k] + g / d[k]);
            }
            for s in c.s_lo..=c.s_hi {
                let k = c.w(l, s);
                let sf = s as f64;
                if d[k] < 0.0 {
                    // w >= wmin: r in [s - 1 + wmin, s + 1 - wmin].
                    let wmin = hi[k] + g / d[k];
                    if wmin > 0.0 {
                        a = a.max(sf - 1.0 + wmin);
                        b = b.min(sf + 1.0 - wmin);
                    }
                } else if d[k] > 0.0 {
                    // w <= wmax: r outside (s - 1 + wmax, s + 1 - wmax); cut an end.
                    let wmax = lo[k] + g / d[k];
                    if wmax < 1.0 {
                        let (h0, h1) = (sf - 1.0 + wmax, sf + 1.0 - wmax);
                        if a > h0 && a < h1 {
                            a = h1;
                        }
                        if b > h0 && b < h1 {
                            b = h0;
                        }
                    }
                }
            }
            if a > b {
                return None;
            }
            if a > a0 || b < b0 {
                speeds.r[l] = (a, b);
                shrunk += 1;
            }
        }
        Some(shrunk)
    }
}
