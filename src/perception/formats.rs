//! Detection logs in the formats detectors produce, read and written:
//!
//! - **JSON Lines** (`jsonl`): one frame per line,
//!   `{"frame": 3, "time_s": 3.0, "coords": "pixel", "detections": [{"class": 0, "score": 0.91, "bbox": [x, y, w, h]}]}`,
//!   boxes in pixels or belt metres (`"coords": "belt"`), optional `speed_m_s`;
//! - **COCO detection results** (`coco`): a JSON array of
//!   `{"image_id", "category_id", "bbox": [x, y, w, h], "score"}` in pixels, with a
//!   frame-time map CSV `image_id,time_s` (default time `image_id * dt`);
//! - **YOLO labels** (`yolo`): a directory with one `<name>_<frame>.txt` per frame, lines
//!   `class cx cy w h [score]` normalised by the image size, and an optional `times.csv`
//!   (`file,time_s`; default time `frame * dt`).
//!
//! Readers never fail on bad content: a malformed line or record, a truncated file, a NaN
//! (written `NaN`, `Infinity` or `null`) is counted in [`Rejections`] with a message naming
//! the file, line or frame, and the rest is read. Frames out of time order are dropped by
//! [`order_frames`].

use std::fmt::Write as _;
use std::path::Path;

use serde::Deserialize;

use super::{Calibration, Coords, Detection, Frame, Reject, Rejections};
use crate::error::{Error, Result};

/// A detection log format.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Format {
    /// JSON Lines, one frame a line.
    Jsonl,
    /// COCO detection results plus a frame-time map.
    Coco,
    /// YOLO label files per frame.
    Yolo,
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "jsonl" => Ok(Format::Jsonl),
            "coco" => Ok(Format::Coco),
            "yolo" => Ok(Format::Yolo),
            _ => Err(format!("`{s}`: expected jsonl, coco or yolo")),
        }
    }
}

/// Bare `NaN` / `Infinity` tokens (Python's `json` writes them) become `null`.
fn nan_to_null(s: &str) -> String {
    s.replace("-Infinity", "null").replace("Infinity", "null").replace("NaN", "null")
}

fn bbox_of(v: &[Option<f64>]) -> [f64; 4] {
    if v.len() != 4 {
        return [f64::NAN; 4];
    }
    [0, 1, 2, 3].map(|k| v[k].unwrap_or(f64::NAN))
}

#[derive(Deserialize)]
struct RawDet {
    class: u32,
    #[serde(default)]
    score: Option<f64>,
    bbox: Vec<Option<f64>>,
}

#[derive(Deserialize)]
struct RawFrame {
    #[serde(default)]
    frame: Option<u64>,
    time_s: f64,
    #[serde(default)]
    coords: Coords,
    #[serde(default)]
    speed_m_s: Option<f64>,
    #[serde(default)]
    detections: Vec<RawDet>,
}

/// Writes frames as JSON Lines.
pub fn write_jsonl(frames: &[Frame]) -> String {
    let mut s = String::new();
    for f in frames {
        s.push_str(&serde_json::to_string(f).expect("serialisable"));
        s.push('\n');
    }
    s
}

/// Reads JSON Lines; bad lines are counted as malformed.
pub fn read_jsonl(text: &str, origin: &str, rej: &mut Rejections) -> Vec<Frame> {
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<RawFrame>(&nan_to_null(line)) {
            Ok(r) => out.push(Frame {
                frame: r.frame.unwrap_or(out.len() as u64),
                time_s: r.time_s,
                coords: r.coords,
                speed_m_s: r.speed_m_s,
                detections: r
                    .detections
                    .iter()
                    .map(|d| Detection { class: d.class, score: d.score.unwrap_or(f64::NAN), bbox: bbox_of(&d.bbox) })
                    .collect(),
            }),
            Err(e) => rej.reject(Reject::Malformed, || format!("{origin}: line {}: {e}", ln + 1)),
        }
    }
    out
}

#[derive(Deserialize)]
struct RawCoco {
    image_id: u64,
    category_id: u32,
    bbox: Vec<Option<f64>>,
    #[serde(default)]
    score: Option<f64>,
}

/// Writes pixel frames as COCO detection results and the frame-time map CSV.
pub fn write_coco(frames: &[Frame]) -> (String, String) {
    let mut dets = Vec::new();
    let mut times = String::from("image_id,time_s\n");
    for f in frames {
        let _ = writeln!(times, "{},{}", f.frame, f.time_s);
        for d in &f.detections {
            dets.push(serde_json::json!({"image_id": f.frame, "category_id": d.class, "bbox": d.bbox, "score": d.score}));
        }
    }
    (serde_json::to_string(&dets).expect("serialisable") + "\n", times)
}

/// Reads COCO results (record by record, so a truncated file keeps its complete records)
/// with an optional frame-time map; `dt` gives default times `image_id * dt`.
pub fn read_coco(text: &str, origin: &str, times: Option<(&str, &str)>, dt: f64, rej: &mut Rejections) -> Result<Vec<Frame>> {
    let mut frames: Vec<Frame> = Vec::new();
    let mut index: std::collections::HashMap<u64, usize> = std::collections::HashMap::new();
    if let Some((t, torigin)) = times {
        for (ln, line) in t.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            match (cells.first().and_then(|c| c.parse::<u64>().ok()), cells.get(1).and_then(|c| c.parse::<f64>().ok())) {
                (Some(id), Some(ts)) if ts.is_finite() => {
                    index.insert(id, frames.len());
                    frames.push(Frame { frame: id, time_s: ts, coords: Coords::Pixel, speed_m_s: None, detections: Vec::new() })
                }
                _ => rej.reject(Reject::Malformed, || format!("{torigin}: line {}: expected `image_id,time_s`", ln + 1)),
            }
        }
    }
    let text = nan_to_null(text);
    let body = text.trim_start();
    let Some(rest) = body.strip_prefix('[') else {
        return Err(Error::parse(origin, "a COCO results file is a JSON array `[ {...}, ... ]`"));
    };
    let mut pos = 0usize;
    let mut k = 0usize;
    loop {
        let tail = &rest[pos..];
        let skip = tail.len() - tail.trim_start_matches(|c: char| c.is_whitespace() || c == ',').len();
        pos += skip;
        let tail = &rest[pos..];
        if tail.starts_with(']') {
            break;
        }
        if tail.is_empty() {
            rej.reject(Reject::Malformed, || format!("{origin}: truncated after record {k} (no closing `]`)"));
            break;
        }
        let mut it = serde_json::Deserializer::from_str(tail).into_iter::<serde_json::Value>();
        match it.next() {
            Some(Ok(v)) => {
                pos += it.byte_offset();
                match serde_json::from_value::<RawCoco>(v) {
                    Ok(r) => {
                        let det = Detection { class: r.category_id, score: r.score.unwrap_or(f64::NAN), bbox: bbox_of(&r.bbox) };
                        match index.get(&r.image_id) {
                            Some(&at) => frames[at].detections.push(det),
                            None => {
                                index.insert(r.image_id, frames.len());
                                frames.push(Frame {
                                    frame: r.image_id,
                                    time_s: r.image_id as f64 * dt,
                                    coords: Coords::Pixel,
                                    speed_m_s: None,
                                    detections: vec![det],
                                })
                            }
                        }
                    }
                    Err(e) => rej.reject(Reject::Malformed, || format!("{origin}: record {k}: {e}")),
                }
            }
            Some(Err(e)) => {
                rej.reject(Reject::Malformed, || format!("{origin}: record {k}: {e} (truncated or not JSON); the rest is skipped"));
                break;
            }
            None => break,
        }
        k += 1;
    }
    Ok(frames)
}

/// Writes pixel frames as YOLO label files `frame_<n>.txt` (and `times.csv`) in `dir`.
pub fn write_yolo(frames: &[Frame], calib: &Calibration, dir: &Path) -> Result<()> {
    let mut times = String::from("file,time_s\n");
    for f in frames {
        let name = format!("frame_{:06}.txt", f.frame);
        let mut s = String::new();
        for d in &f.detections {
            let b = d.bbox;
            let (w, h) = (calib.width_px, calib.height_px);
            let _ =
                writeln!(s, "{} {} {} {} {} {}", d.class, (b[0] + 0.5 * b[2]) / w, (b[1] + 0.5 * b[3]) / h, b[2] / w, b[3] / h, d.score);
        }
        crate::io::write_atomic(dir.join(&name), s.as_bytes())?;
        let _ = writeln!(times, "{name},{}", f.time_s);
    }
    crate::io::write_atomic(dir.join("times.csv"), times.as_bytes())
}

/// Parses one YOLO label file's text (frame `frame` at `time_s`).
pub fn parse_yolo(text: &str, origin: &str, frame: u64, time_s: f64, calib: &Calibration, rej: &mut Rejections) -> Frame {
    let mut out = Frame { frame, time_s, coords: Coords::Pixel, speed_m_s: None, detections: Vec::new() };
    for (ln, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = line.split_whitespace().collect();
        let class = cells.first().and_then(|c| c.parse::<u32>().ok());
        let nums: Option<Vec<f64>> = cells.iter().skip(1).map(|c| c.parse::<f64>().ok()).collect();
        match (class, nums) {
            (Some(class), Some(v)) if v.len() == 4 || v.len() == 5 => {
                let (w, h) = (calib.width_px, calib.height_px);
                let bbox = [(v[0] - 0.5 * v[2]) * w, (v[1] - 0.5 * v[3]) * h, v[2] * w, v[3] * h];
                out.detections.push(Detection { class, score: v.get(4).copied().unwrap_or(1.0), bbox });
            }
            _ => rej.reject(Reject::Malformed, || format!("{origin}: line {}: expected `class cx cy w h [score]`", ln + 1)),
        }
    }
    out
}

/// Reads a YOLO label directory: `*.txt` sorted by name, the frame number from the digits
/// ending the name, times from `times.csv` or `frame * dt`.
pub fn read_yolo_dir(dir: &Path, calib: &Calibration, dt: f64, rej: &mut Rejections) -> Result<Vec<Frame>> {
    let shown = dir.display().to_string();
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .map_err(|e| Error::io(&shown, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "txt"))
        .collect();
    files.sort();
    let mut times = std::collections::HashMap::new();
    if let Ok(t) = std::fs::read_to_string(dir.join("times.csv")) {
        for (ln, line) in t.lines().enumerate().skip(1) {
            let mut c = line.split(',');
            match (c.next(), c.next().and_then(|v| v.trim().parse::<f64>().ok())) {
                (Some(name), Some(ts)) if ts.is_finite() => {
                    times.insert(name.trim().to_string(), ts);
                }
                _ if line.trim().is_empty() => {}
                _ => rej.reject(Reject::Malformed, || format!("{shown}/times.csv: line {}: expected `file,time_s`", ln + 1)),
            }
        }
    }
    let mut out = Vec::with_capacity(files.len());
    for p in files {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let stem = name.trim_end_matches(".txt");
        let digits: String = stem.chars().rev().take_while(char::is_ascii_digit).collect::<Vec<_>>().into_iter().rev().collect();
        let frame = digits.parse::<u64>().unwrap_or(out.len() as u64);
        let time_s = times.get(&name).copied().unwrap_or(frame as f64 * dt);
        let text = std::fs::read_to_string(&p).map_err(|e| Error::io(p.display().to_string(), e))?;
        out.push(parse_yolo(&text, &p.display().to_string(), frame, time_s, calib, rej));
    }
    Ok(out)
}

/// Keeps frames in strictly increasing time with a finite time; the others are rejected.
pub fn order_frames(frames: Vec<Frame>, rej: &mut Rejections) -> Vec<Frame> {
    let mut out: Vec<Frame> = Vec::with_capacity(frames.len());
    for f in frames {
        let last = out.last().map(|l| l.time_s);
        if !f.time_s.is_finite() || last.is_some_and(|t| f.time_s <= t) {
            rej.reject(Reject::OutOfOrder, || {
                format!("frame {} (t = {} s) is not after the previous frame (t = {:?} s); skipped", f.frame, f.time_s, last)
            });
            continue;
        }
        out.push(f);
    }
    out
}

/// Reads a log of `format` at `path` (a file, or a directory for YOLO), frames in time order.
pub fn read_log(path: &str, format: Format, frame_times: Option<&str>, calib: &Calibration, dt: f64) -> Result<(Vec<Frame>, Rejections)> {
    let mut rej = Rejections::default();
    let frames = match format {
        Format::Jsonl => read_jsonl(&crate::io::read_text(path)?, path, &mut rej),
        Format::Coco => {
            let times = frame_times.map(|p| crate::io::read_text(p).map(|t| (t, p.to_string()))).transpose()?;
            read_coco(&crate::io::read_text(path)?, path, times.as_ref().map(|(t, p)| (t.as_str(), p.as_str())), dt, &mut rej)?
        }
        Format::Yolo => read_yolo_dir(Path::new(path), calib, dt, &mut rej)?,
    };
    let frames = order_frames(frames, &mut rej);
    Ok((frames, rej))
}

/// The frame-time map written beside a COCO results file: `<stem>.times.csv`.
pub fn coco_times_path(path: &str) -> String {
    format!("{}.times.csv", path.strip_suffix(".json").unwrap_or(path))
}

/// The format of a log path: a directory is YOLO, `.jsonl` JSON Lines, `.json` COCO.
pub fn guess_format(path: &str) -> Option<Format> {
    if Path::new(path).is_dir() {
        Some(Format::Yolo)
    } else if path.ends_with(".jsonl") {
        Some(Format::Jsonl)
    } else if path.ends_with(".json") {
        Some(Format::Coco)
    } else {
        None
    }
}

/// Writes `frames` as a log of `format` at `path` (COCO: also its time map; YOLO: a directory).
pub fn write_log(path: &str, format: Format, frames: &[Frame], calib: &Calibration) -> Result<()> {
    match format {
        Format::Jsonl => crate::io::write_atomic(path, write_jsonl(frames).as_bytes()),
        Format::Coco => {
            if frames.iter().any(|f| f.coords != Coords::Pixel) {
                return Err(Error::invalid("--log-format", "COCO results are in pixels; record pixel frames"));
            }
            let (dets, times) = write_coco(frames);
            crate::io::write_atomic(path, dets.as_bytes())?;
            crate::io::write_atomic(coco_times_path(path), times.as_bytes())
        }
        Format::Yolo => {
            if frames.iter().any(|f| f.coords != Coords::Pixel) {
                return Err(Error::invalid("--log-format", "YOLO labels are in pixels; record pixel frames"));
            }
            write_yolo(frames, calib, Path::new(path))
        }
    }
}
