//! The scene abstraction and the streamed sequence that renders it frame by frame.
//!
//! A [`Scene`] knows its geometry and texture: it renders an anti-aliased image for a camera
//! pose and computes dense truth between two poses from the geometry alone. A
//! [`SceneSequence`] combines a scene with a [`Motion`], a [`CameraMount`] and a frame rate
//! and yields [`Frame`]s one at a time, so a long flight never sits in memory.

use datasets::{
    DatasetError, Frame, FrameTruth, GrayImage, ImageF32, Intrinsics, PairTruth, Scenario, Sequence,
    SequenceInfo,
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
        }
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
        let cam = self.info.intrinsics;
        let (state, pose) = self.pose_of_frame(k);
        let mut intensity = ImageF32::new(cam.width, cam.height);
        self.scene.render(&cam, &pose, self.samples, &mut intensity);
        let image: GrayImage = intensity.to_gray();
        let mut truth = frame_truth(k, k as f64 / self.info.fps, &state, &self.mount, &cam);
        let next = (k + 1 < self.info.frames).then(|| self.pose_of_frame(k + 1).1);
        self.scene
            .annotate(&cam, &pose, next.as_ref(), &state, &mut truth);
        let pair = next.map(|to| self.scene.pair_truth(&cam, &pose, &to, &state));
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
        Some(self.render_frame(k))
    }
}

/// Builds the sequence a scenario describes, after validating it.
pub fn build_sequence(scenario: &Scenario) -> Result<SceneSequence, GenError> {
    scenario.validate()?;
    if scenario.scene.is_ground() {
        crate::ground::build(scenario)
    } else {
        crate::frontal::build(scenario)
    }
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
