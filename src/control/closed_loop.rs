//! One simulated closed-loop run: a [`Controller`] (built from a [`ControllerSpec`])
//! driven by a [`SimulatedLine`]; each step the line reports what its camera saw, the
//! controller commands the next speed, the plant steps at the current speed with the true
//! infeed. Runs of many configurations go in parallel (rayon) with a progress bar.

use super::controller::Controller;
use super::line::SimulatedLine;
use super::mpc_controller::MpcController;
use super::observer::ObserverKind;
use super::rules::{ConstantController, LocalController};
use super::settings::ControllerSettings;
use super::{RunLog, StepLog};
use crate::error::{Error, Result};
use crate::formulation::{Forecast, Formulation, PlantKind};
use crate::infeed::InfeedSeries;
use crate::mpc::Problem;
use crate::solvers::{self, maximise_1d, Settings};

/// Which controller drives the belt.
#[derive(Clone, Debug, PartialEq)]
pub enum ControllerSpec {
    /// MPC with the named solver on the observer's estimate and the formulation's forecast.
    Mpc(String),
    /// MPC with the true state and the true future infeed (a bound, not a controller).
    OracleMpc(String),
    /// A constant speed (volumes per step) from the first step.
    Constant(f64),
    /// The best constant speed for this run in hindsight (found by open-loop runs).
    BestConstant,
    /// The per-station feedback rule on the estimate.
    Local,
}

impl ControllerSpec {
    /// Parses `mpc`, `mpc:SOLVER`, `oracle-mpc[:SOLVER]`, `constant[:SPEED_M_S]`,
    /// `best-constant`, `local`; `f` gives the default speed and unit conversion.
    pub fn parse(s: &str, f: &Formulation) -> Result<Self> {
        let (head, arg) = match s.split_once(':') {
            Some((h, a)) => (h, Some(a)),
            None => (s, None),
        };
        let solver = |a: Option<&str>| -> Result<String> {
            let name = a.unwrap_or(f.mpc.solver.as_deref().unwrap_or(solvers::DEFAULT_SOLVER));
            solvers::by_name(name)?;
            Ok(name.to_string())
        };
        match head {
            "mpc" => Ok(ControllerSpec::Mpc(solver(arg)?)),
            "oracle-mpc" => Ok(ControllerSpec::OracleMpc(solver(arg)?)),
            "constant" => {
                let v = match arg {
                    Some(a) => a.parse::<f64>().map_err(|e| Error::invalid("--controller", format!("`{a}` is not a speed in m/s: {e}")))?,
                    None => f.initial_speed_m_s(),
                };
                let (lo, hi) = (f.belt.speed_min_m_s, f.belt.speed_max_m_s);
                if !(v.is_finite() && v >= lo && v <= hi) {
                    return Err(Error::invalid("--controller", format!("constant speed {v} m/s is outside [{lo}, {hi}]")));
                }
                Ok(ControllerSpec::Constant(f.model().r_from_speed(v)))
            }
            "best-constant" if arg.is_none() => Ok(ControllerSpec::BestConstant),
            "local" if arg.is_none() => Ok(ControllerSpec::Local),
            _ => Err(Error::invalid(
                "--controller",
                format!("`{s}`: expected mpc[:SOLVER], oracle-mpc[:SOLVER], constant[:SPEED_M_S], best-constant or local"),
            )),
        }
    }

    /// The name in logs and tables.
    pub fn label(&self) -> String {
        match self {
            ControllerSpec::Mpc(s) => format!("mpc:{s}"),
            ControllerSpec::OracleMpc(s) => format!("oracle-mpc:{s}"),
            ControllerSpec::Constant(_) => "constant".into(),
            ControllerSpec::BestConstant => "best-constant".into(),
            ControllerSpec::Local => "local".into(),
        }
    }
}

/// Everything one closed-loop run needs.
#[derive(Clone, Debug)]
pub struct RunConfig {
    /// The formulation (its `mpc` section sets forecast, terminal value, budget).
    pub formulation: Formulation,
    /// The controller.
    pub controller: ControllerSpec,
    /// Run length (steps).
    pub steps: usize,
    /// Seed of the infeed and every other stream.
    pub seed: u64,
    /// The plant.
    pub plant: PlantKind,
    /// The observer the controller sees through (`oracle-mpc` always uses the truth).
    pub observer: ObserverKind,
    /// Solver settings (JSON object), passed to [`solvers::build`].
    pub solver_settings: Settings,
    /// The MPC's per-step wall-time deadline ([`ControllerSettings::deadline`]); `None`
    /// (the default): none, so that the run does not depend on the machine's speed.
    pub deadline: Option<std::time::Duration>,
}

impl RunConfig {
    /// A run of `controller` on `f` for `steps` steps with `seed`, the formulation's plant,
    /// the truth observer and default solver settings.
    pub fn new(f: &Formulation, controller: ControllerSpec, steps: usize, seed: u64) -> Self {
        RunConfig {
            plant: f.plant,
            formulation: f.clone(),
            controller,
            steps,
            seed,
            observer: ObserverKind::Truth,
            solver_settings: Settings::new(),
            deadline: None,
        }
    }
}

/// Total true value of an open-loop run at constant speed `r` on `infeed` ($), net of the
/// drive's energy when the formulation has operating costs (a constant speed wears nothing).
fn constant_value(f: &Formulation, kind: PlantKind, seed: u64, r: f64, infeed: &InfeedSeries, steps: usize) -> Result<f64> {
    let mut plant = crate::plant::build(f, kind, seed)?;
    let energy = crate::mpc::OperatingCosts::from_formulation(f).map_or(0.0, |c| c.energy(r).0);
    Ok((0..steps).map(|k| plant.step(r, infeed.at(k)).value - energy).sum())
}

/// The best constant speed (volumes per step) for the run of `cfg` in hindsight: a grid of
/// 17 speeds over `[r_min, r_max]` refined by 20 golden-section steps, each scored by an
/// open-loop run on the true infeed.
pub fn best_constant_speed(cfg: &RunConfig) -> Result<f64> {
    let f = &cfg.formulation;
    let model = f.model();
    let infeed = f.infeed_series(cfg.steps, cfg.seed)?;
    let mut err = None;
    let (r, _, _) =
        maximise_1d(model.belt.r_min, model.belt.r_max, 17, 20, |r| match constant_value(f, cfg.plant, cfg.seed, r, &infeed, cfg.steps) {
            Ok(v) => v,
            Err(e) => {
                err = Some(e);
                f64::NEG_INFINITY
            }
        });
    match err {
        Some(e) => Err(e),
        None => Ok(r),
    }
}

/// Runs one closed loop and returns its log.
pub fn run(cfg: &RunConfig) -> Result<RunLog> {
    Ok(run_capturing(cfg, &[])?.0)
}

/// One MPC solve as the closed loop posed it: the problem (estimate, forecast, variance)
/// and the start plan it handed the solver (the previous plan shifted).
#[derive(Clone, Debug)]
pub struct CapturedSolve {
    /// The step of the run.
    pub step: usize,
    /// The problem of that step.
    pub problem: Problem,
    /// The warm start the closed loop gave the solver.
    pub start: Vec<f64>,
}

/// The controller of `cfg`, behind the estimator of `cfg.observer` (`oracle-mpc`: the
/// truth); `infeed` is the run's true infeed, which MPC controllers get for the `oracle`
/// forecast.
pub fn build_controller(cfg: &RunConfig, infeed: &InfeedSeries) -> Result<Box<dyn Controller>> {
    let f = &cfg.formulation;
    let mut settings =
        ControllerSettings { observer: cfg.observer, mean_steps: Some(cfg.steps), deadline: cfg.deadline, ..Default::default() };
    Ok(match &cfg.controller {
        ControllerSpec::Mpc(s) => {
            Box::new(MpcController::from_name(f, s, &cfg.solver_settings, &settings)?.with_true_infeed(infeed.clone()))
        }
        ControllerSpec::OracleMpc(s) => {
            settings.observer = ObserverKind::Truth;
            let c = MpcController::from_name(f, s, &cfg.solver_settings, &settings)?;
            Box::new(c.with_forecast(Forecast::Oracle).with_true_infeed(infeed.clone()))
        }
        ControllerSpec::Constant(r) => Box::new(ConstantController::new(f, *r)),
        ControllerSpec::BestConstant => Box::new(ConstantController::new(f, best_constant_speed(cfg)?)),
        ControllerSpec::Local => Box::new(LocalController::new(f, &settings)?),
    })
}

/// [`run`], also returning the MPC solves posed at the steps in `capture` (ascending or
/// not; steps without a solve, or past the run, are skipped): the instances of a
/// warm-started timing protocol.
///
/// The run drives the [`Controller`] of [`build_controller`] from a [`SimulatedLine`]:
/// each step the line reports (the camera's frame of the step before, the speed), the
/// controller commands the next speed, the plant steps at the current one with the true
/// infeed.
pub fn run_capturing(cfg: &RunConfig, capture: &[usize]) -> Result<(RunLog, Vec<CapturedSolve>)> {
    let mut captured = Vec::new();
    let f = &cfg.formulation;
    let model = f.model();
    let infeed = f.infeed_series(cfg.steps + f.horizon(), cfg.seed)?;
    let mut controller = build_controller(cfg, &infeed)?;
    let observer = if matches!(cfg.controller, ControllerSpec::OracleMpc(_)) { ObserverKind::Truth } else { cfg.observer };
    let r0 = controller.initial_speed().unwrap_or(f.initial_state().r);
    let mut line = SimulatedLine::with(f, cfg.plant, observer, cfg.seed, infeed, r0)?;
    let mut log = RunLog {
        controller: cfg.controller.label(),
        formulation: f.name.clone(),
        seed: cfg.seed,
        dt_s: model.dt_s,
        steps: Vec::with_capacity(cfg.steps),
    };
    // The operating costs the plant charges (the terms of the MPC objective, on the speeds
    // the belt ran at); none when the formulation has no costs.
    let costs = crate::mpc::OperatingCosts::from_formulation(f);
    let mut previous_r: Option<f64> = None;
    for k in 0..cfg.steps {
        let cmd = controller.step(&line.report());
        let (next, solve_time_s, iterations) = (cmd.speed, cmd.timings.solve_s, cmd.iterations);
        let status = cmd.status.as_ref().map_or_else(|| "none".to_string(), |s| s.to_string());
        let fallback = cmd.fallback.map(|u| u.to_string());
        if capture.contains(&k) {
            if let Some((problem, start)) = controller.posed() {
                captured.push(CapturedSolve { step: k, problem: problem.clone(), start: start.to_vec() });
            }
        }
        let r = line.speed();
        let speed_m_s = model.speed_from_r(r);
        let operating_cost = costs.as_ref().map_or(0.0, |c| c.energy(r).0 + previous_r.map_or(0.0, |p| c.wear * (r - p) * (r - p)));
        previous_r = Some(r);
        let acc = line.advance(next);
        log.steps.push(StepLog {
            step: k,
            speed_m_s,
            loads: acc.load.clone(),
            picked: acc.picked.clone(),
            value: acc.value,
            operating_cost,
            solve_time_s,
            status,
            iterations,
            fallback,
        });
    }
    Ok((log, captured))
}

/// Runs every configuration in parallel (rayon), with a progress bar on stderr unless
/// `quiet`; results in the order of `cfgs`. Feature `parallel`.
#[cfg(feature = "parallel")]
pub fn run_many(cfgs: &[RunConfig], quiet: bool, label: &str) -> Vec<Result<RunLog>> {
    use indicatif::{ProgressBar, ProgressStyle};
    use rayon::prelude::*;
    let bar = if quiet { ProgressBar::hidden() } else { ProgressBar::new(cfgs.len() as u64) };
    if let Ok(style) = ProgressStyle::with_template("{msg} [{elapsed_precise}] {bar:40} {pos}/{len} runs (eta {eta})") {
        bar.set_style(style);
    }
    bar.set_message(label.to_string());
    let out: Vec<Result<RunLog>> = cfgs
        .par_iter()
        .map(|c| {
            let r = run(c);
            bar.inc(1);
            r
        })
        .collect();
    bar.finish_and_clear();
    out
}
