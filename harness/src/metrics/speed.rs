//! Flight-speed accuracy (DESIGN section 6; the speed paper's Tables II-IV).
//!
//! Per frame the error is estimate - truth of V_N and V_E (m/s). Over the flight: the mean and
//! the sample standard deviation of each (the paper's `[V_N; V_E]` mean and std), the RMSE of
//! each, and the horizontal position drift at the end: the error velocity integrated over time,
//! each estimate held until the next (rectangle rule over the frame times), |(dN, dE)| in metres.
//! Frames without an estimate are skipped (and counted by `missing`).

use super::{MetricDef, MetricValue, mean, rms, sample_std};

pub const V_NORTH_ERROR_MEAN: MetricDef = MetricDef {
    name: "v_north_error_mean_mps",
    version: 1,
    aggregation: "mean",
};
pub const V_NORTH_ERROR_STD: MetricDef = MetricDef {
    name: "v_north_error_std_mps",
    version: 1,
    aggregation: "std",
};
pub const V_EAST_ERROR_MEAN: MetricDef = MetricDef {
    name: "v_east_error_mean_mps",
    version: 1,
    aggregation: "mean",
};
pub const V_EAST_ERROR_STD: MetricDef = MetricDef {
    name: "v_east_error_std_mps",
    version: 1,
    aggregation: "std",
};
pub const V_NORTH_RMSE: MetricDef = MetricDef {
    name: "v_north_rmse_mps",
    version: 1,
    aggregation: "rms",
};
pub const V_EAST_RMSE: MetricDef = MetricDef {
    name: "v_east_rmse_mps",
    version: 1,
    aggregation: "rms",
};
pub const POSITION_DRIFT: MetricDef = MetricDef {
    name: "position_drift_m",
    version: 1,
    aggregation: "integral",
};
pub const MISSING: MetricDef = MetricDef {
    name: "speed_missing_frames",
    version: 1,
    aggregation: "count",
};

/// One frame of a speed estimate beside its truth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedFrame {
    pub t_s: f64,
    /// Estimated (V_N, V_E), m/s, if the pipeline gave one.
    pub estimate: Option<[f64; 2]>,
    /// True (V_N, V_E), m/s.
    pub truth: [f64; 2],
}

/// The speed metrics of one flight.
#[must_use]
pub fn summarize(frames: &[SpeedFrame]) -> Vec<MetricValue> {
    let scored: Vec<(f64, [f64; 2])> = frames
        .iter()
        .filter_map(|f| {
            f.estimate
                .map(|e| (f.t_s, [e[0] - f.truth[0], e[1] - f.truth[1]]))
        })
        .collect();
    let north: Vec<f64> = scored.iter().map(|(_, e)| e[0]).collect();
    let east: Vec<f64> = scored.iter().map(|(_, e)| e[1]).collect();
    let n = scored.len();
    let reason = "no frame with a speed estimate";
    let std_reason = "fewer than 2 frames with a speed estimate";
    // Each estimate holds until the next estimated frame; the last one for the median interval.
    let mut drift = [0.0f64; 2];
    let mut intervals: Vec<f64> = scored.windows(2).map(|w| w[1].0 - w[0].0).collect();
    let last_interval = super::median(&intervals);
    if let Some(dt) = last_interval {
        intervals.push(dt);
        for ((_, e), dt) in scored.iter().zip(&intervals) {
            drift[0] += e[0] * dt;
            drift[1] += e[1] * dt;
        }
    }
    vec![
        MetricValue::new(V_NORTH_ERROR_MEAN, mean(&north), n, reason),
        MetricValue::new(V_NORTH_ERROR_STD, sample_std(&north), n, std_reason),
        MetricValue::new(V_EAST_ERROR_MEAN, mean(&east), n, reason),
        MetricValue::new(V_EAST_ERROR_STD, sample_std(&east), n, std_reason),
        MetricValue::new(V_NORTH_RMSE, rms(&north), n, reason),
        MetricValue::new(V_EAST_RMSE, rms(&east), n, reason),
        MetricValue::new(
            POSITION_DRIFT,
            last_interval.map(|_| drift[0].hypot(drift[1])),
            n,
            std_reason,
        ),
        MetricValue::new(MISSING, Some((frames.len() - n) as f64), frames.len(), ""),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn value(m: &[MetricValue], name: &str) -> Option<f64> {
        m.iter().find(|v| v.name == name).unwrap().value
    }

    #[test]
    fn errors_match_hand_computed_values() {
        let f = |t, n, e| SpeedFrame {
            t_s: t,
            estimate: Some([n, e]),
            truth: [25.0, 0.0],
        };
        // North errors 1, 3, -1 (mean 1, sample std 2); east errors 0, 0, 0.
        let mut frames = vec![f(0.0, 26.0, 0.0), f(0.1, 28.0, 0.0), f(0.2, 24.0, 0.0)];
        frames.push(SpeedFrame {
            t_s: 0.3,
            estimate: None,
            truth: [25.0, 0.0],
        });
        let m = summarize(&frames);
        assert_eq!(value(&m, "v_north_error_mean_mps"), Some(1.0));
        assert!((value(&m, "v_north_error_std_mps").unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(value(&m, "v_east_error_mean_mps"), Some(0.0));
        assert!((value(&m, "v_north_rmse_mps").unwrap() - (11.0f64 / 3.0).sqrt()).abs() < 1e-12);
        // Drift: (1 + 3 - 1) m/s * 0.1 s = 0.3 m north.
        assert!((value(&m, "position_drift_m").unwrap() - 0.3).abs() < 1e-12);
        assert_eq!(value(&m, "speed_missing_frames"), Some(1.0));
    }

    #[test]
    fn no_estimate_gives_missing_values_not_nan() {
        let m = summarize(&[SpeedFrame {
            t_s: 0.0,
            estimate: None,
            truth: [1.0, 0.0],
        }]);
        assert_eq!(value(&m, "v_north_error_mean_mps"), None);
        assert!(!m[0].message.is_empty());
    }
}
