//! HiGHS on the relaxation LP (feature `highs`), for measurement against Clarabel
//! ([`super::ipm`]) on the root and node LPs of the branch-and-bound: its dual simplex, its
//! interior-point method IPX (no crossover) or its first-order method PDLP ([`HighsMethod`]).
//!
//! The LP is the assembly's `min q'x s.t. Ax + s = b, s in {0}^e x R+^(m-e)` with every
//! column bounded by the box of the safe bound cut to the one-entry rows (which become
//! free rows, so the pattern stays fixed). Between solves only changed values are passed
//! (coefficients, row and column bounds), and HiGHS starts from its last basis. The bound
//! is the weak-duality bound of HiGHS's dual point ([`super::ipm::safe_bound`] with the
//! same box), so it does not trust HiGHS's tolerances any more than Clarabel's.

use highs::{ColProblem, HighsModelStatus, Model, Sense, SolvedModel};

use super::ipm::safe_bound;
use crate::solvers::scp::sparse::Assembly;

/// HiGHS's algorithm for the LP.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HighsMethod {
    /// The dual simplex, warm-started from the last basis between solves.
    DualSimplex,
    /// The interior-point method IPX, without crossover (no basis: every solve is cold).
    Ipx,
    /// PDLP, the primal-dual hybrid gradient method (cuPDLP-C on the CPU), anytime: its
    /// dual iterate gives a valid, looser bound when stopped early by the time limit.
    Pdlp,
}

impl HighsMethod {
    /// The method of its name: `simplex`, `ipx` or `pdlp`.
    pub fn parse(name: &str) -> crate::Result<Self> {
        match name {
            "simplex" => Ok(HighsMethod::DualSimplex),
            "ipx" => Ok(HighsMethod::Ipx),
            "pdlp" => Ok(HighsMethod::Pdlp),
            other => Err(crate::Error::invalid("method", format!("`{other}`: expected simplex, ipx or pdlp"))),
        }
    }
}

/// Outcome of one HiGHS solve.
#[derive(Clone, Debug)]
pub struct HighsResult {
    /// Whether HiGHS reported an optimal basis.
    pub optimal: bool,
    /// The safe lower bound on `min q'x` (without the assembly's constant).
    pub safe_min: Option<f64>,
    /// HiGHS's own objective (without the constant).
    pub objective: f64,
    /// Iterations of this solve (simplex, interior-point or PDLP, by the method).
    pub iterations: u32,
    /// Time of the solve, the model's set-up or update included (s).
    pub seconds: f64,
    /// Of which building the model on the first solve (s; 0 on an update).
    pub setup_seconds: f64,
}

/// A HiGHS model kept across solves of one LP pattern.
pub struct HighsLp {
    model: Option<SolvedModel>,
    method: HighsMethod,
    n_eq: usize,
    /// The primal point of the last solve.
    pub x: Vec<f64>,
    y: Vec<f64>,
    d: Vec<f64>,
    colptr: Vec<usize>,
    rowval: Vec<usize>,
    singleton: Vec<bool>,
    /// Values passed to HiGHS last (to send only changes).
    nzval: Vec<f64>,
    row_lo: Vec<f64>,
    row_hi: Vec<f64>,
    col_lo: Vec<f64>,
    col_hi: Vec<f64>,
    /// Iterations counted up to the last solve (HiGHS's counters are cumulative).
    iterations_before: i64,
}

impl HighsLp {
    /// A model for `n_eq` equalities followed by inequalities, solved by `method`.
    pub fn new(n_eq: usize, method: HighsMethod) -> Self {
        HighsLp {
            model: None,
            method,
            n_eq,
            x: Vec::new(),
            y: Vec::new(),
            d: Vec::new(),
            colptr: Vec::new(),
            rowval: Vec::new(),
            singleton: Vec::new(),
            nzval: Vec::new(),
            row_lo: Vec::new(),
            row_hi: Vec::new(),
            col_lo: Vec::new(),
            col_hi: Vec::new(),
            iterations_before: 0,
        }
    }

    /// Row and column bounds of the assembly: equalities `[b, b]`, inequalities
    /// `(-inf, b]`, one-entry inequalities free with their bound moved to the column.
    fn bounds(&mut self, asm: &Assembly, lo: &[f64], hi: &[f64]) -> (Vec<f64>, Vec<f64>, Vec<f64>, Vec<f64>) {
        let (m, n) = (asm.m, asm.n);
        let mut rlo = vec![f64::NEG_INFINITY; m];
        let mut rhi = vec![f64::INFINITY; m];
        for r in 0..m {
            if r < self.n_eq {
                rlo[r] = asm.b[r];
                rhi[r] = asm.b[r];
            } else if !self.singleton[r] {
                rhi[r] = asm.b[r];
            }
        }
        let (mut clo, mut chi) = (lo.to_vec(), hi.to_vec());
        for c in 0..n {
            for k in self.colptr[c]..self.colptr[c + 1] {
                let (r, a) = (self.rowval[k], asm.nzval[k]);
                if self.singleton[r] && a != 0.0 {
                    let v = asm.b[r] / a;
                    if a > 0.0 {
                        chi[c] = chi[c].min(v);
                    } else {
                        clo[c] = clo[c].max(v);
                    }
                }
            }
            if clo[c] > chi[c] {
                // An empty box from rounding: a point.
                chi[c] = clo[c];
            }
        }
        (rlo, rhi, clo, chi)
    }

    /// Solves with the assembly's current values within `time_limit_s`; `lo`, `hi` bound
    /// every column over the feasible set.
    pub fn solve(&mut self, asm: &Assembly, lo: &[f64], hi: &[f64], time_limit_s: f64) -> HighsResult {
        let t0 = std::time::Instant::now();
        let mut setup_seconds = 0.0;
        let mut model = match self.model.take() {
            None => {
                let a = asm.a_matrix();
                self.colptr.clone_from(&a.colptr);
                self.rowval.clone_from(&a.rowval);
                self.singleton = super::ipm::singleton_rows(&self.rowval, asm.m, self.n_eq);
                let (rlo, rhi, clo, chi) = self.bounds(asm, lo, hi);
                let mut pb = ColProblem::new();
                let rows: Vec<_> = (0..asm.m).map(|r| pb.add_row(rlo[r]..=rhi[r])).collect();
                for c in 0..asm.n {
                    let factors: Vec<_> = (self.colptr[c]..self.colptr[c + 1]).map(|k| (rows[self.rowval[k]], asm.nzval[k])).collect();
                    pb.add_column(asm.q[c], clo[c]..=chi[c], &factors);
                }
                let mut model = Model::new(pb);
                model.make_quiet();
                model.set_sense(Sense::Minimise);
                model.set_option("presolve", "off");
                match self.method {
                    HighsMethod::DualSimplex => {
                        model.set_option("solver", "simplex");
                        model.set_option("simplex_strategy", 1);
                    }
                    HighsMethod::Ipx => {
                        model.set_option("solver", "ipx");
                        model.set_option("run_crossover", "off");
                    }
                    HighsMethod::Pdlp => model.set_option("solver", "pdlp"),
                }
                self.nzval.clone_from(&asm.nzval);
                (self.row_lo, self.row_hi, self.col_lo, self.col_hi) = (rlo, rhi, clo, chi);
                self.iterations_before = 0;
                setup_seconds = t0.elapsed().as_secs_f64();
                model
            }
            Some(solved) => {
                let (rlo, rhi, clo, chi) = self.bounds(asm, lo, hi);
                let mut model = Model::from(solved);
                let ptr = model.as_mut_ptr();
                // SAFETY: `ptr` is the live HiGHS object owned by `model`; indices are in
                // range (the pattern is fixed), and HiGHS copies the values.
                unsafe {
                    for c in 0..asm.n {
                        for k in self.colptr[c]..self.colptr[c + 1] {
                            if asm.nzval[k] != self.nzval[k] {
                                highs_sys::Highs_changeCoeff(ptr, self.rowval[k] as _, c as _, asm.nzval[k]);
                            }
                        }
                        if clo[c] != self.col_lo[c] || chi[c] != self.col_hi[c] {
                            highs_sys::Highs_changeColBounds(ptr, c as _, clo[c], chi[c]);
                        }
                        if asm.q[c] != 0.0 {
                            highs_sys::Highs_changeColCost(ptr, c as _, asm.q[c]);
                        }
                    }
                    for r in 0..asm.m {
                        if rlo[r] != self.row_lo[r] || rhi[r] != self.row_hi[r] {
                            highs_sys::Highs_changeRowBounds(ptr, r as _, rlo[r], rhi[r]);
                        }
                    }
                }
                self.nzval.clone_from(&asm.nzval);
                (self.row_lo, self.row_hi, self.col_lo, self.col_hi) = (rlo, rhi, clo, chi);
                model
            }
        };
        model.set_option("time_limit", time_limit_s.max(1e-3));
        let solved = model.solve();
        let optimal = solved.status() == HighsModelStatus::Optimal;
        let objective = solved.objective_value();
        let total = match self.method {
            HighsMethod::DualSimplex => solved.simplex_iteration_count(),
            HighsMethod::Ipx => solved.ipm_iteration_count(),
            HighsMethod::Pdlp => solved.pdlp_iteration_count(),
        };
        let iterations = u32::try_from((total - self.iterations_before).max(0)).unwrap_or(u32::MAX);
        self.iterations_before = total;
        let sol = solved.get_solution();
        self.x.clear();
        self.x.extend_from_slice(sol.columns());
        // HiGHS's row duals `lambda` satisfy `c - A' lambda = reduced costs`; in the form
        // `d = q + A'y` of the safe bound, `y = -lambda`. One-entry rows are left to the box.
        self.y.clear();
        self.y.extend(sol.dual_rows().iter().zip(&self.singleton).map(|(l, &single)| if single { 0.0 } else { -l }));
        let pattern = (&self.colptr[..], &self.rowval[..]);
        let safe_min = if self.y.len() == asm.m && self.x.len() == asm.n {
            safe_bound(asm, pattern, &mut self.y, self.n_eq, &self.col_lo, &self.col_hi, &mut self.d)
        } else {
            None
        };
        self.model = Some(solved);
        HighsResult { optimal, safe_min, objective, iterations, seconds: t0.elapsed().as_secs_f64(), setup_seconds }
    }

    /// Writes the model of the last solve to `path` (format by its extension).
    pub fn write_model(&mut self, path: &std::path::Path) -> crate::Result<()> {
        let Some(model) = self.model.as_mut() else {
            return Err(crate::Error::Failed("no HiGHS model: solve first".into()));
        };
        let name = path.to_str().and_then(|p| std::ffi::CString::new(p).ok());
        let Some(name) = name else {
            return Err(crate::Error::invalid("path", format!("{}: not a plain UTF-8 path", path.display())));
        };
        // SAFETY: `model` owns a live HiGHS object and `name` is NUL-terminated.
        let status = unsafe { highs_sys::Highs_writeModel(model.as_mut_ptr(), name.as_ptr()) };
        // HiGHS statuses: -1 error, 0 ok, 1 warning.
        if status < 0 {
            return Err(crate::Error::Failed(format!("{}: HiGHS could not write the model", path.display())));
        }
        Ok(())
    }
}
