//! The seed pipelines against rendered truth: the generators' scenes (wall, pole, forest, water)
//! with exact truth, each pipeline with its default flow method unless a test says otherwise.
//! Images are kept small where the property allows (320x240 frontal, 640x360 ground) so that
//! every test stays within a few seconds in release.

use datasets::{FrameTruth, Scenario, SceneKind, Sequence};
use harness::params::parse_key_values;
use harness::pipelines::{Estimate, FrameEstimate, build_pipeline};

/// Runs `pipeline` with `params` over `scenario`; returns each frame's truth and estimate.
fn run(pipeline: &str, params: &[&str], scenario: &Scenario) -> Vec<(FrameTruth, Option<FrameEstimate>)> {
    let params = parse_key_values(&params.iter().map(|s| (*s).to_string()).collect::<Vec<_>>()).unwrap();
    let p = build_pipeline(pipeline, &params).unwrap();
    let mut seq = generators::build_sequence(scenario).unwrap();
    let info = seq.info().clone();
    let mut r = p.start(&info).unwrap();
    let mut out = Vec::new();
    while let Some(frame) = seq.next_frame() {
        let frame = frame.unwrap();
        let est = r.push(&frame).unwrap();
        if let Some(e) = &est {
            for v in &e.values {
                if let Estimate::Value(x) = v {
                    assert!(x.is_finite(), "{pipeline}: frame {}: {e:?}", e.frame);
                }
            }
        }
        out.push((frame.truth, est));
    }
    out
}

fn column(pipeline: &str, name: &str) -> usize {
    let p = build_pipeline(
        pipeline,
        &parse_key_values(&["flow=truth".into()]).unwrap_or_default(),
    )
    .or_else(|_| build_pipeline(pipeline, &Default::default()))
    .unwrap();
    p.columns().iter().position(|c| *c == name).unwrap()
}

fn value(e: &Option<FrameEstimate>, col: usize) -> Option<f64> {
    e.as_ref().and_then(|e| e.values[col].value())
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    assert!(n > 0);
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// A 320x240 wall approach at 0.5 m/s and 15 Hz from 1.6 m: TTC from 3.2 s down to about 2 s.
fn wall() -> Scenario {
    Scenario {
        width: 320,
        height: 240,
        hfov_deg: 62.0,
        frames: 20,
        distance_m: 1.6,
        ..Scenario::for_scene(SceneKind::Wall)
    }
}

/// Median relative TTC error over frames whose true TTC is at most 3 s.
fn ttc_error(rows: &[(FrameTruth, Option<FrameEstimate>)], col: usize) -> (f64, usize) {
    let errors: Vec<f64> = rows
        .iter()
        .filter_map(|(t, e)| {
            let truth = t.ttc_s?;
            (truth <= 3.0).then(|| value(e, col).map_or(1.0, |v| (v - truth).abs() / truth))
        })
        .collect();
    let n = errors.len();
    (median(errors), n)
}

#[test]
fn ttc_foe_with_lucas_kanade_is_within_ten_percent_on_a_wall_approach() {
    let rows = run("ttc-foe", &[], &wall());
    let (err, n) = ttc_error(&rows, column("ttc-foe", "ttc_s"));
    eprintln!("ttc-foe (lucas-kanade) on the wall: median relative TTC error {err:.4} over {n} frames");
    assert!(n >= 10, "{n}");
    assert!(err <= 0.10, "{err}");
}

#[test]
fn ttc_divergence_with_lucas_kanade_is_within_ten_percent_on_a_wall_approach() {
    let rows = run("ttc-divergence", &[], &wall());
    let (err, n) = ttc_error(&rows, column("ttc-divergence", "ttc_s"));
    eprintln!(
        "ttc-divergence (lucas-kanade) on the wall: median relative TTC error {err:.4} over {n} frames"
    );
    assert!(n >= 10, "{n}");
    assert!(err <= 0.10, "{err}");
}

#[test]
fn the_ttc_filter_lags_the_rendered_ramp_by_n_minus_one_frames() {
    // Perfect flow makes the raw TTC the exact ramp tau_k = T - k dt; the filter's steady
    // state then lags it by (N-1) dt, approached as 1 - ((N-1)/N)^k.
    let scenario = Scenario {
        frames: 30,
        distance_m: 3.0,
        ..wall()
    };
    let n = 4;
    let rows = run("ttc-foe", &["flow=truth", &format!("filter_n={n}")], &scenario);
    let (raw, filtered) = (column("ttc-foe", "ttc_s"), column("ttc-foe", "ttc_filtered_s"));
    let dt = 1.0 / scenario.fps;
    let estimates: Vec<(f64, f64)> = rows
        .iter()
        .filter_map(|(_, e)| Some((value(e, raw)?, value(e, filtered)?)))
        .collect();
    assert!(estimates.len() >= 28, "{}", estimates.len());
    let decay = (n as f64 - 1.0) / n as f64;
    for (k, (z, f)) in estimates.iter().enumerate() {
        let lag = (n as f64 - 1.0) * dt * (1.0 - decay.powi(k as i32));
        assert!(
            (f - z - lag).abs() < 0.01,
            "frame {k}: filtered {f} raw {z} expected lag {lag}"
        );
    }
}

/// A 640x360 (hfov 60) downward flight: 25 m/s north at 100 m, 30 Hz, as the speed paper but
/// smaller.
fn ground(scene: SceneKind, frames: usize) -> Scenario {
    Scenario {
        width: 640,
        height: 360,
        hfov_deg: 60.0,
        frames,
        ..Scenario::for_scene(scene)
    }
}

/// Mean V_N and V_E errors (estimate - truth) of a speed pipeline over a flight.
fn speed_errors(pipeline: &str, params: &[&str], scenario: &Scenario) -> ([f64; 2], usize) {
    let rows = run(pipeline, params, scenario);
    let (cn, ce) = (column(pipeline, "v_north_mps"), column(pipeline, "v_east_mps"));
    let mut en = Vec::new();
    let mut ee = Vec::new();
    for (t, e) in &rows {
        if let (Some(vn), Some(ve)) = (value(e, cn), value(e, ce)) {
            en.push(vn - t.velocity_ned_mps[0]);
            ee.push(ve - t.velocity_ned_mps[1]);
        }
    }
    let n = en.len();
    if n == 0 {
        return ([f64::NAN; 2], 0);
    }
    ([mean(&en), mean(&ee)], n)
}

#[test]
fn speed_median_with_farneback_is_within_point_three_in_level_flight_over_forest() {
    let ([en, ee], n) = speed_errors("speed-median", &[], &ground(SceneKind::Forest, 6));
    eprintln!(
        "speed-median (farneback, paper settings), forest: mean error V_N {en:.3} V_E {ee:.3} m/s over {n} frames"
    );
    assert_eq!(n, 5);
    assert!(en.abs() <= 0.3 && ee.abs() <= 0.3, "{en} {ee}");
}

#[test]
fn tilt_biases_the_median_low_while_the_geometric_estimator_stays_within_point_three() {
    for tilt in [-20.0, 20.0] {
        let scenario = Scenario {
            tilt_deg: tilt,
            ..ground(SceneKind::Forest, 5)
        };
        let ([median_err, _], n) = speed_errors("speed-median", &["flow=truth"], &scenario);
        let tilt_param = format!("tilt_deg={tilt}");
        let ([geo_n, geo_e], m) = speed_errors("speed-geometric", &["flow=truth", &tilt_param], &scenario);
        eprintln!(
            "tilt {tilt}: speed-median (truth flow) V_N error {median_err:.3}; speed-geometric (truth flow) {geo_n:.3}, {geo_e:.3} m/s"
        );
        assert!(n == 4 && m == 4);
        // The paper (Table III) reports -5.5 and -5.2 m/s at -20 and +20 degrees.
        assert!(median_err < -2.0, "tilt {tilt}: {median_err}");
        assert!(
            geo_n.abs() <= 0.3 && geo_e.abs() <= 0.3,
            "tilt {tilt}: {geo_n} {geo_e}"
        );
    }
}

#[test]
fn geometric_speed_with_the_papers_farneback_stays_within_point_three_at_both_tilts() {
    // The same flow field feeds both: the paper's Farneback. The median is biased low as the
    // paper reports; the geometric estimator models the tilt away (its biweight rounds also
    // drop the vectors Farneback smooths toward zero over uniform clearings, which with Huber
    // alone cost -0.43 m/s at +20 degrees).
    for tilt in [-20.0, 20.0] {
        let scenario = Scenario {
            tilt_deg: tilt,
            ..ground(SceneKind::Forest, 4)
        };
        let ([median_err, _], _) = speed_errors("speed-median", &[], &scenario);
        let tilt_param = format!("tilt_deg={tilt}");
        let ([geo_n, geo_e], n) = speed_errors("speed-geometric", &[&tilt_param], &scenario);
        eprintln!(
            "tilt {tilt}: speed-median (farneback) V_N error {median_err:.3}; speed-geometric (farneback) {geo_n:.3}, {geo_e:.3} m/s"
        );
        assert_eq!(n, 3);
        assert!(median_err < -2.0, "tilt {tilt}: {median_err}");
        assert!(
            geo_n.abs() <= 0.3 && geo_e.abs() <= 0.3,
            "tilt {tilt}: {geo_n} {geo_e}"
        );
    }
}

#[test]
fn a_wrong_altitude_reference_scales_speed_median_as_h_ref_over_h() {
    for dh in [-20.0, 20.0] {
        let scenario = Scenario {
            altitude_error_m: dh,
            ..ground(SceneKind::Forest, 4)
        };
        let ([en, _], n) = speed_errors("speed-median", &[], &scenario);
        let expected = 25.0 * 100.0 / (100.0 + dh) - 25.0;
        eprintln!("altitude error {dh} m: speed-median V_N error {en:.3} (analytic {expected:.3}) m/s");
        assert_eq!(n, 3);
        assert!((en - expected).abs() <= 0.5, "dh {dh}: {en} vs {expected}");
    }
}

#[test]
fn water_gives_finite_estimates_or_reasons_never_nan() {
    // Poor texture: a large error is expected (the paper: -25 m/s with the median); `run`
    // asserts that every value is finite.
    let rows = run("speed-median", &[], &ground(SceneKind::Water, 4));
    let cn = column("speed-median", "v_north_mps");
    let mut report = Vec::new();
    for (t, e) in &rows[1..] {
        let e = e.as_ref().unwrap();
        match &e.values[cn] {
            Estimate::Value(v) => report.push(format!("{:.2}", v - t.velocity_ned_mps[0])),
            Estimate::Missing(r) => {
                assert!(!r.is_empty());
                report.push(format!("missing ({r})"));
            }
        }
    }
    eprintln!("water, speed-median (farneback): V_N errors {report:?}");
    assert_eq!(report.len(), 3);
}
/// The pole scene: a textured trunk straight ahead from 3 m at 1.2 m/s, 10 Hz, 320x240 (hfov
/// 92), heading 2 degrees right of it so that it lies left of the image centre and the avoidance
/// side is `right`; the trunk still lies on the path (miss 0.1 m < radius 0.15 m).
fn pole(speed_mps: f64, distance_m: f64) -> Scenario {
    Scenario {
        frames: 25,
        yaw_deg: 2.0,
        speed_mps,
        distance_m,
        ..Scenario::for_scene(SceneKind::Pole)
    }
}

/// (distance, side) at each frame the obstacle is reported.
fn detections(params: &[&str], scenario: &Scenario) -> Vec<(f64, String, f64)> {
    let rows = run("scale-expansion", params, scenario);
    let (obstacle, count) = (
        column("scale-expansion", "obstacle"),
        column("scale-expansion", "keypoints"),
    );
    rows.iter()
        .filter_map(|(t, e)| {
            let e = e.as_ref()?;
            (e.values[obstacle].value() == Some(1.0)).then(|| {
                let d = t.obstacles.first().map_or(0.0, |o| o.distance_m);
                (d, e.labels[0].1.clone(), e.values[count].value().unwrap())
            })
        })
        .collect()
}

#[test]
fn scale_expansion_raises_no_alarm_while_hovering_before_the_trunk() {
    for n_skip in [1, 3] {
        let d = detections(&[&format!("n_skip={n_skip}")], &pole(0.0, 1.0));
        assert!(d.is_empty(), "n_skip {n_skip}: {d:?}");
    }
}

#[test]
fn scale_expansion_raises_no_alarm_moving_away_from_the_trunk() {
    for n_skip in [1, 3] {
        let d = detections(&[&format!("n_skip={n_skip}")], &pole(-1.2, 1.0));
        assert!(d.is_empty(), "n_skip {n_skip}: {d:?}");
    }
}

/// The pole approach from 3 m at 1.2 m/s, 10 Hz, heading straight along the path, with the
/// camera `offset_m` east of the trunk's axis (inside its 0.15 m radius: still a collision).
fn pole_approach(offset_m: f64) -> Scenario {
    Scenario {
        yaw_deg: 0.0,
        lateral_offset_m: offset_m,
        ..pole(1.2, 3.0)
    }
}

/// One comparison of frame k with frame k - n_skip.
#[derive(Debug)]
struct Report {
    /// Distance to the trunk at frame k - n_skip, the d of the geometric threshold.
    earlier_m: f64,
    /// Distance at frame k.
    current_m: f64,
    obstacle: bool,
    side: String,
}

fn approach_reports(n_skip: usize, scenario: &Scenario) -> Vec<Report> {
    let rows = run("scale-expansion", &[&format!("n_skip={n_skip}")], scenario);
    let obstacle = column("scale-expansion", "obstacle");
    let distance = |t: &FrameTruth| t.obstacles.iter().find(|o| o.id == 1).unwrap().distance_m;
    rows.iter()
        .enumerate()
        .filter_map(|(k, (t, e))| {
            let e = e.as_ref()?;
            Some(Report {
                earlier_m: distance(&rows[k - n_skip].0),
                current_m: distance(t),
                obstacle: e.values[obstacle].value() == Some(1.0),
                side: e.labels[0].1.clone(),
            })
        })
        .collect()
}

/// The geometry: frames n_skip apart show the expansion s = d / (d - n_skip V / fps),
/// which passes 1.2 once the earlier distance d < (n_skip V / fps) 1.2 / 0.2: 0.72 m for
/// n_skip 1 and 2.16 m for n_skip 3. The first report must fall within 25% of that, before
/// contact, and every report must steer away from the side the trunk is on.
#[test]
fn scale_expansion_detects_an_approaching_trunk_near_the_geometric_distance_and_steers_away() {
    for n_skip in [1usize, 3] {
        let predicted = n_skip as f64 * 1.2 / 10.0 * 1.2 / 0.2;
        // East of the trunk, the camera sees it left of centre: avoid to the right.
        for (offset, away) in [(0.12, "right"), (-0.12, "left")] {
            let reports = approach_reports(n_skip, &pole_approach(offset));
            let alarms: Vec<&Report> = reports.iter().filter(|r| r.obstacle).collect();
            eprintln!(
                "n_skip {n_skip}, offset {offset}: predicted {predicted:.2} m; alarms at {:?}",
                alarms
                    .iter()
                    .map(|r| (format!("{:.2}", r.earlier_m), r.side.as_str()))
                    .collect::<Vec<_>>()
            );
            let first = alarms
                .first()
                .unwrap_or_else(|| panic!("n_skip {n_skip}, offset {offset}: no alarm"));
            assert!(
                (first.earlier_m - predicted).abs() <= 0.25 * predicted && first.current_m > 0.0,
                "n_skip {n_skip}, offset {offset}: first alarm at {first:?}, predicted {predicted}"
            );
            assert!(
                alarms.iter().all(|r| r.side == away),
                "n_skip {n_skip}, offset {offset}: {alarms:?}"
            );
        }
    }
}
