//! The regression gate: the summary metrics of a run against a committed baseline.
//!
//! The baseline is a CSV with the header `suite,scenario,method,metric,value,tolerance,better`
//! (`better` = `lower` or `higher`; `tolerance` is absolute, in the metric's unit). For each
//! baseline row the current value is looked up in the run's `summary` by
//! (suite, scenario, method, metric) and classed:
//! - `regressed`: worse than the baseline by more than the tolerance;
//! - `improved`: better by more than the tolerance;
//! - `within`: inside the tolerance;
//! - `missing`: no row, or a row without a value (status `missing`/`error`).
//!
//! Signed errors (metric names containing `_error_mean`, `bias` or `mean_signed`, whose best
//! value is zero) are compared by magnitude: with `better = lower`, |current| against
//! |baseline|.
//!
//! # Default tolerances of `--update`
//! The runs are deterministic, so the tolerance only has to absorb floating-point differences
//! across machines and deliberate small changes: max(5% of |value|, a floor by unit) —
//! `_mps` 0.05 m/s, `_px` 0.05 px, `_deg` 0.1 deg, `_pct` 0.5 percentage points, `_s` 0.05 s,
//! `_m` 0.05 m, `per_min` 0.5, shares and rates (`share`, `rate`, `within`) 0.02, relative
//! errors (`rel_`) 0.01, counts (aggregation `count`) 0, anything else 1e-6. Runtime metrics (`_ms`) are left out: they measure the machine, not the method.
//! `better` is `higher` for names containing `within`, `share`, `rate`, `detected`,
//! `density` or `success`, else `lower`.

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use harness::results::SummaryRow;

use crate::error::ReportError;
use crate::results_io::{is_suite_dir, read_results, write_atomic};

/// The baseline header.
pub const BASELINE_HEADER: &str = "suite,scenario,method,metric,value,tolerance,better";

/// Which direction is better.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Better {
    Lower,
    Higher,
}

impl Better {
    /// `lower` or `higher`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Better::Lower => "lower",
            Better::Higher => "higher",
        }
    }
}

/// One baseline row.
#[derive(Clone, Debug, PartialEq)]
pub struct BaselineRow {
    pub suite: String,
    pub scenario: String,
    pub method: String,
    pub metric: String,
    pub value: f64,
    pub tolerance: f64,
    pub better: Better,
}

/// The verdict on one baseline row.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Verdict {
    Regressed,
    Missing,
    Improved,
    Within,
}

impl Verdict {
    /// The word printed in the table.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Regressed => "regressed",
            Verdict::Missing => "missing",
            Verdict::Improved => "improved",
            Verdict::Within => "within",
        }
    }
}

/// One compared row.
#[derive(Clone, Debug, PartialEq)]
pub struct Comparison {
    pub baseline: BaselineRow,
    pub current: Option<f64>,
    pub verdict: Verdict,
}

/// The gate's result.
#[derive(Clone, Debug, PartialEq)]
pub struct GateReport {
    pub rows: Vec<Comparison>,
}

impl GateReport {
    /// Rows with this verdict.
    #[must_use]
    pub fn count(&self, v: Verdict) -> usize {
        self.rows.iter().filter(|r| r.verdict == v).count()
    }

    /// Whether the gate passes: no regression and nothing missing.
    #[must_use]
    pub fn passed(&self) -> bool {
        self.count(Verdict::Regressed) == 0 && self.count(Verdict::Missing) == 0
    }

    /// The Markdown report: counts, then every row that is not `within`, then the rest.
    #[must_use]
    pub fn to_markdown(&self) -> String {
        let mut out = format!(
            "## Regression gate: {}\n\n{} regressed, {} missing, {} improved, {} within tolerance ({} rows)\n\n",
            if self.passed() { "pass" } else { "FAIL" },
            self.count(Verdict::Regressed),
            self.count(Verdict::Missing),
            self.count(Verdict::Improved),
            self.count(Verdict::Within),
            self.rows.len()
        );
        out += "| status | suite | scenario | method | metric | baseline | current | delta | tolerance | better |\n";
        out += "|---|---|---|---|---|---|---|---|---|---|\n";
        let mut order: Vec<&Comparison> = self.rows.iter().collect();
        order.sort_by_key(|r| r.verdict); // stable: baseline order within a verdict
        for r in order {
            let b = &r.baseline;
            let (cur, delta) = match r.current {
                Some(c) => (format!("{c:.6}"), format!("{:+.6}", c - b.value)),
                None => ("-".into(), "-".into()),
            };
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {:.6} | {cur} | {delta} | {} | {} |",
                r.verdict.name(),
                b.suite,
                b.scenario,
                b.method,
                b.metric,
                b.value,
                b.tolerance,
                b.better.name()
            );
        }
        out
    }
}

/// Whether a metric is a signed error compared by magnitude.
#[must_use]
pub fn is_signed_error(metric: &str) -> bool {
    metric.contains("_error_mean") || metric.contains("bias") || metric.contains("mean_signed")
}

/// Classes one value against its baseline row.
#[must_use]
pub fn judge(b: &BaselineRow, current: f64) -> Verdict {
    let (base, cur) = if is_signed_error(&b.metric) {
        (b.value.abs(), current.abs())
    } else {
        (b.value, current)
    };
    let gain = match b.better {
        Better::Lower => base - cur,
        Better::Higher => cur - base,
    };
    if gain < -b.tolerance {
        Verdict::Regressed
    } else if gain > b.tolerance {
        Verdict::Improved
    } else {
        Verdict::Within
    }
}

/// Parses a baseline file. Every malformed line is an error naming the file, line and field.
pub fn read_baseline(path: &Path) -> Result<Vec<BaselineRow>, ReportError> {
    let bytes = fs::read(path).map_err(|e| ReportError::io(path, e))?;
    let text = String::from_utf8(bytes).map_err(|e| ReportError::corrupt(path, e))?;
    let mut lines = text.lines().enumerate();
    match lines.next() {
        Some((_, h)) if h.trim_end() == BASELINE_HEADER => {}
        Some((_, h)) => {
            return Err(ReportError::corrupt(
                path,
                format!("header is `{h}`, expected `{BASELINE_HEADER}`"),
            ));
        }
        None => return Err(ReportError::corrupt(path, "empty file, expected a header")),
    }
    let mut rows = Vec::new();
    for (i, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let line_no = i + 1;
        let bad = |field: &str, message: String| ReportError::BadField {
            path: path.to_path_buf(),
            field: format!("line {line_no}, {field}"),
            message,
        };
        let f = split_csv_line(line.trim_end_matches('\r'))
            .ok_or_else(|| bad("row", "unterminated quote".into()))?;
        if f.len() != 7 {
            return Err(bad("row", format!("{} fields, expected 7", f.len())));
        }
        let num = |idx: usize, name: &str| -> Result<f64, ReportError> {
            f[idx]
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad(name, format!("`{}` is not a finite number", f[idx])))
        };
        let value = num(4, "value")?;
        let tolerance = num(5, "tolerance")?;
        if tolerance < 0.0 {
            return Err(bad("tolerance", format!("{tolerance} is negative")));
        }
        let better = match f[6].trim() {
            "lower" => Better::Lower,
            "higher" => Better::Higher,
            other => return Err(bad("better", format!("`{other}`, expected `lower` or `higher`"))),
        };
        rows.push(BaselineRow {
            suite: f[0].clone(),
            scenario: f[1].clone(),
            method: f[2].clone(),
            metric: f[3].clone(),
            value,
            tolerance,
            better,
        });
    }
    Ok(rows)
}

/// The suite directories under `dir`: `dir` itself when it holds a summary, else its
/// subdirectories that do, sorted by name.
pub fn suite_dirs(dir: &Path) -> Result<Vec<PathBuf>, ReportError> {
    if is_suite_dir(dir) {
        return Ok(vec![dir.to_path_buf()]);
    }
    let entries = fs::read_dir(dir).map_err(|e| ReportError::io(dir, e))?;
    let mut out: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir() && is_suite_dir(p))
        .collect();
    out.sort();
    if out.is_empty() {
        return Err(ReportError::NoResults {
            path: dir.to_path_buf(),
            message: "no summary.csv here or in any subdirectory".into(),
        });
    }
    Ok(out)
}

/// Every summary row of the run in `dir` (a suite dir or a run dir of several suites).
pub fn current_summary(dir: &Path) -> Result<Vec<SummaryRow>, ReportError> {
    let mut rows = Vec::new();
    for d in suite_dirs(dir)? {
        rows.extend(read_results(&d)?.summary);
    }
    Ok(rows)
}

/// Compares the run in `current` with the baseline rows.
#[must_use]
pub fn compare(baseline: &[BaselineRow], current: &[SummaryRow]) -> GateReport {
    use std::collections::HashMap;
    let index: HashMap<(&str, &str, &str, &str), Option<f64>> = current
        .iter()
        .map(|r| {
            let v = if r.status == "ok" { r.value } else { None };
            (
                (
                    r.suite.as_str(),
                    r.scenario.as_str(),
                    r.method.as_str(),
                    r.metric.as_str(),
                ),
                v,
            )
        })
        .collect();
    let rows = baseline
        .iter()
        .map(|b| {
            let cur = index
                .get(&(
                    b.suite.as_str(),
                    b.scenario.as_str(),
                    b.method.as_str(),
                    b.metric.as_str(),
                ))
                .copied()
                .flatten();
            Comparison {
                baseline: b.clone(),
                current: cur,
                verdict: cur.map_or(Verdict::Missing, |c| judge(b, c)),
            }
        })
        .collect();
    GateReport { rows }
}

/// Runs the gate: reads the baseline and the run, compares.
pub fn run_gate(baseline: &Path, current: &Path) -> Result<GateReport, ReportError> {
    let base = read_baseline(baseline)?;
    let cur = current_summary(current)?;
    Ok(compare(&base, &cur))
}

/// The default `better` of a metric (module docs).
#[must_use]
pub fn default_better(metric: &str) -> Better {
    const HIGHER: [&str; 6] = ["within", "share", "rate", "detected", "density", "success"];
    if HIGHER.iter().any(|k| metric.contains(k)) {
        Better::Higher
    } else {
        Better::Lower
    }
}

/// The default tolerance of a metric at a value (module docs).
#[must_use]
pub fn default_tolerance(metric: &str, aggregation: &str, value: f64) -> f64 {
    if aggregation == "count" {
        return 0.0;
    }
    let floor: f64 = if metric.ends_with("_mps") || metric.ends_with("_px") {
        0.05
    } else if metric.ends_with("_deg") {
        0.1
    } else if metric.ends_with("_pct") {
        0.5
    } else if metric.ends_with("_s") || metric.ends_with("_m") {
        0.05
    } else if metric.ends_with("per_min") {
        0.5
    } else if ["share", "rate", "within"].iter().any(|k| metric.contains(k)) {
        0.02
    } else if metric.contains("rel_") {
        0.01
    } else {
        1e-6
    };
    floor.max(0.05 * value.abs())
}

/// A baseline from the current summary: every `ok` row with a value except runtime metrics.
#[must_use]
pub fn baseline_from(current: &[SummaryRow]) -> Vec<BaselineRow> {
    current
        .iter()
        .filter(|r| r.status == "ok" && !r.metric.ends_with("_ms"))
        .filter_map(|r| {
            let v = r.value?;
            Some(BaselineRow {
                suite: r.suite.clone(),
                scenario: r.scenario.clone(),
                method: r.method.clone(),
                metric: r.metric.clone(),
                value: v,
                tolerance: default_tolerance(&r.metric, &r.aggregation, v),
                better: default_better(&r.metric),
            })
        })
        .collect()
}

/// A CSV field, quoted when it holds a comma, a quote or a line break (RFC 4180).
fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Splits one CSV line into fields (RFC 4180 quoting); `None` on an unterminated quote.
fn split_csv_line(line: &str) -> Option<Vec<String>> {
    let mut fields = Vec::new();
    let mut cur = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    while let Some(c) = chars.next() {
        match (quoted, c) {
            (true, '"') if chars.peek() == Some(&'"') => {
                cur.push('"');
                chars.next();
            }
            (true, '"') => quoted = false,
            (true, c) => cur.push(c),
            (false, '"') if cur.is_empty() => quoted = true,
            (false, ',') => fields.push(std::mem::take(&mut cur)),
            (false, c) => cur.push(c),
        }
    }
    if quoted {
        return None;
    }
    fields.push(cur);
    Some(fields)
}

/// Writes a baseline file (shortest round-trip numbers, rows in the run's order, fields with
/// commas quoted: scenario ids join sweep values with `,`).
pub fn write_baseline(path: &Path, rows: &[BaselineRow]) -> Result<(), ReportError> {
    let mut out = String::from(BASELINE_HEADER);
    out.push('\n');
    for r in rows {
        let _ = writeln!(
            out,
            "{},{},{},{},{},{},{}",
            csv_field(&r.suite),
            csv_field(&r.scenario),
            csv_field(&r.method),
            csv_field(&r.metric),
            r.value,
            r.tolerance,
            r.better.name()
        );
    }
    if let Some(parent) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        fs::create_dir_all(parent).map_err(|e| ReportError::io(parent, e))?;
    }
    write_atomic(path, out.as_bytes())
}
