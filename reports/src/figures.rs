//! The data of each figure, gathered from one suite's results into [`XyChart`]s.
//!
//! Names agree with the suite TOML's `[report].plots`:
//! - `speed-error-vs-tilt`, `speed-error-vs-altitude`: mean V_N error against the sweep value
//!   (forest, median rule) for the truth-flow, ours and speed-geometric labels, the published
//!   points of Tables III/IV, and for altitude the analytic curve V h/(h+dh) - V;
//! - `speed-error-per-frame`: V_N error (estimate - truth) against time for each method on the
//!   first scenario of each scene (frames `v_north_mps`);
//! - `ttc-vs-time`: per scenario (the first eight), truth, raw (`ttc_s`) and filtered
//!   (`ttc_filtered_s`) TTC of every method against time, as in the TTC paper's figures;
//! - `detection-rate-vs-distance`, `detection-rate-vs-ttc`: per detector, the share of obstacles
//!   detected at a lead distance of at least d (from `obstacle_<id>_lead_distance_m`, 0 for
//!   an undetected obstacle), and at a lead TTC of at least tau = lead distance / the scenario's
//!   speed (constant-speed flight); `detection-lead-distance` is the first of these;
//! - `flow-epe-vs-runtime`: per flow method, mean EPE over all scenarios against the median ms
//!   per frame pair.

use crate::lookup::{self, Lookup, SpeedRole};
use crate::paper_tables::obstacle_ids;
use crate::plots::{DEFAULT_SIZE, Mark, Series, XyChart};
use crate::published;

fn chart(name: &str, title: &str, x: &str, y: &str, series: Vec<Series>) -> Option<XyChart> {
    let c = XyChart {
        name: name.into(),
        title: title.into(),
        x_label: x.into(),
        y_label: y.into(),
        series: series.into_iter().filter(|s| !s.points.is_empty()).collect(),
        size: DEFAULT_SIZE,
    };
    (!c.is_empty()).then_some(c)
}

fn near(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

/// Speed error against tilt (`tilt = true`) or altitude difference.
fn speed_sweep(lk: &Lookup, tilt: bool) -> Option<XyChart> {
    let forest: Vec<_> = lk
        .results
        .scenarios
        .iter()
        .filter(|s| s.scene == "forest")
        .filter(|s| {
            if tilt {
                near(s.altitude_error_m, 0.0)
            } else {
                near(s.tilt_deg, 0.0)
            }
        })
        .collect();
    let key = |s: &harness::results::ScenarioRow| if tilt { s.tilt_deg } else { s.altitude_error_m };
    let mut xs: Vec<f64> = forest.iter().map(|s| key(s)).collect();
    xs.sort_by(f64::total_cmp);
    xs.dedup_by(|a, b| near(*a, *b));
    if xs.len() < 2 {
        return None;
    }
    let mut series = Vec::new();
    let pubs: &[(f64, published::SpeedError)] = if tilt {
        &published::SPEED_TABLE_III
    } else {
        &published::SPEED_TABLE_IV
    };
    series.push(Series::new(
        "published (forest, median)",
        pubs.iter().map(|(x, e)| (*x, e.mean[0])).collect(),
        Mark::Points,
    ));
    if !tilt && let Some(s) = forest.first() {
        let (lo, hi) = (xs[0], xs[xs.len() - 1]);
        let n = 60;
        let pts = (0..=n)
            .map(|i| lo + (hi - lo) * i as f64 / n as f64)
            .filter(|dh| s.altitude_m + dh > 0.0)
            .map(|dh| {
                (
                    dh,
                    published::analytic_altitude_error_mps(s.speed_mps, s.altitude_m, dh),
                )
            })
            .collect();
        series.push(Series::new("analytic V h/(h+dh) - V", pts, Mark::Dashed));
    }
    let rule = published::Rule::Median;
    for (role, name) in [
        (SpeedRole::Analytic(rule), "truth flow"),
        (SpeedRole::Estimator(rule), "ours"),
        (SpeedRole::Geometric, "speed-geometric"),
    ] {
        let Some(m) = lk.method_for(role) else { continue };
        let pts = xs
            .iter()
            .filter_map(|x| {
                let ids: Vec<&str> = forest
                    .iter()
                    .filter(|s| near(key(s), *x))
                    .map(|s| s.scenario.as_str())
                    .collect();
                lk.mean_over(&ids, m, lookup::V_NORTH_MEAN).map(|v| (*x, v))
            })
            .collect();
        series.push(Series::new(format!("{name} ({m})"), pts, Mark::LinePoints));
    }
    if tilt {
        chart(
            "speed-error-vs-tilt",
            "Speed error vs camera tilt (forest, median)",
            "tilt (deg)",
            "mean V_N error (m/s)",
            series,
        )
    } else {
        chart(
            "speed-error-vs-altitude",
            "Speed error vs altitude difference (forest, median)",
            "true - reference altitude (m)",
            "mean V_N error (m/s)",
            series,
        )
    }
}

/// Series of (t, value) for one scenario x method x quantity from the frame rows.
fn frame_series(lk: &Lookup, scenario: &str, method: &str, quantity: &str, truth: bool) -> Vec<(f64, f64)> {
    lk.results
        .frames
        .iter()
        .filter(|f| f.scenario == scenario && f.method == method && f.quantity == quantity)
        .filter_map(|f| if truth { f.truth } else { f.estimate }.map(|v| (f.t_s, v)))
        .collect()
}

fn ttc_vs_time(lk: &Lookup) -> Vec<XyChart> {
    let mut out = Vec::new();
    let with_ttc: Vec<&str> = lk
        .scenario_ids
        .iter()
        .copied()
        .filter(|s| {
            lk.results
                .frames
                .iter()
                .any(|f| f.scenario == *s && f.quantity == "ttc_s")
        })
        .take(8)
        .collect();
    for (i, s) in with_ttc.iter().enumerate() {
        let mut series = Vec::new();
        let mut truth_done = false;
        for m in &lk.methods {
            let raw = frame_series(lk, s, m, "ttc_s", false);
            let filtered = frame_series(lk, s, m, "ttc_filtered_s", false);
            if raw.is_empty() && filtered.is_empty() {
                continue;
            }
            if !truth_done {
                series.push(Series::new(
                    "truth",
                    frame_series(lk, s, m, "ttc_s", true),
                    Mark::Line,
                ));
                truth_done = true;
            }
            series.push(Series::new(format!("{m} raw"), raw, Mark::Points));
            series.push(Series::new(format!("{m} filtered"), filtered, Mark::Line));
        }
        if let Some(c) = chart(
            &format!("ttc-vs-time-{i:02}"),
            &format!("TTC vs time: {s}"),
            "time (s)",
            "time to contact (s)",
            series,
        ) {
            out.push(c);
        }
    }
    out
}

fn speed_per_frame(lk: &Lookup) -> Vec<XyChart> {
    let mut scenes: Vec<(&str, &str)> = Vec::new();
    for s in &lk.scenario_ids {
        let sc = lk.scene(s);
        if !scenes.iter().any(|(x, _)| *x == sc)
            && lk
                .results
                .frames
                .iter()
                .any(|f| f.scenario == *s && f.quantity == "v_north_mps")
        {
            scenes.push((sc, s));
        }
    }
    let mut out = Vec::new();
    for (scene, s) in scenes {
        let series = lk
            .methods
            .iter()
            .map(|m| {
                let pts = lk
                    .results
                    .frames
                    .iter()
                    .filter(|f| f.scenario == s && f.method == *m && f.quantity == "v_north_mps")
                    .filter_map(|f| Some((f.t_s, f.estimate? - f.truth?)))
                    .collect();
                Series::new(*m, pts, Mark::Line)
            })
            .collect();
        if let Some(c) = chart(
            &format!("speed-error-per-frame-{scene}"),
            &format!("V_N error per frame: {s}"),
            "time (s)",
            "V_N estimate - truth (m/s)",
            series,
        ) {
            out.push(c);
        }
    }
    out
}

/// (lead distance m, lead TTC s) of every obstacle of a method; undetected ones as 0.
fn obstacle_leads(lk: &Lookup, method: &str, ids: &[String]) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for s in &lk.scenario_ids {
        let speed = lk.scenario(s).map(|r| r.speed_mps).filter(|v| *v > 0.0);
        for id in ids {
            let Some(det) = lk.value(s, method, &format!("obstacle_{id}_detected")) else {
                continue;
            };
            let d = if det > 0.5 {
                lk.value(s, method, &format!("obstacle_{id}_lead_distance_m"))
                    .unwrap_or(0.0)
            } else {
                0.0
            };
            out.push((d, speed.map_or(f64::NAN, |v| d / v)));
        }
    }
    out
}

/// The share of values at least x, on a grid from 0 to the largest value.
fn survival(values: &[f64]) -> Vec<(f64, f64)> {
    let vals: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if vals.is_empty() {
        return Vec::new();
    }
    let hi = vals.iter().copied().fold(0.0, f64::max).max(1e-3);
    let n = 50;
    (0..=n)
        .map(|i| {
            let x = hi * i as f64 / n as f64;
            let share = vals.iter().filter(|v| **v >= x && **v > 0.0).count() as f64 / vals.len() as f64;
            (x, share)
        })
        .collect()
}

fn detection(lk: &Lookup) -> Vec<XyChart> {
    let ids = obstacle_ids(lk);
    if ids.is_empty() {
        return Vec::new();
    }
    let leads: Vec<(&str, Vec<(f64, f64)>)> = lk
        .methods
        .iter()
        .map(|m| (*m, obstacle_leads(lk, m, &ids)))
        .collect();
    let by = |ttc: bool| -> Vec<Series> {
        leads
            .iter()
            .filter(|(_, l)| !l.is_empty())
            .map(|(m, l)| {
                let v: Vec<f64> = l.iter().map(|p| if ttc { p.1 } else { p.0 }).collect();
                Series::new(*m, survival(&v), Mark::Line)
            })
            .collect()
    };
    let mut out = Vec::new();
    out.extend(chart(
        "detection-rate-vs-distance",
        "Obstacles detected at a lead distance of at least d",
        "lead distance d (m)",
        "detection rate",
        by(false),
    ));
    out.extend(chart(
        "detection-rate-vs-ttc",
        "Obstacles detected at a lead TTC of at least tau",
        "lead time to contact tau (s)",
        "detection rate",
        by(true),
    ));
    out
}

fn epe_vs_runtime(lk: &Lookup) -> Option<XyChart> {
    if !lk.has_metric(lookup::EPE_MEAN) {
        return None;
    }
    let series = lk
        .methods
        .iter()
        .filter_map(|m| {
            let epe = lk.mean_over(&lk.scenario_ids, m, lookup::EPE_MEAN)?;
            let ms = lk.runtime_ms(&lk.scenario_ids, m)?;
            Some(Series::new(*m, vec![(ms, epe)], Mark::Points))
        })
        .collect();
    chart(
        "flow-epe-vs-runtime",
        "Flow methods: EPE vs runtime",
        "median ms per frame pair",
        "mean EPE (px)",
        series,
    )
}

/// Every figure the data supports, in report order.
#[must_use]
pub fn all_figures(lk: &Lookup) -> Vec<XyChart> {
    let mut out = Vec::new();
    out.extend(speed_sweep(lk, true));
    out.extend(speed_sweep(lk, false));
    out.extend(speed_per_frame(lk));
    out.extend(ttc_vs_time(lk));
    out.extend(detection(lk));
    out.extend(epe_vs_runtime(lk));
    out
}
