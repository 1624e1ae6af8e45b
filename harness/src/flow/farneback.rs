//! Farneback dense optical flow, faithful to OpenCV's `calcOpticalFlowFarneback`
//! (`modules/video/src/optflowgf.cpp`; G. Farnebäck, "Two-frame motion estimation based on
//! polynomial expansion", SCIA 2003).
//!
//! The algorithm, step by step as OpenCV does it:
//! 1. **Levels.** `levels` counts pyramid levels beyond the original image; OpenCV drops the
//!    levels whose image would be smaller than 32 pixels on a side, and so do we. Level `k` has
//!    scale `pyr_scale^k` and size `round(w * scale) x round(h * scale)`.
//! 2. **Level images.** For each level, each frame (as float) is blurred with a Gaussian of
//!    `sigma = (1/scale - 1) / 2` and size `max(round(5 sigma) | 1, 3)` (reflect-101 border;
//!    level 0 gets OpenCV's fixed 3-tap `[1/4, 1/2, 1/4]`), then resized bilinearly from full
//!    resolution to the level size.
//! 3. **Polynomial expansion** (`FarnebackPolyExp`): a weighted least-squares fit of
//!    `r1 + r2 x + r3 y + r4 x^2 + r5 y^2 + r6 xy` over the `(2 poly_n + 1)^2` neighbourhood with
//!    Gaussian weights of `poly_sigma`, done as separable correlations with `g`, `x g`, `x^2 g`
//!    (replicated border) and the inverse of the 6x6 Gram matrix (`ig11, ig03, ig33, ig55`; the
//!    constant term is not stored). Per pixel 5 floats: `[r3, r2, r5, r4, r6]` in OpenCV's order.
//! 4. **Normal equations** (`FarnebackUpdateMatrices`): with the current flow `d`, `R1` is
//!    sampled bilinearly at `x + d` (out of range: linear terms 0 and `A` from `R0` alone),
//!    `A = (A0 + A1) / 2`, `Δb = (b0 - b1) / 2 + A d`, each scaled by OpenCV's border weight
//!    ramp `[0.14, 0.14, 0.4472, 0.4472, 0.4472]` within 5 pixels of the edge, and stored as
//!    `AᵀA` (3 values) and `AᵀΔb` (2 values).
//! 5. **Flow update** (`FarnebackUpdateFlow_Blur` / `_GaussianBlur`): the 5 terms are averaged
//!    over `winsize` (a box of `2 (winsize / 2) + 1` with scale `1 / winsize^2`, replicated border;
//!    or, with `gaussian` (= `OPTFLOW_FARNEBACK_GAUSSIAN`), a Gaussian of sigma `0.3 winsize/2`),
//!    and the flow is `G⁻¹ h` with `det + 1e-3` as OpenCV. After every iteration but the last
//!    the normal equations are rebuilt from the new flow.
//! 6. **Coarse to fine**: the flow of level `k + 1` is resized bilinearly to level `k` and
//!    multiplied by `1 / pyr_scale`.
//!
//! Deviations from OpenCV (none changes the method; all change rounding only):
//! - Sums run in f32 where OpenCV's horizontal polynomial-expansion pass uses f64; the box and
//!   Gaussian window sums and the 2x2 solve use f64 as OpenCV's box path does (its Gaussian
//!   path sums in f32).
//! - OpenCV runs one box-filter pass down the whole image with a running vertical sum and
//!   rebuilds the normal equations in stripes behind it; we restart the running sum in fixed
//!   32-row bands (so that rows run in parallel with the same result for any thread count) and
//!   rebuild the equations after the whole pass. The stripes OpenCV rebuilds lie at least
//!   `winsize` rows above the row it is filtering, which it never reads again, so the two
//!   orders compute the same quantities.
//! - Images smaller than `max(winsize, 2 poly_n + 1)` on a side are rejected (OpenCV has no
//!   check); `poly_n` is limited to 1..=15 and `pyr_scale` to 0.05..=0.95.
//! - `OPTFLOW_USE_INITIAL_FLOW` is not offered.
//! - A sampling position `x + d` that is NaN counts as outside the next frame (OpenCV's
//!   `cvFloor` of NaN gives `INT_MIN`, also outside); finite frames never produce one.
//!
//! Implementation: the hot loops live in `farneback_kernels` (pyramid level images computed
//! only where the resize reads them, the expansion four pixels at a time for `poly_n` 3, 5
//! and 7, the normal equations as a sampling pass and a uniform pass written as five planes
//! per row, the box update over those planes, the flow upsampling with each row interpolated
//! once). Each is tested against the plain version kept here under `#[cfg(test)]`
//! (bit-identical), so the optimised pipeline gives exactly the values of the plain one.
//!
//! Streaming ([`DenseFlow::stream`]) keeps the previous frame's level images' polynomial
//! expansions and expands only the new frame, so each pair costs one expansion; the output is
//! bit-identical to [`DenseFlow::compute`] on the same pair.
//!
//! Parameter names are OpenCV's. The MATLAB `opticalFlowFarneback` names used by the
//! flight-speed paper are accepted too: `PyramidScale` = `pyr_scale`, `NumIterations` =
//! `iterations`, `NeighborhoodSize` = `poly_n` (the neighbourhood of the polynomial expansion),
//! `FilterSize` = `winsize` (the averaging window), and `NumPyramidLevels` = `levels + 1`,
//! because MATLAB's count "includes the initial image as one of the layers" while OpenCV's
//! `levels` counts the levels beyond it (MATLAB's default 3 is OpenCV's `levels = 2`).

use datasets::{FlowField, GrayImage, ImageF32};
use rayon::prelude::*;

use crate::error::MethodError;
#[cfg(test)]
use crate::flow::farneback_kernels::{BAND_ROWS, BORDER_WEIGHTS, solve_scaled};
use crate::flow::farneback_kernels::{
    BufferPool, Coeffs, PolyExpandRow, PolyRowScratch, PolyTaps, UpdateMatricesRow, UpdateScratch,
    blurred_level, solve, update_flow_box, upscale_flow,
};
use crate::flow::registry::{MethodKind, MethodSpec, ParamSpec};
use crate::flow::{DenseFlow, DenseFlowStream, FlowMethod, compute_via_into};
use crate::imgproc::filter::gaussian_kernel;
use crate::parallel::with_workers_awake;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The registry name.
pub const NAME: &str = "farneback";

/// OpenCV drops pyramid levels smaller than this on a side (`min_size` in optflowgf.cpp).
const MIN_LEVEL_SIDE: f64 = 32.0;

/// Farneback parameters, with OpenCV's names.
///
/// Defaults `(0.5, 3, 15, 3, 5, 1.1, box)`: `pyr_scale = 0.5`, `levels = 3`, `winsize = 15`,
/// `iterations = 3`, `poly_n = 5` are the values of OpenCV's dense optical-flow tutorial
/// (`calcOpticalFlowFarneback(prvs, next, None, 0.5, 3, 15, 3, 5, 1.2, 0)`), and
/// `poly_sigma = 1.1` is what OpenCV's documentation recommends for `poly_n = 5` (it is also
/// `FarnebackOpticalFlow::create`'s default).
#[derive(Clone, Debug, PartialEq)]
pub struct FarnebackParams {
    /// Scale between pyramid levels (< 1).
    pub pyr_scale: f64,
    /// Pyramid levels beyond the original image (0 = only the image).
    pub levels: usize,
    /// Averaging window of the normal equations, in pixels.
    pub winsize: usize,
    /// Iterations per level.
    pub iterations: usize,
    /// Half-size of the polynomial-expansion neighbourhood (`2 poly_n + 1` pixels wide).
    pub poly_n: usize,
    /// Gaussian sigma of the polynomial-expansion weights.
    pub poly_sigma: f64,
    /// Gaussian instead of box window (`OPTFLOW_FARNEBACK_GAUSSIAN`).
    pub gaussian: bool,
}

impl Default for FarnebackParams {
    fn default() -> Self {
        Self {
            pyr_scale: 0.5,
            levels: 3,
            winsize: 15,
            iterations: 3,
            poly_n: 5,
            poly_sigma: 1.1,
            gaussian: false,
        }
    }
}

/// The registry entry.
#[must_use]
pub fn spec() -> MethodSpec {
    let d = FarnebackParams::default();
    MethodSpec {
        name: NAME,
        kind: MethodKind::Dense,
        summary: "Farneback polynomial-expansion flow, as OpenCV's calcOpticalFlowFarneback",
        params: vec![
            ParamSpec::new(
                "pyr_scale",
                ParamValue::Float(d.pyr_scale),
                "scale between pyramid levels",
            ),
            ParamSpec::new(
                "levels",
                d.levels,
                "pyramid levels beyond the image (MATLAB NumPyramidLevels - 1)",
            ),
            ParamSpec::new(
                "winsize",
                d.winsize,
                "averaging window of the normal equations (MATLAB FilterSize)",
            ),
            ParamSpec::new(
                "iterations",
                d.iterations,
                "iterations per level (MATLAB NumIterations)",
            ),
            ParamSpec::new(
                "poly_n",
                d.poly_n,
                "polynomial-expansion neighbourhood half-size (MATLAB NeighborhoodSize)",
            ),
            ParamSpec::new(
                "poly_sigma",
                ParamValue::Float(d.poly_sigma),
                "Gaussian sigma of the expansion weights",
            ),
            ParamSpec::new(
                "gaussian",
                d.gaussian,
                "Gaussian window (OPTFLOW_FARNEBACK_GAUSSIAN) instead of a box",
            ),
        ],
        aliases: vec![
            ("PyramidScale", "pyr_scale"),
            ("NumPyramidLevels", "levels"),
            ("NumIterations", "iterations"),
            ("NeighborhoodSize", "poly_n"),
            ("FilterSize", "winsize"),
        ],
    }
}

/// Reads the parameters (OpenCV names or MATLAB aliases).
pub fn read_params(params: &ParamMap) -> Result<FarnebackParams, MethodError> {
    let d = FarnebackParams::default();
    let mut r = ParamReader::new(NAME, params);
    r.alias("PyramidScale", "pyr_scale")
        .alias("NumIterations", "iterations")
        .alias("NeighborhoodSize", "poly_n")
        .alias("FilterSize", "winsize");
    // MATLAB counts the original image as a level: NumPyramidLevels = levels + 1.
    let matlab_levels = params.contains_key("NumPyramidLevels");
    if matlab_levels && params.contains_key("levels") {
        return Err(MethodError::BadParameter {
            method: NAME.into(),
            name: "levels".into(),
            reason: "given both as `levels` and as MATLAB's `NumPyramidLevels`".into(),
        });
    }
    let levels = if matlab_levels {
        r.usize("NumPyramidLevels", d.levels + 1, 1..=21)? - 1
    } else {
        r.usize("levels", d.levels, 0..=20)?
    };
    let p = FarnebackParams {
        pyr_scale: r.float("pyr_scale", d.pyr_scale, 0.05..=0.95)?,
        levels,
        winsize: r.usize("winsize", d.winsize, 1..=255)?,
        iterations: r.usize("iterations", d.iterations, 1..=1000)?,
        poly_n: r.usize("poly_n", d.poly_n, 1..=15)?,
        poly_sigma: r.float("poly_sigma", d.poly_sigma, 0.0..=20.0)?,
        gaussian: r.bool("gaussian", d.gaussian)?,
    };
    // `levels` or `NumPyramidLevels` is read above; mark the other name as known too.
    if matlab_levels {
        r.usize("levels", 0, 0..=20)?;
    } else {
        r.usize("NumPyramidLevels", 1, 1..=21)?;
    }
    r.finish()?;
    Ok(p)
}

/// Builds the method from parameters.
pub fn build(params: &ParamMap) -> Result<FlowMethod, MethodError> {
    Ok(FlowMethod::Dense(Box::new(Farneback::new(read_params(params)?))))
}

/// One pyramid level's geometry.
#[derive(Clone, Copy, Debug, PartialEq)]
struct LevelGeometry {
    width: usize,
    height: usize,
    blur_sigma: f64,
    blur_size: usize,
}

/// A frame's polynomial expansion on one level.
#[derive(Clone, Debug, PartialEq)]
struct LevelExpansion {
    width: usize,
    height: usize,
    coeffs: Vec<Coeffs>,
}

/// A frame's expansions on every level, finest first.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameExpansion {
    frame_width: usize,
    frame_height: usize,
    levels: Vec<LevelExpansion>,
}

/// The polynomial-expansion kernels and inverse Gram entries (`FarnebackPrepareGaussian`).
#[derive(Clone, Debug)]
struct PolyKernels {
    n: usize,
    g: Vec<f32>,
    xg: Vec<f32>,
    xxg: Vec<f32>,
    ig11: f32,
    ig03: f32,
    ig33: f32,
    ig55: f32,
}

impl PolyKernels {
    fn taps(&self) -> PolyTaps<'_> {
        PolyTaps {
            g: &self.g,
            xg: &self.xg,
            xxg: &self.xxg,
            ig11: self.ig11,
            ig03: self.ig03,
            ig33: self.ig33,
            ig55: self.ig55,
        }
    }

    fn new(n: usize, sigma: f64) -> Self {
        let sigma = if sigma < f64::from(f32::EPSILON) {
            n as f64 * 0.3
        } else {
            sigma
        };
        let ni = n as i64;
        let raw: Vec<f64> = (-ni..=ni)
            .map(|x| (-((x * x) as f64) / (2.0 * sigma * sigma)).exp())
            .collect();
        let inv_sum = 1.0 / raw.iter().sum::<f64>();
        // OpenCV stores g as float before deriving xg, xxg and the Gram matrix from it.
        let gf: Vec<f32> = raw.iter().map(|v| (v * inv_sum) as f32).collect();
        let g = |x: i64| f64::from(gf[(x + ni) as usize]);
        let (mut g00, mut g11, mut g33, mut g55) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        for y in -ni..=ni {
            for x in -ni..=ni {
                let w = g(y) * g(x);
                let (xf, yf) = (x as f64, y as f64);
                g00 += w;
                g11 += w * xf * xf;
                g33 += w * xf * xf * xf * xf;
                g55 += w * xf * xf * yf * yf;
            }
        }
        let mut gram = nalgebra::Matrix6::<f64>::zeros();
        gram[(0, 0)] = g00;
        gram[(1, 1)] = g11;
        gram[(2, 2)] = g11;
        gram[(0, 3)] = g11;
        gram[(0, 4)] = g11;
        gram[(3, 0)] = g11;
        gram[(4, 0)] = g11;
        gram[(3, 3)] = g33;
        gram[(4, 4)] = g33;
        gram[(3, 4)] = g55;
        gram[(4, 3)] = g55;
        gram[(5, 5)] = g55;
        // The Gram matrix of a positive weighting is positive definite for n >= 1.
        let inv = gram
            .cholesky()
            .map(|c| c.inverse())
            .unwrap_or_else(nalgebra::Matrix6::identity);
        let centre = &gf[n..];
        Self {
            n,
            g: centre.to_vec(),
            xg: centre
                .iter()
                .enumerate()
                .map(|(x, &v)| (x as f64 * f64::from(v)) as f32)
                .collect(),
            xxg: centre
                .iter()
                .enumerate()
                .map(|(x, &v)| ((x * x) as f64 * f64::from(v)) as f32)
                .collect(),
            ig11: inv[(1, 1)] as f32,
            ig03: inv[(0, 3)] as f32,
            ig33: inv[(3, 3)] as f32,
            ig55: inv[(5, 5)] as f32,
        }
    }
}

/// Scratch rows of the polynomial expansion.
#[derive(Default)]
struct PolyScratch {
    /// Vertical sums with `g`, `x g`, `x^2 g`, padded by `n` replicated pixels each side.
    v0: Vec<f32>,
    v1: Vec<f32>,
    v2: Vec<f32>,
    /// Horizontal sums b1..b6 (OpenCV's names).
    b: [Vec<f32>; 6],
}

/// `FarnebackPolyExp`: the 5-coefficient expansion of `src`. The common neighbourhoods
/// (`poly_n` 3, 5, 7) run the fixed-size kernel, the others the plain row loop; both give the
/// same values.
fn poly_expand(src: &ImageF32, k: &PolyKernels, pool: &BufferPool) -> LevelExpansion {
    let (w, h) = src.dimensions();
    let mut coeffs = pool.coeffs_to_overwrite(w * h);
    let taps = k.taps();
    let rows = coeffs.par_chunks_mut(w).enumerate();
    // The fixed-size rows through pulp (AVX2 where present; the same arithmetic on every path).
    let simd = pulp::Arch::new();
    let taps = &taps;
    match k.n {
        3 => rows.for_each_init(PolyRowScratch::default, |scratch, (y, out)| {
            simd.dispatch(PolyExpandRow::<3> {
                src,
                taps,
                y,
                scratch,
                out,
            });
        }),
        5 => rows.for_each_init(PolyRowScratch::default, |scratch, (y, out)| {
            simd.dispatch(PolyExpandRow::<5> {
                src,
                taps,
                y,
                scratch,
                out,
            });
        }),
        7 => rows.for_each_init(PolyRowScratch::default, |scratch, (y, out)| {
            simd.dispatch(PolyExpandRow::<7> {
                src,
                taps,
                y,
                scratch,
                out,
            });
        }),
        _ => rows.for_each_init(PolyScratch::default, |s, (y, out)| {
            poly_expand_row(src, k, y, s, out);
        }),
    }
    LevelExpansion {
        width: w,
        height: h,
        coeffs,
    }
}

/// The plain expansion (every `poly_n` through the row loop), for tests.
#[cfg(test)]
fn poly_expand_plain(src: &ImageF32, k: &PolyKernels) -> LevelExpansion {
    let (w, h) = src.dimensions();
    let mut coeffs = vec![[0.0f32; 5]; w * h];
    coeffs
        .par_chunks_mut(w)
        .enumerate()
        .for_each_init(PolyScratch::default, |s, (y, out)| {
            poly_expand_row(src, k, y, s, out)
        });
    LevelExpansion {
        width: w,
        height: h,
        coeffs,
    }
}

fn poly_expand_row(src: &ImageF32, k: &PolyKernels, y: usize, s: &mut PolyScratch, out: &mut [Coeffs]) {
    let (w, h) = src.dimensions();
    let n = k.n;
    for v in [&mut s.v0, &mut s.v1, &mut s.v2] {
        v.clear();
        v.resize(w + 2 * n, 0.0);
    }
    // Vertical part: rows y-k and y+k, replicated at the top and bottom.
    {
        let (v0, v1, v2) = (&mut s.v0[n..n + w], &mut s.v1[n..n + w], &mut s.v2[n..n + w]);
        let g0 = k.g[0];
        for (d, &p) in v0.iter_mut().zip(src.row(y)) {
            *d = p * g0;
        }
        for t in 1..=n {
            let (g, xg, xxg) = (k.g[t], k.xg[t], k.xxg[t]);
            let up = &src.row(y.saturating_sub(t))[..w];
            let down = &src.row((y + t).min(h - 1))[..w];
            let (v0, v1, v2) = (&mut v0[..w], &mut v1[..w], &mut v2[..w]);
            for x in 0..w {
                let p = up[x] + down[x];
                v0[x] += g * p;
                v1[x] += xg * (down[x] - up[x]);
                v2[x] += xxg * p;
            }
        }
    }
    for v in [&mut s.v0, &mut s.v1, &mut s.v2] {
        let (first, last) = (v[n], v[n + w - 1]);
        v[..n].fill(first);
        v[n + w..].fill(last);
    }
    // Horizontal part.
    let g0 = k.g[0];
    for b in &mut s.b {
        b.clear();
        b.resize(w, 0.0);
    }
    let [b1, b2, b3, b4, b5, b6] = &mut s.b;
    let (b1, b2, b3, b4, b5, b6) = (
        &mut b1[..w],
        &mut b2[..w],
        &mut b3[..w],
        &mut b4[..w],
        &mut b5[..w],
        &mut b6[..w],
    );
    let (v0, v1, v2) = (&s.v0[..w + 2 * n], &s.v1[..w + 2 * n], &s.v2[..w + 2 * n]);
    for x in 0..w {
        b1[x] = v0[x + n] * g0;
        b3[x] = v1[x + n] * g0;
        b5[x] = v2[x + n] * g0;
    }
    for t in 1..=n {
        let (g, xg, xxg) = (k.g[t], k.xg[t], k.xxg[t]);
        let (l0, r0) = (&v0[n - t..n - t + w], &v0[n + t..n + t + w]);
        let (l1, r1) = (&v1[n - t..n - t + w], &v1[n + t..n + t + w]);
        let (l2, r2) = (&v2[n - t..n - t + w], &v2[n + t..n + t + w]);
        for x in 0..w {
            let tg = r0[x] + l0[x];
            b1[x] += tg * g;
            b4[x] += tg * xxg;
            b2[x] += (r0[x] - l0[x]) * xg;
            b3[x] += (r1[x] + l1[x]) * g;
            b6[x] += (r1[x] - l1[x]) * xg;
            b5[x] += (r2[x] + l2[x]) * g;
        }
    }
    for (x, o) in out[..w].iter_mut().enumerate() {
        o[0] = b3[x] * k.ig11;
        o[1] = b2[x] * k.ig11;
        o[2] = b1[x] * k.ig03 + b5[x] * k.ig33;
        o[3] = b1[x] * k.ig03 + b4[x] * k.ig33;
        o[4] = b6[x] * k.ig55;
    }
}

/// `floor` as an integer without a libm call; saturates for huge values, which then fail the
/// in-range test like any far-away position.
#[cfg(test)]
fn floor_to_i32(v: f32) -> i32 {
    let t = v as i32;
    t - i32::from((t as f32) > v)
}

/// `FarnebackUpdateMatrices` for one row `y`: writes `[G11, G12, G22, h1, h2]` per pixel.
/// The plain version of `farneback_kernels::update_matrices_row`, for tests.
#[cfg(test)]
fn update_matrices_row(r0: &LevelExpansion, r1: &LevelExpansion, flow: &[f32], y: usize, m: &mut [f32]) {
    let (w, h) = (r0.width, r0.height);
    let border = BORDER_WEIGHTS.len();
    let row0 = &r0.coeffs[y * w..(y + 1) * w];
    let frow = &flow[y * w * 2..(y + 1) * w * 2];
    let c1 = &r1.coeffs[..w * h];
    let y_scale = if y < border { BORDER_WEIGHTS[y] } else { 1.0 }
        * if y + border >= h {
            BORDER_WEIGHTS[h - y - 1]
        } else {
            1.0
        };
    let (wl, hl) = ((w - 1) as u32, (h - 1) as u32);
    for (x, ((p0, d), o)) in row0
        .iter()
        .zip(frow.chunks_exact(2))
        .zip(m.chunks_exact_mut(5))
        .enumerate()
    {
        let (dx, dy) = (d[0], d[1]);
        let fx = x as f32 + dx;
        let fy = y as f32 + dy;
        let x1 = floor_to_i32(fx);
        let y1 = floor_to_i32(fy);
        let (mut r2, mut r3, r4, r5, r6);
        if (x1 as u32) < wl && (y1 as u32) < hl {
            let (ax, ay) = (fx - x1 as f32, fy - y1 as f32);
            let a00 = (1.0 - ax) * (1.0 - ay);
            let a01 = ax * (1.0 - ay);
            let a10 = (1.0 - ax) * ay;
            let a11 = ax * ay;
            let i0 = y1 as usize * w + x1 as usize;
            let (q00, q01, q10, q11) = (&c1[i0], &c1[i0 + 1], &c1[i0 + w], &c1[i0 + w + 1]);
            let mut s = [0.0f32; 5];
            for c in 0..5 {
                s[c] = a00 * q00[c] + a01 * q01[c] + a10 * q10[c] + a11 * q11[c];
            }
            r2 = s[0];
            r3 = s[1];
            r4 = (p0[2] + s[2]) * 0.5;
            r5 = (p0[3] + s[3]) * 0.5;
            r6 = (p0[4] + s[4]) * 0.25;
        } else {
            r2 = 0.0;
            r3 = 0.0;
            r4 = p0[2];
            r5 = p0[3];
            r6 = p0[4] * 0.5;
        }
        r2 = (p0[0] - r2) * 0.5;
        r3 = (p0[1] - r3) * 0.5;
        r2 += r4 * dy + r6 * dx;
        r3 += r6 * dy + r5 * dx;
        let (mut r2, mut r3, mut r4, mut r5, mut r6) = (r2, r3, r4, r5, r6);
        if x < border || x + border >= w || y_scale != 1.0 {
            let scale = y_scale
                * if x < border { BORDER_WEIGHTS[x] } else { 1.0 }
                * if x + border >= w {
                    BORDER_WEIGHTS[w - x - 1]
                } else {
                    1.0
                };
            r2 *= scale;
            r3 *= scale;
            r4 *= scale;
            r5 *= scale;
            r6 *= scale;
        }
        o[0] = r4 * r4 + r6 * r6;
        o[1] = (r4 + r5) * r6;
        o[2] = r5 * r5 + r6 * r6;
        o[3] = r4 * r2 + r6 * r3;
        o[4] = r6 * r2 + r5 * r3;
    }
}

/// Rebuilds every row's normal equations from the current flow.
fn update_matrices(r0: &LevelExpansion, r1: &LevelExpansion, flow: &[f32], m: &mut [f32]) {
    let w = r0.width;
    let size = (r0.width, r0.height);
    let simd = pulp::Arch::new();
    m.par_chunks_mut(w * 5)
        .enumerate()
        .for_each_init(UpdateScratch::default, |scratch, (y, m_row)| {
            simd.dispatch(UpdateMatricesRow {
                c0: &r0.coeffs,
                c1: &r1.coeffs,
                size,
                flow_row: &flow[y * w * 2..(y + 1) * w * 2],
                y,
                scratch,
                m_row,
            });
        });
}

/// `FarnebackUpdateFlow_Blur` without the interleaved matrix update: box-average the normal
/// equations (interleaved, 5 per pixel) over `winsize` and solve for the flow. The plain
/// version of `farneback_kernels::update_flow_box` (which computes the equations too), for
/// tests.
#[cfg(test)]
fn update_flow_box_plain(m: &[f32], w: usize, h: usize, winsize: usize, flow: &mut [f32]) {
    let r = winsize / 2;
    let scale = 1.0 / (winsize * winsize) as f64;
    // The running column sums, padded by r + 1 replicated columns on each side.
    let pad = r + 1;
    flow.par_chunks_mut(BAND_ROWS * w * 2).enumerate().for_each_init(
        || vec![0.0f64; (w + 2 * pad) * 5],
        |vsum, (band, out)| {
            let y0 = band * BAND_ROWS;
            let mrow = |y: isize| {
                let y = y.clamp(0, h as isize - 1) as usize;
                &m[y * w * 5..(y + 1) * w * 5]
            };
            let inner = pad * 5..(pad + w) * 5;
            vsum[inner.clone()].fill(0.0);
            for j in -(r as isize)..=r as isize {
                for (s, &v) in vsum[inner.clone()].iter_mut().zip(mrow(y0 as isize + j)) {
                    *s += f64::from(v);
                }
            }
            for (i, frow) in out.chunks_exact_mut(w * 2).enumerate() {
                let y = (y0 + i) as isize;
                if i > 0 {
                    let (add, sub) = (mrow(y + r as isize), mrow(y - r as isize - 1));
                    for ((s, &a), &b) in vsum[inner.clone()].iter_mut().zip(add).zip(sub) {
                        *s += f64::from(a) - f64::from(b);
                    }
                }
                let first: [f64; 5] = vsum[pad * 5..pad * 5 + 5].try_into().expect("5 terms");
                let last: [f64; 5] = vsum[(pad + w - 1) * 5..(pad + w) * 5]
                    .try_into()
                    .expect("5 terms");
                for p in 0..pad {
                    vsum[p * 5..p * 5 + 5].copy_from_slice(&first);
                    vsum[(pad + w + p) * 5..(pad + w + p) * 5 + 5].copy_from_slice(&last);
                }
                // Horizontal running sum over columns x - r ..= x + r.
                let mut acc = [0.0f64; 5];
                for c in vsum[5..(2 * r + 2) * 5].chunks_exact(5) {
                    for (a, &v) in acc.iter_mut().zip(c) {
                        *a += v;
                    }
                }
                let vs: &[f64] = vsum;
                let added = vs[(pad + r) * 5..].chunks_exact(5);
                let removed = vs[(pad - r - 1) * 5..].chunks_exact(5);
                for (x, ((o, a), b)) in frow.chunks_exact_mut(2).zip(added).zip(removed).enumerate() {
                    if x > 0 {
                        for ch in 0..5 {
                            acc[ch] += a[ch] - b[ch];
                        }
                    }
                    solve_scaled(&acc, scale, o);
                }
            }
        },
    );
}

/// The Gaussian window of `FarnebackUpdateFlow_GaussianBlur`: half-kernel `[k0, k1, ... km]`.
fn window_kernel(winsize: usize) -> Vec<f32> {
    let m = winsize / 2;
    let sigma = m as f64 * 0.3;
    let mut k = vec![1.0f32];
    let mut s = 1.0f64;
    for i in 1..=m {
        let t = (-((i * i) as f64) / (2.0 * sigma * sigma)).exp() as f32;
        k.push(t);
        s += f64::from(t) * 2.0;
    }
    let s = 1.0 / s;
    k.iter().map(|&v| (f64::from(v) * s) as f32).collect()
}

/// `FarnebackUpdateFlow_GaussianBlur` without the interleaved matrix update; `m` holds five
/// planes of `w` per row, as `farneback_kernels::update_matrices_row` writes them.
fn update_flow_gaussian(m: &[f32], w: usize, h: usize, winsize: usize, flow: &mut [f32]) {
    let kernel = window_kernel(winsize);
    let r = kernel.len() - 1;
    flow.par_chunks_mut(w * 2).enumerate().for_each_init(
        || {
            (
                vec![0.0f32; (w + 2 * r) * 5],
                vec![0.0f32; w * 5],
                vec![0.0f32; w * 5],
            )
        },
        |(vsum, hsum, column), (y, frow)| {
            let mrow = |y: isize| {
                let y = y.clamp(0, h as isize - 1) as usize;
                &m[y * w * 5..(y + 1) * w * 5]
            };
            // The vertical sums, in the planar layout of `m` (five planes of `w`).
            for (s, &v) in column.iter_mut().zip(mrow(y as isize)) {
                *s = v * kernel[0];
            }
            for (i, &k) in kernel.iter().enumerate().skip(1) {
                let (up, down) = (mrow(y as isize - i as isize), mrow(y as isize + i as isize));
                for ((s, &a), &b) in column.iter_mut().zip(up).zip(down) {
                    *s += (a + b) * k;
                }
            }
            // Interleaved (5 per pixel) for the horizontal pass.
            let inner = &mut vsum[r * 5..(r + w) * 5];
            for (x, px) in inner.chunks_exact_mut(5).enumerate() {
                for (c, v) in px.iter_mut().enumerate() {
                    *v = column[c * w + x];
                }
            }
            for x in 0..r {
                for ch in 0..5 {
                    vsum[x * 5 + ch] = vsum[r * 5 + ch];
                    vsum[(r + w + x) * 5 + ch] = vsum[(r + w - 1) * 5 + ch];
                }
            }
            for (s, &v) in hsum.iter_mut().zip(&vsum[r * 5..(r + w) * 5]) {
                *s = v * kernel[0];
            }
            for (i, &k) in kernel.iter().enumerate().skip(1) {
                let left = &vsum[(r - i) * 5..(r - i + w) * 5];
                let right = &vsum[(r + i) * 5..(r + i + w) * 5];
                for ((s, &a), &b) in hsum.iter_mut().zip(left).zip(right) {
                    *s += k * (a + b);
                }
            }
            for (x, g) in hsum.chunks_exact(5).enumerate() {
                solve(
                    f64::from(g[0]),
                    f64::from(g[1]),
                    f64::from(g[2]),
                    f64::from(g[3]),
                    f64::from(g[4]),
                    &mut frow[2 * x..2 * x + 2],
                );
            }
        },
    );
}

/// Farneback's method. It keeps the large buffers of its last calls for the next ones (about
/// 90 bytes per frame pixel, so ~85 MB after a 1280x720 call), which saves the page faults of
/// fresh allocations; dropping the method frees them.
#[derive(Clone, Debug)]
pub struct Farneback {
    params: FarnebackParams,
    kernels: PolyKernels,
    /// Large buffers recycled between calls (no effect on the output).
    pool: BufferPool,
}

impl Default for Farneback {
    fn default() -> Self {
        Self::new(FarnebackParams::default())
    }
}

impl Farneback {
    #[must_use]
    pub fn new(params: FarnebackParams) -> Self {
        let kernels = PolyKernels::new(params.poly_n, params.poly_sigma);
        Self {
            params,
            kernels,
            pool: BufferPool::default(),
        }
    }

    /// The parameters in use.
    #[must_use]
    pub fn farneback_params(&self) -> &FarnebackParams {
        &self.params
    }

    fn check_size(&self, w: usize, h: usize) -> Result<(), MethodError> {
        let need = self.params.winsize.max(2 * self.params.poly_n + 1);
        if w < need || h < need {
            return Err(MethodError::ImageTooSmall {
                method: NAME.into(),
                width: w,
                height: h,
                reason: format!(
                    "winsize {} and poly_n {} need at least {need}x{need}",
                    self.params.winsize, self.params.poly_n
                ),
            });
        }
        Ok(())
    }

    /// The levels OpenCV would use for a `w x h` image, finest first.
    fn geometry(&self, w: usize, h: usize) -> Vec<LevelGeometry> {
        let p = &self.params;
        let mut levels = 0;
        let mut scale = 1.0f64;
        while levels < p.levels {
            scale *= p.pyr_scale;
            if (w as f64) * scale < MIN_LEVEL_SIDE || (h as f64) * scale < MIN_LEVEL_SIDE {
                break;
            }
            levels += 1;
        }
        (0..=levels)
            .map(|k| {
                let scale = (0..k).fold(1.0f64, |s, _| s * p.pyr_scale);
                let sigma = (1.0 / scale - 1.0) * 0.5;
                let size = (((sigma * 5.0).round_ties_even() as usize) | 1).max(3);
                LevelGeometry {
                    width: ((w as f64 * scale).round_ties_even() as usize).max(1),
                    height: ((h as f64 * scale).round_ties_even() as usize).max(1),
                    blur_sigma: sigma,
                    blur_size: size,
                }
            })
            .collect()
    }

    /// Returns an expansion's buffers to the pool.
    fn recycle(&self, expansion: FrameExpansion) {
        for level in expansion.levels {
            self.pool.recycle_coeffs(level.coeffs);
        }
    }

    /// The polynomial expansions of one frame on every level.
    pub fn expand(&self, frame: &GrayImage) -> Result<FrameExpansion, MethodError> {
        let (w, h) = frame.dimensions();
        self.check_size(w, h)?;
        // The frame as floats, in a pooled buffer (a fresh one costs a page fault per 4 KiB).
        let mut floats = self.pool.floats_to_overwrite(w * h);
        for (f, &p) in floats.iter_mut().zip(frame.as_slice()) {
            *f = f32::from(p);
        }
        let full = ImageF32::from_vec(w, h, floats).map_err(|e| MethodError::Failed {
            method: NAME.into(),
            message: e.to_string(),
        })?;
        let levels = self
            .geometry(w, h)
            .iter()
            .map(|g| {
                let kernel = gaussian_kernel(g.blur_size, g.blur_sigma);
                let level = blurred_level(&full, &kernel, (g.width, g.height), &self.pool);
                let expansion = poly_expand(&level, &self.kernels, &self.pool);
                self.pool.recycle_floats(level.into_vec());
                expansion
            })
            .collect();
        self.pool.recycle_floats(full.into_vec());
        Ok(FrameExpansion {
            frame_width: w,
            frame_height: h,
            levels,
        })
    }

    /// The flow between two expanded frames.
    pub fn flow_from_expansions(
        &self,
        prev: &FrameExpansion,
        next: &FrameExpansion,
    ) -> Result<FlowField, MethodError> {
        let mut out = FlowField::new(0, 0);
        self.flow_from_expansions_into(prev, next, &mut out)?;
        Ok(out)
    }

    /// [`Self::flow_from_expansions`] written into `out`, reusing its buffers (see
    /// [`DenseFlow::compute_into`]).
    pub fn flow_from_expansions_into(
        &self,
        prev: &FrameExpansion,
        next: &FrameExpansion,
        out: &mut FlowField,
    ) -> Result<(), MethodError> {
        if (prev.frame_width, prev.frame_height) != (next.frame_width, next.frame_height) {
            return Err(MethodError::SizeMismatch {
                method: NAME.into(),
                prev_width: prev.frame_width,
                prev_height: prev.frame_height,
                next_width: next.frame_width,
                next_height: next.frame_height,
            });
        }
        let p = &self.params;
        let mut flow: Vec<f32> = Vec::new();
        let mut flow_size = (0, 0);
        let finest = prev.levels.first().map_or(0, |l| l.width * l.height);
        // The Gaussian window reads frame-sized normal equations; the box window computes
        // them row by row (`update_flow_box`).
        let mut m = if p.gaussian {
            self.pool.floats_to_overwrite(finest * 5)
        } else {
            Vec::new()
        };
        let groups = rayon::current_num_threads();
        for (r0, r1) in prev.levels.iter().zip(&next.levels).rev() {
            let (w, h) = (r0.width, r0.height);
            if flow.is_empty() {
                flow = self.pool.zeros(w * h * 2);
            } else {
                let finer = upscale_flow(&flow, flow_size, (w, h), (1.0 / p.pyr_scale) as f32, &self.pool);
                self.pool.recycle_floats(std::mem::replace(&mut flow, finer));
            }
            flow_size = (w, h);
            if p.gaussian {
                // Every value is written by `update_matrices` before it is read.
                let m = &mut m[..w * h * 5];
                update_matrices(r0, r1, &flow, m);
                for i in 0..p.iterations {
                    update_flow_gaussian(m, w, h, p.winsize, &mut flow);
                    if i + 1 < p.iterations {
                        update_matrices(r0, r1, &flow, m);
                    }
                }
            } else {
                let mut next_flow = self.pool.floats_to_overwrite(w * h * 2);
                for _ in 0..p.iterations {
                    update_flow_box(
                        &r0.coeffs,
                        &r1.coeffs,
                        (w, h),
                        p.winsize,
                        &flow,
                        &mut next_flow,
                        groups,
                        &self.pool,
                    );
                    std::mem::swap(&mut flow, &mut next_flow);
                }
                self.pool.recycle_floats(next_flow);
            }
        }
        let (w, h) = flow_size;
        out.fill_from_interleaved(w, h, &flow[..w * h * 2]);
        self.pool.recycle_floats(m);
        self.pool.recycle_floats(flow);
        Ok(())
    }
}

impl DenseFlow for Farneback {
    fn name(&self) -> &str {
        NAME
    }

    fn params(&self) -> ParamMap {
        let p = &self.params;
        ParamMap::from([
            ("pyr_scale".into(), ParamValue::Float(p.pyr_scale)),
            ("levels".into(), ParamValue::Int(p.levels as i64)),
            ("winsize".into(), ParamValue::Int(p.winsize as i64)),
            ("iterations".into(), ParamValue::Int(p.iterations as i64)),
            ("poly_n".into(), ParamValue::Int(p.poly_n as i64)),
            ("poly_sigma".into(), ParamValue::Float(p.poly_sigma)),
            ("gaussian".into(), ParamValue::Bool(p.gaussian)),
        ])
    }

    fn compute(&self, prev: &GrayImage, next: &GrayImage) -> Result<FlowField, MethodError> {
        compute_via_into(self, prev, next)
    }

    fn compute_into(
        &self,
        prev: &GrayImage,
        next: &GrayImage,
        out: &mut FlowField,
    ) -> Result<(), MethodError> {
        MethodError::check_same_size(NAME, prev, next)?;
        with_workers_awake(|| {
            let (a, b) = rayon::join(|| self.expand(prev), || self.expand(next));
            let (a, b) = (a?, b?);
            let flow = self.flow_from_expansions_into(&a, &b, out);
            self.recycle(a);
            self.recycle(b);
            flow
        })
    }

    fn stream(&self) -> Box<dyn DenseFlowStream + '_> {
        Box::new(FarnebackStream {
            method: self,
            previous: None,
        })
    }
}

/// A stream that keeps the previous frame's expansions.
struct FarnebackStream<'a> {
    method: &'a Farneback,
    previous: Option<FrameExpansion>,
}

impl DenseFlowStream for FarnebackStream<'_> {
    fn push(&mut self, frame: &GrayImage) -> Result<Option<FlowField>, MethodError> {
        let expansion = self.method.expand(frame)?;
        let out = match &self.previous {
            Some(prev) => Some(self.method.flow_from_expansions(prev, &expansion)?),
            None => None,
        };
        if let Some(old) = self.previous.replace(expansion) {
            self.method.recycle(old);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::parse_key_values;

    /// A smooth band-limited texture translated by (dx, dy), rounded to 8 bits.
    pub(crate) fn smooth_texture(w: usize, h: usize, dx: f64, dy: f64) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let (x, y) = (x as f64 - dx, y as f64 - dy);
            let v = 128.0
                + 45.0 * (x * 0.23 + 0.4).sin() * (y * 0.19).cos()
                + 35.0 * (0.11 * x - 0.17 * y).sin()
                + 25.0 * (0.31 * x + 0.07 * y + 1.0).cos();
            v.round().clamp(0.0, 255.0) as u8
        })
    }

    fn interior_mean_error(
        flow: &FlowField,
        truth: impl Fn(usize, usize) -> (f32, f32),
        margin: usize,
    ) -> f64 {
        let (w, h) = flow.dimensions();
        let (mut sum, mut n) = (0.0f64, 0usize);
        for y in margin..h - margin {
            for x in margin..w - margin {
                let (u, v) = flow.get(x, y).expect("valid");
                let (tu, tv) = truth(x, y);
                sum += f64::from(((u - tu).powi(2) + (v - tv).powi(2)).sqrt());
                n += 1;
            }
        }
        sum / n as f64
    }

    /// Deterministic hash noise in `[lo, hi)`, for the kernel-versus-plain tests.
    fn noise(i: usize, seed: u32, lo: f32, hi: f32) -> f32 {
        let mut v = (i as u32).wrapping_mul(0x9e37_79b9) ^ seed.wrapping_mul(0x85eb_ca6b);
        v ^= v >> 15;
        v = v.wrapping_mul(0x2c1b_3c6d);
        v ^= v >> 12;
        lo + (hi - lo) * (v >> 8) as f32 / (1u32 << 24) as f32
    }

    #[test]
    fn blurred_level_matches_blurring_then_resizing() {
        use crate::imgproc::filter::{BorderMode, gaussian_blur, sep_filter_reference};
        use crate::imgproc::resize::{resize_linear, resize_linear_reference};
        let img = crate::imgproc::filter::tests::noise_image(83, 61, 3);
        let pool = BufferPool::default();
        // Farneback's level kernels (levels 0..3) and sizes (the image, /2, /4, /8), and
        // sizes that are not whole factors.
        for (ksize, sigma) in [(3, 0.0), (3, 0.5), (9, 1.5), (19, 3.5)] {
            let kernel = gaussian_kernel(ksize, sigma);
            let plain = sep_filter_reference(&img, &kernel, &kernel, BorderMode::Reflect101);
            let fast = gaussian_blur(&img, ksize, sigma, BorderMode::Reflect101);
            // Same size: the blur alone, exactly the plain filter.
            assert_eq!(blurred_level(&img, &kernel, (83, 61), &pool), plain);
            for (lw, lh) in [(42, 30), (21, 15), (10, 8), (60, 50)] {
                let got = blurred_level(&img, &kernel, (lw, lh), &pool);
                // Exactly what the blur-everything-then-resize path computes...
                let want = resize_linear(fast.as_slice(), 83, 61, 1, lw, lh);
                assert_eq!(got.as_slice(), &want[..], "k{ksize} {lw}x{lh}");
                // ...and what the plain per-pixel versions compute, to float rounding.
                let plain = resize_linear_reference(plain.as_slice(), 83, 61, 1, lw, lh);
                for (a, b) in got.as_slice().iter().zip(&plain) {
                    assert!((a - b).abs() < 1e-3, "k{ksize} {lw}x{lh}: {a} vs {b}");
                }
            }
        }
    }

    #[test]
    fn fixed_size_poly_expansion_matches_the_plain_row_loop() {
        // Widths that are and are not multiples of 4 and 8 (the vertical sums' blocks),
        // narrower than a block, and narrower than the padding.
        for (w, h) in [(37, 23), (40, 17), (16, 16), (5, 12), (29, 9)] {
            let img = crate::imgproc::filter::tests::noise_image(w, h, 11);
            for n in [3, 5, 7] {
                let k = PolyKernels::new(n, 0.3 * n as f64 + 0.2);
                assert_eq!(
                    poly_expand(&img, &k, &BufferPool::default()),
                    poly_expand_plain(&img, &k),
                    "{w}x{h} n={n}"
                );
            }
        }
    }

    /// Two expansions of noise frames and a flow that sends some positions out of range.
    fn random_equations_input(w: usize, h: usize) -> (LevelExpansion, LevelExpansion, Vec<f32>) {
        let k = PolyKernels::new(5, 1.1);
        let pool = BufferPool::default();
        let a = poly_expand(&crate::imgproc::filter::tests::noise_image(w, h, 1), &k, &pool);
        let b = poly_expand(&crate::imgproc::filter::tests::noise_image(w, h, 2), &k, &pool);
        let flow: Vec<f32> = (0..w * h * 2).map(|i| noise(i, 9, -4.0, 4.0)).collect();
        (a, b, flow)
    }

    /// Five planes per row (the kernels' layout) to five terms per pixel (the plain one).
    fn interleave_rows(planar: &[f32], w: usize) -> Vec<f32> {
        let mut out = vec![0.0; planar.len()];
        for (src, dst) in planar.chunks_exact(5 * w).zip(out.chunks_exact_mut(5 * w)) {
            for x in 0..w {
                for c in 0..5 {
                    dst[x * 5 + c] = src[c * w + x];
                }
            }
        }
        out
    }

    #[test]
    fn normal_equations_match_the_plain_version() {
        for (w, h) in [(41, 29), (12, 12)] {
            let (a, b, flow) = random_equations_input(w, h);
            let mut fast = vec![0.0f32; w * h * 5];
            update_matrices(&a, &b, &flow, &mut fast);
            let mut plain = vec![0.0f32; w * h * 5];
            for (y, row) in plain.chunks_exact_mut(w * 5).enumerate() {
                update_matrices_row(&a, &b, &flow, y, row);
            }
            assert_eq!(interleave_rows(&fast, w), plain, "{w}x{h}");
            // Some positions were out of range, some in.
            let outside = flow
                .chunks_exact(2)
                .enumerate()
                .filter(|(i, d)| {
                    let (fx, fy) = ((i % w) as f32 + d[0], (i / w) as f32 + d[1]);
                    !(0.0..(w - 1) as f32).contains(&fx) || !(0.0..(h - 1) as f32).contains(&fy)
                })
                .count();
            assert!(outside > 0 && outside < w * h, "{outside}");
        }
    }

    #[test]
    fn box_flow_update_matches_the_plain_version() {
        // Heights around the band size, window sizes from 1 to wider than a band (even ones
        // too), and the bands split into one run, a few, and more runs than bands.
        for (w, h, winsize) in [(23, 70, 15), (30, 31, 3), (17, 40, 1), (19, 33, 41), (21, 75, 4)] {
            let (a, b, flow) = random_equations_input(w, h);
            let mut equations = vec![0.0f32; w * h * 5];
            for (y, row) in equations.chunks_exact_mut(w * 5).enumerate() {
                update_matrices_row(&a, &b, &flow, y, row);
            }
            let mut plain = vec![0.0f32; w * h * 2];
            update_flow_box_plain(&equations, w, h, winsize, &mut plain);
            assert!(plain.iter().all(|v| v.is_finite()));
            let pool = BufferPool::default();
            for groups in [1, 2, 3, 100] {
                // Dirty buffers: every value must be written.
                let mut fast = vec![f32::NAN; w * h * 2];
                pool.recycle_floats(vec![f32::NAN; (winsize + 2) * 5 * w]);
                update_flow_box(
                    &a.coeffs,
                    &b.coeffs,
                    (w, h),
                    winsize,
                    &flow,
                    &mut fast,
                    groups,
                    &pool,
                );
                assert_eq!(fast, plain, "{w}x{h} winsize {winsize}, {groups} runs");
            }
        }
    }

    #[test]
    fn flow_upscaling_matches_resize_then_scale() {
        use crate::imgproc::resize::{resize_linear, resize_linear_reference};
        let (sw, sh) = (20, 15);
        let flow: Vec<f32> = (0..sw * sh * 2).map(|i| noise(i, 5, -3.0, 3.0)).collect();
        for (dw, dh) in [(40, 30), (39, 31), (20, 15)] {
            let got = upscale_flow(&flow, (sw, sh), (dw, dh), 2.0, &BufferPool::default());
            let want: Vec<f32> = resize_linear(&flow, sw, sh, 2, dw, dh)
                .iter()
                .map(|v| v * 2.0)
                .collect();
            assert_eq!(got, want, "{dw}x{dh}");
            let plain = resize_linear_reference(&flow, sw, sh, 2, dw, dh);
            for (a, b) in got.iter().zip(&plain) {
                assert!((a - 2.0 * b).abs() < 1e-5, "{a} vs {b}");
            }
        }
    }

    #[test]
    fn poly_expansion_of_a_quadratic_is_exact() {
        // f = 3 + 2x - y + 0.5x^2 + 0.25y^2 + 0.1xy around each interior pixel; the expansion
        // about pixel (x0, y0) has r2 = df/dx, r3 = df/dy, r4 = 0.5, r5 = 0.25, r6 = 0.1.
        let f = |x: f64, y: f64| 3.0 + 2.0 * x - y + 0.5 * x * x + 0.25 * y * y + 0.1 * x * y;
        let img = ImageF32::from_fn(30, 30, |x, y| f(x as f64, y as f64) as f32);
        let k = PolyKernels::new(5, 1.1);
        let e = poly_expand(&img, &k, &BufferPool::default());
        let (x0, y0) = (15usize, 12usize);
        let c = &e.coeffs[y0 * 30 + x0][..5];
        let (xf, yf) = (x0 as f32, y0 as f32);
        let want = [-1.0 + 0.5 * yf + 0.1 * xf, 2.0 + xf + 0.1 * yf, 0.25, 0.5, 0.1];
        for (got, want) in c.iter().zip(want) {
            assert!(
                (got - want).abs() < 2e-3 * want.abs().max(1.0),
                "{c:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn zero_motion_gives_zero_flow() {
        let img = smooth_texture(96, 80, 0.0, 0.0);
        let flow = Farneback::default().compute(&img, &img).unwrap();
        assert_eq!(flow.valid_count(), 96 * 80);
        // OpenCV treats the last column and row as outside the next frame (its bilinear test
        // is `x1 < width - 1`), which leaves a small residual there that the window spreads by
        // `winsize / 2` (and the coarser levels, once upsampled, a little further); the
        // interior is zero to float precision.
        let e = interior_mean_error(&flow, |_, _| (0.0, 0.0), 16);
        assert!(e < 1e-5, "mean {e}");
        assert!(
            flow.iter_valid()
                .all(|(_, _, u, v)| u.abs() < 0.5 && v.abs() < 0.5)
        );
    }

    #[test]
    fn sub_pixel_translation_is_recovered() {
        let prev = smooth_texture(128, 96, 0.0, 0.0);
        let next = smooth_texture(128, 96, 0.3, -0.2);
        for gaussian in [false, true] {
            let fb = Farneback::new(FarnebackParams {
                gaussian,
                ..FarnebackParams::default()
            });
            let flow = fb.compute(&prev, &next).unwrap();
            let e = interior_mean_error(&flow, |_, _| (0.3, -0.2), 16);
            assert!(e < 0.05, "gaussian={gaussian}: mean error {e}");
        }
    }

    #[test]
    fn larger_translation_needs_and_uses_the_pyramid() {
        let prev = smooth_texture(160, 128, 0.0, 0.0);
        let next = smooth_texture(160, 128, 5.0, 3.0);
        let flow = Farneback::default().compute(&prev, &next).unwrap();
        let e = interior_mean_error(&flow, |_, _| (5.0, 3.0), 24);
        assert!(e < 0.15, "mean error {e}");
    }

    #[test]
    fn zoom_is_recovered() {
        // Scaling by 1.03 about the centre: flow (x - c) * 0.03.
        let (w, h) = (160usize, 128usize);
        let (cx, cy, s) = (79.5f64, 63.5f64, 1.03f64);
        let tex = |x: f64, y: f64| {
            128.0 + 45.0 * (x * 0.23 + 0.4).sin() * (y * 0.19).cos() + 35.0 * (0.11 * x - 0.17 * y).sin()
        };
        let prev = GrayImage::from_fn(w, h, |x, y| tex(x as f64, y as f64).round() as u8);
        let next = GrayImage::from_fn(w, h, |x, y| {
            tex(cx + (x as f64 - cx) / s, cy + (y as f64 - cy) / s).round() as u8
        });
        let flow = Farneback::default().compute(&prev, &next).unwrap();
        let truth = |x: usize, y: usize| {
            (
                ((x as f64 - cx) * (s - 1.0)) as f32,
                ((y as f64 - cy) * (s - 1.0)) as f32,
            )
        };
        let e = interior_mean_error(&flow, truth, 20);
        assert!(e < 0.1, "mean error {e}");
    }

    #[test]
    fn stream_equals_computing_afresh() {
        let frames: Vec<GrayImage> = (0..3)
            .map(|i| smooth_texture(80, 64, 0.7 * i as f64, 0.4 * i as f64))
            .collect();
        let fb = Farneback::default();
        let mut stream = fb.stream();
        assert!(stream.push(&frames[0]).unwrap().is_none());
        for pair in frames.windows(2) {
            let streamed = stream.push(&pair[1]).unwrap().unwrap();
            assert_eq!(streamed, fb.compute(&pair[0], &pair[1]).unwrap());
        }
        assert!(matches!(
            stream.push(&smooth_texture(81, 64, 0.0, 0.0)),
            Err(MethodError::SizeMismatch { .. })
        ));
    }

    #[test]
    fn recycled_buffers_do_not_change_the_output() {
        let fb = Farneback::default();
        let (a0, a1) = (
            smooth_texture(90, 70, 0.0, 0.0),
            smooth_texture(90, 70, 1.1, -0.4),
        );
        let (b0, b1) = (
            smooth_texture(64, 100, 0.0, 0.0),
            smooth_texture(64, 100, -0.6, 2.0),
        );
        let first = fb.compute(&a0, &a1).unwrap();
        // Other sizes in between leave buffers of other lengths (and other contents) behind.
        let other = fb.compute(&b0, &b1).unwrap();
        assert_eq!(fb.compute(&a0, &a1).unwrap(), first);
        assert_eq!(Farneback::default().compute(&a0, &a1).unwrap(), first);
        assert_eq!(Farneback::default().compute(&b0, &b1).unwrap(), other);
    }

    #[test]
    fn same_output_on_one_or_two_threads() {
        let prev = smooth_texture(100, 90, 0.0, 0.0);
        let next = smooth_texture(100, 90, 1.3, 0.6);
        for gaussian in [false, true] {
            let fb = Farneback::new(FarnebackParams {
                gaussian,
                ..FarnebackParams::default()
            });
            let one = rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap();
            let two = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
            let a = one.install(|| fb.compute(&prev, &next).unwrap());
            let b = two.install(|| fb.compute(&prev, &next).unwrap());
            assert_eq!(a, b);
        }
    }

    #[test]
    fn uniform_images_give_zero_flow_and_bad_input_errors() {
        let flat = GrayImage::filled(64, 48, 100);
        let flow = Farneback::default().compute(&flat, &flat).unwrap();
        assert!(flow.iter_valid().all(|(_, _, u, v)| u == 0.0 && v == 0.0));
        assert_eq!(flow.valid_count(), 64 * 48);
        let small = GrayImage::filled(12, 40, 0);
        assert!(matches!(
            Farneback::default().compute(&small, &small),
            Err(MethodError::ImageTooSmall { .. })
        ));
        assert!(matches!(
            Farneback::default().compute(&flat, &GrayImage::filled(64, 47, 0)),
            Err(MethodError::SizeMismatch { .. })
        ));
    }

    #[test]
    fn levels_follow_opencvs_min_size_rule() {
        let fb = Farneback::default();
        let g = fb.geometry(640, 480);
        let sizes: Vec<_> = g.iter().map(|l| (l.width, l.height, l.blur_size)).collect();
        assert_eq!(
            sizes,
            vec![(640, 480, 3), (320, 240, 3), (160, 120, 9), (80, 60, 19)]
        );
        // 100x60: 50x30 is below 32 rows, so only the image itself.
        assert_eq!(fb.geometry(100, 60).len(), 1);
    }

    #[test]
    fn matlab_aliases_map_to_opencv_names() {
        let map = parse_key_values(&[
            "NumPyramidLevels=3".into(),
            "PyramidScale=0.6".into(),
            "NumIterations=4".into(),
            "NeighborhoodSize=7".into(),
            "FilterSize=21".into(),
        ])
        .unwrap();
        let p = read_params(&map).unwrap();
        assert_eq!(
            p,
            FarnebackParams {
                pyr_scale: 0.6,
                levels: 2,
                winsize: 21,
                iterations: 4,
                poly_n: 7,
                poly_sigma: 1.1,
                gaussian: false
            }
        );
        let both = parse_key_values(&["NumPyramidLevels=3".into(), "levels=2".into()]).unwrap();
        assert!(read_params(&both).unwrap_err().to_string().contains("levels"));
        let bad = parse_key_values(&["pyr_scale=1.5".into()]).unwrap();
        assert!(read_params(&bad).unwrap_err().to_string().contains("pyr_scale"));
        let wrong = parse_key_values(&["winsize=big".into()]).unwrap();
        assert!(read_params(&wrong).unwrap_err().to_string().contains("winsize"));
    }
}
