//! The flow a pipeline consumes, as a list of vectors: from any registered flow method (sparse
//! tracks, or a dense field sampled on a grid) or from the truth of the frame pair (the oracle
//! behind the papers' "analytic" columns).
//!
//! A pipeline names its flow with the `flow` parameter: `flow = "lucas-kanade"`,
//! `flow = "truth"`, or a table `flow = { method = "farneback", levels = 2 }` (on the command
//! line `--param flow=farneback --param flow.levels=2`). The vectors of frame k are the flow from
//! frame k-1 to frame k, anchored at their pixel in frame k-1.
//!
//! Conventions: x = column right, y = row down, pixel centres at integers; flow in pixels per
//! frame interval.

use datasets::{Frame, GrayImage};

use crate::error::MethodError;
use crate::flow::registry::build_flow;
use crate::flow::{DenseFlowStream, FlowMethod};
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The name that selects the truth flow of the frame pair.
pub const TRUTH_FLOW: &str = "truth";

/// One flow vector: its anchor in the first frame and its displacement, pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FlowVector {
    pub x: f64,
    pub y: f64,
    pub u: f64,
    pub v: f64,
}

impl FlowVector {
    /// The displacement length, pixels.
    #[must_use]
    pub fn length(&self) -> f64 {
        self.u.hypot(self.v)
    }
}

/// Where the flow comes from.
pub enum FlowSource {
    /// The truth flow of the pair (an oracle: perfect flow through the pipeline's estimator).
    Truth,
    /// A registered method.
    Method(FlowMethod),
}

/// A flow choice with the parameters it was built with.
pub struct FlowChoice {
    pub name: String,
    /// The method's own parameters as given (defaults are filled in by the method).
    pub given: ParamMap,
    pub source: FlowSource,
}

impl FlowChoice {
    /// Reads the `flow` parameter (default `default_method` with `default_params`, which are
    /// used only when the user did not name a method).
    pub fn read(
        reader: &mut ParamReader<'_>,
        default_method: &str,
        default_params: ParamMap,
    ) -> Result<Self, MethodError> {
        let (name, given) = match reader.method("flow")? {
            Some((name, given)) => (name, given),
            None => (default_method.to_string(), default_params),
        };
        let source = if name == TRUTH_FLOW {
            if let Some(key) = given.keys().next() {
                return Err(MethodError::BadParameter {
                    method: TRUTH_FLOW.into(),
                    name: format!("flow.{key}"),
                    reason: "the truth flow takes no parameters".into(),
                });
            }
            FlowSource::Truth
        } else {
            FlowSource::Method(build_flow(&name, &given)?)
        };
        Ok(Self { name, given, source })
    }

    /// The `flow` parameter as reported in a pipeline's [`crate::pipelines::Pipeline::params`]:
    /// a table with `method` and every parameter in use.
    #[must_use]
    pub fn param_value(&self) -> ParamValue {
        let mut table = match &self.source {
            FlowSource::Truth => ParamMap::new(),
            FlowSource::Method(m) => m.params(),
        };
        table.insert("method".into(), ParamValue::Str(self.name.clone()));
        ParamValue::Table(table)
    }

    /// Whether the source gives a dense field (truth counts as dense).
    #[must_use]
    pub fn is_dense(&self) -> bool {
        !matches!(self.source, FlowSource::Method(FlowMethod::Sparse(_)))
    }

    /// A sampler over a sequence; dense fields are sampled every `step` pixels.
    #[must_use]
    pub fn sampler(&self, step: usize) -> FlowSampler<'_> {
        let dense = match &self.source {
            FlowSource::Method(FlowMethod::Dense(m)) => Some(m.stream()),
            _ => None,
        };
        FlowSampler {
            choice: self,
            step: step.max(1),
            dense,
            previous: None,
        }
    }
}

/// Turns a frame stream into per-pair flow vectors.
pub struct FlowSampler<'a> {
    choice: &'a FlowChoice,
    step: usize,
    dense: Option<Box<dyn DenseFlowStream + 'a>>,
    /// The previous frame's image and pair truth.
    previous: Option<(GrayImage, Option<datasets::FlowField>)>,
}

impl FlowSampler<'_> {
    /// Feeds a frame; returns the vectors from the previous frame to this one (`None` for the
    /// first frame).
    pub fn push(&mut self, frame: &Frame) -> Result<Option<Vec<FlowVector>>, MethodError> {
        let dense_field = match &mut self.dense {
            Some(stream) => stream.push(&frame.image)?,
            None => None,
        };
        let previous = self
            .previous
            .replace((frame.image.clone(), frame.pair.as_ref().map(|p| p.flow.clone())));
        let Some((prev_image, prev_truth)) = previous else {
            return Ok(None);
        };
        let vectors = match &self.choice.source {
            FlowSource::Truth => {
                let Some(field) = prev_truth else {
                    return Err(MethodError::BadInput {
                        method: TRUTH_FLOW.into(),
                        reason: format!(
                            "frame {} has no truth flow towards the next frame (a recorded sequence?)",
                            frame.truth.index.saturating_sub(1)
                        ),
                    });
                };
                sample_field(&field, self.step)
            }
            FlowSource::Method(FlowMethod::Dense(_)) => match dense_field {
                Some(field) => sample_field(&field, self.step),
                None => Vec::new(),
            },
            FlowSource::Method(FlowMethod::Sparse(m)) => m
                .detect_and_track(&prev_image, &frame.image)?
                .iter()
                .filter_map(|t| {
                    t.flow().map(|[u, v]| FlowVector {
                        x: f64::from(t.point[0]),
                        y: f64::from(t.point[1]),
                        u: f64::from(u),
                        v: f64::from(v),
                    })
                })
                .collect(),
        };
        Ok(Some(vectors))
    }
}

/// The valid vectors of a field on a grid of stride `step`, offset to centre the grid.
#[must_use]
pub fn sample_field(field: &datasets::FlowField, step: usize) -> Vec<FlowVector> {
    let step = step.max(1);
    let (w, h) = field.dimensions();
    let (x0, y0) = ((w.saturating_sub(1) % step) / 2, (h.saturating_sub(1) % step) / 2);
    let mut out = Vec::with_capacity((w / step + 1) * (h / step + 1));
    for y in (y0..h).step_by(step) {
        for x in (x0..w).step_by(step) {
            if let Some((u, v)) = field.get(x, y)
                && u.is_finite()
                && v.is_finite()
            {
                out.push(FlowVector {
                    x: x as f64,
                    y: y as f64,
                    u: f64::from(u),
                    v: f64::from(v),
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_keeps_valid_vectors_on_a_centred_grid() {
        let mut field = datasets::FlowField::from_fn(9, 5, |x, y| Some((x as f32, y as f32)));
        field.set_invalid(4, 2);
        let v = sample_field(&field, 4);
        // x in {0, 4, 8}, y in {0, 4}: six anchors, all valid.
        assert_eq!(v.len(), 6);
        assert!(v.iter().all(|s| s.u == s.x && s.v == s.y));
        let all = sample_field(&field, 1);
        assert_eq!(all.len(), 44);
    }
}
