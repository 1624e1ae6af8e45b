//! Pyramidal Lucas-Kanade point tracking (Lucas and Kanade 1981; the pyramidal scheme of
//! J.-Y. Bouguet, "Pyramidal implementation of the Lucas Kanade feature tracker", Intel 2000),
//! faithful to OpenCV's `calcOpticalFlowPyrLK` (video/src/lkpyramid.cpp), with Shi-Tomasi
//! corners ([`crate::features::corners`]) as its detector and an optional forward-backward check
//! (Kalal et al., "Forward-backward error", ICPR 2010).
//!
//! Algorithm, as OpenCV:
//! - Pyramid: level 0 is the frame, each next level OpenCV's `pyrDown` (5x5 binomial kernel
//!   `[1 4 6 4 1]^2 / 256`, reflect-101 border, size `((w + 1) / 2, (h + 1) / 2)`, rounded).
//!   Levels stop early, as `buildOpticalFlowPyramid`, when the next level would be no larger than
//!   the window.
//! - Per level the Scharr derivatives of the first frame (`[3 10 3]` smoothing, central
//!   difference; `i16`), zero outside the image; images padded by reflection. Unlike OpenCV,
//!   which stores whole derivative planes per level, they are computed for each window's
//!   pixels when the window is sampled (the same integers): a few hundred windows cover a
//!   fraction of the image, and the planes were most of the pyramid's time and memory traffic.
//! - Per point, from the coarsest level: the window of the first frame and its derivatives are
//!   sampled with 14-bit fixed-point bilinear weights (intensities kept with 5 fractional bits),
//!   the 2x2 gradient matrix G is formed; if its smallest eigenvalue divided by the window area
//!   is below `min_eig_threshold` the point is lost. Then Newton steps `d = G^-1 b` on the second
//!   frame until `|d|^2 <= epsilon^2` or `max_iter` steps, with OpenCV's oscillation test (two
//!   opposite steps: take half). The result at one level, doubled, starts the next.
//! - The error is the mean absolute difference over the window at level 0 (OpenCV's `err`).
//! - Forward-backward: when `fb_threshold > 0`, every tracked point is tracked back from the
//!   second frame and rejected if it lands farther than `fb_threshold` pixels from its start.
//!
//! Integer sums are exact (`i64`), where OpenCV accumulates in `float`; the difference is
//! below OpenCV's own float rounding. Speed: the window loops run over rows rounded up to whole
//! 8-lane vectors (the columns past the window masked to zero), specialised for the constant
//! row lengths 8..=32, and the per-point tracking (window derivatives included) and the
//! `pyrDown` rows are compiled for AVX2 through `pulp` dispatch; all of it is integer
//! arithmetic, so every path gives the same result. Points run in parallel (rayon,
//! order-preserving), the pyramid rows too, and `detect_and_track` builds both pyramids while
//! the corners are found; output is the same for any thread count.
//!
//! Conventions: x = column, y = row, pixel centres at integers; a point's window is centred
//! on it (`(win_size - 1) / 2` either side).

use datasets::GrayImage;
use rayon::prelude::*;

use crate::error::MethodError;
use crate::features::corners::{ShiTomasiParams, good_features_to_track, reflect101};
use crate::flow::registry::{MethodKind, MethodSpec, ParamSpec};
use crate::flow::{FlowMethod, SparseFlow, Track, TrackStatus};
use crate::imgproc::pool;
use crate::parallel::with_workers_awake;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The registry name.
pub const NAME: &str = "lucas-kanade";

/// Tracker parameters, named as OpenCV's `calcOpticalFlowPyrLK` arguments.
#[derive(Clone, Debug, PartialEq)]
pub struct PyrLkParams {
    /// Side of the square search window (OpenCV default `winSize = Size(21, 21)`).
    pub win_size: usize,
    /// Index of the coarsest pyramid level; 0 = no pyramid (OpenCV default `maxLevel = 3`).
    pub max_level: usize,
    /// Newton steps per level at most (OpenCV default criteria `COUNT + EPS, 30, 0.01`).
    pub max_iter: usize,
    /// Stop when a step is shorter than this, pixels (OpenCV default 0.01).
    pub epsilon: f32,
    /// Smallest eigenvalue of G over the window area below which a point is lost (OpenCV
    /// default `minEigThreshold = 1e-4`).
    pub min_eig_threshold: f32,
    /// Forward-backward rejection distance in pixels; 0 disables the check (off by default,
    /// as OpenCV has none; Kalal et al. use a median threshold, a fixed one is common practice).
    pub fb_threshold: f32,
}

impl Default for PyrLkParams {
    fn default() -> Self {
        Self {
            win_size: 21,
            max_level: 3,
            max_iter: 30,
            epsilon: 0.01,
            min_eig_threshold: 1e-4,
            fb_threshold: 0.0,
        }
    }
}

/// A pyramid level: the image padded by reflection with `pad` pixels on every side (its
/// Scharr derivatives are computed per window, see [`window_derivatives`]).
#[derive(Clone, Debug, PartialEq)]
struct Level {
    width: usize,
    height: usize,
    pad: usize,
    /// Padded row length.
    stride: usize,
    image: Vec<u8>,
}

impl Drop for Level {
    /// The plane goes back to its pool for the next pyramid.
    fn drop(&mut self) {
        pool::give(std::mem::take(&mut self.image));
    }
}

/// The image pyramid of one frame for a given window.
#[derive(Clone, Debug, PartialEq)]
pub struct LkPyramid {
    levels: Vec<Level>,
    win_size: usize,
}

impl LkPyramid {
    /// Builds the pyramid of `frame` for `params`.
    pub fn new(method: &str, frame: &GrayImage, params: &PyrLkParams) -> Result<Self, MethodError> {
        let (w, h) = frame.dimensions();
        let win = params.win_size;
        if w < win || h < win {
            return Err(MethodError::ImageTooSmall {
                method: method.to_string(),
                width: w,
                height: h,
                reason: format!("win_size = {win} needs at least {win}x{win}"),
            });
        }
        // Room for the window rows read in whole chunks (`padded_win(win) + 1` pixels).
        let pad = padded_win(win) + 1;
        let mut levels = Vec::with_capacity(params.max_level + 1);
        // Level 0 is the frame itself (no copy); each further one is reduced from the last.
        let mut reduced: Option<GrayImage> = None;
        for level in 0..=params.max_level {
            if level > 0 {
                let smaller = pooled_pyr_down(reduced.as_ref().unwrap_or(frame));
                if let Some(done) = reduced.replace(smaller) {
                    pool::give(done.into_vec());
                }
            }
            let current = reduced.as_ref().unwrap_or(frame);
            let (cw, ch) = current.dimensions();
            levels.push(Level::new(current, pad));
            // OpenCV's buildOpticalFlowPyramid: stop when the next level is no larger than
            // the window.
            if cw.div_ceil(2) <= win || ch.div_ceil(2) <= win {
                break;
            }
        }
        if let Some(done) = reduced {
            pool::give(done.into_vec());
        }
        Ok(Self {
            levels,
            win_size: win,
        })
    }

    /// The number of levels (coarsest index + 1).
    #[must_use]
    pub fn len(&self) -> usize {
        self.levels.len()
    }

    /// Always false: a pyramid has level 0.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.levels.is_empty()
    }

    /// The unpadded image of `level`, for tests and inspection.
    #[must_use]
    pub fn level_image(&self, level: usize) -> GrayImage {
        let l = &self.levels[level];
        GrayImage::from_fn(l.width, l.height, |x, y| {
            l.image[(y + l.pad) * l.stride + x + l.pad]
        })
    }

    /// The Scharr derivatives (dx, dy) of `level` at (x, y), as the tracker computes them.
    #[must_use]
    pub fn level_deriv(&self, level: usize, x: usize, y: usize) -> (i16, i16) {
        let l = &self.levels[level];
        let (mut t0, mut t1, mut dx, mut dy) = ([0i16; 3], [0i16; 3], [0i16; 1], [0i16; 1]);
        window_derivatives(l, x + l.pad, y + l.pad, 1, 1, &mut t0, &mut t1, &mut dx, &mut dy);
        (dx[0], dy[0])
    }
}

impl Level {
    fn new(image: &GrayImage, pad: usize) -> Self {
        let (w, h) = image.dimensions();
        let stride = w + 2 * pad;
        let rows = h + 2 * pad;
        // A pooled buffer (see `imgproc::pool`): the image is written whole below.
        let mut padded = pool::take::<u8>(stride * rows);
        padded.par_chunks_mut(stride).enumerate().for_each(|(py, row)| {
            let src = image.row(reflect101(py as isize - pad as isize, h));
            row[pad..pad + w].copy_from_slice(src);
            if pad < w {
                // One reflection reaches every margin pixel: the margins are the mirrored
                // runs next to the edge pixels (reflect-101), copied without per-pixel
                // index arithmetic.
                let (left, rest) = row.split_at_mut(pad);
                let right = &mut rest[w..];
                for (dst, &v) in left.iter_mut().rev().zip(&src[1..=pad]) {
                    *dst = v;
                }
                for (dst, &v) in right.iter_mut().zip(src[w - 1 - pad..w - 1].iter().rev()) {
                    *dst = v;
                }
            } else {
                for px in (0..pad).chain(pad + w..stride) {
                    row[px] = src[reflect101(px as isize - pad as isize, w)];
                }
            }
        });
        Self {
            width: w,
            height: h,
            pad,
            stride,
            image: padded,
        }
    }
}

/// OpenCV's `calcScharrDeriv` (`[3 10 3]` smoothing, central difference) of the `rows` x `cols`
/// pixels of `l` from padded coordinates (`px0`, `py0`), zero outside the image (the padding
/// of OpenCV's derivative planes), into `dx`, `dy` (rows of `cols`); `t0`, `t1` hold `cols + 2`
/// values. The padded image holds the reflect-101 border, so the pixels next to the edge get
/// OpenCV's reflected derivatives. Needs `px0, py0 >= 1` and one padded pixel beyond the block
/// on the right and below, which the tracker's windows leave (`pad = padded_win(win) + 1`).
///
/// Computed per window while tracking instead of as whole derivative planes per level: the
/// windows of a few hundred points cover a fraction of the image, and the planes were most of
/// the pyramid's memory traffic. All in `i16`, which holds every value exactly: the vertical
/// sums are at most `16 * 255`, the differences at most `255`, the results at most `16 * 255`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn window_derivatives(
    l: &Level,
    px0: usize,
    py0: usize,
    rows: usize,
    cols: usize,
    t0: &mut [i16],
    t1: &mut [i16],
    dx: &mut [i16],
    dy: &mut [i16],
) {
    let (t0, t1) = (&mut t0[..cols + 2], &mut t1[..cols + 2]);
    // The block's columns inside the image: lo..hi.
    let lo = l.pad.saturating_sub(px0).min(cols);
    let hi = (l.pad + l.width).saturating_sub(px0).clamp(lo, cols);
    for y in 0..rows {
        let (rx, ry) = (&mut dx[y * cols..][..cols], &mut dy[y * cols..][..cols]);
        let py = py0 + y;
        if py < l.pad || py >= l.pad + l.height || lo == hi {
            rx.fill(0);
            ry.fill(0);
            continue;
        }
        let row = |r: usize| &l.image[r * l.stride + px0 - 1..][..cols + 2];
        let (r0, r1, r2) = (row(py - 1), row(py), row(py + 1));
        for x in 0..cols + 2 {
            let (a, b, c) = (i16::from(r0[x]), i16::from(r1[x]), i16::from(r2[x]));
            t0[x] = (a + c) * 3 + b * 10;
            t1[x] = c - a;
        }
        let (t0a, t0c) = (&t0[..cols], &t0[2..cols + 2]);
        let (t1a, t1b, t1c) = (&t1[..cols], &t1[1..cols + 1], &t1[2..cols + 2]);
        for x in 0..cols {
            rx[x] = t0c[x] - t0a[x];
            ry[x] = (t1c[x] + t1a[x]) * 3 + t1b[x] * 10;
        }
        for r in [rx, ry] {
            r[..lo].fill(0);
            r[hi..].fill(0);
        }
    }
}

/// OpenCV's `pyrDown`: 5x5 binomial blur and decimation by two, reflect-101 borders.
///
/// Per output row the five source rows are summed vertically (`[1 4 6 4 1]`), then split into
/// the even and odd columns so that the horizontal pass over the kept (even) columns reads
/// contiguous slices; everything in `u16` (16 AVX2 lanes), which holds every sum exactly (at
/// most `256 * 255 + 128`). Rows run in parallel, each through [`pulp::Arch::dispatch`]; the
/// integer sums are exact, so the result equals the plain reference bit for bit.
#[must_use]
pub fn pyr_down(src: &GrayImage) -> GrayImage {
    let mut dst = GrayImage::new(src.width().div_ceil(2), src.height().div_ceil(2));
    pyr_down_into(src, &mut dst);
    dst
}

/// [`pyr_down`] into a pooled buffer (the pyramid's intermediate levels are given back once
/// copied into their padded planes): no zeroing, no fresh pages.
fn pooled_pyr_down(src: &GrayImage) -> GrayImage {
    let (dw, dh) = (src.width().div_ceil(2), src.height().div_ceil(2));
    // The buffer has exactly dw * dh pixels, so `from_vec` accepts it.
    let mut dst =
        GrayImage::from_vec(dw, dh, pool::take::<u8>(dw * dh)).unwrap_or_else(|_| GrayImage::new(dw, dh));
    pyr_down_into(src, &mut dst);
    dst
}

/// [`pyr_down`] of `src` into `dst`, which must be its size; every pixel is written.
fn pyr_down_into(src: &GrayImage, dst: &mut GrayImage) {
    let (w, h) = src.dimensions();
    let dw = w.div_ceil(2);
    if w == 0 || h == 0 || dst.dimensions() != (dw, h.div_ceil(2)) {
        return;
    }
    let arch = pulp::Arch::new();
    dst.as_mut_slice().par_chunks_mut(dw).enumerate().for_each_init(
        || (vec![0u16; w], vec![0u16; w.div_ceil(2)], vec![0u16; w / 2]),
        |(col, even, odd), (y, out)| {
            let rows = std::array::from_fn(|k| src.row(reflect101(2 * y as isize + k as isize - 2, h)));
            arch.dispatch(PyrDownRow {
                rows,
                col,
                even,
                odd,
                out,
            });
        },
    );
}

/// One output row of [`pyr_down`] as a [`pulp::WithSimd`] operation.
struct PyrDownRow<'a> {
    /// The five source rows of the output row.
    rows: [&'a [u8]; 5],
    /// Vertical sums of every column, then split into the even and odd ones.
    col: &'a mut [u16],
    even: &'a mut [u16],
    odd: &'a mut [u16],
    out: &'a mut [u8],
}

impl pulp::WithSimd for PyrDownRow<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        pyr_down_row(self);
    }
}

#[inline(always)]
fn pyr_down_row(row: PyrDownRow<'_>) {
    let PyrDownRow {
        rows: r,
        col,
        even,
        odd,
        out,
    } = row;
    let w = col.len();
    let (r0, r1, r2, r3, r4) = (&r[0][..w], &r[1][..w], &r[2][..w], &r[3][..w], &r[4][..w]);
    for x in 0..w {
        let t = |v: &[u8]| u16::from(v[x]);
        col[x] = t(r0) + t(r4) + 4 * (t(r1) + t(r3)) + 6 * t(r2);
    }
    for ((e, o), pair) in even.iter_mut().zip(odd.iter_mut()).zip(col.chunks_exact(2)) {
        *e = pair[0];
        *o = pair[1];
    }
    if !w.is_multiple_of(2) {
        even[w / 2] = col[w - 1];
    }
    let round = |v: u16| ((v + 128) >> 8) as u8;
    // Interior columns 1..=interior: taps 2x-2 ..= 2x+2 are in range; tap 2x+k is
    // even[x + k/2] for even k, odd[x + (k-1)/2] for odd k.
    let interior = if w >= 5 { (w - 3) / 2 } else { 0 };
    if interior > 0 {
        let (em, e0, ep) = (&even[..interior], &even[1..=interior], &even[2..interior + 2]);
        let (om, o0) = (&odd[..interior], &odd[1..=interior]);
        let dst = &mut out[1..=interior];
        for x in 0..interior {
            dst[x] = round(em[x] + ep[x] + 4 * (om[x] + o0[x]) + 6 * e0[x]);
        }
    }
    // Columns whose 5 taps need reflection: the first and the last one or two.
    let col = |j: usize| {
        if j.is_multiple_of(2) {
            even[j / 2]
        } else {
            odd[j / 2]
        }
    };
    for x in (0..out.len()).filter(|&x| x == 0 || x > interior) {
        let t = |k: isize| col(reflect101(2 * x as isize + k, w));
        out[x] = round(t(-2) + t(2) + 4 * (t(-1) + t(1)) + 6 * t(0));
    }
}

const W_BITS: i32 = 14;
const FLT_SCALE: f32 = 1.0 / (1 << 20) as f32;

#[inline(always)]
fn descale(x: i32, n: i32) -> i32 {
    (x + (1 << (n - 1))) >> n
}

/// Fixed-point bilinear weights as OpenCV (`cvRound` = round half to even).
///
/// They fit in `i16` (at most `2^14`), and are kept so: products of 16-bit operands let the
/// window loops vectorise with 16-bit multiplies on baseline x86-64 (no 32-bit `pmulld`).
#[inline(always)]
fn weights(a: f32, b: f32) -> [i16; 4] {
    let one = (1 << W_BITS) as f32;
    let w00 = ((1.0 - a) * (1.0 - b) * one).round_ties_even() as i16;
    let w01 = (a * (1.0 - b) * one).round_ties_even() as i16;
    let w10 = ((1.0 - a) * b * one).round_ties_even() as i16;
    [w00, w01, w10, (1i16 << W_BITS) - w00 - w01 - w10]
}

/// The window loops run over whole multiples of this many columns (one AVX2 register of
/// `i32`), the columns past the window masked, so they vectorise without a scalar tail.
const LANES: usize = 8;

/// The window row length rounded up to whole vectors.
#[inline(always)]
fn padded_win(win: usize) -> usize {
    win.div_ceil(LANES) * LANES
}

/// Per-thread window buffers (no allocation per point), rows `padded_win(win)` long.
struct Scratch {
    /// Row length of the buffers.
    stride: usize,
    iwin: Vec<i32>,
    /// Window derivatives, x and y in separate planes so the mismatch loop vectorises; zero in
    /// the columns past the window, so those lanes add nothing to the sums.
    ixwin: Vec<i32>,
    iywin: Vec<i32>,
    /// All ones for the window's columns, zero past them (AND masks for the last chunk).
    mask: Vec<i32>,
    /// The Scharr derivatives of the window's pixels and the row and column past it, rows of
    /// `stride + 1` (see [`window_derivatives`]), and that function's row sums.
    dx: Vec<i16>,
    dy: Vec<i16>,
    t0: Vec<i16>,
    t1: Vec<i16>,
}

impl Scratch {
    fn new(win: usize) -> Self {
        let stride = padded_win(win);
        Self {
            stride,
            iwin: vec![0; stride * win],
            ixwin: vec![0; stride * win],
            iywin: vec![0; stride * win],
            mask: (0..stride).map(|x| if x < win { -1 } else { 0 }).collect(),
            dx: vec![0; (stride + 1) * (win + 1)],
            dy: vec![0; (stride + 1) * (win + 1)],
            t0: vec![0; stride + 3],
            t1: vec![0; stride + 3],
        }
    }
}

/// Tracks one point through the pyramids; returns (next, status, error).
///
/// Inlined with its window loops into [`pulp::Arch::dispatch`] by the caller, so they are
/// compiled for the CPU's vector unit (AVX2 has the 8-lane 32-bit multiply the fixed-point
/// sums need); the integer arithmetic is the same on every path.
#[inline(always)]
fn track_point(
    prev: &LkPyramid,
    next: &LkPyramid,
    levels: usize,
    point: [f32; 2],
    params: &PyrLkParams,
    scratch: &mut Scratch,
) -> ([f32; 2], TrackStatus, f32) {
    let win = params.win_size;
    let half = (win as f32 - 1.0) * 0.5;
    let eps_sq = params.epsilon * params.epsilon;
    let area = (win * win) as f32;
    let mut next_pt = [0f32; 2];
    let mut status = TrackStatus::Tracked;
    for level in (0..levels).rev() {
        let li = &prev.levels[level];
        let lj = &next.levels[level];
        let inv = 1.0 / (1u32 << level) as f32;
        let prev_pt = [point[0] * inv - half, point[1] * inv - half];
        if level == levels - 1 {
            next_pt = [point[0] * inv, point[1] * inv];
        } else {
            next_pt = [next_pt[0] * 2.0, next_pt[1] * 2.0];
        }
        let (ipx, ipy) = (prev_pt[0].floor(), prev_pt[1].floor());
        let (cols, rows) = (li.width as f32, li.height as f32);
        let wf = win as f32;
        if ipx < -wf || ipx >= cols || ipy < -wf || ipy >= rows || !ipx.is_finite() || !ipy.is_finite() {
            if level == 0 {
                return (point, TrackStatus::OutOfView, 0.0);
            }
            continue;
        }
        let w = weights(prev_pt[0] - ipx, prev_pt[1] - ipy);
        let (a11, a12, a22) = window_gradient_matrix(li, ipx as isize, ipy as isize, win, &w, scratch);
        let (a11, a12, a22) = (
            a11 as f32 * FLT_SCALE,
            a12 as f32 * FLT_SCALE,
            a22 as f32 * FLT_SCALE,
        );
        let det = a11 * a22 - a12 * a12;
        let min_eig = (a22 + a11 - ((a11 - a22) * (a11 - a22) + 4.0 * a12 * a12).sqrt()) / (2.0 * area);
        // Written so that NaN also counts as too small.
        if min_eig.is_nan() || min_eig < params.min_eig_threshold || det.is_nan() || det < f32::EPSILON {
            if level == 0 {
                return (point, TrackStatus::Lost, 0.0);
            }
            continue;
        }
        let inv_det = 1.0 / det;
        let mut pt = [next_pt[0] - half, next_pt[1] - half];
        let mut prev_delta = [0f32; 2];
        for j in 0..params.max_iter {
            let (inx, iny) = (pt[0].floor(), pt[1].floor());
            if inx < -wf || inx >= cols || iny < -wf || iny >= rows || !inx.is_finite() || !iny.is_finite() {
                if level == 0 {
                    status = TrackStatus::OutOfView;
                }
                break;
            }
            let w = weights(pt[0] - inx, pt[1] - iny);
            let (b1, b2) = window_mismatch(lj, inx as isize, iny as isize, win, &w, scratch);
            let (b1, b2) = (b1 as f32 * FLT_SCALE, b2 as f32 * FLT_SCALE);
            let delta = [(a12 * b2 - a22 * b1) * inv_det, (a12 * b1 - a11 * b2) * inv_det];
            pt = [pt[0] + delta[0], pt[1] + delta[1]];
            next_pt = [pt[0] + half, pt[1] + half];
            if delta[0] * delta[0] + delta[1] * delta[1] <= eps_sq {
                break;
            }
            if j > 0 && (delta[0] + prev_delta[0]).abs() < 0.01 && (delta[1] + prev_delta[1]).abs() < 0.01 {
                next_pt = [next_pt[0] - delta[0] * 0.5, next_pt[1] - delta[1] * 0.5];
                break;
            }
            prev_delta = delta;
        }
        if level == 0 && status == TrackStatus::Tracked {
            return final_error(lj, next_pt, point, half, win, scratch);
        }
    }
    if status == TrackStatus::Tracked {
        (next_pt, status, 0.0)
    } else {
        (point, status, 0.0)
    }
}

/// The gradient matrix G = sum [Ix^2, IxIy; IxIy, Iy^2] over the window at (ix, iy) (unpadded
/// coords) of `li`, sampled with the bilinear weights `w`; fills the scratch windows (image
/// with 5 fractional bits, derivatives zero past the window) for [`window_mismatch`].
#[inline(always)]
fn window_gradient_matrix(
    li: &Level,
    ix: isize,
    iy: isize,
    win: usize,
    w: &[i16; 4],
    scratch: &mut Scratch,
) -> (i64, i64, i64) {
    // Constant row lengths, as in `window_mismatch`.
    match scratch.stride {
        8 => window_gradient_rows(li, ix, iy, win, w, scratch, 8),
        16 => window_gradient_rows(li, ix, iy, win, w, scratch, 16),
        24 => window_gradient_rows(li, ix, iy, win, w, scratch, 24),
        32 => window_gradient_rows(li, ix, iy, win, w, scratch, 32),
        ws => window_gradient_rows(li, ix, iy, win, w, scratch, ws),
    }
}

/// [`window_gradient_matrix`] for rows of `ws` (= `scratch.stride`) columns.
#[inline(always)]
fn window_gradient_rows(
    li: &Level,
    ix: isize,
    iy: isize,
    win: usize,
    w: &[i16; 4],
    scratch: &mut Scratch,
    ws: usize,
) -> (i64, i64, i64) {
    let (ipx, ipy) = ((ix + li.pad as isize) as usize, (iy + li.pad as isize) as usize);
    let stride = li.stride;
    let (mut a11, mut a12, mut a22) = (0i64, 0i64, 0i64);
    let [w0, w1, w2, w3] = w.map(i32::from);
    let bilinear =
        |a: i32, b: i32, c: i32, d: i32, bits: i32| descale(a * w0 + b * w1 + c * w2 + d * w3, bits);
    // The derivatives the bilinear samples read: `win + 1` rows of `ws + 1`.
    let dws = ws + 1;
    window_derivatives(
        li,
        ipx,
        ipy,
        win + 1,
        dws,
        &mut scratch.t0,
        &mut scratch.t1,
        &mut scratch.dx,
        &mut scratch.dy,
    );
    for y in 0..win {
        let base = (ipy + y) * stride + ipx;
        // Rows of `ws + 1` pixels: the padding (at least `ws + 1`) keeps them in the image.
        let (s0, s1) = (&li.image[base..][..ws + 1], &li.image[base + stride..][..ws + 1]);
        let (x0, x1) = (&scratch.dx[y * dws..][..dws], &scratch.dx[(y + 1) * dws..][..dws]);
        let (y0, y1) = (&scratch.dy[y * dws..][..dws], &scratch.dy[(y + 1) * dws..][..dws]);
        let iw = &mut scratch.iwin[y * ws..][..ws];
        let ixw = &mut scratch.ixwin[y * ws..][..ws];
        let iyw = &mut scratch.iywin[y * ws..][..ws];
        // A row's sums fit in i32: |ix|, |iy| <= 4080 after descaling, win <= 31.
        let (mut r11, mut r12, mut r22) = (0i32, 0i32, 0i32);
        // Every operand sliced to `ws` up front, so the loop has no bounds checks.
        let (s0a, s0b, s1a, s1b) = (&s0[..ws], &s0[1..=ws], &s1[..ws], &s1[1..=ws]);
        let (x0a, x0b, x1a, x1b) = (&x0[..ws], &x0[1..=ws], &x1[..ws], &x1[1..=ws]);
        let (y0a, y0b, y1a, y1b) = (&y0[..ws], &y0[1..=ws], &y1[..ws], &y1[1..=ws]);
        let mask = &scratch.mask[..ws];
        for x in 0..ws {
            let p = |v: &[u8]| i32::from(v[x]);
            let q = |v: &[i16]| i32::from(v[x]);
            iw[x] = bilinear(p(s0a), p(s0b), p(s1a), p(s1b), W_BITS - 5);
            let ix = bilinear(q(x0a), q(x0b), q(x1a), q(x1b), W_BITS) & mask[x];
            let iy = bilinear(q(y0a), q(y0b), q(y1a), q(y1b), W_BITS) & mask[x];
            ixw[x] = ix;
            iyw[x] = iy;
            r11 += ix * ix;
            r12 += ix * iy;
            r22 += iy * iy;
        }
        a11 += i64::from(r11);
        a12 += i64::from(r12);
        a22 += i64::from(r22);
    }
    (a11, a12, a22)
}

/// OpenCV's residual at level 0: mean absolute difference over the window.
#[inline(always)]
fn final_error(
    lj: &Level,
    next_pt: [f32; 2],
    point: [f32; 2],
    half: f32,
    win: usize,
    scratch: &Scratch,
) -> ([f32; 2], TrackStatus, f32) {
    let p = [next_pt[0] - half, next_pt[1] - half];
    let (inx, iny) = (p[0].floor(), p[1].floor());
    let wf = win as f32;
    if inx < -wf || inx >= lj.width as f32 || iny < -wf || iny >= lj.height as f32 || !inx.is_finite() {
        return (point, TrackStatus::OutOfView, 0.0);
    }
    let w = weights(p[0] - inx, p[1] - iny).map(i32::from);
    let (ix, iy) = (inx as usize + lj.pad, iny as usize + lj.pad);
    let mut err = 0i64;
    for y in 0..win {
        let base = (iy + y) * lj.stride + ix;
        let s0 = &lj.image[base..base + win + 1];
        let s1 = &lj.image[base + lj.stride..base + lj.stride + win + 1];
        let iw = &scratch.iwin[y * scratch.stride..][..win];
        for x in 0..win {
            let j = descale(
                i32::from(s0[x]) * w[0]
                    + i32::from(s0[x + 1]) * w[1]
                    + i32::from(s1[x]) * w[2]
                    + i32::from(s1[x + 1]) * w[3],
                W_BITS - 5,
            );
            err += i64::from((j - iw[x]).abs());
        }
    }
    (
        next_pt,
        TrackStatus::Tracked,
        err as f32 / (32 * win * win) as f32,
    )
}

/// The right-hand side b = sum (J - I) grad I over the window at (ix, iy) (unpadded coords).
#[inline(always)]
fn window_mismatch(
    lj: &Level,
    ix: isize,
    iy: isize,
    win: usize,
    w: &[i16; 4],
    scratch: &Scratch,
) -> (i64, i64) {
    // A constant row length lets LLVM vectorise the row loop whole: a runtime one of 24 is
    // shorter than its unrolled vector body and would run in the scalar remainder.
    match scratch.stride {
        8 => window_mismatch_rows(lj, ix, iy, win, w, scratch, 8),
        16 => window_mismatch_rows(lj, ix, iy, win, w, scratch, 16),
        24 => window_mismatch_rows(lj, ix, iy, win, w, scratch, 24),
        32 => window_mismatch_rows(lj, ix, iy, win, w, scratch, 32),
        ws => window_mismatch_rows(lj, ix, iy, win, w, scratch, ws),
    }
}

/// [`window_mismatch`] for rows of `ws` (= `scratch.stride`) columns.
#[inline(always)]
fn window_mismatch_rows(
    lj: &Level,
    ix: isize,
    iy: isize,
    win: usize,
    w: &[i16; 4],
    scratch: &Scratch,
    ws: usize,
) -> (i64, i64) {
    let (ix, iy) = ((ix + lj.pad as isize) as usize, (iy + lj.pad as isize) as usize);
    let [w0, w1, w2, w3] = w.map(i32::from);
    let (mut b1, mut b2) = (0i64, 0i64);
    for y in 0..win {
        let base = (iy + y) * lj.stride + ix;
        let s0 = &lj.image[base..][..ws + 1];
        let s1 = &lj.image[base + lj.stride..][..ws + 1];
        let iw = &scratch.iwin[y * ws..][..ws];
        let ixw = &scratch.ixwin[y * ws..][..ws];
        let iyw = &scratch.iywin[y * ws..][..ws];
        // A row's sums fit in i32: |diff| <= 8160, |grad| <= 4080, win <= 31 (checked in
        // from_params). The columns past the window have zero gradients.
        let (mut r1, mut r2) = (0i32, 0i32);
        let (s0a, s0b, s1a, s1b) = (&s0[..ws], &s0[1..=ws], &s1[..ws], &s1[1..=ws]);
        for x in 0..ws {
            let p = |v: &[u8]| i32::from(v[x]);
            let j = descale(p(s0a) * w0 + p(s0b) * w1 + p(s1a) * w2 + p(s1b) * w3, W_BITS - 5);
            let diff = j - iw[x];
            r1 = r1.wrapping_add(diff * ixw[x]);
            r2 = r2.wrapping_add(diff * iyw[x]);
        }
        b1 += i64::from(r1);
        b2 += i64::from(r2);
    }
    (b1, b2)
}

/// [`track_point`] as a [`pulp::WithSimd`] operation: a closure is not reliably inlined into
/// pulp's `#[target_feature]` function, this `#[inline(always)]` method is.
struct TrackPoint<'a> {
    prev: &'a LkPyramid,
    next: &'a LkPyramid,
    levels: usize,
    point: [f32; 2],
    params: &'a PyrLkParams,
    scratch: &'a mut Scratch,
}

impl pulp::WithSimd for TrackPoint<'_> {
    type Output = ([f32; 2], TrackStatus, f32);

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> Self::Output {
        track_point(
            self.prev,
            self.next,
            self.levels,
            self.point,
            self.params,
            self.scratch,
        )
    }
}

/// Points per rayon task of [`track_pyramids`] at most.
const POINTS_PER_TASK: usize = 4;

/// Tracks `points` from `prev` into `next`. The pyramids must have been built for `params`'
/// window (their padding is sized for it), which every caller in this module guarantees;
/// hence crate-private.
#[must_use]
pub(crate) fn track_pyramids(
    prev: &LkPyramid,
    next: &LkPyramid,
    points: &[[f32; 2]],
    params: &PyrLkParams,
) -> Vec<Track> {
    let levels = prev.len().min(next.len());
    let arch = pulp::Arch::new();
    // One task per few points: a point costs tens of microseconds and their costs differ
    // (lost points stop early), so rayon's default of a few large pieces per thread leaves one
    // thread idle while the other finishes its last piece. Not one or two per task: each task
    // sets up its own window buffers, which showed on one thread at 640x480 (257 points).
    let forward: Vec<Track> = points
        .par_iter()
        .with_max_len(POINTS_PER_TASK)
        .map_init(
            || Scratch::new(params.win_size),
            |s, &p| {
                let (n, status, error) = arch.dispatch(TrackPoint {
                    prev,
                    next,
                    levels,
                    point: p,
                    params,
                    scratch: s,
                });
                Track {
                    point: p,
                    next: n,
                    status,
                    error,
                }
            },
        )
        .collect();
    if params.fb_threshold <= 0.0 {
        return forward;
    }
    forward
        .into_par_iter()
        .with_max_len(POINTS_PER_TASK)
        .map_init(
            || Scratch::new(params.win_size),
            |s, mut t| {
                if t.status == TrackStatus::Tracked {
                    let (back, status, _) = arch.dispatch(TrackPoint {
                        prev: next,
                        next: prev,
                        levels,
                        point: t.next,
                        params,
                        scratch: s,
                    });
                    let d = (back[0] - t.point[0]).hypot(back[1] - t.point[1]);
                    if status != TrackStatus::Tracked || d.is_nan() || d > params.fb_threshold {
                        t.status = TrackStatus::Rejected;
                        t.next = t.point;
                    }
                }
                t
            },
        )
        .collect()
}

/// The registry entry: name, kind and every parameter with its default.
#[must_use]
pub fn spec() -> MethodSpec {
    let d = LucasKanade::default();
    let (t, c) = (&d.tracker, &d.corners);
    MethodSpec {
        name: NAME,
        kind: MethodKind::Sparse,
        summary: "pyramidal Lucas-Kanade (Bouguet, as OpenCV calcOpticalFlowPyrLK) on Shi-Tomasi corners",
        params: vec![
            ParamSpec::new(
                "win_size",
                t.win_size,
                "search window side, pixels (OpenCV winSize 21)",
            ),
            ParamSpec::new(
                "max_level",
                t.max_level,
                "coarsest pyramid level index (OpenCV maxLevel 3)",
            ),
            ParamSpec::new(
                "max_iter",
                t.max_iter,
                "Newton steps per level at most (OpenCV criteria 30)",
            ),
            ParamSpec::new(
                "epsilon",
                t.epsilon,
                "stop when a step is shorter, pixels (OpenCV 0.01)",
            ),
            ParamSpec::new(
                "min_eig_threshold",
                t.min_eig_threshold,
                "lost below this min eigenvalue / area (OpenCV 1e-4)",
            ),
            ParamSpec::new(
                "fb_threshold",
                t.fb_threshold,
                "forward-backward rejection distance, pixels; 0 = off",
            ),
            ParamSpec::new(
                "max_corners",
                c.max_corners,
                "corners at most; 0 = no limit (lk_track.py 500)",
            ),
            ParamSpec::new(
                "quality_level",
                c.quality_level,
                "minimal response relative to the best (lk_track.py 0.3)",
            ),
            ParamSpec::new(
                "min_distance",
                c.min_distance,
                "minimal corner spacing, pixels (lk_track.py 7)",
            ),
            ParamSpec::new(
                "block_size",
                c.block_size,
                "structure-tensor box side (lk_track.py 7)",
            ),
            ParamSpec::new(
                "use_harris",
                c.use_harris,
                "Harris response instead of min eigenvalue (OpenCV false)",
            ),
            ParamSpec::new("k", c.k, "Harris free parameter (OpenCV 0.04)"),
        ],
        aliases: Vec::new(),
    }
}

/// Builds the method from named parameters.
pub fn build(params: &ParamMap) -> Result<FlowMethod, MethodError> {
    Ok(FlowMethod::Sparse(Box::new(LucasKanade::from_params(params)?)))
}

/// Pyramidal Lucas-Kanade with Shi-Tomasi detection: a [`SparseFlow`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LucasKanade {
    pub tracker: PyrLkParams,
    pub corners: ShiTomasiParams,
}

impl LucasKanade {
    /// Builds from named parameters (OpenCV's names); unknown names, wrong types and values out
    /// of range are errors naming the parameter.
    pub fn from_params(map: &ParamMap) -> Result<Self, MethodError> {
        let d = Self::default();
        let mut r = ParamReader::new(NAME, map);
        let win_size = r.usize("win_size", d.tracker.win_size, 3..=31)?;
        let tracker = PyrLkParams {
            win_size,
            max_level: r.usize("max_level", d.tracker.max_level, 0..=8)?,
            max_iter: r.usize("max_iter", d.tracker.max_iter, 1..=1000)?,
            epsilon: r.float("epsilon", f64::from(d.tracker.epsilon), 0.0..=10.0)? as f32,
            min_eig_threshold: r.float(
                "min_eig_threshold",
                f64::from(d.tracker.min_eig_threshold),
                0.0..=1e6,
            )? as f32,
            fb_threshold: r.float("fb_threshold", f64::from(d.tracker.fb_threshold), 0.0..=1e6)? as f32,
        };
        let corners = ShiTomasiParams {
            max_corners: r.usize("max_corners", d.corners.max_corners, 0..=1_000_000)?,
            quality_level: r.float("quality_level", f64::from(d.corners.quality_level), 1e-6..=1.0)? as f32,
            min_distance: r.float("min_distance", f64::from(d.corners.min_distance), 0.0..=1e4)? as f32,
            block_size: r.usize("block_size", d.corners.block_size, 1..=31)?,
            use_harris: r.bool("use_harris", d.corners.use_harris)?,
            k: r.float("k", f64::from(d.corners.k), 0.0..=1.0)? as f32,
        };
        r.finish()?;
        Ok(Self { tracker, corners })
    }

    /// The pyramid of `frame` for this tracker.
    pub fn pyramid(&self, frame: &GrayImage) -> Result<LkPyramid, MethodError> {
        LkPyramid::new(NAME, frame, &self.tracker)
    }

    /// A stream over consecutive frames that builds each frame's pyramid once.
    #[must_use]
    pub fn stream(&self) -> LucasKanadeStream<'_> {
        LucasKanadeStream {
            method: self,
            previous: None,
        }
    }
}

impl SparseFlow for LucasKanade {
    fn name(&self) -> &str {
        NAME
    }

    fn params(&self) -> ParamMap {
        let t = &self.tracker;
        let c = &self.corners;
        let mut m = ParamMap::new();
        let int = |v: usize| ParamValue::Int(v as i64);
        let float = |v: f32| ParamValue::Float(f64::from(v));
        m.insert("win_size".into(), int(t.win_size));
        m.insert("max_level".into(), int(t.max_level));
        m.insert("max_iter".into(), int(t.max_iter));
        m.insert("epsilon".into(), float(t.epsilon));
        m.insert("min_eig_threshold".into(), float(t.min_eig_threshold));
        m.insert("fb_threshold".into(), float(t.fb_threshold));
        m.insert("max_corners".into(), int(c.max_corners));
        m.insert("quality_level".into(), float(c.quality_level));
        m.insert("min_distance".into(), float(c.min_distance));
        m.insert("block_size".into(), int(c.block_size));
        m.insert("use_harris".into(), ParamValue::Bool(c.use_harris));
        m.insert("k".into(), float(c.k));
        m
    }

    fn detect(&self, frame: &GrayImage) -> Result<Vec<[f32; 2]>, MethodError> {
        good_features_to_track(NAME, frame, &self.corners)
    }

    fn track(
        &self,
        prev: &GrayImage,
        next: &GrayImage,
        points: &[[f32; 2]],
    ) -> Result<Vec<Track>, MethodError> {
        MethodError::check_same_size(NAME, prev, next)?;
        with_workers_awake(|| {
            let (pp, pn) = rayon::join(|| self.pyramid(prev), || self.pyramid(next));
            Ok(track_pyramids(&pp?, &pn?, points, &self.tracker))
        })
    }

    /// Corners of `prev` and both pyramids built concurrently (they are independent), then the
    /// tracks; the same result as detecting first.
    fn detect_and_track(&self, prev: &GrayImage, next: &GrayImage) -> Result<Vec<Track>, MethodError> {
        MethodError::check_same_size(NAME, prev, next)?;
        with_workers_awake(|| {
            let (points, (pp, pn)) = rayon::join(
                || self.detect(prev),
                || rayon::join(|| self.pyramid(prev), || self.pyramid(next)),
            );
            Ok(track_pyramids(&pp?, &pn?, &points?, &self.tracker))
        })
    }
}

/// [`LucasKanade`] fed one frame at a time: each frame's pyramid is built once and reused as
/// the first frame of the next pair. Output equals [`SparseFlow::detect_and_track`] per pair.
pub struct LucasKanadeStream<'a> {
    method: &'a LucasKanade,
    previous: Option<(GrayImage, LkPyramid)>,
}

impl LucasKanadeStream<'_> {
    /// Adds a frame; returns the tracks of corners detected in the previous frame (`None` for
    /// the first frame).
    pub fn push(&mut self, frame: &GrayImage) -> Result<Option<Vec<Track>>, MethodError> {
        if let Some((prev, _)) = &self.previous {
            MethodError::check_same_size(NAME, prev, frame)?;
        }
        let pyramid = self.method.pyramid(frame)?;
        let out = match &self.previous {
            Some((prev, prev_pyramid)) => {
                let points = self.method.detect(prev)?;
                Some(track_pyramids(
                    prev_pyramid,
                    &pyramid,
                    &points,
                    &self.method.tracker,
                ))
            }
            None => None,
        };
        self.previous = Some((frame.clone(), pyramid));
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Plain pyrDown: the 5x5 kernel applied directly.
    fn pyr_down_reference(src: &GrayImage) -> GrayImage {
        let (w, h) = src.dimensions();
        let k = [1u32, 4, 6, 4, 1];
        GrayImage::from_fn(w.div_ceil(2), h.div_ceil(2), |x, y| {
            let mut s = 0;
            for (j, kj) in k.iter().enumerate() {
                for (i, ki) in k.iter().enumerate() {
                    let xx = reflect101(2 * x as isize + i as isize - 2, w);
                    let yy = reflect101(2 * y as isize + j as isize - 2, h);
                    s += kj * ki * u32::from(src.get(xx, yy));
                }
            }
            ((s + 128) >> 8) as u8
        })
    }

    fn texture(w: usize, h: usize) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| ((x * 37 + y * 91 + x * y * 13) % 251) as u8)
    }

    #[test]
    fn pyr_down_matches_the_plain_reference() {
        for (w, h) in [(31, 20), (32, 17), (5, 5), (1, 3), (2, 2), (3, 4), (4, 1), (6, 7)] {
            let img = texture(w, h);
            assert_eq!(pyr_down(&img), pyr_down_reference(&img));
            // A pooled buffer holds old values: every pixel must be overwritten.
            pool::give(vec![0xA5u8; w.div_ceil(2) * h.div_ceil(2)]);
            assert_eq!(pooled_pyr_down(&img), pyr_down_reference(&img));
        }
    }

    #[test]
    fn padded_levels_hold_the_reflect_101_image_in_their_margins() {
        // Widths on both sides of the pad (the mirrored-run copy, its limit pad = w - 1, and
        // the general fallback); pad = padded_win(win) + 1.
        for (w, h, win) in [(40, 30, 9), (9, 9, 9), (12, 11, 11), (18, 12, 9), (23, 11, 7)] {
            let img = texture(w, h);
            let params = PyrLkParams {
                win_size: win,
                max_level: 0,
                ..Default::default()
            };
            let pyr = LkPyramid::new("t", &img, &params).unwrap();
            let l = &pyr.levels[0];
            for py in 0..h + 2 * l.pad {
                for px in 0..l.stride {
                    let x = reflect101(px as isize - l.pad as isize, w);
                    let y = reflect101(py as isize - l.pad as isize, h);
                    assert_eq!(
                        l.image[py * l.stride + px],
                        img.get(x, y),
                        "{w}x{h} win {win} at ({px}, {py})"
                    );
                }
            }
        }
    }

    #[test]
    fn scharr_matches_the_plain_reference_and_is_zero_outside_the_image() {
        let img = texture(19, 13);
        let params = PyrLkParams {
            win_size: 5,
            max_level: 0,
            ..Default::default()
        };
        let pyr = LkPyramid::new("t", &img, &params).unwrap();
        let (w, h) = img.dimensions();
        assert_eq!(pyr.level_image(0), img);
        let l = &pyr.levels[0];
        for y in 0..h {
            for x in 0..w {
                let (dx, dy) = scharr_reference(l, (y + l.pad) * l.stride + x + l.pad);
                assert_eq!(pyr.level_deriv(0, x, y), (dx as i16, dy as i16));
            }
        }
        // A block over the whole padded plane (all but the outermost ring, which the kernel
        // reads as neighbours): zero outside the image, the reference inside.
        let (rows, cols) = (h + 2 * l.pad - 2, l.stride - 2);
        let (mut t0, mut t1) = (vec![0; cols + 2], vec![0; cols + 2]);
        let (mut dx, mut dy) = (vec![0; rows * cols], vec![0; rows * cols]);
        window_derivatives(l, 1, 1, rows, cols, &mut t0, &mut t1, &mut dx, &mut dy);
        for by in 0..rows {
            for bx in 0..cols {
                let want = scharr_reference(l, (by + 1) * l.stride + bx + 1);
                let got = (i32::from(dx[by * cols + bx]), i32::from(dy[by * cols + bx]));
                assert_eq!(got, want, "padded ({}, {})", bx + 1, by + 1);
            }
        }
    }

    /// Plain Scharr derivatives (dx, dy) at the padded offset `k` of `l`: the kernel applied to
    /// the reflect-101 image, zero outside the image.
    fn scharr_reference(l: &Level, k: usize) -> (i32, i32) {
        let x = (k % l.stride) as isize - l.pad as isize;
        let y = (k / l.stride) as isize - l.pad as isize;
        if x < 0 || y < 0 || x >= l.width as isize || y >= l.height as isize {
            return (0, 0);
        }
        let px = |x: isize, y: isize| {
            let (x, y) = (reflect101(x, l.width), reflect101(y, l.height));
            i32::from(l.image[(y + l.pad) * l.stride + x + l.pad])
        };
        let dx = 3 * (px(x + 1, y - 1) - px(x - 1, y - 1))
            + 10 * (px(x + 1, y) - px(x - 1, y))
            + 3 * (px(x + 1, y + 1) - px(x - 1, y + 1));
        let dy = 3 * (px(x - 1, y + 1) - px(x - 1, y - 1))
            + 10 * (px(x, y + 1) - px(x, y - 1))
            + 3 * (px(x + 1, y + 1) - px(x + 1, y - 1));
        (dx, dy)
    }

    /// Plain window sums, pixel by pixel over exactly `win` columns with explicit bilinear
    /// sampling: (G entries, b entries) as the fast loops must give them.
    fn window_sums_reference(
        li: &Level,
        lj: &Level,
        prev_at: [isize; 2],
        next_at: [isize; 2],
        win: usize,
        wp: &[i16; 4],
        wn: &[i16; 4],
    ) -> [i64; 5] {
        let sample =
            |v: &dyn Fn(usize) -> i32, l: &Level, at: [isize; 2], x: usize, y: usize, w: &[i16; 4]| {
                let i = (at[1] + l.pad as isize + y as isize) as usize * l.stride
                    + (at[0] + l.pad as isize + x as isize) as usize;
                let w = w.map(i32::from);
                v(i) * w[0] + v(i + 1) * w[1] + v(i + l.stride) * w[2] + v(i + l.stride + 1) * w[3]
            };
        let mut sums = [0i64; 5];
        for y in 0..win {
            for x in 0..win {
                let i = descale(
                    sample(&|k| i32::from(li.image[k]), li, prev_at, x, y, wp),
                    W_BITS - 5,
                );
                let gx = descale(
                    sample(&|k| scharr_reference(li, k).0, li, prev_at, x, y, wp),
                    W_BITS,
                );
                let gy = descale(
                    sample(&|k| scharr_reference(li, k).1, li, prev_at, x, y, wp),
                    W_BITS,
                );
                let j = descale(
                    sample(&|k| i32::from(lj.image[k]), lj, next_at, x, y, wn),
                    W_BITS - 5,
                );
                let d = i64::from(j - i);
                let (gx, gy) = (i64::from(gx), i64::from(gy));
                for (s, v) in sums.iter_mut().zip([gx * gx, gx * gy, gy * gy, d * gx, d * gy]) {
                    *s += v;
                }
            }
        }
        sums
    }

    #[test]
    fn window_loops_match_the_plain_reference_for_any_window() {
        let a = texture(70, 60);
        let b = GrayImage::from_fn(70, 60, |x, y| a.get((x + 1) % 70, (y * 3 + 1) % 60));
        for win in [3, 5, 8, 9, 16, 21, 31] {
            let params = PyrLkParams {
                win_size: win,
                max_level: 0,
                ..Default::default()
            };
            let (pa, pb) = (
                LkPyramid::new("t", &a, &params).unwrap(),
                LkPyramid::new("t", &b, &params).unwrap(),
            );
            let (li, lj) = (&pa.levels[0], &pb.levels[0]);
            let mut scratch = Scratch::new(win);
            let (wp, wn) = (weights(0.3, 0.8), weights(0.55, 0.1));
            // Window corners from fully outside on the left/top to the last column/row.
            for at in [
                [-(win as isize), -(win as isize)],
                [0, 0],
                [17, 9],
                [69, 59],
                [40, -3],
            ] {
                let next_at = [at[0].min(68), at[1].max(1)];
                let g = window_gradient_matrix(li, at[0], at[1], win, &wp, &mut scratch);
                let m = window_mismatch(lj, next_at[0], next_at[1], win, &wn, &scratch);
                let want = window_sums_reference(li, lj, at, next_at, win, &wp, &wn);
                assert_eq!([g.0, g.1, g.2, m.0, m.1], want, "win {win} at {at:?}");
            }
        }
    }

    #[test]
    fn dispatched_tracking_equals_the_plain_call() {
        let a = texture(120, 100);
        let b = GrayImage::from_fn(120, 100, |x, y| a.get((x + 2) % 120, (y + 119) % 100));
        let params = PyrLkParams {
            win_size: 13,
            max_level: 2,
            fb_threshold: 1.0,
            ..Default::default()
        };
        let (pa, pb) = (
            LkPyramid::new("t", &a, &params).unwrap(),
            LkPyramid::new("t", &b, &params).unwrap(),
        );
        let points: Vec<[f32; 2]> = (0..40)
            .map(|i| [3.0 + 2.9 * i as f32, 97.0 - 2.3 * i as f32])
            .collect();
        let tracks = track_pyramids(&pa, &pb, &points, &params);
        let levels = pa.len().min(pb.len());
        let mut scratch = Scratch::new(params.win_size);
        let mut tracked = 0;
        for (t, &p) in tracks.iter().zip(&points) {
            let (n, status, error) = track_point(&pa, &pb, levels, p, &params, &mut scratch);
            if t.status != TrackStatus::Rejected {
                assert_eq!((t.next, t.status, t.error), (n, status, error), "{p:?}");
            }
            tracked += usize::from(status == TrackStatus::Tracked);
        }
        assert!(tracked > 20, "{tracked} of {} tracked", points.len());
    }

    #[test]
    fn pyramid_stops_before_the_window_no_longer_fits() {
        let img = texture(100, 90);
        let pyr = LkPyramid::new("t", &img, &PyrLkParams::default()).unwrap();
        // 100x90 -> 50x45 -> 25x23 (next would be 13x12 <= 21).
        assert_eq!(pyr.len(), 3);
    }
}
