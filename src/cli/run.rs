//! `uavflow run [--suite NAME|FILE ...] [--quick] [--full] [--out DIR] [--shard I/N] [--resume]
//! [--threads N]`: runs suites (default: the built-in `paper`) and writes, per suite,
//! `DIR/<suite>/{frames,summary}.{parquet,csv}`, `scenarios.csv`, `timings.csv` and
//! `manifest.json` (DESIGN section 7), then the report (`tables/`, `plots/`, `index.html`) of
//! the reports crate. Exit 2 when the input is bad or any method failed.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use datasets::suite::RunMode;
use harness::runner::{self, RunConfig, RunOutcome, Shard};

use crate::Outcome;

/// Flags of `uavflow run`.
#[derive(Args, Debug)]
pub struct RunArgs {
    /// A built-in suite name (`uavflow list suites`) or a suite file; repeatable. Default: paper.
    #[arg(long = "suite", value_name = "NAME|FILE")]
    pub suites: Vec<String>,
    /// Use the suites' [quick] overrides (fewer frames, smaller images).
    #[arg(long, conflicts_with = "full")]
    pub quick: bool,
    /// Use the suites' [full] overrides: the papers' lengths and sizes.
    #[arg(long)]
    pub full: bool,
    /// Output directory.
    #[arg(long, default_value = "results")]
    pub out: PathBuf,
    /// Run only shard I of N (0-based): the work items whose position is I modulo N.
    #[arg(long, value_name = "I/N")]
    pub shard: Option<String>,
    /// Skip scenarios whose results are already stored under the output directory.
    #[arg(long)]
    pub resume: bool,
    /// Worker threads (default: RAYON_NUM_THREADS or the number of cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
}

/// Writes every suite's tables (CSV + Parquet through the reports crate) and, unless this is
/// one shard of a run (the merge reports the whole), the report: tables, plots, `index.html`.
pub fn write_outcome(outcome: &RunOutcome, out: &Path, report: bool) -> Result<()> {
    for suite in &outcome.suites {
        reports::write_results(&suite.dir, &suite.results)
            .with_context(|| format!("writing the results of suite `{}`", suite.results.suite))?;
    }
    if report {
        let summary = reports::build_report(out)
            .with_context(|| format!("building the report of {}", out.display()))?;
        eprintln!("uavflow: report {}", summary.index.display());
    }
    Ok(())
}

/// Prints a one-line summary per suite and the speed figures to stderr.
pub fn print_outcome(outcome: &RunOutcome, out: &Path) {
    for s in &outcome.suites {
        let m = &s.manifest;
        eprintln!(
            "uavflow: {:<15} {:>4} scenarios ({} resumed), {} failures -> {}",
            m.suite,
            m.scenarios_run,
            m.scenarios_resumed,
            m.failures,
            s.dir.display()
        );
    }
    let (render, methods, runner_s): (f64, f64, f64) = outcome.suites.iter().fold((0.0, 0.0, 0.0), |a, s| {
        (
            a.0 + s.manifest.render_s,
            a.1 + s.manifest.methods_s,
            a.2 + s.manifest.runner_s,
        )
    });
    eprintln!(
        "uavflow: wall {:.1} s; summed over scenarios: render {render:.1} s, methods {methods:.1} s, runner {runner_s:.2} s; out {}",
        outcome.wall_s,
        out.display()
    );
}

/// Runs `uavflow run`.
pub fn run(args: &RunArgs) -> Result<Outcome> {
    let shard = args.shard.as_deref().map(str::parse::<Shard>).transpose()?;
    let mode = if args.quick {
        Some(RunMode::Quick)
    } else if args.full {
        Some(RunMode::Full)
    } else {
        None
    };
    let suites = runner::resolve_suites(&args.suites, mode)?;
    let config = RunConfig {
        mode,
        out_dir: args.out.clone(),
        shard,
        resume: args.resume,
        threads: args.threads,
        progress: true,
    };
    let outcome = runner::run(&suites, &config, &runner::Registries)?;
    let writing = std::time::Instant::now();
    write_outcome(&outcome, &args.out, shard.is_none())?;
    print_outcome(&outcome, &args.out);
    eprintln!(
        "uavflow: writing tables and report took {:.2} s",
        writing.elapsed().as_secs_f64()
    );
    if outcome.failures > 0 {
        bail!(
            "{} method run(s) failed; their error rows (status = error) are in summary.csv",
            outcome.failures
        );
    }
    Ok(Outcome::Success)
}
