//! Criterion benches of the trackers at 640x480 and 1280x720, on 1 and 2 threads:
//! Lucas-Kanade with Shi-Tomasi (detection + tracking of up to 500 corners, window 21, OpenCV's
//! default 3 as max level) and DIS (presets ultrafast, fast, medium).
//!
//! The frames are the same deterministic texture as `benches/flow.rs` and
//! `tools/opencv_tracking_reference.py` (which times OpenCV on them), the second translated by
//! (1.3, -0.7) px. Run:
//! `cargo bench -p uavflow-harness --bench flow_tracking -- --warm-up-time 1 --measurement-time 3`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use harness::flow::dis::{Dis, DisParams, DisPreset};
use harness::flow::lucas_kanade::LucasKanade;
use harness::flow::{DenseFlow, SparseFlow};

mod common;
use common::frame;

fn bench_trackers(c: &mut Criterion) {
    let lk = LucasKanade::default();
    let dis: Vec<(&str, Dis)> = [DisPreset::UltraFast, DisPreset::Fast, DisPreset::Medium]
        .into_iter()
        .map(|p| (p.name(), Dis::new(DisParams::preset(p))))
        .collect();
    for (w, h) in [(640usize, 480usize), (1280, 720)] {
        let prev = frame(w, h, 0.0, 0.0);
        let next = frame(w, h, 1.3, -0.7);
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("thread pool");
            let id = BenchmarkId::new(format!("{threads}t"), format!("{w}x{h}"));
            let mut group = c.benchmark_group("lucas-kanade/detect_and_track");
            group.sample_size(20);
            group.throughput(Throughput::Elements((w * h) as u64));
            group.bench_with_input(id.clone(), &(&prev, &next), |b, (p, n)| {
                b.iter(|| pool.install(|| black_box(lk.detect_and_track(p, n).expect("tracks"))));
            });
            group.finish();
            for (name, method) in &dis {
                let mut group = c.benchmark_group(format!("dis/{name}"));
                group.sample_size(20);
                group.throughput(Throughput::Elements((w * h) as u64));
                group.bench_with_input(id.clone(), &(&prev, &next), |b, (p, n)| {
                    b.iter(|| pool.install(|| black_box(method.compute(p, n).expect("flow"))));
                });
                group.finish();
            }
        }
    }
}

criterion_group!(benches, bench_trackers);
criterion_main!(benches);
