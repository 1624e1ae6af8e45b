//! Tests of the reports crate on a fixed, hand-built results set (`fixture`): results IO,
//! golden tables (insta), the regression gate, plots and the HTML report.

mod fixture;

use std::fs;
use std::path::Path;

use reports::gate::{self, BaselineRow, Better, Verdict};
use reports::lookup::Lookup;
use reports::paper_tables;
use reports::plots::{Mark, Series, XyChart};
use reports::{build_report, read_results, write_results};

fn written_fixture() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    write_results(dir.path(), &fixture::results()).unwrap();
    dir
}

fn table(name: &str) -> reports::table::Table {
    let r = fixture::results();
    let lk = Lookup::new(&r);
    paper_tables::all_tables(&lk)
        .unwrap()
        .into_iter()
        .find(|t| t.name == name)
        .unwrap_or_else(|| panic!("no table {name}"))
}

#[test]
fn results_round_trip_exactly_and_write_the_same_bytes_twice() {
    let results = fixture::results();
    let a = written_fixture();
    let b = written_fixture();
    for f in [
        "frames.csv",
        "frames.parquet",
        "summary.csv",
        "summary.parquet",
        "scenarios.csv",
        "timings.csv",
    ] {
        let (x, y) = (
            fs::read(a.path().join(f)).unwrap(),
            fs::read(b.path().join(f)).unwrap(),
        );
        assert!(!x.is_empty(), "{f}");
        assert_eq!(x, y, "{f} differs between two writes of the same rows");
    }
    let back = read_results(a.path()).unwrap();
    assert_eq!(back, results);
    // The header is the contract's field order.
    let summary = fs::read_to_string(a.path().join("summary.csv")).unwrap();
    assert!(
        summary.starts_with(
            "suite,scenario,scene,method,metric,version,aggregation,value,count,status,message\n"
        )
    );
}

#[test]
fn parquet_alone_reads_back_the_same_rows() {
    let dir = written_fixture();
    for f in ["frames.csv", "summary.csv"] {
        fs::remove_file(dir.path().join(f)).unwrap();
    }
    let back = read_results(dir.path()).unwrap();
    let want = fixture::results();
    assert_eq!(back.summary, want.summary);
    assert_eq!(back.frames, want.frames);
}

#[test]
fn corrupt_results_files_are_errors_naming_the_file() {
    let dir = written_fixture();
    fs::write(dir.path().join("summary.csv"), "not,a,summary\n1,2,3\n").unwrap();
    let e = read_results(dir.path()).unwrap_err().to_string();
    assert!(e.contains("summary.csv") && e.contains("header"), "{e}");

    let dir = written_fixture();
    let text = fs::read_to_string(dir.path().join("timings.csv")).unwrap();
    fs::write(
        dir.path().join("timings.csv"),
        text.replacen(",12.5,", ",fast,", 1),
    )
    .unwrap();
    let e = read_results(dir.path()).unwrap_err().to_string();
    assert!(e.contains("timings.csv"), "{e}");

    let dir = written_fixture();
    fs::remove_file(dir.path().join("frames.csv")).unwrap();
    fs::write(dir.path().join("frames.parquet"), b"PAR1 garbage").unwrap();
    let e = read_results(dir.path()).unwrap_err().to_string();
    assert!(e.contains("frames.parquet"), "{e}");

    let empty = tempfile::tempdir().unwrap();
    let e = read_results(empty.path()).unwrap_err().to_string();
    assert!(e.contains("summary.csv"), "{e}");
}

#[test]
fn golden_markdown_tables() {
    for name in [
        "speed-table-ii",
        "speed-table-iii",
        "speed-table-iv",
        "detection-per-run",
        "detection-per-obstacle",
        "ttc-summary",
        "flow-methods",
    ] {
        insta::assert_snapshot!(name, table(name).to_markdown());
    }
}

#[test]
fn speed_table_cells_come_from_the_right_method_and_published_row() {
    let t = table("speed-table-ii");
    let col = |name: &str| -> Vec<Option<f64>> {
        t.df.column(name)
            .unwrap()
            .as_materialized_series()
            .f64()
            .unwrap()
            .iter()
            .collect()
    };
    // Rows: forest median, forest mean, city median, city mean, water median, water mean.
    // Fixture: V_N mean = base + k, scenario k = 0 forest, 1 city, 2 water.
    assert_eq!(
        col("estimator_vn_mean"),
        [0.5, -7.0, 1.5, -6.0, 2.5, -5.0].map(Some)
    );
    assert_eq!(
        col("analytic_vn_mean"),
        [0.01, -0.02, 1.01, 0.98, 2.01, 1.98].map(Some)
    );
    assert_eq!(
        col("geometric_vn_mean"),
        [0.05, 0.05, 1.05, 1.05, 2.05, 2.05].map(Some)
    );
    assert_eq!(
        col("published_vn_mean"),
        [0.6, -7.3, -0.3, -4.2, -25.0, -21.5].map(Some)
    );
    let delta = col("delta_estimator_vn_mean");
    for (d, want) in delta.iter().zip([
        0.5 - 0.6,
        -7.0 + 7.3,
        1.5 + 0.3,
        -6.0 + 4.2,
        2.5 + 25.0,
        -5.0 + 21.5,
    ]) {
        assert!((d.unwrap() - want).abs() < 1e-12);
    }
    assert!(t.caption.contains("f = 1109 px") && t.caption.contains("f = 1109 px at 1280x720"));

    let iv = table("speed-table-iv");
    let f: Vec<Option<f64>> = iv
        .df
        .column("formula_vn_mean")
        .unwrap()
        .as_materialized_series()
        .f64()
        .unwrap()
        .iter()
        .collect();
    assert!((f[0].unwrap() - 6.25).abs() < 1e-12, "25*100/80 - 25");
    assert!((f[2].unwrap() + 25.0 / 6.0).abs() < 1e-12, "25*100/120 - 25");
}

#[test]
fn frontal_tally_counts_runs_and_obstacles() {
    let t = table("detection-per-run");
    let cells = t.cells();
    // scale-expansion: run 1 missed one obstacle -> runs 2/1/1, obstacles 8/7/1.
    assert_eq!(cells[0][1..].join(" "), "runs 23 20 3 87.0 2 1 1 50.0");
    assert_eq!(cells[1][1..].join(" "), "obstacles 107 104 3 97.0 8 7 1 87.5");
    assert_eq!(cells[2][1..].join(" "), "runs 23 20 3 87.0 2 2 0 100.0");
}

#[test]
fn latex_and_csv_tables_are_written_for_every_table() {
    let dir = written_fixture();
    let summary = build_report(dir.path()).unwrap();
    let s = &summary.suites[0];
    assert!(s.tables.len() >= 8, "{:?}", s.tables);
    for md in &s.tables {
        let tex = fs::read_to_string(md.with_extension("tex")).unwrap();
        assert!(tex.contains("\\begin{tabular}") && tex.contains("\\end{table}"));
        assert!(
            !tex.contains("_mps") || tex.contains("\\_mps"),
            "unescaped underscore in {}",
            md.display()
        );
        let csv = fs::read_to_string(md.with_extension("csv")).unwrap();
        assert!(csv.lines().count() >= 2, "{}", md.display());
    }
    let csv = fs::read_to_string(dir.path().join("tables/speed-table-ii.csv")).unwrap();
    assert!(csv.starts_with("scene,rule,published_vn_mean,published_ve_mean,"));
}

fn baseline_row(metric: &str, value: f64, tolerance: f64, better: Better) -> BaselineRow {
    BaselineRow {
        suite: fixture::SUITE.into(),
        scenario: "scene=forest".into(),
        method: "farneback".into(),
        metric: metric.into(),
        value,
        tolerance,
        better,
    }
}

#[test]
fn gate_flags_a_worsened_metric_and_passes_one_within_tolerance() {
    let current = fixture::results().summary; // forest farneback epe_mean_px = 0.25
    let within = gate::compare(
        &[baseline_row("epe_mean_px", 0.24, 0.02, Better::Lower)],
        &current,
    );
    assert_eq!(within.rows[0].verdict, Verdict::Within);
    assert!(within.passed());
    let worse = gate::compare(
        &[baseline_row("epe_mean_px", 0.20, 0.02, Better::Lower)],
        &current,
    );
    assert_eq!(worse.rows[0].verdict, Verdict::Regressed);
    assert!(!worse.passed());
    let better = gate::compare(
        &[baseline_row("epe_mean_px", 0.50, 0.02, Better::Lower)],
        &current,
    );
    assert_eq!(better.rows[0].verdict, Verdict::Improved);
    assert!(better.passed());
    // `higher`: fl_all_pct = 1.5 against 2.0 is a regression when higher is better.
    let higher = gate::compare(&[baseline_row("fl_all_pct", 2.0, 0.1, Better::Higher)], &current);
    assert_eq!(higher.rows[0].verdict, Verdict::Regressed);
    // A missing row or a row without a value fails the gate.
    let missing = gate::compare(
        &[baseline_row("no_such_metric", 1.0, 0.1, Better::Lower), {
            let mut r = baseline_row("aae_deg", 1.0, 0.1, Better::Lower);
            r.method = "horn-schunck".into();
            r
        }],
        &current,
    );
    assert_eq!(missing.count(Verdict::Missing), 2);
    assert!(!missing.passed());
    let md = missing.to_markdown();
    assert!(
        md.contains("| missing | fixture | scene=forest | farneback | no_such_metric |"),
        "{md}"
    );
}

#[test]
fn gate_compares_signed_errors_by_magnitude() {
    // median at scene=forest: V_N error mean 0.5; a baseline of -0.45 with tolerance 0.1 is
    // within (|0.5| vs |-0.45|), one of 0.2 is a regression, one of -1.0 an improvement.
    let current = fixture::results().summary;
    let row = |v: f64| {
        let mut r = baseline_row("v_north_error_mean_mps", v, 0.1, Better::Lower);
        r.method = "median".into();
        r
    };
    let verdicts: Vec<Verdict> = gate::compare(&[row(-0.45), row(0.2), row(-1.0)], &current)
        .rows
        .iter()
        .map(|r| r.verdict)
        .collect();
    assert_eq!(verdicts, [Verdict::Within, Verdict::Regressed, Verdict::Improved]);
}

#[test]
fn updated_baseline_round_trips_and_passes_against_the_same_run() {
    let dir = written_fixture();
    let rows = gate::baseline_from(&gate::current_summary(dir.path()).unwrap());
    assert!(rows.iter().all(|r| !r.metric.ends_with("_ms")));
    assert!(rows.iter().all(|r| r.tolerance >= 0.0));
    let count = rows.iter().find(|r| r.metric == "obstacles_detected").unwrap();
    let epe = rows.iter().find(|r| r.metric == "epe_mean_px").unwrap();
    assert_eq!((epe.tolerance, epe.better), (0.05, Better::Lower));
    assert_eq!(
        rows.iter().find(|r| r.metric == "detection_rate").unwrap().better,
        Better::Higher
    );
    let _ = count;
    let path = dir.path().join("baselines/nightly.csv");
    gate::write_baseline(&path, &rows).unwrap();
    assert_eq!(gate::read_baseline(&path).unwrap(), rows);
    let report = gate::run_gate(&path, dir.path()).unwrap();
    assert!(report.passed());
    assert_eq!(report.count(Verdict::Within), rows.len());
}

#[test]
fn corrupt_baselines_are_errors_naming_file_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("base.csv");
    let cases = [
        ("suite,scenario,method\n", "header"),
        ("", "empty"),
        (
            format!("{}\na,b,c,d,1.0,0.1,sideways\n", gate::BASELINE_HEADER).leak() as &str,
            "line 2, better",
        ),
        (
            format!("{}\na,b,c,d,one,0.1,lower\n", gate::BASELINE_HEADER).leak(),
            "line 2, value",
        ),
        (
            format!("{}\na,b,c,d,1,-0.1,lower\n", gate::BASELINE_HEADER).leak(),
            "line 2, tolerance",
        ),
        (
            format!("{}\na,b,c,d,1,0.1\n", gate::BASELINE_HEADER).leak(),
            "line 2, row",
        ),
    ];
    for (text, want) in cases {
        fs::write(&p, text).unwrap();
        let e = gate::read_baseline(&p).unwrap_err().to_string();
        assert!(e.contains("base.csv") && e.contains(want), "{text:?}: {e}");
    }
}

fn decode_png(bytes: &[u8]) -> image::RgbImage {
    image::load_from_memory_with_format(bytes, image::ImageFormat::Png)
        .unwrap()
        .to_rgb8()
}

fn sample_chart() -> XyChart {
    XyChart {
        name: "sample".into(),
        title: "Sample chart".into(),
        x_label: "x (m)".into(),
        y_label: "y (m/s)".into(),
        series: vec![
            Series::new(
                "line",
                (0..20).map(|i| (f64::from(i), f64::from(i * i))).collect(),
                Mark::Line,
            ),
            Series::new("points", vec![(2.0, 50.0), (10.0, 300.0)], Mark::Points),
        ],
        size: (640, 400),
    }
}

#[test]
fn plots_are_valid_png_and_svg_of_the_expected_size_and_not_blank() {
    let chart = sample_chart();
    let png = decode_png(&chart.to_png().unwrap());
    assert_eq!(png.dimensions(), (640, 400));
    let white = png.pixels().filter(|p| p.0 == [255, 255, 255]).count();
    let total = (640 * 400) as usize;
    assert!(white < total * 99 / 100, "almost blank: {white} of {total} white");
    assert!(white > total / 2, "the background should be white");
    // Coloured series pixels exist (the first two palette colours: black and orange).
    assert!(
        png.pixels().any(|p| p.0 == [230, 159, 0]),
        "no orange marker drawn"
    );
    // The title is rendered: dark pixels in the top band where the caption sits.
    let dark_top = (0..640)
        .flat_map(|x| (0..30).map(move |y| (x, y)))
        .filter(|&(x, y)| png.get_pixel(x, y).0[0] < 100)
        .count();
    assert!(dark_top > 50, "no title text drawn ({dark_top} dark pixels)");

    let svg = chart.to_svg().unwrap();
    assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(
        svg.contains("width=\"640\"") && svg.contains("height=\"400\""),
        "{}",
        &svg[..200]
    );
    assert!(svg.contains("Sample chart") && svg.contains("polyline"));
}

#[test]
fn report_writes_tables_plots_and_an_offline_index() {
    let dir = written_fixture();
    let summary = build_report(dir.path()).unwrap();
    let s = &summary.suites[0];
    let html = fs::read_to_string(&s.index).unwrap();
    assert!(
        !html.contains("http://") && !html.contains("https://"),
        "index.html must work offline"
    );
    assert!(html.contains("No <code>manifest.json</code>"));
    // Every local link and image of the page exists.
    for part in html.split("href=\"").skip(1).chain(html.split("src=\"").skip(1)) {
        let target = &part[..part.find('"').unwrap()];
        if target.starts_with('#') {
            continue;
        }
        assert!(dir.path().join(target).is_file(), "broken link {target}");
    }
    for name in [
        "speed-error-vs-tilt",
        "speed-error-vs-altitude",
        "ttc-vs-time-00",
        "detection-rate-vs-distance",
        "detection-rate-vs-ttc",
        "flow-epe-vs-runtime",
    ] {
        let png = decode_png(&fs::read(dir.path().join(format!("plots/{name}.png"))).unwrap());
        assert_eq!(png.dimensions(), reports::plots::DEFAULT_SIZE, "{name}");
        assert!(
            html.contains(&format!("plots/{name}.svg")),
            "{name} not on the page"
        );
    }
    assert!(html.contains("Speed paper, Table II"));
    // Sample frames: four 160-px panels with 4-px gaps, height in the scenario's proportion.
    for (scene, height) in [("forest", 90), ("wall", 120), ("course", 120)] {
        let img = decode_png(&fs::read(dir.path().join(format!("plots/sample-{scene}.png"))).unwrap());
        assert_eq!(img.dimensions(), (4 * 160 + 12, height), "{scene}");
        let distinct: std::collections::BTreeSet<[u8; 3]> = img.pixels().map(|p| p.0).collect();
        assert!(distinct.len() > 100, "{scene}: only {} colours", distinct.len());
        assert!(html.contains(&format!("plots/sample-{scene}.png")));
    }
}

#[test]
fn run_dir_with_several_suites_gets_a_top_index_and_manifest_is_shown() {
    let run = tempfile::tempdir().unwrap();
    let mut other = fixture::results();
    other.suite = "second".into();
    for r in &mut other.summary {
        r.suite = "second".into();
    }
    write_results(&run.path().join("fixture"), &fixture::results()).unwrap();
    write_results(&run.path().join("second"), &other).unwrap();
    fs::write(
        run.path().join("fixture/manifest.json"),
        r#"{"suite":"fixture","git_revision":"abc123","threads":2,"report_tables":["speed-table-ii","no-such-table"]}"#,
    )
    .unwrap();
    let summary = build_report(run.path()).unwrap();
    assert_eq!(summary.suites.len(), 2);
    let top = fs::read_to_string(run.path().join("index.html")).unwrap();
    assert!(top.contains("href=\"fixture/index.html\"") && top.contains("href=\"second/index.html\""));
    let first = fs::read_to_string(run.path().join("fixture/index.html")).unwrap();
    assert!(first.contains("abc123") && first.contains("git_revision"));
    assert!(first.contains("no-such-table") && first.contains("unknown table name"));
    assert_eq!(
        summary.suites[0].not_drawn,
        ["table `no-such-table`: unknown table name"]
    );

    fs::write(run.path().join("second/manifest.json"), "{ not json").unwrap();
    let e = build_report(run.path()).unwrap_err().to_string();
    assert!(e.contains("manifest.json"), "{e}");
}

#[test]
fn empty_directory_is_an_error_naming_it() {
    let d = tempfile::tempdir().unwrap();
    let e = build_report(d.path()).unwrap_err().to_string();
    assert!(
        e.contains(&d.path().display().to_string()) && e.contains("summary.csv"),
        "{e}"
    );
    let _ = Path::new("");
}
