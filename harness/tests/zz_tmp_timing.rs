use datasets::GrayImage;
use harness::flow::dis::{Dis, DisParams, DisPreset};
use std::time::Instant;
fn frame(w: usize, h: usize, dx: f64, dy: f64) -> GrayImage {
    GrayImage::from_fn(w, h, |x, y| {
        let (x, y) = (x as f64 - dx, y as f64 - dy);
        let v = 128.0 + 40.0 * (x * 0.23 + 0.4).sin() * (y * 0.19).cos() + 30.0 * (0.051 * x - 0.037 * y).sin()
            + 20.0 * (0.61 * x + 0.17 * y + 1.0).cos() + 15.0 * (0.013 * x * y.sqrt()).sin();
        v.round().clamp(0.0, 255.0) as u8
    })
}
#[test]
fn timing() {
    let a = frame(640, 480, 0.0, 0.0);
    let b = frame(640, 480, 1.3, -0.7);
    rayon::ThreadPoolBuilder::new().num_threads(1).build().unwrap().install(|| {
    for var in [0, 5] {
        let mut p = DisParams::preset(DisPreset::Fast);
        p.variational_refinement_iterations = var;
        let d = Dis::new(p);
        for _ in 0..3 {
            let t = Instant::now();
            let fa = d.frame_data(&a).unwrap();
            let fb = d.frame_data(&b).unwrap();
            let t1 = t.elapsed();
            let _f = d.flow_between(&fa, &fb).unwrap();
            eprintln!("var {var}: frames {:?} flow {:?}", t1, t.elapsed() - t1);
        }
    }
    });
}
