//! `uavflow report` and `uavflow regress` through the binary: exit codes 0 / 1 / 2 and the
//! messages, on a small results set written with the reports crate.

use std::fs;
use std::path::Path;
use std::process::{Command, Output};

use harness::results::{RunResults, ScenarioRow, SummaryRow};

fn uavflow(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_uavflow"))
        .args(args)
        .output()
        .expect("run uavflow")
}

fn summary_row(metric: &str, value: f64) -> SummaryRow {
    SummaryRow {
        suite: "tiny".into(),
        scenario: "base".into(),
        scene: "forest".into(),
        method: "farneback".into(),
        metric: metric.into(),
        version: 1,
        aggregation: "mean".into(),
        value: Some(value),
        count: 4,
        status: "ok".into(),
        message: String::new(),
    }
}

/// A run directory `DIR/tiny/` with two flow metrics.
fn write_run(dir: &Path, epe: f64) {
    let results = RunResults {
        suite: "tiny".into(),
        frames: Vec::new(),
        summary: vec![summary_row("epe_mean_px", epe), summary_row("fl_all_pct", 2.0)],
        scenarios: vec![ScenarioRow {
            suite: "tiny".into(),
            scenario: "base".into(),
            scene: "forest".into(),
            seed: 1,
            width: 64,
            height: 48,
            fps: 30.0,
            frames: 4,
            hfov_deg: 60.0,
            altitude_m: 100.0,
            altitude_error_m: 0.0,
            tilt_deg: 0.0,
            speed_mps: 25.0,
            distance_m: 2.0,
            sweep: String::new(),
            spec_hash: "h".into(),
        }],
        timings: Vec::new(),
    };
    reports::write_results(&dir.join("tiny"), &results).unwrap();
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn report_builds_the_index_and_fails_with_2_on_unreadable_results() {
    let run = tempfile::tempdir().unwrap();
    write_run(run.path(), 0.5);
    let ok = uavflow(&["report", run.path().to_str().unwrap()]);
    assert_eq!(ok.status.code(), Some(0), "{}", text(&ok.stderr));
    assert!(run.path().join("index.html").is_file() && run.path().join("tiny/index.html").is_file());
    assert!(run.path().join("tiny/tables/flow-methods.md").is_file());

    fs::write(run.path().join("tiny/summary.csv"), "garbage\n").unwrap();
    let bad = uavflow(&["report", run.path().join("tiny").to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad.stderr).contains("summary.csv"), "{}", text(&bad.stderr));
}

#[test]
fn regress_exits_0_within_tolerance_1_on_regression_and_2_on_bad_input() {
    let run = tempfile::tempdir().unwrap();
    write_run(run.path(), 0.5);
    let base = run.path().join("baseline.csv");
    let (b, r) = (base.to_str().unwrap(), run.path().to_str().unwrap());

    let up = uavflow(&["regress", "--baseline", b, "--current", r, "--update"]);
    assert_eq!(up.status.code(), Some(0), "{}", text(&up.stderr));
    let written = fs::read_to_string(&base).unwrap();
    assert!(written.starts_with("suite,scenario,method,metric,value,tolerance,better\n"));
    assert!(
        written.contains("tiny,base,farneback,epe_mean_px,0.5,0.05,lower"),
        "{written}"
    );

    // Same run: passes. A slightly worse EPE (within 0.05): passes.
    assert_eq!(
        uavflow(&["regress", "--baseline", b, "--current", r])
            .status
            .code(),
        Some(0)
    );
    write_run(run.path(), 0.53);
    let within = uavflow(&["regress", "--baseline", b, "--current", r]);
    assert_eq!(within.status.code(), Some(0));
    assert!(text(&within.stdout).contains("| within | tiny | base | farneback | epe_mean_px |"));

    // Worse by more than the tolerance: exit 1 and a `regressed` row.
    write_run(run.path(), 0.8);
    let worse = uavflow(&["regress", "--baseline", b, "--current", r]);
    assert_eq!(worse.status.code(), Some(1));
    assert!(text(&worse.stdout).contains("| regressed | tiny | base | farneback | epe_mean_px |"));

    // A baseline row the run lacks: exit 1, `missing`.
    fs::write(
        &base,
        format!("{written}tiny,base,farneback,aae_deg,1,0.1,lower\n"),
    )
    .unwrap();
    write_run(run.path(), 0.5);
    let missing = uavflow(&["regress", "--baseline", b, "--current", r]);
    assert_eq!(missing.status.code(), Some(1));
    assert!(text(&missing.stdout).contains("| missing |"));

    // Corrupt baseline: exit 2 naming the file and the field.
    fs::write(
        &base,
        "suite,scenario,method,metric,value,tolerance,better\ntiny,base,farneback,epe_mean_px,x,0.1,lower\n",
    )
    .unwrap();
    let corrupt = uavflow(&["regress", "--baseline", b, "--current", r]);
    assert_eq!(corrupt.status.code(), Some(2));
    let err = text(&corrupt.stderr);
    assert!(err.contains("baseline.csv") && err.contains("value"), "{err}");

    // Unreadable results: exit 2.
    let empty = tempfile::tempdir().unwrap();
    let none = uavflow(&[
        "regress",
        "--baseline",
        b,
        "--current",
        empty.path().to_str().unwrap(),
    ]);
    assert_eq!(none.status.code(), Some(2));
}
