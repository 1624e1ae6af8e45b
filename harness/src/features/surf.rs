//! SURF-like keypoints (Bay, Ess, Tuytelaars, Van Gool, "Speeded-Up Robust Features", CVIU
//! 2008): the Fast-Hessian detector on an integral image, the 64-d upright descriptor, and
//! nearest-neighbour matching, as the scale-expansion detector (Mori and Scherer, paper 001) uses
//! OpenCV's SURF.
//!
//! Detector (Bay et al. section 3, OpenCV `surf.cpp` for the constants):
//! - Box-filter approximations of the Gaussian second derivatives Dxx, Dyy, Dxy of side L,
//!   lobe l = L/3: Dyy is a (2l-1) x 3l box minus three times its middle l-high band, Dxy four
//!   l x l squares around a one-pixel cross. Responses are normalised by L^2 (OpenCV's
//!   `inv_area`, so that `hessian_threshold` means what it does in OpenCV for 0..255 images) and
//!   det = Dxx Dyy - 0.81 Dxy^2; the sign of the trace is the Laplacian sign.
//! - Octaves o = 0..`octaves`, four layers each with L = 3 + 6 * 2^o * (layer + 1) (9, 15, 21,
//!   27; 15, 27, 39, 51; ...: Bay's sizes, all odd so that every filter has a centre pixel),
//!   sampled every `init_step * 2^o` pixels (Bay and OpenSURF start at 2).
//! - Non-maximum suppression over 3 x 3 x 3 neighbourhoods in the two middle layers, above the
//!   threshold; then a quadratic fit in (x, y, layer) (Brown and Lowe 2002) gives the
//!   interpolated position and size, kept when the offset is at most one sample (OpenCV's test).
//! - A keypoint's `size` is the interpolated filter side L (OpenCV's `KeyPoint::size`); its scale
//!   is sigma = 1.2 L / 9.
//!
//! Descriptor (Bay et al. section 4, upright U-SURF: a forward camera on a level multirotor does
//! not roll, and orientation assignment would cost a third of the time): a 20 sigma window split
//! into 4 x 4 sub-regions of 5 x 5 samples spaced sigma apart; Haar responses dx, dy of side
//! 2 sigma, weighted by a Gaussian of 3.3 sigma about the keypoint; per sub-region
//! (sum dx, sum |dx|, sum dy, sum |dy|); the 64 values normalised to unit Euclidean length, as
//! OpenCV does. Distances between descriptors are therefore Euclidean distances of unit vectors
//! (0..2), which is what OpenCV's `DMatch::distance` reported for SURF and what the paper's
//! threshold 0.25 was applied to.
//!
//! Conventions: x = column, y = row, pixel centres at integers.

use datasets::GrayImage;

use crate::imgproc::integral::IntegralImage;

/// Detector parameters.
#[derive(Clone, Debug, PartialEq)]
pub struct SurfParams {
    /// Threshold on det(H) of L^2-normalised responses of a 0..255 image (OpenCV's
    /// `hessianThreshold`; 100 is the default of OpenCV 2.x's `SURF()`, the paper's era; the
    /// paper does not state its value).
    pub hessian_threshold: f64,
    /// Octaves (OpenCV default 4).
    pub octaves: usize,
    /// Sampling step of the first octave in pixels (Bay et al. and OpenSURF: 2).
    pub init_step: usize,
}

impl Default for SurfParams {
    fn default() -> Self {
        Self {
            hessian_threshold: 100.0,
            octaves: 4,
            init_step: 2,
        }
    }
}

/// One keypoint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfKeypoint {
    pub x: f32,
    pub y: f32,
    /// Interpolated filter side L in pixels (OpenCV's `KeyPoint::size`).
    pub size: f32,
    /// det(H) at the keypoint.
    pub response: f32,
    /// Sign of the trace of H (+1 dark blob on bright, -1 the reverse).
    pub laplacian: i8,
}

impl SurfKeypoint {
    /// The scale sigma = 1.2 L / 9.
    #[must_use]
    pub fn sigma(&self) -> f32 {
        self.size * 1.2 / 9.0
    }
}

/// A 64-d unit-length descriptor.
pub type SurfDescriptor = [f32; 64];

/// Filter side of octave `o`, layer `l`.
#[must_use]
pub fn filter_size(octave: usize, layer: usize) -> usize {
    3 + 6 * (1 << octave) * (layer + 1)
}

/// The Hessian determinant and trace sign at pixel (cx, cy) for filter side `size`; the filter
/// must fit: cx, cy >= (size-1)/2 and cx + (size-1)/2 < w (checked by the caller). The plain
/// version of [`HessianBands::at`], kept as its test reference.
#[cfg(test)]
fn hessian_at(ii: &IntegralImage, cx: usize, cy: usize, size: usize) -> (f32, i8) {
    let l = size / 3;
    let half = (size - 1) / 2;
    let mid = (l - 1) / 2;
    let b = |x0: usize, y0: usize, x1: usize, y1: usize| ii.box_sum(x0, y0, x1, y1) as f64;
    // Dxx: rows cy-(l-1)..=cy+(l-1), columns across the whole side, minus 3 x the middle lobe.
    let dxx =
        b(cx - half, cy + 1 - l, cx + half + 1, cy + l) - 3.0 * b(cx - mid, cy + 1 - l, cx + mid + 1, cy + l);
    let dyy =
        b(cx + 1 - l, cy - half, cx + l, cy + half + 1) - 3.0 * b(cx + 1 - l, cy - mid, cx + l, cy + mid + 1);
    let dxy = b(cx - l, cy - l, cx, cy) + b(cx + 1, cy + 1, cx + l + 1, cy + l + 1)
        - b(cx + 1, cy - l, cx + l + 1, cy)
        - b(cx - l, cy + 1, cx, cy + l + 1);
    let inv_area = 1.0 / (size * size) as f64;
    let (dxx, dyy, dxy) = (dxx * inv_area, dyy * inv_area, dxy * inv_area);
    let det = dxx * dyy - 0.81 * dxy * dxy;
    (det as f32, if dxx + dyy >= 0.0 { 1 } else { -1 })
}

/// The five row bands of the box filters of side `size` centred on row `cy`, as pairs of
/// integral-table rows, so that a box over a band is four reads of two short rows instead of
/// four 2-D lookups: the same integer sums as `hessian_at`, hence the same responses.
struct HessianBands<'a> {
    size: usize,
    /// (top row, bottom row) of: the Dxx lobes, the Dyy outer box, the Dyy middle lobe, the Dxy
    /// squares above, the Dxy squares below.
    rows: [(&'a [u64], &'a [u64]); 5],
}

impl<'a> HessianBands<'a> {
    fn new(ii: &'a IntegralImage, cy: usize, size: usize) -> Self {
        let l = size / 3;
        let half = (size - 1) / 2;
        let mid = (l - 1) / 2;
        let band = |y0: usize, y1: usize| (ii.table_row(y0), ii.table_row(y1));
        Self {
            size,
            rows: [
                band(cy + 1 - l, cy + l),
                band(cy - half, cy + half + 1),
                band(cy - mid, cy + mid + 1),
                band(cy - l, cy),
                band(cy + 1, cy + l + 1),
            ],
        }
    }

    #[inline]
    fn at(&self, cx: usize) -> (f32, i8) {
        let size = self.size;
        let l = size / 3;
        let half = (size - 1) / 2;
        let mid = (l - 1) / 2;
        let b = |band: usize, x0: usize, x1: usize| {
            let (top, bottom) = self.rows[band];
            ((bottom[x1] - top[x1]) - (bottom[x0] - top[x0])) as f64
        };
        let dxx = b(0, cx - half, cx + half + 1) - 3.0 * b(0, cx - mid, cx + mid + 1);
        let dyy = b(1, cx + 1 - l, cx + l) - 3.0 * b(2, cx + 1 - l, cx + l);
        let dxy = b(3, cx - l, cx) + b(4, cx + 1, cx + l + 1) - b(3, cx + 1, cx + l + 1) - b(4, cx - l, cx);
        let inv_area = 1.0 / (size * size) as f64;
        let (dxx, dyy, dxy) = (dxx * inv_area, dyy * inv_area, dxy * inv_area);
        let det = dxx * dyy - 0.81 * dxy * dxy;
        (det as f32, if dxx + dyy >= 0.0 { 1 } else { -1 })
    }
}

/// One octave's response layers on its sampling grid.
struct Octave {
    step: usize,
    cols: usize,
    rows: usize,
    sizes: [usize; 4],
    det: [Vec<f32>; 4],
    sign: [Vec<i8>; 4],
}

/// Fast-Hessian keypoints of the image behind `ii`, strongest first (ties by position).
#[must_use]
pub fn detect_fast_hessian(ii: &IntegralImage, p: &SurfParams) -> Vec<SurfKeypoint> {
    let (w, h) = (ii.width(), ii.height());
    let mut out = Vec::new();
    for o in 0..p.octaves {
        let step = p.init_step.max(1) << o;
        let sizes = [0, 1, 2, 3].map(|l| filter_size(o, l));
        if sizes[3] > w || sizes[3] > h {
            break;
        }
        let (cols, rows) = (w.div_ceil(step), h.div_ceil(step));
        let mut det: [Vec<f32>; 4] = Default::default();
        let mut sign: [Vec<i8>; 4] = Default::default();
        for l in 0..4 {
            let half = (sizes[l] - 1) / 2;
            det[l] = vec![0.0; cols * rows];
            sign[l] = vec![0; cols * rows];
            for gy in 0..rows {
                let cy = gy * step;
                if cy < half || cy + half >= h {
                    continue;
                }
                let bands = HessianBands::new(ii, cy, sizes[l]);
                for gx in 0..cols {
                    let cx = gx * step;
                    if cx < half || cx + half >= w {
                        continue;
                    }
                    let (d, s) = bands.at(cx);
                    det[l][gy * cols + gx] = d;
                    sign[l][gy * cols + gx] = s;
                }
            }
        }
        let oct = Octave {
            step,
            cols,
            rows,
            sizes,
            det,
            sign,
        };
        find_extrema(&oct, p.hessian_threshold as f32, w, h, &mut out);
    }
    out.sort_by(|a, b| {
        b.response
            .total_cmp(&a.response)
            .then(a.y.total_cmp(&b.y))
            .then(a.x.total_cmp(&b.x))
    });
    out
}

fn find_extrema(oct: &Octave, threshold: f32, w: usize, h: usize, out: &mut Vec<SurfKeypoint>) {
    let (cols, rows, step) = (oct.cols, oct.rows, oct.step);
    for l in 1..3 {
        // The next layer's filter must fit around every neighbour.
        let half = (oct.sizes[l + 1] - 1) / 2;
        let margin = half.div_ceil(step) + 1;
        if rows <= 2 * margin || cols <= 2 * margin {
            continue;
        }
        for gy in margin..rows - margin {
            if (gy + 1) * step + half >= h {
                continue;
            }
            for gx in margin..cols - margin {
                if (gx + 1) * step + half >= w {
                    continue;
                }
                let v = oct.det[l][gy * cols + gx];
                if v <= threshold {
                    continue;
                }
                let at = |layer: usize, x: usize, y: usize| oct.det[layer][y * cols + x];
                let mut is_max = true;
                'n: for ll in l - 1..=l + 1 {
                    for y in gy - 1..=gy + 1 {
                        for x in gx - 1..=gx + 1 {
                            if (ll, x, y) != (l, gx, gy) && at(ll, x, y) >= v {
                                is_max = false;
                                break 'n;
                            }
                        }
                    }
                }
                if !is_max {
                    continue;
                }
                if let Some(kp) = interpolate(oct, l, gx, gy) {
                    out.push(kp);
                }
            }
        }
    }
}

/// Quadratic fit in (x, y, layer) about a maximum; `None` when the offset exceeds a sample.
fn interpolate(oct: &Octave, l: usize, gx: usize, gy: usize) -> Option<SurfKeypoint> {
    let cols = oct.cols;
    let r = |dl: isize, dx: isize, dy: isize| -> f64 {
        let (ll, x, y) = (
            (l as isize + dl) as usize,
            (gx as isize + dx) as usize,
            (gy as isize + dy) as usize,
        );
        f64::from(oct.det[ll][y * cols + x])
    };
    let v = r(0, 0, 0);
    let g = nalgebra::Vector3::new(
        (r(0, 1, 0) - r(0, -1, 0)) / 2.0,
        (r(0, 0, 1) - r(0, 0, -1)) / 2.0,
        (r(1, 0, 0) - r(-1, 0, 0)) / 2.0,
    );
    let dxx = r(0, 1, 0) + r(0, -1, 0) - 2.0 * v;
    let dyy = r(0, 0, 1) + r(0, 0, -1) - 2.0 * v;
    let dss = r(1, 0, 0) + r(-1, 0, 0) - 2.0 * v;
    let dxy = (r(0, 1, 1) - r(0, -1, 1) - r(0, 1, -1) + r(0, -1, -1)) / 4.0;
    let dxs = (r(1, 1, 0) - r(1, -1, 0) - r(-1, 1, 0) + r(-1, -1, 0)) / 4.0;
    let dys = (r(1, 0, 1) - r(1, 0, -1) - r(-1, 0, 1) + r(-1, 0, -1)) / 4.0;
    let hm = nalgebra::Matrix3::new(dxx, dxy, dxs, dxy, dyy, dys, dxs, dys, dss);
    let offset = -(hm.try_inverse()? * g);
    if offset.iter().any(|o| !o.is_finite() || o.abs() > 1.0) {
        return None;
    }
    let step = oct.step as f64;
    let size_step = (oct.sizes[l + 1] - oct.sizes[l]) as f64;
    Some(SurfKeypoint {
        x: ((gx as f64 + offset.x) * step) as f32,
        y: ((gy as f64 + offset.y) * step) as f32,
        size: (oct.sizes[l] as f64 + offset.z * size_step) as f32,
        response: v as f32,
        laplacian: oct.sign[l][gy * cols + gx],
    })
}

/// Upright 64-d descriptors of `keypoints` (see the module docs).
#[must_use]
pub fn describe_upright(ii: &IntegralImage, keypoints: &[SurfKeypoint]) -> Vec<SurfDescriptor> {
    let weights = gaussian_weights();
    keypoints
        .iter()
        .map(|kp| describe_one(ii, kp, &weights))
        .collect()
}

/// The descriptor's Gaussian weights over the 20 x 20 sample grid. Offsets are (i - 9.5) sigma
/// and the Gaussian's deviation is 3.3 sigma, so sigma cancels and one table serves every
/// keypoint (it was an `exp` per sample).
fn gaussian_weights() -> [[f64; 20]; 20] {
    let inv_two_var = 1.0 / (2.0 * 3.3 * 3.3);
    std::array::from_fn(|j| {
        std::array::from_fn(|i| {
            let (a, b) = (i as f64 - 9.5, j as f64 - 9.5);
            (-(a * a + b * b) * inv_two_var).exp()
        })
    })
}

/// Nearest integer, halves up: `f64::round` is a library call on baseline x86-64 (no SSE4.1),
/// and this runs 800 times per keypoint.
#[inline]
fn round_to_i64(v: f64) -> i64 {
    let t = v + 0.5;
    let i = t as i64;
    if (i as f64) > t { i - 1 } else { i }
}

fn describe_one(ii: &IntegralImage, kp: &SurfKeypoint, weights: &[[f64; 20]; 20]) -> SurfDescriptor {
    let sigma = f64::from(kp.sigma());
    let half = round_to_i64(sigma).max(1);
    let mut desc = [0.0f64; 64];
    // When every Haar box lies inside the image (the usual case) the boxes are read from row
    // bands without clamping; `box_sum_clipped` gives the same sums there.
    let reach = round_to_i64(10.0 * sigma) + half + 1;
    let (kx, ky) = (round_to_i64(f64::from(kp.x)), round_to_i64(f64::from(kp.y)));
    let inside = kx - reach >= 0
        && ky - reach >= 0
        && kx + reach <= ii.width() as i64
        && ky + reach <= ii.height() as i64;
    // Sample columns depend on i alone, rows on j alone.
    let xs: [i64; 20] = std::array::from_fn(|i| round_to_i64(f64::from(kp.x) + (i as f64 - 9.5) * sigma));
    for (j, weight_row) in weights.iter().enumerate() {
        let y = round_to_i64(f64::from(kp.y) + (j as f64 - 9.5) * sigma);
        let mut add = |i: usize, dx: f64, dy: f64| {
            let (dx, dy) = (dx * weight_row[i], dy * weight_row[i]);
            let cell = 4 * ((j / 5) * 4 + i / 5);
            desc[cell] += dx;
            desc[cell + 1] += dx.abs();
            desc[cell + 2] += dy;
            desc[cell + 3] += dy.abs();
        };
        if inside {
            // Three row bands serve every box of this sample row (see `HessianBands`).
            let (y, hf) = (y as usize, half as usize);
            let (top, centre, bottom) = (ii.table_row(y - hf), ii.table_row(y), ii.table_row(y + hf));
            let band =
                |r0: &[u64], r1: &[u64], x0: usize, x1: usize| ((r1[x1] - r0[x1]) - (r1[x0] - r0[x0])) as f64;
            for (i, &x) in xs.iter().enumerate() {
                let x = x as usize;
                let dx = band(top, bottom, x, x + hf) - band(top, bottom, x - hf, x);
                let dy = band(centre, bottom, x - hf, x + hf) - band(top, centre, x - hf, x + hf);
                add(i, dx, dy);
            }
        } else {
            for (i, &x) in xs.iter().enumerate() {
                let b = |x0: i64, y0: i64, x1: i64, y1: i64| ii.box_sum_clipped(x0, y0, x1, y1) as f64;
                let dx = b(x, y - half, x + half, y + half) - b(x - half, y - half, x, y + half);
                let dy = b(x - half, y, x + half, y + half) - b(x - half, y - half, x + half, y);
                add(i, dx, dy);
            }
        }
    }
    let norm = desc.iter().map(|d| d * d).sum::<f64>().sqrt();
    let inv = if norm > 0.0 { 1.0 / norm } else { 0.0 };
    desc.map(|d| (d * inv) as f32)
}

/// A nearest-neighbour match: `query` index, `train` index and their descriptor distance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfMatch {
    pub query: usize,
    pub train: usize,
    pub distance: f32,
}

/// For each query descriptor, its nearest train descriptor (Euclidean, first on ties), kept when
/// the distance is at most `max_distance` (as a brute-force matcher followed by the paper's
/// `distance > 0.25` discard).
#[must_use]
pub fn match_nearest(
    query: &[SurfDescriptor],
    train: &[SurfDescriptor],
    max_distance: f32,
) -> Vec<SurfMatch> {
    let max_sq = max_distance * max_distance;
    let mut out = Vec::new();
    for (qi, q) in query.iter().enumerate() {
        let mut best = (f32::INFINITY, usize::MAX);
        for (ti, t) in train.iter().enumerate() {
            let mut d = 0.0f32;
            for k in 0..64 {
                let e = q[k] - t[k];
                d += e * e;
            }
            if d < best.0 {
                best = (d, ti);
            }
        }
        if best.1 != usize::MAX && best.0 <= max_sq {
            out.push(SurfMatch {
                query: qi,
                train: best.1,
                distance: best.0.sqrt(),
            });
        }
    }
    out
}

/// Keypoints and descriptors of one frame.
#[must_use]
pub fn detect_and_describe(image: &GrayImage, p: &SurfParams) -> (Vec<SurfKeypoint>, Vec<SurfDescriptor>) {
    let ii = IntegralImage::new(image);
    let kps = detect_fast_hessian(&ii, p);
    let desc = describe_upright(&ii, &kps);
    (kps, desc)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A dark disc of radius `r` on a bright background, anti-aliased by 4x4 supersampling.
    fn blob(w: usize, h: usize, cx: f64, cy: f64, r: f64) -> GrayImage {
        GrayImage::from_fn(w, h, |x, y| {
            let mut inside = 0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let (px, py) = (
                        x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5,
                        y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5,
                    );
                    if (px - cx).hypot(py - cy) < r {
                        inside += 1;
                    }
                }
            }
            (220 - inside * 10) as u8
        })
    }

    #[test]
    fn a_blob_is_found_at_its_centre_with_a_size_that_follows_its_radius() {
        let p = SurfParams {
            init_step: 1,
            ..SurfParams::default()
        };
        let mut sizes = Vec::new();
        for r in [4.0, 6.0, 8.0] {
            let img = blob(96, 96, 47.3, 45.8, r);
            let (kps, _) = detect_and_describe(&img, &p);
            let best = kps[0];
            assert!(
                (best.x - 47.3).abs() < 1.0 && (best.y - 45.8).abs() < 1.0,
                "r {r}: {best:?}"
            );
            assert_eq!(best.laplacian, 1, "a dark blob has a positive trace");
            sizes.push(best.size);
        }
        // The blob's characteristic scale is proportional to its radius (sigma = r / sqrt 2 for a
        // disc), so size ratios follow radius ratios within the interpolation's accuracy.
        assert!((sizes[1] / sizes[0] - 1.5).abs() < 0.2, "{sizes:?}");
        assert!((sizes[2] / sizes[0] - 2.0).abs() < 0.25, "{sizes:?}");
    }

    /// Smooth value noise: a hashed lattice every `cell` pixels, bilinearly interpolated.
    pub(crate) fn value_noise(w: usize, h: usize, cell: f64, seed: u64) -> GrayImage {
        let lattice = |i: i64, j: i64| -> f64 {
            let mut z = (i as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
                ^ (j as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
                ^ seed;
            z ^= z >> 29;
            z = z.wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z ^= z >> 32;
            (z % 1000) as f64 / 999.0
        };
        GrayImage::from_fn(w, h, |x, y| {
            let (fx, fy) = (x as f64 / cell, y as f64 / cell);
            let (i, j) = (fx.floor() as i64, fy.floor() as i64);
            let (tx, ty) = (fx - i as f64, fy - j as f64);
            let v = lattice(i, j) * (1.0 - tx) * (1.0 - ty)
                + lattice(i + 1, j) * tx * (1.0 - ty)
                + lattice(i, j + 1) * (1.0 - tx) * ty
                + lattice(i + 1, j + 1) * tx * ty;
            (30.0 + 200.0 * v) as u8
        })
    }

    #[test]
    fn descriptors_are_unit_length_and_match_a_shifted_copy() {
        let img = value_noise(128, 96, 5.0, 7);
        let shifted = GrayImage::from_fn(128, 96, |x, y| img.get(x.saturating_sub(3), y.saturating_sub(2)));
        let p = SurfParams::default();
        let (ka, da) = detect_and_describe(&img, &p);
        let (kb, db) = detect_and_describe(&shifted, &p);
        assert!(ka.len() > 5, "{}", ka.len());
        for d in &da {
            let n: f32 = d.iter().map(|v| v * v).sum();
            assert!((n - 1.0).abs() < 1e-4);
        }
        let matches = match_nearest(&db, &da, 0.25);
        assert!(
            matches.len() * 2 > kb.len().min(ka.len()),
            "{} of {}",
            matches.len(),
            kb.len()
        );
        let good = matches
            .iter()
            .filter(|m| {
                let (a, b) = (ka[m.train], kb[m.query]);
                ((b.x - a.x) - 3.0).abs() < 1.5 && ((b.y - a.y) - 2.0).abs() < 1.5
            })
            .count();
        assert!(good * 10 >= matches.len() * 9, "{good} of {}", matches.len());
    }

    /// The descriptor as first written: an `exp` per sample, `f64::round`, clipped boxes.
    fn reference_descriptor(ii: &IntegralImage, kp: &SurfKeypoint) -> SurfDescriptor {
        let sigma = f64::from(kp.sigma());
        let half = (sigma.round() as i64).max(1);
        let inv_two_var = 1.0 / (2.0 * (3.3 * sigma) * (3.3 * sigma));
        let mut desc = [0.0f64; 64];
        for j in 0..20 {
            let oy = (j as f64 - 9.5) * sigma;
            let y = (f64::from(kp.y) + oy).round() as i64;
            for i in 0..20 {
                let ox = (i as f64 - 9.5) * sigma;
                let x = (f64::from(kp.x) + ox).round() as i64;
                let weight = (-(ox * ox + oy * oy) * inv_two_var).exp();
                let b = |x0: i64, y0: i64, x1: i64, y1: i64| ii.box_sum_clipped(x0, y0, x1, y1) as f64;
                let dx = b(x, y - half, x + half, y + half) - b(x - half, y - half, x, y + half);
                let dy = b(x - half, y, x + half, y + half) - b(x - half, y - half, x + half, y);
                let cell = 4 * ((j / 5) * 4 + i / 5);
                desc[cell] += dx * weight;
                desc[cell + 1] += (dx * weight).abs();
                desc[cell + 2] += dy * weight;
                desc[cell + 3] += (dy * weight).abs();
            }
        }
        let norm = desc.iter().map(|d| d * d).sum::<f64>().sqrt();
        let inv = if norm > 0.0 { 1.0 / norm } else { 0.0 };
        desc.map(|d| (d * inv) as f32)
    }

    /// The table of weights, the fast rounding and the unclipped path agree with the plain
    /// version, inside the image and across its borders (the keypoints at x = 3 and y = 118).
    #[test]
    fn the_descriptor_matches_its_reference_version() {
        let image = value_noise(160, 120, 4.0, 5);
        let ii = IntegralImage::new(&image);
        let kps: Vec<SurfKeypoint> = [
            (80.3, 60.7, 15.0),
            (3.0, 50.2, 21.0),
            (120.6, 118.0, 27.0),
            (40.5, 30.5, 9.0),
        ]
        .iter()
        .map(|&(x, y, size)| SurfKeypoint {
            x,
            y,
            size,
            response: 1.0,
            laplacian: 1,
        })
        .collect();
        let fast = describe_upright(&ii, &kps);
        for (kp, d) in kps.iter().zip(&fast) {
            let r = reference_descriptor(&ii, kp);
            let err = d
                .iter()
                .zip(r.iter())
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(err < 1e-5, "{kp:?}: {err}");
        }
    }

    /// The banded responses are the plain box-sum responses, bit for bit, at every position
    /// and filter size the detector evaluates.
    #[test]
    fn banded_hessian_responses_equal_the_plain_ones() {
        let image = value_noise(120, 100, 3.0, 9);
        let ii = IntegralImage::new(&image);
        for size in [9, 15, 21, 27, 39, 51] {
            let half = (size - 1) / 2;
            for cy in half..100 - half {
                let bands = HessianBands::new(&ii, cy, size);
                for cx in half..120 - half {
                    assert_eq!(
                        bands.at(cx),
                        hessian_at(&ii, cx, cy, size),
                        "size {size} at ({cx}, {cy})"
                    );
                }
            }
        }
    }
}
