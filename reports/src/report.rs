//! `uavflow report DIR`: tables, plots and `index.html` from saved results.
//!
//! DIR is a suite directory (holding `summary.csv`) or a run directory holding several suite
//! directories; for the latter every suite gets its report and DIR gets an `index.html`
//! linking them. Per suite:
//! - `tables/NAME.{md,csv,tex}` for every table the data supports ([`crate::paper_tables`])
//!   and `tables/tables.md` with all of them;
//! - `plots/NAME.{png,svg}` for every figure the data supports ([`crate::figures`]), and
//!   `plots/sample-SCENE.png`, sample frames rendered by the report step ([`crate::samples`]);
//! - `index.html`: one static page (inline CSS, no scripts, no external URLs, so it opens
//!   offline) with every table inline, links to their files, every plot, and the manifest
//!   (`manifest.json` from the runner; its absence is noted, not an error).
//!
//! What is drawn follows from the data. The suite's `[report]` request (the manifest's
//! `report_tables` / `report_plots`) is checked against what was drawn: a requested name that
//! was not drawn is listed on the page with the reason (no such name, or no data for it).

use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

use crate::error::ReportError;
use crate::figures::all_figures;
use crate::gate::suite_dirs;
use crate::lookup::Lookup;
use crate::paper_tables::all_tables;
use crate::results_io::{is_suite_dir, read_results, write_atomic};
use crate::table::Table;

/// Table names this crate can draw (the `[report].tables` vocabulary).
pub const KNOWN_TABLES: [&str; 9] = [
    "speed-table-ii",
    "speed-table-iii",
    "speed-table-iv",
    "detection-per-run",
    "detection-per-obstacle",
    "ttc-summary",
    "flow-methods",
    "metrics",
    "tables",
];

/// Plot names this crate can draw (the `[report].plots` vocabulary; numbered figures such as
/// `ttc-vs-time-00` answer to their stem).
pub const KNOWN_PLOTS: [&str; 8] = [
    "speed-error-vs-tilt",
    "speed-error-vs-altitude",
    "speed-error-per-frame",
    "ttc-vs-time",
    "detection-rate-vs-distance",
    "detection-rate-vs-ttc",
    "detection-lead-distance",
    "flow-epe-vs-runtime",
];

/// What one suite's report wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct SuiteReport {
    pub suite: String,
    pub dir: PathBuf,
    /// `tables/NAME.md` of every table.
    pub tables: Vec<PathBuf>,
    /// `plots/NAME.png` and `.svg` of every plot.
    pub plots: Vec<PathBuf>,
    pub index: PathBuf,
    /// Requested names that were not drawn, with the reason.
    pub not_drawn: Vec<String>,
}

/// What `build_report` wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct ReportSummary {
    pub suites: Vec<SuiteReport>,
    /// The top `index.html` (the suite's own for a suite directory).
    pub index: PathBuf,
}

/// Builds the report of a suite directory, or of every suite under a run directory.
pub fn build_report(dir: &Path) -> Result<ReportSummary, ReportError> {
    if is_suite_dir(dir) {
        let s = build_suite_report(dir)?;
        let index = s.index.clone();
        return Ok(ReportSummary {
            suites: vec![s],
            index,
        });
    }
    let mut suites = Vec::new();
    for d in suite_dirs(dir)? {
        suites.push(build_suite_report(&d)?);
    }
    let index = dir.join("index.html");
    write_atomic(&index, top_index_html(dir, &suites).as_bytes())?;
    Ok(ReportSummary { suites, index })
}

fn create_dir(path: &Path) -> Result<(), ReportError> {
    fs::create_dir_all(path).map_err(|e| ReportError::io(path, e))
}

/// The manifest as JSON, `None` when absent; a present but unreadable one is an error.
fn read_manifest(dir: &Path) -> Result<Option<serde_json::Value>, ReportError> {
    let path = dir.join("manifest.json");
    if !path.exists() {
        return Ok(None);
    }
    let bytes = fs::read(&path).map_err(|e| ReportError::io(&path, e))?;
    serde_json::from_slice(&bytes)
        .map(Some)
        .map_err(|e| ReportError::corrupt(&path, e))
}

fn requested(manifest: Option<&serde_json::Value>, key: &str) -> Vec<String> {
    manifest
        .and_then(|m| m.get(key))
        .and_then(|v| v.as_array())
        .map(|a| a.iter().filter_map(|v| v.as_str().map(str::to_string)).collect())
        .unwrap_or_default()
}

/// Builds one suite's report.
pub fn build_suite_report(dir: &Path) -> Result<SuiteReport, ReportError> {
    let results = read_results(dir)?;
    let manifest = read_manifest(dir)?;
    let lk = Lookup::new(&results);
    let tables = all_tables(&lk)?;
    let figures = all_figures(&lk);

    let tdir = dir.join("tables");
    let pdir = dir.join("plots");
    create_dir(&tdir)?;
    create_dir(&pdir)?;
    let mut table_paths = Vec::new();
    let mut all_md = String::new();
    for t in &tables {
        let md = tdir.join(format!("{}.md", t.name));
        write_atomic(&md, t.to_markdown().as_bytes())?;
        write_atomic(&tdir.join(format!("{}.tex", t.name)), t.to_latex().as_bytes())?;
        let mut df = t.df.clone();
        crate::results_io::write_dataframe(&tdir, &t.name, &mut df, false)?;
        all_md += &t.to_markdown();
        all_md.push('\n');
        table_paths.push(md);
    }
    write_atomic(&tdir.join("tables.md"), all_md.as_bytes())?;
    let mut plot_paths = Vec::new();
    for f in &figures {
        plot_paths.extend(f.save(&pdir)?);
    }

    let (samples, sample_failures) = crate::samples::write_samples(&pdir, &results.scenarios)?;
    plot_paths.extend(samples.iter().cloned());
    let sample_names: Vec<String> = samples
        .iter()
        .filter_map(|p| p.file_stem().map(|s| s.to_string_lossy().into_owned()))
        .collect();
    let mut not_drawn = sample_failures;
    for name in requested(manifest.as_ref(), "report_tables") {
        if !tables.iter().any(|t| t.name == name) {
            let why = if KNOWN_TABLES.contains(&name.as_str()) {
                "no data for it"
            } else {
                "unknown table name"
            };
            not_drawn.push(format!("table `{name}`: {why}"));
        }
    }
    for name in requested(manifest.as_ref(), "report_plots") {
        let drawn = figures
            .iter()
            .any(|f| f.name == name || f.name.starts_with(&format!("{name}-")))
            || (name == "detection-lead-distance"
                && figures.iter().any(|f| f.name == "detection-rate-vs-distance"));
        if !drawn {
            let why = if KNOWN_PLOTS.contains(&name.as_str()) {
                "no data for it"
            } else {
                "unknown plot name"
            };
            not_drawn.push(format!("plot `{name}`: {why}"));
        }
    }

    let index = dir.join("index.html");
    let names: Vec<String> = figures.iter().map(|f| f.name.clone()).collect();
    write_atomic(
        &index,
        suite_index_html(
            &results.suite,
            &tables,
            &names,
            &sample_names,
            manifest.as_ref(),
            &not_drawn,
        )
        .as_bytes(),
    )?;
    Ok(SuiteReport {
        suite: results.suite.clone(),
        dir: dir.to_path_buf(),
        tables: table_paths,
        plots: plot_paths,
        index,
        not_drawn,
    })
}

/// Escapes text for HTML.
#[must_use]
pub fn html_escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

const STYLE: &str = "body{font-family:sans-serif;margin:2em;max-width:1200px;color:#222}\
table{border-collapse:collapse;margin:0.5em 0 0.3em 0;font-size:0.85em}\
th,td{border:1px solid #bbb;padding:3px 6px;text-align:right;white-space:nowrap}th{background:#eee}\
td:first-child,th:first-child{text-align:left}.caption{font-size:0.85em;color:#555;max-width:1000px}\
img{max-width:100%;border:1px solid #ddd;margin:0.5em 0}code{background:#f4f4f4}\
.scroll{overflow-x:auto}";

fn page(title: &str, body: &str) -> String {
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n\
         <style>{STYLE}</style>\n</head>\n<body>\n{body}</body>\n</html>\n",
        html_escape(title)
    )
}

fn manifest_html(manifest: Option<&serde_json::Value>) -> String {
    let Some(m) = manifest else {
        return "<p>No <code>manifest.json</code> in this directory.</p>\n".into();
    };
    let mut out = String::from("<table>\n");
    if let Some(obj) = m.as_object() {
        for (k, v) in obj {
            let shown = match v {
                serde_json::Value::String(s) => s.clone(),
                other => other.to_string(),
            };
            let _ = writeln!(
                out,
                "<tr><th>{}</th><td>{}</td></tr>",
                html_escape(k),
                html_escape(&shown)
            );
        }
    }
    out += "</table>\n";
    out
}

fn table_html(t: &Table) -> String {
    let mut out = format!(
        "<h3 id=\"{}\">{}</h3>\n<div class=\"scroll\"><table>\n<tr>",
        t.name,
        html_escape(&t.title)
    );
    for d in &t.display {
        let _ = write!(out, "<th>{}</th>", html_escape(&d.header));
    }
    out += "</tr>\n";
    for row in t.cells() {
        out += "<tr>";
        for c in row {
            let _ = write!(out, "<td>{}</td>", html_escape(&c));
        }
        out += "</tr>\n";
    }
    let _ = writeln!(
        out,
        "</table></div>\n<p class=\"caption\">{} Files: <a href=\"tables/{n}.md\">Markdown</a>, \
         <a href=\"tables/{n}.csv\">CSV</a>, <a href=\"tables/{n}.tex\">LaTeX</a>.</p>",
        html_escape(&t.caption),
        n = t.name
    );
    out
}

fn suite_index_html(
    suite: &str,
    tables: &[Table],
    plots: &[String],
    samples: &[String],
    manifest: Option<&serde_json::Value>,
    not_drawn: &[String],
) -> String {
    let mut body = format!(
        "<h1>uavflow report: suite <code>{}</code></h1>\n",
        html_escape(suite)
    );
    body += "<p>Results: <a href=\"summary.csv\">summary.csv</a>, <a href=\"frames.csv\">frames.csv</a>, \
             <a href=\"scenarios.csv\">scenarios.csv</a>, <a href=\"timings.csv\">timings.csv</a> \
             (and Parquet); all tables in <a href=\"tables/tables.md\">tables/tables.md</a>.</p>\n";
    body += "<h2>Contents</h2>\n<ul>\n";
    for t in tables {
        let _ = writeln!(
            body,
            "<li><a href=\"#{}\">{}</a></li>",
            t.name,
            html_escape(&t.title)
        );
    }
    for p in plots {
        let _ = writeln!(body, "<li><a href=\"#plot-{p}\">plot {p}</a></li>");
    }
    body += "</ul>\n";
    if !not_drawn.is_empty() {
        body += "<h2>Requested but not drawn</h2>\n<ul>\n";
        for n in not_drawn {
            let _ = writeln!(body, "<li>{}</li>", html_escape(n));
        }
        body += "</ul>\n";
    }
    body += "<h2>Tables</h2>\n";
    for t in tables {
        body += &table_html(t);
    }
    body += "<h2>Plots</h2>\n";
    for p in plots {
        let _ = writeln!(
            body,
            "<h3 id=\"plot-{p}\">{p}</h3>\n<img src=\"plots/{p}.svg\" alt=\"{p}\" width=\"800\" height=\"500\">\n\
             <p><a href=\"plots/{p}.png\">PNG</a> | <a href=\"plots/{p}.svg\">SVG</a></p>"
        );
    }
    if !samples.is_empty() {
        body += "<h2 id=\"samples\">Sample frames</h2>\n<p class=\"caption\">Rendered by the report step at 160 px \
                 wide from each scene's first scenario: texture | truth flow | Farneback flow (Middlebury colour \
                 wheel, saturation = magnitude / largest truth magnitude, black = invalid) | end-point error \
                 (black 0, red, yellow, white at 2 px and above; gray = no truth).</p>\n";
        for s in samples {
            let _ = writeln!(body, "<h3>{s}</h3>\n<img src=\"plots/{s}.png\" alt=\"{s}\">");
        }
    }
    body += "<h2>Manifest</h2>\n";
    body += &manifest_html(manifest);
    page(&format!("uavflow report: {suite}"), &body)
}

fn top_index_html(dir: &Path, suites: &[SuiteReport]) -> String {
    let mut body = String::from("<h1>uavflow run report</h1>\n<ul>\n");
    for s in suites {
        let rel = s
            .dir
            .strip_prefix(dir)
            .unwrap_or(&s.dir)
            .to_string_lossy()
            .replace('\\', "/");
        let _ = writeln!(
            body,
            "<li><a href=\"{}/index.html\">{}</a>: {} tables, {} plot files</li>",
            html_escape(&rel),
            html_escape(&s.suite),
            s.tables.len(),
            s.plots.len()
        );
    }
    body += "</ul>\n";
    page("uavflow run report", &body)
}
