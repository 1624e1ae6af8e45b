//! Flight speed from the global flow of a downward camera (Fathurrahman, Jenie, Arifianto,
//! Muhammad; `../shared/papers/002_*.txt`): `speed-median` and `speed-mean`.
//!
//! Algorithm, per frame pair (k-1, k):
//! 1. Dense flow: Farneback with the paper's MATLAB settings by default (NumPyramidLevels 3,
//!    PyramidScale 0.5, NumIterations 3, NeighborhoodSize 5, FilterSize 60, passed by those
//!    names to the flow registry, which maps them onto its own), or any method named by `flow`.
//! 2. Global flow (OF_x, OF_y): the median (or mean) of the valid field, each component apart,
//!    as the paper's MATLAB `median`/`mean` of the flow matrices.
//! 3. Velocity: V_N = -(h / f_x) OF_x fps and V_E = -(h / f_y) OF_y fps, with h the reference
//!    altitude `altitude_m` (the estimator is told the reference, not the truth) and f from the
//!    sequence intrinsics. Attitude is taken as zero, as in the paper: camera x = body x = north,
//!    camera y = body y = east.
//! 4. Position: north_m, east_m integrated from zero at frame 0, one frame interval per pair.
//!
//! Biases this keeps, as the paper reports them: a tilted camera sees a depth that varies over
//! the image and a foreshortened flow, so the median underestimates; a wrong reference scales
//! the estimate by h_ref / h_true (25 h_ref / h - 25 at 25 m/s).

use datasets::{Frame, SequenceInfo};

use super::flow_input::{FlowChoice, FlowSampler};
use super::ttc_foe::Aggregate;
use super::{Estimate, FrameEstimate, ParamSpec, Pipeline, PipelineRun, PipelineSpec};
use crate::error::MethodError;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The output columns (DESIGN section 7: `v_north_mps, v_east_mps`, then the position).
pub const SPEED_COLUMNS: [&str; 4] = ["v_north_mps", "v_east_mps", "north_m", "east_m"];

/// The paper's Farneback settings, in MATLAB's names (`opticalFlowFarneback`).
#[must_use]
pub fn paper_farneback_params() -> ParamMap {
    let mut m = ParamMap::new();
    m.insert("NumPyramidLevels".into(), ParamValue::Int(3));
    m.insert("PyramidScale".into(), ParamValue::Float(0.5));
    m.insert("NumIterations".into(), ParamValue::Int(3));
    m.insert("NeighborhoodSize".into(), ParamValue::Int(5));
    m.insert("FilterSize".into(), ParamValue::Int(60));
    m
}

/// The paper's reference altitude, m.
pub const PAPER_ALTITUDE_M: f64 = 100.0;

/// Registry entries of `speed-median` and `speed-mean`.
#[must_use]
pub fn specs() -> Vec<PipelineSpec> {
    [
        (
            "speed-median",
            "median",
            "V_N, V_E = -(h/f) median flow * fps, integrated (Fathurrahman et al.)",
        ),
        (
            "speed-mean",
            "mean",
            "speed-median with the mean of the flow field",
        ),
    ]
    .iter()
    .map(|&(name, aggregate, summary)| PipelineSpec {
        name,
        summary,
        columns: SPEED_COLUMNS.to_vec(),
        labels: Vec::new(),
        params: vec![
            ParamSpec::new(
                "flow",
                "farneback",
                "dense flow method (default: the paper's MATLAB settings), or `truth`",
            ),
            ParamSpec::new("aggregate", aggregate, "global flow: median or mean of the field"),
            ParamSpec::new(
                "altitude_m",
                ParamValue::Float(PAPER_ALTITUDE_M),
                "reference altitude h told to the estimator, m",
            ),
            ParamSpec::new("flow_step", 1, "grid stride over the dense field, pixels"),
        ],
    })
    .collect()
}

/// Builds `speed-median` or `speed-mean`.
pub fn build(name: &'static str, params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
    let default_aggregate = if name == "speed-mean" { "mean" } else { "median" };
    let mut r = ParamReader::new(name, params);
    let flow = FlowChoice::read(&mut r, "farneback", paper_farneback_params())?;
    let aggregate = match r.choice("aggregate", default_aggregate, &["median", "mean"])? {
        "mean" => Aggregate::Mean,
        _ => Aggregate::Median,
    };
    let altitude_m = r.float("altitude_m", PAPER_ALTITUDE_M, 0.1..=100_000.0)?;
    let flow_step = r.usize("flow_step", 1, 1..=256)?;
    r.finish()?;
    Ok(Box::new(SpeedFromFlow {
        name,
        flow,
        aggregate,
        altitude_m,
        flow_step,
    }))
}

/// The global-flow speed pipeline.
pub struct SpeedFromFlow {
    name: &'static str,
    flow: FlowChoice,
    aggregate: Aggregate,
    altitude_m: f64,
    flow_step: usize,
}

impl Pipeline for SpeedFromFlow {
    fn name(&self) -> &str {
        self.name
    }

    fn params(&self) -> ParamMap {
        let mut m = ParamMap::new();
        m.insert("flow".into(), self.flow.param_value());
        let aggregate = match self.aggregate {
            Aggregate::Median => "median",
            Aggregate::Mean => "mean",
        };
        m.insert("aggregate".into(), ParamValue::Str(aggregate.into()));
        m.insert("altitude_m".into(), ParamValue::Float(self.altitude_m));
        m.insert("flow_step".into(), ParamValue::Int(self.flow_step as i64));
        m
    }

    fn columns(&self) -> Vec<&'static str> {
        SPEED_COLUMNS.to_vec()
    }

    fn start(&self, info: &SequenceInfo) -> Result<Box<dyn PipelineRun + '_>, MethodError> {
        super::check_sequence(self.name, info, 2)?;
        Ok(Box::new(SpeedRun {
            pipeline: self,
            sampler: self.flow.sampler(self.flow_step),
            position: PositionIntegrator::default(),
            scale: [
                -self.altitude_m / info.intrinsics.fx * info.fps,
                -self.altitude_m / info.intrinsics.fy * info.fps,
            ],
            dt: 1.0 / info.fps,
        }))
    }
}

/// Integrates velocity into position, holding through frames without an estimate.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PositionIntegrator {
    north_east_m: [f64; 2],
}

impl PositionIntegrator {
    /// Adds one interval at `velocity` (if known); returns the position.
    pub fn step(&mut self, velocity: Option<[f64; 2]>, dt: f64) -> [f64; 2] {
        if let Some([vn, ve]) = velocity {
            self.north_east_m[0] += vn * dt;
            self.north_east_m[1] += ve * dt;
        }
        self.north_east_m
    }
}

/// The four speed columns from a velocity (or the reason there is none) and the position.
pub(super) fn speed_columns(velocity: Result<[f64; 2], String>, position: [f64; 2]) -> Vec<Estimate> {
    let mut values = match velocity {
        Ok([vn, ve]) => vec![
            Estimate::finite_or(vn, "velocity not finite"),
            Estimate::finite_or(ve, "velocity not finite"),
        ],
        Err(reason) => vec![Estimate::Missing(reason.clone()), Estimate::Missing(reason)],
    };
    values.push(Estimate::finite_or(position[0], "position not finite"));
    values.push(Estimate::finite_or(position[1], "position not finite"));
    values
}

struct SpeedRun<'a> {
    pipeline: &'a SpeedFromFlow,
    sampler: FlowSampler<'a>,
    position: PositionIntegrator,
    scale: [f64; 2],
    dt: f64,
}

impl PipelineRun for SpeedRun<'_> {
    fn push(&mut self, frame: &Frame) -> Result<Option<FrameEstimate>, MethodError> {
        let Some(vectors) = self.sampler.push(frame)? else {
            return Ok(None);
        };
        let mut us: Vec<f64> = vectors.iter().map(|s| s.u).collect();
        let mut vs: Vec<f64> = vectors.iter().map(|s| s.v).collect();
        let agg = self.pipeline.aggregate;
        let velocity = match (agg.apply(&mut us), agg.apply(&mut vs)) {
            (Some(of_x), Some(of_y)) => Ok([self.scale[0] * of_x, self.scale[1] * of_y]),
            _ => Err("no usable vectors: the flow field has no valid pixel".to_string()),
        };
        let position = self.position.step(velocity.as_ref().ok().copied(), self.dt);
        Ok(Some(FrameEstimate {
            frame: frame.truth.index,
            t_s: frame.truth.t_s,
            values: speed_columns(velocity, position),
            labels: Vec::new(),
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::params::parse_key_values;
    use datasets::{FlowField, FrameTruth, GrayImage, Intrinsics, PairTruth};

    fn frame(k: usize, fps: f64, flow: Option<FlowField>) -> Frame {
        Frame {
            image: GrayImage::new(64, 36),
            truth: FrameTruth {
                index: k,
                t_s: k as f64 / fps,
                ..FrameTruth::default()
            },
            pair: flow.map(|flow| PairTruth {
                flow,
                depth: None,
                ttc: None,
                obstacle_ids: None,
            }),
        }
    }

    #[test]
    fn uniform_truth_flow_gives_the_papers_formula_and_integrates() {
        let fps = 30.0;
        let cam = Intrinsics::from_hfov(64, 36, 60.0).unwrap();
        let info = SequenceInfo {
            scene: "synthetic".into(),
            intrinsics: cam,
            fps,
            frames: 4,
            seed: 0,
            degradations: Vec::new(),
        };
        // 25 m/s north at 100 m: OF_x = -f u / (h fps).
        let of_x = -(cam.fx * 25.0 / 100.0 / fps) as f32;
        let p = build("speed-median", &parse_key_values(&["flow=truth".into()]).unwrap()).unwrap();
        let mut run = p.start(&info).unwrap();
        assert!(
            run.push(&frame(0, fps, Some(FlowField::uniform(64, 36, of_x, 0.0))))
                .unwrap()
                .is_none()
        );
        let mut last = None;
        for k in 1..4 {
            last = run
                .push(&frame(k, fps, Some(FlowField::uniform(64, 36, of_x, 0.0))))
                .unwrap();
        }
        let est = last.unwrap();
        assert!((est.values[0].value().unwrap() - 25.0).abs() < 1e-4, "{est:?}");
        assert!(est.values[1].value().unwrap().abs() < 1e-9);
        assert!(
            (est.values[2].value().unwrap() - 3.0 * 25.0 / fps).abs() < 1e-4,
            "{est:?}"
        );
    }

    #[test]
    fn an_all_invalid_field_is_missing_not_nan() {
        let cam = Intrinsics::from_hfov(64, 36, 60.0).unwrap();
        let info = SequenceInfo {
            scene: "synthetic".into(),
            intrinsics: cam,
            fps: 30.0,
            frames: 2,
            seed: 0,
            degradations: Vec::new(),
        };
        let p = build("speed-mean", &parse_key_values(&["flow=truth".into()]).unwrap()).unwrap();
        let mut run = p.start(&info).unwrap();
        run.push(&frame(0, 30.0, Some(FlowField::new(64, 36)))).unwrap();
        let est = run.push(&frame(1, 30.0, None)).unwrap().unwrap();
        assert!(matches!(est.values[0], Estimate::Missing(_)), "{est:?}");
        assert_eq!(est.values[2], Estimate::Value(0.0));
    }
}
