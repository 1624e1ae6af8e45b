//! The seed papers' pipelines run over a sequence: each turns a stream of frames into one
//! row of estimates per frame.
//!
//! A [`Pipeline`] is built from parameters; [`Pipeline::start`] gives a [`PipelineRun`]
//! that is fed frames in order and answers with a [`FrameEstimate`] per frame. Frames carry
//! their truth, which a pipeline may use only where it stands for a sensor the paper assumes
//! (an IMU attitude, a barometric altitude) or where it is explicitly an oracle (the `truth`
//! flow method used for the papers' analytic columns).
//!
//! The registry ([`registry::build_pipeline`], [`registry::pipeline_specs`]) lists every
//! pipeline with its parameters and defaults:
//! - [`ttc_foe`]: `ttc-foe`, `ttc-foe-robust`, `ttc-foe-mean` (paper 000);
//! - [`divergence`]: `ttc-divergence` (affine flow, divergence = 2 / tau);
//! - [`scale_expansion`]: `scale-expansion`, `scale-expansion-ratio` (paper 001);
//! - [`speed`]: `speed-median`, `speed-mean` (paper 002);
//! - [`geometric`]: `speed-geometric` (ground-plane back-projection, beyond paper 002).

use datasets::{Frame, SequenceInfo};

use crate::error::MethodError;
use crate::params::ParamMap;

pub use crate::flow::registry::ParamSpec;
pub use registry::{PipelineSpec, build_pipeline, pipeline_spec, pipeline_specs};

pub mod divergence;
pub mod flow_input;
pub mod geometric;
pub mod registry;
pub mod scale_expansion;
pub mod speed;
pub mod ttc_foe;

/// One output value of one frame: a number, or a missing estimate with its reason.
/// Never NaN or infinite.
#[derive(Clone, Debug, PartialEq)]
pub enum Estimate {
    Value(f64),
    Missing(String),
}

impl Estimate {
    /// A value, or `Missing(reason)` when `v` is not finite.
    #[must_use]
    pub fn finite_or(v: f64, reason: &str) -> Self {
        if v.is_finite() {
            Self::Value(v)
        } else {
            Self::Missing(reason.to_string())
        }
    }

    /// The value, if present.
    #[must_use]
    pub fn value(&self) -> Option<f64> {
        match self {
            Self::Value(v) => Some(*v),
            Self::Missing(_) => None,
        }
    }
}

/// The estimates of one frame, one per output column, in [`Pipeline::columns`] order.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEstimate {
    pub frame: usize,
    pub t_s: f64,
    pub values: Vec<Estimate>,
    /// Text outputs (e.g. `side` = left/right), by column name.
    pub labels: Vec<(String, String)>,
}

/// A pipeline with its parameters.
pub trait Pipeline: Send + Sync {
    /// Registry name (`ttc-foe`, `scale-expansion`, `speed-median`, ...).
    fn name(&self) -> &str;
    /// Every parameter with the value in use.
    fn params(&self) -> ParamMap;
    /// The numeric output columns after `frame,t_s` (DESIGN section 7 names them).
    fn columns(&self) -> Vec<&'static str>;
    /// Starts a run over a sequence.
    fn start(&self, info: &SequenceInfo) -> Result<Box<dyn PipelineRun + '_>, MethodError>;
}

/// A pipeline being fed one sequence.
pub trait PipelineRun: Send {
    /// Feeds the next frame; returns the estimate for that frame (`None` while the pipeline
    /// still fills its buffer, e.g. before the first pair).
    fn push(&mut self, frame: &Frame) -> Result<Option<FrameEstimate>, MethodError>;
}

/// Fails when a sequence has fewer than `min_frames` frames or a frame rate that is not positive.
pub(crate) fn check_sequence(name: &str, info: &SequenceInfo, min_frames: usize) -> Result<(), MethodError> {
    if info.frames < min_frames {
        return Err(MethodError::BadInput {
            method: name.to_string(),
            reason: format!(
                "the sequence has {} frame(s); this pipeline needs at least {min_frames}",
                info.frames
            ),
        });
    }
    if !(info.fps.is_finite() && info.fps > 0.0) {
        return Err(MethodError::BadInput {
            method: name.to_string(),
            reason: format!("the sequence frame rate {} is not positive", info.fps),
        });
    }
    Ok(())
}

/// The reason to give a column that is missing because `source` is.
pub(crate) fn missing_row(source: &Estimate) -> String {
    match source {
        Estimate::Missing(r) => r.clone(),
        Estimate::Value(_) => "no estimate".into(),
    }
}
