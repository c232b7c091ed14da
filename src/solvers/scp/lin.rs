//! The linearisation shared by the SCP subproblems: the nominal trajectory on the true
//! model and the first-order transport of DESIGN.md section 6 around it.
//!
//! Step `l` moves the post-pick state `x_l` by the speed `r_l`:
//! `xt_l[j] = (1-f) x_l[j-s] + f x_l[j-s-1] + B_l[j](r_l)` on the segment `r = s + f`
//! (`s = min(floor r, smax-1)`, so `f` is in `[0, 1]` and the derivative at the top
//! speed is the left one), with `B` what enters at the infeed. Around the nominal
//! `(r_bar, x_bar)` the bilinear product is linearised:
//! `xt_l ≈ T_l x_l + B_l + G_l (r_l - r_bar_l)`, `G_l[j] = x_bar[j-s-1] - x_bar[j-s] + B'_l[j]`.

#![allow(clippy::needless_range_loop)] // index-heavy numeric code reads clearer with indices

use crate::model::{InfeedMode, Model, Workspace};
use crate::mpc::Problem;

/// Where each material's picking happens: the hull `[first, end)` of its stations'
/// volumes, and which stations cover each volume.
#[derive(Clone, Debug, PartialEq)]
pub struct Layout {
    /// Materials `n`, volumes `m`, horizon `T`.
    pub n: usize,
    /// Number of control volumes.
    pub m: usize,
    /// Horizon (steps).
    pub t: usize,
    /// Materials whose content influences the value (targeted, or with terminal prices).
    pub tracked: Vec<usize>,
    /// Whether some station targets material `i`.
    pub targeted: Vec<bool>,
    /// Window `[first, end)` of material `i`: the hull of its stations (`(m, m)` if none).
    pub window: Vec<(usize, usize)>,
    /// Stations: (material, first, end, capacity).
    pub stations: Vec<(usize, usize, usize, f64)>,
    /// Largest shift referenced by a segment plus one: `ceil(r_max)`, at least 1.
    pub smax: usize,
    /// Smallest segment shift: `min(floor(r_min), smax-1)`.
    pub smin: usize,
}

impl Layout {
    /// The layout of a problem.
    pub fn new(p: &Problem) -> Self {
        let model = &p.instance.model;
        let (n, m, t) = (model.n_materials(), model.n_volumes(), p.n_vars());
        let b = &model.belt;
        let targeted: Vec<bool> = (0..n).map(|i| model.is_targeted(i)).collect();
        let term_nonzero = |i: usize| p.instance.terminal.as_ref().is_some_and(|w| w[i * m..(i + 1) * m].iter().any(|v| *v != 0.0));
        let tracked = (0..n).filter(|&i| targeted[i] || term_nonzero(i)).collect();
        let window = (0..n)
            .map(|i| {
                let sts = b.stations.iter().filter(|s| s.material == i);
                let first = sts.clone().map(|s| s.first).min();
                let end = sts.map(|s| s.end).max();
                match (first, end) {
                    (Some(a), Some(e)) => (a, e),
                    _ => (m, m),
                }
            })
            .collect();
        let smax = (b.r_max.ceil() as usize).clamp(1, m.max(1));
        let smin = (b.r_min.floor() as usize).min(smax - 1);
        Layout {
            n,
            m,
            t,
            tracked,
            targeted,
            window,
            stations: b.stations.iter().map(|s| (s.material, s.first, s.end, s.capacity)).collect(),
            smax,
            smin,
        }
    }

    /// Stations covering volume `j` of material `i` (indices into `stations`).
    pub fn covering(&self, i: usize, j: usize) -> impl Iterator<Item = usize> + '_ {
        self.stations.iter().enumerate().filter(move |(_, s)| s.0 == i && s.1 <= j && j < s.2).map(|(k, _)| k)
    }
}

/// Segment `(s, f)` of speed `r`: `r = s + f`, `s = min(floor r, smax-1)`, `f` in `[0, 1]`.
#[inline]
pub fn segment(r: f64, smax: usize) -> (usize, f64) {
    let s = (r.max(0.0).floor() as usize).min(smax.max(1) - 1);
    (s, r - s as f64)
}

/// Weight of source volume `src` (may be negative: the infeed) in `xt[j]` on segment `(s, f)`.
#[inline]
pub fn weight(j: usize, src: isize, s: usize, f: f64) -> f64 {
    let d = j as isize - src;
    if d == s as isize {
        1.0 - f
    } else if d == s as isize + 1 {
        f
    } else {
        0.0
    }
}

/// What enters volume `j` at speed `r` on segment `(s, f)` and its derivative in `r`,
/// for infeed value `q` (density for hopper, units per step for metered).
#[inline]
pub fn boundary(mode: InfeedMode, q: f64, r: f64, s: usize, f: f64, j: usize) -> (f64, f64) {
    let share = |s: usize, f: f64| (1.0 - f) * f64::from(u8::from(j < s)) + f * f64::from(u8::from(j < s + 1));
    match mode {
        InfeedMode::Hopper => (q * share(s, f), q * f64::from(u8::from(j == s))),
        InfeedMode::Metered if s == 0 => (if j == 0 { q } else { 0.0 }, 0.0),
        InfeedMode::Metered => {
            let dens = q / r;
            let dshare = f64::from(u8::from(j == s));
            (dens * share(s, f), dens * dshare - q / (r * r) * share(s, f))
        }
    }
}

/// Share of volume `j` carried past the end in one step on segment `(s, f)`.
#[inline]
pub fn discharge_weight(j: usize, m: usize, s: usize, f: f64) -> f64 {
    (1.0 - f) * f64::from(u8::from(j + s >= m)) + f * f64::from(u8::from(j + s + 1 >= m))
}

/// The nominal trajectory of a plan on the true model.
#[derive(Clone, Debug, Default)]
pub struct Nominal {
    /// Speeds `r_bar_l`, `l = 0..T` (volumes per step).
    pub r: Vec<f64>,
    /// Segments of the speeds.
    pub seg: Vec<(usize, f64)>,
    /// Post-pick states before each step, `(T+1) * n*m` (units).
    pub x: Vec<f64>,
    /// True value `J` of the plan ($), less the problem's operating costs when set.
    pub value: f64,
}

impl Nominal {
    /// Recomputes the trajectory for speeds `r` (already feasible) in place.
    pub fn compute(&mut self, p: &Problem, lay: &Layout, r: &[f64], ws: &mut Workspace) {
        let model: &Model = &p.instance.model;
        let nm = model.state_len();
        let n = lay.n;
        self.r.clear();
        self.r.extend_from_slice(r);
        self.seg.clear();
        self.seg.extend(r.iter().map(|&v| segment(v, lay.smax)));
        self.x.resize((lay.t + 1) * nm, 0.0);
        ws.x.copy_from_slice(&p.instance.start.x);
        self.x[..nm].copy_from_slice(&ws.x);
        let mut total = 0.0;
        for l in 0..lay.t {
            total += ws.step(model, r[l], &p.inflow()[l * n..(l + 1) * n]);
            self.x[(l + 1) * nm..(l + 2) * nm].copy_from_slice(&ws.x);
        }
        if let Some(w) = &p.instance.terminal {
            total += w.iter().zip(&ws.x).map(|(a, b)| a * b).sum::<f64>();
        }
        if let Some(c) = p.costs() {
            // The operating costs of the speeds, as `Problem::value` charges them.
            total -= c.of_speeds(r);
        }
        self.value = total;
    }

    /// `x_bar_l[i][j]`.
    #[inline]
    pub fn xb(&self, l: usize, i: usize, j: usize, m: usize, n: usize) -> f64 {
        self.x[l * n * m + i * m + j]
    }

    /// `G_l[i][j]`: derivative of `xt_l[i][j]` in `r_l` at the nominal point.
    #[inline]
    pub fn g(&self, p: &Problem, l: usize, i: usize, j: usize, m: usize, n: usize) -> f64 {
        let (s, f) = self.seg[l];
        let mut g = 0.0;
        if j >= s {
            g -= self.xb(l, i, j - s, m, n);
        }
        if j > s {
            g += self.xb(l, i, j - s - 1, m, n);
        }
        let mode = p.instance.model.belt.infeed_mode;
        g + boundary(mode, p.inflow()[l * n + i], self.r[l], s, f, j).1
    }
}

/// Speeds of the plan `u` from the start (the realised, clamped path).
pub fn speeds_of(p: &Problem, u: &[f64]) -> Vec<f64> {
    p.speeds(u)
}

/// The plan `u` that realises the speeds `r` (`r_0` is the start's), projected into the
/// rate limits and with `u_{T-1} = 0`.
pub fn plan_of(p: &Problem, r: &[f64]) -> Vec<f64> {
    let b = &p.instance.model.belt;
    let mut u = vec![0.0; r.len()];
    let mut cur = p.instance.start.r;
    for l in 0..r.len().saturating_sub(1) {
        let target = r[l + 1].clamp(b.r_min, b.r_max);
        let du = if (target - cur).is_finite() { (target - cur).clamp(b.u_min, b.u_max) } else { 0.0 };
        u[l] = du;
        cur = b.next_speed(cur, du);
    }
    p.sanitize(&mut u);
    u
}
