//! `uavflow render` with the ground scenes through the binary: a small flight writes frames,
//! flow and truth that read back as a sequence directory with the analytic flow, and every bad
//! input exits 2 with a message naming the flag at fault.

use std::process::{Command, Output};

use datasets::Sequence;
use datasets::seqdir::DirSequence;

fn uavflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uavflow"))
        .args(args)
        .output()
        .expect("the uavflow binary runs")
}

/// Runs `render` on a tiny forest with `extra` flags and checks exit code 2 and that stderr
/// names every string of `expect`.
fn ground_render_fails(extra: &[&str], expect: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("seq");
    let mut args = vec!["render", "--out", out.to_str().unwrap()];
    // Small defaults, unless the case under test sets the flag itself.
    for (flag, value) in [("--size", "32x18"), ("--frames", "2")] {
        if !extra.contains(&flag) {
            args.extend_from_slice(&[flag, value]);
        }
    }
    args.extend_from_slice(extra);
    let o = uavflow(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{extra:?}: {stderr}");
    assert!(
        !stderr.contains("Usage:"),
        "{extra:?}: rejected by the argument parser instead of checked: {stderr}"
    );
    for e in expect {
        assert!(stderr.contains(e), "{extra:?}: `{e}` not in: {stderr}");
    }
    assert!(
        !out.join("truth.json").exists(),
        "{extra:?}: a failed render left a truth.json"
    );
}

#[test]
fn forest_render_writes_frames_flow_and_truth_that_read_back() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("forest");
    let o = uavflow(&[
        "render",
        "--scene",
        "forest",
        "--size",
        "64x36",
        "--frames",
        "3",
        "--altitude",
        "100",
        "--speed",
        "25",
        "--fps",
        "30",
        "--seed",
        "7",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for name in [
        "frame_0000.png",
        "frame_0001.png",
        "frame_0002.png",
        "flow_0000.flo",
        "flow_0001.flo",
        "truth.json",
    ] {
        assert!(out.join(name).is_file(), "{name} missing");
    }
    assert!(!out.join("flow_0002.flo").exists(), "the last frame has no pair");
    let mut seq = DirSequence::open(&out).expect("the directory reads back");
    let info = seq.info().clone();
    assert_eq!(info.scene, "forest");
    assert_eq!(info.seed, 7);
    assert_eq!(
        (info.intrinsics.width, info.intrinsics.height, info.frames),
        (64, 36, 3)
    );
    let expected_u = -info.intrinsics.fx * 25.0 / (100.0 * 30.0);
    let mut k = 0;
    while let Some(frame) = seq.next_frame() {
        let frame = frame.expect("frame reads");
        assert_eq!(frame.truth.index, k);
        assert!((frame.truth.altitude_m - 100.0).abs() < 1e-9);
        assert!((frame.truth.velocity_ned_mps[0] - 25.0).abs() < 1e-9);
        assert_eq!(frame.image.dimensions(), (64, 36));
        if k < 2 {
            let flow = &frame.pair.expect("a pair before the last frame").flow;
            let valid: Vec<_> = flow.iter_valid().collect();
            assert!(valid.len() > 60 * 36, "{} valid vectors", valid.len());
            for (x, y, u, v) in valid {
                assert!(
                    (f64::from(u) - expected_u).abs() < 1e-4 && v.abs() < 1e-4,
                    "({x}, {y}): ({u}, {v})"
                );
            }
        }
        k += 1;
    }
    assert_eq!(k, 3);
}

#[test]
fn bad_ground_render_input_exits_2_naming_the_flag() {
    ground_render_fails(&["--size", "0x10"], &["--size"]);
    ground_render_fails(&["--size", "16385x10"], &["--size", "16384"]);
    ground_render_fails(&["--altitude", "0"], &["--altitude"]);
    ground_render_fails(&["--altitude", "-5"], &["--altitude"]);
    ground_render_fails(&["--tilt", "70", "--hfov", "60"], &["--tilt", "horizon"]);
    ground_render_fails(&["--fps", "0"], &["--fps"]);
    ground_render_fails(&["--fps", "-1"], &["--fps"]);
    ground_render_fails(&["--frames", "1"], &["--frames"]);
    ground_render_fails(&["--scene", "moon"], &["--scene", "moon"]);
    ground_render_fails(
        &["--scenario", "/nonexistent.toml"],
        &["--scenario", "/nonexistent.toml"],
    );
    let dir = tempfile::tempdir().unwrap();
    let malformed = dir.path().join("broken.toml");
    std::fs::write(&malformed, "scene = \"forest\"\naltitude_m = [unclosed\n").unwrap();
    ground_render_fails(
        &["--scenario", malformed.to_str().unwrap()],
        &["--scenario", "broken.toml"],
    );
    let wrong_type = dir.path().join("wrong.toml");
    std::fs::write(&wrong_type, "scene = \"city\"\naltitude_m = \"high\"\n").unwrap();
    ground_render_fails(
        &["--scenario", wrong_type.to_str().unwrap()],
        &["--scenario", "wrong.toml", "\"high\""],
    );
}
