//! Streamed sequences: frames with truth, delivered one at a time so that a long flight never
//! sits in memory whole.
//!
//! A generated sequence and one read from disk look the same to a method: both implement
//! [`Sequence`].

use serde::{Deserialize, Serialize};

use crate::camera::Intrinsics;
use crate::error::DatasetError;
use crate::image::GrayImage;
use crate::scenario::Degradation;
use crate::truth::{FrameTruth, PairTruth};

/// What is known about a sequence before its frames are read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SequenceInfo {
    /// Scene name (`forest`, `wall`, ... or `recorded`).
    pub scene: String,
    /// Camera intrinsics shared by every frame.
    pub intrinsics: Intrinsics,
    /// Frame rate, Hz.
    pub fps: f64,
    /// Number of frames.
    pub frames: usize,
    /// Seed the sequence was generated from.
    pub seed: u64,
    /// Degradations applied to the images (never to the truth), in order.
    #[serde(default)]
    pub degradations: Vec<Degradation>,
}

/// One frame: its image, its truth, and the dense truth towards the next frame.
#[derive(Clone, Debug)]
pub struct Frame {
    pub image: GrayImage,
    pub truth: FrameTruth,
    /// Dense truth from this frame to the next; `None` for the last frame or when unknown.
    pub pair: Option<PairTruth>,
}

/// A stream of frames.
pub trait Sequence: Send {
    /// The sequence's description.
    fn info(&self) -> &SequenceInfo;

    /// The next frame, `None` at the end.
    fn next_frame(&mut self) -> Option<Result<Frame, DatasetError>>;

    /// Hands a frame the caller has finished with back to the stream, which may reuse its
    /// buffers for a later frame (a generated flight then refills the image and truth
    /// buffers instead of allocating and zero-filling about 13 MB a 1280x720 frame). The
    /// frames delivered are the same either way. The default drops it.
    fn recycle(&mut self, frame: Frame) {
        drop(frame);
    }
}

impl<S: Sequence + ?Sized> Sequence for Box<S> {
    fn info(&self) -> &SequenceInfo {
        (**self).info()
    }
    fn next_frame(&mut self) -> Option<Result<Frame, DatasetError>> {
        (**self).next_frame()
    }
    fn recycle(&mut self, frame: Frame) {
        (**self).recycle(frame);
    }
}

/// A sequence held in memory (for tests and short clips).
#[derive(Clone, Debug)]
pub struct VecSequence {
    info: SequenceInfo,
    frames: std::collections::VecDeque<Frame>,
}

impl VecSequence {
    /// Wraps frames; `info.frames` is set to their number.
    #[must_use]
    pub fn new(mut info: SequenceInfo, frames: Vec<Frame>) -> Self {
        info.frames = frames.len();
        Self {
            info,
            frames: frames.into(),
        }
    }
}

impl Sequence for VecSequence {
    fn info(&self) -> &SequenceInfo {
        &self.info
    }
    fn next_frame(&mut self) -> Option<Result<Frame, DatasetError>> {
        self.frames.pop_front().map(Ok)
    }
}
