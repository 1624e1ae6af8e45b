use harness::flow::dis::{Dis, DisParams, DisPreset};
use harness::flow::DenseFlow;
#[test]
fn sweep() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    for scene in ["wall"] {
        let prev = datasets::png_io::read_gray(&dir.join(format!("{scene}/frame_0000.png"))).unwrap();
        let next = datasets::png_io::read_gray(&dir.join(format!("{scene}/frame_0001.png"))).unwrap();
        let truth = datasets::flo::read_flo(&dir.join(format!("{scene}/flow_0000.flo"))).unwrap();
        for (alpha, delta, gamma) in [(20.0, 5.0, 10.0)] {
            let mut p = DisParams::preset(DisPreset::Medium);
            p.alpha = alpha; let _ = p.variational_refinement_iterations; p.delta = delta; p.gamma = gamma;
            let flow = Dis::new(p).compute(&prev, &next).unwrap();
            let (mut s, mut n) = (0.0, 0);
            for (x, y, tu, tv) in truth.iter_valid() { let (u, v) = flow.get(x, y).unwrap(); s += f64::from(u - tu).hypot(f64::from(v - tv)); n += 1; }
            eprintln!("{scene} a{alpha} d{delta} g{gamma}: {}", s / n as f64);
        }
    }
}
