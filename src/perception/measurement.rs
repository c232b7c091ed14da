//! The measurement vector of DESIGN.md section 4: `beta^i_j = sum_{w in W^i} area(w ∩ j) / area(w)`
//! over the `lambda` volumes in view, stacked material by material (size `n * lambda`).
//!
//! A control volume is a slab across the whole belt, so the share of a box in volume `j` is
//! the share of its length along the belt inside the slab; only the part inside the
//! camera window counts (a box half outside adds half).

use super::{Calibration, Coords, Detection, Frame, Reject, Rejections};
use crate::formulation::Formulation;

/// Ties detector class ids to materials.
#[derive(Clone, Debug, PartialEq)]
pub struct ClassMap {
    /// `(class id, material)`; a class without a material is ignored.
    pub entries: Vec<(u32, Option<usize>)>,
}

impl ClassMap {
    /// The formulation's `[camera] classes` (default one per material).
    pub fn from_formulation(f: &Formulation) -> Self {
        ClassMap { entries: f.camera_classes().iter().map(|c| (c.id, c.material.as_ref().and_then(|m| f.material_index(m)))).collect() }
    }

    /// The material of class `id`: `None` if the class is unknown, `Some(None)` if it maps
    /// to no material.
    pub fn material(&self, id: u32) -> Option<Option<usize>> {
        self.entries.iter().find(|(c, _)| *c == id).map(|(_, m)| *m)
    }

    /// The class id a detector reports for material `i` (the first class mapped to it).
    pub fn class_of(&self, i: usize) -> u32 {
        self.entries.iter().find(|(_, m)| *m == Some(i)).map_or(i as u32, |(c, _)| *c)
    }
}

/// Geometry of the measurement: window, volume length, classes, threshold, calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct MeasurementSpace {
    /// Materials `n`.
    pub n: usize,
    /// Volumes on the belt `m`.
    pub m: usize,
    /// Volume length (m).
    pub dx: f64,
    /// First volume in view.
    pub first: usize,
    /// `lambda`: volumes in view.
    pub lambda: usize,
    /// Class map.
    pub classes: ClassMap,
    /// Score threshold.
    pub threshold: f64,
    /// Pixel calibration.
    pub calib: Calibration,
}

impl MeasurementSpace {
    /// From a formulation's `[camera]` section.
    pub fn from_formulation(f: &Formulation) -> Self {
        let (first, lambda) = f.camera_window();
        MeasurementSpace {
            n: f.materials.len(),
            m: f.belt.volumes,
            dx: f.dx_m(),
            first,
            lambda,
            classes: ClassMap::from_formulation(f),
            threshold: f.camera_spec().score_threshold,
            calib: Calibration::from_formulation(f),
        }
    }

    /// Length `n * lambda` of `z`.
    pub fn len(&self) -> usize {
        self.n * self.lambda
    }

    /// Whether `z` is empty (never: a window has at least one volume).
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The window along the belt (m).
    pub fn window_m(&self) -> (f64, f64) {
        (self.first as f64 * self.dx, (self.first + self.lambda) as f64 * self.dx)
    }

    /// Adds the shares of a box of material `i` spanning `along0 .. along0 + length` (m)
    /// to `z`: `overlap(box, volume j) / length` for each volume `j` in view.
    pub fn add_box(&self, i: usize, along0: f64, length: f64, z: &mut [f64]) {
        let (w0, w1) = self.window_m();
        let (a, b) = (along0.max(w0), (along0 + length).min(w1));
        if b.is_nan() || b <= a || length.is_nan() || length <= 0.0 {
            return;
        }
        let j0 = ((a / self.dx) as usize).clamp(self.first, self.first + self.lambda - 1);
        let j1 = ((b / self.dx) as usize).clamp(self.first, self.first + self.lambda - 1);
        let row = &mut z[i * self.lambda..(i + 1) * self.lambda];
        for j in j0..=j1 {
            let lo = a.max(j as f64 * self.dx);
            let hi = b.min((j + 1) as f64 * self.dx);
            if hi > lo {
                row[j - self.first] += (hi - lo) / length;
            }
        }
    }

    /// Checks detection `d` of `frame` and gives its material and belt box `[along, across,
    /// length, width]` (m), `Ok(None)` if it is dropped without error (below the score
    /// threshold, class of no material), or the reason it is rejected.
    pub fn belt_box(&self, frame: &Frame, k: usize, d: &Detection, rej: &mut Rejections) -> Option<(usize, [f64; 4])> {
        let b = d.bbox;
        let here = || format!("frame {} (t = {} s), detection {k}", frame.frame, frame.time_s);
        if b.iter().any(|v| !v.is_finite()) || !(b[2] > 0.0 && b[3] > 0.0) || !d.score.is_finite() {
            rej.reject(Reject::BadBox, || format!("{}: box {:?} score {} is not finite and positive", here(), b, d.score));
            return None;
        }
        if !(0.0..=1.0).contains(&d.score) {
            rej.reject(Reject::BadBox, || format!("{}: score {} is outside [0, 1]", here(), d.score));
            return None;
        }
        let material = match self.classes.material(d.class) {
            None => {
                rej.reject(Reject::UnknownClass, || format!("{}: class {} is not in the class map", here(), d.class));
                return None;
            }
            Some(None) => {
                rej.unmapped += 1;
                return None;
            }
            Some(Some(i)) => i,
        };
        let belt = match frame.coords {
            Coords::Pixel => {
                if !self.calib.inside_image(b) {
                    rej.reject(Reject::OutsideImage, || {
                        format!("{}: box {:?} is outside the {}x{} image", here(), b, self.calib.width_px, self.calib.height_px)
                    });
                    return None;
                }
                match self.calib.to_belt.map_box(b) {
                    Some(bb) => bb,
                    None => {
                        rej.reject(Reject::OutsideImage, || format!("{}: box {:?} maps to infinity on the belt", here(), b));
                        return None;
                    }
                }
            }
            Coords::Belt => b,
        };
        let length = self.m as f64 * self.dx;
        if belt[0] >= length || belt[0] + belt[2] <= 0.0 {
            rej.reject(Reject::OutsideImage, || format!("{}: box {:?} is off the belt (0..{length} m)", here(), belt));
            return None;
        }
        if d.score < self.threshold {
            rej.below_threshold += 1;
            return None;
        }
        Some((material, belt))
    }

    /// Adds every usable detection of `frame` to `z` (length `n * lambda`, not cleared);
    /// counts the others in `rej`. Returns the number used.
    pub fn accumulate(&self, frame: &Frame, z: &mut [f64], rej: &mut Rejections) -> usize {
        let mut used = 0;
        for (k, d) in frame.detections.iter().enumerate() {
            if let Some((i, b)) = self.belt_box(frame, k, d, rej) {
                self.add_box(i, b[0], b[2], z);
                used += 1;
            }
        }
        rej.accepted += used;
        used
    }
}
