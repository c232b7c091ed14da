//! The paper's physical experiment on the digital twin (`lcv paper --lab`): the bench-top
//! rig of `lab-2mat` (a hopper of green bottles and red cans, an overhead camera, one human
//! sorter taking the cans), run on the item plant (items of real sizes, slip, camera
//! misses: not the model the MPC plans on) and seen only through the camera and the filter.
//!
//! Protocol. 30 short runs (5 min each by default, 600 steps of 0.5 s). A run is short
//! because the rig's hopper holds a few hundred items: 5 min at the mean speed carries
//! about 45 m of belt past the hopper, some 300 items at the mixes below, and leaves time
//! for four to seven mix changes and many passes of the 2 m belt (7-40 s each). Each run
//! has its own mix schedule ([`lab_schedule`]), drawn from the run's seed the way the
//! experimenters loaded the hopper: a new mix every 30-90 s (uniform), each with a total
//! of 3-10 items per metre (uniform) and a can share of 10-90 % (uniform). Per run: the
//! MPC; its constant twin, the MPC run's average speed held from the start (the paper's
//! baseline); and the best constant speed in hindsight. The same protocol on the LCV plant
//! (the model the MPC plans on) shows what the mismatch of model and items costs. Three
//! variants on the item plant say which conditions drive the gain: the mix held fixed
//! (the first segment's mix all run), and the sorter at half and at twice its rate.
//!
//! Outputs (in the `--out` directory): `table.{md,csv,json,tex}`, `runs.csv`,
//! `schedules.csv`, `fig_profit_rate.svg`, `fig_speed.svg`, `fig_can_load.svg`, and a
//! `README.md` that compares with the paper's "two times" and states the command.

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::{experiment_runs, summarise, Protocol, Row, Triple};
use crate::control::{ObserverKind, RunLog};
use crate::error::{Error, Result};
use crate::formulation::{Formulation, InfeedSource, PlantKind, ScheduleSegment};
use crate::rng::Stream;
use crate::stats::{mean_sd, quantile};

/// The rig's formulation.
pub const LAB_FORMULATION: &str = "lab-2mat";
/// Runs per plant (the paper's protocol has 30 per case).
pub const DEFAULT_LAB_RUNS: usize = 30;
/// Minutes per run.
pub const DEFAULT_LAB_MINUTES: f64 = 5.0;
/// Runs per variant of the conditions study.
pub const DEFAULT_VARIANT_RUNS: usize = 10;
/// Runs of the item-plant protocol run again alone to time their steps.
pub const TIMED_RUNS: usize = 5;
/// Most runs per plant or per variant.
pub const MAX_LAB_RUNS: usize = 10_000;
/// Shortest and longest time one hopper mix is held (s).
pub const MIX_HOLD_S: (f64, f64) = (30.0, 90.0);
/// Fewest and most items per metre of belt at the hopper outlet, all materials.
pub const MIX_TOTAL_PER_M: (f64, f64) = (3.0, 10.0);
/// Smallest and largest share of cans in a mix.
pub const MIX_CAN_SHARE: (f64, f64) = (0.1, 0.9);

/// What `lcv paper --lab` runs.
#[derive(Clone, Debug)]
pub struct LabConfig {
    /// Runs per plant.
    pub runs: usize,
    /// Minutes per run.
    pub minutes: f64,
    /// Runs per variant of the conditions study (0: no study).
    pub variant_runs: usize,
    /// The MPC's solver.
    pub solver: String,
    /// Output directory.
    pub out: PathBuf,
    /// No progress bars.
    pub quiet: bool,
}

/// The hopper schedule of the run with `seed`: segments of [`MIX_HOLD_S`] with mixes of
/// [`MIX_TOTAL_PER_M`] items per metre and a can share in [`MIX_CAN_SHARE`], covering
/// `minutes`; infeed `[cans, bottles]` per metre, the order of `lab-2mat`'s materials.
pub fn lab_schedule(seed: u64, minutes: f64) -> Vec<ScheduleSegment> {
    let mut rng = Stream::new(seed, "lab-hopper-schedule");
    let mut out = Vec::new();
    let mut t = 0.0;
    while t < minutes * 60.0 {
        let total = MIX_TOTAL_PER_M.0 + (MIX_TOTAL_PER_M.1 - MIX_TOTAL_PER_M.0) * rng.uniform();
        let share = MIX_CAN_SHARE.0 + (MIX_CAN_SHARE.1 - MIX_CAN_SHARE.0) * rng.uniform();
        out.push(ScheduleSegment { start_s: t, infeed: vec![total * share, total * (1.0 - share)] });
        t += MIX_HOLD_S.0 + (MIX_HOLD_S.1 - MIX_HOLD_S.0) * rng.uniform();
    }
    out
}

/// One case of the lab study: a plant and a variant of the rig.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LabRow {
    /// `items` (the digital twin) or `lcv` (the model itself).
    pub plant: String,
    /// `rig` (the protocol), `mix held`, `sorter x0.5`, `sorter x2`.
    pub variant: String,
    /// Per-seed gain of the MPC over its twin (%): mean and standard deviation.
    pub paired_gain_vs_twin_pct: (f64, f64),
    /// Per-seed gain of the MPC over the best constant speed (%): mean and standard deviation.
    pub paired_gain_vs_best_pct: (f64, f64),
    /// MPC profit rate over the twin's, ratio of the means.
    pub ratio_vs_twin: f64,
    /// Profit rates, speeds and solve times (as in the paper table; `materials` is 2).
    pub row: Row,
}

/// Per-step times (ms) over the MPC steps of the first [`TIMED_RUNS`] item-plant runs,
/// run again one at a time (the protocol's runs share the cores).
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct StepTimes {
    /// Steps timed.
    pub steps: usize,
    /// Median (ms).
    pub p50_ms: f64,
    /// 99th percentile (ms).
    pub p99_ms: f64,
    /// Worst step (ms).
    pub max_ms: f64,
    /// The formulation's step (ms): the real-time deadline.
    pub step_ms: f64,
    /// What was timed.
    pub what: String,
}

/// Machine-readable summary of `lcv paper --lab`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct LabSummary {
    /// Runs per plant in the protocol.
    pub runs: usize,
    /// Minutes per run.
    pub minutes: f64,
    /// Runs per variant of the conditions study.
    pub variant_runs: usize,
    /// The MPC's solver.
    pub solver: String,
    /// The cases, protocol first.
    pub rows: Vec<LabRow>,
    /// Controller step times on the item plant (filter and solve).
    pub step_times: StepTimes,
    /// Whole simulated step times on the item plant (plant, camera, filter, solve).
    pub whole_step_times: StepTimes,
    /// Runs of the item-plant protocol timed one at a time for the step times.
    pub timed_runs: usize,
    /// Wall time (s).
    pub wall_time_s: f64,
}

/// The rig of seed offset `i` with its own schedule (`variant` as [`LabRow::variant`]).
fn rig(base: &Formulation, i: usize, minutes: f64, variant: &str) -> Formulation {
    let mut f = base.clone();
    let mut schedule = lab_schedule(base.seed.wrapping_add(i as u64), minutes);
    match variant {
        "mix held" => schedule.truncate(1),
        "sorter x0.5" => f.stations.iter_mut().for_each(|s| s.capacity_per_min *= 0.5),
        "sorter x2" => f.stations.iter_mut().for_each(|s| s.capacity_per_min *= 2.0),
        _ => {}
    }
    f.infeed.source = InfeedSource::Schedule;
    f.infeed.schedule = schedule;
    f
}

/// Per-seed gains (%) of `a` over `b`: mean and standard deviation.
fn paired(triples: &[Triple], b: fn(&Triple) -> &RunLog) -> (f64, f64) {
    let g: Vec<f64> = triples.iter().map(|t| 100.0 * (t.mpc.profit_rate() / b(t).profit_rate() - 1.0)).collect();
    mean_sd(&g)
}

fn lab_row(plant: PlantKind, variant: &str, triples: &[Triple]) -> LabRow {
    let row = summarise(2, triples);
    LabRow {
        plant: plant_name(plant).into(),
        variant: variant.into(),
        paired_gain_vs_twin_pct: paired(triples, |t| &t.twin),
        paired_gain_vs_best_pct: paired(triples, |t| &t.best),
        ratio_vs_twin: row.mpc_mean / row.twin_mean,
        row,
    }
}

fn plant_name(p: PlantKind) -> &'static str {
    match p {
        PlantKind::Items => "items",
        PlantKind::Lcv => "lcv",
    }
}

/// Runs the lab study and writes every output into `cfg.out`.
pub fn run_lab(cfg: &LabConfig) -> Result<LabSummary> {
    if !(1..=MAX_LAB_RUNS).contains(&cfg.runs) {
        return Err(Error::invalid("--runs", format!("{} must be in 1..={}", cfg.runs, MAX_LAB_RUNS)));
    }
    if cfg.variant_runs > MAX_LAB_RUNS {
        return Err(Error::invalid("--lab-variant-runs", format!("{} must be at most {}", cfg.variant_runs, MAX_LAB_RUNS)));
    }
    if !(cfg.minutes.is_finite() && cfg.minutes > 0.0 && cfg.minutes <= 600.0) {
        return Err(Error::invalid("--lab-minutes", format!("{} must be in (0, 600]", cfg.minutes)));
    }
    crate::solvers::by_name(&cfg.solver).map_err(|e| e.in_field(|_| "--solver".into()))?;
    let base = Formulation::load(LAB_FORMULATION)?;
    let steps = crate::stats::steps_for_hours(base.belt.step_s, cfg.minutes / 60.0, "--lab-minutes")?;
    std::fs::create_dir_all(&cfg.out).map_err(|e| Error::io(cfg.out.display().to_string(), e))?;
    let t0 = Instant::now();
    let mut cases: Vec<(PlantKind, &str, usize)> = vec![(PlantKind::Items, "rig", cfg.runs), (PlantKind::Lcv, "rig", cfg.runs)];
    if cfg.variant_runs > 0 {
        for v in ["mix held", "sorter x0.5", "sorter x2"] {
            cases.push((PlantKind::Items, v, cfg.variant_runs));
        }
    }
    let mut rows = Vec::new();
    let mut protocol: Vec<(PlantKind, Vec<Triple>)> = Vec::new();
    for &(plant, variant, runs) in &cases {
        let fs: Vec<Formulation> = (0..runs).map(|i| rig(&base, i, cfg.minutes, variant)).collect();
        let label = format!("lab {} {variant}", plant_name(plant));
        let p =
            Protocol { solver: &cfg.solver, steps, plant: Some(plant), observer: ObserverKind::Camera, oracle: false, quiet: cfg.quiet };
        let (triples, _) = experiment_runs(&fs, &p, &label)?;
        rows.push(lab_row(plant, variant, &triples));
        if variant == "rig" {
            protocol.push((plant, triples));
        }
    }
    let (controller_ms, whole_ms) = time_steps(&base, cfg, steps)?;
    let quantiles = |times: &[f64], what: &str| StepTimes {
        steps: times.len(),
        p50_ms: quantile(times, 0.5),
        p99_ms: quantile(times, 0.99),
        max_ms: quantile(times, 1.0),
        step_ms: base.belt.step_s * 1e3,
        what: what.into(),
    };
    let step_times = quantiles(&controller_ms, "the controller's step (Kalman filter update and solve, its own clock)");
    let whole_step_times = quantiles(&whole_ms, "the whole simulated step (the item plant, the camera's frame, the filter and the solve)");
    let summary = LabSummary {
        runs: cfg.runs,
        minutes: cfg.minutes,
        variant_runs: cfg.variant_runs,
        solver: cfg.solver.clone(),
        rows,
        step_times,
        whole_step_times,
        timed_runs: TIMED_RUNS.min(cfg.runs),
        wall_time_s: t0.elapsed().as_secs_f64(),
    };
    check_finite(&summary)?;
    write_outputs(cfg, &base, &summary, &protocol)?;
    Ok(summary)
}

/// Every number of the summary must be finite before anything is written.
fn check_finite(s: &LabSummary) -> Result<()> {
    for r in &s.rows {
        let v =
            [r.row.mpc_mean, r.row.twin_mean, r.row.best_mean, r.paired_gain_vs_twin_pct.0, r.paired_gain_vs_best_pct.0, r.ratio_vs_twin];
        if v.iter().any(|x| !x.is_finite()) {
            return Err(Error::Failed(format!("lab {} {}: a non-finite result ({v:?}); nothing written", r.plant, r.variant)));
        }
    }
    Ok(())
}

fn write(dir: &Path, name: &str, text: &str) -> Result<()> {
    crate::io::write_atomic(dir.join(name), text.as_bytes())
}

fn write_outputs(cfg: &LabConfig, base: &Formulation, s: &LabSummary, protocol: &[(PlantKind, Vec<Triple>)]) -> Result<()> {
    let out = &cfg.out;
    let md = super::lab_report::table_markdown(s);
    write(out, "table.md", &md)?;
    write(out, "table.csv", &super::lab_report::table_csv(s))?;
    write(out, "table.json", &(serde_json::to_string_pretty(s).expect("serialisable") + "\n"))?;
    write(out, "table.tex", &super::lab_report::table_latex(s))?;
    let mut runs = String::from("plant,seed,controller,profit_rate_per_h,average_speed_m_s\n");
    for (plant, triples) in protocol {
        for t in triples {
            for (kind, l) in [("mpc", &t.mpc), ("constant-twin", &t.twin), ("best-constant", &t.best)] {
                runs.push_str(&format!("{},{},{kind},{},{}\n", plant_name(*plant), l.seed, l.profit_rate(), l.average_speed_m_s()));
            }
        }
    }
    write(out, "runs.csv", &runs)?;
    let mut sched = String::from("seed,start_s,red_can_per_m,green_bottle_per_m\n");
    for i in 0..cfg.runs {
        let seed = base.seed.wrapping_add(i as u64);
        for seg in lab_schedule(seed, cfg.minutes) {
            sched.push_str(&format!("{seed},{},{},{}\n", seg.start_s, seg.infeed[0], seg.infeed[1]));
        }
    }
    write(out, "schedules.csv", &sched)?;
    super::lab_report::figures(base, s, &protocol[0].1[0], out)?;
    write(out, "README.md", &super::lab_report::readme(s, base))
}

/// Runs the first [`TIMED_RUNS`] item-plant runs again one at a time, a controller on a
/// simulated line, and times each step: the controller's own step (filter and solve, from
/// its clock) and the whole step (the line's report and step, with the camera's frame, and
/// the controller's step). Returns both in ms.
fn time_steps(base: &Formulation, cfg: &LabConfig, steps: usize) -> Result<(Vec<f64>, Vec<f64>)> {
    use crate::control::{Controller, ControllerSettings, MpcController, SimulatedLine};
    let (mut controller_ms, mut whole_ms) = (Vec::new(), Vec::new());
    for i in 0..TIMED_RUNS.min(cfg.runs) {
        let f = rig(base, i, cfg.minutes, "rig");
        let seed = f.seed.wrapping_add(i as u64);
        let infeed = f.infeed_series(steps + f.horizon(), seed)?;
        let mut line = SimulatedLine::with(&f, PlantKind::Items, ObserverKind::Camera, seed, infeed, f.initial_state().r)?;
        let mut mpc = MpcController::from_name(&f, &cfg.solver, &Default::default(), &ControllerSettings::default())?;
        for _ in 0..steps {
            let t0 = Instant::now();
            let cmd = mpc.step(&line.report());
            line.advance(cmd.speed);
            whole_ms.push(t0.elapsed().as_secs_f64() * 1e3);
            controller_ms.push(cmd.timings.step_s * 1e3);
        }
    }
    Ok((controller_ms, whole_ms))
}
