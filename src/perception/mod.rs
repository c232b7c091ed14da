//! Perception: the camera that watches a window of control volumes, its detections, the
//! calibration between pixels and the belt, detection logs (JSON Lines, COCO, YOLO), and
//! the measurement vector of DESIGN.md section 4.
//!
//! Coordinates on the belt: `along` (m from the infeed) and `across` (m from one edge).
//! A box is `[x, y, w, h]`: its low corner and its size, in metres on the belt or in
//! pixels in the image (`u` right, `v` down), as detectors report them.

mod calibration;
mod camera;
pub mod formats;
mod measurement;

pub use calibration::{Calibration, Homography};
pub use camera::Camera;
pub use measurement::{ClassMap, MeasurementSpace};

use serde::{Deserialize, Serialize};

/// Which coordinates a frame's boxes are in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Coords {
    /// Metres on the belt (`along`, `across`).
    Belt,
    /// Pixels in the image.
    #[default]
    Pixel,
}

/// One detection as a detector reports it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Detector class id (mapped to a material by the [`ClassMap`]).
    pub class: u32,
    /// Confidence in `[0, 1]`.
    pub score: f64,
    /// Box `[x, y, w, h]` in the frame's coordinates (m or px).
    pub bbox: [f64; 4],
}

/// One camera frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Frame number (image id).
    pub frame: u64,
    /// Time the frame was taken (s from the start of the run): it shows the belt after the
    /// step that ends at this time.
    pub time_s: f64,
    /// Coordinates of the boxes.
    #[serde(default)]
    pub coords: Coords,
    /// Belt speed reported with the frame (m/s), if the log carries it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_m_s: Option<f64>,
    /// The detections.
    pub detections: Vec<Detection>,
}

/// Why a detection or frame was not used.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Reject {
    /// A NaN, infinite, zero or negative box coordinate, or a score not in `[0, 1]`.
    BadBox,
    /// A class id not in the class map.
    UnknownClass,
    /// A box (partly) outside the image, or wholly off the belt.
    OutsideImage,
    /// A frame not after the previous one, or at a negative or non-finite time.
    OutOfOrder,
    /// A line or record that could not be parsed (truncated file, bad JSON).
    Malformed,
    /// An update the filter refused (not positive definite, non-finite gain).
    Numerical,
}

/// Counts of what was not used, and why; the first messages name frame and detection.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Rejections {
    /// Boxes with NaN, infinite, zero or negative entries, or a score not in `[0, 1]`.
    pub bad_box: usize,
    /// Detections of a class the class map does not know.
    pub unknown_class: usize,
    /// Boxes outside the image (or off the belt).
    pub outside_image: usize,
    /// Frames out of time order or at a negative or non-finite time (skipped whole).
    pub out_of_order: usize,
    /// Lines or records that could not be parsed.
    pub malformed: usize,
    /// Filter updates refused for numerical reasons.
    pub numerical: usize,
    /// Detections below the score threshold (not an error; dropped).
    pub below_threshold: usize,
    /// Detections of a class mapped to no material (ignored).
    pub unmapped: usize,
    /// Detections used.
    pub accepted: usize,
    /// The first [`Rejections::MAX_MESSAGES`] messages.
    pub messages: Vec<String>,
}

impl Rejections {
    /// Most messages kept.
    pub const MAX_MESSAGES: usize = 50;

    /// Counts one rejection of `kind` with its message.
    pub fn reject(&mut self, kind: Reject, message: impl FnOnce() -> String) {
        let c = match kind {
            Reject::BadBox => &mut self.bad_box,
            Reject::UnknownClass => &mut self.unknown_class,
            Reject::OutsideImage => &mut self.outside_image,
            Reject::OutOfOrder => &mut self.out_of_order,
            Reject::Malformed => &mut self.malformed,
            Reject::Numerical => &mut self.numerical,
        };
        *c += 1;
        if self.messages.len() < Self::MAX_MESSAGES {
            self.messages.push(message());
        }
    }

    /// Total rejections (errors only: not the threshold or unmapped classes).
    pub fn total(&self) -> usize {
        self.bad_box + self.unknown_class + self.outside_image + self.out_of_order + self.malformed + self.numerical
    }

    /// Adds the counts (and messages, up to the limit) of `other`.
    pub fn merge(&mut self, other: &Rejections) {
        self.bad_box += other.bad_box;
        self.unknown_class += other.unknown_class;
        self.outside_image += other.outside_image;
        self.out_of_order += other.out_of_order;
        self.malformed += other.malformed;
        self.numerical += other.numerical;
        self.below_threshold += other.below_threshold;
        self.unmapped += other.unmapped;
        self.accepted += other.accepted;
        for m in &other.messages {
            if self.messages.len() < Self::MAX_MESSAGES {
                self.messages.push(m.clone());
            }
        }
    }

    /// A one-line summary.
    pub fn summary(&self) -> String {
        format!(
            "accepted {}, below threshold {}, unmapped {}; rejected {}: bad box {}, unknown class {}, outside image {}, out of order {}, malformed {}, numerical {}",
            self.accepted,
            self.below_threshold,
            self.unmapped,
            self.total(),
            self.bad_box,
            self.unknown_class,
            self.outside_image,
            self.out_of_order,
            self.malformed,
            self.numerical
        )
    }
}
