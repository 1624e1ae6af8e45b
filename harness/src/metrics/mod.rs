//! The metrics of DESIGN section 6, each with a name, a version and a declared aggregation.
//!
//! - [`flow`]: EPE (mean, median), AAE, Fl-all, R1/R3 and density of a flow estimate against the
//!   truth flow, pooled over pixels per frame pair, then averaged over pairs.
//! - [`speed`]: per-frame V_N and V_E error; mean and standard deviation over the flight (the
//!   speed paper's form), RMSE, and the position drift at the end.
//! - [`ttc`]: relative TTC error over the frames whose true TTC lies in the scored window; median,
//!   signed mean (bias), share within 10% and 20%; alarm time against the truth.
//! - [`detection`]: detection rate, lead distance and lead time at first detection, false alarms
//!   per minute and side correctness of a frontal-obstacle detector.
//! - [`runtime`]: median milliseconds per frame pair (written to `timings.csv`, never to the
//!   deterministic summary).
//!
//! Every function here is pure and sums in a fixed order, so results do not depend on the thread
//! that computes them. A metric that cannot be computed (no scored frames, never an alarm) is a
//! [`MetricValue`] with `value: None` and a message, never a NaN.
//!
//! Bumping a metric's `version` is how a change of definition shows in the results (and in the
//! regression gate).

pub mod detection;
pub mod flow;
pub mod runtime;
pub mod speed;
pub mod ttc;

/// A metric's identity: name (with unit suffix), version of its definition and how per-frame
/// (or per-item) values are aggregated.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MetricDef {
    pub name: &'static str,
    pub version: u32,
    pub aggregation: &'static str,
}

/// One computed metric.
#[derive(Clone, Debug, PartialEq)]
pub struct MetricValue {
    /// The metric's name (for per-obstacle and per-column metrics, built from the definition).
    pub name: String,
    pub version: u32,
    pub aggregation: &'static str,
    /// `None` when it could not be computed; `message` says why.
    pub value: Option<f64>,
    /// Frames or items aggregated.
    pub count: u64,
    pub message: String,
}

impl MetricValue {
    /// A value of `def`; a non-finite value becomes a missing one.
    #[must_use]
    pub fn new(def: MetricDef, value: Option<f64>, count: usize, missing_reason: &str) -> Self {
        Self::named(def.name.to_string(), def, value, count, missing_reason)
    }

    /// A value of `def` under another name (a prefix or per-item suffix added).
    #[must_use]
    pub fn named(
        name: String,
        def: MetricDef,
        value: Option<f64>,
        count: usize,
        missing_reason: &str,
    ) -> Self {
        let value = value.filter(|v| v.is_finite());
        Self {
            name,
            version: def.version,
            aggregation: def.aggregation,
            message: if value.is_none() {
                missing_reason.to_string()
            } else {
                String::new()
            },
            value,
            count: count as u64,
        }
    }
}

/// Arithmetic mean in input order; `None` when empty.
#[must_use]
pub fn mean(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        None
    } else {
        Some(values.iter().sum::<f64>() / values.len() as f64)
    }
}

/// Sample standard deviation (n - 1 in the denominator); `None` with fewer than 2 values.
#[must_use]
pub fn sample_std(values: &[f64]) -> Option<f64> {
    if values.len() < 2 {
        return None;
    }
    let m = mean(values)?;
    let ss: f64 = values.iter().map(|v| (v - m) * (v - m)).sum();
    Some((ss / (values.len() - 1) as f64).sqrt())
}

/// Median (the mean of the two middle values for an even count); `None` when empty.
#[must_use]
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Root mean square; `None` when empty.
#[must_use]
pub fn rms(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        None
    } else {
        Some((values.iter().map(|v| v * v).sum::<f64>() / values.len() as f64).sqrt())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn aggregates_match_hand_computed_values() {
        let v = [2.0, 4.0, 4.0, 4.0, 5.0, 5.0, 7.0, 9.0];
        assert_eq!(mean(&v), Some(5.0));
        // Population std is 2; the sample std is sqrt(32/7).
        assert!((sample_std(&v).unwrap() - (32.0f64 / 7.0).sqrt()).abs() < 1e-12);
        assert_eq!(median(&v), Some(4.5));
        assert_eq!(median(&[3.0, 1.0, 2.0]), Some(2.0));
        assert_eq!(rms(&[3.0, 4.0]), Some((12.5f64).sqrt()));
        assert_eq!(mean(&[]), None);
        assert_eq!(sample_std(&[1.0]), None);
        let m = MetricValue::new(
            MetricDef {
                name: "x",
                version: 1,
                aggregation: "mean",
            },
            Some(f64::NAN),
            0,
            "no frames",
        );
        assert_eq!((m.value, m.message.as_str()), (None, "no frames"));
    }
}
