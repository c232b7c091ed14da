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

mod boxes;
mod cols;
mod objective;
mod rows;
mod sink;
mod tightening;

use clarabel::solver::SolverStatus;

use super::intervals::StateBounds;
use super::ipm::Ipm;
use crate::mpc::Problem;
use crate::solvers::scp::lin::Layout;
use crate::solvers::scp::sparse::{clarabel_settings, Assembly};
use boxes::column_box;
use rows::{emit_rows, load_terms};

pub(crate) use boxes::block_box;
pub(crate) use cols::{cols_of, Cols, Pricing};
pub(crate) use objective::objective;
pub(crate) use rows::{emit_eq, emit_ineq, widen, Pattern};
pub use sink::RowFamily;
pub(crate) use sink::Sink;
use tightening::ObbtLp;
pub use tightening::ObbtOutcome;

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
    /// as safe as Clarabel's. Later calls change the values in place (the dual simplex
    /// starts from the last basis, a warm start). The returned status is Clarabel's
    /// `Solved` when HiGHS reports optimal, else `MaxTime`.
    /// `method` is HiGHS's algorithm, fixed by the first call.
    #[cfg(feature = "highs")]
    pub fn solve_highs(
        &mut self,
        p: &Problem,
        sb: &StateBounds,
        time_limit_s: f64,
        method: super::highs_lp::HighsMethod,
    ) -> Option<LpSolution> {
        let t0 = std::time::Instant::now();
        self.assemble(p, sb);
        let assembly_seconds = t0.elapsed().as_secs_f64();
        let n_eq = self.n_eq;
        let hl = self.highs.get_or_insert_with(|| super::highs_lp::HighsLp::new(n_eq, method));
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

    /// Writes the LP of the last [`RelaxationLp::solve_highs`] as HiGHS holds it (columns
    /// boxed, one-entry rows free) to `path`, in the format its extension names (`.mps`,
    /// `.lp`), for other solvers to read.
    #[cfg(feature = "highs")]
    pub fn write_highs_model(&mut self, path: &std::path::Path) -> crate::Result<()> {
        match self.highs.as_mut() {
            Some(hl) => hl.write_model(path),
            None => Err(crate::Error::Failed("no HiGHS model: solve_highs first".into())),
        }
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
