//! Hand-computed measurement vectors (DESIGN.md section 4) and rejection of bad detections.

use approx::assert_abs_diff_eq;
use lcv::perception::{Calibration, ClassMap, Coords, Detection, Frame, Homography, MeasurementSpace, Rejections};

/// Two materials, 10 volumes of 0.25 m, window volumes 2..6 = [0.5, 1.5) m; pixels
/// `u = 200 (x - 0.5)`, `v = 200 y + 10` on a 200 x 220 image.
fn space() -> MeasurementSpace {
    let h = Homography::new([[200.0, 0.0, -100.0], [0.0, 200.0, 10.0], [0.0, 0.0, 1.0]]);
    MeasurementSpace {
        n: 2,
        m: 10,
        dx: 0.25,
        first: 2,
        lambda: 4,
        classes: ClassMap { entries: vec![(0, Some(0)), (1, Some(1)), (7, None)] },
        threshold: 0.5,
        calib: Calibration::new(h, 200.0, 220.0).unwrap(),
    }
}

fn belt_frame(dets: &[(u32, [f64; 4])]) -> Frame {
    Frame {
        frame: 1,
        time_s: 1.0,
        coords: Coords::Belt,
        speed_m_s: None,
        detections: dets.iter().map(|&(class, bbox)| Detection { class, score: 0.9, bbox }).collect(),
    }
}

fn z_of(sp: &MeasurementSpace, f: &Frame) -> (Vec<f64>, Rejections) {
    let mut z = vec![0.0; sp.len()];
    let mut rej = Rejections::default();
    sp.accumulate(f, &mut z, &mut rej);
    (z, rej)
}

#[test]
fn box_inside_one_volume_counts_one() {
    let sp = space();
    // along 0.55..0.70 lies in volume 2 = [0.5, 0.75): z^0_0 = 1.
    let (z, _) = z_of(&sp, &belt_frame(&[(0, [0.55, 0.3, 0.15, 0.1])]));
    for (a, want) in [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0].iter().enumerate() {
        assert_abs_diff_eq!(z[a], want, epsilon = 1e-12);
    }
}

#[test]
fn box_straddling_two_and_three_volumes() {
    let sp = space();
    // Material 1, along 0.70..0.80: 0.05 in volume 2, 0.05 in volume 3.
    let (z, _) = z_of(&sp, &belt_frame(&[(1, [0.70, 0.0, 0.10, 0.2])]));
    for (a, want) in [0.0, 0.0, 0.0, 0.0, 0.5, 0.5, 0.0, 0.0].iter().enumerate() {
        assert_abs_diff_eq!(z[a], want, epsilon = 1e-12);
    }
    // Material 0, along 0.70..1.05 (0.35 m): 0.05 / 0.25 / 0.05 in volumes 2, 3, 4.
    let (z, _) = z_of(&sp, &belt_frame(&[(0, [0.70, 0.0, 0.35, 0.2])]));
    for (a, want) in [1.0 / 7.0, 5.0 / 7.0, 1.0 / 7.0, 0.0].iter().enumerate() {
        assert_abs_diff_eq!(z[a], want, epsilon = 1e-12);
    }
    assert_abs_diff_eq!(z.iter().sum::<f64>(), 1.0, epsilon = 1e-12);
}

#[test]
fn box_half_outside_the_window_counts_half() {
    let sp = space();
    // along 0.40..0.60: only 0.50..0.60 is in view, half the box.
    let (z, _) = z_of(&sp, &belt_frame(&[(0, [0.40, 0.0, 0.20, 0.2])]));
    assert_abs_diff_eq!(z[0], 0.5, epsilon = 1e-12);
    assert_abs_diff_eq!(z.iter().sum::<f64>(), 0.5, epsilon = 1e-12);
    // along 1.40..1.60 at the far end: 0.1 of 0.2 in volume 5.
    let (z, _) = z_of(&sp, &belt_frame(&[(1, [1.40, 0.0, 0.20, 0.2])]));
    assert_abs_diff_eq!(z[7], 0.5, epsilon = 1e-12);
    assert_abs_diff_eq!(z.iter().sum::<f64>(), 0.5, epsilon = 1e-12);
}

#[test]
fn pixel_boxes_through_a_known_homography() {
    let sp = space();
    // Pixel [40, 30, 30, 40] -> along 0.5 + 40/200 = 0.70 .. 0.85, across 0.1 .. 0.3:
    // 0.05 / 0.15 in volume 2, 0.10 / 0.15 in volume 3.
    let mut f = belt_frame(&[(0, [40.0, 30.0, 30.0, 40.0])]);
    f.coords = Coords::Pixel;
    let (z, rej) = z_of(&sp, &f);
    assert_eq!(rej.accepted, 1);
    assert_abs_diff_eq!(z[0], 1.0 / 3.0, epsilon = 1e-12);
    assert_abs_diff_eq!(z[1], 2.0 / 3.0, epsilon = 1e-12);
    // The forward map gives the same pixel box back.
    let px = sp.calib.to_pixel.map_box([0.70, 0.1, 0.15, 0.2]).unwrap();
    for (a, b) in px.iter().zip([40.0, 30.0, 30.0, 40.0]) {
        assert_abs_diff_eq!(*a, b, epsilon = 1e-9);
    }
}

#[test]
fn bad_detections_are_counted_not_used() {
    let sp = space();
    let mut f = belt_frame(&[
        (0, [f64::NAN, 0.0, 0.1, 0.1]), // NaN box
        (0, [0.6, 0.0, -0.1, 0.1]),     // negative width
        (5, [0.6, 0.0, 0.1, 0.1]),      // unknown class
        (7, [0.6, 0.0, 0.1, 0.1]),      // class of no material
        (0, [5.0, 0.0, 0.1, 0.1]),      // off the 2.5 m belt
        (1, [0.6, 0.0, 0.1, 0.1]),      // good
    ]);
    f.detections[5].score = 0.9;
    let mut low = f.detections[5];
    low.score = 0.2;
    f.detections.push(low); // below threshold
    let (z, rej) = z_of(&sp, &f);
    assert_eq!((rej.bad_box, rej.unknown_class, rej.unmapped, rej.outside_image, rej.below_threshold, rej.accepted), (2, 1, 1, 1, 1, 1));
    assert!(rej.messages[0].contains("frame 1") && rej.messages[0].contains("detection 0"), "{:?}", rej.messages);
    assert!(z.iter().all(|v| v.is_finite()));
    assert_abs_diff_eq!(z.iter().sum::<f64>(), 1.0, epsilon = 1e-12);
    // A pixel box sticking out of the image.
    let mut p = belt_frame(&[(0, [190.0, 10.0, 30.0, 10.0])]);
    p.coords = Coords::Pixel;
    let (z, rej) = z_of(&sp, &p);
    assert_eq!(rej.outside_image, 1);
    assert_eq!(z.iter().sum::<f64>(), 0.0);
}
