//! The soak test (`lcv soak`): a long closed loop of the MPC behind the camera and the
//! Kalman filter, on the item plant, with faults injected from a seeded schedule, checking
//! every step what must always hold.
//!
//! Faults, at most one per step, drawn per step with the rates of [`FaultRates`]: the
//! camera drops out (no frame, for a burst of 1-30 steps), a frame freezes (the previous
//! frame again, for 1-10 steps), a frame carries a NaN box, the solver fails (a numerical
//! failure), returns NaN, or hangs past the step's deadline. Checked every step: the
//! command is finite, inside the speed bounds and reached within the rate limits; the
//! line's mass balance holds (on the belt before + entered = on the belt after + picked +
//! discharged, per material, to a relative 1e-9); every injected fault is answered by a
//! logged fallback. Sampled every simulated hour: the process's resident memory, which
//! must stay flat.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::control::{Controller, ControllerSettings, LineReport, Measurement, MpcController, ObserverKind, SimulatedLine};
use crate::error::{Error, Result};
use crate::formulation::{Formulation, PlantKind};
use crate::mpc::{Budget, Problem, SolveReport, Solver, Status};
use crate::perception::Frame;
use crate::rng::Stream;

/// Per-step probabilities of each fault starting.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct FaultRates {
    /// A camera drop-out (1-30 steps without a frame).
    pub dropout: f64,
    /// A frozen frame (the previous frame again, 1-10 steps).
    pub frozen: f64,
    /// A frame with a NaN box.
    pub nan_frame: f64,
    /// A solve that fails.
    pub solver_fail: f64,
    /// A solve that returns NaN.
    pub solver_nan: f64,
    /// A solve that hangs past the deadline.
    pub solver_hang: f64,
}

impl Default for FaultRates {
    /// About one fault start per 40 steps in all: drop-outs 0.5 %, frozen frames 0.5 %,
    /// NaN frames 0.5 %, failing solves 0.5 %, NaN solves 0.5 %, hangs 0.05 %.
    fn default() -> Self {
        FaultRates { dropout: 0.005, frozen: 0.005, nan_frame: 0.005, solver_fail: 0.005, solver_nan: 0.005, solver_hang: 0.0005 }
    }
}

/// What `lcv soak` runs.
#[derive(Clone, Debug)]
pub struct SoakConfig {
    /// The formulation (its item plant and camera are used).
    pub formulation: Formulation,
    /// Simulated hours.
    pub hours: f64,
    /// Seed of the line and of the fault schedule.
    pub seed: u64,
    /// The MPC's solver.
    pub solver: String,
    /// The controller's per-step deadline (the hanging solver sleeps past it).
    pub deadline: Duration,
    /// Fault rates.
    pub rates: FaultRates,
}

/// A solve fault the flaky solver injects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum SolveFault {
    Fail,
    Nan,
    Hang,
}

/// The solver, with a fault armed by the soak loop for the next solve.
struct FlakySolver {
    inner: Box<dyn Solver>,
    armed: Arc<Mutex<Option<SolveFault>>>,
    hang: Duration,
}

impl Solver for FlakySolver {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn solve(&mut self, problem: &Problem, start: &[f64], budget: &Budget) -> SolveReport {
        let fault = self.armed.lock().map(|mut a| a.take()).unwrap_or(None);
        let mut rep = self.inner.solve(problem, start, budget);
        match fault {
            None => {}
            Some(SolveFault::Fail) => rep.status = Status::NumericalFailure("soak: injected failure".into()),
            Some(SolveFault::Nan) => {
                rep.plan[0] = f64::NAN;
                rep.value = f64::NAN;
            }
            Some(SolveFault::Hang) => std::thread::sleep(self.hang),
        }
        rep
    }
}

/// Counts of one soak run.
#[derive(Clone, Debug, Default, Serialize)]
pub struct SoakSummary {
    /// Simulated hours.
    pub hours: f64,
    /// Steps run.
    pub steps: usize,
    /// Seed.
    pub seed: u64,
    /// Formulation name.
    pub formulation: String,
    /// The MPC's solver.
    pub solver: String,
    /// The controller's deadline (ms).
    pub deadline_ms: f64,
    /// Fault rates.
    pub rates: Option<FaultRates>,
    /// Steps with each injected fault: `dropout`, `frozen`, `nan-frame`, `solver-fail`,
    /// `solver-nan`, `solver-hang`.
    pub faults: Vec<(String, usize)>,
    /// Steps with each fallback used, `reason->action`.
    pub fallbacks: Vec<(String, usize)>,
    /// Steps with an injected fault and no fallback (must be 0).
    pub unanswered_faults: usize,
    /// The first of them: step and fault.
    pub first_unanswered: Option<(usize, String)>,
    /// Largest relative mass-balance error of a step, over materials.
    pub max_mass_balance_error: f64,
    /// Commands that were NaN, outside the speed bounds or beyond the rate limits (must be 0).
    pub bad_commands: usize,
    /// Resident memory after each simulated hour (kB), where the system reports it.
    pub rss_kb_per_hour: Vec<u64>,
    /// Profit rate of the run ($/h).
    pub profit_rate_per_h: f64,
    /// Controller step time: median, p99, max (ms).
    pub step_ms: (f64, f64, f64),
    /// Wall time (s).
    pub wall_time_s: f64,
}

fn bump(list: &mut Vec<(String, usize)>, key: &str) {
    match list.iter_mut().find(|(k, _)| k == key) {
        Some((_, n)) => *n += 1,
        None => list.push((key.to_string(), 1)),
    }
}

/// Resident memory of this process (kB), from `/proc/self/status`.
fn rss_kb() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    s.lines().find(|l| l.starts_with("VmRSS:"))?.split_whitespace().nth(1)?.parse().ok()
}

/// Largest soak length (h): a week.
pub const MAX_SOAK_HOURS: f64 = 168.0;

/// Runs the soak; every check that fails is counted in the summary (the caller decides).
pub fn run(cfg: &SoakConfig) -> Result<SoakSummary> {
    if !(cfg.hours.is_finite() && cfg.hours > 0.0 && cfg.hours <= MAX_SOAK_HOURS) {
        return Err(Error::invalid("--hours", format!("{} must be in (0, {MAX_SOAK_HOURS}]", cfg.hours)));
    }
    let f = &cfg.formulation;
    let steps = crate::stats::steps_for_hours(f.belt.step_s, cfg.hours, "--hours")?;
    let model = f.model();
    let belt = model.belt.clone();
    let n = model.n_materials();
    let infeed = f.infeed_series(steps + f.horizon(), cfg.seed)?;
    let mut line = SimulatedLine::with(f, PlantKind::Items, ObserverKind::Camera, cfg.seed, infeed, f.initial_state().r)?;
    let armed = Arc::new(Mutex::new(None));
    let solver = FlakySolver { inner: crate::solvers::by_name(&cfg.solver)?, armed: armed.clone(), hang: cfg.deadline * 2 };
    let settings = ControllerSettings { deadline: Some(cfg.deadline), ..Default::default() };
    let mut mpc = MpcController::new(f, Box::new(solver), &settings)?;
    let mut rng = Stream::new(cfg.seed, "soak-faults");
    let mut s = SoakSummary {
        hours: cfg.hours,
        steps,
        seed: cfg.seed,
        formulation: f.name.clone(),
        solver: cfg.solver.clone(),
        deadline_ms: cfg.deadline.as_secs_f64() * 1e3,
        rates: Some(cfg.rates),
        ..Default::default()
    };
    let (mut before, mut after) = (vec![0.0; n * model.n_volumes()], vec![0.0; n * model.n_volumes()]);
    // The step's account, copied out of the line so its state can be read after the step.
    let (mut entered, mut picked, mut out) = (vec![0.0; n], vec![0.0; belt.stations.len()], vec![0.0; n]);
    let (mut burst, mut burst_kind) = (0usize, "");
    let mut last_frame: Option<Frame> = None;
    let mut scratch = Frame::default();
    // Written in full now, so that its pages count in the first hour's resident memory
    // and do not read as growth.
    let mut times = vec![f64::NAN; steps];
    let mut value = 0.0;
    let per_hour = (3600.0 / f.belt.step_s).round() as usize;
    let t0 = Instant::now();
    let r = &cfg.rates;
    for (k, time_slot) in times.iter_mut().enumerate() {
        // Draw this step's fault (one at most), unless a burst is still on.
        let mut fault: Option<&str> = None;
        if burst > 0 {
            burst -= 1;
            fault = Some(burst_kind);
        } else if k > 0 {
            let x = rng.uniform();
            let cuts = [r.dropout, r.frozen, r.nan_frame, r.solver_fail, r.solver_nan, r.solver_hang];
            let names = ["dropout", "frozen", "nan-frame", "solver-fail", "solver-nan", "solver-hang"];
            let mut acc = 0.0;
            for (c, name) in cuts.iter().zip(names) {
                acc += c;
                if x < acc {
                    fault = Some(name);
                    break;
                }
            }
            match fault {
                Some("dropout") => (burst, burst_kind) = (rng.below(30), "dropout"),
                Some("frozen") => (burst, burst_kind) = (rng.below(10), "frozen"),
                _ => {}
            }
        }
        let arm = |f: SolveFault| {
            if let Ok(mut a) = armed.lock() {
                *a = Some(f);
            }
        };
        let report = line.report();
        let measurement = match (fault, report.measurement) {
            (Some("dropout"), _) => Measurement::Missing,
            (Some("frozen"), _) if last_frame.is_some() => Measurement::Frame(last_frame.as_ref().expect("checked")),
            (Some("nan-frame"), Measurement::Frame(fr)) => {
                scratch.clone_from(fr);
                match scratch.detections.first_mut() {
                    Some(d) => d.bbox[0] = f64::NAN,
                    None => scratch.time_s = f64::NAN,
                }
                Measurement::Frame(&scratch)
            }
            (Some("solver-fail"), m) => {
                arm(SolveFault::Fail);
                m
            }
            (Some("solver-nan"), m) => {
                arm(SolveFault::Nan);
                m
            }
            (Some("solver-hang"), m) => {
                arm(SolveFault::Hang);
                m
            }
            (_, m) => m,
        };
        let speed = report.speed;
        let cmd = mpc.step(&LineReport { time_s: report.time_s, speed, measurement });
        // A frozen frame repeats the last frame the controller was given.
        if let Measurement::Frame(fr) = report.measurement {
            if !matches!(fault, Some("frozen" | "dropout" | "nan-frame")) {
                last_frame = Some(fr.clone());
            }
        }
        // A fault armed for a solve that did not run (the controller fell back first) is
        // dropped, so it cannot hit a later step.
        if let Ok(mut a) = armed.lock() {
            a.take();
        }
        *time_slot = cmd.timings.step_s * 1e3;
        let ok = cmd.speed.is_finite()
            && cmd.speed >= belt.r_min - 1e-12
            && cmd.speed <= belt.r_max + 1e-12
            && cmd.speed - speed <= belt.u_max + 1e-9
            && cmd.speed - speed >= belt.u_min - 1e-9;
        s.bad_commands += usize::from(!ok);
        if let Some(name) = fault {
            // The frozen fault before any frame and a NaN fault on a frameless step are no
            // faults at all: nothing was changed.
            let injected = !(name == "frozen" && last_frame.is_none());
            if injected {
                bump(&mut s.faults, name);
                if cmd.fallback.is_none() {
                    s.unanswered_faults += 1;
                    s.first_unanswered.get_or_insert((k, name.to_string()));
                }
            }
        }
        if let Some(fb) = &cmd.fallback {
            bump(&mut s.fallbacks, &fb.to_string());
        }
        line.true_state(&mut before);
        let acc = line.advance(cmd.speed);
        value += acc.value;
        entered.copy_from_slice(&acc.infeed);
        picked.copy_from_slice(&acc.picked);
        out.copy_from_slice(&acc.discharged);
        line.true_state(&mut after);
        let m = model.n_volumes();
        for i in 0..n {
            let b: f64 = before[i * m..(i + 1) * m].iter().sum();
            let a: f64 = after[i * m..(i + 1) * m].iter().sum();
            let p: f64 = model.belt.stations.iter().zip(&picked).filter(|(st, _)| st.material == i).map(|(_, q)| q).sum();
            let err = ((b + entered[i]) - (a + p + out[i])).abs() / (1.0 + b.abs() + entered[i].abs());
            s.max_mass_balance_error = s.max_mass_balance_error.max(err);
        }
        if (k + 1) % per_hour == 0 {
            if let Some(kb) = rss_kb() {
                s.rss_kb_per_hour.push(kb);
            }
        }
    }
    s.fallbacks.sort();
    s.profit_rate_per_h = value / cfg.hours;
    s.step_ms = (crate::stats::quantile(&times, 0.5), crate::stats::quantile(&times, 0.99), crate::stats::quantile(&times, 1.0));
    s.wall_time_s = t0.elapsed().as_secs_f64();
    Ok(s)
}
