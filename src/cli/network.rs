//! `lcv network`: the sorting-network experiment (issue 17). On each network formulation,
//! for each seed, the centralized MPC, the distributed MPC, the per-station local rules,
//! the constant twin and the best constant speed per belt in hindsight run on the same
//! seeded infeed of the network's simulated plant, the controllers seeing it through a
//! camera and Kalman filter per belt (`--state estimated`, the default) or its true state
//! (`--state true`); tables (Markdown, CSV, JSON, LaTeX) and SVG figures (belt speeds,
//! station loads, profit rates) are written to `--out`. `--central-solver` picks the
//! centralized MPC's solver (`lbfgs`, the default; `speed`; `scp`).

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;
use rayon::prelude::*;
use serde::Serialize;

use crate::error::{Error, Result};
use crate::network::control::{
    best_constant, run, run_with, CentralMpc, CentralSolver, ConstantSpeeds, DistributedMpc, LocalRules, NetController, RunResult,
};
use crate::network::observe::Sensing;
use crate::network::NetworkSpec;
use crate::paper::COLOURS;
use crate::stats::{mean_sd, steps_for_hours};

/// Arguments of `lcv network`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Network formulation (path or built-in name: network-2belt, network-mrf); repeat for
    /// several; default both built-in ones.
    #[arg(long)]
    pub formulation: Vec<String>,
    /// Runs (seeds) per formulation.
    #[arg(long, default_value_t = 30)]
    pub runs: usize,
    /// Simulated time per run (h).
    #[arg(long, default_value_t = 1.0)]
    pub hours: f64,
    /// First seed; run `r` uses seed + r.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output directory.
    #[arg(long, default_value = "results/network")]
    pub out: String,
    /// What the controllers see: `estimated` (a camera and a Kalman filter per belt, the
    /// formulation's `[camera]` and `[estimation]`) or `true` (the plant's true state).
    #[arg(long, default_value = "estimated", value_parser = ["estimated", "true"])]
    pub state: String,
    /// Solver of the centralized MPC: `lbfgs` (projected L-BFGS over the speed changes),
    /// `speed` (spectral projected gradient over the speeds) or `scp` (sequential convex
    /// programming with an L-BFGS warm-up), each with the formulation's iteration budget.
    #[arg(long, default_value = "lbfgs", value_parser = CentralSolver::NAMES)]
    pub central_solver: String,
}

/// The controllers, in table order.
pub const CONTROLLERS: &[&str] = &["centralized", "distributed", "local", "constant", "best-constant"];

/// One run's row of `runs.csv`.
#[derive(Clone, Debug, Serialize)]
struct Row {
    formulation: String,
    seed: u64,
    controller: String,
    profit: f64,
    profit_per_h: f64,
    energy: f64,
    sold_targeted: f64,
    left_targeted: f64,
    mean_speed_m_s: Vec<f64>,
    balance_error: f64,
}

/// One controller's summary on one formulation.
#[derive(Clone, Debug, Serialize)]
struct Summary {
    formulation: String,
    controller: String,
    runs: usize,
    profit_per_h_mean: f64,
    profit_per_h_sd: f64,
    /// Paired difference centralized minus this controller ($/h), mean and sd over seeds.
    central_minus_mean: f64,
    central_minus_sd: f64,
    /// The same difference relative to this controller's profit (%), mean and sd.
    central_gain_pct_mean: f64,
    central_gain_pct_sd: f64,
    energy_per_h_mean: f64,
    left_targeted_per_h_mean: f64,
}

/// Runs the experiment.
pub fn run_cmd(a: Args) -> Result<()> {
    if a.runs == 0 || a.runs > 10_000 {
        return Err(Error::invalid("--runs", format!("{} is outside 1..=10000", a.runs)));
    }
    let central = CentralSolver::parse(&a.central_solver, "--central-solver")?;
    let names = if a.formulation.is_empty() { vec!["network-2belt".to_string(), "network-mrf".to_string()] } else { a.formulation.clone() };
    let specs: Vec<NetworkSpec> = names.iter().map(|n| NetworkSpec::load_named(n)).collect::<Result<_>>()?;
    for spec in &specs {
        steps_for_hours(spec.step_s, a.hours, "--hours")?;
    }
    super::common::check_out_dir("--out", &a.out)?;
    let out = Path::new(&a.out);
    std::fs::create_dir_all(out).map_err(|e| Error::io(&a.out, e))?;
    let t0 = std::time::Instant::now();
    let mut rows = Vec::new();
    let mut summaries = Vec::new();
    let mut figures = Vec::new();
    for spec in &specs {
        let steps = steps_for_hours(spec.step_s, a.hours, "--hours")?;
        let model = spec.model();
        let seeds: Vec<u64> = (0..a.runs as u64).map(|r| a.seed + r).collect();
        let sensing = if a.state == "true" { Sensing::Truth } else { Sensing::cameras(spec, 0)? };
        let results: Vec<Vec<RunResult>> =
            seeds.par_iter().map(|&seed| run_seed(spec, steps, seed, &sensing, central)).collect::<Result<_>>()?;
        eprintln!("{}: {} runs of {} steps done at {:.0} s", spec.name, a.runs, steps, t0.elapsed().as_secs_f64());
        let hours = steps as f64 * spec.step_s / 3600.0;
        let targeted: Vec<usize> = (0..model.n_materials()).filter(|&i| model.targeted[i]).collect();
        for (seed, res) in seeds.iter().zip(&results) {
            for r in res {
                rows.push(Row {
                    formulation: spec.name.clone(),
                    seed: *seed,
                    controller: r.controller.clone(),
                    profit: r.profit,
                    profit_per_h: r.profit / hours,
                    energy: r.energy,
                    sold_targeted: targeted.iter().map(|&i| r.sold[i]).sum(),
                    left_targeted: targeted.iter().map(|&i| r.left[i]).sum(),
                    mean_speed_m_s: (0..model.n_belts())
                        .map(|b| r.speeds[b * steps..(b + 1) * steps].iter().sum::<f64>() / steps as f64)
                        .collect(),
                    balance_error: r.balance_error,
                });
            }
        }
        for (c, name) in CONTROLLERS.iter().enumerate() {
            let p: Vec<f64> = results.iter().map(|res| res[c].profit / hours).collect();
            let d: Vec<f64> = results.iter().map(|res| (res[0].profit - res[c].profit) / hours).collect();
            let g: Vec<f64> = results.iter().map(|res| 100.0 * (res[0].profit - res[c].profit) / res[c].profit.abs().max(1e-12)).collect();
            let (pm, ps) = mean_sd(&p);
            let (dm, ds) = mean_sd(&d);
            let (gm, gs) = mean_sd(&g);
            summaries.push(Summary {
                formulation: spec.name.clone(),
                controller: name.to_string(),
                runs: a.runs,
                profit_per_h_mean: pm,
                profit_per_h_sd: ps,
                central_minus_mean: dm,
                central_minus_sd: ds,
                central_gain_pct_mean: gm,
                central_gain_pct_sd: gs,
                energy_per_h_mean: results.iter().map(|res| res[c].energy / hours).sum::<f64>() / a.runs as f64,
                left_targeted_per_h_mean: results
                    .iter()
                    .map(|res| targeted.iter().map(|&i| res[c].left[i]).sum::<f64>() / hours)
                    .sum::<f64>()
                    / a.runs as f64,
            });
        }
        let first = &results[0];
        let belt_names: Vec<String> = model.belts.iter().map(|b| b.name.clone()).collect();
        for (c, label) in [(0usize, "centralized"), (1, "distributed")] {
            let file = format!("fig_speeds_{}_{label}.svg", spec.name);
            let svg = speeds_svg(
                &format!("{}: belt speeds, {label} (seed {})", spec.name, a.seed),
                &first[c].speeds,
                steps,
                spec.step_s,
                &belt_names,
            )?;
            figures.push((file, svg));
        }
        let mut labels = Vec::new();
        let mut capacity = Vec::new();
        for b in &model.belts {
            for st in &b.belt.stations {
                labels.push(format!("{} / {}", b.name, st.name));
                capacity.push(st.capacity * 60.0 / spec.step_s);
            }
        }
        let window = ((60.0 / spec.step_s).round() as usize).max(1);
        let per_min: Vec<Vec<Vec<(f64, f64)>>> =
            [0usize, 1].iter().map(|&c| per_minute(&first[c].picked, steps, window, spec.step_s)).collect();
        let y_max = per_min.iter().flatten().flatten().map(|p| p.1).chain(capacity.iter().copied()).fold(0.0, f64::max) * 1.1 + 1e-9;
        for (c, label) in [(0usize, "centralized"), (1, "distributed")] {
            let file = format!("fig_loads_{}_{label}.svg", spec.name);
            let title = format!("{}: picked per station, 1-minute windows, {label} (seed {})", spec.name, a.seed);
            figures.push((file, loads_svg(&title, &per_min[c], &labels, &capacity, y_max)?));
        }
        let file = format!("fig_profit_{}.svg", spec.name);
        figures.push((file, profit_svg(&format!("{}: profit rate, 5-minute windows (seed {})", spec.name, a.seed), first, spec.step_s)?));
    }
    let elapsed = t0.elapsed().as_secs_f64();
    let mut csv =
        String::from("formulation,seed,controller,profit,profit_per_h,energy,sold_targeted,left_targeted,mean_speed_m_s,balance_error\n");
    for r in &rows {
        let speeds = r.mean_speed_m_s.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(";");
        let _ = writeln!(
            csv,
            "{},{},{},{},{},{},{},{},{},{:e}",
            r.formulation,
            r.seed,
            r.controller,
            r.profit,
            r.profit_per_h,
            r.energy,
            r.sold_targeted,
            r.left_targeted,
            speeds,
            r.balance_error
        );
    }
    let command = format!(
        "lcv network {}--runs {} --hours {} --seed {} --state {}{} --out {}",
        names.iter().map(|n| format!("--formulation {n} ")).collect::<String>(),
        a.runs,
        a.hours,
        a.seed,
        a.state,
        // The default solver is not named, so the published command reads as before.
        if central == CentralSolver::Lbfgs { String::new() } else { format!(" --central-solver {}", central.name()) },
        a.out
    );
    let seen = if a.state == "true" { "the plant's true state" } else { "a camera and a Kalman filter per belt" };
    let mut md = format!(
        "# Sorting networks: centralized against distributed control\n\n`{command}` ({elapsed:.0} s on this machine); the controllers see {seen}.\n\n"
    );
    md += "Profit per hour of plant time (mean +- sd over seeds); the centralized MPC's paired gain over each controller, seed by seed, in $/h and in % of that controller's profit.\n\n";
    md += "| network | controller | profit ($/h) | centralized - this ($/h) | gain (%) | energy ($/h) | targeted left unsorted (/h) |\n| --- | --- | --- | --- | --- | --- | --- |\n";
    let mut tex = String::from("\\begin{tabular}{llrrrr}\n\\hline\nnetwork & controller & profit (\\$/h) & centralized $-$ this (\\$/h) & gain (\\%) & energy (\\$/h) \\\\\n\\hline\n");
    let mut table_csv = String::from("formulation,controller,runs,profit_per_h_mean,profit_per_h_sd,central_minus_mean,central_minus_sd,central_gain_pct_mean,central_gain_pct_sd,energy_per_h_mean,left_targeted_per_h_mean\n");
    for s in &summaries {
        let _ = writeln!(
            md,
            "| {} | {} | {:.2} +- {:.2} | {:+.3} +- {:.3} | {:+.2} +- {:.2} | {:.3} | {:.0} |",
            s.formulation,
            s.controller,
            s.profit_per_h_mean,
            s.profit_per_h_sd,
            s.central_minus_mean,
            s.central_minus_sd,
            s.central_gain_pct_mean,
            s.central_gain_pct_sd,
            s.energy_per_h_mean,
            s.left_targeted_per_h_mean
        );
        let _ = writeln!(
            tex,
            "{} & {} & {:.2} $\\pm$ {:.2} & {:+.3} $\\pm$ {:.3} & {:+.2} $\\pm$ {:.2} & {:.3} \\\\",
            crate::report::latex::escape(&s.formulation),
            crate::report::latex::escape(&s.controller),
            s.profit_per_h_mean,
            s.profit_per_h_sd,
            s.central_minus_mean,
            s.central_minus_sd,
            s.central_gain_pct_mean,
            s.central_gain_pct_sd,
            s.energy_per_h_mean
        );
        let _ = writeln!(
            table_csv,
            "{},{},{},{},{},{},{},{},{},{},{}",
            s.formulation,
            s.controller,
            s.runs,
            s.profit_per_h_mean,
            s.profit_per_h_sd,
            s.central_minus_mean,
            s.central_minus_sd,
            s.central_gain_pct_mean,
            s.central_gain_pct_sd,
            s.energy_per_h_mean,
            s.left_targeted_per_h_mean
        );
    }
    tex += "\\hline\n\\end{tabular}\n";
    let worst = rows.iter().map(|r| r.balance_error).fold(0.0, f64::max);
    let _ = writeln!(md, "\nLargest mass-balance residual of any run (relative to what was fed): {worst:.1e}.");
    let json =
        serde_json::to_string_pretty(&serde_json::json!({ "command": command, "elapsed_s": elapsed, "summary": summaries, "runs": rows }))
            .map_err(|e| Error::Failed(e.to_string()))?;
    let mut files: Vec<(String, Vec<u8>)> = vec![
        ("runs.csv".into(), csv.into_bytes()),
        ("table.md".into(), md.clone().into_bytes()),
        ("table.csv".into(), table_csv.into_bytes()),
        ("table.tex".into(), tex.into_bytes()),
        ("table.json".into(), json.into_bytes()),
    ];
    files.extend(figures.into_iter().map(|(f, s)| (f, s.into_bytes())));
    for (name, bytes) in &files {
        crate::io::write_atomic(out.join(name), bytes)?;
    }
    print!("{md}");
    Ok(())
}

/// Every controller on one seed, in [`CONTROLLERS`] order, seeing the plant as `sensing`
/// says (the cameras draw from `seed`).
fn run_seed(spec: &NetworkSpec, steps: usize, seed: u64, sensing: &Sensing, central: CentralSolver) -> Result<Vec<RunResult>> {
    let model = spec.model();
    let ext = spec.infeed(steps, seed);
    let mean = spec.mean_infeed();
    let (t, it) = (spec.mpc.horizon_steps, spec.mpc.max_iterations);
    let mut ctls: Vec<Box<dyn NetController>> = vec![
        Box::new(CentralMpc::with_solver(&model, &mean, t, it, central)),
        Box::new(DistributedMpc::new(&model, &mean, t, it)),
        Box::new(LocalRules::new(&model)),
        Box::new(ConstantSpeeds::twin(&model)),
    ];
    let sensing = match sensing {
        Sensing::Truth => Sensing::Truth,
        Sensing::Cameras { belts, mean_ext, .. } => Sensing::Cameras { belts: belts.clone(), mean_ext: mean_ext.clone(), seed },
    };
    let mut out: Vec<RunResult> = ctls.iter_mut().map(|c| run_with(&model, &ext, steps, c.as_mut(), &sensing)).collect::<Result<_>>()?;
    // A constant speed sees no camera: the search and its run are on the plant alone.
    let (best, _) = best_constant(&model, &ext, steps, 9, 2);
    out.push(run(&model, &ext, steps, &mut ConstantSpeeds::new(&model, &best, "best-constant")));
    Ok(out)
}

/// Per station, the quantity picked per minute in windows of `window` steps: points (end of
/// the window in min, units per min) from `picked` (station-major `S * steps`).
fn per_minute(picked: &[f64], steps: usize, window: usize, dt: f64) -> Vec<Vec<(f64, f64)>> {
    picked.chunks_exact(steps.max(1)).map(|series| windowed_rate(series, window, dt, 60.0)).collect()
}

/// The per-step amounts `values` (steps of `dt` s) summed in windows of `window` steps, as
/// points (end of the window in min, amount per `per_s` seconds).
fn windowed_rate(values: &[f64], window: usize, dt: f64, per_s: f64) -> Vec<(f64, f64)> {
    values
        .chunks(window)
        .enumerate()
        .map(|(w, c)| ((w * window + c.len()) as f64 * dt / 60.0, c.iter().sum::<f64>() / (c.len() as f64 * dt) * per_s))
        .collect()
}

/// Picked quantity per minute of each station over time (min), one line per station and
/// its capacity dashed in the same colour.
fn loads_svg(title: &str, series: &[Vec<(f64, f64)>], labels: &[String], capacity: &[f64], y_max: f64) -> Result<String> {
    let t_end = series.iter().flatten().map(|p| p.0).fold(1e-9, f64::max);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (900, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, 0.0..y_max)
            .map_err(err)?;
        chart.configure_mesh().x_desc("time (min)").y_desc("picked (units/min); capacity dashed").draw().map_err(err)?;
        for (k, (pts, name)) in series.iter().zip(labels).enumerate() {
            let color = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))
                .map_err(err)?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
            let c = capacity[k];
            chart.draw_series(DashedLineSeries::new([(0.0, c), (t_end, c)], 6, 4, color.stroke_width(1))).map_err(err)?;
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

fn err(e: impl std::fmt::Display) -> Error {
    Error::Failed(format!("figure: {e}"))
}

/// Belt speeds (m/s) over time (min), one line per belt.
fn speeds_svg(title: &str, speeds: &[f64], steps: usize, dt: f64, belts: &[String]) -> Result<String> {
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (900, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let t_end = steps as f64 * dt / 60.0;
        let v_max = speeds.iter().copied().fold(0.0, f64::max) * 1.1 + 1e-9;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..t_end, 0.0..v_max)
            .map_err(err)?;
        chart.configure_mesh().x_desc("time (min)").y_desc("belt speed (m/s)").draw().map_err(err)?;
        for (b, name) in belts.iter().enumerate() {
            let color = COLOURS[b % COLOURS.len()];
            let pts = (0..steps).step_by(5).map(|k| (k as f64 * dt / 60.0, speeds[b * steps + k]));
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(err)?
                .label(name.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        chart.configure_series_labels().background_style(WHITE.mix(0.8)).border_style(BLACK).draw().map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}

/// Profit rate ($/h) in 5-minute windows, one line per controller.
fn profit_svg(title: &str, results: &[RunResult], dt: f64) -> Result<String> {
    let window = ((300.0 / dt).round() as usize).max(1);
    let series: Vec<Vec<(f64, f64)>> = results.iter().map(|r| windowed_rate(&r.values, window, dt, 3600.0)).collect();
    let (lo, hi) = series.iter().flatten().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
    let (lo, hi) = if lo.is_finite() { (lo.min(0.0), hi * 1.1 + 1e-9) } else { (0.0, 1.0) };
    let t_end = series.iter().flatten().map(|p| p.0).fold(1e-9, f64::max);
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (900, 420)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(title, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0.0..t_end, lo..hi)
            .map_err(err)?;
        chart.configure_mesh().x_desc("time (min)").y_desc("profit rate ($/h)").draw().map_err(err)?;
        for (c, (r, pts)) in results.iter().zip(series).enumerate() {
            let color = COLOURS[c % COLOURS.len()];
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(err)?
                .label(r.controller.as_str())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .position(SeriesLabelPosition::LowerRight)
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(s)
}
