//! The extended Kalman filter on the LCV step model (DESIGN.md section 4).
//!
//! The belt speed is a known input, so the step model acts on each material separately:
//! the filter keeps one `m x m` covariance block per material and never forms the dense
//! `(n m)^2` covariance. Per material and step:
//! - predict: `xt = L(r) x + e phi_hat` (transport, infeed with entry vector `e`), then the
//!   stations' proportional picking; `P <- J L P L^T J^T + J e e^T J^T V + Q`, with `J`
//!   the picking Jacobian at the estimate (`p I + gamma xt 1^T / l^2` on a saturated
//!   station's volumes, zero rows on one that takes everything), `V` the infeed variance,
//!   `Q` diagonal: `process_var + process_var_per_unit x_j`, plus
//!   `pick_var_per_unit * picked_j` on station volumes, `interpolation_var f (1-f) xt_j`
//!   (the interpolated shift splits what moves whole) and `infeed_var_per_unit e_j phi`
//!   (items arrive as a Poisson stream). `L P L^T` costs `O(m^2)` (two
//!   entries per row of `L`), each station `O(|alpha| m)`.
//! - update with the `lambda` visible volumes (`H` selects rows): `S = H P H^T + R`
//!   (Cholesky), `K = P H^T S^-1`, Joseph form
//!   `P <- (I - K H) P (I - K H)^T + K R K^T` (`O(m^2 lambda)`), then symmetrised, with
//!   negative round-off on the diagonal set to 0. `R` is diagonal:
//!   `measurement_var + measurement_var_per_unit * max(Hx, 0)`.
//! - the infeed of the step is estimated jointly: it is the same value in every volume it
//!   entered, so its posterior is `phi_hat + V (H J e)^T S^-1 (z - H x)`.
//!
//! An update whose `S` is not positive definite or whose gain is not finite is refused
//! (counted), so a NaN never reaches the estimate or the covariance.

use nalgebra::{DMatrixView, DMatrixViewMut};

use crate::formulation::EstimationSpec;
use crate::model::{InfeedMode, Model};

/// The filter's state and all its working memory (allocated once).
#[derive(Clone, Debug)]
pub struct Ekf {
    model: Model,
    noise: EstimationSpec,
    n: usize,
    m: usize,
    x: Vec<f64>,
    /// Per material an `m x m` row-major block.
    p: Vec<f64>,
    tmp: Vec<f64>,
    sumrow: Vec<f64>,
    entry: Vec<f64>,
    infeed_prior: Vec<f64>,
    infeed_var: Vec<f64>,
    infeed_post: Vec<f64>,
    /// Poisson arrival variance per unit entering, per material (units^2 per unit).
    arrival_var: Vec<f64>,
    // update scratch (sized for the largest window)
    s: Vec<f64>,
    s0: Vec<f64>,
    aa: Vec<f64>,
    bb: Vec<f64>,
    kt: Vec<f64>,
    hp: Vec<f64>,
    y: Vec<f64>,
    rdiag: Vec<f64>,
    g: Vec<f64>,
}

impl Ekf {
    /// A filter for `model` starting at `x0` (material-major `n*m`) with variance `var0`
    /// on every volume, for windows of up to `max_lambda` volumes.
    pub fn new(model: &Model, noise: &EstimationSpec, x0: &[f64], var0: f64, max_lambda: usize) -> Self {
        let (n, m) = (model.n_materials(), model.n_volumes());
        let mut p = vec![0.0; n * m * m];
        for i in 0..n {
            for j in 0..m {
                p[i * m * m + j * m + j] = var0;
            }
        }
        let l = max_lambda.max(1);
        Ekf {
            model: model.clone(),
            noise: noise.clone(),
            n,
            m,
            x: x0.to_vec(),
            p,
            tmp: vec![0.0; 2 * m],
            sumrow: vec![0.0; m],
            entry: vec![0.0; n * m],
            infeed_prior: vec![0.0; n],
            infeed_var: vec![0.0; n],
            infeed_post: vec![0.0; n],
            arrival_var: vec![noise.infeed_var_per_unit.unwrap_or(1.0); n],
            s: vec![0.0; l * l],
            s0: vec![0.0; l * l],
            aa: vec![0.0; 2 * l * m],
            bb: vec![0.0; 2 * l * m],
            kt: vec![0.0; l * m],
            hp: vec![0.0; l * m],
            y: vec![0.0; l],
            rdiag: vec![0.0; l],
            g: vec![0.0; l],
        }
    }

    /// Sets the arrival variance per unit entering of each material (default
    /// `[estimation] infeed_var_per_unit`, or 1).
    pub fn set_arrival_var(&mut self, v: &[f64]) {
        self.arrival_var.copy_from_slice(v);
    }

    /// Sets the infeed estimate (per material, per-step units) reported before the first
    /// update, e.g. the long-run mean.
    pub fn set_infeed(&mut self, phi: &[f64]) {
        self.infeed_post.copy_from_slice(phi);
    }

    /// The estimate (material-major `n*m`, units).
    pub fn x(&self) -> &[f64] {
        &self.x
    }

    /// The covariance block of material `i` (`m x m`, row-major, units^2).
    pub fn covariance(&self, i: usize) -> &[f64] {
        &self.p[i * self.m * self.m..(i + 1) * self.m * self.m]
    }

    /// The covariance block of material `i`, writable (to set a known prior; keep it
    /// symmetric positive semidefinite).
    pub fn covariance_mut(&mut self, i: usize) -> &mut [f64] {
        &mut self.p[i * self.m * self.m..(i + 1) * self.m * self.m]
    }

    /// Diagonal of the covariance (material-major `n*m`, units^2).
    pub fn variance(&self) -> Vec<f64> {
        let mut v = vec![0.0; self.n * self.m];
        self.variance_into(&mut v);
        v
    }

    /// [`Ekf::variance`] into `out` (`n*m`), without allocating.
    pub fn variance_into(&self, out: &mut [f64]) {
        let m = self.m;
        for (k, o) in out.iter_mut().enumerate() {
            *o = self.p[(k / m) * m * m + (k % m) * m + k % m];
        }
    }

    /// The infeed estimate of the last step (per material, per-step units).
    pub fn infeed(&self) -> &[f64] {
        &self.infeed_post
    }

    /// Predicts one step at speed `r` with the forecast infeed `phi` and its variance
    /// `phi_var` (per material, per-step units and their squares).
    pub fn predict(&mut self, r: f64, phi: &[f64], phi_var: &[f64]) {
        let (m, n) = (self.m, self.n);
        let r = r.clamp(0.0, m as f64);
        let s = (r.floor() as usize).min(m);
        let f = if s >= m { 0.0 } else { r - s as f64 };
        let w = 1.0 - f;
        let metered = self.model.belt.infeed_mode == InfeedMode::Metered;
        for i in 0..n {
            let mm = m * m;
            let p = &mut self.p[i * mm..(i + 1) * mm];
            let x = &mut self.x[i * m..(i + 1) * m];
            let e = &mut self.entry[i * m..(i + 1) * m];
            // Entry vector: coefficient of the upstream density in each volume.
            let per_unit = if metered {
                if r > 0.0 {
                    1.0 / r
                } else {
                    0.0
                }
            } else {
                1.0
            };
            for (j, v) in e.iter_mut().enumerate() {
                *v = per_unit
                    * if j < s {
                        1.0
                    } else if j == s {
                        f
                    } else {
                        0.0
                    };
            }
            if metered && r == 0.0 {
                e[0] = 1.0;
            }
            // Mean: transport and infeed.
            self.sumrow.copy_from_slice(x);
            let src = &self.sumrow;
            for j in 0..m {
                let a = if j >= s { w * src[j - s] } else { 0.0 };
                let b = if j > s { f * src[j - s - 1] } else { 0.0 };
                x[j] = a + b + e[j] * phi[i];
            }
            // Covariance P <- L P L^T in one in-place pass from the last row up: row j of
            // the result reads only rows j-s and j-s-1 (not yet overwritten), combined as
            // C = w P_{j-s} + f P_{j-s-1}, then shifted along the row: w C[k-s] + f C[k-s-1].
            let (c, new) = self.tmp.split_at_mut(m);
            let new = &mut new[..m];
            for j in (0..m).rev() {
                if j < s {
                    p[j * m..(j + 1) * m].fill(0.0);
                    continue;
                }
                let len = m - s;
                let ra = j - s;
                if j > s && f > 0.0 {
                    let (head, tail) = p.split_at(ra * m);
                    let (pb, pa) = (&head[(ra - 1) * m..(ra - 1) * m + len], &tail[..len]);
                    for ((o, a), b) in c[..len].iter_mut().zip(pa).zip(pb) {
                        *o = w * a + f * b;
                    }
                } else {
                    for (o, a) in c[..len].iter_mut().zip(&p[ra * m..ra * m + len]) {
                        *o = w * a;
                    }
                }
                new[..s].fill(0.0);
                new[s] = w * c[0];
                if f > 0.0 {
                    for ((o, a), b) in new[s + 1..].iter_mut().zip(&c[1..len]).zip(&c[..len - 1]) {
                        *o = w * a + f * b;
                    }
                } else {
                    for (o, a) in new[s + 1..].iter_mut().zip(&c[1..len]) {
                        *o = w * a;
                    }
                }
                p[j * m..(j + 1) * m].copy_from_slice(new);
            }
            // Interpolation (discrete items move whole) and arrival (Poisson) noise.
            let interp = self.noise.interpolation_var * f * (1.0 - f);
            let arrival = self.arrival_var[i] * phi[i].max(0.0);
            for j in 0..m {
                p[j * m + j] += interp * x[j].max(0.0) + arrival * e[j];
            }
            // Infeed variance (rank one).
            let var = phi_var[i].max(0.0);
            if var > 0.0 {
                let last = e.iter().rposition(|v| *v != 0.0).map_or(0, |k| k + 1);
                for a in 0..last {
                    for b in 0..last {
                        p[a * m + b] += var * e[a] * e[b];
                    }
                }
            }
            self.infeed_prior[i] = phi[i];
            self.infeed_var[i] = var;
            self.infeed_post[i] = phi[i];
            // Picking, station by station.
            for st in self.model.belt.stations.iter().filter(|st| st.material == i) {
                let (lo, hi, gamma) = (st.first, st.end, st.capacity);
                let load: f64 = x[lo..hi].iter().sum();
                let qp = self.noise.pick_var_per_unit;
                if load > gamma && load > 0.0 {
                    let keep = 1.0 - gamma / load;
                    let c = gamma / (load * load);
                    // Rows: new_j = keep P_j + c xt_j sum_{k in alpha} P_k.
                    self.sumrow.fill(0.0);
                    for k in lo..hi {
                        for (o, v) in self.sumrow.iter_mut().zip(&p[k * m..(k + 1) * m]) {
                            *o += v;
                        }
                    }
                    for j in lo..hi {
                        let cj = c * x[j];
                        for (o, v) in p[j * m..(j + 1) * m].iter_mut().zip(&self.sumrow) {
                            *o = keep * *o + cj * v;
                        }
                    }
                    // Columns, the same.
                    for a in 0..m {
                        let row = &mut p[a * m..(a + 1) * m];
                        let sc: f64 = row[lo..hi].iter().sum();
                        for j in lo..hi {
                            row[j] = keep * row[j] + c * x[j] * sc;
                        }
                    }
                    let se: f64 = e[lo..hi].iter().sum();
                    for j in lo..hi {
                        e[j] = keep * e[j] + c * x[j] * se;
                    }
                    for j in lo..hi {
                        p[j * m + j] += qp * gamma * x[j] / load;
                        x[j] *= keep;
                    }
                } else {
                    for j in lo..hi {
                        p[j * m..(j + 1) * m].fill(0.0);
                    }
                    for a in 0..m {
                        p[a * m + lo..a * m + hi].fill(0.0);
                    }
                    for j in lo..hi {
                        p[j * m + j] += qp * x[j];
                        x[j] = 0.0;
                        e[j] = 0.0;
                    }
                }
            }
            for j in 0..m {
                p[j * m + j] += self.noise.process_var + self.noise.process_var_per_unit * x[j].max(0.0);
            }
        }
    }

    /// Updates with `z` (material-major `n * lambda`) of volumes `first..first+lambda`.
    /// Returns the number of materials whose update was refused (not positive definite or
    /// not finite); their estimate and covariance are left as predicted.
    pub fn update(&mut self, first: usize, lambda: usize, z: &[f64]) -> usize {
        let (m, n) = (self.m, self.n);
        assert!(first + lambda <= m && lambda * lambda <= self.s.len(), "window larger than the filter was sized for");
        let mut refused = 0;
        for i in 0..n {
            let zi = &z[i * lambda..(i + 1) * lambda];
            if zi.iter().any(|v| !v.is_finite()) {
                refused += 1;
                continue;
            }
            let mm = m * m;
            let p = &mut self.p[i * mm..(i + 1) * mm];
            let x = &mut self.x[i * m..(i + 1) * m];
            let l = lambda;
            // R and S = H P H^T + R.
            for a in 0..l {
                self.rdiag[a] = (self.noise.measurement_var + self.noise.measurement_var_per_unit * x[first + a].max(0.0)).max(1e-12);
                self.y[a] = zi[a] - x[first + a];
                for b in 0..l {
                    self.s[a * l + b] = p[(first + a) * m + first + b];
                }
                self.s[a * l + a] += self.rdiag[a];
            }
            self.s0[..l * l].copy_from_slice(&self.s[..l * l]);
            // Cholesky in place (lower triangle).
            let s = &mut self.s[..l * l];
            let mut ok = true;
            for a in 0..l {
                for b in 0..=a {
                    let mut v = s[a * l + b];
                    for k in 0..b {
                        v -= s[a * l + k] * s[b * l + k];
                    }
                    if a == b {
                        if !(v > 0.0 && v.is_finite()) {
                            ok = false;
                            break;
                        }
                        s[a * l + a] = v.sqrt();
                    } else {
                        s[a * l + b] = v / s[b * l + b];
                    }
                }
                if !ok {
                    break;
                }
            }
            if !ok {
                refused += 1;
                continue;
            }
            // HP (copy of the visible rows) and K^T = S^-1 HP by two triangular solves.
            self.hp[..l * m].copy_from_slice(&p[first * m..(first + l) * m]);
            let kt = &mut self.kt[..l * m];
            kt.copy_from_slice(&self.hp[..l * m]);
            for a in 0..l {
                for b in 0..a {
                    let c = s[a * l + b];
                    let (done, rest) = kt.split_at_mut(a * m);
                    for (o, v) in rest[..m].iter_mut().zip(&done[b * m..(b + 1) * m]) {
                        *o -= c * v;
                    }
                }
                let d = 1.0 / s[a * l + a];
                kt[a * m..(a + 1) * m].iter_mut().for_each(|v| *v *= d);
            }
            for a in (0..l).rev() {
                for b in a + 1..l {
                    let c = s[b * l + a];
                    let (head, tail) = kt.split_at_mut(b * m);
                    for (o, v) in head[a * m..(a + 1) * m].iter_mut().zip(&tail[..m]) {
                        *o -= c * v;
                    }
                }
                let d = 1.0 / s[a * l + a];
                kt[a * m..(a + 1) * m].iter_mut().for_each(|v| *v *= d);
            }
            if kt.iter().any(|v| !v.is_finite()) {
                refused += 1;
                continue;
            }
            // S^-1 y for the infeed posterior.
            let y = &mut self.g[..l];
            y.copy_from_slice(&self.y[..l]);
            for a in 0..l {
                let mut v = y[a];
                for b in 0..a {
                    v -= s[a * l + b] * y[b];
                }
                y[a] = v / s[a * l + a];
            }
            for a in (0..l).rev() {
                let mut v = y[a];
                for b in a + 1..l {
                    v -= s[b * l + a] * y[b];
                }
                y[a] = v / s[a * l + a];
            }
            let e = &self.entry[i * m..(i + 1) * m];
            let ey: f64 = (0..l).map(|a| e[first + a] * y[a]).sum();
            self.infeed_post[i] = (self.infeed_prior[i] + self.infeed_var[i] * ey).max(0.0);
            // Mean.
            for a in 0..l {
                let ya = self.y[a];
                for (o, k) in x.iter_mut().zip(&kt[a * m..(a + 1) * m]) {
                    *o += k * ya;
                }
            }
            // Joseph form (I - KH) P (I - KH)^T + K R K^T, expanded with S = H P H^T + R:
            // P - (HP)^T K^T + K D, D = S K^T - HP (zero for the exact gain; kept, so a
            // rounded gain still gives the Joseph form's covariance). One GEMM of
            // m x 2 lambda x m: P += [HP; K^T]^T [-K^T; D].
            {
                let (aa, bb) = (&mut self.aa[..2 * l * m], &mut self.bb[..2 * l * m]);
                aa[..l * m].copy_from_slice(&self.hp[..l * m]);
                aa[l * m..].copy_from_slice(kt);
                let (neg_kt, d) = bb.split_at_mut(l * m);
                for (o, v) in neg_kt.iter_mut().zip(kt.iter()) {
                    *o = -v;
                }
                d.copy_from_slice(&self.hp[..l * m]);
                let mut dv = DMatrixViewMut::from_slice_with_strides_mut(d, l, m, m, 1);
                let s0 = DMatrixView::from_slice(&self.s0[..l * l], l, l);
                let ktv = DMatrixView::from_slice_with_strides(kt, l, m, m, 1);
                dv.gemm(1.0, &s0, &ktv, -1.0);
                let av = DMatrixView::from_slice_with_strides(aa, m, 2 * l, 1, m);
                let bv = DMatrixView::from_slice_with_strides(bb, 2 * l, m, m, 1);
                // `p` read column-major is P^T = P; the result read back row-major is the
                // transpose of the (symmetric) update.
                let mut pv = DMatrixViewMut::from_slice(p, m, m);
                if m < 2 * NB {
                    pv.gemm(1.0, &av, &bv, 1.0);
                } else {
                    // The result is symmetric: only blocks on and above the block diagonal of
                    // the view (on and below it in `p`'s row-major order), then mirrored.
                    for r0 in (0..m).step_by(NB) {
                        let rb = NB.min(m - r0);
                        for c0 in (r0..m).step_by(NB) {
                            let cb = NB.min(m - c0);
                            pv.view_mut((r0, c0), (rb, cb)).gemm(1.0, &av.rows(r0, rb), &bv.columns(c0, cb), 1.0);
                        }
                    }
                }
            }
            if m < 2 * NB {
                symmetrise(p, m);
            } else {
                mirror_lower(p, m);
            }
            if self.noise.clamp_nonnegative {
                x.iter_mut().for_each(|v| *v = v.max(0.0));
            }
        }
        refused
    }
}

/// Block size of the blocked symmetric update.
const NB: usize = 128;

/// After the blocked update (fresh blocks on and below the block diagonal of row-major
/// `p`): copies them above, averages within diagonal blocks, clears negative diagonal round-off.
fn mirror_lower(p: &mut [f64], m: usize) {
    for bi in (0..m).step_by(NB) {
        for bj in (bi..m).step_by(NB) {
            for a in bi..(bi + NB).min(m) {
                for b in (a + 1).max(bj)..(bj + NB).min(m) {
                    let v = if bi == bj { 0.5 * (p[a * m + b] + p[b * m + a]) } else { p[b * m + a] };
                    p[a * m + b] = v;
                    p[b * m + a] = v;
                }
            }
        }
    }
    for a in 0..m {
        if p[a * m + a] < 0.0 {
            p[a * m + a] = 0.0;
        }
    }
}

/// `P <- (P + P^T) / 2` in cache blocks, and negative round-off on the diagonal set to 0.
fn symmetrise(p: &mut [f64], m: usize) {
    const B: usize = 32;
    for bi in (0..m).step_by(B) {
        for bj in (bi..m).step_by(B) {
            for a in bi..(bi + B).min(m) {
                for b in (a + 1).max(bj)..(bj + B).min(m) {
                    let v = 0.5 * (p[a * m + b] + p[b * m + a]);
                    p[a * m + b] = v;
                    p[b * m + a] = v;
                }
            }
        }
    }
    for a in 0..m {
        if p[a * m + a] < 0.0 {
            p[a * m + a] = 0.0;
        }
    }
}
