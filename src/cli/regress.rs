//! `uavflow regress --baseline FILE --current DIR [--update]`: the regression gate. Compares
//! the summary metrics under DIR (a suite or a run directory) with the baseline CSV and prints
//! a Markdown table of what improved, stayed within tolerance, regressed or went missing.
//! Exit 1 on any regression or missing row, 2 on bad input; `--update` writes a new baseline
//! from DIR instead (default tolerances: see `reports::gate`).

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use reports::gate;

use crate::Outcome;

/// Flags of `uavflow regress`.
#[derive(Args, Debug)]
pub struct RegressArgs {
    /// The baseline CSV (`suite,scenario,method,metric,value,tolerance,better`).
    #[arg(long)]
    pub baseline: PathBuf,
    /// The run to check: a suite directory or a run directory with several suites.
    #[arg(long)]
    pub current: PathBuf,
    /// Write the baseline from the current results instead of comparing.
    #[arg(long)]
    pub update: bool,
}

/// Runs `uavflow regress`.
pub fn run(args: &RegressArgs) -> Result<Outcome> {
    if args.update {
        let rows = gate::baseline_from(&gate::current_summary(&args.current)?);
        gate::write_baseline(&args.baseline, &rows)?;
        eprintln!(
            "uavflow: wrote {} baseline rows to {}",
            rows.len(),
            args.baseline.display()
        );
        return Ok(Outcome::Success);
    }
    let report = gate::run_gate(&args.baseline, &args.current)?;
    print!("{}", report.to_markdown());
    Ok(if report.passed() {
        Outcome::Success
    } else {
        Outcome::Regression
    })
}
