//! Open-loop simulation: a plant driven by an infeed at a constant speed or a replayed
//! speed profile, with a summary and an optional per-step trace.
//!
//! Usage: [`simulate`] a plant on an infeed series with a [`SpeedPlan`]; the result holds
//! the [`Summary`] (value, picks, misses, mass balance) and, if asked, the trace rows
//! ([`trace_csv`] writes them). `lcv simulate` is this function.

use serde::Serialize;

use crate::error::{Error, Result};
use crate::infeed::InfeedSeries;
use crate::model::Model;
use crate::plant::Plant;

/// How the belt speed is set in an open-loop run.
#[derive(Clone, Debug, PartialEq)]
pub enum SpeedPlan {
    /// One speed for the whole run (volumes per step).
    Constant(f64),
    /// A speed per step (volumes per step); the last one holds past the end.
    Profile(Vec<f64>),
}

impl SpeedPlan {
    /// The speed at step `k`.
    pub fn at(&self, k: usize) -> f64 {
        match self {
            SpeedPlan::Constant(r) => *r,
            SpeedPlan::Profile(p) => p[k.min(p.len() - 1)],
        }
    }
}

/// One row of a trace.
#[derive(Clone, Debug, Serialize)]
pub struct TraceRow {
    /// Time at the start of the step (s).
    pub time_s: f64,
    /// Belt speed (m/s).
    pub speed_m_s: f64,
    /// Infeed per material (units).
    pub infeed: Vec<f64>,
    /// Picked per station (units).
    pub picked: Vec<f64>,
    /// Discharged per material (units).
    pub discharged: Vec<f64>,
    /// Step value ($).
    pub value: f64,
    /// Value accumulated so far ($).
    pub cumulative: f64,
    /// The state after the step (material-major), if requested.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub state: Option<Vec<f64>>,
}

/// Totals of a run.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Steps simulated.
    pub steps: usize,
    /// Simulated time (h).
    pub hours: f64,
    /// Total value ($).
    pub value: f64,
    /// Value per hour ($/h): the profit rate.
    pub value_per_hour: f64,
    /// Material names.
    pub materials: Vec<String>,
    /// Taken in per material (units).
    pub infeed: Vec<f64>,
    /// Picked per material (units).
    pub picked: Vec<f64>,
    /// Missed (discharged while targeted) per material (units).
    pub missed: Vec<f64>,
    /// Average belt speed (m/s).
    pub average_speed_m_s: f64,
    /// Largest mass-balance residual of any step and material, relative to the larger of
    /// 1 and the quantity on the belt.
    pub max_mass_balance_residual: f64,
}

/// Result of an open-loop run.
#[derive(Clone, Debug, Serialize)]
pub struct SimResult {
    /// Totals.
    pub summary: Summary,
    /// Per-step rows, if a trace was requested.
    pub trace: Vec<TraceRow>,
}

/// Runs `plant` for `infeed.steps()` steps at the speeds of `speeds`; `trace` keeps a row
/// per step (with the state if `with_state`).
pub fn simulate(plant: &mut dyn Plant, infeed: &InfeedSeries, speeds: &SpeedPlan, trace: bool, with_state: bool) -> SimResult {
    let model: Model = plant.model().clone();
    let (n, m) = (model.n_materials(), model.n_volumes());
    let steps = infeed.steps();
    let mut before = vec![0.0; n * m];
    let mut after = vec![0.0; n * m];
    let (mut infeed_tot, mut picked_tot, mut missed_tot) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut value, mut speed_sum, mut worst) = (0.0, 0.0, 0.0f64);
    let mut rows = Vec::new();
    plant.binned_state(&mut before);
    for k in 0..steps {
        let r = speeds.at(k).clamp(0.0, m as f64);
        let acc = plant.step(r, infeed.at(k)).clone();
        plant.binned_state(&mut after);
        for i in 0..n {
            let on0: f64 = before[i * m..(i + 1) * m].iter().sum();
            let on1: f64 = after[i * m..(i + 1) * m].iter().sum();
            let picked: f64 = model.belt.stations.iter().zip(&acc.picked).filter(|(s, _)| s.material == i).map(|(_, p)| p).sum();
            let residual = (on0 + acc.infeed[i] - on1 - picked - acc.discharged[i]).abs() / on0.max(1.0);
            worst = worst.max(residual);
            infeed_tot[i] += acc.infeed[i];
            picked_tot[i] += picked;
            missed_tot[i] += acc.missed[i];
        }
        value += acc.value;
        speed_sum += r;
        if trace {
            rows.push(TraceRow {
                time_s: k as f64 * model.dt_s,
                speed_m_s: model.speed_from_r(r),
                infeed: acc.infeed.clone(),
                picked: acc.picked.clone(),
                discharged: acc.discharged.clone(),
                value: acc.value,
                cumulative: value,
                state: with_state.then(|| after.clone()),
            });
        }
        std::mem::swap(&mut before, &mut after);
    }
    let hours = steps as f64 * model.dt_s / 3600.0;
    SimResult {
        summary: Summary {
            steps,
            hours,
            value,
            value_per_hour: if hours > 0.0 { value / hours } else { 0.0 },
            materials: model.materials.clone(),
            infeed: infeed_tot,
            picked: picked_tot,
            missed: missed_tot,
            average_speed_m_s: if steps > 0 { model.speed_from_r(speed_sum / steps as f64) } else { 0.0 },
            max_mass_balance_residual: worst,
        },
        trace: rows,
    }
}

/// Reads a speed profile CSV (`time_s,speed_m_s`, zero-order hold) as speeds per step.
pub fn read_speed_profile(text: &str, origin: &str, model: &Model, steps: usize) -> Result<Vec<f64>> {
    let names = vec!["speed_m_s".to_string()];
    let series = crate::infeed::read_csv_str(text, origin, &names, 1.0, steps, model.dt_s)?;
    let (lo, hi) = (model.speed_from_r(model.belt.r_min), model.speed_from_r(model.belt.r_max));
    series
        .values
        .iter()
        .enumerate()
        .map(|(k, &v)| {
            if v < lo - 1e-9 || v > hi + 1e-9 {
                Err(Error::invalid(format!("{origin}: speed at step {k}"), format!("{v} m/s is outside the belt's [{lo}, {hi}]")))
            } else {
                Ok(model.r_from_speed(v))
            }
        })
        .collect()
}

/// The trace as CSV: `time_s,speed_m_s,infeed_<mat>...,picked_<station>...,discharged_<mat>...,value,cumulative[,x_<mat>_<j>...]`
/// (header fields quoted where a name needs it).
pub fn trace_csv(model: &Model, rows: &[TraceRow]) -> String {
    use std::fmt::Write;
    let mut header: Vec<String> = vec!["time_s".into(), "speed_m_s".into()];
    header.extend(model.materials.iter().map(|m| format!("infeed_{m}")));
    header.extend(model.belt.stations.iter().map(|st| format!("picked_{}", st.name)));
    header.extend(model.materials.iter().map(|m| format!("discharged_{m}")));
    header.extend(["value".into(), "cumulative".into()]);
    if rows.first().is_some_and(|r| r.state.is_some()) {
        for m in &model.materials {
            header.extend((0..model.n_volumes()).map(|j| format!("x_{m}_{j}")));
        }
    }
    let mut s = crate::csvio::record(&header);
    for r in rows {
        let _ = write!(s, "{},{}", r.time_s, r.speed_m_s);
        for v in r.infeed.iter().chain(&r.picked).chain(&r.discharged) {
            let _ = write!(s, ",{v}");
        }
        let _ = write!(s, ",{},{}", r.value, r.cumulative);
        for v in r.state.iter().flatten() {
            let _ = write!(s, ",{v}");
        }
        s.push('\n');
    }
    s
}
