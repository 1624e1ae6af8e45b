//! Frontal scenes (walls, poles, trees, the obstacle course) seen from the forward camera,
//! ray-traced with exact truth.
//!
//! # Rendering
//! Each pixel traces `samples` rays (a square count is laid out as a grid, others as a
//! stratified row with golden-ratio offsets) analytically against the scene's solids, the
//! ground and the sky ([`geometry`]), so silhouettes are anti-aliased by coverage. Shading
//! follows multisample anti-aliasing: each surface under the pixel is shaded once, with the
//! texture band-limited by the whole pixel's footprint (the prefiltered equivalent of averaging
//! band-limited supersamples, [`texture`]), at the pixel centre when one surface covers the
//! pixel and at its first sample otherwise, and weighted by its share of the samples, so about
//! one sample per pixel is shaded. Textures are looked up in mip-mapped tiles of the procedural
//! texture that the scene caches across frames ([`texture::CachedTextures`]).
//! Level cameras (no roll or pitch) trace through per-column slope intervals
//! ([`geometry::ColumnSpans`]): every ray of a column shares its horizontal direction, so a ray
//! only compares its vertical slope with the column's few intervals, and a side hit's surface
//! coordinate and incidence come from the interval too. They give the hits of the per-ray
//! azimuth index ([`FrontalScene::render_per_ray`] is that plain path) up to rounding. A pixel
//! whose rays all lie outside their columns' slope hulls ([`geometry::ColumnSpans::slope_hull`])
//! on one side of the horizon is ground or sky with no trace at all (the same hits), and one
//! whose rays all lie strictly inside their columns' nearest side span of one solid takes that
//! span's hit ([`geometry::ColumnSpans::first_side`]); a row's such pixels are found by one
//! pass over contiguous per-slot planes (`classify_row`, dispatched with `pulp` to the CPU's
//! widest vectors) before the row's loop. The same pass computes, per pixel, the centre ray's
//! ground hit, footprint and texture coordinates up to the texel fetch
//! ([`texture::texel_coords`]) and the sky's intensity, the expressions of the per-pixel
//! shading written per component (a row whose centre rays share their down component is all
//! ground or has none, and computes only what it uses), so the row's loop fetches texels.
//! Rows are rendered in parallel and every pixel depends on its own rays only, so the bytes
//! are the same for any thread count.
//!
//! # Truth (per pair t -> t+1, at pixel centres)
//! For a level camera the truth is computed in the image's pass ([`Scene::render_with_truth`]):
//! each image row keeps its centre rays' hits, then the row's points are carried to the t+1
//! camera by a vectorised kernel (`project_row`, the same arithmetic as the per-pixel
//! `project_to_next`), which also writes the row's depth and TTC and the flow of every pixel
//! that needs no occlusion query (out of view, or one of the shortcuts below); the remaining
//! pixels run the query one by one. The rows write the truth planes directly, every value of
//! them (as every pixel of the image), so a stream's recycled buffers are refilled without
//! zeroing ([`Scene::render_with_truth_reusing`]).
//! - depth: the ray parameter of the nearest hit, the depth along the optical axis (the ray
//!   direction is scaled to camera-z 1); infinite for the sky.
//! - flow: the hit point P projected into the camera at t+1, minus the pixel; the sky (points
//!   at infinity) moves by the rotation alone. A vector is invalid when P leaves the view or is
//!   behind the camera at t+1, or is occluded there: no solid may lie on the ray from the t+1
//!   camera to P before P (depth 1e-6 relative short of it), an any-hit query with the azimuth
//!   index's nearest-first early exit ([`geometry::AzimuthIndex::solid_before`]); the ground
//!   cannot hide a point above it from a camera above it. With a level camera a sky pixel's
//!   ray shares its column's direction, and one whose slope lies outside the column's unblocked
//!   slopes ([`geometry::AzimuthIndex::unblocked_slopes`], bounds with a wide rounding margin)
//!   skips the query, which it would pass; so does a ground point horizontally nearer to the
//!   t+1 camera than every footprint in the azimuths of its column's ground points
//!   ([`geometry::AzimuthIndex::clear_radius`]), and a trunk side point (one horizontal
//!   position per column and trunk) that faces the t+1 camera with no other footprint nearer
//!   in its azimuth ([`geometry::AzimuthIndex::side_point_clear`]).
//! - per-pixel TTC: Z / V_z with Z the depth and V_z the camera's velocity along its optical
//!   axis at t (DESIGN.md section 3); infinite when V_z <= 0 or for the sky.
//! - obstacle ids (u16, 0 = ground, sky and background clutter).
//!
//! # Truth (per obstacle per frame), see [`obstacles`]
//! Distance along the horizontal motion direction to the surface, signed bearing of the centre
//! (positive right), angular width of the silhouette, expansion ratio of the silhouette's image
//! width from t to t+1, TTC = distance / horizontal speed, and whether the obstacle is inside
//! the frontal gate [`FRONTAL_GATE_HALF_WIDTH_M`].
//!
//! `FrameTruth::ttc_s` is the per-pixel TTC at the principal point.

pub mod geometry;
pub mod layouts;
pub mod motion;
pub mod obstacles;
pub mod texture;

use nalgebra::Vector3;
use rayon::prelude::*;

use datasets::{
    DepthMap, FlowField, FrameTruth, GrayImage, ImageF32, Intrinsics, PairTruth, Scenario, SequenceInfo,
};

use crate::error::GenError;
use crate::pose::{BodyState, CameraMount, CameraPose};
use crate::scene::{Scene, SceneSequence};
use geometry::{AzimuthIndex, ColumnSpans, Hit, HitTarget, Surface, World};
use layouts::build_layout;
use texture::{CachedTextures, GROUND_SURFACE, Textures, TileCursor};

pub use obstacles::FRONTAL_GATE_HALF_WIDTH_M;

/// Relative depth tolerance of the occlusion test (a re-traced ray meets the same point).
const OCCLUSION_REL_TOL: f64 = 1e-6;
/// Smallest |cos incidence| used in the footprint (grazing surfaces are clamped).
const MIN_FOOTPRINT_COS: f64 = 0.2;

/// A ray-traced frontal scene.
#[derive(Clone, Debug)]
pub struct FrontalScene {
    world: World,
    ids: Vec<u16>,
    textures: CachedTextures,
}

impl FrontalScene {
    /// The layout a scenario describes.
    pub fn from_scenario(s: &Scenario) -> Result<Self, GenError> {
        let layout = build_layout(s)?;
        Ok(Self {
            world: layout.world,
            ids: layout.ids,
            textures: CachedTextures::new(Textures::new(s.seed), layout.materials),
        })
    }

    /// The solids.
    #[must_use]
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Number of texture tiles the scene holds in its cache (see [`texture::CachedTextures`]).
    #[must_use]
    pub fn cached_texture_tiles(&self) -> usize {
        self.textures.cached_tiles()
    }

    /// Obstacle id of each solid (0 = background).
    #[must_use]
    pub fn ids(&self) -> &[u16] {
        &self.ids
    }

    #[inline(always)]
    fn id_of(&self, hit: &Hit) -> u16 {
        match hit.target {
            HitTarget::Solid { index, .. } => self.ids[index as usize],
            _ => 0,
        }
    }

    /// Intensity of one traced ray.
    #[inline(always)]
    fn shade(
        &self,
        origin: &Vector3<f64>,
        d: &Vector3<f64>,
        hit: &Hit,
        footprint_per_t: f64,
        cursor: &mut TileCursor,
    ) -> f32 {
        let (surface, cos_incidence) = hit.shading(&self.world, origin, d);
        let footprint = hit.t * footprint_per_t / cos_incidence.max(MIN_FOOTPRINT_COS);
        match (hit.target, surface) {
            (HitTarget::Sky, _) => Textures::shade_sky(d.x, d.y, d.z),
            (HitTarget::Solid { index, .. }, Some(surface)) => {
                let (a, b) = match surface {
                    Surface::CylinderSide { arc_m, up_m } => (arc_m, up_m),
                    Surface::Face { a_m, b_m } => (a_m, b_m),
                };
                self.textures.shade(index, a, b, footprint, cursor)
            }
            _ => {
                let p = origin + d * hit.t;
                self.textures.shade(GROUND_SURFACE, p.x, p.y, footprint, cursor)
            }
        }
    }

    /// The ray through pixel (x, y) traced from `pose` with its index.
    #[inline]
    fn trace_pixel(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        index: &AzimuthIndex,
        x: f64,
        y: f64,
    ) -> (Vector3<f64>, Hit) {
        let d = pose.ray_world(cam, x, y);
        (d, index.trace(&self.world, &d))
    }

    /// One pixel's intensity from its sample rays (`rays`, then the centre ray), shading each
    /// surface under it once (see the module docs).
    #[inline]
    fn shade_pixel(
        &self,
        view: &PixelView,
        rays: &[(Vector3<f64>, Hit)],
        groups: &mut Vec<(u32, u32, usize)>,
        cursor: &mut TileCursor,
    ) -> f32 {
        let origin = &view.origin;
        let (samples, centre) = rays.split_at(view.samples);
        groups.clear();
        for (i, (_, hit)) in samples.iter().enumerate() {
            let key = target_key(hit);
            match groups.iter_mut().find(|g| g.0 == key) {
                Some(g) => g.1 += 1,
                None => groups.push((key, 1, i)),
            }
        }
        if let [(key, _, first)] = groups[..] {
            // One surface under the whole pixel: shade it once, at the pixel centre when the
            // centre ray sees the same surface.
            let (d, hit) = match centre.first() {
                Some(c) if target_key(&c.1) == key => c,
                _ => &samples[first],
            };
            self.shade(origin, d, hit, view.footprint_per_t, cursor)
        } else {
            let mut sum = 0.0f32;
            for &(_, count, i) in groups.iter() {
                let (d, hit) = &samples[i];
                sum += count as f32 * self.shade(origin, d, hit, view.footprint_per_t, cursor);
            }
            sum * view.inv_samples
        }
    }

    /// One row of a level camera's image with `N` samples a pixel: the same pixels as
    /// [`Self::shade_pixel`] with the rays taken from the column spans, and side hits shaded
    /// from the spans' surface data. `N` is a constant so the per-pixel loops unroll.
    /// With `centre_hits` (one per pixel), the centre rays' hits are kept for the row's truth.
    #[inline(always)]
    fn render_level_row<const N: usize>(
        &self,
        view: &PixelView,
        level: &LevelRays,
        y: usize,
        row: &mut [f32],
        scratch: &mut RowScratch,
        centre_hits: Option<&mut [Hit]>,
    ) {
        let (cursor, classes) = (&mut scratch.cursor, &mut scratch.classes);
        let origin = &view.origin;
        let slope_of = |oy: f64| level.down_per_v * ((y as f64 + oy - level.cy) / level.fy);
        let slopes: [f64; N] = std::array::from_fn(|i| slope_of(level.offsets_y[i]));
        let slots: [usize; N] = std::array::from_fn(|i| level.slot_of[i]);
        let (centre_slot, centre_slope) = (level.slot_of[N], slope_of(0.0));
        let sky = Hit {
            t: f64::INFINITY,
            target: HitTarget::Sky,
        };
        // Rays outside their column's slope hull meet the ground or the sky
        // (`ColumnSpans::slope_hull`); whether the ground is open is the same for every ray.
        let open_ground = self.world.ground && origin.z < 0.0;
        level.arch.dispatch(ClassifyRow::<N> {
            planes: std::array::from_fn(|i| &level.by_slot[slots[i]]),
            centre: &level.by_slot[centre_slot],
            slopes,
            centre_slope,
            uniform_z: level.uniform_z_by_slot[centre_slot].and_then(|zc| {
                let zs: [Option<f64>; N] = std::array::from_fn(|i| level.uniform_z_by_slot[slots[i]]);
                zs.iter()
                    .all(Option::is_some)
                    .then(|| (zs.map(|z| z.unwrap_or_default()), zc))
            }),
            open_ground,
            uniform_shading: level.uniform_shading.then_some(UniformShading {
                centre_xy: &level.centre_xy,
                uniform_down: level.uniform_down,
                origin: *origin,
                footprint_per_t: view.footprint_per_t,
                first_sides: std::array::from_fn(|i| &level.first_sides[slots[i]]),
                centre_first_side: &level.first_sides[centre_slot],
                one_first_solid: &level.one_first_solid,
            }),
            classes,
        });
        // The planes sliced to the row's length, so indexing them by x needs no bounds checks.
        let w = row.len();
        let (solid, uniform, ground) = (&classes.solid[..w], &classes.uniform[..w], &classes.ground[..w]);
        let (ground_t, sky_shade) = (&classes.ground_t[..w], &classes.sky[..w]);
        let (tex_level, tex_frac) = (&classes.tex_level[..w], &classes.tex_frac[..w]);
        let tex_uv: [&[f64]; 4] = std::array::from_fn(|k| &classes.tex_uv[k][..w]);
        let centre_first_hits = &level.centre_first_hits[..w];
        let mut centre_hits = centre_hits.map(|hits| &mut hits[..w]);
        for (x, px) in row.iter_mut().enumerate() {
            let first_column = x * level.slots;
            let ray = |slot: usize, slope: f64| {
                let column = first_column + slot;
                let base = &level.bases[column];
                (column, Vector3::new(base.x, base.y, base.z + slope))
            };
            // A pixel whose rays all miss the spans and fall on the same side of the horizon
            // is all ground or all sky: the trace's answer, without the trace.
            if level.uniform_shading && solid[x] {
                // Every ray of the pixel is inside its column's nearest side span, of one solid:
                // the branch below would trace them all to it and shade the centre's hit.
                let (centre_column, centre_d) = ray(centre_slot, centre_slope);
                let hit = centre_first_hits[x];
                *px = self.shade_level(view, level.spans, centre_column, &centre_d, &hit, cursor);
                if let Some(hits) = &mut centre_hits {
                    hits[x] = hit;
                }
                continue;
            }
            if uniform[x] && level.uniform_shading {
                // The same values as the branch below, from the row's planes.
                let hit = if ground[x] {
                    *px = self.textures.shade_at(
                        GROUND_SURFACE,
                        &texture::TexelCoords {
                            level: tex_level[x],
                            frac: tex_frac[x],
                            u: tex_uv[0][x],
                            v: tex_uv[1][x],
                            u_floor: tex_uv[2][x],
                            v_floor: tex_uv[3][x],
                        },
                        cursor,
                    );
                    Hit {
                        t: ground_t[x],
                        target: HitTarget::Ground,
                    }
                } else {
                    *px = sky_shade[x];
                    Hit::SKY
                };
                if let Some(hits) = &mut centre_hits {
                    hits[x] = hit;
                }
                continue;
            }
            if uniform[x] {
                let (centre_column, centre_d) = ray(centre_slot, centre_slope);
                let hit = if ground[x] {
                    Hit {
                        t: -origin.z / centre_d.z,
                        target: HitTarget::Ground,
                    }
                } else {
                    Hit::SKY
                };
                *px = self.shade_level(view, level.spans, centre_column, &centre_d, &hit, cursor);
                if let Some(hits) = &mut centre_hits {
                    hits[x] = hit;
                }
                continue;
            }
            let mut keys = [0u32; N];
            let mut hits = [sky; N];
            for i in 0..N {
                let (column, d) = ray(slots[i], slopes[i]);
                hits[i] = level.spans.trace(&self.world, origin, column, &d);
                keys[i] = target_key(&hits[i]);
            }
            let mut centre_hit = None;
            *px = if keys.iter().all(|&k| k == keys[0]) {
                // One surface under the whole pixel: shade it once, at the pixel centre when the
                // centre ray sees the same surface.
                let (column, d) = ray(centre_slot, centre_slope);
                let centre = level.spans.trace(&self.world, origin, column, &d);
                centre_hit = Some(centre);
                if target_key(&centre) == keys[0] {
                    self.shade_level(view, level.spans, column, &d, &centre, cursor)
                } else {
                    let (column, d) = ray(slots[0], slopes[0]);
                    self.shade_level(view, level.spans, column, &d, &hits[0], cursor)
                }
            } else {
                let mut groups = [(0u32, 0u32, 0usize); N];
                let mut count = 0;
                for (i, &key) in keys.iter().enumerate() {
                    match groups[..count].iter_mut().find(|g| g.0 == key) {
                        Some(g) => g.1 += 1,
                        None => {
                            groups[count] = (key, 1, i);
                            count += 1;
                        }
                    }
                }
                let mut sum = 0.0f32;
                for &(_, times, i) in &groups[..count] {
                    let (column, d) = ray(slots[i], slopes[i]);
                    sum += times as f32 * self.shade_level(view, level.spans, column, &d, &hits[i], cursor);
                }
                sum * view.inv_samples
            };
            if let Some(hits) = &mut centre_hits {
                hits[x] = centre_hit.unwrap_or_else(|| {
                    let (column, d) = ray(centre_slot, centre_slope);
                    level.spans.trace(&self.world, origin, column, &d)
                });
            }
        }
    }

    /// [`Self::shade`] for a ray of a level camera's `column`: side hits take their surface
    /// coordinate and incidence from the spans (no atan2), the rest is the same expression.
    #[inline(always)]
    fn shade_level(
        &self,
        view: &PixelView,
        spans: &ColumnSpans,
        column: usize,
        d: &Vector3<f64>,
        hit: &Hit,
        cursor: &mut TileCursor,
    ) -> f32 {
        let origin = &view.origin;
        match hit.target {
            HitTarget::Sky => Textures::shade_sky(d.x, d.y, d.z),
            HitTarget::Ground => {
                let cos_incidence = d.z / d.norm();
                let footprint = hit.t * view.footprint_per_t / cos_incidence.max(MIN_FOOTPRINT_COS);
                let (north, east) = (origin.x + d.x * hit.t, origin.y + d.y * hit.t);
                self.textures
                    .shade(GROUND_SURFACE, north, east, footprint, cursor)
            }
            HitTarget::Solid { index, entry } => match spans.side_surface(column, index) {
                Some((a_m, cos_numerator)) if entry != geometry::Entry::Top => {
                    let up_m = -(origin.z + d.z * hit.t);
                    let cos_incidence = cos_numerator / d.norm();
                    let footprint = hit.t * view.footprint_per_t / cos_incidence.max(MIN_FOOTPRINT_COS);
                    self.textures.shade(index, a_m, up_m, footprint, cursor)
                }
                _ => self.shade(origin, d, hit, view.footprint_per_t, cursor),
            },
        }
    }

    /// Depth along the optical axis at the principal point divided by the closing speed.
    #[must_use]
    pub fn ttc_at_principal_point(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        state: &BodyState,
    ) -> Option<f64> {
        let index = AzimuthIndex::new(&self.world, &pose.position);
        let (_, hit) = self.trace_pixel(cam, pose, &index, cam.cx, cam.cy);
        let vz = (pose.rotation.transpose() * state.velocity_world()).z;
        (hit.t.is_finite() && vz > 0.0).then(|| hit.t / vz)
    }
}

/// How [`FrontalScene::render_with`] traces: the fast path and its plain references.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RenderPath {
    /// Ray by ray through the azimuth index.
    PerRay,
    /// Through the level camera's column spans (when the camera is level), all-ground and
    /// all-sky pixels shaded from row planes.
    Columns,
    /// [`RenderPath::Columns`] with every pixel shaded one by one.
    #[cfg(test)]
    ColumnsPixelShading,
}

/// What every pixel of one render shares.
struct PixelView {
    origin: Vector3<f64>,
    /// Footprint in metres per unit of depth (1 / f).
    footprint_per_t: f64,
    samples: usize,
    inv_samples: f32,
}

/// The rays of a level camera (see [`column_index`]), for 1, 4, 9 or 16 samples a pixel (the
/// square grids; other counts take the general path): sub-column `x * slots + slot_of[i]` and
/// vertical slope `down_per_v (y + offsets_y[i] - cy) / fy` for sample i of pixel (x, y), the
/// last entry being the pixel centre.
struct LevelRays<'a> {
    spans: &'a ColumnSpans,
    bases: &'a [Vector3<f64>],
    slots: usize,
    slot_of: &'a [usize],
    offsets_y: Vec<f64>,
    down_per_v: f64,
    cy: f64,
    fy: f64,
    /// Per sub-column slot, over the image columns: the rays' down component at the principal
    /// row and the slope hull's ends ([`ColumnSpans::slope_hull`]), for [`classify_row`].
    by_slot: Vec<[Vec<f64>; 3]>,
    /// Per slot, the down component of `by_slot` when every column has the same (bit for bit).
    uniform_z_by_slot: Vec<Option<f64>>,
    /// The centre rays' north and east components, for [`classify_row`]'s shading planes.
    centre_xy: [Vec<f64>; 2],
    /// The centre rays' down component at the principal row when it is the same for all.
    uniform_down: Option<f64>,
    /// Per sub-column slot, each column's nearest side span ([`ColumnSpans::first_side`]).
    first_sides: Vec<FirstSides>,
    /// Per image column, [`one_first_solid`] of the samples' slots and the centre's.
    one_first_solid: Vec<bool>,
    /// Per image column, the hit of the centre column's nearest side span (any value where
    /// there is none: it is read only for pixels inside the span).
    centre_first_hits: Vec<Hit>,
    /// Whether all-ground and all-sky pixels are shaded from the row planes [`classify_row`]
    /// computes (`false`: one by one, the plain reference).
    uniform_shading: bool,
    arch: pulp::Arch,
}

/// What a rayon job of a level render keeps between its rows: one tile cursor (tiles are pure
/// functions of their keys, so which cursor remembers a tile does not change a value) and the
/// row classes.
struct RowScratch {
    cursor: TileCursor,
    classes: RowClasses,
}

impl RowScratch {
    fn new(w: usize) -> Self {
        Self {
            cursor: TileCursor::default(),
            classes: RowClasses::new(w),
        }
    }
}

/// Per-row scratch of a level render: which pixels [`classify_row`] found all ground or all
/// sky, and with [`UniformShading`] what shading them takes, per pixel, from its centre ray
/// (computed for every pixel; used where the pixel is uniform).
struct RowClasses {
    uniform: Vec<bool>,
    ground: Vec<bool>,
    /// With [`UniformShading`]: every ray of the pixel is strictly inside its column's nearest
    /// side span, all of the same solid (so each trace returns that span).
    solid: Vec<bool>,
    /// The centre ray's ground hit: its ray parameter, north and east, texture footprint.
    ground_t: Vec<f64>,
    north: Vec<f64>,
    east: Vec<f64>,
    footprint: Vec<f64>,
    /// The sky's intensity along the centre ray.
    sky: Vec<f32>,
    /// The ground texture lookup's [`texture::TexelCoords`] (u, v, u_floor, v_floor in
    /// `tex_uv`), as planes.
    tex_level: Vec<u32>,
    tex_frac: Vec<f32>,
    tex_uv: [Vec<f64>; 4],
}

impl RowClasses {
    fn new(w: usize) -> Self {
        Self {
            uniform: vec![false; w],
            ground: vec![false; w],
            solid: vec![false; w],
            tex_level: vec![0; w],
            tex_frac: vec![0.0; w],
            tex_uv: std::array::from_fn(|_| vec![0.0; w]),
            ground_t: vec![0.0; w],
            north: vec![0.0; w],
            east: vec![0.0; w],
            footprint: vec![0.0; w],
            sky: vec![0.0; w],
        }
    }
}

/// The nearest side span of each column of one sub-column slot, as planes: slopes strictly
/// between `lo` and `hi` meet solid `index` ([`NO_SOLID`], with an empty interval, where the
/// column has no span).
struct FirstSides {
    lo: Vec<f64>,
    hi: Vec<f64>,
    index: Vec<u32>,
}

impl FirstSides {
    fn new(spans: &ColumnSpans, columns: impl Iterator<Item = usize>) -> Self {
        let mut planes = Self {
            lo: Vec::new(),
            hi: Vec::new(),
            index: Vec::new(),
        };
        for column in columns {
            let (lo, hi, index) = match spans.first_side(column) {
                Some((
                    lo,
                    hi,
                    Hit {
                        target: HitTarget::Solid { index, .. },
                        ..
                    },
                )) => (lo, hi, index),
                _ => (f64::INFINITY, f64::NEG_INFINITY, NO_SOLID),
            };
            planes.lo.push(lo);
            planes.hi.push(hi);
            planes.index.push(index);
        }
        planes
    }
}

/// Per column: whether the centre slot's nearest side span is a solid's and every sample slot's
/// (`sample_slots`) is of that solid ([`NO_SOLID`] never matches).
fn one_first_solid(first_sides: &[FirstSides], sample_slots: &[usize], centre_slot: usize) -> Vec<bool> {
    let centre = &first_sides[centre_slot].index;
    (0..centre.len())
        .map(|x| {
            centre[x] != NO_SOLID
                && sample_slots
                    .iter()
                    .all(|&slot| first_sides[slot].index[x] == centre[x])
        })
        .collect()
}

/// What [`classify_row`] needs to compute the shading planes of [`RowClasses`].
struct UniformShading<'a, const N: usize> {
    /// The nearest side spans of each sample's slot, then the centre's.
    first_sides: [&'a FirstSides; N],
    centre_first_side: &'a FirstSides,
    /// Per column, [`one_first_solid`] of the sample slots and the centre's.
    one_first_solid: &'a [bool],
    centre_xy: &'a [Vec<f64>; 2],
    /// The down component every centre ray shares at the principal row, if they do (a level
    /// camera's rays are horizontal there).
    uniform_down: Option<f64>,
    origin: Vector3<f64>,
    footprint_per_t: f64,
}

/// Which pixels of a row have every sample ray and the centre ray outside their columns'
/// slope hulls and on one side of the horizon (see [`FrontalScene::render_level_row`]): the
/// same tests as the row's loop made per pixel, over contiguous planes so they vectorise.
struct ClassifyRow<'a, const N: usize> {
    /// (down component, hull low, hull high) planes of each sample's slot, then the centre's.
    planes: [&'a [Vec<f64>; 3]; N],
    centre: &'a [Vec<f64>; 3],
    slopes: [f64; N],
    centre_slope: f64,
    /// The down components of each sample's slot, then the centre's, when every column of the
    /// slot shares it (the `planes`' first entries, a level camera's horizontal rays): the
    /// row's rays then have one down component per sample, and the per-column loads go.
    uniform_z: Option<([f64; N], f64)>,
    open_ground: bool,
    uniform_shading: Option<UniformShading<'a, N>>,
    classes: &'a mut RowClasses,
}

impl<const N: usize> pulp::WithSimd for ClassifyRow<'_, N> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        classify_row(self);
    }
}

#[inline(always)]
fn classify_row<const N: usize>(k: ClassifyRow<'_, N>) {
    let w = k.classes.uniform.len();
    let (uniform, ground) = (&mut k.classes.uniform[..w], &mut k.classes.ground[..w]);
    let [cz, clo, chi] = k.centre;
    let (cz, clo, chi) = (&cz[..w], &clo[..w], &chi[..w]);
    let open_ground = k.open_ground;
    // Every plane sliced to the row up front and the tests combined without short-circuits,
    // so the loop has no bounds checks or branches and vectorises.
    let z: [&[f64]; N] = std::array::from_fn(|i| &k.planes[i][0][..w]);
    let lo: [&[f64]; N] = std::array::from_fn(|i| &k.planes[i][1][..w]);
    let hi: [&[f64]; N] = std::array::from_fn(|i| &k.planes[i][2][..w]);
    // With shared down components, the rays' down components of the row (the same sums as
    // below) and the horizon test, which is then the row's.
    let row_rays = k.uniform_z.map(|(zs, zc)| {
        let s: [f64; N] = std::array::from_fn(|i| zs[i] + k.slopes[i]);
        let sc = zc + k.centre_slope;
        let centre_ground = open_ground & (sc > 0.0);
        let one_side = s.iter().all(|&s| (open_ground & (s > 0.0)) == centre_ground);
        (s, sc, centre_ground, one_side)
    });
    match row_rays {
        Some((s, sc, centre_ground, one_side)) => {
            if one_side {
                for x in 0..w {
                    let mut all = !((sc > clo[x]) & (sc < chi[x]));
                    for i in 0..N {
                        all &= !((s[i] > lo[i][x]) & (s[i] < hi[i][x]));
                    }
                    uniform[x] = all;
                }
            } else {
                uniform.fill(false);
            }
            ground.fill(centre_ground);
        }
        None => {
            for x in 0..w {
                let sc = cz[x] + k.centre_slope;
                let centre_ground = open_ground & (sc > 0.0);
                let mut all = !((sc > clo[x]) & (sc < chi[x]));
                for i in 0..N {
                    let s = z[i][x] + k.slopes[i];
                    all &= !((s > lo[i][x]) & (s < hi[i][x])) & ((open_ground & (s > 0.0)) == centre_ground);
                }
                uniform[x] = all;
                ground[x] = centre_ground;
            }
        }
    }
    let Some(shading) = k.uniform_shading else {
        return;
    };
    {
        let solid = &mut k.classes.solid[..w];
        let c = shading.centre_first_side;
        let (c_lo, c_hi) = (&c.lo[..w], &c.hi[..w]);
        // Whether the spans are of one solid does not depend on the row.
        let one_solid = &shading.one_first_solid[..w];
        let lo: [&[f64]; N] = std::array::from_fn(|i| &shading.first_sides[i].lo[..w]);
        let hi: [&[f64]; N] = std::array::from_fn(|i| &shading.first_sides[i].hi[..w]);
        match row_rays {
            Some((s, sc, ..)) => {
                for x in 0..w {
                    let mut on = one_solid[x] & (sc > c_lo[x]) & (sc < c_hi[x]);
                    for i in 0..N {
                        on &= (s[i] > lo[i][x]) & (s[i] < hi[i][x]);
                    }
                    solid[x] = on;
                }
            }
            None => {
                for x in 0..w {
                    let sc = cz[x] + k.centre_slope;
                    let mut on = one_solid[x] & (sc > c_lo[x]) & (sc < c_hi[x]);
                    for i in 0..N {
                        let s = z[i][x] + k.slopes[i];
                        on &= (s > lo[i][x]) & (s < hi[i][x]);
                    }
                    solid[x] = on;
                }
            }
        }
    }
    // `FrontalScene::shade_level`'s ground and sky expressions (and nalgebra's norm: the
    // squares summed in order), written per component so the row vectorises.
    let classes = k.classes;
    let (ground_t, north, east) = (
        &mut classes.ground_t[..w],
        &mut classes.north[..w],
        &mut classes.east[..w],
    );
    let (footprint, sky) = (&mut classes.footprint[..w], &mut classes.sky[..w]);
    let (bx, by) = (&shading.centre_xy[0][..w], &shading.centre_xy[1][..w]);
    let [ox, oy, oz] = [shading.origin.x, shading.origin.y, shading.origin.z];
    let footprint_per_t = shading.footprint_per_t;
    let centre_slope = k.centre_slope;
    // (-dz) / norm is -(dz / norm) exactly (rounding is symmetric): one division for both.
    let sky_of = |cos_incidence: f64| (205.0 + 40.0 * (-cos_incidence).clamp(-1.0, 1.0)) as f32;
    let Some(bz) = shading.uniform_down else {
        for x in 0..w {
            let (dx, dy, dz) = (bx[x], by[x], cz[x] + centre_slope);
            let t = -oz / dz;
            let norm = (dx * dx + dy * dy + dz * dz).sqrt();
            let cos_incidence = dz / norm;
            ground_t[x] = t;
            footprint[x] = t * footprint_per_t / cos_incidence.max(MIN_FOOTPRINT_COS);
            north[x] = ox + dx * t;
            east[x] = oy + dy * t;
            sky[x] = sky_of(cos_incidence);
        }
        ground_texel_coords(classes, w);
        return;
    };
    // Every centre ray of the row has the down component dz: every pixel is ground (open
    // ground, dz > 0) or none is, so only one of the planes is used, and the ground's ray
    // parameter is the row's.
    let dz = bz + centre_slope;
    if k.open_ground && dz > 0.0 {
        let t = -oz / dz;
        for x in 0..w {
            let (dx, dy) = (bx[x], by[x]);
            let norm = (dx * dx + dy * dy + dz * dz).sqrt();
            let cos_incidence = dz / norm;
            ground_t[x] = t;
            footprint[x] = t * footprint_per_t / cos_incidence.max(MIN_FOOTPRINT_COS);
            north[x] = ox + dx * t;
            east[x] = oy + dy * t;
        }
        ground_texel_coords(classes, w);
    } else {
        for x in 0..w {
            let (dx, dy) = (bx[x], by[x]);
            let norm = (dx * dx + dy * dy + dz * dz).sqrt();
            sky[x] = sky_of(dz / norm);
        }
    }
}

/// The ground lookups' [`texture::TexelCoords`] planes of a row from its north, east and
/// footprint planes (a loop of its own, so it vectorises).
#[inline(always)]
fn ground_texel_coords(classes: &mut RowClasses, w: usize) {
    let (north, east, footprint) = (&classes.north[..w], &classes.east[..w], &classes.footprint[..w]);
    let (level, frac) = (&mut classes.tex_level[..w], &mut classes.tex_frac[..w]);
    let [u, v, uf, vf] = &mut classes.tex_uv;
    let (u, v, uf, vf) = (&mut u[..w], &mut v[..w], &mut uf[..w], &mut vf[..w]);
    for x in 0..w {
        let c = texture::texel_coords(north[x], east[x], footprint[x]);
        (level[x], frac[x], u[x], v[x], uf[x], vf[x]) = (c.level, c.frac, c.u, c.v, c.u_floor, c.v_floor);
    }
}

/// Which surface a ray met, as one number (solids by index, then the ground, then the sky).
#[inline]
fn target_key(hit: &Hit) -> u32 {
    match hit.target {
        HitTarget::Solid { index, .. } => index,
        HitTarget::Ground => u32::MAX - 1,
        HitTarget::Sky => u32::MAX,
    }
}

/// Sub-pixel sample offsets in [-0.5, 0.5)^2.
#[must_use]
pub fn sample_offsets(samples: usize) -> Vec<(f64, f64)> {
    let n = samples.max(1);
    let k = (n as f64).sqrt().round() as usize;
    if k * k == n {
        (0..n)
            .map(|i| {
                (
                    ((i % k) as f64 + 0.5) / k as f64 - 0.5,
                    ((i / k) as f64 + 0.5) / k as f64 - 0.5,
                )
            })
            .collect()
    } else {
        const GOLDEN: f64 = 0.618_033_988_749_894_8;
        (0..n)
            .map(|i| {
                (
                    (i as f64 + 0.5) / n as f64 - 0.5,
                    (i as f64 * GOLDEN + 0.5).fract() - 0.5,
                )
            })
            .collect()
    }
}

/// Column candidates for the rays through image columns `xs` from `pose`, when every ray of
/// a column shares its horizontal direction: the camera's y axis (image down) is vertical in
/// the world, i.e. no roll or pitch, as slope intervals ([`ColumnSpans`]). `None` otherwise
/// (rays are traced one by one).
fn column_index(
    world: &World,
    index: &AzimuthIndex,
    cam: &Intrinsics,
    pose: &CameraPose,
    xs: impl Iterator<Item = f64>,
) -> Option<ColumnSpans> {
    if pose.rotation[(0, 1)] != 0.0 || pose.rotation[(1, 1)] != 0.0 {
        return None;
    }
    let directions: Vec<(f64, f64)> = xs
        .map(|x| {
            let d = pose.ray_world(cam, x, cam.cy);
            (d.x, d.y)
        })
        .collect();
    index
        .columns(world, &directions)
        .map(|c| c.spans(world, &pose.position, &directions))
}

impl FrontalScene {
    /// The image traced ray by ray through the azimuth index, without the level-camera column
    /// spans: the plain reference the fast path is tested against.
    pub fn render_per_ray(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: &mut ImageF32) {
        self.render_with(cam, pose, samples, out, None, RenderPath::PerRay, None, None);
    }

    /// The image, and with `truth` (the pose at t+1 and the state at t) the pair truth: for a
    /// level camera computed in the same pass from the image's centre rays (the truth's rays are
    /// those rays), otherwise by [`Scene::pair_truth`] afterwards. The one pass writes every
    /// truth value, so it fills the buffers of `spare` (an earlier pair's truth, any size)
    /// when given, without zeroing them. With `gray` the image is rounded to 8 bits into it
    /// (resized) as [`crate::scene::to_gray_by_rows`] rounds it; the one pass then rounds each
    /// row as it renders it and leaves `out` unused, the others render into `out` and convert.
    #[allow(clippy::too_many_arguments)]
    fn render_with(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        samples: usize,
        out: &mut ImageF32,
        gray: Option<&mut GrayImage>,
        path: RenderPath,
        truth: Option<(&CameraPose, &BodyState)>,
        spare: Option<PairTruth>,
    ) -> Option<PairTruth> {
        let index = AzimuthIndex::new(&self.world, &pose.position);
        let offsets = sample_offsets(samples);
        // Sub-columns: the distinct horizontal sample offsets, then the pixel centre.
        let mut sub_x: Vec<f64> = Vec::new();
        let mut slot_of: Vec<usize> = Vec::with_capacity(offsets.len());
        for &(ox, _) in offsets.iter().chain(std::iter::once(&(0.0, 0.0))) {
            let slot = match sub_x.iter().position(|&s| s.to_bits() == ox.to_bits()) {
                Some(k) => k,
                None => {
                    sub_x.push(ox);
                    sub_x.len() - 1
                }
            };
            slot_of.push(slot);
        }
        let slots = sub_x.len();
        let w = cam.width;
        let columns = if path != RenderPath::PerRay {
            column_index(
                &self.world,
                &index,
                cam,
                pose,
                (0..w).flat_map(|x| sub_x.iter().map(move |&ox| x as f64 + ox)),
            )
        } else {
            None
        };
        let origin = pose.position;
        // With level columns every ray is its sub-column's horizontal direction plus a vertical
        // slope that is linear in the row: d = R (u, 0, 1) + (y - cy) / fy * R e_y.
        let bases: Vec<Vector3<f64>> = match &columns {
            Some(_) => (0..w)
                .flat_map(|x| sub_x.iter().map(move |&ox| x as f64 + ox))
                .map(|xf| pose.ray_world(cam, xf, cam.cy))
                .collect(),
            None => Vec::new(),
        };
        let down_per_v = pose.rotation[(2, 1)];
        // Textures are band-limited by the whole pixel's footprint (see the module docs).
        let view = PixelView {
            origin,
            footprint_per_t: 1.0 / cam.fx,
            samples: offsets.len(),
            inv_samples: 1.0 / offsets.len() as f32,
        };
        if let Some(spans) = &columns
            && matches!(offsets.len(), 1 | 4 | 9 | 16)
        {
            let first_sides: Vec<FirstSides> = (0..slots)
                .map(|slot| FirstSides::new(spans, (0..w).map(|x| x * slots + slot)))
                .collect();
            let centre_slot = slot_of[offsets.len()];
            let level = LevelRays {
                one_first_solid: one_first_solid(&first_sides, &slot_of[..offsets.len()], centre_slot),
                spans,
                bases: &bases,
                slots,
                slot_of: &slot_of,
                offsets_y: offsets.iter().map(|o| o.1).chain(std::iter::once(0.0)).collect(),
                down_per_v,
                cy: cam.cy,
                fy: cam.fy,
                by_slot: (0..slots)
                    .map(|slot| {
                        let columns = || (0..w).map(|x| x * slots + slot);
                        [
                            columns().map(|c| bases[c].z).collect(),
                            columns().map(|c| spans.slope_hull(c).0).collect(),
                            columns().map(|c| spans.slope_hull(c).1).collect(),
                        ]
                    })
                    .collect(),
                uniform_z_by_slot: (0..slots)
                    .map(|slot| {
                        let downs = || (0..w).map(|x| bases[x * slots + slot].z);
                        downs()
                            .next()
                            .filter(|&z| downs().all(|d| d.to_bits() == z.to_bits()))
                    })
                    .collect(),
                centre_xy: [0, 1].map(|k| {
                    (0..w)
                        .map(|x| bases[x * slots + slot_of[offsets.len()]][k])
                        .collect()
                }),
                uniform_down: {
                    let downs = || (0..w).map(|x| bases[x * slots + slot_of[offsets.len()]].z);
                    downs()
                        .next()
                        .filter(|&z| downs().all(|d| d.to_bits() == z.to_bits()))
                },
                first_sides,
                centre_first_hits: (0..w)
                    .map(|x| {
                        spans
                            .first_side(x * slots + slot_of[offsets.len()])
                            .map_or(Hit::SKY, |(_, _, hit)| hit)
                    })
                    .collect(),
                uniform_shading: path == RenderPath::Columns,
                arch: pulp::Arch::new(),
            };
            let Some((to, state)) = truth else {
                out.as_mut_slice().par_chunks_mut(w).enumerate().for_each_init(
                    || RowScratch::new(w),
                    |scratch, (y, row)| self.render_level_row_n(&view, &level, y, row, scratch, None),
                );
                round_into(out, gray);
                return None;
            };
            let h = cam.height;
            let index_to = AzimuthIndex::new(&self.world, &to.position);
            let pair = PairContext {
                cam: *cam,
                motion: PairMotion::new(cam, pose, to, &index_to),
                vz: (pose.rotation.transpose() * state.velocity_world()).z,
                // The centre rays' columns are the truth's (see `Scene::pair_truth`).
                clear: (0..w)
                    .map(|x| {
                        let column = x * slots + centre_slot;
                        self.column_clear(cam, pose, &index_to, &bases[column], spans.sides(column))
                    })
                    .collect(),
            };
            let centre_bases: Vec<Vector3<f64>> = (0..w).map(|x| bases[x * slots + centre_slot]).collect();
            let centre_soa = [0, 1, 2].map(|k| centre_bases.iter().map(|b| b[k]).collect::<Vec<f64>>());
            let arch = pulp::Arch::new();
            let clear_planes = ClearPlanes::new(&pair.clear);
            // The truth planes are written from the rows directly, every value of them (the
            // row kernel writes each pixel's flow, zero and invalid where the occlusion query
            // decides, and the query overwrites it), so recycled buffers need no zeroing.
            let (mut flow, mut depth, mut ttc, mut ids) = recycled_truth(spare, w, h);
            {
                let (flow_u, flow_v, flow_valid) = flow.planes_mut();
                let truth_rows = flow_u
                    .par_chunks_mut(w)
                    .zip(flow_v.par_chunks_mut(w))
                    .zip(flow_valid.par_chunks_mut(w))
                    .zip(depth.as_mut_slice().par_chunks_mut(w))
                    .zip(ttc.as_mut_slice().par_chunks_mut(w))
                    .zip(ids.par_chunks_mut(w));
                // One row of the image with its truth: the image row keeps its centre hits, then
                // the truth's loops read them (tight loops run faster than one holding
                // everything: measured).
                let row_with_truth =
                    |(scratch, hits, projected): &mut RowBuffers,
                     y: usize,
                     row: &mut [f32],
                     (((((fu, fv), valid), depth), ttc), ids): TruthRow<'_>| {
                        self.render_level_row_n(&view, &level, y, row, scratch, Some(hits));
                        let slope = down_per_v * ((y as f64 - cam.cy) / cam.fy);
                        for ((t, ground), hit) in projected
                            .t
                            .iter_mut()
                            .zip(projected.ground.iter_mut())
                            .zip(hits.iter())
                        {
                            *t = hit.t;
                            *ground = matches!(hit.target, HitTarget::Ground);
                        }
                        let ProjectedRow { query, ground, .. } = projected;
                        let (mut query, ground) = (std::mem::take(query), std::mem::take(ground));
                        arch.dispatch(ProjectRow {
                            cam,
                            motion: &pair.motion,
                            bases: &centre_soa,
                            slope,
                            y: y as f64,
                            row: projected,
                            truth: Some(RowTruth {
                                vz: pair.vz,
                                ground_below: self.world.ground && to.position.z < 0.0,
                                ground: &ground,
                                clear: &clear_planes,
                                depth,
                                ttc,
                                flow_u: fu,
                                flow_v: fv,
                                valid,
                                query: &mut query,
                            }),
                        });
                        // The pixels the row kernel left to the occlusion query.
                        for (x, ((hit, id), &queried)) in
                            hits.iter().zip(ids.iter_mut()).zip(query.iter()).enumerate()
                        {
                            *id = self.id_of(hit);
                            if !queried {
                                continue;
                            }
                            let (qu, qv) = (projected.flow[0][x], projected.flow[1][x]);
                            if pair.clear[x].clears_side(hit) {
                                // `FlowField::set`: a non-finite vector stays invalid.
                                if qu.is_finite() && qv.is_finite() {
                                    (fu[x], fv[x], valid[x]) = (qu, qv, true);
                                }
                                continue;
                            }
                            let base = &centre_bases[x];
                            let d = Vector3::new(base.x, base.y, base.z + slope);
                            // `FlowField::set`: a non-finite vector stays invalid.
                            if self.visible_by_query(&pair.motion, &d, hit, &projected.get(x))
                                && qu.is_finite()
                                && qv.is_finite()
                            {
                                (fu[x], fv[x], valid[x]) = (qu, qv, true);
                            }
                        }
                        (projected.query, projected.ground) = (query, ground);
                    };
                let buffers = || (RowScratch::new(w), vec![Hit::SKY; w], ProjectedRow::new(w));
                match gray {
                    Some(gray) => {
                        // Each row rounded as it is rendered: the float image is never stored.
                        let mut rounded = std::mem::replace(gray, GrayImage::new(0, 0)).reuse(w, h);
                        rounded
                            .as_mut_slice()
                            .par_chunks_mut(w)
                            .zip(truth_rows)
                            .enumerate()
                            .for_each_init(
                                || (buffers(), vec![0.0f32; w]),
                                |(buffers, row), (y, (gray_out, truth_row))| {
                                    row_with_truth(buffers, y, row, truth_row);
                                    crate::scene::gray_row(row, gray_out);
                                },
                            );
                        *gray = rounded;
                    }
                    None => {
                        out.as_mut_slice()
                            .par_chunks_mut(w)
                            .zip(truth_rows)
                            .enumerate()
                            .for_each_init(buffers, |buffers, (y, (row, truth_row))| {
                                row_with_truth(buffers, y, row, truth_row);
                            });
                    }
                }
            }
            return Some(PairTruth {
                flow,
                depth: Some(depth),
                ttc: Some(ttc),
                obstacle_ids: Some(ids),
            });
        }
        // The per-pixel truth below builds its own planes.
        drop(spare);
        out.as_mut_slice().par_chunks_mut(w).enumerate().for_each_init(
            TileCursor::default,
            |cursor, (y, row)| {
                let mut groups: Vec<(u32, u32, usize)> = Vec::with_capacity(offsets.len());
                // Vertical slopes of the samples' rows and of the centre row.
                let slopes: Vec<f64> = offsets
                    .iter()
                    .chain(std::iter::once(&(0.0, 0.0)))
                    .map(|&(_, oy)| down_per_v * ((y as f64 + oy - cam.cy) / cam.fy))
                    .collect();
                let mut rays: Vec<(Vector3<f64>, Hit)> = Vec::with_capacity(offsets.len() + 1);
                for (x, px) in row.iter_mut().enumerate() {
                    rays.clear();
                    match &columns {
                        Some(c) => {
                            for (&slot, &slope) in slot_of.iter().zip(&slopes) {
                                let column = x * slots + slot;
                                let base = &bases[column];
                                let d = Vector3::new(base.x, base.y, base.z + slope);
                                rays.push((d, c.trace(&self.world, &origin, column, &d)));
                            }
                        }
                        None => {
                            for &(ox, oy) in offsets.iter().chain(std::iter::once(&(0.0, 0.0))) {
                                let d = pose.ray_world(cam, x as f64 + ox, y as f64 + oy);
                                rays.push((d, index.trace(&self.world, &d)));
                            }
                        }
                    }
                    *px = self.shade_pixel(&view, &rays, &mut groups, cursor);
                }
            },
        );
        round_into(out, gray);
        truth.map(|(to, state)| self.pair_truth(cam, pose, to, state))
    }

    /// [`Scene::pair_truth`]; with `skip_clear` false every pixel runs the occlusion query
    /// (no [`ColumnClear`] shortcuts): the plain reference of the shortcuts.
    fn pair_truth_with(
        &self,
        cam: &Intrinsics,
        from: &CameraPose,
        to: &CameraPose,
        state: &BodyState,
        skip_clear: bool,
    ) -> PairTruth {
        let index_from = AzimuthIndex::new(&self.world, &from.position);
        let index_to = AzimuthIndex::new(&self.world, &to.position);
        let columns = column_index(
            &self.world,
            &index_from,
            cam,
            from,
            (0..cam.width).map(|x| x as f64),
        );
        let bases: Vec<Vector3<f64>> = match &columns {
            Some(_) => (0..cam.width)
                .map(|x| from.ray_world(cam, x as f64, cam.cy))
                .collect(),
            None => Vec::new(),
        };
        let down_per_v = from.rotation[(2, 1)];
        let (w, h) = (cam.width, cam.height);
        let pair = PairContext {
            cam: *cam,
            motion: PairMotion::new(cam, from, to, &index_to),
            vz: (from.rotation.transpose() * state.velocity_world()).z,
            clear: match &columns {
                Some(spans) if skip_clear => bases
                    .iter()
                    .enumerate()
                    .map(|(x, b)| self.column_clear(cam, from, &index_to, b, spans.sides(x)))
                    .collect(),
                _ => vec![ColumnClear::default(); bases.len()],
            },
        };
        let mut pixels = vec![PixelTruth::default(); w * h];
        pixels.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
            let slope = down_per_v * ((y as f64 - cam.cy) / cam.fy);
            for (x, px) in row.iter_mut().enumerate() {
                let (xf, yf) = (x as f64, y as f64);
                let (d, hit) = match &columns {
                    Some(c) => {
                        let base = &bases[x];
                        let d = Vector3::new(base.x, base.y, base.z + slope);
                        (d, c.trace(&self.world, &from.position, x, &d))
                    }
                    None => {
                        let d = from.ray_world(cam, xf, yf);
                        (d, index_from.trace(&self.world, &d))
                    }
                };
                let clear = pair.clear.get(x).copied().unwrap_or_default();
                *px = self.pixel_truth(&pair, &d, &hit, xf, yf, clear);
            }
        });
        pair_truth_of(&pixels, w, h)
    }

    /// [`Self::render_level_row`] for the sample count of `view`.
    #[inline(always)]
    fn render_level_row_n(
        &self,
        view: &PixelView,
        level: &LevelRays,
        y: usize,
        row: &mut [f32],
        scratch: &mut RowScratch,
        centre_hits: Option<&mut [Hit]>,
    ) {
        match view.samples {
            1 => self.render_level_row::<1>(view, level, y, row, scratch, centre_hits),
            4 => self.render_level_row::<4>(view, level, y, row, scratch, centre_hits),
            9 => self.render_level_row::<9>(view, level, y, row, scratch, centre_hits),
            _ => self.render_level_row::<16>(view, level, y, row, scratch, centre_hits),
        }
    }

    /// [`ColumnClear`] of the column whose centre rays from `from` have the horizontal part of
    /// `base` (its ray through the principal row).
    fn column_clear(
        &self,
        cam: &Intrinsics,
        from: &CameraPose,
        index_to: &AzimuthIndex,
        base: &Vector3<f64>,
        sides: impl Iterator<Item = (u32, f64)>,
    ) -> ColumnClear {
        let sky = index_to.unblocked_slopes(&self.world, base.x, base.y);
        let o = &from.position;
        let down_per_v = from.rotation[(2, 1)];
        // The column's ground points are o + t (base + slope e_down) for t from the steepest
        // row's on: their azimuth from the t+1 camera runs monotonically from that point's to
        // the column's own direction (t to infinity).
        let steepest = [0.0, cam.height.saturating_sub(1) as f64]
            .map(|y| base.z + down_per_v * ((y - cam.cy) / cam.fy))
            .into_iter()
            .fold(f64::NEG_INFINITY, f64::max);
        let ground_r2 = if self.world.ground && o.z < 0.0 && steepest > 0.0 {
            let t = -o.z / steepest;
            let p = index_to.origin();
            let near = (o.x + base.x * t - p.x, o.y + base.y * t - p.y);
            let r = index_to.clear_radius(near, (base.x, base.y)) * (1.0 - 1e-9);
            if r.is_finite() { r * r } else { f64::INFINITY }
        } else {
            0.0
        };
        // The column's side hits of solid i are at the fixed ray parameter t: one horizontal
        // position for all of them (`project_row`'s arithmetic).
        let mut clear_sides = [NO_SOLID; CLEAR_SIDES];
        let shown = sides.filter(|&(index, t)| {
            let point = (o.x + base.x * t, o.y + base.y * t);
            index_to.side_point_clear(&self.world, index, point)
        });
        for (slot, (index, _)) in clear_sides.iter_mut().zip(shown) {
            *slot = index;
        }
        ColumnClear {
            sky,
            ground_r2,
            sides: clear_sides,
        }
    }

    /// The truth of one pixel centre from its ray `d` and hit at t ([`Scene::pair_truth`]).
    #[inline(always)]
    fn pixel_truth(
        &self,
        pair: &PairContext,
        d: &Vector3<f64>,
        hit: &Hit,
        x: f64,
        y: f64,
        clear: ColumnClear,
    ) -> PixelTruth {
        self.pixel_truth_with_flow(
            pair,
            hit,
            self.flow_of(&pair.cam, &pair.motion, d, hit, x, y, clear),
        )
    }

    /// [`Self::pixel_truth`] with the flow computed.
    #[inline(always)]
    fn pixel_truth_with_flow(&self, pair: &PairContext, hit: &Hit, flow: Option<(f32, f32)>) -> PixelTruth {
        PixelTruth {
            flow,
            depth: hit.t as f32,
            ttc: if hit.t.is_finite() && pair.vz > 0.0 {
                (hit.t / pair.vz) as f32
            } else {
                f32::INFINITY
            },
            id: self.id_of(hit),
        }
    }
}

impl Scene for FrontalScene {
    fn render(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: &mut ImageF32) {
        self.render_with(cam, pose, samples, out, None, RenderPath::Columns, None, None);
    }

    fn render_with_truth(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        next: Option<&CameraPose>,
        state: &BodyState,
        samples: usize,
        out: &mut ImageF32,
    ) -> Option<PairTruth> {
        self.render_with_truth_reusing(cam, pose, next, state, samples, out, None)
    }

    fn render_with_truth_reusing(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        next: Option<&CameraPose>,
        state: &BodyState,
        samples: usize,
        out: &mut ImageF32,
        spare: Option<PairTruth>,
    ) -> Option<PairTruth> {
        self.render_with(
            cam,
            pose,
            samples,
            out,
            None,
            RenderPath::Columns,
            next.map(|to| (to, state)),
            spare,
        )
    }

    /// The level camera's one pass rounds each row to 8 bits as it renders it (the image is
    /// never stored as floats; `scratch` is left unused); the other paths render into
    /// `scratch` and convert it.
    fn render_gray_with_truth_reusing(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        next: Option<&CameraPose>,
        state: &BodyState,
        samples: usize,
        gray: &mut GrayImage,
        scratch: &mut ImageF32,
        spare: Option<PairTruth>,
    ) -> Option<PairTruth> {
        self.render_with(
            cam,
            pose,
            samples,
            scratch,
            Some(gray),
            RenderPath::Columns,
            next.map(|to| (to, state)),
            spare,
        )
    }

    /// Every path writes each pixel of the image (the level rows and the per-ray loop alike).
    fn render_overwrites_every_pixel(&self) -> bool {
        true
    }

    fn pair_truth(
        &self,
        cam: &Intrinsics,
        from: &CameraPose,
        to: &CameraPose,
        state: &BodyState,
    ) -> PairTruth {
        self.pair_truth_with(cam, from, to, state, true)
    }

    fn annotate(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        next: Option<&CameraPose>,
        state: &BodyState,
        truth: &mut FrameTruth,
    ) {
        truth.ttc_s = self.ttc_at_principal_point(cam, pose, state);
        truth.obstacles = obstacles::obstacle_truths(&self.world, &self.ids, pose, next, state);
    }
}

impl FrontalScene {
    /// Forward flow of one pixel centre, `None` when the point leaves the view or is occluded.
    /// `clear` bounds, for the ray's column, the sky rays and the ground points that no solid
    /// hides from the t+1 camera ([`ColumnClear`]).
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn flow_of(
        &self,
        cam: &Intrinsics,
        motion: &PairMotion,
        d: &Vector3<f64>,
        hit: &Hit,
        x: f64,
        y: f64,
        clear: ColumnClear,
    ) -> Option<(f32, f32)> {
        let projected = project_to_next(cam, motion, d, hit.t, x, y);
        self.flow_if_visible(motion, d, hit, &projected, clear)
    }

    /// The flow of a pixel projected by [`project_to_next`], `None` when it leaves the view or
    /// is occluded at t+1.
    #[inline(always)]
    fn flow_if_visible(
        &self,
        motion: &PairMotion,
        d: &Vector3<f64>,
        hit: &Hit,
        projected: &Projected,
        clear: ColumnClear,
    ) -> Option<(f32, f32)> {
        if !projected.in_view {
            return None;
        }
        let sky = !hit.t.is_finite();
        let o = &motion.to.position;
        let relative = &projected.relative;
        // Visible when no solid lies between the t+1 camera and P (the re-traced ray meets P
        // itself); the sky is seen along the same direction from the t+1 camera.
        let visible = if sky {
            let ground = self.world.ground && d.z > 0.0 && o.z < 0.0;
            let clear = clear.sky.is_some_and(|(lo, hi)| d.z < lo || d.z > hi);
            !ground && (clear || self.visible_by_query(motion, d, hit, projected))
        } else {
            let ground_clear = matches!(hit.target, HitTarget::Ground)
                && relative.x * relative.x + relative.y * relative.y < clear.ground_r2;
            ground_clear || clear.clears_side(hit) || self.visible_by_query(motion, d, hit, projected)
        };
        visible.then_some(projected.flow)
    }

    /// The occlusion query of [`Self::flow_if_visible`]: whether no solid lies between the t+1
    /// camera and the pixel's point (for the sky, along its direction).
    #[inline(always)]
    fn visible_by_query(
        &self,
        motion: &PairMotion,
        d: &Vector3<f64>,
        hit: &Hit,
        projected: &Projected,
    ) -> bool {
        if hit.t.is_finite() {
            let qz = projected.qz;
            let towards = projected.relative * (1.0 / qz);
            !motion
                .index_to
                .solid_before(&self.world, &towards, qz * (1.0 - OCCLUSION_REL_TOL))
        } else {
            !motion.index_to.solid_before(&self.world, d, f64::INFINITY)
        }
    }
}

/// A pixel centre's point carried to the t+1 camera (see [`project_to_next`]).
#[derive(Clone, Copy, Debug, Default)]
struct Projected {
    /// P minus the t+1 camera position (world axes).
    relative: Vector3<f64>,
    /// Depth of P (or, for the sky, of its direction) in the t+1 camera.
    qz: f64,
    /// The flow vector if P is visible.
    flow: (f32, f32),
    /// Whether P projects in front of the t+1 camera inside the pixel-centre rectangle.
    in_view: bool,
}

/// The point seen at pixel (x, y) along `d` at `t` (the sky at infinite t: its direction)
/// projected into the t+1 camera: the branch-free half of the flow, so a row of it runs as a
/// tight loop.
#[inline(always)]
fn project_to_next(
    cam: &Intrinsics,
    motion: &PairMotion,
    d: &Vector3<f64>,
    t: f64,
    x: f64,
    y: f64,
) -> Projected {
    let sky = !t.is_finite();
    let o = &motion.to.position;
    let relative = motion.from.position + d * t - o;
    let q = motion.to_rotation_t * if sky { *d } else { relative };
    // `Intrinsics::project` and `Intrinsics::contains`, with the view's ends computed once.
    let (x1, y1) = (cam.cx + cam.fx * q.x / q.z, cam.cy + cam.fy * q.y / q.z);
    let (x_end, y_end) = motion.view_end;
    Projected {
        relative,
        qz: q.z,
        flow: ((x1 - x) as f32, (y1 - y) as f32),
        in_view: q.z > 0.0 && x1 >= -0.5 && y1 >= -0.5 && x1 < x_end && y1 < y_end,
    }
}

/// [`project_to_next`] for a row of pixel centres, as structure-of-arrays planes.
struct ProjectedRow {
    /// Input: the ray parameter of each pixel's hit.
    t: Vec<f64>,
    /// Input for [`RowTruth`]: whether the hit is the ground.
    ground: Vec<bool>,
    /// Output of [`RowTruth`]: the pixels left to the occlusion query.
    query: Vec<bool>,
    relative: [Vec<f64>; 3],
    qz: Vec<f64>,
    flow: [Vec<f32>; 2],
    in_view: Vec<bool>,
}

impl ProjectedRow {
    fn new(w: usize) -> Self {
        Self {
            t: vec![0.0; w],
            ground: vec![false; w],
            query: vec![false; w],
            relative: std::array::from_fn(|_| vec![0.0; w]),
            qz: vec![0.0; w],
            flow: std::array::from_fn(|_| vec![0.0; w]),
            in_view: vec![false; w],
        }
    }

    #[inline(always)]
    fn get(&self, x: usize) -> Projected {
        Projected {
            relative: Vector3::new(self.relative[0][x], self.relative[1][x], self.relative[2][x]),
            qz: self.qz[x],
            flow: (self.flow[0][x], self.flow[1][x]),
            in_view: self.in_view[x],
        }
    }
}

/// The row kernel of [`project_to_next`] (the rays of a level camera's row: the columns'
/// directions `bases` plus `slope` down), dispatched to the CPU's widest vectors.
struct ProjectRow<'a> {
    cam: &'a Intrinsics,
    motion: &'a PairMotion<'a>,
    bases: &'a [Vec<f64>; 3],
    slope: f64,
    y: f64,
    row: &'a mut ProjectedRow,
    /// With it, the row's truth planes are written too (see [`RowTruth`]).
    truth: Option<RowTruth<'a>>,
}

/// The truth a row of [`project_row`] writes: depth and TTC (as
/// [`FrontalScene::pixel_truth_with_flow`] computes them), and the flow of the pixels that
/// [`FrontalScene::flow_if_visible`] finds visible or hidden without an occlusion query (out of
/// view; the sky behind the ground or in a column's unblocked slopes; ground points inside
/// their column's clear radius). `query` marks the pixels left to the occlusion query, whose
/// flow it writes zero and invalid (the query overwrites the visible ones).
struct RowTruth<'a> {
    /// The camera's velocity along its optical axis at t.
    vz: f64,
    /// Whether a descending ray from the t+1 camera meets the ground.
    ground_below: bool,
    /// Per pixel: whether its centre ray met the ground.
    ground: &'a [bool],
    clear: &'a ClearPlanes,
    depth: &'a mut [f32],
    ttc: &'a mut [f32],
    flow_u: &'a mut [f32],
    flow_v: &'a mut [f32],
    valid: &'a mut [bool],
    query: &'a mut [bool],
}

/// [`ColumnClear`] of each column as planes: the sky's unblocked slopes below `sky_lo` or
/// above `sky_hi` (an empty condition, -inf and +inf, when not derived), the ground's clear
/// squared radius.
struct ClearPlanes {
    sky_lo: Vec<f64>,
    sky_hi: Vec<f64>,
    ground_r2: Vec<f64>,
}

impl ClearPlanes {
    fn new(clear: &[ColumnClear]) -> Self {
        let sky = |c: &ColumnClear| c.sky.unwrap_or((f64::NEG_INFINITY, f64::INFINITY));
        Self {
            sky_lo: clear.iter().map(|c| sky(c).0).collect(),
            sky_hi: clear.iter().map(|c| sky(c).1).collect(),
            ground_r2: clear.iter().map(|c| c.ground_r2).collect(),
        }
    }
}

impl pulp::WithSimd for ProjectRow<'_> {
    type Output = ();

    #[inline(always)]
    fn with_simd<S: pulp::Simd>(self, _simd: S) {
        project_row(self);
    }
}

/// [`project_to_next`] with the vector operations written out per component in nalgebra's
/// order (so the values are the same, bit for bit), over plain arrays the compiler vectorises.
#[inline(always)]
fn project_row(k: ProjectRow<'_>) {
    let w = k.row.t.len();
    let (cam, m) = (k.cam, k.motion);
    // Every constant in a local, so the loop body reads only the planes.
    let (fx, fy, cx, cy) = (cam.fx, cam.fy, cam.cx, cam.cy);
    let [fx0, fy0, fz0] = [m.from.position.x, m.from.position.y, m.from.position.z];
    let [ox, oy, oz] = [m.to.position.x, m.to.position.y, m.to.position.z];
    let r = &m.to_rotation_t;
    let [r00, r01, r02, r10, r11, r12, r20, r21, r22] = [
        r[(0, 0)],
        r[(0, 1)],
        r[(0, 2)],
        r[(1, 0)],
        r[(1, 1)],
        r[(1, 2)],
        r[(2, 0)],
        r[(2, 1)],
        r[(2, 2)],
    ];
    let (x_end, y_end) = m.view_end;
    let (slope, y) = (k.slope, k.y);
    let (bx, by, bz) = (&k.bases[0][..w], &k.bases[1][..w], &k.bases[2][..w]);
    let row = &mut *k.row;
    let t = &row.t[..w];
    let [rx, ry, rz] = &mut row.relative;
    let (rx, ry, rz) = (&mut rx[..w], &mut ry[..w], &mut rz[..w]);
    let qz_out = &mut row.qz[..w];
    let [fu, fv] = &mut row.flow;
    let (fu, fv) = (&mut fu[..w], &mut fv[..w]);
    let in_view = &mut row.in_view[..w];
    for x in 0..w {
        let (dx, dy, dz) = (bx[x], by[x], bz[x] + slope);
        let tx = t[x];
        let sky = !tx.is_finite();
        let (px, py, pz) = ((fx0 + dx * tx) - ox, (fy0 + dy * tx) - oy, (fz0 + dz * tx) - oz);
        let vx = if sky { dx } else { px };
        let vy = if sky { dy } else { py };
        let vz = if sky { dz } else { pz };
        let q0 = r00 * vx + r01 * vy + r02 * vz;
        let q1 = r10 * vx + r11 * vy + r12 * vz;
        let q2 = r20 * vx + r21 * vy + r22 * vz;
        let (x1, y1) = (cx + fx * q0 / q2, cy + fy * q1 / q2);
        rx[x] = px;
        ry[x] = py;
        rz[x] = pz;
        qz_out[x] = q2;
        fu[x] = (x1 - x as f64) as f32;
        fv[x] = (y1 - y) as f32;
        in_view[x] = q2 > 0.0 && x1 >= -0.5 && y1 >= -0.5 && x1 < x_end && y1 < y_end;
    }
    let Some(truth) = k.truth else {
        return;
    };
    let (depth, ttc) = (&mut truth.depth[..w], &mut truth.ttc[..w]);
    let (flow_u, flow_v) = (&mut truth.flow_u[..w], &mut truth.flow_v[..w]);
    let (valid, query, ground) = (&mut truth.valid[..w], &mut truth.query[..w], &truth.ground[..w]);
    let c = truth.clear;
    let (sky_lo, sky_hi, ground_r2) = (&c.sky_lo[..w], &c.sky_hi[..w], &c.ground_r2[..w]);
    let (vz, ground_below) = (truth.vz, truth.ground_below);
    let closing = vz > 0.0;
    for x in 0..w {
        let tx = t[x];
        depth[x] = tx as f32;
        ttc[x] = if tx.is_finite() & closing {
            (tx / vz) as f32
        } else {
            f32::INFINITY
        };
        // `FrontalScene::flow_if_visible` without its occlusion query.
        let sky = !tx.is_finite();
        let dz = bz[x] + slope;
        let sky_hidden = ground_below & (dz > 0.0);
        let sky_clear = (dz < sky_lo[x]) | (dz > sky_hi[x]);
        let ground_clear = ground[x] & (rx[x] * rx[x] + ry[x] * ry[x] < ground_r2[x]);
        let shown = in_view[x] & ((sky & !sky_hidden & sky_clear) | (!sky & ground_clear));
        query[x] = in_view[x] & !shown & !(sky & sky_hidden);
        // `FlowField::set`: a non-finite vector is invalid.
        let ok = shown & fu[x].is_finite() & fv[x].is_finite();
        valid[x] = ok;
        flow_u[x] = if ok { fu[x] } else { 0.0 };
        flow_v[x] = if ok { fv[x] } else { 0.0 };
    }
}

/// The two camera poses of a truth pair, with what every pixel's flow needs of them.
struct PairMotion<'a> {
    from: &'a CameraPose,
    to: &'a CameraPose,
    to_rotation_t: nalgebra::Matrix3<f64>,
    index_to: &'a AzimuthIndex,
    /// The exclusive ends of the pixel-centre rectangle (see `Intrinsics::contains`).
    view_end: (f64, f64),
}

impl<'a> PairMotion<'a> {
    fn new(cam: &Intrinsics, from: &'a CameraPose, to: &'a CameraPose, index_to: &'a AzimuthIndex) -> Self {
        Self {
            from,
            to,
            to_rotation_t: to.rotation.transpose(),
            index_to,
            view_end: (cam.width as f64 - 0.5, cam.height as f64 - 0.5),
        }
    }
}

/// What every pixel's truth needs in the image's pass (see [`FrontalScene::render_with`]).
struct PairContext<'a> {
    cam: Intrinsics,
    motion: PairMotion<'a>,
    /// The camera's velocity along its optical axis at t.
    vz: f64,
    /// Per column, what no solid hides from the t+1 camera.
    clear: Vec<ColumnClear>,
}

/// For one image column at t, what no solid hides from the t+1 camera, so the occlusion query
/// (which would pass) is skipped: sky rays with slopes outside `sky`
/// ([`AzimuthIndex::unblocked_slopes`]), and ground points at a squared horizontal distance
/// from the t+1 camera below `ground_r2` ([`AzimuthIndex::clear_radius`] over the directions of
/// the column's ground points, shrunk by a relative 1e-9 against rounding), and side hits of
/// the solids in `sides` ([`AzimuthIndex::side_point_clear`]; up to [`CLEAR_SIDES`] of the
/// column's nearest, [`NO_SOLID`] filling the rest).
#[derive(Clone, Copy, Debug)]
struct ColumnClear {
    sky: Option<(f64, f64)>,
    ground_r2: f64,
    sides: [u32; CLEAR_SIDES],
}

/// How many solids' side hits a [`ColumnClear`] can clear.
const CLEAR_SIDES: usize = 4;
/// An unused entry of [`ColumnClear::sides`].
const NO_SOLID: u32 = u32::MAX;

impl Default for ColumnClear {
    /// No shortcut: every pixel runs the occlusion query.
    fn default() -> Self {
        Self {
            sky: None,
            ground_r2: 0.0,
            sides: [NO_SOLID; CLEAR_SIDES],
        }
    }
}

impl ColumnClear {
    /// Whether the side hit `hit` is one the column clears.
    #[inline(always)]
    fn clears_side(&self, hit: &Hit) -> bool {
        matches!(hit.target, HitTarget::Solid { index, entry: geometry::Entry::CylinderSide }
            if self.sides.contains(&index))
    }
}

/// The per-job row buffers of the level camera's one pass: the row's scratch, its centre hits
/// and their projection to t+1.
type RowBuffers = (RowScratch, Vec<Hit>, ProjectedRow);

/// One row of the truth planes: flow u, v and validity, depth, TTC, obstacle ids.
type TruthRow<'a> = (
    (
        (((&'a mut [f32], &'a mut [f32]), &'a mut [bool]), &'a mut [f32]),
        &'a mut [f32],
    ),
    &'a mut [u16],
);

/// With `gray`, `image` rounded to 8 bits into it (resized) as the stream rounds it.
fn round_into(image: &ImageF32, gray: Option<&mut GrayImage>) {
    if let Some(gray) = gray {
        let buffer = std::mem::replace(gray, GrayImage::new(0, 0));
        *gray = crate::scene::to_gray_by_rows_into(image, buffer);
    }
}

/// The truth planes of a `w` by `h` pair in the buffers of `spare` (an earlier pair's truth,
/// any size) where it has them, else new: flow, depth, TTC and obstacle ids, holding whatever
/// they held (the caller writes every value).
fn recycled_truth(spare: Option<PairTruth>, w: usize, h: usize) -> (FlowField, DepthMap, ImageF32, Vec<u16>) {
    let PairTruth {
        flow,
        depth,
        ttc,
        obstacle_ids,
    } = spare.unwrap_or_else(|| PairTruth {
        flow: FlowField::new(0, 0),
        depth: None,
        ttc: None,
        obstacle_ids: None,
    });
    let mut ids = obstacle_ids.unwrap_or_default();
    ids.resize(w * h, 0);
    (
        flow.reuse(w, h),
        depth.map_or_else(|| DepthMap::new(w, h), |d| d.reuse(w, h)),
        ttc.map_or_else(|| ImageF32::new(w, h), |t| t.reuse(w, h)),
        ids,
    )
}

/// The truth planes of per-pixel truths (row-major, `w` by `h`): the plain path's
/// ([`FrontalScene::pair_truth_with`]); the level camera's one pass writes the planes from its
/// rows directly.
fn pair_truth_of(pixels: &[PixelTruth], w: usize, h: usize) -> PairTruth {
    let n = pixels.len();
    let mut flow = FlowField::new(w, h);
    let (mut depth, mut ttc, mut ids) = (vec![0.0f32; n], vec![0.0f32; n], vec![0u16; n]);
    let planes = depth
        .chunks_exact_mut(w)
        .zip(ttc.chunks_exact_mut(w))
        .zip(ids.chunks_exact_mut(w));
    for (y, (row, ((depth, ttc), ids))) in pixels.chunks_exact(w).zip(planes).enumerate() {
        for (x, (p, ((depth, ttc), id))) in row
            .iter()
            .zip(depth.iter_mut().zip(ttc.iter_mut()).zip(ids.iter_mut()))
            .enumerate()
        {
            if let Some((u, v)) = p.flow {
                flow.set(x, y, u, v);
            }
            *depth = p.depth;
            *ttc = p.ttc;
            *id = p.id;
        }
    }
    PairTruth {
        flow,
        depth: DepthMap::from_vec(w, h, depth).ok(),
        ttc: ImageF32::from_vec(w, h, ttc).ok(),
        obstacle_ids: Some(ids),
    }
}

/// The truth of one pixel centre.
#[derive(Clone, Copy, Debug, Default)]
struct PixelTruth {
    flow: Option<(f32, f32)>,
    depth: f32,
    ttc: f32,
    id: u16,
}

/// Builds a frontal sequence from a validated scenario.
pub fn build(s: &Scenario) -> Result<SceneSequence, GenError> {
    let scene = FrontalScene::from_scenario(s)?;
    let motion = motion::motion_from_scenario(s)?;
    let intrinsics = Intrinsics::from_hfov(s.width, s.height, s.hfov_deg)?;
    let info = SequenceInfo {
        scene: s.scene.name().to_string(),
        intrinsics,
        fps: s.fps,
        frames: s.frames,
        seed: s.seed,
        degradations: s.degradations.clone(),
    };
    Ok(SceneSequence::new(
        info,
        Box::new(scene),
        motion,
        CameraMount::Forward,
        s.samples,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use datasets::SceneKind;

    /// Frames t and t+1 of a scene with lateral and vertical motion (and, with `rates`, yaw
    /// and a little pitch, so the camera is not level and the general path runs).
    fn pair_of(
        kind: SceneKind,
        samples: usize,
        rates: bool,
    ) -> (FrontalScene, Intrinsics, [CameraPose; 2], BodyState) {
        let mut s = Scenario {
            width: 96,
            height: 64,
            samples,
            frames: 3,
            lateral_mps: 0.4,
            vertical_mps: 0.1,
            ..Scenario::for_scene(kind)
        };
        if rates {
            s.yaw_rate_dps = 6.0;
            s.pitch_rate_dps = 3.0;
        }
        let seq = build(&s).unwrap();
        let scene = FrontalScene::from_scenario(&s).unwrap();
        let (state, from) = seq.pose_of_frame(1);
        let (_, to) = seq.pose_of_frame(2);
        (scene, seq.sequence_info().intrinsics, [from, to], state)
    }

    /// The one-pass image and truth equal `render` followed by `pair_truth`, bit for bit, for
    /// level cameras (the fused path) and tilted ones (the fallback), at several sample counts.
    #[test]
    fn image_and_truth_in_one_pass_equal_the_separate_passes() {
        let mut fused_runs = 0;
        for (kind, samples, rates) in [
            (SceneKind::Trees, 4, false),
            (SceneKind::Trees, 9, false),
            (SceneKind::Trees, 1, false),
            (SceneKind::Course, 4, false),
            (SceneKind::Wall, 4, false),
            (SceneKind::Pole, 3, false),
            (SceneKind::Trees, 4, true),
        ] {
            let (scene, cam, [from, to], state) = pair_of(kind, samples, rates);
            let mut image = ImageF32::new(cam.width, cam.height);
            scene.render(&cam, &from, samples, &mut image);
            let truth = scene.pair_truth(&cam, &from, &to, &state);
            let mut image_fused = ImageF32::new(cam.width, cam.height);
            let truth_fused = scene
                .render_with_truth(&cam, &from, Some(&to), &state, samples, &mut image_fused)
                .unwrap();
            let bits = |im: &ImageF32| im.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&image), bits(&image_fused), "{kind} {samples}");
            assert_eq!(truth, truth_fused, "{kind} {samples}");
            // The truth is not trivial: valid and invalid vectors, obstacles in view.
            let valid = (0..cam.height)
                .flat_map(|y| (0..cam.width).map(move |x| (x, y)))
                .filter(|&(x, y)| truth.flow.get(x, y).is_some())
                .count();
            assert!(
                valid > 100 && valid < cam.width * cam.height,
                "{kind}: {valid} valid"
            );
            fused_runs += usize::from(!rates && matches!(samples, 1 | 4 | 9 | 16));
            // The last frame has no pair.
            assert!(
                scene
                    .render_with_truth(&cam, &from, None, &state, samples, &mut image_fused)
                    .is_none()
            );
            assert_eq!(bits(&image), bits(&image_fused));
        }
        assert_eq!(fused_runs, 5);
    }

    /// Rendering into dirty recycled buffers (another frame's values, then garbage; larger and
    /// smaller than the camera) gives the fresh render's image and truth, bit for bit: every
    /// pixel of the image and every truth value is written, on the fused and fallback paths.
    #[test]
    fn recycled_buffers_give_the_fresh_render() {
        for (kind, samples, rates) in [
            (SceneKind::Trees, 4, false),
            (SceneKind::Course, 9, false),
            (SceneKind::Pole, 3, false),
            (SceneKind::Trees, 4, true),
        ] {
            let (scene, cam, [from, to], state) = pair_of(kind, samples, rates);
            assert!(scene.render_overwrites_every_pixel());
            let (w, h) = (cam.width, cam.height);
            let mut want_image = ImageF32::new(w, h);
            let want = scene.render_with_truth(&cam, &from, Some(&to), &state, samples, &mut want_image);
            let bits = |im: &ImageF32| im.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>();
            for (dw, dh) in [(w + 7, h + 3), (w / 2, h - 5)] {
                // Garbage no render produces: a value left unwritten shows.
                let dirty = |v: f32| ImageF32::from_vec(dw, dh, vec![v; dw * dh]).unwrap();
                let spare = PairTruth {
                    flow: FlowField::uniform(dw, dh, 123.0, -45.0),
                    depth: Some(DepthMap::from_vec(dw, dh, vec![-7.0; dw * dh]).unwrap()),
                    ttc: Some(dirty(-9.0)),
                    obstacle_ids: Some(vec![999; dw * dh]),
                };
                let mut image = dirty(-1.0).reuse(w, h);
                let got = scene.render_with_truth_reusing(
                    &cam,
                    &from,
                    Some(&to),
                    &state,
                    samples,
                    &mut image,
                    Some(spare),
                );
                assert_eq!(bits(&image), bits(&want_image), "{kind} {samples} {dw}x{dh}");
                assert_eq!(got, want, "{kind} {samples} {dw}x{dh}");
            }
            // Recycling a real frame's truth: the later pair rendered into the earlier's buffers.
            let mut image = want_image.clone();
            let again =
                scene.render_with_truth_reusing(&cam, &to, Some(&from), &state, samples, &mut image, want);
            let mut fresh_image = ImageF32::new(w, h);
            let fresh = scene.render_with_truth(&cam, &to, Some(&from), &state, samples, &mut fresh_image);
            assert_ne!(bits(&fresh_image), bits(&want_image), "{kind}: the frames differ");
            assert_eq!(bits(&image), bits(&fresh_image), "{kind} {samples}");
            assert_eq!(again, fresh, "{kind} {samples}");
        }
    }

    /// The 8-bit render (rows rounded as they are rendered on the one pass) equals the float
    /// render rounded by the stream's conversion, with its truth, into dirty buffers of another
    /// size, on the fused and fallback paths.
    #[test]
    fn gray_render_equals_the_rounded_float_render() {
        for (kind, samples, rates) in [
            (SceneKind::Trees, 4, false),
            (SceneKind::Course, 1, false),
            (SceneKind::Pole, 3, false),
            (SceneKind::Trees, 4, true),
        ] {
            let (scene, cam, [from, to], state) = pair_of(kind, samples, rates);
            let (w, h) = (cam.width, cam.height);
            let mut image = ImageF32::new(w, h);
            let want = scene.render_with_truth(&cam, &from, Some(&to), &state, samples, &mut image);
            let want_gray = crate::scene::to_gray_by_rows(&image);
            // Not flat: many grey levels.
            let mut levels = want_gray.as_slice().to_vec();
            levels.sort_unstable();
            levels.dedup();
            assert!(levels.len() > 20, "{kind}: {} levels", levels.len());
            for next in [Some(&to), None] {
                let mut gray = GrayImage::from_vec(w + 3, h, vec![77; (w + 3) * h]).unwrap();
                let mut scratch = ImageF32::from_vec(w, h, vec![-3.0; w * h]).unwrap();
                let got = scene.render_gray_with_truth_reusing(
                    &cam,
                    &from,
                    next,
                    &state,
                    samples,
                    &mut gray,
                    &mut scratch,
                    None,
                );
                assert_eq!(gray, want_gray, "{kind} {samples}");
                assert_eq!(got, next.and(want.clone()), "{kind} {samples}");
            }
        }
    }

    /// Shading all-ground and all-sky pixels from the row planes gives the pixel-by-pixel
    /// shading's image and truth, bit for bit, and such pixels are most of a trees frame.
    #[test]
    fn row_plane_shading_equals_pixel_shading() {
        for (kind, samples) in [
            (SceneKind::Trees, 4),
            (SceneKind::Trees, 1),
            (SceneKind::Course, 9),
        ] {
            let (scene, cam, [from, to], state) = pair_of(kind, samples, false);
            let render = |path| {
                let mut image = ImageF32::new(cam.width, cam.height);
                let truth = scene.render_with(
                    &cam,
                    &from,
                    samples,
                    &mut image,
                    None,
                    path,
                    Some((&to, &state)),
                    None,
                );
                (
                    image.as_slice().iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                    truth,
                )
            };
            let (fast, plain) = (
                render(RenderPath::Columns),
                render(RenderPath::ColumnsPixelShading),
            );
            assert_eq!(fast.0, plain.0, "{kind} {samples}");
            assert_eq!(fast.1, plain.1, "{kind} {samples}");
            // Sky and ground both present.
            let truth = fast.1.unwrap();
            let depth = truth.depth.unwrap();
            let sky = depth.as_slice().iter().filter(|d| d.is_infinite()).count();
            let n = cam.width * cam.height;
            assert!(sky > n / 10 && sky < n * 9 / 10, "{kind}: {sky} sky pixels");
        }
    }

    /// The row projection kernel, dispatched to the CPU's vectors and called plainly, equals
    /// [`project_to_next`] pixel by pixel, bit for bit (sky, ground and trunk pixels, some
    /// leaving the view).
    #[test]
    fn row_projection_equals_the_pixel_projection() {
        let (scene, cam, [from, to], _) = pair_of(SceneKind::Trees, 1, false);
        let index_from = AzimuthIndex::new(&scene.world, &from.position);
        let index_to = AzimuthIndex::new(&scene.world, &to.position);
        let motion = PairMotion::new(&cam, &from, &to, &index_to);
        let w = cam.width;
        let bases: Vec<Vector3<f64>> = (0..w).map(|x| from.ray_world(&cam, x as f64, cam.cy)).collect();
        let soa = [0, 1, 2].map(|k| bases.iter().map(|b| b[k]).collect::<Vec<f64>>());
        let bits = |p: &Projected| {
            (
                [p.relative.x, p.relative.y, p.relative.z, p.qz].map(f64::to_bits),
                [p.flow.0, p.flow.1].map(f32::to_bits),
                p.in_view,
            )
        };
        let (mut kinds, mut outside) = (std::collections::HashSet::new(), 0);
        for y in 0..cam.height {
            let slope = from.rotation[(2, 1)] * ((y as f64 - cam.cy) / cam.fy);
            let rays: Vec<Vector3<f64>> = bases
                .iter()
                .map(|b| Vector3::new(b.x, b.y, b.z + slope))
                .collect();
            let (mut dispatched, mut plain) = (ProjectedRow::new(w), ProjectedRow::new(w));
            for (x, d) in rays.iter().enumerate() {
                let hit = index_from.trace(&scene.world, d);
                kinds.insert(match hit.target {
                    HitTarget::Solid { .. } => 0,
                    HitTarget::Ground => 1,
                    HitTarget::Sky => 2,
                });
                dispatched.t[x] = hit.t;
                plain.t[x] = hit.t;
            }
            let kernel = |row| ProjectRow {
                cam: &cam,
                motion: &motion,
                bases: &soa,
                slope,
                y: y as f64,
                row,
                truth: None,
            };
            pulp::Arch::new().dispatch(kernel(&mut dispatched));
            project_row(kernel(&mut plain));
            for (x, d) in rays.iter().enumerate() {
                let single = project_to_next(&cam, &motion, d, plain.t[x], x as f64, y as f64);
                assert_eq!(bits(&dispatched.get(x)), bits(&single), "({x}, {y})");
                assert_eq!(bits(&plain.get(x)), bits(&single), "({x}, {y})");
                outside += usize::from(!single.in_view);
            }
        }
        assert!(kinds.len() == 3 && outside > 0, "{kinds:?} {outside}");
    }

    /// The row kernel's truth stage, dispatched and plain, gives each pixel the depth, TTC and
    /// flow of [`FrontalScene::pixel_truth`], leaving to the occlusion query exactly the pixels
    /// whose flow the query decides; both outcomes occur.
    #[test]
    fn row_truth_equals_the_pixel_truth() {
        let (scene, cam, [from, to], state) = pair_of(SceneKind::Trees, 1, false);
        let index_from = AzimuthIndex::new(&scene.world, &from.position);
        let index_to = AzimuthIndex::new(&scene.world, &to.position);
        let w = cam.width;
        let bases: Vec<Vector3<f64>> = (0..w).map(|x| from.ray_world(&cam, x as f64, cam.cy)).collect();
        let soa = [0, 1, 2].map(|k| bases.iter().map(|b| b[k]).collect::<Vec<f64>>());
        let spans = column_index(&scene.world, &index_from, &cam, &from, (0..w).map(|x| x as f64)).unwrap();
        let pair = PairContext {
            cam,
            motion: PairMotion::new(&cam, &from, &to, &index_to),
            vz: (from.rotation.transpose() * state.velocity_world()).z,
            clear: bases
                .iter()
                .enumerate()
                .map(|(x, b)| scene.column_clear(&cam, &from, &index_to, b, spans.sides(x)))
                .collect(),
        };
        let clear_planes = ClearPlanes::new(&pair.clear);
        let (mut shown, mut queried) = (0, 0);
        for y in 0..cam.height {
            let slope = from.rotation[(2, 1)] * ((y as f64 - cam.cy) / cam.fy);
            let rays: Vec<Vector3<f64>> = bases
                .iter()
                .map(|b| Vector3::new(b.x, b.y, b.z + slope))
                .collect();
            let hits: Vec<Hit> = rays.iter().map(|d| index_from.trace(&scene.world, d)).collect();
            let ground: Vec<bool> = hits.iter().map(|h| h.target == HitTarget::Ground).collect();
            let run = |dispatch: bool| {
                let mut row = ProjectedRow::new(w);
                row.t = hits.iter().map(|h| h.t).collect();
                let (mut depth, mut ttc, mut u, mut v) =
                    (vec![0.0; w], vec![0.0; w], vec![0.0; w], vec![0.0; w]);
                let (mut valid, mut query) = (vec![false; w], vec![false; w]);
                let kernel = ProjectRow {
                    cam: &cam,
                    motion: &pair.motion,
                    bases: &soa,
                    slope,
                    y: y as f64,
                    row: &mut row,
                    truth: Some(RowTruth {
                        vz: pair.vz,
                        ground_below: scene.world.ground && to.position.z < 0.0,
                        ground: &ground,
                        clear: &clear_planes,
                        depth: &mut depth,
                        ttc: &mut ttc,
                        flow_u: &mut u,
                        flow_v: &mut v,
                        valid: &mut valid,
                        query: &mut query,
                    }),
                };
                if dispatch {
                    pulp::Arch::new().dispatch(kernel);
                } else {
                    project_row(kernel);
                }
                let bits = |p: &[f32]| p.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                (row, [bits(&depth), bits(&ttc), bits(&u), bits(&v)], valid, query)
            };
            let (dispatched, plain) = (run(true), run(false));
            assert_eq!(
                (&dispatched.1, &dispatched.2, &dispatched.3),
                (&plain.1, &plain.2, &plain.3)
            );
            let (row, [depth, ttc, u, v], valid, query) = plain;
            for (x, (d, hit)) in rays.iter().zip(&hits).enumerate() {
                let truth = scene.pixel_truth(&pair, d, hit, x as f64, y as f64, pair.clear[x]);
                assert_eq!(
                    (depth[x], ttc[x]),
                    (truth.depth.to_bits(), truth.ttc.to_bits()),
                    "({x}, {y})"
                );
                let flow = if query[x] {
                    queried += 1;
                    let visible = scene.visible_by_query(&pair.motion, d, hit, &row.get(x));
                    visible.then_some(row.get(x).flow)
                } else {
                    shown += usize::from(valid[x]);
                    valid[x].then(|| (f32::from_bits(u[x]), f32::from_bits(v[x])))
                };
                assert_eq!(flow, truth.flow, "({x}, {y})");
                assert!(valid[x] || (u[x] == 0 && v[x] == 0), "({x}, {y})");
            }
        }
        assert!(shown > 1000 && queried > 100, "{shown} shown, {queried} queried");
    }

    /// The row classification, dispatched and plain, marks a pixel all ground (or all sky)
    /// only when the column-span trace of each of its 4 sample rays and of its centre ray
    /// meets the ground (the sky), and it marks most pixels of a trees frame.
    #[test]
    fn row_classes_agree_with_the_traces() {
        let (scene, cam, [from, _], _) = pair_of(SceneKind::Trees, 4, false);
        let (w, o) = (cam.width, from.position);
        let index = AzimuthIndex::new(&scene.world, &o);
        let sub_x = [-0.25, 0.25, 0.0];
        let xs = || (0..w).flat_map(|x| sub_x.iter().map(move |&ox| x as f64 + ox));
        let spans = column_index(&scene.world, &index, &cam, &from, xs()).unwrap();
        let bases: Vec<Vector3<f64>> = xs().map(|xf| from.ray_world(&cam, xf, cam.cy)).collect();
        let by_slot: Vec<[Vec<f64>; 3]> = (0..3)
            .map(|slot| {
                let columns = || (0..w).map(move |x| x * 3 + slot);
                [
                    columns().map(|c| bases[c].z).collect(),
                    columns().map(|c| spans.slope_hull(c).0).collect(),
                    columns().map(|c| spans.slope_hull(c).1).collect(),
                ]
            })
            .collect();
        let (slots, oys) = ([0, 1, 0, 1], [-0.25, -0.25, 0.25, 0.25]);
        let slope = |y: f64| from.rotation[(2, 1)] * ((y - cam.cy) / cam.fy);
        let first_sides: Vec<FirstSides> = (0..3)
            .map(|slot| FirstSides::new(&spans, (0..w).map(|x| x * 3 + slot)))
            .collect();
        let centre_xy = [0, 1].map(|k| (0..w).map(|x| bases[x * 3 + 2][k]).collect::<Vec<f64>>());
        let one_solid = one_first_solid(&first_sides, &slots, 2);
        assert!(
            one_solid.iter().filter(|&&b| b).count() > w / 10,
            "trunks in view"
        );
        // A level camera's sub-columns each share one down component (the shortcut is tested).
        let shared = |slot: usize| {
            let z = by_slot[slot][0][0];
            by_slot[slot][0]
                .iter()
                .all(|d| d.to_bits() == z.to_bits())
                .then_some(z)
        };
        let uniform_z = (shared(0).zip(shared(1)), shared(2));
        let Some(((z0, z1), zc)) = uniform_z.0.zip(uniform_z.1) else {
            panic!("the level camera's sub-columns share their down components")
        };
        let (mut marked, mut solid_marked) = (0, 0);
        for y in 0..cam.height {
            let yf = y as f64;
            let run_with = |classes: &mut RowClasses, dispatch: bool, shared_z: bool| {
                let k = ClassifyRow::<4> {
                    planes: slots.map(|slot| &by_slot[slot]),
                    centre: &by_slot[2],
                    slopes: oys.map(|oy| slope(yf + oy)),
                    centre_slope: slope(yf),
                    uniform_z: shared_z.then_some(([z0, z1, z0, z1], zc)),
                    open_ground: scene.world.ground && o.z < 0.0,
                    uniform_shading: Some(UniformShading {
                        first_sides: slots.map(|slot| &first_sides[slot]),
                        centre_first_side: &first_sides[2],
                        one_first_solid: &one_solid,
                        centre_xy: &centre_xy,
                        uniform_down: None,
                        origin: o,
                        footprint_per_t: 1.0 / cam.fx,
                    }),
                    classes,
                };
                if dispatch {
                    pulp::Arch::new().dispatch(k);
                } else {
                    classify_row(k);
                }
            };
            let (mut dispatched, mut plain) = (RowClasses::new(w), RowClasses::new(w));
            run_with(&mut dispatched, true, true);
            run_with(&mut plain, false, false);
            let mut per_column = RowClasses::new(w);
            run_with(&mut per_column, true, false);
            for classes in [&dispatched, &per_column] {
                assert_eq!(
                    (&classes.uniform, &classes.ground, &classes.solid),
                    (&plain.uniform, &plain.ground, &plain.solid)
                );
            }
            for x in 0..w {
                let rays = slots.iter().zip(oys).map(|(&slot, oy)| (slot, slope(yf + oy)));
                if plain.solid[x] {
                    // Every ray meets the centre column's nearest span's solid.
                    solid_marked += 1;
                    let expected = spans.first_side(x * 3 + 2).unwrap().2.target;
                    for (slot, s) in rays.chain(std::iter::once((2, slope(yf)))) {
                        let c = x * 3 + slot;
                        let d = Vector3::new(bases[c].x, bases[c].y, bases[c].z + s);
                        let key = |t: HitTarget| match t {
                            HitTarget::Solid { index, .. } => Some(index),
                            _ => None,
                        };
                        let hit = spans.trace(&scene.world, &o, c, &d);
                        assert_eq!(key(hit.target), key(expected), "({x}, {y})");
                        if slot == 2 {
                            assert_eq!(hit, spans.first_side(c).unwrap().2, "({x}, {y})");
                        }
                    }
                }
                if !plain.uniform[x] {
                    continue;
                }
                marked += 1;
                let expected = if plain.ground[x] {
                    HitTarget::Ground
                } else {
                    HitTarget::Sky
                };
                let rays = slots.iter().zip(oys).map(|(&slot, oy)| (slot, slope(yf + oy)));
                for (slot, s) in rays.chain(std::iter::once((2, slope(yf)))) {
                    let c = x * 3 + slot;
                    let d = Vector3::new(bases[c].x, bases[c].y, bases[c].z + s);
                    assert_eq!(
                        spans.trace(&scene.world, &o, c, &d).target,
                        expected,
                        "({x}, {y})"
                    );
                }
            }
        }
        assert!(marked * 2 > w * cam.height, "{marked} pixels marked");
        assert!(solid_marked > 100, "{solid_marked} pixels marked solid");
    }

    /// The occlusion shortcuts (sky slopes, ground radii and trunk sides no solid blocks) give
    /// the truth of the full query at every pixel, and most columns have them.
    #[test]
    fn occlusion_shortcuts_equal_the_full_query() {
        let (mut with_shortcuts, mut trunk_shortcuts) = (0, 0);
        for (kind, rates) in [
            (SceneKind::Trees, false),
            (SceneKind::Course, false),
            (SceneKind::Pole, false),
            (SceneKind::Trees, true),
        ] {
            let (scene, cam, [from, to], state) = pair_of(kind, 1, rates);
            let full = scene.pair_truth_with(&cam, &from, &to, &state, false);
            assert_eq!(scene.pair_truth(&cam, &from, &to, &state), full, "{kind}");
            if !rates {
                let index_from = AzimuthIndex::new(&scene.world, &from.position);
                let index_to = AzimuthIndex::new(&scene.world, &to.position);
                let xs = || (0..cam.width).map(|x| x as f64);
                let spans = column_index(&scene.world, &index_from, &cam, &from, xs()).unwrap();
                let clear: Vec<ColumnClear> = xs()
                    .enumerate()
                    .map(|(x, xf)| {
                        let base = from.ray_world(&cam, xf, cam.cy);
                        scene.column_clear(&cam, &from, &index_to, &base, spans.sides(x))
                    })
                    .collect();
                with_shortcuts += clear
                    .iter()
                    .filter(|c| c.ground_r2 > 0.0 && c.sky.is_some())
                    .count();
                trunk_shortcuts += clear.iter().filter(|c| c.sides[0] != NO_SOLID).count();
            }
        }
        assert!(
            with_shortcuts > 3 * 96 / 2 && trunk_shortcuts > 20,
            "{with_shortcuts} columns with both shortcuts, {trunk_shortcuts} with a trunk's"
        );
    }
}
