//! The runner: suites to scenarios to sequences to every method, results to rows; parallel,
//! deterministic, streaming, resumable, shardable and failure-isolating.
//!
//! # The path of one run (DESIGN section 2)
//! 1. Each suite (a built-in or a file; `paper` and `nightly` include others) is expanded into
//!    its scenarios ([`datasets::suite::Suite::expand`]).
//! 2. Every (suite, scenario) pair is one work item. `--shard I/N` keeps the items whose
//!    position in the run's list is I modulo N (0-based I), a pure function of the suite files,
//!    so N machines given the same files split the work without talking to each other.
//! 3. Work items run in parallel with rayon; inside one, the sequence is rendered once and each
//!    frame goes to all methods, also in parallel ([`scenario`]).
//! 4. A finished item is written atomically (temp file + rename) to
//!    `DIR/<suite>/work/<key>.json`, where the key hashes (FNV-1a) the scenario spec, the
//!    methods with their parameters, the scoring, the metrics and the crate version. `--resume`
//!    reuses every stored item whose key matches, so a killed run picks up where it stopped.
//! 5. The items of a suite are sorted by their position in the expansion and concatenated into
//!    a [`RunResults`]: the order, and every float in it, are independent of the thread count
//!    and of which shard computed what, so `merge` of the shards gives the same bytes as one run.
//!
//! A method error or panic on one scenario becomes an error row (`metric = run`,
//! `status = error`, the message); the run goes on and [`RunOutcome::failures`] counts it.
//!
//! The test hook `UAVFLOW_ABORT_AFTER=K` exits the process (status 86) right after the K-th
//! work item has been stored, which is how the tests simulate a killed run.

pub mod external;
pub mod factory;
pub mod scenario;

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Instant;

use datasets::suite::{RunMode, Suite, SuiteScenario, fnv1a64};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::results::RunResults;
pub use factory::{MethodFactory, Registries};
pub use scenario::ScenarioResult;

/// Errors that stop a run before or after the work (bad input, unwritable output).
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    #[error(transparent)]
    Suite(#[from] datasets::DatasetError),
    #[error("--shard `{0}`: {1}")]
    BadShard(String, String),
    #[error("{suite}: methods[{index}] `{label}`: {message}")]
    BadMethod {
        suite: String,
        index: usize,
        label: String,
        message: String,
    },
    #[error("{path}: {message}")]
    Io { path: PathBuf, message: String },
    #[error("merge: {0}")]
    Merge(String),
}

fn io_err(path: &Path, e: impl std::fmt::Display) -> RunError {
    RunError::Io {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// One shard of a run: items whose position is `index` modulo `count`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl std::str::FromStr for Shard {
    type Err = RunError;
    /// Parses `I/N` with 0 <= I < N (0-based, like Slurm array and Kubernetes indices).
    fn from_str(s: &str) -> Result<Self, RunError> {
        let bad = |why: &str| RunError::BadShard(s.to_string(), why.to_string());
        let (i, n) = s.split_once('/').ok_or_else(|| bad("expected I/N, e.g. 0/4"))?;
        let index: usize = i
            .trim()
            .parse()
            .map_err(|_| bad("I is not a non-negative integer"))?;
        let count: usize = n.trim().parse().map_err(|_| bad("N is not a positive integer"))?;
        if count == 0 {
            return Err(bad("N must be at least 1"));
        }
        if index >= count {
            return Err(bad("I must be less than N (shards are numbered 0..N-1)"));
        }
        Ok(Self { index, count })
    }
}

/// How to run.
#[derive(Clone, Debug)]
pub struct RunConfig {
    pub mode: Option<RunMode>,
    pub out_dir: PathBuf,
    pub shard: Option<Shard>,
    pub resume: bool,
    /// Threads of the rayon pool (0 = rayon's default: RAYON_NUM_THREADS or the cores).
    pub threads: usize,
    /// Draw a progress bar on stderr when it is a terminal.
    pub progress: bool,
}

/// The run's description, written to `DIR/<suite>/manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    pub suite: String,
    pub description: String,
    pub mode: String,
    pub uavflow_version: String,
    pub git_revision: Option<String>,
    pub threads: usize,
    pub machine: Machine,
    pub shard: Option<Shard>,
    /// Every scenario key of the whole suite, in output order (what a merge must find).
    pub scenario_keys: Vec<String>,
    pub scenarios_run: usize,
    pub scenarios_resumed: usize,
    pub failures: usize,
    pub wall_s: f64,
    /// Seconds summed over work items: rendering, methods, and the runner's own scoring/IO.
    pub render_s: f64,
    pub methods_s: f64,
    pub runner_s: f64,
    /// What the reports draw (the suite's `[report]`).
    pub report_tables: Vec<String>,
    pub report_plots: Vec<String>,
}

/// The machine a run ran on.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Machine {
    pub hostname: String,
    pub os: String,
    pub arch: String,
    pub cpus: usize,
    pub cpu_model: String,
}

impl Machine {
    /// The current machine, from `/proc` and `/etc` where present.
    #[must_use]
    pub fn current() -> Self {
        let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
        let cpu_model = read("/proc/cpuinfo")
            .lines()
            .find(|l| l.starts_with("model name"))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
            .unwrap_or_default();
        Self {
            hostname: read("/etc/hostname").trim().to_string(),
            os: std::env::consts::OS.to_string(),
            arch: std::env::consts::ARCH.to_string(),
            cpus: std::thread::available_parallelism().map_or(1, std::num::NonZero::get),
            cpu_model,
        }
    }
}

/// The git revision: `UAVFLOW_GIT_REVISION` at build time, else `git rev-parse HEAD` now.
#[must_use]
pub fn git_revision() -> Option<String> {
    if let Some(rev) = option_env!("UAVFLOW_GIT_REVISION") {
        return Some(rev.to_string());
    }
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .stderr(std::process::Stdio::null())
        .output()
        .ok()?;
    out.status
        .success()
        .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
}

/// One suite's outcome.
#[derive(Clone, Debug)]
pub struct SuiteOutcome {
    pub dir: PathBuf,
    pub results: RunResults,
    pub manifest: Manifest,
}

/// What a run produced.
#[derive(Clone, Debug)]
pub struct RunOutcome {
    pub suites: Vec<SuiteOutcome>,
    /// Error rows written (methods or scenarios that failed).
    pub failures: usize,
    pub wall_s: f64,
}

/// The resume key of one scenario: FNV-1a over the scenario spec (JSON), the suite's methods
/// with their parameters, scoring and metrics, and the crate version.
#[must_use]
pub fn scenario_key(suite: &Suite, s: &SuiteScenario) -> String {
    let spec = serde_json::json!({
        "version": env!("CARGO_PKG_VERSION"),
        "suite": suite.name,
        "scenario": s.scenario,
        "methods": suite.methods.iter().map(|m| serde_json::json!({
            "label": m.label,
            "kind": m.method.kind(),
            "ref": format!("{:?}", m.method),
            "params": m.params.to_string(),
        })).collect::<Vec<_>>(),
        "metrics": suite.metrics,
        "scoring": format!("{:?}", suite.scoring),
    });
    format!("{:016x}", fnv1a64(spec.to_string().as_bytes()))
}

/// Writes `bytes` to `path` atomically: a temporary file beside it, then a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), RunError> {
    let dir = path.parent().unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        path.file_name().and_then(|n| n.to_str()).unwrap_or("out"),
        std::process::id()
    ));
    std::fs::write(&tmp, bytes).map_err(|e| io_err(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| io_err(path, e))
}

fn work_dir(out: &Path, suite: &str) -> PathBuf {
    out.join(suite).join("work")
}

fn load_stored(path: &Path, key: &str) -> Option<ScenarioResult> {
    let text = std::fs::read_to_string(path).ok()?;
    let r: ScenarioResult = serde_json::from_str(&text).ok()?;
    (r.key == key).then_some(r)
}

/// Resolves `--suite` arguments (none = `paper`) into leaf suites with their modes.
pub fn resolve_suites(names: &[String], mode: Option<RunMode>) -> Result<Vec<(Suite, RunMode)>, RunError> {
    let names: Vec<String> = if names.is_empty() {
        vec!["paper".to_string()]
    } else {
        names.to_vec()
    };
    let mut out: Vec<(Suite, RunMode)> = Vec::new();
    for name in &names {
        let suite = Suite::resolve(name)?;
        let leaf_mode = mode.or(suite.include_mode).unwrap_or_default();
        for leaf in suite.leaves()? {
            if out.iter().any(|(s, _)| s.name == leaf.name) {
                continue;
            }
            out.push((leaf, leaf_mode));
        }
    }
    Ok(out)
}

/// Checks that every method of a suite builds on its first scenario, so a misspelt method or
/// parameter stops the run up front (naming it) instead of filling the results with errors.
fn check_methods(suite: &Suite, first: &SuiteScenario, factory: &dyn MethodFactory) -> Result<(), RunError> {
    for (index, entry) in suite.methods.iter().enumerate() {
        if let Err(e) = scenario::build_method(entry, &first.scenario, factory) {
            return Err(RunError::BadMethod {
                suite: suite.origin.clone(),
                index,
                label: entry.label.clone(),
                message: e.to_string(),
            });
        }
    }
    Ok(())
}

/// Concatenates a suite's stored items in output order.
#[must_use]
pub fn assemble(suite: &str, mut items: Vec<ScenarioResult>) -> RunResults {
    items.sort_by_key(|r| r.index);
    let mut results = RunResults {
        suite: suite.to_string(),
        ..RunResults::default()
    };
    for r in items {
        results.scenarios.push(r.scenario);
        results.frames.extend(r.frames);
        results.summary.extend(r.summary);
        results.timings.extend(r.timings);
    }
    results
}

/// Runs suites. Bad input fails before any work; method failures are rows.
pub fn run(
    suites: &[(Suite, RunMode)],
    config: &RunConfig,
    factory: &dyn MethodFactory,
) -> Result<RunOutcome, RunError> {
    let started = Instant::now();
    // Expand everything first so that any bad value stops the run before work starts.
    let mut expanded = Vec::new();
    for (suite, mode) in suites {
        let scenarios = suite.expand(*mode)?;
        if let Some(first) = scenarios.first() {
            check_methods(suite, first, factory)?;
        }
        let keys: Vec<String> = scenarios.iter().map(|s| scenario_key(suite, s)).collect();
        expanded.push((suite, *mode, scenarios, keys));
    }
    let mut items = Vec::new();
    let mut position = 0usize;
    for (si, (_, _, scenarios, _)) in expanded.iter().enumerate() {
        for ci in 0..scenarios.len() {
            if config.shard.is_none_or(|s| position % s.count == s.index) {
                items.push((si, ci));
            }
            position += 1;
        }
    }

    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads)
        .build()
        .map_err(|e| RunError::Io {
            path: PathBuf::from("--threads"),
            message: e.to_string(),
        })?;
    let threads = pool.current_num_threads();
    let bar = if config.progress && std::io::stderr().is_terminal() {
        indicatif::ProgressBar::new(items.len() as u64)
    } else {
        indicatif::ProgressBar::hidden()
    };
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{prefix} [{bar:30}] {pos}/{len} scenarios, {elapsed} elapsed, ETA {eta} {msg}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar.set_prefix("uavflow run");
    let abort_after: Option<usize> = std::env::var("UAVFLOW_ABORT_AFTER")
        .ok()
        .and_then(|v| v.parse().ok());
    let stored = AtomicUsize::new(0);

    let results: Vec<Result<(ScenarioResult, bool), RunError>> = pool.install(|| {
        items
            .par_iter()
            .map(|&(si, ci)| {
                let (suite, _, scenarios, keys) = &expanded[si];
                let key = &keys[ci];
                let path = work_dir(&config.out_dir, &suite.name).join(format!("{key}.json"));
                if config.resume
                    && let Some(r) = load_stored(&path, key)
                {
                    bar.inc(1);
                    return Ok((r, true));
                }
                let mut r = scenario::run_scenario(suite, ci, &scenarios[ci], key, factory, threads);
                let t = Instant::now();
                let json = serde_json::to_vec(&r).map_err(|e| io_err(&path, e))?;
                write_atomic(&path, &json)?;
                r.scoring_s += t.elapsed().as_secs_f64();
                let done = stored.fetch_add(1, Ordering::SeqCst) + 1;
                if abort_after.is_some_and(|k| done >= k) {
                    eprintln!("uavflow: UAVFLOW_ABORT_AFTER={done}: stopping as if killed");
                    std::process::exit(86);
                }
                bar.set_message(format!("{}/{}", suite.name, scenarios[ci].scenario.id));
                bar.inc(1);
                Ok((r, false))
            })
            .collect()
    });
    bar.finish_and_clear();

    let mut by_suite: BTreeMap<usize, Vec<ScenarioResult>> = BTreeMap::new();
    let mut resumed: BTreeMap<usize, usize> = BTreeMap::new();
    for (r, &(si, _)) in results.into_iter().zip(&items) {
        let (r, was_resumed) = r?;
        *resumed.entry(si).or_default() += usize::from(was_resumed);
        by_suite.entry(si).or_default().push(r);
    }
    let wall_s = started.elapsed().as_secs_f64();
    let mut outcome = RunOutcome {
        suites: Vec::new(),
        failures: 0,
        wall_s,
    };
    for (si, (suite, mode, _, keys)) in expanded.iter().enumerate() {
        let items = by_suite.remove(&si).unwrap_or_default();
        let failures: usize = items.iter().map(|r| r.failures).sum();
        let manifest = Manifest {
            suite: suite.name.clone(),
            description: suite.description.clone(),
            mode: mode.name().to_string(),
            uavflow_version: env!("CARGO_PKG_VERSION").to_string(),
            git_revision: git_revision(),
            threads,
            machine: Machine::current(),
            shard: config.shard,
            scenario_keys: keys.clone(),
            scenarios_run: items.len(),
            scenarios_resumed: resumed.get(&si).copied().unwrap_or(0),
            failures,
            wall_s,
            render_s: items.iter().map(|r| r.render_s).sum(),
            methods_s: items.iter().map(|r| r.methods_s).sum(),
            runner_s: items.iter().map(|r| r.scoring_s).sum(),
            report_tables: suite.report.tables.clone(),
            report_plots: suite.report.plots.clone(),
        };
        outcome.failures += failures;
        let dir = config.out_dir.join(&suite.name);
        write_manifest(&dir, &manifest)?;
        outcome.suites.push(SuiteOutcome {
            dir,
            results: assemble(&suite.name, items),
            manifest,
        });
    }
    Ok(outcome)
}

/// Writes `DIR/manifest.json`.
pub fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), RunError> {
    let path = dir.join("manifest.json");
    let json = serde_json::to_vec_pretty(manifest).map_err(|e| io_err(&path, e))?;
    write_atomic(&path, &json)
}

/// Joins shard output directories into what one whole run would have produced: for each suite
/// found in any shard (a subdirectory with `manifest.json`), every scenario its manifest lists
/// must be stored in one of the shards. The stored items are copied into `out` (so the merged
/// directory can itself be resumed or merged) and assembled in output order.
pub fn merge(out: &Path, shard_dirs: &[PathBuf]) -> Result<RunOutcome, RunError> {
    let started = Instant::now();
    let mut suites: BTreeMap<String, (Manifest, BTreeMap<String, ScenarioResult>)> = BTreeMap::new();
    for shard in shard_dirs {
        let entries = std::fs::read_dir(shard).map_err(|e| io_err(shard, e))?;
        let mut found = false;
        let mut subdirs: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        subdirs.sort();
        for dir in subdirs {
            let manifest_path = dir.join("manifest.json");
            if !manifest_path.is_file() {
                continue;
            }
            found = true;
            let text = std::fs::read_to_string(&manifest_path).map_err(|e| io_err(&manifest_path, e))?;
            let manifest: Manifest = serde_json::from_str(&text).map_err(|e| io_err(&manifest_path, e))?;
            let entry = suites
                .entry(manifest.suite.clone())
                .or_insert_with(|| (manifest.clone(), BTreeMap::new()));
            if entry.0.scenario_keys != manifest.scenario_keys {
                return Err(RunError::Merge(format!(
                    "{}: suite `{}` was run with other settings than in the other shards (its scenario keys differ)",
                    manifest_path.display(),
                    manifest.suite
                )));
            }
            for key in &manifest.scenario_keys {
                let path = dir.join("work").join(format!("{key}.json"));
                if let Some(r) = load_stored(&path, key) {
                    entry.1.insert(key.clone(), r);
                }
            }
        }
        if !found {
            return Err(RunError::Merge(format!(
                "{}: no suite directory with a manifest.json (is this a `uavflow run --out` directory?)",
                shard.display()
            )));
        }
    }
    let mut outcome = RunOutcome {
        suites: Vec::new(),
        failures: 0,
        wall_s: 0.0,
    };
    for (name, (mut manifest, items)) in suites {
        let missing: Vec<&String> = manifest
            .scenario_keys
            .iter()
            .filter(|k| !items.contains_key(*k))
            .collect();
        if !missing.is_empty() {
            return Err(RunError::Merge(format!(
                "suite `{name}`: {} of {} scenarios are in no shard (first missing key {}); run the missing shards",
                missing.len(),
                manifest.scenario_keys.len(),
                missing[0]
            )));
        }
        for (key, r) in &items {
            let path = work_dir(out, &name).join(format!("{key}.json"));
            let json = serde_json::to_vec(r).map_err(|e| io_err(&path, e))?;
            write_atomic(&path, &json)?;
        }
        let items: Vec<ScenarioResult> = items.into_values().collect();
        manifest.shard = None;
        manifest.scenarios_run = items.len();
        manifest.failures = items.iter().map(|r| r.failures).sum();
        manifest.render_s = items.iter().map(|r| r.render_s).sum();
        manifest.methods_s = items.iter().map(|r| r.methods_s).sum();
        manifest.runner_s = items.iter().map(|r| r.scoring_s).sum();
        outcome.failures += manifest.failures;
        let dir = out.join(&name);
        write_manifest(&dir, &manifest)?;
        outcome.suites.push(SuiteOutcome {
            dir,
            results: assemble(&name, items),
            manifest,
        });
    }
    outcome.wall_s = started.elapsed().as_secs_f64();
    Ok(outcome)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shard_specs_parse_and_bad_ones_name_the_flag() {
        assert_eq!("1/4".parse::<Shard>().unwrap(), Shard { index: 1, count: 4 });
        for bad in ["4/4", "1", "a/2", "0/0", "-1/2"] {
            let e = bad.parse::<Shard>().unwrap_err().to_string();
            assert!(e.contains("--shard") && e.contains(bad), "{e}");
        }
    }
}
