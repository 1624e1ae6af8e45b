//! Gaussian pyramids as OpenCV's `pyrDown` / `buildPyramid`.
//!
//! `pyrDown` blurs with the 5x5 kernel `[1 4 6 4 1]^2 / 256` (reflect-101 border) and keeps
//! every second pixel; the output is `((w + 1) / 2, (h + 1) / 2)`. [`pyr_down`] computes the
//! blur only at the kept rows and columns (rayon over output rows); [`pyr_down_reference`]
//! blurs everything and subsamples, for tests.

use datasets::ImageF32;
use rayon::prelude::*;

use super::filter::{BorderMode, border_index, sep_filter};

const TAPS: [f32; 5] = [1.0 / 16.0, 4.0 / 16.0, 6.0 / 16.0, 4.0 / 16.0, 1.0 / 16.0];

/// One `pyrDown` step.
#[must_use]
pub fn pyr_down(src: &ImageF32) -> ImageF32 {
    let (w, h) = src.dimensions();
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    let mut out = ImageF32::new(dw, dh);
    if w == 0 || h == 0 {
        return out;
    }
    let b = BorderMode::Reflect101;
    let cols: Vec<[usize; 5]> = (0..dw)
        .map(|x| std::array::from_fn(|t| border_index((2 * x + t) as isize - 2, w, b)))
        .collect();
    out.as_mut_slice().par_chunks_mut(dw).enumerate().for_each_init(
        || vec![0.0f32; w],
        |column_sum, (y, dst)| {
            column_sum.fill(0.0);
            for (t, &k) in TAPS.iter().enumerate() {
                let row = src.row(border_index((2 * y + t) as isize - 2, h, b));
                for (c, &s) in column_sum.iter_mut().zip(row) {
                    *c += k * s;
                }
            }
            for (d, idx) in dst.iter_mut().zip(&cols) {
                *d = TAPS
                    .iter()
                    .zip(idx)
                    .map(|(&k, &i)| k * column_sum[i])
                    .sum::<f32>();
            }
        },
    );
    out
}

/// The plain version of [`pyr_down`], for tests.
#[must_use]
pub fn pyr_down_reference(src: &ImageF32) -> ImageF32 {
    let blurred = sep_filter(src, &TAPS, &TAPS, BorderMode::Reflect101);
    ImageF32::from_fn(src.width().div_ceil(2), src.height().div_ceil(2), |x, y| {
        blurred.get(2 * x, 2 * y)
    })
}

/// `levels + 1` images: the source and `levels` successive `pyrDown`s (OpenCV's
/// `buildPyramid(src, pyr, levels)`).
#[must_use]
pub fn build_pyramid(src: &ImageF32, levels: usize) -> Vec<ImageF32> {
    let mut pyr = vec![src.clone()];
    for _ in 0..levels {
        let next = pyr_down(pyr.last().expect("the pyramid starts with the source"));
        pyr.push(next);
    }
    pyr
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imgproc::filter::tests::noise_image;

    #[test]
    fn pyr_down_matches_reference() {
        for (w, h) in [(32, 24), (33, 25), (5, 3), (1, 1), (2, 7)] {
            let img = noise_image(w, h, 9);
            let fast = pyr_down(&img);
            let slow = pyr_down_reference(&img);
            assert_eq!(fast.dimensions(), (w.div_ceil(2), h.div_ceil(2)));
            for (a, b) in fast.as_slice().iter().zip(slow.as_slice()) {
                assert!((a - b).abs() < 1e-3, "{w}x{h}: {a} vs {b}");
            }
        }
    }

    #[test]
    fn pyramid_sizes_halve() {
        let pyr = build_pyramid(&noise_image(40, 30, 1), 3);
        let sizes: Vec<_> = pyr.iter().map(ImageF32::dimensions).collect();
        assert_eq!(sizes, vec![(40, 30), (20, 15), (10, 8), (5, 4)]);
    }
}
