//! Separable linear filters with OpenCV's border modes, and Gaussian kernels computed as
//! OpenCV's `getGaussianKernel`.
//!
//! [`sep_filter`] filters rows first, then columns, like OpenCV's `sepFilter2D`; out-of-image
//! taps read the pixel chosen by the [`BorderMode`]. The optimised version pads one row into a
//! buffer and accumulates tap by tap over the whole row (a loop the compiler vectorises), with
//! rayon over rows; [`sep_filter_reference`] is the plain per-pixel version it is tested
//! against. Both are deterministic for any thread count (each output row is computed by one
//! task in a fixed order).

use datasets::ImageF32;
use rayon::prelude::*;

/// How a filter reads pixels outside the image (OpenCV's names; `|` marks the image edge).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum BorderMode {
    /// `aaa|abcd|ddd` (`BORDER_REPLICATE`).
    Replicate,
    /// `cba|abcd|dcb` (`BORDER_REFLECT`).
    Reflect,
    /// `dcb|abcd|cba` (`BORDER_REFLECT_101`, OpenCV's default for filters).
    #[default]
    Reflect101,
}

/// The in-image index that out-of-range index `i` reads along an axis of `n` pixels
/// (OpenCV's `borderInterpolate`). `n` must be at least 1.
#[must_use]
#[inline]
pub fn border_index(i: isize, n: usize, mode: BorderMode) -> usize {
    let n = n as isize;
    if (0..n).contains(&i) {
        return i as usize;
    }
    if n == 1 {
        return 0;
    }
    let mut i = i;
    match mode {
        BorderMode::Replicate => i.clamp(0, n - 1) as usize,
        BorderMode::Reflect | BorderMode::Reflect101 => {
            let delta = isize::from(mode == BorderMode::Reflect101);
            // Repeated reflection handles taps further out than the image is wide.
            while !(0..n).contains(&i) {
                if i < 0 {
                    i = -i - 1 + delta;
                } else {
                    i = n - 1 - (i - n) - delta;
                }
            }
            i as usize
        }
    }
}

/// OpenCV's `getGaussianKernel(ksize, sigma, CV_32F)`: for `sigma <= 0` and odd `ksize <= 7`
/// its fixed small kernels; otherwise `exp(-(i - (ksize-1)/2)^2 / (2 sigma^2))` normalised to
/// sum 1, with `sigma <= 0` replaced by `0.3 * ((ksize - 1) * 0.5 - 1) + 0.8`.
#[must_use]
pub fn gaussian_kernel(ksize: usize, sigma: f64) -> Vec<f32> {
    const SMALL: [&[f32]; 4] = [
        &[1.0],
        &[0.25, 0.5, 0.25],
        &[0.0625, 0.25, 0.375, 0.25, 0.0625],
        &[0.03125, 0.109375, 0.21875, 0.28125, 0.21875, 0.109375, 0.03125],
    ];
    if ksize % 2 == 1 && ksize <= 7 && sigma <= 0.0 {
        return SMALL[ksize / 2].to_vec();
    }
    let sigma = if sigma > 0.0 {
        sigma
    } else {
        ((ksize as f64 - 1.0) * 0.5 - 1.0) * 0.3 + 0.8
    };
    let scale = -0.5 / (sigma * sigma);
    let centre = (ksize as f64 - 1.0) * 0.5;
    let raw: Vec<f64> = (0..ksize)
        .map(|i| {
            let x = i as f64 - centre;
            (scale * x * x).exp()
        })
        .collect();
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|v| (v / sum) as f32).collect()
}

/// Filters one row: `dst[x] = sum_t kernel[t] * src[border(x + t - anchor)]`, using `padded`
/// as scratch (resized as needed).
pub fn filter_row(src: &[f32], kernel: &[f32], border: BorderMode, padded: &mut Vec<f32>, dst: &mut [f32]) {
    let n = src.len();
    let anchor = kernel.len() / 2;
    padded.clear();
    padded.extend((0..anchor).map(|i| src[border_index(i as isize - anchor as isize, n, border)]));
    padded.extend_from_slice(src);
    padded.extend((0..kernel.len() - 1 - anchor).map(|i| src[border_index((n + i) as isize, n, border)]));
    dst.fill(0.0);
    for (t, &k) in kernel.iter().enumerate() {
        for (d, &s) in dst.iter_mut().zip(&padded[t..t + n]) {
            *d += k * s;
        }
    }
}

/// Filters along columns: output row `y` is `sum_t kernel[t] * row(border(y + t - anchor))`.
fn filter_columns(src: &ImageF32, kernel: &[f32], border: BorderMode) -> ImageF32 {
    let (w, h) = src.dimensions();
    let anchor = kernel.len() / 2;
    let mut out = ImageF32::new(w, h);
    if w == 0 || h == 0 {
        return out;
    }
    out.as_mut_slice()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, dst)| {
            for (t, &k) in kernel.iter().enumerate() {
                let sy = border_index(y as isize + t as isize - anchor as isize, h, border);
                for (d, &s) in dst.iter_mut().zip(src.row(sy)) {
                    *d += k * s;
                }
            }
        });
    out
}

/// Separable filter: rows with `kernel_x`, then columns with `kernel_y` (anchors at the kernel
/// centres, `len / 2`), as OpenCV's `sepFilter2D`.
#[must_use]
pub fn sep_filter(src: &ImageF32, kernel_x: &[f32], kernel_y: &[f32], border: BorderMode) -> ImageF32 {
    let (w, h) = src.dimensions();
    let mut rows = ImageF32::new(w, h);
    if w == 0 || h == 0 {
        return rows;
    }
    rows.as_mut_slice()
        .par_chunks_mut(w)
        .enumerate()
        .for_each_init(Vec::new, |padded, (y, dst)| {
            filter_row(src.row(y), kernel_x, border, padded, dst);
        });
    filter_columns(&rows, kernel_y, border)
}

/// The plain per-pixel version of [`sep_filter`], for tests.
#[must_use]
pub fn sep_filter_reference(
    src: &ImageF32,
    kernel_x: &[f32],
    kernel_y: &[f32],
    border: BorderMode,
) -> ImageF32 {
    let (w, h) = src.dimensions();
    let ax = (kernel_x.len() / 2) as isize;
    let ay = (kernel_y.len() / 2) as isize;
    let rows = ImageF32::from_fn(w, h, |x, y| {
        let mut s = 0.0f32;
        for (t, &k) in kernel_x.iter().enumerate() {
            s += k * src.get(border_index(x as isize + t as isize - ax, w, border), y);
        }
        s
    });
    ImageF32::from_fn(w, h, |x, y| {
        let mut s = 0.0f32;
        for (t, &k) in kernel_y.iter().enumerate() {
            s += k * rows.get(x, border_index(y as isize + t as isize - ay, h, border));
        }
        s
    })
}

/// OpenCV's `GaussianBlur(src, dst, Size(ksize, ksize), sigma, sigma, border)` on a float
/// image (`ksize` odd; `sigma <= 0` derives it from `ksize` as OpenCV does).
#[must_use]
pub fn gaussian_blur(src: &ImageF32, ksize: usize, sigma: f64, border: BorderMode) -> ImageF32 {
    let k = gaussian_kernel(ksize, sigma);
    sep_filter(src, &k, &k, border)
}

/// A box filter of odd size `ksize` normalised to mean (OpenCV's `blur`).
#[must_use]
pub fn box_blur(src: &ImageF32, ksize: usize, border: BorderMode) -> ImageF32 {
    let k = vec![1.0 / ksize as f32; ksize];
    sep_filter(src, &k, &k, border)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A deterministic textured test image (a hash of the coordinates).
    pub(crate) fn noise_image(w: usize, h: usize, seed: u32) -> ImageF32 {
        ImageF32::from_fn(w, h, |x, y| {
            let mut v = (x as u32).wrapping_mul(73_856_093) ^ (y as u32).wrapping_mul(19_349_663) ^ seed;
            v ^= v >> 13;
            v = v.wrapping_mul(0x5bd1_e995);
            v ^= v >> 15;
            (v % 256) as f32
        })
    }

    #[test]
    fn border_index_matches_opencv_examples() {
        // OpenCV's doc: for n = 4 (abcd), index -1 reads b (101), a (reflect), a (replicate).
        assert_eq!(border_index(-1, 4, BorderMode::Reflect101), 1);
        assert_eq!(border_index(-1, 4, BorderMode::Reflect), 0);
        assert_eq!(border_index(-1, 4, BorderMode::Replicate), 0);
        assert_eq!(border_index(4, 4, BorderMode::Reflect101), 2);
        assert_eq!(border_index(5, 4, BorderMode::Reflect), 2);
        assert_eq!(border_index(9, 4, BorderMode::Replicate), 3);
        // Far taps on a tiny axis stay in range.
        for i in -20..20 {
            for mode in [BorderMode::Reflect, BorderMode::Reflect101, BorderMode::Replicate] {
                assert!(border_index(i, 2, mode) < 2);
            }
        }
    }

    #[test]
    fn gaussian_kernel_is_opencvs() {
        assert_eq!(gaussian_kernel(3, 0.0), vec![0.25, 0.5, 0.25]);
        let k = gaussian_kernel(9, 1.5);
        let sum: f32 = k.iter().sum();
        assert!((sum - 1.0).abs() < 1e-6);
        // exp(-16 / 4.5) / sum over i in -4..=4 of exp(-i^2 / 4.5).
        let raw: f64 = (-4..=4).map(|i: i32| (-(i * i) as f64 / 4.5).exp()).sum();
        assert!((f64::from(k[0]) - (-16.0f64 / 4.5).exp() / raw).abs() < 1e-7);
        assert_eq!(k[0], k[8]);
        // sigma <= 0 with a larger size uses OpenCV's formula 0.3*((n-1)/2-1)+0.8.
        assert_eq!(gaussian_kernel(9, 0.0), gaussian_kernel(9, 0.3 * 3.0 + 0.8));
    }

    #[test]
    fn sep_filter_matches_reference_for_every_border() {
        let img = noise_image(37, 23, 5);
        let kx = gaussian_kernel(7, 1.3);
        let ky = [0.1, -0.5, 0.2, 0.7, 0.5];
        for mode in [BorderMode::Reflect, BorderMode::Reflect101, BorderMode::Replicate] {
            let fast = sep_filter(&img, &kx, &ky, mode);
            let slow = sep_filter_reference(&img, &kx, &ky, mode);
            for (a, b) in fast.as_slice().iter().zip(slow.as_slice()) {
                assert!((a - b).abs() < 1e-3, "{mode:?}: {a} vs {b}");
            }
        }
        // Kernels longer than the image.
        let tiny = noise_image(3, 2, 1);
        let fast = sep_filter(&tiny, &kx, &kx, BorderMode::Reflect101);
        let slow = sep_filter_reference(&tiny, &kx, &kx, BorderMode::Reflect101);
        assert_eq!(fast.dimensions(), slow.dimensions());
        for (a, b) in fast.as_slice().iter().zip(slow.as_slice()) {
            assert!((a - b).abs() < 1e-3);
        }
    }

    #[test]
    fn blurs_keep_a_constant_image() {
        let img = ImageF32::filled(9, 7, 42.0);
        for out in [
            gaussian_blur(&img, 5, 1.0, BorderMode::Reflect101),
            box_blur(&img, 3, BorderMode::Replicate),
        ] {
            assert!(out.as_slice().iter().all(|&v| (v - 42.0).abs() < 1e-4));
        }
    }
}
