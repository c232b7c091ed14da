//! Benchmark suites: the TOML a user edits (schema in `benchmarks/README.md`), its
//! validation (errors name the field, exit 2), and its expansion into a deterministic,
//! ordered list of jobs.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::formulation::{Forecast, Formulation, MAX_ITERATIONS, MAX_STEPS, MAX_VOLUMES};
use crate::instance::{snapshot, Instance};
use crate::mpc::Budget;
use crate::rng::Stream;
use crate::solvers::Settings;

/// What a suite measures.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SuiteKind {
    /// One solve per (instance, solver, repetition), scored on the true model.
    #[default]
    OpenLoop,
    /// Closed-loop runs per (formulation, seed, controller).
    ClosedLoop,
}

/// A whole suite file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Suite {
    /// Short name (`paper-scale`); names the results directory.
    pub name: String,
    /// What the suite is for.
    #[serde(default)]
    pub description: String,
    /// `open-loop` (default) or `closed-loop`.
    #[serde(default)]
    pub kind: SuiteKind,
    /// Seed from which every derived seed and snapshot step is drawn.
    #[serde(default)]
    pub seed: u64,
    /// Repetitions of each solve (open loop); times are summarised by their median.
    #[serde(default = "one")]
    pub repetitions: usize,
    /// Wall-time limit of one solve (s): the solver's budget, and the time a failure is
    /// charged in the aggregates.
    pub time_limit_s: f64,
    /// Iteration budget of one solve.
    #[serde(default = "default_iterations")]
    pub max_iterations: usize,
    /// Denominator floor of relative gaps ($): `gap = (ref - value) / max(|ref|, gap_floor)`.
    #[serde(default = "default_gap_floor")]
    pub gap_floor: f64,
    /// Instance sets (open loop).
    #[serde(default)]
    pub instances: Vec<InstanceSet>,
    /// Solvers with their settings (open loop).
    #[serde(default)]
    pub solvers: Vec<SolverEntry>,
    /// Tolerance profiles (open loop); default one profile `default` with `gap_tol = 1e-3`.
    #[serde(default)]
    pub profiles: Vec<Profile>,
    /// The closed-loop protocol (closed loop).
    #[serde(default)]
    pub closed_loop: Option<ClosedLoopSpec>,
    /// Directory relative paths are resolved against; not read from files.
    #[serde(skip)]
    pub base_dir: Option<PathBuf>,
}

fn one() -> usize {
    1
}
fn default_iterations() -> usize {
    200
}
fn default_gap_floor() -> f64 {
    1e-6
}

/// A set of instances: snapshots of runs of one formulation, or instance JSON files.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceSet {
    /// Name of the set (unique in the suite).
    pub name: String,
    /// Formulation (built-in name or path relative to the suite file).
    #[serde(default)]
    pub formulation: Option<String>,
    /// Instance JSON files (relative to the suite file), instead of a formulation.
    #[serde(default)]
    pub files: Vec<String>,
    /// A timing set (`lcv-timing-set/1`: instances with their start plans, see
    /// `src/paper/timing_set.rs`): a path relative to the suite file, or `paper-3mat-cold` /
    /// `paper-3mat-warm` for the sets the build embeds. Every solver starts from each
    /// entry's start plan; instead of a formulation or files.
    #[serde(default)]
    pub timing_set: Option<String>,
    /// Snapshot steps; or draw `random_steps` of them.
    #[serde(default)]
    pub steps: Vec<usize>,
    /// Draw snapshot steps uniformly from a range.
    #[serde(default)]
    pub random_steps: Option<RandomSteps>,
    /// Infeed seeds; or draw `seed_count` of them from the suite seed.
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Number of seeds drawn from the suite seed when `seeds` is empty; default 1.
    #[serde(default)]
    pub seed_count: Option<usize>,
    /// Speed of the run up to the snapshot (m/s); default the formulation's initial speed.
    #[serde(default)]
    pub speed_m_s: Option<f64>,
    /// Forecast of the instance; default the formulation's.
    #[serde(default)]
    pub forecast: Option<Forecast>,
    /// Sweep: numbers of control volumes (belt length kept).
    #[serde(default)]
    pub volumes: Vec<usize>,
    /// Sweep: horizons (steps).
    #[serde(default)]
    pub horizon_steps: Vec<usize>,
}

/// Snapshot steps drawn uniformly from `min..=max`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RandomSteps {
    /// How many.
    pub count: usize,
    /// Earliest step.
    pub min: usize,
    /// Latest step.
    pub max: usize,
}

/// A solver of the suite.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverEntry {
    /// Registered name (`crate::solvers::SOLVERS`).
    pub name: String,
    /// Label in the results (unique); default the name.
    #[serde(default)]
    pub label: Option<String>,
    /// Settings passed to `crate::solvers::build`.
    #[serde(default)]
    pub settings: Settings,
    /// This solver's wall-time budget per solve (s), instead of the suite's `time_limit_s`
    /// (at most it): e.g. an anytime solver measured at 20 ms and at 1 s in one suite.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit_s: Option<f64>,
}

impl SolverEntry {
    /// The label in the results.
    pub fn label(&self) -> &str {
        self.label.as_deref().unwrap_or(&self.name)
    }
}

/// A tolerance profile: when a solve counts as a success.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Profile {
    /// Name (unique).
    pub name: String,
    /// Largest relative gap to the best value any solver found.
    pub gap_tol: f64,
    /// Largest relative gap to the certified bound, if required.
    #[serde(default)]
    pub bound_gap_tol: Option<f64>,
    /// Largest wall time of a successful solve (s), if tighter than the suite's
    /// `time_limit_s`: "within 20 ms".
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time_limit_s: Option<f64>,
}

/// The closed-loop protocol of a `closed-loop` suite.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClosedLoopSpec {
    /// Formulations (built-in names or paths relative to the suite file).
    pub formulations: Vec<String>,
    /// Seeds; or draw `seed_count` from the suite seed.
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Number of seeds drawn when `seeds` is empty.
    #[serde(default)]
    pub seed_count: Option<usize>,
    /// Simulated time per run (h).
    pub hours: f64,
    /// Controllers.
    pub controllers: Vec<ControllerSpec>,
    /// Also run `best-constant` once per (formulation, seed) as the hindsight reference;
    /// default true.
    #[serde(default = "yes")]
    pub best_constant: bool,
}

fn yes() -> bool {
    true
}

/// A controller of a closed-loop suite, as the closed-loop runner understands it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Controller kind: `mpc`, `constant`, `best-constant`, `local`, `oracle-mpc`...
    pub name: String,
    /// Solver of an MPC controller (registered name).
    #[serde(default)]
    pub solver: Option<String>,
    /// Label in the results (unique); default `name` or `name:solver`.
    #[serde(default)]
    pub label: Option<String>,
    /// Settings of the controller and its solver.
    #[serde(default)]
    pub settings: Settings,
    /// Keys replacing those of the formulation's `[mpc]` section for this controller
    /// (`mpc` and `oracle-mpc` only): one suite compares formulations (forecast,
    /// terminal value, horizon, move blocking) paired seed by seed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mpc: Option<toml::Table>,
    /// What an `mpc` controller plans on: `camera` (the camera and the Kalman filter's
    /// estimate, the default) or `truth` (the plant's true state; the infeed still comes
    /// from the formulation's forecast). `oracle-mpc` always sees the truth.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observer: Option<String>,
}

impl ControllerSpec {
    /// The label in the results.
    pub fn label(&self) -> String {
        match (&self.label, &self.solver) {
            (Some(l), _) => l.clone(),
            (None, Some(s)) => format!("{}:{s}", self.name),
            (None, None) => self.name.clone(),
        }
    }
}

fn check(cond: bool, field: impl Into<String>, reason: impl Into<String>) -> Result<()> {
    if cond {
        Ok(())
    } else {
        Err(Error::invalid(field, reason))
    }
}

/// Every entry of `values` differs from the ones before it; the error names the repeat.
fn distinct<T: PartialEq + std::fmt::Display>(values: &[T], field: &dyn Fn(usize) -> String) -> Result<()> {
    for (j, v) in values.iter().enumerate() {
        check(!values[..j].contains(v), field(j), format!("{v} is listed twice (it would give duplicated rows)"))?;
    }
    Ok(())
}

/// Fields that are lists of a suite table, where an empty list given explicitly says
/// nothing (it would fall back to a default silently) and is rejected.
const NON_EMPTY_IF_GIVEN: &[&str] = &["seeds", "steps", "files", "volumes", "horizon_steps", "formulations", "controllers"];

/// Rejects `key = []` for the keys of [`NON_EMPTY_IF_GIVEN`] in `table` (at `prefix`).
fn no_empty_lists(table: &toml::Table, prefix: &str) -> Result<()> {
    for key in NON_EMPTY_IF_GIVEN {
        if let Some(toml::Value::Array(a)) = table.get(*key) {
            check(!a.is_empty(), format!("{prefix}{key}"), "is empty: list at least one entry, or leave the field out")?;
        }
    }
    Ok(())
}

/// Controller kinds a closed-loop suite may name (the runner's contract).
pub const CONTROLLERS: &[&str] = &["mpc", "oracle-mpc", "constant", "best-constant", "local"];

/// Largest number of seeds drawn (`seed_count`) or snapshot steps drawn (`random_steps.count`).
pub const MAX_DRAWN: usize = MAX_JOBS;

/// Largest wall-time limit of one solve (s): about 11.6 days.
pub const MAX_TIME_LIMIT_S: f64 = 1e6;
/// Smallest wall-time limit of one solve (s): a microsecond (a smaller positive number is
/// no time at all once converted to a duration).
pub const MIN_TIME_LIMIT_S: f64 = 1e-6;

fn solver_known(name: &str) -> bool {
    crate::solvers::SOLVERS.iter().any(|(n, _)| *n == name)
}

fn solver_names() -> String {
    crate::solvers::SOLVERS.iter().map(|(n, _)| *n).collect::<Vec<_>>().join(", ")
}

fn unique<'a>(names: impl Iterator<Item = &'a str>, field: &dyn Fn(usize) -> String) -> Result<()> {
    let names: Vec<&str> = names.collect();
    for (k, n) in names.iter().enumerate() {
        check(!n.is_empty(), field(k), "must not be empty")?;
        check(!names[..k].contains(n), field(k), format!("`{n}` is used twice"))?;
    }
    Ok(())
}

/// Largest number of jobs one suite may expand to.
pub const MAX_JOBS: usize = 1_000_000;

impl Suite {
    /// Parses and validates a suite from TOML text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self> {
        let s: Suite = toml::from_str(text).map_err(|e| {
            let at = e.span().map(|sp| format!(" (line {})", text[..sp.start.min(text.len())].matches('\n').count() + 1));
            Error::parse(origin, e.message().to_string() + &at.unwrap_or_default())
        })?;
        Self::check_raw(&text.parse::<toml::Table>().map_err(|e| Error::parse(origin, e.message()))?)?;
        s.validate()?;
        Ok(s)
    }

    /// What the typed suite cannot tell: a list given empty (`seeds = []`).
    fn check_raw(raw: &toml::Table) -> Result<()> {
        if let Some(toml::Value::Array(sets)) = raw.get("instances") {
            for (k, set) in sets.iter().enumerate() {
                if let toml::Value::Table(t) = set {
                    no_empty_lists(t, &format!("instances[{k}]."))?;
                }
            }
        }
        if let Some(toml::Value::Table(c)) = raw.get("closed_loop") {
            no_empty_lists(c, "closed_loop.")?;
        }
        Ok(())
    }

    /// Loads and validates a suite file; a closed-loop suite's formulations are loaded
    /// and checked against its controllers too ([`Suite::closed_loop_formulations`]).
    pub fn load(path: &str) -> Result<Self> {
        let text = crate::io::read_text(path)?;
        let mut s = Self::from_toml_str(&text, path)?;
        s.base_dir = Path::new(path).parent().map(|p| p.to_path_buf());
        if s.kind == SuiteKind::ClosedLoop {
            s.closed_loop_formulations()?;
        }
        Ok(s)
    }

    /// Checks every field; the error names the first bad one and why.
    pub fn validate(&self) -> Result<()> {
        check(!self.name.is_empty() && !self.name.contains(['/', '\\']), "name", "must be a non-empty name without slashes")?;
        check((1..=1000).contains(&self.repetitions), "repetitions", format!("{} is outside 1..=1000", self.repetitions))?;
        check(
            self.time_limit_s.is_finite() && self.time_limit_s >= MIN_TIME_LIMIT_S && self.time_limit_s <= MAX_TIME_LIMIT_S,
            "time_limit_s",
            format!("{} must be a number of seconds in [{MIN_TIME_LIMIT_S:e}, {MAX_TIME_LIMIT_S:e}]", self.time_limit_s),
        )?;
        check(
            (1..=MAX_ITERATIONS).contains(&self.max_iterations),
            "max_iterations",
            format!("{} is outside 1..={MAX_ITERATIONS}", self.max_iterations),
        )?;
        check(self.gap_floor.is_finite() && self.gap_floor > 0.0, "gap_floor", format!("{} must be positive", self.gap_floor))?;
        match self.kind {
            SuiteKind::OpenLoop => self.validate_open_loop()?,
            SuiteKind::ClosedLoop => self.validate_closed_loop()?,
        }
        Ok(())
    }

    fn validate_open_loop(&self) -> Result<()> {
        check(!self.instances.is_empty(), "instances", "an open-loop suite needs at least one [[instances]] set")?;
        check(!self.solvers.is_empty(), "solvers", "an open-loop suite needs at least one [[solvers]] entry")?;
        check(self.closed_loop.is_none(), "closed_loop", "only a `closed-loop` suite has a [closed_loop] table")?;
        unique(self.instances.iter().map(|s| s.name.as_str()), &|k| format!("instances[{k}].name"))?;
        for (k, set) in self.instances.iter().enumerate() {
            let f = |x: &str| format!("instances[{k}].{x}");
            let sources = [set.formulation.is_some(), !set.files.is_empty(), set.timing_set.is_some()];
            match sources.iter().filter(|x| **x).count() {
                0 => return Err(Error::invalid(f("formulation"), "missing: give a `formulation`, instance `files` or a `timing_set`")),
                1 => {}
                _ => return Err(Error::invalid(f("files"), "give one of `formulation`, `files` or `timing_set`")),
            }
            if set.formulation.is_some() {
                check(!set.steps.is_empty() || set.random_steps.is_some(), f("steps"), "give snapshot `steps` or `random_steps`")?;
                check(set.steps.is_empty() || set.random_steps.is_none(), f("random_steps"), "give `steps` or `random_steps`, not both")?;
                if let Some(r) = &set.random_steps {
                    check((1..=MAX_DRAWN).contains(&r.count), f("random_steps.count"), format!("{} is outside 1..={MAX_DRAWN}", r.count))?;
                    check(r.min <= r.max, f("random_steps.max"), format!("{} is below min {}", r.max, r.min))?;
                    check(r.max <= MAX_STEPS, f("random_steps.max"), format!("{} is beyond the step limit {MAX_STEPS}", r.max))?;
                }
                for (j, step) in set.steps.iter().enumerate() {
                    check(
                        *step <= MAX_STEPS,
                        format!("instances[{k}].steps[{j}]"),
                        format!("{step} is beyond the step limit {MAX_STEPS}"),
                    )?;
                }
                distinct(&set.steps, &|j| format!("instances[{k}].steps[{j}]"))?;
                check(set.seeds.is_empty() || set.seed_count.is_none(), f("seed_count"), "give `seeds` or `seed_count`, not both")?;
                if let Some(c) = set.seed_count {
                    check((1..=MAX_DRAWN).contains(&c), f("seed_count"), format!("{c} is outside 1..={MAX_DRAWN}"))?;
                }
                distinct(&set.seeds, &|j| format!("instances[{k}].seeds[{j}]"))?;
                if let Some(v) = set.speed_m_s {
                    check(v.is_finite() && v >= 0.0, f("speed_m_s"), format!("{v} must be a finite speed >= 0"))?;
                }
                for (j, m) in set.volumes.iter().enumerate() {
                    check(
                        (1..=MAX_VOLUMES).contains(m),
                        format!("instances[{k}].volumes[{j}]"),
                        format!("{m} is outside 1..={MAX_VOLUMES}"),
                    )?;
                }
                distinct(&set.volumes, &|j| format!("instances[{k}].volumes[{j}]"))?;
                for (j, t) in set.horizon_steps.iter().enumerate() {
                    check(*t >= 1, format!("instances[{k}].horizon_steps[{j}]"), "must be at least 1")?;
                }
                distinct(&set.horizon_steps, &|j| format!("instances[{k}].horizon_steps[{j}]"))?;
                let snapshots = [
                    if set.seeds.is_empty() { set.seed_count.unwrap_or(1) } else { set.seeds.len() },
                    set.random_steps.as_ref().map_or(set.steps.len(), |r| r.count),
                    set.volumes.len().max(1),
                    set.horizon_steps.len().max(1),
                    self.solvers.len(),
                    self.repetitions,
                ]
                .iter()
                .fold(1usize, |a, b| a.saturating_mul(*b));
                check(snapshots <= MAX_JOBS, format!("instances[{k}]"), format!("the set expands to more than {MAX_JOBS} solves"))?;
            } else {
                let snapshot_only = !set.steps.is_empty()
                    || set.random_steps.is_some()
                    || !set.seeds.is_empty()
                    || set.seed_count.is_some()
                    || set.speed_m_s.is_some()
                    || set.forecast.is_some()
                    || !set.volumes.is_empty()
                    || !set.horizon_steps.is_empty();
                distinct(&set.files, &|j| format!("instances[{k}].files[{j}]"))?;
                let what = if set.timing_set.is_some() { "timing_set" } else { "files" };
                check(!snapshot_only, f(what), "a set of instance files takes no snapshot fields (steps, seeds, sweeps...)")?;
            }
        }
        let labels: Vec<&str> = self.solvers.iter().map(|s| s.label()).collect();
        unique(labels.into_iter(), &|k| format!("solvers[{k}].label"))?;
        for (k, s) in self.solvers.iter().enumerate() {
            check(!s.name.is_empty(), format!("solvers[{k}].name"), "must not be empty")?;
            if let Some(t) = s.time_limit_s {
                check(
                    t.is_finite() && t > 0.0 && t <= self.time_limit_s,
                    format!("solvers[{k}].time_limit_s"),
                    format!("{t} must be a positive number of seconds, at most the suite's time_limit_s {}", self.time_limit_s),
                )?;
            }
        }
        unique(self.profiles.iter().map(|p| p.name.as_str()), &|k| format!("profiles[{k}].name"))?;
        for (k, p) in self.profiles.iter().enumerate() {
            check(p.gap_tol.is_finite() && p.gap_tol >= 0.0, format!("profiles[{k}].gap_tol"), format!("{} must be >= 0", p.gap_tol))?;
            if let Some(b) = p.bound_gap_tol {
                check(b.is_finite() && b >= 0.0, format!("profiles[{k}].bound_gap_tol"), format!("{b} must be >= 0"))?;
            }
            if let Some(t) = p.time_limit_s {
                check(
                    t.is_finite() && t > 0.0,
                    format!("profiles[{k}].time_limit_s"),
                    format!("{t} must be a positive number of seconds"),
                )?;
            }
        }
        Ok(())
    }

    fn validate_closed_loop(&self) -> Result<()> {
        let Some(c) = &self.closed_loop else {
            return Err(Error::invalid("closed_loop", "missing: a `closed-loop` suite needs a [closed_loop] table"));
        };
        check(self.instances.is_empty(), "instances", "a `closed-loop` suite takes no [[instances]] (give closed_loop.formulations)")?;
        check(self.solvers.is_empty(), "solvers", "a `closed-loop` suite takes no [[solvers]] (give closed_loop.controllers)")?;
        check(!c.formulations.is_empty(), "closed_loop.formulations", "needs at least one formulation")?;
        distinct(&c.formulations, &|j| format!("closed_loop.formulations[{j}]"))?;
        check(c.seeds.is_empty() || c.seed_count.is_none(), "closed_loop.seed_count", "give `seeds` or `seed_count`, not both")?;
        if let Some(n) = c.seed_count {
            check((1..=MAX_DRAWN).contains(&n), "closed_loop.seed_count", format!("{n} is outside 1..={MAX_DRAWN}"))?;
        }
        distinct(&c.seeds, &|j| format!("closed_loop.seeds[{j}]"))?;
        check(c.hours.is_finite() && c.hours > 0.0 && c.hours <= 1000.0, "closed_loop.hours", format!("{} must be in (0, 1000]", c.hours))?;
        check(!c.controllers.is_empty(), "closed_loop.controllers", "needs at least one controller")?;
        let labels: Vec<String> = c.controllers.iter().map(|c| c.label()).collect();
        unique(labels.iter().map(|s| s.as_str()), &|k| format!("closed_loop.controllers[{k}].label"))?;
        let seeds = if c.seeds.is_empty() { c.seed_count.unwrap_or(1) } else { c.seeds.len() };
        let runs = [c.formulations.len(), seeds, c.controllers.len() + 1].iter().fold(1usize, |a, b| a.saturating_mul(*b));
        check(runs <= MAX_JOBS, "closed_loop", format!("the suite expands to more than {MAX_JOBS} runs"))?;
        for (k, ctl) in c.controllers.iter().enumerate() {
            let f = |x: &str| format!("closed_loop.controllers[{k}].{x}");
            check(
                CONTROLLERS.contains(&ctl.name.as_str()),
                f("name"),
                format!("`{}` is not a controller; known: {}", ctl.name, CONTROLLERS.join(", ")),
            )?;
            let mpc = matches!(ctl.name.as_str(), "mpc" | "oracle-mpc");
            check(
                mpc || ctl.mpc.is_none(),
                f("mpc"),
                format!("`{}` has no MPC formulation to override (only mpc and oracle-mpc do)", ctl.name),
            )?;
            if let Some(o) = &ctl.observer {
                check(ctl.name == "mpc", f("observer"), format!("`{}` takes no observer (only mpc does)", ctl.name))?;
                o.parse::<crate::control::ObserverKind>().map_err(|why| Error::invalid(f("observer"), why))?;
            }
            if let Some(s) = &ctl.solver {
                check(mpc, f("solver"), format!("`{}` takes no solver (only mpc and oracle-mpc do)", ctl.name))?;
                check(solver_known(s), f("solver"), format!("`{s}` is not a solver; known: {}", solver_names()))?;
                crate::solvers::build(s, &ctl.settings).map_err(|e| e.in_field(|field| format!("{} ({field})", f("settings"))))?;
            }
            match ctl.name.as_str() {
                "constant" => {
                    for (key, v) in &ctl.settings {
                        check(key == "speed_m_s", f(&format!("settings.{key}")), "`constant` takes only `speed_m_s`")?;
                        check(v.as_f64().is_some_and(f64::is_finite), f("settings.speed_m_s"), format!("{v} is not a speed in m/s"))?;
                    }
                }
                "best-constant" | "local" => {
                    if let Some(key) = ctl.settings.keys().next() {
                        return Err(Error::invalid(f(&format!("settings.{key}")), format!("`{}` takes no settings", ctl.name)));
                    }
                }
                _ => {}
            }
            if c.best_constant {
                check(
                    ctl.label() != BEST_CONSTANT,
                    format!("closed_loop.controllers[{k}].label"),
                    "`best-constant` is run as the reference already (best_constant = true)",
                )?;
            }
        }
        Ok(())
    }

    /// The profiles, or the default one.
    pub fn profiles(&self) -> Vec<Profile> {
        if self.profiles.is_empty() {
            vec![Profile { name: "default".into(), gap_tol: 1e-3, bound_gap_tol: None, time_limit_s: None }]
        } else {
            self.profiles.clone()
        }
    }

    /// The budget of one solve.
    pub fn budget(&self) -> Budget {
        Budget { max_iterations: self.max_iterations, max_time: std::time::Duration::from_secs_f64(self.time_limit_s) }
    }

    /// The budget of one solve of `entry`: the suite's, with the entry's own time limit.
    pub fn budget_of(&self, entry: &SolverEntry) -> Budget {
        let mut b = self.budget();
        if let Some(t) = entry.time_limit_s {
            b.max_time = std::time::Duration::from_secs_f64(t);
        }
        b
    }

    /// A path of the suite file resolved against its directory.
    pub fn resolve_path(&self, rel: &str) -> PathBuf {
        match &self.base_dir {
            Some(d) if Path::new(rel).is_relative() => d.join(rel),
            _ => PathBuf::from(rel),
        }
    }

    /// Loads a formulation named in the suite (a path relative to the suite, or a built-in name).
    pub fn load_formulation(&self, name: &str) -> Result<Formulation> {
        let p = self.resolve_path(name);
        if p.exists() {
            Formulation::load(&p.to_string_lossy())
        } else {
            Formulation::load(name)
        }
    }

    /// Loads the formulations of a closed-loop suite and checks what needs them, before any
    /// run: the run length, each `constant` speed against the belt, and the settings of an
    /// MPC controller without a `solver` against the formulation's solver. Errors name
    /// `closed_loop.formulations[j]` or `closed_loop.controllers[k]`.
    pub fn closed_loop_formulations(&self) -> Result<Vec<Formulation>> {
        let c = self.closed_loop.as_ref().ok_or_else(|| Error::invalid("closed_loop", "missing"))?;
        let mut out = Vec::with_capacity(c.formulations.len());
        for (j, name) in c.formulations.iter().enumerate() {
            let at = |field: &str| format!("closed_loop.formulations[{j}] ({field})");
            let f = self.load_formulation(name).map_err(|e| e.in_field(at))?;
            super::closed_loop::steps_for_hours(&f, c.hours)?;
            for (k, ctl) in c.controllers.iter().enumerate() {
                let field = |x: &str| format!("closed_loop.controllers[{k}].{x}");
                if let Some(t) = &ctl.mpc {
                    let g = f.with_mpc_overrides(t).map_err(|e| e.in_field(|x| format!("{} (of `{name}`)", field(x))))?;
                    let s = ctl.solver.as_deref().or(g.mpc.solver.as_deref()).unwrap_or(crate::solvers::DEFAULT_SOLVER);
                    check(
                        g.mpc.move_blocks.is_none() || crate::solvers::MOVE_BLOCKING.contains(&s),
                        field("mpc.move_blocks"),
                        format!(
                            "solver `{s}` plans one change per step; move blocking needs one of: {}",
                            crate::solvers::MOVE_BLOCKING.join(", ")
                        ),
                    )?;
                }
                match ctl.name.as_str() {
                    "constant" => {
                        if let Some(v) = ctl.settings.get("speed_m_s").and_then(|v| v.as_f64()) {
                            let (lo, hi) = (f.belt.speed_min_m_s, f.belt.speed_max_m_s);
                            check(
                                v >= lo && v <= hi,
                                field("settings.speed_m_s"),
                                format!("{v} m/s is outside the belt's [{lo}, {hi}] of `{name}`"),
                            )?;
                        }
                    }
                    "mpc" | "oracle-mpc" if ctl.solver.is_none() => {
                        let s = f.mpc.solver.as_deref().unwrap_or(crate::solvers::DEFAULT_SOLVER);
                        crate::solvers::build(s, &ctl.settings)
                            .map_err(|e| e.in_field(|x| format!("{} ({x}, the solver `{s}` of `{name}`)", field("settings"))))?;
                    }
                    _ => {}
                }
            }
            out.push(f);
        }
        Ok(out)
    }

    /// Checks that every solver is known to `build` (normally [`crate::solvers::build`])
    /// and accepts its settings; errors name `solvers[k]`.
    pub fn check_solvers(&self, build: super::SolverFactory) -> Result<()> {
        for (k, s) in self.solvers.iter().enumerate() {
            build(&s.name, &s.settings).map_err(|e| e.in_field(|field| format!("solvers[{k}] ({field})")))?;
        }
        Ok(())
    }
}

/// Label of the hindsight reference controller of closed-loop suites.
pub const BEST_CONSTANT: &str = "best-constant";

/// `count` seeds drawn from `seed` for the purpose `label` (each below 2^32, so they
/// print and parse exactly everywhere).
pub fn derived_seeds(seed: u64, label: &str, count: usize) -> Vec<u64> {
    let mut s = Stream::new(seed, label);
    (0..count).map(|_| (s.uniform() * 4_294_967_296.0) as u64).collect()
}

/// One instance of an open-loop suite, with where it came from.
#[derive(Clone, Debug)]
pub struct InstanceJob {
    /// Unique id in the suite (`set/formulation/m40/T100/s7/k300`).
    pub id: String,
    /// Name of the set.
    pub set: String,
    /// Formulation name, or the file for instance files.
    pub formulation: String,
    /// Seed of the snapshot run (0 for files).
    pub seed: u64,
    /// Snapshot step (0 for files).
    pub step: usize,
    /// How to produce it.
    pub source: InstanceSource,
}

/// How an instance is produced.
#[derive(Clone, Debug)]
pub enum InstanceSource {
    /// `snapshot(formulation, step, speed, seed, forecast)`.
    Snapshot {
        /// The formulation with the sweep applied.
        formulation: Box<Formulation>,
        /// Speed of the run up to the snapshot (m/s).
        speed_m_s: f64,
        /// Forecast kind.
        forecast: Forecast,
    },
    /// An instance JSON file.
    File(PathBuf),
    /// An entry of a timing set, with its start plan.
    Entry(Box<crate::paper::timing_set::TimingEntry>),
}

impl InstanceJob {
    /// Builds (generates or reads) the instance.
    pub fn build(&self) -> Result<Instance> {
        match &self.source {
            InstanceSource::Snapshot { formulation, speed_m_s, forecast } => {
                snapshot(formulation, self.step, *speed_m_s, self.seed, *forecast)
            }
            InstanceSource::File(p) => Instance::from_json_str(&crate::io::read_text(p)?, &p.display().to_string()),
            InstanceSource::Entry(e) => Ok(e.instance.clone()),
        }
    }

    /// The best-known value and the certified bound of a timing-set entry ($), if it has them.
    pub fn known(&self) -> (Option<f64>, Option<f64>) {
        match &self.source {
            InstanceSource::Entry(e) => (e.best_known.as_ref().map(|b| b.value), e.bound),
            _ => (None, None),
        }
    }

    /// The plan every solver starts from (length `t`): a timing-set entry's own, else the
    /// hold plan.
    pub fn start_plan(&self, t: usize) -> Vec<f64> {
        match &self.source {
            InstanceSource::Entry(e) if e.start.len() == t => e.start.clone(),
            _ => vec![0.0; t],
        }
    }
}

/// The text of the timing set `name`: an embedded one by its name, else a file.
fn timing_set_text(suite: &Suite, name: &str) -> Result<(String, String)> {
    use crate::paper::timing_set::{COLD_SET_JSON, WARM_SET_JSON};
    match name {
        "paper-3mat-cold" => Ok((COLD_SET_JSON.to_string(), name.to_string())),
        "paper-3mat-warm" => Ok((WARM_SET_JSON.to_string(), name.to_string())),
        _ => {
            let path = suite.resolve_path(name);
            Ok((crate::io::read_text(&path)?, path.display().to_string()))
        }
    }
}

impl Suite {
    /// The instances of an open-loop suite in their fixed order: sets in file order, then
    /// volumes, horizons, seeds, steps.
    pub fn instance_jobs(&self) -> Result<Vec<InstanceJob>> {
        let mut out = Vec::new();
        for (k, set) in self.instances.iter().enumerate() {
            if let Some(fname) = &set.formulation {
                let base = self.load_formulation(fname).map_err(|e| e.in_field(|field| format!("instances[{k}].formulation ({field})")))?;
                let volumes: Vec<Option<usize>> =
                    if set.volumes.is_empty() { vec![None] } else { set.volumes.iter().copied().map(Some).collect() };
                let horizons: Vec<Option<usize>> =
                    if set.horizon_steps.is_empty() { vec![None] } else { set.horizon_steps.iter().copied().map(Some).collect() };
                let seeds = if set.seeds.is_empty() {
                    derived_seeds(self.seed, &format!("bench-seeds:{}", set.name), set.seed_count.unwrap_or(1))
                } else {
                    set.seeds.clone()
                };
                let steps = match &set.random_steps {
                    Some(r) => {
                        let mut s = Stream::new(self.seed, &format!("bench-steps:{}", set.name));
                        (0..r.count).map(|_| r.min + s.below(r.max - r.min + 1)).collect()
                    }
                    None => set.steps.clone(),
                };
                for m in &volumes {
                    for t in &horizons {
                        let mut f = base.clone();
                        if let Some(m) = m {
                            f.belt.volumes = *m;
                        }
                        if let Some(t) = t {
                            f.mpc.horizon_steps = Some(*t);
                        }
                        f.validate()
                            .map_err(|e| e.in_field(|field| format!("instances[{k}] (sweep volumes={m:?} horizon={t:?}: {field})")))?;
                        let speed = set.speed_m_s.unwrap_or_else(|| f.initial_speed_m_s());
                        if !(speed >= f.belt.speed_min_m_s && speed <= f.belt.speed_max_m_s) {
                            return Err(Error::invalid(
                                format!("instances[{k}].speed_m_s"),
                                format!("{speed} is outside the belt's [{}, {}]", f.belt.speed_min_m_s, f.belt.speed_max_m_s),
                            ));
                        }
                        let forecast = set.forecast.unwrap_or(f.mpc.forecast);
                        let (mm, tt) = (f.belt.volumes, f.horizon());
                        for &seed in &seeds {
                            for &step in &steps {
                                out.push(InstanceJob {
                                    id: format!("{}/{}/m{mm}/T{tt}/s{seed}/k{step}", set.name, f.name),
                                    set: set.name.clone(),
                                    formulation: f.name.clone(),
                                    seed,
                                    step,
                                    source: InstanceSource::Snapshot { formulation: Box::new(f.clone()), speed_m_s: speed, forecast },
                                });
                            }
                        }
                    }
                }
            } else if let Some(ts) = &set.timing_set {
                let (text, origin) =
                    timing_set_text(self, ts).map_err(|e| e.in_field(|field| format!("instances[{k}].timing_set ({field})")))?;
                let parsed = crate::paper::timing_set::TimingSet::from_json_str(&text, &origin).map_err(|e| match e {
                    Error::Parse { path, what } => Error::parse(format!("instances[{k}].timing_set ({path})"), what),
                    other => other.in_field(|field| format!("instances[{k}].timing_set ({origin}: {field})")),
                })?;
                for (j, entry) in parsed.entries.into_iter().enumerate() {
                    out.push(InstanceJob {
                        id: format!("{}/{}/{j}", set.name, parsed.name),
                        set: set.name.clone(),
                        formulation: entry.instance.name.clone(),
                        seed: 0,
                        step: j,
                        source: InstanceSource::Entry(Box::new(entry)),
                    });
                }
            } else {
                for (j, file) in set.files.iter().enumerate() {
                    let path = self.resolve_path(file);
                    if !path.is_file() {
                        return Err(Error::invalid(format!("instances[{k}].files[{j}]"), format!("{} is not a file", path.display())));
                    }
                    out.push(InstanceJob {
                        id: format!("{}/{file}", set.name),
                        set: set.name.clone(),
                        formulation: file.clone(),
                        seed: 0,
                        step: 0,
                        source: InstanceSource::File(path),
                    });
                }
            }
            if out.len().saturating_mul(self.solvers.len()).saturating_mul(self.repetitions) > MAX_JOBS {
                return Err(Error::invalid(format!("instances[{k}]"), format!("the suite expands to more than {MAX_JOBS} solves")));
            }
        }
        let mut ids: Vec<&str> = out.iter().map(|j| j.id.as_str()).collect();
        ids.sort_unstable();
        if let Some(w) = ids.windows(2).find(|w| w[0] == w[1]) {
            return Err(Error::invalid("instances", format!("instance `{}` appears twice (repeated steps or seeds?)", w[0])));
        }
        Ok(out)
    }

    /// The seeds of a closed-loop suite.
    pub fn closed_loop_seeds(&self) -> Vec<u64> {
        let c = self.closed_loop.as_ref().expect("validated closed-loop suite");
        if c.seeds.is_empty() {
            derived_seeds(self.seed, "bench-seeds:closed-loop", c.seed_count.unwrap_or(1))
        } else {
            c.seeds.clone()
        }
    }
}
