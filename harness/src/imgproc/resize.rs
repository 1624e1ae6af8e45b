//! Bilinear resampling as OpenCV's `resize(..., INTER_LINEAR)` on float images, and an
//! integer-factor area (box) reduction as its `INTER_AREA` for whole factors.
//!
//! OpenCV maps destination pixel `d` to the source position `(d + 0.5) * (src / dst) - 0.5`
//! (pixel centres aligned), splits it into an integer tap `s` and a weight `f`, and clamps at
//! the edges: `s < 0` reads pixel 0 with weight 0, `s >= n - 1` reads pixel `n - 1` with weight
//! 0. It interpolates each source row horizontally, then blends two such rows vertically;
//! [`resize_linear`] does the same (each needed source row interpolated once, then rayon over
//! destination rows) and
//! [`resize_linear_reference`] is the plain per-pixel version it is tested against.

use rayon::prelude::*;

/// One axis's taps: for each destination index, the source index and the weight of the next
/// (OpenCV's `INTER_LINEAR` coordinates, clamped at both ends).
pub(crate) fn linear_taps(src_len: usize, dst_len: usize) -> Vec<(usize, f32)> {
    let scale = 1.0 / (dst_len as f64 / src_len as f64);
    (0..dst_len)
        .map(|d| {
            let pos = ((d as f64 + 0.5) * scale - 0.5) as f32;
            let mut s = pos.floor() as isize;
            let mut f = pos - s as f32;
            if s < 0 {
                s = 0;
                f = 0.0;
            }
            if s >= src_len as isize - 1 {
                s = src_len as isize - 1;
                f = 0.0;
            }
            (s as usize, f)
        })
        .collect()
}

/// Resizes an interleaved image of `channels` channels from `src_w x src_h` to
/// `dst_w x dst_h`. Empty sizes give an empty image.
#[must_use]
pub fn resize_linear(
    src: &[f32],
    src_w: usize,
    src_h: usize,
    channels: usize,
    dst_w: usize,
    dst_h: usize,
) -> Vec<f32> {
    let mut out = vec![0.0f32; dst_w * dst_h * channels];
    if src_w == 0 || src_h == 0 || dst_w == 0 || dst_h == 0 {
        return out;
    }
    let xt = linear_taps(src_w, dst_w);
    let yt = linear_taps(src_h, dst_h);
    let c = channels;
    let horizontal = |y: usize, buf: &mut [f32]| {
        let row = &src[y * src_w * c..(y + 1) * src_w * c];
        if c == 1 {
            // The common single-channel case without the channel loop.
            for (b, &(s, f)) in buf.iter_mut().zip(&xt) {
                let s1 = (s + 1).min(src_w - 1);
                *b = row[s] * (1.0 - f) + row[s1] * f;
            }
            return;
        }
        for (d, &(s, f)) in xt.iter().enumerate() {
            let s1 = (s + 1).min(src_w - 1);
            for ch in 0..c {
                buf[d * c + ch] = row[s * c + ch] * (1.0 - f) + row[s1 * c + ch] * f;
            }
        }
    };
    // Each source row that some destination row reads is interpolated horizontally once
    // (upsampling reads every such row many times); the vertical blend then reads two of them.
    let mut needed = vec![usize::MAX; src_h];
    let mut rows = Vec::new();
    for &(sy, _) in &yt {
        for y in [sy, (sy + 1).min(src_h - 1)] {
            if needed[y] == usize::MAX {
                needed[y] = rows.len();
                rows.push(y);
            }
        }
    }
    let row_len = dst_w * c;
    let mut horiz = vec![0.0f32; rows.len() * row_len];
    horiz
        .par_chunks_mut(row_len)
        .zip(rows.par_iter())
        .for_each(|(buf, &y)| horizontal(y, buf));
    out.par_chunks_mut(row_len).enumerate().for_each(|(dy, dst)| {
        let (sy, fy) = yt[dy];
        let h0 = &horiz[needed[sy] * row_len..][..row_len];
        let h1 = &horiz[needed[(sy + 1).min(src_h - 1)] * row_len..][..row_len];
        let b0 = 1.0 - fy;
        for ((d, &a), &b) in dst.iter_mut().zip(h0).zip(h1) {
            *d = b0 * a + fy * b;
        }
    });
    out
}

/// The plain per-pixel version of [`resize_linear`], for tests.
#[must_use]
pub fn resize_linear_reference(
    src: &[f32],
    src_w: usize,
    src_h: usize,
    channels: usize,
    dst_w: usize,
    dst_h: usize,
) -> Vec<f32> {
    let mut out = vec![0.0f32; dst_w * dst_h * channels];
    let axis = |d: usize, n: usize, m: usize| -> (usize, usize, f32) {
        let pos = ((d as f64 + 0.5) * (n as f64 / m as f64) - 0.5) as f32;
        let s = pos.floor();
        if s < 0.0 {
            (0, 0, 0.0)
        } else if s as usize >= n - 1 {
            (n - 1, n - 1, 0.0)
        } else {
            (s as usize, s as usize + 1, pos - s)
        }
    };
    for dy in 0..dst_h {
        let (y0, y1, fy) = axis(dy, src_h, dst_h);
        for dx in 0..dst_w {
            let (x0, x1, fx) = axis(dx, src_w, dst_w);
            for ch in 0..channels {
                let p = |x: usize, y: usize| src[(y * src_w + x) * channels + ch];
                let top = p(x0, y0) * (1.0 - fx) + p(x1, y0) * fx;
                let bottom = p(x0, y1) * (1.0 - fx) + p(x1, y1) * fx;
                out[(dy * dst_w + dx) * channels + ch] = (1.0 - fy) * top + fy * bottom;
            }
        }
    }
    out
}

/// Area reduction by a whole `factor` (each output pixel is the mean of a `factor x factor`
/// block), which is what OpenCV's `INTER_AREA` computes for whole factors. The output is
/// `src / factor` rounded down; leftover edge pixels are dropped.
#[must_use]
pub fn resize_area_integer(
    src: &[f32],
    src_w: usize,
    src_h: usize,
    factor: usize,
) -> (Vec<f32>, usize, usize) {
    let factor = factor.max(1);
    let (w, h) = (src_w / factor, src_h / factor);
    let norm = 1.0 / (factor * factor) as f32;
    let mut out = vec![0.0f32; w * h];
    if w == 0 || h == 0 {
        return (out, w, h);
    }
    out.par_chunks_mut(w).enumerate().for_each(|(y, dst)| {
        for dy in 0..factor {
            let row = &src[(y * factor + dy) * src_w..][..w * factor];
            for (d, block) in dst.iter_mut().zip(row.chunks_exact(factor)) {
                *d += block.iter().sum::<f32>();
            }
        }
        for d in dst.iter_mut() {
            *d *= norm;
        }
    });
    (out, w, h)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::imgproc::filter::tests::noise_image;

    #[test]
    fn linear_resize_matches_reference() {
        let img = noise_image(41, 29, 3);
        for (w, h) in [(20, 15), (21, 14), (80, 60), (41, 29), (7, 3), (1, 1)] {
            let fast = resize_linear(img.as_slice(), 41, 29, 1, w, h);
            let slow = resize_linear_reference(img.as_slice(), 41, 29, 1, w, h);
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b).abs() < 1e-3, "{w}x{h}: {a} vs {b}");
            }
        }
        // Two interleaved channels.
        let two: Vec<f32> = img.as_slice().iter().flat_map(|&v| [v, 255.0 - v]).collect();
        let fast = resize_linear(&two, 41, 29, 2, 17, 11);
        let slow = resize_linear_reference(&two, 41, 29, 2, 17, 11);
        for (a, b) in fast.iter().zip(&slow) {
            assert!((a - b).abs() < 1e-3);
        }
    }

    #[test]
    fn halving_a_ramp_samples_between_pixel_pairs() {
        // dst x maps to src 2x + 0.5: the mean of pixels 2x and 2x + 1.
        let ramp: Vec<f32> = (0..8).map(|x| x as f32).collect();
        let out = resize_linear(&ramp, 8, 1, 1, 4, 1);
        assert_eq!(out, vec![0.5, 2.5, 4.5, 6.5]);
    }

    #[test]
    fn area_reduction_averages_blocks() {
        let src: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let (out, w, h) = resize_area_integer(&src, 4, 4, 2);
        assert_eq!((w, h), (2, 2));
        assert_eq!(out, vec![2.5, 4.5, 10.5, 12.5]);
    }
}
