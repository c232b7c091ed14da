//! The SCP subproblem around a nominal trajectory, in two equivalent forms:
//! [`Form::Condensed`] (a few variables per step, exact) and [`Form::FullState`]
//! (every volume of every tracked material; the reference the condensed one is tested
//! against), which maximise the same linearised value; and [`Form::Delay`], the fast
//! default, which replaces the dense upstream sensitivities of the condensed form by one
//! cumulative-displacement variable per step (see `formulations/CONVEX.md`).

#![allow(clippy::needless_range_loop)] // index-heavy numeric code reads clearer with indices

use clarabel::solver::SupportedConeT;

use super::lin::{boundary, discharge_weight, weight, Layout, Nominal};
use super::sparse::{clarabel_settings, Assembly, Conic, ConicResult};
use crate::model::InfeedMode;
use crate::mpc::Problem;

mod condensed;

pub(crate) use condensed::transport_sensitivities;

/// Which variables the subproblem carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Form {
    /// Speeds, window contents, picks; upstream eliminated by forward sensitivities,
    /// downstream and discharge by an adjoint sweep.
    Condensed,
    /// Speeds, the content of every volume of every tracked material, picks.
    FullState,
    /// As [`Form::Condensed`], but what arrives from upstream depends on the cumulative
    /// displacement `e_l = sum_{l' <= l} d_l'` only (a delay line): sparse, approximate.
    Delay,
}

/// Shape of the trust region on the speed deviations `d = r - r_bar`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Trust {
    /// `|d_l| <= radius` with the proximal term `weight/2 |d|^2` (a QP).
    Box {
        /// Proximal weight ($ per (volume/step)^2).
        weight: f64,
    },
    /// `|d|_2 <= radius` (a second-order cone).
    Ball,
}

/// Optional risk term of `scp-risk`: maximise `value - kappa * |Sigma^1/2 (g0 + H d)|`,
/// one second-order cone of dimension `1 + rows`.
#[derive(Clone, Debug, Default)]
pub struct RiskTerm {
    /// Multiple `kappa` of the standard deviation subtracted.
    pub kappa: f64,
    /// Standard deviation of the value at `d = 0`, componentwise (`rows`).
    pub g0: Vec<f64>,
    /// Sensitivity of each component to each speed deviation, row-major `rows x (T-1)`.
    pub h: Vec<f64>,
}

/// Result of one subproblem solve.
#[derive(Clone, Debug)]
pub struct SubResult {
    /// Clarabel's result.
    pub conic: ConicResult,
    /// Predicted (linearised, relaxed-picking) value at the solution ($).
    pub value: f64,
    /// Speed deviations `d_1..d_{T-1}` (volumes per step).
    pub d: Vec<f64>,
    /// The maximised objective: value minus the proximal term ($).
    pub objective: f64,
}

/// The subproblem with its fixed pattern and Clarabel solver.
pub struct Subproblem {
    /// Variables and pattern.
    pub form: Form,
    /// Trust region shape.
    pub trust: Trust,
    /// Clarabel's iteration limit (read when the solver is first set up).
    pub ipm_max_iter: u32,
    /// Layout it was built for.
    pub layout: Layout,
    /// Risk cone rows (0 without a risk term).
    risk_rows: usize,
    asm: Assembly,
    conic: Option<Conic>,
    xt_col: Vec<usize>,
    pick0: usize,
    pick_off: Vec<usize>,
    per_step_picks: usize,
    station_picks: bool,
    /// With station picks: split each station's pick over its volumes by the
    /// linearised proportional rule (first-order exact) instead of the nominal shares.
    pub linear_split: bool,
    /// Delay form: also bound the cumulative displacement, `|e_l| <= e_factor * radius`
    /// (volumes; 0: no such rows; whether it is 0 is fixed per pattern).
    pub e_factor: f64,
    e_rows_at: usize,
    share: Vec<f64>,
    frac: Vec<f64>,
    ncols: usize,
    n_eq: usize,
    n_ineq: usize,
    trust_rows: (usize, usize),
    tol: f64,
    /// Columns `delta_l = d_l - d_{l-1}` (`l = 1..T-1`) of the wear term start here (`NONE`:
    /// no wear columns).
    wear0: usize,
    /// Diagonal of the operating costs' quadratic term in `P` (empty when costs are off).
    p_cost: Vec<f64>,
    // Condensed-form caches, per tracked material: sensitivities and adjoints.
    sens: Vec<f64>,
    lam: Vec<f64>,
    dcoef: Vec<f64>,
}

const NONE: usize = usize::MAX;

impl Subproblem {
    /// A subproblem for `layout` (its pattern is recorded on the first assembly).
    /// `station_picks`: one pick variable per station and step, taken from its volumes in
    /// the nominal proportions (exact at `d = 0`), instead of one per volume (the
    /// relaxation of DESIGN.md section 6, which may pick from any volume).
    pub fn new(layout: Layout, form: Form, trust: Trust, risk_rows: usize, tol: f64, station_picks: bool) -> Self {
        let (n, m, t) = (layout.n, layout.m, layout.t);
        let nd = t.saturating_sub(1);
        let mut xt_col = vec![NONE; t * n * m];
        let mut col = if form == Form::Delay { 2 * nd } else { nd };
        for l in 0..t {
            for &i in &layout.tracked {
                let (a, b) = match form {
                    Form::FullState => (0, m),
                    Form::Condensed | Form::Delay => layout.window[i],
                };
                for j in a..b {
                    xt_col[(l * n + i) * m + j] = col;
                    col += 1;
                }
            }
        }
        let mut pick_off = Vec::new();
        let mut per = 0;
        for s in &layout.stations {
            pick_off.push(per);
            per += s.2 - s.1;
        }
        let pick0 = col;
        let n_stations = layout.stations.len();
        let per_cols = if station_picks { layout.stations.len() } else { per };
        // One more column, the standard-deviation epigraph, when there is a risk cone.
        let ncols = pick0 + per_cols * t + usize::from(risk_rows > 0);
        Subproblem {
            form,
            trust,
            ipm_max_iter: 100,
            layout,
            risk_rows,
            asm: Assembly::new(),
            conic: None,
            xt_col,
            pick0,
            pick_off,
            per_step_picks: per,
            station_picks,
            linear_split: true,
            e_factor: 0.0,
            e_rows_at: 0,
            share: vec![1.0; per * t],
            frac: vec![1.0; n_stations * t],
            ncols,
            n_eq: 0,
            n_ineq: 0,
            trust_rows: (0, 0),
            tol,
            wear0: NONE,
            p_cost: Vec::new(),
            sens: Vec::new(),
            lam: Vec::new(),
            dcoef: Vec::new(),
        }
    }

    /// The same subproblem with columns for the wear of the speed changes
    /// (`delta_l = d_l - d_{l-1}`, one equality each), so that a wear cost enters `P` on a
    /// diagonal; needed when the problem's [`OperatingCosts`] have a wear term.
    ///
    /// [`OperatingCosts`]: crate::mpc::OperatingCosts
    pub fn with_wear(mut self) -> Self {
        if self.wear0 == NONE {
            let nd = self.layout.t.saturating_sub(1);
            self.wear0 = self.ncols - usize::from(self.risk_rows > 0);
            self.ncols += nd;
        }
        self
    }

    /// Whether it has the wear columns of [`Self::with_wear`].
    pub fn has_wear(&self) -> bool {
        self.wear0 != NONE
    }

    fn e_rows(&self) -> bool {
        self.form == Form::Delay && self.e_factor > 0.0
    }

    /// Whether picks are per station (else per volume).
    pub fn station_picks(&self) -> bool {
        self.station_picks
    }

    /// Rows of the risk cone (0 without one).
    pub fn risk_rows(&self) -> usize {
        self.risk_rows
    }

    /// Number of variables.
    pub fn n_vars(&self) -> usize {
        self.ncols
    }

    /// Number of constraint rows of the last assembly.
    pub fn n_rows(&self) -> usize {
        self.asm.m
    }

    /// Structural nonzeros of `A`.
    pub fn nnz(&self) -> usize {
        self.asm.nnz()
    }

    #[inline]
    fn xt(&self, l: usize, i: usize, j: usize) -> usize {
        self.xt_col[(l * self.layout.n + i) * self.layout.m + j]
    }

    #[inline]
    fn pick(&self, l: usize, k: usize, j: usize) -> usize {
        if self.station_picks {
            self.pick0 + l * self.layout.stations.len() + k
        } else {
            self.pick0 + l * self.per_step_picks + self.pick_off[k] + (j - self.layout.stations[k].1)
        }
    }

    /// Share of volume `j` in what station `k` picks at step `l` (1 for per-volume picks).
    #[inline]
    fn share(&self, l: usize, k: usize, j: usize) -> f64 {
        if self.station_picks {
            self.share[l * self.per_step_picks + self.pick_off[k] + (j - self.layout.stations[k].1)]
        } else {
            1.0
        }
    }

    /// Emits `scale` times the pick that station `k` takes from volume `j` at step `l`, as
    /// a linear expression in the subproblem's columns, through `out(column, coefficient)`.
    ///
    /// Per-volume picks: the pick column itself. Station picks with nominal shares:
    /// `share_j P_k`. With the linearised split (the default): the proportional rule
    /// `pick_j = x_j P / L` linearised at the nominal point,
    /// `share_j P_k + frac_k (x_j - share_j L)`, where `x_j` is what station `k` sees in
    /// volume `j` (the carried content minus earlier stations' picks, recursively),
    /// `L = sum_j x_j` and `frac_k = P_bar / L_bar`; it equals the nominal shares at
    /// `d = 0` and has the rule's first derivatives (CONVEX.md, "station picks").
    fn emit_pick(&self, l: usize, k: usize, j: usize, scale: f64, out: &mut dyn FnMut(usize, f64)) {
        out(self.pick(l, k, j), scale * self.share(l, k, j));
        if !(self.station_picks && self.linear_split) {
            return;
        }
        let st = self.layout.stations[k];
        let fr = scale * self.frac[l * self.layout.stations.len() + k];
        let sh = self.share(l, k, j);
        for j2 in st.1..st.2 {
            let c = fr * (f64::from(u8::from(j2 == j)) - sh);
            out(self.xt(l, st.0, j2), c);
            for k2 in self.layout.covering(st.0, j2).filter(|&k2| k2 < k) {
                self.emit_pick(l, k2, j2, -c, out);
            }
        }
    }

    /// Nominal proportions of each station's pick over its volumes.
    fn compute_shares(&mut self, p: &Problem, nom: &Nominal) {
        let lay = &self.layout;
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let mode = p.instance.model.belt.infeed_mode;
        let mut xt = vec![0.0; m];
        for l in 0..t {
            let (s, f) = nom.seg[l];
            for i in 0..n {
                if !lay.targeted[i] {
                    continue;
                }
                let (a, b) = lay.window[i];
                for j in a..b {
                    let mut v = boundary(mode, p.inflow()[l * n + i], nom.r[l], s, f, j).0;
                    for src in [j as isize - s as isize, j as isize - s as isize - 1] {
                        if src >= 0 {
                            v += weight(j, src, s, f) * nom.xb(l, i, src as usize, m, n);
                        }
                    }
                    xt[j] = v;
                }
                for (k, st) in lay.stations.iter().enumerate() {
                    if st.0 != i {
                        continue;
                    }
                    let load: f64 = (st.1..st.2).map(|j| xt[j]).sum();
                    let frac = if load > st.3 { st.3 / load } else { 1.0 };
                    self.frac[l * lay.stations.len() + k] = frac;
                    for j in st.1..st.2 {
                        let idx = l * self.per_step_picks + self.pick_off[k] + (j - st.1);
                        self.share[idx] = if load > 0.0 { xt[j] / load } else { 1.0 / (st.2 - st.1) as f64 };
                        xt[j] -= frac * xt[j];
                    }
                }
            }
        }
    }

    /// Assembles the subproblem at the nominal trajectory with trust radius `radius`.
    pub fn assemble(&mut self, p: &Problem, nom: &Nominal, radius: f64, risk: Option<&RiskTerm>) {
        let lay = self.layout.clone();
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let nd = t.saturating_sub(1);
        let model = &p.instance.model;
        let belt = &model.belt;
        let econ = &model.economics;
        let mode = belt.infeed_mode;
        let inflow = p.inflow();
        let x0 = &p.instance.start.x;
        let term = p.instance.terminal.as_deref();
        // Rows: equalities first, then inequalities, then cones.
        let mut asm = std::mem::take(&mut self.asm);
        let rows = self.count_rows(t);
        asm.begin(rows, self.ncols);
        let mut row = 0usize;
        // value coefficient accumulation goes into asm.q as -c; constant into asm.constant.
        if self.form != Form::FullState {
            self.prepare_condensed(p, nom);
        }
        if self.station_picks {
            self.compute_shares(p, nom);
        }
        if self.form == Form::Delay {
            // e_l - e_{l-1} - d_l = 0 (e_0 = 0): cumulative speed deviation.
            for l in 1..t {
                asm.a(row, nd + l - 1, 1.0);
                if l > 1 {
                    asm.a(row, nd + l - 2, -1.0);
                }
                asm.a(row, l - 1, -1.0);
                row += 1;
            }
        }
        if self.wear0 != NONE {
            // delta_l - d_l + d_{l-1} = 0 (d_0 = 0): the deviation of the change into r_l.
            for l in 1..t {
                asm.a(row, self.wear0 + l - 1, 1.0);
                asm.a(row, l - 1, -1.0);
                if l > 1 {
                    asm.a(row, l - 2, 1.0);
                }
                row += 1;
            }
        }
        // ---- equalities: transport of the carried volumes
        for l in 0..t {
            let (s, f) = nom.seg[l];
            for &i in &lay.tracked {
                let (a, b) = match self.form {
                    Form::FullState => (0, m),
                    Form::Condensed | Form::Delay => lay.window[i],
                };
                let q_in = inflow[l * n + i];
                for j in a..b {
                    let c = self.xt(l, i, j);
                    asm.a(row, c, 1.0);
                    let (bnd, _) = boundary(mode, q_in, nom.r[l], s, f, j);
                    let mut rhs = bnd;
                    let lo = j as isize - lay.smax as isize;
                    let hi = j as isize - lay.smin as isize;
                    if l == 0 {
                        for src in lo.max(0)..=hi {
                            rhs += weight(j, src, s, f) * x0[i * m + src as usize];
                        }
                    } else {
                        for src in lo.max(a as isize)..=hi {
                            let srcu = src as usize;
                            let w = weight(j, src, s, f);
                            asm.a(row, self.xt(l - 1, i, srcu), -w);
                            for k in lay.covering(i, srcu) {
                                self.emit_pick(l - 1, k, srcu, w, &mut |c, v| asm.a(row, c, v));
                            }
                        }
                        let g = nom.g(p, l, i, j, m, n);
                        if self.form == Form::Condensed && lo < a as isize {
                            // Upstream sources: affine in d_1..d_{l-1} through the sensitivities.
                            let ua = a;
                            for col in 0..l {
                                let mut v = if col == l - 1 { -g } else { 0.0 };
                                for src in lo.max(0)..(a as isize).min(hi + 1) {
                                    let w = weight(j, src, s, f);
                                    if w != 0.0 && col + 1 < l {
                                        v -= w * self.sens_at(i, ua, l, src as usize, col, nd);
                                    }
                                }
                                asm.a(row, col, v);
                            }
                            for src in lo.max(0)..(a as isize).min(hi + 1) {
                                rhs += weight(j, src, s, f) * nom.xb(l, i, src as usize, m, n);
                            }
                        } else if self.form == Form::Delay && lo < a as isize {
                            // Delay line: upstream content moves with the cumulative
                            // deviation e_{l-1}, at the average sensitivity.
                            asm.a(row, l - 1, -g);
                            if l >= 2 {
                                let mut v = 0.0;
                                for src in lo.max(0)..(a as isize).min(hi + 1) {
                                    let w = weight(j, src, s, f);
                                    if w != 0.0 {
                                        let avg: f64 = (0..l - 1).map(|col| self.sens_at(i, a, l, src as usize, col, nd)).sum::<f64>()
                                            / (l - 1) as f64;
                                        v -= w * avg;
                                    }
                                }
                                asm.a(row, nd + l - 2, v);
                            }
                            for src in lo.max(0)..(a as isize).min(hi + 1) {
                                rhs += weight(j, src, s, f) * nom.xb(l, i, src as usize, m, n);
                            }
                        } else {
                            asm.a(row, l - 1, -g);
                        }
                    }
                    asm.b[row] = rhs;
                    row += 1;
                }
            }
        }
        self.n_eq = row;
        // ---- picks
        for l in 0..t {
            if self.station_picks {
                for (k, st) in lay.stations.iter().enumerate() {
                    asm.a(row, self.pick(l, k, st.1), -1.0);
                    row += 1;
                    // P_k <= load seen by k: its volumes minus what earlier stations took
                    asm.a(row, self.pick(l, k, st.1), 1.0);
                    for j in st.1..st.2 {
                        asm.a(row, self.xt(l, st.0, j), -1.0);
                        for k2 in lay.covering(st.0, j).filter(|&k2| k2 < k) {
                            self.emit_pick(l, k2, j, 1.0, &mut |c, v| asm.a(row, c, v));
                        }
                    }
                    row += 1;
                    asm.a(row, self.pick(l, k, st.1), 1.0);
                    asm.b[row] = st.3;
                    row += 1;
                }
                continue;
            }
            for (k, st) in lay.stations.iter().enumerate() {
                for j in st.1..st.2 {
                    asm.a(row, self.pick(l, k, j), -1.0);
                    row += 1;
                }
            }
            for &i in &lay.tracked {
                if !lay.targeted[i] {
                    continue;
                }
                let (a, b) = lay.window[i];
                for j in a..b {
                    if lay.covering(i, j).next().is_none() {
                        continue;
                    }
                    for k in lay.covering(i, j) {
                        asm.a(row, self.pick(l, k, j), 1.0);
                    }
                    asm.a(row, self.xt(l, i, j), -1.0);
                    row += 1;
                }
            }
            for (k, st) in lay.stations.iter().enumerate() {
                for j in st.1..st.2 {
                    asm.a(row, self.pick(l, k, j), 1.0);
                }
                asm.b[row] = st.3;
                row += 1;
            }
        }
        // ---- speed bounds and rate limits on r_l = r_bar_l + d_l
        for l in 1..t {
            asm.a(row, l - 1, 1.0);
            asm.b[row] = belt.r_max - nom.r[l];
            row += 1;
            asm.a(row, l - 1, -1.0);
            asm.b[row] = nom.r[l] - belt.r_min;
            row += 1;
        }
        for l in 0..t.saturating_sub(1) {
            let du = nom.r[l + 1] - nom.r[l];
            asm.a(row, l, 1.0);
            if l > 0 {
                asm.a(row, l - 1, -1.0);
            }
            asm.b[row] = belt.u_max - du;
            row += 1;
            asm.a(row, l, -1.0);
            if l > 0 {
                asm.a(row, l - 1, 1.0);
            }
            asm.b[row] = du - belt.u_min;
            row += 1;
        }
        // ---- displacement bound |e_l| <= e_factor * radius (delay form)
        self.e_rows_at = row;
        if self.e_rows() {
            for col in nd..2 * nd {
                row = asm.abs_at_most(row, col, radius * self.e_factor);
            }
        }
        // ---- trust region
        self.trust_rows = (row, if matches!(self.trust, Trust::Box { .. }) { 2 * nd } else { 1 });
        match self.trust {
            Trust::Box { .. } => {
                for col in 0..nd {
                    row = asm.abs_at_most(row, col, radius);
                }
                self.n_ineq = row - self.n_eq;
            }
            Trust::Ball => {
                self.n_ineq = row - self.n_eq;
                asm.b[row] = radius;
                row += 1;
                for col in 0..nd {
                    asm.a(row, col, -1.0);
                    row += 1;
                }
            }
        }
        // ---- risk cone: (sigma, g0 + H d) in the second-order cone; sigma is the last
        // column and costs kappa in the objective (see CONVEX.md).
        if self.risk_rows > 0 {
            let r = risk.expect("risk term given for a risk subproblem");
            let tcol = self.ncols - 1;
            asm.a(row, tcol, -1.0);
            row += 1;
            for k in 0..self.risk_rows {
                for col in 0..nd {
                    asm.a(row, col, -r.h[k * nd + col]);
                }
                asm.b[row] = r.g0[k];
                row += 1;
            }
            asm.q[tcol] += r.kappa;
        }
        debug_assert_eq!(row, rows);
        // ---- objective (value coefficients c; q = -c)
        let c_add = |asm: &mut Assembly, col: usize, v: f64| asm.q[col] -= v;
        for l in 0..t {
            for (k, st) in lay.stations.iter().enumerate() {
                for j in st.1..st.2 {
                    self.emit_pick(l, k, j, econ.price[st.0], &mut |c, v| c_add(&mut asm, c, v));
                }
            }
            let phi: f64 = inflow[l * n..(l + 1) * n].iter().sum();
            match mode {
                InfeedMode::Hopper => {
                    asm.constant += econ.tipping_fee * phi * nom.r[l];
                    if l > 0 {
                        c_add(&mut asm, l - 1, econ.tipping_fee * phi);
                    }
                }
                InfeedMode::Metered => asm.constant += econ.tipping_fee * phi,
            }
        }
        match self.form {
            Form::FullState => {
                for &i in &lay.tracked {
                    let o = if lay.targeted[i] { econ.opportunity_cost[i] } else { 0.0 };
                    for l in 0..=t {
                        // coefficient of x_l[j] (post-pick before step l)
                        for j in 0..m {
                            let mut coef = 0.0;
                            if l < t {
                                let (s, f) = nom.seg[l];
                                coef -= o * discharge_weight(j, m, s, f);
                            } else if let Some(w) = term {
                                coef += w[i * m + j];
                            }
                            if coef == 0.0 {
                                continue;
                            }
                            if l == 0 {
                                asm.constant += coef * x0[i * m + j];
                            } else {
                                c_add(&mut asm, self.xt(l - 1, i, j), coef);
                                for k in lay.covering(i, j) {
                                    self.emit_pick(l - 1, k, j, -coef, &mut |c, v| c_add(&mut asm, c, v));
                                }
                            }
                        }
                        if l >= 1 && l < t && o != 0.0 {
                            let (s, _) = nom.seg[l];
                            c_add(&mut asm, l - 1, -o * nom.xb(l, i, m - s - 1, m, n));
                        }
                    }
                }
            }
            Form::Condensed | Form::Delay => self.condensed_objective(p, nom, &mut asm),
        }
        if let Trust::Box { weight } = self.trust {
            for col in 0..nd {
                asm.p_diag[col] = weight;
            }
        }
        self.cost_terms(p, nom, &mut asm);
        asm.finish();
        self.asm = asm;
    }

    /// The operating costs of `p` exactly (energy `e0 + e1 r + e2 r^2` of each step's speed
    /// `r_l = r_bar_l + d_l`, wear `w (r_l - r_{l-1})^2` of each change through its column
    /// `delta_l`), into the constant, `q` and the diagonal of `P` (also kept in `p_cost`).
    fn cost_terms(&mut self, p: &Problem, nom: &Nominal, asm: &mut Assembly) {
        self.p_cost.clear();
        let Some(c) = p.costs() else {
            return;
        };
        let t = self.layout.t;
        self.p_cost.resize(self.ncols, 0.0);
        for l in 0..t {
            let (e, de) = c.energy(nom.r[l]);
            asm.constant -= e;
            if l >= 1 {
                asm.q[l - 1] += de;
                self.p_cost[l - 1] += 2.0 * c.energy[2];
                if c.wear != 0.0 {
                    assert!(self.wear0 != NONE, "a wear cost needs the columns of Subproblem::with_wear");
                    let du = nom.r[l] - nom.r[l - 1];
                    asm.constant -= c.wear * du * du;
                    asm.q[self.wear0 + l - 1] += 2.0 * c.wear * du;
                    self.p_cost[self.wear0 + l - 1] += 2.0 * c.wear;
                }
            }
        }
        for (a, b) in asm.p_diag.iter_mut().zip(&self.p_cost) {
            *a += b;
        }
    }

    fn count_rows(&self, t: usize) -> usize {
        let lay = &self.layout;
        let m = lay.m;
        let mut eq = 0;
        let mut chain = if self.form == Form::Delay { t.saturating_sub(1) } else { 0 };
        if self.wear0 != NONE {
            chain += t.saturating_sub(1);
        }
        for &i in &lay.tracked {
            let (a, b) = match self.form {
                Form::FullState => (0, m),
                Form::Condensed | Form::Delay => lay.window[i],
            };
            eq += b - a;
        }
        let mut per = if self.station_picks { 3 * lay.stations.len() } else { self.per_step_picks + lay.stations.len() };
        for &i in &lay.tracked {
            if lay.targeted[i] && !self.station_picks {
                let (a, b) = lay.window[i];
                per += (a..b).filter(|&j| lay.covering(i, j).next().is_some()).count();
            }
        }
        let nd = t.saturating_sub(1);
        let trust = match self.trust {
            Trust::Box { .. } => 2 * nd,
            Trust::Ball => 1 + nd,
        } + if self.e_rows() { 2 * nd } else { 0 };
        let risk = if self.risk_rows > 0 { 1 + self.risk_rows } else { 0 };
        chain + eq * t + per * t + 2 * nd + 2 * nd + trust + risk
    }

    /// Changes the trust radius of the last assembly (only `b` changes).
    pub fn set_radius(&mut self, radius: f64) {
        let (r0, k) = self.trust_rows;
        self.asm.b[r0..r0 + k].iter_mut().for_each(|v| *v = radius);
        if self.e_rows() {
            let (e0, ne) = (self.e_rows_at, 2 * self.layout.t.saturating_sub(1));
            self.asm.b[e0..e0 + ne].iter_mut().for_each(|v| *v = radius * self.e_factor);
        }
    }

    /// Solves the last assembly.
    pub fn solve(&mut self, time_limit_s: f64) -> SubResult {
        if self.conic.is_none() {
            let mut cones = vec![SupportedConeT::ZeroConeT(self.n_eq), SupportedConeT::NonnegativeConeT(self.n_ineq)];
            if self.trust == Trust::Ball {
                cones.push(SupportedConeT::SecondOrderConeT(self.layout.t.saturating_sub(1) + 1));
            }
            if self.risk_rows > 0 {
                cones.push(SupportedConeT::SecondOrderConeT(1 + self.risk_rows));
            }
            // Iterative refinement off for the QP (measured: same iterations and values, about
            // half the time); on with a second-order cone (without it Clarabel stalls).
            let refine = self.trust == Trust::Ball || self.risk_rows > 0;
            self.conic = Some(Conic::new(cones, clarabel_settings(self.tol, self.ipm_max_iter, time_limit_s, refine)));
        }
        let conic = self.conic.as_mut().expect("set above");
        let res = conic.solve(&self.asm, time_limit_s);
        let nd = self.layout.t.saturating_sub(1);
        let ok = res.usable() && conic.x.len() == self.ncols && conic.x.iter().all(|v| v.is_finite());
        let (value, d) = if ok {
            let lin: f64 = self.asm.q.iter().zip(&conic.x).map(|(a, b)| a * b).sum();
            // With a risk cone this is the value minus kappa standard deviations; with
            // operating costs, their quadratic part is subtracted too (not the proximal term).
            let value = if self.p_cost.is_empty() {
                self.asm.constant - lin
            } else {
                self.asm.constant - lin - self.p_cost.iter().zip(&conic.x).map(|(a, b)| 0.5 * a * b * b).sum::<f64>()
            };
            (value, conic.x[..nd].to_vec())
        } else {
            (f64::NAN, vec![0.0; nd])
        };
        let objective = self.asm.constant - res.obj;
        SubResult { conic: res, value, d, objective }
    }

    /// The full solution vector of the last solve.
    pub fn solution(&self) -> &[f64] {
        self.conic.as_ref().map_or(&[], |c| &c.x)
    }

    /// The point of the nominal trajectory (`d = 0`, true proportional picks) in this
    /// form's variables, for tests: it satisfies the equalities and its linear value is
    /// the true `J`.
    pub fn nominal_point(&self, p: &Problem, nom: &Nominal) -> Vec<f64> {
        let lay = &self.layout;
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let mut z = vec![0.0; self.ncols];
        let mut ws = p.workspace();
        ws.x.copy_from_slice(&p.instance.start.x);
        for l in 0..t {
            // pre-pick state: transport+infeed with zero capacity is what the true step sees
            let mut xt = vec![0.0; n * m];
            let (s, f) = nom.seg[l];
            for i in 0..n {
                for j in 0..m {
                    let mut v = boundary(p.instance.model.belt.infeed_mode, p.inflow()[l * n + i], nom.r[l], s, f, j).0;
                    for src in [j as isize - s as isize, j as isize - s as isize - 1] {
                        if src >= 0 {
                            v += weight(j, src, s, f) * nom.xb(l, i, src as usize, m, n);
                        }
                    }
                    xt[i * m + j] = v;
                }
            }
            for &i in &lay.tracked {
                for j in 0..m {
                    let c = self.xt(l, i, j);
                    if c != NONE {
                        z[c] = xt[i * m + j];
                    }
                }
            }
            // proportional picks, stations in order
            for (k, st) in lay.stations.iter().enumerate() {
                let load: f64 = (st.1..st.2).map(|j| xt[st.0 * m + j]).sum();
                let frac = if load > st.3 { st.3 / load } else { 1.0 };
                for j in st.1..st.2 {
                    let pk = xt[st.0 * m + j] * frac;
                    if self.station_picks {
                        z[self.pick(l, k, j)] += pk;
                    } else {
                        z[self.pick(l, k, j)] = pk;
                    }
                    xt[st.0 * m + j] -= pk;
                }
            }
        }
        z
    }

    /// Residual of the equalities and value `c'z + const` at `z` (for tests).
    pub fn check_point(&self, z: &[f64]) -> (f64, f64) {
        let a = self.asm.a_matrix();
        let mut az = vec![0.0; self.asm.m];
        for c in 0..a.n {
            for k in a.colptr[c]..a.colptr[c + 1] {
                az[a.rowval[k]] += a.nzval[k] * z[c];
            }
        }
        let res = (0..self.n_eq).map(|r| (az[r] - self.asm.b[r]).abs()).fold(0.0, f64::max);
        let lin: f64 = self.asm.q.iter().zip(z).map(|(a, b)| a * b).sum();
        (res, self.asm.constant - lin)
    }
}
