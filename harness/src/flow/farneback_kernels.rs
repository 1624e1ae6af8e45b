//! The optimised inner kernels of [`super::farneback`], each bit-identical to the plain
//! version it replaces (the tests at the end compare them on random-looking input, exactly).
//!
//! - [`blurred_level`]: a pyramid level image, OpenCV's `GaussianBlur` (reflect-101) followed
//!   by `resize(INTER_LINEAR)` from full resolution, computing the blur only at the pixels the
//!   bilinear resize reads (two columns and two rows per output pixel). On a level of scale
//!   `1/8` with a 19-tap blur this skips about three quarters of the filtering work. The sums
//!   run tap by tap in the same order as `imgproc::filter::sep_filter`, so the values are the
//!   same as blurring the whole image and then resizing.
//! - [`poly_expand_row_fixed`]: `FarnebackPolyExp` for one row with the neighbourhood size as
//!   a constant, four pixels at a time with the six horizontal sums held in registers (the
//!   taps unroll, the loads need no bounds checks).
//! - [`update_matrices_row`]: `FarnebackUpdateMatrices` for one row: the sample positions
//!   and bilinear weights eight lanes at a time, then the samples of the second frame's
//!   expansion as one 5-lane multiply-add chain per pixel.
//! - [`update_flow_box`]: `FarnebackUpdateFlow_Blur` with the matrix update folded in: each
//!   band computes the normal equations of the rows its running sums need into a small ring
//!   instead of reading a frame-sized plane, and solves four pixels at a time.
//!
//! The row kernels run through `pulp`'s dispatch (AVX2 where the CPU has it). Rust never fuses
//! a multiply and an add on its own, so the values are the same on every path. (On the Zen 1
//! cores of earlier sessions the 128-bit SSE builds of these kernels were 7-8 % faster, as
//! Zen 1 splits 256-bit operations; on the Intel Xeon measured since, AVX2 is 4-7 % faster.)
//!
//! Conventions: images are row-major f32; an expansion is one [`Coeffs`] per pixel in OpenCV's
//! channel order `[r3, r2, r5, r4, r6]` (see `farneback.rs`).

use datasets::ImageF32;
use rayon::prelude::*;

use crate::imgproc::filter::{BorderMode, border_index};
use crate::imgproc::pool::Pool;
use crate::imgproc::prefetch::prefetch;

/// One pixel's expansion. Unpadded: padded to 8 lanes (two 4-lane vectors) the gathers were
/// no cheaper, and the expansions' memory traffic was 60 % larger (the flow took 7 % longer
/// at 1280x720).
pub(crate) type Coeffs = [f32; 5];

/// Large buffers kept for the next call. A fresh allocation of tens of megabytes costs a page
/// fault per 4 KiB on first touch (measured: about 12 % of the CPU time of a 1280x720 flow);
/// a recycled one does not. A buffer is handed out either zeroed or to a kernel that writes
/// every value of it, so results never depend on what it held (tested). Per method (freed
/// with it), with no byte bound: a 1280x720 call holds about 50 MB of expansions.
#[derive(Debug)]
pub(crate) struct BufferPool {
    floats: Pool<f32>,
    coeffs: Pool<Coeffs>,
}

/// Buffers kept per kind (a flow call uses about a dozen at once).
const POOL_KEEP: usize = 24;

impl Default for BufferPool {
    fn default() -> Self {
        Self {
            floats: Pool::new(POOL_KEEP, usize::MAX),
            coeffs: Pool::new(POOL_KEEP, usize::MAX),
        }
    }
}

impl Clone for BufferPool {
    /// A clone starts with an empty pool.
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl BufferPool {
    /// `len` zeros.
    pub(crate) fn zeros(&self, len: usize) -> Vec<f32> {
        self.floats.zeros(len)
    }

    /// `len` floats for a caller that writes every one (their values are unspecified).
    pub(crate) fn floats_to_overwrite(&self, len: usize) -> Vec<f32> {
        self.floats.take(len)
    }

    /// `len` expansions for a caller that writes every one.
    pub(crate) fn coeffs_to_overwrite(&self, len: usize) -> Vec<Coeffs> {
        self.coeffs.take(len)
    }

    pub(crate) fn recycle_floats(&self, v: Vec<f32>) {
        self.floats.give(v);
    }

    pub(crate) fn recycle_coeffs(&self, v: Vec<Coeffs>) {
        self.coeffs.give(v);
    }
}

/// OpenCV's `INTER_LINEAR` taps along one axis: for each destination index the source index,
/// the next source index (clamped) and the weight of the next (as `imgproc::resize`).
fn linear_taps(src_len: usize, dst_len: usize) -> Vec<(usize, usize, f32)> {
    crate::imgproc::resize::linear_taps(src_len, dst_len)
        .into_iter()
        .map(|(s, f)| (s, (s + 1).min(src_len - 1), f))
        .collect()
}

/// Pads `row` by the reflect-101 border for a kernel of `ksize` taps anchored at its centre.
#[inline(always)]
fn pad_row(row: &[f32], ksize: usize, padded: &mut Vec<f32>) {
    let n = row.len();
    let anchor = ksize / 2;
    padded.clear();
    padded.extend(
        (0..anchor).map(|i| row[border_index(i as isize - anchor as isize, n, BorderMode::Reflect101)]),
    );
    padded.extend_from_slice(row);
    padded.extend(
        (0..ksize - 1 - anchor).map(|i| row[border_index((n + i) as isize, n, BorderMode::Reflect101)]),
    );
}

/// `dst[j] = sum_t kernel[t] * hpass[border(y + t - anchor)][j]`, summed tap by tap from 0.
#[inline(always)]
fn vertical_row(hpass: &[f32], columns: usize, rows: usize, kernel: &[f32], y: usize, dst: &mut [f32]) {
    let anchor = kernel.len() / 2;
    dst.fill(0.0);
    for (t, &k) in kernel.iter().enumerate() {
        let sy = border_index(
            y as isize + t as isize - anchor as isize,
            rows,
            BorderMode::Reflect101,
        );
        for (d, &s) in dst.iter_mut().zip(&hpass[sy * columns..(sy + 1) * columns]) {
            *d += k * s;
        }
    }
}

/// `src` blurred with the separable `kernel` (rows then columns, reflect-101, as
/// `imgproc::filter::sep_filter`) and, unless the size is the same, resized bilinearly to
/// `dst_w x dst_h` (as `imgproc::resize::resize_linear`).
#[must_use]
pub(crate) fn blurred_level(
    src: &ImageF32,
    kernel: &[f32],
    (dst_w, dst_h): (usize, usize),
    pool: &BufferPool,
) -> ImageF32 {
    let (w, h) = src.dimensions();
    let same_size = (dst_w, dst_h) == (w, h);
    let xt = if same_size {
        Vec::new()
    } else {
        linear_taps(w, dst_w)
    };
    // The source columns whose blurred values are read: all, or the two taps of each output.
    let columns: Vec<usize> = if same_size {
        (0..w).collect()
    } else {
        xt.iter().flat_map(|&(s, s1, _)| [s, s1]).collect()
    };
    let all_columns = columns.len() == w && columns.iter().enumerate().all(|(j, &c)| j == c);
    let nc = columns.len();
    let mut hpass = pool.floats_to_overwrite(nc * h);
    // Filtering the whole row (contiguous, vectorised) and picking the columns beats a dot
    // product per picked column once they are a quarter of the row or more; the sums are the
    // same either way (tap by tap from 0.0).
    let whole_rows = all_columns || nc * 4 >= w;
    let simd = pulp::Arch::new();
    hpass.par_chunks_mut(nc).enumerate().for_each_init(
        || (Vec::new(), vec![0.0f32; if all_columns { 0 } else { w }]),
        |(padded, full), (y, dst)| {
            simd.dispatch(HorizontalRow {
                row: src.row(y),
                kernel,
                columns: &columns,
                all_columns,
                whole_rows,
                padded,
                full,
                dst,
            });
        },
    );
    let mut out = pool.floats_to_overwrite(dst_w * dst_h);
    if same_size {
        out.par_chunks_mut(w).enumerate().for_each(|(y, dst)| {
            simd.dispatch(VerticalRows {
                hpass: &hpass,
                columns: nc,
                rows: h,
                kernel,
                ys: (y, y),
                fy: 0.0,
                xt: &[],
                scratch: (&mut [], &mut []),
                dst,
            });
        });
    } else {
        let yt = linear_taps(h, dst_h);
        out.par_chunks_mut(dst_w).enumerate().for_each_init(
            || (vec![0.0f32; nc], vec![0.0f32; nc]),
            |(top, bottom), (dy, dst)| {
                let (sy, sy1, fy) = yt[dy];
                simd.dispatch(VerticalRows {
                    hpass: &hpass,
                    columns: nc,
                    rows: h,
                    kernel,
                    ys: (sy, sy1),
                    fy,
                    xt: &xt,
                    scratch: (top, bottom),
                    dst,
                });
            },
        );
    }
    pool.recycle_floats(hpass);
    ImageF32::from_vec(dst_w, dst_h, out).expect("dst_w * dst_h pixels")
}

/// One row of the horizontal pass of [`blurred_level`] as a [`pulp::WithSimd`] operation.
struct HorizontalRow<'a> {
    row: &'a [f32],
    kernel: &'a [f32],
    /// The source columns whose blurred values are kept (all of them when `all_columns`).
    columns: &'a [usize],
    all_columns: bool,
    /// Filter the whole row into `full`, then pick the columns.
    whole_rows: bool,
    padded: &'a mut Vec<f32>,
    full: &'a mut [f32],
    dst: &'a mut [f32],
}

impl pulp::WithSimd for HorizontalRow<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            row,
            kernel,
            columns,
            all_columns,
            whole_rows,
            padded,
            full,
            dst,
        } = self;
        let (w, ksize) = (row.len(), kernel.len());
        pad_row(row, ksize, padded);
        if all_columns {
            filter_whole_row(padded, kernel, &mut dst[..w]);
        } else if whole_rows {
            filter_whole_row(padded, kernel, &mut full[..w]);
            for (d, &c) in dst.iter_mut().zip(columns) {
                *d = full[c];
            }
        } else {
            for (d, &c) in dst.iter_mut().zip(columns) {
                let mut acc = 0.0f32;
                for (&k, &s) in kernel.iter().zip(&padded[c..c + ksize]) {
                    acc += k * s;
                }
                *d = acc;
            }
        }
    }
}

/// The horizontal pass of [`HorizontalRow`] over a whole row: `dst[x]` is the kernel's
/// correlation with `padded[x..x + ksize]`. Eight pixels at a time with their sums in
/// registers (a store per pixel, not per tap), each summed tap by tap from 0.0 as the plain
/// filter does. A function, not a closure, so that it inlines into the caller's
/// `#[target_feature]` body (a closure was compiled apart, for SSE only).
#[inline(always)]
fn filter_whole_row(padded: &[f32], kernel: &[f32], dst: &mut [f32]) {
    let (w, ksize) = (dst.len(), kernel.len());
    let padded = &padded[..w + ksize - 1];
    let mut blocks = dst.chunks_exact_mut(8);
    let mut x = 0;
    for block in &mut blocks {
        let window = &padded[x..x + 7 + ksize];
        let mut acc = [0.0f32; 8];
        for (t, &k) in kernel.iter().enumerate() {
            let taps = &window[t..t + 8];
            for i in 0..8 {
                acc[i] += k * taps[i];
            }
        }
        block.copy_from_slice(&acc);
        x += 8;
    }
    for d in blocks.into_remainder() {
        let mut acc = 0.0f32;
        for (&k, &s) in kernel.iter().zip(&padded[x..x + ksize]) {
            acc += k * s;
        }
        *d = acc;
        x += 1;
    }
}

/// One output row of the vertical pass (and resize) of [`blurred_level`] as a
/// [`pulp::WithSimd`] operation: with `xt` empty, `dst` is row `ys.0` of the vertical pass;
/// otherwise rows `ys.0` and `ys.1` go to `scratch` and `dst` gets their bilinear blend.
struct VerticalRows<'a> {
    hpass: &'a [f32],
    columns: usize,
    rows: usize,
    kernel: &'a [f32],
    ys: (usize, usize),
    fy: f32,
    xt: &'a [(usize, usize, f32)],
    scratch: (&'a mut [f32], &'a mut [f32]),
    dst: &'a mut [f32],
}

impl pulp::WithSimd for VerticalRows<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        let Self {
            hpass,
            columns: nc,
            rows: h,
            kernel,
            ys: (sy, sy1),
            fy,
            xt,
            scratch: (top, bottom),
            dst,
        } = self;
        if xt.is_empty() {
            vertical_row(hpass, nc, h, kernel, sy, dst);
            return;
        }
        vertical_row(hpass, nc, h, kernel, sy, top);
        vertical_row(hpass, nc, h, kernel, sy1, bottom);
        let b0 = 1.0 - fy;
        for (((d, &(_, _, fx)), t), b) in dst
            .iter_mut()
            .zip(xt)
            .zip(top.chunks_exact(2))
            .zip(bottom.chunks_exact(2))
        {
            let a = t[0] * (1.0 - fx) + t[1] * fx;
            let c = b[0] * (1.0 - fx) + b[1] * fx;
            *d = b0 * a + fy * c;
        }
    }
}

/// The kernels of the polynomial expansion, as slices of `n + 1` taps from the centre out,
/// and the inverse Gram entries.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PolyTaps<'a> {
    pub g: &'a [f32],
    pub xg: &'a [f32],
    pub xxg: &'a [f32],
    pub ig11: f32,
    pub ig03: f32,
    pub ig33: f32,
    pub ig55: f32,
}

/// The six horizontal sums of four pixels (`FarnebackPolyExp`'s inner loop), stored into
/// `sums[k][..4]` for `b1..b6` (whole 4-lane stores, which is what lets the compiler keep
/// each sum in one vector register). `a0`, `a1`, `a2` are the padded vertical sums starting
/// at the leftmost tap of the first pixel: lane `i` is centred at index `N + i`.
#[inline(always)]
fn horizontal_sums_four<const N: usize>(
    a0: &[f32],
    a1: &[f32],
    a2: &[f32],
    k: &PolyTaps,
    sums: [&mut [f32]; 6],
) {
    let (a0, a1, a2) = (&a0[..2 * N + 4], &a1[..2 * N + 4], &a2[..2 * N + 4]);
    let (g, xg, xxg) = (&k.g[..N + 1], &k.xg[..N + 1], &k.xxg[..N + 1]);
    let g0 = g[0];
    let mut b1 = [0.0f32; 4];
    let mut b2 = [0.0f32; 4];
    let mut b3 = [0.0f32; 4];
    let mut b4 = [0.0f32; 4];
    let mut b5 = [0.0f32; 4];
    let mut b6 = [0.0f32; 4];
    for i in 0..4 {
        b1[i] = a0[N + i] * g0;
        b3[i] = a1[N + i] * g0;
        b5[i] = a2[N + i] * g0;
    }
    for t in 1..=N {
        let (gt, xgt, xxgt) = (g[t], xg[t], xxg[t]);
        for i in 0..4 {
            let (l0, r0) = (a0[N - t + i], a0[N + t + i]);
            let (l1, r1) = (a1[N - t + i], a1[N + t + i]);
            let (l2, r2) = (a2[N - t + i], a2[N + t + i]);
            let tg = r0 + l0;
            b1[i] += tg * gt;
            b4[i] += tg * xxgt;
            b2[i] += (r0 - l0) * xgt;
            b3[i] += (r1 + l1) * gt;
            b6[i] += (r1 - l1) * xgt;
            b5[i] += (r2 + l2) * gt;
        }
    }
    let [s1, s2, s3, s4, s5, s6] = sums;
    s1[..4].copy_from_slice(&b1);
    s2[..4].copy_from_slice(&b2);
    s3[..4].copy_from_slice(&b3);
    s4[..4].copy_from_slice(&b4);
    s5[..4].copy_from_slice(&b5);
    s6[..4].copy_from_slice(&b6);
}

/// The vertical sums with `g`, `x g` and `x^2 g` of pixels `x..x + L` of a row: `centre` is
/// the row, `pairs[t - 1]` its rows `t` above and below (replicated at the edges). The same
/// operations in the same order as the plain version (which accumulates the second and third
/// into zeroed rows, tap by tap).
#[inline(always)]
fn vertical_sums<const N: usize, const L: usize>(
    centre: &[f32],
    pairs: &[(&[f32], &[f32]); N],
    k: &PolyTaps,
    x: usize,
    [c0, c1, c2]: [&mut [f32]; 3],
) {
    let g0 = k.g[0];
    let centre = &centre[x..x + L];
    let (mut s0, mut s1, mut s2) = ([0.0f32; L], [0.0f32; L], [0.0f32; L]);
    for l in 0..L {
        s0[l] = centre[l] * g0;
    }
    for (t, &(up, down)) in (1..=N).zip(pairs) {
        let (g, xg, xxg) = (k.g[t], k.xg[t], k.xxg[t]);
        let (up, down) = (&up[x..x + L], &down[x..x + L]);
        for l in 0..L {
            let p = up[l] + down[l];
            s0[l] += g * p;
            s1[l] += xg * (down[l] - up[l]);
            s2[l] += xxg * p;
        }
    }
    c0[x..x + L].copy_from_slice(&s0);
    c1[x..x + L].copy_from_slice(&s1);
    c2[x..x + L].copy_from_slice(&s2);
}

/// Scratch rows of [`poly_expand_row_fixed`].
#[derive(Default)]
pub(crate) struct PolyRowScratch {
    /// The vertical sums with `g`, `x g`, `x^2 g`, padded by `N` replicated pixels each side.
    vertical: [Vec<f32>; 3],
    /// The horizontal sums `b1..b6` (OpenCV's names), padded to a multiple of 4.
    horizontal: [Vec<f32>; 6],
}

/// `FarnebackPolyExp` for row `y` of `src` with `poly_n = N`.
#[inline(always)]
pub(crate) fn poly_expand_row_fixed<const N: usize>(
    src: &ImageF32,
    k: &PolyTaps,
    y: usize,
    scratch: &mut PolyRowScratch,
    out: &mut [Coeffs],
) {
    let (w, h) = src.dimensions();
    // Padded so that the last group of four reads (and writes) in range.
    let groups = w.div_ceil(4);
    let padded = groups * 4 + 2 * N;
    let [v0, v1, v2] = &mut scratch.vertical;
    for s in [&mut *v0, &mut *v1, &mut *v2] {
        s.resize(padded, 0.0);
    }
    let (v0, v1, v2) = (&mut v0[..padded], &mut v1[..padded], &mut v2[..padded]);
    // Vertical part: rows y - t and y + t, replicated at the top and bottom.
    {
        let (c0, c1, c2) = (&mut v0[N..N + w], &mut v1[N..N + w], &mut v2[N..N + w]);
        let centre = &src.row(y)[..w];
        let mut pairs: [(&[f32], &[f32]); N] = [(&[], &[]); N];
        for (t, pair) in (1..=N).zip(pairs.iter_mut()) {
            *pair = (
                &src.row(y.saturating_sub(t))[..w],
                &src.row((y + t).min(h - 1))[..w],
            );
        }
        // Eight pixels at a time with the three sums in registers over all taps (the rows
        // streamed through memory once per tap were a load and a store per sum and tap).
        let body = w / 8 * 8;
        for x in (0..body).step_by(8) {
            vertical_sums::<N, 8>(centre, &pairs, k, x, [&mut *c0, &mut *c1, &mut *c2]);
        }
        for x in body..w {
            vertical_sums::<N, 1>(centre, &pairs, k, x, [&mut *c0, &mut *c1, &mut *c2]);
        }
    }
    for s in [&mut *v0, &mut *v1, &mut *v2] {
        let (first, last) = (s[N], s[N + w - 1]);
        s[..N].fill(first);
        s[N + w..].fill(last);
    }
    // Horizontal part, four pixels at a time (the last group's extra lanes read the
    // replicated padding and are not stored).
    let hs = &mut scratch.horizontal;
    for s in hs.iter_mut() {
        s.resize(groups * 4, 0.0);
    }
    let [h1, h2, h3, h4, h5, h6] = hs;
    for (gi, ((((((c1, c2), c3), c4), c5), c6), x)) in h1
        .chunks_exact_mut(4)
        .zip(h2.chunks_exact_mut(4))
        .zip(h3.chunks_exact_mut(4))
        .zip(h4.chunks_exact_mut(4))
        .zip(h5.chunks_exact_mut(4))
        .zip(h6.chunks_exact_mut(4))
        .zip((0..groups).map(|g| g * 4))
        .enumerate()
    {
        debug_assert_eq!(gi * 4, x);
        horizontal_sums_four::<N>(&v0[x..], &v1[x..], &v2[x..], k, [c1, c2, c3, c4, c5, c6]);
    }
    let (h1, h2, h3, h4, h5, h6) = (&h1[..w], &h2[..w], &h3[..w], &h4[..w], &h5[..w], &h6[..w]);
    for (x, o) in out[..w].iter_mut().enumerate() {
        // The output lines are fresh (a frame's expansion is far larger than L2): asked for
        // 64 pixels ahead, their fetch overlaps the stores.
        prefetch((o as *const Coeffs).wrapping_add(64));
        *o = [
            h3[x] * k.ig11,
            h2[x] * k.ig11,
            h1[x] * k.ig03 + h5[x] * k.ig33,
            h1[x] * k.ig03 + h4[x] * k.ig33,
            h6[x] * k.ig55,
        ];
    }
}

/// OpenCV's border weight ramp in `FarnebackUpdateMatrices`.
pub(crate) const BORDER_WEIGHTS: [f32; 5] = [0.14, 0.14, 0.4472, 0.4472, 0.4472];

/// Scratch rows of [`update_matrices_row`].
#[derive(Default)]
pub(crate) struct UpdateScratch {
    /// The bilinear samples of the second expansion (or the out-of-range stand-in), one plane
    /// per channel (the equations read them eight pixels at a time).
    samples: [Vec<f32>; 5],
    /// The border weight of each pixel of the row.
    weights: Vec<f32>,
    /// Per pixel: the index in the second expansion of the top-left sample, or
    /// [`OUT_OF_RANGE`].
    corner: Vec<u32>,
    /// Per pixel: the four bilinear weights (top left, top right, bottom left, bottom right).
    bilinear: [Vec<f32>; 4],
}

/// The `corner` of a position outside the second expansion.
const OUT_OF_RANGE: u32 = u32::MAX;

/// What [`update_matrices_row`] needs to place its bilinear samples on row `y`.
#[derive(Clone, Copy)]
struct SampleGeometry {
    y: f32,
    /// `w - 1` and `h - 1`: a position is inside when `0 <= x < w - 1`, `0 <= y < h - 1`.
    last_x: f32,
    last_y: f32,
    width: u32,
}

impl SampleGeometry {
    /// For the pixels `x0 .. x0 + 8` with flow `d` (`dx, dy` pairs): the index of each
    /// sample's top-left neighbour in the second expansion (or [`OUT_OF_RANGE`]) and the four
    /// bilinear weights (top left, top right, bottom left, bottom right).
    #[inline(always)]
    fn eight(&self, x0: usize, d: &[f32; 16]) -> ([u32; 8], [[f32; 8]; 4]) {
        const LANES: [f32; 8] = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
        let (mut corner, mut weights) = ([0u32; 8], [[0.0f32; 8]; 4]);
        // `(x0 + l) as f32`, exactly (integers below 2^24), without a 64-bit conversion per
        // lane.
        let base = x0 as f32;
        for l in 0..8 {
            let fx = (base + LANES[l]) + d[2 * l];
            let fy = self.y + d[2 * l + 1];
            let inside = (fx >= 0.0) & (fx < self.last_x) & (fy >= 0.0) & (fy < self.last_y);
            // OpenCV's `floor`, in float arithmetic and the integer from its bits (exact
            // for every position inside; `as` and `floor` do not vectorise).
            let (x1, y1) = (small_floor(fx), small_floor(fy));
            let (ax, ay) = (fx - x1, fy - y1);
            weights[0][l] = (1.0 - ax) * (1.0 - ay);
            weights[1][l] = ax * (1.0 - ay);
            weights[2][l] = (1.0 - ax) * ay;
            weights[3][l] = ax * ay;
            let index = small_float_to_u32(y1)
                .wrapping_mul(self.width)
                .wrapping_add(small_float_to_u32(x1));
            corner[l] = if inside { index } else { OUT_OF_RANGE };
        }
        (corner, weights)
    }
}

/// `v.floor()` for `0 <= v < 2^23`: `v + 2^23` has a unit ulp, so the sum rounds `v` to
/// the nearest integer, which is one too high when above `v`. Other `v` give some value.
#[inline(always)]
fn small_floor(v: f32) -> f32 {
    const TWO_POW_23: f32 = 8_388_608.0;
    let nearest = (v + TWO_POW_23) - TWO_POW_23;
    if nearest > v { nearest - 1.0 } else { nearest }
}

/// `v as u32` for an integral `0 <= v < 2^23`, from the bits of `v + 2^23` (whose mantissa
/// is then `v`); any other `v` gives some value without panicking.
#[inline(always)]
fn small_float_to_u32(v: f32) -> u32 {
    const TWO_POW_23: f32 = 8_388_608.0;
    (v + TWO_POW_23).to_bits().wrapping_sub(TWO_POW_23.to_bits())
}

/// `FarnebackUpdateMatrices` for row `y`: from the expansions `c0`, `c1` (`w x h` each) and
/// the row's flow `(dx, dy)` pairs, writes `G11, G12, G22, h1, h2` into `m_row` as five
/// planes of `w` (`m_row[k * w + x]`).
///
/// Two passes over the row. First the bilinear samples of `c1` at `x + d`, one pixel's 5
/// lanes at a time, stored as five planes (an out-of-range position samples `[0, 0, c0[2],
/// c0[3], c0[4]]`, which makes the in-range formulas give exactly OpenCV's out-of-range
/// values, as `(c + c) * 0.5 = c`; stored per pixel, the second pass had to pick them out
/// lane by lane and was 4-6 % slower). Then the normal equations from the samples, `c0`, the
/// flow and the border weight, with the same arithmetic for every pixel (a weight of 1
/// multiplies exactly). A position is in range
/// when `0 <= x + dx < w - 1` and `0 <= y + dy < h - 1` (OpenCV's test on `floor`, done on
/// the float; a NaN position, which finite frames never produce, counts as out of range).
#[inline(always)]
pub(crate) fn update_matrices_row(
    c0: &[Coeffs],
    c1: &[Coeffs],
    (w, h): (usize, usize),
    flow_row: &[f32],
    y: usize,
    scratch: &mut UpdateScratch,
    m_row: &mut [f32],
) {
    let border = BORDER_WEIGHTS.len();
    let row0 = &c0[y * w..(y + 1) * w];
    let c1 = &c1[..w * h];
    let flow_row = &flow_row[..2 * w];
    let UpdateScratch {
        samples,
        weights,
        corner,
        bilinear,
    } = scratch;
    for plane in samples.iter_mut() {
        plane.resize(w, 0.0);
    }
    corner.resize(w, 0);
    for b in bilinear.iter_mut() {
        b.resize(w, 0.0);
    }
    let [s0, s1, s2, s3, s4] = samples;
    let (s0, s1, s2, s3, s4) = (
        &mut s0[..w],
        &mut s1[..w],
        &mut s2[..w],
        &mut s3[..w],
        &mut s4[..w],
    );
    let corner = &mut corner[..w];
    let [b00, b01, b10, b11] = bilinear;
    let (b00, b01, b10, b11) = (&mut b00[..w], &mut b01[..w], &mut b10[..w], &mut b11[..w]);
    let (wl, hl) = ((w - 1) as f32, (h - 1) as f32);
    let yf = y as f32;
    // The positions and weights first, eight independent lanes at a time (that vectorises,
    // the float-to-integer conversions included); then the gathers.
    let geometry = SampleGeometry {
        y: yf,
        last_x: wl,
        last_y: hl,
        width: w as u32,
    };
    for (block, d) in flow_row.chunks(16).enumerate() {
        let x0 = block * 8;
        let n = d.len() / 2;
        // The next row's flow, a row ahead (see `imgproc::prefetch`).
        prefetch(d.as_ptr().wrapping_add(2 * w));
        if let Ok(d) = <&[f32; 16]>::try_from(d) {
            // Fixed-length copies (a variable length would call `memcpy`).
            let (c, a) = geometry.eight(x0, d);
            corner[x0..x0 + 8].copy_from_slice(&c);
            for (dst, src) in [&mut *b00, &mut *b01, &mut *b10, &mut *b11].into_iter().zip(&a) {
                dst[x0..x0 + 8].copy_from_slice(src);
            }
        } else {
            // The last partial block, through a zero-padded copy (the extra lanes go nowhere).
            let mut padded = [0.0f32; 16];
            padded[..d.len()].copy_from_slice(d);
            let (c, a) = geometry.eight(x0, &padded);
            corner[x0..x0 + n].copy_from_slice(&c[..n]);
            for (dst, src) in [&mut *b00, &mut *b01, &mut *b10, &mut *b11].into_iter().zip(&a) {
                dst[x0..x0 + n].copy_from_slice(&src[..n]);
            }
        }
    }
    for (x, (((((p0, &c), &a00), &a01), &a10), &a11)) in row0
        .iter()
        .zip(corner.iter())
        .zip(b00.iter())
        .zip(b01.iter())
        .zip(b10.iter())
        .zip(b11.iter())
        .enumerate()
    {
        let mut sample = [0.0, 0.0, p0[2], p0[3], p0[4]];
        if c != OUT_OF_RANGE {
            let i0 = c as usize;
            // A row ahead: the second-frame row the next output row reads first (`i0 + w` is
            // read now, so its lines are cached by then) and the next first-frame row. Without
            // these, 1280x720 stalled on L3 here (`imgproc::prefetch`); 640x480 fits in L3 anyway.
            prefetch(c1.as_ptr().wrapping_add(i0 + 2 * w));
            prefetch((p0 as *const Coeffs).wrapping_add(w));
            // In range: `i0 + w + 1 <= (h - 1) w + w - 1`. One bounds check for the block.
            let block = &c1[i0..i0 + w + 2];
            let (q00, q01, q10, q11) = (block[0], block[1], block[w], block[w + 1]);
            // Whole-array arithmetic (a 4-lane vector and one lane), summed in the same order.
            let (mut t0, mut t1, mut t2, mut t3) = ([0f32; 5], [0f32; 5], [0f32; 5], [0f32; 5]);
            for c in 0..5 {
                t0[c] = a00 * q00[c];
                t1[c] = a01 * q01[c];
                t2[c] = a10 * q10[c];
                t3[c] = a11 * q11[c];
            }
            for c in 0..5 {
                sample[c] = t0[c] + t1[c] + t2[c] + t3[c];
            }
        }
        (s0[x], s1[x], s2[x], s3[x], s4[x]) = (sample[0], sample[1], sample[2], sample[3], sample[4]);
    }
    let y_scale = if y < border { BORDER_WEIGHTS[y] } else { 1.0 }
        * if y + border >= h {
            BORDER_WEIGHTS[h - y - 1]
        } else {
            1.0
        };
    weights.clear();
    weights.resize(w, y_scale);
    for (x, weight) in weights.iter_mut().enumerate().take(border) {
        *weight *= BORDER_WEIGHTS[x];
    }
    for (x, weight) in weights.iter_mut().enumerate().skip(w.saturating_sub(border)) {
        *weight *= BORDER_WEIGHTS[w - x - 1];
    }
    let (m0, rest) = m_row[..5 * w].split_at_mut(w);
    let (m1, rest) = rest.split_at_mut(w);
    let (m2, rest) = rest.split_at_mut(w);
    let (m3, m4) = rest.split_at_mut(w);
    let (s0, s1, s2, s3, s4) = (&s0[..w], &s1[..w], &s2[..w], &s3[..w], &s4[..w]);
    for (x, (((((((p0, d), &scale), o0), o1), o2), o3), o4)) in row0
        .iter()
        .zip(flow_row.chunks_exact(2))
        .zip(weights.iter())
        .zip(m0.iter_mut())
        .zip(m1.iter_mut())
        .zip(m2.iter_mut())
        .zip(m3.iter_mut())
        .zip(m4.iter_mut())
        .enumerate()
    {
        let s = [s0[x], s1[x], s2[x], s3[x], s4[x]];
        let (dx, dy) = (d[0], d[1]);
        let r4 = (p0[2] + s[2]) * 0.5;
        let r5 = (p0[3] + s[3]) * 0.5;
        let r6 = (p0[4] + s[4]) * 0.25;
        let r2 = (p0[0] - s[0]) * 0.5 + (r4 * dy + r6 * dx);
        let r3 = (p0[1] - s[1]) * 0.5 + (r6 * dy + r5 * dx);
        let (r2, r3, r4, r5, r6) = (r2 * scale, r3 * scale, r4 * scale, r5 * scale, r6 * scale);
        *o0 = r4 * r4 + r6 * r6;
        *o1 = (r4 + r5) * r6;
        *o2 = r5 * r5 + r6 * r6;
        *o3 = r4 * r2 + r6 * r3;
        *o4 = r6 * r2 + r5 * r3;
    }
}

/// [`update_matrices_row`] as a [`pulp::WithSimd`] operation.
pub(crate) struct UpdateMatricesRow<'a> {
    pub c0: &'a [Coeffs],
    pub c1: &'a [Coeffs],
    pub size: (usize, usize),
    pub flow_row: &'a [f32],
    pub y: usize,
    pub scratch: &'a mut UpdateScratch,
    pub m_row: &'a mut [f32],
}

impl pulp::WithSimd for UpdateMatricesRow<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        update_matrices_row(
            self.c0,
            self.c1,
            self.size,
            self.flow_row,
            self.y,
            self.scratch,
            self.m_row,
        );
    }
}

/// [`poly_expand_row_fixed`] as a [`pulp::WithSimd`] operation.
pub(crate) struct PolyExpandRow<'a, const N: usize> {
    pub src: &'a ImageF32,
    pub taps: &'a PolyTaps<'a>,
    pub y: usize,
    pub scratch: &'a mut PolyRowScratch,
    pub out: &'a mut [Coeffs],
}

impl<const N: usize> pulp::WithSimd for PolyExpandRow<'_, N> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        poly_expand_row_fixed::<N>(self.src, self.taps, self.y, self.scratch, self.out);
    }
}

/// Rows per band of the box filter's running vertical sum. Fixed (not per thread) so that
/// the output does not depend on the thread count.
pub(crate) const BAND_ROWS: usize = 32;

/// Solves the smoothed 2x2 system of one pixel (OpenCV's `idet` with `+ 1e-3`).
#[inline(always)]
pub(crate) fn solve(g11: f64, g12: f64, g22: f64, h1: f64, h2: f64, out: &mut [f32]) {
    let idet = 1.0 / (g11 * g22 - g12 * g12 + 1e-3);
    out[0] = ((g11 * h2 - g12 * h1) * idet) as f32;
    out[1] = ((g22 * h1 - g12 * h2) * idet) as f32;
}

/// [`solve`] for window sums `sums` = [g11, g12, g22, h1, h2] times `scale` (the window's
/// 1 / area).
#[inline(always)]
pub(crate) fn solve_scaled(sums: &[f64; 5], scale: f64, out: &mut [f32]) {
    solve(
        sums[0] * scale,
        sums[1] * scale,
        sums[2] * scale,
        sums[3] * scale,
        sums[4] * scale,
        out,
    );
}

/// `FarnebackUpdateFlow_Blur` with its interleaved matrix update: one flow iteration of the
/// box window. The normal equations of each row come from the expansions `c0`, `c1` and the
/// flow `flow_in` ([`update_matrices_row`]) as the running vertical sum needs them, into a
/// ring of `2 (winsize / 2) + 2` rows (a few hundred KiB, so they stay in L2), and are box-averaged
/// and solved into `flow_out`. OpenCV keeps a frame-sized matrix plane and updates it in
/// place behind the sweep; here nothing frame-sized but the flow is written or read back, and
/// the reads of the old flow never see the new one (two buffers), which is what OpenCV's lag
/// of `winsize` rows ensures.
///
/// The vertical sums (f64, as OpenCV) restart at each band of [`BAND_ROWS`] rows, so the
/// rounding does not depend on how the bands are split among threads. The bands are split
/// into `groups` runs of consecutive bands, one task each; a run computes each row's
/// equations once, plus the `winsize - 1` rows it shares with its neighbours. A row's
/// equations depend on nothing but that row, so any split gives the same bytes.
#[allow(clippy::too_many_arguments)]
pub(crate) fn update_flow_box(
    c0: &[Coeffs],
    c1: &[Coeffs],
    (w, h): (usize, usize),
    winsize: usize,
    flow_in: &[f32],
    flow_out: &mut [f32],
    groups: usize,
    pool: &BufferPool,
) {
    let bands = h.div_ceil(BAND_ROWS);
    let bands_per_group = bands.div_ceil(groups.clamp(1, bands.max(1)));
    let simd = pulp::Arch::new();
    flow_out[..w * h * 2]
        .par_chunks_mut(bands_per_group * BAND_ROWS * w * 2)
        .enumerate()
        .for_each(|(group, out)| {
            let ring_rows = 2 * (winsize / 2) + 2;
            let mut ring = pool.floats_to_overwrite(ring_rows * 5 * w);
            let op = BoxGroup {
                c0,
                c1,
                size: (w, h),
                winsize,
                flow_in,
                first_band: group * bands_per_group,
                ring: &mut ring,
                out,
            };
            simd.dispatch(op);
            pool.recycle_floats(ring);
        });
}

/// One run of bands of [`update_flow_box`] as a [`pulp::WithSimd`] operation (a struct:
/// closures are not reliably inlined into pulp's `#[target_feature]` function).
struct BoxGroup<'a> {
    c0: &'a [Coeffs],
    c1: &'a [Coeffs],
    size: (usize, usize),
    winsize: usize,
    flow_in: &'a [f32],
    first_band: usize,
    /// `2 (winsize / 2) + 2` rows of normal equations (five planes of `w` each).
    ring: &'a mut [f32],
    /// The flow rows of the run's bands.
    out: &'a mut [f32],
}

impl pulp::WithSimd for BoxGroup<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        box_group(self);
    }
}

/// A ring of rows of normal equations, computed in order: rows `next..` are still to do. Row
/// `y` lives in slot `y % (2r + 2)`; at output row `y` the sums read rows `y + r` and
/// `y - r - 1` (clamped to the image), `2r + 1` apart, so no slot still needed is
/// overwritten.
struct EquationRing<'a> {
    c0: &'a [Coeffs],
    c1: &'a [Coeffs],
    size: (usize, usize),
    flow_in: &'a [f32],
    rows: &'a mut [f32],
    next: usize,
    scratch: UpdateScratch,
}

impl EquationRing<'_> {
    /// Computes the equations of every row up to `y` (clamped to the image).
    #[inline(always)]
    fn fill_to(&mut self, y: usize) {
        let (w, h) = self.size;
        let slots = self.rows.len() / (5 * w);
        while self.next <= y.min(h - 1) {
            let row = self.next;
            let slot = row % slots;
            update_matrices_row(
                self.c0,
                self.c1,
                self.size,
                &self.flow_in[row * w * 2..(row + 1) * w * 2],
                row,
                &mut self.scratch,
                &mut self.rows[slot * 5 * w..(slot + 1) * 5 * w],
            );
            self.next += 1;
        }
    }

    /// The equations of row `y`, clamped to the image (computed by [`Self::fill_to`]).
    #[inline(always)]
    fn row(&self, y: isize) -> &[f32] {
        let (w, h) = self.size;
        let slots = self.rows.len() / (5 * w);
        let slot = y.clamp(0, h as isize - 1) as usize % slots;
        &self.rows[slot * 5 * w..(slot + 1) * 5 * w]
    }
}

/// The flow of the rows of one run of bands of [`update_flow_box`].
#[inline(always)]
fn box_group(b: BoxGroup<'_>) {
    let BoxGroup {
        c0,
        c1,
        size: (w, h),
        winsize,
        flow_in,
        first_band,
        ring,
        out,
    } = b;
    let r = winsize / 2;
    let scale = 1.0 / (winsize * winsize) as f64;
    let pad = r + 1;
    let pw = w + 2 * pad;
    let mut vsum = vec![0.0f64; pw * 5];
    let start = (first_band * BAND_ROWS).saturating_sub(r);
    let mut equations = EquationRing {
        c0,
        c1,
        size: (w, h),
        flow_in,
        rows: ring,
        next: start,
        scratch: UpdateScratch::default(),
    };
    for (band, out) in out.chunks_mut(BAND_ROWS * w * 2).enumerate() {
        let y0 = (first_band + band) * BAND_ROWS;
        equations.fill_to(y0 + r);
        for (plane, c) in vsum.chunks_exact_mut(pw).zip(0..) {
            let inner = &mut plane[pad..pad + w];
            inner.fill(0.0);
            for j in -(r as isize)..=r as isize {
                for (s, &v) in inner
                    .iter_mut()
                    .zip(&equations.row(y0 as isize + j)[c * w..(c + 1) * w])
                {
                    *s += f64::from(v);
                }
            }
        }
        for (i, frow) in out.chunks_exact_mut(w * 2).enumerate() {
            let y = (y0 + i) as isize;
            if i > 0 {
                equations.fill_to(y as usize + r);
                let (add, sub) = (equations.row(y + r as isize), equations.row(y - r as isize - 1));
                for ((plane, add), sub) in vsum
                    .chunks_exact_mut(pw)
                    .zip(add.chunks_exact(w))
                    .zip(sub.chunks_exact(w))
                {
                    for ((s, &a), &b) in plane[pad..pad + w].iter_mut().zip(add).zip(sub) {
                        *s += f64::from(a) - f64::from(b);
                    }
                }
            }
            box_row(&mut vsum, w, r, scale, frow);
        }
    }
}

/// Solves one output row from the vertical sums `vsum` (five planes of `w + 2 (r + 1)`, the
/// row's sums in the middle `w`): replicates the edge columns into the padding, then runs the
/// horizontal sum over columns `x - r ..= x + r` and solves.
#[inline(always)]
fn box_row(vsum: &mut [f64], w: usize, r: usize, scale: f64, frow: &mut [f32]) {
    let pad = r + 1;
    let pw = w + 2 * pad;
    for plane in vsum.chunks_exact_mut(pw) {
        let (first, last) = (plane[pad], plane[pad + w - 1]);
        plane[..pad].fill(first);
        plane[pad + w..].fill(last);
    }
    let (v0, rest) = vsum.split_at(pw);
    let (v1, rest) = rest.split_at(pw);
    let (v2, rest) = rest.split_at(pw);
    let (v3, v4) = rest.split_at(pw);
    let planes = [v0, v1, v2, v3, &v4[..pw]];
    let mut acc = [0.0f64; 5];
    for (a, plane) in acc.iter_mut().zip(planes) {
        for &v in &plane[1..2 * r + 2] {
            *a += v;
        }
    }
    let n = w - 1;
    // Per term, the columns entering and leaving the window as it moves right.
    let added = planes.map(|p| window(p, pad + r + 1, n));
    let removed = planes.map(|p| window(p, pad - r, n));
    let (first, rest) = frow[..2 * w].split_at_mut(2);
    solve_scaled(&acc, scale, first);
    // Four pixels at a time: their window sums (a serial chain per term) into registers,
    // then the four solves side by side (they vectorise). The columns come in lockstep
    // chunks of four (a zip of exact chunks, which compiles to one counted loop with no
    // bounds checks; indexing ten slices by `x` checked each access).
    let quads = |t: usize| added[t].chunks_exact(4).zip(removed[t].chunks_exact(4));
    let columns = quads(0).zip(quads(1)).zip(quads(2)).zip(quads(3)).zip(quads(4));
    let (body, tail) = rest.split_at_mut(8 * (n / 4));
    for (out, ((((c0, c1), c2), c3), c4)) in body.chunks_exact_mut(8).zip(columns) {
        // The flow output lines, fresh, 64 pixels ahead.
        prefetch(out.as_ptr().wrapping_add(128));
        let terms = [c0, c1, c2, c3, c4];
        let mut sums = [[0.0f64; 4]; 5];
        for lane in 0..4 {
            for (a, (add, sub)) in acc.iter_mut().zip(terms) {
                *a += add[lane] - sub[lane];
            }
            for (s, a) in sums.iter_mut().zip(acc) {
                s[lane] = a;
            }
        }
        let out: &mut [f32; 8] = out.try_into().expect("8 values");
        solve_four(&sums, scale, out);
    }
    for (x, o) in (4 * (n / 4)..).zip(tail.chunks_exact_mut(2)) {
        for t in 0..5 {
            acc[t] += added[t][x] - removed[t][x];
        }
        solve_scaled(&acc, scale, o);
    }
}

/// [`solve_scaled`] for four pixels (`sums[term][pixel]`), with the same arithmetic.
#[inline(always)]
fn solve_four(sums: &[[f64; 4]; 5], scale: f64, out: &mut [f32; 8]) {
    for lane in 0..4 {
        let (g11, g12, g22) = (
            sums[0][lane] * scale,
            sums[1][lane] * scale,
            sums[2][lane] * scale,
        );
        let (h1, h2) = (sums[3][lane] * scale, sums[4][lane] * scale);
        let idet = 1.0 / (g11 * g22 - g12 * g12 + 1e-3);
        out[2 * lane] = ((g11 * h2 - g12 * h1) * idet) as f32;
        out[2 * lane + 1] = ((g22 * h1 - g12 * h2) * idet) as f32;
    }
}

/// `p[start..start + n]`.
#[inline(always)]
fn window(p: &[f64], start: usize, n: usize) -> &[f64] {
    &p[start..start + n]
}

/// Bilinear upsampling of a 2-channel flow from `src_w x src_h` to `dst_w x dst_h`, times
/// `scale`: `imgproc::resize::resize_linear` (same taps, same arithmetic) followed by the
/// multiplication, in one pass.
#[must_use]
pub(crate) fn upscale_flow(
    flow: &[f32],
    (src_w, src_h): (usize, usize),
    (dst_w, dst_h): (usize, usize),
    scale: f32,
    pool: &BufferPool,
) -> Vec<f32> {
    let xt = linear_taps(src_w, dst_w);
    let yt = linear_taps(src_h, dst_h);
    // Each source row interpolated horizontally once (the plain version does it for every
    // output row that reads it; the values are the same).
    let mut rows = pool.floats_to_overwrite(src_h * dst_w * 2);
    rows.par_chunks_mut(dst_w * 2)
        .zip(flow.par_chunks(src_w * 2))
        .for_each(|(buf, row)| {
            for (b, &(s, s1, f)) in buf.chunks_exact_mut(2).zip(&xt) {
                let (p, q) = (&row[2 * s..2 * s + 2], &row[2 * s1..2 * s1 + 2]);
                b[0] = p[0] * (1.0 - f) + q[0] * f;
                b[1] = p[1] * (1.0 - f) + q[1] * f;
            }
        });
    let mut out = pool.floats_to_overwrite(dst_w * dst_h * 2);
    out.par_chunks_mut(dst_w * 2)
        .zip(&yt)
        .for_each(|(dst, &(sy, sy1, fy))| {
            let h0 = &rows[sy * dst_w * 2..(sy + 1) * dst_w * 2];
            let h1 = &rows[sy1 * dst_w * 2..(sy1 + 1) * dst_w * 2];
            let b0 = 1.0 - fy;
            for ((d, &a), &b) in dst.iter_mut().zip(h0).zip(h1) {
                *d = (b0 * a + fy * b) * scale;
            }
        });
    pool.recycle_floats(rows);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_floor_and_conversion_match_the_std_ones() {
        // Integers, halves (ties of the rounding), values just off integers, and the ends of
        // the range.
        let mut values = vec![
            0.0f32,
            0.25,
            0.5,
            1.5,
            2.5,
            1e-7,
            0.999_999_9,
            8_388_607.0,
            8_388_606.5,
        ];
        for i in 0..20_000u32 {
            let v = i as f32 * 0.137;
            values.extend([
                v,
                v.next_up(),
                v.next_down().max(0.0),
                (i as f32).next_down().max(0.0),
            ]);
        }
        for v in values {
            assert_eq!(small_floor(v), v.floor(), "{v}");
            assert_eq!(small_float_to_u32(v.floor()), v.floor() as u32, "{v}");
        }
    }
}
