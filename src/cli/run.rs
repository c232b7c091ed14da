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
/// (`fallback` empty where the controller used its own decision), written with the csv
/// crate ([`crate::csvio::record`]): a station name or a status with a comma is quoted.
pub fn log_csv(log: &RunLog, stations: &[String]) -> String {
    let mut header: Vec<String> = ["step", "speed_m_s", "value", "solve_time_s", "status", "iterations"].map(String::from).to_vec();
    header.extend(stations.iter().map(|st| format!("load_{st}")));
    header.extend(stations.iter().map(|st| format!("picked_{st}")));
    header.push("fallback".into());
    let mut s = crate::csvio::record(&header);
    let mut row: Vec<String> = Vec::with_capacity(header.len());
    for r in &log.steps {
        row.clear();
        row.extend([
            r.step.to_string(),
            r.speed_m_s.to_string(),
            r.value.to_string(),
            r.solve_time_s.to_string(),
            r.status.clone(),
            r.iterations.to_string(),
        ]);
        row.extend(r.loads.iter().chain(&r.picked).map(|v| v.to_string()));
        row.push(r.fallback.clone().unwrap_or_default());
        s.push_str(&crate::csvio::record(&row));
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::StepLog;

    #[test]
    fn station_names_and_statuses_with_commas_round_trip() {
        let step = StepLog {
            step: 0,
            speed_m_s: 0.3,
            loads: vec![1.5],
            picked: vec![0.5],
            value: 2.0,
            operating_cost: 0.0,
            solve_time_s: 0.001,
            status: "numerical-failure: a, b".into(),
            iterations: 3,
            fallback: None,
        };
        let log = RunLog { controller: "mpc".into(), formulation: "f".into(), seed: 1, dt_s: 1.0, steps: vec![step] };
        let text = log_csv(&log, &["PET, clear".to_string()]);
        let t = crate::csvio::Table::parse(&text, "steps.csv", "").unwrap();
        assert_eq!(t.header[6], "load_PET, clear");
        assert_eq!(t.header[7], "picked_PET, clear");
        assert_eq!(t.cell(0, 4), "numerical-failure: a, b");
        assert_eq!((t.cell(0, 6), t.cell(0, 8)), ("1.5", ""));
        assert_eq!(text.lines().nth(1), Some("0,0.3,2,0.001,\"numerical-failure: a, b\",3,1.5,0.5,"));
    }
}
