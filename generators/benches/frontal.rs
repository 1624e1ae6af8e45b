//! Frontal rendering speed: one 640x480 frame of the `trees` scene (about 20 visible trunks)
//! at 4 samples a pixel, with its truth (depth, flow with occlusion re-tracing, TTC, id mask,
//! per-obstacle truth), on a one-thread rayon pool. Goal (issue 3): at most 15 ms. The
//! texture tiles persist in the scene across frames, so `frame_with_truth` is the steady state of
//! a sequence and `frame_with_truth_cold_textures` its first frame. `frame_with_truth` is a
//! streamed consumer's frame: each frame is handed back and the next fills its image and truth
//! buffers (`SceneSequence::render_frame_reusing`, as `Sequence::recycle` does) with every value
//! computed and written; `frame_with_truth_new_buffers` allocates (zeroed) buffers every frame.

/// The `uavflow` binary's allocator, so the figures are the command line's (with glibc's
/// malloc every frame's buffers come back as fresh pages: see ARCHITECTURE.md, "Speed").
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use std::hint::black_box;

use criterion::{BatchSize, BenchmarkId, Criterion, Throughput, criterion_group};
use datasets::{Scenario, SceneKind};
use generators::build_sequence;

/// The default `trees` layout at 2 trunks per 100 m^2 shows about 20 trunks (printed below).
fn trees_scenario() -> Scenario {
    let mut s = Scenario {
        width: 640,
        height: 480,
        samples: 4,
        frames: 2,
        ..Scenario::for_scene(SceneKind::Trees)
    };
    s.trees.density_per_100m2 = 2.0;
    s
}

fn bench_trees(c: &mut Criterion) {
    let s = trees_scenario();
    let seq = build_sequence(&s).expect("the trees scenario builds");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("a one-thread pool");
    let probe = seq.render_frame(0).expect("frame 0 renders");
    let mut visible: Vec<u16> = probe
        .pair
        .as_ref()
        .and_then(|p| p.obstacle_ids.clone())
        .unwrap_or_default();
    visible.sort_unstable();
    visible.dedup();
    eprintln!(
        "trees 640x480: {} visible trunks",
        visible.iter().filter(|&&i| i > 0).count()
    );
    let mut group = c.benchmark_group("frontal_trees_1thread");
    group.throughput(Throughput::Elements((s.width * s.height) as u64));
    let size = format!("{}x{}x{}spp", s.width, s.height, s.samples);
    group.bench_with_input(BenchmarkId::new("frame_with_truth", &size), &seq, |b, seq| {
        // As a streaming consumer: each frame's buffers are handed back for the next one.
        let mut spare = None;
        b.iter(|| {
            let frame = pool.install(|| {
                seq.render_frame_reusing(black_box(0), spare.take())
                    .expect("renders")
            });
            spare = Some(black_box(frame));
        });
    });
    group.bench_with_input(
        BenchmarkId::new("frame_with_truth_new_buffers", &size),
        &seq,
        |b, seq| {
            b.iter(|| pool.install(|| black_box(seq.render_frame(black_box(0)).expect("renders"))));
        },
    );
    group.bench_with_input(BenchmarkId::new("image_only", &size), &seq, |b, seq| {
        b.iter(|| pool.install(|| black_box(seq.render_exposure(black_box(0)))));
    });
    // The scene's texture tiles are cached across frames; a fresh sequence builds them all,
    // the cost of a sequence's first frame.
    group.bench_with_input(
        BenchmarkId::new("frame_with_truth_cold_textures", &size),
        &s,
        |b, s| {
            b.iter_batched(
                || build_sequence(s).expect("the trees scenario builds"),
                |seq| pool.install(|| black_box(seq.render_frame(0).expect("renders"))),
                BatchSize::LargeInput,
            );
        },
    );
    group.finish();
}

criterion_group!(benches, bench_trees);

/// `FRONTAL_PROFILE_FRAMES=n` renders n warm frames with truth (after one cold frame) on one
/// thread and exits, for instruction counting: `valgrind --tool=callgrind
/// --toggle-collect='*warm_frames*'` counts only the warm frames. With `FRONTAL_PROFILE_IMAGE`
/// set the warm frames are images only; otherwise each is rendered into the last one's buffers
/// (`frame_with_truth`).
fn main() {
    if let Some(n) = std::env::var("FRONTAL_PROFILE_FRAMES")
        .ok()
        .and_then(|v| v.parse::<usize>().ok())
    {
        let seq = build_sequence(&trees_scenario()).expect("the trees scenario builds");
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("a one-thread pool");
        pool.install(|| {
            black_box(seq.render_frame(0).expect("renders"));
            warm_frames(&seq, n);
        });
        return;
    }
    benches();
    Criterion::default().configure_from_args().final_summary();
}

#[inline(never)]
fn warm_frames(seq: &generators::SceneSequence, n: usize) {
    let image_only = std::env::var_os("FRONTAL_PROFILE_IMAGE").is_some();
    let mut spare = None;
    for _ in 0..n {
        if image_only {
            black_box(seq.render_exposure(black_box(0)));
        } else {
            let frame = seq
                .render_frame_reusing(black_box(0), spare.take())
                .expect("renders");
            spare = Some(black_box(frame));
        }
    }
}
