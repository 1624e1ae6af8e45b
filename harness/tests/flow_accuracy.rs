//! Flow accuracy on rendered pairs against the committed OpenCV reference.
//!
//! `tests/data/` holds small rendered forest, city and wall pairs with their truth flow and
//! `opencv_reference.json`, OpenCV 5.1's end-point errors on them, all made by
//! `tools/opencv_reference.py` (the format is described at the top of that script). These
//! tests build our methods with the same parameters and require the EPE within 5% of
//! OpenCV's; they do not need OpenCV.

use std::path::{Path, PathBuf};

use datasets::{FlowField, GrayImage};
use harness::flow::registry::build_dense;
use harness::params::{ParamMap, ParamValue};

fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data")
}

fn reference() -> serde_json::Value {
    let text = std::fs::read_to_string(data_dir().join("opencv_reference.json")).expect("fixture JSON");
    serde_json::from_str(&text).expect("valid JSON")
}

struct Pair {
    prev: GrayImage,
    next: GrayImage,
    truth: FlowField,
}

fn load(scene: &serde_json::Value) -> Pair {
    let file = |k: &str| data_dir().join(scene[k].as_str().expect("path"));
    Pair {
        prev: datasets::png_io::read_gray(&file("prev")).expect("prev frame"),
        next: datasets::png_io::read_gray(&file("next")).expect("next frame"),
        truth: datasets::flo::read_flo(&file("truth")).expect("truth flow"),
    }
}

/// Mean end-point error over the valid truth pixels (DESIGN section 5); an invalid estimate
/// counts as zero flow, as OpenCV's dense output has no invalid pixels.
fn epe_mean(flow: &FlowField, truth: &FlowField) -> f64 {
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (x, y, tu, tv) in truth.iter_valid() {
        let (u, v) = flow.get(x, y).unwrap_or((0.0, 0.0));
        sum += f64::from(((u - tu).powi(2) + (v - tv).powi(2)).sqrt());
        n += 1;
    }
    sum / n as f64
}

fn params_of(json: &serde_json::Value) -> ParamMap {
    serde_json::from_value::<ParamMap>(json.clone()).expect("params map")
}

#[test]
fn farneback_epe_is_within_5_percent_of_opencv_on_rendered_scenes() {
    let r = reference();
    let scenes = r["scenes"].as_object().expect("scenes");
    assert!(["forest", "city", "wall"].iter().all(|s| scenes.contains_key(*s)));
    for (name, scene) in scenes {
        let pair = load(scene);
        for key in ["farneback", "farneback-gaussian"] {
            let entry = &scene["methods"][key];
            let cv = entry["epe_mean"].as_f64().expect("epe");
            let method = build_dense("farneback", &params_of(&entry["params"])).expect("builds");
            let flow = method.compute(&pair.prev, &pair.next).expect("flow");
            let ours = epe_mean(&flow, &pair.truth);
            let ratio = ours / cv;
            assert!(
                (ratio - 1.0).abs() <= 0.05,
                "{name} {key}: ours {ours:.5} vs OpenCV {cv:.5}"
            );
        }
    }
}

#[test]
fn baselines_beat_zero_flow_on_rendered_scenes() {
    // No OpenCV counterpart: each baseline must at least explain most of the motion of the
    // textured scenes (EPE well below the EPE of predicting zero flow).
    let r = reference();
    for name in ["forest", "wall"] {
        let pair = load(&r["scenes"][name]);
        let zero = epe_mean(
            &FlowField::new(pair.truth.width(), pair.truth.height()),
            &pair.truth,
        );
        for method in ["horn-schunck-pyramidal", "block-matching"] {
            let m = build_dense(method, &ParamMap::new()).expect("builds");
            let flow = m.compute(&pair.prev, &pair.next).expect("flow");
            let e = epe_mean(&flow, &pair.truth);
            assert!(
                e < 0.5 * zero,
                "{name} {method}: EPE {e:.3} vs zero-flow {zero:.3}"
            );
        }
    }
}

#[test]
fn fixture_params_use_registry_names() {
    let r = reference();
    let entry = &r["scenes"]["forest"]["methods"]["farneback"]["params"];
    let p = params_of(entry);
    assert_eq!(p.get("winsize"), Some(&ParamValue::Int(15)));
    assert_eq!(p.get("gaussian"), Some(&ParamValue::Bool(false)));
}
