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
//! pixel and at its first sample otherwise, and weighted by its share of the samples. The
//! procedural texture is the cost of rendering, so this shades about one sample per pixel.
//! Level cameras trace through per-column candidates ([`geometry::ColumnIndex`]), which give
//! the same hits as the per-ray azimuth index.
//! Rows are rendered in parallel and every pixel depends on its own rays only, so the bytes
//! are the same for any thread count.
//!
//! # Truth (per pair t -> t+1, at pixel centres)
//! - depth: the ray parameter of the nearest hit, the depth along the optical axis (the ray
//!   direction is scaled to camera-z 1); infinite for the sky.
//! - flow: the hit point P projected into the camera at t+1, minus the pixel; the sky (points
//!   at infinity) moves by the rotation alone. A vector is invalid when P leaves the view or is
//!   behind the camera at t+1, or is occluded there: the ray from the t+1 camera through the
//!   projection of P is re-traced and must meet P (depth equal within 1e-6 relative).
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

use datasets::{DepthMap, FlowField, FrameTruth, ImageF32, Intrinsics, PairTruth, Scenario, SequenceInfo};

use crate::error::GenError;
use crate::pose::{BodyState, CameraMount, CameraPose};
use crate::scene::{Scene, SceneSequence};
use geometry::{AzimuthIndex, ColumnIndex, Hit, HitTarget, Surface, World};
use layouts::build_layout;
use texture::{Material, Textures};

pub use obstacles::FRONTAL_GATE_HALF_WIDTH_M;

/// Relative depth tolerance of the occlusion test (a re-traced ray meets the same point).
const OCCLUSION_REL_TOL: f64 = 1e-6;
/// Smallest |cos incidence| used in the footprint (grazing surfaces are clamped).
const MIN_FOOTPRINT_COS: f64 = 0.2;

/// A ray-traced frontal scene.
#[derive(Clone, Debug)]
pub struct FrontalScene {
    world: World,
    materials: Vec<Material>,
    ids: Vec<u16>,
    textures: Textures,
}

impl FrontalScene {
    /// The layout a scenario describes.
    pub fn from_scenario(s: &Scenario) -> Result<Self, GenError> {
        let layout = build_layout(s)?;
        Ok(Self {
            world: layout.world,
            materials: layout.materials,
            ids: layout.ids,
            textures: Textures::new(s.seed),
        })
    }

    /// The solids.
    #[must_use]
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Obstacle id of each solid (0 = background).
    #[must_use]
    pub fn ids(&self) -> &[u16] {
        &self.ids
    }

    fn id_of(&self, hit: &Hit) -> u16 {
        match hit.target {
            HitTarget::Solid { index, .. } => self.ids[index as usize],
            _ => 0,
        }
    }

    /// Intensity of one traced ray.
    #[inline]
    fn shade(&self, origin: &Vector3<f64>, d: &Vector3<f64>, hit: &Hit, footprint_per_t: f64) -> f32 {
        let (surface, cos_incidence) = hit.shading(&self.world, origin, d);
        let footprint = hit.t * footprint_per_t / cos_incidence.max(MIN_FOOTPRINT_COS);
        match (hit.target, surface) {
            (HitTarget::Sky, _) => Textures::shade_sky(d.x, d.y, d.z),
            (HitTarget::Solid { index, .. }, Some(surface)) => {
                let (a, b) = match surface {
                    Surface::CylinderSide { arc_m, up_m } => (arc_m, up_m),
                    Surface::Face { a_m, b_m } => (a_m, b_m),
                };
                self.textures
                    .shade_solid(self.materials[index as usize], index, a, b, footprint)
            }
            _ => {
                let p = origin + d * hit.t;
                self.textures.shade_ground(p.x, p.y, footprint)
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
/// the world, i.e. no roll or pitch. `None` otherwise (rays are traced one by one).
fn column_index(
    world: &World,
    index: &AzimuthIndex,
    cam: &Intrinsics,
    pose: &CameraPose,
    xs: impl Iterator<Item = f64>,
) -> Option<ColumnIndex> {
    if pose.rotation[(0, 1)] != 0.0 || pose.rotation[(1, 1)] != 0.0 {
        return None;
    }
    let directions: Vec<(f64, f64)> = xs
        .map(|x| {
            let d = pose.ray_world(cam, x, cam.cy);
            (d.x, d.y)
        })
        .collect();
    index.columns(world, &directions)
}

impl Scene for FrontalScene {
    fn render(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: &mut ImageF32) {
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
        let columns = column_index(
            &self.world,
            &index,
            cam,
            pose,
            (0..w).flat_map(|x| sub_x.iter().map(move |&ox| x as f64 + ox)),
        );
        let origin = pose.position;
        let trace = |x: usize, slot: usize, xf: f64, yf: f64| -> (Vector3<f64>, Hit) {
            let d = pose.ray_world(cam, xf, yf);
            let hit = match &columns {
                Some(c) => c.trace(&self.world, &origin, x * slots + slot, &d),
                None => index.trace(&self.world, &d),
            };
            (d, hit)
        };
        // Textures are band-limited by the whole pixel's footprint (see the module docs).
        let footprint_per_t = 1.0 / cam.fx;
        let inv = 1.0 / offsets.len() as f32;
        let centre_slot = slot_of[offsets.len()];
        out.as_mut_slice()
            .par_chunks_mut(w)
            .enumerate()
            .for_each(|(y, row)| {
                let mut groups: Vec<(u32, u32, Vector3<f64>, Hit)> = Vec::with_capacity(offsets.len());
                for (x, px) in row.iter_mut().enumerate() {
                    groups.clear();
                    for (&(ox, oy), &slot) in offsets.iter().zip(&slot_of) {
                        let (d, hit) = trace(x, slot, x as f64 + ox, y as f64 + oy);
                        let key = target_key(&hit);
                        match groups.iter_mut().find(|g| g.0 == key) {
                            Some(g) => g.1 += 1,
                            None => groups.push((key, 1, d, hit)),
                        }
                    }
                    if groups.len() == 1 {
                        // One surface under the whole pixel: shade it once, at the pixel centre
                        // when the centre ray sees the same surface.
                        let (d, hit) = trace(x, centre_slot, x as f64, y as f64);
                        let (d, hit) = if target_key(&hit) == groups[0].0 {
                            (d, hit)
                        } else {
                            (groups[0].2, groups[0].3)
                        };
                        *px = self.shade(&origin, &d, &hit, footprint_per_t);
                    } else {
                        let mut sum = 0.0f32;
                        for (_, count, d, hit) in &groups {
                            sum += *count as f32 * self.shade(&origin, d, hit, footprint_per_t);
                        }
                        *px = sum * inv;
                    }
                }
            });
    }

    fn pair_truth(
        &self,
        cam: &Intrinsics,
        from: &CameraPose,
        to: &CameraPose,
        state: &BodyState,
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
        let vz = (from.rotation.transpose() * state.velocity_world()).z;
        let (w, h) = (cam.width, cam.height);
        struct Px {
            flow: Option<(f32, f32)>,
            depth: f32,
            ttc: f32,
            id: u16,
        }
        let rows: Vec<Vec<Px>> = (0..h)
            .into_par_iter()
            .map(|y| {
                (0..w)
                    .map(|x| {
                        let (xf, yf) = (x as f64, y as f64);
                        let d = from.ray_world(cam, xf, yf);
                        let hit = match &columns {
                            Some(c) => c.trace(&self.world, &from.position, x, &d),
                            None => index_from.trace(&self.world, &d),
                        };
                        let flow = self.flow_of(cam, from, to, &index_to, &d, &hit, xf, yf);
                        let ttc = if hit.t.is_finite() && vz > 0.0 {
                            (hit.t / vz) as f32
                        } else {
                            f32::INFINITY
                        };
                        Px {
                            flow,
                            depth: hit.t as f32,
                            ttc,
                            id: self.id_of(&hit),
                        }
                    })
                    .collect()
            })
            .collect();
        let mut flow = FlowField::new(w, h);
        let mut depth = Vec::with_capacity(w * h);
        let mut ttc = Vec::with_capacity(w * h);
        let mut ids = Vec::with_capacity(w * h);
        for (y, row) in rows.into_iter().enumerate() {
            for (x, p) in row.into_iter().enumerate() {
                if let Some((u, v)) = p.flow {
                    flow.set(x, y, u, v);
                }
                depth.push(p.depth);
                ttc.push(p.ttc);
                ids.push(p.id);
            }
        }
        PairTruth {
            flow,
            depth: DepthMap::from_vec(w, h, depth).ok(),
            ttc: ImageF32::from_vec(w, h, ttc).ok(),
            obstacle_ids: Some(ids),
        }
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
    #[allow(clippy::too_many_arguments)]
    fn flow_of(
        &self,
        cam: &Intrinsics,
        from: &CameraPose,
        to: &CameraPose,
        index_to: &AzimuthIndex,
        d: &Vector3<f64>,
        hit: &Hit,
        x: f64,
        y: f64,
    ) -> Option<(f32, f32)> {
        let sky = !hit.t.is_finite();
        let q = if sky {
            to.rotation.transpose() * d
        } else {
            to.world_to_camera(&(from.position + d * hit.t))
        };
        let [x1, y1] = cam.project([q.x, q.y, q.z])?;
        if !cam.contains(x1, y1) {
            return None;
        }
        let (_, back) = self.trace_pixel(cam, to, index_to, x1, y1);
        let visible = if sky {
            !back.t.is_finite()
        } else {
            (back.t - q.z).abs() <= OCCLUSION_REL_TOL * q.z
        };
        visible.then_some(((x1 - x) as f32, (y1 - y) as f32))
    }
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
