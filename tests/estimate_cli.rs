//! `uavflow estimate` and `uavflow list pipelines` through the binary: a tiny rendered wall
//! approach gives one CSV row per frame with the DESIGN section 7 columns, empty cells (never
//! NaN) where an estimate is missing, and every bad input exits 2 naming what is at fault.

use std::process::{Command, Output};

fn uavflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uavflow"))
        .args(args)
        .output()
        .expect("the uavflow binary runs")
}

fn render_wall(dir: &std::path::Path, frames: &str) -> String {
    let seq = dir.join(format!("wall{frames}"));
    let o = uavflow(&[
        "render",
        "--scene",
        "wall",
        "--size",
        "96x72",
        "--frames",
        frames,
        "--distance",
        "1.6",
        "--out",
        seq.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    seq.to_str().unwrap().to_string()
}

#[test]
fn estimate_writes_one_row_per_frame_with_the_pipelines_columns() {
    let dir = tempfile::tempdir().unwrap();
    let seq = render_wall(dir.path(), "5");
    let out = dir.path().join("ttc.csv");
    let o = uavflow(&[
        "estimate",
        "--pipeline",
        "ttc-foe",
        "--param",
        "flow=truth",
        "--sequence",
        &seq,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(&out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert!(
        lines[0].starts_with("frame,t_s,ttc_s,ttc_filtered_s,"),
        "{}",
        lines[0]
    );
    assert_eq!(lines.len(), 6, "{text}");
    assert!(
        !text.to_lowercase().contains("nan") && !text.contains("inf,"),
        "{text}"
    );
    // Frame 0 has no pair yet: empty cells and a reason. Frame 1 has a TTC near the truth:
    // 1.6 m at 0.5 m/s and 15 Hz, one frame later: (1.6 - 0.5/15) / 0.5 = 3.13 s.
    let first: Vec<&str> = lines[1].split(',').collect();
    assert_eq!((first[0], first[2]), ("0", ""), "{}", lines[1]);
    let second: Vec<&str> = lines[2].split(',').collect();
    let ttc: f64 = second[2].parse().unwrap();
    assert!((ttc - 3.133).abs() < 0.1, "{}", lines[2]);
}

#[test]
fn estimate_rejects_bad_input_with_exit_2_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let seq = render_wall(dir.path(), "2");
    let out = dir.path().join("x.csv");
    let out = out.to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--pipeline", "ttc-fo", "--sequence", &seq], "ttc-foe"),
        (
            vec![
                "--pipeline",
                "ttc-foe",
                "--param",
                "filter_m=3",
                "--sequence",
                &seq,
            ],
            "filter_m",
        ),
        (
            vec![
                "--pipeline",
                "speed-median",
                "--param",
                "altitude_m=-1",
                "--sequence",
                &seq,
            ],
            "altitude_m",
        ),
        (
            vec![
                "--pipeline",
                "scale-expansion",
                "--param",
                "n_skip=3",
                "--sequence",
                &seq,
            ],
            "at least 4",
        ),
        (
            vec!["--pipeline", "ttc-foe", "--sequence", "/nonexistent/seq"],
            "/nonexistent/seq",
        ),
    ];
    for (args, expect) in cases {
        let mut full = vec!["estimate"];
        full.extend(args.iter().copied());
        full.extend(["--out", out]);
        let o = uavflow(&full);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {stderr}");
        assert!(stderr.contains(expect), "{args:?}: `{expect}` not in {stderr}");
    }
}

#[test]
fn list_pipelines_names_every_pipeline_with_its_columns() {
    let o = uavflow(&["list", "pipelines"]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for name in [
        "ttc-foe",
        "ttc-foe-robust",
        "ttc-divergence",
        "scale-expansion",
        "speed-median",
        "speed-geometric",
    ] {
        assert!(text.contains(name), "{name} missing: {text}");
    }
    assert!(
        text.contains("v_north_mps,v_east_mps") && text.contains("obstacle,x_px,y_px"),
        "{text}"
    );
}
