//! Plain row-major images: 8-bit gray frames, 32-bit float images and depth maps.
//!
//! They are distinct newtypes so a depth map cannot be passed where an intensity image is
//! meant. Pixel (x, y) lives at index `y * width + x`; x is the column, y the row.

use crate::error::DatasetError;

macro_rules! plain_image {
    ($(#[$doc:meta])* $name:ident, $pixel:ty, $zero:expr) => {
        $(#[$doc])*
        #[derive(Clone, Debug, PartialEq)]
        pub struct $name {
            width: usize,
            height: usize,
            data: Vec<$pixel>,
        }

        impl $name {
            /// An image of the given size filled with zero.
            #[must_use]
            pub fn new(width: usize, height: usize) -> Self {
                Self { width, height, data: vec![$zero; width * height] }
            }

            /// An image filled with `value`.
            #[must_use]
            pub fn filled(width: usize, height: usize, value: $pixel) -> Self {
                Self { width, height, data: vec![value; width * height] }
            }

            /// This image's buffer as an image of `width` x `height`, for a caller that
            /// overwrites every pixel (a stream refilling last frame's buffers): no filling
            /// when the size is unchanged. Pixels keep whatever the buffer held (new ones are
            /// zero).
            #[must_use]
            pub fn reuse(mut self, width: usize, height: usize) -> Self {
                self.data.resize(width * height, $zero);
                self.width = width;
                self.height = height;
                self
            }

            /// Wraps row-major pixels; fails when `data.len() != width * height`.
            pub fn from_vec(width: usize, height: usize, data: Vec<$pixel>) -> Result<Self, DatasetError> {
                if data.len() != width * height {
                    return Err(DatasetError::invalid(
                        stringify!($name),
                        format!("{} pixels given for a {}x{} image", data.len(), width, height),
                    ));
                }
                Ok(Self { width, height, data })
            }

            /// Builds an image by evaluating `f(x, y)` at every pixel.
            #[must_use]
            pub fn from_fn(width: usize, height: usize, mut f: impl FnMut(usize, usize) -> $pixel) -> Self {
                let mut data = Vec::with_capacity(width * height);
                for y in 0..height {
                    for x in 0..width {
                        data.push(f(x, y));
                    }
                }
                Self { width, height, data }
            }

            /// Width in pixels.
            #[must_use]
            pub fn width(&self) -> usize { self.width }
            /// Height in pixels.
            #[must_use]
            pub fn height(&self) -> usize { self.height }
            /// (width, height).
            #[must_use]
            pub fn dimensions(&self) -> (usize, usize) { (self.width, self.height) }
            /// Row-major pixels.
            #[must_use]
            pub fn as_slice(&self) -> &[$pixel] { &self.data }
            /// Row-major pixels, mutable.
            pub fn as_mut_slice(&mut self) -> &mut [$pixel] { &mut self.data }
            /// Takes the pixel buffer.
            #[must_use]
            pub fn into_vec(self) -> Vec<$pixel> { self.data }

            /// The pixel at (x, y).
            ///
            /// # Panics
            /// When (x, y) is outside the image.
            #[must_use]
            #[inline]
            pub fn get(&self, x: usize, y: usize) -> $pixel {
                assert!(x < self.width && y < self.height, "pixel ({x}, {y}) outside {}x{}", self.width, self.height);
                self.data[y * self.width + x]
            }

            /// Sets the pixel at (x, y).
            ///
            /// # Panics
            /// When (x, y) is outside the image.
            #[inline]
            pub fn set(&mut self, x: usize, y: usize, value: $pixel) {
                assert!(x < self.width && y < self.height, "pixel ({x}, {y}) outside {}x{}", self.width, self.height);
                self.data[y * self.width + x] = value;
            }

            /// Row `y`.
            #[must_use]
            #[inline]
            pub fn row(&self, y: usize) -> &[$pixel] {
                &self.data[y * self.width..(y + 1) * self.width]
            }

            /// Row `y`, mutable.
            #[inline]
            pub fn row_mut(&mut self, y: usize) -> &mut [$pixel] {
                let w = self.width;
                &mut self.data[y * w..(y + 1) * w]
            }

            /// Rows as mutable chunks (for row-parallel filling).
            pub fn rows_mut(&mut self) -> std::slice::ChunksExactMut<'_, $pixel> {
                let w = self.width.max(1);
                self.data.chunks_exact_mut(w)
            }
        }
    };
}

plain_image!(
    /// An 8-bit gray frame, the input every method under test receives.
    GrayImage, u8, 0u8
);
plain_image!(
    /// A 32-bit float image (intermediate results, intensities in 0..=255 by convention).
    ImageF32, f32, 0.0f32
);
plain_image!(
    /// Depth along the optical axis in metres per pixel; `f32::INFINITY` where the ray meets
    /// nothing (sky).
    DepthMap, f32, 0.0f32
);

impl GrayImage {
    /// Converts to float intensities 0..=255.
    #[must_use]
    pub fn to_f32(&self) -> ImageF32 {
        ImageF32 {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&p| f32::from(p)).collect(),
        }
    }
}

impl ImageF32 {
    /// Rounds to 8 bits, clamping to 0..=255 (NaN becomes 0).
    #[must_use]
    pub fn to_gray(&self) -> GrayImage {
        GrayImage {
            width: self.width,
            height: self.height,
            // Half up by truncation: `f32::round` is a library call on baseline x86-64 and
            // this runs once per rendered pixel. A NaN stays NaN through the clamp and casts
            // to 0.
            data: self
                .data
                .iter()
                .map(|&p| (p.clamp(0.0, 255.0) + 0.5) as u8)
                .collect(),
        }
    }

    /// Bilinear sample at a real position; `None` outside the pixel-centre grid.
    #[must_use]
    pub fn sample_bilinear(&self, x: f32, y: f32) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0) || x > (self.width - 1) as f32 || y > (self.height - 1) as f32 {
            return None;
        }
        let x0 = (x.floor() as usize).min(self.width.saturating_sub(2));
        let y0 = (y.floor() as usize).min(self.height.saturating_sub(2));
        let fx = x - x0 as f32;
        let fy = y - y0 as f32;
        let x1 = (x0 + 1).min(self.width - 1);
        let y1 = (y0 + 1).min(self.height - 1);
        let p00 = self.get(x0, y0);
        let p10 = self.get(x1, y0);
        let p01 = self.get(x0, y1);
        let p11 = self.get(x1, y1);
        Some((p00 * (1.0 - fx) + p10 * fx) * (1.0 - fy) + (p01 * (1.0 - fx) + p11 * fx) * fy)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn from_vec_checks_length() {
        assert!(GrayImage::from_vec(3, 2, vec![0; 5]).is_err());
        let img = GrayImage::from_vec(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(img.get(2, 1), 6);
        assert_eq!(img.row(1), &[4, 5, 6]);
    }

    #[test]
    fn reuse_resizes_and_keeps_the_pixels() {
        let img = GrayImage::from_vec(3, 2, vec![1, 2, 3, 4, 5, 6]).unwrap();
        assert_eq!(img.clone().reuse(3, 2), img);
        let other = img.clone().reuse(2, 4);
        assert_eq!(other.dimensions(), (2, 4));
        assert_eq!(other.as_slice(), &[1, 2, 3, 4, 5, 6, 0, 0]);
        assert_eq!(img.reuse(1, 1).as_slice(), &[1]);
    }

    #[test]
    fn bilinear_interpolates_a_ramp_exactly() {
        let img = ImageF32::from_fn(5, 4, |x, y| 2.0 * x as f32 + 3.0 * y as f32);
        let v = img.sample_bilinear(1.25, 2.5).unwrap();
        assert!((v - (2.5 + 7.5)).abs() < 1e-5);
        assert_eq!(img.sample_bilinear(4.0, 3.0), Some(17.0));
        assert_eq!(img.sample_bilinear(-0.1, 1.0), None);
        assert_eq!(img.sample_bilinear(4.01, 1.0), None);
    }

    #[test]
    fn gray_round_trip_through_float() {
        let img = GrayImage::from_fn(7, 3, |x, y| (x * 30 + y) as u8);
        assert_eq!(img.to_f32().to_gray(), img);
    }

    #[test]
    fn to_gray_rounds_clamps_and_zeroes_nan() {
        let values = [
            -3.0,
            0.49,
            0.5,
            1.5,
            2.51,
            254.4,
            254.5,
            300.0,
            f32::NAN,
            f32::INFINITY,
        ];
        let img = ImageF32::from_fn(values.len(), 1, |x, _| values[x]);
        assert_eq!(img.to_gray().row(0), &[0, 0, 1, 2, 3, 254, 255, 255, 0, 255]);
    }
}
