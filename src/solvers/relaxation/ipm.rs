//! Clarabel on the relaxation LP `min q'x  s.t.  Ax + s = b, s in {0}^e x R+^(m-e)`, with
//! a bound that does not trust the solver's tolerance: from any dual point `y` (free on
//! the equalities, clipped to `y >= 0` on the inequalities) and a box `L <= x <= U` that
//! holds every feasible `x`, weak duality gives
//!
//! ```text
//!   q'x = (q + A'y)'x + y's - b'y  >=  -b'y + sum_i min(d_i L_i, d_i U_i),   d = q + A'y,
//! ```
//!
//! since `y's >= 0`. So the bound is valid at any iterate, whatever Clarabel's status
//! (solved, almost solved, out of iterations or time): loose tolerances cost tightness,
//! never validity (Neumaier and Shcherbina, "Safe bounds in linear and mixed-integer
//! programming", Math. Program. 99, 2004). The symbolic factorisation is kept across
//! solves (values updated in place).

use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

use crate::solvers::scp::sparse::{update_in_place, Assembly};

/// Outcome of one solve.
#[derive(Clone, Debug)]
pub struct IpmResult {
    /// Clarabel's status.
    pub status: SolverStatus,
    /// The safe lower bound on `min q'x` (without the assembly's constant); `None` when
    /// Clarabel returned no finite dual point.
    pub safe_min: Option<f64>,
    /// Clarabel's dual objective (of `min q'x`, without the constant).
    pub obj_dual: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Time inside Clarabel (s).
    pub seconds: f64,
    /// Of which Clarabel's setup when the pattern was new (equilibration, KKT assembly,
    /// ordering, symbolic factorisation; 0 on an in-place update) (s).
    pub setup_seconds: f64,
}

/// A Clarabel solver kept across solves of one LP pattern.
pub struct Ipm {
    solver: Option<DefaultSolver<f64>>,
    cones: Vec<SupportedConeT<f64>>,
    settings: DefaultSettings<f64>,
    n_eq: usize,
    /// The primal point of the last solve.
    pub x: Vec<f64>,
    d: Vec<f64>,
    y: Vec<f64>,
    /// The CSC pattern of `A` (column pointers, row indices), fixed per LP.
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    /// Inequality rows with one entry (bounds of one column): their duals are left to
    /// the box term, with the box cut to the row's bound, which is never weaker.
    singleton: Vec<bool>,
    /// The box of the last solve cut to the bounds of the one-entry rows.
    box_lo: Vec<f64>,
    box_hi: Vec<f64>,
}

impl Ipm {
    /// The reduced costs `d = q + A'y` of the last solve's dual point (empty before).
    pub fn reduced_costs(&self) -> &[f64] {
        &self.d
    }

    /// The box the last safe bound used (`lo`, `hi` cut to the one-entry rows' bounds).
    pub fn safe_box(&self) -> (&[f64], &[f64]) {
        (&self.box_lo, &self.box_hi)
    }

    /// A solver for `n_eq` equalities followed by `n_rows - n_eq` inequalities.
    pub fn new(n_eq: usize, n_rows: usize, settings: DefaultSettings<f64>) -> Self {
        let cones = vec![SupportedConeT::ZeroConeT(n_eq), SupportedConeT::NonnegativeConeT(n_rows - n_eq)];
        Ipm {
            solver: None,
            cones,
            settings,
            n_eq,
            x: Vec::new(),
            d: Vec::new(),
            y: Vec::new(),
            colptr: Vec::new(),
            rowval: Vec::new(),
            singleton: Vec::new(),
            box_lo: Vec::new(),
            box_hi: Vec::new(),
        }
    }

    /// Solves with the assembly's current values within `time_limit_s`; `lo`, `hi` bound
    /// every column over the feasible set (the box of the safe bound).
    pub fn solve(&mut self, asm: &Assembly, lo: &[f64], hi: &[f64], time_limit_s: f64) -> IpmResult {
        let t0 = std::time::Instant::now();
        self.settings.time_limit = time_limit_s.max(1e-3);
        if update_in_place(&mut self.solver, self.settings.time_limit, asm) {
            let p = asm.p_matrix();
            let a = asm.a_matrix();
            self.colptr.clone_from(&a.colptr);
            self.rowval.clone_from(&a.rowval);
            self.singleton = singleton_rows(&self.rowval, asm.m, self.n_eq);
            match DefaultSolver::new(&p, &asm.q, &a, &asm.b, &self.cones, self.settings.clone()) {
                Ok(s) => self.solver = Some(s),
                Err(_) => {
                    self.solver = None;
                    return IpmResult {
                        status: SolverStatus::NumericalError,
                        safe_min: None,
                        obj_dual: f64::NAN,
                        iterations: 0,
                        seconds: t0.elapsed().as_secs_f64(),
                        setup_seconds: t0.elapsed().as_secs_f64(),
                    };
                }
            }
        }
        let setup_seconds = t0.elapsed().as_secs_f64();
        let s = self.solver.as_mut().expect("set above");
        s.solve();
        self.x.clear();
        self.x.extend_from_slice(&s.solution.x);
        self.y.clear();
        self.y.extend_from_slice(&s.solution.z);
        for (y, &single) in self.y.iter_mut().zip(&self.singleton) {
            if single {
                *y = 0.0;
            }
        }
        self.box_lo.clear();
        self.box_lo.extend_from_slice(lo);
        self.box_hi.clear();
        self.box_hi.extend_from_slice(hi);
        if self.colptr.len() == asm.n + 1 && self.box_lo.len() == asm.n {
            // A one-entry row `a x_c <= b` holds every feasible point: cut the box to it.
            for c in 0..asm.n {
                for k in self.colptr[c]..self.colptr[c + 1] {
                    let (r, a) = (self.rowval[k], asm.nzval[k]);
                    if self.singleton[r] && a != 0.0 {
                        let v = asm.b[r] / a;
                        if a > 0.0 {
                            self.box_hi[c] = self.box_hi[c].min(v);
                        } else {
                            self.box_lo[c] = self.box_lo[c].max(v);
                        }
                    }
                }
            }
        }
        let pattern = (&self.colptr[..], &self.rowval[..]);
        let safe_min = safe_bound(asm, pattern, &mut self.y, self.n_eq, &self.box_lo, &self.box_hi, &mut self.d);
        IpmResult {
            status: s.solution.status,
            safe_min,
            obj_dual: s.solution.obj_val_dual,
            iterations: s.solution.iterations,
            seconds: t0.elapsed().as_secs_f64(),
            setup_seconds,
        }
    }
}

/// Which of the `m` rows are inequalities (`r >= n_eq`) with one nonzero: bounds on one
/// column, whose duals the safe bound drops, cutting that column's box to the row instead.
/// `rowval` is the row index of every nonzero of the constraint matrix.
pub(crate) fn singleton_rows(rowval: &[usize], m: usize, n_eq: usize) -> Vec<bool> {
    let mut count = vec![0usize; m];
    for &r in rowval {
        count[r] += 1;
    }
    count.iter().enumerate().map(|(r, &c)| r >= n_eq && c == 1).collect()
}

/// The weak-duality bound of the module doc from the dual point `y` (clipped in place;
/// any `y` gives a valid bound, and zeroing the dual of a one-column bound row whose
/// bound the box also holds never weakens it),
/// `d = q + A'y` computed into `d` (`A` of the assembly's values in the CSC `pattern`);
/// `None` if a term is not finite.
pub fn safe_bound(
    asm: &Assembly,
    pattern: (&[usize], &[usize]),
    y: &mut [f64],
    n_eq: usize,
    lo: &[f64],
    hi: &[f64],
    d: &mut Vec<f64>,
) -> Option<f64> {
    let (colptr, rowval) = pattern;
    let nzval = &asm.nzval;
    if y.len() != asm.m || lo.len() != asm.n || hi.len() != asm.n || colptr.len() != asm.n + 1 || rowval.len() != nzval.len() {
        return None;
    }
    for v in &mut y[n_eq..] {
        *v = v.max(0.0);
    }
    d.clear();
    d.extend_from_slice(&asm.q);
    for c in 0..asm.n {
        let mut acc = 0.0;
        for k in colptr[c]..colptr[c + 1] {
            acc += nzval[k] * y[rowval[k]];
        }
        d[c] += acc;
    }
    let mut total = -asm.b.iter().zip(y.iter()).map(|(b, y)| b * y).sum::<f64>();
    for c in 0..asm.n {
        let dc = d[c];
        if dc != 0.0 {
            total += (dc * lo[c]).min(dc * hi[c]);
        }
    }
    total.is_finite().then_some(total)
}

/// Size of the KKT system Clarabel factors for an LP `Ax + s = b` with `A` of `m` rows
/// and `n` columns (the quasidefinite `[P + e I, A'; A, -W]`, `P = 0`), and of its `LDL'`
/// factor under QDLDL's AMD ordering (Clarabel's default direct solver): what one
/// interior-point iteration costs, independent of the machine's load.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct KktFill {
    /// Dimension `n + m`.
    pub dim: usize,
    /// Structural nonzeros of the upper triangle of the KKT matrix.
    pub kkt_nnz: usize,
    /// Structural nonzeros of the factor `L` (strictly lower part).
    pub l_nnz: usize,
    /// Multiply-adds of one numeric factorisation, `sum_j nnz(L_j)^2` (a proxy of its time).
    pub flops: f64,
    /// Wall time of one numeric refactorisation with unit diagonal values (s; load-dependent).
    pub factor_seconds: f64,
}

/// Clarabel's AMD dense-row scale for QDLDL (`clarabel::qdldl` setting `amd_dense_scale`,
/// as Clarabel's direct solver sets it).
pub const CLARABEL_AMD_DENSE_SCALE: f64 = 1.5;

/// [`KktFill`] of the LP with constraint matrix `a` under QDLDL's AMD ordering with dense
/// scale `dense_scale` ([`CLARABEL_AMD_DENSE_SCALE`] for Clarabel's), or under `perm` (the
/// KKT indices in elimination order: columns `0..n`, then rows `n..n + m`) when given;
/// `None` if QDLDL rejects the pattern or the permutation.
pub fn kkt_fill(a: &clarabel::algebra::CscMatrix<f64>, dense_scale: f64, perm: Option<Vec<usize>>) -> Option<KktFill> {
    use clarabel::algebra::CscMatrix;
    use clarabel::qdldl::{QDLDLFactorisation, QDLDLSettingsBuilder};
    let (m, n) = (a.m, a.n);
    let dim = n + m;
    // Row counts of `A` (the columns `n + r` of the upper triangle hold row `r` of `A`).
    let mut count = vec![0usize; m];
    for &r in &a.rowval {
        count[r] += 1;
    }
    let mut colptr = Vec::with_capacity(dim + 1);
    colptr.push(0);
    for c in 0..n {
        colptr.push(c + 1);
    }
    for r in 0..m {
        colptr.push(colptr[n + r] + count[r] + 1);
    }
    let nnz = colptr[dim];
    let mut rowval = vec![0usize; nnz];
    let mut nzval = vec![0.0; nnz];
    for c in 0..n {
        rowval[c] = c;
        nzval[c] = 1.0;
    }
    let mut next: Vec<usize> = (0..m).map(|r| colptr[n + r]).collect();
    for c in 0..n {
        for k in a.colptr[c]..a.colptr[c + 1] {
            let r = a.rowval[k];
            rowval[next[r]] = c;
            nzval[next[r]] = a.nzval[k];
            next[r] += 1;
        }
    }
    for r in 0..m {
        rowval[next[r]] = n + r;
        nzval[next[r]] = -1.0;
    }
    let kkt = CscMatrix::new(dim, dim, colptr, rowval, nzval);
    let signs: Vec<i8> = (0..dim).map(|i| if i < n { 1 } else { -1 }).collect();
    let mut opts = QDLDLSettingsBuilder::default().Dsigns(signs).amd_dense_scale(dense_scale).build().ok()?;
    opts.perm = perm;
    let mut f = QDLDLFactorisation::new(&kkt, Some(opts)).ok()?;
    let t0 = std::time::Instant::now();
    f.refactor().ok()?;
    let factor_seconds = t0.elapsed().as_secs_f64();
    let l = &f.L;
    let flops = (0..l.n).map(|j| ((l.colptr[j + 1] - l.colptr[j]) as f64).powi(2)).sum();
    Some(KktFill { dim, kkt_nnz: nnz, l_nnz: f.nnzL(), flops, factor_seconds })
}
