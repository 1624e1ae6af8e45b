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
//! [`MipTextureCache`] through the ray's ground footprint. The footprint of a pixel is the
//! larger of |dP/dx| and |dP/dy|, with dP/dx = (t/f)(c0 - d c0_down/d_down) (c0, c1 the camera
//! x and y axes in world coordinates). Every sample of a pixel reads the texture band-limited
//! by the pixel's footprint, so the supersampling only removes what the prefilter leaves (edges,
//! the texture's own residual aliasing) and 4 and 16 samples agree closely. Water adds its
//! view-dependent [`Glints`] per ray; they depend only on the ray direction, so their per-pixel
//! sums are computed once per camera attitude and reused while it does not change.
//! The ray is linear in the pixel (d(x, y) = d(0, y) + x c0 / f), so each row starts from one
//! ray and steps by a constant vector instead of a matrix product per sample.
//! Rows are rendered in parallel with rayon; every value is a pure function of the pixel, so
//! the bytes do not depend on the thread count.
//!
//! # Truth
//! Forward flow at pixel centres: the ground point P of pixel (x, y) at frame t is projected
//! with the pose of frame t+1; the flow is that projection minus (x, y). It is invalid where P
//! is behind the t+1 camera or projects outside [`Intrinsics::contains`]. Depth is t at frame t.
//! Scaled by d_down / h, the t+1 camera point of P is linear in x along a row, so the flow is a
//! ratio of linear forms (a plane-induced homography) evaluated incrementally.
//! The ground has no obstacles and no per-pixel TTC (`ttc`, `obstacle_ids` are `None`).
//!
//! # Validity of the view
//! Every image corner ray, at every frame, must point at least [`MIN_DEPRESSION_DEG`] below
//! the horizon; otherwise the horizon (or ground so far away that a pixel covers hundreds of
//! metres) is in view, and [`build`] fails naming `tilt_deg` (the CLI's `--tilt`).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;

use datasets::{DepthMap, FlowField, ImageF32, Intrinsics, PairTruth, Scenario, SceneKind, SequenceInfo};

use crate::error::GenError;
use crate::pose::{BodyState, CameraMount, CameraPose, ConstantRateMotion, Motion, rotation_body_to_world};
use crate::raster::{GroundTexture, MipTextureCache, TileMemo, sample_offsets};
use crate::scene::{Scene, SceneSequence};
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

    /// Ray parameter (= depth along the optical axis) at the ground, `None` when the ray
    /// does not go down.
    #[inline]
    fn depth(&self, d: &Vector3<f64>) -> Option<f64> {
        (d.z > 1e-12 && self.height > 0.0).then(|| self.height / d.z)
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
                for (x, px) in row.iter_mut().enumerate() {
                    let centre = start + step * x as f64;
                    *px = rays
                        .iter()
                        .map(|r| glints.brightness(&(centre + r), slope_fp))
                        .sum();
                }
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

impl Scene for GroundScene {
    fn render(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: &mut ImageF32) {
        let geo = RayGeometry::new(cam, pose);
        let rays = geo.sample_rays(&sample_offsets(samples));
        let inv_n = 1.0 / rays.len() as f32;
        let width = cam.width;
        let glint_sums = self
            .glints
            .as_ref()
            .map(|g| self.glint_sums(g, cam, pose, samples));
        out.as_mut_slice()
            .par_chunks_mut(width.max(1))
            .enumerate()
            .for_each_init(TileMemo::default, |memo, (y, row)| {
                let (start, step) = geo.row(y as f64);
                let glint_row = glint_sums
                    .as_ref()
                    .and_then(|g| g.get(y * width..(y + 1) * width));
                for (x, px) in row.iter_mut().enumerate() {
                    let centre = start + step * x as f64;
                    let Some(t_centre) = geo.depth(&centre) else {
                        // Sky cannot be in view of a validated scene; keep a neutral value.
                        *px = 128.0;
                        continue;
                    };
                    let lod = MipTextureCache::level_of(geo.footprint(&centre, t_centre));
                    let mut sum = 0.0f32;
                    for r in &rays {
                        let d = centre + r;
                        let t = geo.depth(&d).unwrap_or(t_centre);
                        let north = geo.position.x + t * d.x;
                        let east = geo.position.y + t * d.y;
                        sum += self.cache.sample_lod(north, east, lod, memo);
                    }
                    if let Some(g) = glint_row {
                        sum += g[x];
                    }
                    *px = sum * inv_n;
                }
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
}

/// Dense flow and depth between two poses over the ground plane (see the module docs).
#[must_use]
pub fn ground_truth(cam: &Intrinsics, from: &CameraPose, to: &CameraPose) -> PairTruth {
    let (w, h) = (cam.width, cam.height);
    let geo = RayGeometry::new(cam, from);
    let to_camera = to.rotation.transpose();
    let offset = to_camera * (geo.position - to.position);
    let mut flow = FlowField::new(w, h);
    let mut depth = DepthMap::filled(w, h, f32::INFINITY);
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
                let (m_start, m_step) = (lift(&start), lift(&step));
                for x in 0..w {
                    let xf = x as f64;
                    let d = start + step * xf;
                    let Some(t) = geo.depth(&d) else { continue };
                    dr[x] = t as f32;
                    let m = m_start + m_step * xf;
                    let Some([px, py]) = cam.project([m.x, m.y, m.z]) else {
                        continue;
                    };
                    if cam.contains(px, py) {
                        ur[x] = (px - xf) as f32;
                        vr[x] = (py - y as f64) as f32;
                        okr[x] = true;
                    }
                }
            });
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
