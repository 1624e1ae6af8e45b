//! The published numbers the tables and plots put beside ours, in one place, each citing
//! its paper and table. Texts: `../shared/papers/` (see DESIGN section 5).
//!
//! - Speed paper: Fathurrahman, Jenie, Arifianto, Muhammad, flight speed from Farneback flow
//!   (`002_6be31a977ec039c9.txt`). Errors are estimate - truth in m/s, as [V_N; V_E], mean and
//!   standard deviation over a 10 s flight at 100 m and 25 m/s, 1280x720, 30 Hz. The abstract
//!   swaps the forest and city figures; the tables are taken as the record.
//! - Frontal-obstacle paper: Mori, Scherer, scale expansion (`001_08318a32d71f48f8.txt`),
//!   Table II (flight experiments).

/// Global-flow rule of the speed estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Rule {
    Median,
    Mean,
}

impl Rule {
    /// `median` or `mean`.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Rule::Median => "median",
            Rule::Mean => "mean",
        }
    }
}

/// One published speed-error row: mean and standard deviation of [V_N; V_E], m/s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SpeedError {
    pub mean: [f64; 2],
    pub std: [f64; 2],
}

/// Speed paper, Table II: scene and rule -> error.
pub const SPEED_TABLE_II: [(&str, Rule, SpeedError); 6] = [
    (
        "forest",
        Rule::Median,
        SpeedError {
            mean: [0.6, 0.0],
            std: [0.2, 0.0],
        },
    ),
    (
        "forest",
        Rule::Mean,
        SpeedError {
            mean: [-7.3, 0.0],
            std: [0.8, 0.0],
        },
    ),
    (
        "city",
        Rule::Median,
        SpeedError {
            mean: [-0.3, 0.0],
            std: [0.4, 0.0],
        },
    ),
    (
        "city",
        Rule::Mean,
        SpeedError {
            mean: [-4.2, 0.0],
            std: [1.7, 0.1],
        },
    ),
    (
        "water",
        Rule::Median,
        SpeedError {
            mean: [-25.0, 0.0],
            std: [0.0, 0.0],
        },
    ),
    (
        "water",
        Rule::Mean,
        SpeedError {
            mean: [-21.5, 0.0],
            std: [0.2, 0.0],
        },
    ),
];

/// Speed paper, Table III (forest, median rule): camera tilt in degrees -> error; V_E is 0
/// throughout.
pub const SPEED_TABLE_III: [(f64, SpeedError); 7] = [
    (
        -30.0,
        SpeedError {
            mean: [-9.2, 0.0],
            std: [0.4, 0.0],
        },
    ),
    (
        -20.0,
        SpeedError {
            mean: [-5.5, 0.0],
            std: [0.3, 0.0],
        },
    ),
    (
        -10.0,
        SpeedError {
            mean: [-1.9, 0.0],
            std: [0.2, 0.0],
        },
    ),
    (
        0.0,
        SpeedError {
            mean: [0.6, 0.0],
            std: [0.2, 0.0],
        },
    ),
    (
        10.0,
        SpeedError {
            mean: [-1.7, 0.0],
            std: [0.2, 0.0],
        },
    ),
    (
        20.0,
        SpeedError {
            mean: [-5.2, 0.0],
            std: [0.2, 0.0],
        },
    ),
    (
        30.0,
        SpeedError {
            mean: [-8.9, 0.0],
            std: [0.3, 0.0],
        },
    ),
];

/// Speed paper, Table IV (forest, median rule): altitude difference (true - reference) in
/// metres -> error; V_E is 0 throughout.
pub const SPEED_TABLE_IV: [(f64, SpeedError); 7] = [
    (
        -30.0,
        SpeedError {
            mean: [13.1, 0.0],
            std: [0.6, 0.0],
        },
    ),
    (
        -20.0,
        SpeedError {
            mean: [8.2, 0.0],
            std: [0.3, 0.0],
        },
    ),
    (
        -10.0,
        SpeedError {
            mean: [4.3, 0.0],
            std: [0.2, 0.0],
        },
    ),
    (
        0.0,
        SpeedError {
            mean: [0.6, 0.0],
            std: [0.2, 0.0],
        },
    ),
    (
        10.0,
        SpeedError {
            mean: [-1.9, 0.0],
            std: [0.1, 0.0],
        },
    ),
    (
        20.0,
        SpeedError {
            mean: [-3.8, 0.0],
            std: [0.1, 0.0],
        },
    ),
    (
        30.0,
        SpeedError {
            mean: [-5.4, 0.0],
            std: [0.1, 0.0],
        },
    ),
];

/// The speed paper's flight: altitude (m) and speed (m/s) the published tables assume.
pub const SPEED_PAPER_ALTITUDE_M: f64 = 100.0;
pub const SPEED_PAPER_SPEED_MPS: f64 = 25.0;
/// The working focal length (px) at 1280x720, HFOV about 60 deg: the paper gives none; this is
/// the simulator's default camera (DESIGN section 5).
pub const SPEED_PAPER_FOCAL_PX: f64 = 1109.0;

/// The V_N error of a perfect flow field through the speed estimator when the true altitude
/// is the reference plus `dh`: the flow scales with 1/(h + dh) and the estimator multiplies
/// by h, so V_N,est = V h / (h + dh) and the error is V h / (h + dh) - V
/// (25*100/(100+dh) - 25 for the paper's flight).
#[must_use]
pub fn analytic_altitude_error_mps(speed_mps: f64, altitude_m: f64, dh_m: f64) -> f64 {
    speed_mps * altitude_m / (altitude_m + dh_m) - speed_mps
}

/// One row of the frontal-obstacle paper's Table II: total, successes, failures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tally {
    pub total: u64,
    pub successes: u64,
    pub failures: u64,
    /// The ratio as printed, percent.
    pub ratio_pct: f64,
}

/// Frontal-obstacle paper, Table II, "Runs": 23 runs, 20 reached the goal, 3 failed, 87%.
pub const FRONTAL_RUNS: Tally = Tally {
    total: 23,
    successes: 20,
    failures: 3,
    ratio_pct: 87.0,
};

/// Frontal-obstacle paper, Table II, "Obstacles": 107 obstacles, 104 avoided, 3 hit, 97%.
pub const FRONTAL_OBSTACLES: Tally = Tally {
    total: 107,
    successes: 104,
    failures: 3,
    ratio_pct: 97.0,
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn analytic_altitude_bias_matches_the_papers_formula() {
        // 25*100/(100+dh) - 25 at dh = -20, 0, 20: 6.25, 0, -4.1667.
        assert!((analytic_altitude_error_mps(25.0, 100.0, -20.0) - 6.25).abs() < 1e-12);
        assert_eq!(analytic_altitude_error_mps(25.0, 100.0, 0.0), 0.0);
        assert!((analytic_altitude_error_mps(25.0, 100.0, 20.0) + 25.0 / 6.0).abs() < 1e-12);
    }

    #[test]
    fn published_tallies_add_up_and_round_to_the_printed_ratio() {
        for t in [FRONTAL_RUNS, FRONTAL_OBSTACLES] {
            assert_eq!(t.successes + t.failures, t.total);
            let ratio = 100.0 * t.successes as f64 / t.total as f64;
            assert_eq!(ratio.round(), t.ratio_pct);
        }
    }
}
