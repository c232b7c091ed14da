//! The network formulation file (`formulations/network-*.toml`): belts, transfer edges,
//! external feeds and operating costs in physical units; validation naming the field; and
//! resolution to the per-step [`NetModel`].

use serde::{Deserialize, Serialize};

use super::model::{Edge, Energy, Feed, NetBelt, NetModel, Source};
use crate::error::{Error, Result};
use crate::formulation::{
    BeltSpec, CameraSpec, EstimationSpec, Formulation, InfeedSource, InfeedSpec, MaterialSpec, MpcSpec, PlantKind, StationSpec, SurgeSpec,
    MAX_LENGTH_M, MAX_MATERIALS, MAX_PRICE, MAX_RATE, MAX_SPEED_M_S, MAX_STATIONS,
};
pub use crate::formulation::{CostSpec, EnergySpec};
use crate::infeed::{GeneratorParams, SurgeParams};
use crate::model::{Belt, Economics, InfeedMode, Station};

/// Largest number of belts of a network.
pub const MAX_BELTS: usize = 64;
/// Largest number of control volumes of one network belt.
pub const MAX_NET_VOLUMES: usize = 10_000;
/// Largest number of transfer edges.
pub const MAX_EDGES: usize = 1_024;
/// Largest transfer delay (steps).
pub const MAX_DELAY_STEPS: usize = 10_000;
/// Largest `belts x materials x volumes x horizon` of an MPC problem: the recorded
/// trajectory of the gradient holds this many f64 values (400 MB), so a typo cannot
/// allocate gigabytes.
pub const MAX_NET_STATE_HORIZON: usize = 50_000_000;
pub use crate::formulation::MAX_KW;

/// A whole network formulation file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetworkSpec {
    /// Short name (`network-2belt`).
    pub name: String,
    /// What it models and where its numbers come from.
    #[serde(default)]
    pub description: String,
    /// The unit of every quantity (`items` or `kg`).
    #[serde(default = "default_unit")]
    pub quantity_unit: String,
    /// Seed of the infeed streams.
    #[serde(default)]
    pub seed: u64,
    /// Time step of every belt (s).
    pub step_s: f64,
    /// Materials, in state order (shared by all belts).
    pub materials: Vec<NetMaterialSpec>,
    /// The belts.
    pub belts: Vec<NetBeltSpec>,
    /// Transfers between belts.
    #[serde(default)]
    pub edges: Vec<EdgeSpec>,
    /// External feeds onto named belts.
    pub feeds: Vec<FeedSpec>,
    /// Fluctuations of every external feed (the generator of the single-belt formulation).
    #[serde(default)]
    pub infeed: NetInfeedSpec,
    /// Operating costs (off by default).
    #[serde(default)]
    pub costs: CostSpec,
    /// MPC settings.
    #[serde(default)]
    pub mpc: NetMpcSpec,
    /// The camera over every belt (the single-belt `[camera]` schema, applied to each belt;
    /// its default window is the volumes upstream of the belt's first station).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<CameraSpec>,
    /// The Kalman filter of every belt (the single-belt `[estimation]` schema).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub estimation: Option<EstimationSpec>,
}

fn default_unit() -> String {
    "items".into()
}

/// One material of the network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetMaterialSpec {
    /// Name, unique.
    pub name: String,
    /// Revenue per unit sorted ($/unit).
    pub price: f64,
    /// Cost per targeted unit leaving the line unsorted ($/unit); default `price`.
    #[serde(default)]
    pub opportunity_cost: Option<f64>,
}

/// One belt of the network (every belt is fed metered: units per step whatever its speed).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetBeltSpec {
    /// Name, unique; edges and feeds refer to it.
    pub name: String,
    /// Length from infeed to discharge (m).
    pub length_m: f64,
    /// Number of control volumes.
    pub volumes: usize,
    /// Slowest speed (m/s).
    pub speed_min_m_s: f64,
    /// Fastest speed (m/s).
    pub speed_max_m_s: f64,
    /// Speed at the start of a run (m/s); default the middle of the range.
    #[serde(default)]
    pub speed_initial_m_s: Option<f64>,
    /// Largest speed-up per second (m/s^2).
    pub accel_max_m_s2: f64,
    /// Largest slow-down per second (m/s^2, positive); default `accel_max_m_s2`.
    #[serde(default)]
    pub decel_max_m_s2: Option<f64>,
    /// Drive power as a function of speed (default: none).
    #[serde(default)]
    pub energy: Option<EnergySpec>,
    /// Sort stations on this belt (the single-belt station schema).
    #[serde(default)]
    pub stations: Vec<StationSpec>,
}

/// A transfer: a belt's discharge, or one station's picked stream, onto another belt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EdgeSpec {
    /// The source belt.
    pub from: String,
    /// A station of the source belt: its picked stream is transferred instead of the discharge.
    #[serde(default)]
    pub station: Option<String>,
    /// The receiving belt.
    pub to: String,
    /// Fraction of the source stream transferred, in [0, 1], the same for every material;
    /// the rest leaves the line. Give this or `fractions`.
    #[serde(default)]
    pub fraction: Option<f64>,
    /// Fraction per material (a screen splits by material), each in [0, 1].
    #[serde(default)]
    pub fractions: Option<Vec<f64>>,
    /// Steps between leaving the source and entering the receiving belt.
    #[serde(default)]
    pub delay_steps: usize,
}

/// An external feed onto one belt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FeedSpec {
    /// The receiving belt.
    pub belt: String,
    /// Mean rate per material (units per minute), in material order.
    pub per_min: Vec<f64>,
}

/// Fluctuations of the external feeds (DESIGN.md section 7): the same generator as a
/// single-belt formulation, one independent stream per feed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetInfeedSpec {
    /// Revenue per unit fed from outside ($/unit).
    #[serde(default)]
    pub tipping_fee: f64,
    /// Coefficient of variation of the fast per-material fluctuation.
    #[serde(default)]
    pub cv: f64,
    /// Its correlation time (s).
    #[serde(default = "default_corr")]
    pub correlation_s: f64,
    /// Coefficient of variation of the slow common drift.
    #[serde(default)]
    pub drift_cv: f64,
    /// Its correlation time (s).
    #[serde(default = "default_drift_corr")]
    pub drift_correlation_s: f64,
    /// Composition surges.
    #[serde(default)]
    pub surges: Option<SurgeSpec>,
}

impl Default for NetInfeedSpec {
    fn default() -> Self {
        NetInfeedSpec { tipping_fee: 0.0, cv: 0.0, correlation_s: 30.0, drift_cv: 0.0, drift_correlation_s: 600.0, surges: None }
    }
}

fn default_corr() -> f64 {
    30.0
}
fn default_drift_corr() -> f64 {
    600.0
}

/// MPC settings of a network.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NetMpcSpec {
    /// Horizon (steps).
    #[serde(default = "default_horizon")]
    pub horizon_steps: usize,
    /// Iteration budget of one solve.
    #[serde(default = "default_iterations")]
    pub max_iterations: usize,
}

impl Default for NetMpcSpec {
    fn default() -> Self {
        NetMpcSpec { horizon_steps: default_horizon(), max_iterations: default_iterations() }
    }
}

fn default_horizon() -> usize {
    60
}
fn default_iterations() -> usize {
    30
}

fn bad<T>(field: impl Into<String>, reason: impl Into<String>) -> Result<T> {
    Err(Error::invalid(field, reason))
}

/// `v` finite and within `[lo, hi]`.
fn within(field: &str, v: f64, lo: f64, hi: f64) -> Result<f64> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(v)
    } else {
        bad(field, format!("{v} is outside [{lo}, {hi:e}]"))
    }
}

impl NetworkSpec {
    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let spec: NetworkSpec = toml::from_str(text).map_err(|e| Error::parse(origin, e.message()))?;
        spec.validate()?;
        Ok(spec)
    }

    /// Loads and validates a network formulation file (a regular file of at most
    /// [`crate::io::MAX_FORMULATION_BYTES`]).
    pub fn load(path: &str) -> Result<Self> {
        let text = crate::io::read_text_limited(path, crate::io::MAX_FORMULATION_BYTES)?;
        Self::from_toml_str(&text, path)
    }

    fn belt_index(&self, name: &str) -> Option<usize> {
        self.belts.iter().position(|b| b.name == name)
    }

    /// Checks every field; the error names the first bad one.
    pub fn validate(&self) -> Result<()> {
        within("step_s", self.step_s, 1e-6, 3600.0)?;
        let n = self.materials.len();
        if n == 0 || n > MAX_MATERIALS {
            return bad("materials", format!("{n} materials; 1..={MAX_MATERIALS} are allowed"));
        }
        for (i, m) in self.materials.iter().enumerate() {
            if m.name.is_empty() || self.materials[..i].iter().any(|o| o.name == m.name) {
                return bad(format!("materials[{i}].name"), format!("`{}` is empty or used twice", m.name));
            }
            within(&format!("materials[{i}].price"), m.price, -MAX_PRICE, MAX_PRICE)?;
            if let Some(o) = m.opportunity_cost {
                within(&format!("materials[{i}].opportunity_cost"), o, -MAX_PRICE, MAX_PRICE)?;
            }
        }
        if self.belts.is_empty() || self.belts.len() > MAX_BELTS {
            return bad("belts", format!("{} belts; 1..={MAX_BELTS} are allowed", self.belts.len()));
        }
        for (b, belt) in self.belts.iter().enumerate() {
            self.validate_belt(b, belt)?;
        }
        if self.edges.len() > MAX_EDGES {
            return bad("edges", format!("{} edges; at most {MAX_EDGES}", self.edges.len()));
        }
        for (e, edge) in self.edges.iter().enumerate() {
            let f = |x: &str| format!("edges[{e}].{x}");
            let Some(src) = self.belt_index(&edge.from) else {
                return bad(f("from"), format!("`{}` is not one of the belts", edge.from));
            };
            if let Some(st) = &edge.station {
                let known = self.belts[src].stations.iter().enumerate().any(|(k, s)| station_name(s, k) == *st);
                if !known {
                    return bad(f("station"), format!("`{st}` is not a station of belt `{}`", edge.from));
                }
            }
            if self.belt_index(&edge.to).is_none() {
                return bad(f("to"), format!("`{}` is not one of the belts", edge.to));
            }
            match (&edge.fraction, &edge.fractions) {
                (Some(v), None) => {
                    if !(v.is_finite() && (0.0..=1.0).contains(v)) {
                        return bad(f("fraction"), format!("{v} is outside [0, 1]"));
                    }
                }
                (None, Some(vs)) => {
                    if vs.len() != n {
                        return bad(f("fractions"), format!("{} values; one per material ({n}) is needed", vs.len()));
                    }
                    for (i, v) in vs.iter().enumerate() {
                        if !(v.is_finite() && (0.0..=1.0).contains(v)) {
                            return bad(format!("edges[{e}].fractions[{i}]"), format!("{v} is outside [0, 1]"));
                        }
                    }
                }
                _ => return bad(f("fraction"), "give exactly one of `fraction` (all materials) and `fractions` (one per material)"),
            }
            if edge.delay_steps > MAX_DELAY_STEPS {
                return bad(f("delay_steps"), format!("{} is beyond the limit {MAX_DELAY_STEPS}", edge.delay_steps));
            }
        }
        // Fractions per source and material sum to at most 1.
        for (e, edge) in self.edges.iter().enumerate() {
            let total = (0..n)
                .map(|i| {
                    self.edges
                        .iter()
                        .filter(|o| o.from == edge.from && o.station == edge.station)
                        .map(|o| edge_fraction(o, n)[i])
                        .sum::<f64>()
                })
                .fold(0.0, f64::max);
            if total > 1.0 + 1e-12 {
                let what = match &edge.station {
                    Some(s) => format!("station `{s}` of belt `{}`", edge.from),
                    None => format!("the discharge of belt `{}`", edge.from),
                };
                return bad(format!("edges[{e}].fraction"), format!("the fractions out of {what} sum to {total}, above 1"));
            }
        }
        if self.zero_delay_order().is_none() {
            let e = self.edges.iter().position(|e| e.delay_steps == 0).unwrap_or(0);
            return bad(
                format!("edges[{e}].delay_steps"),
                "the edges with delay_steps = 0 form a cycle: give a recirculation a delay of at least 1 step",
            );
        }
        if self.feeds.is_empty() {
            return bad("feeds", "at least one external feed is needed");
        }
        for (k, feed) in self.feeds.iter().enumerate() {
            if self.belt_index(&feed.belt).is_none() {
                return bad(format!("feeds[{k}].belt"), format!("`{}` is not one of the belts", feed.belt));
            }
            if feed.per_min.len() != n {
                return bad(format!("feeds[{k}].per_min"), format!("{} values; one per material ({n}) is needed", feed.per_min.len()));
            }
            for (i, &v) in feed.per_min.iter().enumerate() {
                within(&format!("feeds[{k}].per_min[{i}]"), v, 0.0, MAX_RATE)?;
            }
        }
        let inf = &self.infeed;
        within("infeed.tipping_fee", inf.tipping_fee, -MAX_PRICE, MAX_PRICE)?;
        within("infeed.cv", inf.cv, 0.0, 10.0)?;
        within("infeed.correlation_s", inf.correlation_s, 1e-6, 1e9)?;
        within("infeed.drift_cv", inf.drift_cv, 0.0, 10.0)?;
        within("infeed.drift_correlation_s", inf.drift_correlation_s, 1e-6, 1e9)?;
        if let Some(s) = &inf.surges {
            within("infeed.surges.rate_per_hour", s.rate_per_hour, 0.0, 3600.0)?;
            within("infeed.surges.duration_s", s.duration_s, 1e-6, 86_400.0)?;
            within("infeed.surges.intensity", s.intensity, 0.0, 100.0)?;
            if s.rate_per_hour * s.duration_s / 3600.0 > 1000.0 {
                return bad("infeed.surges.rate_per_hour", "more than 1000 surges on at once");
            }
            for (j, name) in s.materials.iter().flatten().enumerate() {
                if !self.materials.iter().any(|m| &m.name == name) {
                    return bad(format!("infeed.surges.materials[{j}]"), format!("`{name}` is not one of the materials"));
                }
            }
        }
        within("costs.electricity_per_kwh", self.costs.electricity_per_kwh, 0.0, 1e3)?;
        within("costs.wear_per_m_s2", self.costs.wear_per_m_s2, 0.0, MAX_PRICE)?;
        let t = self.mpc.horizon_steps;
        if t == 0 || t > 100_000 {
            return bad("mpc.horizon_steps", format!("{t} is outside 1..=100000"));
        }
        if self.mpc.max_iterations == 0 || self.mpc.max_iterations > 1_000_000 {
            return bad("mpc.max_iterations", format!("{} is outside 1..=1000000", self.mpc.max_iterations));
        }
        let nm: usize = self.belts.iter().map(|b| b.volumes).sum::<usize>().saturating_mul(n);
        let size = nm.saturating_mul(t + 1);
        if size > MAX_NET_STATE_HORIZON {
            return bad(
                "mpc.horizon_steps",
                format!("belts x materials x volumes x horizon = {size} exceeds the limit {MAX_NET_STATE_HORIZON}"),
            );
        }
        for b in 0..self.belts.len() {
            // The camera and filter of each belt, checked as the single-belt sections are
            // (errors name `camera.*` / `estimation.*`, or `belts[b].volumes` for a filter too large).
            let f = self.belt_formulation(b, &vec![0.0; n]);
            f.validate_perception()?;
            f.check_filter_size().map_err(|_| {
                Error::invalid(format!("belts[{b}].volumes"), format!("the Kalman filter of belt `{}` is too large", self.belts[b].name))
            })?;
        }
        Ok(())
    }

    fn validate_belt(&self, b: usize, belt: &NetBeltSpec) -> Result<()> {
        let f = |x: &str| format!("belts[{b}].{x}");
        if belt.name.is_empty() || self.belts[..b].iter().any(|o| o.name == belt.name) {
            return bad(f("name"), format!("`{}` is empty or used twice", belt.name));
        }
        if belt.volumes == 0 || belt.volumes > MAX_NET_VOLUMES {
            return bad(f("volumes"), format!("{} is outside 1..={MAX_NET_VOLUMES}", belt.volumes));
        }
        within(&f("length_m"), belt.length_m, 1e-6, MAX_LENGTH_M)?;
        within(&f("speed_min_m_s"), belt.speed_min_m_s, 0.0, MAX_SPEED_M_S)?;
        within(&f("speed_max_m_s"), belt.speed_max_m_s, belt.speed_min_m_s, MAX_SPEED_M_S)?;
        let dx = belt.length_m / belt.volumes as f64;
        let r_max = belt.speed_max_m_s * self.step_s / dx;
        if r_max > belt.volumes as f64 + 1e-9 {
            return bad(
                f("speed_max_m_s"),
                format!("{} m/s moves {r_max:.3} volumes per step, beyond the belt's {} volumes", belt.speed_max_m_s, belt.volumes),
            );
        }
        if let Some(v) = belt.speed_initial_m_s {
            within(&f("speed_initial_m_s"), v, belt.speed_min_m_s, belt.speed_max_m_s)?;
        }
        within(&f("accel_max_m_s2"), belt.accel_max_m_s2, 0.0, 100.0)?;
        if let Some(d) = belt.decel_max_m_s2 {
            within(&f("decel_max_m_s2"), d, 0.0, 100.0)?;
        }
        if let Some(e) = &belt.energy {
            within(&f("energy.kw_idle"), e.kw_idle, 0.0, MAX_KW)?;
            within(&f("energy.kw_per_m_s"), e.kw_per_m_s, 0.0, MAX_KW)?;
            within(&f("energy.kw_per_m_s2"), e.kw_per_m_s2, 0.0, MAX_KW)?;
        }
        if belt.stations.len() > MAX_STATIONS {
            return bad(f("stations"), format!("{} stations; at most {MAX_STATIONS}", belt.stations.len()));
        }
        for (k, s) in belt.stations.iter().enumerate() {
            let g = |x: &str| format!("belts[{b}].stations[{k}].{x}");
            if !self.materials.iter().any(|m| m.name == s.material) {
                return bad(g("material"), format!("`{}` is not one of the materials", s.material));
            }
            within(&g("start_m"), s.start_m, 0.0, belt.length_m)?;
            within(&g("end_m"), s.end_m, 0.0, belt.length_m + 1e-9)?;
            if s.end_m <= s.start_m {
                return bad(g("end_m"), format!("{} is not after start_m {}", s.end_m, s.start_m));
            }
            within(&g("capacity_per_min"), s.capacity_per_min, 0.0, MAX_RATE)?;
            let name = station_name(s, k);
            if belt.stations[..k].iter().enumerate().any(|(j, o)| station_name(o, j) == name) {
                return bad(g("name"), format!("`{name}` is used twice on this belt"));
            }
        }
        Ok(())
    }

    /// An order of the belts in which every edge without delay goes from an earlier belt to
    /// a later one, or `None` when those edges form a cycle.
    fn zero_delay_order(&self) -> Option<Vec<usize>> {
        let nb = self.belts.len();
        let mut indeg = vec![0usize; nb];
        let arcs: Vec<(usize, usize)> = self
            .edges
            .iter()
            .filter(|e| e.delay_steps == 0)
            .filter_map(|e| Some((self.belt_index(&e.from)?, self.belt_index(&e.to)?)))
            .collect();
        for &(_, t) in &arcs {
            indeg[t] += 1;
        }
        let mut order = Vec::with_capacity(nb);
        let mut ready: Vec<usize> = (0..nb).rev().filter(|&b| indeg[b] == 0).collect();
        while let Some(b) = ready.pop() {
            order.push(b);
            for &(s, t) in &arcs {
                if s == b {
                    indeg[t] -= 1;
                    if indeg[t] == 0 {
                        ready.push(t);
                    }
                }
            }
        }
        (order.len() == nb).then_some(order)
    }

    /// The resolved model in per-step units (the spec must be valid).
    pub fn model(&self) -> NetModel {
        let dt = self.step_s;
        let n = self.materials.len();
        let mat = |name: &str| self.materials.iter().position(|m| m.name == name).expect("validated");
        let belts: Vec<NetBelt> = self
            .belts
            .iter()
            .map(|b| {
                let m = b.volumes;
                let dx = b.length_m / m as f64;
                let to_r = |v: f64| v * dt / dx;
                let stations = b
                    .stations
                    .iter()
                    .enumerate()
                    .map(|(k, s)| {
                        let first = ((s.start_m / dx + 1e-9).floor() as usize).min(m - 1);
                        let end = ((s.end_m / dx - 1e-9).ceil() as usize).clamp(first + 1, m);
                        Station {
                            name: station_name(s, k),
                            material: mat(&s.material),
                            first,
                            end,
                            capacity: s.capacity_per_min * dt / 60.0,
                        }
                    })
                    .collect();
                let decel = b.decel_max_m_s2.unwrap_or(b.accel_max_m_s2);
                let e = b.energy.clone().unwrap_or(EnergySpec { kw_idle: 0.0, kw_per_m_s: 0.0, kw_per_m_s2: 0.0 });
                NetBelt {
                    name: b.name.clone(),
                    belt: Belt {
                        volumes: m,
                        stations,
                        infeed_mode: InfeedMode::Metered,
                        r_min: to_r(b.speed_min_m_s),
                        r_max: to_r(b.speed_max_m_s).min(m as f64),
                        u_min: -to_r(decel * dt),
                        u_max: to_r(b.accel_max_m_s2 * dt),
                    },
                    dx_m: dx,
                    r_initial: to_r(b.speed_initial_m_s.unwrap_or(0.5 * (b.speed_min_m_s + b.speed_max_m_s))),
                    energy: Energy { kw_idle: e.kw_idle, kw_per_m_s: e.kw_per_m_s, kw_per_m_s2: e.kw_per_m_s2 },
                }
            })
            .collect();
        let edges = self
            .edges
            .iter()
            .map(|e| {
                let from = self.belt_index(&e.from).expect("validated");
                let source = match &e.station {
                    None => Source::Discharge(from),
                    Some(st) => Source::Station(from, belts[from].belt.stations.iter().position(|s| &s.name == st).expect("validated")),
                };
                Edge { source, to: self.belt_index(&e.to).expect("validated"), fraction: edge_fraction(e, n), delay: e.delay_steps }
            })
            .collect();
        let feeds = self
            .feeds
            .iter()
            .map(|f| Feed { belt: self.belt_index(&f.belt).expect("validated"), mean: f.per_min.iter().map(|v| v * dt / 60.0).collect() })
            .collect();
        let economics = Economics {
            price: self.materials.iter().map(|m| m.price).collect(),
            opportunity_cost: self.materials.iter().map(|m| m.opportunity_cost.unwrap_or(m.price)).collect(),
            tipping_fee: self.infeed.tipping_fee,
        };
        NetModel::new(
            self.materials.iter().map(|m| m.name.clone()).collect(),
            belts,
            edges,
            feeds,
            economics,
            dt,
            self.costs.electricity_per_kwh,
            self.costs.wear_per_m_s2,
            self.zero_delay_order().expect("validated"),
        )
    }

    /// Per-step generator parameters of feed `k` (its mean, the shared fluctuations).
    pub fn generator_params(&self, k: usize) -> GeneratorParams {
        let dt = self.step_s;
        let inf = &self.infeed;
        let surges = inf.surges.as_ref().map(|s| SurgeParams {
            rate_per_step: s.rate_per_hour * dt / 3600.0,
            duration_steps: s.duration_s / dt,
            intensity: s.intensity,
            materials: match &s.materials {
                Some(names) => names.iter().filter_map(|n| self.materials.iter().position(|m| &m.name == n)).collect(),
                None => (0..self.materials.len()).collect(),
            },
        });
        GeneratorParams {
            mean: self.feeds[k].per_min.iter().map(|v| v * dt / 60.0).collect(),
            cv: inf.cv,
            correlation_steps: inf.correlation_s / dt,
            drift_cv: inf.drift_cv,
            drift_correlation_steps: inf.drift_correlation_s / dt,
            surges,
        }
    }

    /// The external infeed of `steps` steps for `seed`: one series per belt (zero where no
    /// feed), each `steps * n` step-major (per-step units). Feeds onto the same belt add.
    pub fn infeed(&self, steps: usize, seed: u64) -> Vec<Vec<f64>> {
        let n = self.materials.len();
        let mut out = vec![vec![0.0; steps * n]; self.belts.len()];
        for (k, feed) in self.feeds.iter().enumerate() {
            let b = self.belt_index(&feed.belt).expect("validated");
            let series = self.generator_params(k).generate(steps, seed.wrapping_add((k as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)));
            out[b].iter_mut().zip(&series.values).for_each(|(a, v)| *a += v);
        }
        out
    }

    /// The expected external infeed per belt and material (per-step units, surges included).
    pub fn mean_infeed(&self) -> Vec<Vec<f64>> {
        let n = self.materials.len();
        let mut out = vec![vec![0.0; n]; self.belts.len()];
        for (k, feed) in self.feeds.iter().enumerate() {
            let b = self.belt_index(&feed.belt).expect("validated");
            out[b].iter_mut().zip(self.generator_params(k).expected_mean()).for_each(|(a, v)| *a += v);
        }
        out
    }
}

impl NetworkSpec {
    /// Belt `b` as a single-belt formulation, for its camera and Kalman filter: its
    /// geometry, speeds and stations, a metered generated infeed of mean `inflow_per_step`
    /// (per material, per-step units: what enters the belt, external feed and transfers),
    /// the network's fluctuation figures and its `[camera]` and `[estimation]` sections.
    pub fn belt_formulation(&self, b: usize, inflow_per_step: &[f64]) -> Formulation {
        let belt = &self.belts[b];
        let inf = &self.infeed;
        Formulation {
            name: format!("{}/{}", self.name, belt.name),
            description: String::new(),
            plant: PlantKind::Lcv,
            quantity_unit: self.quantity_unit.clone(),
            seed: self.seed,
            belt: BeltSpec {
                length_m: belt.length_m,
                volumes: belt.volumes,
                step_s: self.step_s,
                speed_min_m_s: belt.speed_min_m_s,
                speed_max_m_s: belt.speed_max_m_s,
                speed_initial_m_s: belt.speed_initial_m_s,
                accel_max_m_s2: belt.accel_max_m_s2,
                decel_max_m_s2: belt.decel_max_m_s2,
                energy: None,
            },
            materials: self
                .materials
                .iter()
                .zip(inflow_per_step)
                .map(|(m, q)| MaterialSpec {
                    name: m.name.clone(),
                    price: m.price,
                    opportunity_cost: m.opportunity_cost,
                    infeed_per_m: None,
                    infeed_per_min: Some(q * 60.0 / self.step_s),
                })
                .collect(),
            stations: belt.stations.clone(),
            infeed: InfeedSpec {
                mode: InfeedMode::Metered,
                source: InfeedSource::Generated,
                tipping_fee: inf.tipping_fee,
                cv: inf.cv,
                correlation_s: inf.correlation_s,
                drift_cv: inf.drift_cv,
                drift_correlation_s: inf.drift_correlation_s,
                surges: None,
                schedule: Vec::new(),
                csv: None,
            },
            mpc: MpcSpec::default(),
            costs: None,
            items: None,
            camera: self.camera.clone(),
            estimation: self.estimation.clone(),
            origin: self.name.clone(),
            base_dir: None,
        }
    }
}

fn station_name(s: &StationSpec, k: usize) -> String {
    s.name.clone().unwrap_or_else(|| format!("station-{k}"))
}

/// The per-material fractions of a (valid) edge.
fn edge_fraction(e: &EdgeSpec, n: usize) -> Vec<f64> {
    match (&e.fraction, &e.fractions) {
        (Some(v), _) => vec![*v; n],
        (None, Some(vs)) => vs.clone(),
        (None, None) => vec![0.0; n],
    }
}

/// The network formulations shipped in `formulations/`, by name.
const BUILTIN_NETWORKS: &[(&str, &str)] = &[
    ("network-2belt", include_str!("../../formulations/network-2belt.toml")),
    ("network-mrf", include_str!("../../formulations/network-mrf.toml")),
];

/// Names of the built-in network formulations.
pub fn builtin_network_names() -> Vec<&'static str> {
    BUILTIN_NETWORKS.iter().map(|(n, _)| *n).collect()
}

/// Whether `name_or_path` names a network formulation: a built-in network, or a file whose
/// top level has a `belts` table array (a single-belt formulation has `belt`).
pub fn is_network(name_or_path: &str) -> bool {
    let path = std::path::Path::new(name_or_path);
    if path.exists() {
        return crate::io::read_text_limited(path, crate::io::MAX_FORMULATION_BYTES)
            .ok()
            .and_then(|t| t.parse::<toml::Table>().ok())
            .is_some_and(|t| t.contains_key("belts"));
    }
    let name = name_or_path.strip_suffix(".toml").unwrap_or(name_or_path);
    BUILTIN_NETWORKS.iter().any(|(n, _)| *n == name)
}

impl NetworkSpec {
    /// Loads a network formulation by path, or by the name of a built-in one (`network-2belt`).
    pub fn load_named(name_or_path: &str) -> Result<Self> {
        if std::path::Path::new(name_or_path).exists() {
            return Self::load(name_or_path);
        }
        let name = name_or_path.strip_suffix(".toml").unwrap_or(name_or_path);
        match BUILTIN_NETWORKS.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => Self::from_toml_str(text, name),
            None => bad(
                "formulation",
                format!("`{name_or_path}` is neither a file nor a built-in network ({})", builtin_network_names().join(", ")),
            ),
        }
    }
}
