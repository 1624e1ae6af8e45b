//! Shi-Tomasi "good features to track" (Shi and Tomasi, CVPR 1994), with the semantics of
//! OpenCV's `goodFeaturesToTrack` (imgproc/src/featureselect.cpp) and `cornerMinEigenVal`
//! (imgproc/src/corner.cpp).
//!
//! Algorithm, step by step as OpenCV does it:
//! 1. 3x3 Sobel derivatives with the border reflected without repeating the edge pixel
//!    (OpenCV's `BORDER_REFLECT_101`), scaled by `1 / (4 * block_size * 255)` so the corner
//!    response has OpenCV's magnitude.
//! 2. The structure tensor summed over a `block_size` x `block_size` box (unnormalised, same
//!    border), and per pixel its smaller eigenvalue `(a + c) / 2 - sqrt(((a - c) / 2)^2 + b^2)`
//!    (or Harris's `det - k trace^2` when `use_harris`).
//! 3. Responses at or below `quality_level * max` are dropped; a pixel away from the image edge
//!    survives when it equals the maximum of its 3x3 neighbourhood (OpenCV's `dilate` test).
//! 4. Candidates sorted by decreasing response (ties: the later pixel in raster order first, as
//!    OpenCV's pointer comparison), then accepted greedily unless an accepted corner lies closer
//!    than `min_distance` (a grid of `min_distance` cells, as OpenCV), up to `max_corners`.
//!
//! Conventions: x = column, y = row, corners at integer pixel centres. Rows are processed in
//! parallel with rayon; every step is order-preserving, so the output does not depend on the
//! thread count.

use datasets::GrayImage;
use rayon::prelude::*;

use crate::error::MethodError;
use crate::imgproc::pool;

/// Parameters of [`good_features_to_track`], named as OpenCV's.
#[derive(Clone, Debug, PartialEq)]
pub struct ShiTomasiParams {
    /// At most this many corners; 0 means no limit (OpenCV: `maxCorners <= 0`). Default 500
    /// from OpenCV's `samples/python/lk_track.py` (`feature_params`).
    pub max_corners: usize,
    /// Minimal accepted response relative to the best corner's. Default 0.3 from `lk_track.py`.
    pub quality_level: f32,
    /// Minimal Euclidean distance between returned corners, pixels. Default 7 from `lk_track.py`.
    pub min_distance: f32,
    /// Side of the box over which the structure tensor is summed. Default 7 from `lk_track.py`.
    pub block_size: usize,
    /// Use the Harris response instead of the minimal eigenvalue (OpenCV default `false`).
    pub use_harris: bool,
    /// Harris's free parameter (OpenCV default 0.04).
    pub k: f32,
}

impl Default for ShiTomasiParams {
    fn default() -> Self {
        Self {
            max_corners: 500,
            quality_level: 0.3,
            min_distance: 7.0,
            block_size: 7,
            use_harris: false,
            k: 0.04,
        }
    }
}

/// Index reflected about the edge pixel without repeating it (`gfedcb|abcdefgh|gfedcba`).
#[inline(always)]
pub(crate) fn reflect101(i: isize, n: usize) -> usize {
    if n == 1 {
        return 0;
    }
    let n = n as isize;
    let mut i = i;
    // Windows here are far smaller than the image, so one reflection suffices; loop for safety.
    loop {
        if i < 0 {
            i = -i;
        } else if i >= n {
            i = 2 * n - 2 - i;
        } else {
            return i as usize;
        }
    }
}

/// 3x3 Sobel derivatives (unscaled, as `i16` pairs would be) with reflect-101 borders, one row.
#[inline(always)]
fn sobel_row(image: &GrayImage, y: usize, dx: &mut [f32], dy: &mut [f32], scale: f32) {
    let w = image.width();
    let h = image.height();
    let r0 = image.row(reflect101(y as isize - 1, h));
    let r1 = image.row(y);
    let r2 = image.row(reflect101(y as isize + 1, h));
    let col = |r: &[u8], i: usize| i32::from(r[i]);
    // Interior columns on contiguous slices (vectorisable); the integer sums are exact, so the
    // result is the same as the per-pixel formula below, which handles the two edge columns.
    if w >= 3 {
        let n = w - 2;
        let (a0, a1, a2) = (&r0[..n], &r1[..n], &r2[..n]);
        let (b0, b2) = (&r0[1..=n], &r2[1..=n]);
        let (c0, c1, c2) = (&r0[2..n + 2], &r1[2..n + 2], &r2[2..n + 2]);
        let (ox, oy) = (&mut dx[1..=n], &mut dy[1..=n]);
        for i in 0..n {
            let p = |r: &[u8]| i32::from(r[i]);
            let gx = (p(c0) - p(a0)) + 2 * (p(c1) - p(a1)) + (p(c2) - p(a2));
            let gy = (p(a2) + 2 * p(b2) + p(c2)) - (p(a0) + 2 * p(b0) + p(c0));
            ox[i] = gx as f32 * scale;
            oy[i] = gy as f32 * scale;
        }
    }
    for x in [0, w - 1] {
        let xl = reflect101(x as isize - 1, w);
        let xr = reflect101(x as isize + 1, w);
        let gx = (col(r0, xr) - col(r0, xl)) + 2 * (col(r1, xr) - col(r1, xl)) + (col(r2, xr) - col(r2, xl));
        let gy = (col(r2, xl) + 2 * col(r2, x) + col(r2, xr)) - (col(r0, xl) + 2 * col(r0, x) + col(r0, xr));
        dx[x] = gx as f32 * scale;
        dy[x] = gy as f32 * scale;
    }
}

/// Output rows per task of [`corner_response`]: each task computes the derivative products of
/// its rows plus the `block_size - 1` rows its boxes reach beyond them (the extra work is
/// small), so the products stay in cache and no full-image product planes are needed.
const BAND_ROWS: usize = 16;

/// The corner response of every pixel (OpenCV's `cornerMinEigenVal`, or `cornerHarris` when
/// `use_harris`), row-major.
///
/// Bands of rows run in parallel, each through [`pulp::Arch::dispatch`] (AVX2 where present);
/// every sum runs in a fixed order (rows, then columns, from the first term), so the result is
/// the same on every path and for any thread count.
#[must_use]
pub fn corner_response(image: &GrayImage, block_size: usize, use_harris: bool, k: f32) -> Vec<f32> {
    corner_response_and_max(image, block_size, use_harris, k).0
}

/// [`corner_response`] and its largest value (`f32::MIN` for an empty image), taken per row as
/// it is written, while still in cache, instead of in a second pass over the whole plane (a
/// maximum does not depend on the order it is taken in).
fn corner_response_and_max(
    image: &GrayImage,
    block_size: usize,
    use_harris: bool,
    k: f32,
) -> (Vec<f32>, f32) {
    let (w, h) = image.dimensions();
    if w == 0 || h == 0 || block_size == 0 {
        return (vec![0.0; w * h], if w * h == 0 { f32::MIN } else { 0.0 });
    }
    let arch = pulp::Arch::new();
    // Every value is written below, so a pooled buffer needs no clearing.
    let mut out = pool::take::<f32>(w * h);
    let max = out
        .par_chunks_mut(w * BAND_ROWS)
        .enumerate()
        // One task per band (about 0.1 ms at 1280 pixels wide), so that the threads finish
        // together; the band scratch is pooled, so a task's setup is cheap.
        .with_max_len(1)
        .map_init(
            || BandScratch::new(w, block_size),
            |scratch, (band, out)| {
                arch.dispatch(ResponseBand {
                    image,
                    first_row: band * BAND_ROWS,
                    block_size,
                    use_harris,
                    k,
                    scratch,
                    out,
                })
            },
        )
        .reduce(|| f32::MIN, f32::max);
    (out, max)
}

/// Per-task buffers of [`corner_response`].
struct BandScratch {
    /// Derivative products of the band's rows and the rows its boxes reach, one plane each.
    xx: Vec<f32>,
    xy: Vec<f32>,
    yy: Vec<f32>,
    dx: Vec<f32>,
    dy: Vec<f32>,
    /// Vertical box sums with `block_size / 2` reflected columns either side.
    column_sums: [Vec<f32>; 3],
}

impl BandScratch {
    fn new(w: usize, block_size: usize) -> Self {
        let rows = BAND_ROWS + block_size - 1;
        // Pooled (see `imgproc::pool`): a band writes every product row before reading it, and
        // the tasks are many (one per band at most), so fresh zeroed planes would cost more
        // than the band's products.
        let plane = || pool::take::<f32>(rows * w);
        let bw = w + block_size - 1;
        Self {
            xx: plane(),
            xy: plane(),
            yy: plane(),
            dx: vec![0.0; w],
            dy: vec![0.0; w],
            column_sums: std::array::from_fn(|_| vec![0.0; bw]),
        }
    }
}

impl Drop for BandScratch {
    /// The product planes go back to their pool for the next task.
    fn drop(&mut self) {
        for plane in [&mut self.xx, &mut self.xy, &mut self.yy] {
            pool::give(std::mem::take(plane));
        }
    }
}

/// One band of [`corner_response`] as a [`pulp::WithSimd`] operation (a struct, since a
/// closure is not reliably inlined into pulp's `#[target_feature]` function).
struct ResponseBand<'a> {
    image: &'a GrayImage,
    first_row: usize,
    block_size: usize,
    use_harris: bool,
    k: f32,
    scratch: &'a mut BandScratch,
    out: &'a mut [f32],
}

impl pulp::WithSimd for ResponseBand<'_> {
    type Output = f32;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> f32 {
        response_band(self)
    }
}

/// The responses of the rows `first_row..` that `band.out` holds; returns their largest value.
#[inline(always)]
fn response_band(band: ResponseBand<'_>) -> f32 {
    let ResponseBand {
        image,
        first_row,
        block_size,
        use_harris,
        k,
        scratch,
        out,
    } = band;
    let (w, h) = image.dimensions();
    let scale = 1.0 / (4.0 * block_size as f32 * 255.0);
    let half = block_size / 2;
    let rows_out = out.len() / w;
    let BandScratch {
        xx,
        xy,
        yy,
        dx,
        dy,
        column_sums: [sa, sb, sc],
    } = scratch;
    // Products of derivatives of the rows the band's boxes cover (OpenCV's anchor is the box
    // centre; rows beyond the image reflected).
    for r in 0..rows_out + block_size - 1 {
        let y = reflect101((first_row + r) as isize - half as isize, h);
        sobel_row(image, y, dx, dy, scale);
        let (rxx, rxy, ryy) = (
            &mut xx[r * w..][..w],
            &mut xy[r * w..][..w],
            &mut yy[r * w..][..w],
        );
        let (dx, dy) = (&dx[..w], &dy[..w]);
        for x in 0..w {
            rxx[x] = dx[x] * dx[x];
            rxy[x] = dx[x] * dy[x];
            ryy[x] = dy[x] * dy[x];
        }
    }
    let bw = w + block_size - 1;
    let mut max = f32::MIN;
    for (i, row) in out.chunks_exact_mut(w).enumerate() {
        // Vertical box sums to sa[half..half + w], starting from the first row's products
        // (the same sum as from 0.0: the products are non-negative, or enter squared), then
        // the margins get the reflected columns, so the horizontal sums read contiguous
        // slices.
        let products = [&xx[i * w..], &xy[i * w..], &yy[i * w..]];
        column_box_sums(
            products,
            w,
            block_size,
            [
                &mut sa[half..half + w],
                &mut sb[half..half + w],
                &mut sc[half..half + w],
            ],
        );
        for s in [&mut *sa, &mut *sb, &mut *sc] {
            for i in (0..half).chain(half + w..bw) {
                s[i] = s[half + reflect101(i as isize - half as isize, w)];
            }
        }
        row_box_responses([&sa[..bw], &sb[..bw], &sc[..bw]], block_size, use_harris, k, row);
        max = max.max(row_max(row));
    }
    max
}

/// Lanes of the register-blocked box sums: a chunk's partial sums stay in one vector register
/// while every row (or column offset) of the box is added, so each output is stored once
/// instead of once per term (the stores, not the adds, bound the plain row-by-row loop).
const BOX_LANES: usize = 8;

/// The [`BOX_LANES`] values of `src` from `start`.
#[inline(always)]
fn lanes(src: &[f32], start: usize) -> [f32; BOX_LANES] {
    let mut chunk = [0.0; BOX_LANES];
    chunk.copy_from_slice(&src[start..start + BOX_LANES]);
    chunk
}

/// Adds the first [`BOX_LANES`] values of `src` to `acc`, lane by lane.
#[inline(always)]
fn add_lanes(acc: &mut [f32; BOX_LANES], src: &[f32]) {
    for (a, s) in acc.iter_mut().zip(&src[..BOX_LANES]) {
        *a += s;
    }
}

/// `out[c][x]` = the sum over rows `r = 0..rows` of `products[c][r * w + x]`, added in row
/// order from row 0: the same sums, bit for bit, as accumulating whole rows in turn.
#[inline(always)]
fn column_box_sums(products: [&[f32]; 3], w: usize, rows: usize, out: [&mut [f32]; 3]) {
    let [pa, pb, pc] = products;
    let [oa, ob, oc] = out;
    let (oa, ob, oc) = (&mut oa[..w], &mut ob[..w], &mut oc[..w]);
    let full = w - w % BOX_LANES;
    for x0 in (0..full).step_by(BOX_LANES) {
        let (mut a, mut b, mut c) = (lanes(pa, x0), lanes(pb, x0), lanes(pc, x0));
        for r in 1..rows {
            add_lanes(&mut a, &pa[r * w + x0..]);
            add_lanes(&mut b, &pb[r * w + x0..]);
            add_lanes(&mut c, &pc[r * w + x0..]);
        }
        oa[x0..x0 + BOX_LANES].copy_from_slice(&a);
        ob[x0..x0 + BOX_LANES].copy_from_slice(&b);
        oc[x0..x0 + BOX_LANES].copy_from_slice(&c);
    }
    for x in full..w {
        let (mut a, mut b, mut c) = (pa[x], pb[x], pc[x]);
        for r in 1..rows {
            a += pa[r * w + x];
            b += pb[r * w + x];
            c += pc[r * w + x];
        }
        (oa[x], ob[x], oc[x]) = (a, b, c);
    }
}

/// The responses of one row from its vertical sums with their reflected margins
/// (`sums[c].len() == row.len() + block_size - 1`): each horizontal box sum starts from its
/// leftmost column and adds the others left to right, as a whole-row accumulation would.
#[inline(always)]
fn row_box_responses(sums: [&[f32]; 3], block_size: usize, use_harris: bool, k: f32, row: &mut [f32]) {
    let [sa, sb, sc] = sums;
    let w = row.len();
    let (sa, sb, sc) = (
        &sa[..w + block_size - 1],
        &sb[..w + block_size - 1],
        &sc[..w + block_size - 1],
    );
    let full = w - w % BOX_LANES;
    for x0 in (0..full).step_by(BOX_LANES) {
        let (mut a, mut b, mut c) = (lanes(sa, x0), lanes(sb, x0), lanes(sc, x0));
        for d in 1..block_size {
            add_lanes(&mut a, &sa[x0 + d..]);
            add_lanes(&mut b, &sb[x0 + d..]);
            add_lanes(&mut c, &sc[x0 + d..]);
        }
        for (l, out) in row[x0..x0 + BOX_LANES].iter_mut().enumerate() {
            *out = response(a[l], b[l], c[l], use_harris, k);
        }
    }
    for (x, out) in row.iter_mut().enumerate().skip(full) {
        let (mut a, mut b, mut c) = (sa[x], sb[x], sc[x]);
        for d in 1..block_size {
            a += sa[x + d];
            b += sb[x + d];
            c += sc[x + d];
        }
        *out = response(a, b, c, use_harris, k);
    }
}

#[inline(always)]
fn response(a: f32, b: f32, c: f32, use_harris: bool, k: f32) -> f32 {
    if use_harris {
        a * c - b * b - k * (a + c) * (a + c)
    } else {
        let (a, c) = (a * 0.5, c * 0.5);
        (a + c) - ((a - c) * (a - c) + b * b).sqrt()
    }
}

/// Shi-Tomasi corners of `image`, best first (see the module docs).
///
/// Errors name `block_size` when the image is smaller than the box, or smaller than 3x3.
pub fn good_features_to_track(
    method: &str,
    image: &GrayImage,
    params: &ShiTomasiParams,
) -> Result<Vec<[f32; 2]>, MethodError> {
    let (w, h) = image.dimensions();
    if w < params.block_size.max(3) || h < params.block_size.max(3) {
        return Err(MethodError::ImageTooSmall {
            method: method.to_string(),
            width: w,
            height: h,
            reason: format!(
                "block_size = {} needs at least {0}x{0} and 3x3",
                params.block_size
            ),
        });
    }
    let (eig, max) = corner_response_and_max(image, params.block_size, params.use_harris, params.k);
    let threshold = max * params.quality_level;
    let mut candidates = local_maxima(&eig, w, h, threshold);
    pool::give(eig);
    // Decreasing response; ties broken by decreasing address as OpenCV's `greaterThanPtr`.
    candidates.par_sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(b.1.cmp(&a.1)));
    Ok(select_spread(
        &candidates,
        w,
        h,
        params.min_distance,
        params.max_corners,
    ))
}

/// The pixels away from the edge whose thresholded response (`THRESH_TOZERO`: kept when
/// strictly above `threshold`) is non-zero and the maximum of its 3x3 neighbourhood (OpenCV's
/// `dilate` test), as (response, offset) in raster order.
fn local_maxima(eig: &[f32], w: usize, h: usize, threshold: f32) -> Vec<(f32, usize)> {
    let kept = |v: f32| if v > threshold { v } else { 0.0 };
    (1..h - 1)
        .into_par_iter()
        .flat_map_iter(|y| {
            let (up, row, down) = (
                &eig[(y - 1) * w..][..w],
                &eig[y * w..][..w],
                &eig[(y + 1) * w..][..w],
            );
            let mut found = Vec::new();
            // Most pixels fail the threshold (kept(v) == 0): skip 16 at a time with a test that
            // vectorises (no early exit), then check the few candidates one by one.
            for start in (1..w - 1).step_by(16) {
                let end = (start + 16).min(w - 1);
                if !row[start..end]
                    .iter()
                    .fold(false, |any, &v| any | (v > threshold))
                {
                    continue;
                }
                for x in start..end {
                    let v = row[x];
                    if v > threshold && v != 0.0 {
                        let mut m = v;
                        for r in [up, row, down] {
                            for &n in &r[x - 1..=x + 1] {
                                m = m.max(kept(n));
                            }
                        }
                        if v == m {
                            found.push((v, y * w + x));
                        }
                    }
                }
            }
            found
        })
        .collect()
}

/// The largest value of `row` (`f32::MIN` when empty), in eight lanes so that it vectorises;
/// a maximum does not depend on the order it is taken in.
#[inline(always)]
fn row_max(row: &[f32]) -> f32 {
    let mut lanes = [f32::MIN; 8];
    let chunks = row.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for (l, &v) in lanes.iter_mut().zip(c) {
            *l = l.max(v);
        }
    }
    lanes
        .into_iter()
        .chain(rest.iter().copied())
        .fold(f32::MIN, f32::max)
}

/// Greedy selection with a minimal distance, on a grid of `min_distance` cells (OpenCV).
fn select_spread(
    candidates: &[(f32, usize)],
    w: usize,
    h: usize,
    min_distance: f32,
    max_corners: usize,
) -> Vec<[f32; 2]> {
    let limit = if max_corners == 0 { usize::MAX } else { max_corners };
    let mut corners = Vec::new();
    if min_distance >= 1.0 {
        let cell = min_distance as usize;
        let gw = w.div_ceil(cell);
        let gh = h.div_ceil(cell);
        // The accepted corners of each cell as a linked list through `corners`: `first[cell]`
        // and `next[corner]` hold corner indices (`NONE` ends a list). One flat allocation
        // instead of a vector per cell (tens of thousands at 1280x720), on this serial path.
        const NONE: usize = usize::MAX;
        let mut first = vec![NONE; gw * gh];
        let mut next: Vec<usize> = Vec::new();
        let min_sq = min_distance * min_distance;
        for &(_, ofs) in candidates {
            let (y, x) = (ofs / w, ofs % w);
            let (p, cx, cy) = ([x as f32, y as f32], x / cell, y / cell);
            let mut good = true;
            'search: for gy in cy.saturating_sub(1)..=(cy + 1).min(gh - 1) {
                for gx in cx.saturating_sub(1)..=(cx + 1).min(gw - 1) {
                    let mut i = first[gy * gw + gx];
                    while i != NONE {
                        let q: [f32; 2] = corners[i];
                        let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                        if dx * dx + dy * dy < min_sq {
                            good = false;
                            break 'search;
                        }
                        i = next[i];
                    }
                }
            }
            if good {
                next.push(first[cy * gw + cx]);
                first[cy * gw + cx] = corners.len();
                corners.push(p);
                if corners.len() >= limit {
                    break;
                }
            }
        }
    } else {
        corners.extend(
            candidates
                .iter()
                .take(limit)
                .map(|&(_, ofs)| [(ofs % w) as f32, (ofs / w) as f32]),
        );
    }
    corners
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain reference: per pixel, the box sum of the Sobel products with explicit reflection.
    fn reference_response(image: &GrayImage, block: usize, use_harris: bool, k: f32) -> Vec<f32> {
        let (w, h) = image.dimensions();
        let px = |x: isize, y: isize| f32::from(image.get(reflect101(x, w), reflect101(y, h)));
        let scale = 1.0 / (4.0 * block as f32 * 255.0);
        let grad = |x: isize, y: isize| {
            let gx =
                px(x + 1, y - 1) - px(x - 1, y - 1) + 2.0 * (px(x + 1, y) - px(x - 1, y)) + px(x + 1, y + 1)
                    - px(x - 1, y + 1);
            let gy = px(x - 1, y + 1) + 2.0 * px(x, y + 1) + px(x + 1, y + 1)
                - px(x - 1, y - 1)
                - 2.0 * px(x, y - 1)
                - px(x + 1, y - 1);
            (gx * scale, gy * scale)
        };
        let half = (block / 2) as isize;
        let mut out = vec![0.0; w * h];
        for y in 0..h as isize {
            for x in 0..w as isize {
                let (mut a, mut b, mut c) = (0.0, 0.0, 0.0);
                for dy in -half..block as isize - half {
                    for dx in -half..block as isize - half {
                        let xx = reflect101(x + dx, w) as isize;
                        let yy = reflect101(y + dy, h) as isize;
                        let (gx, gy) = grad(xx, yy);
                        a += gx * gx;
                        b += gx * gy;
                        c += gy * gy;
                    }
                }
                out[y as usize * w + x as usize] = response(a, b, c, use_harris, k);
            }
        }
        out
    }

    fn texture(w: usize, h: usize) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let v = 128.0
                + 60.0 * ((x as f32 * 0.7).sin() * (y as f32 * 0.45).cos())
                + ((x * y) % 7) as f32 * 5.0;
            v as u8
        })
    }

    #[test]
    fn response_matches_the_plain_reference() {
        let img = texture(23, 17);
        for (block, harris) in [(3, false), (5, false), (7, false), (3, true), (7, true)] {
            let fast = corner_response(&img, block, harris, 0.04);
            let slow = reference_response(&img, block, harris, 0.04);
            let scale = slow.iter().fold(0f32, |m, v| m.max(v.abs()));
            for (a, b) in fast.iter().zip(&slow) {
                assert!((a - b).abs() <= 1e-5 * scale, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn register_blocked_box_sums_equal_whole_row_accumulation_bit_for_bit() {
        // Widths with and without a tail past the last full chunk of lanes.
        for (w, block) in [(37, 5), (16, 7), (5, 3), (64, 7)] {
            let value = |c: usize, i: usize| ((i * 7919 + c * 104_729) % 1000) as f32 / 997.0 + 1e-3;
            let planes: Vec<Vec<f32>> = (0..3)
                .map(|c| (0..w * block).map(|i| value(c, i)).collect())
                .collect();
            let mut sums: Vec<Vec<f32>> = (0..3).map(|_| vec![0.0; w]).collect();
            let [sa, sb, sc] = &mut sums[..] else {
                unreachable!()
            };
            column_box_sums([&planes[0], &planes[1], &planes[2]], w, block, [sa, sb, sc]);
            for (c, plane) in planes.iter().enumerate() {
                let mut acc = plane[..w].to_vec();
                for r in 1..block {
                    for x in 0..w {
                        acc[x] += plane[r * w + x];
                    }
                }
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(
                    bits(&sums[c]),
                    bits(&acc),
                    "column sums, w {w}, block {block}, plane {c}"
                );
            }
            // Horizontal: the margins are part of the input here.
            let bw = w + block - 1;
            let margins: Vec<Vec<f32>> = (0..3)
                .map(|c| (0..bw).map(|i| value(c + 3, i)).collect())
                .collect();
            for harris in [false, true] {
                let mut row = vec![0f32; w];
                row_box_responses(
                    [&margins[0], &margins[1], &margins[2]],
                    block,
                    harris,
                    0.04,
                    &mut row,
                );
                for x in 0..w {
                    let total = |m: &[f32]| (1..block).fold(m[x], |acc, d| acc + m[x + d]);
                    let want = response(
                        total(&margins[0]),
                        total(&margins[1]),
                        total(&margins[2]),
                        harris,
                        0.04,
                    );
                    assert_eq!(
                        row[x].to_bits(),
                        want.to_bits(),
                        "row, w {w}, block {block}, x {x}"
                    );
                }
            }
        }
    }

    #[test]
    fn dispatched_response_equals_the_plain_band_loop() {
        let img = texture(53, 41);
        for (block, harris) in [(3, false), (7, false), (5, true)] {
            let fast = corner_response(&img, block, harris, 0.04);
            let mut plain = vec![0f32; 53 * 41];
            let mut scratch = BandScratch::new(53, block);
            for (band, out) in plain.chunks_mut(53 * BAND_ROWS).enumerate() {
                response_band(ResponseBand {
                    image: &img,
                    first_row: band * BAND_ROWS,
                    block_size: block,
                    use_harris: harris,
                    k: 0.04,
                    scratch: &mut scratch,
                    out,
                });
            }
            let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fast), bits(&plain), "block {block}, harris {harris}");
            let (with_max, max) = corner_response_and_max(&img, block, harris, 0.04);
            assert_eq!(bits(&with_max), bits(&plain));
            assert_eq!(
                max,
                plain.iter().copied().fold(f32::MIN, f32::max),
                "block {block}"
            );
        }
    }

    #[test]
    fn local_maxima_and_row_max_match_the_plain_definitions() {
        // Coarse values, so that plateaus and ties occur; some negative (Harris).
        let (w, h) = (37, 11);
        let eig: Vec<f32> = (0..w * h).map(|i| ((i * 7919 % 13) as f32 - 3.0) * 0.5).collect();
        for threshold in [-1.0f32, 0.0, 1.2, 4.0] {
            let kept = |v: f32| if v > threshold { v } else { 0.0 };
            let mut plain = Vec::new();
            for y in 1..h - 1 {
                for x in 1..w - 1 {
                    let v = kept(eig[y * w + x]);
                    let neighbours =
                        (y - 1..=y + 1).flat_map(|yy| (x - 1..=x + 1).map(move |xx| yy * w + xx));
                    if v != 0.0 && neighbours.map(|i| kept(eig[i])).all(|n| n <= v) {
                        plain.push((v, y * w + x));
                    }
                }
            }
            assert_eq!(
                local_maxima(&eig, w, h, threshold),
                plain,
                "threshold {threshold}"
            );
        }
        for n in [0, 1, 7, 8, 9, 37] {
            let row = &eig[5..5 + n];
            assert_eq!(row_max(row), row.iter().copied().fold(f32::MIN, f32::max));
        }
    }

    #[test]
    fn grid_selection_equals_the_plain_greedy_selection() {
        let (w, h) = (97, 61);
        // Pseudo-random distinct pixels, in a fixed order (as if sorted by response).
        let mut offsets: Vec<usize> = (0..w * h).filter(|i| (i * 7919) % 11 < 3).collect();
        offsets.sort_by_key(|&i| (i * 104_729) % 1009);
        let candidates: Vec<(f32, usize)> = offsets.iter().map(|&o| (1.0, o)).collect();
        for (min_distance, max_corners) in [(7.0f32, 0), (7.0, 40), (2.5, 0), (1.0, 0), (10.0, 15)] {
            let min_sq = min_distance * min_distance;
            let mut plain: Vec<[f32; 2]> = Vec::new();
            for &(_, o) in &candidates {
                let p = [(o % w) as f32, (o / w) as f32];
                if plain.iter().all(|q| {
                    let (dx, dy) = (p[0] - q[0], p[1] - q[1]);
                    dx * dx + dy * dy >= min_sq
                }) {
                    plain.push(p);
                    if plain.len() == max_corners {
                        break;
                    }
                }
            }
            let grid = select_spread(&candidates, w, h, min_distance, max_corners);
            assert_eq!(
                grid, plain,
                "min_distance {min_distance}, max_corners {max_corners}"
            );
            assert!(plain.len() > 10, "{}", plain.len());
        }
    }

    #[test]
    fn finds_the_corners_of_a_square_and_respects_min_distance() {
        let img = GrayImage::from_fn(40, 40, |x, y| {
            if (10..30).contains(&x) && (10..30).contains(&y) {
                200
            } else {
                20
            }
        });
        let params = ShiTomasiParams {
            max_corners: 10,
            quality_level: 0.1,
            min_distance: 5.0,
            block_size: 3,
            ..Default::default()
        };
        let corners = good_features_to_track("test", &img, &params).unwrap();
        assert_eq!(corners.len(), 4, "{corners:?}");
        for want in [[10.0, 10.0], [29.0, 10.0], [10.0, 29.0], [29.0, 29.0]] {
            assert!(
                corners
                    .iter()
                    .any(|c| (c[0] - want[0]).abs() <= 1.0 && (c[1] - want[1]).abs() <= 1.0),
                "{want:?} not in {corners:?}"
            );
        }
        for (i, a) in corners.iter().enumerate() {
            for b in &corners[i + 1..] {
                assert!((a[0] - b[0]).hypot(a[1] - b[1]) >= 5.0);
            }
        }
    }

    #[test]
    fn uniform_image_has_no_corners_and_tiny_image_is_an_error() {
        let flat = GrayImage::filled(20, 20, 90);
        assert!(
            good_features_to_track("t", &flat, &ShiTomasiParams::default())
                .unwrap()
                .is_empty()
        );
        let tiny = GrayImage::filled(4, 4, 90);
        let e = good_features_to_track("t", &tiny, &ShiTomasiParams::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("block_size"), "{e}");
    }
}
