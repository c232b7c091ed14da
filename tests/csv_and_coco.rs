//! CSV as external tools write it (byte-order mark, quoted fields, names with commas) and
//! COCO as annotation tools export it (a dataset document), plus the detection-log checks:
//! scores outside [0, 1], negative frame times, images without a time, frame-time maps with
//! a wrong header, and options that do not apply to the log's format.

use approx::assert_abs_diff_eq;
use lcv::formulation::Formulation;
use lcv::infeed::{read_csv_str, write_csv, InfeedSeries};
use lcv::perception::formats::{self, read_log, read_log_with, CocoRead, CocoTimes, Format, LogOptions};
use lcv::perception::{Calibration, Detection, Frame, MeasurementSpace, Rejections};

const EXE: &str = env!("CARGO_BIN_EXE_lcv");

fn fixture(name: &str) -> String {
    format!("{}/tests/fixtures/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("lcv-csvcoco-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d.join(name)
}

fn lcv(args: &[&str]) -> std::process::Output {
    std::process::Command::new(EXE).args(args).output().unwrap()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// `paper-3mat` with the material `pet` renamed `PET, clear`, written to `name`.
fn comma_formulation(name: &str, extra: &str) -> String {
    let text = std::fs::read_to_string(format!("{}/formulations/paper-3mat.toml", env!("CARGO_MANIFEST_DIR"))).unwrap();
    assert_eq!(text.matches("\"pet\"").count(), 3, "the renaming below expects three references to `pet`");
    let text = text.replace("\"pet\"", "\"PET, clear\"").replace("source = \"generated\"", extra);
    let path = tmp(name);
    std::fs::write(&path, text).unwrap();
    path.to_string_lossy().into_owned()
}

#[test]
fn a_material_with_a_comma_round_trips_through_lcv_infeed_and_the_recorded_reader() {
    let gen = comma_formulation("gen.toml", "source = \"generated\"");
    let out = tmp("pet-clear.csv");
    let o = lcv(&["infeed", "--formulation", &gen, "--hours", "0.01", "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert_eq!(text.lines().next().unwrap(), "time_s,hdpe,aluminium,\"PET, clear\"");
    // The values are the generator's, in physical units.
    let f = Formulation::load(&gen).unwrap();
    let steps = 36; // 0.01 h at 1 s
    let series = f.infeed_series(steps, f.seed).unwrap();
    let names: Vec<String> = f.materials.iter().map(|m| m.name.clone()).collect();
    assert_eq!(names[2], "PET, clear");
    let back = read_csv_str(&text, "pet-clear.csv", &names, f.infeed_scale(), steps, f.belt.step_s).unwrap();
    assert_eq!(back.steps(), steps);
    for (a, b) in back.values.iter().zip(&series.values) {
        assert_abs_diff_eq!(a, b, epsilon = 1e-12 * b.abs().max(1.0));
    }
    // A formulation whose infeed is that recorded CSV reproduces it.
    let rec = comma_formulation("rec.toml", "source = \"csv\"\ncsv = \"pet-clear.csv\"");
    let o = lcv(&["infeed", "--formulation", &rec, "--hours", "0.01", "--out", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let again = String::from_utf8(o.stdout).unwrap();
    assert_eq!(again.lines().next(), text.lines().next());
    for (a, b) in again.lines().skip(1).zip(text.lines().skip(1)) {
        let (a, b): (Vec<f64>, Vec<f64>) =
            (a.split(',').map(|c| c.parse().unwrap()).collect(), b.split(',').map(|c| c.parse().unwrap()).collect());
        for (x, y) in a.iter().zip(&b) {
            assert_abs_diff_eq!(x, y, epsilon = 1e-12 * y.abs().max(1.0));
        }
    }
}

#[test]
fn recorded_infeed_accepts_a_bom_and_quoted_fields_and_errors_name_file_line_column() {
    let mats = vec!["PET, clear".to_string(), "hdpe".to_string()];
    // Excel-style: BOM, CRLF, every field quoted.
    let text = "\u{feff}\"time_s\",\"hdpe\",\"PET, clear\"\r\n\"0\",\"1\",\"2\"\r\n\"2\",\"3\",\"4\"\r\n";
    let s = read_csv_str(text, "x.csv", &mats, 1.0, 3, 1.0).unwrap();
    assert_eq!(s, InfeedSeries { n: 2, values: vec![2.0, 1.0, 2.0, 1.0, 4.0, 3.0] });
    let e = read_csv_str("time_s,hdpe,\"PET, clear\"\n0,1,2\n1,1,lots\n", "x.csv", &mats, 1.0, 3, 1.0).unwrap_err();
    assert_eq!(e.to_string(), "x.csv: line 3, column `PET, clear`: `lots` is not a number");
    let e = read_csv_str("time_s,hdpe,PET\n0,1,2\n", "x.csv", &mats, 1.0, 3, 1.0).unwrap_err();
    assert!(e.to_string().starts_with("x.csv: header: no column `PET, clear`"), "{e}");
    // The writer quotes the name so that the reader finds it.
    let w = write_csv(&s, &mats, 1.0, 1.0);
    assert!(w.starts_with("time_s,\"PET, clear\",hdpe\n"), "{w}");
    assert_eq!(read_csv_str(&w, "w.csv", &mats, 1.0, 3, 1.0).unwrap(), s);
}

#[test]
fn controls_and_speed_profiles_read_as_tools_write_them() {
    // `lcv rollout --controls` with a BOM, CRLF and quoted cells scores like the library.
    let inst = tmp("inst.json");
    let o = lcv(&["snapshot", "--at-step", "200", "--out", inst.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let i = lcv::instance::Instance::from_json_str(&std::fs::read_to_string(&inst).unwrap(), "inst.json").unwrap();
    let u: Vec<f64> = (0..i.horizon).map(|k| if k < 10 { -0.05 } else { 0.01 }).collect();
    let mut text = String::from("\u{feff}\"step\",\"u\"\r\n");
    for (k, v) in u.iter().enumerate() {
        text += &format!("{k},\"{v}\"\r\n");
    }
    let controls = tmp("u.csv");
    std::fs::write(&controls, &text).unwrap();
    let o = lcv(&["rollout", "--instance", inst.to_str().unwrap(), "--controls", controls.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let want = i.score(&u, &mut lcv::model::Workspace::new(&i.model));
    assert_abs_diff_eq!(v["total"].as_f64().unwrap(), want, epsilon = 1e-12);
    std::fs::write(&controls, "step,u\n0,0.5\n1,\n").unwrap();
    let o = lcv(&["rollout", "--instance", inst.to_str().unwrap(), "--controls", controls.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("u.csv: line 3, column `u`: `` is not a number"), "{}", stderr(&o));
    std::fs::write(&controls, "step,v\n0,0.5\n").unwrap();
    let o = lcv(&["rollout", "--instance", inst.to_str().unwrap(), "--controls", controls.to_str().unwrap()]);
    assert!(stderr(&o).contains("u.csv: header: no column `u` (found `step,v`)"), "{}", stderr(&o));
    // `lcv simulate --speed-profile` with a BOM and quoted cells runs at those speeds.
    let p = tmp("speeds.csv");
    std::fs::write(&p, "\u{feff}\"time_s\",\"speed_m_s\"\r\n0,\"0.25\"\r\n").unwrap();
    let o = lcv(&["simulate", "--hours", "0.01", "--speed-profile", p.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_abs_diff_eq!(v["average_speed_m_s"].as_f64().unwrap(), 0.25, epsilon = 1e-12);
    std::fs::write(&p, "time_s,speed_m_s\n0,0.25\n5,fast\n").unwrap();
    let o = lcv(&["simulate", "--hours", "0.01", "--speed-profile", p.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("line 3, column `speed_m_s`: `fast` is not a number"), "{}", stderr(&o));
}

/// The committed JSON Lines fixture with every score set to 1 (a dataset's annotations
/// have no score) and no belt speed.
fn jsonl_frames_score_one() -> Vec<Frame> {
    let f = Formulation::load("paper-3mat").unwrap();
    let calib = Calibration::from_formulation(&f);
    let (mut frames, rej) = read_log(&fixture("paper3-items.jsonl"), Format::Jsonl, None, &calib, 1.0).unwrap();
    assert_eq!(rej.total(), 0);
    frames.iter_mut().flat_map(|fr| fr.detections.iter_mut()).for_each(|d| d.score = 1.0);
    // The export carries no belt speed either.
    frames.iter_mut().for_each(|fr| fr.speed_m_s = None);
    frames
}

#[test]
fn a_coco_dataset_export_reads_as_the_same_frames() {
    // tests/fixtures/coco-export/export.json: the frames of paper3-items.jsonl as an
    // annotation tool exports them: `info`, `licenses`, images listed newest first with
    // ids 101.. and file names, categories 1 `PET`, 2 `Aluminium`, 3 `hdpe` (materials
    // pet = class 2, aluminium = 1, hdpe = 0), 4 `glass` (no material), annotations with
    // segmentation, area, iscrowd and attributes, no score; times in export.times.csv
    // (BOM, CRLF, `file_name,time_s`, quoted file names with a space).
    let f = Formulation::load("paper-3mat").unwrap();
    let calib = Calibration::from_formulation(&f);
    let classes = f.camera_classes();
    let times = fixture("coco-export/export.times.csv");
    let opts = LogOptions { frame_times: Some(&times), image_id_times: false, classes: &classes, calib: &calib, dt: 1.0 };
    let (doc, rej) = read_log_with(&fixture("coco-export/export.json"), Format::Coco, &opts).unwrap();
    let want = jsonl_frames_score_one();
    assert_eq!(doc.len(), want.len());
    for (a, b) in doc.iter().zip(&want) {
        assert_eq!(a.frame, b.frame + 100);
        assert_eq!(a.time_s, b.time_s);
        assert_eq!(a.detections, b.detections, "frame {}", a.frame);
    }
    // The `glass` box is an unknown class, named; nothing else is rejected.
    let space = MeasurementSpace::from_formulation(&f);
    let mut all = rej.clone();
    let mut z = vec![0.0; space.len()];
    for fr in &doc {
        space.accumulate(fr, &mut z, &mut all);
    }
    assert_eq!((rej.total(), rej.unknown_class), (1, 1));
    assert!(rej.messages[0].contains("category 4 `glass`"), "{:?}", rej.messages);
    assert_eq!(all.accepted, 147);

    // `lcv estimate` on the export (its times map found beside it) gives the estimate of
    // the JSON Lines log with scores 1.
    let jl = tmp("score-one.jsonl");
    std::fs::write(&jl, formats::write_jsonl(&want)).unwrap();
    let (o1, o2) = (tmp("est-doc.csv"), tmp("est-jsonl.csv"));
    let r = lcv(&["estimate", "--detections", &fixture("coco-export/export.json"), "--out", o1.to_str().unwrap()]);
    assert!(r.status.success(), "{}", stderr(&r));
    let r = lcv(&["estimate", "--detections", jl.to_str().unwrap(), "--out", o2.to_str().unwrap()]);
    assert!(r.status.success(), "{}", stderr(&r));
    assert_eq!(std::fs::read_to_string(&o1).unwrap(), std::fs::read_to_string(&o2).unwrap());
}

/// A small dataset document: images 7 and 9 (1280 x `h` px), one PET annotation each.
fn small_document(h: f64, time7: &str, time9: &str) -> String {
    format!(
        r#"{{"info": {{"year": 2024}}, "images": [{{"id": 7, "file_name": "a.png", "width": 1280, "height": {h}{time7}}}, {{"id": 9, "file_name": "b.png", "width": 1280, "height": {h}{time9}}}],
 "annotations": [{{"id": 1, "image_id": 7, "category_id": 5, "bbox": [100, 50, 40, 20], "area": 800, "iscrowd": 0, "segmentation": [[100, 50, 140, 50, 140, 70, 100, 70]]}},
                 {{"id": 2, "image_id": 9, "category_id": 5, "bbox": [200, 60, 40, 20], "area": 800, "iscrowd": 0, "segmentation": {{"counts": [0, 5], "size": [{h}, 1280]}}}}],
 "categories": [{{"id": 5, "name": "pet", "supercategory": "plastic"}}]}}"#
    )
}

#[test]
fn coco_image_times_come_from_the_map_the_document_or_image_ids_when_asked() {
    let f = Formulation::load("paper-3mat").unwrap();
    let calib = Calibration::from_formulation(&f);
    let classes = f.camera_classes();
    let px = Some((calib.width_px, calib.height_px));
    let h = calib.height_px;
    let read = |text: &str, times: CocoTimes| {
        let mut rej = Rejections::default();
        formats::read_coco(text, "d.json", &CocoRead { times, classes: &classes, image_px: px }, &mut rej)
    };
    let pet = |x: f64, y: f64| vec![Detection { class: 2, score: 1.0, bbox: [x, y, 40.0, 20.0] }];
    // Times in the image records.
    let fr = read(&small_document(h, r#", "time_s": 3.5"#, r#", "time_s": 2.0"#), CocoTimes::Document).unwrap();
    assert_eq!(fr.iter().map(|f| (f.frame, f.time_s)).collect::<Vec<_>>(), vec![(9, 2.0), (7, 3.5)]);
    assert_eq!((fr[0].detections.clone(), fr[1].detections.clone()), (pet(200.0, 60.0), pet(100.0, 50.0)));
    // A map by image id (BOM, quoted cells, extra column): it wins over the records.
    let map = "\u{feff}image_id,time_s,note\n\"7\",\"1.0\",x\n9,\"4\",\"y, z\"\n";
    let fr = read(&small_document(h, r#", "time_s": 3.5"#, ""), CocoTimes::Map(map, "t.csv")).unwrap();
    assert_eq!(fr.iter().map(|f| (f.frame, f.time_s)).collect::<Vec<_>>(), vec![(7, 1.0), (9, 4.0)]);
    // A map by file name; a file name with `NaN` in it stays a name, a bare NaN box is a bad box.
    let doc = small_document(h, "", "").replace("b.png", "NaN.png").replace("[200, 60, 40, 20]", "[NaN, 60, 40, 20]");
    let fr = read(&doc, CocoTimes::Map("file_name,time_s\n\"NaN.png\",1\na.png,2\n", "t.csv")).unwrap();
    assert_eq!(fr.iter().map(|f| (f.frame, f.time_s)).collect::<Vec<_>>(), vec![(9, 1.0), (7, 2.0)]);
    assert!(fr[0].detections[0].bbox[0].is_nan());
    // An image missing from the map is an error naming it and the map.
    let e = read(&small_document(h, "", ""), CocoTimes::Map("image_id,time_s\n7,1\n", "t.csv")).unwrap_err();
    assert!(e.to_string().contains("image 9 (`b.png`) is not in the frame-time map `t.csv`"), "{e}");
    // No time anywhere: an error naming the image, unless image_id * dt is asked for.
    let e = read(&small_document(h, r#", "time_s": 3.5"#, ""), CocoTimes::Document).unwrap_err();
    assert!(e.to_string().contains("image 9 (`b.png`) has no time"), "{e}");
    let fr = read(&small_document(h, "", ""), CocoTimes::ImageId(0.5)).unwrap();
    assert_eq!(fr.iter().map(|f| (f.frame, f.time_s)).collect::<Vec<_>>(), vec![(7, 3.5), (9, 4.5)]);
    // Same for a results array: an image missing from the map is an error.
    let results = r#"[{"image_id": 1, "category_id": 0, "bbox": [1, 2, 3, 4], "score": 0.9}, {"image_id": 2, "category_id": 0, "bbox": [1, 2, 3, 4], "score": 0.9}]"#;
    let e = read(results, CocoTimes::Map("image_id,time_s\n1,1\n", "t.csv")).unwrap_err();
    assert!(e.to_string().contains("image 2 is not in the frame-time map `t.csv`"), "{e}");
    let e = read(results, CocoTimes::Document).unwrap_err();
    assert!(e.to_string().contains("image 1 has no time"), "{e}");
    // Images of another size than the calibration's.
    let e = read(&small_document(h + 100.0, "", ""), CocoTimes::ImageId(1.0)).unwrap_err();
    assert!(e.to_string().contains("images[0] (id 7)"), "{e}");
    // An image or a category listed twice.
    let twice = small_document(h, "", "").replace(r#""id": 9, "file_name""#, r#""id": 7, "file_name""#);
    let e = read(&twice, CocoTimes::ImageId(1.0)).unwrap_err();
    assert!(e.to_string().contains("images[1]: id 7 appears twice"), "{e}");
    let twice =
        small_document(h, "", "").replace(r#""supercategory": "plastic"}"#, r#""supercategory": "plastic"}, {"id": 5, "name": "hdpe"}"#);
    let e = read(&twice, CocoTimes::ImageId(1.0)).unwrap_err();
    assert!(e.to_string().contains("categories[1]: id 5 appears twice"), "{e}");
    // A JSON object that is neither shape.
    let e = read(r#"{"frames": []}"#, CocoTimes::ImageId(1.0)).unwrap_err();
    assert!(e.to_string().contains("results array") && e.to_string().contains("dataset document"), "{e}");
}

#[test]
fn frame_time_maps_with_a_wrong_header_or_row_are_refused_naming_the_field() {
    let results = r#"[{"image_id": 1, "category_id": 0, "bbox": [1, 2, 3, 4], "score": 0.9}]"#;
    let read = |map: &str| {
        let mut rej = Rejections::default();
        formats::read_coco(results, "r.json", &CocoRead { times: CocoTimes::Map(map, "t.csv"), classes: &[], image_px: None }, &mut rej)
            .unwrap_err()
            .to_string()
    };
    assert_eq!(
        read("frame,time_s\n1,1\n"),
        "t.csv: header: no column `image_id` or `file_name` (found `frame,time_s`); expected `image_id,time_s`"
    );
    assert_eq!(read("image_id,t\n1,1\n"), "t.csv: header: no column `time_s` (found `image_id,t`)");
    assert_eq!(read("image_id,time_s\n1,-1e6\n"), "t.csv: line 2, column `time_s`: -1000000 s is negative");
    assert_eq!(read("image_id,time_s\n1,NaN\n"), "t.csv: line 2, column `time_s`: NaN is not finite");
    assert_eq!(read("image_id,time_s\n1,1\n1,2\n"), "t.csv: line 3, column `image_id`: `1` is listed twice");
    assert_eq!(read("image_id,time_s\nx,1\n"), "t.csv: line 2, column `image_id`: `x` is not an image id (an integer >= 0)");
    // A YOLO times.csv too: wrong header, or a label file it does not list.
    let f = Formulation::load("paper-3mat").unwrap();
    let calib = Calibration::from_formulation(&f);
    let dir = tmp("yolo");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("frame_000001.txt"), "0 0.5 0.5 0.1 0.1 0.9\n").unwrap();
    std::fs::write(dir.join("frame_000002.txt"), "0 0.5 0.5 0.1 0.1 0.9\n").unwrap();
    std::fs::write(dir.join("times.csv"), "name,time_s\nframe_000001.txt,1\n").unwrap();
    let e = read_log(dir.to_str().unwrap(), Format::Yolo, None, &calib, 1.0).unwrap_err();
    assert!(e.to_string().ends_with("times.csv: header: no column `file` (found `name,time_s`)"), "{e}");
    std::fs::write(dir.join("times.csv"), "file,time_s\nframe_000001.txt,1\n").unwrap();
    let e = read_log(dir.to_str().unwrap(), Format::Yolo, None, &calib, 1.0).unwrap_err();
    assert!(e.to_string().contains("no row for label file `frame_000002.txt`"), "{e}");
}

#[test]
fn scores_outside_0_1_and_negative_frame_times_are_rejected_naming_the_field() {
    let f = Formulation::load("paper-3mat").unwrap();
    let calib = Calibration::from_formulation(&f);
    let log = tmp("bad-values.jsonl");
    std::fs::write(
        &log,
        concat!(
            "{\"frame\": 1, \"time_s\": -1e6, \"detections\": [{\"class\": 0, \"score\": 0.9, \"bbox\": [100, 100, 40, 20]}]}\n",
            "{\"frame\": 2, \"time_s\": 2.0, \"detections\": [{\"class\": 0, \"score\": 7.5, \"bbox\": [100, 100, 40, 20]}, {\"class\": 0, \"score\": 0.9, \"bbox\": [100, 100, 40, 20]}]}\n",
        ),
    )
    .unwrap();
    let (frames, mut rej) = read_log(log.to_str().unwrap(), Format::Jsonl, None, &calib, 1.0).unwrap();
    assert_eq!(frames.iter().map(|f| f.frame).collect::<Vec<_>>(), vec![2]);
    assert_eq!(rej.out_of_order, 1);
    assert!(rej.messages[0].contains("frame 1: time_s = -1000000 s"), "{:?}", rej.messages);
    let space = MeasurementSpace::from_formulation(&f);
    let mut z = vec![0.0; space.len()];
    assert_eq!(space.accumulate(&frames[0], &mut z, &mut rej), 1);
    assert_eq!(rej.bad_box, 1);
    assert!(rej.messages[1].contains("frame 2 (t = 2 s), detection 0: score 7.5 is outside [0, 1]"), "{:?}", rej.messages);
}

#[test]
fn options_that_do_not_apply_to_the_log_are_refused_naming_the_option() {
    let jsonl = fixture("paper3-items.jsonl");
    let times = fixture("paper3-items.coco.times.csv");
    let o = lcv(&["estimate", "--detections", &jsonl, "--frame-times", &times, "--out", "-"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--frame-times: applies to COCO logs only"), "{}", stderr(&o));
    let o = lcv(&["estimate", "--detections", &fixture("paper3-items-yolo"), "--image-id-times", "--out", "-"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--image-id-times: applies to COCO logs only"), "{}", stderr(&o));
    let coco = tmp("belt.json");
    let o = lcv(&[
        "simulate",
        "--plant",
        "items",
        "--hours",
        "0.002",
        "--estimate",
        "--detections-out",
        coco.to_str().unwrap(),
        "--log-format",
        "coco",
        "--belt-coords",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--belt-coords: applies to a `--detections-out` log in JSON Lines only"), "{}", stderr(&o));
    assert!(!coco.exists());
    // A COCO log whose images have no time: refused unless `--image-id-times` asks for id * dt.
    let results = tmp("no-times.json");
    std::fs::write(&results, r#"[{"image_id": 3, "category_id": 0, "bbox": [100, 100, 40, 20], "score": 0.9}]"#).unwrap();
    let o = lcv(&["estimate", "--detections", results.to_str().unwrap(), "--out", "-"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("image 3 has no time"), "{}", stderr(&o));
    let o = lcv(&["estimate", "--detections", results.to_str().unwrap(), "--image-id-times", "--out", "-"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout).lines().count(), 1 + 3, "image 3 at 3 s: three steps");
}

#[test]
fn estimate_output_quotes_a_material_name_with_a_comma() {
    let gen = comma_formulation("est.toml", "source = \"generated\"");
    let out = tmp("est-comma.csv");
    let o = lcv(&["estimate", "--formulation", &gen, "--detections", &fixture("paper3-items.jsonl"), "--out", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    let header = text.lines().next().unwrap();
    let f = Formulation::load(&gen).unwrap();
    let m = f.belt.volumes;
    // step,time_s,speed_m_s,frames, then x and sd per material and volume, then infeed per material.
    let cols = lcv::csvio::Table::parse(&text, "est", "").unwrap();
    assert_eq!(cols.header.len(), 4 + 2 * 3 * m + 3);
    assert_eq!(cols.header[4 + 2 * m], "x_PET, clear_0");
    assert!(header.contains(",\"x_PET, clear_0\","), "{header}");
    assert_eq!(cols.header.last().unwrap(), "infeed_PET, clear");
    assert!(cols.rows.iter().all(|(_, r)| r.len() == cols.header.len()));
}
