//! `uavflow render` with frontal scenes and degradations, and `uavflow list scenes`, through
//! the binary: bad input exits 2 with a message naming the flag or field.

use std::process::{Command, Output};

fn uavflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uavflow"))
        .args(args)
        .output()
        .expect("the uavflow binary runs")
}

fn render_fails(extra: &[&str], expect: &[&str]) {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("seq");
    let mut args = vec![
        "render",
        "--size",
        "16x12",
        "--frames",
        "2",
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = uavflow(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{extra:?}: {stderr}");
    for e in expect {
        assert!(stderr.contains(e), "{extra:?}: `{e}` not in: {stderr}");
    }
}

#[test]
fn frontal_render_writes_frames_flow_and_truth_with_degradations() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("wall");
    let o = uavflow(&[
        "render",
        "--scene",
        "wall",
        "--size",
        "32x24",
        "--frames",
        "3",
        "--distance",
        "2",
        "--speed",
        "0.5",
        "--lateral-speed",
        "0.1",
        "--vibration-pitch",
        "2",
        "--exposure",
        "0.01",
        "--noise",
        "2",
        "--jpeg",
        "90",
        "--fpv-drop",
        "0.5",
        "--degrade",
        "kind=vignetting,strength=0.2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "frame_0000.png",
        "frame_0002.png",
        "flow_0000.flo",
        "flow_0001.flo",
        "truth.json",
    ] {
        assert!(out.join(f).exists(), "{f}");
    }
    let truth = datasets::seqdir::read_truth_file(&out).unwrap();
    let kinds: Vec<_> = truth.info.degradations.iter().map(|d| d.kind()).collect();
    assert_eq!(kinds, ["motion-blur", "noise", "jpeg", "fpv", "vignetting"]);
    let f0 = &truth.frames[0];
    assert!((f0.ttc_s.unwrap() - 4.0).abs() < 0.2, "{:?}", f0.ttc_s);
    assert_eq!(f0.obstacles.len(), 1);
    // The lateral velocity moves the FOE right of the principal point by f v / u.
    let foe = f0.foe_px.unwrap();
    assert!(foe[0] > 15.5, "{foe:?}");
}

#[test]
fn list_scenes_shows_every_scene_with_its_parameters() {
    let o = uavflow(&["list", "scenes"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for s in [
        "wall",
        "wall-painted",
        "pole",
        "pole-painted",
        "trees",
        "course",
        "--distance",
        "density_per_100m2",
        "--jpeg",
    ] {
        assert!(text.contains(s), "`{s}` missing from:\n{text}");
    }
}

#[test]
fn bad_frontal_input_exits_2_with_a_message() {
    render_fails(
        &["--scene", "wall", "--distance", "0"],
        &["--distance", "distance_m"],
    );
    render_fails(&["--scene", "pole", "--distance", "-1"], &["--distance"]);
    render_fails(&["--scene", "wall", "--jpeg", "0"], &["--jpeg", "1..=100"]);
    render_fails(&["--scene", "wall", "--jpeg", "101"], &["--jpeg"]);
    render_fails(&["--scene", "wall", "--noise", "-1"], &["--noise"]);
    render_fails(&["--scene", "wall", "--exposure", "-0.01"], &["--exposure"]);
    render_fails(
        &["--scene", "wall", "--vibration-pitch", "-2"],
        &["--vibration-pitch"],
    );
    render_fails(
        &["--scene", "wall", "--vibration-heave", "-0.1"],
        &["--vibration-heave"],
    );
    render_fails(&["--scene", "wall", "--flicker", "-0.1"], &["--flicker"]);
    render_fails(
        &["--scene", "wall", "--degrade", "kind=sepia,amount=1"],
        &["sepia", "unknown"],
    );
    render_fails(
        &["--scene", "wall", "--degrade", "kind=noise,sigma=-3"],
        &["sigma"],
    );
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("behind.toml");
    std::fs::write(
        &file,
        "scene = \"trees\"\n[[obstacles]]\nkind = \"cylinder\"\nnorth_m = -3.0\neast_m = 0.0\nradius_m = 0.2\nheight_m = 2.0\n",
    )
    .unwrap();
    render_fails(
        &["--scenario", file.to_str().unwrap()],
        &["obstacles[0].north_m", "behind"],
    );
    let file = dir.path().join("sepia.toml");
    std::fs::write(&file, "scene = \"wall\"\n[[degradations]]\nkind = \"sepia\"\n").unwrap();
    render_fails(&["--scenario", file.to_str().unwrap()], &["sepia"]);
}
