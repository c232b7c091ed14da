//! Detection logs: each format reads back what was written; the committed fixtures (made
//! by the project's camera model) agree across formats; bad content is counted, never fatal.

use approx::assert_abs_diff_eq;
use lcv::formulation::Formulation;
use lcv::perception::formats::{self, read_log, write_log, Format};
use lcv::perception::{Calibration, Camera, Coords, Frame, Rejections};
use lcv::plant::{ItemPlant, Plant};

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// Frames of the camera over the item plant of `paper-3mat` (30 steps).
fn camera_frames(coords: Coords) -> (Formulation, Vec<Frame>) {
    let f = Formulation::load("paper-3mat").unwrap();
    let mut plant = ItemPlant::new(&f, 11);
    let mut cam = Camera::new(&f, 11);
    let infeed = f.infeed_series(30, 11).unwrap();
    let r = f.model().r_from_speed(0.3);
    let mut frames = Vec::new();
    for k in 0..30 {
        plant.step(r, infeed.at(k));
        let mut fr = Frame::default();
        cam.frame(&plant, k as u64 + 1, (k + 1) as f64, coords, &mut fr);
        frames.push(fr);
    }
    assert!(frames.iter().map(|f| f.detections.len()).sum::<usize>() > 100);
    (f, frames)
}

fn same(a: &[Frame], b: &[Frame], tol: f64) {
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(b) {
        assert_eq!((x.frame, x.coords, x.detections.len()), (y.frame, y.coords, y.detections.len()));
        assert_abs_diff_eq!(x.time_s, y.time_s, epsilon = 1e-12);
        for (d, e) in x.detections.iter().zip(&y.detections) {
            assert_eq!(d.class, e.class);
            assert_abs_diff_eq!(d.score, e.score, epsilon = tol);
            for k in 0..4 {
                assert_abs_diff_eq!(d.bbox[k], e.bbox[k], epsilon = tol);
            }
        }
    }
}

#[test]
fn each_format_reads_back_what_was_written() {
    let dir = std::env::temp_dir().join(format!("lcv-formats-{}", std::process::id()));
    for coords in [Coords::Pixel, Coords::Belt] {
        let (f, frames) = camera_frames(coords);
        let calib = Calibration::from_formulation(&f);
        let formats: &[Format] = if coords == Coords::Pixel { &[Format::Jsonl, Format::Coco, Format::Yolo] } else { &[Format::Jsonl] };
        for &fmt in formats {
            let path = dir.join(format!("{fmt:?}-{coords:?}")).with_extension(match fmt {
                Format::Jsonl => "jsonl",
                Format::Coco => "json",
                Format::Yolo => "d",
            });
            let path = path.to_string_lossy().into_owned();
            write_log(&path, fmt, &frames, &calib).unwrap();
            let times = formats::coco_times_path(&path);
            let (back, rej) = read_log(&path, fmt, (fmt == Format::Coco).then_some(times.as_str()), &calib, f.belt.step_s).unwrap();
            assert_eq!(rej.total(), 0, "{fmt:?}: {:?}", rej.messages);
            // COCO has no entry for an image without detections unless the time map lists it: it does.
            same(&frames, &back, if fmt == Format::Yolo { 1e-9 } else { 0.0 });
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn committed_fixtures_agree_across_formats() {
    let f = Formulation::load("paper-3mat").unwrap();
    let calib = Calibration::from_formulation(&f);
    let dt = f.belt.step_s;
    let (jsonl, r1) = read_log(&fixture("paper3-items.jsonl"), Format::Jsonl, None, &calib, dt).unwrap();
    let times = fixture("paper3-items.coco.times.csv");
    let (coco, r2) = read_log(&fixture("paper3-items.coco.json"), Format::Coco, Some(&times), &calib, dt).unwrap();
    let (yolo, r3) = read_log(&fixture("paper3-items-yolo"), Format::Yolo, None, &calib, dt).unwrap();
    assert_eq!(r1.total() + r2.total() + r3.total(), 0);
    assert_eq!(jsonl.len(), 18);
    same(&jsonl, &coco, 0.0);
    same(&jsonl, &yolo, 1e-9);
    // The belt-coordinate log of the same run gives the same measurement vectors.
    let (belt, _) = read_log(&fixture("paper3-items-belt.jsonl"), Format::Jsonl, None, &calib, dt).unwrap();
    let space = lcv::perception::MeasurementSpace::from_formulation(&f);
    assert_eq!(belt.len(), jsonl.len());
    for (a, b) in jsonl.iter().zip(&belt) {
        let (mut za, mut zb) = (vec![0.0; space.len()], vec![0.0; space.len()]);
        let mut rej = Rejections::default();
        space.accumulate(a, &mut za, &mut rej);
        space.accumulate(b, &mut zb, &mut rej);
        for (x, y) in za.iter().zip(&zb) {
            assert_abs_diff_eq!(x, y, epsilon = 1e-9);
        }
    }
}

#[test]
fn bad_content_is_counted_with_frame_and_detection() {
    let mut rej = Rejections::default();
    let text = concat!(
        r#"{"frame": 1, "time_s": 1.0, "detections": [{"class": 0, "score": 0.9, "bbox": [10, 10, 20, 20]}]}"#,
        "\n",
        r#"{"frame": 2, "time_s": 2.0, "detections": [{"class": 0, "score": 0.9, "bbox": [NaN, 10, 20, 20]}, {"class": 1, "score": 0.9, "bbox": [10, 10, -5, 20]}]}"#,
        "\n",
        r#"{"frame": 3, "time_s": 1.5, "detections": []}"#,
        "\n",
        r#"{"frame": 4, "time_s": 4.0, "detections": [{"class": 0, "sco"#,
    );
    let frames = formats::read_jsonl(text, "log.jsonl", &mut rej);
    assert_eq!(frames.len(), 3);
    assert_eq!(rej.malformed, 1);
    assert!(rej.messages[0].contains("line 4"), "{:?}", rej.messages);
    let frames = formats::order_frames(frames, &mut rej);
    assert_eq!(frames.len(), 2);
    assert_eq!(rej.out_of_order, 1);
    assert!(rej.messages[1].contains("frame 3"), "{:?}", rej.messages);
    assert!(frames[1].detections[0].bbox[0].is_nan());
    // The NaN and negative boxes are rejected by the measurement, naming frame 2.
    let f = Formulation::load("paper-3mat").unwrap();
    let space = lcv::perception::MeasurementSpace::from_formulation(&f);
    let mut z = vec![0.0; space.len()];
    space.accumulate(&frames[1], &mut z, &mut rej);
    assert_eq!(rej.bad_box, 2);
    assert!(rej.messages.iter().any(|m| m.contains("frame 2") && m.contains("detection 1")), "{:?}", rej.messages);
    assert!(z.iter().all(|v| *v == 0.0));

    // A truncated COCO file keeps its complete records.
    let mut rej = Rejections::default();
    let coco = r#"[{"image_id": 1, "category_id": 0, "bbox": [1, 2, 3, 4], "score": 0.9}, {"image_id": 2, "category_id": 1, "bbox": [5, 6, 7, 8], "score": 0.8}, {"image_id": 3, "categ"#;
    let how = formats::CocoRead { times: formats::CocoTimes::ImageId(1.0), classes: &[], image_px: None };
    let frames = formats::read_coco(coco, "r.json", &how, &mut rej).unwrap();
    assert_eq!(frames.len(), 2);
    assert_eq!(frames[1].detections[0].bbox, [5.0, 6.0, 7.0, 8.0]);
    assert_eq!(rej.malformed, 1);
    assert!(rej.messages[0].contains("record 2"), "{:?}", rej.messages);

    // A YOLO line with a missing field.
    let calib = Calibration::from_formulation(&f);
    let mut rej = Rejections::default();
    let fr = formats::parse_yolo("0 0.5 0.5 0.1 0.1 0.9\n1 0.5 0.5\n", "frame_000001.txt", 1, 1.0, &calib, &mut rej);
    assert_eq!(fr.detections.len(), 1);
    assert_eq!(rej.malformed, 1);
    assert_abs_diff_eq!(fr.detections[0].bbox[2], 0.1 * calib.width_px, epsilon = 1e-9);
}

#[test]
fn estimate_cli_runs_on_every_fixture_and_agrees() {
    let exe = env!("CARGO_BIN_EXE_lcv");
    let dir = std::env::temp_dir().join(format!("lcv-est-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut outs = Vec::new();
    for log in ["paper3-items.jsonl", "paper3-items.coco.json", "paper3-items-yolo", "paper3-items-belt.jsonl"] {
        let out = dir.join(format!("{log}.csv"));
        let st = std::process::Command::new(exe)
            .args(["estimate", "--formulation", "paper-3mat", "--detections", &fixture(log), "--out", out.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(st.status.success(), "{log}: {}", String::from_utf8_lossy(&st.stderr));
        outs.push(std::fs::read_to_string(&out).unwrap());
    }
    let rows: Vec<Vec<Vec<f64>>> =
        outs.iter().map(|t| t.lines().skip(1).map(|l| l.split(',').map(|c| c.parse().unwrap()).collect()).collect()).collect();
    assert_eq!(rows[0].len(), 18);
    for other in &rows[1..] {
        assert_eq!(other.len(), rows[0].len());
        for (a, b) in rows[0].iter().zip(other) {
            assert_eq!(a.len(), b.len());
            for (x, y) in a.iter().zip(b) {
                assert_abs_diff_eq!(x, y, epsilon = 1e-6);
            }
        }
    }
    // A speed file is accepted; a speed outside the belt's range is exit 2 naming the flag.
    let speeds = dir.join("speeds.csv");
    std::fs::write(&speeds, "time_s,speed_m_s\n0,0.3\n9,0.25\n").unwrap();
    let log = fixture("paper3-items.jsonl");
    let st = std::process::Command::new(exe)
        .args(["estimate", "--detections", &log, "--speeds", speeds.to_str().unwrap(), "--out", "-"])
        .output()
        .unwrap();
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let text = String::from_utf8_lossy(&st.stdout);
    let speed_of = |row: usize| text.lines().nth(row + 1).unwrap().split(',').nth(2).unwrap().parse::<f64>().unwrap();
    assert_eq!((speed_of(0), speed_of(9)), (0.3, 0.25));
    let st = std::process::Command::new(exe).args(["estimate", "--detections", &log, "--speed", "3.0", "--out", "-"]).output().unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("--speed"));
    // A log with bad content still runs; the rejections are counted and named on stderr.
    let bad = dir.join("bad.jsonl");
    std::fs::write(
        &bad,
        concat!(
            "{\"frame\": 1, \"time_s\": 1.0, \"detections\": [{\"class\": 9, \"score\": 0.9, \"bbox\": [10, 10, 20, 20]}]}\n",
            "{\"frame\": 2, \"time_s\": 2.0, \"detections\": [{\"class\": 0, \"score\": 0.9, \"bbox\": [NaN, 10, 20, 20]}]}\n",
            "{\"frame\": 3, \"time_s\": 1.0, \"detections\": []}\n",
            "{\"frame\": 4, \"time_s\": 4.0, \"detec",
        ),
    )
    .unwrap();
    let report = dir.join("report.json");
    let st = std::process::Command::new(exe)
        .args(["estimate", "--detections", bad.to_str().unwrap(), "--out", "-", "--report", report.to_str().unwrap()])
        .output()
        .unwrap();
    let rep: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!((rep["rejections"]["bad_box"].as_u64(), rep["rejections"]["out_of_order"].as_u64()), (Some(1), Some(1)));
    assert!(st.status.success(), "{}", String::from_utf8_lossy(&st.stderr));
    let err = String::from_utf8_lossy(&st.stderr);
    for want in ["bad box 1", "unknown class 1", "out of order 1", "malformed 1", "frame 2 (t = 2 s), detection 0", "line 4"] {
        assert!(err.contains(want), "missing `{want}` in {err}");
    }
    assert!(!String::from_utf8_lossy(&st.stdout).contains("NaN"));
    // Bad input: an unknown format is exit 2 with a message naming the flag.
    let st = std::process::Command::new(exe).args(["estimate", "--detections", "nowhere.txt", "--out", "-"]).output().unwrap();
    assert_eq!(st.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&st.stderr).contains("--format"));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A log written by hand (`tests/fixtures/hand-lab2-belt.jsonl`, its README works the
/// numbers out) for `lab-2mat`, whose window starts at volume 2: the measurement vectors
/// and the rejections are the hand values.
#[test]
fn hand_made_detections_give_the_hand_measurement_vector() {
    let f = Formulation::load("lab-2mat").unwrap();
    let calib = Calibration::from_formulation(&f);
    let (frames, rej) = read_log(&fixture("hand-lab2-belt.jsonl"), Format::Jsonl, None, &calib, f.belt.step_s).unwrap();
    assert_eq!(rej.total(), 0, "{:?}", rej.messages);
    assert_eq!(frames.len(), 2);
    assert_eq!((frames[0].detections.len(), frames[1].detections.len()), (7, 1));
    let space = lcv::perception::MeasurementSpace::from_formulation(&f);
    assert_eq!((space.first, space.lambda, space.len()), (2, 8, 16));
    let want: [[f64; 16]; 2] = [
        [0.5, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.25],
        [0.08, 0.4, 0.4, 0.12, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    ];
    let mut rej = Rejections::default();
    for (k, (frame, want)) in frames.iter().zip(&want).enumerate() {
        let mut z = vec![0.0; space.len()];
        space.accumulate(frame, &mut z, &mut rej);
        for (j, (a, b)) in z.iter().zip(want).enumerate() {
            assert!((a - b).abs() < 1e-12, "frame {k} entry {j}: {a} vs {b} by hand");
        }
    }
    // Frame 1: one below the threshold, one unknown class; 5 + 1 boxes used.
    assert_eq!((rej.below_threshold, rej.unknown_class, rej.accepted), (1, 1, 6));
}
