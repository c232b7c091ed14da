//! A smooth reading of `J` over the speeds `r_1..r_{T-1}` (volumes per step) and its exact
//! gradient by reverse mode: an objective a solver can follow across the kinks of the true
//! model (DESIGN.md section 2), whose plans are then scored on the true model.
//!
//! The true `J` has kinks where a speed crosses an integer (the interpolation between two
//! integer shifts changes pair) and where a station's load crosses its capacity (`min`).
//! Both are rounded, and only near the kinks:
//!
//! - **Transport.** The weight of the integer shift `s` at speed `r` is the tent
//!   `max(0, 1 - |r - s|)` averaged over `[r - eps, r + eps]`: piecewise quadratic, with a
//!   continuous derivative, and the true interpolation weight wherever the fractional part
//!   of `r` is more than `eps` from an integer (then two shifts act, else three). The
//!   weights still sum to 1 and their mean shift is `r`, so transport conserves material
//!   and a hopper takes in `r q` as before. A speed within `eps` of 0 folds the weight of
//!   shift -1 into shift 0. A metered feed spreads `q` at density
//!   `q / (1 + max(0, r - 1))`, the `max` rounded as `(a + sqrt(a^2 + eps^2)) / 2`, and puts
//!   the rest in volume 0.
//! - **Picking.** `min(load, capacity)` is rounded by a parabola within `eps_load` times the
//!   capacity of it (exact outside), taken from the station's volumes in proportion to their
//!   content.
//!
//! So as both widths go to 0 this is the true model, and it is the true model already at
//! every step whose speed and loads are outside the bands (a test checks it). Operating
//! costs and the terminal value are smooth and enter as they are. The IPOPT peer
//! (`benchmarks/peers/ipopt.py`) rounds the same kinks with square roots everywhere, which
//! spreads every shift's weight over all speeds. Cost at paper scale, in instructions: the
//! value about that of the true forward pass, the gradient sweep about 1.3 times the true
//! sweep (`benchmarks/README.md`). Allocation only in [`SmoothWorkspace::new`].

use crate::model::InfeedMode;

use super::gradient::dot;
use super::Problem;

/// Smallest load a station divides by (units), so an empty station picks nothing.
const TINY: f64 = 1e-9;

/// `max(0, a)` smoothed with width `e`, and its derivative.
#[inline]
fn smax0(a: f64, e: f64) -> (f64, f64) {
    let h = (a * a + e * e).sqrt();
    (0.5 * (a + h), 0.5 * (1.0 + a / h))
}

/// Working memory of the smooth objective for one problem size.
#[derive(Clone, Debug)]
pub struct SmoothWorkspace {
    /// Transport width (volumes per step).
    pub eps: f64,
    /// Picking width (fraction of a station's capacity).
    pub eps_load: f64,
    nm: usize,
    horizon: usize,
    /// States before each step, then `x_T` (`(T + 1) n m`).
    xs: Vec<f64>,
    /// Speeds of the last forward pass (`T`).
    r: Vec<f64>,
    /// The transport of each step.
    taps: Vec<Taps>,
    /// Each station's slice before it picked, per step.
    pre: Vec<f64>,
    pre_len: usize,
    /// Adjoints of a step's state after and before it (`n m` each).
    lam: Vec<f64>,
    gx: Vec<f64>,
    /// `dJ/dr_k` of the last sweep (`T`).
    dr: Vec<f64>,
    /// Opportunity cost of each material's discharge ($ per unit; 0 where no station
    /// targets it), read from the problem at each [`Self::value`].
    miss: Vec<f64>,
}

impl SmoothWorkspace {
    /// Memory for `problem` with widths `eps` (volumes per step, in `(0, 0.5)`) and
    /// `eps_load` (fraction of capacity, in `(0, 1)`).
    pub fn new(problem: &Problem, eps: f64, eps_load: f64) -> Self {
        let model = &problem.instance.model;
        let (nm, t) = (model.state_len(), problem.n_vars());
        let pre_len = model.belt.stations.iter().map(|st| st.end - st.first).sum();
        SmoothWorkspace {
            eps,
            eps_load,
            nm,
            horizon: t,
            xs: vec![0.0; (t + 1) * nm],
            r: vec![0.0; t],
            taps: vec![Taps::default(); t],
            pre: vec![0.0; t * pre_len],
            pre_len,
            lam: vec![0.0; nm],
            gx: vec![0.0; nm],
            dr: vec![0.0; t],
            miss: vec![0.0; model.n_materials()],
        }
    }

    /// Whether this memory has the sizes of `problem`.
    pub fn fits(&self, problem: &Problem) -> bool {
        let model = &problem.instance.model;
        let pre_len: usize = model.belt.stations.iter().map(|st| st.end - st.first).sum();
        self.nm == model.state_len()
            && self.horizon == problem.n_vars()
            && self.pre_len == pre_len
            && self.miss.len() == model.n_materials()
    }

    /// `dJ/dr_k`, `k = 0..T-1`, of the last [`Self::gradient`] ($ per volume per step).
    pub fn speed_derivatives(&self) -> &[f64] {
        &self.dr
    }

    /// The smooth `J` of the speeds `r_1..r_{T-1}` (`free`, `T - 1` of them; `r_0` is the
    /// current speed), recording what [`Self::gradient`] needs. Memory that does not fit
    /// `problem` is made anew (the only allocation).
    pub fn value(&mut self, problem: &Problem, free: &[f64]) -> f64 {
        if !self.fits(problem) {
            *self = SmoothWorkspace::new(problem, self.eps, self.eps_load);
        }
        let inst = &problem.instance;
        let model = &inst.model;
        let belt = &model.belt;
        let econ = &model.economics;
        let (n, m, nm) = (model.n_materials(), model.n_volumes(), self.nm);
        debug_assert_eq!(free.len() + 1, self.horizon);
        self.r[0] = inst.start.r;
        self.r[1..].copy_from_slice(free);
        self.xs[..nm].copy_from_slice(&inst.start.x);
        for (i, o) in self.miss.iter_mut().enumerate() {
            *o = if model.is_targeted(i) { econ.opportunity_cost[i] } else { 0.0 };
        }
        let inflow = problem.inflow();
        let mut total = 0.0;
        for k in 0..self.horizon {
            let rk = self.r[k];
            let tp = Taps::of(rk, self.eps, m);
            self.taps[k] = tp;
            let (cur, next) = self.xs[k * nm..(k + 2) * nm].split_at_mut(nm);
            // Transport of the whole state as one filter over the flat vector; the first
            // volumes of each block, which read upstream of it, are redone below.
            tp.filter(cur, next);
            let mut value = 0.0;
            let s_end = tp.s0 + tp.len - 1;
            for i in 0..n {
                let q = inflow[k * n + i];
                let (x, y) = (&cur[i * m..(i + 1) * m], &mut next[i * m..(i + 1) * m]);
                let (dens, entered, extra0) = feed(belt.infeed_mode, rk, tp.r_eff(), q, self.eps);
                for (j, yj) in y.iter_mut().enumerate().take(s_end.min(m)) {
                    *yj = (0..tp.len).map(|c| tp.w[c] * if j >= tp.s0 + c { x[j - tp.s0 - c] } else { dens }).sum();
                }
                y[0] += extra0;
                value += econ.tipping_fee * entered;
                if self.miss[i] != 0.0 {
                    let out: f64 = (0..tp.len).map(|c| tp.w[c] * x[m - (tp.s0 + c).min(m)..].iter().sum::<f64>()).sum();
                    value -= self.miss[i] * out;
                }
            }
            let mut at = 0;
            let pre_k = &mut self.pre[k * self.pre_len..(k + 1) * self.pre_len];
            for st in &belt.stations {
                let xs = &mut next[st.material * m + st.first..st.material * m + st.end];
                let pre = &mut pre_k[at..at + xs.len()];
                pre.copy_from_slice(xs);
                at += xs.len();
                let load: f64 = xs.iter().sum();
                let (picked, _) = smooth_pick(load, st.capacity, self.eps_load);
                let keep = 1.0 - picked / (load + TINY);
                xs.iter_mut().for_each(|v| *v *= keep);
                value += econ.price[st.material] * picked;
            }
            total += value;
        }
        if let Some(tw) = inst.terminal.as_deref() {
            total += tw.iter().zip(&self.xs[self.horizon * nm..]).map(|(a, b)| a * b).sum::<f64>();
        }
        if let Some(c) = problem.costs() {
            total -= c.of_speeds(&self.r);
        }
        total
    }

    /// `dJ/dr` at the speeds of the last [`Self::value`] on this workspace for the same
    /// `problem`, into [`Self::speed_derivatives`] (the reverse sweep).
    pub fn gradient(&mut self, problem: &Problem) {
        let inst = &problem.instance;
        let model = &inst.model;
        let belt = &model.belt;
        let econ = &model.economics;
        let (n, m, nm) = (model.n_materials(), model.n_volumes(), self.nm);
        let inflow = problem.inflow();
        match inst.terminal.as_deref() {
            Some(tw) => self.lam.copy_from_slice(tw),
            None => self.lam.fill(0.0),
        }
        for k in (0..self.horizon).rev() {
            let rk = self.r[k];
            let tp = self.taps[k];
            let (r_eff, dr_eff) = (tp.r_eff(), tp.dr_eff());
            // Picking, stations in reverse order: `lam` becomes the adjoint of the state
            // after transport.
            let pre_k = &self.pre[k * self.pre_len..(k + 1) * self.pre_len];
            let mut at = self.pre_len;
            for st in belt.stations.iter().rev() {
                let width = st.end - st.first;
                at -= width;
                let pre = &pre_k[at..at + width];
                let g = &mut self.lam[st.material * m + st.first..st.material * m + st.end];
                let load: f64 = pre.iter().sum();
                let (picked, dpicked) = smooth_pick(load, st.capacity, self.eps_load);
                let den = load + TINY;
                let keep = 1.0 - picked / den;
                let dkeep = -(dpicked * den - picked) / (den * den);
                let through: f64 = g.iter().zip(pre).map(|(a, b)| a * b).sum();
                let common = through * dkeep + econ.price[st.material] * dpicked;
                g.iter_mut().for_each(|v| *v = *v * keep + common);
            }
            // Transport: the filter's adjoint over the flat vector, and
            // `sum_c dw_c sum_l gy[l + s_c] x[l]` (the weights' share of `dJ/dr`) as one dot
            // product; the ends of the blocks are redone per material below.
            let (gy, x_all) = (&self.lam[..], &self.xs[k * nm..(k + 1) * nm]);
            let gx = &mut self.gx[..];
            tp.filter_adjoint(gy, gx);
            let mut dr = tp.weighted_dot(gy, x_all);
            let s_end = tp.s0 + tp.len - 1;
            for i in 0..n {
                let q = inflow[k * n + i];
                let (x, gyi) = (&x_all[i * m..(i + 1) * m], &gy[i * m..(i + 1) * m]);
                let (dens, ddens, dentered, dextra0) = feed_derivatives(belt.infeed_mode, rk, r_eff, dr_eff, q, self.eps);
                let o = self.miss[i];
                // The last volumes: no reads past the block, and the discharge.
                let gxi = &mut gx[i * m..(i + 1) * m];
                for l in m.saturating_sub(s_end)..m {
                    gxi[l] = (0..tp.len).map(|c| if l + tp.s0 + c < m { tp.w[c] * gyi[l + tp.s0 + c] } else { -o * tp.w[c] }).sum();
                }
                for c in 0..tp.len {
                    let s = (tp.s0 + c).min(m);
                    // The flat dot product read the previous block's tail for this block's
                    // first `s` volumes; they see the upstream density instead.
                    let mut fix = 0.0;
                    if i > 0 {
                        for jl in 0..s {
                            fix -= gyi[jl] * x_all[i * m + jl - s];
                        }
                    }
                    let upstream: f64 = gyi[..s].iter().sum();
                    let tail: f64 = if o != 0.0 { x[m - s..].iter().sum() } else { 0.0 };
                    dr += tp.dw[c] * (fix + upstream * dens - o * tail) + tp.w[c] * upstream * ddens;
                }
                dr += econ.tipping_fee * dentered + gyi[0] * dextra0;
            }
            if let Some(c) = problem.costs() {
                dr -= c.derivative(&self.r, k);
            }
            self.dr[k] = dr;
            std::mem::swap(&mut self.lam, &mut self.gx);
        }
    }
}

/// The transport of one step: weights `w[c]` of the shifts `s0 + c`, `c < len` (2 where
/// the fractional speed is more than `eps` from an integer, else 3), and their derivatives
/// in `r`.
#[derive(Clone, Copy, Debug, Default)]
struct Taps {
    s0: usize,
    len: usize,
    w: [f64; 3],
    dw: [f64; 3],
}

/// The tent `max(0, 1 - |a|)` averaged over `[a - e, a + e]`, and its derivative in `a`.
#[inline]
fn soft_tent(a: f64, e: f64) -> (f64, f64) {
    let (b, sign) = if a < 0.0 { (-a, -1.0) } else { (a, 1.0) };
    if b <= e {
        (1.0 - (b * b + e * e) / (2.0 * e), -a / e)
    } else if b <= 1.0 - e {
        (1.0 - b, -sign)
    } else if b < 1.0 + e {
        let c = 1.0 + e - b;
        (c * c / (4.0 * e), -sign * c / (2.0 * e))
    } else {
        (0.0, 0.0)
    }
}

impl Taps {
    /// The taps at speed `r` with width `e` on a belt of `m` volumes. Shifts below 0 (a
    /// speed within `e` of 0) are folded into shift 0 and shifts past `m` into `m` (both
    /// move the same content).
    fn of(r: f64, e: f64, m: usize) -> Taps {
        let fl = r.floor();
        let f = r - fl;
        let lo = if f < e { fl - 1.0 } else { fl };
        let hi = if f > 1.0 - e { fl + 2.0 } else { fl + 1.0 };
        let mut tp = Taps::default();
        let mut s = lo;
        while s <= hi {
            let (w, dw) = soft_tent(r - s, e);
            let shift = (s.max(0.0) as usize).min(m);
            if tp.len > 0 && tp.s0 + tp.len - 1 == shift {
                tp.w[tp.len - 1] += w;
                tp.dw[tp.len - 1] += dw;
            } else {
                if tp.len == 0 {
                    tp.s0 = shift;
                }
                tp.w[tp.len] = w;
                tp.dw[tp.len] = dw;
                tp.len += 1;
            }
            s += 1.0;
        }
        tp
    }

    /// `sum_c s_c w_c` (volumes per step) and its derivative in `r`.
    fn r_eff(&self) -> f64 {
        (0..self.len).map(|c| (self.s0 + c) as f64 * self.w[c]).sum()
    }

    fn dr_eff(&self) -> f64 {
        (0..self.len).map(|c| (self.s0 + c) as f64 * self.dw[c]).sum()
    }

    /// `next[j] = sum_c w_c cur[j - s0 - c]` over the flat vector (0 where `j - s < 0`).
    fn filter(&self, cur: &[f64], next: &mut [f64]) {
        let nm = cur.len();
        let s0 = self.s0.min(nm);
        next[..s0].fill(0.0);
        let w = self.w;
        match self.len {
            2 if s0 < nm => {
                next[s0] = w[0] * cur[0];
                for ((o, a), b) in next[s0 + 1..].iter_mut().zip(&cur[1..nm - s0]).zip(&cur[..nm - s0 - 1]) {
                    *o = w[0] * a + w[1] * b;
                }
            }
            3 if s0 + 1 < nm => {
                next[s0] = w[0] * cur[0];
                next[s0 + 1] = w[0] * cur[1] + w[1] * cur[0];
                for (((o, a), b), c) in next[s0 + 2..].iter_mut().zip(&cur[2..nm - s0]).zip(&cur[1..nm - s0 - 1]).zip(&cur[..nm - s0 - 2]) {
                    *o = w[0] * a + w[1] * b + w[2] * c;
                }
            }
            _ => {
                next[s0..].fill(0.0);
                for (c, wc) in w.iter().enumerate().take(self.len) {
                    let s = (s0 + c).min(nm);
                    for (o, a) in next[s..].iter_mut().zip(&cur[..nm - s]) {
                        *o += wc * a;
                    }
                }
            }
        }
    }

    /// `sum_c dw_c sum_l gy[l + s0 + c] x[l]` over the flat vectors (terms past the end
    /// left out), in one pass with four lanes.
    fn weighted_dot(&self, gy: &[f64], x: &[f64]) -> f64 {
        let nm = gy.len();
        let s0 = self.s0.min(nm);
        let d = self.dw;
        let mut acc = [0.0f64; 4];
        let lanes = |acc: &[f64; 4]| (acc[0] + acc[1]) + (acc[2] + acc[3]);
        match self.len {
            2 if s0 + 1 < nm => {
                let n = nm - s0 - 1;
                let (ga, gb, xs) = (&gy[s0..s0 + n], &gy[s0 + 1..], &x[..n]);
                let (ca, cb, cx) = (ga.chunks_exact(4), gb.chunks_exact(4), xs.chunks_exact(4));
                let mut rest: f64 =
                    ca.remainder().iter().zip(cb.remainder()).zip(cx.remainder()).map(|((a, b), x)| x * (d[0] * a + d[1] * b)).sum();
                for ((a, b), xv) in ca.zip(cb).zip(cx) {
                    for l in 0..4 {
                        acc[l] += xv[l] * (d[0] * a[l] + d[1] * b[l]);
                    }
                }
                rest += x[n] * d[0] * gy[nm - 1];
                lanes(&acc) + rest
            }
            3 if s0 + 2 < nm => {
                let n = nm - s0 - 2;
                let (ga, gb, gc, xs) = (&gy[s0..s0 + n], &gy[s0 + 1..s0 + 1 + n], &gy[s0 + 2..], &x[..n]);
                let (ca, cb, cc, cx) = (ga.chunks_exact(4), gb.chunks_exact(4), gc.chunks_exact(4), xs.chunks_exact(4));
                let mut rest: f64 = ca
                    .remainder()
                    .iter()
                    .zip(cb.remainder())
                    .zip(cc.remainder())
                    .zip(cx.remainder())
                    .map(|(((a, b), c), x)| x * (d[0] * a + d[1] * b + d[2] * c))
                    .sum();
                for (((a, b), c), xv) in ca.zip(cb).zip(cc).zip(cx) {
                    for l in 0..4 {
                        acc[l] += xv[l] * (d[0] * a[l] + d[1] * b[l] + d[2] * c[l]);
                    }
                }
                rest += x[n] * (d[0] * gy[nm - 2] + d[1] * gy[nm - 1]) + x[n + 1] * d[0] * gy[nm - 1];
                lanes(&acc) + rest
            }
            _ => (0..self.len)
                .map(|c| {
                    let s = (s0 + c).min(nm);
                    d[c] * dot(&gy[s..], &x[..nm - s])
                })
                .sum(),
        }
    }

    /// The adjoint of [`Self::filter`]: `gx[l] = sum_c w_c gy[l + s0 + c]` (0 past the end).
    fn filter_adjoint(&self, gy: &[f64], gx: &mut [f64]) {
        let nm = gy.len();
        let s0 = self.s0.min(nm);
        gx[nm - s0..].fill(0.0);
        let w = self.w;
        match self.len {
            2 if s0 < nm => {
                let top = nm - s0 - 1;
                for ((o, a), b) in gx[..top].iter_mut().zip(&gy[s0..nm - 1]).zip(&gy[s0 + 1..]) {
                    *o = w[0] * a + w[1] * b;
                }
                gx[top] = w[0] * gy[nm - 1];
            }
            3 if s0 + 1 < nm => {
                let top = nm - s0 - 2;
                for (((o, a), b), c) in gx[..top].iter_mut().zip(&gy[s0..nm - 2]).zip(&gy[s0 + 1..nm - 1]).zip(&gy[s0 + 2..]) {
                    *o = w[0] * a + w[1] * b + w[2] * c;
                }
                gx[top] = w[0] * gy[nm - 2] + w[1] * gy[nm - 1];
                gx[top + 1] = w[0] * gy[nm - 1];
            }
            _ => {
                gx[..nm - s0].fill(0.0);
                for (c, wc) in w.iter().enumerate().take(self.len) {
                    let s = (s0 + c).min(nm);
                    for (o, g) in gx[..nm - s].iter_mut().zip(&gy[s..]) {
                        *o += wc * g;
                    }
                }
            }
        }
    }
}

/// Upstream density, quantity entered and the extra put in volume 0 at speed `r` for the
/// infeed value `q` (DESIGN.md section 2; `r_eff` the taps' mean shift).
#[inline]
fn feed(mode: InfeedMode, r: f64, r_eff: f64, q: f64, e: f64) -> (f64, f64, f64) {
    match mode {
        InfeedMode::Hopper => (q, r_eff * q, 0.0),
        InfeedMode::Metered => {
            let d = q / (1.0 + smax0(r - 1.0, e).0);
            (d, q, q - r_eff * d)
        }
    }
}

/// [`feed`]'s density and its derivative, and the derivatives of the entered quantity and
/// of the extra in volume 0, all in `r`.
#[inline]
fn feed_derivatives(mode: InfeedMode, r: f64, r_eff: f64, dr_eff: f64, q: f64, e: f64) -> (f64, f64, f64, f64) {
    match mode {
        InfeedMode::Hopper => (q, 0.0, dr_eff * q, 0.0),
        InfeedMode::Metered => {
            let (sm, dsm) = smax0(r - 1.0, e);
            let d = q / (1.0 + sm);
            let dd = -q * dsm / ((1.0 + sm) * (1.0 + sm));
            (d, dd, 0.0, -(dr_eff * d + r_eff * dd))
        }
    }
}

/// What a station of capacity `c` picks from `load`, `min(load, c)` rounded by a
/// parabola within `eps_load c` of the capacity (C1; exact outside), and its derivative.
#[inline]
fn smooth_pick(load: f64, c: f64, eps_load: f64) -> (f64, f64) {
    let h = eps_load * c;
    let a = load - c + h;
    if a <= 0.0 || h <= 0.0 {
        if load <= c {
            (load, 1.0)
        } else {
            (c, 0.0)
        }
    } else if a >= 2.0 * h {
        (c, 0.0)
    } else {
        (load - a * a / (4.0 * h), 1.0 - a / (2.0 * h))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formulation::{Forecast, Formulation};
    use crate::instance::snapshot;
    use crate::mpc::speed_space::SpeedPolytope;
    use crate::mpc::OperatingCosts;
    use crate::rng::Stream;
    use approx::assert_relative_eq;

    fn problem(name: &str) -> Problem {
        let f = Formulation::load(name).unwrap();
        Problem::new(snapshot(&f, 600, 0.3, 2, Forecast::Mean).unwrap())
    }

    /// Random speeds inside the rate-limit polytope, away from integers.
    fn random_speeds(p: &Problem, rng: &mut Stream) -> Vec<f64> {
        let b = &p.instance.model.belt;
        let t = p.n_vars();
        let mut r = vec![p.instance.start.r; t];
        for k in 1..t {
            let u = b.u_min + (b.u_max - b.u_min) * rng.uniform();
            r[k] = (r[k - 1] + u).clamp(b.r_min, b.r_max);
        }
        r
    }

    #[test]
    fn narrow_widths_give_the_true_value() {
        for name in ["paper-3mat", "paper-2mat-metered"] {
            let p = problem(name);
            let mut rng = Stream::new(11, "smooth-true");
            let poly = SpeedPolytope::of(&p);
            let mut sw = SmoothWorkspace::new(&p, 1e-9, 1e-9);
            let mut ws = p.workspace();
            let t = p.n_vars();
            for _ in 0..5 {
                let r = random_speeds(&p, &mut rng);
                let mut u = vec![0.0; t];
                poly.changes_of(&r[1..], &mut u[..t - 1]);
                let truth = p.value(&u, &mut ws);
                let smooth = sw.value(&p, &r[1..]);
                assert_relative_eq!(smooth, truth, max_relative = 1e-8);
            }
        }
    }

    #[test]
    fn the_gradient_matches_central_differences() {
        for (name, extras) in [("paper-3mat", false), ("paper-2mat-metered", false), ("paper-3mat", true)] {
            let mut p = problem(name);
            if extras {
                // A terminal value and operating costs, both smooth, enter as they are.
                let nm = p.instance.model.state_len();
                p.instance.terminal = Some((0..nm).map(|j| 0.01 * (j % 7) as f64).collect());
                p.set_costs(OperatingCosts::new(0.2, [0.5, 0.3, 0.1], 5.0, 0.25, 1.0));
            }
            for eps in [0.05, 0.3] {
                let mut rng = Stream::new(12, "smooth-grad");
                let mut sw = SmoothWorkspace::new(&p, eps, eps);
                let mut r = random_speeds(&p, &mut rng);
                // Some speeds inside the bands around integers, where three shifts act.
                for k in [3, 9, 40] {
                    r[k] = r[k].round() + 0.3 * eps * if k % 2 == 0 { 1.0 } else { -1.0 };
                }
                sw.value(&p, &r[1..]);
                sw.gradient(&p);
                let g = sw.speed_derivatives().to_vec();
                let h = 1e-6;
                for k in [1, 2, 3, 7, 9, 30, 40, p.n_vars() / 2, p.n_vars() - 2] {
                    let (mut a, mut b) = (r.clone(), r.clone());
                    a[k] += h;
                    b[k] -= h;
                    let fd = (sw.value(&p, &a[1..]) - sw.value(&p, &b[1..])) / (2.0 * h);
                    assert_relative_eq!(g[k], fd, epsilon = 1e-7, max_relative = 1e-5);
                }
            }
        }
    }

    #[test]
    fn the_taps_are_a_partition_of_unity_with_mean_shift_r() {
        for e in [0.01, 0.2] {
            for k in 0..=400 {
                let r = e + (4.0 - e) * k as f64 / 400.0;
                let tp = Taps::of(r, e, 40);
                let sum: f64 = tp.w[..tp.len].iter().sum();
                let dsum: f64 = tp.dw[..tp.len].iter().sum();
                assert_relative_eq!(sum, 1.0, epsilon = 1e-12);
                assert_relative_eq!(dsum, 0.0, epsilon = 1e-12);
                assert_relative_eq!(tp.r_eff(), r, epsilon = 1e-12);
                assert_relative_eq!(tp.dr_eff(), 1.0, epsilon = 1e-12);
                // Away from integers the true interpolation weights.
                let f = r - r.floor();
                if f > e && f < 1.0 - e {
                    assert_eq!((tp.s0, tp.len), (r.floor() as usize, 2));
                    assert_relative_eq!(tp.w[1], f, epsilon = 1e-12);
                }
            }
        }
    }

    #[test]
    fn picking_is_exact_outside_its_band_and_c1_at_its_edges() {
        let (c, e) = (0.8, 0.1);
        for (load, want) in [(0.5, 0.5), (0.72, 0.72), (0.88, 0.8), (2.0, 0.8)] {
            assert_relative_eq!(smooth_pick(load, c, e).0, want, epsilon = 1e-12);
        }
        for edge in [c - e * c, c + e * c] {
            let (lo, hi) = (smooth_pick(edge - 1e-9, c, e), smooth_pick(edge + 1e-9, c, e));
            assert_relative_eq!(lo.0, hi.0, epsilon = 1e-8);
            assert_relative_eq!(lo.1, hi.1, epsilon = 1e-7);
        }
        assert_eq!(smooth_pick(0.3, 0.0, e), (0.0, 0.0));
    }
}
