//! `pqn-speed`: a projected quasi-Newton method (Schmidt, van den Berg, Friedlander and
//! Murphy, 2009) over the speeds `r_1..r_{T-1}` in the rate-limit polytope of
//! [`crate::mpc::speed_space`].
//!
//! The method minimises `f = -J`. Each iteration builds the limited-memory BFGS model
//! `q(z) = f(r) + g . (z - r) + (z - r) . B (z - r) / 2` (compact form of Byrd, Nocedal and
//! Schnabel, 1994, from the last `memory` steps `s` and gradient changes `y` whose
//! curvature `s . y` is positive) and takes the projected gradient point
//! `c = P(r - g / theta)` (`theta` the model's scaling from the newest pair, `y.y / s.y` or,
//! with `scaling = "step"`, `s.y / s.s`; `P` the exact projection). The face
//! of the polytope `c` lies on fixes the active constraints: speeds on a bound, and runs of
//! speeds joined by active rate limits, which move together. The model's minimiser on that
//! face (one unknown per free run, by the Sherman-Morrison-Woodbury formula on the compact
//! form) is projected back onto the polytope, optionally refined by `inner` projected
//! gradient steps on the model (projections and products with `B` only), and the search
//! runs along `d = z - r` (feasible for steps up to 1): a non-monotone Armijo test against
//! the worst of the last `nonmonotone` values, backtracking by safeguarded quadratic
//! interpolation, trial points by the recording forward pass only (the reverse sweep runs
//! at the accepted one). Without stored pairs the step is a projected gradient step. It
//! stops when the length of `c - r` bounds the stationarity measure below `tol`, on the
//! stall test of the quasi-Newton solvers, when the line search finds no gain, or on the
//! budget, and returns the best iterate. Working memory is allocated once per problem size
//! and reused across solves.
//!
//! With `smooth > 0` (the solver `pqn-smooth`) the iterations first run on the smooth
//! reading of `J` of [`crate::mpc::smooth`], whose gradient does not jump at integer
//! speeds and loads at capacity, so the method is not stopped at a kink where no one-sided
//! direction gains; then, with `polish`, they go on from the best smooth iterate on the true
//! `J` with the rest of the budget (a fresh model and stall test). The plan returned is
//! always scored on the true model.
//!
//! Usage: `lcv::solvers::build("pqn-speed", &settings)` with the fields of
//! [`PqnSettings`].

use serde::Deserialize;

use super::budget::{Limit, Meter, StallTest};
use super::spg::{evaluate, finish};
use crate::mpc::gradient::{gradient_of_recorded, value_recorded, GradWorkspace};
use crate::mpc::smooth::SmoothWorkspace;
use crate::mpc::speed_space::{ProjectionWorkspace, SpeedPolytope};
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};

/// The longest limited-memory model `memory` may ask for (step pairs).
const MAX_MEMORY: usize = 100;

/// Settings of [`Pqn`].
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct PqnSettings {
    /// Stop when a bound on `|P(r + dJ/dr) - r|_2` (hence on the inf-norm) is below this
    /// (volumes per step).
    pub tol: f64,
    /// Step pairs kept by the limited-memory model.
    pub memory: usize,
    /// Projected-gradient steps on the model after the face step (0: none).
    pub inner: usize,
    /// Values of `f` the Armijo test compares with (the worst of the last `nonmonotone`
    /// accepted ones; 1 makes the search monotone).
    pub nonmonotone: usize,
    /// Armijo constant: accept when the gain is at least `armijo * alpha * (predicted slope)`.
    pub armijo: f64,
    /// Stall test: stop when the best value of the last `stall_window` iterations rose by
    /// less than `stall_tol * max(1, |J|)` (0 turns it off).
    pub stall_window: usize,
    /// Relative gain over `stall_window` iterations below which the solve stops.
    pub stall_tol: f64,
    /// Cheaper face steps: the model's middle matrix from `W'W` less the fixed and joined
    /// speeds when most speeds are free alone (the device of L-BFGS-B), and no second
    /// projection of a face step that stays in the polytope. The same steps to rounding,
    /// about 8 % fewer instructions per solve at paper scale; off by default because
    /// rounding moves the iterates and so the published `pqn-speed` values slightly.
    pub gram_face: bool,
    /// Half-width of the rounding of integer speeds (volumes per step, in `[0, 0.5)`; 0:
    /// off, the default).
    /// When on, the solve first follows the smooth reading of `J` of
    /// [`crate::mpc::smooth`] across the kinks, then (with `polish`) the true `J` from where
    /// that phase stopped, with the rest of the budget.
    pub smooth: f64,
    /// Half-width of the rounding of station loads at capacity (a fraction of the
    /// capacity, in `(0, 1)`).
    pub smooth_load: f64,
    /// After the smooth phase, go on with the true `J` (else the smooth phase's plan is
    /// returned, scored on the true model, with the smooth phase's status).
    pub polish: bool,
    /// How the model's scaling `theta` (a curvature, $ per (volume per step)^2) follows the
    /// newest pair: `gradient` (the default) or `step` (`pqn-smooth`'s default).
    pub scaling: Scaling,
    /// Weight `rho` of a proximal term: the solve maximises `J - (rho / 2) |r - r_start|^2`
    /// ($ per (volume per step)^2; `r_start` the start plan's speeds), so a plan moves from
    /// its warm start only as far as the gain pays for (0: off, the default). The reported
    /// value is the plan's `J`.
    pub proximal: f64,
}

/// How the limited-memory model scales its identity part from the newest pair `(s, y)`.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum Scaling {
    /// `theta = y.y / s.y` (Nocedal and Wright's choice for L-BFGS): the curvature the
    /// gradient change sees, near the largest, so steps in unexplored directions are short.
    Gradient,
    /// `theta = s.y / s.s` (the first step length of Barzilai and Borwein): the mean
    /// curvature along the step, at most the other, so steps along the flat directions that
    /// a warm start leaves are longer.
    Step,
}

impl Default for PqnSettings {
    fn default() -> Self {
        PqnSettings {
            tol: 1e-7,
            memory: 8,
            inner: 0,
            nonmonotone: 4,
            armijo: 1e-4,
            stall_window: 5,
            stall_tol: 1e-5,
            gram_face: false,
            smooth: 0.0,
            smooth_load: 0.01,
            polish: true,
            scaling: Scaling::Gradient,
            proximal: 0.0,
        }
    }
}

impl PqnSettings {
    /// Checks every field's range; errors name `solver.pqn-speed.FIELD`.
    pub fn validate(&self) -> crate::Result<()> {
        self.validate_as("pqn-speed")
    }

    /// [`Self::validate`] for the registered solver `name` (`pqn-speed` or `pqn-smooth`),
    /// which the errors name.
    fn validate_as(&self, name: &str) -> crate::Result<()> {
        use super::check;
        check::finite_above(name, "tol", self.tol, 0.0)?;
        check::count(name, "memory", self.memory, 1, MAX_MEMORY)?;
        check::count(name, "inner", self.inner, 0, 1000)?;
        check::count(name, "nonmonotone", self.nonmonotone, 1, 100)?;
        check::open(name, "armijo", self.armijo, 0.0, 1.0)?;
        check::count(name, "stall_window", self.stall_window, 0, 1000)?;
        check::finite_at_least(name, "stall_tol", self.stall_tol, 0.0)?;
        // The rounding bands around two integers must not meet (at most three shifts act).
        check::closed_open(name, "smooth", self.smooth, 0.0, 0.5)?;
        check::open(name, "smooth_load", self.smooth_load, 0.0, 1.0)?;
        check::finite_at_least(name, "proximal", self.proximal, 0.0)?;
        Ok(())
    }
}

/// The compact limited-memory BFGS matrix `B = theta I - W K^{-1} W'`, `W = [Y, theta S]`,
/// `K = [[-D, L'], [L, theta S'S]]` (`D` the curvatures `s_i . y_i`, `L` the strictly lower
/// part of `S'Y`), with `K` factored once per iteration. Pairs oldest first in a ring.
#[derive(Clone, Debug)]
struct Model {
    n: usize,
    cap: usize,
    /// Ring of pairs: `s` and `y` of slot `i` at `i * n..(i + 1) * n`.
    s: Vec<f64>,
    y: Vec<f64>,
    /// Slots in age order (oldest first), `len` of them in use.
    order: Vec<usize>,
    len: usize,
    theta: f64,
    /// Inner products between the stored pairs by slot (`cap` square, row-major):
    /// `sy[a * cap + b] = s_a . y_b`, `ss[a * cap + b] = s_a . s_b`; updated by one row and
    /// column per new pair, so a refactorisation costs `O(len^2)` instead of `O(len^2 n)`.
    sy: Vec<f64>,
    ss: Vec<f64>,
    /// `yy[a * cap + b] = y_a . y_b` (the `Y'Y` block of `W'W`, for the reduced solves
    /// with `gram`).
    yy: Vec<f64>,
    /// Whether the face step sums its middle matrix by [`Model::reduced_step_gram`].
    gram: bool,
    /// How `theta` follows the newest pair.
    scaling: Scaling,
    /// LU of `K` (`2 len` square, row-major, capacity `(2 cap)^2`) and its row pivots.
    lu: Vec<f64>,
    piv: Vec<usize>,
    /// `K` itself (`2 len` square, row-major), for the reduced solves.
    kmat: Vec<f64>,
    /// Scratch of the reduced solves: `U' A^{-1/2}` with `U = Z'W` (`2 len` rows of one
    /// entry per block, row stride `n`) and below them `A^{-1/2} Z' (-grad)`, the small
    /// matrix `K - U' A^{-1} U` and its right-hand side.
    umat: Vec<f64>,
    /// Scratch of [`Model::reduced_step_gram`]: the rows `u_b` of `U = Z'W` (`2 len`
    /// entries per block, block after block) and the block sums of `-grad`.
    ub: Vec<f64>,
    gsum: Vec<f64>,
    small: Vec<f64>,
    rhs: Vec<f64>,
    /// Scratch: `W' v` and `K^{-1} W' v` (`2 cap`).
    wv: Vec<f64>,
    kwv: Vec<f64>,
}

impl Model {
    fn new(n: usize, cap: usize, gram: bool, scaling: Scaling) -> Self {
        Model {
            n,
            cap,
            gram,
            scaling,
            s: vec![0.0; n * cap],
            y: vec![0.0; n * cap],
            order: Vec::with_capacity(cap),
            len: 0,
            theta: 1.0,
            sy: vec![0.0; cap * cap],
            ss: vec![0.0; cap * cap],
            yy: if gram { vec![0.0; cap * cap] } else { Vec::new() },
            lu: vec![0.0; 4 * cap * cap],
            piv: vec![0; 2 * cap],
            kmat: vec![0.0; 4 * cap * cap],
            umat: if gram { Vec::new() } else { vec![0.0; (2 * cap + 1) * n] },
            ub: if gram { vec![0.0; 2 * cap * n] } else { Vec::new() },
            gsum: if gram { vec![0.0; n] } else { Vec::new() },
            small: vec![0.0; 4 * cap * cap],
            rhs: vec![0.0; 2 * cap],
            wv: vec![0.0; 2 * cap],
            kwv: vec![0.0; 2 * cap],
        }
    }

    fn clear(&mut self, theta: f64) {
        self.order.clear();
        self.len = 0;
        self.theta = theta;
    }

    fn s_of(&self, i: usize) -> &[f64] {
        let slot = self.order[i];
        &self.s[slot * self.n..(slot + 1) * self.n]
    }

    fn y_of(&self, i: usize) -> &[f64] {
        let slot = self.order[i];
        &self.y[slot * self.n..(slot + 1) * self.n]
    }

    /// Adds the pair `(s, y)` when its curvature is clearly positive (else keeps the model)
    /// and refactors `K`; false when the pair was skipped.
    fn push(&mut self, s: &[f64], y: &[f64]) -> bool {
        let (sy, yy, ss) = (dot(s, y), dot(y, y), dot(s, s));
        if !(sy > 1e-10 * (ss * yy).sqrt() && sy.is_finite() && yy > 0.0) {
            return false;
        }
        let slot = if self.order.len() < self.cap {
            self.order.push(self.order.len());
            self.order.len() - 1
        } else {
            let oldest = self.order.remove(0);
            self.order.push(oldest);
            oldest
        };
        self.s[slot * self.n..(slot + 1) * self.n].copy_from_slice(s);
        self.y[slot * self.n..(slot + 1) * self.n].copy_from_slice(y);
        self.len = self.order.len();
        let (n, cap) = (self.n, self.cap);
        for &other in &self.order {
            let (so, yo) = (&self.s[other * n..(other + 1) * n], &self.y[other * n..(other + 1) * n]);
            let (sn, yn) = (&self.s[slot * n..(slot + 1) * n], &self.y[slot * n..(slot + 1) * n]);
            self.sy[slot * cap + other] = dot(sn, yo);
            self.sy[other * cap + slot] = dot(so, yn);
            let ss = dot(sn, so);
            self.ss[slot * cap + other] = ss;
            self.ss[other * cap + slot] = ss;
            if self.gram {
                let yy = dot(yn, yo);
                self.yy[slot * cap + other] = yy;
                self.yy[other * cap + slot] = yy;
            }
        }
        self.theta = match self.scaling {
            Scaling::Gradient => yy / sy,
            Scaling::Step => sy / ss,
        };
        if !self.factor() {
            // A singular middle matrix (nearly dependent pairs): start the memory over.
            self.clear(self.theta);
        }
        true
    }

    /// LU with partial pivoting of `K`; false when it is singular.
    fn factor(&mut self) -> bool {
        let (k, th) = (self.len, self.theta);
        let m = 2 * k;
        let cap = self.cap;
        for i in 0..k {
            for j in 0..k {
                let (a, b) = (self.order[i], self.order[j]);
                let (sy, syt, ss) = (self.sy[a * cap + b], self.sy[b * cap + a], self.ss[a * cap + b]);
                // Top left: -D; top right: L' (entry (i, k + j) = L_ji = s_j . y_i for j > i);
                // bottom left: L (entry (k + i, j) = s_i . y_j for i > j); bottom right: theta S'S.
                self.lu[i * m + j] = if i == j { -sy } else { 0.0 };
                self.lu[i * m + k + j] = if j > i { syt } else { 0.0 };
                self.lu[(k + i) * m + j] = if i > j { sy } else { 0.0 };
                self.lu[(k + i) * m + k + j] = th * ss;
            }
        }
        self.kmat[..m * m].copy_from_slice(&self.lu[..m * m]);
        for c in 0..m {
            let p = (c..m).max_by(|&a, &b| self.lu[a * m + c].abs().total_cmp(&self.lu[b * m + c].abs())).unwrap_or(c);
            if self.lu[p * m + c].abs() <= 1e-300 {
                return false;
            }
            self.piv[c] = p;
            if p != c {
                for j in 0..m {
                    self.lu.swap(c * m + j, p * m + j);
                }
            }
            for r in c + 1..m {
                let f = self.lu[r * m + c] / self.lu[c * m + c];
                self.lu[r * m + c] = f;
                for j in c + 1..m {
                    self.lu[r * m + j] -= f * self.lu[c * m + j];
                }
            }
        }
        true
    }

    /// `out = B v`.
    fn times(&mut self, v: &[f64], out: &mut [f64]) {
        let (k, th) = (self.len, self.theta);
        for (o, x) in out.iter_mut().zip(v) {
            *o = th * x;
        }
        if k == 0 {
            return;
        }
        let m = 2 * k;
        for i in 0..k {
            self.wv[i] = dot(self.y_of(i), v);
            self.wv[k + i] = th * dot(self.s_of(i), v);
        }
        // Solve K p = W' v with the LU (row swaps in factor order, then the triangles).
        let (lu, piv, kwv) = (&self.lu, &self.piv, &mut self.kwv);
        kwv[..m].copy_from_slice(&self.wv[..m]);
        for (c, &pc) in piv[..m].iter().enumerate() {
            kwv.swap(c, pc);
        }
        for r in 0..m {
            let mut acc = kwv[r];
            for j in 0..r {
                acc -= lu[r * m + j] * kwv[j];
            }
            kwv[r] = acc;
        }
        for r in (0..m).rev() {
            let mut acc = kwv[r];
            for j in r + 1..m {
                acc -= lu[r * m + j] * kwv[j];
            }
            kwv[r] = acc / lu[r * m + r];
        }
        for i in 0..k {
            let (a, b) = (self.kwv[i], th * self.kwv[k + i]);
            let slot = self.order[i];
            let (si, yi) = (&self.s[slot * self.n..(slot + 1) * self.n], &self.y[slot * self.n..(slot + 1) * self.n]);
            for ((o, yv), sv) in out.iter_mut().zip(yi).zip(si) {
                *o -= a * yv + b * sv;
            }
        }
    }
}

impl Model {
    /// The minimiser of the model on a face: with `Z` the indicator vectors of the free
    /// `blocks` (index ranges whose speeds move together), solves
    /// `(Z'BZ) p = -Z' grad` by the Sherman-Morrison-Woodbury formula on the compact form
    /// and writes `Z p` to `dir` (0 outside the blocks). False when the small system is
    /// singular (then `dir` is 0).
    fn reduced_step(&mut self, blocks: &[(usize, usize)], grad: &[f64], dir: &mut [f64]) -> bool {
        if self.gram {
            self.reduced_step_gram(blocks, grad, dir)
        } else {
            self.reduced_step_blocks(blocks, grad, dir)
        }
    }

    /// [`Model::reduced_step`] with `K - U'A^{-1}U` from the inner products of the rows of
    /// `U A^{-1/2}` over the blocks.
    fn reduced_step_blocks(&mut self, blocks: &[(usize, usize)], grad: &[f64], dir: &mut [f64]) -> bool {
        dir.iter_mut().for_each(|x| *x = 0.0);
        let (k, th) = (self.len, self.theta);
        let m = 2 * k;
        // rhs_b = -sum of the gradient over block b; A = theta diag(block sizes).
        let size = |b: &(usize, usize)| (b.1 - b.0) as f64;
        let (n, nb) = (self.n, blocks.len());
        if k > 0 {
            // Row c of `umat` holds column c of `U A^{-1/2}` (one entry per block): then
            // `U' A^{-1} U` is a matrix of inner products of rows, and `g_b` (the block sums
            // of `-grad`, scaled the same way) gives `rhs = U' A^{-1} g`.
            for (bi, blk) in blocks.iter().enumerate() {
                let w = 1.0 / (th * size(blk)).sqrt();
                self.umat[m * n + bi] = -w * grad[blk.0..blk.1].iter().sum::<f64>();
                for i in 0..k {
                    let slot = self.order[i];
                    let (s, y) = (&self.s[slot * n + blk.0..slot * n + blk.1], &self.y[slot * n + blk.0..slot * n + blk.1]);
                    self.umat[i * n + bi] = w * y.iter().sum::<f64>();
                    self.umat[(k + i) * n + bi] = w * th * s.iter().sum::<f64>();
                }
            }
            let g = &self.umat[m * n..m * n + nb];
            for i in 0..m {
                let ri = &self.umat[i * n..i * n + nb];
                self.rhs[i] = dot(ri, g);
                for j in i..m {
                    let x = self.kmat[i * m + j] - dot(ri, &self.umat[j * n..j * n + nb]);
                    self.small[i * m + j] = x;
                    self.small[j * m + i] = x;
                }
            }
            if !solve_dense(&mut self.small[..m * m], m, &mut self.rhs[..m]) {
                return false;
            }
        }
        for (bi, blk) in blocks.iter().enumerate() {
            let a = th * size(blk);
            let mut p = -grad[blk.0..blk.1].iter().sum::<f64>();
            if k > 0 {
                let w = a.sqrt();
                p += w * (0..m).map(|c| self.umat[c * n + bi] * self.rhs[c]).sum::<f64>();
            }
            dir[blk.0..blk.1].iter_mut().for_each(|x| *x = p / a);
        }
        true
    }

    /// [`Model::reduced_step`] with the middle matrix summed in fewer products (setting
    /// `gram_face`; the blocks in increasing order). With `A = theta diag(block sizes)`
    /// and `U = Z'W` (row `u_b`: the block sums of the columns of `W`),
    /// `(Z'BZ)^{-1} = A^{-1} + A^{-1} U (K - U'A^{-1}U)^{-1} U'A^{-1}`. The middle matrix
    /// `U'A^{-1}U = sum_b u_b u_b' / a_b` is summed over the blocks, or, when more than
    /// half of the speeds are free blocks of their own, as
    /// `(W'W - sum_{i not alone} w_i w_i') / theta + sum_{b longer than 1} u_b u_b' / a_b`
    /// from the products `W'W` kept with the pairs (the device of L-BFGS-B, Byrd, Lu,
    /// Nocedal and Zhu, 1995), which costs the fixed and joined speeds instead of all.
    fn reduced_step_gram(&mut self, blocks: &[(usize, usize)], grad: &[f64], dir: &mut [f64]) -> bool {
        dir.iter_mut().for_each(|x| *x = 0.0);
        let (k, th) = (self.len, self.theta);
        let m = 2 * k;
        let n = self.n;
        let size = |b: &(usize, usize)| (b.1 - b.0) as f64;
        // gsum_b = -(sum of the gradient over block b).
        for (g, blk) in self.gsum.iter_mut().zip(blocks) {
            *g = -if blk.1 == blk.0 + 1 { grad[blk.0] } else { grad[blk.0..blk.1].iter().sum::<f64>() };
        }
        if k > 0 {
            // `ub[b * m + c]`: entry c of u_b (`y` block sums, then `theta s` block sums).
            for i in 0..k {
                let slot = self.order[i];
                let (s, y) = (&self.s[slot * n..(slot + 1) * n], &self.y[slot * n..(slot + 1) * n]);
                for (bi, blk) in blocks.iter().enumerate() {
                    let (ys, ss) = if blk.1 == blk.0 + 1 {
                        (y[blk.0], s[blk.0])
                    } else {
                        (y[blk.0..blk.1].iter().sum::<f64>(), s[blk.0..blk.1].iter().sum::<f64>())
                    };
                    self.ub[bi * m + i] = ys;
                    self.ub[bi * m + k + i] = th * ss;
                }
            }
            // rhs = U'A^{-1} (-Z'grad).
            self.rhs[..m].iter_mut().for_each(|x| *x = 0.0);
            for (bi, blk) in blocks.iter().enumerate() {
                let ga = self.gsum[bi] / (th * size(blk));
                for (r, u) in self.rhs[..m].iter_mut().zip(&self.ub[bi * m..(bi + 1) * m]) {
                    *r += ga * u;
                }
            }
            // `small` (upper triangle) = U'A^{-1}U, then K minus it, symmetric.
            let alone = blocks.iter().filter(|b| b.1 == b.0 + 1).count();
            self.small[..m * m].iter_mut().for_each(|x| *x = 0.0);
            if 2 * alone > n {
                self.gram_less_joined(blocks);
            } else {
                for (bi, blk) in blocks.iter().enumerate() {
                    rank_one_upper(&mut self.small[..m * m], m, &self.ub[bi * m..(bi + 1) * m], 1.0 / (th * size(blk)));
                }
            }
            for i in 0..m {
                for j in i..m {
                    let x = self.kmat[i * m + j] - self.small[i * m + j];
                    self.small[i * m + j] = x;
                    self.small[j * m + i] = x;
                }
            }
            if !solve_dense(&mut self.small[..m * m], m, &mut self.rhs[..m]) {
                return false;
            }
        }
        for (bi, blk) in blocks.iter().enumerate() {
            let mut p = self.gsum[bi];
            if k > 0 {
                p += dot(&self.ub[bi * m..(bi + 1) * m], &self.rhs[..m]);
            }
            let p = p / (th * size(blk));
            dir[blk.0..blk.1].iter_mut().for_each(|x| *x = p);
        }
        true
    }

    /// Writes `U'A^{-1}U` of [`Model::reduced_step`] into the upper triangle of `small`
    /// (zeroed by the caller) as `(W'W - sum of w_i w_i' over the speeds that are not a
    /// block of their own) / theta + sum of u_b u_b' / a_b over the longer blocks`, `w_i`
    /// the row of `W` of speed `i`; `ub` must hold the blocks' `u_b`.
    fn gram_less_joined(&mut self, blocks: &[(usize, usize)]) {
        let (k, th, n, cap) = (self.len, self.theta, self.n, self.cap);
        let m = 2 * k;
        let small = &mut self.small[..m * m];
        for i in 0..k {
            let a = self.order[i];
            for j in i..k {
                let b = self.order[j];
                small[i * m + j] = self.yy[a * cap + b] / th;
                small[(k + i) * m + k + j] = th * self.ss[a * cap + b];
            }
            for j in 0..k {
                // (Y'S)_{ij} theta / theta = y_i . s_j.
                small[i * m + k + j] = self.sy[self.order[j] * cap + a];
            }
        }
        let mut w = [0.0f64; 2 * MAX_MEMORY];
        let mut subtract = |t: usize, small: &mut [f64]| {
            for i in 0..k {
                let slot = self.order[i];
                w[i] = self.y[slot * n + t];
                w[k + i] = th * self.s[slot * n + t];
            }
            rank_one_upper(small, m, &w[..m], -1.0 / th);
        };
        let mut next = 0;
        for (bi, blk) in blocks.iter().enumerate() {
            for t in next..blk.0 {
                subtract(t, small);
            }
            if blk.1 > blk.0 + 1 {
                for t in blk.0..blk.1 {
                    subtract(t, small);
                }
                rank_one_upper(small, m, &self.ub[bi * m..(bi + 1) * m], 1.0 / (th * (blk.1 - blk.0) as f64));
            }
            next = blk.1;
        }
        for t in next..n {
            subtract(t, small);
        }
    }
}

/// `a[i][j] += scale * v_i v_j` for `j >= i` (`a` is `m` square, row-major).
#[inline]
fn rank_one_upper(a: &mut [f64], m: usize, v: &[f64], scale: f64) {
    for i in 0..m {
        let vi = scale * v[i];
        for (x, vj) in a[i * m + i..(i + 1) * m].iter_mut().zip(&v[i..m]) {
            *x += vi * vj;
        }
    }
}

/// Solves `a x = rhs` in place (`a` is `m` square, row-major, overwritten) by Gaussian
/// elimination with partial pivoting; false when `a` is singular.
fn solve_dense(a: &mut [f64], m: usize, rhs: &mut [f64]) -> bool {
    for c in 0..m {
        let p = (c..m).max_by(|&x, &y| a[x * m + c].abs().total_cmp(&a[y * m + c].abs())).unwrap_or(c);
        if a[p * m + c].abs() <= 1e-300 || a[p * m + c].is_nan() {
            return false;
        }
        if p != c {
            for j in 0..m {
                a.swap(c * m + j, p * m + j);
            }
            rhs.swap(c, p);
        }
        for r in c + 1..m {
            let f = a[r * m + c] / a[c * m + c];
            for j in c + 1..m {
                a[r * m + j] -= f * a[c * m + j];
            }
            rhs[r] -= f * rhs[c];
        }
    }
    for r in (0..m).rev() {
        let mut acc = rhs[r];
        for j in r + 1..m {
            acc -= a[r * m + j] * rhs[j];
        }
        rhs[r] = acc / a[r * m + r];
    }
    true
}

/// `a . b` with four partial sums, which the compiler can keep in vector registers (a
/// single running sum fixes the order of the additions and stays scalar).
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (acc[0] + acc[2]) + (acc[1] + acc[3]) + tail
}

/// Working memory for one problem size.
#[derive(Clone, Debug)]
struct Buffers {
    horizon: usize,
    gw: GradWorkspace,
    proj: ProjectionWorkspace,
    model: Model,
    /// A plan in speed changes (`T`) for the rollouts, and its `u`-gradient (scratch).
    u: Vec<f64>,
    u_grad: Vec<f64>,
    /// Speeds: iterate, trial, model minimiser, a point to project, its projection,
    /// direction; `f`-gradients at the iterate and trial; the inner model gradient, `B (z -
    /// r)`, `B dz`, the inner direction; step and gradient change.
    r: Vec<f64>,
    trial: Vec<f64>,
    z: Vec<f64>,
    y: Vec<f64>,
    p: Vec<f64>,
    d: Vec<f64>,
    g: Vec<f64>,
    g_trial: Vec<f64>,
    gq: Vec<f64>,
    bv: Vec<f64>,
    bdz: Vec<f64>,
    dz: Vec<f64>,
    sk: Vec<f64>,
    yk: Vec<f64>,
    best: Vec<f64>,
    /// The last accepted values of `f` before the current one (the non-monotone test).
    recent: std::collections::VecDeque<f64>,
    /// Free blocks of the current face (index ranges).
    blocks: Vec<(usize, usize)>,
    stall: StallTest,
    /// The smooth objective's memory (setting `smooth`), and whether the current phase
    /// follows it.
    smooth: Option<SmoothWorkspace>,
    smooth_on: bool,
    /// The proximal term's weight and centre (the start's speeds; setting `proximal`).
    prox: f64,
    anchor: Vec<f64>,
}

impl Buffers {
    fn new(problem: &Problem, memory: usize, gram: bool, scaling: Scaling) -> Self {
        let t = problem.n_vars();
        let n = t.saturating_sub(1);
        let v = || vec![0.0; n];
        Buffers {
            horizon: t,
            gw: GradWorkspace::new(problem),
            proj: ProjectionWorkspace::default(),
            model: Model::new(n, memory, gram, scaling),
            u: vec![0.0; t],
            u_grad: vec![0.0; t],
            r: v(),
            trial: v(),
            z: v(),
            y: v(),
            p: v(),
            d: v(),
            g: v(),
            g_trial: v(),
            gq: v(),
            bv: v(),
            bdz: v(),
            dz: v(),
            sk: v(),
            yk: v(),
            best: v(),
            recent: std::collections::VecDeque::with_capacity(100),
            blocks: Vec::with_capacity(n),
            stall: StallTest::new(0, 0.0),
            smooth: None,
            smooth_on: false,
            prox: 0.0,
            anchor: v(),
        }
    }
}

/// The projected quasi-Newton solver over speeds.
#[derive(Clone, Debug)]
pub struct Pqn {
    /// Its settings.
    pub settings: PqnSettings,
    /// Its registered name: `pqn-speed`, or `pqn-smooth` (smoothing on by default).
    name: &'static str,
    buffers: Option<Buffers>,
}

/// Smoothing widths of `pqn-smooth` when its settings name none: integer speeds over
/// +-0.2 volumes per step, loads over +-5 % of capacity. Within 0.1 % of `best_known` on
/// every frozen paper-scale timing solve and on 20 of the 24 hard instances from the hold
/// plan (`benchmarks/results/timing-sets-smooth/`, `hard-sets-smooth/`).
pub const SMOOTH_DEFAULTS: (f64, f64) = (0.2, 0.05);

/// `pqn-smooth`'s stall tolerance when its settings name none (`pqn-speed`: 1e-5): on the
/// smooth reading the iterations do not zigzag at kinks, and this stops them 20 % sooner
/// with the same plans within 0.1 % of `best_known` (`benchmarks/README.md`).
pub const SMOOTH_STALL_TOL: f64 = 2e-5;

impl Default for Pqn {
    /// `pqn-speed` with its default settings.
    fn default() -> Self {
        Pqn { settings: PqnSettings::default(), name: "pqn-speed", buffers: None }
    }
}

impl Pqn {
    /// From settings (fields of [`PqnSettings`]), range-checked.
    pub fn from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let s: PqnSettings = super::parse_settings("pqn-speed", settings)?;
        s.validate()?;
        Ok(Pqn { settings: s, name: "pqn-speed", buffers: None })
    }

    /// `pqn-smooth`: the same method with the smoothing widths of [`SMOOTH_DEFAULTS`], the
    /// stall tolerance [`SMOOTH_STALL_TOL`], the cheaper face step (`gram_face`) and the
    /// step scaling ([`Scaling::Step`]) unless `settings` sets them (`smooth = 0` turns the
    /// smoothing off); errors name `solver.pqn-smooth.FIELD`.
    pub fn smooth_from_settings(settings: &super::Settings) -> crate::Result<Self> {
        let mut own = settings.clone();
        own.entry("smooth").or_insert(serde_json::json!(SMOOTH_DEFAULTS.0));
        own.entry("smooth_load").or_insert(serde_json::json!(SMOOTH_DEFAULTS.1));
        own.entry("stall_tol").or_insert(serde_json::json!(SMOOTH_STALL_TOL));
        own.entry("gram_face").or_insert(serde_json::json!(true));
        own.entry("scaling").or_insert(serde_json::json!("step"));
        let s: PqnSettings = super::parse_settings("pqn-smooth", &own)?;
        s.validate_as("pqn-smooth")?;
        Ok(Pqn { settings: s, name: "pqn-smooth", buffers: None })
    }
}

/// `f = -J` (plus the proximal term) at the iterate and its gradient, into `g`.
fn eval_f(problem: &Problem, poly: &SpeedPolytope, b: &mut Buffers) -> f64 {
    let f = if let Some(sw) = b.smooth.as_mut().filter(|_| b.smooth_on) {
        let v = sw.value(problem, &b.r);
        sw.gradient(problem);
        for (g, d) in b.g.iter_mut().zip(&sw.speed_derivatives()[1..]) {
            *g = -d;
        }
        -v
    } else {
        let g = &mut b.g;
        let v = evaluate(problem, poly, &b.r, &mut b.u, &mut b.u_grad, &mut b.gw, g);
        for gk in g.iter_mut() {
            *gk = -*gk;
        }
        -v
    };
    f + proximal(b.prox, &b.anchor, &b.r, Some(&mut b.g))
}

/// `(rho / 2) |r - anchor|^2`, and `rho (r - anchor)` added to `grad` if given (0 and
/// nothing added when `rho = 0`).
fn proximal(rho: f64, anchor: &[f64], r: &[f64], grad: Option<&mut [f64]>) -> f64 {
    if rho == 0.0 {
        return 0.0;
    }
    let mut sq = 0.0;
    for (x, a) in r.iter().zip(anchor) {
        sq += (x - a) * (x - a);
    }
    if let Some(g) = grad {
        for ((gk, x), a) in g.iter_mut().zip(r).zip(anchor) {
            *gk += rho * (x - a);
        }
    }
    0.5 * rho * sq
}

/// `f = -J` (plus the proximal term) at the trial point by the recording forward pass
/// alone; a following [`trial_gradient`] gives its gradient (the sweep is paid only at
/// accepted points).
fn trial_value(problem: &Problem, poly: &SpeedPolytope, b: &mut Buffers) -> f64 {
    let prox = proximal(b.prox, &b.anchor, &b.trial, None);
    if let Some(sw) = b.smooth.as_mut().filter(|_| b.smooth_on) {
        return -sw.value(problem, &b.trial) + prox;
    }
    let t = b.u.len();
    poly.changes_of(&b.trial, &mut b.u[..t - 1]);
    b.u[t - 1] = 0.0;
    -value_recorded(problem, &b.u, &mut b.gw) + prox
}

/// The gradient of `f` (with the proximal term) at the trial point of the last
/// [`trial_value`], into `g_trial`.
fn trial_gradient(problem: &Problem, b: &mut Buffers) {
    let d = match b.smooth.as_mut().filter(|_| b.smooth_on) {
        Some(sw) => {
            sw.gradient(problem);
            sw.speed_derivatives()
        }
        None => {
            gradient_of_recorded(problem, &mut b.gw, &mut b.u_grad);
            b.gw.speed_derivatives()
        }
    };
    for (g, d) in b.g_trial.iter_mut().zip(&d[1..]) {
        *g = -d;
    }
    proximal(b.prox, &b.anchor, &b.trial, Some(&mut b.g_trial));
}

/// `|P(r - g) - r|_inf` (uses `y` and `p` as scratch).
fn stationarity(poly: &SpeedPolytope, b: &mut Buffers) -> f64 {
    for ((yk, rk), gk) in b.y.iter_mut().zip(&b.r).zip(&b.g) {
        *yk = rk - gk;
    }
    poly.project(&b.y, &mut b.p, &mut b.proj);
    b.p.iter().zip(&b.r).fold(0.0f64, |m, (a, c)| m.max((a - c).abs()))
}

/// The free blocks of the face of the polytope that `c` lies on: runs of consecutive speeds
/// joined by active rate limits, leaving out those that touch a speed bound or hang from
/// the current speed `r0` by an active rate limit (fixed on the face). Within `tol`.
fn free_blocks(poly: &SpeedPolytope, c: &[f64], tol: f64, blocks: &mut Vec<(usize, usize)>) {
    blocks.clear();
    let (mut start, mut fixed) = (0, false);
    let mut prev = poly.r0;
    for (k, &x) in c.iter().enumerate() {
        let diff = x - prev;
        let linked = (diff - poly.u_max).abs() <= tol || (diff - poly.u_min).abs() <= tol;
        let bound = (x - poly.r_min).abs() <= tol || (x - poly.r_max).abs() <= tol;
        if k == 0 {
            fixed = linked || bound;
        } else if linked {
            fixed |= bound;
        } else {
            if !fixed {
                blocks.push((start, k));
            }
            start = k;
            fixed = bound;
        }
        prev = x;
    }
    if !fixed && !c.is_empty() {
        blocks.push((start, c.len()));
    }
}

/// The model's step: the projected gradient point `c = P(r - lambda g)` (its face is the
/// active set), the model's minimiser on that face from `c`, projected back onto the
/// polytope, then `inner` projected-gradient iterations on the model from there (spectral
/// step lengths, the exact step along each direction). Leaves the point in `b.z`.
///
/// Returns `|c - r|_2 / min(lambda, 1)`, a bound on the stationarity measure
/// `|P(r - g) - r|_2` (the projected step's length grows with `lambda` and its length over
/// `lambda` shrinks), so the solve can stop without a projection of its own.
fn model_step(poly: &SpeedPolytope, b: &mut Buffers, inner: usize, lambda: f64) -> f64 {
    for ((yk, rk), gk) in b.y.iter_mut().zip(&b.r).zip(&b.g) {
        *yk = rk - lambda * gk;
    }
    poly.project(&b.y, &mut b.z, &mut b.proj);
    let mut cauchy = 0.0;
    for ((dz, z), r) in b.dz.iter_mut().zip(&b.z).zip(&b.r) {
        *dz = z - r;
        cauchy += *dz * *dz;
    }
    let measure = cauchy.sqrt() / lambda.min(1.0);
    b.model.times(&b.dz, &mut b.bv);
    for ((gq, g), bv) in b.gq.iter_mut().zip(&b.g).zip(&b.bv) {
        *gq = g + bv;
    }
    free_blocks(poly, &b.z, 1e-9 * (1.0 + poly.r_max.abs()), &mut b.blocks);
    if !b.blocks.is_empty() && b.model.reduced_step(&b.blocks, &b.gq, &mut b.dz) {
        for ((yk, z), dz) in b.y.iter_mut().zip(&b.z).zip(&b.dz) {
            *yk = z + dz;
        }
        // With `gram_face`, a face step inside the polytope is its own projection.
        if b.model.gram && poly.contains(&b.y, 0.0) {
            b.z.copy_from_slice(&b.y);
        } else {
            poly.project(&b.y, &mut b.z, &mut b.proj);
        }
        if inner > 0 {
            for ((dz, z), r) in b.dz.iter_mut().zip(&b.z).zip(&b.r) {
                *dz = z - r;
            }
            b.model.times(&b.dz, &mut b.bv);
            for ((gq, g), bv) in b.gq.iter_mut().zip(&b.g).zip(&b.bv) {
                *gq = g + bv;
            }
        }
    }
    let mut lambda = lambda;
    for _ in 0..inner {
        for ((yk, zk), gk) in b.y.iter_mut().zip(&b.z).zip(&b.gq) {
            *yk = zk - lambda * gk;
        }
        poly.project(&b.y, &mut b.p, &mut b.proj);
        let mut step = 0.0f64;
        for ((dz, p), z) in b.dz.iter_mut().zip(&b.p).zip(&b.z) {
            *dz = p - z;
            step = step.max(dz.abs());
        }
        if step <= 1e-12 {
            break;
        }
        b.model.times(&b.dz, &mut b.bdz);
        let (slope, curv, dd) = (dot(&b.gq, &b.dz), dot(&b.dz, &b.bdz), dot(&b.dz, &b.dz));
        if slope >= 0.0 {
            break;
        }
        let alpha = if curv > 0.0 { (-slope / curv).min(1.0) } else { 1.0 };
        for ((z, dz), (bv, bdz)) in b.z.iter_mut().zip(&b.dz).zip(b.bv.iter_mut().zip(&b.bdz)) {
            *z += alpha * dz;
            *bv += alpha * bdz;
        }
        for ((gq, g), bv) in b.gq.iter_mut().zip(&b.g).zip(&b.bv) {
            *gq = g + bv;
        }
        lambda = if curv > 0.0 { dd / curv } else { 1e3 * lambda };
    }
    measure
}

impl Solver for Pqn {
    fn name(&self) -> &str {
        self.name
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let mut meter = Meter::start(budget);
        let t = problem.n_vars();
        if start.len() != t {
            let mut ws = problem.workspace();
            let why = format!("start plan of {} entries for {t} variables", start.len());
            return SolveReport::scored(problem, vec![0.0; t], Status::InvalidInput(why), meter.elapsed(), &mut ws);
        }
        let (memory, gram, scaling) = (self.settings.memory, self.settings.gram_face, self.settings.scaling);
        if self.buffers.as_ref().is_none_or(|b| b.horizon != t || b.model.cap != memory || b.model.gram != gram) {
            self.buffers = Some(Buffers::new(problem, memory, gram, scaling));
        }
        let st = self.settings.clone();
        let b = self.buffers.as_mut().expect("buffers were just made");
        b.model.scaling = scaling;
        let poly = SpeedPolytope::of(problem);
        let (mut evaluations, mut gradients) = (0, 0);
        let mut converged = t < 2;
        let mut stop: Option<Limit> = None;
        if t >= 2 {
            poly.speeds_of(&start[..t - 1], &mut b.y);
            let y = std::mem::take(&mut b.y);
            poly.project(&y, &mut b.r, &mut b.proj);
            b.y = y;
            b.prox = st.proximal;
            b.anchor.copy_from_slice(&b.r);
            b.smooth_on = st.smooth > 0.0;
            if b.smooth_on {
                // Memory of another size is made anew by its first value.
                let sw = b.smooth.get_or_insert_with(|| SmoothWorkspace::new(problem, st.smooth, st.smooth_load));
                (sw.eps, sw.eps_load) = (st.smooth, st.smooth_load);
            }
            let phases = if b.smooth_on && st.polish { 2 } else { 1 };
            for phase in 0..phases {
                if phase == 1 {
                    if stop.is_some() {
                        break;
                    }
                    // The polish: the true `J` from the smooth phase's best iterate.
                    b.smooth_on = false;
                    b.r.copy_from_slice(&b.best);
                }
                (converged, stop) = descend(problem, &poly, b, &st, &mut meter, &mut evaluations, &mut gradients);
            }
        }
        finish(problem, &poly, &b.best, (converged, stop), &meter, evaluations, gradients)
    }
}

/// Projected quasi-Newton iterations from `b.r` on the objective of the current phase
/// (`b.smooth_on`) until convergence, a stall or the budget: `(converged, stop)`. The best
/// iterate of the phase is left in `b.best`.
fn descend(
    problem: &Problem,
    poly: &SpeedPolytope,
    b: &mut Buffers,
    st: &PqnSettings,
    meter: &mut Meter,
    evaluations: &mut usize,
    gradients: &mut usize,
) -> (bool, Option<Limit>) {
    let mut stop: Option<Limit> = None;
    let mut f = eval_f(problem, poly, b);
    *evaluations += 1;
    *gradients += 1;
    b.best.copy_from_slice(&b.r);
    let mut best_f = f;
    b.stall.reset(st.stall_window, st.stall_tol);
    b.recent.clear();
    let first = stationarity(poly, b);
    let lambda0 = if first > 0.0 { 1.0 / first } else { 1.0 };
    b.model.clear(1.0 / lambda0);
    let mut converged = first <= st.tol;
    while !converged {
        if let Err(limit) = meter.next_iteration() {
            stop = Some(limit);
            break;
        }
        let lambda = 1.0 / b.model.theta;
        if model_step(poly, b, st.inner, lambda) <= st.tol {
            converged = true;
            break;
        }
        let mut gd = 0.0;
        for (((d, z), r), g) in b.d.iter_mut().zip(&b.z).zip(&b.r).zip(&b.g) {
            *d = z - r;
            gd += g * *d;
        }
        if gd >= 0.0 {
            if b.model.len == 0 {
                converged = true;
                break;
            }
            // The model lost its way: forget it and take a gradient step.
            b.model.clear(b.model.theta);
            continue;
        }
        let worst = b.recent.iter().fold(f, |m, v| m.max(*v));
        let mut alpha = 1.0;
        let accepted = loop {
            for ((x, r), d) in b.trial.iter_mut().zip(&b.r).zip(&b.d) {
                *x = r + alpha * d;
            }
            let v = trial_value(problem, poly, b);
            *evaluations += 1;
            if v.is_finite() && v <= worst + st.armijo * alpha * gd {
                break Some(v);
            }
            if alpha < 1e-10 {
                break None;
            }
            if let Err(limit) = meter.check_time() {
                stop = Some(limit);
                break None;
            }
            let rise = if v.is_finite() { v - f } else { f64::INFINITY };
            let a_q = -0.5 * gd * alpha * alpha / (rise - gd * alpha);
            alpha = if a_q.is_finite() && a_q >= 0.1 * alpha && a_q <= 0.5 * alpha { a_q } else { 0.5 * alpha };
        };
        if accepted.is_some() {
            trial_gradient(problem, b);
            *gradients += 1;
        }
        let Some(v) = accepted else {
            if stop.is_none() && b.model.len > 0 {
                // No gain along the model's direction: retry from a gradient step.
                b.model.clear(b.model.theta);
                continue;
            }
            break;
        };
        for (((sk, yk), (x, r)), (gn, g)) in
            b.sk.iter_mut().zip(b.yk.iter_mut()).zip(b.trial.iter().zip(&b.r)).zip(b.g_trial.iter().zip(&b.g))
        {
            *sk = x - r;
            *yk = gn - g;
        }
        let (sk, yk) = (std::mem::take(&mut b.sk), std::mem::take(&mut b.yk));
        b.model.push(&sk, &yk);
        b.sk = sk;
        b.yk = yk;
        std::mem::swap(&mut b.r, &mut b.trial);
        std::mem::swap(&mut b.g, &mut b.g_trial);
        f = v;
        if b.recent.len() + 1 >= st.nonmonotone {
            b.recent.pop_front();
        }
        if st.nonmonotone > 1 {
            b.recent.push_back(v);
        }
        if f < best_f {
            best_f = f;
            b.best.copy_from_slice(&b.r);
        }
        if b.stall.stalled(meter.iterations(), best_f) {
            break;
        }
    }
    (converged, stop)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Stream;
    use approx::assert_relative_eq;

    /// `B` as a dense matrix, by the BFGS update applied pair by pair to `theta I` (the
    /// recursive form the compact one must equal, with the final `theta`).
    fn dense_bfgs(pairs: &[(Vec<f64>, Vec<f64>)], theta: f64) -> Vec<Vec<f64>> {
        let n = pairs[0].0.len();
        let mut b: Vec<Vec<f64>> = (0..n).map(|i| (0..n).map(|j| if i == j { theta } else { 0.0 }).collect()).collect();
        for (s, y) in pairs {
            let bs: Vec<f64> = b.iter().map(|row| dot(row, s)).collect();
            let (sbs, ys) = (dot(s, &bs), dot(y, s));
            for i in 0..n {
                for j in 0..n {
                    b[i][j] += -bs[i] * bs[j] / sbs + y[i] * y[j] / ys;
                }
            }
        }
        b
    }

    fn random_pairs(rng: &mut Stream, n: usize, k: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
        // y = A s for a fixed positive definite A, so every curvature is positive.
        let a: Vec<Vec<f64>> =
            (0..n).map(|i| (0..n).map(|j| if i == j { 2.0 + i as f64 } else { 0.3 / (1.0 + (i + j) as f64) }).collect()).collect();
        (0..k)
            .map(|_| {
                let s: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
                let y: Vec<f64> = a.iter().map(|row| dot(row, &s)).collect();
                (s, y)
            })
            .collect()
    }

    #[test]
    fn compact_product_equals_the_recursive_bfgs_update() {
        let mut rng = Stream::new(3, "pqn-compact");
        let n = 7;
        for (k, scaling) in (1..=4).flat_map(|k| [(k, Scaling::Gradient), (k, Scaling::Step)]) {
            let pairs = random_pairs(&mut rng, n, k);
            let mut m = Model::new(n, 4, false, scaling);
            m.clear(1.0);
            for (s, y) in &pairs {
                assert!(m.push(s, y));
            }
            // The scaling of the newest pair, by its own formula.
            let (s, y) = pairs.last().expect("k >= 1 pairs");
            let want = match scaling {
                Scaling::Gradient => dot(y, y) / dot(s, y),
                Scaling::Step => dot(s, y) / dot(s, s),
            };
            assert_relative_eq!(m.theta, want, max_relative = 1e-14);
            let dense = dense_bfgs(&pairs, m.theta);
            let v: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
            let mut out = vec![0.0; n];
            m.times(&v, &mut out);
            for (i, row) in dense.iter().enumerate() {
                let want = dot(row, &v);
                assert!((out[i] - want).abs() <= 1e-10 * (1.0 + want.abs()), "k {k}, row {i}: {} vs {want}", out[i]);
            }
        }
    }

    #[test]
    fn a_full_ring_keeps_the_last_pairs() {
        // Seven pairs into a memory of three: the slots are reused and the inner products
        // kept per slot must follow, so `B` is the BFGS update of the last three pairs.
        let mut rng = Stream::new(5, "pqn-ring");
        let n = 6;
        let pairs = random_pairs(&mut rng, n, 7);
        let mut m = Model::new(n, 3, true, Scaling::Gradient);
        m.clear(1.0);
        for (s, y) in &pairs {
            assert!(m.push(s, y));
        }
        let dense = dense_bfgs(&pairs[4..], m.theta);
        let v: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
        let mut out = vec![0.0; n];
        m.times(&v, &mut out);
        for (i, row) in dense.iter().enumerate() {
            let want = dot(row, &v);
            assert!((out[i] - want).abs() <= 1e-10 * (1.0 + want.abs()), "row {i}: {} vs {want}", out[i]);
        }
    }

    #[test]
    fn dot_equals_the_plain_sum() {
        // Lengths around the four-lane chunks, against the sum of products in order.
        let mut rng = Stream::new(6, "pqn-dot");
        for n in 0..11 {
            let a: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
            let b: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            assert!((dot(&a, &b) - plain).abs() <= 1e-15, "n {n}");
        }
    }

    #[test]
    fn reduced_step_solves_the_face_system() {
        let mut rng = Stream::new(4, "pqn-reduced");
        let n = 9;
        let pairs = random_pairs(&mut rng, n, 3);
        // Both ways of summing the middle matrix, each on every face.
        for gram in [false, true] {
            let mut m = Model::new(n, 3, gram, Scaling::Gradient);
            m.clear(1.0);
            for (s, y) in &pairs {
                m.push(s, y);
            }
            let dense = dense_bfgs(&pairs, m.theta);
            check_faces(&mut m, &dense, &mut rng);
        }
    }

    fn check_faces(m: &mut Model, dense: &[Vec<f64>], rng: &mut Stream) {
        let n = dense.len();
        // Summed over the blocks (few of length 1), and from W'W less the fixed and joined
        // speeds (most of length 1), a fixed speed at either end or not.
        let faces: [&[(usize, usize)]; 4] = [
            &[(0, 2), (3, 4), (5, 9)],
            &[(0, 1), (1, 2), (3, 4), (4, 6), (6, 7), (7, 8)],
            &[(1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 7), (7, 9)],
            &[(0, 1), (1, 2), (2, 3), (3, 4), (4, 5), (5, 6), (6, 7), (7, 8), (8, 9)],
        ];
        for blocks in faces {
            let alone = blocks.iter().filter(|b| b.1 == b.0 + 1).count();
            assert_eq!(2 * alone > n, blocks.len() > 3, "the faces take both routes");
            check_reduced_step(m, dense, blocks, rng);
        }
    }

    fn check_reduced_step(m: &mut Model, dense: &[Vec<f64>], blocks: &[(usize, usize)], rng: &mut Stream) {
        let n = dense.len();
        let grad: Vec<f64> = (0..n).map(|_| rng.uniform() - 0.5).collect();
        let mut dir = vec![1.0; n];
        assert!(m.reduced_step(blocks, &grad, &mut dir));
        // Z'BZ p = -Z'g by direct elimination on the dense matrix.
        let nb = blocks.len();
        let mut zbz = vec![0.0; nb * nb];
        let mut rhs = vec![0.0; nb];
        for (a, ba) in blocks.iter().enumerate() {
            rhs[a] = -grad[ba.0..ba.1].iter().sum::<f64>();
            for (c, bc) in blocks.iter().enumerate() {
                zbz[a * nb + c] = (ba.0..ba.1).map(|i| (bc.0..bc.1).map(|j| dense[i][j]).sum::<f64>()).sum();
            }
        }
        assert!(solve_dense(&mut zbz, nb, &mut rhs));
        for (a, ba) in blocks.iter().enumerate() {
            for d in &dir[ba.0..ba.1] {
                assert!((d - rhs[a]).abs() <= 1e-10 * (1.0 + rhs[a].abs()), "block {a}: {d} vs {}", rhs[a]);
            }
        }
        let mut next = 0;
        for b in blocks {
            assert!(dir[next..b.0].iter().all(|d| *d == 0.0), "outside the blocks");
            next = b.1;
        }
        assert!(dir[next..].iter().all(|d| *d == 0.0), "outside the blocks");
    }

    #[test]
    fn free_blocks_of_a_hand_face() {
        let poly = SpeedPolytope { r0: 1.0, r_min: 0.5, r_max: 2.0, u_min: -0.2, u_max: 0.1 };
        // r1 = r0 + u_max (hangs from r0: fixed), r2 free, r3 = r2 + u_max (joined), r4 on
        // r_max... then r5 free again, r6 = r5 - 0.2 (joined).
        let c = [1.1, 1.15, 1.25, 2.0, 1.9, 1.7];
        let mut blocks = Vec::new();
        free_blocks(&poly, &c, 1e-12, &mut blocks);
        assert_eq!(blocks, vec![(1, 3), (4, 6)]);
    }

    #[test]
    fn settings_out_of_range_are_named() {
        for (field, value) in [
            ("tol", serde_json::json!(0.0)),
            ("memory", serde_json::json!(0)),
            ("nonmonotone", serde_json::json!(0)),
            ("armijo", serde_json::json!(1.0)),
        ] {
            let mut s = crate::solvers::Settings::new();
            s.insert(field.into(), value);
            let e = Pqn::from_settings(&s).unwrap_err().to_string();
            assert!(e.contains(&format!("solver.pqn-speed.{field}")), "{field}: {e}");
        }
    }
}
