//! Sparse assembly with a pattern fixed once per problem size, and the Clarabel wrapper
//! that reuses its factorisation structure across solves (values updated in place).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SolverStatus, SupportedConeT};

/// Collects the entries of `A` (row, column, value) in a fixed emission order. The first
/// pass records the pattern; later passes only overwrite values, so the CSC layout and
/// Clarabel's symbolic factorisation are reused.
#[derive(Clone, Debug, Default)]
pub struct Assembly {
    /// Row of each emitted entry.
    rows: Vec<usize>,
    /// Column of each emitted entry.
    cols: Vec<usize>,
    /// Value of each emitted entry, in emission order.
    vals: Vec<f64>,
    /// Position in the CSC value array of each emitted entry (duplicates share one).
    slot: Vec<usize>,
    /// CSC column pointers, row indices (fixed after the first pass).
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    /// CSC values (rebuilt from `vals` after every pass).
    pub nzval: Vec<f64>,
    /// Number of rows and columns.
    pub m: usize,
    /// Number of columns.
    pub n: usize,
    /// Right-hand side `b` (length `m`).
    pub b: Vec<f64>,
    /// Linear cost `q` (length `n`).
    pub q: Vec<f64>,
    /// Diagonal of `P` (length `n`).
    pub p_diag: Vec<f64>,
    /// Constant of the objective.
    pub constant: f64,
    cursor: usize,
    recording: bool,
}

impl Assembly {
    /// An empty assembly that records its pattern on the first pass.
    pub fn new() -> Self {
        Assembly { recording: true, ..Default::default() }
    }

    /// Starts a pass over `m` rows and `n` columns: zeroes `b`, `q`, `P` and the constant.
    pub fn begin(&mut self, m: usize, n: usize) {
        if self.recording {
            self.m = m;
            self.n = n;
        }
        assert!(self.m == m && self.n == n, "the pattern is fixed per problem size");
        self.cursor = 0;
        self.b.clear();
        self.b.resize(m, 0.0);
        self.q.clear();
        self.q.resize(n, 0.0);
        self.p_diag.clear();
        self.p_diag.resize(n, 0.0);
        self.constant = 0.0;
    }

    /// Emits entry `A[row, col] += v` (structural even when `v == 0`).
    #[inline]
    pub fn a(&mut self, row: usize, col: usize, v: f64) {
        if self.recording {
            self.rows.push(row);
            self.cols.push(col);
            self.vals.push(v);
        } else {
            debug_assert!(self.rows[self.cursor] == row && self.cols[self.cursor] == col, "emission order changed");
            self.vals[self.cursor] = v;
        }
        self.cursor += 1;
    }

    /// Emits `|x_col| <= bound` as the two rows `x_col <= bound` and `-x_col <= bound` at
    /// `row` and `row + 1`; returns the next free row.
    #[inline]
    pub fn abs_at_most(&mut self, row: usize, col: usize, bound: f64) -> usize {
        self.a(row, col, 1.0);
        self.b[row] = bound;
        self.a(row + 1, col, -1.0);
        self.b[row + 1] = bound;
        row + 2
    }

    /// Ends a pass: on the first, builds the CSC layout; always refreshes `nzval`.
    pub fn finish(&mut self) {
        assert_eq!(self.cursor, self.rows.len(), "emission count changed");
        if self.recording {
            self.build_layout();
            self.recording = false;
        }
        self.nzval.iter_mut().for_each(|v| *v = 0.0);
        for (k, v) in self.vals.iter().enumerate() {
            self.nzval[self.slot[k]] += v;
        }
    }

    fn build_layout(&mut self) {
        let mut order: Vec<usize> = (0..self.rows.len()).collect();
        order.sort_by_key(|&k| (self.cols[k], self.rows[k]));
        self.colptr = vec![0; self.n + 1];
        self.rowval.clear();
        self.slot = vec![0; self.rows.len()];
        let mut last: Option<(usize, usize)> = None;
        for &k in &order {
            let key = (self.cols[k], self.rows[k]);
            if last != Some(key) {
                self.rowval.push(key.1);
                self.colptr[key.0 + 1] += 1;
                last = Some(key);
            }
            self.slot[k] = self.rowval.len() - 1;
        }
        for c in 0..self.n {
            self.colptr[c + 1] += self.colptr[c];
        }
        self.nzval = vec![0.0; self.rowval.len()];
    }

    /// Number of structural nonzeros of `A`.
    pub fn nnz(&self) -> usize {
        self.rowval.len()
    }

    /// `A` as a CSC matrix.
    pub fn a_matrix(&self) -> CscMatrix<f64> {
        CscMatrix::new(self.m, self.n, self.colptr.clone(), self.rowval.clone(), self.nzval.clone())
    }

    /// `P` (diagonal, upper triangle) as a CSC matrix with every diagonal entry structural.
    pub fn p_matrix(&self) -> CscMatrix<f64> {
        CscMatrix::new(self.n, self.n, (0..=self.n).collect(), (0..self.n).collect(), self.p_diag.clone())
    }
}

/// Clarabel settings used by every convex solver here (chosen by measurement, see
/// `formulations/CONVEX.md`): presolve off so values can be updated in place;
/// `refine` turns iterative refinement of the KKT solves on (the certified relaxation).
/// With the feature `faer-kkt` the KKT systems are factored by `faer` instead of QDLDL.
pub fn clarabel_settings(tol: f64, max_iter: u32, time_limit_s: f64, refine: bool) -> DefaultSettings<f64> {
    DefaultSettings {
        verbose: false,
        presolve_enable: false,
        input_sparse_dropzeros: false,
        tol_gap_abs: tol,
        tol_gap_rel: tol,
        tol_feas: tol,
        max_iter,
        time_limit: time_limit_s.max(1e-3),
        equilibrate_enable: true,
        iterative_refinement_enable: refine,
        #[cfg(feature = "faer-kkt")]
        direct_solve_method: "faer".into(),
        ..DefaultSettings::default()
    }
}

/// Outcome of one Clarabel solve.
#[derive(Clone, Debug)]
pub struct ConicResult {
    /// Clarabel's status.
    pub status: SolverStatus,
    /// Primal objective `1/2 x'Px + q'x` (without the assembly constant).
    pub obj: f64,
    /// Dual objective.
    pub obj_dual: f64,
    /// Interior-point iterations.
    pub iterations: u32,
    /// Wall time inside Clarabel (s).
    pub seconds: f64,
}

impl ConicResult {
    /// Whether the point can be used (Solved or AlmostSolved, finite objective).
    pub fn usable(&self) -> bool {
        matches!(self.status, SolverStatus::Solved | SolverStatus::AlmostSolved) && self.obj.is_finite()
    }
}

/// A Clarabel solver kept across solves of one pattern: created on the first solve,
/// afterwards only `q`, `b` and `A` values are replaced.
pub struct Conic {
    solver: Option<DefaultSolver<f64>>,
    cones: Vec<SupportedConeT<f64>>,
    settings: DefaultSettings<f64>,
    /// Solution of the last solve (length `n`).
    pub x: Vec<f64>,
}

/// Brings a Clarabel solver up to the assembly's current values in place (time limit in s,
/// `P`, `q`, `b`, `A`); `true` when it must be built afresh: there is none yet, or
/// Clarabel refused an update (the solver is then dropped if its settings were refused).
pub(crate) fn update_in_place(solver: &mut Option<DefaultSolver<f64>>, time_limit_s: f64, asm: &Assembly) -> bool {
    if let Some(s) = solver.as_mut() {
        let mut st = s.settings().clone();
        st.time_limit = time_limit_s;
        if s.update_settings(st).is_err() {
            *solver = None;
        }
    }
    match solver.as_mut() {
        Some(s) => {
            s.update_P(&asm.p_diag).is_err()
                || s.update_q(&asm.q).is_err()
                || s.update_b(&asm.b).is_err()
                || s.update_A(&asm.nzval).is_err()
        }
        None => true,
    }
}

impl Conic {
    /// A wrapper for problems with these cones and settings.
    pub fn new(cones: Vec<SupportedConeT<f64>>, settings: DefaultSettings<f64>) -> Self {
        Conic { solver: None, cones, settings, x: Vec::new() }
    }

    /// Solves `min 1/2 x'Px + q'x  s.t.  Ax + s = b, s in cones` with the assembly's
    /// current values, within `time_limit_s` seconds.
    pub fn solve(&mut self, asm: &Assembly, time_limit_s: f64) -> ConicResult {
        let t0 = std::time::Instant::now();
        self.settings.time_limit = time_limit_s.max(1e-3);
        if update_in_place(&mut self.solver, self.settings.time_limit, asm) {
            let p = asm.p_matrix();
            let a = asm.a_matrix();
            match DefaultSolver::new(&p, &asm.q, &a, &asm.b, &self.cones, self.settings.clone()) {
                Ok(s) => self.solver = Some(s),
                Err(_) => {
                    self.solver = None;
                    return ConicResult {
                        status: SolverStatus::NumericalError,
                        obj: f64::NAN,
                        obj_dual: f64::NAN,
                        iterations: 0,
                        seconds: t0.elapsed().as_secs_f64(),
                    };
                }
            }
        }
        let s = self.solver.as_mut().expect("set above");
        s.solve();
        self.x.clear();
        self.x.extend_from_slice(&s.solution.x);
        ConicResult {
            status: s.solution.status,
            obj: s.solution.obj_val,
            obj_dual: s.solution.obj_val_dual,
            iterations: s.solution.iterations,
            seconds: t0.elapsed().as_secs_f64(),
        }
    }
}
