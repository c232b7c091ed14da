//! Calibration: a 3x3 homography between belt coordinates and image pixels, and the image
//! size.

use crate::formulation::Formulation;

/// A plane-to-plane homography: `(u, v, w) = H (x, y, 1)`, the point `(u/w, v/w)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Homography {
    /// Row-major matrix.
    pub h: [[f64; 3]; 3],
}

impl Homography {
    /// From a row-major matrix.
    pub fn new(h: [[f64; 3]; 3]) -> Self {
        Homography { h }
    }

    /// Maps a point; `None` at the line at infinity (`w = 0`) or for non-finite input.
    pub fn apply(&self, x: f64, y: f64) -> Option<(f64, f64)> {
        let h = &self.h;
        let w = h[2][0] * x + h[2][1] * y + h[2][2];
        let u = (h[0][0] * x + h[0][1] * y + h[0][2]) / w;
        let v = (h[1][0] * x + h[1][1] * y + h[1][2]) / w;
        (w.abs() > 1e-300 && u.is_finite() && v.is_finite()).then_some((u, v))
    }

    /// The inverse homography, or `None` if singular.
    pub fn inverse(&self) -> Option<Homography> {
        let a = &self.h;
        let cof = |r0: usize, r1: usize, c0: usize, c1: usize| a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0];
        let c = [
            [cof(1, 2, 1, 2), -cof(0, 2, 1, 2), cof(0, 1, 1, 2)],
            [-cof(1, 2, 0, 2), cof(0, 2, 0, 2), -cof(0, 1, 0, 2)],
            [cof(1, 2, 0, 1), -cof(0, 2, 0, 1), cof(0, 1, 0, 1)],
        ];
        let det = a[0][0] * c[0][0] + a[0][1] * c[1][0] + a[0][2] * c[2][0];
        let scale = a.iter().flatten().map(|v| v.abs()).fold(0.0, f64::max).powi(3);
        if !(det.is_finite() && det.abs() > 1e-12 * scale.max(1e-300)) {
            return None;
        }
        Some(Homography { h: c.map(|row| row.map(|v| v / det)) })
    }

    /// The axis-aligned bounding box `[x, y, w, h]` of the image of box `b` (its four
    /// corners mapped); exact for a homography without rotation or perspective.
    pub fn map_box(&self, b: [f64; 4]) -> Option<[f64; 4]> {
        let (mut lo_x, mut lo_y, mut hi_x, mut hi_y) = (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
        for (x, y) in [(b[0], b[1]), (b[0] + b[2], b[1]), (b[0], b[1] + b[3]), (b[0] + b[2], b[1] + b[3])] {
            let (u, v) = self.apply(x, y)?;
            lo_x = lo_x.min(u);
            hi_x = hi_x.max(u);
            lo_y = lo_y.min(v);
            hi_y = hi_y.max(v);
        }
        Some([lo_x, lo_y, hi_x - lo_x, hi_y - lo_y])
    }
}

/// A camera calibration: belt-to-pixel homography, its inverse and the image size.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calibration {
    /// Belt (m) to pixel.
    pub to_pixel: Homography,
    /// Pixel to belt (m).
    pub to_belt: Homography,
    /// Image width (px).
    pub width_px: f64,
    /// Image height (px).
    pub height_px: f64,
}

impl Calibration {
    /// From a homography (belt to pixel) and the image size; `None` if it is singular.
    pub fn new(to_pixel: Homography, width_px: f64, height_px: f64) -> Option<Self> {
        Some(Calibration { to_belt: to_pixel.inverse()?, to_pixel, width_px, height_px })
    }

    /// The formulation's calibration: `[camera] homography`, or a top-down view whose image
    /// spans the window plus a margin of one and a half of the longest item each side, and
    /// the belt's width.
    pub fn from_formulation(f: &Formulation) -> Self {
        let c = f.camera_spec();
        let (first, lambda) = f.camera_window();
        let dx = f.dx_m();
        let belt_w = f.items_spec().belt_width_m;
        let margin = 1.5 * (0..f.materials.len()).map(|i| f.item_size(i).0).fold(0.0, f64::max);
        let start = first as f64 * dx - margin;
        let span = lambda as f64 * dx + 2.0 * margin;
        let width = c.image_width_px as f64;
        let scale = width / span;
        let h = c.homography.unwrap_or([[scale, 0.0, -start * scale], [0.0, scale, 0.0], [0.0, 0.0, 1.0]]);
        let height = c.image_height_px.map_or_else(|| (belt_w * scale).ceil(), f64::from);
        Calibration::new(Homography::new(h), width, height).expect("validated: the homography is invertible")
    }

    /// Whether pixel box `b` lies inside the image (half a pixel of tolerance).
    pub fn inside_image(&self, b: [f64; 4]) -> bool {
        b[0] >= -0.5 && b[1] >= -0.5 && b[0] + b[2] <= self.width_px + 0.5 && b[1] + b[3] <= self.height_px + 0.5
    }

    /// Clips pixel box `b` to the image; `None` if nothing is left.
    pub fn clip(&self, b: [f64; 4]) -> Option<[f64; 4]> {
        let (x0, y0) = (b[0].max(0.0), b[1].max(0.0));
        let (x1, y1) = ((b[0] + b[2]).min(self.width_px), (b[1] + b[3]).min(self.height_px));
        (x1 > x0 && y1 > y0).then_some([x0, y0, x1 - x0, y1 - y0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn inverse_round_trips_a_perspective_map() {
        let h = Homography::new([[400.0, 12.0, -80.0], [-5.0, 390.0, 30.0], [0.01, 0.02, 1.0]]);
        let inv = h.inverse().unwrap();
        for (x, y) in [(0.0, 0.0), (1.3, 0.4), (2.0, 0.9)] {
            let (u, v) = h.apply(x, y).unwrap();
            let (x2, y2) = inv.apply(u, v).unwrap();
            assert!((x - x2).abs() < 1e-12 && (y - y2).abs() < 1e-12);
        }
        assert!(Homography::new([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 0.0, 1.0]]).inverse().is_none());
    }
}
