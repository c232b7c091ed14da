//! The network SCP subproblem, in two forms ([`NetForm`]) that maximise the same
//! linearised value. Full state: per belt, the speed deviations, the pre-pick content of
//! every volume of every targeted material, the infeed, the discharge and the station
//! picks of every step. Condensed: per belt and material only the window of its stations
//! is carried (empty for a material the belt only carries), plus the infeed and, when it
//! feeds another belt, the discharge; what lies upstream of the window is eliminated by
//! forward sensitivities in the belt's speed deviations and infeed columns, what lies
//! downstream by forward sensitivities of the discharge row when the discharge feeds
//! another belt, and with the discharge by an adjoint sweep when it does not. In both,
//! the belts' blocks are coupled by the transfer flows (one equality per belt, step and
//! material for the infeed).

#![allow(clippy::needless_range_loop)] // index-heavy numeric code reads clearer with indices

use clarabel::solver::SupportedConeT;

use super::super::model::Source;
use super::super::solver::NetProblem;
use super::nominal::{smax_of, NetNominal};
use crate::solvers::scp::lin::{boundary, discharge_weight, weight};
use crate::solvers::scp::sparse::{clarabel_settings, Assembly, Conic, ConicResult};
use crate::solvers::scp::subproblem::transport_sensitivities;

/// Which variables the network subproblem carries (`formulations/CONVEX.md`, "SCP on a
/// network").
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum NetForm {
    /// Every volume of every targeted material on every belt, and every belt's discharge.
    FullState,
    /// Per belt and material the window of its stations, the infeed, and the discharge
    /// when it feeds another belt; upstream eliminated by forward sensitivities in the
    /// belt's speed deviations and infeed, downstream by forward sensitivities of the
    /// discharge row (or, with a discharge that feeds nothing, by an adjoint). Exact: the
    /// same optimum as [`NetForm::FullState`].
    Condensed,
    /// As [`NetForm::Condensed`], but the contents' dependence on earlier speed deviations
    /// goes through the cumulative displacement `e_l = sum_{l' <= l} d_l'` at the average
    /// sensitivity (the single belt's `Form::Delay`): sparse rows, approximate; the
    /// objective's and the infeed's sensitivities stay exact, and `|e_l| <= E_FACTOR
    /// radius`.
    Delay,
}

/// Delay form: the bound on the cumulative displacement, in trust radii (the single
/// belt's `e_factor` of `scp-qp`).
pub const E_FACTOR: f64 = 10.0;

impl NetForm {
    /// The form named `full-state`, `condensed` or `delay`.
    pub fn parse(s: &str) -> Option<NetForm> {
        match s {
            "full-state" => Some(NetForm::FullState),
            "condensed" => Some(NetForm::Condensed),
            "delay" => Some(NetForm::Delay),
            _ => None,
        }
    }

    /// The form's name (`full-state`, `condensed`, `delay`).
    pub fn name(self) -> &'static str {
        match self {
            NetForm::FullState => "full-state",
            NetForm::Condensed => "condensed",
            NetForm::Delay => "delay",
        }
    }
}

/// Column offsets of one belt's block.
#[derive(Clone, Debug)]
struct Cols {
    /// `d_l` at `d0 + l - 1`, `l = 1..T-1`.
    d0: usize,
    /// `delta_l = d_l - d_{l-1}` at `w0 + l - 1` (with wear only).
    w0: usize,
    /// `e_l = sum_{l' <= l} d_l'` at `e0 + l - 1` (delay form only).
    e0: usize,
    /// `xt_l[i][j]` at `xt0 + l*wsum + woff[ti] + j - win[ti].0`, for `j` in the window
    /// `win[ti]` (`[0, m)` in full state).
    xt0: usize,
    win: Vec<(usize, usize)>,
    woff: Vec<usize>,
    wsum: usize,
    /// Whether the discharge is a column (with its rows): always in full state, else when
    /// it feeds another belt. Without it, the downstream part and the discharge's cost are
    /// in the adjoint.
    disc: bool,
    /// `q_l[i]` at `q0 + l*nt + ti`.
    q0: usize,
    /// `D_l[i]` (discharge) at `dc0 + l*nt + ti` (when `disc`).
    dc0: usize,
    /// Station block of step `l` at `sb0 + l*sw`; station `k` at `so[k]` in it: its pick
    /// `P`, then what it sees `y_j`, then what it takes from each volume `pk_j`.
    sb0: usize,
    sw: usize,
    so: Vec<usize>,
    m: usize,
    smax: usize,
    smin: usize,
}

/// Result of one subproblem solve.
#[derive(Clone, Debug)]
pub struct NetSubResult {
    /// Clarabel's result.
    pub conic: ConicResult,
    /// Predicted value at the solution: the linearised value with relaxed picking minus the
    /// exact operating costs, without the proximal term ($); NaN when the solve failed.
    pub value: f64,
    /// Speed deviations `d_{b,l}`, belt-major `B*(T-1)`, `l = 1..T-1` (volumes per step).
    pub d: Vec<f64>,
}

/// The subproblem with its fixed pattern and Clarabel solver, for one network and horizon.
pub struct NetSubproblem {
    form: NetForm,
    cols: Vec<Cols>,
    /// Tracked (network-targeted) materials and each material's slot.
    tracked: Vec<usize>,
    slot: Vec<Option<usize>>,
    ncols: usize,
    n_eq: usize,
    n_ineq: usize,
    trust_row: usize,
    horizon: usize,
    belts: usize,
    wear: bool,
    asm: Assembly,
    /// Diagonal of the exact operating costs' quadratic term (the rest of `P` is the
    /// proximal term).
    p_cost: Vec<f64>,
    conic: Option<Conic>,
    tol: f64,
    ipm_max_iter: u32,
    share: Vec<f64>,
    sens: Sens,
}

/// Scratch of the condensed form, for one belt at a time: the forward sensitivities of
/// the upstream volumes `x_l[j]`, `j < win.0`, of every tracked material (`d`: to the
/// speed deviations, `nd` per volume; `q`: to the infeed columns, `T` per volume; `c`: the
/// part that does not depend on either, the start's content carried), at the current
/// step and the next; and the adjoint of the downstream volumes `[win.1, m)` at every
/// step (`(T+1) (m - win.1)` per material without a discharge column).
#[derive(Clone, Debug, Default)]
struct Sens {
    d: Vec<f64>,
    d2: Vec<f64>,
    q: Vec<f64>,
    q2: Vec<f64>,
    c: Vec<f64>,
    c2: Vec<f64>,
    lam: Vec<f64>,
    /// With a discharge column: the sensitivities of the downstream volumes `[win.1, m)`,
    /// rows of [`down_width`]: to what enters them from the window's last `smax` volumes
    /// at each step `l >= 1` (`T smax`), to the speed deviations (`nd`), to the infeed
    /// columns (`T`), and the start's content carried (1); current step and next.
    z: Vec<f64>,
    z2: Vec<f64>,
    /// Per tracked material: offsets in `d`, `q`, `c` and `lam`.
    off: Vec<(usize, usize, usize, usize)>,
    /// Per tracked material: offset in `z`.
    oz: Vec<usize>,
}

/// Whether belt `b`'s discharge is a column in `form`, and the window `[a, e)` of each
/// tracked material's content columns.
fn windows(model: &super::super::model::NetModel, b: usize, form: NetForm, tracked: &[usize]) -> (bool, Vec<(usize, usize)>) {
    let belt = &model.belts[b].belt;
    let m = belt.volumes;
    let smax = smax_of(belt.r_max, m);
    let feeds = model.edges.iter().any(|e| e.source == Source::Discharge(b));
    let disc = form == NetForm::FullState || feeds;
    let win = tracked
        .iter()
        .map(|&i| {
            if form == NetForm::FullState {
                return (0, m);
            }
            let sts = belt.stations.iter().filter(|s| s.material == i);
            match (sts.clone().map(|s| s.first).min(), sts.map(|s| s.end).max()) {
                // With a discharge column, the window reaches at least smax volumes back
                // from its end, so that everything entering the downstream part comes
                // from window columns.
                (Some(a), Some(e)) => (if disc { a.min(e.saturating_sub(smax)) } else { a }, e),
                _ => (m, m),
            }
        })
        .collect();
    (disc, win)
}

/// Width of a downstream sensitivity row: `T smax` window inputs, `T-1` speed deviations,
/// `T` infeed columns, 1 constant.
/// Writes into row `re` of step `l` the terms `-sd(col)` of the earlier speed deviations
/// `d_{col+1}` (`col < l - 1`), each on its column `d0 + col`; in the delay form their
/// average instead, on the cumulative displacement `e0 + l - 2`.
fn speed_terms(asm: &mut Assembly, re: usize, l: usize, delay: bool, d0: usize, e0: usize, sd: impl Fn(usize) -> f64) {
    if delay {
        if l >= 2 {
            let avg = (0..l - 1).map(&sd).sum::<f64>() / (l - 1) as f64;
            asm.a(re, e0 + l - 2, -avg);
        }
    } else {
        for col in 0..l - 1 {
            asm.a(re, d0 + col, -sd(col));
        }
    }
}

fn down_width(t: usize, smax: usize) -> usize {
    t * smax + t.saturating_sub(1) + t + 1
}

impl NetSubproblem {
    /// A full-state subproblem for `p`'s network and horizon with Clarabel tolerance `tol`
    /// and interior-point iteration limit `ipm_max_iter`.
    pub fn new(p: &NetProblem, tol: f64, ipm_max_iter: u32) -> Self {
        Self::with_form(p, NetForm::FullState, tol, ipm_max_iter)
    }

    /// A subproblem in `form` for `p`'s network and horizon with Clarabel tolerance `tol`
    /// and interior-point iteration limit `ipm_max_iter`.
    pub fn with_form(p: &NetProblem, form: NetForm, tol: f64, ipm_max_iter: u32) -> Self {
        let model = &p.model;
        let t = p.horizon;
        let nd = t.saturating_sub(1);
        let n = model.n_materials();
        let tracked: Vec<usize> = (0..n).filter(|&i| model.targeted[i]).collect();
        let mut slot = vec![None; n];
        for (k, &i) in tracked.iter().enumerate() {
            slot[i] = Some(k);
        }
        let nt = tracked.len();
        let wear = model.wear_per_m_s2 > 0.0;
        let mut col = 0;
        let mut cols = Vec::new();
        let (mut n_eq, mut n_ineq) = (0, 0);
        let (mut sens_d, mut sens_q, mut sens_c, mut sens_l, mut sens_z) = (0, 0, 0, 0, 0);
        for (b, nb) in model.belts.iter().enumerate() {
            let belt = &nb.belt;
            let m = belt.volumes;
            let smax = smax_of(belt.r_max, m);
            let smin = (belt.r_min.floor() as usize).min(smax - 1);
            let (disc, win) = windows(model, b, form, &tracked);
            let mut woff = Vec::new();
            let mut wsum = 0;
            for &(a, e) in &win {
                woff.push(wsum);
                wsum += e - a;
            }
            sens_d = sens_d.max(win.iter().map(|w| w.0 * nd).sum::<usize>());
            sens_q = sens_q.max(win.iter().map(|w| w.0 * t).sum::<usize>());
            sens_c = sens_c.max(win.iter().map(|w| w.0).sum::<usize>());
            if !disc {
                sens_l = sens_l.max(win.iter().map(|w| (t + 1) * (m - w.1)).sum::<usize>());
            } else {
                sens_z = sens_z.max(win.iter().map(|w| (m - w.1) * down_width(t, smax)).sum::<usize>());
            }
            let d0 = col;
            col += nd;
            let w0 = col;
            if wear {
                col += nd;
                n_eq += nd;
            }
            let e0 = col;
            if form == NetForm::Delay {
                col += nd;
                n_eq += nd;
            }
            let xt0 = col;
            col += t * wsum;
            let q0 = col;
            col += t * nt;
            let dc0 = col;
            if disc {
                col += t * nt;
            }
            let mut so = Vec::new();
            let mut sw = 0;
            for st in &belt.stations {
                so.push(sw);
                sw += 1 + 2 * (st.end - st.first);
            }
            let sb0 = col;
            col += t * sw;
            // Equalities: xt, q, D, and y and pk of every station volume, per step.
            n_eq += t * (wsum + nt + if disc { nt } else { 0 } + (sw - belt.stations.len()));
            // Inequalities: three per station and step, speed and rate limits.
            n_ineq += t * 3 * belt.stations.len() + 4 * nd;
            cols.push(Cols { d0, w0, e0, xt0, win, woff, wsum, disc, q0, dc0, sb0, sw, so, m, smax, smin });
        }
        let trust_row = n_eq + n_ineq;
        n_ineq += 2 * nd * model.n_belts();
        if form == NetForm::Delay {
            n_ineq += 2 * nd * model.n_belts();
        }
        let share = vec![0.0; model.belts.iter().map(|b| b.belt.volumes).max().unwrap_or(0)];
        let sens = Sens {
            d: vec![0.0; sens_d],
            d2: vec![0.0; sens_d],
            q: vec![0.0; sens_q],
            q2: vec![0.0; sens_q],
            c: vec![0.0; sens_c],
            c2: vec![0.0; sens_c],
            lam: vec![0.0; sens_l],
            z: vec![0.0; sens_z],
            z2: vec![0.0; sens_z],
            off: vec![(0, 0, 0, 0); nt],
            oz: vec![0; nt],
        };
        NetSubproblem {
            form,
            cols,
            tracked,
            slot,
            ncols: col,
            n_eq,
            n_ineq,
            trust_row,
            horizon: t,
            belts: model.n_belts(),
            wear,
            asm: Assembly::new(),
            p_cost: vec![0.0; col],
            conic: None,
            tol,
            ipm_max_iter,
            share,
            sens,
        }
    }

    /// The form it carries.
    pub fn form(&self) -> NetForm {
        self.form
    }

    /// Whether this subproblem was built for `p`'s sizes (horizon, belts, volumes, stations,
    /// tracked materials and which discharges feed another belt).
    pub fn fits(&self, p: &NetProblem) -> bool {
        p.horizon == self.horizon
            && p.model.n_belts() == self.belts
            && (p.model.wear_per_m_s2 > 0.0) == self.wear
            && p.model.targeted.iter().filter(|v| **v).count() == self.tracked.len()
            && p.model.belts.iter().zip(&self.cols).enumerate().all(|(k, (b, c))| {
                b.belt.volumes == c.m
                    && b.belt.stations.len() == c.so.len()
                    && windows(&p.model, k, self.form, &self.tracked) == (c.disc, c.win.clone())
            })
    }

    /// Variables, rows and structural nonzeros of `A`.
    pub fn size(&self) -> (usize, usize, usize) {
        (self.ncols, self.n_eq + self.n_ineq, self.asm.nnz())
    }

    /// Assembles the subproblem around `nom` (the trajectory of `p`'s plan) with trust
    /// radius `radius` and proximal weight `prox` ($ per (volume per step)^2).
    pub fn assemble(&mut self, p: &NetProblem, nom: &NetNominal, radius: f64, prox: f64) {
        let model = &p.model;
        let econ = &model.economics;
        let (n, t) = (model.n_materials(), self.horizon);
        let nd = t.saturating_sub(1);
        let nt = self.tracked.len();
        let mut asm = std::mem::take(&mut self.asm);
        asm.begin(self.n_eq + self.n_ineq, self.ncols);
        self.p_cost.iter_mut().for_each(|v| *v = 0.0);
        let mut re = 0usize;
        let mut ri = self.n_eq;
        let mut sens = std::mem::take(&mut self.sens);
        for (b, nb) in model.belts.iter().enumerate() {
            let belt = &nb.belt;
            let c = &self.cols[b];
            let m = c.m;
            let x0 = &p.start.belts[b].x;
            let mode = belt.infeed_mode;
            // G_l[i][j]: the derivative of xt_l[i][j] in r_l at the nominal point.
            let gval = |l: usize, i: usize, j: usize| {
                let (s, f) = nom.seg[b * t + l];
                let mut g = 0.0;
                if j >= s {
                    g -= nom.xb(b, l, i, j - s, n, m);
                }
                if j > s {
                    g += nom.xb(b, l, i, j - s - 1, n, m);
                }
                g + boundary(mode, nom.q[b][l * n + i], nom.r[b * t + l], s, f, j).1
            };
            // The condensed form's sensitivities start at the start's content; the adjoint
            // of the downstream volumes runs backwards from 0 at the horizon.
            let (mut od, mut oq, mut oc, mut ol, mut oz) = (0, 0, 0, 0, 0);
            let zw = down_width(t, c.smax);
            let (zd, zq, zc) = (t * c.smax, t * c.smax + nd, t * c.smax + nd + t);
            for (ti, &i) in self.tracked.iter().enumerate() {
                let (wa, wb) = c.win[ti];
                sens.off[ti] = (od, oq, oc, ol);
                sens.oz[ti] = oz;
                if c.disc && wb < m {
                    let z = &mut sens.z[oz..oz + (m - wb) * zw];
                    z.iter_mut().for_each(|v| *v = 0.0);
                    for j in wb..m {
                        z[(j - wb) * zw + zc] = x0[i * m + j];
                    }
                    oz += (m - wb) * zw;
                }
                sens.d[od..od + wa * nd].iter_mut().for_each(|v| *v = 0.0);
                sens.q[oq..oq + wa * t].iter_mut().for_each(|v| *v = 0.0);
                sens.c[oc..oc + wa].copy_from_slice(&x0[i * m..i * m + wa]);
                od += wa * nd;
                oq += wa * t;
                oc += wa;
                if !c.disc {
                    let dn = m - wb;
                    let o = econ.opportunity_cost[i] * (1.0 - model.passed_discharge[b][i]);
                    let lam = &mut sens.lam[ol..ol + (t + 1) * dn];
                    lam[t * dn..].iter_mut().for_each(|v| *v = 0.0);
                    for l in (0..t).rev() {
                        let (s, f) = nom.seg[b * t + l];
                        for j in wb..m {
                            let mut v = -o * discharge_weight(j, m, s, f);
                            for (dst, w) in [(j + s, 1.0 - f), (j + s + 1, f)] {
                                if dst < m {
                                    v += w * lam[(l + 1) * dn + dst - wb];
                                }
                            }
                            lam[l * dn + j - wb] = v;
                        }
                    }
                    ol += (t + 1) * dn;
                }
            }
            let covering = |i: usize, j: usize| {
                belt.stations.iter().enumerate().filter(move |(_, s)| s.material == i && s.first <= j && j < s.end).map(|(k, _)| k)
            };
            let pk = |l: usize, k: usize, j: usize| {
                c.sb0 + l * c.sw + c.so[k] + 1 + (belt.stations[k].end - belt.stations[k].first) + j - belt.stations[k].first
            };
            let yc = |l: usize, k: usize, j: usize| c.sb0 + l * c.sw + c.so[k] + 1 + j - belt.stations[k].first;
            let pc = |l: usize, k: usize| c.sb0 + l * c.sw + c.so[k];
            let xt = |l: usize, ti: usize, j: usize| c.xt0 + l * c.wsum + c.woff[ti] + j - c.win[ti].0;
            if self.wear {
                // delta_l - d_l + d_{l-1} = 0
                for l in 1..t {
                    asm.a(re, c.w0 + l - 1, 1.0);
                    asm.a(re, c.d0 + l - 1, -1.0);
                    if l > 1 {
                        asm.a(re, c.d0 + l - 2, 1.0);
                    }
                    re += 1;
                }
            }
            if self.form == NetForm::Delay {
                // e_l - e_{l-1} - d_l = 0 (e_0 = 0)
                for l in 1..t {
                    asm.a(re, c.e0 + l - 1, 1.0);
                    if l > 1 {
                        asm.a(re, c.e0 + l - 2, -1.0);
                    }
                    asm.a(re, c.d0 + l - 1, -1.0);
                    re += 1;
                }
            }
            let delay = self.form == NetForm::Delay;
            for l in 0..t {
                let (s, f) = nom.seg[b * t + l];
                let rb = nom.r[b * t + l];
                // ---- infeed: q_l[i] - sum_e fraction * source(l - delay) = ext + pending
                for (ti, &i) in self.tracked.iter().enumerate() {
                    asm.a(re, c.q0 + l * nt + ti, 1.0);
                    let mut rhs = p.ext[(b * t + l) * n + i];
                    for &e in &model.in_edges[b] {
                        let edge = &model.edges[e];
                        if l < edge.delay {
                            rhs += p.start.pending[e][l * n + i];
                            continue;
                        }
                        let j = l - edge.delay;
                        match edge.source {
                            Source::Discharge(sb) => {
                                asm.a(re, self.cols[sb].dc0 + j * nt + ti, -edge.fraction[i]);
                            }
                            Source::Station(sb, st) => {
                                if model.belts[sb].belt.stations[st].material == i {
                                    let cs = &self.cols[sb];
                                    asm.a(re, cs.sb0 + j * cs.sw + cs.so[st], -edge.fraction[i]);
                                }
                            }
                        }
                    }
                    asm.b[re] = rhs;
                    re += 1;
                }
                // ---- transport: xt_l[j] - sum w x_l[src] - beta_j q_l - G_j d_l = (x_0 terms);
                // a source upstream of the window is its sensitivities' affine function
                for (ti, &i) in self.tracked.iter().enumerate() {
                    let q_bar = nom.q[b][l * n + i];
                    let (wa, wb) = c.win[ti];
                    let (od, oq, oc, _) = sens.off[ti];
                    for j in wa..wb {
                        asm.a(re, xt(l, ti, j), 1.0);
                        let mut rhs = 0.0;
                        let lo = (j as isize - c.smax as isize).max(0);
                        let hi = j as isize - c.smin as isize;
                        let mut upstream = false;
                        for src in lo..=hi {
                            let su = src as usize;
                            let w = weight(j, src, s, f);
                            if l == 0 {
                                rhs += w * x0[i * m + su];
                            } else if su < wa {
                                rhs += w * sens.c[oc + su];
                                upstream = true;
                            } else {
                                asm.a(re, xt(l - 1, ti, su), -w);
                                for k in covering(i, su) {
                                    asm.a(re, pk(l - 1, k, su), w);
                                }
                            }
                        }
                        if upstream {
                            let srcs = lo..(wa as isize).min(hi + 1);
                            let sd = |col: usize| -> f64 {
                                srcs.clone().map(|src| weight(j, src, s, f) * sens.d[od + src as usize * nd + col]).sum()
                            };
                            speed_terms(&mut asm, re, l, delay, c.d0, c.e0, sd);
                            // (the infeed of step col is within smax (l - col) volumes of the
                            // infeed at step l: only those columns can reach these sources)
                            for col in (0..l).filter(|&col| (lo as usize) < c.smax * (l - col)) {
                                let v: f64 = srcs.clone().map(|src| weight(j, src, s, f) * sens.q[oq + src as usize * t + col]).sum();
                                asm.a(re, c.q0 + col * nt + ti, -v);
                            }
                        }
                        if j < c.smax {
                            let (beta, _) = boundary(belt.infeed_mode, 1.0, rb, s, f, j);
                            asm.a(re, c.q0 + l * nt + ti, -beta);
                        }
                        if l >= 1 {
                            let mut g = 0.0;
                            if j >= s {
                                g -= nom.xb(b, l, i, j - s, n, m);
                            }
                            if j > s {
                                g += nom.xb(b, l, i, j - s - 1, n, m);
                            }
                            g += boundary(belt.infeed_mode, q_bar, rb, s, f, j).1;
                            asm.a(re, c.d0 + l - 1, -g);
                        }
                        asm.b[re] = rhs;
                        re += 1;
                    }
                }
                // ---- discharge: D_l[i] - sum dw x_l[j] - x_bar_l[m-s-1] d_l = (x_0 terms)
                for (ti, &i) in self.tracked.iter().enumerate() {
                    if !c.disc {
                        break;
                    }
                    let (wa, wb) = c.win[ti];
                    let (od, oq, oc, _) = sens.off[ti];
                    asm.a(re, c.dc0 + l * nt + ti, 1.0);
                    let mut rhs = 0.0;
                    let mut upstream = false;
                    let mut downstream = false;
                    for j in m - c.smax..m {
                        let w = discharge_weight(j, m, s, f);
                        if l == 0 {
                            rhs += w * x0[i * m + j];
                        } else if j < wa {
                            rhs += w * sens.c[oc + j];
                            upstream = true;
                        } else if j >= wb {
                            rhs += w * sens.z[sens.oz[ti] + (j - wb) * zw + zc];
                            downstream = true;
                        } else {
                            asm.a(re, xt(l - 1, ti, j), -w);
                            for k in covering(i, j) {
                                asm.a(re, pk(l - 1, k, j), w);
                            }
                        }
                    }
                    if upstream {
                        let srcs = m - c.smax..wa.min(m);
                        let sd =
                            |col: usize| -> f64 { srcs.clone().map(|j| discharge_weight(j, m, s, f) * sens.d[od + j * nd + col]).sum() };
                        speed_terms(&mut asm, re, l, delay, c.d0, c.e0, sd);
                        for col in (0..l).filter(|&col| m - c.smax < c.smax * (l - col)) {
                            let v: f64 = srcs.clone().map(|j| discharge_weight(j, m, s, f) * sens.q[oq + j * t + col]).sum();
                            asm.a(re, c.q0 + col * nt + ti, -v);
                        }
                    }
                    if downstream {
                        // x_l[j] for j >= wb: what the window's last smax volumes released
                        // at steps l' (only those that can have reached the discharge at
                        // the top speed), the speed deviations and the infeed.
                        let z = &sens.z[sens.oz[ti]..];
                        let srcs = (m - c.smax).max(wb)..m;
                        let zsum = |k: usize| -> f64 { srcs.clone().map(|j| discharge_weight(j, m, s, f) * z[(j - wb) * zw + k]).sum() };
                        let kmin = (m - c.smax + 1).saturating_sub(wb).div_ceil(c.smax).max(1);
                        for lp in 1..(l + 1).saturating_sub(kmin) {
                            for src in wb - c.smax..wb {
                                let v = zsum(lp * c.smax + src + c.smax - wb);
                                asm.a(re, xt(lp - 1, ti, src), -v);
                                for k in covering(i, src) {
                                    asm.a(re, pk(lp - 1, k, src), v);
                                }
                            }
                        }
                        speed_terms(&mut asm, re, l, delay, c.d0, c.e0, |col| zsum(zd + col));
                        // The infeed enters the downstream part directly only when it starts
                        // within smax volumes of the infeed.
                        let reach = |col: usize| wb < c.smax && (m - c.smax).max(wb) < c.smax * (l - col);
                        for col in (0..l).filter(|&col| reach(col)) {
                            asm.a(re, c.q0 + col * nt + ti, -zsum(zq + col));
                        }
                    }
                    if l >= 1 {
                        asm.a(re, c.d0 + l - 1, -nom.xb(b, l, i, m - s - 1, n, m));
                    }
                    asm.b[re] = rhs;
                    re += 1;
                }
                // ---- stations: what each sees, and the linearised proportional split
                let (off, wtot) = (&nom.seen_off[b].0, nom.seen_off[b].1);
                for (k, st) in belt.stations.iter().enumerate() {
                    let ti = self.slot[st.material].expect("a station's material is targeted");
                    for j in st.first..st.end {
                        asm.a(re, yc(l, k, j), 1.0);
                        asm.a(re, xt(l, ti, j), -1.0);
                        for k2 in covering(st.material, j).filter(|&k2| k2 < k) {
                            asm.a(re, pk(l, k2, j), 1.0);
                        }
                        re += 1;
                    }
                    let seen = &nom.seen[b][l * wtot + off[k]..l * wtot + off[k] + st.end - st.first];
                    let load: f64 = seen.iter().sum();
                    let frac = if load > st.capacity { st.capacity / load } else { 1.0 };
                    let w = st.end - st.first;
                    for (jj, v) in seen.iter().enumerate() {
                        self.share[jj] = if load > 0.0 { v / load } else { 1.0 / w as f64 };
                    }
                    for j in st.first..st.end {
                        let sh = self.share[j - st.first];
                        asm.a(re, pk(l, k, j), 1.0);
                        asm.a(re, pc(l, k), -sh);
                        for j2 in st.first..st.end {
                            let e = f64::from(u8::from(j2 == j));
                            asm.a(re, yc(l, k, j2), -frac * (e - sh));
                        }
                        re += 1;
                    }
                    // 0 <= P <= min(capacity, load seen)
                    asm.a(ri, pc(l, k), -1.0);
                    ri += 1;
                    asm.a(ri, pc(l, k), 1.0);
                    for j in st.first..st.end {
                        asm.a(ri, yc(l, k, j), -1.0);
                    }
                    ri += 1;
                    asm.a(ri, pc(l, k), 1.0);
                    asm.b[ri] = st.capacity;
                    ri += 1;
                }
                if c.disc && c.win.iter().all(|w| w.0 == 0 && w.1 == m) {
                    continue;
                }
                // ---- condensed: the adjoint's value of what step l moves into the
                // downstream volumes [wb, m) (and discharges), on the sources' columns
                for (ti, &i) in self.tracked.iter().enumerate() {
                    if c.disc {
                        break;
                    }
                    let (wa, wb) = c.win[ti];
                    let (od, oq, oc, ol) = sens.off[ti];
                    let dn = m - wb;
                    let lam = &sens.lam[ol..ol + (t + 1) * dn];
                    let o = econ.opportunity_cost[i] * (1.0 - model.passed_discharge[b][i]);
                    if l == 0 {
                        asm.constant += (wb..m).map(|j| lam[j - wb] * x0[i * m + j]).sum::<f64>();
                    }
                    for j in 0..wb {
                        let mut kap = -o * discharge_weight(j, m, s, f);
                        for (dst, w) in [(j + s, 1.0 - f), (j + s + 1, f)] {
                            if dst < m && dst >= wb {
                                kap += w * lam[(l + 1) * dn + dst - wb];
                            }
                        }
                        if kap == 0.0 {
                            continue;
                        }
                        if l == 0 {
                            asm.constant += kap * x0[i * m + j];
                        } else if j >= wa {
                            asm.q[xt(l - 1, ti, j)] -= kap;
                            for k in covering(i, j) {
                                asm.q[pk(l - 1, k, j)] += kap;
                            }
                        } else {
                            asm.constant += kap * sens.c[oc + j];
                            for col in 0..l - 1 {
                                asm.q[c.d0 + col] -= kap * sens.d[od + j * nd + col];
                            }
                            for col in 0..l {
                                asm.q[c.q0 + col * nt + ti] -= kap * sens.q[oq + j * t + col];
                            }
                        }
                    }
                    // what enters downstream at the infeed, and the speed's derivative
                    for j in wb..m.min(c.smax + 1) {
                        let (beta, _) = boundary(mode, 1.0, rb, s, f, j);
                        asm.q[c.q0 + l * nt + ti] -= lam[(l + 1) * dn + j - wb] * beta;
                    }
                    if l >= 1 {
                        let mut dv: f64 = (wb..m).map(|j| lam[(l + 1) * dn + j - wb] * gval(l, i, j)).sum();
                        dv -= o * nom.xb(b, l, i, m - s - 1, n, m);
                        asm.q[c.d0 + l - 1] -= dv;
                    }
                }
                // ---- condensed: the upstream sensitivities one step on (x_{l+1} from x_l)
                if l + 1 < t {
                    for (ti, &i) in self.tracked.iter().enumerate() {
                        let (wa, _) = c.win[ti];
                        if wa == 0 {
                            continue;
                        }
                        let (od, oq, oc, _) = sens.off[ti];
                        let (d, d2) = (&sens.d[od..od + wa * nd], &mut sens.d2[od..od + wa * nd]);
                        transport_sensitivities(d, d2, wa, nd, l.min(nd), s, f);
                        transport_sensitivities(&sens.q[oq..oq + wa * t], &mut sens.q2[oq..oq + wa * t], wa, t, l, s, f);
                        transport_sensitivities(&sens.c[oc..oc + wa], &mut sens.c2[oc..oc + wa], wa, 1, 1, s, f);
                        for j in 0..wa {
                            if l >= 1 {
                                sens.d2[od + j * nd + l - 1] += gval(l, i, j);
                            }
                            sens.q2[oq + j * t + l] += boundary(mode, 1.0, rb, s, f, j).0;
                        }
                    }
                    for (ti, &i) in self.tracked.iter().enumerate() {
                        let (_, wb) = c.win[ti];
                        if !c.disc || wb == m {
                            continue;
                        }
                        let oz = sens.oz[ti];
                        let (z, z2) = (&sens.z[oz..oz + (m - wb) * zw], &mut sens.z2[oz..oz + (m - wb) * zw]);
                        for j in wb..m {
                            let row = &mut z2[(j - wb) * zw..(j - wb + 1) * zw];
                            row.iter_mut().for_each(|v| *v = 0.0);
                            for (src, w) in [(j as isize - s as isize, 1.0 - f), (j as isize - s as isize - 1, f)] {
                                if src < 0 || w == 0.0 {
                                    continue;
                                }
                                let su = src as usize;
                                if su >= wb {
                                    let from = &z[(su - wb) * zw..(su - wb + 1) * zw];
                                    row.iter_mut().zip(from).for_each(|(o, v)| *o += w * v);
                                } else if l == 0 {
                                    row[zc] += w * x0[i * m + su];
                                } else {
                                    row[l * c.smax + su + c.smax - wb] += w;
                                }
                            }
                            if l >= 1 {
                                row[zd + l - 1] += gval(l, i, j);
                            }
                            row[zq + l] += boundary(mode, 1.0, rb, s, f, j).0;
                        }
                    }
                    std::mem::swap(&mut sens.z, &mut sens.z2);
                    std::mem::swap(&mut sens.d, &mut sens.d2);
                    std::mem::swap(&mut sens.q, &mut sens.q2);
                    std::mem::swap(&mut sens.c, &mut sens.c2);
                }
            }
            // ---- speed bounds and rate limits on r_l = r_bar_l + d_l
            for l in 1..t {
                let rb = nom.r[b * t + l];
                asm.a(ri, c.d0 + l - 1, 1.0);
                asm.b[ri] = belt.r_max - rb;
                ri += 1;
                asm.a(ri, c.d0 + l - 1, -1.0);
                asm.b[ri] = rb - belt.r_min;
                ri += 1;
            }
            for l in 0..nd {
                let du = nom.r[b * t + l + 1] - nom.r[b * t + l];
                asm.a(ri, c.d0 + l, 1.0);
                if l > 0 {
                    asm.a(ri, c.d0 + l - 1, -1.0);
                }
                asm.b[ri] = belt.u_max - du;
                ri += 1;
                asm.a(ri, c.d0 + l, -1.0);
                if l > 0 {
                    asm.a(ri, c.d0 + l - 1, 1.0);
                }
                asm.b[ri] = du - belt.u_min;
                ri += 1;
            }
            // ---- objective: value coefficients (q = -c), exact operating costs
            let kc = model.electricity_per_kwh * model.dt_s / 3600.0;
            let cv = nb.dx_m / model.dt_s;
            let e2 = 2.0 * kc * nb.energy.kw_per_m_s2 * cv * cv;
            let wear2 = 2.0 * model.wear_per_m_s2 * cv * cv;
            for l in 0..t {
                let ext = &p.ext[(b * t + l) * n..(b * t + l + 1) * n];
                asm.constant += ext.iter().map(|e| econ.tipping_fee * e).sum::<f64>();
                for (k, st) in belt.stations.iter().enumerate() {
                    asm.q[pc(l, k)] -= econ.price[st.material] * (1.0 - model.passed_station[b][k]);
                }
                for (ti, &i) in self.tracked.iter().enumerate() {
                    if c.disc {
                        asm.q[c.dc0 + l * nt + ti] += econ.opportunity_cost[i] * (1.0 - model.passed_discharge[b][i]);
                    }
                }
                let rb = nom.r[b * t + l];
                let (e, de) = model.energy_cost(b, rb);
                asm.constant -= e;
                if l >= 1 {
                    asm.q[c.d0 + l - 1] += de;
                    self.p_cost[c.d0 + l - 1] += e2;
                    if self.wear {
                        let rp = nom.r[b * t + l - 1];
                        asm.constant -= model.wear_cost(b, rp, rb);
                        asm.q[c.w0 + l - 1] += wear2 * (rb - rp);
                        self.p_cost[c.w0 + l - 1] += wear2;
                    }
                }
            }
        }
        self.sens = sens;
        debug_assert_eq!(re, self.n_eq);
        debug_assert_eq!(ri, self.trust_row);
        // ---- trust region |d| <= radius, belt by belt
        for b in 0..self.belts {
            for l in 0..nd {
                let col = self.cols[b].d0 + l;
                ri = asm.abs_at_most(ri, col, radius);
                asm.p_diag[col] = prox;
            }
        }
        if self.form == NetForm::Delay {
            // ---- |e_l| <= E_FACTOR radius
            for b in 0..self.belts {
                for l in 0..nd {
                    ri = asm.abs_at_most(ri, self.cols[b].e0 + l, E_FACTOR * radius);
                }
            }
        }
        debug_assert_eq!(ri, self.n_eq + self.n_ineq);
        for (p, c) in asm.p_diag.iter_mut().zip(&self.p_cost) {
            *p += c;
        }
        asm.finish();
        self.asm = asm;
    }

    /// Moves the trust region of the last assembly to `|d - centre| <= radius` (`centre`
    /// belt-major `B*(T-1)`, `None` for 0); in the delay form also `|e - E| <= E_FACTOR
    /// radius`, `E` the cumulative sums of `centre`.
    pub fn set_region(&mut self, centre: Option<&[f64]>, radius: f64) {
        let nd = self.horizon.saturating_sub(1);
        for k in 0..self.belts * nd {
            let c = centre.map_or(0.0, |v| v[k]);
            self.asm.b[self.trust_row + 2 * k] = c + radius;
            self.asm.b[self.trust_row + 2 * k + 1] = radius - c;
        }
        if self.form == NetForm::Delay {
            let e_row = self.trust_row + 2 * self.belts * nd;
            for b in 0..self.belts {
                let mut e = 0.0;
                for l in 0..nd {
                    e += centre.map_or(0.0, |v| v[b * nd + l]);
                    let k = b * nd + l;
                    self.asm.b[e_row + 2 * k] = e + E_FACTOR * radius;
                    self.asm.b[e_row + 2 * k + 1] = E_FACTOR * radius - e;
                }
            }
        }
    }

    /// Solves the last assembly within `time_limit_s` seconds.
    pub fn solve(&mut self, time_limit_s: f64) -> NetSubResult {
        if self.conic.is_none() {
            let cones = vec![SupportedConeT::ZeroConeT(self.n_eq), SupportedConeT::NonnegativeConeT(self.n_ineq)];
            let mut settings = clarabel_settings(self.tol, self.ipm_max_iter, time_limit_s, false);
            if self.form != NetForm::FullState {
                // The dense sensitivity rows: at Clarabel's default static regularisation
                // (1e-8) its first KKT factorisation failed on some chain subproblems
                // (NumericalError after one iteration); at 3e-8 and above they solve.
                settings.static_regularization_constant = 1e-7;
            }
            self.conic = Some(Conic::new(cones, settings));
        }
        let conic = self.conic.as_mut().expect("set above");
        let res = conic.solve(&self.asm, time_limit_s);
        let nd = self.horizon.saturating_sub(1);
        let ok = res.usable() && conic.x.len() == self.ncols && conic.x.iter().all(|v| v.is_finite());
        let mut d = vec![0.0; self.belts * nd];
        let value = if ok {
            for (b, c) in self.cols.iter().enumerate() {
                d[b * nd..(b + 1) * nd].copy_from_slice(&conic.x[c.d0..c.d0 + nd]);
            }
            let lin: f64 = self.asm.q.iter().zip(&conic.x).map(|(a, b)| a * b).sum();
            let quad: f64 = self.p_cost.iter().zip(&conic.x).map(|(a, b)| 0.5 * a * b * b).sum();
            self.asm.constant - lin - quad
        } else {
            f64::NAN
        };
        NetSubResult { conic: res, value, d }
    }
}
