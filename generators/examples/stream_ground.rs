//! Streams a ground-plane flight without writing it, for timing and peak-memory measurements:
//! `stream_ground SCENE FRAMES WIDTHxHEIGHT [SEED] [FIRST_PNG]`. Prints the mean wall time per
//! frame (image and truth), the process CPU time per frame (on a shared machine the wall time
//! includes waiting for a core; run with `RAYON_NUM_THREADS=1` for the single-thread figure) and,
//! when FIRST_PNG is given, writes frame 0 there. Then it times a warm frame: the image alone
//! and the truth alone, into the buffers of the one before as in the stream (wall and CPU, mean
//! of 10 after one untimed call). With `WARM_ONLY=1` in
//! the environment it skips the flight and times only the warm frame (for profiling the
//! renderer under callgrind).

use std::time::Instant;

/// The `uavflow` binary's allocator, so the figures are the command line's (with glibc's
/// malloc every frame's buffers come back as fresh pages: see ARCHITECTURE.md, "Speed").
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use datasets::{Scenario, SceneKind, Sequence};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().collect();
    let scene: SceneKind = args.get(1).map_or("forest", String::as_str).parse()?;
    let frames: usize = args.get(2).map_or(Ok(300), |s| s.parse())?;
    let (width, height) = args
        .get(3)
        .and_then(|s| s.split_once('x'))
        .map_or(Ok((1280, 720)), |(w, h)| {
            Ok::<_, std::num::ParseIntError>((w.parse()?, h.parse()?))
        })?;
    let seed: u64 = args.get(4).map_or(Ok(1), |s| s.parse())?;
    let scenario = Scenario {
        width,
        height,
        frames,
        seed,
        ..Scenario::for_scene(scene)
    };
    let mut seq = generators::build_sequence(&scenario)?;
    let warm_only = std::env::var_os("WARM_ONLY").is_some();
    let start = Instant::now();
    let cpu_start = process_cpu_seconds();
    let mut n = 0;
    while let Some(frame) = if warm_only { None } else { seq.next_frame() } {
        let frame = frame?;
        if n == 0
            && let Some(path) = args.get(5)
        {
            datasets::png_io::write_gray_png(std::path::Path::new(path), &frame.image)?;
        }
        n += 1;
        // As a consumer done with a frame: its buffers go back to the stream for the next.
        seq.recycle(frame);
    }
    let ms = start.elapsed().as_secs_f64() * 1e3 / n.max(1) as f64;
    let cpu = match (cpu_start, process_cpu_seconds()) {
        (Some(a), Some(b)) => format!(", {:.1} ms CPU per frame", (b - a) * 1e3 / n as f64),
        _ => String::new(),
    };
    println!("{scene} {width}x{height}: {n} frames, {ms:.1} ms per frame (image + truth){cpu}");
    // The split of a warm frame: image alone, then truth alone (frame 1 again, cache warm).
    let seq = generators::build_sequence(&scenario)?;
    let cam = seq.sequence_info().intrinsics;
    let pose = seq.pose_of_frame(1).1;
    let next = seq.pose_of_frame(2).1;
    let mut img = datasets::ImageF32::new(width, height);
    seq.scene().render(&cam, &pose, scenario.samples, &mut img);
    let repeats = 10;
    let cpu_warm = process_cpu_seconds();
    let t = Instant::now();
    for _ in 0..repeats {
        seq.scene().render(&cam, &pose, scenario.samples, &mut img);
    }
    let render_ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(repeats);
    let render_cpu = match (cpu_warm, process_cpu_seconds()) {
        (Some(a), Some(b)) => format!(" ({:.1} ms CPU)", (b - a) * 1e3 / f64::from(repeats)),
        _ => String::new(),
    };
    // Each truth is written into the buffers of the one before, as the stream does (a fresh
    // allocation each time would add zeroing and page faults the flight does not have).
    let mut truth = generators::ground::ground_truth(&cam, &pose, &next);
    let cpu_truth = process_cpu_seconds();
    let t = Instant::now();
    for _ in 0..repeats {
        truth = generators::ground::ground_truth_into(&cam, &pose, &next, Some(truth));
    }
    let valid = truth.flow.valid_count();
    let truth_ms = t.elapsed().as_secs_f64() * 1e3 / f64::from(repeats);
    let truth_cpu = match (cpu_truth, process_cpu_seconds()) {
        (Some(a), Some(b)) => format!(" ({:.1} ms CPU)", (b - a) * 1e3 / f64::from(repeats)),
        _ => String::new(),
    };
    println!(
        "warm frame: image {render_ms:.1} ms{render_cpu}, truth {truth_ms:.1} ms{truth_cpu} ({valid} valid)"
    );
    Ok(())
}

/// CPU time of this process so far, seconds (Linux): the sum over its threads of the time
/// each has run, from `/proc/self/task/*/schedstat` (nanoseconds), else user + system time
/// from `/proc/self/stat` (clock ticks, taken as the usual 100 Hz); `None` elsewhere.
fn process_cpu_seconds() -> Option<f64> {
    let from_tasks = || -> Option<f64> {
        let mut total_ns = 0u64;
        for task in std::fs::read_dir("/proc/self/task").ok()? {
            let stat = std::fs::read_to_string(task.ok()?.path().join("schedstat")).ok()?;
            total_ns += stat.split_whitespace().next()?.parse::<u64>().ok()?;
        }
        Some(total_ns as f64 * 1e-9)
    };
    from_tasks().or_else(|| {
        let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
        // Fields after the parenthesised command name; utime and stime are fields 14 and 15.
        let rest = stat.rsplit_once(')')?.1;
        let fields: Vec<&str> = rest.split_whitespace().collect();
        let utime: f64 = fields.get(11)?.parse().ok()?;
        let stime: f64 = fields.get(12)?.parse().ok()?;
        Some((utime + stime) / 100.0)
    })
}
