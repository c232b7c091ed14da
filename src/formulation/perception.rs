//! Formulation sections of perception and estimation: `[items]` (the item-level plant),
//! `[camera]` (window, detector errors, calibration, class map) and `[estimation]` (the
//! Kalman filter's `Q`, `R` and infeed variance). All optional; documented with units in
//! `formulations/PERCEPTION.md`.

use serde::{Deserialize, Serialize};

use super::Formulation;
use crate::error::{Error, Result};

/// Which item a station picks first among those within its reach.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PickOrder {
    /// The item nearest the discharge first (it is about to leave).
    #[default]
    Exit,
    /// A uniformly random item within reach.
    Random,
}

/// Size of the items of one material.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ItemSize {
    /// Material name.
    pub material: String,
    /// Mean footprint length along the belt (m).
    pub length_m: f64,
    /// Mean footprint width across the belt (m).
    pub width_m: f64,
    /// Coefficient of variation of both dimensions (lognormal), default 0.
    #[serde(default)]
    pub size_cv: f64,
    /// Quantity one item carries in the formulation's unit (1 for `items`, its mass for `kg`).
    #[serde(default = "one")]
    pub quantity: f64,
}

fn one() -> f64 {
    1.0
}

/// `[items]`: the item-level plant.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ItemsSpec {
    /// Belt width (m); items land uniformly across it.
    #[serde(default = "default_belt_width")]
    pub belt_width_m: f64,
    /// Slip: each step an item moves `r dx (1 + slip_cv z)`, `z` standard normal (never backwards).
    #[serde(default)]
    pub slip_cv: f64,
    /// Which item within reach a station takes first.
    #[serde(default)]
    pub pick_order: PickOrder,
    /// Probability a pick attempt fails (the item stays, the attempt is spent).
    #[serde(default)]
    pub miss_probability: f64,
    /// Probability a pick takes an item of another material within reach instead.
    #[serde(default)]
    pub wrong_pick_probability: f64,
    /// Item sizes per material; a material not listed gets 0.1 m x 0.1 m, quantity 1.
    #[serde(default)]
    pub sizes: Vec<ItemSize>,
}

fn default_belt_width() -> f64 {
    1.0
}

impl Default for ItemsSpec {
    fn default() -> Self {
        ItemsSpec {
            belt_width_m: default_belt_width(),
            slip_cv: 0.0,
            pick_order: PickOrder::Exit,
            miss_probability: 0.0,
            wrong_pick_probability: 0.0,
            sizes: Vec::new(),
        }
    }
}

/// How the camera measures the LCV plant, which has quantities and no items.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LcvCameraModel {
    /// The binned quantities of the window plus Gaussian noise of the filter's `R`.
    #[default]
    Quantities,
    /// Items synthesised from the binned state (stochastic rounding per volume), then
    /// detected like real items.
    Items,
}

/// One detector class.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClassSpec {
    /// The detector's class id (`category_id` in COCO, first column in YOLO).
    pub id: u32,
    /// The detector's label.
    pub name: String,
    /// The material it stands for; none: detections of this class are ignored.
    #[serde(default)]
    pub material: Option<String>,
}

/// `[camera]`: the camera window, its detector's errors and its calibration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// First control volume in view.
    #[serde(default)]
    pub first_volume: usize,
    /// `lambda`: number of volumes in view; default the volumes upstream of the first station (at least 1).
    #[serde(default)]
    pub volumes: Option<usize>,
    /// Standard deviation of each box edge, relative to the box's size (jitter).
    #[serde(default = "default_jitter")]
    pub box_jitter: f64,
    /// Probability an item in view is not detected.
    #[serde(default = "default_miss")]
    pub miss_rate: f64,
    /// Mean number of false detections per frame (Poisson), uniform over the window.
    #[serde(default = "default_fp")]
    pub false_positives_per_frame: f64,
    /// Class confusion: row `i` gives the probabilities that an item of material `i` is
    /// reported as each material (rows sum to 1); default the identity.
    #[serde(default)]
    pub confusion: Option<Vec<Vec<f64>>>,
    /// Mean score of a true detection (clamped to [0, 1]).
    #[serde(default = "default_score_true")]
    pub score_true_mean: f64,
    /// Mean score of a false positive.
    #[serde(default = "default_score_false")]
    pub score_false_mean: f64,
    /// Standard deviation of scores.
    #[serde(default = "default_score_sd")]
    pub score_sd: f64,
    /// Detections scoring below this are dropped.
    #[serde(default = "default_threshold")]
    pub score_threshold: f64,
    /// Detector classes; default one per material, id = material index, name = material name.
    #[serde(default)]
    pub classes: Vec<ClassSpec>,
    /// Image width (px).
    #[serde(default = "default_width_px")]
    pub image_width_px: u32,
    /// Image height (px); default the belt width at the default scale.
    #[serde(default)]
    pub image_height_px: Option<u32>,
    /// Homography from belt coordinates `(along m, across m, 1)` to pixels `(u, v, w)`,
    /// row-major; default a top-down view scaling the window to the image width.
    #[serde(default)]
    pub homography: Option<[[f64; 3]; 3]>,
    /// Measurement model on the LCV plant.
    #[serde(default)]
    pub lcv_model: LcvCameraModel,
}

fn default_jitter() -> f64 {
    0.05
}
fn default_miss() -> f64 {
    0.05
}
fn default_fp() -> f64 {
    0.1
}
fn default_score_true() -> f64 {
    0.85
}
fn default_score_false() -> f64 {
    0.4
}
fn default_score_sd() -> f64 {
    0.1
}
fn default_threshold() -> f64 {
    0.5
}
fn default_width_px() -> u32 {
    1280
}

impl Default for CameraSpec {
    fn default() -> Self {
        toml::from_str("").expect("every camera field has a default")
    }
}

/// `[estimation]`: the Kalman filter's noise model (DESIGN.md section 4).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EstimationSpec {
    /// Process noise per volume and step, constant part (units^2).
    #[serde(default = "default_q0")]
    pub process_var: f64,
    /// Process noise per unit of estimated quantity in the volume (units^2 per unit): slip.
    #[serde(default = "default_q1")]
    pub process_var_per_unit: f64,
    /// Picking noise per unit picked, spread over the station's volumes (units^2 per unit).
    #[serde(default = "default_qp")]
    pub pick_var_per_unit: f64,
    /// Measurement noise per visible volume, constant part (units^2).
    #[serde(default = "default_r0")]
    pub measurement_var: f64,
    /// Measurement noise per unit of predicted quantity (units^2 per unit): counting noise.
    #[serde(default = "default_r1")]
    pub measurement_var_per_unit: f64,
    /// Variance of the transport interpolation per unit moved, times `f (1 - f)` at a
    /// fractional speed `r = s + f` (units^2 per unit): discrete items move whole, the
    /// model splits them between two volumes. Default 1.
    #[serde(default = "one")]
    pub interpolation_var: f64,
    /// Variance of the quantity entering a volume per unit entering (units^2 per unit):
    /// items arrive as a Poisson stream; default the item quantity of the material.
    #[serde(default)]
    pub infeed_var_per_unit: Option<f64>,
    /// Coefficient of variation of the true infeed around its forecast; default from the
    /// generator: `sqrt((1 + cv^2)(1 + drift_cv^2) - 1)`.
    #[serde(default)]
    pub infeed_cv: Option<f64>,
    /// Initial variance per volume (units^2); default 0: the belt starts known (empty).
    #[serde(default)]
    pub initial_var: f64,
    /// Project the estimate onto `x >= 0` after each update (default true).
    #[serde(default = "yes")]
    pub clamp_nonnegative: bool,
}

fn default_q0() -> f64 {
    0.001
}
fn default_q1() -> f64 {
    0.02
}
fn default_qp() -> f64 {
    0.1
}
fn default_r0() -> f64 {
    0.02
}
fn default_r1() -> f64 {
    0.1
}
fn yes() -> bool {
    true
}

impl Default for EstimationSpec {
    fn default() -> Self {
        toml::from_str("").expect("every estimation field has a default")
    }
}

/// Largest number of f64 values the Kalman filter may hold (400 MB), like
/// [`super::MAX_STATE_HORIZON`] for the MPC.
pub const MAX_FILTER_ENTRIES: usize = 50_000_000;

fn check(field: &str, v: f64, lo: f64, hi: f64) -> Result<()> {
    if v.is_finite() && v >= lo && v <= hi {
        Ok(())
    } else {
        Err(Error::invalid(field, format!("{v} is outside [{lo}, {hi}]")))
    }
}

impl Formulation {
    /// The `[items]` section or its defaults.
    pub fn items_spec(&self) -> ItemsSpec {
        self.items.clone().unwrap_or_default()
    }

    /// The `[camera]` section or its defaults.
    pub fn camera_spec(&self) -> CameraSpec {
        self.camera.clone().unwrap_or_default()
    }

    /// The `[estimation]` section or its defaults.
    pub fn estimation_spec(&self) -> EstimationSpec {
        self.estimation.clone().unwrap_or_default()
    }

    /// Item size (length m, width m, size cv, quantity) of material `i`.
    pub fn item_size(&self, i: usize) -> (f64, f64, f64, f64) {
        let name = &self.materials[i].name;
        match self.items.as_ref().and_then(|s| s.sizes.iter().find(|z| &z.material == name)) {
            Some(z) => (z.length_m, z.width_m, z.size_cv, z.quantity),
            None => (0.1, 0.1, 0.0, 1.0),
        }
    }

    /// Camera window `(first, lambda)` in volumes.
    pub fn camera_window(&self) -> (usize, usize) {
        let c = self.camera_spec();
        let m = self.belt.volumes;
        let lambda = c.volumes.unwrap_or_else(|| {
            let dx = self.dx_m();
            let first_station = self.stations.iter().map(|s| (s.start_m / dx + 1e-9).floor() as usize).min().unwrap_or(m);
            first_station.saturating_sub(c.first_volume).max(1)
        });
        (c.first_volume, lambda.min(m.saturating_sub(c.first_volume)).max(1))
    }

    /// Detector classes (the configured ones, or one per material).
    pub fn camera_classes(&self) -> Vec<ClassSpec> {
        let c = self.camera_spec();
        if c.classes.is_empty() {
            self.materials
                .iter()
                .enumerate()
                .map(|(i, m)| ClassSpec { id: i as u32, name: m.name.clone(), material: Some(m.name.clone()) })
                .collect()
        } else {
            c.classes
        }
    }

    /// Checks that the Kalman filter of this formulation fits [`MAX_FILTER_ENTRIES`]: its
    /// covariance has `materials x volumes^2` entries, its update `2 lambda^2 + 6 lambda
    /// volumes` more for a window of `lambda` volumes. Called before the filter is built
    /// (the MPC alone needs no covariance, so this is not part of [`Formulation::validate`]).
    pub fn check_filter_size(&self) -> Result<()> {
        let (n, m) = (self.materials.len(), self.belt.volumes);
        let (_, lambda) = self.camera_window();
        let size = n
            .saturating_mul(m)
            .saturating_mul(m)
            .saturating_add(lambda.saturating_mul(lambda).saturating_mul(2))
            .saturating_add(lambda.saturating_mul(m).saturating_mul(6));
        if size > MAX_FILTER_ENTRIES {
            return Err(Error::invalid(
                "belt.volumes",
                format!(
                    "the Kalman filter of {n} materials on {m} volumes needs {size} numbers, beyond the limit {MAX_FILTER_ENTRIES} \
                     (fewer volumes, or the truth observer)"
                ),
            ));
        }
        Ok(())
    }

    /// Checks `[items]`, `[camera]` and `[estimation]`; errors name the field.
    pub fn validate_perception(&self) -> Result<()> {
        let n = self.materials.len();
        if let Some(it) = &self.items {
            check("items.belt_width_m", it.belt_width_m, 1e-6, 1e3)?;
            check("items.slip_cv", it.slip_cv, 0.0, 10.0)?;
            check("items.miss_probability", it.miss_probability, 0.0, 1.0)?;
            check("items.wrong_pick_probability", it.wrong_pick_probability, 0.0, 1.0)?;
            for (k, z) in it.sizes.iter().enumerate() {
                let f = |x: &str| format!("items.sizes[{k}].{x}");
                if self.material_index(&z.material).is_none() {
                    return Err(Error::invalid(f("material"), format!("`{}` is not one of the materials", z.material)));
                }
                if it.sizes[..k].iter().any(|o| o.material == z.material) {
                    return Err(Error::invalid(f("material"), format!("`{}` has a size already (only the first would count)", z.material)));
                }
                check(&f("length_m"), z.length_m, 1e-6, self.belt.length_m)?;
                check(&f("width_m"), z.width_m, 1e-6, 1e3)?;
                check(&f("size_cv"), z.size_cv, 0.0, 2.0)?;
                check(&f("quantity"), z.quantity, 1e-12, 1e12)?;
            }
        }
        if let Some(c) = &self.camera {
            let m = self.belt.volumes;
            if c.first_volume >= m {
                return Err(Error::invalid("camera.first_volume", format!("{} is not a volume of 0..{m}", c.first_volume)));
            }
            if let Some(l) = c.volumes {
                if l == 0 || c.first_volume + l > m {
                    return Err(Error::invalid(
                        "camera.volumes",
                        format!("{l} volumes from {} do not fit in the belt's {m}", c.first_volume),
                    ));
                }
            }
            check("camera.box_jitter", c.box_jitter, 0.0, 1.0)?;
            check("camera.miss_rate", c.miss_rate, 0.0, 1.0)?;
            check("camera.false_positives_per_frame", c.false_positives_per_frame, 0.0, 1e4)?;
            for (name, v) in [
                ("camera.score_true_mean", c.score_true_mean),
                ("camera.score_false_mean", c.score_false_mean),
                ("camera.score_sd", c.score_sd),
                ("camera.score_threshold", c.score_threshold),
            ] {
                check(name, v, 0.0, 1.0)?;
            }
            if let Some(cm) = &c.confusion {
                if cm.len() != n {
                    return Err(Error::invalid("camera.confusion", format!("{} rows; one per material ({n}) is needed", cm.len())));
                }
                for (i, row) in cm.iter().enumerate() {
                    if row.len() != n {
                        return Err(Error::invalid(format!("camera.confusion[{i}]"), format!("{} entries; {n} are needed", row.len())));
                    }
                    for (j, &p) in row.iter().enumerate() {
                        check(&format!("camera.confusion[{i}][{j}]"), p, 0.0, 1.0)?;
                    }
                    let s: f64 = row.iter().sum();
                    if (s - 1.0).abs() > 1e-6 {
                        return Err(Error::invalid(format!("camera.confusion[{i}]"), format!("sums to {s}, not 1")));
                    }
                }
            }
            for (k, cl) in c.classes.iter().enumerate() {
                if c.classes[..k].iter().any(|o| o.id == cl.id) {
                    return Err(Error::invalid(format!("camera.classes[{k}].id"), format!("{} is used twice", cl.id)));
                }
                if let Some(mat) = &cl.material {
                    if self.material_index(mat).is_none() {
                        return Err(Error::invalid(
                            format!("camera.classes[{k}].material"),
                            format!("`{mat}` is not one of the materials"),
                        ));
                    }
                }
            }
            if c.image_width_px == 0 || c.image_height_px == Some(0) {
                return Err(Error::invalid("camera.image_width_px", "the image must have at least one pixel each way"));
            }
            if let Some(h) = &c.homography {
                if h.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(Error::invalid("camera.homography", "every entry must be a finite number"));
                }
                if crate::perception::Homography::new(*h).inverse().is_none() {
                    return Err(Error::invalid("camera.homography", "the matrix is singular"));
                }
            }
        }
        if let Some(e) = &self.estimation {
            for (name, v) in [
                ("estimation.process_var", e.process_var),
                ("estimation.process_var_per_unit", e.process_var_per_unit),
                ("estimation.pick_var_per_unit", e.pick_var_per_unit),
                ("estimation.measurement_var", e.measurement_var),
                ("estimation.measurement_var_per_unit", e.measurement_var_per_unit),
                ("estimation.initial_var", e.initial_var),
                ("estimation.interpolation_var", e.interpolation_var),
                ("estimation.infeed_var_per_unit", e.infeed_var_per_unit.unwrap_or(0.0)),
            ] {
                check(name, v, 0.0, 1e12)?;
            }
            if e.measurement_var <= 0.0 && e.measurement_var_per_unit <= 0.0 {
                return Err(Error::invalid("estimation.measurement_var", "must be positive (a zero R cannot be inverted)"));
            }
            if let Some(cv) = e.infeed_cv {
                check("estimation.infeed_cv", cv, 0.0, 100.0)?;
            }
        }
        Ok(())
    }
}
