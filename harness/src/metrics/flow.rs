//! Flow accuracy against the truth flow (DESIGN section 6; definitions after Baker et al.,
//! "A Database and Evaluation Methodology for Optical Flow", IJCV 2011, for EPE and AAE, and
//! Menze and Geiger, "Object Scene Flow for Autonomous Vehicles", CVPR 2015, for Fl-all).
//!
//! Per frame pair, over the pixels where the truth is valid **and** the method gave a vector:
//! - EPE = |f - f_gt| (Euclidean, pixels): mean and median;
//! - AAE = angle between (u, v, 1) and (u_gt, v_gt, 1), degrees, mean;
//! - Fl-all = % of pixels with EPE > 3 px **and** EPE > 5% of |f_gt|;
//! - R1 / R3 = % of pixels with EPE > 1 px / > 3 px;
//! - density = % of truth-valid pixels where the method gave a vector.
//!
//! Sparse methods are scored the same way at their tracked points, against the truth at the
//! nearest pixel centre; their density is the share of points tracked. Over a sequence each
//! per-pair figure is averaged over pairs (aggregation `mean`): pooled per frame, then mean.

use datasets::FlowField;

use super::{MetricDef, MetricValue, mean};
use crate::flow::Track;

pub const EPE_MEAN: MetricDef = MetricDef {
    name: "epe_mean_px",
    version: 1,
    aggregation: "mean",
};
pub const EPE_MEDIAN: MetricDef = MetricDef {
    name: "epe_median_px",
    version: 1,
    aggregation: "mean",
};
pub const AAE: MetricDef = MetricDef {
    name: "aae_deg",
    version: 1,
    aggregation: "mean",
};
pub const FL_ALL: MetricDef = MetricDef {
    name: "fl_all_pct",
    version: 1,
    aggregation: "mean",
};
pub const R1: MetricDef = MetricDef {
    name: "r1_pct",
    version: 1,
    aggregation: "mean",
};
pub const R3: MetricDef = MetricDef {
    name: "r3_pct",
    version: 1,
    aggregation: "mean",
};
pub const DENSITY: MetricDef = MetricDef {
    name: "density_pct",
    version: 1,
    aggregation: "mean",
};

/// The figures of one frame pair.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PairFlowStats {
    pub epe_mean_px: f64,
    pub epe_median_px: f64,
    pub aae_deg: f64,
    pub fl_all_pct: f64,
    pub r1_pct: f64,
    pub r3_pct: f64,
    pub density_pct: f64,
    /// Pixels (or points) scored.
    pub scored: usize,
}

/// Pools per-vector (estimate, truth) pairs into the per-pair figures. `offered` is the number
/// of vectors the method was asked for (truth-valid pixels, or points).
fn pool(pairs: impl Iterator<Item = ([f64; 2], [f64; 2])>, offered: usize) -> Option<PairFlowStats> {
    let mut epes = Vec::new();
    let (mut aae_sum, mut fl, mut r1, mut r3) = (0.0f64, 0usize, 0usize, 0usize);
    for ([u, v], [ug, vg]) in pairs {
        let epe = ((u - ug).powi(2) + (v - vg).powi(2)).sqrt();
        let cos = (u * ug + v * vg + 1.0) / ((u * u + v * v + 1.0).sqrt() * (ug * ug + vg * vg + 1.0).sqrt());
        aae_sum += cos.clamp(-1.0, 1.0).acos().to_degrees();
        let mag = (ug * ug + vg * vg).sqrt();
        fl += usize::from(epe > 3.0 && epe > 0.05 * mag);
        r1 += usize::from(epe > 1.0);
        r3 += usize::from(epe > 3.0);
        epes.push(epe);
    }
    let n = epes.len();
    if n == 0 {
        return None;
    }
    let pct = |k: usize| 100.0 * k as f64 / n as f64;
    Some(PairFlowStats {
        epe_mean_px: mean(&epes)?,
        epe_median_px: super::median(&epes)?,
        aae_deg: aae_sum / n as f64,
        fl_all_pct: pct(fl),
        r1_pct: pct(r1),
        r3_pct: pct(r3),
        density_pct: 100.0 * n as f64 / offered.max(1) as f64,
        scored: n,
    })
}

/// Scores a dense estimate against the truth; `None` when no pixel can be scored (no valid
/// truth, or no estimate on it) or the sizes differ.
#[must_use]
pub fn score_dense(estimate: &FlowField, truth: &FlowField) -> Option<PairFlowStats> {
    if estimate.dimensions() != truth.dimensions() {
        return None;
    }
    let offered = truth.valid_count();
    let (w, h) = truth.dimensions();
    let pairs = (0..h)
        .flat_map(move |y| (0..w).map(move |x| (x, y)))
        .filter_map(|(x, y)| {
            let (ug, vg) = truth.get(x, y)?;
            let (u, v) = estimate.get(x, y)?;
            Some(([f64::from(u), f64::from(v)], [f64::from(ug), f64::from(vg)]))
        });
    let mut stats = pool(pairs, offered)?;
    stats.density_pct = 100.0 * stats.scored as f64 / offered.max(1) as f64;
    Some(stats)
}

/// Scores sparse tracks against the truth at the nearest pixel centre of each start point.
/// Points whose truth is invalid are not offered; untracked points lower the density.
#[must_use]
pub fn score_sparse(tracks: &[Track], truth: &FlowField) -> Option<PairFlowStats> {
    let (w, h) = truth.dimensions();
    let truth_at = |p: [f32; 2]| {
        let (x, y) = (p[0].round(), p[1].round());
        if x < 0.0 || y < 0.0 || x as usize >= w || y as usize >= h {
            None
        } else {
            truth.get(x as usize, y as usize)
        }
    };
    let offered = tracks.iter().filter(|t| truth_at(t.point).is_some()).count();
    let pairs = tracks.iter().filter_map(|t| {
        let (ug, vg) = truth_at(t.point)?;
        let [u, v] = t.flow()?;
        Some(([f64::from(u), f64::from(v)], [f64::from(ug), f64::from(vg)]))
    });
    pool(pairs, offered)
}

/// Averages per-pair figures over a sequence (pairs that could not be scored are skipped and
/// lower the count).
#[must_use]
pub fn summarize(pairs: &[PairFlowStats]) -> Vec<MetricValue> {
    let col = |f: fn(&PairFlowStats) -> f64| pairs.iter().map(f).collect::<Vec<_>>();
    let reason = "no frame pair with valid truth and an estimate";
    [
        (EPE_MEAN, col(|p| p.epe_mean_px)),
        (EPE_MEDIAN, col(|p| p.epe_median_px)),
        (AAE, col(|p| p.aae_deg)),
        (FL_ALL, col(|p| p.fl_all_pct)),
        (R1, col(|p| p.r1_pct)),
        (R3, col(|p| p.r3_pct)),
        (DENSITY, col(|p| p.density_pct)),
    ]
    .into_iter()
    .map(|(def, values)| MetricValue::new(def, mean(&values), values.len(), reason))
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::TrackStatus;

    #[test]
    fn dense_scores_match_hand_computed_values() {
        // Truth (4, 0) everywhere on a 2x2 image; one pixel invalid in the truth.
        let mut truth = FlowField::uniform(2, 2, 4.0, 0.0);
        truth.set_invalid(1, 1);
        let mut est = FlowField::new(2, 2);
        est.set(0, 0, 4.0, 0.0); // EPE 0
        est.set(1, 0, 4.0, 3.0); // EPE 3: not > 3, so not an outlier
        est.set(0, 1, 0.0, 0.0); // EPE 4 > 3 and > 0.2: Fl and R3
        est.set(1, 1, 9.0, 9.0); // not scored: invalid truth
        let s = score_dense(&est, &truth).unwrap();
        assert_eq!(s.scored, 3);
        assert!((s.epe_mean_px - 7.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.epe_median_px, 3.0);
        assert!((s.fl_all_pct - 100.0 / 3.0).abs() < 1e-12);
        assert!((s.r1_pct - 200.0 / 3.0).abs() < 1e-12);
        assert!((s.r3_pct - 100.0 / 3.0).abs() < 1e-12);
        assert_eq!(s.density_pct, 100.0);
        // AAE: 0, angle((4,3,1),(4,0,1)) and angle((0,0,1),(4,0,1)).
        let a1 = (17.0f64 / (26.0f64.sqrt() * 17.0f64.sqrt())).acos().to_degrees();
        let a2 = (1.0f64 / 17.0f64.sqrt()).acos().to_degrees();
        assert!((s.aae_deg - (a1 + a2) / 3.0).abs() < 1e-9);
    }

    #[test]
    fn missing_estimates_lower_the_density_only() {
        let truth = FlowField::uniform(2, 1, 1.0, 0.0);
        let mut est = FlowField::new(2, 1);
        est.set(0, 0, 1.0, 0.0);
        let s = score_dense(&est, &truth).unwrap();
        assert_eq!((s.density_pct, s.epe_mean_px), (50.0, 0.0));
        assert!(score_dense(&FlowField::new(2, 1), &truth).is_none());
    }

    #[test]
    fn fl_all_needs_five_percent_of_the_truth_magnitude() {
        // EPE 4 against |f_gt| = 100: > 3 px but only 4%, so not an Fl outlier (still R3).
        let truth = FlowField::uniform(1, 1, 100.0, 0.0);
        let est = FlowField::uniform(1, 1, 104.0, 0.0);
        let s = score_dense(&est, &truth).unwrap();
        assert_eq!((s.fl_all_pct, s.r3_pct), (0.0, 100.0));
    }

    #[test]
    fn sparse_tracks_are_scored_at_the_nearest_pixel() {
        let truth = FlowField::uniform(4, 4, 1.0, 1.0);
        let track = |p: [f32; 2], d: [f32; 2], status| Track {
            point: p,
            next: [p[0] + d[0], p[1] + d[1]],
            status,
            error: 0.0,
        };
        let tracks = [
            track([1.2, 0.9], [1.0, 2.0], TrackStatus::Tracked), // EPE 1
            track([2.0, 2.0], [0.0, 0.0], TrackStatus::Lost),
            track([9.0, 9.0], [1.0, 1.0], TrackStatus::Tracked), // outside: not offered
        ];
        let s = score_sparse(&tracks, &truth).unwrap();
        assert_eq!((s.scored, s.epe_mean_px, s.density_pct), (1, 1.0, 50.0));
        let m = summarize(&[s, s]);
        assert_eq!(m[0].name, "epe_mean_px");
        assert_eq!((m[0].value, m[0].count), (Some(1.0), 2));
        assert_eq!(summarize(&[])[0].value, None);
    }
}
