//! `lcv estimate`: the Kalman filter over a recorded detection log (the real-camera use case).

use std::fmt::Write as _;

use super::common::{check_output, infeed_csv_input, load_formulation, write_out};
use crate::error::{Error, Result};
use crate::estimation::CameraEstimator;
use crate::formulation::Forecast;
use crate::perception::formats::{coco_times_path, guess_format, read_log_with, Format, LogOptions};
use crate::perception::{Calibration, Frame};
use crate::sim::read_speed_profile;

/// Arguments of `lcv estimate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Formulation file or built-in name; default `paper-3mat`.
    #[arg(long)]
    pub formulation: Option<String>,
    /// Detection log: a `.jsonl` file, a COCO `.json` (results array or dataset document), or
    /// a YOLO label directory.
    #[arg(long)]
    pub detections: String,
    /// Log format; default from the path.
    #[arg(long)]
    pub format: Option<Format>,
    /// COCO frame-time map `image_id,time_s` (or `file_name,time_s` for a dataset
    /// document); default `<log>.times.csv` if it exists, else the images' `time_s`.
    #[arg(long)]
    pub frame_times: Option<String>,
    /// COCO without a frame-time map: time each image `image_id * dt`.
    #[arg(long, conflicts_with = "frame_times")]
    pub image_id_times: bool,
    /// Belt speed CSV `time_s,speed_m_s` (held between rows); default the speeds in the
    /// log's frames, else `--speed`.
    #[arg(long)]
    pub speeds: Option<String>,
    /// Constant belt speed (m/s) when neither `--speeds` nor the log gives one; default the
    /// formulation's initial speed.
    #[arg(long)]
    pub speed: Option<f64>,
    /// Output CSV: per step the estimate and its standard deviation per volume, and the
    /// infeed estimate.
    #[arg(long)]
    pub out: String,
    /// Also write the run's report (frames, steps, rejection counts and messages) as JSON.
    #[arg(long)]
    pub report: Option<String>,
}

/// The step a frame belongs to: frame at time `t` shows the belt after the step ending at
/// `t`, so step `ceil(t / dt) - 1`.
fn step_of(t: f64, dt: f64) -> usize {
    ((t / dt - 1e-9).ceil() as i64 - 1).max(0) as usize
}

/// Runs the filter over the log and writes the estimate.
pub fn run(a: Args) -> Result<()> {
    let times_default = coco_times_path(&a.detections);
    let inputs = [
        ("--formulation", a.formulation.as_deref()),
        ("--detections", Some(a.detections.as_str())),
        ("--frame-times", a.frame_times.as_deref().or(Some(times_default.as_str()))),
        ("--speeds", a.speeds.as_deref()),
    ];
    check_output("--out", &a.out, &inputs)?;
    if let Some(report) = &a.report {
        check_output("--report", report, &inputs)?;
        if report != "-" && (report == &a.out || crate::io::same_file(report.as_ref(), a.out.as_ref())) {
            return Err(Error::invalid("--report", format!("{report} is also --out")));
        }
    }
    let f = load_formulation(&a.formulation)?;
    let csv = infeed_csv_input(&f);
    let recorded = [("the formulation's infeed.csv", csv.as_deref())];
    check_output("--out", &a.out, &recorded)?;
    if let Some(report) = &a.report {
        check_output("--report", report, &recorded)?;
    }
    let model = f.model();
    let dt = f.belt.step_s;
    let format = match a.format {
        Some(x) => x,
        None => guess_format(&a.detections)
            .ok_or_else(|| Error::invalid("--format", format!("cannot tell the format of `{}`; give jsonl, coco or yolo", a.detections)))?,
    };
    if format != Format::Coco {
        for (given, flag) in [(a.frame_times.is_some(), "--frame-times"), (a.image_id_times, "--image-id-times")] {
            if given {
                return Err(Error::invalid(flag, format!("applies to COCO logs only; `{}` is read as {format:?}", a.detections)));
            }
        }
    }
    let times = a.frame_times.clone().or_else(|| {
        let p = coco_times_path(&a.detections);
        (format == Format::Coco && !a.image_id_times && std::path::Path::new(&p).exists()).then_some(p)
    });
    let calib = Calibration::from_formulation(&f);
    let classes = f.camera_classes();
    let opts = LogOptions { frame_times: times.as_deref(), image_id_times: a.image_id_times, classes: &classes, calib: &calib, dt };
    let (frames, rej) = read_log_with(&a.detections, format, &opts)?;
    let steps = frames.last().map_or(0, |fr| step_of(fr.time_s, dt) + 1);
    if steps == 0 {
        return Err(Error::invalid("--detections", format!("`{}` holds no usable frame ({})", a.detections, rej.summary())));
    }
    if steps > crate::formulation::MAX_STEPS {
        return Err(Error::invalid("--detections", format!("the last frame is at step {steps}, beyond the limit")));
    }
    let (lo, hi) = (f.belt.speed_min_m_s, f.belt.speed_max_m_s);
    let constant = a.speed.unwrap_or_else(|| f.initial_speed_m_s());
    if !(constant.is_finite() && constant >= lo && constant <= hi) {
        return Err(Error::invalid("--speed", format!("{constant} m/s is outside the belt's [{lo}, {hi}]")));
    }
    let profile = match &a.speeds {
        Some(p) => Some(read_speed_profile(&crate::io::read_text(p)?, p, &model, steps)?),
        None => None,
    };
    let mut est = CameraEstimator::new(&f, f.seed)?;
    est.add_rejections(&rej);
    let mean = f.mean_infeed(steps)?;
    let names = &model.materials;
    let m = model.n_volumes();
    let mut header: Vec<String> = ["step", "time_s", "speed_m_s", "frames"].map(String::from).to_vec();
    for prefix in ["x", "sd"] {
        for name in names {
            header.extend((0..m).map(|j| format!("{prefix}_{name}_{j}")));
        }
    }
    header.extend(names.iter().map(|name| format!("infeed_{name}")));
    let mut s = crate::csvio::record(&header);
    let mut next = 0;
    let mut speed_m_s = constant;
    for k in 0..steps {
        let start = next;
        while next < frames.len() && step_of(frames[next].time_s, dt) == k {
            next += 1;
        }
        let these: &[Frame] = &frames[start..next];
        if let Some(p) = &profile {
            speed_m_s = model.speed_from_r(p[k]);
        } else if let Some(v) = these.iter().find_map(|fr| fr.speed_m_s) {
            if !(v.is_finite() && v >= lo - 1e-9 && v <= hi + 1e-9) {
                return Err(Error::invalid(
                    format!("{}: frame {} speed_m_s", a.detections, these[0].frame),
                    format!("{v} m/s is outside [{lo}, {hi}]"),
                ));
            }
            speed_m_s = v;
        }
        let phi: Vec<f64> = match f.mpc.forecast {
            Forecast::Persistence | Forecast::Blend => est.last_infeed().to_vec(),
            Forecast::Zero => vec![0.0; names.len()],
            Forecast::Mean | Forecast::Oracle => mean.clone(),
        };
        est.step_frames(model.r_from_speed(speed_m_s), &phi, these);
        let _ = write!(s, "{k},{},{speed_m_s},{}", (k + 1) as f64 * dt, these.len());
        for v in est.estimate() {
            let _ = write!(s, ",{v}");
        }
        for v in est.variance() {
            let _ = write!(s, ",{}", v.max(0.0).sqrt());
        }
        for v in est.last_infeed() {
            let _ = write!(s, ",{v}");
        }
        s.push('\n');
    }
    write_out(&a.out, &s)?;
    let r = est.rejections();
    if let Some(path) = &a.report {
        let rep = serde_json::json!({"detections": a.detections, "frames": frames.len(), "steps": steps, "rejections": r});
        crate::io::write_atomic(path, (serde_json::to_string_pretty(&rep).expect("serialisable") + "\n").as_bytes())?;
    }
    eprintln!("{}: {} frames over {steps} steps; {}", a.detections, frames.len(), r.summary());
    for msg in &r.messages {
        eprintln!("  {msg}");
    }
    Ok(())
}
