//! Criterion benches of the flow methods at 640x480 and 1280x720, on 1 and 2 threads: the dense
//! methods here, and Lucas-Kanade and DIS from `common::bench_trackers` (also the whole of
//! `benches/flow_tracking.rs`), so `--bench flow -- 'lucas|dis'` selects those two.
//!
//! The frames are a deterministic band-limited texture and the same texture translated by
//! (1.3, -0.7) px, so every method does its full work (no early exits on flat input).
//! Run: `cargo bench -p uavflow-harness --bench flow -- --warm-up-time 1 --measurement-time 3`.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use harness::flow::registry::build_dense;
use harness::params::ParamMap;

mod common;
use common::{bench_trackers, frame};

fn bench_methods(c: &mut Criterion) {
    let methods = [
        "farneback",
        "horn-schunck",
        "horn-schunck-pyramidal",
        "block-matching",
    ];
    for (w, h) in [(640usize, 480usize), (1280, 720)] {
        let prev = frame(w, h, 0.0, 0.0);
        let next = frame(w, h, 1.3, -0.7);
        for name in methods {
            let method = build_dense(name, &ParamMap::new()).expect("registered with defaults");
            let mut group = c.benchmark_group(name);
            group.sample_size(10);
            group.throughput(Throughput::Elements((w * h) as u64));
            for threads in [1usize, 2] {
                let pool = rayon::ThreadPoolBuilder::new()
                    .num_threads(threads)
                    .build()
                    .expect("thread pool");
                group.bench_with_input(
                    BenchmarkId::new(format!("{threads}t"), format!("{w}x{h}")),
                    &(&prev, &next),
                    |b, (p, n)| b.iter(|| pool.install(|| black_box(method.compute(p, n).expect("flow")))),
                );
            }
            group.finish();
        }
        // Streaming Farneback: one polynomial expansion per frame.
        let fb = build_dense("farneback", &ParamMap::new()).expect("farneback");
        let mut group = c.benchmark_group("farneback-stream");
        group.sample_size(10);
        group.throughput(Throughput::Elements((w * h) as u64));
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .expect("pool");
        group.bench_function(BenchmarkId::new("1t", format!("{w}x{h}")), |b| {
            let mut stream = fb.stream();
            stream.push(&prev).expect("first frame");
            let mut flip = false;
            b.iter(|| {
                flip = !flip;
                let f = if flip { &next } else { &prev };
                pool.install(|| black_box(stream.push(f).expect("flow")))
            });
        });
        group.finish();
    }
}

criterion_group!(benches, bench_methods, bench_trackers);
criterion_main!(benches);
