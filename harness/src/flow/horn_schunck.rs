//! Horn-Schunck optical flow, classic and pyramidal, as a baseline.
//!
//! Classic (Horn & Schunck, "Determining optical flow", Artificial Intelligence 17, 1981):
//! brightness derivatives `Ex, Ey, Et` are the first differences averaged over the 2x2x2 cube
//! of the two frames (their section 7); the local flow average `u_bar` uses their 3x3 kernel
//! (1/6 for the 4-neighbours, 1/12 for the diagonals); each Jacobi iteration sets
//! `u = u_bar - Ex (Ex u_bar + Ey v_bar + Et) / (alpha^2 + Ex^2 + Ey^2)` and likewise `v`
//! (their equations 11-12).
//!
//! Pyramidal: coarse to fine over a `pyrDown` pyramid with `levels` levels beyond the image
//! (OpenCV's counting). On each level the flow from the coarser one is resized bilinearly and
//! scaled, the second frame is warped back by it (bilinear, replicated border) `warps` times,
//! and the iterations solve for the total flow linearised about the current one:
//! `u = u_bar - Ex (Ex (u_bar - u0) + Ey (v_bar - v0) + Et) / (alpha^2 + Ex^2 + Ey^2)`.
//!
//! Conventions: intensities are 0..=255, so `alpha` is in gray levels per pixel; borders
//! replicate; the derivatives belong to the cube centre (half a pixel right and down), as in
//! the paper, and no correction is made for that offset. Every output vector is valid; on a
//! uniform image all derivatives vanish and the flow stays zero. Iterations are Jacobi
//! (every row reads the previous iterate), so the output is the same for any thread count.

use datasets::{FlowField, GrayImage, ImageF32};
use rayon::prelude::*;

use crate::error::MethodError;
use crate::flow::registry::{MethodKind, MethodSpec, ParamSpec};
use crate::flow::{DenseFlow, FlowMethod};
use crate::imgproc::pyramid::pyr_down;
use crate::imgproc::resize::resize_linear;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The registry name of the classic method.
pub const NAME: &str = "horn-schunck";
/// The registry name of the pyramidal method.
pub const PYRAMIDAL_NAME: &str = "horn-schunck-pyramidal";

/// Horn-Schunck parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct HornSchunckParams {
    /// Smoothness weight in gray levels per pixel. Horn and Schunck give no default; 10 on
    /// 0..=255 intensities (0.04 on 0..=1) is our choice, comparable to the gradient of a
    /// textured scene so that data and smoothness terms balance.
    pub alpha: f64,
    /// Jacobi iterations per warp (our choice: 100 classic, 50 per level pyramidal).
    pub iterations: usize,
    /// Pyramid levels beyond the image (0 = classic).
    pub levels: usize,
    /// Warps per level (1 = classic).
    pub warps: usize,
}

impl HornSchunckParams {
    /// The classic method's defaults.
    #[must_use]
    pub fn classic() -> Self {
        Self {
            alpha: 10.0,
            iterations: 100,
            levels: 0,
            warps: 1,
        }
    }

    /// The pyramidal method's defaults: 3 levels beyond the image (as Farneback's
    /// OpenCV-common `levels`), 2 warps per level, 50 iterations each.
    #[must_use]
    pub fn pyramidal() -> Self {
        Self {
            alpha: 10.0,
            iterations: 50,
            levels: 3,
            warps: 2,
        }
    }
}

impl Default for HornSchunckParams {
    fn default() -> Self {
        Self::classic()
    }
}

/// The classic method's registry entry.
#[must_use]
pub fn spec() -> MethodSpec {
    let d = HornSchunckParams::classic();
    MethodSpec {
        name: NAME,
        kind: MethodKind::Dense,
        summary: "Horn-Schunck (1981) global variational flow, Jacobi iterations",
        params: vec![
            ParamSpec::new(
                "alpha",
                ParamValue::Float(d.alpha),
                "smoothness weight, gray levels per pixel",
            ),
            ParamSpec::new("iterations", d.iterations, "Jacobi iterations"),
        ],
        aliases: Vec::new(),
    }
}

/// The pyramidal method's registry entry.
#[must_use]
pub fn pyramidal_spec() -> MethodSpec {
    let d = HornSchunckParams::pyramidal();
    MethodSpec {
        name: PYRAMIDAL_NAME,
        kind: MethodKind::Dense,
        summary: "Horn-Schunck coarse to fine with warping",
        params: vec![
            ParamSpec::new(
                "alpha",
                ParamValue::Float(d.alpha),
                "smoothness weight, gray levels per pixel",
            ),
            ParamSpec::new("iterations", d.iterations, "Jacobi iterations per warp"),
            ParamSpec::new(
                "levels",
                d.levels,
                "pyramid levels beyond the image (OpenCV's counting)",
            ),
            ParamSpec::new("warps", d.warps, "warps per level"),
        ],
        aliases: Vec::new(),
    }
}

fn read_common(r: &mut ParamReader<'_>, d: &HornSchunckParams) -> Result<(f64, usize), MethodError> {
    Ok((
        r.float("alpha", d.alpha, 1e-3..=1e4)?,
        r.usize("iterations", d.iterations, 1..=100_000)?,
    ))
}

/// Builds the classic method.
pub fn build(params: &ParamMap) -> Result<FlowMethod, MethodError> {
    let d = HornSchunckParams::classic();
    let mut r = ParamReader::new(NAME, params);
    let (alpha, iterations) = read_common(&mut r, &d)?;
    r.finish()?;
    Ok(FlowMethod::Dense(Box::new(HornSchunck::classic(
        HornSchunckParams {
            alpha,
            iterations,
            ..d
        },
    ))))
}

/// Builds the pyramidal method.
pub fn build_pyramidal(params: &ParamMap) -> Result<FlowMethod, MethodError> {
    let d = HornSchunckParams::pyramidal();
    let mut r = ParamReader::new(PYRAMIDAL_NAME, params);
    let (alpha, iterations) = read_common(&mut r, &d)?;
    let levels = r.usize("levels", d.levels, 0..=10)?;
    let warps = r.usize("warps", d.warps, 1..=20)?;
    r.finish()?;
    Ok(FlowMethod::Dense(Box::new(HornSchunck::pyramidal(
        HornSchunckParams {
            alpha,
            iterations,
            levels,
            warps,
        },
    ))))
}

/// Horn-Schunck flow.
#[derive(Clone, Debug)]
pub struct HornSchunck {
    name: &'static str,
    params: HornSchunckParams,
}

impl HornSchunck {
    /// The classic method (`levels` and `warps` are ignored: 0 and 1).
    #[must_use]
    pub fn classic(params: HornSchunckParams) -> Self {
        Self {
            name: NAME,
            params: HornSchunckParams {
                levels: 0,
                warps: 1,
                ..params
            },
        }
    }

    /// The pyramidal method.
    #[must_use]
    pub fn pyramidal(params: HornSchunckParams) -> Self {
        Self {
            name: PYRAMIDAL_NAME,
            params,
        }
    }
}

/// The smallest side any pyramid level may have.
const MIN_LEVEL_SIDE: usize = 4;

impl DenseFlow for HornSchunck {
    fn name(&self) -> &str {
        self.name
    }

    fn params(&self) -> ParamMap {
        let p = &self.params;
        let mut m = ParamMap::from([
            ("alpha".into(), ParamValue::Float(p.alpha)),
            ("iterations".into(), ParamValue::Int(p.iterations as i64)),
        ]);
        if self.name == PYRAMIDAL_NAME {
            m.insert("levels".into(), ParamValue::Int(p.levels as i64));
            m.insert("warps".into(), ParamValue::Int(p.warps as i64));
        }
        m
    }

    fn compute(&self, prev: &GrayImage, next: &GrayImage) -> Result<FlowField, MethodError> {
        MethodError::check_same_size(self.name, prev, next)?;
        let (w, h) = prev.dimensions();
        let p = &self.params;
        let coarsest = (w.min(h)) >> p.levels;
        if coarsest < MIN_LEVEL_SIDE {
            return Err(MethodError::ImageTooSmall {
                method: self.name.into(),
                width: w,
                height: h,
                reason: format!(
                    "{} pyramid levels need a side of at least {}",
                    p.levels,
                    MIN_LEVEL_SIDE << p.levels
                ),
            });
        }
        let mut prevs = vec![prev.to_f32()];
        let mut nexts = vec![next.to_f32()];
        for _ in 0..p.levels {
            prevs.push(pyr_down(prevs.last().expect("non-empty")));
            nexts.push(pyr_down(nexts.last().expect("non-empty")));
        }
        let alpha2 = (p.alpha * p.alpha) as f32;
        let (mut u, mut v) = {
            let (cw, ch) = prevs[p.levels].dimensions();
            (vec![0.0f32; cw * ch], vec![0.0f32; cw * ch])
        };
        let mut size = prevs[p.levels].dimensions();
        for level in (0..=p.levels).rev() {
            let (lw, lh) = prevs[level].dimensions();
            if (lw, lh) != size {
                let sx = lw as f32 / size.0 as f32;
                let sy = lh as f32 / size.1 as f32;
                u = resize_linear(&u, size.0, size.1, 1, lw, lh);
                v = resize_linear(&v, size.0, size.1, 1, lw, lh);
                u.iter_mut().for_each(|x| *x *= sx);
                v.iter_mut().for_each(|x| *x *= sy);
                size = (lw, lh);
            }
            for _ in 0..p.warps {
                let warped = warp(&nexts[level], &u, &v);
                let d = Derivatives::new(&prevs[level], &warped, alpha2);
                (u, v) = iterate(&d, &u, &v, p.iterations);
            }
        }
        Ok(FlowField::from_planes(w, h, u, v))
    }
}

/// `next` sampled at `(x + u, y + v)` with bilinear interpolation, clamped to the image.
fn warp(next: &ImageF32, u: &[f32], v: &[f32]) -> ImageF32 {
    let (w, h) = next.dimensions();
    let mut out = ImageF32::new(w, h);
    if u.iter().chain(v).all(|&x| x == 0.0) {
        return next.clone();
    }
    out.as_mut_slice()
        .par_chunks_mut(w)
        .enumerate()
        .for_each(|(y, row)| {
            for (x, o) in row.iter_mut().enumerate() {
                let i = y * w + x;
                let sx = (x as f32 + u[i]).clamp(0.0, (w - 1) as f32);
                let sy = (y as f32 + v[i]).clamp(0.0, (h - 1) as f32);
                *o = next.sample_bilinear(sx, sy).unwrap_or(0.0);
            }
        });
    out
}

/// Per-pixel derivatives and the iteration's denominator.
struct Derivatives {
    width: usize,
    height: usize,
    ex: Vec<f32>,
    ey: Vec<f32>,
    et: Vec<f32>,
    inv_denominator: Vec<f32>,
}

impl Derivatives {
    /// Horn and Schunck's cube differences between `e0` and `e1`.
    fn new(e0: &ImageF32, e1: &ImageF32, alpha2: f32) -> Self {
        let (w, h) = e0.dimensions();
        let n = w * h;
        let (mut ex, mut ey, mut et, mut inv) = (vec![0.0; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        ex.par_chunks_mut(w)
            .zip(ey.par_chunks_mut(w))
            .zip(et.par_chunks_mut(w).zip(inv.par_chunks_mut(w)))
            .enumerate()
            .for_each(|(y, ((ex, ey), (et, inv)))| {
                let y1 = (y + 1).min(h - 1);
                let (a0, a1, b0, b1) = (e0.row(y), e0.row(y1), e1.row(y), e1.row(y1));
                for x in 0..w {
                    let x1 = (x + 1).min(w - 1);
                    let gx =
                        0.25 * ((a0[x1] - a0[x]) + (a1[x1] - a1[x]) + (b0[x1] - b0[x]) + (b1[x1] - b1[x]));
                    let gy =
                        0.25 * ((a1[x] - a0[x]) + (a1[x1] - a0[x1]) + (b1[x] - b0[x]) + (b1[x1] - b0[x1]));
                    let gt =
                        0.25 * ((b0[x] - a0[x]) + (b0[x1] - a0[x1]) + (b1[x] - a1[x]) + (b1[x1] - a1[x1]));
                    ex[x] = gx;
                    ey[x] = gy;
                    et[x] = gt;
                    inv[x] = 1.0 / (alpha2 + gx * gx + gy * gy);
                }
            });
        Self {
            width: w,
            height: h,
            ex,
            ey,
            et,
            inv_denominator: inv,
        }
    }
}

/// Horn and Schunck's weighted neighbourhood average at (x, y), replicated border.
#[inline]
fn local_average(f: &[f32], w: usize, up: usize, mid: usize, down: usize, x: usize) -> f32 {
    let l = x.saturating_sub(1);
    let r = (x + 1).min(w - 1);
    (f[up + x] + f[down + x] + f[mid + l] + f[mid + r]) * (1.0 / 6.0)
        + (f[up + l] + f[up + r] + f[down + l] + f[down + r]) * (1.0 / 12.0)
}

/// Horn and Schunck's average of one whole row into `out`: the interior in a loop the
/// compiler vectorises, the two edge pixels with [`local_average`] (the same arithmetic).
fn average_row(f: &[f32], w: usize, up: usize, mid: usize, down: usize, out: &mut [f32]) {
    let out = &mut out[..w];
    out[0] = local_average(f, w, up, mid, down, 0);
    if w > 1 {
        out[w - 1] = local_average(f, w, up, mid, down, w - 1);
    }
    if w > 2 {
        let (a, b, c) = (&f[up..up + w], &f[mid..mid + w], &f[down..down + w]);
        for x in 1..w - 1 {
            out[x] = (a[x] + c[x] + b[x - 1] + b[x + 1]) * (1.0 / 6.0)
                + (a[x - 1] + a[x + 1] + c[x - 1] + c[x + 1]) * (1.0 / 12.0);
        }
    }
}

/// `iterations` Jacobi steps from `(u0, v0)`, the linearisation point.
fn iterate(d: &Derivatives, u0: &[f32], v0: &[f32], iterations: usize) -> (Vec<f32>, Vec<f32>) {
    let (w, h) = (d.width, d.height);
    let mut u = u0.to_vec();
    let mut v = v0.to_vec();
    let mut nu = vec![0.0f32; w * h];
    let mut nv = vec![0.0f32; w * h];
    for _ in 0..iterations {
        nu.par_chunks_mut(w)
            .zip(nv.par_chunks_mut(w))
            .enumerate()
            .for_each_init(
                || (vec![0.0f32; w], vec![0.0f32; w]),
                |(ubar, vbar), (y, (ru, rv))| {
                    let up = y.saturating_sub(1) * w;
                    let mid = y * w;
                    let down = (y + 1).min(h - 1) * w;
                    average_row(&u, w, up, mid, down, ubar);
                    average_row(&v, w, up, mid, down, vbar);
                    let (ex, ey, et) = (&d.ex[mid..mid + w], &d.ey[mid..mid + w], &d.et[mid..mid + w]);
                    let inv = &d.inv_denominator[mid..mid + w];
                    let (u0, v0) = (&u0[mid..mid + w], &v0[mid..mid + w]);
                    let (ru, rv, ubar, vbar) = (&mut ru[..w], &mut rv[..w], &ubar[..w], &vbar[..w]);
                    for x in 0..w {
                        let (ub, vb) = (ubar[x], vbar[x]);
                        let t = (ex[x] * (ub - u0[x]) + ey[x] * (vb - v0[x]) + et[x]) * inv[x];
                        ru[x] = ub - ex[x] * t;
                        rv[x] = vb - ey[x] * t;
                    }
                },
            );
        std::mem::swap(&mut u, &mut nu);
        std::mem::swap(&mut v, &mut nv);
    }
    (u, v)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn smooth(w: usize, h: usize, dx: f32, dy: f32) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let (x, y) = (x as f32 - dx, y as f32 - dy);
            (128.0 + 50.0 * (x * 0.21).sin() * (y * 0.17).cos() + 40.0 * (0.13 * x - 0.19 * y).sin()).round()
                as u8
        })
    }

    fn mean_error(flow: &FlowField, u: f32, v: f32, margin: usize) -> f32 {
        let (w, h) = flow.dimensions();
        let mut sum = 0.0;
        let mut n = 0;
        for (x, y, fu, fv) in flow.iter_valid() {
            if x >= margin && y >= margin && x < w - margin && y < h - margin {
                sum += ((fu - u).powi(2) + (fv - v).powi(2)).sqrt();
                n += 1;
            }
        }
        sum / n as f32
    }

    #[test]
    fn row_iteration_matches_the_per_pixel_formula() {
        let prev = smooth(23, 17, 0.0, 0.0).to_f32();
        let next = smooth(23, 17, 0.5, 0.3).to_f32();
        let d = Derivatives::new(&prev, &next, 100.0);
        let u0: Vec<f32> = (0..23 * 17).map(|i| (i % 7) as f32 * 0.1).collect();
        let v0: Vec<f32> = (0..23 * 17).map(|i| (i % 5) as f32 * -0.1).collect();
        let (u, v) = iterate(&d, &u0, &v0, 1);
        for y in 0..17usize {
            let (up, mid, down) = (y.saturating_sub(1) * 23, y * 23, (y + 1).min(16) * 23);
            for x in 0..23 {
                let i = mid + x;
                let ub = local_average(&u0, 23, up, mid, down, x);
                let vb = local_average(&v0, 23, up, mid, down, x);
                let t = (d.ex[i] * (ub - u0[i]) + d.ey[i] * (vb - v0[i]) + d.et[i]) * d.inv_denominator[i];
                assert_eq!((u[i], v[i]), (ub - d.ex[i] * t, vb - d.ey[i] * t), "({x}, {y})");
            }
        }
    }

    #[test]
    fn classic_recovers_a_small_translation() {
        let prev = smooth(64, 48, 0.0, 0.0);
        let next = smooth(64, 48, 0.6, -0.4);
        let hs = HornSchunck::classic(HornSchunckParams {
            iterations: 300,
            ..HornSchunckParams::classic()
        });
        let flow = hs.compute(&prev, &next).unwrap();
        let e = mean_error(&flow, 0.6, -0.4, 8);
        assert!(e < 0.1, "mean error {e}");
    }

    #[test]
    fn pyramidal_recovers_a_large_translation_the_classic_cannot() {
        let prev = smooth(96, 96, 0.0, 0.0);
        let next = smooth(96, 96, 4.0, 3.0);
        let pyr = HornSchunck::pyramidal(HornSchunckParams::pyramidal())
            .compute(&prev, &next)
            .unwrap();
        let classic = HornSchunck::classic(HornSchunckParams::classic())
            .compute(&prev, &next)
            .unwrap();
        let ep = mean_error(&pyr, 4.0, 3.0, 12);
        let ec = mean_error(&classic, 4.0, 3.0, 12);
        assert!(ep < 0.3, "pyramidal error {ep}");
        assert!(ec > 2.0 * ep, "classic {ec} vs pyramidal {ep}");
    }

    #[test]
    fn uniform_and_static_frames_give_zero_flow() {
        let flat = GrayImage::filled(32, 32, 77);
        let flow = HornSchunck::classic(HornSchunckParams::classic())
            .compute(&flat, &flat)
            .unwrap();
        assert!(flow.iter_valid().all(|(_, _, u, v)| u == 0.0 && v == 0.0));
        let tex = smooth(32, 32, 0.0, 0.0);
        let flow = HornSchunck::pyramidal(HornSchunckParams {
            levels: 2,
            ..HornSchunckParams::pyramidal()
        })
        .compute(&tex, &tex)
        .unwrap();
        assert!(flow.iter_valid().all(|(_, _, u, v)| u == 0.0 && v == 0.0));
        assert_eq!(flow.valid_count(), 32 * 32);
    }

    #[test]
    fn too_small_and_mismatched_frames_are_errors() {
        let img = GrayImage::filled(20, 20, 0);
        let hs = HornSchunck::pyramidal(HornSchunckParams::pyramidal());
        assert!(matches!(
            hs.compute(&img, &img),
            Err(MethodError::ImageTooSmall { .. })
        ));
        assert!(matches!(
            hs.compute(&GrayImage::filled(64, 64, 0), &GrayImage::filled(64, 63, 0)),
            Err(MethodError::SizeMismatch { .. })
        ));
    }
}
