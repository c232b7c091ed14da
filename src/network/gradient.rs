//! The exact gradient of the network value over all belts' speed changes, by reverse mode:
//! one recording forward pass over every belt and step, one sweep back.
//!
//! Each belt's step is the single-belt step of [`crate::mpc::gradient`] (transport by the
//! interpolated shift, metered infeed, capacity-limited picking); what couples the belts is
//! the infeed. The sweep carries an adjoint for every recorded stream (each belt's
//! discharge per material and step, each station's picks per step): it starts at the
//! stream's direct worth (the price of the fraction sold, minus the opportunity cost of the
//! targeted fraction that leaves the line), and when the receiving belt's step is swept,
//! the adjoint of its infeed is added back, times the edge's fraction, to the stream it came
//! from `delay` steps earlier. Belts are swept in the reverse of the step order, so a stream
//! is complete before the belt that produced it is swept.
//!
//! At kinks the same rules as the single belt hold: the speed clamp and integer speeds
//! carry both one-sided derivatives and report the side along which `J` rises faster; a
//! load exactly at capacity takes the "picks everything" branch.

#![allow(clippy::needless_range_loop)] // index loops over several parallel arrays read clearer

use super::model::{gather_inflow, NetModel, NetState, Source};
use crate::model::{discharged, remaining_fraction};
use crate::mpc::gradient::{adjoint_shift_ends, branch, on_bound_tol, speed_derivative, steepest_ascent, Clamp};

/// A station as one belt's passes use it: its slice `lo..hi` of the belt's flat state,
/// where its record starts in a step's block of `pre`, and its capacity (units per step).
#[derive(Clone, Copy, Debug)]
struct Pick {
    lo: usize,
    hi: usize,
    pre: usize,
    capacity: f64,
}

/// The recorded pass and the adjoints of one belt.
#[derive(Clone, Debug)]
struct BeltTape {
    nm: usize,
    xs: Vec<f64>,
    r: Vec<f64>,
    clamp: Vec<Clamp>,
    pre: Vec<f64>,
    pre_len: usize,
    loads: Vec<f64>,
    q: Vec<f64>,
    picks: Vec<Pick>,
    lam: Vec<f64>,
    gx: Vec<f64>,
}

/// Working memory of [`net_value_and_gradient`] for one network and horizon, allocated once.
#[derive(Clone, Debug)]
pub struct NetGradWorkspace {
    horizon: usize,
    tapes: Vec<BeltTape>,
    disc: Vec<Vec<f64>>,
    pick: Vec<Vec<f64>>,
    gdisc: Vec<Vec<f64>>,
    gpick: Vec<Vec<f64>>,
    up: Vec<f64>,
    plus: Vec<f64>,
    minus: Vec<f64>,
    /// `dJ/dr_{b,k}` of the last sweep with the speeds as independent variables (`B*T`,
    /// belt-major).
    dr: Vec<f64>,
}

impl NetGradWorkspace {
    /// Memory for `model` over `horizon` steps.
    pub fn new(model: &NetModel, horizon: usize) -> Self {
        let n = model.n_materials();
        let t = horizon;
        let tapes = model
            .belts
            .iter()
            .map(|b| {
                let m = b.belt.volumes;
                let nm = n * m;
                let mut picks = Vec::with_capacity(b.belt.stations.len());
                let mut pre = 0;
                for st in &b.belt.stations {
                    let (lo, hi) = (st.material * m + st.first, st.material * m + st.end);
                    picks.push(Pick { lo, hi, pre, capacity: st.capacity });
                    pre += hi - lo;
                }
                BeltTape {
                    nm,
                    xs: vec![0.0; (t + 1) * nm],
                    r: vec![0.0; t + 1],
                    clamp: vec![Clamp::Free; t],
                    pre: vec![0.0; t * pre],
                    pre_len: pre,
                    loads: vec![0.0; t * picks.len()],
                    q: vec![0.0; t * n],
                    picks,
                    lam: vec![0.0; nm],
                    gx: vec![0.0; nm],
                }
            })
            .collect();
        NetGradWorkspace {
            horizon,
            tapes,
            disc: model.belts.iter().map(|_| vec![0.0; t * n]).collect(),
            pick: model.belts.iter().map(|b| vec![0.0; t * b.belt.stations.len()]).collect(),
            gdisc: model.belts.iter().map(|_| vec![0.0; t * n]).collect(),
            gpick: model.belts.iter().map(|b| vec![0.0; t * b.belt.stations.len()]).collect(),
            up: vec![0.0; n],
            plus: vec![0.0; model.n_belts()],
            minus: vec![0.0; model.n_belts()],
            dr: vec![0.0; model.n_belts() * t],
        }
    }

    /// `dJ/dr_{b,k}`, belt-major `B*T`, of the last gradient sweep, with every belt's speeds
    /// as independent variables (the speed-space view, where no clamp acts): the
    /// derivative through step `k` of belt `b` (its transport, infeed, energy), the wear of
    /// the changes into and out of `r_{b,k}`, and everything downstream of its state; $ per
    /// (volume per step). At an integer speed the side is picked as for the plan's
    /// gradient. Entry `k = 0` belongs to the current speed, which no plan changes.
    pub fn speed_derivatives(&self) -> &[f64] {
        &self.dr
    }

    /// The horizon (steps).
    pub fn horizon(&self) -> usize {
        self.horizon
    }
}

/// `J(u)` of [`super::net_rollout`] and its gradient (into `grad`, belt-major `B*T`) by one
/// recording forward pass and one reverse sweep. `ext` is the external infeed (`B*T*n`).
/// No allocation: `gw` holds all memory (made by [`NetGradWorkspace::new`] for this model
/// and horizon).
pub fn net_value_and_gradient(
    model: &NetModel,
    start: &NetState,
    u: &[f64],
    ext: &[f64],
    gw: &mut NetGradWorkspace,
    grad: &mut [f64],
) -> f64 {
    let v = forward(model, start, u, ext, gw);
    backward(model, ext, gw, grad);
    v
}

/// `J(u)` by the recording pass alone; [`gradient_of_recorded`] then gives its gradient.
pub fn value_recorded(model: &NetModel, start: &NetState, u: &[f64], ext: &[f64], gw: &mut NetGradWorkspace) -> f64 {
    forward(model, start, u, ext, gw)
}

/// The gradient at the plan of the last [`value_recorded`] call on `gw`.
pub fn gradient_of_recorded(model: &NetModel, ext: &[f64], gw: &mut NetGradWorkspace, grad: &mut [f64]) {
    backward(model, ext, gw, grad);
}

fn forward(model: &NetModel, start: &NetState, u: &[f64], ext: &[f64], gw: &mut NetGradWorkspace) -> f64 {
    let n = model.n_materials();
    let t = gw.horizon;
    debug_assert_eq!(u.len(), model.n_belts() * t);
    let econ = &model.economics;
    for (tape, s) in gw.tapes.iter_mut().zip(&start.belts) {
        tape.xs[..tape.nm].copy_from_slice(&s.x);
        tape.r[0] = s.r;
    }
    let energy_on = model.electricity_per_kwh > 0.0;
    let wear_on = model.wear_per_m_s2 > 0.0;
    let mut total = 0.0;
    for k in 0..t {
        for &b in &model.order {
            let nb = &model.belts[b];
            let belt = &nb.belt;
            let m = belt.volumes;
            let ext_bk = &ext[(b * t + k) * n..(b * t + k + 1) * n];
            let tape = &mut gw.tapes[b];
            let nm = tape.nm;
            {
                let q = &mut tape.q[k * n..(k + 1) * n];
                gather_inflow(model, b, k, ext_bk, &start.pending, &gw.disc, &gw.pick, q);
            }
            let r = tape.r[k];
            let s = (r as usize).min(m);
            let f = if s >= m { 0.0 } else { r - s as f64 };
            let w = 1.0 - f;
            let (cur, next) = tape.xs[k * nm..(k + 2) * nm].split_at_mut(nm);
            let q = &tape.q[k * n..(k + 1) * n];
            let mut value = 0.0;
            for &e in ext_bk {
                value += econ.tipping_fee * e;
            }
            for i in 0..n {
                let x = &cur[i * m..(i + 1) * m];
                let y = &mut next[i * m..(i + 1) * m];
                let up = if r > 0.0 { q[i] / r } else { 0.0 };
                gw.disc[b][k * n + i] = discharged(x, s, f);
                if s >= m {
                    y.fill(up);
                } else {
                    for ((o, a), c) in y[s + 1..].iter_mut().zip(&x[1..m - s]).zip(&x[..m - s - 1]) {
                        *o = w * a + f * c;
                    }
                    y[s] = w * x[0] + f * up;
                    y[..s].fill(up);
                }
                if r == 0.0 {
                    y[0] += q[i];
                }
            }
            let ns = tape.picks.len();
            let pre_k = &mut tape.pre[k * tape.pre_len..(k + 1) * tape.pre_len];
            for (j, pk) in tape.picks.iter().enumerate() {
                let xs = &mut next[pk.lo..pk.hi];
                let pre = &mut pre_k[pk.pre..pk.pre + xs.len()];
                let mut load = -0.0;
                for (p, v) in pre.iter_mut().zip(xs.iter()) {
                    *p = *v;
                    load += *v;
                }
                tape.loads[k * ns + j] = load;
                let p = remaining_fraction(load, pk.capacity);
                xs.iter_mut().for_each(|v| *v *= p);
                let picked = load.min(pk.capacity);
                gw.pick[b][k * ns + j] = picked;
                value += econ.price[belt.stations[j].material] * (1.0 - model.passed_station[b][j]) * picked;
            }
            for i in 0..n {
                let lost = if model.targeted[i] { gw.disc[b][k * n + i] * (1.0 - model.passed_discharge[b][i]) } else { 0.0 };
                value -= econ.opportunity_cost[i] * lost;
            }
            if energy_on && !nb.energy.is_zero() {
                value -= model.energy_cost(b, r).0;
            }
            total += value;
        }
        for (b, nb) in model.belts.iter().enumerate() {
            let belt = &nb.belt;
            let tape = &mut gw.tapes[b];
            let r = tape.r[k];
            let raw = r + u[b * t + k];
            let tol = on_bound_tol(belt.r_max);
            tape.clamp[k] = if raw > belt.r_max + tol || raw < belt.r_min - tol {
                Clamp::Strict
            } else if raw >= belt.r_max - tol {
                Clamp::AtMax
            } else if raw <= belt.r_min + tol {
                Clamp::AtMin
            } else {
                Clamp::Free
            };
            let r1 = belt.next_speed(r, u[b * t + k]);
            if wear_on {
                total -= model.wear_cost(b, r, r1);
            }
            tape.r[k + 1] = r1;
        }
    }
    total
}

fn backward(model: &NetModel, ext: &[f64], gw: &mut NetGradWorkspace, grad: &mut [f64]) {
    let _ = ext;
    let n = model.n_materials();
    let t = gw.horizon;
    let econ = &model.economics;
    let wear = model.wear_per_m_s2;
    for (b, nb) in model.belts.iter().enumerate() {
        for k in 0..t {
            for i in 0..n {
                let keep = 1.0 - model.passed_discharge[b][i];
                gw.gdisc[b][k * n + i] = if model.targeted[i] { -econ.opportunity_cost[i] * keep } else { 0.0 };
            }
            let ns = nb.belt.stations.len();
            for (j, st) in nb.belt.stations.iter().enumerate() {
                gw.gpick[b][k * ns + j] = econ.price[st.material] * (1.0 - model.passed_station[b][j]);
            }
        }
        let tape = &mut gw.tapes[b];
        tape.lam.fill(0.0);
        let c = nb.dx_m / model.dt_s;
        let d_t = if wear > 0.0 && t > 0 { -2.0 * wear * c * c * (tape.r[t] - tape.r[t - 1]) } else { 0.0 };
        gw.plus[b] = d_t;
        gw.minus[b] = d_t;
    }
    for k in (0..t).rev() {
        for &b in model.order.iter().rev() {
            let nb = &model.belts[b];
            let belt = &nb.belt;
            let m = belt.volumes;
            let ns = belt.stations.len();
            let tape = &mut gw.tapes[b];
            let nm = tape.nm;
            // Picking, stations in reverse; what a station picks is worth its stream's adjoint.
            let pre_k = &tape.pre[k * tape.pre_len..(k + 1) * tape.pre_len];
            for (j, pk) in tape.picks.iter().enumerate().rev() {
                let load = tape.loads[k * ns + j];
                let lam = &mut tape.lam[pk.lo..pk.hi];
                if load > pk.capacity {
                    let pre = &pre_k[pk.pre..pk.pre + lam.len()];
                    let p = 1.0 - pk.capacity / load;
                    let dot: f64 = lam.iter().zip(pre).map(|(a, b)| a * b).sum();
                    let cc = pk.capacity / (load * load) * dot;
                    lam.iter_mut().for_each(|a| *a = p * *a + cc);
                } else {
                    lam.fill(gw.gpick[b][k * ns + j]);
                }
            }
            let r = tape.r[k];
            let (s, f) = branch(r, belt.r_max);
            let near = (r + 0.5) as usize;
            let off = r - near as f64;
            let kink = near >= 1 && off.abs() <= on_bound_tol(belt.r_max);
            let (rise_b, fall_b) = if kink { ((near, off.max(0.0)), (near - 1, (1.0 + off).min(1.0))) } else { ((s, f), (s, f)) };
            let x = &tape.xs[k * nm..(k + 1) * nm];
            let q = &tape.q[k * n..(k + 1) * n];
            if s < m {
                let w = 1.0 - f;
                for ((g, a), bb) in tape.gx[..nm - s - 1].iter_mut().zip(&tape.lam[s..nm - 1]).zip(&tape.lam[s + 1..]) {
                    *g = w * a + f * bb;
                }
            }
            let (mut g_r, mut g_r_fall) = (0.0, 0.0);
            for i in 0..n {
                let xi = &x[i * m..(i + 1) * m];
                let gy = &tape.lam[i * m..(i + 1) * m];
                let c_out = gw.gdisc[b][k * n + i];
                let (up, dup) = if r > 0.0 { (q[i] / r, -q[i] / (r * r)) } else { (0.0, 0.0) };
                adjoint_shift_ends(gy, &mut tape.gx[i * m..(i + 1) * m], s, f, c_out);
                g_r += speed_derivative(xi, gy, rise_b.0, rise_b.1, up, dup, c_out);
                if kink {
                    g_r_fall += speed_derivative(xi, gy, fall_b.0, fall_b.1, up, dup, c_out);
                }
                // The adjoint of this belt's infeed of material i: q/r spread over the first s
                // volumes and f of volume s (all of it in volume 0 at r = 0).
                gw.up[i] = if r > 0.0 {
                    let head: f64 = gy[..s.min(m)].iter().sum();
                    (head + if s < m { f * gy[s] } else { 0.0 }) / r
                } else {
                    gy[0]
                };
            }
            if !kink {
                g_r_fall = g_r;
            }
            std::mem::swap(&mut tape.lam, &mut tape.gx);
            // Send the infeed's adjoint back to the streams it came from.
            for &e in &model.in_edges[b] {
                let edge = &model.edges[e];
                if k < edge.delay {
                    continue;
                }
                let j = k - edge.delay;
                match edge.source {
                    Source::Discharge(src) => {
                        for i in 0..n {
                            gw.gdisc[src][j * n + i] += edge.fraction[i] * gw.up[i];
                        }
                    }
                    Source::Station(src, st) => {
                        let nss = model.belts[src].belt.stations.len();
                        let i = model.belts[src].belt.stations[st].material;
                        gw.gpick[src][j * nss + st] += edge.fraction[i] * gw.up[i];
                    }
                }
            }
            // Direct terms in r_k: energy at step k, wear of the changes into and out of r_k.
            let mut direct = -model.energy_cost(b, r).1;
            if wear > 0.0 && k >= 1 {
                let c = nb.dx_m / model.dt_s;
                direct += 2.0 * wear * c * c * ((tape.r[k + 1] - r) - (r - tape.r[k - 1]));
            }
            let (rise, fall) = match tape.clamp[k] {
                Clamp::Free => (gw.plus[b], gw.minus[b]),
                Clamp::AtMax => (0.0, gw.minus[b]),
                Clamp::AtMin => (gw.plus[b], 0.0),
                Clamp::Strict => (0.0, 0.0),
            };
            grad[b * t + k] = steepest_ascent(rise, fall);
            gw.dr[b * t + k] = steepest_ascent(g_r + direct, g_r_fall + direct);
            gw.plus[b] = g_r + direct + rise;
            gw.minus[b] = g_r_fall + direct + fall;
        }
    }
}
