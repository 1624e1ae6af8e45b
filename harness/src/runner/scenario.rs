//! One scenario through every method of its suite: render once, stream each frame to all the
//! methods, score, and turn everything into rows.
//!
//! The sequence is rendered once per scenario and every frame is pushed to all methods (in
//! parallel over methods with rayon) before the next frame is rendered: rendering is the
//! dearest step (supersampled), so rendering per method would multiply it by the number of
//! methods, while only the current frame, the previous image and the previous truth flow are
//! held (plus each method's own state), so memory stays bounded for any sequence length.
//!
//! Each method runs under `catch_unwind`: an error or a panic stops that method on this
//! scenario and becomes an error row carrying its message; the other methods go on.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::Arc;
use std::time::Instant;

use datasets::suite::{MethodEntry, MethodRef, Scoring, Suite, SuiteScenario};
use datasets::{FlowField, Frame, FrameTruth, GrayImage, Intrinsics, Scenario};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::error::MethodError;
use crate::flow::{DenseFlowStream, FlowMethod, SparseFlow};
use crate::metrics::{self, MetricValue};
use crate::params::{ParamMap, ParamValue};
use crate::pipelines::{FrameEstimate, Pipeline, PipelineRun};
use crate::results::{FrameRow, ScenarioRow, SummaryRow, TimingRow};

use super::external::ExternalFlow;
use super::factory::MethodFactory;

/// Everything one scenario produced: the unit of the resume store and of sharding.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioResult {
    pub suite: String,
    /// Position of the scenario in the suite's expansion (the output order).
    pub index: usize,
    /// The resume key: hash of the scenario spec, the methods and the crate version.
    pub key: String,
    pub scenario: ScenarioRow,
    pub frames: Vec<FrameRow>,
    pub summary: Vec<SummaryRow>,
    pub timings: Vec<TimingRow>,
    /// Methods (or the scenario itself) that failed.
    pub failures: usize,
    /// Seconds spent rendering, in the methods, and in the runner's own scoring.
    pub render_s: f64,
    pub methods_s: f64,
    pub scoring_s: f64,
}

fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        format!("panicked: {s}")
    } else if let Some(s) = payload.downcast_ref::<String>() {
        format!("panicked: {s}")
    } else {
        "panicked".to_string()
    }
}

/// Looks a dotted key up in a scenario table.
fn scenario_field(table: &toml::Table, key: &str) -> Option<toml::Value> {
    let mut t = table;
    let mut parts = key.split('.').peekable();
    while let Some(p) = parts.next() {
        let v = t.get(p)?;
        if parts.peek().is_none() {
            return Some(v.clone());
        }
        t = v.as_table()?;
    }
    None
}

/// The method's parameters for one scenario: `"$field"` strings replaced by the scenario's value.
pub fn resolve_params(entry: &MethodEntry, scenario: &Scenario) -> Result<ParamMap, MethodError> {
    let table = scenario.to_table();
    fn convert(value: &toml::Value, name: &str, scenario: &toml::Table) -> Result<ParamValue, MethodError> {
        match value {
            toml::Value::String(s) if s.starts_with('$') => {
                let field = &s[1..];
                let v = scenario_field(scenario, field).ok_or_else(|| MethodError::BadParameter {
                    method: String::new(),
                    name: name.to_string(),
                    reason: format!("`{s}` names no scenario field"),
                })?;
                ParamValue::from_toml(&v, name)
            }
            toml::Value::Table(t) => {
                let mut map = ParamMap::new();
                for (k, v) in t {
                    map.insert(k.clone(), convert(v, &format!("{name}.{k}"), scenario)?);
                }
                Ok(ParamValue::Table(map))
            }
            other => ParamValue::from_toml(other, name),
        }
    }
    let mut map = ParamMap::new();
    for (k, v) in &entry.params {
        map.insert(k.clone(), convert(v, k, &table)?);
    }
    Ok(map)
}

/// A built method of a suite entry.
pub enum BuiltMethod {
    Pipeline(Box<dyn Pipeline>),
    Flow(FlowMethod),
}

/// Builds one suite entry for one scenario.
pub fn build_method(
    entry: &MethodEntry,
    scenario: &Scenario,
    factory: &dyn MethodFactory,
) -> Result<BuiltMethod, MethodError> {
    let params = resolve_params(entry, scenario)?;
    Ok(match &entry.method {
        MethodRef::Pipeline(name) => BuiltMethod::Pipeline(factory.pipeline(name, &params)?),
        MethodRef::Flow(name) => BuiltMethod::Flow(factory.flow(name, &params)?),
        MethodRef::External(command) => {
            if !params.is_empty() {
                return Err(MethodError::BadParameter {
                    method: entry.label.clone(),
                    name: "params".into(),
                    reason: "an external method takes its options in its command".into(),
                });
            }
            BuiltMethod::Flow(FlowMethod::Dense(Box::new(ExternalFlow::new(
                &entry.label,
                command,
            ))))
        }
    })
}

/// Truth of a pipeline output column, where the frame truth defines it.
fn column_truth(column: &str, truth: &FrameTruth, start: [f64; 3], scoring: &Scoring) -> Option<f64> {
    let nearest_obstacle_ttc = || {
        truth
            .obstacles
            .iter()
            .filter(|o| o.in_gate)
            .filter_map(|o| o.ttc_s)
            .min_by(f64::total_cmp)
    };
    let ttc = || truth.ttc_s.or_else(nearest_obstacle_ttc);
    match column {
        "v_north_mps" => Some(truth.velocity_ned_mps[0]),
        "v_east_mps" => Some(truth.velocity_ned_mps[1]),
        "v_down_mps" => Some(truth.velocity_ned_mps[2]),
        "north_m" => Some(truth.position_ned_m[0] - start[0]),
        "east_m" => Some(truth.position_ned_m[1] - start[1]),
        "ttc_s" | "ttc_filtered_s" => ttc(),
        "alarm" => ttc().map(|t| f64::from(u8::from(t < scoring.alarm_ttc_s))),
        "foe_x_px" => truth.foe_px.map(|p| p[0]),
        "foe_y_px" => truth.foe_px.map(|p| p[1]),
        "obstacle" => Some(f64::from(u8::from(
            truth
                .obstacles
                .iter()
                .any(|o| o.in_gate && o.distance_m <= scoring.detection_range_m),
        ))),
        _ => None,
    }
}

/// What every method sees of the current frame.
struct StepInput<'f> {
    frame: &'f Frame,
    prev_image: Option<&'f GrayImage>,
    /// Truth flow from the previous frame to this one.
    prev_flow_truth: Option<&'f FlowField>,
    prev_t_s: f64,
    start_position: [f64; 3],
}

enum Runner<'a> {
    Pipeline {
        columns: Vec<&'static str>,
        run: Box<dyn PipelineRun + 'a>,
    },
    Dense(Box<dyn DenseFlowStream + 'a>),
    Sparse(&'a dyn SparseFlow),
    Failed,
}

/// One method's state and accumulated outputs on one scenario.
struct MethodRun<'a> {
    label: String,
    runner: Runner<'a>,
    error: Option<String>,
    frames: Vec<FrameRow>,
    /// Per frame: (truth, estimate) for the pipeline scorers.
    estimates: Vec<(FrameTruth, FrameEstimate)>,
    flow_pairs: Vec<metrics::flow::PairFlowStats>,
    pair_ms: Vec<f64>,
}

impl MethodRun<'_> {
    fn fail(&mut self, message: String) {
        self.error = Some(message);
        self.runner = Runner::Failed;
    }

    fn step(&mut self, input: &StepInput<'_>, ctx: &Context<'_>) {
        let started = Instant::now();
        let outcome = catch_unwind(AssertUnwindSafe(|| self.compute(input)));
        let ms = started.elapsed().as_secs_f64() * 1e3;
        match outcome {
            Ok(Ok(Output::None)) => {}
            Ok(Ok(Output::Estimate(e))) => {
                self.pair_ms.push(ms);
                self.record_estimate(input, e, ctx);
            }
            Ok(Ok(Output::Flow(stats))) => {
                self.pair_ms.push(ms);
                self.record_flow(input, stats, ctx);
            }
            Ok(Err(e)) => self.fail(format!("frame {}: {e}", input.frame.truth.index)),
            Err(p) => self.fail(format!(
                "frame {}: {}",
                input.frame.truth.index,
                panic_message(p.as_ref())
            )),
        }
    }

    fn compute(&mut self, input: &StepInput<'_>) -> Result<Output, MethodError> {
        match &mut self.runner {
            Runner::Failed => Ok(Output::None),
            Runner::Pipeline { run, .. } => Ok(match run.push(input.frame)? {
                Some(e) => Output::Estimate(e),
                None => Output::None,
            }),
            Runner::Dense(stream) => {
                let flow = stream.push(&input.frame.image)?;
                Ok(match (flow, input.prev_flow_truth) {
                    (Some(f), Some(truth)) => Output::Flow(metrics::flow::score_dense(&f, truth)),
                    _ => Output::None,
                })
            }
            Runner::Sparse(method) => Ok(match (input.prev_image, input.prev_flow_truth) {
                (Some(prev), Some(truth)) => {
                    let tracks = method.detect_and_track(prev, &input.frame.image)?;
                    Output::Flow(metrics::flow::score_sparse(&tracks, truth))
                }
                _ => Output::None,
            }),
        }
    }

    fn record_estimate(&mut self, input: &StepInput<'_>, e: FrameEstimate, ctx: &Context<'_>) {
        let Runner::Pipeline { columns, .. } = &self.runner else {
            return;
        };
        let truth = &input.frame.truth;
        let labels: Vec<String> = e.labels.iter().map(|(k, v)| format!("{k}={v}")).collect();
        for (i, column) in columns.iter().enumerate() {
            let (estimate, note) = match e.values.get(i) {
                Some(crate::pipelines::Estimate::Value(v)) if v.is_finite() => (Some(*v), String::new()),
                Some(crate::pipelines::Estimate::Value(_)) => (None, "not finite".to_string()),
                Some(crate::pipelines::Estimate::Missing(r)) => (None, r.clone()),
                None => (None, "the pipeline gave no value for this column".to_string()),
            };
            let note = if i == 0 && !labels.is_empty() {
                if note.is_empty() {
                    labels.join(";")
                } else {
                    format!("{note};{}", labels.join(";"))
                }
            } else {
                note
            };
            self.frames.push(FrameRow {
                suite: ctx.suite.to_string(),
                scenario: ctx.scenario.id.clone(),
                method: self.label.clone(),
                frame: e.frame as u64,
                t_s: e.t_s,
                quantity: (*column).to_string(),
                estimate,
                truth: column_truth(column, truth, input.start_position, ctx.scoring),
                note,
            });
        }
        self.estimates.push((truth.clone(), e));
    }

    fn record_flow(
        &mut self,
        input: &StepInput<'_>,
        stats: Option<metrics::flow::PairFlowStats>,
        ctx: &Context<'_>,
    ) {
        let frame = input.frame.truth.index.saturating_sub(1) as u64;
        let row = |quantity: &str, estimate: Option<f64>, note: &str| FrameRow {
            suite: ctx.suite.to_string(),
            scenario: ctx.scenario.id.clone(),
            method: self.label.clone(),
            frame,
            t_s: input.prev_t_s,
            quantity: quantity.to_string(),
            estimate,
            truth: None,
            note: note.to_string(),
        };
        let rows: Vec<FrameRow> = match stats {
            Some(s) => vec![
                row("epe_mean_px", Some(s.epe_mean_px), ""),
                row("aae_deg", Some(s.aae_deg), ""),
                row("fl_all_pct", Some(s.fl_all_pct), ""),
                row("density_pct", Some(s.density_pct), ""),
            ],
            None => vec![row(
                "epe_mean_px",
                None,
                "no pixel with valid truth and an estimate",
            )],
        };
        self.frames.extend(rows);
        self.flow_pairs.extend(stats);
    }
}

enum Output {
    None,
    Estimate(FrameEstimate),
    Flow(Option<metrics::flow::PairFlowStats>),
}

/// What the scorers need to know about the scenario.
struct Context<'a> {
    suite: &'a str,
    scenario: &'a Scenario,
    scoring: &'a Scoring,
}

fn summary_row(ctx: &Context<'_>, label: &str, m: MetricValue) -> SummaryRow {
    SummaryRow {
        suite: ctx.suite.to_string(),
        scenario: ctx.scenario.id.clone(),
        scene: ctx.scenario.scene.name().to_string(),
        method: label.to_string(),
        metric: m.name,
        version: m.version,
        aggregation: m.aggregation.to_string(),
        status: if m.value.is_some() { "ok" } else { "missing" }.to_string(),
        value: m.value,
        count: m.count,
        message: m.message,
    }
}

fn error_row(ctx: &Context<'_>, label: &str, message: String) -> SummaryRow {
    SummaryRow {
        suite: ctx.suite.to_string(),
        scenario: ctx.scenario.id.clone(),
        scene: ctx.scenario.scene.name().to_string(),
        method: label.to_string(),
        metric: "run".to_string(),
        version: 1,
        aggregation: "status".to_string(),
        value: None,
        count: 0,
        status: "error".to_string(),
        message,
    }
}

fn bearing_deg(x_px: f64, cam: &Intrinsics) -> f64 {
    ((x_px - cam.cx) / cam.fx).atan().to_degrees()
}

/// The summary metrics of one finished method, by the suite's metric families.
fn score_method(run: &MethodRun<'_>, suite: &Suite, ctx: &Context<'_>, cam: &Intrinsics) -> Vec<MetricValue> {
    let wants = |family: &str| suite.metrics.iter().any(|m| m == family);
    let mut out = Vec::new();
    let columns: &[&'static str] = match &run.runner {
        Runner::Pipeline { columns, .. } => columns,
        _ => &[],
    };
    let col = |name: &str| columns.iter().position(|c| *c == name);
    let value = |e: &FrameEstimate, i: usize| e.values.get(i).and_then(crate::pipelines::Estimate::value);
    if wants("flow") && matches!(run.runner, Runner::Dense(_) | Runner::Sparse(_)) {
        out.extend(metrics::flow::summarize(&run.flow_pairs));
    }
    if wants("speed")
        && let (Some(n), Some(e)) = (col("v_north_mps"), col("v_east_mps"))
    {
        let frames: Vec<metrics::speed::SpeedFrame> = run
            .estimates
            .iter()
            .map(|(t, est)| metrics::speed::SpeedFrame {
                t_s: est.t_s,
                estimate: value(est, n).zip(value(est, e)).map(|(a, b)| [a, b]),
                truth: [t.velocity_ned_mps[0], t.velocity_ned_mps[1]],
            })
            .collect();
        out.extend(metrics::speed::summarize(&frames));
    }
    if wants("ttc") {
        let scoring = metrics::ttc::TtcScoring {
            min_s: ctx.scoring.ttc_min_s,
            max_s: ctx.scoring.ttc_max_s,
            alarm_s: ctx.scoring.alarm_ttc_s,
        };
        for column in ["ttc_s", "ttc_filtered_s"] {
            let Some(i) = col(column) else { continue };
            let frames: Vec<metrics::ttc::TtcFrame> = run
                .estimates
                .iter()
                .map(|(t, est)| metrics::ttc::TtcFrame {
                    t_s: est.t_s,
                    estimate: value(est, i),
                    truth: column_truth(column, t, [0.0; 3], ctx.scoring),
                })
                .collect();
            out.extend(metrics::ttc::summarize(
                column.trim_end_matches("_s"),
                &frames,
                &scoring,
            ));
        }
    }
    if wants("detection")
        && let (Some(o), Some(x)) = (col("obstacle"), col("x_px"))
    {
        let frames: Vec<metrics::detection::DetectionFrame> = run
            .estimates
            .iter()
            .map(|(t, est)| metrics::detection::DetectionFrame {
                t_s: est.t_s,
                report: match (value(est, o), value(est, x)) {
                    (Some(flag), Some(x_px)) if flag > 0.5 => Some(metrics::detection::Report {
                        bearing_deg: bearing_deg(x_px, cam),
                        side: est
                            .labels
                            .iter()
                            .find(|(k, _)| k == "side")
                            .map(|(_, v)| v.clone()),
                    }),
                    _ => None,
                },
                obstacles: t.obstacles.clone(),
            })
            .collect();
        let scoring = metrics::detection::DetectionScoring {
            range_m: ctx.scoring.detection_range_m,
            avoidance_distance_m: ctx.scoring.avoidance_distance_m,
            bearing_tolerance_deg: ctx.scoring.bearing_tolerance_deg,
        };
        let duration_s = ctx.scenario.frames as f64 / ctx.scenario.fps;
        out.extend(metrics::detection::summarize(&frames, duration_s, &scoring));
    }
    out
}

/// The scenario row of a suite scenario.
#[must_use]
pub fn scenario_row(suite: &str, s: &SuiteScenario, spec_hash: &str) -> ScenarioRow {
    let sc = &s.scenario;
    ScenarioRow {
        suite: suite.to_string(),
        scenario: sc.id.clone(),
        scene: sc.scene.name().to_string(),
        seed: sc.seed,
        width: sc.width as u64,
        height: sc.height as u64,
        fps: sc.fps,
        frames: sc.frames as u64,
        hfov_deg: sc.hfov_deg,
        altitude_m: sc.altitude_m,
        altitude_error_m: sc.altitude_error_m,
        tilt_deg: sc.tilt_deg,
        speed_mps: sc.speed_mps,
        distance_m: sc.distance_m,
        sweep: s.sweep_text(),
        spec_hash: spec_hash.to_string(),
    }
}

/// Runs every method of `suite` on one scenario. Never fails: errors become rows.
pub fn run_scenario(
    suite: &Suite,
    index: usize,
    s: &SuiteScenario,
    key: &str,
    factory: &dyn MethodFactory,
    threads: usize,
) -> ScenarioResult {
    let scenario = &s.scenario;
    let ctx = Context {
        suite: &suite.name,
        scenario,
        scoring: &suite.scoring,
    };
    let mut result = ScenarioResult {
        suite: suite.name.clone(),
        index,
        key: key.to_string(),
        scenario: scenario_row(&suite.name, s, key),
        frames: Vec::new(),
        summary: Vec::new(),
        timings: Vec::new(),
        failures: 0,
        render_s: 0.0,
        methods_s: 0.0,
        scoring_s: 0.0,
    };
    let scenario_failed = |result: &mut ScenarioResult, message: String| {
        for entry in &suite.methods {
            result
                .summary
                .push(error_row(&ctx, &entry.label, message.clone()));
            result.failures += 1;
        }
    };

    let started = Instant::now();
    let built = catch_unwind(AssertUnwindSafe(|| factory.sequence(scenario)));
    let mut sequence = match built {
        Ok(Ok(seq)) => seq,
        Ok(Err(e)) => {
            scenario_failed(&mut result, format!("scenario `{}`: {e}", scenario.id));
            return result;
        }
        Err(p) => {
            scenario_failed(
                &mut result,
                format!("scenario `{}`: {}", scenario.id, panic_message(p.as_ref())),
            );
            return result;
        }
    };
    result.render_s += started.elapsed().as_secs_f64();
    let info = sequence.info().clone();

    // Build every method; a build error is that method's error row.
    let built: Vec<Result<BuiltMethod, String>> = suite
        .methods
        .iter()
        .map(|entry| {
            catch_unwind(AssertUnwindSafe(|| build_method(entry, scenario, factory)))
                .map_err(|p| panic_message(p.as_ref()))
                .and_then(|r| r.map_err(|e| e.to_string()))
        })
        .collect();
    let mut runs: Vec<MethodRun<'_>> = suite
        .methods
        .iter()
        .zip(&built)
        .map(|(entry, b)| {
            let mut run = MethodRun {
                label: entry.label.clone(),
                runner: Runner::Failed,
                error: None,
                frames: Vec::new(),
                estimates: Vec::new(),
                flow_pairs: Vec::new(),
                pair_ms: Vec::new(),
            };
            let runner = match b {
                Err(e) => Err(e.clone()),
                Ok(BuiltMethod::Pipeline(p)) => catch_unwind(AssertUnwindSafe(|| p.start(&info)))
                    .map_err(|p| panic_message(p.as_ref()))
                    .and_then(|r| r.map_err(|e| e.to_string()))
                    .map(|run| Runner::Pipeline {
                        columns: p.columns(),
                        run,
                    }),
                Ok(BuiltMethod::Flow(FlowMethod::Dense(m))) => Ok(Runner::Dense(m.stream())),
                Ok(BuiltMethod::Flow(FlowMethod::Sparse(m))) => Ok(Runner::Sparse(m.as_ref())),
            };
            match runner {
                Ok(r) => run.runner = r,
                Err(e) => run.error = Some(e),
            }
            run
        })
        .collect();

    let mut prev_image: Option<Arc<GrayImage>> = None;
    let mut prev_flow: Option<FlowField> = None;
    let mut prev_t_s = 0.0;
    let mut start_position = None;
    loop {
        let t0 = Instant::now();
        let next = catch_unwind(AssertUnwindSafe(|| sequence.next_frame()));
        result.render_s += t0.elapsed().as_secs_f64();
        let frame = match next {
            Ok(None) => break,
            Ok(Some(Ok(frame))) => frame,
            Ok(Some(Err(e))) => {
                for run in runs.iter_mut().filter(|r| r.error.is_none()) {
                    run.fail(format!("scenario `{}`: {e}", scenario.id));
                }
                break;
            }
            Err(p) => {
                for run in runs.iter_mut().filter(|r| r.error.is_none()) {
                    run.fail(format!(
                        "scenario `{}`: {}",
                        scenario.id,
                        panic_message(p.as_ref())
                    ));
                }
                break;
            }
        };
        let start = *start_position.get_or_insert(frame.truth.position_ned_m);
        let input = StepInput {
            frame: &frame,
            prev_image: prev_image.as_deref(),
            prev_flow_truth: prev_flow.as_ref(),
            prev_t_s,
            start_position: start,
        };
        let t1 = Instant::now();
        if threads > 1 {
            runs.par_iter_mut().for_each(|r| r.step(&input, &ctx));
        } else {
            runs.iter_mut().for_each(|r| r.step(&input, &ctx));
        }
        result.methods_s += t1.elapsed().as_secs_f64();
        prev_t_s = frame.truth.t_s;
        prev_flow = frame.pair.map(|p| p.flow);
        prev_image = Some(Arc::new(frame.image));
    }

    let t2 = Instant::now();
    for run in &runs {
        result.frames.extend(run.frames.iter().cloned());
        if let Some(e) = &run.error {
            result.summary.push(error_row(&ctx, &run.label, e.clone()));
            result.failures += 1;
        } else {
            for m in score_method(run, suite, &ctx, &info.intrinsics) {
                result.summary.push(summary_row(&ctx, &run.label, m));
            }
        }
        let (median_ms, total_ms) = metrics::runtime::median_and_total_ms(&run.pair_ms);
        result.timings.push(TimingRow {
            suite: suite.name.clone(),
            scenario: scenario.id.clone(),
            method: run.label.clone(),
            frames: run.pair_ms.len() as u64,
            median_ms,
            total_ms,
            threads: threads as u64,
        });
    }
    result.scoring_s = t2.elapsed().as_secs_f64();
    drop(runs);
    drop(built);
    result
}
