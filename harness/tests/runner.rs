//! The runner against test doubles: a synthetic sequence factory and pipelines whose outputs
//! are known exactly, so the rows, the failure isolation and the determinism can be checked
//! without the renderer or the real methods.

use datasets::suite::{RunMode, Suite};
use datasets::{
    FlowField, Frame, FrameTruth, GrayImage, Intrinsics, PairTruth, Scenario, Sequence, SequenceInfo,
    VecSequence,
};
use harness::error::MethodError;
use harness::flow::FlowMethod;
use harness::params::ParamMap;
use harness::pipelines::{Estimate, FrameEstimate, Pipeline, PipelineRun};
use harness::runner::{self, MethodFactory, RunConfig};

/// Frames of a flight north at the scenario's speed; the frame content is irrelevant here.
struct Doubles;

impl MethodFactory for Doubles {
    fn sequence(&self, s: &Scenario) -> Result<Box<dyn Sequence>, String> {
        if s.speed_mps > 90.0 {
            return Err("the double cannot fly that fast".into());
        }
        let info = SequenceInfo {
            scene: s.scene.name().into(),
            intrinsics: Intrinsics::from_hfov(s.width, s.height, s.hfov_deg).map_err(|e| e.to_string())?,
            fps: s.fps,
            frames: s.frames,
            seed: s.seed,
            degradations: Vec::new(),
        };
        let frames = (0..s.frames)
            .map(|k| Frame {
                image: GrayImage::new(s.width, s.height),
                truth: FrameTruth {
                    index: k,
                    t_s: k as f64 / s.fps,
                    velocity_ned_mps: [s.speed_mps, 0.0, 0.0],
                    position_ned_m: [s.speed_mps * k as f64 / s.fps, 0.0, 0.0],
                    ..FrameTruth::default()
                },
                pair: (k + 1 < s.frames).then(|| PairTruth {
                    flow: FlowField::uniform(s.width, s.height, 1.0, 0.0),
                    depth: None,
                    ttc: None,
                    obstacle_ids: None,
                }),
            })
            .collect();
        Ok(Box::new(VecSequence::new(info, frames)))
    }

    fn pipeline(&self, name: &str, params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
        let bias = match params.get("bias") {
            Some(harness::ParamValue::Float(b)) => *b,
            Some(harness::ParamValue::Int(b)) => *b as f64,
            _ => 0.0,
        };
        match name {
            "offset" => Ok(Box::new(Offset { bias, panic_at: None })),
            "panics" => Ok(Box::new(Offset {
                bias,
                panic_at: Some(2),
            })),
            _ => Err(MethodError::UnknownMethod {
                kind: "pipeline",
                name: name.into(),
                suggestion: None,
            }),
        }
    }

    fn flow(&self, name: &str, _: &ParamMap) -> Result<FlowMethod, MethodError> {
        Err(MethodError::UnknownMethod {
            kind: "flow method",
            name: name.into(),
            suggestion: None,
        })
    }
}

/// Reports the true velocity plus `bias` north; panics at frame `panic_at` when set.
struct Offset {
    bias: f64,
    panic_at: Option<usize>,
}

impl Pipeline for Offset {
    fn name(&self) -> &str {
        "offset"
    }
    fn params(&self) -> ParamMap {
        ParamMap::new()
    }
    fn columns(&self) -> Vec<&'static str> {
        vec!["v_north_mps", "v_east_mps"]
    }
    fn start(&self, _: &SequenceInfo) -> Result<Box<dyn PipelineRun + '_>, MethodError> {
        Ok(Box::new(OffsetRun { p: self }))
    }
}

struct OffsetRun<'a> {
    p: &'a Offset,
}

impl PipelineRun for OffsetRun<'_> {
    fn push(&mut self, frame: &Frame) -> Result<Option<FrameEstimate>, MethodError> {
        assert!(
            self.p.panic_at != Some(frame.truth.index),
            "boom at frame {}",
            frame.truth.index
        );
        let v = frame.truth.velocity_ned_mps;
        Ok(Some(FrameEstimate {
            frame: frame.truth.index,
            t_s: frame.truth.t_s,
            values: vec![Estimate::Value(v[0] + self.p.bias), Estimate::Value(v[1])],
            labels: Vec::new(),
        }))
    }
}

const SUITE: &str = r#"
name = "doubles"
metrics = ["speed"]
[base]
scene = "forest"
width = 8
height = 6
frames = 5
[sweep]
speed_mps = [10, 20, 95]
[[methods]]
label = "offset"
name = "offset"
params = { bias = 1.5 }
[[methods]]
label = "panics"
name = "panics"
"#;

fn run(threads: usize, dir: &std::path::Path) -> runner::RunOutcome {
    let suite = Suite::from_toml_str(SUITE, "test").unwrap();
    let config = RunConfig {
        mode: None,
        out_dir: dir.to_path_buf(),
        shard: None,
        resume: false,
        threads,
        progress: false,
    };
    runner::run(&[(suite, RunMode::Default)], &config, &Doubles).unwrap()
}

#[test]
fn errors_and_panics_become_rows_and_the_other_methods_keep_theirs() {
    let tmp = tempfile::tempdir().unwrap();
    let outcome = run(2, tmp.path());
    let r = &outcome.suites[0].results;
    // Two scenarios x the panicking method, plus the scenario whose sequence fails (both methods).
    assert_eq!(outcome.failures, 4);
    let value = |scenario: &str, method: &str, metric: &str| {
        r.summary
            .iter()
            .find(|s| s.scenario == scenario && s.method == method && s.metric == metric)
            .unwrap_or_else(|| panic!("{scenario}/{method}/{metric}: {:#?}", r.summary))
            .clone()
    };
    let mean = value("speed_mps=10", "offset", "v_north_error_mean_mps");
    assert_eq!(
        (mean.value, mean.count, mean.status.as_str()),
        (Some(1.5), 5, "ok")
    );
    assert_eq!(
        value("speed_mps=20", "offset", "v_north_error_std_mps").value,
        Some(0.0)
    );
    let boom = value("speed_mps=10", "panics", "run");
    assert_eq!(boom.status, "error");
    assert!(boom.message.contains("boom at frame 2"), "{}", boom.message);
    let failed = value("speed_mps=95", "offset", "run");
    assert!(
        failed.message.contains("cannot fly that fast"),
        "{}",
        failed.message
    );
    // Frames before the panic are kept; every frame of the healthy method is there.
    let rows = |method: &str| {
        r.frames
            .iter()
            .filter(|f| f.scenario == "speed_mps=10" && f.method == method)
            .count()
    };
    assert_eq!((rows("offset"), rows("panics")), (10, 4));
}

#[test]
fn one_thread_and_four_threads_give_identical_results() {
    let a = tempfile::tempdir().unwrap();
    let b = tempfile::tempdir().unwrap();
    let one = run(1, a.path());
    let four = run(4, b.path());
    assert_eq!(one.suites[0].results.frames, four.suites[0].results.frames);
    assert_eq!(one.suites[0].results.summary, four.suites[0].results.summary);
    assert_eq!(one.suites[0].results.scenarios, four.suites[0].results.scenarios);
}
