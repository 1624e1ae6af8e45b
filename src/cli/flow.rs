//! `uavflow flow --method NAME [--param KEY=VALUE ...] PREV.png NEXT.png --out FILE
//! [--repeat N] [--warmup N] [--json]`: one flow method on one pair of frames.
//!
//! Dense methods write a Middlebury `.flo` (invalid vectors as 1e10); sparse ones a CSV
//! `x,y,u,v,status` (one row per point detected by the method in PREV; `status` 1 tracked, 0
//! not, `u,v` 0 when not tracked). `--json` prints one object with `method`, `params`, `width`,
//! `height`, `repeat`, `median_ms` and `min_ms` (the method's compute time alone, median and
//! minimum over the repeats; reading and writing files excluded) and the output's `valid`
//! count. A dense method refills one field on every repeat (`DenseFlow::compute_into`).

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use datasets::{FlowField, GrayImage};
use harness::flow::registry::build_flow;
use harness::flow::{FlowMethod, Track};
use harness::params::parse_key_values;

use crate::Outcome;

/// Flags of `uavflow flow`.
#[derive(Args, Debug)]
pub struct FlowArgs {
    /// Method name (see `uavflow list methods`).
    #[arg(long)]
    pub method: String,
    /// A method parameter, KEY=VALUE (repeatable).
    #[arg(long = "param", value_name = "KEY=VALUE")]
    pub params: Vec<String>,
    /// The first frame (8-bit gray or colour PNG).
    pub prev: PathBuf,
    /// The second frame.
    pub next: PathBuf,
    /// Output file: `.flo` for dense methods, CSV for sparse ones.
    #[arg(long)]
    pub out: PathBuf,
    /// Run the method this many times and report the median time.
    #[arg(long, default_value_t = 1)]
    pub repeat: u32,
    /// Untimed calls before the timed ones (a warm process: thread pool, buffer pools, caches).
    #[arg(long, default_value_t = 0)]
    pub warmup: u32,
    /// Print a JSON summary on stdout.
    #[arg(long)]
    pub json: bool,
}

fn read_frame(path: &std::path::Path) -> Result<GrayImage> {
    datasets::png_io::read_gray(path).with_context(|| format!("reading frame {}", path.display()))
}

/// The times of repeated calls, in ms.
struct Timing {
    median_ms: f64,
    min_ms: f64,
}

/// Runs `f` `warmup` times untimed, then `repeat` (at least 1) times; returns its last result
/// and the times of the `repeat` calls.
fn timed<T>(warmup: u32, repeat: u32, mut f: impl FnMut() -> Result<T>) -> Result<(T, Timing)> {
    for _ in 0..warmup {
        drop(f()?);
    }
    let mut times = Vec::with_capacity(repeat as usize);
    let mut last = None;
    for _ in 0..repeat.max(1) {
        // The previous result is dropped before the next call, as a consumer of one pair after
        // another would drop it, so the allocator can hand its memory straight back.
        drop(last.take());
        let t = Instant::now();
        let out = f()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        last = Some(out);
    }
    times.sort_by(f64::total_cmp);
    let n = times.len();
    let median_ms = if n % 2 == 1 {
        times[n / 2]
    } else {
        0.5 * (times[n / 2 - 1] + times[n / 2])
    };
    let timing = Timing {
        median_ms,
        min_ms: times[0],
    };
    Ok((last.expect("repeat >= 1"), timing))
}

fn write_tracks(path: &std::path::Path, tracks: &[Track]) -> Result<()> {
    let mut text = String::from("x,y,u,v,status\n");
    for t in tracks {
        let (u, v) = t.flow().map_or((0.0, 0.0), |[u, v]| (u, v));
        text.push_str(&format!(
            "{},{},{u},{v},{}\n",
            t.point[0],
            t.point[1],
            t.status.code()
        ));
    }
    let mut file = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    file.write_all(text.as_bytes())
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// Runs `uavflow flow`.
pub fn run(args: &FlowArgs) -> Result<Outcome> {
    if args.repeat == 0 {
        bail!("--repeat: must be at least 1");
    }
    let params = parse_key_values(&args.params).context("--param")?;
    let method = build_flow(&args.method, &params)?;
    let prev = read_frame(&args.prev)?;
    let next = read_frame(&args.next)?;
    let (width, height) = prev.dimensions();
    let (valid, timing) = match &method {
        FlowMethod::Dense(m) => {
            // One field, refilled by every call, as a consumer of pair after pair keeps it (and
            // as the OpenCV side of tools/compare_opencv.py passes its previous output back).
            let mut flow = FlowField::new(0, 0);
            let ((), timing) = timed(args.warmup, args.repeat, || {
                Ok(m.compute_into(&prev, &next, &mut flow)?)
            })?;
            datasets::flo::write_flo(&args.out, &flow)
                .with_context(|| format!("writing {}", args.out.display()))?;
            (flow.valid_count(), timing)
        }
        FlowMethod::Sparse(m) => {
            let (tracks, timing) = timed(args.warmup, args.repeat, || Ok(m.detect_and_track(&prev, &next)?))?;
            write_tracks(&args.out, &tracks)?;
            (tracks.iter().filter(|t| t.flow().is_some()).count(), timing)
        }
    };
    if args.json {
        let summary = serde_json::json!({
            "method": method.name(),
            "params": method.params(),
            "width": width,
            "height": height,
            "repeat": args.repeat,
            "warmup": args.warmup,
            "median_ms": timing.median_ms,
            "min_ms": timing.min_ms,
            "threads": rayon::current_num_threads(),
            "valid": valid,
            "out": args.out.display().to_string(),
        });
        println!("{summary}");
    }
    Ok(Outcome::Success)
}

/// `uavflow list methods`: every flow method with every parameter and its default.
pub fn list_methods() {
    for spec in harness::flow::registry::flow_method_specs() {
        println!("{:<24} {:<6} {}", spec.name, spec.kind.name(), spec.summary);
        for p in &spec.params {
            println!("    {:<22} = {:<10} {}", p.name, p.default, p.help);
        }
        if !spec.aliases.is_empty() {
            let aliases: Vec<String> = spec.aliases.iter().map(|(a, n)| format!("{a} -> {n}")).collect();
            println!("    aliases: {}", aliases.join(", "));
        }
    }
}
