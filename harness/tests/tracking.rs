//! Accuracy, robustness, streaming and determinism tests of the trackers: pyramidal
//! Lucas-Kanade (with Shi-Tomasi corners) and DIS, on analytic band-limited textures whose exact
//! motion is known (a translation, a zoom), and against OpenCV's EPE on the committed fixtures
//! when they are present.

use datasets::{FlowField, GrayImage};
use harness::MethodError;
use harness::flow::dis::{Dis, DisParams, DisPreset};
use harness::flow::lucas_kanade::LucasKanade;
use harness::flow::registry::build_flow;
use harness::flow::{DenseFlow, SparseFlow, TrackStatus};
use harness::params::parse_key_values;

/// A smooth band-limited pattern: a sum of sinusoids with periods of 9 to 40 pixels, evaluated
/// at the real position (x, y), so a moved frame is the exact same function moved.
fn pattern(x: f64, y: f64) -> f64 {
    const WAVES: [(f64, f64, f64, f64); 6] = [
        (0.21, 0.05, 0.3, 30.0),
        (-0.07, 0.19, 1.1, 28.0),
        (0.13, -0.16, 2.0, 22.0),
        (0.45, 0.31, 0.7, 12.0),
        (-0.38, 0.52, 2.9, 10.0),
        (0.6, -0.2, 1.7, 8.0),
    ];
    128.0
        + WAVES
            .iter()
            .map(|&(fx, fy, ph, a)| a * (fx * x + fy * y + ph).sin())
            .sum::<f64>()
}

/// The pattern slowed down by `k` (frequencies times `k`): DIS's fast presets work at a quarter
/// of the resolution, where the full pattern's highest waves (0.6 rad/px) would alias.
fn smooth_translated(w: usize, h: usize, k: f64, du: f64, dv: f64) -> (GrayImage, GrayImage) {
    (
        render(w, h, |x, y| (k * x, k * y)),
        render(w, h, |x, y| (k * (x - du), k * (y - dv))),
    )
}

/// A frame whose pixel (x, y) shows the pattern at `map(x, y)`.
fn render(w: usize, h: usize, map: impl Fn(f64, f64) -> (f64, f64)) -> GrayImage {
    GrayImage::from_fn(w, h, |x, y| {
        let (sx, sy) = map(x as f64, y as f64);
        pattern(sx, sy).round().clamp(0.0, 255.0) as u8
    })
}

/// Frame 1 and frame 2 = frame 1 moved by (du, dv): I2(x) = I1(x - d).
fn translated(w: usize, h: usize, du: f64, dv: f64) -> (GrayImage, GrayImage) {
    (render(w, h, |x, y| (x, y)), render(w, h, |x, y| (x - du, y - dv)))
}

/// Frame 2 = frame 1 zoomed by `s` about the centre c: I2(x) = I1(c + (x - c) / s).
fn zoomed(w: usize, h: usize, s: f64) -> (GrayImage, GrayImage, [f64; 2]) {
    let c = [(w as f64 - 1.0) / 2.0, (h as f64 - 1.0) / 2.0];
    let a = render(w, h, |x, y| (x, y));
    let b = render(w, h, |x, y| (c[0] + (x - c[0]) / s, c[1] + (y - c[1]) / s));
    (a, b, c)
}

fn lk(params: &[&str]) -> LucasKanade {
    let items: Vec<String> = params.iter().map(|s| s.to_string()).collect();
    LucasKanade::from_params(&parse_key_values(&items).unwrap()).unwrap()
}

/// Mean end-point error of a flow field against a function, over pixels `margin` from the edge.
fn mean_epe(flow: &FlowField, margin: usize, truth: impl Fn(usize, usize) -> (f64, f64)) -> f64 {
    let (w, h) = flow.dimensions();
    let mut sum = 0.0;
    let mut n = 0usize;
    for y in margin..h - margin {
        for x in margin..w - margin {
            let (u, v) = flow.get(x, y).expect("valid flow");
            assert!(u.is_finite() && v.is_finite());
            let (tu, tv) = truth(x, y);
            sum += (f64::from(u) - tu).hypot(f64::from(v) - tv);
            n += 1;
        }
    }
    sum / n as f64
}

#[test]
fn lk_zero_motion_gives_zero_flow() {
    let (a, _) = translated(120, 100, 0.0, 0.0);
    let m = lk(&[]);
    let tracks = m.detect_and_track(&a, &a).unwrap();
    assert!(tracks.len() > 20, "{} corners", tracks.len());
    for t in &tracks {
        assert_eq!(t.status, TrackStatus::Tracked);
        assert_eq!(t.flow(), Some([0.0, 0.0]));
    }
}

#[test]
fn lk_recovers_a_subpixel_translation() {
    let (a, b) = translated(160, 120, 0.3, -0.2);
    let m = lk(&["quality_level=0.01"]);
    let tracks = m.detect_and_track(&a, &b).unwrap();
    let tracked: Vec<_> = tracks.iter().filter_map(|t| t.flow()).collect();
    assert!(
        tracked.len() > 50 && tracked.len() == tracks.len(),
        "{}/{}",
        tracked.len(),
        tracks.len()
    );
    let errors: Vec<f64> = tracked
        .iter()
        .map(|f| (f64::from(f[0]) - 0.3).hypot(f64::from(f[1]) + 0.2))
        .collect();
    let mean = errors.iter().sum::<f64>() / errors.len() as f64;
    let max = errors.iter().copied().fold(0.0, f64::max);
    assert!(mean < 0.05 && max < 0.1, "mean {mean}, max {max}");
}

#[test]
fn lk_recovers_a_large_translation_through_the_pyramid() {
    let (a, b) = translated(200, 160, 11.4, -7.7);
    let m = lk(&["quality_level=0.05"]);
    let points: Vec<[f32; 2]> = m
        .detect(&a)
        .unwrap()
        .into_iter()
        .filter(|p| p[0] > 30.0 && p[1] > 30.0 && p[0] < 170.0 && p[1] < 130.0)
        .collect();
    let tracks = m.track(&a, &b, &points).unwrap();
    for t in &tracks {
        let f = t.flow().expect("tracked");
        assert!((f[0] - 11.4).abs() < 0.1 && (f[1] + 7.7).abs() < 0.1, "{f:?}");
    }
}

#[test]
fn lk_recovers_a_zoom() {
    // A 2% zoom: up to 1.6 px at the edge. LK's model is a translation, so the window's own
    // deformation (0.2 px across 21 px) biases some points; most are within 0.05 px.
    let s = 1.02;
    let (a, b, c) = zoomed(160, 160, s);
    let m = lk(&["quality_level=0.01"]);
    let tracks = m.detect_and_track(&a, &b).unwrap();
    let mut errors: Vec<f64> = tracks
        .iter()
        .map(|t| {
            let f = t.flow().expect("tracked");
            let want = [
                (s - 1.0) * (f64::from(t.point[0]) - c[0]),
                (s - 1.0) * (f64::from(t.point[1]) - c[1]),
            ];
            (f64::from(f[0]) - want[0]).hypot(f64::from(f[1]) - want[1])
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    let n = errors.len();
    assert!(n > 100, "{n}");
    let (median, p90) = (errors[n / 2], errors[n * 9 / 10]);
    assert!(median < 0.05 && p90 < 0.15, "median {median}, p90 {p90}");
}

#[test]
fn lk_uniform_images_lose_points_and_never_give_nan() {
    let flat = GrayImage::filled(64, 64, 120);
    let m = lk(&[]);
    assert!(m.detect(&flat).unwrap().is_empty());
    let tracks = m.track(&flat, &flat, &[[32.0, 32.0], [10.5, 40.25]]).unwrap();
    for t in tracks {
        assert_eq!(t.status, TrackStatus::Lost);
        assert_eq!(t.next, t.point);
        assert!(t.error.is_finite());
    }
}

#[test]
fn lk_points_outside_are_out_of_view_and_fb_rejects_mismatches() {
    let (a, b) = translated(96, 96, 0.3, -0.2);
    let m = lk(&["fb_threshold=0.5"]);
    let t = m
        .track(&a, &b, &[[-40.0, 10.0], [48.0, 48.0], [500.0, 20.0]])
        .unwrap();
    assert_eq!(t[0].status, TrackStatus::OutOfView);
    assert_eq!(t[1].status, TrackStatus::Tracked);
    assert_eq!(t[2].status, TrackStatus::OutOfView);
    // Against an unrelated second frame, the forward-backward check rejects points that the
    // forward pass alone calls tracked.
    let other = render(96, 96, |x, y| (y * 1.7 + 13.0, -x * 1.3 + 200.0));
    let points: Vec<[f32; 2]> = (0..64)
        .map(|k| [20.0 + (k % 8) as f32 * 7.0, 20.0 + (k / 8) as f32 * 7.0])
        .collect();
    let plain = lk(&[]).track(&a, &other, &points).unwrap();
    let checked = m.track(&a, &other, &points).unwrap();
    let rejected = checked
        .iter()
        .filter(|t| t.status == TrackStatus::Rejected)
        .count();
    assert!(rejected > 10, "{rejected} rejected");
    for (p, c) in plain.iter().zip(&checked) {
        if c.status == TrackStatus::Rejected {
            assert_eq!(p.status, TrackStatus::Tracked);
            assert_eq!(c.flow(), None);
        } else {
            assert_eq!(p, c);
        }
    }
    // On the true translation it rejects nothing.
    let pts = lk(&["quality_level=0.01"]).detect(&a).unwrap();
    assert!(
        m.track(&a, &b, &pts)
            .unwrap()
            .iter()
            .all(|t| t.status != TrackStatus::Rejected)
    );
}

#[test]
fn dis_zero_motion_gives_zero_flow() {
    let (a, _) = translated(128, 96, 0.0, 0.0);
    for preset in [DisPreset::UltraFast, DisPreset::Fast, DisPreset::Medium] {
        let flow = Dis::new(DisParams::preset(preset)).compute(&a, &a).unwrap();
        let epe = mean_epe(&flow, 0, |_, _| (0.0, 0.0));
        assert!(epe < 1e-3, "{preset:?}: {epe}");
    }
}

#[test]
fn dis_recovers_a_subpixel_translation() {
    let (a, b) = smooth_translated(256, 192, 0.4, 0.3, -0.2);
    for preset in [DisPreset::UltraFast, DisPreset::Fast, DisPreset::Medium] {
        let flow = Dis::new(DisParams::preset(preset)).compute(&a, &b).unwrap();
        let epe = mean_epe(&flow, 16, |_, _| (0.3, -0.2));
        assert!(epe < 0.05, "{preset:?}: mean EPE {epe}");
    }
}

#[test]
fn dis_recovers_a_zoom() {
    let s = 1.03;
    let (a, b, c) = zoomed(256, 256, s);
    let flow = Dis::new(DisParams::preset(DisPreset::Medium))
        .compute(&a, &b)
        .unwrap();
    let epe = mean_epe(&flow, 24, |x, y| {
        ((s - 1.0) * (x as f64 - c[0]), (s - 1.0) * (y as f64 - c[1]))
    });
    // The largest displacement is about 3 px; the field is recovered to a tenth of a pixel.
    assert!(epe < 0.15, "mean EPE {epe}");
}

#[test]
fn dis_uniform_images_give_zero_flow_not_nan() {
    let a = GrayImage::filled(128, 96, 77);
    let b = GrayImage::filled(128, 96, 80);
    for preset in [DisPreset::UltraFast, DisPreset::Fast] {
        let flow = Dis::new(DisParams::preset(preset)).compute(&a, &b).unwrap();
        assert!(
            flow.u()
                .iter()
                .chain(flow.v())
                .all(|v| v.is_finite() && v.abs() < 1e-3)
        );
    }
}

#[test]
fn bad_sizes_are_errors_naming_the_problem() {
    let a = GrayImage::filled(128, 96, 1);
    let b = GrayImage::filled(96, 128, 1);
    let m = lk(&[]);
    assert!(matches!(
        m.track(&a, &b, &[[5.0, 5.0]]),
        Err(MethodError::SizeMismatch { .. })
    ));
    assert!(matches!(
        m.detect_and_track(&a, &b),
        Err(MethodError::SizeMismatch { .. })
    ));
    let dis = Dis::default();
    assert!(matches!(
        dis.compute(&a, &b),
        Err(MethodError::SizeMismatch { .. })
    ));
    let mut s = dis.stream();
    s.push(&a).unwrap();
    assert!(matches!(s.push(&b), Err(MethodError::SizeMismatch { .. })));
    let mut s = m.stream();
    s.push(&a).unwrap();
    assert!(matches!(s.push(&b), Err(MethodError::SizeMismatch { .. })));

    let tiny = GrayImage::filled(12, 12, 9);
    let e = m.track(&tiny, &tiny, &[[5.0, 5.0]]).unwrap_err().to_string();
    assert!(e.contains("win_size"), "{e}");
    let e = dis.compute(&tiny, &tiny).unwrap_err().to_string();
    assert!(e.contains("finest_scale") && e.contains("too small"), "{e}");
    for size in [1, 2, 3, 5, 8] {
        let img = GrayImage::filled(size, size, 3);
        assert!(dis.compute(&img, &img).is_err());
        assert!(m.detect_and_track(&img, &img).is_err());
    }
}

#[test]
fn parameters_are_checked_by_name() {
    let err = |method: &str, items: &[&str]| {
        let items: Vec<String> = items.iter().map(|s| s.to_string()).collect();
        match build_flow(method, &parse_key_values(&items).unwrap()) {
            Ok(_) => panic!("{items:?} accepted"),
            Err(e) => e.to_string(),
        }
    };
    let e = err("lucas-kanade", &["win_sise=15"]);
    assert!(e.contains("win_sise") && e.contains("win_size"), "{e}");
    assert!(err("lucas-kanade", &["max_level=abc"]).contains("max_level"));
    assert!(err("lucas-kanade", &["quality_level=2"]).contains("quality_level"));
    assert!(err("dis", &["preset=slow"]).contains("preset"));
    assert!(err("dis", &["patch_size=100"]).contains("patch_size"));
    let e = err("dis", &["variational_refinement_iter=3"]);
    assert!(e.contains("variational_refinement_iterations"), "{e}");
    let ok = build_flow(
        "dis",
        &parse_key_values(&["preset=ultrafast".into(), "patch_stride=2".into()]).unwrap(),
    )
    .unwrap();
    assert_eq!(ok.params()["patch_stride"].to_string(), "2");
    assert_eq!(ok.params()["grad_descent_iterations"].to_string(), "12");
}

#[test]
fn streams_equal_computing_each_pair_afresh() {
    let frames: Vec<GrayImage> = (0..4)
        .map(|k| render(128, 96, |x, y| (x - 0.7 * k as f64, y + 0.4 * k as f64)))
        .collect();
    let m = lk(&["quality_level=0.05", "fb_threshold=1"]);
    let mut s = m.stream();
    assert!(s.push(&frames[0]).unwrap().is_none());
    for pair in frames.windows(2) {
        let streamed = s.push(&pair[1]).unwrap().unwrap();
        assert_eq!(streamed, m.detect_and_track(&pair[0], &pair[1]).unwrap());
    }
    let dis = Dis::default();
    let mut s = dis.stream();
    assert!(s.push(&frames[0]).unwrap().is_none());
    for pair in frames.windows(2) {
        let streamed = s.push(&pair[1]).unwrap().unwrap();
        assert_eq!(streamed, dis.compute(&pair[0], &pair[1]).unwrap());
    }
}

#[test]
fn output_is_identical_with_one_and_two_threads() {
    let (a, b) = translated(320, 240, 2.3, -1.2);
    let m = lk(&["quality_level=0.01", "fb_threshold=1"]);
    let dis = Dis::new(DisParams::preset(DisPreset::Medium));
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| (m.detect_and_track(&a, &b).unwrap(), dis.compute(&a, &b).unwrap()))
    };
    let (t1, f1) = run(1);
    let (t2, f2) = run(2);
    assert_eq!(t1, t2);
    assert_eq!(f1, f2);
}

/// Against OpenCV on the rendered forest, city and wall pairs of `tests/data/` (made by
/// `tools/opencv_reference.py`, whose JSON holds OpenCV's EPE against the rendered truth): our
/// mean EPE is at most 5% above OpenCV's (being better passes) for Lucas-Kanade and every DIS
/// preset. (DIS now reproduces OpenCV's pyramid rounding and refinement, so the ratios are
/// 1.000-1.001; the 5% is the goal, not slack for a known shortfall.)
#[test]
fn epe_is_within_five_percent_of_opencv_on_rendered_scenes() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data");
    let text = std::fs::read_to_string(dir.join("opencv_reference.json")).expect("fixture JSON");
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let mut report = Vec::new();
    let mut failures = 0;
    for (scene, entry) in json["scenes"].as_object().unwrap() {
        let read = |key: &str| dir.join(entry[key].as_str().unwrap());
        let prev = datasets::png_io::read_gray(&read("prev")).unwrap();
        let next = datasets::png_io::read_gray(&read("next")).unwrap();
        let truth = datasets::flo::read_flo(&read("truth")).unwrap();
        let methods = &entry["methods"];

        let m = LucasKanade::default();
        let (mut sum, mut n) = (0.0, 0usize);
        for t in m.detect_and_track(&prev, &next).unwrap() {
            let (x, y) = (t.point[0].round() as usize, t.point[1].round() as usize);
            if let (Some(f), Some((tu, tv))) = (t.flow(), truth.get(x, y)) {
                sum += (f64::from(f[0] - tu)).hypot(f64::from(f[1] - tv));
                n += 1;
            }
        }
        let ours = sum / n as f64;
        let cv = methods["lucas-kanade"]["epe_mean"].as_f64().unwrap();
        report.push(format!(
            "{scene} lucas-kanade: ours {ours:.4} ({n} pts) opencv {cv:.4}"
        ));
        failures += usize::from(ours > 1.05 * cv);

        for preset in [DisPreset::UltraFast, DisPreset::Fast, DisPreset::Medium] {
            let flow = Dis::new(DisParams::preset(preset)).compute(&prev, &next).unwrap();
            let (mut sum, mut n) = (0.0, 0usize);
            for (x, y, tu, tv) in truth.iter_valid() {
                let (u, v) = flow.get(x, y).unwrap();
                sum += f64::from(u - tu).hypot(f64::from(v - tv));
                n += 1;
            }
            let ours = sum / n as f64;
            let key = format!("dis-{}", preset.name());
            let cv = methods[&key]["epe_mean"].as_f64().unwrap();
            report.push(format!("{scene} {key}: ours {ours:.4} opencv {cv:.4}"));
            failures += usize::from(ours > 1.05 * cv);
        }
    }
    eprintln!("{}", report.join("\n"));
    assert_eq!(failures, 0, "{}", report.join("\n"));
}
