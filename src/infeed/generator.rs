//! The MRF-like infeed generator: correlated lognormal fluctuations, a slower common
//! drift, and composition surges (DESIGN.md section 7).
//!
//! Material `i` at step `k` is `mean_i * F_ik * D_k * S_ik` where
//! - `F_ik = exp(sigma z_ik - sigma^2/2)` with `z_ik` a unit AR(1) process
//!   `z_{k+1} = a z_k + sqrt(1-a^2) e_k`, `a = exp(-1/correlation_steps)`, and
//!   `sigma^2 = ln(1 + cv^2)`: a lognormal factor of mean 1 and coefficient of variation
//!   `cv`, independent per material (composition fluctuates);
//! - `D_k` the same construction with `drift_cv` and `drift_correlation_steps`, common
//!   to all materials (the total flow drifts);
//! - `S_ik = 1 + intensity * w(t)` while a surge of material `i` is on, with `w` a
//!   raised-cosine bump over the surge's duration; surges start as a Poisson process of
//!   `rate_per_step`, each on one material drawn uniformly from the eligible ones.
//!
//! The lag-1 autocorrelation of `F` is `(exp(sigma^2 a) - 1) / (exp(sigma^2) - 1)`.

use super::InfeedSeries;
use crate::rng::Stream;

/// Composition surges, in steps.
#[derive(Clone, Debug, PartialEq)]
pub struct SurgeParams {
    /// Expected number of surge starts per step.
    pub rate_per_step: f64,
    /// Duration of one surge (steps).
    pub duration_steps: f64,
    /// Peak relative increase of the surging material (1.0 doubles it at the peak).
    pub intensity: f64,
    /// Materials that can surge (indices).
    pub materials: Vec<usize>,
}

/// Parameters of the generator in per-step units.
#[derive(Clone, Debug, PartialEq)]
pub struct GeneratorParams {
    /// Mean infeed of each material without surges (per-step units).
    pub mean: Vec<f64>,
    /// Coefficient of variation of the fast per-material factor.
    pub cv: f64,
    /// Correlation time of the fast factor (steps).
    pub correlation_steps: f64,
    /// Coefficient of variation of the slow common drift (0 for none).
    pub drift_cv: f64,
    /// Correlation time of the drift (steps).
    pub drift_correlation_steps: f64,
    /// Composition surges, if any.
    pub surges: Option<SurgeParams>,
}

/// A lognormal factor of mean 1 driven by a unit AR(1) process.
struct LognormalAr1 {
    a: f64,
    b: f64,
    sigma: f64,
    z: f64,
}

impl LognormalAr1 {
    fn new(cv: f64, correlation_steps: f64, rng: &mut Stream) -> Self {
        let a = if correlation_steps > 0.0 { (-1.0 / correlation_steps).exp() } else { 0.0 };
        let sigma = (1.0 + cv * cv).ln().sqrt();
        // Start in the stationary distribution.
        LognormalAr1 { a, b: (1.0 - a * a).sqrt(), sigma, z: rng.normal() }
    }

    fn value(&self) -> f64 {
        (self.sigma * self.z - 0.5 * self.sigma * self.sigma).exp()
    }

    fn advance(&mut self, rng: &mut Stream) {
        self.z = self.a * self.z + self.b * rng.normal();
    }
}

impl GeneratorParams {
    /// Expected infeed of each material, surges included (per-step units): the `mean`
    /// forecast of the MPC.
    pub fn expected_mean(&self) -> Vec<f64> {
        let mut out = self.mean.clone();
        if let Some(s) = &self.surges {
            if !s.materials.is_empty() {
                // A raised cosine of peak 1 has mean 1/2 over its duration.
                let duty = s.rate_per_step * s.duration_steps / s.materials.len() as f64;
                for &i in &s.materials {
                    out[i] *= 1.0 + 0.5 * s.intensity * duty;
                }
            }
        }
        out
    }

    /// Generates `steps` steps from `seed`. Same seed, same series.
    pub fn generate(&self, steps: usize, seed: u64) -> InfeedSeries {
        let n = self.mean.len();
        let mut rng = Stream::new(seed, "infeed");
        let mut fast: Vec<LognormalAr1> = (0..n).map(|_| LognormalAr1::new(self.cv, self.correlation_steps, &mut rng)).collect();
        let mut drift = LognormalAr1::new(self.drift_cv, self.drift_correlation_steps, &mut rng);
        let mut surge_rng = Stream::new(seed, "infeed-surges");
        // Active surges: (material, start step, duration).
        let mut active: Vec<(usize, f64)> = Vec::new();
        let mut next_surge = self.surges.as_ref().map(|s| surge_rng.exponential(1.0 / s.rate_per_step.max(1e-300)));
        let mut series = InfeedSeries::zeros(n, steps);
        for k in 0..steps {
            let t = k as f64;
            if let (Some(s), Some(ns)) = (&self.surges, next_surge.as_mut()) {
                while *ns <= t && !s.materials.is_empty() {
                    let mat = s.materials[surge_rng.below(s.materials.len())];
                    active.push((mat, *ns));
                    *ns += surge_rng.exponential(1.0 / s.rate_per_step.max(1e-300));
                }
                active.retain(|&(_, start)| t < start + s.duration_steps);
            }
            let d = drift.value();
            let row = &mut series.values[k * n..(k + 1) * n];
            for (i, v) in row.iter_mut().enumerate() {
                *v = self.mean[i] * fast[i].value() * d;
            }
            if let Some(s) = &self.surges {
                for &(mat, start) in &active {
                    let phase = (t - start) / s.duration_steps;
                    let w = 0.5 * (1.0 - (std::f64::consts::TAU * phase).cos());
                    row[mat] *= 1.0 + s.intensity * w;
                }
            }
            fast.iter_mut().for_each(|f| f.advance(&mut rng));
            drift.advance(&mut rng);
        }
        series
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params(cv: f64, corr: f64) -> GeneratorParams {
        GeneratorParams { mean: vec![2.0, 0.5], cv, correlation_steps: corr, drift_cv: 0.0, drift_correlation_steps: 1.0, surges: None }
    }

    fn lag1(x: &[f64]) -> (f64, f64, f64) {
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let cov = x.windows(2).map(|w| (w[0] - mean) * (w[1] - mean)).sum::<f64>() / (n - 1.0);
        (mean, var.sqrt() / mean, cov / var)
    }

    #[test]
    fn sample_cv_and_autocorrelation_match_configuration() {
        let (cv, corr) = (0.5, 30.0);
        let p = params(cv, corr);
        let s = p.generate(400_000, 11);
        let x: Vec<f64> = (0..s.steps()).map(|k| s.at(k)[0]).collect();
        let (mean, scv, rho1) = lag1(&x);
        let sigma2 = (1.0f64 + cv * cv).ln();
        let a = (-1.0f64 / corr).exp();
        let rho_expected = ((sigma2 * a).exp() - 1.0) / (sigma2.exp() - 1.0);
        // Effective sample size ~ N (1-a)/(1+a) ~ 6,500: a few percent sampling error.
        assert!((mean - 2.0).abs() / 2.0 < 0.04, "mean {mean}");
        assert!((scv - cv).abs() / cv < 0.08, "cv {scv}");
        assert!((rho1 - rho_expected).abs() < 0.01, "lag-1 {rho1} vs {rho_expected}");
    }

    #[test]
    fn surges_raise_the_mean_as_expected() {
        let mut p = params(0.0, 1.0);
        p.surges = Some(SurgeParams { rate_per_step: 1.0 / 200.0, duration_steps: 60.0, intensity: 2.0, materials: vec![0, 1] });
        let s = p.generate(400_000, 3);
        let got = s.mean();
        let want = p.expected_mean();
        for i in 0..2 {
            assert!((got[i] - want[i]).abs() / want[i] < 0.03, "material {i}: {} vs {}", got[i], want[i]);
        }
        assert!(want[0] > 2.0 * 1.1);
    }

    #[test]
    fn same_seed_same_series() {
        let p = params(0.5, 10.0);
        assert_eq!(p.generate(100, 5), p.generate(100, 5));
        assert_ne!(p.generate(100, 5), p.generate(100, 6));
    }
}
