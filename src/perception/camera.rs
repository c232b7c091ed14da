//! The simulated camera: per frame, detections of the items in its window with box
//! jitter, misses, false positives, class confusion and scores, in belt or pixel
//! coordinates.
//!
//! On a plant without items (the LCV plant) the camera follows `[camera] lcv_model`:
//! `quantities` (default) measures the binned quantities of the window directly with
//! Gaussian noise of variance `R` (the filter's own measurement model, so a filter test on
//! the LCV plant is exact); `items` synthesises items from the binned state (per volume
//! and material `floor(x/q)` items plus one with probability `frac(x/q)`, centres uniform
//! in the volume) and detects them like real ones.

use super::{Coords, Detection, Frame, MeasurementSpace};
use crate::formulation::{CameraSpec, EstimationSpec, Formulation, LcvCameraModel};
use crate::plant::items::poisson;
use crate::plant::{Item, Plant};
use crate::rng::Stream;

/// A simulated camera over a formulation's window.
#[derive(Clone, Debug)]
pub struct Camera {
    space: MeasurementSpace,
    spec: CameraSpec,
    noise: EstimationSpec,
    sizes: Vec<(f64, f64, f64, f64)>,
    belt_w: f64,
    confusion_cum: Vec<Vec<f64>>,
    rng: Stream,
    synth: Vec<Item>,
    bin: Vec<f64>,
}

impl Camera {
    /// The camera of formulation `f`; its random draws come from `seed`.
    pub fn new(f: &Formulation, seed: u64) -> Self {
        let n = f.materials.len();
        let spec = f.camera_spec();
        let confusion =
            spec.confusion.clone().unwrap_or_else(|| (0..n).map(|i| (0..n).map(|j| f64::from(u8::from(i == j))).collect()).collect());
        let confusion_cum = confusion
            .iter()
            .map(|row| {
                let mut acc = 0.0;
                row.iter()
                    .map(|p| {
                        acc += p;
                        acc
                    })
                    .collect()
            })
            .collect();
        Camera {
            space: MeasurementSpace::from_formulation(f),
            noise: f.estimation_spec(),
            sizes: (0..n).map(|i| f.item_size(i)).collect(),
            belt_w: f.items_spec().belt_width_m,
            confusion_cum,
            rng: Stream::new(seed, "camera"),
            synth: Vec::new(),
            bin: vec![0.0; n * f.belt.volumes],
            spec,
        }
    }

    /// The measurement geometry (window, classes, calibration).
    pub fn space(&self) -> &MeasurementSpace {
        &self.space
    }

    /// Whether frames of `plant` are detections (items) rather than direct quantities.
    pub fn sees_items(&self, plant: &dyn Plant) -> bool {
        plant.items().is_some() || self.spec.lcv_model == LcvCameraModel::Items
    }

    /// Direct measurement of the window's binned quantities with noise of variance
    /// `measurement_var + measurement_var_per_unit * x` (the `quantities` model); `z` has
    /// length `n * lambda`.
    pub fn quantities(&mut self, plant: &dyn Plant, z: &mut [f64]) {
        plant.binned_state(&mut self.bin);
        let (m, first, lambda) = (self.space.m, self.space.first, self.space.lambda);
        for i in 0..self.space.n {
            for a in 0..lambda {
                let x = self.bin[i * m + first + a];
                let sd = (self.noise.measurement_var + self.noise.measurement_var_per_unit * x.max(0.0)).sqrt();
                z[i * lambda + a] = x + sd * self.rng.normal();
            }
        }
    }

    fn synthesise(&mut self, plant: &dyn Plant) {
        plant.binned_state(&mut self.bin);
        self.synth.clear();
        let (m, dx) = (self.space.m, self.space.dx);
        for i in 0..self.space.n {
            let (len, wid, _, q) = self.sizes[i];
            for j in self.space.first..self.space.first + self.space.lambda {
                let units = self.bin[i * m + j].max(0.0) / q;
                let count = units.floor() as usize + usize::from(self.rng.bernoulli(units.fract()));
                for _ in 0..count {
                    let along_m = (j as f64 + self.rng.uniform()) * dx;
                    let across_m = 0.5 * wid + (self.belt_w - wid).max(0.0) * self.rng.uniform();
                    self.synth.push(Item { material: i, along_m, across_m, length_m: len, width_m: wid, quantity: q });
                }
            }
        }
    }

    fn score(&mut self, mean: f64) -> f64 {
        (mean + self.spec.score_sd * self.rng.normal()).clamp(0.0, 1.0)
    }

    fn emit(&mut self, coords: Coords, class: u32, score: f64, belt: [f64; 4], out: &mut Frame) {
        let bbox = match coords {
            Coords::Belt => Some(belt),
            Coords::Pixel => self.space.calib.to_pixel.map_box(belt).and_then(|b| self.space.calib.clip(b)),
        };
        if let Some(bbox) = bbox {
            out.detections.push(Detection { class, score, bbox });
        }
    }

    /// One frame of `plant` into `out` (cleared first): every item whose footprint
    /// overlaps the window is detected unless missed, with a confused class, jittered box
    /// and a score; then the false positives. Pixel boxes are clipped to the image.
    pub fn frame(&mut self, plant: &dyn Plant, frame_no: u64, time_s: f64, coords: Coords, out: &mut Frame) {
        out.frame = frame_no;
        out.time_s = time_s;
        out.coords = coords;
        out.speed_m_s = None;
        out.detections.clear();
        let synth = plant.items().is_none();
        if synth {
            self.synthesise(plant);
        }
        let (w0, w1) = self.space.window_m();
        let count = if synth { self.synth.len() } else { plant.items().map_or(0, <[Item]>::len) };
        for k in 0..count {
            let it = if synth { self.synth[k] } else { plant.items().expect("items")[k] };
            let (a, b) = (it.along_m - 0.5 * it.length_m, it.along_m + 0.5 * it.length_m);
            if b <= w0 || a >= w1 || self.rng.bernoulli(self.spec.miss_rate) {
                continue;
            }
            let u = self.rng.uniform();
            let row = &self.confusion_cum[it.material];
            let reported = row.iter().position(|&c| u < c).unwrap_or(row.len() - 1);
            let s = self.spec.box_jitter;
            let (c0, c1) = (it.across_m - 0.5 * it.width_m, it.across_m + 0.5 * it.width_m);
            let jit = |lo: f64, hi: f64, size: f64, rng: &mut Stream| {
                let (x0, x1) = (lo + s * size * rng.normal(), hi + s * size * rng.normal());
                let (x0, x1) = (x0.min(x1), x0.max(x1));
                (x0, (x1 - x0).max(1e-3 * size))
            };
            let (x0, lx) = jit(a, b, it.length_m, &mut self.rng);
            let (y0, ly) = jit(c0, c1, it.width_m, &mut self.rng);
            let score = self.score(self.spec.score_true_mean);
            let class = self.space.classes.class_of(reported);
            self.emit(coords, class, score, [x0, y0, lx, ly], out);
        }
        let fps = poisson(&mut self.rng, self.spec.false_positives_per_frame);
        for _ in 0..fps {
            let i = self.rng.below(self.space.n);
            let (len, wid, _, _) = self.sizes[i];
            let along = w0 + (w1 - w0) * self.rng.uniform() - 0.5 * len;
            let across = (self.belt_w - wid).max(0.0) * self.rng.uniform();
            let score = self.score(self.spec.score_false_mean);
            let class = self.space.classes.class_of(i);
            self.emit(coords, class, score, [along, across, len, wid], out);
        }
    }
}
