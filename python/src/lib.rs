//! `lcv._lcv`: the Rust side of the Python bindings. Documents cross the boundary as JSON
//! text (instances, settings, reports, run logs), which `pysrc/lcv/__init__.py` turns into
//! Python objects; the simulated line of the Gymnasium environment ([`Line`]) is a class,
//! so a step costs no document.

use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

use lcv::control::{Controller as _, ControllerSettings, ControllerSpec, LineReport, Measurement, MpcController, ObserverKind, RunConfig};
use lcv::estimation::CameraEstimator;
use lcv::perception::Frame;
use lcv::formulation::{Formulation, PlantKind};
use lcv::infeed::InfeedSeries;
use lcv::instance::Instance;
use lcv::mpc::{Budget, Problem};
use lcv::plant::Plant;

/// A toolkit error as a Python exception: bad input is a `ValueError` (the CLI's exit
/// status 2), anything else a `RuntimeError`.
fn py_err(e: lcv::Error) -> PyErr {
    if e.exit_code() == 2 {
        PyValueError::new_err(e.to_string())
    } else {
        PyRuntimeError::new_err(e.to_string())
    }
}

/// A formulation by built-in name, by path, or as TOML text (a string with a newline).
fn formulation(spec: &str) -> PyResult<Formulation> {
    if spec.contains('\n') {
        Formulation::from_toml_str(spec, "<formulation text>").map_err(py_err)
    } else {
        Formulation::load(spec).map_err(py_err)
    }
}

fn settings(json: Option<&str>) -> PyResult<lcv::solvers::Settings> {
    match json {
        None => Ok(Default::default()),
        Some(t) => match serde_json::from_str::<serde_json::Value>(t) {
            Ok(serde_json::Value::Object(m)) => Ok(m),
            Ok(_) => Err(PyValueError::new_err("settings: a JSON object (a dict) is required")),
            Err(e) => Err(PyValueError::new_err(format!("settings: {e}"))),
        },
    }
}

fn budget(max_iterations: usize, max_time_s: f64) -> PyResult<Budget> {
    if !(max_time_s.is_finite() && max_time_s > 0.0 && max_time_s <= 1e6) {
        return Err(PyValueError::new_err(format!("max_time_s: {max_time_s} must be in (0, 1e6] s")));
    }
    if max_iterations == 0 || max_iterations > lcv::formulation::MAX_ITERATIONS {
        return Err(PyValueError::new_err(format!("max_iterations: {max_iterations} must be in 1..={}", lcv::formulation::MAX_ITERATIONS)));
    }
    Ok(Budget { max_iterations, max_time: std::time::Duration::from_secs_f64(max_time_s) })
}

/// Solves an instance (`lcv-instance/1` JSON text); returns the report as JSON text.
#[pyfunction]
#[pyo3(signature = (instance, solver = "lbfgs-adjoint", settings_json = None, start = None, max_iterations = 200, max_time_s = 0.5))]
fn solve(
    py: Python<'_>,
    instance: &str,
    solver: &str,
    settings_json: Option<&str>,
    start: Option<Vec<f64>>,
    max_iterations: usize,
    max_time_s: f64,
) -> PyResult<String> {
    let inst = Instance::from_json_str(instance, "instance").map_err(py_err)?;
    let problem = Problem::new(inst);
    let start = start.unwrap_or_else(|| vec![0.0; problem.n_vars()]);
    problem.instance.check_plan(&start).map_err(|e| py_err(e.in_field(|f| f.replace("controls", "start"))))?;
    let budget = budget(max_iterations, max_time_s)?;
    let mut s = lcv::solvers::build(solver, &settings(settings_json)?).map_err(py_err)?;
    let rep = py.detach(|| s.solve(&problem, &start, &budget));
    Ok(serde_json::json!({
        "plan": rep.plan,
        "value": rep.value,
        "status": rep.status.to_string(),
        "iterations": rep.iterations,
        "evaluations": rep.evaluations,
        "time_s": rep.wall_time.as_secs_f64(),
        "bound": rep.bound,
    })
    .to_string())
}

/// Scores a plan on an instance's true model; returns `{"value", "steps": [...]}` as
/// JSON text (every step's account).
#[pyfunction]
fn rollout(instance: &str, plan: Vec<f64>) -> PyResult<String> {
    let inst = Instance::from_json_str(instance, "instance").map_err(py_err)?;
    inst.check_plan(&plan).map_err(py_err)?;
    let tr = inst.score_traced(&plan);
    serde_json::to_string(&tr).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The planning problem of a run of `formulation` at `step` (as `lcv snapshot`), JSON text.
#[pyfunction]
#[pyo3(signature = (formulation_spec, step, speed_m_s = None, seed = None))]
fn snapshot(formulation_spec: &str, step: usize, speed_m_s: Option<f64>, seed: Option<u64>) -> PyResult<String> {
    let f = formulation(formulation_spec)?;
    let v = speed_m_s.unwrap_or_else(|| f.initial_speed_m_s());
    let inst = lcv::instance::snapshot(&f, step, v, seed.unwrap_or(f.seed), f.mpc.forecast).map_err(py_err)?;
    serde_json::to_string(&inst).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

fn parse_plant(s: Option<&str>, f: &Formulation) -> PyResult<PlantKind> {
    match s {
        None => Ok(f.plant),
        Some("lcv") => Ok(PlantKind::Lcv),
        Some("items") => Ok(PlantKind::Items),
        Some(o) => Err(PyValueError::new_err(format!("plant: `{o}` is neither `lcv` nor `items`"))),
    }
}

fn parse_observer(s: &str) -> PyResult<ObserverKind> {
    s.parse::<ObserverKind>().map_err(|e| PyValueError::new_err(format!("observer: {e}")))
}

/// A closed-loop run (as `lcv run`); returns the run log as JSON text.
#[pyfunction]
#[pyo3(signature = (formulation_spec, controller = "mpc", hours = 1.0, seed = None, plant = None, observer = "camera", settings_json = None))]
fn simulate(
    py: Python<'_>,
    formulation_spec: &str,
    controller: &str,
    hours: f64,
    seed: Option<u64>,
    plant: Option<&str>,
    observer: &str,
    settings_json: Option<&str>,
) -> PyResult<String> {
    let f = formulation(formulation_spec)?;
    let spec = ControllerSpec::parse(controller, &f).map_err(py_err)?;
    let steps = lcv::stats::steps_for_hours(f.belt.step_s, hours, "hours").map_err(py_err)?;
    let mut cfg = RunConfig::new(&f, spec, steps, seed.unwrap_or(f.seed));
    cfg.plant = parse_plant(plant, &f)?;
    cfg.observer = parse_observer(observer)?;
    cfg.solver_settings = settings(settings_json)?;
    let log = py.detach(|| lcv::control::run(&cfg)).map_err(py_err)?;
    serde_json::to_string(&log).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// Names of the built-in formulations.
#[pyfunction]
fn formulations() -> Vec<&'static str> {
    lcv::formulation::builtin_names()
}

/// Names and one-line descriptions of the solvers.
#[pyfunction]
fn solvers() -> Vec<(&'static str, &'static str)> {
    lcv::solvers::SOLVERS.to_vec()
}

/// A simulated sorting line stepped by the caller, for the Gymnasium environment: the
/// plant, the infeed of an episode and the observer (camera + filter, or the truth).
/// Observation: the estimate (material-major, `n*m` units) then the speed (volumes per
/// step); action: the speed change (volumes per step per step), clamped to its box and
/// the speed range; reward: the step's true value ($).
#[pyclass(unsendable)]
struct Line {
    f: Formulation,
    kind: PlantKind,
    observer_kind: ObserverKind,
    steps: usize,
    plant: Box<dyn Plant>,
    estimator: Option<Box<CameraEstimator>>,
    infeed: InfeedSeries,
    mean: Vec<f64>,
    k: usize,
    r: f64,
    obs: Vec<f64>,
}

impl Line {
    fn build(f: &Formulation, kind: PlantKind, observer_kind: ObserverKind, steps: usize, seed: u64) -> lcv::Result<Self> {
        let plant = lcv::plant::build(f, kind, seed)?;
        let estimator = match observer_kind {
            ObserverKind::Camera => Some(Box::new(CameraEstimator::new(f, seed)?)),
            ObserverKind::Truth => None,
        };
        let infeed = f.infeed_series(steps, seed)?;
        let mean = f.mean_infeed(1)?;
        let init = f.initial_state();
        let mut obs = init.x.clone();
        obs.push(init.r);
        Ok(Line { f: f.clone(), kind, observer_kind, steps, plant, estimator, infeed, mean, k: 0, r: init.r, obs })
    }
}

#[pymethods]
impl Line {
    /// A line of `formulation_spec` (name, path or TOML text) for episodes of `steps`.
    #[new]
    #[pyo3(signature = (formulation_spec, steps, seed = 0, plant = None, observer = "camera"))]
    fn new(formulation_spec: &str, steps: usize, seed: u64, plant: Option<&str>, observer: &str) -> PyResult<Self> {
        let f = formulation(formulation_spec)?;
        if steps == 0 || steps > lcv::formulation::MAX_STEPS {
            return Err(PyValueError::new_err(format!("steps: {steps} must be in 1..={}", lcv::formulation::MAX_STEPS)));
        }
        let kind = parse_plant(plant, &f)?;
        Line::build(&f, kind, parse_observer(observer)?, steps, seed).map_err(py_err)
    }

    /// Starts a new episode with `seed` (infeed, plant and camera streams); returns the
    /// first observation.
    fn reset(&mut self, seed: u64) -> PyResult<Vec<f64>> {
        *self = Line::build(&self.f, self.kind, self.observer_kind, self.steps, seed).map_err(py_err)?;
        Ok(self.obs.clone())
    }

    /// Applies speed change `u` for the next step, advances the plant one step at the
    /// current speed, and returns `(observation, reward, done)`.
    fn step(&mut self, u: f64) -> PyResult<(Vec<f64>, f64, bool)> {
        if self.k >= self.steps {
            return Err(PyRuntimeError::new_err("the episode is over: call reset"));
        }
        if !u.is_finite() {
            return Err(PyValueError::new_err(format!("action: {u} is not a finite speed change")));
        }
        let belt = &self.plant.model().belt;
        let u = u.clamp(belt.u_min, belt.u_max);
        let r_next = belt.next_speed(self.r, u);
        let reward = self.plant.step(self.r, self.infeed.at(self.k)).value;
        let n = self.obs.len() - 1;
        match self.estimator.as_mut() {
            Some(e) => self.obs[..n].copy_from_slice(e.step(self.plant.as_ref(), self.r, &self.mean)),
            None => self.plant.binned_state(&mut self.obs[..n]),
        }
        self.r = r_next;
        self.obs[n] = r_next;
        self.k += 1;
        Ok((self.obs.clone(), reward, self.k >= self.steps))
    }

    /// Length of an observation (`n*m + 1`).
    #[getter]
    fn obs_len(&self) -> usize {
        self.obs.len()
    }

    /// Smallest and largest speed change (volumes per step per step).
    #[getter]
    fn action_bounds(&self) -> (f64, f64) {
        let b = &self.plant.model().belt;
        (b.u_min, b.u_max)
    }

    /// The belt speed (volumes per step) the next step runs at.
    #[getter]
    fn speed(&self) -> f64 {
        self.r
    }

    /// Steps taken in this episode.
    #[getter]
    fn step_index(&self) -> usize {
        self.k
    }
}

/// The MPC controller for a real line: the camera model and Kalman filter, the forecast,
/// the solver and its warm plan, and the fallback chain (`lcv::control::MpcController`).
/// Each `step` takes what the line reports and returns the command.
#[pyclass(unsendable)]
struct Controller {
    inner: MpcController,
    r_scale: f64,
}

#[pymethods]
impl Controller {
    /// The MPC of `formulation_spec` with `solver` (settings as JSON text) and a per-step
    /// wall-time `deadline_s` (s; none by default), behind the camera and filter
    /// (`observer = "camera"`) or reading the truth.
    #[new]
    #[pyo3(signature = (formulation_spec, solver = "lbfgs-adjoint", settings_json = None, deadline_s = None, observer = "camera"))]
    fn new(formulation_spec: &str, solver: &str, settings_json: Option<&str>, deadline_s: Option<f64>, observer: &str) -> PyResult<Self> {
        let f = formulation(formulation_spec)?;
        let deadline = match deadline_s {
            None => None,
            Some(d) if d.is_finite() && d > 0.0 && d <= 1e6 => Some(std::time::Duration::from_secs_f64(d)),
            Some(d) => return Err(PyValueError::new_err(format!("deadline_s: {d} must be in (0, 1e6] s"))),
        };
        let cs = ControllerSettings { deadline, observer: parse_observer(observer)?, ..Default::default() };
        let inner = MpcController::from_name(&f, solver, &settings(settings_json)?, &cs).map_err(py_err)?;
        Ok(Controller { inner, r_scale: f.model().r_from_speed(1.0) })
    }

    /// One control step: the time (s), the measured belt speed (m/s), and what the camera
    /// saw after the last step: `frame_json` (one frame as a JSON Lines log writes it) or
    /// `vector` (the camera window's quantities), or neither (a missing frame). Returns
    /// the command as JSON text: speed (m/s and volumes per step), speed change, status,
    /// fallback, plan, timings.
    #[pyo3(signature = (time_s, speed_m_s, frame_json = None, vector = None))]
    fn step(&mut self, py: Python<'_>, time_s: f64, speed_m_s: f64, frame_json: Option<&str>, vector: Option<Vec<f64>>) -> PyResult<String> {
        // Read as the JSON Lines reader reads a log line (NaN may be written `NaN`,
        // `Infinity` or `null`); a frame with a NaN is then the controller's to refuse.
        let frame: Option<Frame> = match frame_json {
            None => None,
            Some(t) => {
                let mut rej = lcv::perception::Rejections::default();
                let mut frames = lcv::perception::formats::read_jsonl(t, "frame", &mut rej);
                if frames.len() != 1 {
                    let why = rej.messages.first().cloned().unwrap_or_else(|| "not one frame".into());
                    return Err(PyValueError::new_err(format!("frame: {why}")));
                }
                frames.pop()
            }
        };
        let measurement = match (&frame, &vector) {
            (Some(_), Some(_)) => return Err(PyValueError::new_err("give a frame or a vector, not both")),
            (Some(fr), None) => Measurement::Frame(fr),
            (None, Some(v)) => Measurement::Vector(v),
            (None, None) => Measurement::Missing,
        };
        let report = LineReport { time_s, speed: speed_m_s * self.r_scale, measurement };
        let inner = &mut self.inner;
        let cmd = py.detach(|| inner.step(&report));
        Ok(serde_json::json!({
            "speed_m_s": cmd.speed_m_s,
            "speed": cmd.speed,
            "speed_change": cmd.speed_change,
            "status": cmd.status.as_ref().map(|s| s.to_string()),
            "iterations": cmd.iterations,
            "fallback": cmd.fallback.map(|f| f.to_string()),
            "plan": cmd.plan,
            "timings": {"estimate_s": cmd.timings.estimate_s, "solve_s": cmd.timings.solve_s, "step_s": cmd.timings.step_s},
        })
        .to_string())
    }

    /// The current estimate (material-major `n*m`, units).
    fn estimate(&self) -> Vec<f64> {
        self.inner.estimate().to_vec()
    }
}

/// The module.
#[pymodule]
fn _lcv(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(solve, m)?)?;
    m.add_function(wrap_pyfunction!(rollout, m)?)?;
    m.add_function(wrap_pyfunction!(snapshot, m)?)?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(formulations, m)?)?;
    m.add_function(wrap_pyfunction!(solvers, m)?)?;
    m.add_class::<Line>()?;
    m.add_class::<Controller>()?;
    Ok(())
}
