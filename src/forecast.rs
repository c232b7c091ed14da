//! Infeed forecasts over an MPC horizon (DESIGN.md section 5): `mean`, `persistence`,
//! `blend`, `zero` and `oracle`.

use crate::formulation::Forecast;
use crate::infeed::InfeedSeries;

/// What a forecast may use.
#[derive(Clone, Debug)]
pub struct ForecastInputs<'a> {
    /// Long-run mean per material (per-step units).
    pub mean: &'a [f64],
    /// The last estimated (or measured) infeed per material.
    pub last: &'a [f64],
    /// The true infeed series and the step the horizon starts at (only `oracle` reads it).
    pub truth: Option<(&'a InfeedSeries, usize)>,
    /// Time constant of `blend` (steps).
    pub blend_steps: f64,
}

/// The forecast of `kind` over `horizon` steps: `horizon` rows of one value per material.
///
/// `blend` is `mean + (last - mean) exp(-l / blend_steps)` at step `l` of the horizon:
/// persistence that decays to the mean. `oracle` without a truth series falls back to
/// `mean`.
pub fn forecast(kind: Forecast, input: &ForecastInputs<'_>, horizon: usize) -> Vec<Vec<f64>> {
    let n = input.mean.len();
    (0..horizon)
        .map(|l| {
            let mut row = vec![0.0; n];
            fill_row(kind, input, l, &mut row);
            row
        })
        .collect()
}

/// Writes step `l` of the forecast of `kind` into `row` (one value per material), without
/// allocating: what [`forecast`] returns as row `l`.
pub fn fill_row(kind: Forecast, input: &ForecastInputs<'_>, l: usize, row: &mut [f64]) {
    match kind {
        Forecast::Mean => row.copy_from_slice(input.mean),
        Forecast::Persistence => row.copy_from_slice(input.last),
        Forecast::Zero => row.fill(0.0),
        Forecast::Blend => {
            let w = (-(l as f64) / input.blend_steps.max(1e-12)).exp();
            for ((o, m), x) in row.iter_mut().zip(input.mean).zip(input.last) {
                *o = m + (x - m) * w;
            }
        }
        Forecast::Oracle => match input.truth {
            Some((s, from)) => row.copy_from_slice(s.at((from + l).min(s.steps() - 1))),
            None => row.copy_from_slice(input.mean),
        },
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blend_goes_from_last_to_mean() {
        let inp = ForecastInputs { mean: &[1.0], last: &[3.0], truth: None, blend_steps: 10.0 };
        let f = forecast(Forecast::Blend, &inp, 50);
        assert_eq!(f[0], vec![3.0]);
        assert!((f[10][0] - (1.0 + 2.0 * (-1.0f64).exp())).abs() < 1e-12);
        assert!((f[49][0] - 1.0).abs() < 0.02);
        let s = InfeedSeries { n: 1, values: vec![5.0, 6.0, 7.0] };
        let inp = ForecastInputs { truth: Some((&s, 1)), ..inp };
        assert_eq!(forecast(Forecast::Oracle, &inp, 3), vec![vec![6.0], vec![7.0], vec![7.0]]);
    }
}
