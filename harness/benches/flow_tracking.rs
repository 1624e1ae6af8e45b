//! Criterion benches of the trackers at 640x480 and 1280x720, on 1 and 2 threads:
//! Lucas-Kanade with Shi-Tomasi (detection + tracking of up to 500 corners, window 21, OpenCV's
//! default 3 as max level) and DIS (presets ultrafast, fast, medium).
//!
//! The frames are the same deterministic texture as `benches/flow.rs` and
//! `tools/opencv_tracking_reference.py` (which times OpenCV on them), the second translated by
//! (1.3, -0.7) px. Run:
//! `cargo bench -p uavflow-harness --bench flow_tracking -- --warm-up-time 1 --measurement-time 3`.

use criterion::{criterion_group, criterion_main};

mod common;
use common::bench_trackers;

criterion_group!(benches, bench_trackers);
criterion_main!(benches);
