//! Fuzz tests of every parser: mutants of valid documents (formulation TOML, instance
//! JSON, suite TOML, detection logs as JSON Lines, COCO results, COCO dataset documents
//! and YOLO labels, COCO frame-time maps, controls CSV, recorded-infeed CSV, `lcv serve`
//! message sessions) must be either
//! rejected with a clear error (exit status 2; for the detection readers, which skip a bad
//! record rather than fail, a counted rejection with a message) or accepted as something
//! usable: a
//! formulation whose MPC problem scores finite, detections that give a finite,
//! non-negative measurement, finite controls and infeed. No mutant may panic, abort or
//! make the process's memory grow past a bound.
//!
//! `LCV_FUZZ_CASES` sets the mutants per parser (default 2000, what CI runs);
//! `benchmarks/fuzz.sh` runs 100 000 per parser and publishes the counts (written to the
//! file named by `LCV_FUZZ_OUT`).

mod fuzz;

use std::sync::Mutex;

use fuzz::{clear, run, Outcome};
use lcv::formulation::{builtin, builtin_names, Forecast, Formulation};
use lcv::harness::Suite;
use lcv::instance::Instance;
use lcv::perception::formats::{self, CocoRead, CocoTimes};
use lcv::perception::{Calibration, MeasurementSpace, Rejections};

/// Counts of every parser run in this process, for the published table.
static COUNTS: Mutex<Vec<(String, Outcome)>> = Mutex::new(Vec::new());

/// Peak resident memory allowed for the test process (kB): 2 GiB, far above what the
/// parsers need and far below a failed 4 GB allocation.
const MAX_RSS_KB: u64 = 2 << 20;

fn cases() -> usize {
    std::env::var("LCV_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(2000)
}

fn manifest(rel: &str) -> String {
    format!("{}/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn read(rel: &str) -> String {
    std::fs::read_to_string(manifest(rel)).unwrap()
}

/// Records `out` and writes every count so far to `LCV_FUZZ_OUT` (tests run in any order
/// and in parallel, so each test rewrites the whole file).
fn record(label: &str, out: Outcome) {
    assert_eq!(out.cases, cases(), "{label}");
    assert_eq!(out.accepted + out.rejected, out.cases, "{label}");
    let rss = fuzz::peak_rss_kb();
    if let Some(kb) = rss {
        assert!(kb < MAX_RSS_KB, "{label}: peak resident memory {kb} kB");
    }
    let mut all = COUNTS.lock().unwrap_or_else(|e| e.into_inner());
    all.push((label.to_string(), out));
    if let Ok(path) = std::env::var("LCV_FUZZ_OUT") {
        all.sort_by(|a, b| a.0.cmp(&b.0));
        let mut rows: Vec<serde_json::Value> = all
            .iter()
            .map(|(l, o)| serde_json::json!({"parser": l, "cases": o.cases, "accepted": o.accepted, "rejected": o.rejected}))
            .collect();
        // Parsers of an earlier run at the same case count (a run of one test) are kept.
        let earlier: Option<serde_json::Value> = std::fs::read_to_string(&path).ok().and_then(|t| serde_json::from_str(&t).ok());
        if let Some(e) = earlier.filter(|e| e["cases_per_parser"].as_u64() == Some(cases() as u64)) {
            for r in e["parsers"].as_array().into_iter().flatten() {
                if !rows.iter().any(|x| x["parser"] == r["parser"]) {
                    rows.push(r.clone());
                }
            }
            rows.sort_by(|a, b| a["parser"].as_str().cmp(&b["parser"].as_str()));
        }
        let doc = serde_json::json!({"seed": 20261218, "cases_per_parser": cases(), "peak_rss_kb": rss, "parsers": rows});
        let tmp = format!("{path}.tmp");
        std::fs::write(&tmp, serde_json::to_string_pretty(&doc).unwrap() + "\n").unwrap();
        std::fs::rename(&tmp, &path).unwrap();
    }
}

/// A formulation that parsed must pose an MPC problem that scores finite, or refuse to
/// pose one with a clear error.
fn usable_formulation(f: &Formulation) -> Result<bool, String> {
    if let Some(t) = f.mpc.max_time_ms {
        if std::time::Duration::from_secs_f64(t / 1e3).is_zero() {
            return Err(format!("accepted an MPC budget of {t} ms, no time at all"));
        }
    }
    let speed = f.initial_speed_m_s();
    let inst = match lcv::instance::snapshot(f, 2, speed, 1, Forecast::Mean) {
        Ok(i) => i,
        Err(e) => return clear(&e).map(|_| true),
    };
    let hold = vec![0.0; inst.horizon];
    let j = inst.score(&hold, &mut lcv::model::Workspace::new(&inst.model));
    if !j.is_finite() {
        return Err(format!("accepted, but the hold plan scores {j}"));
    }
    Ok(true)
}

#[test]
fn formulation_toml() {
    let seeds: Vec<String> = builtin_names().iter().map(|n| builtin(n).unwrap().to_string()).collect();
    let out = run("formulation TOML", &seeds, cases(), |text| match Formulation::from_toml_str(text, "fuzz.toml") {
        Ok(f) => usable_formulation(&f),
        Err(e) => clear(&e),
    });
    record("formulation TOML", out);
}

#[test]
fn instance_json() {
    let mut seeds = vec![read("tests/data/hand-3step.json")];
    for name in ["paper-2mat", "paper-3mat", "lab-2mat"] {
        let f = Formulation::load(name).unwrap();
        let inst = lcv::instance::snapshot(&f, 30, f.initial_speed_m_s(), 3, Forecast::Mean).unwrap();
        seeds.push(serde_json::to_string_pretty(&inst).unwrap());
    }
    let out = run("instance JSON", &seeds, cases(), |text| match Instance::from_json_str(text, "fuzz.json") {
        Ok(inst) => {
            let hold = vec![0.0; inst.horizon];
            let j = inst.score(&hold, &mut lcv::model::Workspace::new(&inst.model));
            if j.is_finite() {
                Ok(true)
            } else {
                Err(format!("accepted, but the hold plan scores {j}"))
            }
        }
        Err(e) => clear(&e),
    });
    record("instance JSON", out);
}

#[test]
fn suite_toml() {
    let dir = manifest("benchmarks");
    let mut seeds = Vec::new();
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "toml") {
            seeds.push(std::fs::read_to_string(&p).unwrap());
        }
    }
    seeds.sort();
    let origin = format!("{dir}/fuzz.toml");
    let out = run("suite TOML", &seeds, cases(), |text| match Suite::from_toml_str(text, &origin) {
        Ok(s) => {
            let b = s.budget();
            if b.max_time > std::time::Duration::ZERO && b.max_iterations > 0 {
                Ok(true)
            } else {
                Err(format!("accepted, with a budget of {b:?}"))
            }
        }
        Err(e) => clear(&e),
    });
    record("suite TOML", out);
}

/// The camera set-up the detection fixtures were made with (`paper-3mat`).
struct Camera {
    f: Formulation,
    calib: Calibration,
    space: MeasurementSpace,
}

impl Camera {
    fn new() -> Self {
        let f = Formulation::load("paper-3mat").unwrap();
        Camera { calib: Calibration::from_formulation(&f), space: MeasurementSpace::from_formulation(&f), f }
    }

    /// Frames read from a log must be in time order at finite times, and what they add to
    /// the measurement must be finite and non-negative.
    /// `baseline`: the rejections of the unmutated seed (the dataset document holds one box
    /// of a class no material has).
    fn usable(&self, frames: Vec<lcv::perception::Frame>, rej: &mut Rejections, baseline: usize) -> Result<bool, String> {
        let frames = formats::order_frames(frames, rej);
        let mut z = vec![0.0; self.space.len()];
        let mut last = -1.0;
        for fr in &frames {
            if !(fr.time_s.is_finite() && fr.time_s > last) {
                return Err(format!("frame {} at {} s after {} s", fr.frame, fr.time_s, last));
            }
            last = fr.time_s;
            self.space.accumulate(fr, &mut z, rej);
        }
        if let Some(v) = z.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
            return Err(format!("a measurement entry of {v}"));
        }
        // Readers skip what they cannot use rather than fail: a mutant with anything
        // skipped counts as rejected (in part), and each skip must have said why.
        if rej.total() > baseline {
            return if rej.messages.is_empty() { Err(format!("{} records skipped without a message", rej.total())) } else { Ok(false) };
        }
        Ok(true)
    }
}

#[test]
fn detections_jsonl() {
    let cam = Camera::new();
    let seeds = vec![read("tests/fixtures/paper3-items.jsonl"), read("tests/fixtures/paper3-items-belt.jsonl")];
    let out = run("detections JSON Lines", &seeds, cases(), |text| {
        let mut rej = Rejections::default();
        let frames = formats::read_jsonl(text, "fuzz.jsonl", &mut rej);
        cam.usable(frames, &mut rej, 0)
    });
    record("detections JSON Lines", out);
}

#[test]
fn detections_coco_results_and_times() {
    let cam = Camera::new();
    let (json, times) = (read("tests/fixtures/paper3-items.coco.json"), read("tests/fixtures/paper3-items.coco.times.csv"));
    // Even cases mutate the results, odd ones the frame-time map.
    let seeds = vec![format!("J{json}"), format!("T{times}")];
    let out = run("detections COCO results + frame-time map", &seeds, cases(), |text| {
        let (j, t) = match text.strip_prefix('J') {
            Some(j) => (j, times.as_str()),
            None => (json.as_str(), text.strip_prefix('T').unwrap_or(text)),
        };
        let mut rej = Rejections::default();
        let how = CocoRead { times: CocoTimes::Map(t, "fuzz.times.csv"), classes: &[], image_px: None };
        match formats::read_coco(j, "fuzz.coco.json", &how, &mut rej) {
            Ok(frames) => cam.usable(frames, &mut rej, 0),
            Err(e) => clear(&e),
        }
    });
    record("detections COCO results + frame-time map", out);
}

#[test]
fn detections_coco_dataset_document() {
    let cam = Camera::new();
    let classes = cam.f.camera_classes();
    let times = read("tests/fixtures/coco-export/export.times.csv");
    let seeds = vec![read("tests/fixtures/coco-export/export.json")];
    let px = Some((cam.calib.width_px, cam.calib.height_px));
    let out = run("detections COCO dataset document", &seeds, cases(), |text| {
        let mut rej = Rejections::default();
        let how = CocoRead { times: CocoTimes::Map(&times, "export.times.csv"), classes: &classes, image_px: px };
        match formats::read_coco(text, "export.json", &how, &mut rej) {
            Ok(frames) => cam.usable(frames, &mut rej, 1),
            Err(e) => clear(&e),
        }
    });
    record("detections COCO dataset document", out);
}

#[test]
fn detections_yolo_labels() {
    let cam = Camera::new();
    let dir = manifest("tests/fixtures/paper3-items-yolo");
    let mut seeds = Vec::new();
    for e in std::fs::read_dir(&dir).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_some_and(|x| x == "txt") {
            seeds.push(std::fs::read_to_string(&p).unwrap());
        }
    }
    seeds.sort();
    let out = run("detections YOLO labels", &seeds, cases(), |text| {
        let mut rej = Rejections::default();
        let frame = formats::parse_yolo(text, "frame_000001.txt", 1, 1.0, &cam.calib, &mut rej);
        cam.usable(vec![frame], &mut rej, 0)
    });
    record("detections YOLO labels", out);
}

#[test]
fn controls_csv() {
    let seeds = vec!["u\n0.01\n-0.02\n0\n0.05\n".to_string(), "\u{feff}\"u\",\"note\"\r\n0.01,\"a, b\"\r\n# comment\r\n-0.01,x\r\n".into()];
    let out = run("controls CSV", &seeds, cases(), |text| match lcv::csvio::read_column(text, "fuzz.csv", "u", "with a `u` column") {
        Ok(u) => match u.iter().find(|v| !v.is_finite()) {
            Some(v) => Err(format!("accepted a control of {v}")),
            None => Ok(true),
        },
        Err(e) => clear(&e),
    });
    record("controls CSV", out);
}

#[test]
fn infeed_csv() {
    let f = Formulation::load("paper-3mat").unwrap();
    let materials = f.model().materials.clone();
    let header = format!("time_s,{}", materials.join(","));
    let seeds = vec![
        format!("{header}\n0,100,50,20\n60,300,50,20\n120,0,0,0\n"),
        format!(
            "\u{feff}\"time_s\",{}\r\n0,1.5,2.5,3.5\r\n# pause\r\n30,0,0,1e3\r\n",
            materials.iter().rev().cloned().collect::<Vec<_>>().join(",")
        ),
    ];
    let out = run("recorded-infeed CSV", &seeds, cases(), |text| {
        match lcv::infeed::read_csv_str(text, "fuzz.csv", &materials, 1.0 / 3600.0, 200, 1.0) {
            Ok(s) => match s.values.iter().find(|v| !(v.is_finite() && **v >= 0.0 && **v <= lcv::formulation::MAX_QUANTITY)) {
                Some(v) => Err(format!("accepted an infeed of {v} per step")),
                None => Ok(true),
            },
            Err(e) => clear(&e),
        }
    });
    record("recorded-infeed CSV", out);
}

/// A session of `lcv serve` messages (one mutant: a whole session, line by line, into a
/// fresh server session): every line gets a reply; an error names what was wrong, and a
/// command is a finite speed inside the formulation's bounds.
#[test]
fn serve_messages() {
    use lcv::control::protocol::{Reply, Session};
    let frames: Vec<String> = read("tests/fixtures/paper3-items.jsonl").lines().take(3).map(String::from).collect();
    let mut doc = String::from(
        "{\"type\":\"init\",\"protocol\":1,\"formulation\":\"paper-3mat\",\"solver\":\"constant\",\"deadline_ms\":200}\n{\"type\":\"speed\",\"speed_m_s\":0.3}\n",
    );
    for (k, fr) in frames.iter().enumerate() {
        doc.push_str(&format!("{{\"type\":\"frame\",\"time_s\":{}.0,\"frame\":{fr}}}\n", k + 1));
    }
    doc.push_str("{\"type\":\"frame\",\"time_s\":4.0,\"measurement\":[0.0,1.0]}\n{\"type\":\"shutdown\"}\n");
    let seeds = vec![doc];
    let out = run("serve messages", &seeds, cases(), |text| {
        let mut session = Session::new();
        let mut bounds: Option<(f64, f64)> = None;
        let mut all_ok = true;
        for line in text.lines() {
            match session.handle(line) {
                Reply::Error { error } => {
                    all_ok = false;
                    if error.trim().len() < 8 {
                        return Err(format!("an error reply that says nothing: `{error}`"));
                    }
                }
                Reply::Ready { formulation, .. } => {
                    let f = Formulation::load(&formulation).map_err(|e| e.to_string())?;
                    bounds = Some((f.belt.speed_min_m_s, f.belt.speed_max_m_s));
                }
                Reply::Command { speed_m_s, .. } => {
                    let (lo, hi) = bounds.ok_or("a command before any ready reply")?;
                    if !(speed_m_s.is_finite() && speed_m_s >= lo - 1e-9 && speed_m_s <= hi + 1e-9) {
                        return Err(format!("a command of {speed_m_s} m/s outside [{lo}, {hi}]"));
                    }
                }
                _ => {}
            }
            if session.is_done() {
                break;
            }
        }
        Ok(all_ok)
    });
    record("serve messages", out);
}
