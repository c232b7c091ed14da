//! The paper's experiment (DESIGN.md section 7): for 2, 3 and 4 materials, runs of the
//! closed-loop MPC, each with a constant-speed twin at that run's average MPC speed on the
//! same infeed (same seed) and the best constant speed in hindsight; tables (Markdown,
//! CSV, JSON, LaTeX), SVG figures, and an optional sensitivity sweep.

mod figures;
pub(crate) use figures::COLOURS;
pub mod fold;
pub mod hard_sets;
pub mod lab;
mod lab_report;
mod readme;
mod tables;
mod timing;
pub mod timing_set;

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::control::{run_many, ControllerSpec, ObserverKind, RunConfig, RunLog};
use crate::error::{Error, Result};
use crate::formulation::{Formulation, PlantKind};

pub use lab_report::table_markdown as lab_table_markdown;
pub use tables::{markdown as tables_markdown, summarise, Row};
pub use timing::{
    capture_cold, capture_warm, freeze_timing_sets, instances, solver_timings, timing_markdown, warm_instances, TimingRow, TIMED_SOLVERS,
};

/// What `lcv paper` runs.
#[derive(Clone, Debug)]
pub struct PaperConfig {
    /// Runs per material count (the paper: 30).
    pub runs: usize,
    /// Hours per run (the paper: 1).
    pub hours: f64,
    /// Material counts (formulations `paper-<n>mat`).
    pub materials: Vec<usize>,
    /// The MPC's solver.
    pub solver: String,
    /// Plant; default each formulation's.
    pub plant: Option<PlantKind>,
    /// What the MPC sees.
    pub observer: ObserverKind,
    /// Output directory.
    pub out: PathBuf,
    /// No progress bars.
    pub quiet: bool,
    /// Also run the sensitivity sweep (surge intensity, price spread, capacity).
    pub sweep: bool,
    /// Runs per variant of the sweep.
    pub sweep_runs: usize,
    /// Measure the per-solve times of every solver first (one thread, a few seconds).
    pub timings: bool,
    /// Only rewrite `README.md` from the tables already in `out` (no runs).
    pub readme_only: bool,
    /// Also run the oracle MPC (true state and true future infeed) per seed: a bound, timed
    /// apart from the paper's protocol.
    pub oracle: bool,
}

/// Rewrites `README.md` in `cfg.out` from `table.json`, `solvers.json` and `sweep.md` of an
/// earlier run there.
pub fn rewrite_readme(cfg: &PaperConfig) -> Result<PaperSummary> {
    let out = &cfg.out;
    let read = |name: &str| crate::io::read_text(out.join(name));
    let table = read("table.json")?;
    let summary: PaperSummary = serde_json::from_str(&table).map_err(|e| Error::parse(out.join("table.json").display().to_string(), e))?;
    let timings: Option<Vec<TimingRow>> = read("solvers.json").ok().and_then(|t| serde_json::from_str(&t).ok());
    let sweep_md = read("sweep.md").ok();
    let cfg =
        PaperConfig { runs: summary.runs, hours: summary.hours, solver: summary.solver.clone(), sweep: sweep_md.is_some(), ..cfg.clone() };
    let inputs = readme::ReadmeInputs { cfg: &cfg, summary: &summary, timings: timings.as_deref(), sweep: sweep_md.as_deref() };
    write(out, "README.md", &readme::readme(&inputs, out))?;
    Ok(summary)
}

/// The three runs of one seed: MPC, its constant twin and the best constant speed.
#[derive(Clone, Debug)]
pub struct Triple {
    /// The closed-loop MPC run.
    pub mpc: RunLog,
    /// Constant speed at the MPC run's average speed.
    pub twin: RunLog,
    /// The best constant speed in hindsight.
    pub best: RunLog,
    /// MPC with the true state and the true future infeed (a bound, not a controller), when run.
    pub oracle: Option<RunLog>,
}

/// Wall times of one [`experiment`] (s).
#[derive(Clone, Copy, Debug, Default)]
pub struct ExperimentTimes {
    /// The paper's protocol: MPC runs, twins and best constants.
    pub protocol_s: f64,
    /// The oracle-MPC runs (0 when not run).
    pub oracle_s: f64,
}

/// Runs MPC, twin and best constant (and, with `cfg.oracle`, the oracle MPC) for `runs`
/// seeds (`f.seed + i`) of `f`, in parallel; the oracle runs are timed apart.
pub fn experiment(f: &Formulation, cfg: &PaperConfig, label: &str) -> Result<(Vec<Triple>, ExperimentTimes)> {
    if !(cfg.hours.is_finite() && cfg.hours > 0.0 && cfg.hours <= 1000.0) {
        return Err(Error::invalid("--hours", format!("{} must be in (0, 1000]", cfg.hours)));
    }
    let steps = crate::stats::steps_for_hours(f.belt.step_s, cfg.hours, "--hours")?;
    let protocol = Protocol { solver: &cfg.solver, steps, plant: cfg.plant, observer: cfg.observer, oracle: cfg.oracle, quiet: cfg.quiet };
    experiment_runs(&vec![f.clone(); cfg.runs], &protocol, label)
}

/// How every run of an experiment is driven.
#[derive(Clone, Copy, Debug)]
pub struct Protocol<'a> {
    /// The MPC's solver.
    pub solver: &'a str,
    /// Steps per run.
    pub steps: usize,
    /// Plant; default each formulation's.
    pub plant: Option<PlantKind>,
    /// What the MPC sees.
    pub observer: ObserverKind,
    /// Also run the oracle MPC, timed apart.
    pub oracle: bool,
    /// No progress bars.
    pub quiet: bool,
}

/// [`experiment`] with one formulation per run: run `i` is `fs[i]` with seed
/// `fs[i].seed + i` (the lab study gives each run its own hopper schedule).
pub fn experiment_runs(fs: &[Formulation], p: &Protocol, label: &str) -> Result<(Vec<Triple>, ExperimentTimes)> {
    let base = |c: ControllerSpec, i: usize| {
        let f = &fs[i];
        let mut rc = RunConfig::new(f, c, p.steps, f.seed.wrapping_add(i as u64));
        rc.plant = p.plant.unwrap_or(f.plant);
        rc.observer = p.observer;
        rc
    };
    let runs = fs.len();
    let t0 = Instant::now();
    let mpc_cfgs: Vec<RunConfig> = (0..runs).map(|i| base(ControllerSpec::Mpc(p.solver.to_string()), i)).collect();
    let mpc: Vec<RunLog> = run_many(&mpc_cfgs, p.quiet, &format!("{label} mpc")).into_iter().collect::<Result<_>>()?;
    let mut others = Vec::with_capacity(2 * runs);
    for (i, log) in mpc.iter().enumerate() {
        others.push(base(ControllerSpec::Constant(fs[i].model().r_from_speed(log.average_speed_m_s())), i));
        others.push(base(ControllerSpec::BestConstant, i));
    }
    let mut rest = run_many(&others, p.quiet, &format!("{label} twins")).into_iter();
    let protocol_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut oracle: Vec<Option<RunLog>> = vec![None; runs];
    if p.oracle {
        let oracle_cfgs: Vec<RunConfig> = (0..runs).map(|i| base(ControllerSpec::OracleMpc(p.solver.to_string()), i)).collect();
        for (slot, log) in oracle.iter_mut().zip(run_many(&oracle_cfgs, p.quiet, &format!("{label} oracle"))) {
            *slot = Some(log?);
        }
    }
    let times = ExperimentTimes { protocol_s, oracle_s: t1.elapsed().as_secs_f64() };
    let triples = mpc
        .into_iter()
        .zip(oracle)
        .map(|(m, oracle)| {
            let twin = rest.next().expect("one twin per run")?;
            let best = rest.next().expect("one best-constant per run")?;
            Ok(Triple { mpc: m, twin, best, oracle })
        })
        .collect::<Result<Vec<_>>>()?;
    Ok((triples, times))
}

/// Machine-readable summary of a whole `lcv paper` run.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct PaperSummary {
    /// Runs per material count.
    pub runs: usize,
    /// Hours per run.
    pub hours: f64,
    /// The MPC's solver.
    pub solver: String,
    /// Rows of the table.
    pub rows: Vec<Row>,
    /// Wall time of the whole experiment (s): the protocol plus the oracle runs.
    pub wall_time_s: f64,
    /// Wall time of the paper's protocol alone: MPC runs, twins, best constants (s).
    #[serde(default)]
    pub protocol_time_s: f64,
    /// Wall time of the oracle-MPC runs (s), when run.
    #[serde(default)]
    pub oracle_time_s: Option<f64>,
    /// Worker threads used.
    pub threads: usize,
}

/// Runs the experiment and writes every output into `cfg.out`.
pub fn run(cfg: &PaperConfig) -> Result<PaperSummary> {
    if cfg.readme_only {
        return rewrite_readme(cfg);
    }
    if cfg.runs == 0 {
        return Err(Error::invalid("--runs", "must be at least 1"));
    }
    if cfg.materials.is_empty() {
        return Err(Error::invalid("--materials", "name at least one material count"));
    }
    let out = &cfg.out;
    std::fs::create_dir_all(out).map_err(|e| Error::io(out.display().to_string(), e))?;
    let timings = if cfg.timings {
        let rows = solver_timings(TIMED_SOLVERS)?;
        if let Some(r) = rows.iter().find(|r| !(r.median_ms.is_finite() && r.p95_ms.is_finite() && r.mean_gap_pct.is_finite())) {
            return Err(Error::Failed(format!(
                "solver timings: {} {}: a time or gap that is not finite; nothing written",
                r.protocol, r.solver
            )));
        }
        write(out, "solvers.md", &timing_markdown(&rows))?;
        write(out, "solvers.json", &(serde_json::to_string_pretty(&rows).expect("serialisable") + "\n"))?;
        Some(rows)
    } else {
        None
    };
    let t0 = Instant::now();
    let (mut protocol_s, mut oracle_s) = (0.0, 0.0);
    let mut rows = Vec::new();
    let mut runs_csv = String::from("materials,seed,controller,profit_rate_per_h,average_speed_m_s\n");
    for &n in &cfg.materials {
        let name = format!("paper-{n}mat");
        let f =
            Formulation::load(&name).map_err(|_| Error::invalid("--materials", format!("no built-in formulation `{name}` (2, 3 or 4)")))?;
        let (triples, times) = experiment(&f, cfg, &name)?;
        protocol_s += times.protocol_s;
        oracle_s += times.oracle_s;
        for t in &triples {
            let oracle = t.oracle.as_ref().map(|o| (o.controller.as_str(), o));
            for (kind, l) in
                [(t.mpc.controller.as_str(), &t.mpc), ("constant-twin", &t.twin), ("best-constant", &t.best)].into_iter().chain(oracle)
            {
                runs_csv.push_str(&format!("{n},{},{kind},{},{}\n", l.seed, l.profit_rate(), l.average_speed_m_s()));
            }
        }
        rows.push(summarise(n, &triples));
        figures::write_run_figures(&f, &triples[0], out, n)?;
    }
    figures::profit_rate_chart(&rows, &out.join("fig_profit_rates.svg"))?;
    let summary = PaperSummary {
        runs: cfg.runs,
        hours: cfg.hours,
        solver: cfg.solver.clone(),
        rows,
        wall_time_s: t0.elapsed().as_secs_f64(),
        protocol_time_s: protocol_s,
        oracle_time_s: cfg.oracle.then_some(oracle_s),
        threads: rayon::current_num_threads(),
    };
    tables::check_finite(&summary.rows)?;
    write(out, "runs.csv", &runs_csv)?;
    tables::write_tables(&summary, out)?;
    let sweep_md = if cfg.sweep {
        let sweep = sweep(cfg)?;
        write(out, "sweep.md", &sweep.0)?;
        write(out, "sweep.csv", &sweep.1)?;
        Some(sweep.0)
    } else {
        None
    };
    let inputs = readme::ReadmeInputs { cfg, summary: &summary, timings: timings.as_deref(), sweep: sweep_md.as_deref() };
    write(out, "README.md", &readme::readme(&inputs, out))?;
    Ok(summary)
}

fn write(dir: &Path, name: &str, text: &str) -> Result<()> {
    crate::io::write_atomic(dir.join(name), text.as_bytes())
}

/// The sensitivity sweep on `paper-3mat`: gain of the MPC over its twin and over the best
/// constant speed against surge intensity, price spread (the dearest material's price
/// scaled) and station capacity (all scaled). Returns (Markdown, CSV).
fn sweep(cfg: &PaperConfig) -> Result<(String, String)> {
    let base = Formulation::load("paper-3mat")?;
    let mut variants: Vec<(String, String, Formulation)> = Vec::new();
    for s in [0.0, 2.0, 5.0, 10.0] {
        let mut f = base.clone();
        if let Some(sp) = f.infeed.surges.as_mut() {
            sp.intensity = s;
        }
        variants.push(("surge intensity".into(), format!("{s}"), f));
    }
    for k in [1.0, 3.0, 10.0] {
        let mut f = base.clone();
        let top = (0..f.materials.len()).max_by(|a, b| f.materials[*a].price.total_cmp(&f.materials[*b].price)).unwrap_or(0);
        f.materials[top].price *= k;
        variants.push(("price spread (top price x)".into(), format!("{k}"), f));
    }
    for k in [0.5, 1.0, 2.0] {
        let mut f = base.clone();
        f.stations.iter_mut().for_each(|s| s.capacity_per_min *= k);
        variants.push(("capacity x".into(), format!("{k}"), f));
    }
    let mut md = format!(
        "Sensitivity on paper-3mat: {} runs of {} h per variant, one factor changed at a time.\n\n",
        cfg.sweep_runs.max(1),
        cfg.hours
    );
    md.push_str(
        "| factor | value | MPC ($/h) | twin ($/h) | best constant ($/h) | MPC vs twin | MPC vs best constant |\n|---|---|---|---|---|---|---|\n",
    );
    let mut csv = String::from("factor,value,mpc_per_h,twin_per_h,best_constant_per_h,gain_vs_twin_pct,gain_vs_best_pct\n");
    for (factor, value, f) in &variants {
        f.validate()?;
        let sub = PaperConfig { runs: cfg.sweep_runs.max(1), oracle: false, ..cfg.clone() };
        let (triples, _) = experiment(f, &sub, &format!("sweep {factor}={value}"))?;
        let r = summarise(3, &triples);
        md.push_str(&format!(
            "| {factor} | {value} | {:.2} | {:.2} | {:.2} | {:+.1} % | {:+.1} % |\n",
            r.mpc_mean, r.twin_mean, r.best_mean, r.gain_vs_twin_pct, r.gain_vs_best_pct
        ));
        csv.push_str(&format!(
            "{factor},{value},{},{},{},{},{}\n",
            r.mpc_mean, r.twin_mean, r.best_mean, r.gain_vs_twin_pct, r.gain_vs_best_pct
        ));
    }
    Ok((md, csv))
}
