//! Frames and bench bodies shared by the flow benches.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput};
use datasets::GrayImage;
use harness::flow::dis::{Dis, DisParams, DisPreset};
use harness::flow::lucas_kanade::LucasKanade;
use harness::flow::{DenseFlow, SparseFlow};

/// A textured frame: a sum of sinusoids at several scales, translated by (dx, dy).
pub fn frame(w: usize, h: usize, dx: f64, dy: f64) -> GrayImage {
    GrayImage::from_fn(w, h, |x, y| {
        let (x, y) = (x as f64 - dx, y as f64 - dy);
        let v = 128.0
            + 40.0 * (x * 0.23 + 0.4).sin() * (y * 0.19).cos()
            + 30.0 * (0.051 * x - 0.037 * y).sin()
            + 20.0 * (0.61 * x + 0.17 * y + 1.0).cos()
            + 15.0 * (0.013 * x * y.sqrt()).sin();
        v.round().clamp(0.0, 255.0) as u8
    })
}

/// Lucas-Kanade with Shi-Tomasi (detection + tracking of up to 500 corners, window 21, OpenCV's
/// default 3 as max level) and DIS (presets ultrafast, fast, medium) at 640x480 and 1280x720 on
/// 1 and 2 threads; groups `lucas-kanade/detect_and_track` and `dis/<preset>`.
pub fn bench_trackers(c: &mut Criterion) {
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
