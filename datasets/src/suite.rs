//! Suites: a base scenario, sweep lists expanded as a cartesian product, the methods to run on
//! every scenario, the metrics to score, quick/full overrides and what the reports draw.
//!
//! # File format (TOML)
//! ```toml
//! name = "speed-tilt"                  # required, [a-z0-9-]
//! description = "Table III of the speed paper"
//! metrics = ["speed", "runtime"]       # flow | speed | ttc | detection | runtime
//! repeats = 1                          # runs of every sweep point (seeded apart)
//! seed_keys = []                       # sweep keys that enter the seed (default: all)
//! include = []                         # other suites run as part of this one (e.g. `paper`)
//! include_mode = "quick"               # the mode of the included suites (unless --quick/--full)
//!
//! [base]                               # a scenario table laid over the scene defaults
//! scene = "forest"
//! frames = 30
//!
//! [sweep]                              # any scenario field, dotted keys for sub-tables
//! tilt_deg = [-30, -20, -10, 0, 10, 20, 30]
//! "vibration.pitch_amplitude_deg" = { from = 0, to = 10, step = 5 }
//!
//! [[methods]]                          # several variants of one method, each with a label
//! label = "median"
//! kind = "pipeline"                    # pipeline | flow | external
//! name = "speed-median"
//! params = { flow = "farneback", altitude_m = "$altitude_m" }
//!
//! [[methods]]
//! label = "my-flow"
//! kind = "external"                    # a command writing a Middlebury .flo
//! command = "python my_flow.py {prev} {next} {out}"
//!
//! [scoring]                            # windows and thresholds of the metrics
//! ttc_min_s = 0.5
//!
//! [quick]                              # laid over every scenario with --quick
//! frames = 8
//! [full]                               # laid over every scenario with --full
//! frames = 300
//!
//! [report]                             # names agreed with the reports crate
//! tables = ["speed-table-iii"]
//! plots = ["speed-error-vs-tilt"]
//! ```
//!
//! # Expansion
//! Each scenario's table is `base`, then the sweep point's values, then the mode override, laid
//! over the defaults of its scene with [`Scenario::from_table`]. Its id joins the sweep values
//! as `key=value` with `,` (the last segment of a dotted key), plus `run=K` when `repeats > 1`;
//! a suite without sweep has the one scenario `base`. The seed is FNV-1a (64 bit) of
//! `suite-name/seed-id`, where the seed id is built like the id from the `seed_keys` only, so a
//! tilt sweep can fly every tilt over the same forest. FNV-1a is fixed by its definition, so
//! seeds are stable across platforms and Rust versions (std's `RandomState` is not).
//!
//! A parameter string of the form `"$field"` stands for that scenario field's value (e.g.
//! `"$tilt_deg"`, `"$vibration.pitch_amplitude_deg"`): the harness substitutes it per scenario,
//! so an estimator can be told the reference altitude or the known tilt of each sweep point.
//!
//! # Report names
//! The `[report]` table names what the reports crate draws for the suite: `tables` (e.g.
//! `speed-table-ii`, `speed-table-iii`, `speed-table-iv`, `ttc-summary`, `detection-per-run`,
//! `detection-per-obstacle`, `flow-methods`) and `plots` (e.g. `speed-error-per-frame`,
//! `speed-error-vs-tilt`, `speed-error-vs-altitude`, `ttc-vs-time`, `flow-epe-vs-scene`,
//! `detection-lead-distance`). The names are free text here; the reports crate reports the
//! names it does not know.
//!
//! Errors name the field (`sweep.tilt_deg`, `methods[2].label`) and suggest a near-miss name.

use std::collections::BTreeSet;
use std::path::Path;

use crate::error::DatasetError;
use crate::names::suggest_name;
use crate::scenario::Scenario;

/// The built-in suites, embedded so that a shard needs only the binary and (optionally) a
/// suite file. In listing order.
pub const BUILTIN_SUITES: [(&str, &str); 8] = [
    ("speed-scenes", include_str!("../suites/speed-scenes.toml")),
    ("speed-tilt", include_str!("../suites/speed-tilt.toml")),
    ("speed-altitude", include_str!("../suites/speed-altitude.toml")),
    ("ttc-wall", include_str!("../suites/ttc-wall.toml")),
    ("frontal-course", include_str!("../suites/frontal-course.toml")),
    ("flow-methods", include_str!("../suites/flow-methods.toml")),
    ("nightly", include_str!("../suites/nightly.toml")),
    ("paper", include_str!("../suites/paper.toml")),
];

/// The metric families a suite may ask for (DESIGN section 6).
pub const METRIC_FAMILIES: [&str; 5] = ["flow", "speed", "ttc", "detection", "runtime"];

/// Which lengths and sizes to run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
pub enum RunMode {
    /// The suite's own `base` (sized so that `paper` takes about 5 minutes on 2 cores).
    #[default]
    Default,
    /// The `[quick]` overrides.
    Quick,
    /// The `[full]` overrides: the papers' lengths and sizes.
    Full,
}

impl RunMode {
    /// `default`, `quick` or `full`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Default => "default",
            Self::Quick => "quick",
            Self::Full => "full",
        }
    }
}

/// What kind of method a suite entry names.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum MethodRef {
    /// A pipeline from the pipeline registry, scored by its outputs.
    Pipeline(String),
    /// A flow method from the flow registry, scored per frame pair against the truth flow.
    Flow(String),
    /// A command template with `{prev}`, `{next}` and `{out}` that writes a Middlebury `.flo`.
    External(String),
}

impl MethodRef {
    /// `pipeline`, `flow` or `external`.
    #[must_use]
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Pipeline(_) => "pipeline",
            Self::Flow(_) => "flow",
            Self::External(_) => "external",
        }
    }
}

/// One method variant of a suite.
#[derive(Clone, Debug, PartialEq)]
pub struct MethodEntry {
    /// Unique label within the suite (the `method` column of the results).
    pub label: String,
    pub method: MethodRef,
    /// Parameters, as written in the file (the harness reads them with its `ParamReader`).
    pub params: toml::Table,
}

/// What the reports draw for a suite.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct ReportSpec {
    pub tables: Vec<String>,
    pub plots: Vec<String>,
}

/// Windows and thresholds of the metrics, with defaults from the papers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Scoring {
    /// TTC frames are scored when the true TTC lies in `ttc_min_s..=ttc_max_s`.
    pub ttc_min_s: f64,
    pub ttc_max_s: f64,
    /// An alarm fires when the (filtered) TTC falls below this (the TTC paper's threshold idea).
    pub alarm_ttc_s: f64,
    /// An obstacle is a threat within this range, metres.
    pub detection_range_m: f64,
    /// A detection counts only if it comes before the obstacle is this close, metres.
    pub avoidance_distance_m: f64,
    /// A reported obstacle falls on a true one when their bearings differ by at most this.
    pub bearing_tolerance_deg: f64,
}

impl Default for Scoring {
    fn default() -> Self {
        Self {
            // 0.5..10 s: closer than 0.5 s the wall fills the view; farther than 10 s the
            // expansion is below a pixel per frame at the TTC paper's 15 Hz.
            ttc_min_s: 0.5,
            ttc_max_s: 10.0,
            // 1 s at 0.5 m/s = 0.5 m from the wall.
            alarm_ttc_s: 1.0,
            // The frontal paper detects from about 1.6 m in simulation; 3 m covers its course.
            detection_range_m: 3.0,
            // The frontal paper's avoidance: 0.4 s sideways at 2 m/s needs about 0.5 m.
            avoidance_distance_m: 0.5,
            bearing_tolerance_deg: 10.0,
        }
    }
}

/// One axis of a sweep: a (possibly dotted) scenario field and its values.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepAxis {
    pub key: String,
    pub values: Vec<toml::Value>,
}

/// A parsed, validated suite.
#[derive(Clone, Debug, PartialEq)]
pub struct Suite {
    pub name: String,
    pub description: String,
    /// Suites run as part of this one, each into its own output directory.
    pub include: Vec<String>,
    /// The mode the included suites run in when the command line names none.
    pub include_mode: Option<RunMode>,
    pub base: toml::Table,
    pub sweep: Vec<SweepAxis>,
    pub repeats: usize,
    /// Sweep keys that enter the seed; `None` = all.
    pub seed_keys: Option<Vec<String>>,
    pub methods: Vec<MethodEntry>,
    pub metrics: Vec<String>,
    pub scoring: Scoring,
    pub quick: toml::Table,
    pub full: toml::Table,
    pub report: ReportSpec,
    /// Where the suite came from (`builtin:NAME` or the file path), for messages.
    pub origin: String,
}

/// One scenario of an expanded suite.
#[derive(Clone, Debug, PartialEq)]
pub struct SuiteScenario {
    pub scenario: Scenario,
    /// The sweep values that made it, `key=value` in sweep order.
    pub sweep: Vec<(String, String)>,
}

impl SuiteScenario {
    /// The sweep values as `key=value;key=value`.
    #[must_use]
    pub fn sweep_text(&self) -> String {
        self.sweep
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(";")
    }
}

const TOP_KEYS: [&str; 14] = [
    "name",
    "description",
    "include",
    "include_mode",
    "base",
    "sweep",
    "repeats",
    "seed_keys",
    "methods",
    "metrics",
    "scoring",
    "quick",
    "full",
    "report",
];
const METHOD_KEYS: [&str; 5] = ["label", "kind", "name", "params", "command"];
const SCORING_KEYS: [&str; 6] = [
    "ttc_min_s",
    "ttc_max_s",
    "alarm_ttc_s",
    "detection_range_m",
    "avoidance_distance_m",
    "bearing_tolerance_deg",
];
const REPORT_KEYS: [&str; 2] = ["tables", "plots"];

/// FNV-1a, 64 bit: a fixed, platform-independent hash for seeds and resume keys.
#[must_use]
pub fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

fn did_you_mean(s: Option<String>) -> String {
    s.map(|s| format!(" (did you mean `{s}`?)")).unwrap_or_default()
}

fn err(origin: &str, field: &str, message: impl std::fmt::Display) -> DatasetError {
    DatasetError::Parse {
        path: origin.into(),
        message: format!("{field}: {message}"),
    }
}

fn check_keys(
    table: &toml::Table,
    allowed: &[&str],
    context: &str,
    origin: &str,
) -> Result<(), DatasetError> {
    for key in table.keys() {
        if !allowed.contains(&key.as_str()) {
            let field = if context.is_empty() {
                key.clone()
            } else {
                format!("{context}.{key}")
            };
            return Err(err(
                origin,
                &field,
                format!(
                    "unknown key{}",
                    did_you_mean(suggest_name(key, allowed.iter().copied()))
                ),
            ));
        }
    }
    Ok(())
}

fn get_str(
    table: &toml::Table,
    key: &str,
    field: &str,
    origin: &str,
) -> Result<Option<String>, DatasetError> {
    match table.get(key) {
        None => Ok(None),
        Some(toml::Value::String(s)) => Ok(Some(s.clone())),
        Some(v) => Err(err(
            origin,
            field,
            format!("expected a string, found {}", v.type_str()),
        )),
    }
}

fn get_str_list(
    table: &toml::Table,
    key: &str,
    field: &str,
    origin: &str,
) -> Result<Option<Vec<String>>, DatasetError> {
    match table.get(key) {
        None => Ok(None),
        Some(toml::Value::Array(items)) => items
            .iter()
            .enumerate()
            .map(|(i, v)| match v {
                toml::Value::String(s) => Ok(s.clone()),
                v => Err(err(
                    origin,
                    &format!("{field}[{i}]"),
                    format!("expected a string, found {}", v.type_str()),
                )),
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some),
        Some(v) => Err(err(
            origin,
            field,
            format!("expected an array of strings, found {}", v.type_str()),
        )),
    }
}

fn get_table(table: &toml::Table, key: &str, origin: &str) -> Result<toml::Table, DatasetError> {
    match table.get(key) {
        None => Ok(toml::Table::new()),
        Some(toml::Value::Table(t)) => Ok(t.clone()),
        Some(v) => Err(err(
            origin,
            key,
            format!("expected a table, found {}", v.type_str()),
        )),
    }
}

fn valid_name(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= 64
        && s.chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '_')
}

/// Every key a scenario table accepts at the top level and in its sub-tables.
fn scenario_schema() -> toml::Table {
    let mut t = Scenario::default().to_table();
    for key in ["obstacles", "waypoints", "velocity_profile", "degradations"] {
        t.entry(key.to_string())
            .or_insert_with(|| toml::Value::Array(Vec::new()));
    }
    t
}

/// Checks that a (dotted) scenario key exists, suggesting a near miss.
fn check_scenario_key(
    key: &str,
    field: &str,
    schema: &toml::Table,
    origin: &str,
) -> Result<(), DatasetError> {
    let mut table = schema;
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        match table.get(*part) {
            None => {
                return Err(err(
                    origin,
                    field,
                    format!(
                        "`{key}` is not a scenario field{}",
                        did_you_mean(suggest_name(part, table.keys().map(String::as_str)))
                    ),
                ));
            }
            Some(toml::Value::Table(sub)) if i + 1 < parts.len() => table = sub,
            Some(_) if i + 1 < parts.len() => {
                return Err(err(origin, field, format!("`{part}` has no sub-fields")));
            }
            Some(_) => {}
        }
    }
    Ok(())
}

/// The schema value at a dotted key (checked to exist).
fn schema_value<'a>(key: &str, schema: &'a toml::Table) -> Option<&'a toml::Value> {
    let mut table = schema;
    let mut parts = key.split('.').peekable();
    while let Some(part) = parts.next() {
        let v = table.get(part)?;
        if parts.peek().is_none() {
            return Some(v);
        }
        table = v.as_table()?;
    }
    None
}

/// Checks a value's TOML type against the schema's default value (an integer may stand for a
/// float; the scene is checked by the scenario itself).
fn check_type(
    value: &toml::Value,
    expected: &toml::Value,
    field: &str,
    origin: &str,
) -> Result<(), DatasetError> {
    use toml::Value as V;
    let ok = matches!(
        (expected, value),
        (V::Integer(_), V::Integer(_))
            | (V::Float(_), V::Float(_) | V::Integer(_))
            | (V::String(_), V::String(_))
            | (V::Boolean(_), V::Boolean(_))
            | (V::Array(_), V::Array(_))
            | (V::Table(_), V::Table(_))
    );
    if ok {
        Ok(())
    } else {
        let want = match expected {
            V::Integer(_) => "an integer",
            V::Float(_) => "a number",
            V::String(_) => "a string",
            V::Boolean(_) => "true or false",
            V::Array(_) => "an array",
            _ => "a table",
        };
        Err(err(origin, field, format!("expected {want}, found {value}")))
    }
}

/// Sets a dotted key in a table, creating sub-tables.
fn set_dotted(table: &mut toml::Table, key: &str, value: toml::Value) {
    match key.split_once('.') {
        None => {
            table.insert(key.to_string(), value);
        }
        Some((head, rest)) => {
            let entry = table
                .entry(head.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
            if !entry.is_table() {
                *entry = toml::Value::Table(toml::Table::new());
            }
            if let toml::Value::Table(sub) = entry {
                set_dotted(sub, rest, value);
            }
        }
    }
}

/// Checks every key of a scenario-shaped table (base, quick, full) against the schema.
fn check_scenario_table(
    table: &toml::Table,
    context: &str,
    schema: &toml::Table,
    origin: &str,
) -> Result<(), DatasetError> {
    for (key, value) in table {
        let field = format!("{context}.{key}");
        check_scenario_key(key, &field, schema, origin)?;
        if let Some(expected) = schema.get(key) {
            check_type(value, expected, &field, origin)?;
        }
        if let (toml::Value::Table(sub), Some(toml::Value::Table(sub_schema))) = (value, schema.get(key)) {
            check_scenario_table(sub, &field, sub_schema, origin)?;
        }
    }
    Ok(())
}

/// Expands `{ from, to, step }` into a list, or takes an array as it is.
fn sweep_values(value: &toml::Value, field: &str, origin: &str) -> Result<Vec<toml::Value>, DatasetError> {
    match value {
        toml::Value::Array(items) if items.is_empty() => Err(err(origin, field, "an empty sweep list")),
        toml::Value::Array(items) => Ok(items.clone()),
        toml::Value::Table(range) => {
            check_keys(range, &["from", "to", "step"], field, origin)?;
            let num = |k: &str| -> Result<f64, DatasetError> {
                match range.get(k) {
                    Some(toml::Value::Integer(i)) => Ok(*i as f64),
                    Some(toml::Value::Float(x)) if x.is_finite() => Ok(*x),
                    Some(v) => Err(err(
                        origin,
                        &format!("{field}.{k}"),
                        format!("expected a number, found {v}"),
                    )),
                    None => Err(err(origin, &format!("{field}.{k}"), "missing")),
                }
            };
            let (from, to, step) = (num("from")?, num("to")?, num("step")?);
            let count = (to - from) / step;
            if step == 0.0 || !(0.0..=10_000.0).contains(&count) {
                return Err(err(
                    origin,
                    &format!("{field}.step"),
                    format!("{step} does not walk from {from} to {to} in at most 10000 steps"),
                ));
            }
            let integers = [from, to, step].iter().all(|v| v.fract() == 0.0);
            // Values are from + i*step (not a running sum) so each is exact to one rounding.
            Ok((0..=(count + 1e-9).floor() as i64)
                .map(|i| {
                    let v = from + i as f64 * step;
                    if integers {
                        toml::Value::Integer(v as i64)
                    } else {
                        toml::Value::Float(v)
                    }
                })
                .collect())
        }
        v => Err(err(
            origin,
            field,
            format!("expected a list or {{ from, to, step }}, found {}", v.type_str()),
        )),
    }
}

/// The text of a sweep value in ids: strings bare, a list of tagged tables (degradations) as
/// their kinds joined by `+` (`none` when empty).
fn value_text(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Array(items) if items.is_empty() => "none".into(),
        toml::Value::Array(items)
            if items
                .iter()
                .all(|i| i.get("kind").is_some_and(toml::Value::is_str)) =>
        {
            items
                .iter()
                .filter_map(|i| i.get("kind").and_then(toml::Value::as_str))
                .collect::<Vec<_>>()
                .join("+")
        }
        other => other.to_string(),
    }
}

impl Suite {
    /// Parses and validates a suite from TOML text; `origin` names the source in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Self, DatasetError> {
        let table: toml::Table = text.parse().map_err(|e: toml::de::Error| DatasetError::Parse {
            path: origin.into(),
            message: e.to_string(),
        })?;
        Self::from_table(&table, origin)
    }

    /// Reads a suite file.
    pub fn from_file(path: &Path) -> Result<Self, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
        Self::from_toml_str(&text, &path.display().to_string())
    }

    /// A built-in suite by name.
    pub fn builtin(name: &str) -> Option<Result<Self, DatasetError>> {
        BUILTIN_SUITES
            .iter()
            .find(|(n, _)| *n == name)
            .map(|(n, text)| Self::from_toml_str(text, &format!("builtin:{n}")))
    }

    /// A built-in suite name or a file path. Unknown names suggest the nearest built-in.
    pub fn resolve(name_or_path: &str) -> Result<Self, DatasetError> {
        if let Some(s) = Self::builtin(name_or_path) {
            return s;
        }
        let path = Path::new(name_or_path);
        if path.is_file() {
            return Self::from_file(path);
        }
        let names = BUILTIN_SUITES.iter().map(|(n, _)| *n);
        Err(DatasetError::invalid(
            "--suite",
            format!(
                "`{name_or_path}` is neither a built-in suite nor a file{} (built-in: {})",
                did_you_mean(suggest_name(name_or_path, names.clone())),
                names.collect::<Vec<_>>().join(", ")
            ),
        ))
    }

    /// Parses a suite from a TOML table.
    pub fn from_table(table: &toml::Table, origin: &str) -> Result<Self, DatasetError> {
        check_keys(table, &TOP_KEYS, "", origin)?;
        let name = get_str(table, "name", "name", origin)?.ok_or_else(|| err(origin, "name", "missing"))?;
        if !valid_name(&name) {
            return Err(err(
                origin,
                "name",
                format!("`{name}`: use 1..=64 characters of a-z, 0-9, `-` and `_`"),
            ));
        }
        let description = get_str(table, "description", "description", origin)?.unwrap_or_default();
        let include = get_str_list(table, "include", "include", origin)?.unwrap_or_default();
        let include_mode = match get_str(table, "include_mode", "include_mode", origin)?.as_deref() {
            None => None,
            Some("default") => Some(RunMode::Default),
            Some("quick") => Some(RunMode::Quick),
            Some("full") => Some(RunMode::Full),
            Some(other) => {
                return Err(err(
                    origin,
                    "include_mode",
                    format!(
                        "`{other}`{}: one of default, quick, full",
                        did_you_mean(suggest_name(other, ["default", "quick", "full"]))
                    ),
                ));
            }
        };
        let schema = scenario_schema();
        let base = get_table(table, "base", origin)?;
        check_scenario_table(&base, "base", &schema, origin)?;
        let quick = get_table(table, "quick", origin)?;
        check_scenario_table(&quick, "quick", &schema, origin)?;
        let full = get_table(table, "full", origin)?;
        check_scenario_table(&full, "full", &schema, origin)?;

        let mut sweep = Vec::new();
        for (key, value) in get_table(table, "sweep", origin)? {
            let field = format!("sweep.{key}");
            check_scenario_key(&key, &field, &schema, origin)?;
            if key == "id" || key == "seed" {
                return Err(err(origin, &field, "the id and seed are derived, not swept"));
            }
            let values = sweep_values(&value, &field, origin)?;
            if let Some(expected) = schema_value(&key, &schema) {
                for (i, v) in values.iter().enumerate() {
                    check_type(v, expected, &format!("{field}[{i}]"), origin)?;
                }
            }
            sweep.push(SweepAxis { values, key });
        }
        let repeats = match table.get("repeats") {
            None => 1,
            Some(toml::Value::Integer(n)) if (1..=10_000).contains(n) => *n as usize,
            Some(v) => {
                return Err(err(
                    origin,
                    "repeats",
                    format!("{v}: must be an integer 1..=10000"),
                ));
            }
        };
        let seed_keys = get_str_list(table, "seed_keys", "seed_keys", origin)?;
        if let Some(keys) = &seed_keys {
            for (i, k) in keys.iter().enumerate() {
                if !sweep.iter().any(|a| &a.key == k) {
                    return Err(err(
                        origin,
                        &format!("seed_keys[{i}]"),
                        format!(
                            "`{k}` is not a sweep key{}",
                            did_you_mean(suggest_name(k, sweep.iter().map(|a| a.key.as_str())))
                        ),
                    ));
                }
            }
        }

        let metrics = get_str_list(table, "metrics", "metrics", origin)?.unwrap_or_default();
        for (i, m) in metrics.iter().enumerate() {
            if !METRIC_FAMILIES.contains(&m.as_str()) {
                return Err(err(
                    origin,
                    &format!("metrics[{i}]"),
                    format!(
                        "unknown metric family `{m}`{} (known: {})",
                        did_you_mean(suggest_name(m, METRIC_FAMILIES)),
                        METRIC_FAMILIES.join(", ")
                    ),
                ));
            }
        }

        let methods = parse_methods(table, origin)?;
        let scoring = parse_scoring(&get_table(table, "scoring", origin)?, origin)?;
        let report_table = get_table(table, "report", origin)?;
        check_keys(&report_table, &REPORT_KEYS, "report", origin)?;
        let report = ReportSpec {
            tables: get_str_list(&report_table, "tables", "report.tables", origin)?.unwrap_or_default(),
            plots: get_str_list(&report_table, "plots", "report.plots", origin)?.unwrap_or_default(),
        };
        if include.is_empty() && methods.is_empty() {
            return Err(err(
                origin,
                "methods",
                "a suite needs at least one method (or `include`)",
            ));
        }
        let suite = Self {
            name,
            description,
            include,
            include_mode,
            base,
            sweep,
            repeats,
            seed_keys,
            methods,
            metrics,
            scoring,
            quick,
            full,
            report,
            origin: origin.to_string(),
        };
        if suite.include.is_empty() {
            // Expanding once in every mode checks every value against the scenario rules.
            for mode in [RunMode::Default, RunMode::Quick, RunMode::Full] {
                suite.expand(mode)?;
            }
        }
        Ok(suite)
    }

    /// The included suites resolved (built-in names or paths), or this suite alone.
    pub fn leaves(&self) -> Result<Vec<Suite>, DatasetError> {
        if self.include.is_empty() {
            return Ok(vec![self.clone()]);
        }
        let mut out = Vec::new();
        for (i, name) in self.include.iter().enumerate() {
            let sub = Self::resolve(name).map_err(|e| err(&self.origin, &format!("include[{i}]"), e))?;
            if !sub.include.is_empty() {
                return Err(err(
                    &self.origin,
                    &format!("include[{i}]"),
                    format!("`{name}` includes suites itself; nesting is one level deep"),
                ));
            }
            out.push(sub);
        }
        Ok(out)
    }

    /// The scenarios of this suite in `mode`, in sweep order (first key slowest), each repeat
    /// after the other.
    pub fn expand(&self, mode: RunMode) -> Result<Vec<SuiteScenario>, DatasetError> {
        let overrides = match mode {
            RunMode::Default => None,
            RunMode::Quick => Some(&self.quick),
            RunMode::Full => Some(&self.full),
        };
        let points: usize = self.sweep.iter().map(|a| a.values.len()).product();
        if points * self.repeats > 100_000 {
            return Err(err(
                &self.origin,
                "sweep",
                format!("{} scenarios; at most 100000", points * self.repeats),
            ));
        }
        let mut out = Vec::with_capacity(points * self.repeats);
        for point in 0..points {
            // Mixed-radix digits of `point`, the last axis fastest.
            let mut rest = point;
            let mut picks = vec![0; self.sweep.len()];
            for (i, axis) in self.sweep.iter().enumerate().rev() {
                picks[i] = rest % axis.values.len();
                rest /= axis.values.len();
            }
            for run in 0..self.repeats {
                let mut table = self.base.clone();
                let mut sweep = Vec::new();
                let mut seed_parts = Vec::new();
                for (axis, &pick) in self.sweep.iter().zip(&picks) {
                    let value = axis.values[pick].clone();
                    let short = axis.key.rsplit('.').next().unwrap_or(&axis.key).to_string();
                    let text = value_text(&value);
                    if self.seed_keys.as_ref().is_none_or(|k| k.contains(&axis.key)) {
                        seed_parts.push(format!("{short}={text}"));
                    }
                    sweep.push((axis.key.clone(), text));
                    set_dotted(&mut table, &axis.key, value);
                }
                let mut id_parts: Vec<String> = self
                    .sweep
                    .iter()
                    .zip(&sweep)
                    .map(|(a, (_, t))| format!("{}={t}", a.key.rsplit('.').next().unwrap_or(&a.key)))
                    .collect();
                if self.repeats > 1 {
                    id_parts.push(format!("run={run:02}"));
                    seed_parts.push(format!("run={run:02}"));
                    sweep.push(("run".into(), run.to_string()));
                }
                let id = if id_parts.is_empty() {
                    "base".to_string()
                } else {
                    id_parts.join(",")
                };
                if let Some(o) = overrides {
                    crate::scenario::overlay(&mut table, o.clone());
                }
                let seed = fnv1a64(format!("{}/{}", self.name, seed_parts.join(",")).as_bytes());
                table.insert("id".into(), toml::Value::String(id.clone()));
                // TOML integers are i64: keep the seed in range (63 bits are plenty).
                table.insert("seed".into(), toml::Value::Integer((seed >> 1) as i64));
                let where_ = format!("{} (scenario `{id}`, {} mode)", self.origin, mode.name());
                let scenario = Scenario::from_table(table, &where_)?;
                out.push(SuiteScenario { scenario, sweep });
            }
        }
        let mut seen = BTreeSet::new();
        for s in &out {
            if !seen.insert(s.scenario.id.clone()) {
                return Err(err(
                    &self.origin,
                    "sweep",
                    format!(
                        "scenario id `{}` occurs twice (a value listed twice?)",
                        s.scenario.id
                    ),
                ));
            }
        }
        Ok(out)
    }
}

fn parse_methods(table: &toml::Table, origin: &str) -> Result<Vec<MethodEntry>, DatasetError> {
    let items = match table.get("methods") {
        None => return Ok(Vec::new()),
        Some(toml::Value::Array(items)) => items,
        Some(v) => {
            return Err(err(
                origin,
                "methods",
                format!(
                    "expected an array of tables ([[methods]]), found {}",
                    v.type_str()
                ),
            ));
        }
    };
    let mut out: Vec<MethodEntry> = Vec::new();
    for (i, item) in items.iter().enumerate() {
        let ctx = format!("methods[{i}]");
        let toml::Value::Table(m) = item else {
            return Err(err(origin, &ctx, "expected a table"));
        };
        check_keys(m, &METHOD_KEYS, &ctx, origin)?;
        let kind = get_str(m, "kind", &format!("{ctx}.kind"), origin)?.unwrap_or_else(|| "pipeline".into());
        let name = get_str(m, "name", &format!("{ctx}.name"), origin)?;
        let command = get_str(m, "command", &format!("{ctx}.command"), origin)?;
        let method = match kind.as_str() {
            "pipeline" | "flow" => {
                if command.is_some() {
                    return Err(err(
                        origin,
                        &format!("{ctx}.command"),
                        format!("only for kind = \"external\", not `{kind}`"),
                    ));
                }
                let name = name.ok_or_else(|| err(origin, &format!("{ctx}.name"), "missing"))?;
                if kind == "flow" {
                    MethodRef::Flow(name)
                } else {
                    MethodRef::Pipeline(name)
                }
            }
            "external" => {
                let command = command.ok_or_else(|| err(origin, &format!("{ctx}.command"), "missing"))?;
                for placeholder in ["{prev}", "{next}", "{out}"] {
                    if !command.contains(placeholder) {
                        return Err(err(
                            origin,
                            &format!("{ctx}.command"),
                            format!("the template must contain {placeholder}"),
                        ));
                    }
                }
                MethodRef::External(command)
            }
            other => {
                return Err(err(
                    origin,
                    &format!("{ctx}.kind"),
                    format!(
                        "unknown kind `{other}`{} (pipeline, flow or external)",
                        did_you_mean(suggest_name(other, ["pipeline", "flow", "external"]))
                    ),
                ));
            }
        };
        let label = match get_str(m, "label", &format!("{ctx}.label"), origin)? {
            Some(l) => l,
            None => match &method {
                MethodRef::Pipeline(n) | MethodRef::Flow(n) => n.clone(),
                MethodRef::External(_) => {
                    return Err(err(
                        origin,
                        &format!("{ctx}.label"),
                        "an external method needs a label",
                    ));
                }
            },
        };
        if !valid_name(&label) {
            return Err(err(
                origin,
                &format!("{ctx}.label"),
                format!("`{label}`: use 1..=64 characters of a-z, 0-9, `-` and `_`"),
            ));
        }
        if let Some(j) = out.iter().position(|e| e.label == label) {
            return Err(err(
                origin,
                &format!("{ctx}.label"),
                format!("`{label}` is already the label of methods[{j}]; labels must be unique"),
            ));
        }
        let params = match m.get("params") {
            None => toml::Table::new(),
            Some(toml::Value::Table(t)) => t.clone(),
            Some(v) => {
                return Err(err(
                    origin,
                    &format!("{ctx}.params"),
                    format!("expected a table, found {}", v.type_str()),
                ));
            }
        };
        out.push(MethodEntry {
            label,
            method,
            params,
        });
    }
    Ok(out)
}

fn parse_scoring(table: &toml::Table, origin: &str) -> Result<Scoring, DatasetError> {
    check_keys(table, &SCORING_KEYS, "scoring", origin)?;
    let mut s = Scoring::default();
    for key in SCORING_KEYS {
        let field = format!("scoring.{key}");
        let v = match table.get(key) {
            None => continue,
            Some(toml::Value::Integer(i)) => *i as f64,
            Some(toml::Value::Float(x)) => *x,
            Some(v) => {
                return Err(err(
                    origin,
                    &field,
                    format!("expected a number, found {}", v.type_str()),
                ));
            }
        };
        if !(v.is_finite() && v >= 0.0) {
            return Err(err(origin, &field, format!("{v}: must be finite and >= 0")));
        }
        let slot = match key {
            "ttc_min_s" => &mut s.ttc_min_s,
            "ttc_max_s" => &mut s.ttc_max_s,
            "alarm_ttc_s" => &mut s.alarm_ttc_s,
            "detection_range_m" => &mut s.detection_range_m,
            "avoidance_distance_m" => &mut s.avoidance_distance_m,
            _ => &mut s.bearing_tolerance_deg,
        };
        *slot = v;
    }
    if s.ttc_min_s >= s.ttc_max_s {
        return Err(err(
            origin,
            "scoring.ttc_max_s",
            format!("{} must exceed ttc_min_s = {}", s.ttc_max_s, s.ttc_min_s),
        ));
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SMALL: &str = r#"
name = "t"
metrics = ["speed"]
[base]
scene = "forest"
width = 64
height = 48
frames = 3
[sweep]
tilt_deg = { from = -10, to = 10, step = 10 }
"vibration.pitch_amplitude_deg" = [0.0, 2.5]
[[methods]]
label = "a"
name = "speed-median"
[quick]
frames = 2
"#;

    #[test]
    fn sweeps_expand_as_a_cartesian_product_in_order() {
        let s = Suite::from_toml_str(SMALL, "t").unwrap();
        let sc = s.expand(RunMode::Default).unwrap();
        assert_eq!(sc.len(), 6);
        assert_eq!(sc[0].scenario.id, "tilt_deg=-10,pitch_amplitude_deg=0.0");
        assert_eq!(sc[1].scenario.vibration.pitch_amplitude_deg, 2.5);
        assert_eq!(sc[5].scenario.tilt_deg, 10.0);
        assert_eq!(sc[0].scenario.frames, 3);
        assert_eq!(s.expand(RunMode::Quick).unwrap()[0].scenario.frames, 2);
        // Seeds differ between scenarios and are stable.
        assert_ne!(sc[0].scenario.seed, sc[1].scenario.seed);
        let again = Suite::from_toml_str(SMALL, "t")
            .unwrap()
            .expand(RunMode::Default)
            .unwrap();
        assert_eq!(sc, again);
        assert_eq!(
            sc[0].sweep_text(),
            "tilt_deg=-10;vibration.pitch_amplitude_deg=0.0"
        );
    }

    #[test]
    fn fnv1a_matches_the_published_test_vectors() {
        // From the FNV reference test suite (Fowler, Noll, Vo).
        assert_eq!(fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
        assert_eq!(fnv1a64(b"foobar"), 0x8594_4171_f739_67e8);
    }

    #[test]
    fn seed_keys_share_the_seed_across_other_sweep_keys() {
        let text = SMALL.replace(
            "metrics",
            "seed_keys = [\"vibration.pitch_amplitude_deg\"]\nmetrics",
        );
        let sc = Suite::from_toml_str(&text, "t")
            .unwrap()
            .expand(RunMode::Default)
            .unwrap();
        assert_eq!(sc[0].scenario.seed, sc[2].scenario.seed); // tilt differs, same vibration
        assert_ne!(sc[0].scenario.seed, sc[1].scenario.seed);
    }

    fn error_of(text: &str) -> String {
        Suite::from_toml_str(text, "t").unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_field_and_suggest() {
        let e = error_of(&SMALL.replace("tilt_deg = {", "tilt_dge = {"));
        assert!(e.contains("sweep.tilt_dge") && e.contains("tilt_deg"), "{e}");
        let e = error_of(&SMALL.replace("metrics =", "metrix ="));
        assert!(e.contains("metrix") && e.contains("metrics"), "{e}");
        let e = error_of(&SMALL.replace("frames = 3", "frames = \"three\""));
        assert!(e.contains("frames"), "{e}");
        let e = error_of(&SMALL.replace("frames = 3", "frames = 1"));
        assert!(e.contains("frames"), "{e}");
        let e = error_of(&SMALL.replace("\"speed\"", "\"sped\""));
        assert!(e.contains("metrics[0]") && e.contains("speed"), "{e}");
        let e = error_of(&format!("{SMALL}\n[[methods]]\nlabel = \"a\"\nname = \"x\"\n"));
        assert!(e.contains("methods[1].label") && e.contains("unique"), "{e}");
        let e = error_of(&SMALL.replace("\"vibration.pitch_amplitude_deg\"", "\"vibration.pitch_amp\""));
        assert!(e.contains("pitch_amplitude_deg"), "{e}");
        let e = error_of(&SMALL.replace(
            "tilt_deg = {",
            "tilt_deg = { from = 0, to = 10, step = -1 }\nx = {",
        ));
        assert!(e.contains("sweep.tilt_deg.step"), "{e}");
        let e = error_of(&SMALL.replace("from = -10", "from = -100"));
        assert!(e.contains("tilt_deg"), "{e}");
        let e = error_of(
            "name = \"t\"\n[[methods]]\nkind = \"external\"\nlabel = \"x\"\ncommand = \"cp {prev} {out}\"\n",
        );
        assert!(e.contains("methods[0].command") && e.contains("{next}"), "{e}");
        let e = error_of("name = \"t\"\n[base\n");
        assert!(e.contains("t"), "{e}");
    }

    #[test]
    fn every_builtin_suite_parses_and_expands() {
        for (name, _) in BUILTIN_SUITES {
            let suite = Suite::builtin(name)
                .unwrap()
                .unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(suite.name, name);
            for leaf in suite.leaves().unwrap() {
                for mode in [RunMode::Default, RunMode::Quick, RunMode::Full] {
                    assert!(!leaf.expand(mode).unwrap().is_empty());
                }
            }
        }
        let e = Suite::resolve("speed-tlt").unwrap_err().to_string();
        assert!(e.contains("speed-tilt"), "{e}");
    }
}
