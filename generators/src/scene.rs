//! The scene abstraction and the streamed sequence that renders it frame by frame.
//!
//! A [`Scene`] knows its geometry and texture: it renders an anti-aliased image for a camera
//! pose and computes dense truth between two poses from the geometry alone. A
//! [`SceneSequence`] combines a scene with a [`Motion`], a [`CameraMount`] and a frame rate
//! and yields [`Frame`]s one at a time, so a long flight never sits in memory. A consumer
//! that hands each frame back ([`Sequence::recycle`]) gets the next one in the same buffers:
//! scenes that overwrite every value refill them without zeroing, and an undegraded ground
//! frame is rounded to 8 bits row by row as it renders ([`Scene::render_gray_with_truth_reusing`]).
//!
//! Degradations ([`crate::degrade`]) are applied here, for every scene: motion blur renders
//! the frame at sub-frame times over an exposure centred on the frame time and averages them
//! (temporal supersampling); the others run on the rendered image in their listed order. The
//! truth is computed from the geometry at the frame time and never sees them.

use datasets::{
    DatasetError, Degradation, Frame, FrameTruth, GrayImage, ImageF32, Intrinsics, PairTruth, Scenario,
    Sequence, SequenceInfo,
};

use crate::error::GenError;
use crate::pose::{BodyState, CameraMount, CameraPose, Motion, frame_truth};

/// Geometry and appearance of a scene.
pub trait Scene: Send + Sync {
    /// Renders the anti-aliased intensity image (0..=255) seen from `pose` into `out`, whose
    /// size is the camera's. `samples` is the supersampling count per pixel. Must give the
    /// same values for any thread count.
    fn render(&self, cam: &Intrinsics, pose: &CameraPose, samples: usize, out: &mut ImageF32);

    /// Dense truth from frame t (`from`) to frame t+1 (`to`), computed from the geometry:
    /// forward flow at pixel centres with its validity mask, depth at t, and, where the
    /// scene defines them, per-pixel TTC (using `state` at t) and the obstacle id mask.
    fn pair_truth(
        &self,
        cam: &Intrinsics,
        from: &CameraPose,
        to: &CameraPose,
        state: &BodyState,
    ) -> PairTruth;

    /// [`Self::render`] into `out` and, when `next` is given, [`Self::pair_truth`] to it, with
    /// the same values as the two calls; a scene may compute both in one pass (the truth's
    /// rays are the image's centre rays).
    fn render_with_truth(
        &self,
        cam: &Intrinsics,
        pose: &CameraPose,
        next: Option<&CameraPose>,
        state: &BodyState,
        samples: usize,
        out: &mut ImageF32,
    ) -> Option<PairTruth> {
        self.render(cam, pose, samples, out);
        next.map(|to| self.pair_truth(cam, pose, to, state))
    }

    /// [`Self::render_with_truth`], offered the buffers of an earlier frame's truth (`spare`,
    /// any size) to fill instead of allocating new ones; the values are the same. The
    /// default ignores `spare`.
    #[allow(clippy::too_many_arguments)]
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
        drop(spare);
        self.render_with_truth(cam, pose, next, state, samples, out)
    }

    /// [`Self::render_with_truth_reusing`] with the image rounded to 8 bits into `gray` (any
    /// size, resized) as [`to_gray_by_rows`] rounds it: the same bytes. A scene may round each
    /// row as it renders it and never store the float image; the default renders into
    /// `scratch` (the camera's size, zeroed unless [`Self::render_overwrites_every_pixel`])
    /// and converts it.
    #[allow(clippy::too_many_arguments)]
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
        let pair = self.render_with_truth_reusing(cam, pose, next, state, samples, scratch, spare);
        let out = std::mem::replace(gray, GrayImage::new(0, 0));
        *gray = to_gray_by_rows_into(scratch, out);
        pair
    }

    /// Whether [`Self::render`] writes every pixel of `out` whatever it held, so a stream may
    /// hand it last frame's buffer without zeroing it. The default, `false`, gets a zeroed one.
    fn render_overwrites_every_pixel(&self) -> bool {
        false
    }

    /// Adds the scene's own per-frame truth (obstacles, TTC at the principal point).
    /// `next` is the pose of the following frame when there is one.
    fn annotate(
        &self,
        _cam: &Intrinsics,
        _pose: &CameraPose,
        _next: Option<&CameraPose>,
        _state: &BodyState,
        _truth: &mut FrameTruth,
    ) {
    }
}

/// A rendered sequence: frames are produced on demand by [`Sequence::next_frame`].
pub struct SceneSequence {
    info: SequenceInfo,
    scene: Box<dyn Scene>,
    motion: Box<dyn Motion>,
    mount: CameraMount,
    samples: usize,
    next_index: usize,
    /// The previous frame's output image, kept by the stream for frozen FPV frames.
    previous_image: Option<GrayImage>,
    /// A frame handed back by [`Sequence::recycle`], whose buffers the next frame reuses.
    spare_frame: Option<Frame>,
    /// The intensity buffer of the last render, reused by the next (a lock, so that the
    /// random-access [`SceneSequence::render_frame_reusing`] can take `&self`).
    spare_intensity: std::sync::Mutex<Option<ImageF32>>,
}

impl SceneSequence {
    /// Combines the parts of a sequence.
    #[must_use]
    pub fn new(
        info: SequenceInfo,
        scene: Box<dyn Scene>,
        motion: Box<dyn Motion>,
        mount: CameraMount,
        samples: usize,
    ) -> Self {
        Self {
            info,
            scene,
            motion,
            mount,
            samples,
            next_index: 0,
            previous_image: None,
            spare_frame: None,
            spare_intensity: std::sync::Mutex::new(None),
        }
    }

    /// Replaces the degradations (recorded in the sequence info) after checking them.
    pub fn set_degradations(&mut self, degradations: Vec<Degradation>) -> Result<(), GenError> {
        crate::degrade::validate_all(&degradations)?;
        self.info.degradations = degradations;
        Ok(())
    }

    /// The sequence's description.
    #[must_use]
    pub fn sequence_info(&self) -> &SequenceInfo {
        &self.info
    }

    /// The intensity image of frame `k` before the image degradations: one render at the
    /// frame time, or the average of the motion blur's sub-frame renders.
    #[must_use]
    pub fn render_exposure(&self, k: usize) -> ImageF32 {
        let cam = self.info.intrinsics;
        let t = k as f64 / self.info.fps;
        let mut out = ImageF32::new(cam.width, cam.height);
        match crate::degrade::motion_blur_of(&self.info.degradations) {
            Some((exposure_s, n)) if exposure_s > 0.0 && n > 1 => {
                let mut sub = ImageF32::new(cam.width, cam.height);
                for i in 0..n {
                    let ts = t + exposure_s * ((i as f64 + 0.5) / n as f64 - 0.5);
                    let state = self.motion.state_at(ts);
                    let pose = CameraPose::from_body(&state, &self.mount);
                    self.scene.render(&cam, &pose, self.samples, &mut sub);
                    for (a, b) in out.as_mut_slice().iter_mut().zip(sub.as_slice()) {
                        *a += *b;
                    }
                }
                let inv = 1.0 / n as f32;
                for a in out.as_mut_slice() {
                    *a *= inv;
                }
            }
            _ => {
                let (_, pose) = self.pose_of_frame(k);
                self.scene.render(&cam, &pose, self.samples, &mut out);
            }
        }
        out
    }

    /// The degraded image of frame `k`, with its events; `previous` is frame k-1's image
    /// when the caller has it (a frozen frame needs it; otherwise it is rendered again).
    fn degraded_image(
        &self,
        k: usize,
        previous: Option<&GrayImage>,
        events: &mut Vec<String>,
    ) -> Result<GrayImage, DatasetError> {
        self.degrade(k, self.render_exposure(k), previous, events)
    }

    /// Frame `k`'s degraded image from its rendered `intensity` (see [`Self::degraded_image`]).
    fn degrade(
        &self,
        k: usize,
        intensity: ImageF32,
        previous: Option<&GrayImage>,
        events: &mut Vec<String>,
    ) -> Result<GrayImage, DatasetError> {
        self.degrade_into(k, intensity, previous, events, None)
    }

    /// [`Self::degrade`], converting into the buffer of `spare` (an earlier frame's image, any
    /// size) when no degradation applies; the intensity buffer is then kept for the next render.
    fn degrade_into(
        &self,
        k: usize,
        intensity: ImageF32,
        previous: Option<&GrayImage>,
        events: &mut Vec<String>,
        spare: Option<GrayImage>,
    ) -> Result<GrayImage, DatasetError> {
        let degradations = &self.info.degradations;
        if degradations.is_empty() {
            let (width, height) = intensity.dimensions();
            let gray = match spare {
                Some(g) => g.reuse(width, height),
                None => GrayImage::new(width, height),
            };
            let gray = to_gray_by_rows_into(&intensity, gray);
            *self.lock_spare_intensity() = Some(intensity);
            return Ok(gray);
        }
        let size = intensity.dimensions();
        let rendered_previous;
        let previous = if k > 0 && crate::degrade::needs_previous(degradations, self.info.seed, k, size) {
            match previous {
                Some(p) => Some(p),
                None => {
                    rendered_previous = self.degraded_image(k - 1, None, &mut Vec::new())?;
                    Some(&rendered_previous)
                }
            }
        } else {
            None
        };
        Ok(crate::degrade::apply_degradations(
            degradations,
            self.info.seed,
            k,
            intensity,
            previous,
            events,
        )?)
    }

    /// The scene.
    #[must_use]
    pub fn scene(&self) -> &dyn Scene {
        self.scene.as_ref()
    }

    /// The motion.
    #[must_use]
    pub fn motion(&self) -> &dyn Motion {
        self.motion.as_ref()
    }

    /// The camera mount.
    #[must_use]
    pub fn mount(&self) -> CameraMount {
        self.mount
    }

    /// The pose of frame `k`.
    #[must_use]
    pub fn pose_of_frame(&self, k: usize) -> (BodyState, CameraPose) {
        let state = self.motion.state_at(k as f64 / self.info.fps);
        (state, CameraPose::from_body(&state, &self.mount))
    }

    /// Renders frame `k` with its truth (random access; the stream calls this in order).
    pub fn render_frame(&self, k: usize) -> Result<Frame, DatasetError> {
        self.render_frame_after(k, None, None)
    }

    /// [`Self::render_frame`], reusing the buffers of `spare` (a frame the caller has finished
    /// with, of any size) where the scene overwrites them: the same frame, without allocating
    /// and zero-filling its image and truth.
    pub fn render_frame_reusing(&self, k: usize, spare: Option<Frame>) -> Result<Frame, DatasetError> {
        self.render_frame_after(k, None, spare)
    }

    fn lock_spare_intensity(&self) -> std::sync::MutexGuard<'_, Option<ImageF32>> {
        // The slot holds a plain buffer: a panic elsewhere cannot leave it inconsistent.
        self.spare_intensity
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    /// A `width` x `height` buffer to render into: the last render's when there is one (zeroed
    /// unless the scene overwrites every pixel), else a new zeroed one.
    fn intensity_buffer(&self, width: usize, height: usize) -> ImageF32 {
        let spare = self.lock_spare_intensity().take();
        match spare {
            Some(img) => {
                let mut img = img.reuse(width, height);
                if !self.scene.render_overwrites_every_pixel() {
                    img.as_mut_slice().fill(0.0);
                }
                img
            }
            None => ImageF32::new(width, height),
        }
    }

    fn render_frame_after(
        &self,
        k: usize,
        previous: Option<&GrayImage>,
        spare: Option<Frame>,
    ) -> Result<Frame, DatasetError> {
        let cam = self.info.intrinsics;
        let (state, pose) = self.pose_of_frame(k);
        let mut events = Vec::new();
        let next = (k + 1 < self.info.frames).then(|| self.pose_of_frame(k + 1).1);
        // One after the other, each parallel inside: computing them side by side (rayon::join)
        // moves their allocations into a worker thread's malloc arena, which returns the pages
        // every frame (thousands of page faults a frame, more than the overlap gains).
        let blurred = matches!(
            crate::degrade::motion_blur_of(&self.info.degradations),
            Some((exposure_s, n)) if exposure_s > 0.0 && n > 1
        );
        let (image, pair) = if blurred {
            let image = self.degraded_image(k, previous, &mut events)?;
            (
                image,
                next.map(|to| self.scene.pair_truth(&cam, &pose, &to, &state)),
            )
        } else if self.info.degradations.is_empty() {
            // One render at the frame time, straight to 8 bits: the scene may compute its
            // truth in the same pass and round its rows as it renders them.
            let (spare_image, spare_pair) = spare.map_or((None, None), |f| (Some(f.image), f.pair));
            let mut gray = spare_image.unwrap_or_else(|| GrayImage::new(0, 0));
            let mut intensity = self.intensity_buffer(cam.width, cam.height);
            let pair = self.scene.render_gray_with_truth_reusing(
                &cam,
                &pose,
                next.as_ref(),
                &state,
                self.samples,
                &mut gray,
                &mut intensity,
                spare_pair,
            );
            *self.lock_spare_intensity() = Some(intensity);
            (gray, pair)
        } else {
            // One render at the frame time: the scene may compute its truth in the same pass.
            let (spare_image, spare_pair) = spare.map_or((None, None), |f| (Some(f.image), f.pair));
            let mut intensity = self.intensity_buffer(cam.width, cam.height);
            let pair = self.scene.render_with_truth_reusing(
                &cam,
                &pose,
                next.as_ref(),
                &state,
                self.samples,
                &mut intensity,
                spare_pair,
            );
            (
                self.degrade_into(k, intensity, previous, &mut events, spare_image)?,
                pair,
            )
        };
        let mut truth = frame_truth(k, k as f64 / self.info.fps, &state, &self.mount, &cam);
        self.scene
            .annotate(&cam, &pose, next.as_ref(), &state, &mut truth);
        truth.events = events;
        Ok(Frame { image, truth, pair })
    }
}

impl Sequence for SceneSequence {
    fn info(&self) -> &SequenceInfo {
        &self.info
    }

    fn next_frame(&mut self) -> Option<Result<Frame, DatasetError>> {
        if self.next_index >= self.info.frames {
            return None;
        }
        let k = self.next_index;
        self.next_index += 1;
        let spare = self.spare_frame.take();
        let frame = self.render_frame_after(k, self.previous_image.as_ref(), spare);
        // Only a degradation (a frozen frame) reads the previous image.
        if let Ok(f) = &frame
            && !self.info.degradations.is_empty()
        {
            self.previous_image = Some(f.image.clone());
        }
        Some(frame)
    }

    fn recycle(&mut self, frame: Frame) {
        self.spare_frame = Some(frame);
    }
}

/// [`ImageF32::to_gray`] converted in parallel over rows (the same rule, clamp then half up
/// by truncation, so the same bytes for any thread count).
#[must_use]
pub fn to_gray_by_rows(image: &ImageF32) -> GrayImage {
    let (width, height) = image.dimensions();
    to_gray_by_rows_into(image, GrayImage::new(width, height))
}

/// [`to_gray_by_rows`] into the buffer of `out` (resized to the image; every pixel written).
#[must_use]
pub fn to_gray_by_rows_into(image: &ImageF32, out: GrayImage) -> GrayImage {
    use rayon::prelude::*;
    let (width, height) = image.dimensions();
    let row = width.max(1);
    let mut out = out.reuse(width, height);
    // Row slices converted by a plain loop, which vectorises (a per-pixel parallel collect
    // did not, and cost a millisecond a 1280x720 frame).
    out.as_mut_slice()
        .par_chunks_mut(row)
        .zip(image.as_slice().par_chunks(row))
        .for_each(|(out, pixels)| gray_row(pixels, out));
    out
}

/// One row of [`to_gray_by_rows`]: `out[x]` is `pixels[x]` rounded to 8 bits (the shorter
/// length of the two).
#[inline]
pub fn gray_row(pixels: &[f32], out: &mut [u8]) {
    for (o, &p) in out.iter_mut().zip(pixels) {
        *o = gray_level(p);
    }
}

/// `(p.clamp(0.0, 255.0) + 0.5) as u8` (0 for a NaN) in float operations that vectorise
/// (the saturating float-to-int cast does not, and cost a millisecond a 1280x720 frame).
/// With v = p clamped + 0.5 in [0.5, 255.5] (max/min turn a NaN into 0), adding 2^23 to
/// v - 0.5 (exact) rounds it to an integer r in the low mantissa bits: r is floor(v), or
/// floor(v) - 1 when v is an integer and the tie rounded to even below, which the last step
/// corrects.
#[inline(always)]
// max/min, not clamp: they turn a NaN into 0, which the float steps below need.
#[allow(clippy::manual_clamp)]
fn gray_level(p: f32) -> u8 {
    const SHIFTER: f32 = 8_388_608.0;
    let v = p.max(0.0).min(255.0) + 0.5;
    let r = (((v - 0.5) + SHIFTER).to_bits() & 0x1FF) as i32;
    let below = i32::from(r as f32 + 1.0 <= v);
    (r + below) as u8
}

/// Builds the sequence a scenario describes, after validating it.
pub fn build_sequence(scenario: &Scenario) -> Result<SceneSequence, GenError> {
    scenario.validate()?;
    let mut sequence = if scenario.scene.is_ground() {
        crate::ground::build(scenario)?
    } else {
        crate::frontal::build(scenario)?
    };
    sequence.set_degradations(scenario.degradations.clone())?;
    Ok(sequence)
}

/// A one-line description of a scene kind, for `uavflow list scenes`.
#[must_use]
pub fn describe_scene(kind: datasets::SceneKind) -> &'static str {
    use datasets::SceneKind as K;
    match kind {
        K::Forest => "forest canopy: crowns of several sizes, shadows, clearings (rich texture)",
        K::City => "city block: street grid, blocks, roofs, cars, large uniform areas (moderate texture)",
        K::Water => "water: faint swell with sun glints fixed to the sun and camera (poor texture)",
        K::Wall => "fronto-parallel textured wall at --distance",
        K::WallPainted => "the wall with a nearly uniform painted surface (low texture)",
        K::Pole => "one bark-textured trunk straight ahead at --distance, far trees behind",
        K::PolePainted => "the pole painted nearly uniform (low texture)",
        K::Trees => "Poisson-disc forest of trunks (density and radius distribution configurable)",
        K::Course => "the frontal-obstacle paper's straight course with 8 obstacles, seeded per run",
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use datasets::SceneKind;

    /// A stream handed back its frames gives the same frames, bit for bit, as rendering each
    /// afresh: for a ground scene and a frontal one (both refill the recycled buffers without
    /// zeroing), including the last frame (no pair truth to reuse or make).
    #[test]
    fn recycled_frames_equal_fresh_ones() {
        for scene in [SceneKind::Forest, SceneKind::Wall] {
            let scenario = Scenario {
                width: 96,
                height: 64,
                frames: 4,
                speed_mps: 40.0,
                ..Scenario::for_scene(scene)
            };
            let fresh = build_sequence(&scenario).expect("valid scenario");
            let mut stream = build_sequence(&scenario).expect("valid scenario");
            let mut k = 0;
            while let Some(frame) = stream.next_frame() {
                let frame = frame.expect("renders");
                let want = fresh.render_frame(k).expect("renders");
                assert_eq!(frame.image, want.image, "{scene:?} frame {k}");
                assert_eq!(frame.pair, want.pair, "{scene:?} frame {k}");
                assert_eq!(frame.truth, want.truth, "{scene:?} frame {k}");
                if k > 0 {
                    // Not vacuous: the buffers handed back held a different frame.
                    let before = fresh.render_frame(k - 1).expect("renders");
                    assert_ne!(before.image, want.image, "{scene:?} frame {k} moved");
                }
                stream.recycle(frame);
                k += 1;
            }
            assert_eq!(k, 4);
            // Random access with a spare of another frame gives that frame too.
            let spare = fresh.render_frame(3).expect("renders");
            let again = fresh.render_frame_reusing(1, Some(spare)).expect("renders");
            let want = fresh.render_frame(1).expect("renders");
            assert_eq!((again.image, again.pair), (want.image, want.pair));
        }
    }
}
