//! Rendering benchmarks: one 1280x720 ground frame with its truth (image at 4 samples a pixel,
//! dense flow and depth) in the steady state of the paper's flight (100 m, 25 m/s, 30 Hz),
//! i.e. with the texture cache warm, on a 1-thread and a 2-thread rayon pool.
//!
//! The cold start (building the tiles of the first view) is not in these figures; the
//! amortised cost over a whole 300-frame flight is measured by streaming it with
//! `cargo run --release -p uavflow-generators --example stream_ground -- forest 300 1280x720`.

use std::hint::black_box;

/// The `uavflow` binary's allocator, so the figures are the command line's (with glibc's
/// malloc every frame's buffers come back as fresh pages: see ARCHITECTURE.md, "Speed").
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use datasets::{Scenario, SceneKind};

/// Frames the benchmark cycles through once the cache holds their tiles.
const WARM_FRAMES: usize = 8;

fn ground_frame(c: &mut Criterion) {
    let mut group = c.benchmark_group("ground_frame_with_truth");
    group.sample_size(10);
    for (scene, threads) in [
        (SceneKind::Forest, 1),
        (SceneKind::Forest, 2),
        (SceneKind::City, 1),
        (SceneKind::Water, 1),
    ] {
        let scenario = Scenario {
            frames: 300,
            ..Scenario::for_scene(scene)
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a rayon pool");
        let seq = generators::build_sequence(&scenario).expect("the paper's flight is valid");
        // Warm the cache with the first and last frame of the cycle (their union covers it).
        pool.install(|| {
            black_box(seq.render_frame(0).expect("renders"));
            black_box(seq.render_frame(WARM_FRAMES - 1).expect("renders"));
        });
        let (w, h) = (scenario.width, scenario.height);
        group.throughput(Throughput::Elements((w * h) as u64));
        let id = BenchmarkId::new(
            format!("{}/{threads}_thread", scene.name()),
            format!("{w}x{h}x{}spp", scenario.samples),
        );
        group.bench_with_input(id, &seq, |b, seq| {
            let mut k = 0;
            // As a streaming consumer: each frame's buffers are handed back for the next one.
            let mut spare = None;
            b.iter(|| {
                let frame = pool.install(|| {
                    seq.render_frame_reusing(k % WARM_FRAMES, spare.take())
                        .expect("renders")
                });
                k += 1;
                spare = Some(black_box(frame));
            });
        });
    }
    group.finish();
}

criterion_group!(benches, ground_frame);
criterion_main!(benches);
