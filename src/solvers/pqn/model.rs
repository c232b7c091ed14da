//! The limited-memory BFGS model of `pqn-speed` in compact form (Byrd, Nocedal and
//! Schnabel, 1994), and its minimiser on a face of the speed polytope.

use super::{Scaling, MAX_MEMORY};

/// The compact limited-memory BFGS matrix `B = theta I - W K^{-1} W'`, `W = [Y, theta S]`,
/// `K = [[-D, L'], [L, theta S'S]]` (`D` the curvatures `s_i . y_i`, `L` the strictly lower
/// part of `S'Y`), with `K` factored once per iteration. Pairs oldest first in a ring.
#[derive(Clone, Debug)]
pub(super) struct Model {
    n: usize,
    pub(super) cap: usize,
    /// Ring of pairs: `s` and `y` of slot `i` at `i * n..(i + 1) * n`.
    s: Vec<f64>,
    y: Vec<f64>,
    /// Slots in age order (oldest first), `len` of them in use.
    order: Vec<usize>,
    pub(super) len: usize,
    pub(super) theta: f64,
    /// Inner products between the stored pairs by slot (`cap` square, row-major):
    /// `sy[a * cap + b] = s_a . y_b`, `ss[a * cap + b] = s_a . s_b`; updated by one row and
    /// column per new pair, so a refactorisation costs `O(len^2)` instead of `O(len^2 n)`.
    sy: Vec<f64>,
    ss: Vec<f64>,
    /// `yy[a * cap + b] = y_a . y_b` (the `Y'Y` block of `W'W`, for the reduced solves
    /// with `gram`).
    yy: Vec<f64>,
    /// Whether the face step sums its middle matrix by [`Model::reduced_step_gram`].
    pub(super) gram: bool,
    /// How `theta` follows the newest pair.
    pub(super) scaling: Scaling,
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
    pub(super) fn new(n: usize, cap: usize, gram: bool, scaling: Scaling) -> Self {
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

    pub(super) fn clear(&mut self, theta: f64) {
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
    pub(super) fn push(&mut self, s: &[f64], y: &[f64]) -> bool {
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
    pub(super) fn times(&mut self, v: &[f64], out: &mut [f64]) {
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
    pub(super) fn reduced_step(&mut self, blocks: &[(usize, usize)], grad: &[f64], dir: &mut [f64]) -> bool {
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
pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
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
}
