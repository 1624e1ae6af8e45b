//! `uavflow estimate --pipeline NAME [--param KEY=VALUE ...] --sequence DIR --out FILE.csv`:
//! one seed pipeline over a sequence directory (rendered by `uavflow render` or recorded), one
//! CSV row per frame: `frame,t_s`, the pipeline's numeric outputs, its text outputs (e.g.
//! `side`), then `reason` (why an estimate is missing, empty when none is). A missing estimate
//! is an empty cell, never NaN or inf. Also `uavflow list pipelines`.

use std::fmt::Write as _;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use datasets::Sequence;
use datasets::seqdir::DirSequence;
use harness::params::parse_key_values;
use harness::pipelines::{Estimate, FrameEstimate, build_pipeline, pipeline_specs};

use crate::Outcome;

/// Flags of `uavflow estimate`.
#[derive(Args, Debug)]
pub struct EstimateArgs {
    /// The pipeline (see `uavflow list pipelines`).
    #[arg(long)]
    pub pipeline: String,
    /// A pipeline parameter, KEY=VALUE (repeatable; `flow=NAME`, `flow.KEY=VALUE` for its flow).
    #[arg(long = "param", value_name = "KEY=VALUE")]
    pub params: Vec<String>,
    /// The sequence directory (frame_NNNN.png, flow_NNNN.flo, truth.json).
    #[arg(long)]
    pub sequence: PathBuf,
    /// The CSV file to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// Runs `uavflow estimate`.
pub fn run(args: &EstimateArgs) -> Result<Outcome> {
    let params = parse_key_values(&args.params).context("--param")?;
    let pipeline = build_pipeline(&args.pipeline, &params).context("--pipeline")?;
    let mut sequence = DirSequence::open(&args.sequence)
        .with_context(|| format!("--sequence {}", args.sequence.display()))?;
    let info = sequence.info().clone();
    let mut run = pipeline
        .start(&info)
        .with_context(|| format!("--sequence {}", args.sequence.display()))?;
    let columns = pipeline.columns();
    let labels: Vec<&'static str> = pipeline_specs()
        .into_iter()
        .find(|s| s.name == pipeline.name())
        .map(|s| s.labels)
        .unwrap_or_default();

    let mut csv = String::new();
    csv.push_str("frame,t_s");
    for c in columns.iter().chain(&labels) {
        write!(csv, ",{c}")?;
    }
    csv.push_str(",reason\n");
    let mut index = 0usize;
    while let Some(frame) = sequence.next_frame() {
        let frame = frame.with_context(|| format!("--sequence {}", args.sequence.display()))?;
        let (k, t_s) = (frame.truth.index, frame.truth.t_s);
        let estimate = run
            .push(&frame)
            .with_context(|| format!("{}: frame {k}", args.sequence.display()))?;
        write_row(&mut csv, k, t_s, estimate.as_ref(), columns.len(), &labels)?;
        index += 1;
    }
    if index < 2 {
        bail!(
            "--sequence {}: {index} frame(s) read; at least 2 are needed",
            args.sequence.display()
        );
    }
    write_file(&args.out, &csv)?;
    Ok(Outcome::Success)
}

fn write_row(
    csv: &mut String,
    frame: usize,
    t_s: f64,
    estimate: Option<&FrameEstimate>,
    numeric: usize,
    labels: &[&str],
) -> Result<()> {
    write!(csv, "{frame},{}", format_number(t_s))?;
    let mut reasons: Vec<String> = Vec::new();
    match estimate {
        None => {
            for _ in 0..numeric + labels.len() {
                csv.push(',');
            }
            reasons.push("no estimate yet (the pipeline is filling its frame buffer)".into());
        }
        Some(e) => {
            for v in &e.values {
                csv.push(',');
                match v {
                    Estimate::Value(x) if x.is_finite() => csv.push_str(&format_number(*x)),
                    Estimate::Value(_) => reasons.push("a non-finite value was dropped".into()),
                    Estimate::Missing(r) => {
                        if !reasons.contains(r) {
                            reasons.push(r.clone());
                        }
                    }
                }
            }
            for label in labels {
                csv.push(',');
                if let Some((_, text)) = e.labels.iter().find(|(name, _)| name == label) {
                    csv.push_str(&quote(text));
                }
            }
        }
    }
    writeln!(csv, ",{}", quote(&reasons.join("; ")))?;
    Ok(())
}

/// Shortest round-trip text of a finite number.
fn format_number(x: f64) -> String {
    format!("{x}")
}

/// CSV quoting when a field needs it.
fn quote(text: &str) -> String {
    if text.contains([',', '"', '\n']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(parent) = path.parent()
        && !parent.as_os_str().is_empty()
    {
        std::fs::create_dir_all(parent).with_context(|| format!("--out {}", parent.display()))?;
    }
    let mut f = std::fs::File::create(path).with_context(|| format!("--out {}", path.display()))?;
    f.write_all(text.as_bytes())
        .with_context(|| format!("--out {}", path.display()))?;
    Ok(())
}

/// Prints every pipeline with its columns and parameters (`uavflow list pipelines`).
pub fn list_pipelines() {
    for spec in pipeline_specs() {
        println!("{:<22} {}", spec.name, spec.summary);
        let mut cols = spec.columns.join(",");
        for l in &spec.labels {
            cols.push(',');
            cols.push_str(l);
        }
        println!("{:<22} columns: frame,t_s,{cols},reason", "");
        for p in &spec.params {
            let assignment = format!("{}={}", p.name, p.default);
            println!("{:<24} --param {assignment:<28} {}", "", p.help);
        }
    }
}
