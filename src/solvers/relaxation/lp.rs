//! The relaxation's linear program with a pattern fixed per problem at its first solve
//! (the rows that solve's box leaves implied are left out, `Pattern`), so a
//! branch-and-bound node only rewrites values ([`Assembly`]) and Clarabel reuses its
//! symbolic factorisation ([`Ipm`]).
//!
//! Columns, for steps `l = 1..T-1` (step 0 is exact): `r_l`; weights `w_{l,s}` of the
//! integer shifts `s = floor(r_min)..ceil(r_max)`; `x_l[k][j]` (`l = 1..T`, tracked
//! materials `k`); `xt_l[k][j]` (`l = 0..T-1`); `z_{l,s,k,j} ~ w_{l,s} x_l[k][j]`; picks
//! `pi_{l,st,j}`; metered shares `a_{l,j}`. The rows are written out in
//! `formulations/CONVEX.md`.

#![allow(clippy::needless_range_loop)] // index-heavy assembly reads clearer with indices

use clarabel::solver::SolverStatus;

use super::intervals::{share_bounds, weight_bounds, StateBounds};
use super::ipm::Ipm;
use crate::model::InfeedMode;
use crate::mpc::{OperatingCosts, Problem};
use crate::solvers::scp::lin::Layout;
use crate::solvers::scp::sparse::{clarabel_settings, Assembly};

/// Where a row's entries go: counted on the first pass (with the rows and entries of each
/// family of constraints), written afterwards.
pub(crate) struct Sink<'a> {
    asm: Option<&'a mut Assembly>,
    /// The next row.
    pub(crate) row: usize,
    /// Rows and entries per family (counting pass only), and the current family.
    families: Vec<RowFamily>,
    cur: usize,
}

impl<'a> Sink<'a> {
    /// A sink that counts rows and entries (the first pass).
    pub(crate) fn counting() -> Self {
        Sink { asm: None, row: 0, families: Vec::new(), cur: 0 }
    }

    /// A sink that writes into `asm` (after [`Assembly::begin`]).
    pub(crate) fn filling(asm: &'a mut Assembly) -> Self {
        Sink { asm: Some(asm), row: 0, families: Vec::new(), cur: 0 }
    }

    /// The families counted so far.
    pub(crate) fn into_families(self) -> Vec<RowFamily> {
        self.families
    }

    /// Adds `v` at column `col` of the current row.
    #[inline]
    pub(crate) fn e(&mut self, col: usize, v: f64) {
        if let Some(a) = self.asm.as_deref_mut() {
            a.a(self.row, col, v);
        } else if let Some(f) = self.families.get_mut(self.cur) {
            f.entries += 1;
        }
    }

    /// Ends the current row with right-hand side `b`.
    #[inline]
    pub(crate) fn end(&mut self, b: f64) {
        if let Some(a) = self.asm.as_deref_mut() {
            a.b[self.row] = b;
        } else if let Some(f) = self.families.get_mut(self.cur) {
            f.rows += 1;
        }
        self.row += 1;
    }

    /// The rows that follow belong to family `name` (counting pass only).
    pub(crate) fn family(&mut self, name: &'static str) {
        if self.asm.is_none() {
            self.cur = match self.families.iter().position(|f| f.name == name) {
                Some(k) => k,
                None => {
                    self.families.push(RowFamily { name, rows: 0, entries: 0 });
                    self.families.len() - 1
                }
            };
        }
    }
}

/// Rows and structural entries of one family of the LP's constraints (as written in
/// `formulations/CONVEX.md`), from the counting pass of the first solve.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RowFamily {
    /// What the rows say.
    pub name: &'static str,
    /// Number of rows.
    pub rows: usize,
    /// Structural entries (before duplicates are merged).
    pub entries: usize,
}

/// Column offsets of one belt's block of the LP (absolute: the block starts at `base`).
#[derive(Clone, Debug)]
pub(crate) struct Cols {
    base: usize,
    nd: usize,
    s_lo: usize,
    s_hi: usize,
    ntr: usize,
    m: usize,
    w0: usize,
    x0: usize,
    xt0: usize,
    z0: usize,
    p0: usize,
    per_pick: usize,
    pick_off: Vec<usize>,
    a0: usize,
    na: usize,
    mm0: usize,
    n_st: usize,
    /// Energy epigraph columns `E_l`, `l = 1..T-1` (costs with a quadratic term).
    e0: Option<usize>,
    /// Wear epigraph columns `W_l`, `l = 1..T-1` (costs with wear).
    wr0: Option<usize>,
    /// One past the block's last column.
    pub(crate) ncols: usize,
}

impl Cols {
    /// Column of the speed `r_l`, `l = 1..T-1`.
    #[inline]
    pub(crate) fn r(&self, l: usize) -> usize {
        self.base + l - 1
    }
    #[inline]
    fn w(&self, l: usize, s: usize) -> usize {
        self.w0 + (l - 1) * self.ns() + (s - self.s_lo)
    }
    /// Number of integer shifts.
    #[inline]
    pub(crate) fn ns(&self) -> usize {
        self.s_hi - self.s_lo + 1
    }
    #[inline]
    fn x(&self, l: usize, k: usize, j: usize) -> usize {
        self.x0 + ((l - 1) * self.ntr + k) * self.m + j
    }
    #[inline]
    fn xt(&self, l: usize, k: usize, j: usize) -> usize {
        self.xt0 + (l * self.ntr + k) * self.m + j
    }
    /// Column of the product `z_{l,s,k,j}`.
    #[inline]
    pub(crate) fn z(&self, l: usize, s: usize, k: usize, j: usize) -> usize {
        self.z0 + (((l - 1) * self.ns() + (s - self.s_lo)) * self.ntr + k) * self.m + j
    }
    /// Column of the pick `pi_{l,st,j}` (`first` the station's first volume).
    #[inline]
    pub(crate) fn p(&self, l: usize, st: usize, first: usize, j: usize) -> usize {
        self.p0 + l * self.per_pick + self.pick_off[st] + (j - first)
    }
    /// Column of the metered share `a_{l,j}`.
    #[inline]
    pub(crate) fn a(&self, l: usize, j: usize) -> usize {
        self.a0 + (l - 1) * self.na + j
    }
    #[inline]
    fn mm(&self, l: usize, st: usize) -> usize {
        self.mm0 + l * self.n_st + st
    }
    /// Smallest and largest integer shift.
    pub(crate) fn shifts(&self) -> (usize, usize) {
        (self.s_lo, self.s_hi)
    }
    /// Number of metered shares per step.
    pub(crate) fn n_shares(&self) -> usize {
        self.na
    }
}

/// The columns of the relaxation of `p` with layout `lay`, starting at column `base`.
pub(crate) fn cols_of(p: &Problem, lay: &Layout, base: usize) -> Cols {
    let belt = &p.instance.model.belt;
    let (m, t) = (lay.m, lay.t);
    let nd = t.saturating_sub(1);
    let s_lo = belt.r_min.floor() as usize;
    let s_hi = (belt.r_max.ceil() as usize).min(m);
    let ns = s_hi - s_lo + 1;
    let ntr = lay.tracked.len();
    let w0 = base + nd;
    let x0 = w0 + nd * ns;
    let xt0 = x0 + t * ntr * m;
    let z0 = xt0 + t * ntr * m;
    let per_pick: usize = lay.stations.iter().map(|s| s.2 - s.1).sum();
    let pick_off = lay
        .stations
        .iter()
        .scan(0, |acc, s| {
            let o = *acc;
            *acc += s.2 - s.1;
            Some(o)
        })
        .collect();
    let p0 = z0 + nd * ns * ntr * m;
    let na = if belt.infeed_mode == InfeedMode::Metered { (belt.r_max.ceil() as usize).clamp(1, m) } else { 0 };
    let a0 = p0 + t * per_pick;
    let mm0 = a0 + nd * na;
    let n_st = lay.stations.len();
    let mut ncols = mm0 + t * n_st;
    let (mut e0, mut wr0) = (None, None);
    if let Some(costs) = p.costs() {
        if costs.energy[2] > 0.0 {
            e0 = Some(ncols);
            ncols += nd;
        }
        if costs.wear > 0.0 {
            wr0 = Some(ncols);
            ncols += nd;
        }
    }
    Cols { base, nd, s_lo, s_hi, ntr, m, w0, x0, xt0, z0, p0, per_pick, pick_off, a0, na, mm0, n_st, e0, wr0, ncols }
}

/// What the objective pays for one belt's streams: per station the price of a unit it
/// picks, per material the cost of a unit of its discharge (used for targeted materials),
/// and whether the tipping fee on its infeed is counted ($ per unit).
#[derive(Clone, Debug)]
pub(crate) struct Pricing {
    /// Per station ($/unit picked).
    pub(crate) station: Vec<f64>,
    /// Per material ($/unit discharged).
    pub(crate) loss: Vec<f64>,
    /// Whether the block's objective counts the tipping fee on the infeed.
    pub(crate) tipping: bool,
}

impl Pricing {
    /// A single belt's: station prices, opportunity costs, tipping fee.
    pub(crate) fn single(p: &Problem) -> Self {
        let model = &p.instance.model;
        let econ = &model.economics;
        Pricing {
            station: model.belt.stations.iter().map(|s| econ.price[s.material]).collect(),
            loss: econ.opportunity_cost.clone(),
            tipping: true,
        }
    }
}

/// The optimum of one relaxation LP.
#[derive(Clone, Debug)]
pub struct LpSolution {
    /// Upper bound on `J` over the plans of the bounds' box ($), with the margin.
    pub bound: f64,
    /// The LP's speeds `r_0..r_{T-1}` (volumes per step).
    pub r: Vec<f64>,
    /// Clarabel's status.
    pub status: SolverStatus,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Time inside Clarabel (s).
    pub seconds: f64,
    /// Of which Clarabel's setup of a new pattern (s; 0 on an in-place update).
    pub setup_seconds: f64,
    /// Time assembling the LP's rows and the columns' box before Clarabel (s).
    pub assembly_seconds: f64,
}

/// The relaxation LP of one problem, kept across the nodes of a branch-and-bound.
pub struct RelaxationLp {
    lay: Layout,
    cols: Cols,
    pricing: Pricing,
    asm: Assembly,
    pattern: Pattern,
    conic: Option<Ipm>,
    /// Box of every column over the node (the safe bound's `L`, `U`).
    col_lo: Vec<f64>,
    col_hi: Vec<f64>,
    tol: f64,
    margin: f64,
    /// Rows of the zero cone (equalities).
    n_eq: usize,
    /// Rows in all.
    n_rows: usize,
    /// Rows and entries per family of constraints.
    families: Vec<RowFamily>,
    /// Clarabel's iteration limit.
    max_iter: u32,
    /// The bound-tightening LP (the same rows plus an incumbent cutoff), built on first use.
    obbt: Option<ObbtLp>,
    /// HiGHS's model of the same LP (feature `highs`).
    #[cfg(feature = "highs")]
    highs: Option<super::highs_lp::HighsLp>,
}

/// The LP of [`RelaxationLp::obbt`]: the relaxation's rows and one more, `J >= incumbent`,
/// with its own Clarabel solver (the objective changes, the pattern does not).
struct ObbtLp {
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
    /// The LP's layout for `p`, with Clarabel's tolerance `tol` and the bound's relative
    /// safety `margin`.
    pub fn new(p: &Problem, tol: f64, margin: f64) -> Self {
        let lay = Layout::new(p);
        let cols = cols_of(p, &lay, 0);
        RelaxationLp {
            lay,
            cols,
            pricing: Pricing::single(p),
            asm: Assembly::new(),
            pattern: Pattern::default(),
            conic: None,
            col_lo: Vec::new(),
            col_hi: Vec::new(),
            tol,
            margin,
            n_eq: 0,
            n_rows: 0,
            families: Vec::new(),
            max_iter: 200,
            obbt: None,
            #[cfg(feature = "highs")]
            highs: None,
        }
    }

    /// Caps Clarabel's interior-point iterations per solve (default 200; set before the
    /// first solve). The bound of a solve stopped early is valid, only looser.
    pub fn with_max_iterations(mut self, max_iter: u32) -> Self {
        self.max_iter = max_iter.max(1);
        self
    }

    /// Size of the LP: variables, rows, nonzeros (after the first solve).
    pub fn size(&self) -> (usize, usize, usize) {
        (self.cols.ncols, self.n_rows, self.asm.nnz())
    }

    /// Rows and entries of each family of constraints (after the first solve; empty
    /// before).
    pub fn families(&self) -> &[RowFamily] {
        &self.families
    }

    /// Columns of each family of variables: speeds, weights, states `x`, carried states
    /// `xt`, products `z`, picks, metered shares, station loads `M`.
    pub fn column_families(&self) -> [(&'static str, usize); 8] {
        let c = &self.cols;
        [
            ("speeds r", c.nd),
            ("weights w", c.x0 - c.w0),
            ("states x", c.xt0 - c.x0),
            ("carried states xt", c.z0 - c.xt0),
            ("products z", c.p0 - c.z0),
            ("picks pi", c.a0 - c.p0),
            ("metered shares a", c.mm0 - c.a0),
            ("station loads M", c.ncols - c.mm0),
        ]
    }

    /// The constraint matrix `A` of `Ax + s = b` as last assembled (equalities first;
    /// empty before a solve).
    pub fn a_matrix(&self) -> clarabel::algebra::CscMatrix<f64> {
        self.asm.a_matrix()
    }

    /// [`super::ipm::KktFill`] of the LP as last assembled under Clarabel's ordering
    /// (`None` before a solve).
    pub fn kkt_fill(&self) -> Option<super::ipm::KktFill> {
        if self.n_rows == 0 {
            return None;
        }
        super::ipm::kkt_fill(&self.asm.a_matrix(), super::ipm::CLARABEL_AMD_DENSE_SCALE, None)
    }

    /// Solves the LP over the plans whose speeds and states lie in `sb`: the bound is
    /// the weak-duality bound of Clarabel's last dual point ([`super::ipm`]), so it is
    /// valid even when Clarabel stops early (time, iterations, an empty box); `None` only
    /// when Clarabel returns no finite point.
    pub fn solve(&mut self, p: &Problem, sb: &StateBounds, time_limit_s: f64) -> Option<LpSolution> {
        let t0 = std::time::Instant::now();
        self.assemble(p, sb);
        let (tol, n_rows, max_iter, n_eq) = (self.tol, self.n_rows, self.max_iter, self.n_eq);
        let assembly_seconds = t0.elapsed().as_secs_f64();
        let conic = self.conic.get_or_insert_with(|| {
            // Iterative refinement off: the safe bound does not need accurate KKT solves.
            let st = clarabel_settings(tol, max_iter, time_limit_s, false);
            Ipm::new(n_eq, n_rows, st)
        });
        let res = conic.solve(&self.asm, &self.col_lo, &self.col_hi, time_limit_s);
        let safe = res.safe_min?;
        let raw = self.asm.constant - safe;
        let mut bound = raw + self.margin * (1.0 + raw.abs());
        if res.status == SolverStatus::Solved && res.obj_dual.is_finite() {
            // Converged to `tol`: the dual objective with a margin of ten tolerances, when
            // that is the tighter (the box term of the safe bound charges every column's
            // width times its residual reduced cost, which at a converged point can exceed
            // the tolerance on columns of large coefficients).
            let dual = self.asm.constant - res.obj_dual;
            bound = bound.min(dual + self.margin.max(10.0 * self.tol) * (1.0 + dual.abs()));
        }
        let t = self.lay.t;
        let mut r = vec![p.instance.start.r; t];
        for l in 1..t {
            r[l] = conic.x[self.cols.r(l)].clamp(sb.r[l].0, sb.r[l].1);
        }
        Some(LpSolution {
            bound,
            r,
            status: res.status,
            iterations: res.iterations,
            seconds: res.seconds,
            setup_seconds: res.setup_seconds,
            assembly_seconds,
        })
    }

    /// Optimization-based bound tightening of the speeds of `steps` for the plans worth
    /// at least `incumbent` ($) whose speeds lie in `sb`'s box: for each step two LPs over
    /// the relaxation's rows plus the cutoff `J >= incumbent` (minimise, then maximise
    /// `r_l`), each bounded by the weak-duality bound of its dual point ([`super::ipm`]),
    /// so an early stop only tightens less. Every such plan's lifted trajectory satisfies
    /// every row, so its `r_l` lies in the new interval. Shrinks `speeds` (to be
    /// [`super::SpeedBox::propagate`]d); `None` when an interval becomes empty (no plan of
    /// the box beats the incumbent). Uses the pattern of the first [`Self::solve`] (call
    /// it first); `time_limit_s` is shared by all the LPs.
    pub fn obbt(
        &mut self,
        p: &Problem,
        sb: &StateBounds,
        speeds: &mut super::SpeedBox,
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
    /// point ([`super::ipm`]) rounded outwards. Every such plan's lifted trajectory
    /// satisfies every row, so its load lies in the new interval. Cuts `intervals` (`T *
    /// stations`, units, indexed as [`StateBounds::load`]; to be passed to
    /// [`super::state_bounds_clamped`]); `None` when an interval becomes empty (no plan of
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

    /// Writes the LP over `sb` into the assembly (the pattern from the first call) and the
    /// columns' box.
    fn assemble(&mut self, p: &Problem, sb: &StateBounds) {
        if self.n_rows == 0 {
            self.pattern = Pattern::of(&self.cols, sb);
            let mut count = Sink::counting();
            self.n_eq = emit_rows(p, &self.lay, &self.cols, &self.pattern, sb, &mut count);
            self.n_rows = count.row;
            self.families = count.into_families();
        }
        self.asm.begin(self.n_rows, self.cols.ncols);
        let mut sink = Sink::filling(&mut self.asm);
        let n_eq = emit_rows(p, &self.lay, &self.cols, &self.pattern, sb, &mut sink);
        debug_assert_eq!(n_eq, self.n_eq);
        objective(p, &self.lay, &self.cols, &self.pricing, sb, &mut self.asm);
        self.asm.finish();
        column_box(p, &self.lay, &self.cols, sb, &mut self.col_lo, &mut self.col_hi);
    }

    /// [`Self::solve`] with HiGHS's dual simplex instead of Clarabel (feature `highs`):
    /// the same rows and objective, the columns bounded by the box of the safe bound, and
    /// the bound the weak-duality bound of HiGHS's dual point with the same box, so it is
    /// as safe as Clarabel's. Later calls change the values in place and start from the
    /// last basis (a warm start). The returned status is Clarabel's `Solved` when HiGHS
    /// reports optimal, else `MaxTime`.
    #[cfg(feature = "highs")]
    pub fn solve_highs(&mut self, p: &Problem, sb: &StateBounds, time_limit_s: f64) -> Option<LpSolution> {
        let t0 = std::time::Instant::now();
        self.assemble(p, sb);
        let assembly_seconds = t0.elapsed().as_secs_f64();
        let n_eq = self.n_eq;
        let hl = self.highs.get_or_insert_with(|| super::highs_lp::HighsLp::new(n_eq));
        let res = hl.solve(&self.asm, &self.col_lo, &self.col_hi, time_limit_s);
        let safe = res.safe_min?;
        let raw = self.asm.constant - safe;
        let bound = raw + self.margin * (1.0 + raw.abs());
        let t = self.lay.t;
        let mut r = vec![p.instance.start.r; t];
        for l in 1..t {
            r[l] = hl.x.get(self.cols.r(l)).copied().unwrap_or(r[l]).clamp(sb.r[l].0, sb.r[l].1);
        }
        let status = if res.optimal { SolverStatus::Solved } else { SolverStatus::MaxTime };
        Some(LpSolution {
            bound,
            r,
            status,
            iterations: res.iterations,
            seconds: res.seconds,
            setup_seconds: res.setup_seconds,
            assembly_seconds,
        })
    }

    /// Reduced-cost bound tightening of the speeds after a solve over `sb`'s box, for
    /// the plans worth more than `incumbent` ($): with `g = bound - incumbent` (`bound`
    /// the last solve's, margin included) and the reduced cost `d` of a column whose box
    /// is `[L, U]`, every such plan has `d (x - L) < g` (`d > 0`) or `d (x - U) > -g`
    /// ([`super::ipm`]; the other columns at their best ends). Applied to `r_l`, and to
    /// the weights `w_{l,s}` as the speeds where the hat weight can be that small or large.
    /// Shrinks `speeds` (to be [`super::SpeedBox::propagate`]d); returns the number of
    /// steps shrunk, `None` when no plan of the box beats the incumbent.
    pub fn tighten(&self, speeds: &mut super::SpeedBox, bound: f64, incumbent: f64) -> Option<usize> {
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

    /// How much more station `st` picks at step `l` in the last solution than the true
    /// rule would from the load the solution has it see: `sum_j pi_j - min(L, gamma)`
    /// (units; 0 before a solve; negative when it picks less). Where it is not 0 the
    /// proportional-picking envelopes are loose at the solution.
    pub fn pick_excess(&self, l: usize, st: usize) -> f64 {
        let Some(conic) = &self.conic else { return 0.0 };
        let x = &conic.x;
        let c = &self.cols;
        if l >= self.lay.t || st >= self.lay.stations.len() || x.len() != c.ncols {
            return 0.0;
        }
        let (mat, first, end, cap) = self.lay.stations[st];
        if !self.lay.tracked.contains(&mat) {
            return 0.0;
        }
        let mut terms = Vec::new();
        load_terms(&self.lay, c, l, st, &mut terms);
        let load: f64 = terms.iter().map(|&(k, a)| a * x[k]).sum();
        let picked: f64 = (first..end).map(|j| x[c.p(l, st, first, j)]).sum();
        picked - load.min(cap)
    }

    /// How far the last solution's products are from their true values at step `l`
    /// (`sum_{s,k,j} |z - w x|`) plus how far its weights are from the two-point
    /// weights of its speed (`sum_s |w_s - hat_s(r)|`, times the largest state bound):
    /// the branching score of the step (units).
    pub fn violation(&self, l: usize, sb: &StateBounds) -> f64 {
        let Some(conic) = &self.conic else { return 0.0 };
        let x = &conic.x;
        let c = &self.cols;
        if l == 0 || l >= self.lay.t || x.len() != c.ncols {
            return 0.0;
        }
        let r = x[c.r(l)];
        let mut weight_gap = 0.0;
        for s in c.s_lo..=c.s_hi {
            let hat = (1.0 - (r - s as f64).abs()).max(0.0);
            weight_gap += (x[c.w(l, s)] - hat).abs();
        }
        let nm = self.lay.n * self.lay.m;
        let scale = sb.hi[l * nm..(l + 1) * nm].iter().fold(0.0f64, |a, v| a.max(*v));
        let mut prod_gap = 0.0;
        for s in c.s_lo..=c.s_hi {
            let w = x[c.w(l, s)];
            for k in 0..c.ntr {
                for j in 0..c.m {
                    prod_gap += (x[c.z(l, s, k, j)] - w * x[c.x(l, k, j)]).abs();
                }
            }
        }
        prod_gap + weight_gap * scale
    }
}

/// The objective of one belt's block into `asm` (`q = -value coefficients`, the constant of
/// the exact first step), priced by `pricing`, with the operating costs of `p` over the
/// speeds of `sb`.
pub(crate) fn objective(p: &Problem, lay: &Layout, c: &Cols, pricing: &Pricing, sb: &StateBounds, asm: &mut Assembly) {
    {
        let model = &p.instance.model;
        let econ = &model.economics;
        let metered = model.belt.infeed_mode == InfeedMode::Metered;
        let (n, m, t) = (lay.n, lay.m, lay.t);
        let r0 = p.instance.start.r;
        let (s0, f0) = (r0.floor() as usize, r0 - r0.floor());
        for l in 0..t {
            for (st, s) in lay.stations.iter().enumerate() {
                for j in s.1..s.2 {
                    asm.q[c.p(l, st, s.1, j)] -= pricing.station[st];
                }
            }
            let phi: f64 = p.inflow()[l * n..(l + 1) * n].iter().sum();
            if !pricing.tipping {
                continue;
            }
            if metered {
                // A metered feeder delivers `q` whatever the speed.
                asm.constant += econ.tipping_fee * phi;
            } else if l == 0 {
                asm.constant += econ.tipping_fee * phi * r0;
            } else {
                asm.q[c.r(l)] -= econ.tipping_fee * phi;
            }
        }
        for (k, &i) in lay.tracked.iter().enumerate() {
            if lay.targeted[i] {
                let o = pricing.loss[i];
                // Step 0's discharge is exact.
                let x0 = &p.instance.start.x[i * m..(i + 1) * m];
                let out: f64 = (0..m)
                    .map(|j| x0[j] * ((1.0 - f0) * f64::from(u8::from(j + s0 >= m)) + f0 * f64::from(u8::from(j + s0 + 1 >= m))))
                    .sum();
                asm.constant -= o * out;
                for l in 1..t {
                    for s in c.s_lo..=c.s_hi {
                        for j in m.saturating_sub(s)..m {
                            asm.q[c.z(l, s, k, j)] += o;
                        }
                    }
                }
            }
            if let Some(w) = &p.instance.terminal {
                for j in 0..m {
                    asm.q[c.x(t, k, j)] -= w[i * m + j];
                }
            }
        }
    }
    if let Some(costs) = p.costs() {
        cost_objective(costs, p.instance.start.r, c, sb, asm);
    }
}

/// Tangent cuts per step of each convex cost (energy, wear) in the LP.
const COST_CUTS: usize = 7;

/// The `COST_CUTS` points spread over `[a, b]` (all `a` when `b <= a`).
#[inline]
fn cut_point(a: f64, b: f64, q: usize) -> f64 {
    if b > a {
        a + (b - a) * q as f64 / (COST_CUTS - 1) as f64
    } else {
        a
    }
}

/// Range of the speed change `r_l - r_{l-1}` over the box: within the rate limits and the
/// two steps' intervals.
fn change_range(u_min: f64, u_max: f64, sb: &StateBounds, l: usize) -> (f64, f64) {
    let (a, b) = sb.r[l];
    let (pa, pb) = sb.r[l - 1];
    let (lo, hi) = ((a - pb).max(u_min), (b - pa).min(u_max));
    if lo <= hi {
        (lo, hi)
    } else {
        (u_min, u_max)
    }
}

/// The operating costs' part of the objective: the energy of step 0 (at the known `r0`) as
/// a constant; of steps `1..T-1` as its epigraph column `E_l` (a quadratic term), as the
/// linear cost itself (none) or as its secant over the step's speeds (a concave one,
/// which lies below it there); the wear of each change as its epigraph column `W_l`.
fn cost_objective(costs: &OperatingCosts, r0: f64, c: &Cols, sb: &StateBounds, asm: &mut Assembly) {
    let [e0, e1, e2] = costs.energy;
    asm.constant -= costs.energy(r0).0;
    for l in 1..=c.nd {
        if let Some(ec) = c.e0 {
            asm.q[ec + l - 1] += 1.0;
        } else if e2 == 0.0 {
            asm.q[c.r(l)] += e1;
            asm.constant -= e0;
        } else {
            let (a, b) = sb.r[l];
            let slope = if b - a > 1e-12 { (costs.energy(b).0 - costs.energy(a).0) / (b - a) } else { 0.0 };
            asm.q[c.r(l)] += slope;
            asm.constant -= costs.energy(a).0 - slope * a;
        }
        if let Some(wc) = c.wr0 {
            asm.q[wc + l - 1] += 1.0;
        }
    }
}

/// The tangent cuts of the convex costs (after every other row): `E_l >= e(r_p) + e'(r_p)
/// (r_l - r_p)` at `COST_CUTS` points of the step's speed interval, and `W_l >= w (2 d_p
/// d - d_p^2)` with `d = r_l - r_{l-1}` at as many points of its range; each intercept
/// lowered by `1e-12 (1 + |value|)` for rounding. The true costs satisfy them (a convex
/// function lies above its tangents).
fn cost_rows(p: &Problem, c: &Cols, sb: &StateBounds, sink: &mut Sink) {
    let Some(costs) = p.costs() else { return };
    let belt = &p.instance.model.belt;
    let r0 = p.instance.start.r;
    if let Some(ec) = c.e0 {
        sink.family("energy tangent cuts (E >= e(r_p) + e'(r_p)(r - r_p))");
        for l in 1..=c.nd {
            let (a, b) = sb.r[l];
            for q in 0..COST_CUTS {
                let rp = cut_point(a, b, q);
                let (e, de) = costs.energy(rp);
                // de r - E <= de rp - e
                sink.e(c.r(l), de);
                sink.e(ec + l - 1, -1.0);
                sink.end(de * rp - e + 1e-12 * (1.0 + e.abs()));
            }
        }
    }
    if let Some(wc) = c.wr0 {
        sink.family("wear tangent cuts (W >= w (2 d_p d - d_p^2))");
        let w = costs.wear;
        for l in 1..=c.nd {
            let (a, b) = change_range(belt.u_min, belt.u_max, sb, l);
            for q in 0..COST_CUTS {
                let dp = cut_point(a, b, q);
                // 2 w dp (r_l - r_{l-1}) - W <= w dp^2
                let g = 2.0 * w * dp;
                let mut rhs = w * dp * dp + 1e-12 * (1.0 + w * dp * dp);
                sink.e(c.r(l), g);
                if l == 1 {
                    rhs += g * r0;
                } else {
                    sink.e(c.r(l - 1), -g);
                }
                sink.e(wc + l - 1, -1.0);
                sink.end(rhs);
            }
        }
    }
}

/// The box of the cost columns over the true costs: `E_l` between the least and largest
/// energy over the step's speeds, `W_l` over its change's range.
fn cost_box(p: &Problem, c: &Cols, sb: &StateBounds, lo: &mut [f64], hi: &mut [f64]) {
    let Some(costs) = p.costs() else { return };
    let belt = &p.instance.model.belt;
    if let Some(ec) = c.e0 {
        let [_, e1, e2] = costs.energy;
        for l in 1..=c.nd {
            let (a, b) = sb.r[l];
            let mut pts = [a, b, a];
            if e2 != 0.0 {
                pts[2] = (-e1 / (2.0 * e2)).clamp(a, b);
            }
            let vals = pts.map(|r| costs.energy(r).0);
            let (vl, vh) = widen(vals.iter().fold(f64::INFINITY, |x, v| x.min(*v)), vals.iter().fold(f64::NEG_INFINITY, |x, v| x.max(*v)));
            lo[ec + l - 1] = vl;
            hi[ec + l - 1] = vh;
        }
    }
    if let Some(wc) = c.wr0 {
        for l in 1..=c.nd {
            let (a, b) = change_range(belt.u_min, belt.u_max, sb, l);
            let least = if a <= 0.0 && b >= 0.0 { 0.0 } else { a.abs().min(b.abs()) };
            let most = a.abs().max(b.abs());
            let (vl, vh) = widen(costs.wear * least * least, costs.wear * most * most);
            lo[wc + l - 1] = vl;
            hi[wc + l - 1] = vh;
        }
    }
}

/// Relative widening of every interval bound before it enters the LP, so that a box
/// shrunk to a point (where the bounds pin the true trajectory) keeps a strict interior
/// despite rounding (dimensionless).
const WIDEN: f64 = 1e-9;

/// [`weight_bounds`] widened inside `[0, 1]`.
#[inline]
fn widen_weights((lo, hi): (f64, f64)) -> (f64, f64) {
    ((lo - WIDEN).max(0.0), (hi + WIDEN).min(1.0))
}

/// `[lo, hi]` widened by [`WIDEN`].
#[inline]
pub(crate) fn widen(lo: f64, hi: f64) -> (f64, f64) {
    (lo - WIDEN * (1.0 + lo.abs()), hi + WIDEN * (1.0 + hi.abs()))
}

/// Which rows the LP's pattern holds, fixed at its first solve. Rows left out are implied
/// there (`formulations/CONVEX.md`, "Rows left out"); leaving a row out anywhere else only
/// loosens a node's bound, never invalidates it.
#[derive(Clone, Debug, Default)]
pub(crate) struct Pattern {
    /// Per step `l = 1..T-1` and shift: whether the two McCormick rows of `z = w x` that
    /// use `w`'s upper bound are emitted (left out when that bound is 1 or 0).
    upper: Vec<bool>,
    /// Whether the bounds of the states `x_l`, `l < T`, are emitted (implied by the
    /// McCormick rows and `sum_s z = x` when the weights' lower bounds sum below 1).
    state_rows: bool,
}

impl Pattern {
    /// The pattern of the box `sb`.
    pub(crate) fn of(c: &Cols, sb: &StateBounds) -> Self {
        let mut upper = Vec::with_capacity(c.nd * c.ns());
        for l in 1..=c.nd {
            let (rl, rh) = sb.r[l];
            for s in c.s_lo..=c.s_hi {
                let (_, wh) = widen_weights(weight_bounds(s, rl, rh));
                upper.push(wh > 0.0 && wh < 1.0);
            }
        }
        Pattern { upper, state_rows: true }
    }
}

/// Every row of the LP into `sink`, equalities first; returns the number of equalities.
fn emit_rows(p: &Problem, lay: &Layout, c: &Cols, pat: &Pattern, sb: &StateBounds, sink: &mut Sink) -> usize {
    emit_eq(p, lay, c, sink, &|_, _, _| None);
    let n_eq = sink.row;
    emit_ineq(p, lay, c, pat, sb, sink);
    n_eq
}

/// The equality rows of one belt's block into `sink`. `inflow(l, k, j)` is the column, if
/// any, of a further infeed of tracked material `k` into volume `j` at step `l >= 1` that
/// the transport row adds (a network's inflow from other belts).
pub(crate) fn emit_eq(p: &Problem, lay: &Layout, c: &Cols, sink: &mut Sink, inflow: &dyn Fn(usize, usize, usize) -> Option<usize>) {
    let model = &p.instance.model;
    let belt = &model.belt;
    let metered = belt.infeed_mode == InfeedMode::Metered;
    let (n, m, t) = (lay.n, lay.m, lay.t);
    let (s_lo, s_hi, na) = (c.s_lo, c.s_hi, c.na);
    let r0 = p.instance.start.r;
    let (s0, f0) = (r0.floor() as usize, r0 - r0.floor());
    // --- equalities ---
    sink.family("speed as a convex combination (sum w = 1, sum s w = r, sum a = 1)");
    for l in 1..t {
        if na > 0 {
            for j in 0..na {
                sink.e(c.a(l, j), 1.0);
            }
            sink.end(1.0);
        }
        for s in s_lo..=s_hi {
            sink.e(c.w(l, s), 1.0);
        }
        sink.end(1.0);
        for s in s_lo..=s_hi {
            sink.e(c.w(l, s), s as f64);
        }
        sink.e(c.r(l), -1.0);
        sink.end(0.0);
    }
    for (k, &i) in lay.tracked.iter().enumerate() {
        let q0 = p.inflow()[i];
        // Upstream density of the known first step (DESIGN.md section 2).
        let up0 = belt.infeed_mode.feed(r0, q0).0;
        for j in 0..m {
            let src = |d: usize| if j >= d { p.instance.start.x[i * m + j - d] } else { up0 };
            let mut v = (1.0 - f0) * src(s0) + if f0 > 0.0 { f0 * src(s0 + 1) } else { 0.0 };
            if metered && r0 == 0.0 && j == 0 {
                v += q0;
            }
            sink.family("exact first step (xt_0)");
            sink.e(c.xt(0, k, j), 1.0);
            sink.end(v);
        }
        for l in 1..t {
            let q = p.inflow()[l * n + i];
            for j in 0..m {
                sink.family("sum_s z = x");
                for s in s_lo..=s_hi {
                    sink.e(c.z(l, s, k, j), 1.0);
                }
                sink.e(c.x(l, k, j), -1.0);
                sink.end(0.0);
                sink.family("transport (xt from z and the infeed)");
                sink.e(c.xt(l, k, j), 1.0);
                for s in s_lo..=s_hi {
                    if j >= s {
                        sink.e(c.z(l, s, k, j - s), -1.0);
                    } else if !metered {
                        sink.e(c.w(l, s), -q);
                    }
                }
                if j < na {
                    sink.e(c.a(l, j), -q);
                }
                if let Some(y) = inflow(l, k, j) {
                    sink.e(y, -1.0);
                }
                sink.end(0.0);
            }
        }
        sink.family("mass balance (x_{l+1} = xt - picks)");
        for l in 0..t {
            for j in 0..m {
                sink.e(c.x(l + 1, k, j), 1.0);
                sink.e(c.xt(l, k, j), -1.0);
                for st in lay.covering(i, j) {
                    sink.e(c.p(l, st, lay.stations[st].1, j), 1.0);
                }
                sink.end(0.0);
            }
        }
    }
}

/// The inequality rows of one belt's block into `sink` (after every block's equalities),
/// the operating costs' cuts last.
pub(crate) fn emit_ineq(p: &Problem, lay: &Layout, c: &Cols, pat: &Pattern, sb: &StateBounds, sink: &mut Sink) {
    let belt = &p.instance.model.belt;
    let (n, m, t) = (lay.n, lay.m, lay.t);
    let nm = n * m;
    let (s_lo, s_hi, na) = (c.s_lo, c.s_hi, c.na);
    let r0 = p.instance.start.r;
    // --- inequalities (`A x <= b`) ---
    for l in 1..t {
        let (rl, rh) = sb.r[l];
        sink.family("weight and speed bounds");
        for s in s_lo..=s_hi {
            let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
            sink.e(c.w(l, s), -1.0);
            sink.end(-wl);
            sink.e(c.w(l, s), 1.0);
            sink.end(wh);
        }
        sink.e(c.r(l), 1.0);
        sink.end(rh);
        sink.e(c.r(l), -1.0);
        sink.end(-rl);
        sink.family("metered shares (bounds, McCormick of a r)");
        for j in 0..na {
            // v = a r = sum_{s > j} w_s, a in [a_lo, a_hi], r in [rl, rh].
            let (alo, ahi) = share_bounds(j, rl, rh);
            let (a, r) = (c.a(l, j), c.r(l));
            sink.e(a, 1.0);
            sink.end(ahi);
            sink.e(a, -1.0);
            sink.end(-alo);
            let v = |sink: &mut Sink, sign: f64| {
                for s in s_lo.max(j + 1)..=s_hi {
                    sink.e(c.w(l, s), sign);
                }
            };
            // v >= alo r + rl a - alo rl,  v >= ahi r + rh a - ahi rh
            sink.e(r, alo);
            sink.e(a, rl);
            v(sink, -1.0);
            sink.end(alo * rl);
            sink.e(r, ahi);
            sink.e(a, rh);
            v(sink, -1.0);
            sink.end(ahi * rh);
            // v <= ahi r + rl a - ahi rl,  v <= alo r + rh a - alo rh
            sink.e(r, -ahi);
            sink.e(a, -rl);
            v(sink, 1.0);
            sink.end(-ahi * rl);
            sink.e(r, -alo);
            sink.e(a, -rh);
            v(sink, 1.0);
            sink.end(-alo * rh);
        }
    }
    sink.family("rate limits");
    for l in 0..c.nd {
        // u_min <= r_{l+1} - r_l <= u_max
        let (mut b1, mut b2) = (belt.u_max, -belt.u_min);
        sink.e(c.r(l + 1), 1.0);
        if l == 0 {
            b1 += r0;
        } else {
            sink.e(c.r(l), -1.0);
        }
        sink.end(b1);
        sink.e(c.r(l + 1), -1.0);
        if l == 0 {
            b2 -= r0;
        } else {
            sink.e(c.r(l), 1.0);
        }
        sink.end(b2);
    }
    for (k, &i) in lay.tracked.iter().enumerate() {
        for l in 1..=t {
            let (rl, rh) = if l < t { sb.r[l] } else { (0.0, 0.0) };
            for j in 0..m {
                let (xl, xh) = widen(sb.lo[l * nm + i * m + j], sb.hi[l * nm + i * m + j]);
                let x = c.x(l, k, j);
                sink.family("state bounds (x in [lo, hi])");
                if l == t || pat.state_rows {
                    sink.e(x, 1.0);
                    sink.end(xh);
                    sink.e(x, -1.0);
                    sink.end(-xl);
                }
                if l < t {
                    for s in s_lo..=s_hi {
                        let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
                        let (z, w) = (c.z(l, s, k, j), c.w(l, s));
                        // McCormick on z = w x, w in [wl, wh], x in [xl, xh].
                        sink.family("McCormick of z = w x with w's lower bound");
                        sink.e(x, wl);
                        sink.e(w, xl);
                        sink.e(z, -1.0);
                        sink.end(wl * xl);
                        if pat.upper[(l - 1) * c.ns() + s - s_lo] {
                            sink.family("McCormick of z = w x with w's upper bound");
                            sink.e(x, wh);
                            sink.e(w, xh);
                            sink.e(z, -1.0);
                            sink.end(wh * xh);
                            sink.e(z, 1.0);
                            sink.e(x, -wh);
                            sink.e(w, -xl);
                            sink.end(-wh * xl);
                        }
                        sink.family("McCormick of z = w x with w's lower bound");
                        sink.e(z, 1.0);
                        sink.e(x, -wl);
                        sink.e(w, -xh);
                        sink.end(-wl * xh);
                    }
                }
            }
        }
    }
    let n_st = lay.stations.len();
    for l in 0..t {
        let mut off = l * c.per_pick;
        for (st, s) in lay.stations.iter().enumerate() {
            sink.family("pick bounds and station totals");
            for j in s.1..s.2 {
                let (plo, phi) = widen(sb.pick[off].0, sb.pick[off].1);
                off += 1;
                let col = c.p(l, st, s.1, j);
                sink.e(col, -1.0);
                sink.end(-plo);
                sink.e(col, 1.0);
                sink.end(phi);
            }
            let (tlo, thi) = widen(sb.pick_total[l * n_st + st].0, sb.pick_total[l * n_st + st].1);
            for j in s.1..s.2 {
                sink.e(c.p(l, st, s.1, j), 1.0);
            }
            sink.end(thi.min(s.3));
            for j in s.1..s.2 {
                sink.e(c.p(l, st, s.1, j), -1.0);
            }
            sink.end(-tlo);
        }
        sink.family("proportional picking (M, McCormick of pi M)");
        for (st, s) in lay.stations.iter().enumerate() {
            proportional_pick_rows(lay, c, sb, l, st, s, sink);
        }
        sink.family("picks within the carried content");
        for (k, &i) in lay.tracked.iter().enumerate() {
            if !lay.targeted[i] {
                continue;
            }
            let (a, b) = lay.window[i];
            for j in a..b {
                let mut any = false;
                for st in lay.covering(i, j) {
                    sink.e(c.p(l, st, lay.stations[st].1, j), 1.0);
                    any = true;
                }
                if any {
                    sink.e(c.xt(l, k, j), -1.0);
                    sink.end(0.0);
                }
            }
        }
    }
    cost_rows(p, c, sb, sink);
}

/// The proportional rule of station `st` at step `l` as McCormick envelopes. With `c_j`
/// what the station sees in volume `j` (the step's content minus the picks of the
/// stations listed before it), its load `L = sum_j c_j` and `M = max(L, gamma)`, the rule
/// picks `pi_j = c_j min(1, gamma / L)`, that is `pi_j M = gamma c_j` exactly. `M` is
/// relaxed to its convex hull over `L in [L_lo, L_hi]` (`M >= L`, `M >= gamma`, below the
/// secant), and the product `pi_j M` by its envelopes over `pi_j in [p_lo, p_hi]`,
/// `M in [M_lo, M_hi]`; the error of both shrinks with the square of the box.
fn proportional_pick_rows(lay: &Layout, c: &Cols, sb: &StateBounds, l: usize, st: usize, s: &(usize, usize, usize, f64), sink: &mut Sink) {
    let (mat, first, end, cap) = *s;
    let k = lay.tracked.iter().position(|&i| i == mat).expect("a targeted material is tracked");
    let mm = c.mm(l, st);
    // c_j as entries: xt_j minus the picks of the earlier stations of the same material
    // covering j (coefficient `f`).
    let seen = |sink: &mut Sink, j: usize, f: f64| {
        sink.e(c.xt(l, k, j), f);
        for (o, so) in lay.stations[..st].iter().enumerate() {
            if so.0 == mat && so.1 <= j && j < so.2 {
                sink.e(c.p(l, o, so.1, j), -f);
            }
        }
    };
    let (llo, lhi) = widen(sb.load[l * c.n_st + st].0, sb.load[l * c.n_st + st].1);
    let (llo, lhi) = (llo.max(0.0), lhi.max(0.0));
    let (mlo, mhi) = (llo.max(cap), lhi.max(cap));
    // M >= L
    for j in first..end {
        seen(sink, j, 1.0);
    }
    sink.e(mm, -1.0);
    sink.end(0.0);
    // M >= gamma
    sink.e(mm, -1.0);
    sink.end(-cap);
    // M <= M_lo + slope (L - L_lo)
    let slope = if lhi - llo > 1e-12 { (mhi - mlo) / (lhi - llo) } else { 0.0 };
    sink.e(mm, 1.0);
    for j in first..end {
        seen(sink, j, -slope);
    }
    sink.end(if slope > 0.0 { mlo - slope * llo } else { mhi });
    let off = l * c.per_pick + c.pick_off[st];
    for j in first..end {
        let (plo, phi) = widen(sb.pick[off + j - first].0, sb.pick[off + j - first].1);
        let p = c.p(l, st, first, j);
        // gamma c_j = pi_j M, pi in [plo, phi], M in [mlo, mhi]:
        // >= plo M + mlo pi - plo mlo,  >= phi M + mhi pi - phi mhi
        // <= phi M + mlo pi - phi mlo,  <= plo M + mhi pi - plo mhi
        for (a_m, a_p, rhs, sign) in
            [(plo, mlo, plo * mlo, 1.0), (phi, mhi, phi * mhi, 1.0), (phi, mlo, phi * mlo, -1.0), (plo, mhi, plo * mhi, -1.0)]
        {
            // sign = 1: a_m M + a_p pi - gamma c_j <= rhs;  sign = -1: gamma c_j - a_m M - a_p pi <= -rhs
            sink.e(mm, sign * a_m);
            sink.e(p, sign * a_p);
            seen(sink, j, -sign * cap);
            sink.end(sign * rhs);
        }
    }
}

/// The load station `st` sees at step `l` as the LP writes it, into `terms` as `(column,
/// coefficient)`: `sum_j c_j` with `c_j = xt_l[k][j]` minus the picks of the stations listed
/// before it of the same material covering `j` (the left side of `M >= L` in
/// [`proportional_pick_rows`]).
fn load_terms(lay: &Layout, c: &Cols, l: usize, st: usize, terms: &mut Vec<(usize, f64)>) {
    let (mat, first, end, _) = lay.stations[st];
    let Some(k) = lay.tracked.iter().position(|&i| i == mat) else { return };
    for j in first..end {
        terms.push((c.xt(l, k, j), 1.0));
        for (o, so) in lay.stations[..st].iter().enumerate() {
            if so.0 == mat && so.1 <= j && j < so.2 {
                terms.push((c.p(l, o, so.1, j), -1.0));
            }
        }
    }
}

/// The box `[lo, hi]` of every column over the true lifted trajectories of the plans in
/// `sb` (the safe bound's `L`, `U`, [`super::ipm`]): the same widened interval bounds the
/// rows use, products by the corners of their factors' boxes, `xt` as `x_{l+1}` plus
/// the picks covering the volume.
fn column_box(p: &Problem, lay: &Layout, c: &Cols, sb: &StateBounds, lo: &mut Vec<f64>, hi: &mut Vec<f64>) {
    lo.clear();
    lo.resize(c.ncols, 0.0);
    hi.clear();
    hi.resize(c.ncols, 0.0);
    block_box(p, lay, c, sb, lo, hi);
}

/// [`column_box`] of one belt's block into `lo`, `hi` (indexed by absolute column, at
/// least `c.ncols` long).
pub(crate) fn block_box(p: &Problem, lay: &Layout, c: &Cols, sb: &StateBounds, lo: &mut [f64], hi: &mut [f64]) {
    let (n, m, t) = (lay.n, lay.m, lay.t);
    let nm = n * m;
    cost_box(p, c, sb, lo, hi);
    for l in 1..t {
        let (rl, rh) = sb.r[l];
        lo[c.r(l)] = rl;
        hi[c.r(l)] = rh;
        for s in c.s_lo..=c.s_hi {
            let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
            lo[c.w(l, s)] = wl;
            hi[c.w(l, s)] = wh;
        }
        for j in 0..c.na {
            let (alo, ahi) = share_bounds(j, rl, rh);
            lo[c.a(l, j)] = alo;
            hi[c.a(l, j)] = ahi;
        }
    }
    for (k, &i) in lay.tracked.iter().enumerate() {
        for l in 1..=t {
            for j in 0..m {
                let (xl, xh) = widen(sb.lo[l * nm + i * m + j], sb.hi[l * nm + i * m + j]);
                lo[c.x(l, k, j)] = xl;
                hi[c.x(l, k, j)] = xh;
                if l < t {
                    let (rl, rh) = sb.r[l];
                    for s in c.s_lo..=c.s_hi {
                        let (wl, wh) = widen_weights(weight_bounds(s, rl, rh));
                        let corners = [wl * xl, wl * xh, wh * xl, wh * xh];
                        let z = c.z(l, s, k, j);
                        lo[z] = corners.iter().fold(f64::INFINITY, |a, v| a.min(*v));
                        hi[z] = corners.iter().fold(f64::NEG_INFINITY, |a, v| a.max(*v));
                    }
                }
            }
        }
    }
    for l in 0..t {
        let mut off = l * c.per_pick;
        for (st, s) in lay.stations.iter().enumerate() {
            for j in s.1..s.2 {
                let (plo, phi) = widen(sb.pick[off].0, sb.pick[off].1);
                off += 1;
                lo[c.p(l, st, s.1, j)] = plo;
                hi[c.p(l, st, s.1, j)] = phi;
            }
            let (llo, lhi) = widen(sb.load[l * c.n_st + st].0, sb.load[l * c.n_st + st].1);
            let (llo, lhi) = (llo.max(0.0), lhi.max(0.0));
            lo[c.mm(l, st)] = llo.max(s.3);
            hi[c.mm(l, st)] = lhi.max(s.3);
        }
        for (k, &i) in lay.tracked.iter().enumerate() {
            for j in 0..m {
                let (mut a, mut b) = (lo[c.x(l + 1, k, j)], hi[c.x(l + 1, k, j)]);
                for st in lay.covering(i, j) {
                    let col = c.p(l, st, lay.stations[st].1, j);
                    a += lo[col];
                    b += hi[col];
                }
                lo[c.xt(l, k, j)] = a;
                hi[c.xt(l, k, j)] = b;
            }
        }
    }
}
