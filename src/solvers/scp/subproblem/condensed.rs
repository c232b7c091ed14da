//! The condensed form's forward sensitivities of the upstream volumes and its objective
//! (the value's gradient through them), and the transport step on sensitivity rows that
//! the network's subproblem shares.

#![allow(clippy::needless_range_loop)] // index-heavy numeric code reads clearer with indices

use super::Subproblem;
use crate::mpc::Problem;
use crate::solvers::scp::lin::{boundary, discharge_weight, Nominal};
use crate::solvers::scp::sparse::Assembly;

impl Subproblem {
    #[inline]
    pub(super) fn sens_at(&self, i_slot: usize, a: usize, l: usize, src: usize, col: usize, nd: usize) -> f64 {
        // sens layout for the material in slot `i_slot` is set by prepare_condensed; here
        // i_slot is the material index and `a` its window start.
        let base = self.sens_base(i_slot);
        self.sens[base + (l * a + src) * nd + col]
    }

    fn sens_base(&self, i: usize) -> usize {
        let (m, t) = (self.layout.m, self.layout.t);
        let nd = t.saturating_sub(1);
        let mut base = 0;
        for &k in &self.layout.tracked {
            if k == i {
                return base;
            }
            let a = self.layout.window[k].0.min(m);
            base += (t + 1) * a * nd;
        }
        base
    }

    /// Forward sensitivities `S_l = d x_l[0..a) / d d` of the upstream volumes of each
    /// tracked material (no picking there, so the nominal is the linear model's).
    pub(super) fn prepare_condensed(&mut self, p: &Problem, nom: &Nominal) {
        let lay = &self.layout;
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let nd = t.saturating_sub(1);
        let total: usize = lay.tracked.iter().map(|&i| (t + 1) * lay.window[i].0.min(m) * nd).sum();
        self.sens.clear();
        self.sens.resize(total, 0.0);
        let mut base = 0;
        for &i in &lay.tracked {
            let a = lay.window[i].0.min(m);
            for l in 0..t {
                let (s, f) = nom.seg[l];
                let (cur, next) = self.sens[base + l * a * nd..base + (l + 2) * a * nd].split_at_mut(a * nd);
                transport_sensitivities(cur, next, a, nd, l.min(nd), s, f);
                if l >= 1 {
                    for j in 0..a {
                        next[j * nd + l - 1] += nom.g(p, l, i, j, m, n);
                    }
                }
            }
            base += (t + 1) * a * nd;
        }
    }

    /// Objective of the condensed form: adjoint over each material's downstream part,
    /// sensitivities over its upstream part (see CONVEX.md, "condensing").
    pub(super) fn condensed_objective(&mut self, p: &Problem, nom: &Nominal, asm: &mut Assembly) {
        let lay = self.layout.clone();
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let nd = t.saturating_sub(1);
        let econ = &p.instance.model.economics;
        let mode = p.instance.model.belt.infeed_mode;
        let x0 = &p.instance.start.x;
        let term = p.instance.terminal.as_deref();
        let inflow = p.inflow();
        self.dcoef.clear();
        self.dcoef.resize(nd, 0.0);
        for &i in &lay.tracked {
            let (a, b) = lay.window[i];
            let a = a.min(m);
            let o = if lay.targeted[i] { econ.opportunity_cost[i] } else { 0.0 };
            let base = self.sens_base(i);
            // adjoint over D = [b, m): lam[l][j - b], l = 0..=T
            let dn = m - b;
            self.lam.clear();
            self.lam.resize((t + 1) * dn, 0.0);
            if let Some(w) = term {
                for j in b..m {
                    self.lam[t * dn + j - b] = w[i * m + j];
                }
            }
            for l in (0..t).rev() {
                let (s, f) = nom.seg[l];
                for j in b..m {
                    let mut v = -o * discharge_weight(j, m, s, f);
                    for (dst, w) in [(j + s, 1.0 - f), (j + s + 1, f)] {
                        if dst < m && dst >= b {
                            v += w * self.lam[(l + 1) * dn + dst - b];
                        }
                    }
                    self.lam[l * dn + j - b] = v;
                }
            }
            asm.constant += (b..m).map(|j| self.lam[j - b] * x0[i * m + j]).sum::<f64>();
            for l in 0..t {
                let (s, f) = nom.seg[l];
                // kappa for sources j < b
                for j in 0..b {
                    let mut kap = -o * discharge_weight(j, m, s, f);
                    for (dst, w) in [(j + s, 1.0 - f), (j + s + 1, f)] {
                        if dst < m && dst >= b {
                            kap += w * self.lam[(l + 1) * dn + dst - b];
                        }
                    }
                    if kap == 0.0 {
                        continue;
                    }
                    if l == 0 {
                        asm.constant += kap * x0[i * m + j];
                    } else if j >= a {
                        asm.q[self.xt(l - 1, i, j)] -= kap;
                        for k in lay.covering(i, j) {
                            self.emit_pick(l - 1, k, j, kap, &mut |c, v| asm.q[c] += v);
                        }
                    } else {
                        asm.constant += kap * nom.xb(l, i, j, m, n);
                        let srow = &self.sens[base + (l * a + j) * nd..base + (l * a + j + 1) * nd];
                        self.dcoef.iter_mut().zip(srow).for_each(|(dc, sv)| *dc += kap * sv);
                    }
                }
                // boundary into D and the speed derivative of what lands in D
                let q_in = inflow[l * n + i];
                for j in b..m.min(lay.smax + 1) {
                    let (bnd, _) = boundary(mode, q_in, nom.r[l], s, f, j);
                    asm.constant += self.lam[(l + 1) * dn + j - b] * bnd;
                }
                if l >= 1 {
                    let mut dv = 0.0;
                    for j in b..m {
                        let g = nom.g(p, l, i, j, m, n);
                        dv += self.lam[(l + 1) * dn + j - b] * g;
                    }
                    dv -= o * nom.xb(l, i, m - s - 1, m, n);
                    self.dcoef[l - 1] += dv;
                }
            }
            // terminal on the window and upstream
            if let Some(w) = term {
                for j in 0..b {
                    let wt = w[i * m + j];
                    if wt == 0.0 {
                        continue;
                    }
                    if j >= a {
                        asm.q[self.xt(t - 1, i, j)] -= wt;
                        for k in lay.covering(i, j) {
                            self.emit_pick(t - 1, k, j, wt, &mut |c, v| asm.q[c] += v);
                        }
                    } else {
                        asm.constant += wt * nom.xb(t, i, j, m, n);
                        let srow = &self.sens[base + (t * a + j) * nd..base + (t * a + j + 1) * nd];
                        self.dcoef.iter_mut().zip(srow).for_each(|(dc, sv)| *dc += wt * sv);
                    }
                }
            }
        }
        for (col, v) in self.dcoef.iter().enumerate() {
            asm.q[col] -= v;
        }
    }
}

/// One step of the nominal transport applied to sensitivity rows: `next[j]` (row `j` of
/// `width` entries, `j < rows`) becomes `(1-f) cur[j-s] + f cur[j-s-1]` on the first
/// `extent` entries and 0 on the rest (segment `(s, f)`; no infeed, no speed term: the
/// caller adds what enters at step `l`). Shared by the single belt's condensed form and
/// the network's.
pub(crate) fn transport_sensitivities(cur: &[f64], next: &mut [f64], rows: usize, width: usize, extent: usize, s: usize, f: f64) {
    for j in 0..rows {
        let row = &mut next[j * width..(j + 1) * width];
        row.iter_mut().for_each(|v| *v = 0.0);
        for (src, w) in [(j as isize - s as isize, 1.0 - f), (j as isize - s as isize - 1, f)] {
            if src >= 0 && w != 0.0 {
                let from = &cur[src as usize * width..(src as usize + 1) * width];
                row[..extent].iter_mut().zip(&from[..extent]).for_each(|(o, v)| *o += w * v);
            }
        }
    }
}
