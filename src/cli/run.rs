//! `lcv run`: one closed-loop run of a controller on a formulation.

use super::common::{load_formulation, steps_for_hours, to_json};
use super::simulate::parse_plant;
use crate::control::{run as run_loop, ControllerSpec, ObserverKind, RunConfig, RunLog};
use crate::error::Result;
use crate::formulation::PlantKind;

/// Arguments of `lcv run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Formulation file or built-in name; default `paper-3mat`.
    #[arg(long)]
    pub formulation: Option<String>,
    /// Controller: mpc[:SOLVER], oracle-mpc[:SOLVER], constant[:SPEED_M_S], best-constant, local.
    #[arg(long, default_value = "mpc")]
    pub controller: String,
    /// Simulated time (h).
    #[arg(long, default_value_t = 1.0)]
    pub hours: f64,
    /// Seed; default the formulation's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Plant (`lcv` or `items`); default the formulation's.
    #[arg(long, value_parser = parse_plant)]
    pub plant: Option<PlantKind>,
    /// What the controller sees: `camera` (camera + Kalman filter, the default) or `truth`.
    #[arg(long, default_value = "camera")]
    pub observer: ObserverKind,
    /// Forecast (`mean`, `persistence`, `blend`, `zero`, `oracle`); default the formulation's.
    #[arg(long, value_parser = super::snapshot::parse_forecast)]
    pub forecast: Option<crate::formulation::Forecast>,
    /// Terminal value (`none` or `expected`); default the formulation's.
    #[arg(long, value_parser = parse_terminal)]
    pub terminal: Option<crate::formulation::Terminal>,
    /// Wall-time deadline of each MPC step (ms): a step that ends later falls back to the
    /// previous plan (the run then depends on the machine's speed); default none.
    #[arg(long)]
    pub deadline_ms: Option<f64>,
    /// Solver settings as a JSON object, e.g. '{"restarts": 2}' or '{"starts": 3}'.
    #[arg(long)]
    pub settings: Option<String>,
    /// Output directory: `log.json` (every step) and `steps.csv`, written together (the
    /// directory is replaced whole); an existing one may hold only those two files.
    #[arg(long)]
    pub out: Option<String>,
}

/// Files of a run directory.
pub const RUN_FILES: &[&str] = &["log.json", "steps.csv"];

/// Parses a terminal-value kind.
pub fn parse_terminal(s: &str) -> std::result::Result<crate::formulation::Terminal, String> {
    serde_json::from_value(serde_json::Value::String(s.to_string())).map_err(|_| format!("`{s}`: expected none or expected"))
}

/// Parses `--settings` (a JSON object).
pub fn parse_settings_arg(s: &Option<String>) -> Result<crate::solvers::Settings> {
    match s {
        None => Ok(crate::solvers::Settings::new()),
        Some(text) => match serde_json::from_str::<serde_json::Value>(text) {
            Ok(serde_json::Value::Object(m)) => Ok(m),
            _ => Err(crate::Error::invalid("--settings", "must be a JSON object")),
        },
    }
}

/// The step log as CSV: `step,speed_m_s,value,solve_time_s,status,iterations,load_<st>...,picked_<st>...,fallback`
/// (`fallback` empty where the controller used its own decision).
pub fn log_csv(log: &RunLog, stations: &[String]) -> String {
    use std::fmt::Write;
    let mut s = String::from("step,speed_m_s,value,solve_time_s,status,iterations");
    for st in stations {
        let _ = write!(s, ",load_{st}");
    }
    for st in stations {
        let _ = write!(s, ",picked_{st}");
    }
    s.push_str(",fallback\n");
    for r in &log.steps {
        let _ = write!(s, "{},{},{},{},{},{}", r.step, r.speed_m_s, r.value, r.solve_time_s, r.status.replace(',', ";"), r.iterations);
        for v in r.loads.iter().chain(&r.picked) {
            let _ = write!(s, ",{v}");
        }
        let _ = writeln!(s, ",{}", r.fallback.as_deref().unwrap_or(""));
    }
    s
}

fn controller_solver(c: &ControllerSpec) -> String {
    match c {
        ControllerSpec::Mpc(s) | ControllerSpec::OracleMpc(s) => s.clone(),
        _ => "constant".into(),
    }
}

/// Runs the loop, prints the summary, writes the log.
pub fn run(a: Args) -> Result<()> {
    if let Some(dir) = &a.out {
        crate::io::check_output_dir("--out", std::path::Path::new(dir), RUN_FILES)?;
    }
    let mut f = load_formulation(&a.formulation)?;
    if let Some(fc) = a.forecast {
        f.mpc.forecast = fc;
    }
    if let Some(t) = a.terminal {
        f.mpc.terminal = t;
    }
    let steps = steps_for_hours(&f, a.hours)?;
    let controller = ControllerSpec::parse(&a.controller, &f)?;
    let mut cfg = RunConfig::new(&f, controller, steps, a.seed.unwrap_or(f.seed));
    cfg.plant = a.plant.unwrap_or(f.plant);
    cfg.observer = a.observer;
    cfg.solver_settings = parse_settings_arg(&a.settings)?;
    if let Some(ms) = a.deadline_ms {
        if !(ms.is_finite() && ms > 0.0 && ms <= 3.6e6) {
            return Err(crate::Error::invalid("--deadline-ms", format!("{ms}: expected a time in (0, 3600000] ms")));
        }
        cfg.deadline = Some(std::time::Duration::from_secs_f64(ms / 1000.0));
    }
    crate::solvers::build(&controller_solver(&cfg.controller), &cfg.solver_settings)?;
    let log = run_loop(&cfg)?;
    println!(
        "{} on {} (seed {}): {:.2} h, profit rate {:.3} $/h, average speed {:.3} m/s",
        log.controller,
        log.formulation,
        log.seed,
        log.hours(),
        log.profit_rate(),
        log.average_speed_m_s()
    );
    println!(
        "solve time: median {:.3} ms, p95 {:.3} ms, max {:.3} ms; deadline misses {}; fallbacks {}",
        log.solve_time_quantile(0.5) * 1e3,
        log.solve_time_quantile(0.95) * 1e3,
        log.solve_time_quantile(1.0) * 1e3,
        log.deadline_misses(),
        log.fallbacks()
    );
    if let Some(dir) = &a.out {
        let names: Vec<String> = f.model().belt.stations.iter().map(|s| s.name.clone()).collect();
        let (json, csv) = (to_json(&log), log_csv(&log, &names));
        let dir = std::path::Path::new(dir);
        // Checked again: the directory may have changed during the run.
        crate::io::check_output_dir("--out", dir, RUN_FILES)?;
        crate::io::write_dir_atomic(dir, &[(RUN_FILES[0], json.as_bytes()), (RUN_FILES[1], csv.as_bytes())])?;
    }
    Ok(())
}
