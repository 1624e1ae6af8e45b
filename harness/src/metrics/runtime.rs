//! Runtime (DESIGN section 6): the median milliseconds per frame pair of one method on one
//! scenario, with the thread count stated. Timings depend on the machine and the load, so they
//! go to `timings.csv` and never into the deterministic summary.

use super::MetricDef;

pub const MEDIAN_MS: MetricDef = MetricDef {
    name: "median_ms",
    version: 1,
    aggregation: "median",
};

/// Median and total of per-pair milliseconds; `(0, 0)` when there were none.
#[must_use]
pub fn median_and_total_ms(per_pair_ms: &[f64]) -> (f64, f64) {
    (
        super::median(per_pair_ms).unwrap_or(0.0),
        per_pair_ms.iter().sum(),
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn median_and_total() {
        assert_eq!(super::median_and_total_ms(&[5.0, 1.0, 3.0, 100.0]), (4.0, 109.0));
        assert_eq!(super::median_and_total_ms(&[]), (0.0, 0.0));
    }
}
