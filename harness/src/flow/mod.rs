//! Optical-flow methods under test and the traits every method implements.
//!
//! A dense method maps two gray frames to a [`FlowField`] (forward flow from the first to the
//! second, in pixels, x right and y down). A sparse method tracks given points from the first
//! frame into the second and reports a [`Track`] with a status for each. Both can be run as a
//! stream over consecutive frames, reusing work from the previous frame (pyramids, polynomial
//! expansions); a stream must give exactly the output of computing each pair afresh.

pub mod block_matching;
pub mod farneback;
mod farneback_kernels;
pub mod horn_schunck;
pub mod registry;

pub mod dis;
pub mod lucas_kanade;

use datasets::{FlowField, GrayImage};

use crate::error::MethodError;
use crate::params::ParamMap;

/// Two frames to a dense flow field.
pub trait DenseFlow: Send + Sync {
    /// The registry name (`farneback`, `dis`, ...).
    fn name(&self) -> &str;

    /// Every parameter with the value in use, for reports and `--json`.
    fn params(&self) -> ParamMap;

    /// Forward flow from `prev` to `next`.
    fn compute(&self, prev: &GrayImage, next: &GrayImage) -> Result<FlowField, MethodError>;

    /// [`DenseFlow::compute`] written into `out`, whose buffers are reused when they are large
    /// enough: a caller computing pair after pair (a timing loop, a stream's consumer) keeps
    /// one field and skips a frame-sized allocation, its zero-filling and its page faults per
    /// call, as OpenCV's output arrays do. The result equals `compute`'s whatever `out` held;
    /// on error `out` is left empty or as it was. The default calls `compute`.
    fn compute_into(
        &self,
        prev: &GrayImage,
        next: &GrayImage,
        out: &mut FlowField,
    ) -> Result<(), MethodError> {
        *out = self.compute(prev, next)?;
        Ok(())
    }

    /// A stream over consecutive frames. The default keeps the previous frame and calls
    /// [`DenseFlow::compute`]; methods with reusable per-frame work override it.
    fn stream(&self) -> Box<dyn DenseFlowStream + '_> {
        Box::new(PairwiseDenseStream {
            method: self,
            previous: None,
        })
    }
}

/// [`DenseFlow::compute`] for a method whose real work is in its `compute_into`: into a new field.
pub(crate) fn compute_via_into<M: DenseFlow + ?Sized>(
    method: &M,
    prev: &GrayImage,
    next: &GrayImage,
) -> Result<FlowField, MethodError> {
    let mut out = FlowField::new(0, 0);
    method.compute_into(prev, next, &mut out)?;
    Ok(out)
}

/// A dense method fed one frame at a time.
pub trait DenseFlowStream: Send {
    /// Adds the next frame; returns the flow from the previous frame to this one (`None` for
    /// the first frame).
    fn push(&mut self, frame: &GrayImage) -> Result<Option<FlowField>, MethodError>;
}

struct PairwiseDenseStream<'a, M: DenseFlow + ?Sized> {
    method: &'a M,
    previous: Option<GrayImage>,
}

impl<M: DenseFlow + ?Sized> DenseFlowStream for PairwiseDenseStream<'_, M> {
    fn push(&mut self, frame: &GrayImage) -> Result<Option<FlowField>, MethodError> {
        let out = match &self.previous {
            Some(prev) => Some(self.method.compute(prev, frame)?),
            None => None,
        };
        self.previous = Some(frame.clone());
        Ok(out)
    }
}

/// Why a point was or was not tracked.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TrackStatus {
    /// Tracked.
    Tracked,
    /// The point left the image (or its window did).
    OutOfView,
    /// The tracker's system was singular or did not converge (low texture).
    Lost,
    /// Rejected by a forward-backward or error check.
    Rejected,
}

impl TrackStatus {
    /// The code written in sparse CSV output (`status` column): 1 tracked, 0 otherwise, as OpenCV.
    #[must_use]
    pub fn code(self) -> u8 {
        u8::from(self == Self::Tracked)
    }

    /// A short name.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Tracked => "tracked",
            Self::OutOfView => "out-of-view",
            Self::Lost => "lost",
            Self::Rejected => "rejected",
        }
    }
}

/// One tracked point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Track {
    /// Position in the first frame (x, y) in pixels.
    pub point: [f32; 2],
    /// Position in the second frame; equal to `point` when not tracked.
    pub next: [f32; 2],
    pub status: TrackStatus,
    /// The tracker's residual (mean absolute intensity difference over the window), or 0.
    pub error: f32,
}

impl Track {
    /// The displacement (u, v) when tracked.
    #[must_use]
    pub fn flow(&self) -> Option<[f32; 2]> {
        (self.status == TrackStatus::Tracked)
            .then(|| [self.next[0] - self.point[0], self.next[1] - self.point[1]])
    }
}

/// Points in one frame tracked into the next.
pub trait SparseFlow: Send + Sync {
    /// The registry name (`lucas-kanade`, ...).
    fn name(&self) -> &str;

    /// Every parameter with the value in use.
    fn params(&self) -> ParamMap;

    /// The method's own point detector (e.g. Shi-Tomasi corners with its parameters).
    fn detect(&self, frame: &GrayImage) -> Result<Vec<[f32; 2]>, MethodError>;

    /// Tracks `points` from `prev` into `next`; one track per point, in order.
    fn track(
        &self,
        prev: &GrayImage,
        next: &GrayImage,
        points: &[[f32; 2]],
    ) -> Result<Vec<Track>, MethodError>;

    /// Detects points in `prev` and tracks them into `next`.
    fn detect_and_track(&self, prev: &GrayImage, next: &GrayImage) -> Result<Vec<Track>, MethodError> {
        MethodError::check_same_size(self.name(), prev, next)?;
        let points = self.detect(prev)?;
        self.track(prev, next, &points)
    }
}

/// A built flow method of either kind.
pub enum FlowMethod {
    Dense(Box<dyn DenseFlow>),
    Sparse(Box<dyn SparseFlow>),
}

impl FlowMethod {
    /// The method's registry name.
    #[must_use]
    pub fn name(&self) -> &str {
        match self {
            Self::Dense(m) => m.name(),
            Self::Sparse(m) => m.name(),
        }
    }

    /// The method's parameters in use.
    #[must_use]
    pub fn params(&self) -> ParamMap {
        match self {
            Self::Dense(m) => m.params(),
            Self::Sparse(m) => m.params(),
        }
    }
}
