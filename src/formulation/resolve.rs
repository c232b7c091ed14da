//! From physical units to the per-step model: `r = v dt / dx`, capacities per step,
//! infeed densities per volume (hopper) or per step (metered).

use super::{Formulation, InfeedSource, Terminal};
use crate::error::{Error, Result};
use crate::infeed::{read_csv, GeneratorParams, InfeedSeries, Schedule, SurgeParams};
use crate::model::{Belt, Economics, InfeedMode, Model, State, Station};

impl Formulation {
    /// The resolved model in per-step units.
    pub fn model(&self) -> Model {
        let b = &self.belt;
        let dx = self.dx_m();
        let dt = b.step_s;
        let to_r = |v: f64| v * dt / dx;
        let m = b.volumes;
        let stations = self
            .stations
            .iter()
            .enumerate()
            .map(|(k, s)| {
                // Every volume the station's reach overlaps.
                let first = ((s.start_m / dx + 1e-9).floor() as usize).min(m - 1);
                let end = ((s.end_m / dx - 1e-9).ceil() as usize).clamp(first + 1, m);
                Station {
                    name: s.name.clone().unwrap_or_else(|| format!("station-{k}")),
                    material: self.material_index(&s.material).expect("validated"),
                    first,
                    end,
                    capacity: s.capacity_per_min * dt / 60.0,
                }
            })
            .collect();
        let decel = b.decel_max_m_s2.unwrap_or(b.accel_max_m_s2);
        Model {
            materials: self.materials.iter().map(|m| m.name.clone()).collect(),
            belt: Belt {
                volumes: m,
                stations,
                infeed_mode: self.infeed.mode,
                r_min: to_r(b.speed_min_m_s),
                r_max: to_r(b.speed_max_m_s).min(m as f64),
                u_min: -to_r(decel * dt),
                u_max: to_r(b.accel_max_m_s2 * dt),
            },
            economics: Economics {
                price: self.materials.iter().map(|m| m.price).collect(),
                opportunity_cost: self.materials.iter().map(|m| m.opportunity_cost.unwrap_or(m.price)).collect(),
                tipping_fee: self.infeed.tipping_fee,
            },
            dx_m: dx,
            dt_s: dt,
        }
    }

    /// The initial speed (m/s).
    pub fn initial_speed_m_s(&self) -> f64 {
        self.belt.speed_initial_m_s.unwrap_or(0.5 * (self.belt.speed_min_m_s + self.belt.speed_max_m_s))
    }

    /// An empty belt at the initial speed.
    pub fn initial_state(&self) -> State {
        let model = self.model();
        State::empty(model.n_materials(), model.n_volumes(), model.r_from_speed(self.initial_speed_m_s()))
    }

    /// MPC horizon (steps): `mpc.horizon_steps`, or `ceil(m / r_min)`.
    pub fn horizon(&self) -> usize {
        self.mpc.horizon_steps.unwrap_or_else(|| {
            let r_min = self.belt.speed_min_m_s * self.belt.step_s / self.dx_m();
            (self.belt.volumes as f64 / r_min).ceil() as usize
        })
    }

    /// Factor from the formulation's infeed unit (per metre, or per minute) to per-step units.
    pub fn infeed_scale(&self) -> f64 {
        match self.infeed.mode {
            InfeedMode::Hopper => self.dx_m(),
            InfeedMode::Metered => self.belt.step_s / 60.0,
        }
    }

    /// Per-step parameters of the generator.
    pub fn generator_params(&self) -> GeneratorParams {
        let scale = self.infeed_scale();
        let dt = self.belt.step_s;
        let mean = self
            .materials
            .iter()
            .map(|m| scale * if self.infeed.mode == InfeedMode::Hopper { m.infeed_per_m } else { m.infeed_per_min }.unwrap_or(0.0))
            .collect();
        let surges = self.infeed.surges.as_ref().map(|s| SurgeParams {
            rate_per_step: s.rate_per_hour * dt / 3600.0,
            duration_steps: s.duration_s / dt,
            intensity: s.intensity,
            materials: match &s.materials {
                Some(names) => names.iter().map(|n| self.material_index(n).expect("validated")).collect(),
                None => (0..self.materials.len()).collect(),
            },
        });
        GeneratorParams {
            mean,
            cv: self.infeed.cv,
            correlation_steps: self.infeed.correlation_s / dt,
            drift_cv: self.infeed.drift_cv,
            drift_correlation_steps: self.infeed.drift_correlation_s / dt,
            surges,
        }
    }

    /// The infeed realisation of `steps` steps for `seed`, from the configured source.
    pub fn infeed_series(&self, steps: usize, seed: u64) -> Result<InfeedSeries> {
        let scale = self.infeed_scale();
        let dt = self.belt.step_s;
        let n = self.materials.len();
        match self.infeed.source {
            InfeedSource::Generated => Ok(self.generator_params().generate(steps, seed)),
            InfeedSource::Schedule => {
                let sched = Schedule {
                    start_s: self.infeed.schedule.iter().map(|s| s.start_s).collect(),
                    values: self.infeed.schedule.iter().map(|s| s.infeed.iter().map(|v| v * scale).collect()).collect(),
                };
                Ok(sched.sample(n, steps, dt))
            }
            InfeedSource::Csv => {
                let rel = self.infeed.csv.as_deref().ok_or_else(|| Error::invalid("infeed.csv", "missing"))?;
                let path = match &self.base_dir {
                    Some(d) if std::path::Path::new(rel).is_relative() => d.join(rel).to_string_lossy().into_owned(),
                    _ => rel.to_string(),
                };
                let names: Vec<String> = self.materials.iter().map(|m| m.name.clone()).collect();
                read_csv(&path, &names, scale, steps, dt)
            }
        }
    }

    /// The long-run mean infeed per material (per-step units): the `mean` forecast. For a
    /// schedule or CSV source, the mean of the realisation over `steps` steps.
    pub fn mean_infeed(&self, steps: usize) -> Result<Vec<f64>> {
        match self.infeed.source {
            InfeedSource::Generated => Ok(self.generator_params().expected_mean()),
            _ => Ok(self.infeed_series(steps.max(1), self.seed)?.mean()),
        }
    }

    /// Terminal prices per unit of `x_T` (material-major `n*m`), or `None` (DESIGN.md
    /// section 5 option): see [`Terminal::Expected`].
    pub fn terminal_weights(&self, model: &Model) -> Option<Vec<f64>> {
        if self.mpc.terminal == Terminal::None {
            return None;
        }
        let w = self.mpc.terminal_sort_fraction.unwrap_or(0.5);
        let (n, m) = (model.n_materials(), model.n_volumes());
        let mut out = vec![0.0; n * m];
        for i in 0..n {
            let last_end = model.belt.stations.iter().filter(|s| s.material == i).map(|s| s.end).max();
            let Some(end) = last_end else { continue };
            let (rho, o) = (model.economics.price[i], model.economics.opportunity_cost[i]);
            for j in 0..m {
                out[i * m + j] = if j < end { w * rho - (1.0 - w) * o } else { -o };
            }
        }
        Some(out)
    }
}
