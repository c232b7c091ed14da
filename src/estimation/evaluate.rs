//! How good the estimate is: a plant, its camera and the filter run together, the
//! estimate compared with the plant's binned truth after every step.

use serde::Serialize;

use super::CameraEstimator;
use crate::formulation::Forecast;
use crate::infeed::InfeedSeries;
use crate::perception::Rejections;
use crate::plant::Plant;
use crate::sim::SpeedPlan;

/// Estimation error of a run (all in the formulation's units).
#[derive(Clone, Debug, Serialize)]
pub struct EstimationReport {
    /// Steps run.
    pub steps: usize,
    /// Material names.
    pub materials: Vec<String>,
    /// RMSE over time of each volume's estimate, per material then volume (units).
    pub rmse_per_volume: Vec<Vec<f64>>,
    /// RMSE over time and volumes, per material (units per volume).
    pub rmse: Vec<f64>,
    /// Mean true quantity per volume, per material (units), for scale.
    pub mean_per_volume: Vec<f64>,
    /// Station names.
    pub stations: Vec<String>,
    /// RMSE of the estimated content of each station's volumes (units).
    pub station_load_rmse: Vec<f64>,
    /// Mean true content of each station's volumes (units).
    pub station_load_mean: Vec<f64>,
    /// RMSE of the estimated total on the belt, per material (units).
    pub total_rmse: Vec<f64>,
    /// Mean error (estimate - truth) of the total on the belt, per material (units).
    pub total_bias: Vec<f64>,
    /// Mean true total on the belt, per material (units).
    pub total_mean: Vec<f64>,
    /// Mean over steps of the filter's predicted variance per volume (units^2), per material.
    pub mean_variance: Vec<f64>,
    /// Value of the run ($).
    pub value: f64,
    /// Rejected detections.
    pub rejections: Rejections,
}

/// Runs `plant` with `est` for `infeed.steps()` steps at the speeds of `speeds`; the filter
/// predicts with `forecast` (`mean` from `mean`, `persistence`/`blend` from the filter's
/// last infeed estimate, `oracle` from the true series).
pub fn evaluate(
    plant: &mut dyn Plant,
    est: &mut CameraEstimator,
    infeed: &InfeedSeries,
    speeds: &SpeedPlan,
    forecast: Forecast,
    mean: &[f64],
) -> EstimationReport {
    let model = plant.model().clone();
    let (n, m) = (model.n_materials(), model.n_volumes());
    let steps = infeed.steps();
    let mut truth = vec![0.0; n * m];
    let mut sq = vec![0.0; n * m];
    let mut tot = vec![0.0; n * m];
    let mut var = vec![0.0; n];
    let ns = model.belt.stations.len();
    let (mut st_sq, mut st_mean) = (vec![0.0; ns], vec![0.0; ns]);
    let (mut t_sq, mut t_bias, mut t_mean) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut phi = vec![0.0; n];
    let mut v = vec![0.0; n * m];
    let mut value = 0.0;
    for k in 0..steps {
        let r = speeds.at(k).clamp(0.0, m as f64);
        match forecast {
            Forecast::Mean => phi.copy_from_slice(mean),
            Forecast::Persistence | Forecast::Blend => phi.copy_from_slice(est.last_infeed()),
            Forecast::Zero => phi.fill(0.0),
            Forecast::Oracle => phi.copy_from_slice(infeed.at(k)),
        }
        value += plant.step(r, infeed.at(k)).value;
        est.step(&*plant, r, &phi);
        plant.binned_state(&mut truth);
        let x = est.estimate();
        for ((s, t), (a, b)) in sq.iter_mut().zip(tot.iter_mut()).zip(x.iter().zip(&truth)) {
            *s += (a - b).powi(2);
            *t += b;
        }
        for i in 0..n {
            let (e, t): (f64, f64) = (x[i * m..(i + 1) * m].iter().sum(), truth[i * m..(i + 1) * m].iter().sum());
            t_sq[i] += (e - t).powi(2);
            t_bias[i] += e - t;
            t_mean[i] += t;
        }
        for (q, st) in model.belt.stations.iter().enumerate() {
            let rng = st.material * m + st.first..st.material * m + st.end;
            let (e, t): (f64, f64) = (x[rng.clone()].iter().sum(), truth[rng].iter().sum());
            st_sq[q] += (e - t).powi(2);
            st_mean[q] += t;
        }
        est.filter().variance_into(&mut v);
        for i in 0..n {
            var[i] += v[i * m..(i + 1) * m].iter().sum::<f64>() / m as f64;
        }
    }
    let k = steps.max(1) as f64;
    let rmse_per_volume: Vec<Vec<f64>> = (0..n).map(|i| sq[i * m..(i + 1) * m].iter().map(|s| (s / k).sqrt()).collect()).collect();
    EstimationReport {
        steps,
        materials: model.materials.clone(),
        rmse: (0..n).map(|i| (sq[i * m..(i + 1) * m].iter().sum::<f64>() / (k * m as f64)).sqrt()).collect(),
        mean_per_volume: (0..n).map(|i| tot[i * m..(i + 1) * m].iter().sum::<f64>() / (k * m as f64)).collect(),
        rmse_per_volume,
        stations: model.belt.stations.iter().map(|s| s.name.clone()).collect(),
        station_load_rmse: st_sq.iter().map(|s| (s / k).sqrt()).collect(),
        station_load_mean: st_mean.iter().map(|s| s / k).collect(),
        total_rmse: t_sq.iter().map(|s| (s / k).sqrt()).collect(),
        total_bias: t_bias.iter().map(|s| s / k).collect(),
        total_mean: t_mean.iter().map(|s| s / k).collect(),
        mean_variance: var.iter().map(|s| s / k).collect(),
        value,
        rejections: est.rejections().clone(),
    }
}
