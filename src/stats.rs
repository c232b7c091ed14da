//! The summary statistics every table of the toolkit uses, each defined once: [`mean`],
//! [`mean_sd`], [`median`], [`quantile`], and [`steps_for_hours`] (a run's length in
//! steps). The benchmark report ([`crate::report`]), the paper's tables ([`crate::paper`])
//! and the closed-loop step log ([`crate::control`]) all call these, so a "median" means
//! the same thing in every file the toolkit writes.
//!
//! Definitions, for a sample `x_1..x_n` and its sorted copy `x_(1) <= ... <= x_(n)`:
//!
//! - mean: `(1/n) sum_i x_i`;
//! - sample standard deviation: `sqrt( sum_i (x_i - mean)^2 / (n - 1) )`, 0 for one value;
//! - median: the middle value `x_((n+1)/2)` for odd `n`, and for even `n` the mean of the
//!   middle pair, `(x_(n/2) + x_(n/2+1)) / 2` (the standard definition; the lower middle
//!   value alone is *not* used);
//! - quantile `q` in `[0, 1]` by nearest rank: `x_(k)` with `k = max(1, ceil(q n))`, so
//!   `q = 1` is the largest value and `q = 0` the smallest. It is used for the tails
//!   (p90, p95, max), never for the median.
//!
//! An empty sample has no statistic: [`mean`], [`mean_sd`], [`median`] and [`quantile`]
//! return `NaN` for it (a table shows it as missing), never a made-up 0. `NaN` entries
//! sort last (by [`f64::total_cmp`]), so filter them out first when they can occur.
//!
//! ```
//! use lcv::stats::{mean_sd, median, quantile};
//! let x = [4.0, 1.0, 3.0, 2.0];
//! assert_eq!(median(&x), 2.5);
//! assert_eq!(quantile(&x, 0.95), 4.0);
//! let (m, sd) = mean_sd(&x);
//! assert_eq!(m, 2.5);
//! assert!((sd - (5.0f64 / 3.0).sqrt()).abs() < 1e-15);
//! ```

use crate::error::{Error, Result};

/// Arithmetic mean of `xs`; `NaN` when empty.
pub fn mean(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    xs.iter().sum::<f64>() / xs.len() as f64
}

/// Mean and sample standard deviation (`n - 1` in the denominator; 0 for one value);
/// `(NaN, NaN)` when empty.
pub fn mean_sd(xs: &[f64]) -> (f64, f64) {
    if xs.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = xs.len() as f64;
    let m = mean(xs);
    let sd = if xs.len() > 1 { (xs.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
    (m, sd)
}

/// Median of `xs`: the middle value, or the mean of the two middle values for an even
/// count; `NaN` when empty.
pub fn median(xs: &[f64]) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let v = sorted(xs);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Quantile `q` of `xs` by nearest rank: the `ceil(q n)`-th smallest value (at least the
/// first; `q` is clamped to `[0, 1]`); `NaN` when empty.
pub fn quantile(xs: &[f64], q: f64) -> f64 {
    if xs.is_empty() {
        return f64::NAN;
    }
    let v = sorted(xs);
    let k = ((q.clamp(0.0, 1.0) * v.len() as f64).ceil() as usize).clamp(1, v.len());
    v[k - 1]
}

fn sorted(xs: &[f64]) -> Vec<f64> {
    let mut v = xs.to_vec();
    v.sort_by(f64::total_cmp);
    v
}

/// Number of steps of `step_s` seconds in `hours` of simulated time, rounded to the
/// nearest step and at least 1. `hours` must be a positive finite number and the result
/// at most [`crate::formulation::MAX_STEPS`]; otherwise `Error::invalid(field, ..)`, with
/// `field` the name the caller's user wrote (`--hours`, `closed_loop.hours`).
pub fn steps_for_hours(step_s: f64, hours: f64, field: &str) -> Result<usize> {
    if !(hours.is_finite() && hours > 0.0) {
        return Err(Error::invalid(field, format!("{hours} must be a positive number of hours")));
    }
    let max = crate::formulation::MAX_STEPS;
    let steps = (hours * 3600.0 / step_s).round();
    if steps.is_nan() || steps > max as f64 {
        return Err(Error::invalid(field, format!("{hours} h is {steps} steps of {step_s} s, more than the limit {max}")));
    }
    Ok((steps as usize).max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_odd_even_one_empty() {
        // Odd: sorted 1, 2, 7 -> 2.
        assert_eq!(median(&[7.0, 1.0, 2.0]), 2.0);
        // Even: sorted 1, 2, 7, 10 -> (2 + 7) / 2 = 4.5, not the lower middle 2.
        assert_eq!(median(&[10.0, 2.0, 7.0, 1.0]), 4.5);
        assert_eq!(median(&[3.5]), 3.5);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn quantile_nearest_rank() {
        // n = 4: q = 0.5 -> k = 2; q = 0.9 -> k = ceil(3.6) = 4; q = 0 -> k = 1.
        let x = [40.0, 10.0, 30.0, 20.0];
        assert_eq!(quantile(&x, 0.5), 20.0);
        assert_eq!(quantile(&x, 0.9), 40.0);
        assert_eq!(quantile(&x, 0.0), 10.0);
        assert_eq!(quantile(&x, 1.0), 40.0);
        // Out-of-range q is clamped.
        assert_eq!(quantile(&x, 2.0), 40.0);
        // n = 20, q = 0.95 -> k = 19: the second largest.
        let y: Vec<f64> = (1..=20).map(f64::from).collect();
        assert_eq!(quantile(&y, 0.95), 19.0);
        assert_eq!(quantile(&[5.0], 0.95), 5.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn mean_sd_by_hand() {
        // 2, 4, 4, 4, 5, 5, 7, 9: mean 5, squares sum 32, sample variance 32 / 7.
        let (m, sd) = mean_sd(&[2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0]);
        assert_eq!(m, 5.0);
        assert!((sd - (32.0f64 / 7.0).sqrt()).abs() < 1e-15);
        // Odd count: 1, 2, 6: mean 3, squares 4 + 1 + 9 = 14, variance 7.
        let (m, sd) = mean_sd(&[1.0, 2.0, 6.0]);
        assert_eq!(m, 3.0);
        assert!((sd - 7.0f64.sqrt()).abs() < 1e-15);
        assert_eq!(mean_sd(&[3.0]), (3.0, 0.0));
        let (m, sd) = mean_sd(&[]);
        assert!(m.is_nan() && sd.is_nan());
        assert_eq!(mean(&[1.0, 2.0]), 1.5);
        assert!(mean(&[]).is_nan());
    }

    #[test]
    fn steps_for_hours_rounds_and_rejects() {
        // 1 h of 1.5 s steps = 2400 steps; 0.0001 h of 1 s = 0.36 -> 0 -> at least 1.
        assert_eq!(steps_for_hours(1.5, 1.0, "--hours").unwrap(), 2400);
        assert_eq!(steps_for_hours(1.0, 0.0001, "--hours").unwrap(), 1);
        // 0.5 h of 0.7 s = 2571.43 -> 2571.
        assert_eq!(steps_for_hours(0.7, 0.5, "--hours").unwrap(), 2571);
        for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            let e = steps_for_hours(1.0, bad, "closed_loop.hours").unwrap_err();
            assert!(e.to_string().contains("closed_loop.hours"), "{e}");
        }
        let e = steps_for_hours(1.0, 1e12, "--hours").unwrap_err();
        assert!(e.to_string().contains("--hours"), "{e}");
    }
}
