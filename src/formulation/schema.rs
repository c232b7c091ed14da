//! The formulation schema: what a formulation file may say, in physical units.
//!
//! Every table rejects unknown fields. Validation ([`Formulation::validate`]) checks every
//! range and names the field in its error.

use serde::{Deserialize, Serialize};

use super::{
    MAX_ACCEL_M_S2, MAX_CONCURRENT_SURGES, MAX_CV, MAX_DURATION_S, MAX_ITERATIONS, MAX_KW, MAX_LENGTH_M, MAX_MATERIALS, MAX_PRICE,
    MAX_RATE, MAX_SPEED_M_S, MAX_STATE_HORIZON, MAX_STATIONS, MAX_STEP_S, MAX_SURGES_PER_HOUR, MAX_SURGE_DURATION_S, MAX_SURGE_INTENSITY,
    MAX_TIME_MS, MAX_VOLUMES, MIN_TIME_MS,
};
use crate::error::{Error, Result};
use crate::model::InfeedMode;

/// Which plant simulates the line: the LCV model itself, or discrete items.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PlantKind {
    /// The LCV step model (DESIGN.md section 2).
    #[default]
    Lcv,
    /// Discrete items binned into volumes (the estimation issue).
    Items,
}

/// A whole formulation file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Formulation {
    /// Short name (`paper-3mat`).
    pub name: String,
    /// What this formulation models and where its numbers come from.
    #[serde(default)]
    pub description: String,
    /// The plant used by `lcv simulate` and closed-loop runs.
    #[serde(default)]
    pub plant: PlantKind,
    /// The unit of every quantity (`items` or `kg`); prices are per this unit.
    #[serde(default = "default_unit")]
    pub quantity_unit: String,
    /// Seed of every random stream.
    #[serde(default)]
    pub seed: u64,
    /// The belt.
    pub belt: BeltSpec,
    /// Materials, in state order.
    pub materials: Vec<MaterialSpec>,
    /// Sort stations, applied in this order within a step.
    #[serde(default)]
    pub stations: Vec<StationSpec>,
    /// The infeed.
    pub infeed: InfeedSpec,
    /// MPC settings.
    #[serde(default)]
    pub mpc: MpcSpec,
    /// Operating costs in the MPC objective (`[costs]`; off by default).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub costs: Option<CostSpec>,
    /// The item-level plant (`[items]`, see `formulations/PERCEPTION.md`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub items: Option<super::perception::ItemsSpec>,
    /// The camera (`[camera]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<super::perception::CameraSpec>,
    /// The Kalman filter (`[estimation]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimation: Option<super::perception::EstimationSpec>,
    /// Where the formulation came from (file path or built-in name); not read from files.
    #[serde(skip)]
    pub origin: String,
    /// Directory relative paths in the file are resolved against; not read from files.
    #[serde(skip)]
    pub base_dir: Option<std::path::PathBuf>,
}

fn default_unit() -> String {
    "items".into()
}

/// The belt, in metres and seconds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BeltSpec {
    /// Belt length from infeed to discharge (m).
    pub length_m: f64,
    /// Number of control volumes; each is `length_m / volumes` long.
    pub volumes: usize,
    /// Time step (s).
    pub step_s: f64,
    /// Slowest belt speed (m/s).
    pub speed_min_m_s: f64,
    /// Fastest belt speed (m/s).
    pub speed_max_m_s: f64,
    /// Speed at the start of a run (m/s); default: the middle of the range.
    #[serde(default)]
    pub speed_initial_m_s: Option<f64>,
    /// Largest speed-up per second (m/s^2): the rate limit `u_max`.
    pub accel_max_m_s2: f64,
    /// Largest slow-down per second (m/s^2, positive); default `accel_max_m_s2`.
    #[serde(default)]
    pub decel_max_m_s2: Option<f64>,
    /// Drive power as a function of speed (default: none); charged at
    /// `[costs] electricity_per_kwh` in the MPC objective.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub energy: Option<EnergySpec>,
}

/// Electrical drive power of a belt, `P(v) = kw_idle + kw_per_m_s v + kw_per_m_s2 v^2` (kW).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnergySpec {
    /// Power at standstill with the drive on (kW).
    #[serde(default)]
    pub kw_idle: f64,
    /// Power per m/s of belt speed (kW per m/s).
    #[serde(default)]
    pub kw_per_m_s: f64,
    /// Power per (m/s)^2 (kW per (m/s)^2).
    #[serde(default)]
    pub kw_per_m_s2: f64,
}

/// Operating costs; both are off (zero) by default.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostSpec {
    /// Price of electricity ($/kWh); the drive power of each belt's `energy` is charged at it.
    #[serde(default)]
    pub electricity_per_kwh: f64,
    /// Wear penalty on speed changes: `wear_per_m_s2 * (dv)^2` per step, `dv` the change (m/s)
    /// of the belt's speed in that step ($ per (m/s)^2).
    #[serde(default)]
    pub wear_per_m_s2: f64,
}

/// One material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    /// Name, unique.
    pub name: String,
    /// Revenue per unit sorted ($/unit).
    pub price: f64,
    /// Cost per targeted unit leaving unsorted ($/unit); default `price`.
    #[serde(default)]
    pub opportunity_cost: Option<f64>,
    /// Mean infeed density for a hopper (units per metre of belt).
    #[serde(default)]
    pub infeed_per_m: Option<f64>,
    /// Mean infeed rate for a metered feeder (units per minute).
    #[serde(default)]
    pub infeed_per_min: Option<f64>,
}

/// One sort station.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StationSpec {
    /// Name for reports; default `station-<k>`.
    #[serde(default)]
    pub name: Option<String>,
    /// Name of the material it picks.
    pub material: String,
    /// Start of its reach along the belt (m from the infeed).
    pub start_m: f64,
    /// End of its reach (m from the infeed).
    pub end_m: f64,
    /// Most picks per minute (units per minute).
    pub capacity_per_min: f64,
    /// Free text: `human`, `robot`, `optical`...
    #[serde(default)]
    pub kind: Option<String>,
}

/// Where the infeed comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum InfeedSource {
    /// The MRF-like generator.
    #[default]
    Generated,
    /// The piecewise `schedule`.
    Schedule,
    /// A recorded CSV (`csv`).
    Csv,
}

/// The infeed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InfeedSpec {
    /// `hopper` (default) or `metered`.
    #[serde(default = "default_mode")]
    pub mode: InfeedMode,
    /// `generated` (default), `schedule` or `csv`.
    #[serde(default)]
    pub source: InfeedSource,
    /// Revenue per unit taken in ($/unit), default 0.
    #[serde(default)]
    pub tipping_fee: f64,
    /// Coefficient of variation of the fast per-material fluctuation.
    #[serde(default)]
    pub cv: f64,
    /// Correlation time of the fast fluctuation (s).
    #[serde(default = "default_corr")]
    pub correlation_s: f64,
    /// Coefficient of variation of the slow drift common to all materials.
    #[serde(default)]
    pub drift_cv: f64,
    /// Correlation time of the drift (s).
    #[serde(default = "default_drift_corr")]
    pub drift_correlation_s: f64,
    /// Composition surges.
    #[serde(default)]
    pub surges: Option<SurgeSpec>,
    /// Segments of a `schedule` source.
    #[serde(default)]
    pub schedule: Vec<ScheduleSegment>,
    /// Path of a `csv` source (relative to the formulation file).
    #[serde(default)]
    pub csv: Option<String>,
}

fn default_mode() -> InfeedMode {
    InfeedMode::Hopper
}
fn default_corr() -> f64 {
    30.0
}
fn default_drift_corr() -> f64 {
    600.0
}

/// Composition surges of the generator.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurgeSpec {
    /// Expected surges per hour.
    pub rate_per_hour: f64,
    /// Duration of one surge (s).
    pub duration_s: f64,
    /// Peak relative increase of the surging material (2.0 triples it at the peak).
    pub intensity: f64,
    /// Materials that may surge; default all.
    #[serde(default)]
    pub materials: Option<Vec<String>>,
}

/// One segment of a schedule: from `start_s` on, the given infeed per material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleSegment {
    /// Start time (s).
    pub start_s: f64,
    /// Infeed per material in the mode's unit (per metre, or per minute).
    pub infeed: Vec<f64>,
}

/// The infeed forecast the MPC plans with (DESIGN.md section 5).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Forecast {
    /// The long-run mean composition.
    #[default]
    Mean,
    /// The last estimated infeed held over the horizon.
    Persistence,
    /// The last estimate decaying to the mean with time constant `blend_s`.
    Blend,
    /// No infeed.
    Zero,
    /// The true future (bounds only, never a real controller).
    Oracle,
}

/// Value given to material still on the belt at the horizon's end.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Terminal {
    /// Nothing (the paper).
    #[default]
    None,
    /// Each unit upstream of the end of a station of its material is worth
    /// `w price - (1-w) opportunity_cost`, `w` its expected sort fraction; one past them
    /// costs `opportunity_cost`.
    Expected,
}

/// MPC settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MpcSpec {
    /// Horizon (steps); default `ceil(m / r_min)`, the transit time at the slowest speed.
    #[serde(default)]
    pub horizon_steps: Option<usize>,
    /// Infeed forecast.
    #[serde(default)]
    pub forecast: Forecast,
    /// Time constant of the `blend` forecast (s); default 30.
    #[serde(default)]
    pub blend_s: Option<f64>,
    /// Terminal value.
    #[serde(default)]
    pub terminal: Terminal,
    /// Expected sort fraction `w` of the `expected` terminal value; default 0.5.
    #[serde(default)]
    pub terminal_sort_fraction: Option<f64>,
    /// Solver name (see `lcv solve --help`); default the toolkit's default solver.
    #[serde(default)]
    pub solver: Option<String>,
    /// Iteration budget per solve.
    #[serde(default)]
    pub max_iterations: Option<usize>,
    /// Wall-time budget per solve (ms).
    #[serde(default)]
    pub max_time_ms: Option<f64>,
    /// Move blocking: lengths (steps) of the blocks over which the planned speed change
    /// is held, finer first (`[1, 1, 2, 4, 8, 16]`); the last block extends to the
    /// horizon's end. Default: none (one change per step). Honoured by the solver
    /// `lbfgsb`, which gets it as its `move_blocks` setting.
    #[serde(default)]
    pub move_blocks: Option<Vec<usize>>,
}

fn finite(field: &str, v: f64) -> Result<f64> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(Error::invalid(field, format!("{v} is not a finite number")))
    }
}

fn positive(field: &str, v: f64) -> Result<f64> {
    if finite(field, v)? > 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(field, format!("{v} must be positive")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<f64> {
    if finite(field, v)? >= 0.0 {
        Ok(v)
    } else {
        Err(Error::invalid(field, format!("{v} must be >= 0")))
    }
}

/// `v` finite and at most `hi` (the plausible range of `formulations/README.md`).
fn at_most(field: &str, v: f64, hi: f64) -> Result<f64> {
    if finite(field, v)? <= hi {
        Ok(v)
    } else {
        Err(Error::invalid(field, format!("{} is beyond the plausible limit {hi:e}", super::show(v))))
    }
}

/// `v` finite with `|v| <= hi`.
fn magnitude(field: &str, v: f64, hi: f64) -> Result<f64> {
    if finite(field, v)?.abs() <= hi {
        Ok(v)
    } else {
        Err(Error::invalid(field, format!("{} is outside the plausible range [-{hi:e}, {hi:e}]", super::show(v))))
    }
}

impl Formulation {
    /// Index of the material called `name`.
    pub fn material_index(&self, name: &str) -> Option<usize> {
        self.materials.iter().position(|m| m.name == name)
    }

    /// Length of one control volume (m).
    pub fn dx_m(&self) -> f64 {
        self.belt.length_m / self.belt.volumes as f64
    }

    /// Checks every field; the error names the first bad one and why.
    pub fn validate(&self) -> Result<()> {
        let b = &self.belt;
        if b.volumes == 0 || b.volumes > MAX_VOLUMES {
            return Err(Error::invalid("belt.volumes", format!("{} is outside 1..={MAX_VOLUMES}", b.volumes)));
        }
        at_most("belt.length_m", positive("belt.length_m", b.length_m)?, MAX_LENGTH_M)?;
        at_most("belt.step_s", positive("belt.step_s", b.step_s)?, MAX_STEP_S)?;
        at_most("belt.speed_min_m_s", non_negative("belt.speed_min_m_s", b.speed_min_m_s)?, MAX_SPEED_M_S)?;
        at_most("belt.speed_max_m_s", b.speed_max_m_s, MAX_SPEED_M_S)?;
        if b.speed_max_m_s < b.speed_min_m_s {
            return Err(Error::invalid("belt.speed_max_m_s", format!("{} is below speed_min_m_s {}", b.speed_max_m_s, b.speed_min_m_s)));
        }
        let r_max = b.speed_max_m_s * b.step_s / self.dx_m();
        if r_max > b.volumes as f64 + 1e-9 {
            return Err(Error::invalid(
                "belt.speed_max_m_s",
                format!(
                    "{} m/s moves {r_max:.3} volumes per step, beyond the belt's {} volumes (shorten belt.step_s)",
                    b.speed_max_m_s, b.volumes
                ),
            ));
        }
        if let Some(v) = b.speed_initial_m_s {
            if !(finite("belt.speed_initial_m_s", v)? >= b.speed_min_m_s && v <= b.speed_max_m_s) {
                return Err(Error::invalid("belt.speed_initial_m_s", format!("{v} is outside [{}, {}]", b.speed_min_m_s, b.speed_max_m_s)));
            }
        }
        at_most("belt.accel_max_m_s2", non_negative("belt.accel_max_m_s2", b.accel_max_m_s2)?, MAX_ACCEL_M_S2)?;
        if let Some(d) = b.decel_max_m_s2 {
            at_most("belt.decel_max_m_s2", non_negative("belt.decel_max_m_s2", d)?, MAX_ACCEL_M_S2)?;
        }
        let n = self.materials.len();
        if n == 0 || n > MAX_MATERIALS {
            return Err(Error::invalid("materials", format!("{n} materials; 1..={MAX_MATERIALS} are allowed")));
        }
        for (i, m) in self.materials.iter().enumerate() {
            let f = |x: &str| format!("materials[{i}].{x}");
            if m.name.is_empty() || self.materials[..i].iter().any(|o| o.name == m.name) {
                return Err(Error::invalid(f("name"), format!("`{}` is empty or used twice", m.name)));
            }
            magnitude(&f("price"), m.price, MAX_PRICE)?;
            if let Some(o) = m.opportunity_cost {
                magnitude(&f("opportunity_cost"), o, MAX_PRICE)?;
            }
            let (want, other) = match self.infeed.mode {
                InfeedMode::Hopper => ("infeed_per_m", m.infeed_per_min),
                InfeedMode::Metered => ("infeed_per_min", m.infeed_per_m),
            };
            let mean = if self.infeed.mode == InfeedMode::Hopper { m.infeed_per_m } else { m.infeed_per_min };
            if other.is_some() {
                return Err(Error::invalid(
                    f(if want == "infeed_per_m" { "infeed_per_min" } else { "infeed_per_m" }),
                    format!("does not apply to infeed.mode = {:?}; give {want}", self.infeed.mode),
                ));
            }
            if self.infeed.source == InfeedSource::Generated {
                match mean {
                    Some(v) => {
                        at_most(&f(want), non_negative(&f(want), v)?, MAX_RATE)?;
                    }
                    None => return Err(Error::invalid(f(want), "missing: the generated infeed needs a mean per material")),
                }
            }
        }
        if self.stations.len() > MAX_STATIONS {
            return Err(Error::invalid("stations", format!("{} stations; at most {MAX_STATIONS}", self.stations.len())));
        }
        for (k, s) in self.stations.iter().enumerate() {
            let f = |x: &str| format!("stations[{k}].{x}");
            if self.material_index(&s.material).is_none() {
                return Err(Error::invalid(f("material"), format!("`{}` is not one of the materials", s.material)));
            }
            non_negative(&f("start_m"), s.start_m)?;
            finite(&f("end_m"), s.end_m)?;
            if s.end_m > b.length_m + 1e-9 {
                return Err(Error::invalid(f("end_m"), format!("{} is beyond the belt length {:.1}", s.end_m, b.length_m)));
            }
            if s.end_m <= s.start_m {
                return Err(Error::invalid(f("end_m"), format!("{} is not after start_m {}", s.end_m, s.start_m)));
            }
            at_most(&f("capacity_per_min"), non_negative(&f("capacity_per_min"), s.capacity_per_min)?, MAX_RATE)?;
        }
        if let Some(e) = &b.energy {
            at_most("belt.energy.kw_idle", non_negative("belt.energy.kw_idle", e.kw_idle)?, MAX_KW)?;
            at_most("belt.energy.kw_per_m_s", non_negative("belt.energy.kw_per_m_s", e.kw_per_m_s)?, MAX_KW)?;
            at_most("belt.energy.kw_per_m_s2", non_negative("belt.energy.kw_per_m_s2", e.kw_per_m_s2)?, MAX_KW)?;
        }
        if let Some(c) = &self.costs {
            at_most("costs.electricity_per_kwh", non_negative("costs.electricity_per_kwh", c.electricity_per_kwh)?, 1e3)?;
            at_most("costs.wear_per_m_s2", non_negative("costs.wear_per_m_s2", c.wear_per_m_s2)?, MAX_PRICE)?;
        }
        self.validate_infeed(n)?;
        self.validate_perception()?;
        self.validate_mpc()
    }

    fn validate_infeed(&self, n: usize) -> Result<()> {
        let inf = &self.infeed;
        magnitude("infeed.tipping_fee", inf.tipping_fee, MAX_PRICE)?;
        at_most("infeed.cv", non_negative("infeed.cv", inf.cv)?, MAX_CV)?;
        at_most("infeed.correlation_s", positive("infeed.correlation_s", inf.correlation_s)?, MAX_DURATION_S)?;
        at_most("infeed.drift_cv", non_negative("infeed.drift_cv", inf.drift_cv)?, MAX_CV)?;
        at_most("infeed.drift_correlation_s", positive("infeed.drift_correlation_s", inf.drift_correlation_s)?, MAX_DURATION_S)?;
        if let Some(s) = &inf.surges {
            at_most("infeed.surges.rate_per_hour", non_negative("infeed.surges.rate_per_hour", s.rate_per_hour)?, MAX_SURGES_PER_HOUR)?;
            at_most("infeed.surges.duration_s", positive("infeed.surges.duration_s", s.duration_s)?, MAX_SURGE_DURATION_S)?;
            at_most("infeed.surges.intensity", non_negative("infeed.surges.intensity", s.intensity)?, MAX_SURGE_INTENSITY)?;
            let concurrent = s.rate_per_hour * s.duration_s / 3600.0;
            if concurrent > MAX_CONCURRENT_SURGES {
                return Err(Error::invalid(
                    "infeed.surges.rate_per_hour",
                    format!(
                        "{} per hour of {} s each is {concurrent} surges on at once, beyond the limit {MAX_CONCURRENT_SURGES}",
                        s.rate_per_hour, s.duration_s
                    ),
                ));
            }
            if let Some(names) = &s.materials {
                if names.is_empty() {
                    return Err(Error::invalid("infeed.surges.materials", "is empty: name at least one material, or omit it for all"));
                }
                for (j, name) in names.iter().enumerate() {
                    if names[..j].contains(name) {
                        return Err(Error::invalid(format!("infeed.surges.materials[{j}]"), format!("`{name}` is listed twice")));
                    }
                }
            }
            for (j, name) in s.materials.iter().flatten().enumerate() {
                if self.material_index(name).is_none() {
                    return Err(Error::invalid(format!("infeed.surges.materials[{j}]"), format!("`{name}` is not one of the materials")));
                }
            }
        }
        match inf.source {
            InfeedSource::Schedule => {
                if inf.schedule.is_empty() {
                    return Err(Error::invalid("infeed.schedule", "source = \"schedule\" needs at least one segment"));
                }
                for (k, seg) in inf.schedule.iter().enumerate() {
                    let f = |x: &str| format!("infeed.schedule[{k}].{x}");
                    at_most(&f("start_s"), non_negative(&f("start_s"), seg.start_s)?, MAX_DURATION_S)?;
                    if k == 0 && seg.start_s != 0.0 {
                        return Err(Error::invalid(f("start_s"), "the first segment must start at 0"));
                    }
                    if k > 0 && seg.start_s <= inf.schedule[k - 1].start_s {
                        return Err(Error::invalid(f("start_s"), format!("{} is not after the previous segment", seg.start_s)));
                    }
                    if seg.infeed.len() != n {
                        return Err(Error::invalid(f("infeed"), format!("{} values; one per material ({n}) is needed", seg.infeed.len())));
                    }
                    for (i, &v) in seg.infeed.iter().enumerate() {
                        let field = format!("infeed.schedule[{k}].infeed[{i}]");
                        at_most(&field, non_negative(&field, v)?, MAX_RATE)?;
                    }
                }
            }
            InfeedSource::Csv if inf.csv.is_none() => {
                return Err(Error::invalid("infeed.csv", "source = \"csv\" needs the path of the CSV"))
            }
            _ => {}
        }
        Ok(())
    }

    fn validate_mpc(&self) -> Result<()> {
        let mpc = &self.mpc;
        let dx = self.dx_m();
        let r_min = self.belt.speed_min_m_s * self.belt.step_s / dx;
        let horizon = match mpc.horizon_steps {
            Some(0) => return Err(Error::invalid("mpc.horizon_steps", "must be at least 1")),
            Some(t) => t,
            None if r_min <= 0.0 => {
                return Err(Error::invalid(
                    "mpc.horizon_steps",
                    "required when belt.speed_min_m_s is 0 (the default transit-time horizon is infinite)",
                ))
            }
            None => (self.belt.volumes as f64 / r_min).ceil() as usize,
        };
        let size = self.materials.len().saturating_mul(self.belt.volumes).saturating_mul(horizon);
        if size > MAX_STATE_HORIZON {
            return Err(Error::invalid(
                if mpc.horizon_steps.is_some() { "mpc.horizon_steps" } else { "belt.volumes" },
                format!("materials x volumes x horizon = {size} exceeds the limit {MAX_STATE_HORIZON}"),
            ));
        }
        if let Some(b) = mpc.blend_s {
            at_most("mpc.blend_s", positive("mpc.blend_s", b)?, MAX_DURATION_S)?;
        }
        if let Some(w) = mpc.terminal_sort_fraction {
            if !(0.0..=1.0).contains(&finite("mpc.terminal_sort_fraction", w)?) {
                return Err(Error::invalid("mpc.terminal_sort_fraction", format!("{w} is outside [0, 1]")));
            }
        }
        if let Some(t) = mpc.max_time_ms {
            at_most("mpc.max_time_ms", positive("mpc.max_time_ms", t)?, MAX_TIME_MS)?;
            if t < MIN_TIME_MS {
                return Err(Error::invalid("mpc.max_time_ms", format!("{t} ms is below {MIN_TIME_MS} ms (a microsecond)")));
            }
        }
        if let Some(i) = mpc.max_iterations {
            if i > MAX_ITERATIONS {
                return Err(Error::invalid("mpc.max_iterations", format!("{i} is beyond the limit {MAX_ITERATIONS}")));
            }
        }
        if let Some(b) = &mpc.move_blocks {
            crate::mpc::blocking::validate_lengths("mpc.move_blocks", b)?;
        }
        if let Some(name) = &mpc.solver {
            if !crate::solvers::SOLVERS.iter().any(|(n, _)| n == name) {
                return Err(Error::invalid(
                    "mpc.solver",
                    format!(
                        "`{name}` is not a solver; known: {}",
                        crate::solvers::SOLVERS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }
}
