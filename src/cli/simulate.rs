//! `lcv simulate`: the plant open loop at a constant speed or a replayed profile.

use super::common::{load_formulation, steps_for_hours, to_json, write_out};
use crate::error::{Error, Result};
use crate::formulation::PlantKind;
use crate::sim::{read_speed_profile, simulate, trace_csv, SimResult, SpeedPlan};

/// Arguments of `lcv simulate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Formulation file or built-in name; default `paper-3mat`.
    #[arg(long)]
    pub formulation: Option<String>,
    /// Constant belt speed (m/s); default the formulation's initial speed.
    #[arg(long, conflicts_with = "speed_profile")]
    pub speed: Option<f64>,
    /// Speed profile CSV `time_s,speed_m_s` (held between rows).
    #[arg(long)]
    pub speed_profile: Option<String>,
    /// Simulated time (h).
    #[arg(long, default_value_t = 1.0)]
    pub hours: f64,
    /// Seed; default the formulation's.
    #[arg(long)]
    pub seed: Option<u64>,
    /// Plant (`lcv` or `items`); default the formulation's.
    #[arg(long, value_parser = parse_plant)]
    pub plant: Option<PlantKind>,
    /// Per-step trace, `.csv` or `.json` by extension (`-`: CSV on stdout).
    #[arg(long)]
    pub trace: Option<String>,
    /// Include the full state after each step in the trace.
    #[arg(long, requires = "trace")]
    pub with_state: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Run the camera and the Kalman filter beside the plant and report the estimation
    /// error against the truth (RMSE per volume, station-load and total-quantity error).
    #[arg(long, conflicts_with_all = ["trace", "with_state"])]
    pub estimate: bool,
    /// With `--estimate`: print the RMSE of every volume.
    #[arg(long, requires = "estimate")]
    pub per_volume: bool,
    /// With `--estimate`: write the camera's detections to this log (a file, or a
    /// directory for YOLO).
    #[arg(long, requires = "estimate")]
    pub detections_out: Option<String>,
    /// Format of `--detections-out`: `jsonl` (default), `coco` or `yolo`.
    #[arg(long, default_value = "jsonl")]
    pub log_format: crate::perception::formats::Format,
    /// With `--detections-out` in JSON Lines: boxes in belt metres instead of pixels.
    #[arg(long)]
    pub belt_coords: bool,
}

/// Parses a plant name.
pub fn parse_plant(s: &str) -> std::result::Result<PlantKind, String> {
    match s {
        "lcv" => Ok(PlantKind::Lcv),
        "items" => Ok(PlantKind::Items),
        _ => Err(format!("`{s}`: expected `lcv` or `items`")),
    }
}

/// Runs the simulation and prints the summary.
pub fn run(a: Args) -> Result<()> {
    if a.belt_coords && (a.detections_out.is_none() || a.log_format != crate::perception::formats::Format::Jsonl) {
        return Err(Error::invalid(
            "--belt-coords",
            format!("applies to a `--detections-out` log in JSON Lines only (here {:?}; COCO and YOLO are in pixels)", a.log_format),
        ));
    }
    if let Some(path) = &a.trace {
        let ext = std::path::Path::new(path).extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
        if path != "-" && !matches!(ext.as_deref(), Some("csv" | "json")) {
            return Err(Error::invalid(
                "--trace",
                format!("`{path}`: the trace is written as .csv or .json (by extension), or `-` for CSV on stdout"),
            ));
        }
    }
    let f = load_formulation(&a.formulation)?;
    // No output may overwrite an input (the formulation, its recorded infeed, the profile).
    let infeed_csv = super::common::infeed_csv_input(&f);
    let inputs = [
        ("--formulation", a.formulation.as_deref()),
        ("--speed-profile", a.speed_profile.as_deref()),
        ("the formulation's infeed.csv", infeed_csv.as_deref()),
    ];
    if let Some(p) = &a.trace {
        super::common::check_output("--trace", p, &inputs)?;
    }
    if let Some(p) = &a.detections_out {
        if a.trace.as_deref().is_some_and(|t| t == p || crate::io::same_file(t.as_ref(), p.as_ref())) {
            return Err(Error::invalid("--detections-out", format!("{p} is also --trace; one would replace the other")));
        }
        let given: Vec<(&str, &str)> = inputs.iter().filter_map(|(f, p)| p.map(|p| (*f, p))).collect();
        crate::io::check_not_input("--detections-out", p, &given)?;
    }
    let steps = steps_for_hours(&f, a.hours)?;
    let seed = a.seed.unwrap_or(f.seed);
    let model = f.model();
    let speeds = match (&a.speed, &a.speed_profile) {
        (_, Some(p)) => SpeedPlan::Profile(read_speed_profile(&crate::io::read_text(p)?, p, &model, steps)?),
        (Some(v), None) => {
            let (lo, hi) = (f.belt.speed_min_m_s, f.belt.speed_max_m_s);
            if !(v.is_finite() && *v >= lo && *v <= hi) {
                return Err(Error::invalid("--speed", format!("{v} m/s is outside the belt's [{lo}, {hi}]")));
            }
            SpeedPlan::Constant(model.r_from_speed(*v))
        }
        (None, None) => SpeedPlan::Constant(model.r_from_speed(f.initial_speed_m_s())),
    };
    let infeed = f.infeed_series(steps, seed)?;
    let mut plant = crate::plant::build(&f, a.plant.unwrap_or(f.plant), seed)?;
    if a.estimate {
        return run_estimate(&a, &f, plant.as_mut(), &infeed, &speeds, seed);
    }
    let res = simulate(plant.as_mut(), &infeed, &speeds, a.trace.is_some(), a.with_state);
    check_finite(&res)?;
    if let Some(path) = &a.trace {
        let json = path.to_ascii_lowercase().ends_with(".json");
        let text = if json { to_json(&res.trace) } else { trace_csv(&model, &res.trace) };
        write_out(path, &text)?;
    }
    if a.json {
        print!("{}", to_json(&res.summary));
    } else {
        print_summary(&f.name, &res);
    }
    Ok(())
}

/// Refuses to write a result with a number that is not finite (a bound that validation
/// missed would show here rather than in a file).
fn check_finite(res: &SimResult) -> Result<()> {
    let s = &res.summary;
    let scalars = [("value", s.value), ("value_per_hour", s.value_per_hour), ("average_speed_m_s", s.average_speed_m_s)];
    let lists = [("infeed", &s.infeed), ("picked", &s.picked), ("missed", &s.missed)];
    let bad =
        scalars.into_iter().find(|(_, v)| !v.is_finite()).map(|(n, v)| format!("{n} = {v}")).or_else(|| {
            lists.into_iter().find(|(_, v)| v.iter().any(|x| !x.is_finite())).map(|(n, _)| format!("{n} has a non-finite entry"))
        });
    match bad {
        Some(what) => Err(Error::Failed(format!("the simulation gave a result that is not finite ({what}); nothing written"))),
        None => Ok(()),
    }
}

fn run_estimate(
    a: &Args,
    f: &crate::formulation::Formulation,
    plant: &mut dyn crate::plant::Plant,
    infeed: &crate::infeed::InfeedSeries,
    speeds: &SpeedPlan,
    seed: u64,
) -> Result<()> {
    use crate::perception::formats::write_log;
    let mut est = crate::estimation::CameraEstimator::new(f, seed)?;
    if a.detections_out.is_some() {
        est.record = true;
        est.coords = if a.belt_coords { crate::perception::Coords::Belt } else { crate::perception::Coords::Pixel };
    }
    let mean = f.mean_infeed(infeed.steps())?;
    let rep = crate::estimation::evaluate(plant, &mut est, infeed, speeds, f.mpc.forecast, &mean);
    if let Some(path) = &a.detections_out {
        write_log(path, a.log_format, &est.frames, &est.space().calib)?;
    }
    if a.json {
        print!("{}", to_json(&rep));
        return Ok(());
    }
    let (first, lambda) = f.camera_window();
    let model = plant.model();
    println!(
        "{}: {} steps, plant {:?}, camera on volumes {first}..{} ({:.2}..{:.2} m), value {:.2} $",
        f.name,
        rep.steps,
        a.plant.unwrap_or(f.plant),
        first + lambda,
        first as f64 * model.dx_m,
        (first + lambda) as f64 * model.dx_m,
        rep.value
    );
    println!(
        "{:<16} {:>12} {:>12} {:>12} {:>12} {:>12} {:>12}",
        "material", "rmse/volume", "mean/volume", "mean sd", "total rmse", "total bias", "mean total"
    );
    for (i, name) in rep.materials.iter().enumerate() {
        println!(
            "{:<16} {:>12.4} {:>12.4} {:>12.4} {:>12.3} {:>12.3} {:>12.3}",
            name,
            rep.rmse[i],
            rep.mean_per_volume[i],
            rep.mean_variance[i].sqrt(),
            rep.total_rmse[i],
            rep.total_bias[i],
            rep.total_mean[i]
        );
    }
    println!("{:<16} {:>12} {:>12}", "station", "load rmse", "mean load");
    for (q, name) in rep.stations.iter().enumerate() {
        println!("{:<16} {:>12.4} {:>12.4}", name, rep.station_load_rmse[q], rep.station_load_mean[q]);
    }
    if a.per_volume {
        for (i, name) in rep.materials.iter().enumerate() {
            let row: Vec<String> = rep.rmse_per_volume[i].iter().map(|v| format!("{v:.3}")).collect();
            println!("rmse per volume {name}: {}", row.join(" "));
        }
    }
    println!("detections: {}", rep.rejections.summary());
    Ok(())
}

fn print_summary(name: &str, res: &SimResult) {
    let s = &res.summary;
    println!("{name}: {} steps ({:.2} h), average speed {:.3} m/s", s.steps, s.hours, s.average_speed_m_s);
    println!("value {:.2} $  ({:.2} $/h)", s.value, s.value_per_hour);
    println!("{:<16} {:>12} {:>12} {:>12}", "material", "infeed", "picked", "missed");
    for (i, m) in s.materials.iter().enumerate() {
        println!("{:<16} {:>12.1} {:>12.1} {:>12.1}", m, s.infeed[i], s.picked[i], s.missed[i]);
    }
    println!("largest mass-balance residual {:.2e}", s.max_mass_balance_residual);
}
