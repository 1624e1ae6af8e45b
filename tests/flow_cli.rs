//! `uavflow flow` and `uavflow list methods` through the binary: a dense method writes a
//! `.flo` that holds the known translation, a sparse one a CSV, `--json` reports the run, and
//! every bad input exits 2 naming the parameter or file at fault.

use std::path::Path;
use std::process::{Command, Output};

use datasets::GrayImage;

fn uavflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uavflow"))
        .args(args)
        .output()
        .expect("the uavflow binary runs")
}

/// A smooth texture translated by (dx, dy).
fn texture(w: usize, h: usize, dx: f64, dy: f64) -> GrayImage {
    GrayImage::from_fn(w, h, |x, y| {
        let (x, y) = (x as f64 - dx, y as f64 - dy);
        let v = 128.0
            + 45.0 * (x * 0.23 + 0.4).sin() * (y * 0.19).cos()
            + 35.0 * (0.11 * x - 0.17 * y).sin()
            + 25.0 * (0.31 * x + 0.07 * y + 1.0).cos();
        v.round().clamp(0.0, 255.0) as u8
    })
}

fn write(dir: &Path, name: &str, img: &GrayImage) -> String {
    let p = dir.join(name);
    datasets::png_io::write_gray_png(&p, img).unwrap();
    p.to_str().unwrap().to_string()
}

#[test]
fn dense_flow_writes_flo_and_json() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.png", &texture(96, 80, 0.0, 0.0));
    let b = write(dir.path(), "b.png", &texture(96, 80, 1.5, -0.5));
    let out = dir.path().join("f.flo");
    let o = uavflow(&[
        "flow",
        "--method",
        "farneback",
        "--param",
        "levels=2",
        &a,
        &b,
        "--out",
        out.to_str().unwrap(),
        "--repeat",
        "3",
        "--warmup",
        "1",
        "--json",
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let json: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(
        (json["repeat"].as_u64(), json["warmup"].as_u64()),
        (Some(3), Some(1))
    );
    assert_eq!(json["method"], "farneback");
    assert_eq!(json["params"]["levels"], 2);
    assert_eq!(json["params"]["winsize"], 15);
    assert_eq!(
        (json["width"].as_u64(), json["height"].as_u64()),
        (Some(96), Some(80))
    );
    assert!(json["median_ms"].as_f64().unwrap() > 0.0);
    let min_ms = json["min_ms"].as_f64().unwrap();
    assert!(
        min_ms > 0.0 && min_ms <= json["median_ms"].as_f64().unwrap(),
        "{json}"
    );
    let flow = datasets::flo::read_flo(&out).unwrap();
    assert_eq!(flow.dimensions(), (96, 80));
    let (u, v) = flow.get(48, 40).unwrap();
    assert!((u - 1.5).abs() < 0.1 && (v + 0.5).abs() < 0.1, "({u}, {v})");
}

#[test]
fn sparse_flow_writes_csv() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.png", &texture(96, 80, 0.0, 0.0));
    let b = write(dir.path(), "b.png", &texture(96, 80, 1.0, 0.0));
    let out = dir.path().join("t.csv");
    let o = uavflow(&[
        "flow",
        "--method",
        "lucas-kanade",
        &a,
        &b,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(lines.next(), Some("x,y,u,v,status"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|c| c.parse().unwrap()).collect())
        .collect();
    assert!(!rows.is_empty());
    assert!(rows.iter().all(|r| r.len() == 5 && (r[4] == 0.0 || r[4] == 1.0)));
}

#[test]
fn list_methods_shows_every_parameter_with_its_default() {
    let o = uavflow(&["list", "methods"]);
    assert_eq!(o.status.code(), Some(0));
    let text = String::from_utf8_lossy(&o.stdout);
    for spec in harness::flow::registry::flow_method_specs() {
        assert!(text.contains(spec.name), "{}", spec.name);
        for p in &spec.params {
            let line = text
                .lines()
                .find(|l| l.trim_start().starts_with(&format!("{} ", p.name)) && l.contains(&p.default));
            assert!(line.is_some(), "{}.{} = {}", spec.name, p.name, p.default);
        }
    }
}

/// Runs `uavflow flow` and checks exit code 2 and that stderr names every string of `expect`.
fn flow_fails(args: &[&str], expect: &[&str]) {
    let o = uavflow(args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
    for e in expect {
        assert!(stderr.contains(e), "{args:?}: `{e}` not in: {stderr}");
    }
}

#[test]
fn bad_input_exits_2_naming_the_fault() {
    let dir = tempfile::tempdir().unwrap();
    let a = write(dir.path(), "a.png", &texture(64, 48, 0.0, 0.0));
    let b = write(dir.path(), "b.png", &texture(64, 48, 1.0, 0.0));
    let other = write(dir.path(), "c.png", &texture(64, 40, 0.0, 0.0));
    let tiny = write(dir.path(), "tiny.png", &texture(8, 8, 0.0, 0.0));
    let out = dir.path().join("o.flo");
    let out = out.to_str().unwrap();
    flow_fails(
        &["flow", "--method", "farneback", &a, &other, "--out", out],
        &["differ in size"],
    );
    flow_fails(
        &["flow", "--method", "farneback", &tiny, &tiny, "--out", out],
        &["too small", "winsize"],
    );
    flow_fails(
        &["flow", "--method", "farnback", &a, &b, "--out", out],
        &["farnback", "`farneback`"],
    );
    flow_fails(
        &[
            "flow",
            "--method",
            "farneback",
            "--param",
            "levles=2",
            &a,
            &b,
            "--out",
            out,
        ],
        &["levles", "levels"],
    );
    flow_fails(
        &[
            "flow",
            "--method",
            "farneback",
            "--param",
            "pyr_scale=2",
            &a,
            &b,
            "--out",
            out,
        ],
        &["pyr_scale"],
    );
    flow_fails(
        &[
            "flow",
            "--method",
            "horn-schunck",
            "--param",
            "iterations=many",
            &a,
            &b,
            "--out",
            out,
        ],
        &["iterations"],
    );
    let missing = dir.path().join("missing.png");
    flow_fails(
        &[
            "flow",
            "--method",
            "block-matching",
            missing.to_str().unwrap(),
            &b,
            "--out",
            out,
        ],
        &["missing.png"],
    );
    let junk = dir.path().join("junk.png");
    std::fs::write(&junk, b"not a png").unwrap();
    flow_fails(
        &[
            "flow",
            "--method",
            "farneback",
            &a,
            junk.to_str().unwrap(),
            "--out",
            out,
        ],
        &["junk.png"],
    );
}
