//! Times one flow method of the registry on two PNG frames in-process (for profilers and A/B
//! runs of builds): a warm-up call, then the median and the minimum of REPEAT calls on THREADS
//! threads, in milliseconds. Parameters are the method's defaults, or KEY=VALUE as
//! `uavflow flow --param` takes them. With OUT, the last result is written as `uavflow flow`
//! writes it (`.flo` for dense methods, CSV `x,y,u,v,status` for sparse ones), so outputs can
//! be compared byte for byte across versions.
//!
//! `cargo run --release -p uavflow-harness --example flow_timing -- METHOD PREV.png NEXT.png
//! [REPEAT [THREADS [OUT]]] [KEY=VALUE ...]`

use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

use harness::flow::registry::build_flow;
use harness::flow::{FlowMethod, Track};
use harness::params::parse_key_values;

/// The result of one call: a dense method refills one field (`DenseFlow::compute_into`, as
/// `uavflow flow --repeat` does), a sparse one returns its tracks.
enum Output {
    Dense,
    Sparse(Vec<Track>),
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let all: Vec<String> = std::env::args().skip(1).collect();
    // The positional arguments, then the parameters (the first argument with a `=`).
    let split = all.iter().position(|a| a.contains('=')).unwrap_or(all.len());
    let (args, params) = all.split_at(split);
    if args.len() < 3 {
        return Err(
            "usage: flow_timing METHOD PREV.png NEXT.png [REPEAT [THREADS [OUT]]] [KEY=VALUE ...]".into(),
        );
    }
    let prev = datasets::png_io::read_gray(Path::new(&args[1]))?;
    let next = datasets::png_io::read_gray(Path::new(&args[2]))?;
    let repeat: usize = args.get(3).map_or(Ok(20), |s| s.parse())?;
    let threads: usize = args.get(4).map_or(Ok(1), |s| s.parse())?;
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build()?;
    let method = build_flow(&args[0], &parse_key_values(params)?)?;
    let mut field = datasets::flow::FlowField::new(0, 0);
    let mut run = || -> Result<Output, String> {
        match &method {
            FlowMethod::Dense(m) => m.compute_into(&prev, &next, &mut field).map(|()| Output::Dense),
            FlowMethod::Sparse(m) => m.detect_and_track(&prev, &next).map(Output::Sparse),
        }
        .map_err(|e| e.to_string())
    };
    let (median, fastest, last) = pool.install(|| {
        let mut last = run()?;
        let mut times = Vec::with_capacity(repeat);
        for _ in 0..repeat {
            let t = Instant::now();
            last = std::hint::black_box(run()?);
            times.push(t.elapsed().as_secs_f64() * 1e3);
        }
        times.sort_by(f64::total_cmp);
        Ok::<_, String>((
            times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
            times.first().copied().unwrap_or(f64::NAN),
            last,
        ))
    })?;
    let count = match &last {
        Output::Dense => format!("{}x{} vectors", field.width(), field.height()),
        Output::Sparse(t) => format!("{} tracks", t.len()),
    };
    println!(
        "{} {}x{} median {median:.2} ms, min {fastest:.2} ms of {repeat} ({count}, {threads} threads)",
        args[0],
        prev.width(),
        prev.height()
    );
    if let Some(out) = args.get(5) {
        match &last {
            Output::Dense => datasets::flo::write_flo(Path::new(out), &field)?,
            Output::Sparse(tracks) => {
                let mut text = String::from("x,y,u,v,status\n");
                for t in tracks {
                    let (u, v) = t.flow().map_or((0.0, 0.0), |[u, v]| (u, v));
                    writeln!(text, "{},{},{u},{v},{}", t.point[0], t.point[1], t.status.code())?;
                }
                std::fs::write(out, text)?;
            }
        }
    }
    Ok(())
}
