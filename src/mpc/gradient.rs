//! The exact gradient of `J(u)` by reverse mode: one forward rollout that records what the
//! backward sweep needs, then one sweep back through picking (the `min` of load and
//! capacity), transport (the interpolation between integer shifts) and the speed clamp.
//!
//! The forward pass repeats the step of [`crate::model::Belt::step`] (DESIGN.md section 2)
//! so that it can keep the intermediate states; a test checks that both give the same
//! value to rounding. Picking has no branch on `load > capacity` in the forward pass
//! (the helpers are shared with the rollout).
//!
//! # What is returned at a kink
//! `J` is piecewise smooth in `u`; its kinks come from the speed clamp, integer speeds and
//! loads at capacity.
//!
//! - **Speed clamp and integer speeds.** A change of `u_k` moves `r_{k+1}` and, since
//!   `r_{l+1} = clamp(r_l + u_l)` is monotone, moves every later speed the same way until a
//!   clamp stops it: a rise passes a step that is free or on `r_min` and stops at one on
//!   `r_max`; a fall passes a free step or one on `r_max` and stops at one on `r_min`
//!   (a speed within `1e-9 (1 + r_max)` of a bound is on it; beyond the bound, clamped, `J`
//!   is flat). At an integer speed `s` (within the same rounding) the interpolation's
//!   derivative is taken from the branch above (shift `s`) for a rise and from the branch
//!   below (shift `s - 1`, weight 1) for a fall.
//!   The sweep carries both one-sided derivatives of `J` in each speed, `D+` (rise) and
//!   `D-` (fall), exactly, along whole runs of clamped steps.
//! - **Component reported.** For `u_k` with right derivative `D+` and left derivative `D-`,
//!   the gradient holds the one-sided derivative of the side along which `J` rises faster:
//!   `D+` if `D+ > 0` and `D+ >= -D-`, else `D-` if `D- < 0`, else 0 (neither side rises).
//!   Where `J` is smooth both agree and this is the derivative. On a run at `r_max`, for
//!   instance, `D+ = 0` and the component is the left derivative of the composed map
//!   when slowing down pays, 0 otherwise.
//! - **Load at capacity.** `load == capacity` takes the "picks everything" branch (the
//!   derivative of the side where the load is below capacity).
//!
//! Cost at paper scale (n = 3, m = 40, T = 100): about 6 us for the recording forward
//! pass and 10 us for the sweep; the one-sided bookkeeping is two scalars per step, plus a
//! second speed derivative at the (rare) steps that sit exactly on an integer speed.
//! Measurements are in `benchmarks/README.md`.

use crate::model::{discharged, remaining_fraction, InfeedMode, Model};

use super::{OperatingCosts, Problem};

/// How the speed clamp acted at one step (shared with the network's passes).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Clamp {
    /// `r_k + u_k` strictly inside the speed limits.
    Free,
    /// On the top speed (within rounding).
    AtMax,
    /// On the slowest speed (within rounding).
    AtMin,
    /// Beyond a limit: clamped, `J` flat in `u_k`.
    Strict,
}

/// A station as the passes use it: its slice `lo..hi` of the flat state, where its
/// record starts in a step's block of `pre`, its capacity (units per step) and the price of
/// what it picks ($ per unit).
#[derive(Clone, Copy, Debug)]
struct Pick {
    lo: usize,
    hi: usize,
    pre: usize,
    capacity: f64,
    price: f64,
}

/// Working memory of [`value_and_gradient`] for one problem size, allocated once.
#[derive(Clone, Debug)]
pub struct GradWorkspace {
    nm: usize,
    horizon: usize,
    /// States before each step, `x_0..x_{T-1}` then `x_T` (`(T+1)*n*m`).
    xs: Vec<f64>,
    /// Speeds `r_0..r_{T-1}` (volumes per step).
    r: Vec<f64>,
    /// How the clamp of `r_{k+1} = clamp(r_k + u_k)` acted.
    clamp: Vec<Clamp>,
    /// The slice each station saw before it picked, per step (`T * sum of widths`).
    pre: Vec<f64>,
    pre_len: usize,
    /// Loads per step and station (`T*S`, units).
    loads: Vec<f64>,
    /// Adjoint of the state after a step, and the adjoint before its transport (`n*m`
    /// each; swapped after every step of the sweep).
    lam: Vec<f64>,
    gx: Vec<f64>,
    /// Whether some station targets material `i` (its discharge is then "missed").
    targeted: Vec<bool>,
    /// Upstream density of each material in the step being taken (`n`).
    up: Vec<f64>,
    /// The stations, in order.
    picks: Vec<Pick>,
    /// `dJ/dr_k` of the last sweep with the speeds as independent variables (`T`).
    dr: Vec<f64>,
}

impl GradWorkspace {
    /// Memory for `problem`.
    pub fn new(problem: &Problem) -> Self {
        let model = &problem.instance.model;
        let (nm, t, ns, n) = (model.state_len(), problem.n_vars(), model.belt.stations.len(), model.n_materials());
        let len: usize = model.belt.stations.iter().map(|st| st.end - st.first).sum();
        let mut gw = GradWorkspace {
            nm,
            horizon: t,
            xs: vec![0.0; (t + 1) * nm],
            r: vec![0.0; t],
            clamp: vec![Clamp::Free; t],
            pre: vec![0.0; t * len],
            pre_len: len,
            loads: vec![0.0; t * ns],
            lam: vec![0.0; nm],
            gx: vec![0.0; nm],
            targeted: Vec::with_capacity(n),
            up: vec![0.0; n],
            picks: Vec::with_capacity(ns),
            dr: vec![0.0; t],
        };
        let fits = gw.prepare(problem);
        debug_assert!(fits);
        gw
    }

    /// Whether the memory has the sizes `problem` needs; if so, also reads the stations,
    /// prices and targeted materials of its model afresh (the same workspace may serve
    /// problems of one size but other stations, capacities or prices). No allocation.
    fn prepare(&mut self, problem: &Problem) -> bool {
        let model = &problem.instance.model;
        let (ns, n, m) = (model.belt.stations.len(), model.n_materials(), model.n_volumes());
        if !(self.fits(problem) && self.loads.len() == self.horizon * ns && self.up.len() == n) {
            return false;
        }
        self.targeted.clear();
        self.targeted.extend((0..n).map(|i| model.is_targeted(i)));
        self.picks.clear();
        let mut pre = 0;
        for st in &model.belt.stations {
            let (lo, hi) = (st.material * m + st.first, st.material * m + st.end);
            self.picks.push(Pick { lo, hi, pre, capacity: st.capacity, price: model.economics.price[st.material] });
            pre += hi - lo;
        }
        // The records of the stations' slices must have the widths this model's have.
        pre == self.pre_len
    }

    /// `dJ/dr_k`, `k = 0..T-1`, of the last gradient sweep, with the speeds as independent
    /// variables (the speed-space view of [`crate::mpc::speed_space`], where no clamp acts):
    /// the derivative through step `k`'s own transport and infeed and everything downstream
    /// of its state, $ per (volume per step). At an integer speed, the rule of the module
    /// doc picks the side. Entry 0 belongs to the current speed, which no plan changes.
    pub fn speed_derivatives(&self) -> &[f64] {
        &self.dr
    }

    fn fits(&self, problem: &Problem) -> bool {
        self.nm == problem.instance.model.state_len() && self.horizon == problem.n_vars()
    }
}

/// How close a speed must be to a bound or an integer to count as on it (volumes per step):
/// `1e-9 (1 + r_max)`, far above the rounding of plans that land there, far below any step.
#[inline]
pub(crate) fn on_bound_tol(r_max: f64) -> f64 {
    1e-9 * (1.0 + r_max)
}

/// The interpolation branch `(s, f)`, `r = s + f`, whose derivative the sweep returns: the
/// floor, except at an integer top speed, where only slowing down is feasible and the left
/// branch `(r - 1, 1)` (same value) gives the derivative that matters.
#[inline]
pub(crate) fn branch(r: f64, r_max: f64) -> (usize, f64) {
    // r >= 0, so the truncating cast is the floor (and needs no call to libm's `floor`).
    let s = (r as usize) as f64;
    if r == s && r >= r_max && r >= 1.0 {
        (s as usize - 1, 1.0)
    } else {
        (s as usize, r - s)
    }
}

/// Upstream density and entered quantity of one material at speed `r`, and their
/// derivatives in `r`: `(up, entered, d up/dr, d entered/dr)`.
#[inline]
fn infeed_terms(mode: InfeedMode, r: f64, q: f64) -> (f64, f64, f64, f64) {
    let (up, entered) = mode.feed(r, q);
    match mode {
        InfeedMode::Hopper => (up, entered, 0.0, q),
        InfeedMode::Metered if r > 0.0 => (up, entered, -q / (r * r), 0.0),
        InfeedMode::Metered => (up, entered, 0.0, 0.0),
    }
}

/// `J(u)` and its gradient `dJ/du` (written to `grad`, length `T`) on the true model, by
/// one forward rollout and one reverse sweep. No allocation: `gw` holds all memory.
pub fn value_and_gradient(problem: &Problem, u: &[f64], gw: &mut GradWorkspace, grad: &mut [f64]) -> f64 {
    if !gw.prepare(problem) {
        *gw = GradWorkspace::new(problem);
    }
    let inst = &problem.instance;
    let model = &inst.model;
    let t = problem.n_vars();
    debug_assert_eq!(u.len(), t);
    debug_assert_eq!(grad.len(), t);
    let value = forward(model, &inst.start.x, inst.start.r, u, problem.inflow(), inst.terminal.as_deref(), gw);
    backward(model, problem.inflow(), inst.terminal.as_deref(), problem.costs(), gw, grad);
    with_costs(value, problem, gw)
}

/// `value` less the operating costs of the recorded speeds, when the problem has costs.
#[inline]
fn with_costs(value: f64, problem: &Problem, gw: &GradWorkspace) -> f64 {
    match problem.costs() {
        None => value,
        Some(c) => value - c.of_speeds(&gw.r),
    }
}

/// `J(u)` by the recording forward pass alone (the same value as [`Problem::value`]); a
/// following [`gradient_of_recorded`] gives its gradient without a second rollout. A line
/// search that evaluates its trial points this way pays only the sweep at the accepted one.
pub fn value_recorded(problem: &Problem, u: &[f64], gw: &mut GradWorkspace) -> f64 {
    if !gw.prepare(problem) {
        *gw = GradWorkspace::new(problem);
    }
    let inst = &problem.instance;
    debug_assert_eq!(u.len(), problem.n_vars());
    let value = forward(&inst.model, &inst.start.x, inst.start.r, u, problem.inflow(), inst.terminal.as_deref(), gw);
    with_costs(value, problem, gw)
}

/// `dJ/du` (into `grad`) at the plan of the last [`value_recorded`] call on `gw` for this
/// problem: the reverse sweep only.
pub fn gradient_of_recorded(problem: &Problem, gw: &mut GradWorkspace, grad: &mut [f64]) {
    debug_assert!(gw.fits(problem));
    debug_assert_eq!(grad.len(), problem.n_vars());
    let inst = &problem.instance;
    backward(&inst.model, problem.inflow(), inst.terminal.as_deref(), problem.costs(), gw, grad);
}

/// The recording forward pass; returns `J`.
fn forward(model: &Model, x0: &[f64], r0: f64, u: &[f64], inflow: &[f64], terminal: Option<&[f64]>, gw: &mut GradWorkspace) -> f64 {
    let (n, m, nm) = (model.n_materials(), model.n_volumes(), gw.nm);
    let belt = &model.belt;
    let econ = &model.economics;
    let ns = belt.stations.len();
    gw.xs[..nm].copy_from_slice(x0);
    let mut r = r0;
    let mut total = 0.0;
    for k in 0..gw.horizon {
        gw.r[k] = r;
        let (cur, next) = gw.xs[k * nm..(k + 2) * nm].split_at_mut(nm);
        let q = &inflow[k * n..(k + 1) * n];
        let (s, f) = branch(r, belt.r_max);
        let mut value = 0.0;
        // Each x[a] sends w to a+s and f to a+s+1; past m-1 it is discharged. What leaves
        // is read off `cur` before the shift, then all blocks shift in one pass (a block's
        // first s+1 entries, which read upstream of it, are rewritten after).
        let w = 1.0 - f;
        for i in 0..n {
            let x = &cur[i * m..(i + 1) * m];
            let (up, entered, _, _) = infeed_terms(belt.infeed_mode, r, q[i]);
            gw.up[i] = up;
            let out = discharged(x, s, f);
            value += econ.tipping_fee * entered;
            if gw.targeted[i] {
                value -= econ.opportunity_cost[i] * out;
            }
        }
        if s < m {
            for ((o, a), b) in next[s + 1..].iter_mut().zip(&cur[1..nm - s]).zip(&cur[..nm - s - 1]) {
                *o = w * a + f * b;
            }
        }
        for i in 0..n {
            let (x, y, up) = (&cur[i * m..(i + 1) * m], &mut next[i * m..(i + 1) * m], gw.up[i]);
            if s >= m {
                y.fill(up);
            } else {
                y[s] = w * x[0] + f * up;
                y[..s].fill(up);
            }
            if belt.infeed_mode == InfeedMode::Metered && r == 0.0 {
                y[0] += q[i];
            }
        }
        let (pre_k, loads_k) = (&mut gw.pre[k * gw.pre_len..(k + 1) * gw.pre_len], &mut gw.loads[k * ns..(k + 1) * ns]);
        for (pk, load_k) in gw.picks.iter().zip(loads_k.iter_mut()) {
            let xs = &mut next[pk.lo..pk.hi];
            let pre = &mut pre_k[pk.pre..pk.pre + xs.len()];
            // The record and the load in one pass (summed in order from -0.0, as `sum`).
            let mut load = -0.0;
            for (p, v) in pre.iter_mut().zip(xs.iter()) {
                *p = *v;
                load += *v;
            }
            *load_k = load;
            let p = remaining_fraction(load, pk.capacity);
            xs.iter_mut().for_each(|v| *v *= p);
            value += pk.price * load.min(pk.capacity);
        }
        total += value;
        let raw = r + u[k];
        // Within rounding of a bound (where normalised plans land) the speed is on the bound.
        let tol = on_bound_tol(belt.r_max);
        gw.clamp[k] = if raw > belt.r_max + tol || raw < belt.r_min - tol {
            Clamp::Strict
        } else if raw >= belt.r_max - tol {
            Clamp::AtMax
        } else if raw <= belt.r_min + tol {
            Clamp::AtMin
        } else {
            Clamp::Free
        };
        r = belt.next_speed(r, u[k]);
    }
    if let Some(tw) = terminal {
        total += tw.iter().zip(&gw.xs[gw.horizon * nm..]).map(|(a, b)| a * b).sum::<f64>();
    }
    total
}

/// `y = L(s + f) x` with `up` entering (DESIGN.md section 2); returns what leaves.
#[cfg(test)]
fn transport_forward(x: &[f64], y: &mut [f64], s: usize, f: f64, up: f64) -> f64 {
    let m = x.len();
    let w = 1.0 - f;
    let out = discharged(x, s, f);
    if s >= m {
        y.fill(up);
        return out;
    }
    for ((o, a), b) in y[s + 1..].iter_mut().zip(&x[1..m - s]).zip(&x[..m - s - 1]) {
        *o = w * a + f * b;
    }
    y[s] = w * x[0] + f * up;
    y[..s].fill(up);
    out
}

/// The adjoint of [`transport_forward`]: from the adjoint `gy` of `y` (and `c_out`, the
/// value of a unit discharged), writes the adjoint of `x` into `gx` and returns the
/// derivative of the value in `r` through `y`, the discharge and `up` (`dup = d up/dr`).
/// The sweep runs the same two parts, [`adjoint_shift_ends`] after one shift of all
/// blocks, and [`speed_derivative`].
#[cfg(test)]
#[allow(clippy::too_many_arguments)]
fn transport_backward(x: &[f64], gy: &[f64], gx: &mut [f64], s: usize, f: f64, up: f64, dup: f64, c_out: f64) -> f64 {
    let m = x.len();
    if s < m {
        let w = 1.0 - f;
        for ((g, a), b) in gx[..m - s - 1].iter_mut().zip(&gy[s..m - 1]).zip(&gy[s + 1..]) {
            *g = w * a + f * b;
        }
    }
    adjoint_shift_ends(gy, gx, s, f, c_out);
    speed_derivative(x, gy, s, f, up, dup, c_out)
}

/// The entries of the transport adjoint `gx[a] = w G(a+s) + f G(a+s+1)` (`G(p) = gy[p]` on
/// the belt, `c_out` past its end) that read past the end of the block: `a >= m-s-1`.
#[inline]
pub(crate) fn adjoint_shift_ends(gy: &[f64], gx: &mut [f64], s: usize, f: f64, c_out: f64) {
    let m = gy.len();
    if s >= m {
        gx.fill(c_out);
    } else {
        gx[m - s - 1] = (1.0 - f) * gy[m - 1] + f * c_out;
        gx[m - s..].fill(c_out);
    }
}

/// The derivative in `r` of the value through one block's transport: through `y` (adjoint
/// `gy`), the discharge (worth `c_out` a unit) and the upstream density (`dup = d up/dr`).
#[inline]
pub(crate) fn speed_derivative(x: &[f64], gy: &[f64], s: usize, f: f64, up: f64, dup: f64, c_out: f64) -> f64 {
    let m = x.len();
    // dy_j/dr = x[j-s-1] - x[j-s] for j > s; up - x[0] at j = s; plus the moving `up`.
    let mut d = 0.0;
    if s < m {
        d += diff_dot(&gy[s + 1..], &x[..m - s - 1], &x[1..m - s]);
        d += gy[s] * (up - x[0] + f * dup);
        // d out / dr = x[m-s-1].
        d += c_out * x[m - s - 1];
    }
    if dup != 0.0 {
        d += dup * gy[..s.min(m)].iter().sum::<f64>();
    }
    d
}

/// `sum g_j (a_j - b_j)` over equal-length slices, with four independent accumulators: a
/// single running sum is one long chain of dependent additions (the sweep's bottleneck);
/// four chains let the additions overlap. Also the Armijo test's linear term of the
/// quasi-Newton line search.
#[inline]
pub(crate) fn diff_dot(g: &[f64], a: &[f64], b: &[f64]) -> f64 {
    let n = g.len().min(a.len()).min(b.len());
    let (g, a, b) = (&g[..n], &a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (gc, ac, bc) = (g.chunks_exact(4), a.chunks_exact(4), b.chunks_exact(4));
    let rest: f64 = gc.remainder().iter().zip(ac.remainder()).zip(bc.remainder()).map(|((g, a), b)| g * (a - b)).sum();
    for ((g, a), b) in gc.zip(ac).zip(bc) {
        for l in 0..4 {
            acc[l] += g[l] * (a[l] - b[l]);
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest
}

/// `a . b` with four independent accumulators (one running sum would be a chain of
/// dependent additions): the dense BFGS products of the quasi-Newton solvers and the
/// smooth model's sweep.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ac, bc) = (a.chunks_exact(4), b.chunks_exact(4));
    let rest: f64 = ac.remainder().iter().zip(bc.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ac.zip(bc) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + rest
}

/// The reverse sweep over the recorded pass; the operating costs `costs`, smooth in the
/// speeds, add their derivative to both one-sided derivatives of each speed.
fn backward(
    model: &Model,
    inflow: &[f64],
    terminal: Option<&[f64]>,
    costs: Option<&OperatingCosts>,
    gw: &mut GradWorkspace,
    grad: &mut [f64],
) {
    let (n, m, nm) = (model.n_materials(), model.n_volumes(), gw.nm);
    let belt = &model.belt;
    let econ = &model.economics;
    let ns = belt.stations.len();
    match terminal {
        Some(tw) => gw.lam.copy_from_slice(tw),
        None => gw.lam.fill(0.0),
    }
    // One-sided derivatives of J in r_{k+1}: for a rise (`plus`) and for a fall (`minus`).
    // The clamp is monotone, so a perturbation keeps its sign down the chain of speeds.
    let (mut plus_next, mut minus_next) = (0.0, 0.0);
    for k in (0..gw.horizon).rev() {
        // Picking, stations in reverse order.
        let (pre_k, loads_k) = (&gw.pre[k * gw.pre_len..(k + 1) * gw.pre_len], &gw.loads[k * ns..(k + 1) * ns]);
        for (pk, &load) in gw.picks.iter().zip(loads_k).rev() {
            let lam = &mut gw.lam[pk.lo..pk.hi];
            let pre = &pre_k[pk.pre..pk.pre + lam.len()];
            if load > pk.capacity {
                let p = 1.0 - pk.capacity / load;
                let dot: f64 = lam.iter().zip(pre).map(|(a, b)| a * b).sum();
                let c = pk.capacity / (load * load) * dot;
                lam.iter_mut().for_each(|a| *a = p * *a + c);
            } else {
                lam.fill(pk.price);
            }
        }
        // Transport and infeed: one shift of all blocks (a block's last s+1 entries,
        // which read past its end, are rewritten after), then block by block.
        let r = gw.r[k];
        let (s, f) = branch(r, belt.r_max);
        // At an integer speed (within rounding) the interpolation has a kink: the branch
        // above, `(s, 0)`, gives the derivative for a rise, the branch below, `(s - 1, 1)`,
        // the one for a fall. The state adjoint is the same on both (same matrix).
        let near = (r + 0.5) as usize;
        let off = r - near as f64;
        let kink = near >= 1 && off.abs() <= on_bound_tol(belt.r_max);
        let (rise_branch, fall_branch) = if kink { ((near, off.max(0.0)), (near - 1, (1.0 + off).min(1.0))) } else { ((s, f), (s, f)) };
        let x = &gw.xs[k * nm..(k + 1) * nm];
        let q = &inflow[k * n..(k + 1) * n];
        if s < m {
            let w = 1.0 - f;
            for ((g, a), b) in gw.gx[..nm - s - 1].iter_mut().zip(&gw.lam[s..nm - 1]).zip(&gw.lam[s + 1..]) {
                *g = w * a + f * b;
            }
        }
        let (mut g_r, mut g_r_fall) = (0.0, 0.0);
        for i in 0..n {
            let xi = &x[i * m..(i + 1) * m];
            let gy = &gw.lam[i * m..(i + 1) * m];
            let c_out = if gw.targeted[i] { -econ.opportunity_cost[i] } else { 0.0 };
            let (up, _, dup, dentered) = infeed_terms(belt.infeed_mode, r, q[i]);
            adjoint_shift_ends(gy, &mut gw.gx[i * m..(i + 1) * m], s, f, c_out);
            g_r += speed_derivative(xi, gy, rise_branch.0, rise_branch.1, up, dup, c_out);
            g_r += econ.tipping_fee * dentered;
            if kink {
                g_r_fall += speed_derivative(xi, gy, fall_branch.0, fall_branch.1, up, dup, c_out);
                g_r_fall += econ.tipping_fee * dentered;
            }
        }
        if !kink {
            g_r_fall = g_r;
        }
        if let Some(c) = costs {
            let d = c.derivative(&gw.r, k);
            g_r -= d;
            g_r_fall -= d;
        }
        std::mem::swap(&mut gw.lam, &mut gw.gx);
        // Through the clamp of r_{k+1} = clamp(r_k + u_k): on the top speed only a fall
        // passes, on the slowest only a rise, strictly clamped neither.
        let (rise, fall) = match gw.clamp[k] {
            Clamp::Free => (plus_next, minus_next),
            Clamp::AtMax => (0.0, minus_next),
            Clamp::AtMin => (plus_next, 0.0),
            Clamp::Strict => (0.0, 0.0),
        };
        grad[k] = steepest_ascent(rise, fall);
        gw.dr[k] = steepest_ascent(g_r, g_r_fall);
        plus_next = g_r + rise;
        minus_next = g_r_fall + fall;
    }
}

/// The component reported for a variable with right derivative `rise` and left derivative
/// `fall`: the one-sided derivative of the side along which `J` rises faster (`rise` if
/// `rise > 0` and `rise >= -fall`, else `fall` if `fall < 0`), and 0 where neither side
/// rises. Where `J` is smooth (`rise == fall`) that is the derivative itself.
#[inline]
pub(crate) fn steepest_ascent(rise: f64, fall: f64) -> f64 {
    if rise > 0.0 && rise >= -fall {
        rise
    } else if fall < 0.0 {
        fall
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formulation::{Forecast, Formulation};
    use crate::instance::snapshot;
    use crate::rng::Stream;

    fn problem(name: &str, at: usize, seed: u64, terminal: bool) -> Problem {
        let mut f = Formulation::load(name).unwrap();
        if terminal {
            f.mpc.terminal = crate::formulation::Terminal::Expected;
        }
        Problem::new(snapshot(&f, at, f.initial_speed_m_s(), seed, Forecast::Oracle).unwrap())
    }

    /// `transport_backward` against two independent routes on random data: the adjoint
    /// identity `<gx, dx> = <gy, L dx> + c_out d(out)` (the transport is linear in `x`) and
    /// a central difference in `r` of `<gy, y(r)> + c_out out(r)` with `up` moving at `dup`.
    #[test]
    fn transport_backward_matches_the_forward_map() {
        let mut rng = Stream::new(7, "transport-adjoint");
        for m in [1usize, 2, 5, 9, 40] {
            for s in 0..m + 2 {
                let f = 0.1 + 0.8 * rng.uniform();
                let x: Vec<f64> = (0..m).map(|_| rng.uniform()).collect();
                let gy: Vec<f64> = (0..m).map(|_| rng.uniform() - 0.5).collect();
                let (up, dup, c_out) = (rng.uniform(), rng.uniform() - 0.5, rng.uniform() - 0.5);
                let mut gx = vec![0.0; m];
                let d = transport_backward(&x, &gy, &mut gx, s, f, up, dup, c_out);
                let value = |x: &[f64], f: f64, up: f64| {
                    let mut y = vec![0.0; m];
                    let out = transport_forward(x, &mut y, s, f, up);
                    gy.iter().zip(&y).map(|(a, b)| a * b).sum::<f64>() + c_out * out
                };
                let dx: Vec<f64> = (0..m).map(|_| rng.uniform() - 0.5).collect();
                let lin = value(&dx, f, 0.0);
                let adj: f64 = gx.iter().zip(&dx).map(|(a, b)| a * b).sum();
                assert!((lin - adj).abs() <= 1e-12, "m {m} s {s}: {lin} vs {adj}");
                let h = 1e-6;
                let fd = (value(&x, f + h, up + dup * h) - value(&x, f - h, up - dup * h)) / (2.0 * h);
                assert!((fd - d).abs() <= 1e-8, "m {m} s {s}: d {d} vs central difference {fd}");
            }
        }
    }

    /// One workspace for two problems of the same sizes but other capacities and prices (a
    /// solver object reused across a sweep): the second value is the second problem's.
    #[test]
    fn a_reused_workspace_reads_the_new_stations_and_prices() {
        let p = problem("paper-3mat", 150, 3, false);
        let mut p2 = p.clone();
        p2.instance.model.belt.stations[0].capacity *= 0.5;
        p2.instance.model.belt.stations[2].capacity *= 0.25;
        p2.instance.model.economics.price[1] *= 3.0;
        let u: Vec<f64> = (0..p.n_vars()).map(|k| if k + 1 < p.n_vars() { 0.002 * (k % 7) as f64 - 0.006 } else { 0.0 }).collect();
        let mut gw = GradWorkspace::new(&p);
        let v1 = value_recorded(&p, &u, &mut gw);
        let v2 = value_recorded(&p2, &u, &mut gw);
        let (r1, r2) = (p.value(&u, &mut p.workspace()), p2.value(&u, &mut p2.workspace()));
        assert!((v1 - r1).abs() <= 1e-10 * r1.abs() && (v2 - r2).abs() <= 1e-10 * r2.abs(), "{v1} {r1} {v2} {r2}");
        assert!((r1 - r2).abs() > 1e-3 * r1.abs(), "the two problems differ: {r1} vs {r2}");
    }

    #[test]
    fn forward_matches_core_rollout() {
        // Two to four materials and both infeed modes: the forward pass shifts all material
        // blocks at once and rewrites each block's first entries, so the block boundaries
        // are what this checks.
        for (name, term) in
            [("paper-3mat", false), ("paper-2mat", true), ("lab-2mat", false), ("paper-2mat-metered", false), ("paper-4mat", true)]
        {
            let p = problem(name, 150, 3, term);
            let mut s = Stream::new(1, "grad-test");
            let b = &p.instance.model.belt;
            let u: Vec<f64> = (0..p.n_vars()).map(|_| b.u_min + (b.u_max - b.u_min) * s.uniform()).collect();
            let mut gw = GradWorkspace::new(&p);
            let mut g = vec![0.0; p.n_vars()];
            let v = value_and_gradient(&p, &u, &mut gw, &mut g);
            let v0 = p.value(&u, &mut p.workspace());
            assert!((v - v0).abs() <= 1e-10 * v0.abs().max(1.0), "{name}: {v} vs {v0}");
        }
    }
}
