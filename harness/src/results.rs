//! The rows the runner writes and the reports read: the contract between `harness` and
//! `reports`. Column order in the CSV and Parquet files is the field order here.
//!
//! - `frames.{csv,parquet}`: [`FrameRow`], per-frame estimates beside the truth, long format
//!   (one row per frame x quantity).
//! - `summary.{csv,parquet}`: [`SummaryRow`], metrics per scenario x method, long format.
//! - `scenarios.csv`: [`ScenarioRow`], the scenario parameters the tables group by.
//! - `timings.csv`: [`TimingRow`], runtime figures (not deterministic).
//!
//! Rows are sorted by (suite, scenario, method, frame/metric) so files are byte-identical
//! whatever the thread count.

use serde::{Deserialize, Serialize};

/// One quantity of one frame for one method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct FrameRow {
    pub suite: String,
    pub scenario: String,
    /// The method label from the suite (a pipeline or flow method variant).
    pub method: String,
    pub frame: u64,
    pub t_s: f64,
    /// `v_north_mps`, `ttc_s`, `epe_px`, ...
    pub quantity: String,
    /// The method's estimate; empty when missing.
    pub estimate: Option<f64>,
    /// The truth; empty when not defined.
    pub truth: Option<f64>,
    /// Why the estimate is missing, or a label output (e.g. `side=left`).
    pub note: String,
}

/// One metric of one scenario x method.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SummaryRow {
    pub suite: String,
    pub scenario: String,
    pub scene: String,
    pub method: String,
    /// Metric name, e.g. `v_north_error_mean_mps`, `epe_mean_px`, `ttc_rel_error_median`.
    pub metric: String,
    /// Version of the metric's definition.
    pub version: u32,
    /// How per-frame values were aggregated (`mean`, `median`, `std`, `share`, `count`, ...).
    pub aggregation: String,
    /// Empty when the metric could not be computed (see `status`).
    pub value: Option<f64>,
    /// Frames (or items) the value aggregates.
    pub count: u64,
    /// `ok`, `missing` or `error`.
    pub status: String,
    /// The error or the reason for a missing value.
    pub message: String,
}

/// The parameters of one scenario, for grouping in tables and plots.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ScenarioRow {
    pub suite: String,
    pub scenario: String,
    pub scene: String,
    pub seed: u64,
    pub width: u64,
    pub height: u64,
    pub fps: f64,
    pub frames: u64,
    pub hfov_deg: f64,
    pub altitude_m: f64,
    pub altitude_error_m: f64,
    pub tilt_deg: f64,
    pub speed_mps: f64,
    pub distance_m: f64,
    /// The sweep values that made this scenario, `key=value;key=value`.
    pub sweep: String,
    /// Hash of the full scenario spec (resume key part).
    pub spec_hash: String,
}

/// Runtime of one method on one scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TimingRow {
    pub suite: String,
    pub scenario: String,
    pub method: String,
    pub frames: u64,
    /// Median milliseconds per frame pair of the method alone.
    pub median_ms: f64,
    pub total_ms: f64,
    pub threads: u64,
}

/// Everything one suite run produced, in the deterministic order described above.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RunResults {
    pub suite: String,
    pub frames: Vec<FrameRow>,
    pub summary: Vec<SummaryRow>,
    pub scenarios: Vec<ScenarioRow>,
    pub timings: Vec<TimingRow>,
}
