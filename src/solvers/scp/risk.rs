//! The risk term of `scp-risk`: the standard deviation of the plan's value under the
//! uncertainty of the start estimate (`Instance::start_variance`, the filter's
//! covariance diagonal), to first order.
//!
//! With `x0 ~ N(x_hat, diag(v))`, `J(r, x0) ≈ J(r, x_hat) + lambda(r)' (x0 - x_hat)`, so
//! `std J = |sigma ⊙ lambda(r)|_2`, `sigma = sqrt(v)`. `lambda = dJ/dx0` is taken by
//! forward differences on the true model (one rollout per uncertain entry) and its
//! change with the speeds, `H = d(sigma ⊙ lambda)/dr`, by differences over a few blocks
//! of consecutive steps (each block's derivative spread evenly over its steps). The
//! subproblem then maximises `value - kappa * |sigma ⊙ lambda + H d|_2`, a second-order
//! cone (see `formulations/CONVEX.md`).

#![allow(clippy::needless_range_loop)] // index-heavy numeric code reads clearer with indices

use super::lin::Nominal;
use super::subproblem::RiskTerm;
use crate::model::Workspace;
use crate::mpc::Problem;

/// Number of blocks of steps over which the speed derivative of `lambda` is taken.
pub const BLOCKS: usize = 5;

/// Uncertain entries of the start (positive variance).
fn uncertain(p: &Problem) -> Vec<(usize, f64)> {
    p.instance
        .start_variance
        .as_ref()
        .map_or(Vec::new(), |v| v.iter().enumerate().filter(|(_, x)| **x > 0.0).map(|(j, x)| (j, x.sqrt())).collect())
}

/// Rows of the risk cone (one per uncertain start entry).
pub fn rows(p: &Problem) -> usize {
    uncertain(p).len()
}

/// Value of the speeds `r` (no clamping: `r` must be in `[0, m]`) from start `x0`.
fn value_at(p: &Problem, x0: &[f64], r: &[f64], ws: &mut Workspace) -> f64 {
    let model = &p.instance.model;
    let n = model.n_materials();
    ws.x.copy_from_slice(x0);
    let mut total = 0.0;
    for (l, q) in p.inflow().chunks_exact(n).enumerate() {
        total += ws.step(model, r[l], q);
    }
    if let Some(w) = &p.instance.terminal {
        total += w.iter().zip(&ws.x).map(|(a, b)| a * b).sum::<f64>();
    }
    total
}

/// `sigma ⊙ dJ/dx0` at speeds `r`, by forward differences.
fn scaled_gradient(p: &Problem, r: &[f64], unc: &[(usize, f64)], ws: &mut Workspace, out: &mut Vec<f64>) {
    let mut x0 = p.instance.start.x.clone();
    let base = value_at(p, &x0, r, ws);
    out.clear();
    for &(j, sig) in unc {
        let h = 1e-6 * (1.0 + x0[j].abs());
        x0[j] += h;
        let v = value_at(p, &x0, r, ws);
        x0[j] = p.instance.start.x[j];
        out.push(sig * (v - base) / h);
    }
}

/// Standard deviation of the value of speeds `r` to first order ($).
pub fn std_of(p: &Problem, r: &[f64], ws: &mut Workspace) -> f64 {
    let unc = uncertain(p);
    let mut g = Vec::new();
    scaled_gradient(p, r, &unc, ws, &mut g);
    g.iter().map(|v| v * v).sum::<f64>().sqrt()
}

/// The risk term at the nominal speeds.
pub fn term(p: &Problem, nom: &Nominal, kappa: f64, ws: &mut Workspace) -> RiskTerm {
    let unc = uncertain(p);
    let t = nom.r.len();
    let nd = t.saturating_sub(1);
    let mut g0 = Vec::new();
    scaled_gradient(p, &nom.r, &unc, ws, &mut g0);
    let mut h = vec![0.0; unc.len() * nd];
    let b = &p.instance.model.belt;
    let per = nd.div_ceil(BLOCKS).max(1);
    let mut gb = Vec::new();
    let mut r = nom.r.clone();
    for start in (0..nd).step_by(per) {
        let end = (start + per).min(nd);
        // perturb r_{start+1..=end} by +hr (or -hr at the top speed)
        let hr = 1e-4;
        let sign = if (start + 1..=end).any(|l| nom.r[l] + hr > b.r_max.min(p.instance.model.n_volumes() as f64)) { -1.0 } else { 1.0 };
        for l in start + 1..=end {
            r[l] = nom.r[l] + sign * hr;
        }
        scaled_gradient(p, &r, &unc, ws, &mut gb);
        r[start + 1..=end].copy_from_slice(&nom.r[start + 1..=end]);
        for (k, (a, b0)) in gb.iter().zip(&g0).enumerate() {
            let dv = (a - b0) / (sign * hr) / (end - start) as f64;
            for col in start..end {
                h[k * nd + col] = dv;
            }
        }
    }
    RiskTerm { kappa, g0, h }
}
