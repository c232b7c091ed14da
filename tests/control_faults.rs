//! Fault injection on the controllers: solvers that fail, hang, return NaN; frames that go
//! missing, come stale or hold NaNs; speeds and estimates out of range; a clock that
//! jumps. Each fault must give the fallback chain's command (the previous plan shifted,
//! then the local rule, then hold), named with its reason, and every command must be
//! finite, inside the speed bounds and within the rate limits.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use lcv::control::{
    Command, Controller, ControllerSettings, FallbackAction, FallbackReason, FallbackUse, LineReport, LocalController, Measurement,
    MpcController, ObserverKind, SimulatedLine,
};
use lcv::formulation::{Formulation, PlantKind};
use lcv::mpc::{Budget, Problem, SolveReport, Solver, Status};
use lcv::solvers::local_target;

/// What the scripted solver does at its next solve.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Mode {
    /// Returns the scripted plan, converged.
    Good,
    /// Reports a numerical failure.
    Fail,
    /// Returns the plan with a NaN entry.
    NanPlan,
    /// Returns the plan with a NaN value.
    NanValue,
    /// Sleeps this long, ignoring its budget, then returns the plan.
    Hang(Duration),
    /// Sleeps for its whole time budget, then returns the plan with `time-limit`.
    Honour,
    /// Sets the injected clock to this many nanoseconds during the solve.
    SetClock(u64),
}

/// A solver whose behaviour the test scripts; it records every budget it was given.
struct Scripted {
    mode: Arc<Mutex<Mode>>,
    budgets: Arc<Mutex<Vec<Budget>>>,
    clock: Arc<AtomicU64>,
}

/// The scripted plan: distinct changes inside the bounds, `lo + (hi - lo) (i + 1) / (T + 2)`,
/// the last one 0 (as every plan ends).
fn scripted_plan(lo: f64, hi: f64, t: usize) -> Vec<f64> {
    let mut p: Vec<f64> = (0..t).map(|i| lo + (hi - lo) * (i + 1) as f64 / (t + 2) as f64).collect();
    p[t - 1] = 0.0;
    p
}

impl Solver for Scripted {
    fn name(&self) -> &str {
        "scripted"
    }

    fn solve(&mut self, p: &Problem, _start: &[f64], budget: &Budget) -> SolveReport {
        self.budgets.lock().unwrap().push(*budget);
        let mut ws = p.workspace();
        let plan = scripted_plan(p.lower(), p.upper(), p.n_vars());
        let mode = *self.mode.lock().unwrap();
        let mut rep = SolveReport::scored(p, plan, Status::Converged, Duration::ZERO, &mut ws);
        match mode {
            Mode::Good => {}
            Mode::Fail => rep.status = Status::NumericalFailure("injected".into()),
            Mode::NanPlan => rep.plan[1] = f64::NAN,
            Mode::NanValue => rep.value = f64::NAN,
            Mode::Hang(d) => std::thread::sleep(d),
            Mode::Honour => {
                std::thread::sleep(budget.max_time);
                rep.status = Status::TimeLimit;
            }
            Mode::SetClock(ns) => self.clock.store(ns, Ordering::SeqCst),
        }
        rep
    }
}

struct Rig {
    f: Formulation,
    ctrl: MpcController,
    mode: Arc<Mutex<Mode>>,
    budgets: Arc<Mutex<Vec<Budget>>>,
    clock: Arc<AtomicU64>,
}

fn rig(name: &str, settings: ControllerSettings, injected_clock: bool) -> Rig {
    let f = Formulation::load(name).unwrap();
    let mode = Arc::new(Mutex::new(Mode::Good));
    let budgets = Arc::new(Mutex::new(Vec::new()));
    let clock = Arc::new(AtomicU64::new(0));
    let solver = Scripted { mode: mode.clone(), budgets: budgets.clone(), clock: clock.clone() };
    let mut ctrl = MpcController::new(&f, Box::new(solver), &settings).unwrap();
    if injected_clock {
        let c = clock.clone();
        ctrl = ctrl.with_clock(move || Duration::from_nanos(c.load(Ordering::SeqCst)));
    }
    Rig { f, ctrl, mode, budgets, clock }
}

impl Rig {
    fn set(&self, m: Mode) {
        *self.mode.lock().unwrap() = m;
    }
    fn horizon(&self) -> usize {
        self.f.horizon()
    }
    fn plan(&self) -> Vec<f64> {
        let b = self.f.model().belt;
        scripted_plan(b.u_min, b.u_max, self.horizon())
    }
}

fn truth(observer: ObserverKind) -> ControllerSettings {
    ControllerSettings { observer, ..Default::default() }
}

fn line(f: &Formulation, plant: PlantKind, observer: ObserverKind, steps: usize) -> SimulatedLine {
    let infeed = f.infeed_series(steps + f.horizon(), 1).unwrap();
    SimulatedLine::with(f, plant, observer, 1, infeed, f.initial_state().r).unwrap()
}

/// The command is finite, inside the speed bounds and within the rate limits of `r`.
fn assert_safe(f: &Formulation, r: f64, c: &Command) {
    let b = f.model().belt;
    assert!(c.speed.is_finite() && c.speed_change.is_finite(), "{c:?}");
    assert!(c.speed >= b.r_min && c.speed <= b.r_max, "speed {} outside [{}, {}]", c.speed, b.r_min, b.r_max);
    assert!(c.speed - r <= b.u_max + 1e-12 && c.speed - r >= b.u_min - 1e-12, "change {} from {r}", c.speed - r);
}

fn used(reason: FallbackReason, action: FallbackAction) -> Option<FallbackUse> {
    Some(FallbackUse { reason, action })
}

/// One step on the line's own report, the command applied; returns the command.
fn step_on(rig: &mut Rig, line: &mut SimulatedLine) -> Command {
    let rep = line.report();
    let r = rep.speed;
    let c = rig.ctrl.step(&rep).clone();
    assert_safe(&rig.f, r, &c);
    line.advance(c.speed);
    c
}

/// One step on the line's report with `m` in place of its measurement.
fn step_with(rig: &mut Rig, line: &mut SimulatedLine, m: Measurement<'_>) -> Command {
    let rep = LineReport { measurement: m, ..line.report() };
    let r = rep.speed;
    let c = rig.ctrl.step(&rep).clone();
    assert_safe(&rig.f, r, &c);
    line.advance(c.speed);
    c
}

/// The local rule's change on estimate `x` from speed `r`, clamped to the rate limits.
fn local_change(f: &Formulation, x: &[f64], r: f64) -> f64 {
    let m = f.model();
    (local_target(&m, x) - r).clamp(m.belt.u_min, m.belt.u_max)
}

#[test]
fn a_failing_solver_gives_the_shifted_plan_then_the_local_rule() {
    let mut rig = rig("paper-3mat", truth(ObserverKind::Truth), false);
    let mut line = line(&rig.f, PlantKind::Lcv, ObserverKind::Truth, 400);
    let (t, plan) = (rig.horizon(), rig.plan());
    let first = step_on(&mut rig, &mut line);
    assert_eq!(first.fallback, None);
    assert_eq!(first.plan, plan);
    assert_eq!(first.speed_change, plan[0]);
    rig.set(Mode::Fail);
    for (j, &planned) in plan.iter().enumerate().take(t - 1).skip(1) {
        let c = step_on(&mut rig, &mut line);
        assert_eq!(c.fallback, used(FallbackReason::SolveFailed, FallbackAction::ShiftedPlan), "step {j}");
        assert_eq!(c.status, Some(Status::NumericalFailure("injected".into())));
        assert_eq!(c.speed_change, planned, "step {j}: the previous plan's change {j}");
    }
    // The plan is used up: the local rule on the estimate (here the true state).
    let rep = line.report();
    let Measurement::Truth { state, .. } = rep.measurement else { panic!("a truth line reports the truth") };
    let want = local_change(&rig.f, state, rep.speed);
    let c = step_on(&mut rig, &mut line);
    assert_eq!(c.fallback, used(FallbackReason::SolveFailed, FallbackAction::Local));
    assert_eq!(c.speed_change, want);
    // The solver recovers: its plan is used again.
    rig.set(Mode::Good);
    let c = step_on(&mut rig, &mut line);
    assert_eq!((c.fallback, c.speed_change), (None, plan[0]));
}

#[test]
fn nan_plans_and_values_are_not_applied() {
    let mut rig = rig("paper-2mat", truth(ObserverKind::Truth), false);
    let mut line = line(&rig.f, PlantKind::Lcv, ObserverKind::Truth, 10);
    let plan = rig.plan();
    step_on(&mut rig, &mut line);
    for (j, m) in [(1, Mode::NanPlan), (2, Mode::NanValue)] {
        rig.set(m);
        let c = step_on(&mut rig, &mut line);
        assert_eq!(c.fallback, used(FallbackReason::SolveNan, FallbackAction::ShiftedPlan), "{m:?}");
        assert_eq!(c.speed_change, plan[j]);
        assert!(c.plan.iter().all(|u| u.is_finite()));
    }
}

#[test]
fn a_solver_that_ignores_the_deadline_is_late_and_one_that_honours_it_is_not() {
    let deadline = Duration::from_millis(40);
    let mut rig = rig("paper-2mat", ControllerSettings { deadline: Some(deadline), ..truth(ObserverKind::Truth) }, false);
    let mut line = line(&rig.f, PlantKind::Lcv, ObserverKind::Truth, 10);
    let plan = rig.plan();
    step_on(&mut rig, &mut line);
    rig.set(Mode::Hang(Duration::from_millis(150)));
    let c = step_on(&mut rig, &mut line);
    assert_eq!(c.fallback, used(FallbackReason::SolveLate, FallbackAction::ShiftedPlan));
    assert_eq!(c.speed_change, plan[1]);
    assert!(c.timings.step_s >= 0.15, "the step took {} s", c.timings.step_s);
    // Every solve was given at most the deadline less its reserve, and the formulation's limit.
    let limit = deadline - deadline / 10;
    assert!(rig.budgets.lock().unwrap().iter().all(|b| b.max_time <= limit && b.max_time > Duration::ZERO));
    // A solver that stops at its time budget answers in time: its plan is used.
    let mut rig =
        self::rig("paper-2mat", ControllerSettings { deadline: Some(Duration::from_millis(400)), ..truth(ObserverKind::Truth) }, false);
    let mut line2 = self::line(&rig.f, PlantKind::Lcv, ObserverKind::Truth, 10);
    rig.set(Mode::Honour);
    let c = step_on(&mut rig, &mut line2);
    assert_eq!((c.fallback, c.status.clone()), (None, Some(Status::TimeLimit)));
    assert!(c.timings.step_s <= 0.4, "{} s", c.timings.step_s);
    assert_eq!(c.speed_change, plan[0]);
}

#[test]
fn a_clock_that_jumps_forward_makes_the_step_late_and_one_that_jumps_back_does_not() {
    let settings = ControllerSettings { deadline: Some(Duration::from_millis(50)), ..truth(ObserverKind::Truth) };
    let mut rig = rig("paper-2mat", settings, true);
    let mut line = line(&rig.f, PlantKind::Lcv, ObserverKind::Truth, 10);
    let plan = rig.plan();
    step_on(&mut rig, &mut line);
    // Ten seconds pass during the solve.
    rig.set(Mode::SetClock(10_000_000_000));
    let c = step_on(&mut rig, &mut line);
    assert_eq!(c.fallback, used(FallbackReason::SolveLate, FallbackAction::ShiftedPlan));
    assert_eq!(c.status, Some(Status::Converged));
    assert_eq!(c.speed_change, plan[1]);
    assert!((c.timings.step_s - 10.0).abs() < 1e-9, "{}", c.timings.step_s);
    // The clock goes back to 0 during the next solve: no time passed, nothing is late.
    rig.set(Mode::SetClock(0));
    let c = step_on(&mut rig, &mut line);
    assert_eq!((c.fallback, c.speed_change, c.timings.step_s), (None, plan[0], 0.0));
    // A jump before the step begins is no time the step took.
    rig.set(Mode::Good);
    rig.clock.store(60_000_000_000, Ordering::SeqCst);
    assert_eq!(step_on(&mut rig, &mut line).fallback, None);
}

#[test]
fn a_step_with_no_time_left_for_the_solve_does_not_start_one() {
    let f = Formulation::load("paper-2mat").unwrap();
    let budgets = Arc::new(Mutex::new(Vec::new()));
    let solver = Scripted { mode: Arc::new(Mutex::new(Mode::Good)), budgets: budgets.clone(), clock: Arc::new(AtomicU64::new(0)) };
    let settings = ControllerSettings { deadline: Some(Duration::from_millis(50)), ..truth(ObserverKind::Truth) };
    // A clock that moves 30 ms at every reading: the estimate "takes" 30 ms, and 60 ms
    // have passed when the solve would start.
    let ticks = Arc::new(AtomicU64::new(0));
    let t = ticks.clone();
    let mut ctrl = MpcController::new(&f, Box::new(solver), &settings)
        .unwrap()
        .with_clock(move || Duration::from_nanos(t.fetch_add(30_000_000, Ordering::SeqCst)));
    let mut line = line(&f, PlantKind::Lcv, ObserverKind::Truth, 4);
    let rep = line.report();
    let c = ctrl.step(&rep).clone();
    assert_safe(&f, rep.speed, &c);
    // No plan yet: the local rule on the estimate, the formulation's initial state.
    assert_eq!(c.fallback, used(FallbackReason::SolveLate, FallbackAction::Local));
    assert_eq!((c.status, c.speed_change), (None, local_change(&f, &f.initial_state().x, rep.speed)));
    assert!(budgets.lock().unwrap().is_empty(), "no solve was started");
    assert_eq!(c.timings.estimate_s, 0.03);
    line.advance(c.speed);
}

#[test]
fn frames_missing_for_longer_than_the_plan_give_the_plan_then_the_local_rule_on_the_prediction() {
    let mut rig = rig("paper-3mat", truth(ObserverKind::Camera), false);
    let t = rig.horizon();
    let mut line = line(&rig.f, PlantKind::Lcv, ObserverKind::Camera, t + 20);
    let plan = rig.plan();
    for _ in 0..3 {
        assert_eq!(step_on(&mut rig, &mut line).fallback, None);
    }
    let before = rig.ctrl.estimate().to_vec();
    for (j, &planned) in plan.iter().enumerate().take(t - 1).skip(1) {
        let c = step_with(&mut rig, &mut line, Measurement::Missing);
        assert_eq!(c.fallback, used(FallbackReason::MissingFrame, FallbackAction::ShiftedPlan), "missing frame {j}");
        assert_eq!(c.status, None, "no solve on a missing frame");
        assert_eq!(c.speed_change, planned);
    }
    // The filter kept predicting: the belt's content moved on.
    let predicted = rig.ctrl.estimate().to_vec();
    assert!(predicted.iter().all(|v| v.is_finite()));
    assert_ne!(predicted, before);
    let r = line.speed();
    let c = step_with(&mut rig, &mut line, Measurement::Missing);
    assert_eq!(c.fallback, used(FallbackReason::MissingFrame, FallbackAction::Local));
    assert_eq!(c.speed_change, local_change(&rig.f, rig.ctrl.estimate(), r));
    // Frames return: the MPC plans again.
    let c = step_on(&mut rig, &mut line);
    assert_eq!((c.fallback, c.speed_change), (None, plan[0]));
}

#[test]
fn nan_measurements_and_stale_frames_are_not_used() {
    // Measurement vectors (the LCV plant behind the `quantities` camera).
    let mut rig = rig("paper-3mat", truth(ObserverKind::Camera), false);
    let mut lcv_line = line(&rig.f, PlantKind::Lcv, ObserverKind::Camera, 20);
    step_on(&mut rig, &mut lcv_line);
    step_on(&mut rig, &mut lcv_line);
    let Measurement::Vector(z) = lcv_line.report().measurement else { panic!("the quantities camera gives a vector") };
    let mut bad = z.to_vec();
    bad[0] = f64::NAN;
    let c = step_with(&mut rig, &mut lcv_line, Measurement::Vector(&bad));
    assert_eq!(c.fallback.map(|u| u.reason), Some(FallbackReason::BadMeasurement));
    let short = vec![0.0; 3];
    let c = step_with(&mut rig, &mut lcv_line, Measurement::Vector(&short));
    assert_eq!(c.fallback.map(|u| u.reason), Some(FallbackReason::BadMeasurement));
    assert!(rig.ctrl.estimate().iter().all(|v| v.is_finite()));

    // Detection frames (discrete items).
    let mut rig = self::rig("paper-2mat", truth(ObserverKind::Camera), false);
    let mut items = line(&rig.f, PlantKind::Items, ObserverKind::Camera, 60);
    for _ in 0..30 {
        step_on(&mut rig, &mut items);
    }
    let rep = items.report();
    let Measurement::Frame(fr) = rep.measurement else { panic!("items give frames") };
    let good = fr.clone();
    let mut nan = good.clone();
    assert!(!nan.detections.is_empty(), "30 steps in, the camera sees items");
    nan.detections[0].bbox[2] = f64::NAN;
    let c = step_with(&mut rig, &mut items, Measurement::Frame(&nan));
    assert_eq!(c.fallback.map(|u| u.reason), Some(FallbackReason::BadMeasurement));
    assert!(rig.ctrl.estimate().iter().all(|v| v.is_finite()));
    // The next frame, then the same frame again (not newer), then one ten steps old.
    let Measurement::Frame(fr) = items.report().measurement else { panic!() };
    let next = fr.clone();
    assert_eq!(step_with(&mut rig, &mut items, Measurement::Frame(&next)).fallback, None);
    let c = step_with(&mut rig, &mut items, Measurement::Frame(&next));
    assert_eq!(c.fallback.map(|u| u.reason), Some(FallbackReason::StaleFrame));
    // A frame newer than the last but stamped ten steps after the report: clocks disagree.
    let mut ahead = next.clone();
    ahead.time_s = items.report().time_s + 10.0 * rig.f.belt.step_s;
    let c = step_with(&mut rig, &mut items, Measurement::Frame(&ahead));
    assert_eq!(c.fallback.map(|u| u.reason), Some(FallbackReason::StaleFrame));
}

#[test]
fn bad_speeds_and_estimates_out_of_range_fall_back_down_to_hold() {
    let mut rig = rig("paper-2mat", truth(ObserverKind::Truth), false);
    let t = rig.horizon();
    let mut line = line(&rig.f, PlantKind::Lcv, ObserverKind::Truth, t + 10);
    let b = rig.f.model().belt;
    let first = step_on(&mut rig, &mut line);
    // A NaN or absurd speed: the last commanded speed stands in, the command is safe from it.
    let mut last = first.speed;
    for bad in [f64::NAN, 10.0 * b.r_max + 1.0] {
        let rep = LineReport { speed: bad, ..line.report() };
        let c = rig.ctrl.step(&rep).clone();
        assert_eq!(c.fallback.map(|u| u.reason), Some(FallbackReason::BadSpeed));
        assert_safe(&rig.f, last, &c);
        assert_eq!(c.speed, b.next_speed(last, c.speed_change));
        last = c.speed;
    }
    // A state with an absurd entry: the plan, then hold (the local rule needs an estimate).
    let rep = line.report();
    let Measurement::Truth { state, infeed } = rep.measurement else { panic!() };
    let (mut wild, infeed) = (state.to_vec(), infeed.to_vec());
    wild[0] = 1e12;
    let mut c = None;
    for _ in 0..t {
        c = Some(step_with(&mut rig, &mut line, Measurement::Truth { state: &wild, infeed: &infeed }));
    }
    let c = c.unwrap();
    assert_eq!(c.fallback, used(FallbackReason::EstimateOutOfRange, FallbackAction::Hold));
    assert_eq!(c.speed_change, 0.0);
}

#[test]
fn the_local_controller_uses_its_rule_on_the_prediction_and_holds_on_bad_estimates() {
    let f = Formulation::load("paper-3mat").unwrap();
    let mut ctrl = LocalController::new(&f, &ControllerSettings::default()).unwrap();
    let mut line = line(&f, PlantKind::Lcv, ObserverKind::Camera, 10);
    for k in 0..6 {
        let rep = if k >= 3 { LineReport { measurement: Measurement::Missing, ..line.report() } } else { line.report() };
        let r = rep.speed;
        let c = ctrl.step(&rep).clone();
        assert_safe(&f, r, &c);
        let want = if k >= 3 { used(FallbackReason::MissingFrame, FallbackAction::Local) } else { None };
        assert_eq!(c.fallback, want, "step {k}");
        line.advance(c.speed);
    }
}

#[test]
fn a_simulated_line_runs_past_its_infeed_on_the_last_step() {
    let f = Formulation::load("paper-2mat").unwrap();
    let infeed = f.infeed_series(2, 1).unwrap();
    let last = infeed.at(1).to_vec();
    let mut line = SimulatedLine::with(&f, PlantKind::Lcv, ObserverKind::Truth, 1, infeed, f.initial_state().r).unwrap();
    for _ in 0..4 {
        let r = line.speed();
        assert!(line.advance(r).value.is_finite());
    }
    let Measurement::Truth { infeed, .. } = line.report().measurement else { panic!("a truth line reports the truth") };
    assert_eq!(infeed, &last[..]);
}
