//! The aggregates of a benchmark, each one small function with its formula. Times are in
//! seconds, values in $ (maximised). The plain statistics (mean, standard deviation,
//! median, quantiles) are those of [`crate::stats`], re-exported here.

pub use crate::stats::{mean_sd, median, quantile};

/// Relative gap of `value` below a reference (the best value found, or a certified upper
/// bound): `gap = (reference - value) / max(|reference|, floor)`. 0 when `value` attains
/// the reference; positive when it falls short.
pub fn relative_gap(reference: f64, value: f64, floor: f64) -> f64 {
    (reference - value) / reference.abs().max(floor)
}

/// Success rate: `#{successes} / #{problems}` (0 for no problems).
pub fn success_rate(success: &[bool]) -> f64 {
    if success.is_empty() {
        0.0
    } else {
        success.iter().filter(|s| **s).count() as f64 / success.len() as f64
    }
}

/// Time charged to one solve: its time when it succeeded, the time limit otherwise
/// (failures count as if they ran to the limit).
pub fn charged_time(time_s: f64, success: bool, time_limit_s: f64) -> f64 {
    if success {
        time_s.min(time_limit_s)
    } else {
        time_limit_s
    }
}

/// Shifted geometric mean: `sgm(t; s) = exp( (1/n) sum_i ln(t_i + s) ) - s`, `s > 0`.
/// The shift damps the weight of tiny times; `NaN` when empty.
pub fn shifted_geometric_mean(times: &[f64], shift: f64) -> f64 {
    if times.is_empty() {
        return f64::NAN;
    }
    let mean_log = times.iter().map(|t| (t + shift).ln()).sum::<f64>() / times.len() as f64;
    mean_log.exp() - shift
}

/// Fraction of the median measured time used as the shift of the geometric means.
pub const SHIFT_FRACTION: f64 = 0.1;

/// The shift, chosen relative to the measured times: `s = 0.1 * median(times)`, at least
/// 1 ns (a fixed shift of seconds would hide millisecond differences).
pub fn choose_shift(times: &[f64]) -> f64 {
    let m = median(times);
    if m.is_finite() {
        (SHIFT_FRACTION * m).max(1e-9)
    } else {
        1e-9
    }
}

/// Shifted geometric means normalised by the best: `sgm_s / min_s' sgm_s'`, so the
/// fastest solver scores 1.
pub fn normalise_by_best(sgm: &[f64]) -> Vec<f64> {
    let best = sgm.iter().copied().filter(|x| x.is_finite()).fold(f64::INFINITY, f64::min);
    sgm.iter().map(|x| x / best).collect()
}

/// Dolan-Moré performance ratios. `times[p][s]` is solver `s`'s time on problem `p`,
/// `None` when it did not succeed. `r_ps = t_ps / min_s' t_ps'`; a failure (or a problem
/// no solver solved) has `r = inf`.
pub fn performance_ratios(times: &[Vec<Option<f64>>]) -> Vec<Vec<f64>> {
    times
        .iter()
        .map(|row| {
            let best = row.iter().flatten().copied().fold(f64::INFINITY, f64::min);
            row.iter()
                .map(|t| match t {
                    Some(t) if best.is_finite() => {
                        if best > 0.0 {
                            t / best
                        } else if *t == 0.0 {
                            1.0
                        } else {
                            f64::INFINITY
                        }
                    }
                    _ => f64::INFINITY,
                })
                .collect()
        })
        .collect()
}

/// The performance profile of one solver at `tau >= 1`:
/// `rho_s(tau) = #{p : r_ps <= tau} / #P`, from its column of ratios.
pub fn performance_profile(ratios: &[f64], tau: f64) -> f64 {
    if ratios.is_empty() {
        return 0.0;
    }
    ratios.iter().filter(|r| **r <= tau).count() as f64 / ratios.len() as f64
}

/// Least-squares slope and intercept of `log10 y = a + b log10 x` over the points with
/// `x, y > 0`: the growth exponent `b` of a cost. `None` with fewer than two distinct `x`.
pub fn loglog_fit(points: &[(f64, f64)]) -> Option<(f64, f64)> {
    let pts: Vec<(f64, f64)> = points.iter().filter(|(x, y)| *x > 0.0 && *y > 0.0).map(|(x, y)| (x.log10(), y.log10())).collect();
    let n = pts.len() as f64;
    if pts.len() < 2 {
        return None;
    }
    let (mx, my) = (pts.iter().map(|p| p.0).sum::<f64>() / n, pts.iter().map(|p| p.1).sum::<f64>() / n);
    let sxx: f64 = pts.iter().map(|p| (p.0 - mx).powi(2)).sum();
    if sxx <= 1e-24 {
        return None;
    }
    let sxy: f64 = pts.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let b = sxy / sxx;
    Some((b, my - b * mx))
}

/// Relative improvement of a profit rate over a reference: `(p - p_ref) / |p_ref|`
/// (`NaN` when the reference is 0).
pub fn improvement(p: f64, p_ref: f64) -> f64 {
    if p_ref == 0.0 {
        f64::NAN
    } else {
        (p - p_ref) / p_ref.abs()
    }
}
