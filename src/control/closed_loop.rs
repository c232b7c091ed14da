//! One closed-loop run: each step the controller sees the observer's estimate, decides the
//! speed change, the plant steps at the current speed with the true infeed, the observer
//! updates. Runs of many configurations go in parallel (rayon) with a progress bar.

use std::time::Instant;

use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use super::observer::{build_observer, ObserverKind};
use super::{RunLog, StepLog};
use crate::error::{Error, Result};
use crate::formulation::{Forecast, Formulation, PlantKind};
use crate::infeed::InfeedSeries;
use crate::mpc::build::MpcSetup;
use crate::mpc::Problem;
use crate::solvers::{self, local_target, maximise_1d, Settings};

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
        }
    }
}

/// Total true value of an open-loop run at constant speed `r` on `infeed` ($).
fn constant_value(f: &Formulation, kind: PlantKind, seed: u64, r: f64, infeed: &InfeedSeries, steps: usize) -> Result<f64> {
    let mut plant = crate::plant::build(f, kind, seed)?;
    Ok((0..steps).map(|k| plant.step(r, infeed.at(k)).value).sum())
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

/// [`run`], also returning the MPC solves posed at the steps in `capture` (ascending or
/// not; steps without a solve, or past the run, are skipped): the instances of a
/// warm-started timing protocol.
pub fn run_capturing(cfg: &RunConfig, capture: &[usize]) -> Result<(RunLog, Vec<CapturedSolve>)> {
    let mut captured = Vec::new();
    let f = &cfg.formulation;
    let model = f.model();
    let belt = model.belt.clone();
    let (n, m) = (model.n_materials(), model.n_volumes());
    let setup = MpcSetup::from_formulation(f, cfg.steps)?;
    let t = setup.horizon;
    let infeed = f.infeed_series(cfg.steps + t, cfg.seed)?;
    let mut plant = crate::plant::build(f, cfg.plant, cfg.seed)?;
    let observer_kind = if matches!(cfg.controller, ControllerSpec::OracleMpc(_)) { ObserverKind::Truth } else { cfg.observer };
    let mut observer = build_observer(observer_kind, f, cfg.seed)?;
    let (mut solver, forecast_kind) = match &cfg.controller {
        ControllerSpec::Mpc(s) => (Some(solvers::build(s, &cfg.solver_settings)?), setup.forecast),
        ControllerSpec::OracleMpc(s) => (Some(solvers::build(s, &cfg.solver_settings)?), Forecast::Oracle),
        _ => (None, setup.forecast),
    };
    let mut r = match cfg.controller {
        ControllerSpec::Constant(r) => r.clamp(belt.r_min, belt.r_max),
        ControllerSpec::BestConstant => best_constant_speed(cfg)?,
        _ => f.initial_state().r,
    };
    let fixed = matches!(cfg.controller, ControllerSpec::Constant(_) | ControllerSpec::BestConstant);
    let mut problem: Problem = setup.problem(&format!("{}@run", f.name), r);
    let mut x_hat = f.initial_state().x;
    let mut plan = vec![0.0; t];
    let mut fc = vec![0.0; t * n];
    let mut log = RunLog {
        controller: cfg.controller.label(),
        formulation: f.name.clone(),
        seed: cfg.seed,
        dt_s: model.dt_s,
        steps: Vec::with_capacity(cfg.steps),
    };
    debug_assert_eq!(x_hat.len(), n * m);
    for k in 0..cfg.steps {
        let (mut u0, mut solve_time, mut status, mut iterations) = (0.0, 0.0, "none".to_string(), 0);
        if let Some(s) = solver.as_mut() {
            let last = observer.last_infeed().unwrap_or(&setup.mean);
            setup.forecast_into(forecast_kind, last, Some((&infeed, k)), &mut fc);
            problem.set_start(&x_hat, r);
            // The estimate's uncertainty, for risk-aware solvers (`scp-risk`).
            problem.instance.start_variance = observer.variance();
            problem.set_forecast_flat(&fc);
            let start = Problem::shift_plan(&plan);
            if capture.contains(&k) {
                captured.push(CapturedSolve { step: k, problem: problem.clone(), start: start.clone() });
            }
            let rep = s.solve(&problem, &start, &setup.budget);
            u0 = rep.plan[0];
            plan = rep.plan;
            solve_time = rep.wall_time.as_secs_f64();
            status = rep.status.to_string();
            iterations = rep.iterations;
        } else if cfg.controller == ControllerSpec::Local {
            let t0 = Instant::now();
            u0 = (local_target(&model, &x_hat) - r).clamp(belt.u_min, belt.u_max);
            solve_time = t0.elapsed().as_secs_f64();
        }
        let acc = plant.step(r, infeed.at(k));
        log.steps.push(StepLog {
            step: k,
            speed_m_s: model.speed_from_r(r),
            loads: acc.load.clone(),
            picked: acc.picked.clone(),
            value: acc.value,
            solve_time_s: solve_time,
            status,
            iterations,
        });
        observer.tell_true_infeed(infeed.at(k));
        let est = observer.observe(plant.as_ref(), r, &setup.mean);
        x_hat.copy_from_slice(est);
        if !fixed {
            r = belt.next_speed(r, u0);
        }
    }
    Ok((log, captured))
}

/// Runs every configuration in parallel (rayon), with a progress bar on stderr unless
/// `quiet`; results in the order of `cfgs`.
pub fn run_many(cfgs: &[RunConfig], quiet: bool, label: &str) -> Vec<Result<RunLog>> {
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
