//! Image derivatives: 3x3 Sobel and Scharr as OpenCV's `Sobel(..., ksize=3)` and `Scharr`
//! (unnormalised, reflect-101 border by default), computed as separable filters, and the
//! plain central-difference reference they are tested against.
//!
//! Sobel x is `[-1 0 1]` along x and `[1 2 1]` along y (Scharr: `[3 10 3]`); y swaps the
//! roles. On a linear ramp of slope `g` Sobel gives `8 g` and Scharr `32 g`.

use datasets::ImageF32;

use super::filter::{BorderMode, sep_filter};

/// Which 3x3 derivative kernel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DerivativeKernel {
    Sobel,
    Scharr,
}

impl DerivativeKernel {
    fn smoothing(self) -> [f32; 3] {
        match self {
            Self::Sobel => [1.0, 2.0, 1.0],
            Self::Scharr => [3.0, 10.0, 3.0],
        }
    }

    /// The factor by which the kernel's response exceeds the true gradient (8 or 32).
    #[must_use]
    pub fn gain(self) -> f32 {
        2.0 * self.smoothing().iter().sum::<f32>()
    }
}

const DIFF: [f32; 3] = [-1.0, 0.0, 1.0];

/// The x and y derivatives of `src`.
#[must_use]
pub fn gradients(src: &ImageF32, kernel: DerivativeKernel, border: BorderMode) -> (ImageF32, ImageF32) {
    let s = kernel.smoothing();
    (
        sep_filter(src, &DIFF, &s, border),
        sep_filter(src, &s, &DIFF, border),
    )
}

/// The plain per-pixel version of [`gradients`], for tests.
#[must_use]
pub fn gradients_reference(
    src: &ImageF32,
    kernel: DerivativeKernel,
    border: BorderMode,
) -> (ImageF32, ImageF32) {
    use super::filter::border_index;
    let (w, h) = src.dimensions();
    let s = kernel.smoothing();
    let p = |x: isize, y: isize| src.get(border_index(x, w, border), border_index(y, h, border));
    let gx = ImageF32::from_fn(w, h, |x, y| {
        let (x, y) = (x as isize, y as isize);
        (-1..=1)
            .map(|d: isize| s[(d + 1) as usize] * (p(x + 1, y + d) - p(x - 1, y + d)))
            .sum()
    });
    let gy = ImageF32::from_fn(w, h, |x, y| {
        let (x, y) = (x as isize, y as isize);
        (-1..=1)
            .map(|d: isize| s[(d + 1) as usize] * (p(x + d, y + 1) - p(x + d, y - 1)))
            .sum()
    });
    (gx, gy)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imgproc::filter::tests::noise_image;

    #[test]
    fn gradients_match_reference() {
        let img = noise_image(23, 17, 4);
        for k in [DerivativeKernel::Sobel, DerivativeKernel::Scharr] {
            let (fx, fy) = gradients(&img, k, BorderMode::Reflect101);
            let (sx, sy) = gradients_reference(&img, k, BorderMode::Reflect101);
            for (a, b) in fx
                .as_slice()
                .iter()
                .zip(sx.as_slice())
                .chain(fy.as_slice().iter().zip(sy.as_slice()))
            {
                assert!((a - b).abs() < 1e-2, "{k:?}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn ramp_gradient_has_the_kernel_gain() {
        let img = ImageF32::from_fn(12, 10, |x, y| 2.0 * x as f32 - 3.0 * y as f32);
        for k in [DerivativeKernel::Sobel, DerivativeKernel::Scharr] {
            let (gx, gy) = gradients(&img, k, BorderMode::Reflect101);
            assert!((gx.get(5, 5) - 2.0 * k.gain()).abs() < 1e-3);
            assert!((gy.get(5, 5) + 3.0 * k.gain()).abs() < 1e-3);
        }
    }
}
