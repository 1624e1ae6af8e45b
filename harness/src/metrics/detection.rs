//! Frontal-obstacle detection (DESIGN section 6; the frontal-obstacle paper's Table II).
//!
//! - An obstacle is a **threat** in a frame while it lies inside the frontal gate
//!   (`ObstacleTruth::in_gate`) and within `range_m`.
//! - A report **falls on** an obstacle when its bearing is within half the obstacle's angular
//!   width plus `bearing_tolerance_deg` of the obstacle's bearing.
//! - A threat is **detected** when a report falls on it in a frame where it is a threat and still
//!   farther than `avoidance_distance_m`. Its lead distance and lead time (the true TTC) are
//!   taken at the first such frame, and the side is correct when the reported side (`left` or
//!   `right`: the avoidance command, away from the obstacle, as the frontal paper's Algorithm 3
//!   and the `scale-expansion` pipeline define it) is opposite to the obstacle's bearing.
//! - A **false alarm** is a run of consecutive frames whose report falls on no threat; their
//!   count per minute of flight is reported.
//!
//! Per run: `obstacles_total` (obstacles that were ever threats), `obstacles_detected`, the
//! detection rate over them, the mean lead distance
//! and lead time of the detected ones, false alarms per minute, the share of correct sides; and
//! per obstacle `obstacle_<id>_detected` (1 or 0) and `obstacle_<id>_lead_distance_m`.

use datasets::ObstacleTruth;

use super::{MetricDef, MetricValue, mean};

pub const DETECTION_RATE: MetricDef = MetricDef {
    name: "detection_rate",
    version: 1,
    aggregation: "share",
};
pub const THREATS: MetricDef = MetricDef {
    name: "obstacles_total",
    version: 1,
    aggregation: "count",
};
pub const DETECTED: MetricDef = MetricDef {
    name: "obstacles_detected",
    version: 1,
    aggregation: "count",
};
pub const LEAD_DISTANCE: MetricDef = MetricDef {
    name: "lead_distance_mean_m",
    version: 1,
    aggregation: "mean",
};
pub const LEAD_TIME: MetricDef = MetricDef {
    name: "lead_time_mean_s",
    version: 1,
    aggregation: "mean",
};
pub const FALSE_ALARMS: MetricDef = MetricDef {
    name: "false_alarms_per_min",
    version: 1,
    aggregation: "rate",
};
pub const SIDE_CORRECT: MetricDef = MetricDef {
    name: "side_correct_share",
    version: 1,
    aggregation: "share",
};
pub const OBSTACLE_DETECTED: MetricDef = MetricDef {
    name: "detected",
    version: 1,
    aggregation: "first",
};
pub const OBSTACLE_LEAD_DISTANCE: MetricDef = MetricDef {
    name: "lead_distance_m",
    version: 1,
    aggregation: "first",
};

/// The detector's report in one frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Bearing of the reported obstacle, degrees, positive to the right.
    pub bearing_deg: f64,
    /// `left` or `right`, if the detector said.
    pub side: Option<String>,
}

/// One frame: the report (if any) and the true obstacles.
#[derive(Clone, Debug, PartialEq)]
pub struct DetectionFrame {
    pub t_s: f64,
    pub report: Option<Report>,
    pub obstacles: Vec<ObstacleTruth>,
}

/// The thresholds of the definitions above.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DetectionScoring {
    pub range_m: f64,
    pub avoidance_distance_m: f64,
    pub bearing_tolerance_deg: f64,
}

fn is_threat(o: &ObstacleTruth, s: &DetectionScoring) -> bool {
    o.in_gate && o.distance_m <= s.range_m
}

fn falls_on(r: &Report, o: &ObstacleTruth, s: &DetectionScoring) -> bool {
    (r.bearing_deg - o.bearing_deg).abs() <= 0.5 * o.angular_width_deg + s.bearing_tolerance_deg
}

struct FirstDetection {
    distance_m: f64,
    ttc_s: Option<f64>,
    side_correct: Option<bool>,
}

/// The detection metrics of one run; `duration_s` is the flight time.
#[must_use]
pub fn summarize(frames: &[DetectionFrame], duration_s: f64, s: &DetectionScoring) -> Vec<MetricValue> {
    // Obstacle ids that were ever threats, in id order.
    let mut threat_ids: Vec<u32> = frames
        .iter()
        .flat_map(|f| f.obstacles.iter().filter(|o| is_threat(o, s)).map(|o| o.id))
        .collect();
    threat_ids.sort_unstable();
    threat_ids.dedup();
    let mut first: Vec<Option<FirstDetection>> = threat_ids.iter().map(|_| None).collect();
    let (mut false_alarms, mut in_false_run) = (0usize, false);
    for f in frames {
        let Some(r) = &f.report else {
            in_false_run = false;
            continue;
        };
        let hits: Vec<&ObstacleTruth> = f
            .obstacles
            .iter()
            .filter(|o| is_threat(o, s) && falls_on(r, o, s))
            .collect();
        if hits.is_empty() {
            false_alarms += usize::from(!in_false_run);
            in_false_run = true;
            continue;
        }
        in_false_run = false;
        for o in hits {
            let slot = &mut first[threat_ids.binary_search(&o.id).unwrap_or(0)];
            if slot.is_none() && o.distance_m > s.avoidance_distance_m {
                // Avoid to the right of an obstacle on the left, and the reverse.
                let truth_side = if o.bearing_deg < 0.0 { "right" } else { "left" };
                *slot = Some(FirstDetection {
                    distance_m: o.distance_m,
                    ttc_s: o.ttc_s,
                    side_correct: r.side.as_deref().map(|side| side == truth_side),
                });
            }
        }
    }
    let detected: Vec<&FirstDetection> = first.iter().flatten().collect();
    let n = threat_ids.len();
    let leads: Vec<f64> = detected.iter().map(|d| d.distance_m).collect();
    let times: Vec<f64> = detected.iter().filter_map(|d| d.ttc_s).collect();
    let sides: Vec<f64> = detected
        .iter()
        .filter_map(|d| d.side_correct.map(|c| f64::from(u8::from(c))))
        .collect();
    let minutes = duration_s / 60.0;
    let mut out = vec![
        MetricValue::new(
            DETECTION_RATE,
            (n > 0).then(|| detected.len() as f64 / n as f64),
            n,
            "no obstacle was ever a threat",
        ),
        MetricValue::new(THREATS, Some(n as f64), n, ""),
        MetricValue::new(DETECTED, Some(detected.len() as f64), n, ""),
        MetricValue::new(
            LEAD_DISTANCE,
            mean(&leads),
            leads.len(),
            "no obstacle detected in time",
        ),
        MetricValue::new(
            LEAD_TIME,
            mean(&times),
            times.len(),
            "no obstacle detected in time",
        ),
        MetricValue::new(
            FALSE_ALARMS,
            (minutes > 0.0).then(|| false_alarms as f64 / minutes),
            frames.len(),
            "zero flight time",
        ),
        MetricValue::new(
            SIDE_CORRECT,
            mean(&sides),
            sides.len(),
            "no detection with a side",
        ),
    ];
    for (id, d) in threat_ids.iter().zip(&first) {
        out.push(MetricValue::named(
            format!("obstacle_{id:02}_{}", OBSTACLE_DETECTED.name),
            OBSTACLE_DETECTED,
            Some(f64::from(u8::from(d.is_some()))),
            1,
            "",
        ));
        out.push(MetricValue::named(
            format!("obstacle_{id:02}_{}", OBSTACLE_LEAD_DISTANCE.name),
            OBSTACLE_LEAD_DISTANCE,
            d.as_ref().map(|d| d.distance_m),
            1,
            "not detected in time",
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obstacle(id: u32, distance_m: f64, bearing_deg: f64) -> ObstacleTruth {
        ObstacleTruth {
            id,
            distance_m,
            bearing_deg,
            angular_width_deg: 10.0,
            expansion_ratio: None,
            ttc_s: Some(distance_m / 1.2),
            in_gate: bearing_deg.abs() < 20.0,
        }
    }

    #[test]
    fn rates_leads_false_alarms_and_sides_match_hand_computed_values() {
        let scoring = DetectionScoring {
            range_m: 3.0,
            avoidance_distance_m: 0.5,
            bearing_tolerance_deg: 5.0,
        };
        let report = |b: f64, side: &str| {
            Some(Report {
                bearing_deg: b,
                side: Some(side.into()),
            })
        };
        let frame = |t_s, report, obstacles| DetectionFrame {
            t_s,
            report,
            obstacles,
        };
        let frames = vec![
            // Obstacle 1 (right, 2.4 m) detected at once; avoiding to the left is correct.
            frame(
                0.0,
                report(6.0, "left"),
                vec![obstacle(1, 2.4, 5.0), obstacle(2, 5.0, -5.0)],
            ),
            frame(0.5, None, vec![obstacle(1, 1.8, 6.0), obstacle(2, 4.4, -5.0)]),
            // Two frames reporting where nothing is: one false alarm.
            frame(1.0, report(-40.0, "left"), vec![obstacle(2, 2.0, -5.0)]),
            frame(1.5, report(-40.0, "left"), vec![obstacle(2, 1.4, -5.0)]),
            // Obstacle 2 reported too late (inside the avoidance distance).
            frame(2.0, report(-5.0, "left"), vec![obstacle(2, 0.4, -5.0)]),
        ];
        let m = summarize(&frames, 30.0, &scoring);
        let get = |n: &str| m.iter().find(|v| v.name == n).unwrap().value;
        assert_eq!(get("obstacles_total"), Some(2.0));
        assert_eq!(get("detection_rate"), Some(0.5));
        assert_eq!(get("lead_distance_mean_m"), Some(2.4));
        assert!((get("lead_time_mean_s").unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(get("false_alarms_per_min"), Some(2.0)); // 1 in half a minute
        assert_eq!(get("side_correct_share"), Some(1.0));
        assert_eq!(get("obstacle_01_detected"), Some(1.0));
        assert_eq!(get("obstacle_02_detected"), Some(0.0));
        assert_eq!(get("obstacle_02_lead_distance_m"), None);
    }

    #[test]
    fn no_threat_gives_a_missing_rate() {
        let scoring = DetectionScoring {
            range_m: 3.0,
            avoidance_distance_m: 0.5,
            bearing_tolerance_deg: 5.0,
        };
        let m = summarize(&[], 10.0, &scoring);
        assert_eq!(m[0].value, None);
        assert_eq!(m[5].value, Some(0.0));
    }
}
