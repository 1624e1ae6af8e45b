//! Indexed access to one suite's results: metric values by (scenario, method, metric), the
//! scenario parameters, and the rules that classify method labels.
//!
//! # Metric names read here
//! These are the names the runner's metrics (harness `metrics`, DESIGN section 6) write in
//! `summary`; a table is drawn only when its metrics are present.
//! - speed: `v_north_error_mean_mps`, `v_north_error_std_mps`, `v_east_error_mean_mps`,
//!   `v_east_error_std_mps` (estimate - truth, m/s);
//! - TTC: every metric whose name starts with `ttc_` or `alarm_`;
//! - detection: `obstacles_total` (threats met), `obstacles_detected` (detected before the
//!   avoidance distance), per scenario = one run;
//! - flow: `epe_mean_px`, `fl_all_pct`, `aae_deg`; runtime from `timings.csv` `median_ms`
//!   (or the summary metric `runtime_median_ms` when there is no timing row).
//!
//! # Method labels
//! The speed tables classify the suite's method labels (case-insensitive): a label containing
//! `geometric` is speed-geometric; one containing `truth` is the analytic column (a perfect,
//! truth flow field through the same estimator); any other label containing `median` or
//! `mean` is the paper's estimator on a real flow method (Farneback preferred when several
//! labels qualify: a label containing `farneback` wins, else the first in order).

use std::collections::BTreeMap;

use harness::results::{RunResults, ScenarioRow};

use crate::published::Rule;

pub const V_NORTH_MEAN: &str = "v_north_error_mean_mps";
pub const V_NORTH_STD: &str = "v_north_error_std_mps";
pub const V_EAST_MEAN: &str = "v_east_error_mean_mps";
pub const V_EAST_STD: &str = "v_east_error_std_mps";
pub const OBSTACLES_TOTAL: &str = "obstacles_total";
pub const OBSTACLES_DETECTED: &str = "obstacles_detected";
pub const EPE_MEAN: &str = "epe_mean_px";
pub const FL_ALL: &str = "fl_all_pct";
pub const AAE: &str = "aae_deg";
pub const RUNTIME_MEDIAN: &str = "runtime_median_ms";

/// The role of a method label in the speed tables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpeedRole {
    /// Truth flow through the paper's estimator with this rule.
    Analytic(Rule),
    /// A real flow method through the paper's estimator with this rule.
    Estimator(Rule),
    /// speed-geometric.
    Geometric,
}

/// Classifies a method label (see the module docs).
#[must_use]
pub fn speed_role(label: &str) -> Option<SpeedRole> {
    let l = label.to_ascii_lowercase();
    if l.contains("geometric") {
        return Some(SpeedRole::Geometric);
    }
    let rule = if l.contains("median") {
        Rule::Median
    } else if l.contains("mean") {
        Rule::Mean
    } else {
        return None;
    };
    Some(if l.contains("truth") {
        SpeedRole::Analytic(rule)
    } else {
        SpeedRole::Estimator(rule)
    })
}

/// One suite's results, indexed.
pub struct Lookup<'a> {
    pub results: &'a RunResults,
    values: BTreeMap<(&'a str, &'a str, &'a str), Option<f64>>,
    scenarios: BTreeMap<&'a str, &'a ScenarioRow>,
    /// Method labels in first-seen order.
    pub methods: Vec<&'a str>,
    /// Scenario ids in first-seen order (summary, then scenarios).
    pub scenario_ids: Vec<&'a str>,
}

impl<'a> Lookup<'a> {
    /// Indexes `results`.
    #[must_use]
    pub fn new(results: &'a RunResults) -> Self {
        let mut values = BTreeMap::new();
        let mut methods: Vec<&str> = Vec::new();
        let mut scenario_ids: Vec<&str> = Vec::new();
        for r in &results.summary {
            let v = if r.status == "ok" { r.value } else { None };
            values.insert((r.scenario.as_str(), r.method.as_str(), r.metric.as_str()), v);
            if !methods.contains(&r.method.as_str()) {
                methods.push(&r.method);
            }
            if !scenario_ids.contains(&r.scenario.as_str()) {
                scenario_ids.push(&r.scenario);
            }
        }
        let scenarios: BTreeMap<&str, &ScenarioRow> = results
            .scenarios
            .iter()
            .map(|s| (s.scenario.as_str(), s))
            .collect();
        for s in &results.scenarios {
            if !scenario_ids.contains(&s.scenario.as_str()) {
                scenario_ids.push(&s.scenario);
            }
        }
        Self {
            results,
            values,
            scenarios,
            methods,
            scenario_ids,
        }
    }

    /// The value of a metric, `None` when absent or not `ok`.
    #[must_use]
    pub fn value(&self, scenario: &str, method: &str, metric: &str) -> Option<f64> {
        self.values.get(&(scenario, method, metric)).copied().flatten()
    }

    /// Whether any row carries this metric.
    #[must_use]
    pub fn has_metric(&self, metric: &str) -> bool {
        self.results.summary.iter().any(|r| r.metric == metric)
    }

    /// The scenario's parameters, if `scenarios.csv` has them.
    #[must_use]
    pub fn scenario(&self, id: &str) -> Option<&'a ScenarioRow> {
        self.scenarios.get(id).copied()
    }

    /// The scene of a scenario (from `scenarios`, else from `summary`).
    #[must_use]
    pub fn scene(&self, id: &str) -> &'a str {
        if let Some(s) = self.scenario(id) {
            return &s.scene;
        }
        self.results
            .summary
            .iter()
            .find(|r| r.scenario == id)
            .map_or("", |r| r.scene.as_str())
    }

    /// Metric names of a method in first-seen order, filtered.
    #[must_use]
    pub fn metrics_where(&self, keep: impl Fn(&str) -> bool) -> Vec<&'a str> {
        let mut out: Vec<&str> = Vec::new();
        for r in &self.results.summary {
            if keep(&r.metric) && !out.contains(&r.metric.as_str()) {
                out.push(&r.metric);
            }
        }
        out
    }

    /// The method label that plays `role`, by the rule of the module docs.
    #[must_use]
    pub fn method_for(&self, role: SpeedRole) -> Option<&'a str> {
        let matching: Vec<&str> = self
            .methods
            .iter()
            .copied()
            .filter(|m| speed_role(m) == Some(role))
            .collect();
        matching
            .iter()
            .copied()
            .find(|m| m.to_ascii_lowercase().contains("farneback"))
            .or_else(|| matching.first().copied())
    }

    /// The mean of a metric over the given scenarios (those where it is present); `None` if
    /// none has it. Several seeds of one configuration are averaged this way.
    #[must_use]
    pub fn mean_over(&self, scenarios: &[&str], method: &str, metric: &str) -> Option<f64> {
        let vals: Vec<f64> = scenarios
            .iter()
            .filter_map(|s| self.value(s, method, metric))
            .collect();
        if vals.is_empty() {
            None
        } else {
            Some(vals.iter().sum::<f64>() / vals.len() as f64)
        }
    }

    /// Median runtime (ms per frame pair) of a method over the given scenarios: the median of
    /// the timing rows' `median_ms`, else of the summary metric `runtime_median_ms`.
    #[must_use]
    pub fn runtime_ms(&self, scenarios: &[&str], method: &str) -> Option<f64> {
        let mut v: Vec<f64> = self
            .results
            .timings
            .iter()
            .filter(|t| t.method == method && scenarios.contains(&t.scenario.as_str()))
            .map(|t| t.median_ms)
            .collect();
        if v.is_empty() {
            v = scenarios
                .iter()
                .filter_map(|s| self.value(s, method, RUNTIME_MEDIAN))
                .collect();
        }
        median(&mut v)
    }
}

/// The median of the finite values (mean of the middle two for an even count).
#[must_use]
pub fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// The focal length in pixels of a scenario, f = (w/2) / tan(hfov/2).
#[must_use]
pub fn focal_px(s: &ScenarioRow) -> f64 {
    (s.width as f64 / 2.0) / (s.hfov_deg.to_radians() / 2.0).tan()
}
