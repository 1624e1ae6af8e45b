//! The paper tables, built from one suite's results beside the published values
//! ([`crate::published`]), and the generic tables every suite gets.
//!
//! Which tables a suite gets follows from its data, not its name (the names agree with
//! the suite TOML's `[report]` names; see [`crate::report`] for how a request is treated):
//! - `speed-table-ii`: speed metrics on forest/city/water scenarios at zero tilt and zero
//!   altitude error (one row per scene and rule);
//! - `speed-table-iii`: forest scenarios at zero altitude error with at least two tilts;
//! - `speed-table-iv`: forest scenarios at zero tilt with at least two altitude errors;
//! - `detection-per-run` (the frontal paper's Table II): `obstacles_total` / `obstacles_detected` present;
//! - `ttc-summary`: any `ttc_*` / `alarm_*` metric;
//! - `flow-methods`: `epe_mean_px` present;
//! - `detection-per-obstacle`: `obstacle_<id>_detected` metrics present;
//! - `metrics`: every suite, one row per scenario x method, one column per metric.
//!
//! Several scenarios of one configuration (seeds) are averaged. Deltas are ours minus
//! published. Numbers are shown with two decimals (m/s, px, degrees) and kept at full
//! precision in the CSV.

use crate::error::ReportError;
use crate::lookup::{self, Lookup, SpeedRole, focal_px};
use crate::published::{self, Rule, SpeedError};
use crate::table::{DisplayColumn, Table, TableBuilder};

/// Mean and std of [V_N; V_E] of one method over scenarios.
#[derive(Clone, Copy, Default)]
struct Measured {
    mean: [Option<f64>; 2],
    std: [Option<f64>; 2],
}

fn measured(lk: &Lookup, scenarios: &[&str], method: Option<&str>) -> Measured {
    let Some(m) = method else {
        return Measured::default();
    };
    Measured {
        mean: [
            lk.mean_over(scenarios, m, lookup::V_NORTH_MEAN),
            lk.mean_over(scenarios, m, lookup::V_EAST_MEAN),
        ],
        std: [
            lk.mean_over(scenarios, m, lookup::V_NORTH_STD),
            lk.mean_over(scenarios, m, lookup::V_EAST_STD),
        ],
    }
}

fn sub(a: Option<f64>, b: Option<f64>) -> Option<f64> {
    Some(a? - b?)
}

/// Columns of one speed-table row, accumulated.
#[derive(Default)]
struct SpeedColumns {
    keys: Vec<Vec<String>>,
    published: Vec<SpeedError>,
    analytic: Vec<Measured>,
    estimator: Vec<Measured>,
    geometric: Vec<Measured>,
    formula: Vec<Option<f64>>,
}

impl SpeedColumns {
    fn push(
        &mut self,
        key: Vec<String>,
        p: SpeedError,
        a: Measured,
        e: Measured,
        g: Measured,
        f: Option<f64>,
    ) {
        self.keys.push(key);
        self.published.push(p);
        self.analytic.push(a);
        self.estimator.push(e);
        self.geometric.push(g);
        self.formula.push(f);
    }

    fn build(
        &self,
        name: &str,
        title: &str,
        caption: String,
        key_names: &[&str],
        with_formula: bool,
    ) -> Result<Table, ReportError> {
        let mut b = TableBuilder::default();
        let mut display = Vec::new();
        for (i, k) in key_names.iter().enumerate() {
            b.text(k, self.keys.iter().map(|r| r[i].clone()).collect());
            display.push(DisplayColumn::single(k, k, 2));
        }
        let axes = ["vn", "ve"];
        for (ai, ax) in axes.iter().enumerate() {
            b.number(
                &format!("published_{ax}_mean"),
                self.published.iter().map(|p| Some(p.mean[ai])).collect(),
            );
        }
        for (ai, ax) in axes.iter().enumerate() {
            b.number(
                &format!("published_{ax}_std"),
                self.published.iter().map(|p| Some(p.std[ai])).collect(),
            );
        }
        display.push(DisplayColumn::pair(
            "published mean",
            "published_vn_mean",
            "published_ve_mean",
            2,
        ));
        display.push(DisplayColumn::pair(
            "published std",
            "published_vn_std",
            "published_ve_std",
            2,
        ));
        if with_formula {
            b.number("formula_vn_mean", self.formula.clone());
            display.push(DisplayColumn::single(
                "analytic formula V_N",
                "formula_vn_mean",
                2,
            ));
        }
        for (label, rows) in [
            ("analytic", &self.analytic),
            ("estimator", &self.estimator),
            ("geometric", &self.geometric),
        ] {
            for (ai, ax) in axes.iter().enumerate() {
                b.number(
                    &format!("{label}_{ax}_mean"),
                    rows.iter().map(|m| m.mean[ai]).collect(),
                );
            }
            for (ai, ax) in axes.iter().enumerate() {
                b.number(
                    &format!("{label}_{ax}_std"),
                    rows.iter().map(|m| m.std[ai]).collect(),
                );
            }
            for (ai, ax) in axes.iter().enumerate() {
                b.number(
                    &format!("delta_{label}_{ax}_mean"),
                    rows.iter()
                        .zip(&self.published)
                        .map(|(m, p)| sub(m.mean[ai], Some(p.mean[ai])))
                        .collect(),
                );
            }
            let shown = match label {
                "analytic" => "truth flow",
                "estimator" => "ours",
                _ => "speed-geometric",
            };
            display.push(DisplayColumn::pair(
                &format!("{shown} mean"),
                &format!("{label}_vn_mean"),
                &format!("{label}_ve_mean"),
                2,
            ));
            display.push(DisplayColumn::pair(
                &format!("{shown} std"),
                &format!("{label}_vn_std"),
                &format!("{label}_ve_std"),
                2,
            ));
            display.push(DisplayColumn::pair(
                &format!("delta {shown}"),
                &format!("delta_{label}_vn_mean"),
                &format!("delta_{label}_ve_mean"),
                2,
            ));
        }
        Ok(Table {
            name: name.to_string(),
            title: title.to_string(),
            caption,
            df: b.build(name)?,
            display,
        })
    }
}

fn near(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// The caption of the speed tables: the published assumptions and this run's camera and flight.
fn speed_caption(lk: &Lookup, scenarios: &[&str], what: &str, methods: [Option<&str>; 3]) -> String {
    let run = scenarios
        .first()
        .and_then(|s| lk.scenario(s))
        .map(|s| {
            format!(
                "This run: f = {:.0} px at {}x{} (HFOV {} deg), reference altitude {} m, {} m/s, {} frames at {} Hz.",
                focal_px(s),
                s.width,
                s.height,
                s.hfov_deg,
                s.altitude_m,
                s.speed_mps,
                s.frames,
                s.fps
            )
        })
        .unwrap_or_else(|| "This run's camera is unknown (no scenarios.csv).".into());
    let names = |m: Option<&str>| m.unwrap_or("none").to_string();
    format!(
        "{what} Errors are estimate - truth in m/s as [V_N; V_E]; deltas are ours - published (mean). \
         Published: {} m, {} m/s, 1280x720 at 30 Hz; the paper gives no focal length, assumed \
         f = {} px (HFOV about 60 deg). {run} Methods: truth flow = `{}`, ours = `{}`, \
         speed-geometric = `{}`.",
        published::SPEED_PAPER_ALTITUDE_M,
        published::SPEED_PAPER_SPEED_MPS,
        published::SPEED_PAPER_FOCAL_PX,
        names(methods[0]),
        names(methods[1]),
        names(methods[2]),
    )
}

/// Scenarios of a scene at the given tilt and altitude error (all of the scene when the
/// parameters are unknown and both are zero).
fn scenarios_at<'a>(lk: &Lookup<'a>, scene: &str, tilt: f64, dh: f64) -> Vec<&'a str> {
    lk.scenario_ids
        .iter()
        .copied()
        .filter(|id| lk.scene(id) == scene)
        .filter(|id| match lk.scenario(id) {
            Some(s) => near(s.tilt_deg, tilt) && near(s.altitude_error_m, dh),
            None => near(tilt, 0.0) && near(dh, 0.0),
        })
        .collect()
}

fn has_speed_values(lk: &Lookup, scenarios: &[&str]) -> bool {
    lk.methods
        .iter()
        .any(|m| speed_role(m).is_some() && lk.mean_over(scenarios, m, lookup::V_NORTH_MEAN).is_some())
}

use crate::lookup::speed_role;

/// The speed paper's Table II (scenes x rule), when the data has it.
pub fn speed_table_ii(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    let mut cols = SpeedColumns::default();
    let geo = lk.method_for(SpeedRole::Geometric);
    let mut used = [None, None, geo];
    let mut first_scenarios = Vec::new();
    for (scene, rule, p) in published::SPEED_TABLE_II {
        let sc = scenarios_at(lk, scene, 0.0, 0.0);
        if !has_speed_values(lk, &sc) {
            continue;
        }
        let a = lk.method_for(SpeedRole::Analytic(rule));
        let e = lk.method_for(SpeedRole::Estimator(rule));
        if a.is_none() && e.is_none() {
            continue; // the suite runs no estimator with this rule
        }
        if rule == Rule::Median {
            used[0] = used[0].or(a);
            used[1] = used[1].or(e);
        }
        if first_scenarios.is_empty() {
            first_scenarios = sc.clone();
        }
        cols.push(
            vec![scene.to_string(), rule.name().to_string()],
            p,
            measured(lk, &sc, a),
            measured(lk, &sc, e),
            measured(lk, &sc, geo),
            None,
        );
    }
    if cols.keys.is_empty() {
        return Ok(None);
    }
    let caption = speed_caption(
        lk,
        &first_scenarios,
        "Speed paper Table II: level flight over three scenes, global flow by the median or the mean rule \
         (truth flow and ours use the rule of the row; speed-geometric has no rule).",
        used,
    );
    cols.build(
        "speed-table-ii",
        "Speed paper, Table II: error by scene",
        caption,
        &["scene", "rule"],
        false,
    )
    .map(Some)
}

/// The speed paper's Table III (tilt) or IV (altitude difference), when the data has it.
fn speed_sweep_table(lk: &Lookup, tilt: bool) -> Result<Option<Table>, ReportError> {
    let scene = "forest";
    let values: Vec<f64> = {
        let mut v: Vec<f64> = lk
            .results
            .scenarios
            .iter()
            .filter(|s| s.scene == scene)
            .filter(|s| {
                if tilt {
                    near(s.altitude_error_m, 0.0)
                } else {
                    near(s.tilt_deg, 0.0)
                }
            })
            .map(|s| if tilt { s.tilt_deg } else { s.altitude_error_m })
            .collect();
        v.sort_by(f64::total_cmp);
        v.dedup_by(|a, b| near(*a, *b));
        v
    };
    if values.len() < 2 {
        return Ok(None);
    }
    let rule = Rule::Median;
    let a = lk.method_for(SpeedRole::Analytic(rule));
    let e = lk.method_for(SpeedRole::Estimator(rule));
    let g = lk.method_for(SpeedRole::Geometric);
    let published: &[(f64, SpeedError)] = if tilt {
        &published::SPEED_TABLE_III
    } else {
        &published::SPEED_TABLE_IV
    };
    let mut cols = SpeedColumns::default();
    let mut first = Vec::new();
    for (x, p) in published {
        if !values.iter().any(|v| near(*v, *x)) {
            continue;
        }
        let sc = if tilt {
            scenarios_at(lk, scene, *x, 0.0)
        } else {
            scenarios_at(lk, scene, 0.0, *x)
        };
        if !has_speed_values(lk, &sc) {
            continue;
        }
        let formula = (!tilt)
            .then(|| sc.first().and_then(|s| lk.scenario(s)))
            .flatten()
            .map(|s| published::analytic_altitude_error_mps(s.speed_mps, s.altitude_m, *x));
        if first.is_empty() {
            first = sc.clone();
        }
        cols.push(
            vec![format_key(*x)],
            *p,
            measured(lk, &sc, a),
            measured(lk, &sc, e),
            measured(lk, &sc, g),
            formula,
        );
    }
    if cols.keys.is_empty() {
        return Ok(None);
    }
    let (name, title, key, what) = if tilt {
        (
            "speed-table-iii",
            "Speed paper, Table III: error by camera tilt (forest, median)",
            "tilt_deg",
            "Speed paper Table III: forest, median rule, camera tilted about body y (positive toward the \
             flight direction), attitude told to the estimator as zero.",
        )
    } else {
        (
            "speed-table-iv",
            "Speed paper, Table IV: error by altitude difference (forest, median)",
            "altitude_error_m",
            "Speed paper Table IV: forest, median rule, true altitude = reference + difference; the \
             analytic formula is V h / (h + dh) - V (25*100/(100+dh) - 25 for the paper's flight).",
        )
    };
    let caption = speed_caption(lk, &first, what, [a, e, g]);
    cols.build(name, title, caption, &[key], !tilt).map(Some)
}

fn format_key(x: f64) -> String {
    if x.fract() == 0.0 {
        format!("{x:.0}")
    } else {
        format!("{x}")
    }
}

/// The speed paper's Table III.
pub fn speed_table_iii(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    speed_sweep_table(lk, true)
}

/// The speed paper's Table IV.
pub fn speed_table_iv(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    speed_sweep_table(lk, false)
}

/// The frontal-obstacle paper's Table II: runs and obstacles, ours per detector beside the
/// published tally. A run succeeds when every obstacle it met was detected before the
/// avoidance distance (the harness does not fly the avoidance; a detected obstacle stands for
/// an avoided one).
pub fn frontal_table_ii(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    if !lk.has_metric(lookup::OBSTACLES_TOTAL) {
        return Ok(None);
    }
    let mut what = Vec::new();
    let mut method = Vec::new();
    let mut cols: [Vec<Option<f64>>; 8] = Default::default();
    for m in &lk.methods {
        let mut runs = [0u64; 2];
        let mut obstacles = [0u64; 2];
        for s in &lk.scenario_ids {
            let (Some(total), Some(detected)) = (
                lk.value(s, m, lookup::OBSTACLES_TOTAL),
                lk.value(s, m, lookup::OBSTACLES_DETECTED),
            ) else {
                continue;
            };
            runs[0] += 1;
            if detected >= total {
                runs[1] += 1;
            }
            obstacles[0] += total.round() as u64;
            obstacles[1] += detected.round() as u64;
        }
        if runs[0] == 0 {
            continue;
        }
        for (label, ours, p) in [
            ("runs", runs, published::FRONTAL_RUNS),
            ("obstacles", obstacles, published::FRONTAL_OBSTACLES),
        ] {
            what.push(label.to_string());
            method.push((*m).to_string());
            let vals = [
                p.total as f64,
                p.successes as f64,
                p.failures as f64,
                p.ratio_pct,
                ours[0] as f64,
                ours[1] as f64,
                (ours[0] - ours[1]) as f64,
                100.0 * ours[1] as f64 / ours[0].max(1) as f64,
            ];
            for (c, v) in cols.iter_mut().zip(vals) {
                c.push(Some(v));
            }
        }
    }
    if what.is_empty() {
        return Ok(None);
    }
    let names = [
        "published_total",
        "published_successes",
        "published_failures",
        "published_ratio_pct",
        "total",
        "successes",
        "failures",
        "ratio_pct",
    ];
    let mut b = TableBuilder::default();
    b.text("method", method).text("count", what);
    let mut display = vec![
        DisplayColumn::single("method", "method", 0),
        DisplayColumn::single("", "count", 0),
    ];
    for (n, c) in names.iter().zip(cols) {
        b.number(n, c);
        let decimals = usize::from(n.ends_with("pct"));
        display.push(DisplayColumn::single(&n.replace('_', " "), n, decimals));
    }
    Ok(Some(Table {
        name: "detection-per-run".into(),
        title: "Frontal-obstacle paper, Table II: runs and obstacles".into(),
        caption: "Published: 23 flights, 20 reached the goal (87%); 107 obstacles, 104 avoided (97%). Ours: \
                  one run per scenario; an obstacle counts as a success when it was detected before the \
                  avoidance distance, a run when all its obstacles were."
            .into(),
        df: b.build("detection-per-run")?,
        display,
    }))
}

/// A pivot: one row per (scenario, method) that has any of `metrics`, one column per metric.
fn pivot(
    lk: &Lookup,
    name: &str,
    title: &str,
    caption: &str,
    metrics: &[&str],
) -> Result<Option<Table>, ReportError> {
    if metrics.is_empty() {
        return Ok(None);
    }
    let mut scen = Vec::new();
    let mut scene = Vec::new();
    let mut sweep = Vec::new();
    let mut meth = Vec::new();
    let mut cols: Vec<Vec<Option<f64>>> = vec![Vec::new(); metrics.len()];
    for s in &lk.scenario_ids {
        for m in &lk.methods {
            let vals: Vec<Option<f64>> = metrics.iter().map(|k| lk.value(s, m, k)).collect();
            let present = metrics.iter().any(|k| {
                lk.results
                    .summary
                    .iter()
                    .any(|r| r.scenario == *s && r.method == *m && r.metric == *k)
            });
            if !present {
                continue;
            }
            scen.push((*s).to_string());
            scene.push(lk.scene(s).to_string());
            sweep.push(lk.scenario(s).map(|r| r.sweep.clone()).unwrap_or_default());
            meth.push((*m).to_string());
            for (c, v) in cols.iter_mut().zip(vals) {
                c.push(v);
            }
        }
    }
    if scen.is_empty() {
        return Ok(None);
    }
    let mut b = TableBuilder::default();
    b.text("scenario", scen)
        .text("scene", scene)
        .text("sweep", sweep)
        .text("method", meth);
    let mut display = ["scenario", "scene", "sweep", "method"]
        .map(|c| DisplayColumn::single(c, c, 0))
        .to_vec();
    for (k, c) in metrics.iter().zip(cols) {
        b.number(k, c);
        display.push(DisplayColumn::single(k, k, 3));
    }
    Ok(Some(Table {
        name: name.into(),
        title: title.into(),
        caption: caption.into(),
        df: b.build(name)?,
        display,
    }))
}

/// The TTC paper's table: per scenario and method, every TTC and alarm metric (raw and
/// filtered as the runner names them).
pub fn ttc_table(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    let metrics = lk.metrics_where(|m| m.starts_with("ttc_") || m.starts_with("alarm_"));
    pivot(
        lk,
        "ttc-summary",
        "TTC paper: time-to-contact error and alarm timing",
        "Per scenario and method: relative TTC error |tau_est - tau| / tau over the scored window (median, \
         signed mean, shares within 10% and 20%), raw and filtered (tau_n = (N-1)/N tau_n-1 + z_n/N), and \
         the alarm time against the truth's, in seconds.",
        &metrics,
    )
}

/// Every metric of the suite, one row per scenario x method.
pub fn metrics_table(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    // Per-obstacle metrics have their own table.
    let metrics = lk.metrics_where(|m| !m.starts_with("obstacle_"));
    pivot(
        lk,
        "metrics",
        &format!("All metrics of suite `{}`", lk.results.suite),
        "Every summary metric, one row per scenario and method; empty cells are missing or failed (see \
         summary.csv for the reason).",
        &metrics,
    )
}

/// Flow methods: EPE, Fl-all, AAE and milliseconds per frame pair for each method and scene.
pub fn flow_table(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    if !lk.has_metric(lookup::EPE_MEAN) {
        return Ok(None);
    }
    let mut scenes: Vec<&str> = Vec::new();
    for s in &lk.scenario_ids {
        let sc = lk.scene(s);
        if !scenes.contains(&sc) {
            scenes.push(sc);
        }
    }
    let mut scene_col = Vec::new();
    let mut meth = Vec::new();
    let mut cols: [Vec<Option<f64>>; 4] = Default::default();
    for sc in &scenes {
        let ids: Vec<&str> = lk
            .scenario_ids
            .iter()
            .copied()
            .filter(|s| lk.scene(s) == *sc)
            .collect();
        for m in &lk.methods {
            let epe = lk.mean_over(&ids, m, lookup::EPE_MEAN);
            if epe.is_none() && !ids.iter().any(|s| lk.value(s, m, lookup::FL_ALL).is_some()) {
                continue;
            }
            scene_col.push((*sc).to_string());
            meth.push((*m).to_string());
            let vals = [
                epe,
                lk.mean_over(&ids, m, lookup::FL_ALL),
                lk.mean_over(&ids, m, lookup::AAE),
                lk.runtime_ms(&ids, m),
            ];
            for (c, v) in cols.iter_mut().zip(vals) {
                c.push(v);
            }
        }
    }
    if meth.is_empty() {
        return Ok(None);
    }
    let threads = lk
        .results
        .timings
        .first()
        .map_or("unknown".to_string(), |t| t.threads.to_string());
    let mut b = TableBuilder::default();
    b.text("scene", scene_col).text("method", meth);
    let names = [
        ("epe_mean_px", "EPE (px)"),
        ("fl_all_pct", "Fl-all (%)"),
        ("aae_deg", "AAE (deg)"),
        ("median_ms", "ms per frame"),
    ];
    let mut display = vec![
        DisplayColumn::single("scene", "scene", 0),
        DisplayColumn::single("method", "method", 0),
    ];
    for ((n, h), c) in names.iter().zip(cols) {
        b.number(n, c);
        display.push(DisplayColumn::single(h, n, 2));
    }
    Ok(Some(Table {
        name: "flow-methods".into(),
        title: "Flow methods: accuracy and runtime by scene".into(),
        caption: format!(
            "EPE = mean end-point error over valid pixels, Fl-all = % of valid pixels with EPE > 3 px and > 5% \
             of the true magnitude, AAE = mean angular error of (u, v, 1); pooled per frame, then the mean over \
             frames and scenarios. ms per frame = median compute time of the method alone per frame pair \
             (threads: {threads}); runtimes are not deterministic."
        ),
        df: b.build("flow-methods")?,
        display,
    }))
}

/// Per obstacle of each run: detected (1/0) and the lead distance at first detection, from
/// the runner's `obstacle_<id>_detected` and `obstacle_<id>_lead_distance_m`.
pub fn detection_per_obstacle(lk: &Lookup) -> Result<Option<Table>, ReportError> {
    let ids = obstacle_ids(lk);
    if ids.is_empty() {
        return Ok(None);
    }
    let (mut scen, mut meth, mut obst) = (Vec::new(), Vec::new(), Vec::new());
    let (mut det, mut lead) = (Vec::new(), Vec::new());
    for s in &lk.scenario_ids {
        for m in &lk.methods {
            for id in &ids {
                let Some(d) = lk.value(s, m, &format!("obstacle_{id}_detected")) else {
                    continue;
                };
                scen.push((*s).to_string());
                meth.push((*m).to_string());
                obst.push(id.clone());
                det.push(Some(d));
                lead.push(lk.value(s, m, &format!("obstacle_{id}_lead_distance_m")));
            }
        }
    }
    if scen.is_empty() {
        return Ok(None);
    }
    let mut b = TableBuilder::default();
    b.text("scenario", scen)
        .text("method", meth)
        .text("obstacle", obst);
    b.number("detected", det).number("lead_distance_m", lead);
    Ok(Some(Table {
        name: "detection-per-obstacle".into(),
        title: "Frontal obstacles: per obstacle".into(),
        caption:
            "Detected = 1 when a report fell on the obstacle while it was a threat and farther than the \
                  avoidance distance; lead distance (m) at the first such frame."
                .into(),
        df: b.build("detection-per-obstacle")?,
        display: vec![
            DisplayColumn::single("scenario", "scenario", 0),
            DisplayColumn::single("method", "method", 0),
            DisplayColumn::single("obstacle", "obstacle", 0),
            DisplayColumn::single("detected", "detected", 0),
            DisplayColumn::single("lead distance (m)", "lead_distance_m", 2),
        ],
    }))
}

/// The obstacle ids of `obstacle_<id>_detected` metrics, sorted.
#[must_use]
pub fn obstacle_ids(lk: &Lookup) -> Vec<String> {
    let mut ids: Vec<String> = lk
        .metrics_where(|m| {
            m.starts_with("obstacle_") && m.ends_with("_detected") && m != lookup::OBSTACLES_DETECTED
        })
        .iter()
        .map(|m| m["obstacle_".len()..m.len() - "_detected".len()].to_string())
        .collect();
    ids.sort();
    ids.dedup();
    ids
}

/// A table builder: `None` when the suite has no data for the table.
type TableFn = fn(&Lookup) -> Result<Option<Table>, ReportError>;

/// Every table the data supports, in report order.
pub fn all_tables(lk: &Lookup) -> Result<Vec<Table>, ReportError> {
    let builders: [TableFn; 8] = [
        speed_table_ii,
        speed_table_iii,
        speed_table_iv,
        frontal_table_ii,
        detection_per_obstacle,
        ttc_table,
        flow_table,
        metrics_table,
    ];
    let mut out = Vec::new();
    for b in builders {
        if let Some(t) = b(lk)? {
            out.push(t);
        }
    }
    Ok(out)
}
