//! The `uavflow` command line: render scenes with truth, run flow methods and pipelines,
//! run suites, build reports and gate regressions.
//!
//! Exit codes: 0 success, 1 regression found, 2 bad input or a failed run. Errors go to
//! stderr and name the file, field or parameter at fault.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

mod cli;

/// mimalloc keeps freed pages for reuse, where glibc's malloc hands the frame-sized buffers that
/// rayon workers allocate back to the OS after every call (measured: 380k page faults in 200
/// Lucas-Kanade calls on 2 threads, a third of the time).
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

/// Evaluation and benchmarking harness for optical-flow perception on small UAVs.
#[derive(Parser)]
#[command(name = "uavflow", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a scene to frames, truth flow and truth.json.
    Render(Box<cli::render::RenderArgs>),
    /// List scenes, methods, pipelines or suites.
    List(cli::list::ListArgs),
    /// Run one flow method on one pair of frames.
    Flow(Box<cli::flow::FlowArgs>),
    /// Run suites (default: the papers' suites) and write frames, summary, timings, manifest.
    Run(Box<cli::run::RunArgs>),
    /// Join the output directories of sharded runs into one.
    Merge(cli::merge::MergeArgs),
    /// Run a seed pipeline over a sequence directory, one CSV row per frame.
    Estimate(Box<cli::estimate::EstimateArgs>),
    /// Rebuild tables, plots and index.html from saved results.
    Report(cli::report::ReportArgs),
    /// Compare a run's summary metrics with a baseline (exit 1 on a regression).
    Regress(cli::regress::RegressArgs),
}

/// What a subcommand reports besides an error.
pub enum Outcome {
    /// Success (exit 0).
    Success,
    /// A regression was found (exit 1).
    Regression,
}

/// Ends the process quietly when stdout is closed early (`uavflow list methods | head`):
/// `println!` panics on a broken pipe, and a reader that stopped reading is not an error.
fn exit_quietly_on_broken_pipe() {
    let default_hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(move |info| {
        let payload = info.payload();
        let message = payload
            .downcast_ref::<String>()
            .map(String::as_str)
            .or_else(|| payload.downcast_ref::<&str>().copied())
            .unwrap_or("");
        if message.contains("failed printing to stdout") && message.contains("Broken pipe") {
            std::process::exit(0);
        }
        default_hook(info);
    }));
}

fn main() -> ExitCode {
    exit_quietly_on_broken_pipe();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Render(args) => cli::render::run(&args),
        Command::List(args) => cli::list::run(&args),
        Command::Flow(args) => cli::flow::run(&args),
        Command::Run(args) => cli::run::run(&args),
        Command::Merge(args) => cli::merge::run(&args),
        Command::Estimate(args) => cli::estimate::run(&args),
        Command::Report(args) => cli::report::run(&args),
        Command::Regress(args) => cli::regress::run(&args),
    };
    match result {
        Ok(Outcome::Success) => ExitCode::SUCCESS,
        Ok(Outcome::Regression) => ExitCode::from(1),
        Err(e) => {
            eprintln!("uavflow: error: {e:#}");
            ExitCode::from(2)
        }
    }
}
