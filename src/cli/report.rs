//! `uavflow report DIR`: rebuilds tables, plots and `index.html` from saved results. DIR is a
//! suite directory (`DIR/<suite>/` of `uavflow run --out DIR`) or the run directory holding
//! several suites (then `DIR/index.html` links them). Exit 2 when the results are unreadable.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use crate::Outcome;

/// Flags of `uavflow report`.
#[derive(Args, Debug)]
pub struct ReportArgs {
    /// A suite's output directory, or a run directory holding several.
    pub dir: PathBuf,
}

/// Runs `uavflow report`.
pub fn run(args: &ReportArgs) -> Result<Outcome> {
    let summary = reports::build_report(&args.dir)?;
    for s in &summary.suites {
        eprintln!(
            "uavflow: report {:<15} {} tables, {} plot files -> {}",
            s.suite,
            s.tables.len(),
            s.plots.len(),
            s.index.display()
        );
        for n in &s.not_drawn {
            eprintln!("uavflow: report {}: not drawn: {n}", s.suite);
        }
    }
    println!("{}", summary.index.display());
    Ok(Outcome::Success)
}
