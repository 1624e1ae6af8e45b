//! Time-to-contact accuracy (DESIGN section 6; the TTC paper's wall approach).
//!
//! Over the frames whose true TTC lies in the scored window `min_s..=max_s` (near contact the
//! wall fills the view, far away the expansion is sub-pixel), the relative error
//! |tau_est - tau| / tau: its median; the signed relative error (tau_est - tau) / tau: its mean
//! (the bias); the share of scored frames within 10% and within 20% (a frame without an
//! estimate counts as outside); and the alarm time: the time of the first frame whose estimate
//! falls below `alarm_s`, minus the time the truth first does (negative = early).
//! Metric names carry the output column's prefix (`ttc`, `ttc_filtered`).

use super::{MetricDef, MetricValue, mean, median};

pub const REL_ERROR_MEDIAN: MetricDef = MetricDef {
    name: "rel_error_median",
    version: 1,
    aggregation: "median",
};
pub const BIAS: MetricDef = MetricDef {
    name: "rel_bias_mean",
    version: 1,
    aggregation: "mean",
};
pub const WITHIN_10: MetricDef = MetricDef {
    name: "within_10pct_share",
    version: 1,
    aggregation: "share",
};
pub const WITHIN_20: MetricDef = MetricDef {
    name: "within_20pct_share",
    version: 1,
    aggregation: "share",
};
pub const ALARM_ERROR: MetricDef = MetricDef {
    name: "alarm_time_error_s",
    version: 1,
    aggregation: "first",
};

/// One frame of a TTC estimate beside its truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TtcFrame {
    pub t_s: f64,
    pub estimate: Option<f64>,
    pub truth: Option<f64>,
}

/// The scored window and the alarm threshold.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TtcScoring {
    pub min_s: f64,
    pub max_s: f64,
    pub alarm_s: f64,
}

/// The TTC metrics of one approach for the column `prefix`.
#[must_use]
pub fn summarize(prefix: &str, frames: &[TtcFrame], scoring: &TtcScoring) -> Vec<MetricValue> {
    let in_window: Vec<&TtcFrame> = frames
        .iter()
        .filter(|f| {
            f.truth
                .is_some_and(|t| t > 0.0 && (scoring.min_s..=scoring.max_s).contains(&t))
        })
        .collect();
    let signed: Vec<f64> = in_window
        .iter()
        .filter_map(|f| Some((f.estimate? - f.truth?) / f.truth?))
        .collect();
    let abs: Vec<f64> = signed.iter().map(|e| e.abs()).collect();
    let n = in_window.len();
    let share = |limit: f64| (n > 0).then(|| abs.iter().filter(|e| **e <= limit).count() as f64 / n as f64);
    let first_below = |pick: fn(&TtcFrame) -> Option<f64>| {
        frames
            .iter()
            .find(|f| pick(f).is_some_and(|v| v < scoring.alarm_s))
            .map(|f| f.t_s)
    };
    let (est_alarm, true_alarm) = (first_below(|f| f.estimate), first_below(|f| f.truth));
    let alarm = match (est_alarm, true_alarm) {
        (Some(e), Some(t)) => (Some(e - t), ""),
        (None, Some(_)) => (None, "the estimate never fell below the alarm threshold"),
        (_, None) => (None, "the true TTC never fell below the alarm threshold"),
    };
    let reason = "no frame in the scored TTC window has an estimate";
    let name = |d: MetricDef| format!("{prefix}_{}", d.name);
    vec![
        MetricValue::named(
            name(REL_ERROR_MEDIAN),
            REL_ERROR_MEDIAN,
            median(&abs),
            abs.len(),
            reason,
        ),
        MetricValue::named(name(BIAS), BIAS, mean(&signed), signed.len(), reason),
        MetricValue::named(
            name(WITHIN_10),
            WITHIN_10,
            share(0.10),
            n,
            "no frame in the scored TTC window",
        ),
        MetricValue::named(
            name(WITHIN_20),
            WITHIN_20,
            share(0.20),
            n,
            "no frame in the scored TTC window",
        ),
        MetricValue::named(
            name(ALARM_ERROR),
            ALARM_ERROR,
            alarm.0,
            usize::from(alarm.0.is_some()),
            alarm.1,
        ),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn window_errors_and_alarm_match_hand_computed_values() {
        let scoring = TtcScoring {
            min_s: 0.5,
            max_s: 3.0,
            alarm_s: 1.0,
        };
        let f = |t_s, est: Option<f64>, truth| TtcFrame {
            t_s,
            estimate: est,
            truth: Some(truth),
        };
        let frames = [
            f(0.0, Some(9.0), 4.0), // outside the window
            f(1.0, Some(3.3), 3.0), // +10%
            f(2.0, Some(1.5), 2.0), // -25%
            f(3.0, None, 1.0),      // in the window, no estimate
            f(3.5, Some(0.9), 0.5), // +80%, first estimate below 1 s
        ];
        let m = summarize("ttc", &frames, &scoring);
        let get = |n: &str| m.iter().find(|v| v.name == n).unwrap();
        assert!((get("ttc_rel_error_median").value.unwrap() - 0.25).abs() < 1e-12);
        assert!((get("ttc_rel_bias_mean").value.unwrap() - (0.1 - 0.25 + 0.8) / 3.0).abs() < 1e-12);
        assert_eq!(get("ttc_within_10pct_share").value, Some(0.25));
        assert_eq!(get("ttc_within_20pct_share").value, Some(0.25));
        assert_eq!(get("ttc_within_20pct_share").count, 4);
        // Truth first below 1 s at 3.5 s (1.0 is not below); the estimate too: error 0.
        assert_eq!(get("ttc_alarm_time_error_s").value, Some(0.0));
    }

    #[test]
    fn a_missing_alarm_is_missing_not_nan() {
        let scoring = TtcScoring {
            min_s: 0.5,
            max_s: 3.0,
            alarm_s: 1.0,
        };
        let frames = [TtcFrame {
            t_s: 0.0,
            estimate: Some(2.0),
            truth: Some(0.8),
        }];
        let m = summarize("ttc_filtered", &frames, &scoring);
        let alarm = m
            .iter()
            .find(|v| v.name == "ttc_filtered_alarm_time_error_s")
            .unwrap();
        assert_eq!(alarm.value, None);
        assert!(alarm.message.contains("never"));
    }
}
