//! `uavflow run` and `uavflow merge` end to end on tiny suites: outputs, determinism across
//! thread counts, shards merged against a whole run, kill-and-resume, failure isolation and
//! the exit-2 errors that name the field at fault.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_uavflow");

/// Three tiny forest scenarios, a truth-flow speed pipeline and a dense flow method.
const TINY: &str = r#"
name = "tiny"
description = "end-to-end test suite"
metrics = ["speed", "flow", "runtime"]

[base]
scene = "forest"
width = 64
height = 48
frames = 3
samples = 1

[sweep]
tilt_deg = [0, 5, 10]

[[methods]]
label = "truth-median"
name = "speed-median"
params = { altitude_m = "$altitude_m", flow = "truth" }

[[methods]]
label = "farneback"
kind = "flow"
name = "farneback"
"#;

fn write_suite(dir: &Path, name: &str, text: &str) -> PathBuf {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn uavflow(args: &[&str], envs: &[(&str, &str)]) -> Output {
    let mut cmd = Command::new(BIN);
    cmd.args(args).env_remove("UAVFLOW_ABORT_AFTER");
    for (k, v) in envs {
        cmd.env(k, v);
    }
    cmd.output().unwrap()
}

fn run_suite(suite: &Path, out: &Path, extra: &[&str], envs: &[(&str, &str)]) -> Output {
    let mut args = vec![
        "run",
        "--suite",
        suite.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    uavflow(&args, envs)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The deterministic files of one suite directory.
fn deterministic_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    [
        "frames.csv",
        "frames.parquet",
        "summary.csv",
        "summary.parquet",
        "scenarios.csv",
    ]
    .iter()
    .map(|f| {
        (
            f.to_string(),
            std::fs::read(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}")),
        )
    })
    .collect()
}

fn assert_same_outputs(a: &Path, b: &Path) {
    for ((name, x), (_, y)) in deterministic_files(a).iter().zip(deterministic_files(b)) {
        assert!(
            x == &y,
            "{name} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

#[test]
fn a_small_suite_runs_end_to_end_and_is_identical_with_one_or_two_threads() {
    let tmp = tempfile::tempdir().unwrap();
    let suite = write_suite(tmp.path(), "tiny.toml", TINY);
    let one = tmp.path().join("one");
    let two = tmp.path().join("two");
    let o = run_suite(&suite, &one, &["--threads", "1"], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run_suite(&suite, &two, &["--threads", "2"], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let dir = one.join("tiny");
    for f in [
        "frames.csv",
        "summary.csv",
        "scenarios.csv",
        "timings.csv",
        "manifest.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let summary = std::fs::read_to_string(dir.join("summary.csv")).unwrap();
    // Every scenario x method has its metrics; the truth flow makes the speed error tiny.
    for tilt in ["tilt_deg=0", "tilt_deg=5", "tilt_deg=10"] {
        assert!(
            summary.contains(&format!("tiny,{tilt},forest,truth-median,v_north_error_mean_mps")),
            "{summary}"
        );
        assert!(
            summary.contains(&format!("tiny,{tilt},forest,farneback,epe_mean_px")),
            "{summary}"
        );
    }
    let level = summary
        .lines()
        .find(|l| l.starts_with("tiny,tilt_deg=0,forest,truth-median,v_north_error_mean_mps"))
        .unwrap();
    let value: f64 = level.split(',').nth(7).unwrap().parse().unwrap();
    assert!(
        value.abs() < 0.5,
        "truth-flow speed error {value} m/s at level flight"
    );
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["threads"], 1);
    assert_eq!(manifest["scenario_keys"].as_array().unwrap().len(), 3);
    assert_same_outputs(&one.join("tiny"), &two.join("tiny"));
}

#[test]
fn shards_merged_equal_the_whole_run() {
    let tmp = tempfile::tempdir().unwrap();
    let suite = write_suite(tmp.path(), "tiny.toml", TINY);
    let whole = tmp.path().join("whole");
    assert!(run_suite(&suite, &whole, &[], &[]).status.success());
    let mut shard_dirs = Vec::new();
    for i in 0..2 {
        let dir = tmp.path().join(format!("shard{i}"));
        let o = run_suite(&suite, &dir, &["--shard", &format!("{i}/2")], &[]);
        assert!(o.status.success(), "{}", stderr(&o));
        shard_dirs.push(dir);
    }
    // One shard alone is not the whole suite: merging it reports the missing scenarios.
    let merged = tmp.path().join("merged");
    let o = uavflow(
        &[
            "merge",
            "--out",
            merged.to_str().unwrap(),
            shard_dirs[0].to_str().unwrap(),
        ],
        &[],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("missing") || stderr(&o).contains("in no shard"),
        "{}",
        stderr(&o)
    );
    let o = uavflow(
        &[
            "merge",
            "--out",
            merged.to_str().unwrap(),
            shard_dirs[0].to_str().unwrap(),
            shard_dirs[1].to_str().unwrap(),
        ],
        &[],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_same_outputs(&whole.join("tiny"), &merged.join("tiny"));
}

#[test]
fn a_killed_run_resumed_gives_the_uninterrupted_result() {
    let tmp = tempfile::tempdir().unwrap();
    let suite = write_suite(tmp.path(), "tiny.toml", TINY);
    let whole = tmp.path().join("whole");
    assert!(
        run_suite(&suite, &whole, &["--threads", "1"], &[])
            .status
            .success()
    );
    let killed = tmp.path().join("killed");
    let o = run_suite(
        &suite,
        &killed,
        &["--threads", "1"],
        &[("UAVFLOW_ABORT_AFTER", "1")],
    );
    assert_eq!(o.status.code(), Some(86), "{}", stderr(&o));
    assert!(!killed.join("tiny/summary.csv").exists());
    let stored = std::fs::read_dir(killed.join("tiny/work")).unwrap().count();
    assert_eq!(stored, 1);
    let o = run_suite(&suite, &killed, &["--resume"], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(killed.join("tiny/manifest.json")).unwrap()).unwrap();
    assert_eq!(manifest["scenarios_resumed"], 1);
    assert_same_outputs(&whole.join("tiny"), &killed.join("tiny"));
}

#[test]
fn a_failing_method_keeps_the_other_methods_rows_and_exits_2() {
    let tmp = tempfile::tempdir().unwrap();
    let text = format!(
        "{TINY}\n[[methods]]\nlabel = \"broken\"\nkind = \"external\"\ncommand = \"echo no luck >&2; exit 1 # {{prev}} {{next}} {{out}}\"\n"
    );
    let suite = write_suite(tmp.path(), "tiny.toml", &text);
    let out = tmp.path().join("out");
    let o = run_suite(&suite, &out, &[], &[]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("failed"), "{}", stderr(&o));
    let summary = std::fs::read_to_string(out.join("tiny/summary.csv")).unwrap();
    let broken: Vec<&str> = summary.lines().filter(|l| l.contains(",broken,")).collect();
    assert_eq!(broken.len(), 3, "{summary}");
    assert!(
        broken
            .iter()
            .all(|l| l.contains("error") && l.contains("no luck")),
        "{broken:?}"
    );
    for label in ["truth-median", "farneback"] {
        let ok_rows = summary
            .lines()
            .filter(|l| l.contains(&format!(",{label},")) && l.contains(",ok,"))
            .count();
        assert!(ok_rows >= 3, "{label} lost rows: {summary}");
    }
}

#[test]
fn an_external_method_runs_a_second_uavflow() {
    let tmp = tempfile::tempdir().unwrap();
    let text = TINY.replace("tilt_deg = [0, 5, 10]", "tilt_deg = [0]").replace(
        "[[methods]]\nlabel = \"farneback\"",
        &format!(
            "[[methods]]\nlabel = \"external-farneback\"\nkind = \"external\"\ncommand = \"'{BIN}' flow --method farneback {{prev}} {{next}} --out {{out}}\"\n\n[[methods]]\nlabel = \"farneback\""
        ),
    );
    let suite = write_suite(tmp.path(), "tiny.toml", &text);
    let out = tmp.path().join("out");
    let o = run_suite(&suite, &out, &[], &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let summary = std::fs::read_to_string(out.join("tiny/summary.csv")).unwrap();
    let epe = |label: &str| -> f64 {
        let line = summary
            .lines()
            .find(|l| l.contains(&format!(",{label},epe_mean_px,")))
            .unwrap_or_else(|| panic!("{label}: {summary}"));
        line.split(',').nth(7).unwrap().parse().unwrap()
    };
    // The same method in-process and through the command (a PNG round trip of 8-bit frames,
    // which are exactly what the method sees in-process too) gives the same field.
    assert!((epe("external-farneback") - epe("farneback")).abs() < 1e-4);
}

#[test]
fn malformed_input_exits_2_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let cases: [(&str, String, &str); 5] = [
        ("syntax", TINY.replace("[sweep]", "[sweep"), "tiny.toml"),
        ("unknown key", TINY.replace("metrics =", "metircs ="), "metrics"),
        ("bad value", TINY.replace("frames = 3", "frames = 1"), "frames"),
        (
            "wrong type",
            TINY.replace("width = 64", "width = \"wide\""),
            "base.width",
        ),
        (
            "bad parameter",
            TINY.replace("flow = \"truth\"", "flow = \"truth\", altitud_m = 3"),
            "altitud_m",
        ),
    ];
    for (what, text, needle) in cases {
        let suite = write_suite(tmp.path(), "tiny.toml", &text);
        let o = run_suite(&suite, &out, &[], &[]);
        assert_eq!(o.status.code(), Some(2), "{what}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{what}: {}", stderr(&o));
    }
    let o = uavflow(
        &["run", "--suite", "speed-tlt", "--out", out.to_str().unwrap()],
        &[],
    );
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("speed-tilt"), "{}", stderr(&o));
    let suite = write_suite(tmp.path(), "tiny.toml", TINY);
    let o = run_suite(&suite, &out, &["--shard", "2/2"], &[]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--shard"), "{}", stderr(&o));
}

#[test]
fn list_suites_names_every_builtin() {
    let o = uavflow(&["list", "suites"], &[]);
    assert!(o.status.success());
    let text = String::from_utf8_lossy(&o.stdout);
    for name in [
        "speed-scenes",
        "speed-tilt",
        "speed-altitude",
        "ttc-wall",
        "frontal-course",
        "flow-methods",
        "nightly",
        "paper",
    ] {
        assert!(text.contains(name), "{name} missing: {text}");
    }
}
