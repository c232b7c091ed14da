//! Closed-loop suites: per (formulation, seed, controller) one run of the closed loop,
//! its constant-speed twin, and the hindsight `best-constant` reference.
//!
//! The closed-loop runner lives in `crate::control` (written separately); the harness
//! reaches it only through the [`ClosedLoopRunner`] function pointer, so it can be
//! plugged in with one line in [`default_runner`] (or passed in [`super::RunOptions`]).
//!
//! Contract of a runner: run `job.controller` on `job.formulation`'s plant for
//! `job.steps` steps on the infeed of `job.seed` (every stream from that seed), each
//! solve within `job.budget`, and return the [`RunLog`]. The harness asks for two kinds
//! of reference run through the same function: the twin `{ name = "constant", settings =
//! { speed_m_s = <average speed of the controller's run> } }` and `{ name =
//! "best-constant" }`.

use std::time::Instant;

use super::suite::{ControllerSpec, Suite, BEST_CONSTANT};
use super::table::{float_cell, Columns, Kind, Table};
use super::{RunOptions, RunStats};
use crate::control::RunLog;
use crate::error::{Error, Result};
use crate::formulation::Formulation;
use crate::mpc::Budget;

/// One closed-loop run the harness asks for.
#[derive(Clone, Debug)]
pub struct ClosedLoopJob<'a> {
    /// The formulation (plant, economics, MPC settings).
    pub formulation: &'a Formulation,
    /// The controller to run.
    pub controller: &'a ControllerSpec,
    /// Seed of the infeed and every other stream.
    pub seed: u64,
    /// Steps to simulate.
    pub steps: usize,
    /// Budget of each solve.
    pub budget: Budget,
}

/// Runs one closed loop and returns its log (see the module documentation for the contract).
pub type ClosedLoopRunner = fn(&ClosedLoopJob<'_>) -> Result<RunLog>;

/// The closed-loop runner of this build: [`control_runner`].
pub fn default_runner() -> Option<ClosedLoopRunner> {
    Some(control_runner)
}

/// Runs a harness job with `crate::control`'s closed loop, behind the camera and Kalman
/// filter (`oracle-mpc`, and `mpc` with `observer = "truth"`, see the truth). The job's
/// budget becomes the formulation's `mpc.max_iterations` / `mpc.max_time_ms`; the
/// controller's settings go to its solver, except `speed_m_s` of `constant`, which is its
/// speed.
pub fn control_runner(job: &ClosedLoopJob<'_>) -> Result<RunLog> {
    use crate::control::{run, ControllerSpec as Ctl, ObserverKind, RunConfig};
    let mut f = job.formulation.clone();
    f.mpc.max_iterations = Some(job.budget.max_iterations);
    f.mpc.max_time_ms = Some(job.budget.max_time.as_secs_f64() * 1000.0);
    let spec = job.controller;
    if let Some(t) = &spec.mpc {
        f = f.with_mpc_overrides(t).map_err(|e| e.in_field(|x| format!("closed_loop.controllers[{}].{x}", spec.label())))?;
    }
    let mut settings = spec.settings.clone();
    let field = |x: &str| format!("closed_loop.controllers[{}].{x}", spec.label());
    let controller = match spec.name.as_str() {
        "constant" => {
            let v = match settings.remove("speed_m_s") {
                Some(v) => v.as_f64().ok_or_else(|| Error::invalid(field("settings.speed_m_s"), format!("{v} is not a speed")))?,
                None => f.initial_speed_m_s(),
            };
            Ctl::parse(&format!("constant:{v}"), &f)?
        }
        "mpc" | "oracle-mpc" => {
            let arg = spec.solver.as_deref().map(|s| format!(":{s}")).unwrap_or_default();
            Ctl::parse(&format!("{}{arg}", spec.name), &f)?
        }
        other => Ctl::parse(other, &f)?,
    };
    if !settings.is_empty() && !matches!(controller, Ctl::Mpc(_) | Ctl::OracleMpc(_)) {
        let k = settings.keys().next().cloned().unwrap_or_default();
        return Err(Error::invalid(field(&format!("settings.{k}")), "this controller takes no settings"));
    }
    let mut cfg = RunConfig::new(&f, controller, job.steps, job.seed);
    cfg.observer = match &spec.observer {
        Some(o) => o.parse::<ObserverKind>().map_err(|why| Error::invalid(field("observer"), why))?,
        None => ObserverKind::Camera,
    };
    cfg.solver_settings = settings;
    run(&cfg)
}

/// Columns of the closed-loop results: one row per (formulation, seed, controller).
pub const CLOSED_LOOP_COLUMNS: Columns = &[
    ("job", Kind::Int),
    ("formulation", Kind::Text),
    ("seed", Kind::Int),
    ("controller", Kind::Text),
    ("steps", Kind::Int),
    ("profit_rate", Kind::Float),
    ("average_speed_m_s", Kind::Float),
    ("twin_profit_rate", Kind::Float),
    ("solve_median_s", Kind::Float),
    ("solve_p95_s", Kind::Float),
    ("solve_max_s", Kind::Float),
    ("deadline_misses", Kind::Int),
    ("statuses", Kind::Text),
    ("time_s", Kind::Float),
    // Added after the first published runs: tables written before them load with them empty.
    ("iterations_per_step", Kind::Float),
    ("solve_p99_s", Kind::Float),
];

/// Counts of the step statuses of a run, `status=count` joined by `;` in name order;
/// a status `kind: why` counts as `kind`.
pub fn status_counts(log: &RunLog) -> String {
    let mut counts = std::collections::BTreeMap::<&str, usize>::new();
    for s in &log.steps {
        let key = s.status.split(':').next().unwrap_or("").trim();
        *counts.entry(key).or_default() += 1;
    }
    counts.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>().join(";")
}

/// The twin of a run: constant speed at the run's average speed (m/s).
pub fn twin_spec(avg_speed_m_s: f64) -> ControllerSpec {
    let mut settings = crate::solvers::Settings::new();
    settings.insert("speed_m_s".into(), serde_json::json!(avg_speed_m_s));
    ControllerSpec { name: "constant".into(), solver: None, label: Some("constant-twin".into()), settings, mpc: None, observer: None }
}

/// Steps in `hours` of simulated time for formulation `f` (at least 1, at most
/// [`crate::formulation::MAX_STEPS`]; [`crate::stats::steps_for_hours`] for the field
/// `closed_loop.hours`).
pub fn steps_for_hours(f: &Formulation, hours: f64) -> Result<usize> {
    crate::stats::steps_for_hours(f.belt.step_s, hours, "closed_loop.hours")
}

pub(super) fn run_closed_loop(
    suite: &Suite,
    runner: ClosedLoopRunner,
    table: &mut Table,
    opts: &RunOptions,
    stats: &mut RunStats,
) -> Result<bool> {
    let c = suite.closed_loop.as_ref().expect("validated");
    let formulations: Vec<Formulation> = suite.closed_loop_formulations()?;
    let seeds = suite.closed_loop_seeds();
    let best =
        ControllerSpec { name: BEST_CONSTANT.into(), solver: None, label: None, settings: Default::default(), mpc: None, observer: None };
    let mut controllers: Vec<&ControllerSpec> = Vec::new();
    if c.best_constant {
        controllers.push(&best);
    }
    controllers.extend(c.controllers.iter());
    let budget = suite.budget();
    let mut complete = true;
    let mut job = 0usize;
    for f in &formulations {
        let steps = steps_for_hours(f, c.hours)?;
        for &seed in &seeds {
            for ctl in &controllers {
                let this = job;
                job += 1;
                if !opts.shard.owns(this) {
                    continue;
                }
                if table.has(this as u64) {
                    stats.rows_skipped += 1;
                    continue;
                }
                if opts.limit.is_some_and(|l| stats.rows_written >= l) {
                    complete = false;
                    continue;
                }
                let t = Instant::now();
                let log = runner(&ClosedLoopJob { formulation: f, controller: ctl, seed, steps, budget })
                    .map_err(|e| Error::Failed(format!("closed loop {} on {} seed {seed}: {e}", ctl.label(), f.name)))?;
                let twin = if ctl.label() == BEST_CONSTANT {
                    None
                } else {
                    let spec = twin_spec(log.average_speed_m_s());
                    let tl = runner(&ClosedLoopJob { formulation: f, controller: &spec, seed, steps, budget })
                        .map_err(|e| Error::Failed(format!("constant twin of {} on {} seed {seed}: {e}", ctl.label(), f.name)))?;
                    Some(tl.profit_rate())
                };
                let elapsed = t.elapsed().as_secs_f64();
                stats.solve_s += elapsed;
                let cells = vec![
                    this.to_string(),
                    f.name.clone(),
                    seed.to_string(),
                    ctl.label(),
                    log.steps.len().to_string(),
                    float_cell(Some(log.profit_rate())),
                    float_cell(Some(log.average_speed_m_s())),
                    float_cell(twin),
                    float_cell(Some(log.solve_time_median())),
                    float_cell(Some(log.solve_time_quantile(0.95))),
                    float_cell(Some(log.solve_time_quantile(1.0))),
                    log.deadline_misses().to_string(),
                    status_counts(&log),
                    float_cell(Some(elapsed)),
                    float_cell(Some(log.iterations_per_step())),
                    float_cell(Some(log.solve_time_quantile(0.99))),
                ];
                table.push(cells)?;
                stats.rows_written += 1;
                if opts.verbose {
                    eprintln!("[{this}] {} seed {seed} {}: {:.2} $/h in {elapsed:.2} s", f.name, ctl.label(), log.profit_rate());
                }
            }
        }
    }
    Ok(complete)
}
