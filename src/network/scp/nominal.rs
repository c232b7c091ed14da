//! The nominal trajectory of a network plan on the true model: what the subproblem is
//! linearised around.

#![allow(clippy::needless_range_loop)] // index loops over several parallel arrays read clearer

use super::super::model::{belt_value, gather_inflow, NetModel};
use super::super::solver::NetProblem;
use crate::model::StepAccount;
use crate::solvers::scp::lin::{boundary, segment, weight};

/// The true trajectory of every belt under one plan, with what the linearisation needs.
#[derive(Clone, Debug, Default)]
pub struct NetNominal {
    /// Horizon `T` (steps).
    pub horizon: usize,
    /// Speeds `r_{b,l}`, `l = 0..T` (belt-major, `B*T`; volumes per step).
    pub r: Vec<f64>,
    /// Segment `(s, f)` of each speed (belt-major, `B*T`).
    pub seg: Vec<(usize, f64)>,
    /// Post-pick states before each step, per belt `(T+1) * n*m` (units).
    pub x: Vec<Vec<f64>>,
    /// Infeed of each belt per step, per belt `T*n` (units per step).
    pub q: Vec<Vec<f64>>,
    /// What each station sees in each of its volumes before it picks, per belt
    /// `T * sum_k w_k` (station-major within a step; units).
    pub seen: Vec<Vec<f64>>,
    /// Each belt's offsets of its stations' windows in a step's block of `seen`, and the
    /// block's length.
    pub seen_off: Vec<(Vec<usize>, usize)>,
    /// True value `J` ($), costs included.
    pub value: f64,
    disc: Vec<Vec<f64>>,
    pick: Vec<Vec<f64>>,
    cur: Vec<Vec<f64>>,
    next: Vec<Vec<f64>>,
    acc: Vec<StepAccount>,
    xt: Vec<f64>,
}

/// Largest shift referenced by a segment of belt speeds up to `r_max` on `m` volumes, plus
/// one (the `smax` of the single belt's layout).
pub fn smax_of(r_max: f64, m: usize) -> usize {
    (r_max.ceil() as usize).clamp(1, m.max(1))
}

impl NetNominal {
    /// Memory for `p`'s sizes.
    pub fn new(p: &NetProblem) -> Self {
        let model = &p.model;
        let (n, t) = (model.n_materials(), p.horizon);
        let seen_off: Vec<(Vec<usize>, usize)> = model
            .belts
            .iter()
            .map(|b| {
                let mut off = Vec::new();
                let mut tot = 0;
                for st in &b.belt.stations {
                    off.push(tot);
                    tot += st.end - st.first;
                }
                (off, tot)
            })
            .collect();
        NetNominal {
            horizon: t,
            r: vec![0.0; model.n_belts() * t],
            seg: vec![(0, 0.0); model.n_belts() * t],
            x: model.belts.iter().map(|b| vec![0.0; (t + 1) * n * b.belt.volumes]).collect(),
            q: model.belts.iter().map(|_| vec![0.0; t * n]).collect(),
            seen: seen_off.iter().map(|(_, w)| vec![0.0; t * w]).collect(),
            seen_off,
            value: 0.0,
            disc: model.belts.iter().map(|_| vec![0.0; t * n]).collect(),
            pick: model.belts.iter().map(|b| vec![0.0; t * b.belt.stations.len()]).collect(),
            cur: model.belts.iter().map(|b| vec![0.0; n * b.belt.volumes]).collect(),
            next: model.belts.iter().map(|b| vec![0.0; n * b.belt.volumes]).collect(),
            acc: model.belts.iter().map(|b| StepAccount::new(n, b.belt.stations.len())).collect(),
            xt: vec![0.0; model.belts.iter().map(|b| b.belt.volumes).max().unwrap_or(0)],
        }
    }

    /// `x_{b,l}[i][j]`, the post-pick state of belt `b` before step `l`.
    #[inline]
    pub fn xb(&self, b: usize, l: usize, i: usize, j: usize, n: usize, m: usize) -> f64 {
        self.x[b][l * n * m + i * m + j]
    }

    /// Recomputes the trajectory of the plan `u` (belt-major speed changes, `B*T`) in place:
    /// the steps of [`super::super::net_rollout`] in its order, so `value` is its value to
    /// the bit.
    pub fn compute(&mut self, p: &NetProblem, u: &[f64]) {
        let model: &NetModel = &p.model;
        let (n, t) = (model.n_materials(), p.horizon);
        for (b, nb) in model.belts.iter().enumerate() {
            let mut r = p.start.belts[b].r;
            for l in 0..t {
                self.r[b * t + l] = r;
                self.seg[b * t + l] = segment(r, smax_of(nb.belt.r_max, nb.belt.volumes));
                r = nb.belt.next_speed(r, u[b * t + l]);
            }
            self.cur[b].copy_from_slice(&p.start.belts[b].x);
            let nm = self.cur[b].len();
            self.x[b][..nm].copy_from_slice(&self.cur[b]);
        }
        let wear = model.wear_per_m_s2 > 0.0;
        let mut total = 0.0;
        for k in 0..t {
            for &b in &model.order {
                let ext_bk = &p.ext[(b * t + k) * n..(b * t + k + 1) * n];
                let mut q = std::mem::take(&mut self.q[b]);
                gather_inflow(model, b, k, ext_bk, &p.start.pending, &self.disc, &self.pick, &mut q[k * n..(k + 1) * n]);
                let belt = &model.belts[b].belt;
                let r = self.r[b * t + k];
                self.record_seen(model, b, k, &q[k * n..(k + 1) * n]);
                belt.step(&model.economics, &self.cur[b], &mut self.next[b], r, &q[k * n..(k + 1) * n], &mut self.acc[b]);
                std::mem::swap(&mut self.cur[b], &mut self.next[b]);
                let acc = &self.acc[b];
                self.disc[b][k * n..(k + 1) * n].copy_from_slice(&acc.discharged);
                let ns = belt.stations.len();
                self.pick[b][k * ns..(k + 1) * ns].copy_from_slice(&acc.picked);
                total += belt_value(model, b, ext_bk, r, acc);
                let nm = self.cur[b].len();
                self.x[b][(k + 1) * nm..(k + 2) * nm].copy_from_slice(&self.cur[b]);
                self.q[b] = q;
            }
            for (b, nb) in model.belts.iter().enumerate() {
                let r0 = self.r[b * t + k];
                let r1 = nb.belt.next_speed(r0, u[b * t + k]);
                if wear {
                    total -= model.wear_cost(b, r0, r1);
                }
            }
        }
        self.value = total;
    }

    /// What each station of belt `b` sees at step `k` before it picks (the transport of the
    /// recorded state by the segment's weights plus the infeed `q`, then earlier stations'
    /// proportional picks), into `seen`.
    fn record_seen(&mut self, model: &NetModel, b: usize, k: usize, q: &[f64]) {
        let belt = &model.belts[b].belt;
        let (n, m, t) = (model.n_materials(), belt.volumes, self.horizon);
        let (s, f) = self.seg[b * t + k];
        let r = self.r[b * t + k];
        let (off, w) = (&self.seen_off[b].0, self.seen_off[b].1);
        for i in 0..n {
            if !belt.stations.iter().any(|st| st.material == i) {
                continue;
            }
            for j in 0..m {
                let mut v = boundary(belt.infeed_mode, q[i], r, s, f, j).0;
                for src in [j as isize - s as isize, j as isize - s as isize - 1] {
                    if src >= 0 && (src as usize) < m {
                        v += weight(j, src, s, f) * self.cur[b][i * m + src as usize];
                    }
                }
                self.xt[j] = v;
            }
            for (kk, st) in belt.stations.iter().enumerate() {
                if st.material != i {
                    continue;
                }
                let load: f64 = (st.first..st.end).map(|j| self.xt[j]).sum();
                let frac = if load > st.capacity { st.capacity / load } else { 1.0 };
                for j in st.first..st.end {
                    self.seen[b][k * w + off[kk] + j - st.first] = self.xt[j];
                    self.xt[j] -= frac * self.xt[j];
                }
            }
        }
    }
}
