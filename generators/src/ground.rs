//! Ground-plane scenes (forest, city, water) seen from the downward camera, with exact truth.
//!
//! # Geometry
//! The ground is the world plane down = 0; the camera flies at down = -h (h the true altitude,
//! `altitude_m + altitude_error_m`). A pixel (x, y) has the world ray d = R_wc (X/Z, Y/Z, 1)
//! (scaled so its camera z is 1, see [`CameraPose::ray_world`]); it meets the ground at
//! parameter t = h / d_down, which is the depth along the optical axis, at the ground point
//! P = p + t d.
//!
//! # Rendering
//! Each pixel averages `samples` rays ([`sample_offsets`]); each ray reads the albedo from a
//! [`MipTextureCache`] through the pixel's ground footprint. The footprint of a pixel is the
//! larger of |dP/dx| and |dP/dy| at its centre ray, with dP/dx = (t/f)(c0 - d c0_down/d_down)
//! (c0, c1 the camera x and y axes in world coordinates). It picks the pixel's mip level L =
//! floor(log2(footprint / texel_0)) and a blend fraction ([`lod_of_ratio`]); every sample of
//! the pixel is one bilinear lookup in level L, and the average is blended with one bilinear
//! lookup of level L + 1 at the pixel centre (level L + 1 is at least twice as coarse as the
//! pixel, so its average over the pixel's samples is its value at the centre to first order).
//! So the supersampling only removes what the prefilter leaves (edges, the texture's own
//! residual aliasing) and 4 and 16 samples agree closely. Water adds its view-dependent
//! [`Glints`] per ray; they depend only on the ray direction, so their per-pixel sums are
//! computed once per camera attitude and reused while it does not change.
//!
//! The fast path works a row at a time. The ray is linear in the pixel (d(x, y) = d(0, y) +
//! x c0 / f), so the ground point of a ray, p + h (d_north, d_east) / d_down, is a ratio of
//! linear forms along the row (the plane-induced homography): the centre ray's slopes need
//! adds and one reciprocal, in `f32`, relative to a per-frame texel origin near the camera
//! (`TexelFrame`), which keeps the numbers small. A first, vectorisable pass computes every
//! pixel's centre slopes and level; then, a chunk of pixels at a time (so the results are
//! still in the L1 cache when read), a vectorised pass locates every sample from its pixel's
//! centre and the local Jacobian of the map with a second-order factor, no division per sample
//! (`LocateChunk`: tile, texel index and bilinear weights, equal to the exact intersection to
//! an `f32` rounding of the texel coordinates; dispatched with [`pulp`] to the CPU's widest
//! vectors) and a second pass does the lookups,
//! keeping the current tile at hand so a lookup costs one compare (with the default 4
//! samples, the four lookups of a pixel run side by side, four pixels a step, while they
//! share a tile).
//! [`GroundScene::render_reference`] is the same rule evaluated plainly, per sample in `f64`,
//! and the tests hold the two together.
//! Rows are rendered in parallel with rayon; every value is a pure function of the pixel and
//! tiles are pure functions of their key, so the bytes do not depend on the thread count.
//!
//! # Truth
//! Forward flow at pixel centres: the ground point P of pixel (x, y) at frame t is projected
//! with the pose of frame t+1; the flow is that projection minus (x, y). It is invalid where P
//! is behind the t+1 camera or projects outside [`Intrinsics::contains`]. Depth is t at frame t.
//! Scaled by d_down / h, the t+1 camera point of P is linear in x along a row, so the flow is a
//! ratio of linear forms (a plane-induced homography) evaluated per pixel from the row's start
//! and step, branch-free so it vectorises (flow in `f64`, depth in `f32`; dispatched with
//! [`pulp`]; on a level row of a camera that does not turn between the frames, as in the
//! paper's flight, the denominators are constant and the divisions are taken once a row);
//! [`ground_truth_reference`] is the plain per-pixel intersection and projection.
//! The ground has no obstacles and no per-pixel TTC (`ttc`, `obstacle_ids` are `None`).
//!
//! # Validity of the view
//! Every image corner ray, at every frame, must point at least [`MIN_DEPRESSION_DEG`] below
//! the horizon; otherwise the horizon (or ground so far away that a pixel covers hundreds of
//! metres) is in view, and [`build`] fails naming `tilt_deg` (the CLI's `--tilt`).

use std::sync::Arc;

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use datasets::{
    DepthMap, FlowField, GrayImage, ImageF32, Intrinsics, PairTruth, Scenario, SceneKind, SequenceInfo,
};

use crate::error::GenError;
use crate::noise::floor_i64;
use crate::pose::{BodyState, CameraMount, CameraPose, ConstantRateMotion, Motion, rotation_body_to_world};
use crate::raster::{
    BASE_TEXEL_M, GroundTexture, LEVELS, MipTextureCache, TILE, TILE_TEXELS, TileData, TileKey, TileMemo,
    lod_of_ratio, sample_offsets,
};
use crate::scene::{Scene, SceneSequence, gray_row};
use crate::texture::{City, Forest, Glints, Water};

/// Least angle below the horizon of any image corner ray, degrees. At 5 deg and 100 m the
/// corner sees ground 1.1 km away; closer to the horizon the ground is mostly one blur.
pub const MIN_DEPRESSION_DEG: f64 = 5.0;

/// A textured ground plane.
pub struct GroundScene {
    cache: MipTextureCache,
    glints: Option<Glints>,
    /// The glint sums of the last attitude rendered (see [`GroundScene::glint_sums`]).
    glint_cache: std::sync::Mutex<Option<GlintImage>>,
    /// The CPU's SIMD level, for the dispatched kernels.
    arch: pulp::Arch,
}

impl GroundScene {
    /// The ground of a scene kind, `None` for frontal kinds.
    #[must_use]
    pub fn for_kind(kind: SceneKind, seed: u64) -> Option<Self> {
        let (texture, glints): (Box<dyn GroundTexture>, Option<Glints>) = match kind {
            SceneKind::Forest => (Box::new(Forest::new(seed)), None),
            SceneKind::City => (Box::new(City::new(seed)), None),
            SceneKind::Water => (Box::new(Water::new(seed)), Some(Glints::new(seed))),
            _ => return None,
        };
        Some(Self::new(texture, glints))
    }

    /// A ground with any texture and optional glints.
    #[must_use]
    pub fn new(texture: Box<dyn GroundTexture>, glints: Option<Glints>) -> Self {
        Self {
            cache: MipTextureCache::new(texture),
            glints,
            glint_cache: std::sync::Mutex::new(None),
            arch: pulp::Arch::new(),
        }
    }

    /// The texture cache (for inspection in tests and benchmarks).
    #[must_use]
    pub fn cache(&self) -> &MipTextureCache {
        &self.cache
    }
}

/// Per-frame constants of the ray-ground geometry.
struct RayGeometry {
    /// Camera x, y, z axes in world coordinates (columns of R_wc).
    c0: Vector3<f64>,
    c1: Vector3<f64>,
    c2: Vector3<f64>,
    position: Vector3<f64>,
    height: f64,
    f: f64,
    cx: f64,
    cy: f64,
}

impl RayGeometry {
    fn new(cam: &Intrinsics, pose: &CameraPose) -> Self {
        let r: &Matrix3<f64> = &pose.rotation;
        Self {
            c0: r.column(0).into_owned(),
            c1: r.column(1).into_owned(),
            c2: r.column(2).into_owned(),
            position: pose.position,
            height: -pose.position.z,
            f: cam.fx,
            cx: cam.cx,
            cy: cam.cy,
        }
    }

    /// The world ray through (x, y), camera z = 1.
    #[inline]
    fn ray(&self, x: f64, y: f64) -> Vector3<f64> {
        self.c0 * ((x - self.cx) / self.f) + self.c1 * ((y - self.cy) / self.f) + self.c2
    }

    /// Ground footprint of one pixel along ray `d` with depth `t`, metres.
    #[inline]
    fn footprint(&self, d: &Vector3<f64>, t: f64) -> f64 {
        let k = t / self.f;
        let gx = self.c0 - d * (self.c0.z / d.z);
        let gy = self.c1 - d * (self.c1.z / d.z);
        k * gx.xy().norm().max(gy.xy().norm())
    }
}

impl RayGeometry {
    /// The world ray through (0, y) and the ray's change per pixel along x: the ray through
    /// (x, y) is `row_start + x * step` (it is linear in the pixel, so no per-pixel matrix).
    #[inline]
    fn row(&self, y: f64) -> (Vector3<f64>, Vector3<f64>) {
        let step = self.c0 / self.f;
        (self.ray(0.0, y), step)
    }

    /// The world-ray offsets of sub-pixel offsets (the ray through (x + o0, y + o1) is the
    /// ray through (x, y) plus the offset's ray).
    fn sample_rays(&self, offsets: &[[f64; 2]]) -> Vec<Vector3<f64>> {
        offsets
            .iter()
            .map(|o| self.c0 * (o[0] / self.f) + self.c1 * (o[1] / self.f))
            .collect()
    }
}

/// The per-pixel sum of the glints over a pixel's samples, for one camera attitude.
struct GlintImage {
    rotation: Matrix3<f64>,
    intrinsics: [f64; 4],
    size: (usize, usize),
    samples: usize,
    sums: std::sync::Arc<[f32]>,
}

impl GroundScene {
    /// The glint sums of every pixel for this attitude: the glints depend only on the ray
    /// direction, so a flight without rotation computes them once. The cached image is a
    /// pure function of its key, so reuse never changes the bytes.
    fn glint_sums(
        &self,
        glints: &Glints,
        cam: &Intrinsics,
        pose: &CameraPose,
        samples: usize,
    ) -> std::sync::Arc<[f32]> {
        let key_intrinsics = [cam.fx, cam.fy, cam.cx, cam.cy];
        let size = (cam.width, cam.height);
        {
            let cached = self
                .glint_cache
                .lock()
                .unwrap_or_else(std::sync::PoisonError::into_inner);
            if let Some(g) = cached.as_ref()
                && g.rotation == pose.rotation
                && g.intrinsics == key_intrinsics
                && g.size == size
                && g.samples == samples
            {
                return std::sync::Arc::clone(&g.sums);
            }
        }
        let geo = RayGeometry::new(cam, pose);
        let rays = geo.sample_rays(&sample_offsets(samples));
        let slope_fp = 1.0 / geo.f;
        let mut sums = vec![0.0f32; cam.width * cam.height];
        sums.par_chunks_mut(cam.width.max(1))
            .enumerate()
            .for_each(|(y, row)| {
                let (start, step) = geo.row(y as f64);
                glints.row_sums(&start, &step, &rays, slope_fp, row);
            });
        let sums: std::sync::Arc<[f32]> = sums.into();
        *self
            .glint_cache
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner) = Some(GlintImage {
            rotation: pose.rotation,
            intrinsics: key_intrinsics,
            size,
            samples,
            sums: std::sync::Arc::clone(&sums),
        });
        sums
    }
}

/// The frame's texel origin, shared by all levels. The ground point of a ray with slopes
/// (q_n, q_e) = (d_north / d_down, d_east / d_down) is p + h q; its level-0 texel coordinates
/// relative to the origin tile corner `(tile_north, tile_east) * TILE` are
/// `(a_north + scale q_n, a_east + scale q_e)`, and level L's are those times 2^-L (exactly:
/// the origin tile indices are multiples of 2^`max_level`, so level L's origin is
/// `tile >> L`). The origin lies far enough back that every coordinate in view is positive,
/// and the numbers stay small enough for `f32`.
#[derive(Clone, Copy, Debug)]
struct TexelFrame {
    tile_north: i64,
    tile_east: i64,
    a_north: f32,
    a_east: f32,
    scale: f32,
    /// The coarsest level any pixel of the frame uses (pixel levels are clamped below it).
    max_level: u32,
}

impl TexelFrame {
    fn new(geo: &RayGeometry, cam: &Intrinsics) -> Self {
        let corners = [
            (-0.5, -0.5),
            (cam.width as f64, -0.5),
            (-0.5, cam.height as f64),
            (cam.width as f64, cam.height as f64),
        ];
        // Slopes and footprints are largest at the image corners (the ground distance is a
        // ratio of linear forms in the pixel); one level of slack covers rounding.
        let (mut max_slope, mut max_ratio) = (0.0f64, 1.0f64);
        for &(x, y) in &corners {
            let d = geo.ray(x, y);
            if d.z > 1e-9 {
                max_slope = max_slope.max(d.x.abs().max(d.y.abs()) / d.z);
                max_ratio = max_ratio.max(geo.footprint(&d, geo.height / d.z) / BASE_TEXEL_M);
            }
        }
        let max_slope = max_slope.min(1e6);
        let (corner_level, _) = lod_of_ratio(max_ratio as f32);
        let max_level = (corner_level + 2).min(LEVELS as u32 - 1);
        let align = (1i64 << max_level) as f64;
        let tile = TILE as f64;
        let margin = geo.height * max_slope / BASE_TEXEL_M + tile * align;
        let origin = |p: f64| {
            let u = p / BASE_TEXEL_M;
            let t = floor_i64((u - margin) / (tile * align)) * (1i64 << max_level);
            (t, (u - (t as f64) * tile) as f32)
        };
        let (tile_north, a_north) = origin(geo.position.x);
        let (tile_east, a_east) = origin(geo.position.y);
        Self {
            tile_north,
            tile_east,
            a_north,
            a_east,
            scale: (geo.height / BASE_TEXEL_M) as f32,
            max_level,
        }
    }
}

/// The tile a run of lookups reads, kept across samples so a lookup costs one compare.
/// `code` packs the tile indices relative to the level's origin (`(north << 16) | east`;
/// coordinates are below 2^22, so indices below 2^16); `level` is the level it holds.
/// The tile before it is kept as the spare: pixels on a tile edge read two tiles in turn, and
/// swapping the two costs less than fetching from the memo (a reference-count update each).
struct TileSlot {
    level: u32,
    code: u32,
    tile: Arc<TileData>,
    spare: (u32, u32, Arc<TileData>),
}

impl Default for TileSlot {
    fn default() -> Self {
        let empty = Arc::new([0.0; TILE_TEXELS]);
        Self {
            level: 0,
            // No lookup packs to this code, so the first one fetches.
            code: u32::MAX,
            tile: Arc::clone(&empty),
            spare: (0, u32::MAX, empty),
        }
    }
}

impl TileSlot {
    /// Makes the slot hold the tile of `code` in `level`: the spare when it is that tile,
    /// else fetched (and the tile held until now becomes the spare).
    #[inline(never)]
    fn refill(
        &mut self,
        cache: &MipTextureCache,
        memo: &mut TileMemo,
        frame: &TexelFrame,
        level: u32,
        code: u32,
    ) {
        std::mem::swap(&mut self.level, &mut self.spare.0);
        std::mem::swap(&mut self.code, &mut self.spare.1);
        std::mem::swap(&mut self.tile, &mut self.spare.2);
        if self.code != code || self.level != level {
            let key = TileKey {
                level: level as u8,
                tile_north: (frame.tile_north >> level) + i64::from(code >> 16),
                tile_east: (frame.tile_east >> level) + i64::from(code & 0xFFFF),
            };
            self.tile = cache.tile_handle(key, memo);
            self.code = code;
            self.level = level;
        }
    }
}

/// A located sample: its tile code, the index of its texel in the tile, and the bilinear
/// weights.
#[derive(Clone, Copy, Debug, Default)]
struct Texel {
    code: u32,
    at: u32,
    wu: f32,
    wv: f32,
}

/// One sample of each pixel of a chunk of a row, located: one array per field (so the
/// locating pass vectorises), of a fixed length (so indexing them below `CHUNK` needs no
/// bounds check).
#[derive(Clone)]
struct ChunkTexels {
    code: [u32; CHUNK],
    at: [u32; CHUNK],
    wu: [f32; CHUNK],
    wv: [f32; CHUNK],
}

impl Default for ChunkTexels {
    fn default() -> Self {
        Self {
            code: [0; CHUNK],
            at: [0; CHUNK],
            wu: [0.0; CHUNK],
            wv: [0.0; CHUNK],
        }
    }
}

/// Per-thread buffers of the row renderer.
#[derive(Default)]
struct RowScratch {
    memo: TileMemo,
    fine: TileSlot,
    coarse: TileSlot,
    /// Per sample, the located texels of a chunk of the row's pixels.
    texels: Vec<ChunkTexels>,
    /// The centre texels of a chunk ([`locate_chunk`]'s scratch).
    centre_texels: Box<CentreTexels>,
    /// The pixel centres' slopes q_n and q_e, and 1 / d_down of their rays.
    centre_n: Vec<f32>,
    centre_e: Vec<f32>,
    centre_inv: Vec<f32>,
    level: Vec<u32>,
    frac: Vec<f32>,
    /// Whether every ray of the pixel points down.
    ground: Vec<bool>,
    /// 0, 1, 2, ... as floats (a float counter would be a loop-carried dependency that keeps
    /// the passes from vectorising).
    xs: Vec<f32>,
}

/// 2^23: adding it to a float in [0, 2^22) leaves the integer part, rounded, in the mantissa.
const MANTISSA_SHIFTER: f32 = 8_388_608.0;

/// The texel index and bilinear weight of a texel coordinate `u` in [0, 2^22): i = floor(u)
/// (or u - 1 at an exact integer, where the weight is then 1: the same bilinear value) and
/// u - i, with float adds and a mask instead of a saturating float-to-int conversion.
/// Coordinates in view are in range (see [`TexelFrame`]); others give garbage, not a panic.
#[inline(always)]
fn split_texel(u: f32) -> (u32, f32) {
    let t = (u - 0.5) + MANTISSA_SHIFTER;
    let i = t.to_bits() & 0x007F_FFFF;
    (i, u - (t - MANTISSA_SHIFTER))
}

const SHIFT: u32 = TILE.trailing_zeros();
const MASK: u32 = TILE as u32 - 1;
const STRIDE: usize = TILE + 1;

/// Locates level-L texel coordinates (u, v) relative to the frame origin of that level.
#[inline(always)]
fn locate(u: f32, v: f32) -> Texel {
    let ((i, wu), (j, wv)) = (split_texel(u), split_texel(v));
    Texel {
        code: (i >> SHIFT) << 16 | (j >> SHIFT),
        // (i mod TILE) * (TILE + 1) + j mod TILE, as shifts (no vector multiply on SSE2).
        at: ((i & MASK) << SHIFT) + (i & MASK) + (j & MASK),
        wu,
        wv,
    }
}

/// 2^-level as a float, from its bits.
#[inline(always)]
fn pow2_neg(level: u32) -> f32 {
    f32::from_bits(0x3F80_0000 - (level << 23))
}

/// Bilinear lookup of a located texel of `level`, through `slot` (refilled from the cache
/// when the lookup leaves its tile).
#[inline(always)]
fn bilinear(
    cache: &MipTextureCache,
    memo: &mut TileMemo,
    slot: &mut TileSlot,
    frame: &TexelFrame,
    level: u32,
    t: Texel,
) -> f32 {
    if slot.code != t.code || slot.level != level {
        slot.refill(cache, memo, frame, level, t.code);
    }
    quad_lerp(&slot.tile, t.at, t.wu, t.wv)
}

/// The largest texel index of a bilinear quad's first corner (TILE - 1 in both axes).
const MAX_AT: usize = (TILE - 1) * STRIDE + TILE - 1;

/// Bilinear interpolation in `tile` at texel index `at` with weights (wu, wv). The index is
/// clamped (a no-op for located texels), which lets the compiler drop the bounds checks.
#[inline(always)]
fn quad_lerp(tile: &TileData, at: u32, wu: f32, wv: f32) -> f32 {
    let at = (at as usize).min(MAX_AT);
    let (a, b) = (tile[at], tile[at + 1]);
    let (c, d) = (tile[at + STRIDE], tile[at + STRIDE + 1]);
    let top = a + (b - a) * wv;
    let bottom = c + (d - c) * wv;
    top + (bottom - top) * wu
}

/// The level of detail of a row's pixels from their centre rays `ray + xs[x] * step`: the
/// slopes (q_n, q_e) = (d_north, d_east) / d_down, and the footprint as a ratio to level 0's
/// texel (RayGeometry::footprint): |dP/dx| = (h / (f d_down)) |c0_h - q c0_down| (horizontal
/// parts), likewise for y, the larger of the two, through [`lod_of_ratio`], clamped below
/// `top_level` so the blend level exists. Returns whether any pixel blends in the next level.
/// Dispatched with [`pulp`]; the arithmetic is the same on every path.
struct CentreRow<'a> {
    xs: &'a [f32],
    ray: [f32; 3],
    step: [f32; 3],
    /// The camera x and y axes in world coordinates (north, east, down each).
    axes: [f32; 6],
    /// h / (f * texel_0).
    ratio_scale: f32,
    top_level: u32,
    slopes_n: &'a mut [f32],
    slopes_e: &'a mut [f32],
    /// 1 / d_down of each centre ray.
    inv_down: &'a mut [f32],
    level: &'a mut [u32],
    frac: &'a mut [f32],
}

impl pulp::WithSimd for CentreRow<'_> {
    type Output = bool;

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) -> bool {
        centre_row(self)
    }
}

#[inline(always)]
fn centre_row(r: CentreRow<'_>) -> bool {
    let w = r.xs.len();
    let (xs, qn, qe, id) = (
        r.xs,
        &mut r.slopes_n[..w],
        &mut r.slopes_e[..w],
        &mut r.inv_down[..w],
    );
    let (lv, fr) = (&mut r.level[..w], &mut r.frac[..w]);
    let ([dx0, dy0, dz0], [sx, sy, sz]) = (r.ray, r.step);
    let (k, top_level) = (r.ratio_scale, r.top_level);
    // Slopes first, and whether any pixel might reach a texel: (k / d_down)^2 g2 is the
    // squared ratio, so below 0.999 the ratio is surely below 1 (a few roundings apart).
    #[inline(always)]
    fn slopes(
        (xs, qn, qe, id): (&[f32], &mut [f32], &mut [f32], &mut [f32]),
        [dx0, dy0, sx, sy, k]: [f32; 5],
        axes: [f32; 6],
        inv_down: impl Fn(f32) -> f32,
    ) -> u32 {
        let mut reaches_texel = 0u32;
        for x in 0..xs.len().min(qn.len()).min(qe.len()).min(id.len()) {
            let xf = xs[x];
            let inv = inv_down(xf);
            let (n_, e_) = ((dx0 + xf * sx) * inv, (dy0 + xf * sy) * inv);
            qn[x] = n_;
            qe[x] = e_;
            id[x] = inv;
            let s = k * inv;
            // Negated so that a NaN (no ground) takes the per-pixel rule.
            reaches_texel |= u32::from(!(s * s * footprint_g2(n_, e_, axes) < 0.999));
        }
        reaches_texel
    }
    let planes = (xs, &mut *qn, &mut *qe, &mut *id);
    let row = [dx0, dy0, sx, sy, k];
    // A level row (sz exactly 0, as in the paper's flight): dz0 + x sz is dz0 for every
    // pixel, so its reciprocal is taken once (dz0 != 0: a -0.0 would become +0.0).
    let reaches_texel = if sz == 0.0 && dz0 != 0.0 {
        let inv = 1.0 / dz0;
        slopes(planes, row, r.axes, |_| inv)
    } else {
        slopes(planes, row, r.axes, |xf| 1.0 / (dz0 + xf * sz))
    };
    if reaches_texel == 0 {
        // Every pixel is magnified (all of them at 1280x720 and 100 m): the per-pixel rule
        // below gives level 0 and no blend (`lod_of_ratio` clamps ratios below 1), without
        // its square root.
        lv.fill(0);
        fr.fill(0.0);
        return false;
    }
    let mut blend = 0u32;
    for x in 0..w {
        let g2 = footprint_g2(qn[x], qe[x], r.axes);
        let (l, f) = lod_of_ratio(k * id[x] * g2.sqrt());
        lv[x] = l.min(top_level);
        let f = if l > top_level { 1.0 } else { f };
        fr[x] = f;
        blend |= u32::from(f > MIN_BLEND);
    }
    blend != 0
}

/// The larger squared horizontal length of dP/dx and dP/dy over (h / (f d_down))^2 (see
/// [`CentreRow`]) at slopes (q_n, q_e), camera axes `[c0n, c0e, c0d, c1n, c1e, c1d]`.
#[inline(always)]
fn footprint_g2(qn: f32, qe: f32, [c0n, c0e, c0d, c1n, c1e, c1d]: [f32; 6]) -> f32 {
    let (gxn, gxe) = (c0n - qn * c0d, c0e - qe * c0d);
    let (gyn, gye) = (c1n - qn * c1d, c1e - qe * c1d);
    (gxn * gxn + gxe * gxe).max(gyn * gyn + gye * gye)
}

/// Pixels a row is processed in at a time (see [`GroundScene::render_row`]).
const CHUNK: usize = 256;

/// Locates every sample of a chunk of a row's pixels from the pixel's centre ray and the
/// local Jacobian of the ray-ground map, with no division per sample: the slopes q =
/// (d_north, d_east) / d_down of the ray through pixel offset o = (ox, oy) are exactly
/// q_c + J o / (1 + e), with J_x = (s_h - q_c s_down) / d_down (s = c0 / f, the ray's change
/// per pixel along x; J_y likewise with t = c1 / f) and e = (ox s_down + oy t_down) / d_down
/// (q_c and 1 / d_down from [`CentreRow`]). 1 / (1 + e) is taken as 1 - e: |e| is below 2e-3
/// even at 160x90 with 35 deg tilt, so the neglected e^2 |J o| is far below an `f32` rounding
/// of the texel coordinates (e is 0 without tilt, where the ground point is affine in the
/// pixel). [`GroundScene::render_reference`] intersects every sample ray exactly, and the
/// tests hold the two together. Sample s's
/// texel coordinates in the pixel's level, tile, texel and weights ([`locate`]) go to entry x
/// of `texels[s]`. Dispatched with [`pulp`] so it is compiled, and vectorised, for the widest
/// vectors the CPU has; the arithmetic is the same on every path.
struct LocateChunk<'a> {
    slopes_n: &'a [f32],
    slopes_e: &'a [f32],
    inv_down: &'a [f32],
    level: &'a [u32],
    /// The sub-pixel offsets (ox, oy) of the samples.
    offsets: &'a [[f32; 2]],
    /// c0 / f and c1 / f (north, east, down each).
    step_x: [f32; 3],
    step_y: [f32; 3],
    /// The frame's (a_north, a_east, scale) ([`TexelFrame`]).
    frame: [f32; 3],
    centre: &'a mut CentreTexels,
    texels: &'a mut [ChunkTexels],
}

impl pulp::WithSimd for LocateChunk<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        locate_chunk(self);
    }
}

/// Per pixel of a chunk: texel coordinates of the centre in the pixel's level, and their
/// derivatives per pixel offset along x and y (scratch of [`locate_chunk`]).
#[derive(Clone)]
struct CentreTexels {
    u: [f32; CHUNK],
    v: [f32; CHUNK],
    du_x: [f32; CHUNK],
    dv_x: [f32; CHUNK],
    du_y: [f32; CHUNK],
    dv_y: [f32; CHUNK],
}

impl Default for CentreTexels {
    fn default() -> Self {
        Self {
            u: [0.0; CHUNK],
            v: [0.0; CHUNK],
            du_x: [0.0; CHUNK],
            dv_x: [0.0; CHUNK],
            du_y: [0.0; CHUNK],
            dv_y: [0.0; CHUNK],
        }
    }
}

/// A pixel's centre in texel coordinates of its level and their derivatives per pixel offset
/// (see [`LocateChunk`]).
#[derive(Clone, Copy)]
struct CentreTexel {
    u: f32,
    v: f32,
    du_x: f32,
    dv_x: f32,
    du_y: f32,
    dv_y: f32,
}

impl CentreTexel {
    /// From the centre slopes (q_n, q_e), 1 / d_down and level, with the row's ray steps and
    /// the frame's (a_north, a_east, scale).
    #[inline(always)]
    fn new(
        q: [f32; 2],
        inv_down: f32,
        level: u32,
        step_x: [f32; 3],
        step_y: [f32; 3],
        frame: [f32; 3],
    ) -> Self {
        let ([qn, qe], [sxn, sxe, sxd], [syn, sye, syd], [an, ae, scale]) = (q, step_x, step_y, frame);
        let p = pow2_neg(level);
        let j = (scale * p) * inv_down;
        Self {
            u: (an + scale * qn) * p,
            v: (ae + scale * qe) * p,
            du_x: (sxn - qn * sxd) * j,
            dv_x: (sxe - qe * sxd) * j,
            du_y: (syn - qn * syd) * j,
            dv_y: (sye - qe * syd) * j,
        }
    }

    /// The sample at pixel offset (ox, oy), `e_scale` = ox s_down + oy t_down.
    #[inline(always)]
    fn sample(&self, inv_down: f32, [ox, oy]: [f32; 2], e_scale: f32) -> Texel {
        let r = 1.0 - e_scale * inv_down;
        let u = self.u + (ox * self.du_x + oy * self.du_y) * r;
        let v = self.v + (ox * self.dv_x + oy * self.dv_y) * r;
        locate(u, v)
    }
}

#[inline(always)]
// One index into a dozen fixed-size arrays: zipping them all would not read better.
#[allow(clippy::needless_range_loop)]
fn locate_chunk(k: LocateChunk<'_>) {
    let w = k
        .slopes_n
        .len()
        .min(k.slopes_e.len())
        .min(k.inv_down.len())
        .min(k.level.len())
        .min(CHUNK);
    let (qn, qe, id, lv) = (
        &k.slopes_n[..w],
        &k.slopes_e[..w],
        &k.inv_down[..w],
        &k.level[..w],
    );
    let (step_x, step_y, frame) = (k.step_x, k.step_y, k.frame);
    // e = (ox s_down + oy t_down) / d_down: a constant of the sample over 1 / d_down.
    let e_scale = |[ox, oy]: [f32; 2]| ox * step_x[2] + oy * step_y[2];
    // Two passes: the centres, then sample by sample (all four samples of a pixel at once
    // need more vector registers than there are, and ran 5% slower).
    let centres = k.centre;
    for x in 0..w {
        let c = CentreTexel::new([qn[x], qe[x]], id[x], lv[x], step_x, step_y, frame);
        centres.u[x] = c.u;
        centres.v[x] = c.v;
        centres.du_x[x] = c.du_x;
        centres.dv_x[x] = c.dv_x;
        centres.du_y[x] = c.du_y;
        centres.dv_y[x] = c.dv_y;
    }
    for (t, &o) in k.texels.iter_mut().zip(k.offsets) {
        let e = e_scale(o);
        for x in 0..w {
            let c = CentreTexel {
                u: centres.u[x],
                v: centres.v[x],
                du_x: centres.du_x[x],
                dv_x: centres.dv_x[x],
                du_y: centres.du_y[x],
                dv_y: centres.dv_y[x],
            };
            let located = c.sample(id[x], o, e);
            t.code[x] = located.code;
            t.at[x] = located.at;
            t.wu[x] = located.wu;
            t.wv[x] = located.wv;
        }
    }
}

/// The lookups of a chunk of a row with the default 4 samples a pixel, summed per pixel as
/// `((v0 + v1) + v2) + v3` times `scale` into `acc`. Runs of pixels whose four samples all lie in the
/// slot's tile and level (nearly all of them) are interpolated with the tile, its code and
/// level at hand; a pixel on a tile edge whose samples lie in the slot's tile and its spare
/// reads each from whichever holds it; any other goes through [`bilinear`], which refills
/// the slot. Dispatched with [`pulp`] (the pairs of samples the compiler interpolates side by side
/// take fewer instructions in AVX encoding); the arithmetic is the same on every path.
/// (Interpolating blocks of 8 pixels lane-wise in AVX2 took 40% fewer instructions but more
/// time: the texel reads are scalar either way, and the vector version spends them on
/// shuffles.)
struct LookupQuads<'a> {
    cache: &'a MipTextureCache,
    memo: &'a mut TileMemo,
    slot: &'a mut TileSlot,
    frame: &'a TexelFrame,
    texels: &'a [ChunkTexels],
    level: &'a [u32],
    /// Factor of the sums (1 / 4, or 1 when a later pass scales them).
    scale: f32,
    acc: &'a mut [f32],
}

impl pulp::WithSimd for LookupQuads<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        lookup_quads(self);
    }
}

#[inline(always)]
fn lookup_quads(k: LookupQuads<'_>) {
    let [t0, t1, t2, t3] = k.texels else {
        return;
    };
    let quad = [t0, t1, t2, t3];
    let w = k.acc.len().min(k.level.len()).min(CHUNK);
    let (lv, acc) = (&k.level[..w], &mut k.acc[..w]);
    let fine = k.slot;
    let n = acc.len();
    let mut x = 0;
    while x < n {
        let in_slot = {
            let (code, level) = (fine.code, fine.level);
            let tile: &TileData = &fine.tile;
            let in_tile = |x: usize| {
                let c: [u32; 4] = std::array::from_fn(|s| quad[s].code[x]);
                ((c[0] ^ code) | (c[1] ^ code) | (c[2] ^ code) | (c[3] ^ code)) == 0 && lv[x] == level
            };
            let pixel = |x: usize| {
                let v: [f32; 4] =
                    std::array::from_fn(|s| quad_lerp(tile, quad[s].at[x], quad[s].wu[x], quad[s].wv[x]));
                (((v[0] + v[1]) + v[2]) + v[3]) * k.scale
            };
            // Four pixels a step, then two: their dependency chains (index, texel loads,
            // lerps, sum) are independent, so the CPU overlaps them; one pixel a step waited
            // on each (9% slower at 1280x720).
            while x + 3 < n && in_tile(x) && in_tile(x + 1) && in_tile(x + 2) && in_tile(x + 3) {
                let (a, b, c, d) = (pixel(x), pixel(x + 1), pixel(x + 2), pixel(x + 3));
                acc[x] = a;
                acc[x + 1] = b;
                acc[x + 2] = c;
                acc[x + 3] = d;
                x += 4;
            }
            while x + 1 < n && in_tile(x) && in_tile(x + 1) {
                let (a, b) = (pixel(x), pixel(x + 1));
                acc[x] = a;
                acc[x + 1] = b;
                x += 2;
            }
            let ok = x < n && in_tile(x);
            if ok {
                acc[x] = pixel(x);
                x += 1;
            }
            ok
        };
        if in_slot || x >= n {
            continue;
        }
        // Pixels on a tile edge, whose samples lie in the slot's tile and its spare (both
        // held after the first of them): each sample reads whichever holds it. Along a row
        // that straddles a horizontal tile edge this is every pixel.
        let paired_from = x;
        {
            let (code, level, tile): (u32, u32, &TileData) = (fine.code, fine.level, &fine.tile);
            let (spare_level, spare_code, spare_tile) = (fine.spare.0, fine.spare.1, &*fine.spare.2);
            // Per sample whether it is in the slot's tile, when all are in one of the two.
            let split = |x: usize| {
                let (in_level, in_spare_level) = (lv[x] == level, lv[x] == spare_level);
                let c: [u32; 4] = std::array::from_fn(|s| quad[s].code[x]);
                let in_slot: [bool; 4] = std::array::from_fn(|s| c[s] == code && in_level);
                let held = (0..4).all(|s| in_slot[s] || (c[s] == spare_code && in_spare_level));
                // All four in the slot's tile go back to the four-pixel loop above.
                (held && !in_slot.iter().all(|&b| b)).then_some(in_slot)
            };
            while x < n
                && let Some(in_slot) = split(x)
            {
                let v: [f32; 4] = std::array::from_fn(|s| {
                    let t = if in_slot[s] { tile } else { spare_tile };
                    quad_lerp(t, quad[s].at[x], quad[s].wu[x], quad[s].wv[x])
                });
                acc[x] = (((v[0] + v[1]) + v[2]) + v[3]) * k.scale;
                x += 1;
            }
        }
        if x == paired_from {
            let v: [f32; 4] = std::array::from_fn(|s| {
                let t = Texel {
                    code: quad[s].code[x],
                    at: quad[s].at[x],
                    wu: quad[s].wu[x],
                    wv: quad[s].wv[x],
                };
                bilinear(k.cache, k.memo, fine, k.frame, lv[x], t)
            });
            acc[x] = (((v[0] + v[1]) + v[2]) + v[3]) * k.scale;
            x += 1;
        }
    }
}

/// Below this blend fraction the coarser level is skipped (its weight is negligible).
const MIN_BLEND: f32 = 1e-4;

impl GroundScene {
    /// One image row (see the module docs, "Rendering"). Vectorisable passes first: the
    /// level of detail of every pixel from its centre ray's footprint, then for every sample
    /// the ray's slopes, its texel coordinates in the pixel's level and their tile, texel and
    /// weights. Then one bilinear lookup per sample, and one at the centre in the next level,
    /// blended by the level's fraction.
    #[allow(clippy::too_many_arguments)]
    fn render_row(
        &self,
        geo: &RayGeometry,
        frame: &TexelFrame,
        offsets: &[[f64; 2]],
        y: usize,
        glint_row: Option<&[f32]>,
        scratch: &mut RowScratch,
        row: &mut [f32],
    ) {
        let w = row.len();
        let n = offsets.len();
        let RowScratch {
            memo,
            fine,
            coarse,
            texels,
            centre_texels,
            centre_n,
            centre_e,
            centre_inv,
            level,
            frac,
            ground,
            xs,
        } = scratch;
        if xs.len() != w {
            *xs = (0..w).map(|x| x as f32).collect();
        }
        let xs = &xs[..w];
        centre_n.resize(w, 0.0);
        centre_e.resize(w, 0.0);
        centre_inv.resize(w, 0.0);
        level.resize(w, 0);
        frac.resize(w, 0.0);
        ground.clear();
        ground.resize(w, true);
        let step = geo.c0 / geo.f;
        let (sx, sy, sz) = (step.x as f32, step.y as f32, step.z as f32);
        // The ray's down component is linear along the row, so a ray family points down over
        // the whole row when it does at both ends (always, in a validated scene); otherwise the
        // pixels whose ray does not are marked.
        let mut sky = false;
        let mut mark_sky = |d0: &Vector3<f64>| {
            let last = d0.z + step.z * (w as f64 - 1.0);
            // Negated so that a NaN ray (a degenerate pose) counts as sky, never as ground.
            if !(d0.z > 1e-6 && last > 1e-6) {
                sky = true;
                for (x, ok) in ground.iter_mut().enumerate() {
                    *ok &= d0.z + step.z * x as f64 > 1e-6;
                }
            }
        };
        let centre_ray = geo.ray(0.0, y as f64);
        mark_sky(&centre_ray);
        let sample_rays: Vec<Vector3<f64>> = offsets.iter().map(|o| geo.ray(o[0], y as f64 + o[1])).collect();
        for d in &sample_rays {
            mark_sky(d);
        }
        // Centre rays d(x) = d0 + x step: slopes and level of detail ([`CentreRow`]).
        let (c0, c1) = (geo.c0, geo.c1);
        let (c0n, c0e, c0d) = (c0.x as f32, c0.y as f32, c0.z as f32);
        let (c1n, c1e, c1d) = (c1.x as f32, c1.y as f32, c1.z as f32);
        let k = (geo.height / (geo.f * BASE_TEXEL_M)) as f32;
        let top_level = frame.max_level - 1;
        let blend = self.arch.dispatch(CentreRow {
            xs,
            ray: [centre_ray.x as f32, centre_ray.y as f32, centre_ray.z as f32],
            step: [sx, sy, sz],
            axes: [c0n, c0e, c0d, c1n, c1e, c1d],
            ratio_scale: k,
            top_level,
            slopes_n: centre_n,
            slopes_e: centre_e,
            inv_down: centre_inv,
            level,
            frac,
        });
        // Most rows (all of them at 1280x720 and 100 m, where every pixel reads level 0
        // magnified) have no sky, no blend and no glints: then, the lookups scaling their sums
        // by 1 / n themselves, no pass over the row remains.
        let inv_n = 1.0 / n as f32;
        let plain = glint_row.is_none() && !sky && !blend;
        let (an, ae, scale) = (frame.a_north, frame.a_east, frame.scale);
        let offsets_f32: Vec<[f32; 2]> = offsets.iter().map(|o| [o[0] as f32, o[1] as f32]).collect();
        let step_y = geo.c1 / geo.f;
        texels.resize_with(n, ChunkTexels::default);
        // Chunks of the row, so the located samples of a chunk are still in the L1 cache
        // when the lookups read them.
        for start in (0..w).step_by(CHUNK) {
            let end = (start + CHUNK).min(w);
            self.arch.dispatch(LocateChunk {
                slopes_n: &centre_n[start..end],
                slopes_e: &centre_e[start..end],
                inv_down: &centre_inv[start..end],
                level: &level[start..end],
                offsets: &offsets_f32,
                step_x: [sx, sy, sz],
                step_y: [step_y.x as f32, step_y.y as f32, step_y.z as f32],
                frame: [an, ae, scale],
                centre: centre_texels,
                texels,
            });
            let (lv, acc) = (&level[start..end], &mut row[start..end]);
            let cw = acc.len();
            if n == 4 {
                self.arch.dispatch(LookupQuads {
                    cache: &self.cache,
                    memo,
                    slot: fine,
                    frame,
                    texels,
                    level: lv,
                    scale: inv_n,
                    acc,
                });
            } else {
                // Other sample counts, sample-major: consecutive lookups of one sample stay in
                // one tile for long runs, and zipped slices need no bounds checks.
                acc.fill(0.0);
                for t in texels.iter() {
                    let lookups = t.code[..cw]
                        .iter()
                        .zip(&t.at[..cw])
                        .zip(&t.wu[..cw])
                        .zip(&t.wv[..cw]);
                    for ((a, &l), (((&code, &at), &wu), &wv)) in acc.iter_mut().zip(lv.iter()).zip(lookups) {
                        let t = Texel { code, at, wu, wv };
                        *a += bilinear(&self.cache, memo, fine, frame, l, t);
                    }
                }
            }
        }
        if n != 4 {
            for v in row.iter_mut() {
                *v *= inv_n;
            }
        }
        if plain {
            return;
        }
        // The rest in passes over the row, in the order of the per-pixel rule (the mean of the
        // samples, the blend with the next level, the glints, sky last since it overrides
        // all): the glint pass, which every water row has, then vectorises.
        if blend {
            for x in 0..w {
                let f = frac[x];
                if ground[x] && f > MIN_BLEND {
                    let l = level[x];
                    let p = pow2_neg(l + 1);
                    let t = locate((an + scale * centre_n[x]) * p, (ae + scale * centre_e[x]) * p);
                    let c = bilinear(&self.cache, memo, coarse, frame, l + 1, t);
                    row[x] += (c - row[x]) * f;
                }
            }
        }
        if let Some(g) = glint_row {
            for (v, &g) in row.iter_mut().zip(g) {
                *v += g * inv_n;
            }
        }
        if sky {
            // Sky cannot be in view of a validated scene; keep a neutral value.
            for (v, &on_ground) in row.iter_mut().zip(ground.iter()) {
                if !on_ground {
                    *v = 128.0;
                }
            }
        }
    }

    /// The plain reference of [`Scene::render`]: the same sampling rule (per-pixel level of
    /// detail from the centre ray's footprint, [`lod_of_ratio`]; one bilinear lookup per sample
    /// in that level; the next level at the centre, blended), evaluated per sample in `f64` by
    /// intersecting each ray with the ground. Slow; for tests of the fast path.
    pub fn render_reference(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: &mut ImageF32) {
        let geo = RayGeometry::new(cam, pose);
        let offsets = sample_offsets(samples);
        let inv_n = 1.0 / offsets.len() as f32;
        let width = cam.width;
        let glint_sums = self
            .glints
            .as_ref()
            .map(|g| self.glint_sums(g, cam, pose, samples));
        let mut memo = TileMemo::default();
        for (y, row) in out.as_mut_slice().chunks_mut(width.max(1)).enumerate() {
            for (x, px) in row.iter_mut().enumerate() {
                let (xf, yf) = (x as f64, y as f64);
                let centre = geo.ray(xf, yf);
                let rays: Vec<Vector3<f64>> = offsets.iter().map(|o| geo.ray(xf + o[0], yf + o[1])).collect();
                if geo.height <= 0.0 || centre.z <= 1e-6 || rays.iter().any(|d| d.z <= 1e-6) {
                    *px = 128.0;
                    continue;
                }
                let t = geo.height / centre.z;
                let (level, frac) = lod_of_ratio((geo.footprint(&centre, t) / BASE_TEXEL_M) as f32);
                let level = level as usize;
                let ground = |d: &Vector3<f64>| {
                    let t = geo.height / d.z;
                    (geo.position.x + t * d.x, geo.position.y + t * d.y)
                };
                let mut sum = 0.0f32;
                for d in &rays {
                    let (north, east) = ground(d);
                    sum += self.cache.sample_level_at(level, north, east, &mut memo);
                }
                let mut value = sum * inv_n;
                if frac > MIN_BLEND && level + 1 < LEVELS {
                    let (north, east) = ground(&centre);
                    let c = self.cache.sample_level_at(level + 1, north, east, &mut memo);
                    value += (c - value) * frac;
                }
                if let Some(g) = &glint_sums {
                    value += g[y * width + x] * inv_n;
                }
                *px = value;
            }
        }
    }
}

impl GroundScene {
    /// [`Scene::render`] rounded to 8 bits as [`crate::scene::to_gray_by_rows`] rounds it, into
    /// the buffer of `out` (resized): each row is rounded as soon as it is rendered, so the
    /// float image is never stored (nor written to memory and read back).
    fn render_gray(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: GrayImage) -> GrayImage {
        let width = cam.width;
        let mut out = out.reuse(width, cam.height);
        let geo = RayGeometry::new(cam, pose);
        if !(geo.height > 0.0) {
            // As `render`: a camera on or under the ground sees no texture.
            let level = {
                let mut g = [0u8];
                gray_row(&[128.0], &mut g);
                g[0]
            };
            out.as_mut_slice().fill(level);
            return out;
        }
        let offsets = sample_offsets(samples);
        let frame = TexelFrame::new(&geo, cam);
        let glint_sums = self
            .glints
            .as_ref()
            .map(|g| self.glint_sums(g, cam, pose, samples));
        out.as_mut_slice()
            .par_chunks_mut(width.max(1))
            .enumerate()
            .for_each_init(
                || (RowScratch::default(), Vec::new()),
                |(scratch, row), (y, gray)| {
                    row.resize(width, 0.0);
                    let glint_row = glint_sums
                        .as_ref()
                        .and_then(|g| g.get(y * width..(y + 1) * width));
                    self.render_row(&geo, &frame, &offsets, y, glint_row, scratch, row);
                    gray_row(row, gray);
                },
            );
        out
    }
}

impl Scene for GroundScene {
    fn render(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: &mut ImageF32) {
        let geo = RayGeometry::new(cam, pose);
        if !(geo.height > 0.0) {
            // A camera on or under the ground sees no texture (a validated scene never does).
            out.as_mut_slice().fill(128.0);
            return;
        }
        let offsets = sample_offsets(samples);
        let width = cam.width;
        let frame = TexelFrame::new(&geo, cam);
        let glint_sums = self
            .glints
            .as_ref()
            .map(|g| self.glint_sums(g, cam, pose, samples));
        out.as_mut_slice()
            .par_chunks_mut(width.max(1))
            .enumerate()
            .for_each_init(RowScratch::default, |scratch, (y, row)| {
                let glint_row = glint_sums
                    .as_ref()
                    .and_then(|g| g.get(y * width..(y + 1) * width));
                self.render_row(&geo, &frame, &offsets, y, glint_row, scratch, row);
            });
    }

    fn pair_truth(
        &self,
        cam: &Intrinsics,
        from: &CameraPose,
        to: &CameraPose,
        _state: &BodyState,
    ) -> PairTruth {
        ground_truth(cam, from, to)
    }

    fn render_with_truth_reusing(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        next: Option<&CameraPose>,
        _state: &BodyState,
        samples: usize,
        out: &mut ImageF32,
        spare: Option<PairTruth>,
    ) -> Option<PairTruth> {
        self.render(cam, pose, samples, out);
        next.map(|to| ground_truth_into(cam, pose, to, spare))
    }

    fn render_overwrites_every_pixel(&self) -> bool {
        true
    }

    fn render_gray_with_truth_reusing(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        next: Option<&CameraPose>,
        _state: &BodyState,
        samples: usize,
        gray: &mut GrayImage,
        _scratch: &mut ImageF32,
        spare: Option<PairTruth>,
    ) -> Option<PairTruth> {
        let out = std::mem::replace(gray, GrayImage::new(0, 0));
        *gray = self.render_gray(cam, pose, samples, out);
        next.map(|to| ground_truth_into(cam, pose, to, spare))
    }
}

/// Dense flow and depth between two poses over the ground plane (see the module docs).
#[must_use]
pub fn ground_truth(cam: &Intrinsics, from: &CameraPose, to: &CameraPose) -> PairTruth {
    ground_truth_into(cam, from, to, None)
}

/// [`ground_truth`] into the flow and depth buffers of `spare` (an earlier pair's truth, any
/// size) when given: every vector and depth is written, so they need no zero-filling.
#[must_use]
pub fn ground_truth_into(
    cam: &Intrinsics,
    from: &CameraPose,
    to: &CameraPose,
    spare: Option<PairTruth>,
) -> PairTruth {
    let (w, h) = (cam.width, cam.height);
    let geo = RayGeometry::new(cam, from);
    let to_camera = to.rotation.transpose();
    let offset = to_camera * (geo.position - to.position);
    let (mut flow, mut depth) = match spare {
        Some(PairTruth { flow, depth, .. }) => (
            flow.reuse(w, h),
            depth.map_or_else(|| DepthMap::new(w, h), |d| d.reuse(w, h)),
        ),
        None => (FlowField::new(w, h), DepthMap::new(w, h)),
    };
    let (x_max, y_max) = (w as f64 - 0.5, h as f64 - 0.5);
    let arch = pulp::Arch::new();
    {
        let (u, v, valid) = flow.planes_mut();
        let row = w.max(1);
        u.par_chunks_mut(row)
            .zip(v.par_chunks_mut(row))
            .zip(valid.par_chunks_mut(row))
            .zip(depth.as_mut_slice().par_chunks_mut(row))
            .enumerate()
            .for_each(|(y, (((ur, vr), okr), dr))| {
                let (start, step) = geo.row(y as f64);
                // Scaled by d_down / h, the target-camera point of the ground hit of ray d is
                // A d + b d_down / h (A = R_to^T, b = A (p_from - p_to)): linear in x, so the
                // flow is a ratio of linear forms and needs no per-pixel matrix product.
                let lift = |d: &Vector3<f64>| to_camera * d + offset * (d.z / geo.height);
                let (m0, ms) = (lift(&start), lift(&step));
                let (dz0, dzs) = (start.z, step.z);
                arch.dispatch(TruthRow {
                    m0: [m0.x, m0.y, m0.z],
                    ms: [ms.x, ms.y, ms.z],
                    dz: [dz0, dzs],
                    y: y as f64,
                    camera: [cam.fx, cam.fy, cam.cx, cam.cy],
                    limits: [x_max, y_max],
                    height: geo.height,
                    u: ur,
                    v: vr,
                    valid: okr,
                    depth: dr,
                });
            });
    }
    PairTruth {
        flow,
        depth: Some(depth),
        ttc: None,
        obstacle_ids: None,
    }
}

/// One row of [`ground_truth`]: flow, validity and depth of the pixels at x = 0, 1, ... from
/// the row's linear forms (the target-camera point `m0 + x ms`, scaled by d_down / h, and
/// the ray's down component `dz[0] + x dz[1]`). Dispatched with [`pulp`] so it vectorises at
/// the CPU's widest `f64` vectors; the arithmetic is the same on every path.
struct TruthRow<'a> {
    m0: [f64; 3],
    ms: [f64; 3],
    dz: [f64; 2],
    y: f64,
    /// fx, fy, cx, cy.
    camera: [f64; 4],
    /// The largest x and y still inside the image (exclusive).
    limits: [f64; 2],
    height: f64,
    u: &'a mut [f32],
    v: &'a mut [f32],
    valid: &'a mut [bool],
    depth: &'a mut [f32],
}

impl pulp::WithSimd for TruthRow<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        truth_row(self);
    }
}

#[inline(always)]
fn truth_row(r: TruthRow<'_>) {
    truth_row_with(r, true);
}

/// [`truth_row`], with the shortcut for rows on the ground throughout when `shortcut`.
#[inline(always)]
fn truth_row_with(r: TruthRow<'_>, shortcut: bool) {
    let w = r.u.len().min(r.v.len()).min(r.valid.len()).min(r.depth.len());
    let (ur, vr, okr, dr) = (&mut r.u[..w], &mut r.v[..w], &mut r.valid[..w], &mut r.depth[..w]);
    let ([m0x, m0y, m0z], [msx, msy, msz], [dz0, dzs]) = (r.m0, r.ms, r.dz);
    let [fx, fy, cx, cy] = r.camera;
    let [x_max, y_max] = r.limits;
    let (yf, height) = (r.y, r.height);
    let height_f32 = height as f32;
    // The ray's down component and the target camera's depth are affine in x, and so
    // monotone as computed (rounding is monotone): positive at both ends, they are positive
    // along the whole row (always, in a validated view), and the loop needs neither test.
    let at_ends = |a: f64, b: f64| {
        let last = (w.max(1) - 1) as i32 as f64;
        (a > 0.0 && a + b * last > 0.0, a > 1e-12 && a + b * last > 1e-12)
    };
    if shortcut && height > 0.0 && at_ends(m0z, msz).0 && at_ends(dz0, dzs).1 {
        if msz == 0.0 && dzs == 0.0 {
            // A level row of a camera that does not turn between the two frames (the paper's
            // flight: the slopes are exactly 0). Then m0z + msz x = m0z and dz0 + dzs x = dz0
            // exactly (both positive here), so the two divisions are the same for every pixel
            // and are taken once.
            let inv = 1.0 / m0z;
            dr.fill(height_f32 / dz0 as f32);
            for x in 0..w {
                let xf = x as i32 as f64;
                let (mx, my) = (m0x + msx * xf, m0y + msy * xf);
                let (px, py) = (cx + fx * mx * inv, cy + fy * my * inv);
                let inside = (px >= -0.5) & (py >= -0.5) & (px < x_max) & (py < y_max);
                ur[x] = if inside { (px - xf) as f32 } else { 0.0 };
                vr[x] = if inside { (py - yf) as f32 } else { 0.0 };
                okr[x] = inside;
            }
            return;
        }
        for x in 0..w {
            let xf = x as i32 as f64;
            let dz = dz0 + dzs * xf;
            let (mx, my, mz) = (m0x + msx * xf, m0y + msy * xf, m0z + msz * xf);
            let inv = 1.0 / mz;
            let (px, py) = (cx + fx * mx * inv, cy + fy * my * inv);
            let inside = (px >= -0.5) & (py >= -0.5) & (px < x_max) & (py < y_max);
            dr[x] = height_f32 / dz as f32;
            ur[x] = if inside { (px - xf) as f32 } else { 0.0 };
            vr[x] = if inside { (py - yf) as f32 } else { 0.0 };
            okr[x] = inside;
        }
        return;
    }
    // Branch-free (non-short-circuit `&`, selects) so the loop vectorises.
    for x in 0..w {
        let xf = x as i32 as f64;
        let dz = dz0 + dzs * xf;
        let on_ground = (dz > 1e-12) & (height > 0.0);
        let (mx, my, mz) = (m0x + msx * xf, m0y + msy * xf, m0z + msz * xf);
        let inv = 1.0 / mz;
        let (px, py) = (cx + fx * mx * inv, cy + fy * my * inv);
        let inside = on_ground & (mz > 0.0) & (px >= -0.5) & (py >= -0.5) & (px < x_max) & (py < y_max);
        // Depth needs only f32 precision: an f32 division (four a vector).
        dr[x] = if on_ground {
            height_f32 / dz as f32
        } else {
            f32::INFINITY
        };
        ur[x] = if inside { (px - xf) as f32 } else { 0.0 };
        vr[x] = if inside { (py - yf) as f32 } else { 0.0 };
        okr[x] = inside;
    }
}

/// The plain reference of [`ground_truth`]: per pixel, intersect the ray with the ground and
/// project the hit with the target pose. Slow; for tests of the fast path.
#[must_use]
pub fn ground_truth_reference(cam: &Intrinsics, from: &CameraPose, to: &CameraPose) -> PairTruth {
    let (w, h) = (cam.width, cam.height);
    let mut flow = FlowField::new(w, h);
    let mut depth = DepthMap::filled(w, h, f32::INFINITY);
    let height = -from.position.z;
    {
        let (u, v, valid) = flow.planes_mut();
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f64, y as f64);
                let d = from.ray_world(cam, xf, yf);
                if d.z <= 1e-12 || height <= 0.0 {
                    continue;
                }
                let t = height / d.z;
                depth.as_mut_slice()[y * w + x] = t as f32;
                let p = from.position + d * t;
                let pc = to.rotation.transpose() * (p - to.position);
                if let Some([px, py]) = cam.project([pc.x, pc.y, pc.z])
                    && cam.contains(px, py)
                {
                    let i = y * w + x;
                    u[i] = (px - xf) as f32;
                    v[i] = (py - yf) as f32;
                    valid[i] = true;
                }
            }
        }
    }
    PairTruth {
        flow,
        depth: Some(depth),
        ttc: None,
        obstacle_ids: None,
    }
}

/// The motion a ground scenario describes: constant body velocity and rates from the start
/// attitude, at the true altitude.
#[must_use]
pub fn motion_of(scenario: &Scenario) -> ConstantRateMotion {
    ConstantRateMotion {
        start_position: Vector3::new(0.0, 0.0, -scenario.true_altitude_m()),
        start_rotation: rotation_body_to_world(
            scenario.roll_deg.to_radians(),
            scenario.pitch_deg.to_radians(),
            scenario.yaw_deg.to_radians(),
        ),
        velocity_body: Vector3::new(scenario.speed_mps, scenario.lateral_mps, scenario.vertical_mps),
        rates_body: Vector3::new(
            scenario.roll_rate_dps.to_radians(),
            scenario.pitch_rate_dps.to_radians(),
            scenario.yaw_rate_dps.to_radians(),
        ),
    }
}

/// Checks that every corner ray of every frame points at least [`MIN_DEPRESSION_DEG`] below
/// the horizon and that the camera stays above the ground.
fn check_view(
    scenario: &Scenario,
    cam: &Intrinsics,
    motion: &dyn Motion,
    mount: &CameraMount,
) -> Result<(), GenError> {
    let corners = [
        (-0.5, -0.5),
        (cam.width as f64 - 0.5, -0.5),
        (-0.5, cam.height as f64 - 0.5),
        (cam.width as f64 - 0.5, cam.height as f64 - 0.5),
    ];
    let min_sin = MIN_DEPRESSION_DEG.to_radians().sin();
    for k in 0..scenario.frames {
        let state = motion.state_at(k as f64 / scenario.fps);
        if state.position.z >= 0.0 {
            return Err(GenError::invalid(
                "vertical_mps",
                format!(
                    "{}: the camera reaches the ground by frame {k} (altitude {:.2} m)",
                    scenario.vertical_mps, -state.position.z
                ),
            ));
        }
        let pose = CameraPose::from_body(&state, mount);
        for &(x, y) in &corners {
            let d = pose.ray_world(cam, x, y).normalize();
            if d.z < min_sin {
                let below_deg = d.z.clamp(-1.0, 1.0).asin().to_degrees();
                return Err(GenError::invalid(
                    "tilt_deg",
                    format!(
                        "{}: with hfov {} deg, attitude and rates as given, the image corner ({x}, {y}) \
                         of frame {k} looks {below_deg:.1} deg below the horizon; every corner must look \
                         at least {MIN_DEPRESSION_DEG} deg below it (the horizon is in view or nearly)",
                        scenario.tilt_deg, scenario.hfov_deg
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// Builds a ground-plane sequence from a (validated) scenario.
pub fn build(scenario: &Scenario) -> Result<SceneSequence, GenError> {
    let scene = GroundScene::for_kind(scenario.scene, scenario.seed).ok_or_else(|| {
        GenError::invalid("scene", format!("{}: not a ground scene", scenario.scene.name()))
    })?;
    let cam = Intrinsics::from_hfov(scenario.width, scenario.height, scenario.hfov_deg)?;
    let motion = motion_of(scenario);
    let mount = CameraMount::Downward {
        tilt_deg: scenario.tilt_deg,
    };
    check_view(scenario, &cam, &motion, &mount)?;
    let info = SequenceInfo {
        scene: scenario.scene.name().to_string(),
        intrinsics: cam,
        fps: scenario.fps,
        frames: scenario.frames,
        seed: scenario.seed,
        degradations: scenario.degradations.clone(),
    };
    Ok(SceneSequence::new(
        info,
        Box::new(scene),
        Box::new(motion),
        mount,
        scenario.samples,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Texel coordinates (level-L u, v) of a located sample, from its tile code, texel index
    /// and weights.
    fn texel_coords(t: &ChunkTexels, x: usize) -> (f64, f64) {
        let (code, at) = (t.code[x] as usize, t.at[x] as usize);
        let i = (code >> 16) * TILE + at / STRIDE;
        let j = (code & 0xFFFF) * TILE + at % STRIDE;
        (i as f64 + f64::from(t.wu[x]), j as f64 + f64::from(t.wv[x]))
    }

    /// A tilted camera's row at 320x180 and 100 m: the centre-ray inputs of [`LocateChunk`]
    /// for pixels `x0..x0 + w` (slopes and 1 / d_down as [`CentreRow`] computes them), the
    /// row's ray steps, and the exact f64 ray of pixel offset (x + ox, oy) for reference.
    struct TiltedRow {
        slopes_n: Vec<f32>,
        slopes_e: Vec<f32>,
        inv_down: Vec<f32>,
        step_x: [f64; 3],
        step_y: [f64; 3],
        start: [f64; 3],
    }

    impl TiltedRow {
        fn new(x0: usize, w: usize) -> Self {
            let f = 277.1;
            // Camera axes of a 30 deg tilt with some yaw and roll (orthonormal enough).
            let c0 = [0.17, 0.98, 0.1];
            let c1 = [-0.85, 0.2, 0.49];
            let c2 = [0.49, -0.03, 0.87];
            let (step_x, step_y) = (c0.map(|c| c / f), c1.map(|c| c / f));
            let (cx, y_rel) = (160.0, 10.0 - 90.0);
            let start: [f64; 3] = std::array::from_fn(|i| c2[i] + c0[i] * (-cx / f) + c1[i] * (y_rel / f));
            let (mut slopes_n, mut slopes_e, mut inv_down) = (vec![], vec![], vec![]);
            let (d0, s) = (start.map(|c| c as f32), step_x.map(|c| c as f32));
            for x in x0..x0 + w {
                let xf = x as f32;
                let inv = 1.0 / (d0[2] + xf * s[2]);
                slopes_n.push((d0[0] + xf * s[0]) * inv);
                slopes_e.push((d0[1] + xf * s[1]) * inv);
                inv_down.push(inv);
            }
            Self {
                slopes_n,
                slopes_e,
                inv_down,
                step_x,
                step_y,
                start,
            }
        }

        /// Exact level-L texel coordinates of the ray through (x + ox, row + oy).
        fn exact(&self, x: f64, o: [f64; 2], frame: [f64; 3], level: u32) -> (f64, f64) {
            let d: [f64; 3] =
                std::array::from_fn(|i| self.start[i] + (x + o[0]) * self.step_x[i] + o[1] * self.step_y[i]);
            let p = 0.5f64.powi(level as i32);
            (
                (frame[0] + frame[2] * d[0] / d[2]) * p,
                (frame[1] + frame[2] * d[1] / d[2]) * p,
            )
        }
    }

    /// The dispatched locating kernel (AVX2 where the CPU has it) gives the same bits as the
    /// plain function, over levels 0..4 and a partial chunk; and its first-order sample
    /// positions agree with exact per-sample ray intersections to a few f32 roundings of the
    /// texel coordinates (a tilted row, where the second-order term is not zero).
    #[test]
    fn dispatched_locate_equals_the_plain_kernel_and_the_exact_rays() {
        let (x0, w) = (3, CHUNK - 37);
        let row = TiltedRow::new(x0, w);
        let level: Vec<u32> = (0..w).map(|x| (x % 5) as u32).collect();
        let offsets = sample_offsets(4);
        let offsets_f32: Vec<[f32; 2]> = offsets.iter().map(|o| [o[0] as f32, o[1] as f32]).collect();
        let frame = [1234.567f32, 1876.25, 800.0];
        let run = |dispatched: bool| {
            let mut texels = vec![ChunkTexels::default(); offsets.len()];
            let mut centre = Box::<CentreTexels>::default();
            let job = LocateChunk {
                slopes_n: &row.slopes_n,
                slopes_e: &row.slopes_e,
                inv_down: &row.inv_down,
                level: &level,
                offsets: &offsets_f32,
                step_x: row.step_x.map(|c| c as f32),
                step_y: row.step_y.map(|c| c as f32),
                frame,
                centre: &mut centre,
                texels: &mut texels,
            };
            if dispatched {
                pulp::Arch::new().dispatch(job);
            } else {
                locate_chunk(job);
            }
            texels
        };
        let (fast, plain) = (run(true), run(false));
        for (f, p) in fast.iter().zip(&plain) {
            assert_eq!(f.code, p.code);
            assert_eq!(f.at, p.at);
            assert_eq!(f.wu.map(f32::to_bits), p.wu.map(f32::to_bits));
            assert_eq!(f.wv.map(f32::to_bits), p.wv.map(f32::to_bits));
        }
        // Not vacuous: the samples spread over texels and tiles.
        assert!(plain[0].at[..w].iter().any(|&a| a != plain[0].at[0]));
        assert!(plain[2].code[..w].iter().any(|&c| c != plain[2].code[0]));
        let frame_f64 = frame.map(f64::from);
        let mut worst = 0.0f64;
        for (t, o) in plain.iter().zip(&offsets) {
            for (x, &l) in level.iter().enumerate() {
                let (u, v) = texel_coords(t, x);
                let (eu, ev) = row.exact((x0 + x) as f64, *o, frame_f64, l);
                worst = worst.max((u - eu).abs()).max((v - ev).abs());
            }
        }
        // Level-0 coordinates near 3000 round to 2.4e-4 in f32 (the worst is 2.5e-4); without
        // the 1 / (1 + e) factor the worst is 1.6e-3, with the centre alone 0.1 or more.
        eprintln!("located samples vs exact rays: worst {worst:.2e} texels");
        assert!(worst < 6e-4, "sample positions off by {worst} texels");
    }

    /// The dispatched truth row gives the same bits as the plain function, with pixels both
    /// inside and outside the target view; so does the general loop without the shortcut
    /// for rows on the ground throughout.
    #[test]
    fn dispatched_truth_row_equals_the_plain_kernel() {
        // A sloped row, and a level one with exactly zero slopes in depth (the paper's flight,
        // whose divisions are hoisted; its row leaves the image at the right).
        for (ms, dz) in [
            ([5.0e-3, 1.0e-5, 2.0e-5], [0.97, 1.1e-4]),
            ([4.0e-3, 0.0, 0.0], [1.0, 0.0]),
        ] {
            dispatched_truth_row_equals_the_plain_kernel_for(ms, dz);
        }
    }

    fn dispatched_truth_row_equals_the_plain_kernel_for(ms: [f64; 3], dz: [f64; 2]) {
        let w = 301;
        // Some(dispatched), or None for the plain general loop.
        let run = |dispatched: Option<bool>| {
            let (mut u, mut v, mut valid, mut depth) =
                (vec![0.0; w], vec![0.0; w], vec![false; w], vec![0.0; w]);
            let job = TruthRow {
                m0: [-0.52, -0.31, 1.02],
                ms,
                dz,
                y: 17.0,
                camera: [277.0, 277.0, 160.0, 90.0],
                limits: [319.5, 179.5],
                height: 100.0,
                u: &mut u,
                v: &mut v,
                valid: &mut valid,
                depth: &mut depth,
            };
            match dispatched {
                Some(true) => pulp::Arch::new().dispatch(job),
                Some(false) => truth_row(job),
                None => truth_row_with(job, false),
            }
            (u, v, valid, depth)
        };
        let (fast, plain) = (run(Some(true)), run(Some(false)));
        // The row is on the ground throughout: the shortcut applies, and must not change a bit.
        let general = run(None);
        let bits = |a: &[f32]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        for other in [&plain, &general] {
            assert_eq!(bits(&fast.0), bits(&other.0));
            assert_eq!(bits(&fast.1), bits(&other.1));
            assert_eq!(fast.2, other.2);
            assert_eq!(bits(&fast.3), bits(&other.3));
        }
        assert!(plain.2.iter().any(|&ok| ok) && plain.2.iter().any(|&ok| !ok));
    }

    /// The dispatched level-of-detail row gives the same bits as the plain function, with
    /// levels that change along the row and blends on and off.
    #[test]
    fn dispatched_centre_row_equals_the_plain_kernel() {
        let w = 517;
        let xs: Vec<f32> = (0..w).map(|x| x as f32).collect();
        let run = |dispatched: bool| {
            let (mut n, mut e, mut level, mut frac) = (vec![0.0; w], vec![0.0; w], vec![0; w], vec![0.0; w]);
            let mut inv = vec![0.0; w];
            let job = CentreRow {
                xs: &xs,
                ray: [-0.9, 0.2, 0.35],
                step: [3.5e-3, 1.0e-4, 1.2e-3],
                axes: [0.94, 0.0, 0.34, 0.0, 1.0, 0.0],
                ratio_scale: 0.72,
                top_level: 3,
                slopes_n: &mut n,
                slopes_e: &mut e,
                inv_down: &mut inv,
                level: &mut level,
                frac: &mut frac,
            };
            let blend = if dispatched {
                pulp::Arch::new().dispatch(job)
            } else {
                centre_row(job)
            };
            (blend, n, e, level, frac, inv)
        };
        let (fast, plain) = (run(true), run(false));
        let bits = |a: &[f32]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(fast.0, plain.0);
        assert_eq!(bits(&fast.1), bits(&plain.1));
        assert_eq!(bits(&fast.2), bits(&plain.2));
        assert_eq!(fast.3, plain.3);
        assert_eq!(bits(&fast.4), bits(&plain.4));
        assert_eq!(bits(&fast.5), bits(&plain.5));
        assert!(plain.0, "some pixel blends");
        assert!(
            plain.3.iter().any(|&l| l != plain.3[0]),
            "levels change along the row"
        );
    }

    /// The centre-row kernel, magnified rows' shortcut included, gives the bits of the
    /// per-pixel rule (slopes, footprint, [`lod_of_ratio`], clamped below the top level):
    /// on a row whose levels change and blend, and on a row magnified throughout.
    #[test]
    fn centre_row_follows_the_per_pixel_rule() {
        let w = 517;
        let xs: Vec<f32> = (0..w).map(|x| x as f32).collect();
        let (ray, step, axes) = (
            [-0.9f32, 0.2, 0.35],
            [3.5e-3f32, 1.0e-4, 1.2e-3],
            [0.94f32, 0.0, 0.34, 0.0, 1.0, 0.0],
        );
        let top_level = 3;
        // A sloped row whose levels change and blend, the same magnified throughout, and a
        // level row (its reciprocal taken once) that blends.
        for (ratio_scale, step) in [(0.72f32, step), (0.02, step), (0.72, [3.5e-3, 1.0e-4, 0.0])] {
            let (mut n, mut e, mut level, mut frac) = (vec![0.0; w], vec![0.0; w], vec![0; w], vec![0.0; w]);
            let mut inv = vec![0.0; w];
            let blend = centre_row(CentreRow {
                xs: &xs,
                ray,
                step,
                axes,
                ratio_scale,
                top_level,
                slopes_n: &mut n,
                slopes_e: &mut e,
                inv_down: &mut inv,
                level: &mut level,
                frac: &mut frac,
            });
            let mut any_blend = false;
            for x in 0..w {
                let xf = x as f32;
                let d = 1.0 / (ray[2] + xf * step[2]);
                let (qn, qe) = ((ray[0] + xf * step[0]) * d, (ray[1] + xf * step[1]) * d);
                let [c0n, c0e, c0d, c1n, c1e, c1d] = axes;
                let gx = (c0n - qn * c0d) * (c0n - qn * c0d) + (c0e - qe * c0d) * (c0e - qe * c0d);
                let gy = (c1n - qn * c1d) * (c1n - qn * c1d) + (c1e - qe * c1d) * (c1e - qe * c1d);
                let (l, f) = lod_of_ratio(ratio_scale * d * gx.max(gy).sqrt());
                let f = if l > top_level { 1.0 } else { f };
                any_blend |= f > MIN_BLEND;
                assert_eq!(
                    (n[x].to_bits(), e[x].to_bits(), inv[x].to_bits()),
                    (qn.to_bits(), qe.to_bits(), d.to_bits())
                );
                assert_eq!(
                    (level[x], frac[x].to_bits()),
                    (l.min(top_level), f.to_bits()),
                    "pixel {x}"
                );
            }
            assert_eq!(blend, any_blend);
            // Not vacuous: the first row blends; the second is magnified throughout (so it
            // takes the shortcut: every pixel's squared ratio is below 0.999).
            assert_eq!(blend, ratio_scale > 0.5);
        }
    }

    /// Rendering straight to 8 bits, row by row, gives the bytes of the float render rounded
    /// by [`crate::scene::to_gray_by_rows`], and the same truth; over a forest, a tilted city
    /// and water with its glints, into buffers of another size.
    #[test]
    fn gray_rows_equal_the_rounded_float_render() {
        for (kind, tilt_deg, (w, h)) in [
            (SceneKind::Forest, 0.0, (320, 180)),
            (SceneKind::City, 35.0, (200, 120)),
            (SceneKind::Water, 10.0, (160, 90)),
        ] {
            let scenario = Scenario {
                width: w,
                height: h,
                frames: 2,
                tilt_deg,
                ..Scenario::for_scene(kind)
            };
            let seq = build(&scenario).expect("valid scenario");
            let cam = seq.sequence_info().intrinsics;
            let ((state, pose), next) = (seq.pose_of_frame(0), seq.pose_of_frame(1).1);
            let scene = seq.scene();
            let mut float = ImageF32::new(w, h);
            scene.render(&cam, &pose, 4, &mut float);
            let want = crate::scene::to_gray_by_rows(&float);
            let (mut gray, mut scratch) = (GrayImage::new(7, 3), ImageF32::new(0, 0));
            let pair = scene.render_gray_with_truth_reusing(
                &cam,
                &pose,
                Some(&next),
                &state,
                4,
                &mut gray,
                &mut scratch,
                None,
            );
            assert_eq!(gray, want, "{kind:?}");
            assert_eq!(pair, Some(ground_truth(&cam, &pose, &next)), "{kind:?}");
            assert!(
                gray.as_slice().iter().any(|&g| g != gray.as_slice()[0]),
                "{kind:?} textured"
            );
        }
    }

    /// The dispatched 4-sample lookups give the same bits as the plain function, over a chunk
    /// whose samples cross tiles (so the slot is refilled along the way).
    #[test]
    fn dispatched_lookups_equal_the_plain_kernel() {
        // The second frame puts every pixel's samples across a horizontal tile edge (north
        // texel coordinates 4096.3 +- 0.4), so the lookups read two tiles per pixel.
        for a_north in [4100.3, 4160.3] {
            dispatched_lookups_equal_the_plain_kernel_at(a_north);
        }
    }

    fn dispatched_lookups_equal_the_plain_kernel_at(a_north: f32) {
        let cache = MipTextureCache::new(Box::new(crate::texture::Forest::new(9)));
        let frame = TexelFrame {
            tile_north: -64,
            tile_east: -64,
            a_north,
            a_east: 4031.7,
            scale: 800.0,
            max_level: 2,
        };
        let w = CHUNK - 5;
        let level: Vec<u32> = (0..w).map(|x| u32::from(x > 200)).collect();
        // Nadir rays -0.08 + 0.002 oy north, -0.11 + 9e-4 (x + ox) east.
        let slopes_n = vec![-0.08f32; w];
        let slopes_e: Vec<f32> = (0..w).map(|x| -0.11 + 9.0e-4 * x as f32).collect();
        let offsets: Vec<[f32; 2]> = sample_offsets(4)
            .iter()
            .map(|o| [o[0] as f32, o[1] as f32])
            .collect();
        let mut texels = vec![ChunkTexels::default(); 4];
        locate_chunk(LocateChunk {
            slopes_n: &slopes_n,
            slopes_e: &slopes_e,
            inv_down: &vec![1.0; w],
            level: &level,
            offsets: &offsets,
            step_x: [0.0, 9.0e-4, 0.0],
            step_y: [0.002, 0.0, 0.0],
            frame: [frame.a_north, frame.a_east, frame.scale],
            centre: &mut Box::default(),
            texels: &mut texels,
        });
        assert!(
            texels[0].code[..w].iter().any(|&c| c != texels[0].code[0]),
            "crosses tiles"
        );
        if a_north > 4150.0 {
            assert!(
                (0..w).all(|x| texels[0].code[x] != texels[2].code[x]),
                "every pixel across a horizontal tile edge"
            );
        }
        let run = |dispatched: bool| {
            let (mut memo, mut slot) = (TileMemo::default(), TileSlot::default());
            let mut acc = vec![0.0f32; w];
            let job = LookupQuads {
                cache: &cache,
                memo: &mut memo,
                slot: &mut slot,
                frame: &frame,
                texels: &texels,
                level: &level,
                scale: 0.25,
                acc: &mut acc,
            };
            if dispatched {
                pulp::Arch::new().dispatch(job);
            } else {
                lookup_quads(job);
            }
            acc
        };
        let bits = |a: &[f32]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        let (fast, plain) = (run(true), run(false));
        assert_eq!(bits(&fast), bits(&plain));
        // And both are the per-sample bilinear lookups, summed in order.
        let (mut memo, mut slot) = (TileMemo::default(), TileSlot::default());
        let reference: Vec<f32> = (0..w)
            .map(|x| {
                let v: [f32; 4] = std::array::from_fn(|s| {
                    let t = &texels[s];
                    let texel = Texel {
                        code: t.code[x],
                        at: t.at[x],
                        wu: t.wu[x],
                        wv: t.wv[x],
                    };
                    bilinear(&cache, &mut memo, &mut slot, &frame, level[x], texel)
                });
                (((v[0] + v[1]) + v[2]) + v[3]) * 0.25
            })
            .collect();
        assert_eq!(bits(&plain), bits(&reference));
        // Forest albedo read (no empty tile's zeros): deep shade goes below 10 in places.
        let (lo, hi) = plain
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
        assert!(
            lo > 1.0 && hi < 250.0 && hi - lo > 20.0,
            "forest albedo read: {lo}..{hi}"
        );
    }
}
