//! Pinhole camera intrinsics.
//!
//! The principal point defaults to ((w-1)/2, (h-1)/2) because pixel centres sit at integer
//! coordinates; the focal length in pixels is f = (w/2) / tan(hfov/2). A camera-frame point
//! (X, Y, Z) with Z > 0 along the optical axis projects to (cx + f X/Z, cy + f Y/Z).

use serde::{Deserialize, Serialize};

use crate::error::DatasetError;

/// Pinhole intrinsics: image size, focal lengths and principal point, in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsics {
    pub width: usize,
    pub height: usize,
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
}

impl Intrinsics {
    /// Square-pixel camera from the image size and the horizontal field of view in degrees.
    pub fn from_hfov(width: usize, height: usize, hfov_deg: f64) -> Result<Self, DatasetError> {
        if width == 0 || height == 0 || width > crate::MAX_IMAGE_SIDE || height > crate::MAX_IMAGE_SIDE {
            return Err(DatasetError::invalid(
                "size",
                format!(
                    "{width}x{height}: each side must be 1..={}",
                    crate::MAX_IMAGE_SIDE
                ),
            ));
        }
        if !(hfov_deg > 0.0 && hfov_deg < 179.0) {
            return Err(DatasetError::invalid(
                "hfov_deg",
                format!("{hfov_deg}: must lie strictly between 0 and 179 degrees"),
            ));
        }
        let f = (width as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
        Ok(Self {
            width,
            height,
            fx: f,
            fy: f,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
        })
    }

    /// Horizontal field of view in degrees.
    #[must_use]
    pub fn hfov_deg(&self) -> f64 {
        (2.0 * ((self.width as f64 / 2.0) / self.fx).atan()).to_degrees()
    }

    /// Vertical field of view in degrees.
    #[must_use]
    pub fn vfov_deg(&self) -> f64 {
        (2.0 * ((self.height as f64 / 2.0) / self.fy).atan()).to_degrees()
    }

    /// Projects a camera-frame point; `None` when it is not in front of the camera.
    #[must_use]
    #[inline]
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        (p[2] > 0.0).then(|| [self.cx + self.fx * p[0] / p[2], self.cy + self.fy * p[1] / p[2]])
    }

    /// The camera-frame ray (X/Z, Y/Z, 1) through image point (x, y).
    #[must_use]
    #[inline]
    pub fn ray(&self, x: f64, y: f64) -> [f64; 3] {
        [(x - self.cx) / self.fx, (y - self.cy) / self.fy, 1.0]
    }

    /// Whether an image point lies within the pixel-centre rectangle [-0.5, w-0.5) x [-0.5, h-0.5).
    #[must_use]
    #[inline]
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= -0.5 && y >= -0.5 && x < self.width as f64 - 0.5 && y < self.height as f64 - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speed_paper_camera_has_f_about_1109() {
        let cam = Intrinsics::from_hfov(1280, 720, 60.0).unwrap();
        assert!((cam.fx - 1108.51).abs() < 0.01, "{}", cam.fx);
        assert!((cam.hfov_deg() - 60.0).abs() < 1e-9);
        assert_eq!(cam.cx, 639.5);
    }

    #[test]
    fn project_inverts_ray() {
        let cam = Intrinsics::from_hfov(640, 480, 62.0).unwrap();
        let r = cam.ray(100.25, 37.5);
        let p = cam.project([r[0] * 4.0, r[1] * 4.0, 4.0]).unwrap();
        assert!((p[0] - 100.25).abs() < 1e-9 && (p[1] - 37.5).abs() < 1e-9);
        assert!(cam.project([0.0, 0.0, -1.0]).is_none());
    }

    #[test]
    fn rejects_impossible_cameras() {
        assert!(Intrinsics::from_hfov(0, 10, 60.0).is_err());
        assert!(Intrinsics::from_hfov(16385, 10, 60.0).is_err());
        assert!(Intrinsics::from_hfov(10, 10, 0.0).is_err());
        assert!(Intrinsics::from_hfov(10, 10, 180.0).is_err());
    }
}
