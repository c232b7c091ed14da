//! Hessian-vector products of `J` over the speeds (the speed space of
//! [`crate::mpc::speed_space`]), exact, by forward-over-adjoint: the recording rollout and
//! the reverse sweep of [`crate::mpc::gradient`] run on dual numbers `a + b eps`
//! (`eps^2 = 0`) with the speeds seeded as `r_k + v_k eps`. The real parts are `J` and its
//! gradient `g = dJ/dr`; the `eps` parts are the directional derivatives `g . v` and
//! `H v`, the exact derivative of the adjoint gradient along `v` on the smooth piece of `J`
//! the point lies on.
//!
//! Decision variables are the speeds `r_1..r_{T-1}` (volumes per step; `r_0` is the
//! current speed, `u_{T-1}` reaches no step), so no clamp acts. The branches of the
//! piecewise-smooth `J` are taken at the point, as the adjoint takes them: the interpolation
//! segment `[floor r, floor r + 1]` (at an integer top speed the one below), and for a
//! station at exactly its capacity the "picks everything" branch. At such a kink `H v` is
//! that branch's (one-sided) second derivative.
//!
//! Cost: about twice one value and gradient (every operation carries two numbers); no
//! allocation after the [`HessWorkspace`] is made.

use std::ops::{Add, AddAssign, Div, Mul, Neg, Sub};

use super::{OperatingCosts, Problem};
use crate::model::InfeedMode;

/// A dual number `v + d eps` with `eps^2 = 0`: a value and its directional derivative.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Dual {
    /// The value.
    pub v: f64,
    /// The derivative along the seeded direction.
    pub d: f64,
}

impl Dual {
    /// A constant (derivative 0).
    #[inline]
    pub fn c(v: f64) -> Self {
        Dual { v, d: 0.0 }
    }
}

impl Add for Dual {
    type Output = Dual;
    #[inline]
    fn add(self, o: Dual) -> Dual {
        Dual { v: self.v + o.v, d: self.d + o.d }
    }
}

impl Sub for Dual {
    type Output = Dual;
    #[inline]
    fn sub(self, o: Dual) -> Dual {
        Dual { v: self.v - o.v, d: self.d - o.d }
    }
}

impl Mul for Dual {
    type Output = Dual;
    #[inline]
    fn mul(self, o: Dual) -> Dual {
        Dual { v: self.v * o.v, d: self.d * o.v + self.v * o.d }
    }
}

impl Div for Dual {
    type Output = Dual;
    #[inline]
    fn div(self, o: Dual) -> Dual {
        let q = self.v / o.v;
        Dual { v: q, d: (self.d - q * o.d) / o.v }
    }
}

impl Neg for Dual {
    type Output = Dual;
    #[inline]
    fn neg(self) -> Dual {
        Dual { v: -self.v, d: -self.d }
    }
}

impl AddAssign for Dual {
    #[inline]
    fn add_assign(&mut self, o: Dual) {
        self.v += o.v;
        self.d += o.d;
    }
}

/// Working memory of [`gradient_and_hvp`] for one problem size, allocated once.
#[derive(Clone, Debug)]
pub struct HessWorkspace {
    nm: usize,
    horizon: usize,
    /// States before each step `x_0..x_T` (`(T+1) n m`).
    xs: Vec<Dual>,
    /// The slice each station saw before it picked, per step.
    pre: Vec<Dual>,
    pre_len: usize,
    /// Loads per step and station.
    loads: Vec<Dual>,
    /// Adjoints of the state after and before a step's transport (`n m` each).
    lam: Vec<Dual>,
    gx: Vec<Dual>,
}

impl HessWorkspace {
    /// Memory for `problem`.
    pub fn new(problem: &Problem) -> Self {
        let model = &problem.instance.model;
        let (nm, t, ns) = (model.state_len(), problem.n_vars(), model.belt.stations.len());
        let len: usize = model.belt.stations.iter().map(|st| st.end - st.first).sum();
        HessWorkspace {
            nm,
            horizon: t,
            xs: vec![Dual::default(); (t + 1) * nm],
            pre: vec![Dual::default(); t * len],
            pre_len: len,
            loads: vec![Dual::default(); t * ns],
            lam: vec![Dual::default(); nm],
            gx: vec![Dual::default(); nm],
        }
    }

    fn fits(&self, problem: &Problem) -> bool {
        let model = &problem.instance.model;
        let len: usize = model.belt.stations.iter().map(|st| st.end - st.first).sum();
        self.nm == model.state_len()
            && self.horizon == problem.n_vars()
            && self.pre_len == len
            && self.loads.len() == self.horizon * model.belt.stations.len()
    }
}

/// The interpolation branch `(s, f)` of speed `r` as the adjoint takes it (see
/// `crate::mpc::gradient`): the floor, except at an integer top speed, where the segment
/// below (`f = 1`).
#[inline]
fn branch(r: f64, r_max: f64) -> usize {
    let s = r as usize;
    if r == s as f64 && r >= r_max && r >= 1.0 {
        s - 1
    } else {
        s
    }
}

/// Upstream density, entered quantity and their derivatives in `r` for infeed value `q`.
#[inline]
fn infeed(mode: InfeedMode, r: Dual, q: f64) -> (Dual, Dual, Dual, f64) {
    match mode {
        InfeedMode::Hopper => (Dual::c(q), r * Dual::c(q), Dual::c(0.0), q),
        InfeedMode::Metered if r.v > 0.0 => (Dual::c(q) / r, Dual::c(q), Dual::c(-q) / (r * r), 0.0),
        InfeedMode::Metered => (Dual::c(0.0), Dual::c(q), Dual::c(0.0), 0.0),
    }
}

/// `J`, its gradient over the speeds `g = dJ/dr` (into `grad`) and the Hessian-vector
/// product `H v` (into `hv`) at the speeds `r = r_1..r_{T-1}` (volumes per step, inside
/// `[r_min, r_max]`); `v`, `grad` and `hv` have `T - 1` entries. Returns `(J, g . v)` ($,
/// $ per unit of `v`).
pub fn gradient_and_hvp(problem: &Problem, r: &[f64], v: &[f64], hw: &mut HessWorkspace, grad: &mut [f64], hv: &mut [f64]) -> (f64, f64) {
    if !hw.fits(problem) {
        *hw = HessWorkspace::new(problem);
    }
    let t = problem.n_vars();
    debug_assert!(r.len() + 1 == t && v.len() + 1 == t && grad.len() + 1 == t && hv.len() + 1 == t);
    let speed = |k: usize| if k == 0 { Dual::c(problem.instance.start.r) } else { Dual { v: r[k - 1], d: v[k - 1] } };
    let mut total = forward(problem, &speed, hw);
    backward(problem, &speed, hw, grad, hv);
    if let Some(c) = problem.costs() {
        total += -with_costs(c, t, &speed, grad, hv);
    }
    (total.v, total.d)
}

/// The operating costs of the speeds (energy of every step, wear of every change), as a
/// dual number; their gradient and Hessian-vector product are subtracted from `grad` and
/// `hv` (the costs are smooth: energy `e0 + e1 r + e2 r^2`, wear `w (r_k - r_{k-1})^2`).
fn with_costs(c: &OperatingCosts, t: usize, speed: &dyn Fn(usize) -> Dual, grad: &mut [f64], hv: &mut [f64]) -> Dual {
    let [e0, e1, e2] = c.energy;
    let (e0, e1, e2, w) = (Dual::c(e0), Dual::c(e1), Dual::c(e2), Dual::c(c.wear));
    let two = Dual::c(2.0);
    let mut total = Dual::c(0.0);
    for k in 0..t {
        let rk = speed(k);
        total += e0 + e1 * rk + e2 * rk * rk;
        if k > 0 {
            let d = rk - speed(k - 1);
            total += w * d * d;
        }
        if k >= 1 {
            // d cost / d r_k, as `OperatingCosts::derivative`.
            let mut dc = e1 + two * e2 * rk + two * w * (rk - speed(k - 1));
            if k + 1 < t {
                dc += -(two * w * (speed(k + 1) - rk));
            }
            grad[k - 1] -= dc.v;
            hv[k - 1] -= dc.d;
        }
    }
    total
}

fn forward(problem: &Problem, speed: &dyn Fn(usize) -> Dual, hw: &mut HessWorkspace) -> Dual {
    let inst = &problem.instance;
    let model = &inst.model;
    let belt = &model.belt;
    let econ = &model.economics;
    let (n, m, nm) = (model.n_materials(), model.n_volumes(), hw.nm);
    let ns = belt.stations.len();
    let inflow = problem.inflow();
    for (d, x) in hw.xs[..nm].iter_mut().zip(&inst.start.x) {
        *d = Dual::c(*x);
    }
    let mut total = Dual::c(0.0);
    for k in 0..hw.horizon {
        let rk = speed(k);
        let s = branch(rk.v, belt.r_max);
        let f = rk - Dual::c(s as f64);
        let w = Dual::c(1.0) - f;
        let (cur, next) = hw.xs[k * nm..(k + 2) * nm].split_at_mut(nm);
        for i in 0..n {
            let q = inflow[k * n + i];
            let (up, entered, _, _) = infeed(belt.infeed_mode, rk, q);
            let (x, y) = (&cur[i * m..(i + 1) * m], &mut next[i * m..(i + 1) * m]);
            let tail = |from: usize| x[from.min(m)..].iter().fold(Dual::c(0.0), |a, b| a + *b);
            let out = w * tail(m.saturating_sub(s)) + f * tail(m.saturating_sub(s + 1));
            total += Dual::c(econ.tipping_fee) * entered;
            if model.is_targeted(i) {
                total += -(Dual::c(econ.opportunity_cost[i]) * out);
            }
            for (j, yj) in y.iter_mut().enumerate() {
                *yj = if j < s {
                    up
                } else if j == s {
                    w * x[0] + f * up
                } else {
                    w * x[j - s] + f * x[j - s - 1]
                };
            }
            if belt.infeed_mode == InfeedMode::Metered && rk.v == 0.0 {
                y[0] += Dual::c(q);
            }
        }
        let mut pre_at = k * hw.pre_len;
        for (st_k, st) in belt.stations.iter().enumerate() {
            let lo = st.material * m + st.first;
            let xs = &mut next[lo..lo + st.end - st.first];
            let mut load = Dual::c(0.0);
            for (p, x) in hw.pre[pre_at..pre_at + xs.len()].iter_mut().zip(xs.iter()) {
                *p = *x;
                load += *x;
            }
            pre_at += xs.len();
            hw.loads[k * ns + st_k] = load;
            let price = Dual::c(econ.price[st.material]);
            if load.v > st.capacity {
                let p = Dual::c(1.0) - Dual::c(st.capacity) / load;
                xs.iter_mut().for_each(|x| *x = p * *x);
                total += price * Dual::c(st.capacity);
            } else {
                xs.iter_mut().for_each(|x| *x = Dual::c(0.0));
                total += price * load;
            }
        }
    }
    if let Some(tw) = &inst.terminal {
        for (a, x) in tw.iter().zip(&hw.xs[hw.horizon * nm..]) {
            total += Dual::c(*a) * *x;
        }
    }
    total
}

fn backward(problem: &Problem, speed: &dyn Fn(usize) -> Dual, hw: &mut HessWorkspace, grad: &mut [f64], hv: &mut [f64]) {
    let inst = &problem.instance;
    let model = &inst.model;
    let belt = &model.belt;
    let econ = &model.economics;
    let (n, m, nm) = (model.n_materials(), model.n_volumes(), hw.nm);
    let ns = belt.stations.len();
    let inflow = problem.inflow();
    match &inst.terminal {
        Some(tw) => hw.lam.iter_mut().zip(tw).for_each(|(l, a)| *l = Dual::c(*a)),
        None => hw.lam.fill(Dual::c(0.0)),
    }
    for k in (0..hw.horizon).rev() {
        // Picking, stations in reverse order.
        let mut pre_end = (k + 1) * hw.pre_len;
        for (st_k, st) in belt.stations.iter().enumerate().rev() {
            let width = st.end - st.first;
            let lo = st.material * m + st.first;
            let pre = &hw.pre[pre_end - width..pre_end];
            pre_end -= width;
            let load = hw.loads[k * ns + st_k];
            let lam = &mut hw.lam[lo..lo + width];
            if load.v > st.capacity {
                let p = Dual::c(1.0) - Dual::c(st.capacity) / load;
                let dot = lam.iter().zip(pre).fold(Dual::c(0.0), |a, (l, x)| a + *l * *x);
                let c = Dual::c(st.capacity) / (load * load) * dot;
                lam.iter_mut().for_each(|l| *l = p * *l + c);
            } else {
                lam.fill(Dual::c(econ.price[st.material]));
            }
        }
        // Transport and infeed, block by block: the state adjoint and dJ/dr_k.
        let rk = speed(k);
        let s = branch(rk.v, belt.r_max);
        let f = rk - Dual::c(s as f64);
        let w = Dual::c(1.0) - f;
        let x_all = &hw.xs[k * nm..(k + 1) * nm];
        let mut g_r = Dual::c(0.0);
        for i in 0..n {
            let (x, gy, gx) = (&x_all[i * m..(i + 1) * m], &hw.lam[i * m..(i + 1) * m], &mut hw.gx[i * m..(i + 1) * m]);
            let c_out = Dual::c(if model.is_targeted(i) { -econ.opportunity_cost[i] } else { 0.0 });
            let at = |p: usize| if p < m { gy[p] } else { c_out };
            for (a, g) in gx.iter_mut().enumerate() {
                *g = w * at(a + s) + f * at(a + s + 1);
            }
            let q = inflow[k * n + i];
            let (up, _, dup, dentered) = infeed(belt.infeed_mode, rk, q);
            let mut d = Dual::c(econ.tipping_fee * dentered);
            if s < m {
                for j in s + 1..m {
                    d += gy[j] * (x[j - s - 1] - x[j - s]);
                }
                d += gy[s] * (up - x[0] + f * dup);
                d += c_out * x[m - s - 1];
            }
            for g in &gy[..s.min(m)] {
                d += dup * *g;
            }
            g_r += d;
        }
        std::mem::swap(&mut hw.lam, &mut hw.gx);
        if k >= 1 {
            grad[k - 1] = g_r.v;
            hv[k - 1] = g_r.d;
        }
    }
}
