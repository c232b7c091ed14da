//! Seeded random streams with pinned algorithms, so the same seed gives the same numbers
//! on every machine and with every dependency update.
//!
//! The generator is ChaCha8 (`rand_chacha`, a stream cipher with a fixed specification);
//! the distributions on top are written here (53-bit uniforms, Box-Muller normals,
//! inversion exponentials) rather than taken from `rand_distr`, whose sampling algorithms
//! are allowed to change between versions.

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// A named, seeded random stream.
#[derive(Clone, Debug)]
pub struct Stream {
    rng: ChaCha8Rng,
    spare_normal: Option<f64>,
}

impl Stream {
    /// The stream for `seed` and a purpose `label` (e.g. `"infeed"`): independent labels
    /// give independent streams from one seed.
    pub fn new(seed: u64, label: &str) -> Self {
        // FNV-1a of the label, mixed with the seed: stable across platforms.
        let mut h: u64 = 0xcbf2_9ce4_8422_2325;
        for b in label.bytes() {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0000_0100_0000_01b3);
        }
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ h.rotate_left(17));
        rng.set_stream(h);
        Stream { rng, spare_normal: None }
    }

    /// A uniform number in `[0, 1)` with 53 random bits.
    pub fn uniform(&mut self) -> f64 {
        (self.rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }

    /// A uniform number in `(0, 1]`, safe for logarithms.
    pub fn uniform_open0(&mut self) -> f64 {
        1.0 - self.uniform()
    }

    /// A uniform integer in `0..n` (`n > 0`).
    pub fn below(&mut self, n: usize) -> usize {
        ((self.uniform() * n as f64) as usize).min(n - 1)
    }

    /// A standard normal number (Box-Muller, pairs cached).
    pub fn normal(&mut self) -> f64 {
        if let Some(z) = self.spare_normal.take() {
            return z;
        }
        let u1 = self.uniform_open0();
        let u2 = self.uniform();
        let rad = (-2.0 * u1.ln()).sqrt();
        let (s, c) = (std::f64::consts::TAU * u2).sin_cos();
        self.spare_normal = Some(rad * s);
        rad * c
    }

    /// An exponential number with the given mean.
    pub fn exponential(&mut self, mean: f64) -> f64 {
        -mean * self.uniform_open0().ln()
    }

    /// Whether an event of probability `p` happens.
    pub fn bernoulli(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_numbers_and_labels_differ() {
        let a: Vec<f64> = (0..5)
            .map({
                let mut s = Stream::new(7, "x");
                move |_| s.uniform()
            })
            .collect();
        let mut s = Stream::new(7, "x");
        let b: Vec<f64> = (0..5).map(|_| s.uniform()).collect();
        assert_eq!(a, b);
        let mut t = Stream::new(7, "y");
        assert_ne!(a[0], t.uniform());
    }

    #[test]
    fn normal_moments() {
        let mut s = Stream::new(1, "n");
        let k = 200_000;
        let z: Vec<f64> = (0..k).map(|_| s.normal()).collect();
        let mean = z.iter().sum::<f64>() / k as f64;
        let var = z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / k as f64;
        assert!(mean.abs() < 0.01, "mean {mean}");
        assert!((var - 1.0).abs() < 0.01, "var {var}");
    }
}
