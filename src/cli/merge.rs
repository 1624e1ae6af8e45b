//! `uavflow merge --out DIR SHARD_DIR...`: joins the output directories of `uavflow run
//! --shard I/N` into exactly the tables one whole run would have written (timings aside, which
//! are measured, not computed), then builds the report. Exit 2 when a shard is missing or was run with other settings.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use harness::runner;

use crate::Outcome;

/// Flags of `uavflow merge`.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// Output directory of the merged run.
    #[arg(long)]
    pub out: PathBuf,
    /// The shards' output directories.
    #[arg(required = true, value_name = "SHARD_DIR")]
    pub shards: Vec<PathBuf>,
}

/// Runs `uavflow merge`.
pub fn run(args: &MergeArgs) -> Result<Outcome> {
    let outcome = runner::merge(&args.out, &args.shards)?;
    super::run::write_outcome(&outcome, &args.out, true)?;
    super::run::print_outcome(&outcome, &args.out);
    if outcome.failures > 0 {
        bail!(
            "{} method run(s) failed in the shards; see summary.csv",
            outcome.failures
        );
    }
    Ok(Outcome::Success)
}
