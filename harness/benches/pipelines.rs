//! Per-frame cost of every seed pipeline on rendered frames (single thread): scale-expansion at
//! the paper's 320x240 (goal: at most 10 ms a frame), the TTC pipelines on a 320x240 wall
//! approach, the speed pipelines on a 640x360 forest. Each iteration pushes one frame into a
//! run that already holds the previous one, so it measures the steady-state cost per frame.

use std::hint::black_box;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use datasets::{Frame, Scenario, SceneKind, Sequence};
use harness::params::parse_key_values;
use harness::pipelines::build_pipeline;

fn frames(scenario: &Scenario) -> (datasets::SequenceInfo, Vec<Frame>) {
    let mut seq = generators::build_sequence(scenario).expect("scene builds");
    let info = seq.info().clone();
    let frames = std::iter::from_fn(|| seq.next_frame())
        .map(|f| f.expect("frame renders"))
        .collect();
    (info, frames)
}

fn bench_pipelines(c: &mut Criterion) {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .expect("thread pool");
    // The trunk from 1.5 m, beside the camera's axis: near enough that many matches grow
    // and go through the template test (the costly case).
    let pole = Scenario {
        frames: 4,
        distance_m: 1.5,
        lateral_offset_m: 0.12,
        ..Scenario::for_scene(SceneKind::Pole)
    };
    let wall = Scenario {
        width: 320,
        height: 240,
        frames: 4,
        distance_m: 1.6,
        ..Scenario::for_scene(SceneKind::Wall)
    };
    let forest = Scenario {
        width: 640,
        height: 360,
        frames: 4,
        ..Scenario::for_scene(SceneKind::Forest)
    };
    let cases: Vec<(&str, &[&str], &Scenario)> = vec![
        ("scale-expansion", &[], &pole),
        ("scale-expansion-ratio", &[], &pole),
        ("ttc-foe", &[], &wall),
        ("ttc-foe-robust", &[], &wall),
        ("ttc-divergence", &[], &wall),
        ("speed-median", &[], &forest),
        ("speed-mean", &[], &forest),
        ("speed-geometric", &[], &forest),
    ];
    let mut group = c.benchmark_group("pipeline_frame");
    group.sample_size(10);
    for (name, params, scenario) in cases {
        let (info, frames) = frames(scenario);
        let params = parse_key_values(&params.iter().map(|s| (*s).to_string()).collect::<Vec<_>>()).unwrap();
        let pipeline = build_pipeline(name, &params).expect("pipeline builds");
        let size = format!("{}x{}", info.intrinsics.width, info.intrinsics.height);
        group.throughput(Throughput::Elements(1));
        group.bench_with_input(BenchmarkId::new(name, &size), &frames, |b, frames| {
            pool.install(|| {
                let mut run = pipeline.start(&info).expect("run starts");
                run.push(&frames[0]).expect("first frame");
                let mut k = 1;
                b.iter(|| {
                    // Alternate frames 1..3 so every push sees a real pair.
                    let out = run.push(black_box(&frames[k])).expect("frame");
                    k = if k + 1 < frames.len() { k + 1 } else { 1 };
                    black_box(out)
                });
            });
        });
    }
    group.finish();
}

criterion_group!(benches, bench_pipelines);
criterion_main!(benches);
