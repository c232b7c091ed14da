//! Detection logs in the formats detectors produce, read and written:
//!
//! - **JSON Lines** (`jsonl`): one frame per line,
//!   `{"frame": 3, "time_s": 3.0, "coords": "pixel", "detections": [{"class": 0, "score": 0.91, "bbox": [x, y, w, h]}]}`,
//!   boxes in pixels or belt metres (`"coords": "belt"`), optional `speed_m_s`;
//! - **COCO** (`coco`), boxes `[x, y, w, h]` in pixels, in either shape:
//!   - a *results array* as detectors write it, `[{"image_id", "category_id", "bbox", "score"}, ...]`;
//!   - a *dataset document* as annotation tools and public datasets export it,
//!     `{"info": {...}, "images": [{"id", "file_name", "width", "height"}], "annotations":
//!     [{"id", "image_id", "category_id", "bbox", "area", "iscrowd", "segmentation"}],
//!     "categories": [{"id", "name"}]}`: other fields are ignored, an annotation without a
//!     `score` has score 1, every image is a frame, and image sizes must match the
//!     calibration. Categories are mapped to detector classes by name (a `[camera]
//!     classes` name, else a material name, ignoring case; with no class map the classes
//!     are the materials), so no class map is needed;
//!
//!   image times (s) come from a frame-time map CSV (header `image_id,time_s` or, for a
//!   document, `file_name,time_s`), else from a `time_s` field in each image record, else,
//!   only when asked for ([`CocoTimes::ImageId`], `lcv estimate --image-id-times`), from
//!   `image_id * dt`. An image with no time is an error naming it;
//! - **YOLO labels** (`yolo`): a directory with one `<name>_<frame>.txt` per frame, lines
//!   `class cx cy w h [score]` normalised by the image size, and an optional `times.csv`
//!   (`file,time_s`, listing every label file; without it the time is `frame * dt`).
//!
//! Readers do not fail on bad detections: a malformed line or record, a truncated file, a
//! NaN (written `NaN`, `Infinity` or `null`) is counted in [`Rejections`] with a message
//! naming the file, line or frame, and the rest is read. Frames out of time order or at a
//! negative time are dropped by [`order_frames`]. What places frames in time is checked
//! strictly: a frame-time map or `times.csv` with a wrong header or a bad row, or an image
//! without a time, is an error naming the file, line and column or the image.
//! CSV files are read with [`crate::csvio::Table`] (byte-order mark and quoted fields
//! accepted).

use std::fmt::Write as _;
use std::path::Path;

use serde::Deserialize;

use super::{Calibration, Coords, Detection, Frame, Reject, Rejections};
use crate::csvio::Table;
use crate::error::{Error, Result};
use crate::formulation::ClassSpec;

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

/// Bare `NaN` / `Infinity` tokens (Python's `json` writes them) become `null`; strings
/// (a file name `NaN.png`) are left as they are.
fn nan_to_null(s: &str) -> String {
    let b = s.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let (mut i, mut in_string) = (0, false);
    'scan: while i < b.len() {
        let c = b[i];
        if in_string {
            if c == b'\\' && i + 1 < b.len() {
                out.extend_from_slice(&b[i..i + 2]);
                i += 2;
                continue;
            }
            in_string = c != b'"';
        } else if c == b'"' {
            in_string = true;
        } else {
            for tok in ["-Infinity", "Infinity", "NaN"] {
                if b[i..].starts_with(tok.as_bytes()) {
                    out.extend_from_slice(b"null");
                    i += tok.len();
                    continue 'scan;
                }
            }
        }
        out.push(c);
        i += 1;
    }
    // Only ASCII tokens outside strings were replaced: the bytes are still UTF-8.
    String::from_utf8(out).unwrap_or_else(|e| String::from_utf8_lossy(e.as_bytes()).into_owned())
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
}

/// Writes pixel frames as COCO detection results and the frame-time map CSV.
pub fn write_coco(frames: &[Frame]) -> (String, String) {
    let mut dets = Vec::new();
    let mut times = String::from("image_id,time_s\n");
    for f in frames {
        let _ = writeln!(times, "{},{}", f.frame, f.time_s);
        dets.extend(coco_records(f));
    }
    (serde_json::to_string(&dets).expect("serialisable") + "\n", times)
}

/// One frame from the COCO detection-result records of one image (`category_id` is the
/// detector class, boxes `[x, y, w, h]` in pixels, `score` default 1): how `lcv serve`
/// takes a frame in COCO form. Records of another `image_id` than the first, and
/// malformed records, are counted in `rej` and skipped.
pub fn coco_frame(records: &[serde_json::Value], frame: u64, time_s: f64, rej: &mut Rejections) -> Frame {
    let mut out = Frame { frame, time_s, coords: Coords::Pixel, speed_m_s: None, detections: Vec::with_capacity(records.len()) };
    let mut image = None;
    for (k, v) in records.iter().enumerate() {
        match coco_record(v.clone(), 1.0) {
            Ok((id, det)) if *image.get_or_insert(id) == id => out.detections.push(det),
            Ok((id, _)) => rej.reject(Reject::Malformed, || {
                format!("coco[{k}]: image_id {id}, but this frame's records are of image {}", image.unwrap_or(id))
            }),
            Err(e) => rej.reject(Reject::Malformed, || format!("coco[{k}]: {e}")),
        }
    }
    out
}

/// An image record of a COCO dataset document (other fields ignored).
#[derive(Deserialize)]
struct CocoImage {
    id: u64,
    #[serde(default)]
    file_name: Option<String>,
    #[serde(default)]
    width: Option<f64>,
    #[serde(default)]
    height: Option<f64>,
    #[serde(default)]
    time_s: Option<f64>,
}

/// A category record of a COCO dataset document (other fields ignored).
#[derive(Deserialize)]
struct CocoCategory {
    id: u32,
    name: String,
}

/// Where the times of COCO images come from.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CocoTimes<'a> {
    /// A frame-time map CSV `(text, origin)`, header `image_id,time_s` or `file_name,time_s`
    /// (times in s, finite, >= 0): every image of the log must be in it.
    Map(&'a str, &'a str),
    /// `image_id * dt` with `dt` in s, when the user asked for it.
    ImageId(f64),
    /// The `time_s` field (s) of each image of a dataset document.
    Document,
}

/// How to read a COCO file beyond its text.
#[derive(Clone, Copy, Debug)]
pub struct CocoRead<'a> {
    /// Where image times come from.
    pub times: CocoTimes<'a>,
    /// The formulation's detector classes: the `categories` of a dataset document are
    /// mapped to them by name (a class `name`, else a class `material`, ignoring case);
    /// empty: category ids are class ids.
    pub classes: &'a [ClassSpec],
    /// Image size `(width, height)` in px the calibration expects: a document image of
    /// another size is an error. `None`: not checked.
    pub image_px: Option<(f64, f64)>,
}

/// The hint given when an image has no time.
const NO_TIME_HINT: &str =
    "give a frame-time map (`--frame-times`, header `image_id,time_s` or `file_name,time_s`), a `time_s` in each image record, or `--image-id-times` for `image_id * dt`";

/// The frame-time map: times by image id or by file name.
enum TimeMap {
    ById(Vec<(u64, f64)>),
    ByName(std::collections::HashMap<String, f64>),
}

/// Parses a frame-time map CSV (`image_id,time_s` or `file_name,time_s`; extra columns
/// are ignored). Errors name the file, line and column.
fn parse_time_map(text: &str, origin: &str) -> Result<TimeMap> {
    let t = Table::parse(text, origin, "`image_id,time_s` or `file_name,time_s`")?;
    let (key, by_id) = match (t.header.iter().position(|c| c == "image_id"), t.header.iter().position(|c| c == "file_name")) {
        (Some(c), _) => (c, true),
        (None, Some(c)) => (c, false),
        (None, None) => {
            return Err(Error::parse(
                origin,
                format!("header: no column `image_id` or `file_name` (found `{}`); expected `image_id,time_s`", t.header.join(",")),
            ))
        }
    };
    let tc = t.column("time_s")?;
    let (mut ids, mut names) = (Vec::with_capacity(t.rows.len()), std::collections::HashMap::new());
    let mut seen = std::collections::HashSet::new();
    for r in 0..t.rows.len() {
        let ts = t.number(r, tc)?;
        if ts < 0.0 {
            return Err(t.error_at(r, tc, format!("{ts} s is negative")));
        }
        let cell = t.cell(r, key);
        if !seen.insert(cell.to_string()) {
            return Err(t.error_at(r, key, format!("`{cell}` is listed twice")));
        }
        if by_id {
            let id = cell.parse::<u64>().map_err(|_| t.error_at(r, key, format!("`{cell}` is not an image id (an integer >= 0)")))?;
            ids.push((id, ts));
        } else {
            names.insert(cell.to_string(), ts);
        }
    }
    Ok(if by_id { TimeMap::ById(ids) } else { TimeMap::ByName(names) })
}

/// One annotation or result record as a detection: `(image_id, detection)`; the score
/// defaults to `default_score` when the record has none (`null`, from a NaN, is NaN).
fn coco_record(v: serde_json::Value, default_score: f64) -> std::result::Result<(u64, Detection), String> {
    let score = match v.get("score") {
        None => default_score,
        Some(serde_json::Value::Null) => f64::NAN,
        Some(x) => x.as_f64().ok_or_else(|| format!("score `{x}` is not a number"))?,
    };
    let r: RawCoco = serde_json::from_value(v).map_err(|e| e.to_string())?;
    Ok((r.image_id, Detection { class: r.category_id, score, bbox: bbox_of(&r.bbox) }))
}

/// Reads the records of a COCO results array (record by record, so a truncated file keeps
/// its complete records); `rest` follows the opening `[`.
fn read_results_array(rest: &str, origin: &str, rej: &mut Rejections) -> Vec<(u64, Detection)> {
    let mut out = Vec::new();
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
                match coco_record(v, f64::NAN) {
                    Ok(r) => out.push(r),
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
    out
}

/// A parsed dataset document: its images, its annotations, and per category id the class
/// id it maps to (`Err(reason)`: it maps to none).
struct CocoDocument {
    images: Vec<CocoImage>,
    annotations: Vec<(u64, Detection)>,
    categories: Option<std::collections::HashMap<u32, std::result::Result<u32, String>>>,
}

/// Reads a COCO dataset document (`info`, `images`, `annotations`, `categories`, any other
/// fields ignored); a bad annotation is counted, a bad image or category is an error.
fn read_document(text: &str, origin: &str, how: &CocoRead, rej: &mut Rejections) -> Result<CocoDocument> {
    let doc: serde_json::Value = serde_json::from_str(text).map_err(|e| Error::parse(origin, format!("not a JSON document: {e}")))?;
    let serde_json::Value::Object(mut obj) = doc else {
        return Err(Error::parse(origin, "expected a JSON object"));
    };
    if !obj.contains_key("images") && !obj.contains_key("annotations") {
        return Err(Error::parse(
            origin,
            "a COCO file is a results array `[{\"image_id\", \"category_id\", \"bbox\", \"score\"}, ...]` or a dataset document `{\"images\": [...], \"annotations\": [...], \"categories\": [...]}`",
        ));
    }
    let has_categories = obj.contains_key("categories");
    let mut list = |key: &str| -> Result<Vec<serde_json::Value>> {
        match obj.remove(key) {
            None => Ok(Vec::new()),
            Some(serde_json::Value::Array(a)) => Ok(a),
            Some(_) => Err(Error::parse(origin, format!("`{key}` must be an array"))),
        }
    };
    let mut images: Vec<CocoImage> = Vec::new();
    let mut ids = std::collections::HashSet::new();
    for (k, v) in list("images")?.into_iter().enumerate() {
        let im: CocoImage = serde_json::from_value(v).map_err(|e| Error::parse(origin, format!("images[{k}]: {e}")))?;
        if !ids.insert(im.id) {
            return Err(Error::parse(origin, format!("images[{k}]: id {} appears twice", im.id)));
        }
        if let (Some((w, h)), Some(iw), Some(ih)) = (how.image_px, im.width, im.height) {
            if (iw - w).abs() > 0.5 || (ih - h).abs() > 0.5 {
                return Err(Error::parse(
                    origin,
                    format!("images[{k}] (id {}): {iw}x{ih} px, the camera calibration is for {w}x{h} px images", im.id),
                ));
            }
        }
        if let Some(t) = im.time_s {
            if !(t.is_finite() && t >= 0.0) {
                return Err(Error::parse(origin, format!("images[{k}].time_s: {t} s must be finite and >= 0")));
            }
        }
        images.push(im);
    }
    let categories = if has_categories {
        let mut map = std::collections::HashMap::new();
        for (k, v) in list("categories")?.into_iter().enumerate() {
            let c: CocoCategory = serde_json::from_value(v).map_err(|e| Error::parse(origin, format!("categories[{k}]: {e}")))?;
            if map.contains_key(&c.id) {
                return Err(Error::parse(origin, format!("categories[{k}]: id {} appears twice", c.id)));
            }
            let name = c.name.trim();
            let class = if how.classes.is_empty() {
                Ok(c.id)
            } else {
                how.classes
                    .iter()
                    .find(|s| s.name.trim().eq_ignore_ascii_case(name))
                    .or_else(|| how.classes.iter().find(|s| s.material.as_deref().is_some_and(|m| m.eq_ignore_ascii_case(name))))
                    .map(|s| s.id)
                    .ok_or_else(|| format!("category {} `{name}` names no detector class or material of the formulation", c.id))
            };
            map.insert(c.id, class);
        }
        Some(map)
    } else {
        None
    };
    let mut annotations = Vec::new();
    for (k, v) in list("annotations")?.into_iter().enumerate() {
        match coco_record(v, 1.0) {
            Ok(r) => annotations.push(r),
            Err(e) => rej.reject(Reject::Malformed, || format!("{origin}: annotations[{k}]: {e}")),
        }
    }
    Ok(CocoDocument { images, annotations, categories })
}

/// Reads a COCO file: a results array (`[{"image_id", "category_id", "bbox", "score"}]`)
/// or a dataset document as annotation tools export it (`{"info", "images", "annotations",
/// "categories"}`; `segmentation`, `area`, `iscrowd` and other fields are ignored, an
/// annotation without a score has score 1). Image times come from `how.times`; an image
/// without a time is an error naming it. Frames of a document are in time order, each
/// image a frame (with or without annotations).
pub fn read_coco(text: &str, origin: &str, how: &CocoRead, rej: &mut Rejections) -> Result<Vec<Frame>> {
    let text = nan_to_null(text);
    let body = text.trim_start_matches('\u{feff}').trim_start();
    let (images, records, categories) = if let Some(rest) = body.strip_prefix('[') {
        (None, read_results_array(rest, origin, rej), None)
    } else if body.starts_with('{') {
        let d = read_document(body, origin, how, rej)?;
        (Some(d.images), d.annotations, d.categories)
    } else {
        return Err(Error::parse(
            origin,
            "a COCO file is a results array `[ {...}, ... ]` or a dataset document `{\"images\": [...], ...}`",
        ));
    };
    let map = match how.times {
        CocoTimes::Map(t, torigin) => Some((parse_time_map(t, torigin)?, torigin)),
        _ => None,
    };
    let no_time = |id: u64, name: Option<&str>| {
        let name = name.map_or(String::new(), |n| format!(" (`{n}`)"));
        let whence = match how.times {
            CocoTimes::Map(_, torigin) => format!("is not in the frame-time map `{torigin}`"),
            _ => "has no time".to_string(),
        };
        Error::parse(origin, format!("image {id}{name} {whence}: {NO_TIME_HINT}"))
    };
    let mut frames: Vec<Frame> = Vec::new();
    let mut index: std::collections::HashMap<u64, usize> = std::collections::HashMap::new();
    let frame = |id: u64, time_s: f64| Frame { frame: id, time_s, coords: Coords::Pixel, speed_m_s: None, detections: Vec::new() };
    if let Some((TimeMap::ById(rows), _)) = &map {
        for &(id, ts) in rows {
            index.insert(id, frames.len());
            frames.push(frame(id, ts));
        }
    }
    if let Some(images) = &images {
        for im in images {
            if index.contains_key(&im.id) {
                continue;
            }
            let ts = match (&map, how.times) {
                (Some((TimeMap::ByName(names), _)), _) => im.file_name.as_ref().and_then(|n| names.get(n)).copied(),
                (Some((TimeMap::ById(_), _)), _) => None,
                (None, CocoTimes::ImageId(dt)) => Some(im.id as f64 * dt),
                (None, _) => im.time_s,
            };
            let ts = ts.ok_or_else(|| no_time(im.id, im.file_name.as_deref()))?;
            index.insert(im.id, frames.len());
            frames.push(frame(im.id, ts));
        }
    } else if let Some((TimeMap::ByName(_), torigin)) = &map {
        return Err(Error::parse(
            *torigin,
            format!("keyed by `file_name`, but `{origin}` is a results array without file names: key it by `image_id`"),
        ));
    }
    for (k, (id, mut det)) in records.into_iter().enumerate() {
        if let Some(cats) = &categories {
            match cats.get(&det.class) {
                Some(Ok(class)) => det.class = *class,
                Some(Err(why)) => {
                    rej.reject(Reject::UnknownClass, || format!("{origin}: annotations[{k}] (image {id}): {why}"));
                    continue;
                }
                None => {
                    let c = det.class;
                    rej.reject(Reject::UnknownClass, || {
                        format!("{origin}: annotations[{k}] (image {id}): category {c} is not in `categories`")
                    });
                    continue;
                }
            }
        }
        let at = match index.get(&id) {
            Some(&at) => at,
            None if images.is_some() => {
                return Err(Error::parse(origin, format!("annotations[{k}]: image_id {id} is not in `images`")));
            }
            None => {
                let ts = match how.times {
                    CocoTimes::ImageId(dt) if map.is_none() => id as f64 * dt,
                    _ => return Err(no_time(id, None)),
                };
                index.insert(id, frames.len());
                frames.push(frame(id, ts));
                frames.len() - 1
            }
        };
        frames[at].detections.push(det);
    }
    if images.is_some() {
        frames.sort_by(|a, b| a.time_s.total_cmp(&b.time_s));
    }
    Ok(frames)
}

/// The YOLO label file of one pixel frame: a line `class cx cy w h score` per detection,
/// normalised by the calibration's image size.
pub fn yolo_text(f: &Frame, calib: &Calibration) -> String {
    let mut s = String::new();
    for d in &f.detections {
        let b = d.bbox;
        let (w, h) = (calib.width_px, calib.height_px);
        let _ = writeln!(s, "{} {} {} {} {} {}", d.class, (b[0] + 0.5 * b[2]) / w, (b[1] + 0.5 * b[3]) / h, b[2] / w, b[3] / h, d.score);
    }
    s
}

/// The COCO detection-result records of one pixel frame (`image_id` the frame number).
pub fn coco_records(f: &Frame) -> Vec<serde_json::Value> {
    f.detections
        .iter()
        .map(|d| serde_json::json!({"image_id": f.frame, "category_id": d.class, "bbox": d.bbox, "score": d.score}))
        .collect()
}

/// Writes pixel frames as YOLO label files `frame_<n>.txt` (and `times.csv`) in `dir`.
pub fn write_yolo(frames: &[Frame], calib: &Calibration, dir: &Path) -> Result<()> {
    let mut times = String::from("file,time_s\n");
    for f in frames {
        let name = format!("frame_{:06}.txt", f.frame);
        crate::io::write_atomic(dir.join(&name), yolo_text(f, calib).as_bytes())?;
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
    let times_path = dir.join("times.csv");
    let times = if times_path.exists() {
        let origin = format!("{shown}/times.csv");
        let t = Table::parse(&crate::io::read_text(&times_path)?, &origin, "`file,time_s`")?;
        let (fc, tc) = (t.column("file")?, t.column("time_s")?);
        let mut map = std::collections::HashMap::with_capacity(t.rows.len());
        for r in 0..t.rows.len() {
            let ts = t.number(r, tc)?;
            if ts < 0.0 {
                return Err(t.error_at(r, tc, format!("{ts} s is negative")));
            }
            if map.insert(t.cell(r, fc).to_string(), ts).is_some() {
                return Err(t.error_at(r, fc, format!("`{}` is listed twice", t.cell(r, fc))));
            }
        }
        Some((map, origin))
    } else {
        None
    };
    let mut out = Vec::with_capacity(files.len());
    for p in files {
        let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        let stem = name.trim_end_matches(".txt");
        let digits: String = stem.chars().rev().take_while(char::is_ascii_digit).collect::<Vec<_>>().into_iter().rev().collect();
        let frame = digits.parse::<u64>().unwrap_or(out.len() as u64);
        let time_s = match &times {
            Some((map, origin)) => *map
                .get(&name)
                .ok_or_else(|| Error::parse(origin, format!("no row for label file `{name}`: every label file needs its time")))?,
            None => frame as f64 * dt,
        };
        let text = crate::io::read_text(&p)?;
        out.push(parse_yolo(&text, &p.display().to_string(), frame, time_s, calib, rej));
    }
    Ok(out)
}

/// Keeps frames in strictly increasing time with a finite time >= 0 (s from the start of
/// the run); the others are rejected (counted as out of order, the message naming `time_s`).
pub fn order_frames(frames: Vec<Frame>, rej: &mut Rejections) -> Vec<Frame> {
    let mut out: Vec<Frame> = Vec::with_capacity(frames.len());
    for f in frames {
        if !(f.time_s.is_finite() && f.time_s >= 0.0) {
            rej.reject(Reject::OutOfOrder, || {
                format!("frame {}: time_s = {} s is not a finite time >= 0 (s from the start of the run); skipped", f.frame, f.time_s)
            });
            continue;
        }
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

/// How to read a detection log beyond its path and format.
#[derive(Clone, Copy, Debug)]
pub struct LogOptions<'a> {
    /// COCO: the frame-time map CSV (a path).
    pub frame_times: Option<&'a str>,
    /// COCO without a frame-time map: time every image `image_id * dt` (asked for by the
    /// user; otherwise the images of a dataset document must carry `time_s`).
    pub image_id_times: bool,
    /// The formulation's detector classes, to map the categories of a COCO dataset
    /// document by name; empty: category ids are class ids.
    pub classes: &'a [ClassSpec],
    /// Pixel calibration (YOLO boxes are normalised by its image size; COCO document
    /// images must have its size).
    pub calib: &'a Calibration,
    /// Step (s): YOLO times `frame * dt` without `times.csv`, COCO `image_id * dt`.
    pub dt: f64,
}

/// Reads a log of `format` at `path` (a file, or a directory for YOLO) as `o` says, frames
/// in time order.
pub fn read_log_with(path: &str, format: Format, o: &LogOptions) -> Result<(Vec<Frame>, Rejections)> {
    let mut rej = Rejections::default();
    let frames = match format {
        Format::Jsonl => read_jsonl(&crate::io::read_text(path)?, path, &mut rej),
        Format::Coco => {
            let map = o.frame_times.map(|p| crate::io::read_text(p).map(|t| (t, p))).transpose()?;
            let times = match &map {
                Some((t, p)) => CocoTimes::Map(t, p),
                None if o.image_id_times => CocoTimes::ImageId(o.dt),
                None => CocoTimes::Document,
            };
            let how = CocoRead { times, classes: o.classes, image_px: Some((o.calib.width_px, o.calib.height_px)) };
            read_coco(&crate::io::read_text(path)?, path, &how, &mut rej)?
        }
        Format::Yolo => read_yolo_dir(Path::new(path), o.calib, o.dt, &mut rej)?,
    };
    let frames = order_frames(frames, &mut rej);
    Ok((frames, rej))
}

/// [`read_log_with`] with a frame-time map (COCO) and category ids as class ids.
pub fn read_log(path: &str, format: Format, frame_times: Option<&str>, calib: &Calibration, dt: f64) -> Result<(Vec<Frame>, Rejections)> {
    read_log_with(path, format, &LogOptions { frame_times, image_id_times: false, classes: &[], calib, dt })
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
