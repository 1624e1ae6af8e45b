//! TTC from the divergence of an affine flow fit (`ttc-divergence`), the comparison variant of
//! the FOE method as onboard MAV stacks compute it (e.g. the size-divergence and affine
//! optical-flow estimators of Paparazzi's `opticflow` module).
//!
//! Algorithm, per frame pair: fit u = a0 + a1 x' + a2 y', v = b0 + b1 x' + b2 y' by least
//! squares over the flow vectors (x' = x - cx, y' = y - cy, the principal point). For a
//! fronto-parallel approach the flow is u = x' V dt / (Z - V dt), so a1 = b2 = dt / tau at the
//! second frame and the divergence D = a1 + b2 = 2 dt / tau: tau = 2 dt / D. A non-positive
//! divergence is not an approach (missing). The paper's filter and alarm follow as in
//! [`super::ttc_foe`].
//!
//! Conventions: image x right, y down; TTC in seconds; the flow from frame k-1 to k is reported
//! at frame k.

use datasets::{Frame, SequenceInfo};

use super::flow_input::{FlowChoice, FlowSampler, FlowVector};
use super::ttc_foe::{TTC_COLUMNS, TtcFilter, TtcFoeParams, filtered_columns, read_common};
use super::{Estimate, FrameEstimate, ParamSpec, Pipeline, PipelineRun, PipelineSpec, missing_row};
use crate::error::MethodError;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The registry name.
pub const NAME: &str = "ttc-divergence";

const COLUMNS: [&str; 4] = [TTC_COLUMNS[0], TTC_COLUMNS[1], TTC_COLUMNS[2], "divergence_per_s"];

/// The registry entry.
#[must_use]
pub fn spec() -> PipelineSpec {
    let d = TtcFoeParams::default();
    PipelineSpec {
        name: NAME,
        summary: "TTC from the divergence of an affine flow fit, tau = 2 dt / div, filtered",
        columns: COLUMNS.to_vec(),
        labels: Vec::new(),
        params: vec![
            ParamSpec::new(
                "flow",
                "lucas-kanade",
                "flow method by name (or `truth`), with flow.KEY params",
            ),
            ParamSpec::new("flow_step", d.flow_step, "grid stride for dense flow, pixels"),
            ParamSpec::new(
                "min_flow_px",
                d.min_flow_px,
                "shorter vectors are dropped, pixels",
            ),
            ParamSpec::new(
                "min_vectors",
                d.min_vectors,
                "fewer usable vectors: missing estimate",
            ),
            ParamSpec::new("filter_n", d.filter_n, "moving-average length N (as ttc-foe)"),
            ParamSpec::new(
                "alarm_ttc_s",
                d.alarm_ttc_s,
                "alarm when the filtered TTC is below, s",
            ),
        ],
    }
}

/// Builds `ttc-divergence`.
pub fn build(params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
    let d = TtcFoeParams::default();
    let mut r = ParamReader::new(NAME, params);
    let flow = FlowChoice::read(&mut r, "lucas-kanade", ParamMap::new())?;
    let (flow_step, min_flow_px, min_vectors, filter_n, alarm_ttc_s) = read_common(&mut r, &d)?;
    r.finish()?;
    Ok(Box::new(TtcDivergence {
        flow,
        flow_step,
        min_flow_px,
        min_vectors,
        filter_n,
        alarm_ttc_s,
    }))
}

/// The divergence pipeline.
pub struct TtcDivergence {
    flow: FlowChoice,
    flow_step: usize,
    min_flow_px: f64,
    min_vectors: usize,
    filter_n: usize,
    alarm_ttc_s: f64,
}

impl Pipeline for TtcDivergence {
    fn name(&self) -> &str {
        NAME
    }

    fn params(&self) -> ParamMap {
        let mut m = ParamMap::new();
        m.insert("flow".into(), self.flow.param_value());
        m.insert("flow_step".into(), ParamValue::Int(self.flow_step as i64));
        m.insert("min_flow_px".into(), ParamValue::Float(self.min_flow_px));
        m.insert("min_vectors".into(), ParamValue::Int(self.min_vectors as i64));
        m.insert("filter_n".into(), ParamValue::Int(self.filter_n as i64));
        m.insert("alarm_ttc_s".into(), ParamValue::Float(self.alarm_ttc_s));
        m
    }

    fn columns(&self) -> Vec<&'static str> {
        COLUMNS.to_vec()
    }

    fn start(&self, info: &SequenceInfo) -> Result<Box<dyn PipelineRun + '_>, MethodError> {
        super::check_sequence(NAME, info, 2)?;
        Ok(Box::new(DivergenceRun {
            pipeline: self,
            sampler: self.flow.sampler(self.flow_step),
            filter: TtcFilter::new(self.filter_n),
            dt: 1.0 / info.fps,
            centre: [info.intrinsics.cx, info.intrinsics.cy],
        }))
    }
}

struct DivergenceRun<'a> {
    pipeline: &'a TtcDivergence,
    sampler: FlowSampler<'a>,
    filter: TtcFilter,
    dt: f64,
    centre: [f64; 2],
}

impl PipelineRun for DivergenceRun<'_> {
    fn push(&mut self, frame: &Frame) -> Result<Option<FrameEstimate>, MethodError> {
        let Some(vectors) = self.sampler.push(frame)? else {
            return Ok(None);
        };
        let p = self.pipeline;
        let usable: Vec<FlowVector> = vectors
            .into_iter()
            .filter(|s| s.length() >= p.min_flow_px)
            .collect();
        let divergence = if usable.len() < p.min_vectors {
            Err(format!(
                "no usable vectors: {} usable, {} needed",
                usable.len(),
                p.min_vectors
            ))
        } else {
            affine_divergence(&usable, self.centre)
        };
        let ttc = match &divergence {
            Ok(div) if *div > 0.0 => Estimate::finite_or(2.0 * self.dt / div, "divergence too small"),
            Ok(_) => Estimate::Missing("not approaching: the divergence is not positive".into()),
            Err(reason) => Estimate::Missing(reason.clone()),
        };
        let mut values = filtered_columns(&mut self.filter, ttc, p.alarm_ttc_s);
        values.push(match divergence {
            Ok(div) => Estimate::finite_or(div / self.dt, "divergence not finite"),
            Err(_) => Estimate::Missing(missing_row(&values[0])),
        });
        Ok(Some(FrameEstimate {
            frame: frame.truth.index,
            t_s: frame.truth.t_s,
            values,
            labels: Vec::new(),
        }))
    }
}

/// The divergence a1 + b2 (per frame interval) of the least-squares affine fit of the flow about
/// `centre`; an error when the anchors do not span the image plane.
pub fn affine_divergence(vectors: &[FlowVector], centre: [f64; 2]) -> Result<f64, String> {
    let [a, b] = fit_affine(vectors, centre)?;
    Ok(a[1] + b[2])
}

/// Least-squares affine flow [a0, a1, a2], [b0, b1, b2] about `centre`.
pub fn fit_affine(vectors: &[FlowVector], centre: [f64; 2]) -> Result<[[f64; 3]; 2], String> {
    let mut m = nalgebra::Matrix3::<f64>::zeros();
    let mut ru = nalgebra::Vector3::<f64>::zeros();
    let mut rv = nalgebra::Vector3::<f64>::zeros();
    for s in vectors {
        let row = nalgebra::Vector3::new(1.0, s.x - centre[0], s.y - centre[1]);
        m += row * row.transpose();
        ru += row * s.u;
        rv += row * s.v;
    }
    let scale = m.abs().max();
    let chol = (scale > 0.0)
        .then(|| (m / scale).cholesky())
        .flatten()
        .ok_or("degenerate affine fit: the flow anchors are collinear")?;
    // Collinear anchors give a numerically positive-definite but useless matrix.
    let diag_min = (0..3).map(|i| chol.l()[(i, i)]).fold(f64::INFINITY, f64::min);
    if diag_min < 1e-6 {
        return Err("degenerate affine fit: the flow anchors are collinear".into());
    }
    let a = chol.solve(&(ru / scale));
    let b = chol.solve(&(rv / scale));
    Ok([[a[0], a[1], a[2]], [b[0], b[1], b[2]]])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn affine_fit_gives_two_over_tau_for_a_fronto_parallel_approach() {
        let centre = [159.5, 119.5];
        let tau_frames = 17.0;
        // FOE off-centre (a lateral component) changes a0, b0 but not the divergence.
        let foe = [180.0, 100.0];
        let vectors: Vec<FlowVector> = (0..200)
            .map(|i| {
                let (x, y) = (f64::from(i % 20) * 16.0, f64::from(i / 20) * 24.0);
                FlowVector {
                    x,
                    y,
                    u: (x - foe[0]) / tau_frames,
                    v: (y - foe[1]) / tau_frames,
                }
            })
            .collect();
        let div = affine_divergence(&vectors, centre).unwrap();
        assert!((2.0 / div - tau_frames).abs() < 1e-9, "{div}");
    }

    #[test]
    fn collinear_anchors_are_degenerate() {
        let vectors: Vec<FlowVector> = (0..30)
            .map(|i| FlowVector {
                x: f64::from(i),
                y: 5.0,
                u: 1.0,
                v: 0.0,
            })
            .collect();
        assert!(
            affine_divergence(&vectors, [0.0, 0.0])
                .unwrap_err()
                .contains("degenerate")
        );
    }
}
