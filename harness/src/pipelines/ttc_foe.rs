//! Time to contact from the focus of expansion (Ryu, Lee, Kim, "TTC on a flapping-wing MAV";
//! `../shared/papers/000_*.txt`, section 3).
//!
//! Algorithm, per frame pair (k-1, k):
//! 1. Flow vectors (x_i, y_i, u_i, v_i): Lucas-Kanade on Shi-Tomasi corners by default (the
//!    paper used OpenCV's), or any method named by `flow` (a dense field is sampled every
//!    `flow_step` pixels).
//! 2. FOE by the paper's least squares, FOE = (A^T A)^-1 A^T b with rows a_i = (v_i, -u_i),
//!    b_i = x_i v_i - y_i u_i (each row says the FOE lies on the line through the vector).
//!    The robust variant (`ttc-foe-robust`, `foe = "irls"`) normalises each row to unit length,
//!    so the residual is the perpendicular distance of the FOE from the vector's line in pixels,
//!    and reweights with Huber weights (threshold `huber_px`) for `irls_iterations` rounds.
//!    A near-singular A^T A (parallel flow: translation along the image plane) is a missing
//!    estimate, never an infinite FOE.
//! 3. TTC per vector, eq. 8: tau_i = y_i / (dy_i/dt), the distance from the FOE to the
//!    vector's anchor over the flow length, times the frame interval. The sign is taken from
//!    whether the vector points away from the FOE (expansion, approaching) or towards it.
//!    Anchored in frame k-1 with displacement to frame k this is exactly the TTC at frame k for
//!    a fronto-parallel approach: x_{k-1} / (x_k - x_{k-1}) * dt = (Z_{k-1} - V dt) / V.
//! 4. Aggregate with the median (the paper's choice; `aggregate = "mean"` is the variant
//!    `ttc-foe-mean`). A non-positive aggregate means the scene is not approaching: missing.
//! 5. The paper's moving-average filter (section 3.3): tau_n = (N-1)/N tau_{n-1} + z_n / N,
//!    N = `filter_n`, started at the first measurement; a frame without a measurement keeps the
//!    previous filtered value. On a ramp tau = T - t the filter lags by (N-1) frame intervals.
//! 6. Alarm when the filtered TTC is below `alarm_ttc_s` (the paper: "lower than a reference
//!    value determined through experiments").
//!
//! Conventions: image x right, y down, pixel centres at integers; TTC in seconds; flow from frame
//! k-1 to frame k is reported at frame k.

use datasets::{Frame, SequenceInfo};

use super::flow_input::{FlowChoice, FlowSampler, FlowVector};
use super::{Estimate, FrameEstimate, ParamSpec, Pipeline, PipelineRun, PipelineSpec, missing_row};
use crate::error::MethodError;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// How the FOE is fitted.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FoeFit {
    /// The paper's plain least squares.
    LeastSquares,
    /// Iteratively reweighted least squares with Huber weights on the line distance.
    Irls,
}

impl FoeFit {
    fn name(self) -> &'static str {
        match self {
            Self::LeastSquares => "least-squares",
            Self::Irls => "irls",
        }
    }
}

/// How per-vector TTCs are combined.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Aggregate {
    Median,
    Mean,
}

impl Aggregate {
    fn name(self) -> &'static str {
        match self {
            Self::Median => "median",
            Self::Mean => "mean",
        }
    }

    /// The median or mean of `values` (sorted in place), `None` when empty.
    #[must_use]
    pub fn apply(self, values: &mut [f64]) -> Option<f64> {
        if values.is_empty() {
            return None;
        }
        Some(match self {
            Self::Median => median_in_place(values),
            Self::Mean => values.iter().sum::<f64>() / values.len() as f64,
        })
    }
}

/// The median of `values` (reordered); the mean of the two middle values for an even count.
///
/// # Panics
/// When `values` is empty.
#[must_use]
pub fn median_in_place(values: &mut [f64]) -> f64 {
    let n = values.len();
    let mid = n / 2;
    let (_, upper, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
    let upper = *upper;
    if n % 2 == 1 {
        upper
    } else {
        let lower = values[..mid].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lower + upper)
    }
}

/// The paper's moving-average filter tau_n = (N-1)/N tau_{n-1} + z_n / N.
#[derive(Clone, Debug, PartialEq)]
pub struct TtcFilter {
    n: usize,
    state: Option<f64>,
}

impl TtcFilter {
    /// A filter of length `n` (at least 1; 1 passes measurements through).
    #[must_use]
    pub fn new(n: usize) -> Self {
        Self {
            n: n.max(1),
            state: None,
        }
    }

    /// Adds a measurement (or none) and returns the filtered value, if any yet.
    pub fn update(&mut self, z: Option<f64>) -> Option<f64> {
        if let Some(z) = z {
            let n = self.n as f64;
            self.state = Some(match self.state {
                None => z,
                Some(prev) => (n - 1.0) / n * prev + z / n,
            });
        }
        self.state
    }
}

/// Parameters of the TTC-from-FOE pipeline; defaults from the paper where it gives them.
#[derive(Clone, Debug, PartialEq)]
pub struct TtcFoeParams {
    /// FOE fit (the paper: least squares).
    pub foe: FoeFit,
    /// Huber threshold of the robust fit, pixels of line distance.
    pub huber_px: f64,
    /// Reweighting rounds of the robust fit.
    pub irls_iterations: usize,
    /// Aggregation of per-vector TTCs (the paper: median).
    pub aggregate: Aggregate,
    /// Grid stride when the flow is dense, pixels.
    pub flow_step: usize,
    /// Vectors shorter than this are dropped (their direction is noise), pixels.
    pub min_flow_px: f64,
    /// Fewer usable vectors than this is a missing estimate.
    pub min_vectors: usize,
    /// Filter length N (the paper does not state its N; 5 frames is 0.3-0.5 s at its 10-15 Hz).
    pub filter_n: usize,
    /// Alarm threshold on the filtered TTC, s (the paper's is found by experiment; 1 s here).
    pub alarm_ttc_s: f64,
}

impl Default for TtcFoeParams {
    fn default() -> Self {
        Self {
            foe: FoeFit::LeastSquares,
            huber_px: 2.0,
            irls_iterations: 10,
            aggregate: Aggregate::Median,
            flow_step: 8,
            min_flow_px: 0.05,
            min_vectors: 8,
            filter_n: 5,
            alarm_ttc_s: 1.0,
        }
    }
}

/// The output columns shared by `ttc-foe` and `ttc-divergence` (first two as DESIGN section 7).
pub const TTC_COLUMNS: [&str; 3] = ["ttc_s", "ttc_filtered_s", "alarm"];

const FOE_COLUMNS: [&str; 6] = [
    "ttc_s",
    "ttc_filtered_s",
    "alarm",
    "foe_x_px",
    "foe_y_px",
    "vectors",
];

/// Registry entries of the three FOE variants.
#[must_use]
pub fn specs() -> Vec<PipelineSpec> {
    let variants = [
        (
            "ttc-foe",
            "TTC from the FOE (least squares) and flow length, median, filtered (Ryu et al.)",
        ),
        ("ttc-foe-robust", "ttc-foe with an IRLS (Huber) FOE fit"),
        (
            "ttc-foe-mean",
            "ttc-foe aggregating per-vector TTCs by their mean",
        ),
    ];
    variants
        .iter()
        .map(|&(name, summary)| {
            let d = variant_defaults(name);
            PipelineSpec {
                name,
                summary,
                columns: FOE_COLUMNS.to_vec(),
                labels: Vec::new(),
                params: vec![
                    ParamSpec::new(
                        "flow",
                        "lucas-kanade",
                        "flow method by name (or `truth`), with flow.KEY params",
                    ),
                    ParamSpec::new("foe", d.foe.name(), "FOE fit: least-squares (the paper) or irls"),
                    ParamSpec::new("huber_px", d.huber_px, "Huber threshold of the irls fit, pixels"),
                    ParamSpec::new(
                        "irls_iterations",
                        d.irls_iterations,
                        "reweighting rounds of the irls fit",
                    ),
                    ParamSpec::new(
                        "aggregate",
                        d.aggregate.name(),
                        "median (the paper) or mean of per-vector TTCs",
                    ),
                    ParamSpec::new("flow_step", d.flow_step, "grid stride for dense flow, pixels"),
                    ParamSpec::new(
                        "min_flow_px",
                        d.min_flow_px,
                        "shorter vectors are dropped, pixels",
                    ),
                    ParamSpec::new(
                        "min_vectors",
                        d.min_vectors,
                        "fewer usable vectors: missing estimate",
                    ),
                    ParamSpec::new(
                        "filter_n",
                        d.filter_n,
                        "moving-average length N (paper: unstated)",
                    ),
                    ParamSpec::new(
                        "alarm_ttc_s",
                        d.alarm_ttc_s,
                        "alarm when the filtered TTC is below, s",
                    ),
                ],
            }
        })
        .collect()
}

fn variant_defaults(name: &str) -> TtcFoeParams {
    let mut d = TtcFoeParams::default();
    match name {
        "ttc-foe-robust" => d.foe = FoeFit::Irls,
        "ttc-foe-mean" => d.aggregate = Aggregate::Mean,
        _ => {}
    }
    d
}

/// Reads the parameters shared with `ttc-divergence`.
pub(super) fn read_common(
    r: &mut ParamReader<'_>,
    d: &TtcFoeParams,
) -> Result<(usize, f64, usize, usize, f64), MethodError> {
    let flow_step = r.usize("flow_step", d.flow_step, 1..=256)?;
    let min_flow_px = r.float("min_flow_px", d.min_flow_px, 0.0..=100.0)?;
    let min_vectors = r.usize("min_vectors", d.min_vectors, 3..=1_000_000)?;
    let filter_n = r.usize("filter_n", d.filter_n, 1..=1000)?;
    let alarm_ttc_s = r.float("alarm_ttc_s", d.alarm_ttc_s, 0.0..=1e6)?;
    Ok((flow_step, min_flow_px, min_vectors, filter_n, alarm_ttc_s))
}

/// Builds `ttc-foe`, `ttc-foe-robust` or `ttc-foe-mean`.
pub fn build(name: &'static str, params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
    let d = variant_defaults(name);
    let mut r = ParamReader::new(name, params);
    let flow = FlowChoice::read(&mut r, "lucas-kanade", ParamMap::new())?;
    let foe = match r.choice("foe", d.foe.name(), &["least-squares", "irls"])? {
        "irls" => FoeFit::Irls,
        _ => FoeFit::LeastSquares,
    };
    let huber_px = r.float("huber_px", d.huber_px, 1e-3..=1e4)?;
    let irls_iterations = r.usize("irls_iterations", d.irls_iterations, 1..=100)?;
    let aggregate = match r.choice("aggregate", d.aggregate.name(), &["median", "mean"])? {
        "mean" => Aggregate::Mean,
        _ => Aggregate::Median,
    };
    let (flow_step, min_flow_px, min_vectors, filter_n, alarm_ttc_s) = read_common(&mut r, &d)?;
    r.finish()?;
    Ok(Box::new(TtcFoe {
        name,
        flow,
        params: TtcFoeParams {
            foe,
            huber_px,
            irls_iterations,
            aggregate,
            flow_step,
            min_flow_px,
            min_vectors,
            filter_n,
            alarm_ttc_s,
        },
    }))
}

/// The TTC-from-FOE pipeline.
pub struct TtcFoe {
    name: &'static str,
    flow: FlowChoice,
    params: TtcFoeParams,
}

impl Pipeline for TtcFoe {
    fn name(&self) -> &str {
        self.name
    }

    fn params(&self) -> ParamMap {
        let p = &self.params;
        let mut m = ParamMap::new();
        m.insert("flow".into(), self.flow.param_value());
        m.insert("foe".into(), ParamValue::Str(p.foe.name().into()));
        m.insert("huber_px".into(), ParamValue::Float(p.huber_px));
        m.insert(
            "irls_iterations".into(),
            ParamValue::Int(p.irls_iterations as i64),
        );
        m.insert("aggregate".into(), ParamValue::Str(p.aggregate.name().into()));
        m.insert("flow_step".into(), ParamValue::Int(p.flow_step as i64));
        m.insert("min_flow_px".into(), ParamValue::Float(p.min_flow_px));
        m.insert("min_vectors".into(), ParamValue::Int(p.min_vectors as i64));
        m.insert("filter_n".into(), ParamValue::Int(p.filter_n as i64));
        m.insert("alarm_ttc_s".into(), ParamValue::Float(p.alarm_ttc_s));
        m
    }

    fn columns(&self) -> Vec<&'static str> {
        FOE_COLUMNS.to_vec()
    }

    fn start(&self, info: &SequenceInfo) -> Result<Box<dyn PipelineRun + '_>, MethodError> {
        super::check_sequence(self.name, info, 2)?;
        Ok(Box::new(TtcFoeRun {
            pipeline: self,
            sampler: self.flow.sampler(self.params.flow_step),
            filter: TtcFilter::new(self.params.filter_n),
            dt: 1.0 / info.fps,
        }))
    }
}

struct TtcFoeRun<'a> {
    pipeline: &'a TtcFoe,
    sampler: FlowSampler<'a>,
    filter: TtcFilter,
    dt: f64,
}

impl PipelineRun for TtcFoeRun<'_> {
    fn push(&mut self, frame: &Frame) -> Result<Option<FrameEstimate>, MethodError> {
        let Some(vectors) = self.sampler.push(frame)? else {
            return Ok(None);
        };
        let p = &self.pipeline.params;
        let measured = ttc_from_foe(&vectors, p, self.dt);
        let (ttc, foe, count) = match measured {
            Ok(m) => (Estimate::Value(m.ttc_s), Some(m.foe), m.vectors),
            Err(reason) => (Estimate::Missing(reason), None, vectors.len()),
        };
        let mut values = filtered_columns(&mut self.filter, ttc, p.alarm_ttc_s);
        match foe {
            Some([fx, fy]) => {
                values.push(Estimate::Value(fx));
                values.push(Estimate::Value(fy));
            }
            None => {
                let reason = missing_row(&values[0]);
                values.push(Estimate::Missing(reason.clone()));
                values.push(Estimate::Missing(reason));
            }
        }
        values.push(Estimate::Value(count as f64));
        Ok(Some(FrameEstimate {
            frame: frame.truth.index,
            t_s: frame.truth.t_s,
            values,
            labels: Vec::new(),
        }))
    }
}

/// `ttc_s, ttc_filtered_s, alarm` from a raw measurement, updating the filter.
pub(super) fn filtered_columns(filter: &mut TtcFilter, ttc: Estimate, alarm_ttc_s: f64) -> Vec<Estimate> {
    let filtered = filter.update(ttc.value());
    let (filtered, alarm) = match filtered {
        Some(f) => (
            Estimate::Value(f),
            Estimate::Value(f64::from(u8::from(f < alarm_ttc_s))),
        ),
        None => {
            let reason = missing_row(&ttc);
            (Estimate::Missing(reason.clone()), Estimate::Missing(reason))
        }
    };
    vec![ttc, filtered, alarm]
}

/// One frame's FOE measurement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FoeTtc {
    /// The aggregated TTC, s.
    pub ttc_s: f64,
    /// The FOE, pixels.
    pub foe: [f64; 2],
    /// Vectors used.
    pub vectors: usize,
}

/// The FOE and aggregated TTC of one frame pair, or the reason there is none.
pub fn ttc_from_foe(vectors: &[FlowVector], p: &TtcFoeParams, dt: f64) -> Result<FoeTtc, String> {
    let usable: Vec<FlowVector> = vectors
        .iter()
        .copied()
        .filter(|s| s.length() > p.min_flow_px && s.length().is_finite())
        .collect();
    if usable.len() < p.min_vectors {
        return Err(format!(
            "no usable vectors: {} of {} longer than {} px, {} needed",
            usable.len(),
            vectors.len(),
            p.min_flow_px,
            p.min_vectors
        ));
    }
    let foe = match p.foe {
        FoeFit::LeastSquares => foe_least_squares(&usable, None)?,
        FoeFit::Irls => foe_irls(&usable, p.huber_px, p.irls_iterations)?,
    };
    let mut taus: Vec<f64> = usable.iter().map(|s| signed_ttc_frames(s, foe) * dt).collect();
    let ttc = p.aggregate.apply(&mut taus).ok_or("no usable vectors")?;
    if !(ttc > 0.0 && ttc.is_finite()) {
        return Err("not approaching: the flow contracts towards the FOE".into());
    }
    Ok(FoeTtc {
        ttc_s: ttc,
        foe,
        vectors: usable.len(),
    })
}

/// Eq. 8 in frame intervals: distance from the FOE over flow length, negative when the vector
/// points towards the FOE.
#[must_use]
pub fn signed_ttc_frames(s: &FlowVector, foe: [f64; 2]) -> f64 {
    let (dx, dy) = (s.x - foe[0], s.y - foe[1]);
    let distance = dx.hypot(dy);
    let sign = if dx * s.u + dy * s.v >= 0.0 { 1.0 } else { -1.0 };
    sign * distance / s.length()
}

/// The paper's least-squares FOE, optionally weighted per row; rows are (v, -u) | x v - y u.
/// A near-singular normal matrix (parallel flow) is an error with its reason.
pub fn foe_least_squares(vectors: &[FlowVector], weights: Option<&[f64]>) -> Result<[f64; 2], String> {
    // Centre the coordinates so that the normal equations stay well conditioned.
    let n = vectors.len() as f64;
    let cx = vectors.iter().map(|s| s.x).sum::<f64>() / n;
    let cy = vectors.iter().map(|s| s.y).sum::<f64>() / n;
    let (mut s11, mut s12, mut s22, mut t1, mut t2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (i, s) in vectors.iter().enumerate() {
        let w = weights.map_or(1.0, |w| w[i]);
        let (a1, a2) = (s.v, -s.u);
        let b = (s.x - cx) * s.v - (s.y - cy) * s.u;
        s11 += w * a1 * a1;
        s12 += w * a1 * a2;
        s22 += w * a2 * a2;
        t1 += w * a1 * b;
        t2 += w * a2 * b;
    }
    let det = s11 * s22 - s12 * s12;
    let trace = s11 + s22;
    // Ratio of the eigenvalues' product to the squared sum: 0 for parallel flow, 1/4 at best.
    if trace.is_nan() || trace <= 0.0 || det <= 1e-6 * trace * trace {
        return Err("degenerate FOE: the flow vectors are (nearly) parallel".into());
    }
    let fx = (s22 * t1 - s12 * t2) / det + cx;
    let fy = (s11 * t2 - s12 * t1) / det + cy;
    if fx.is_finite() && fy.is_finite() {
        Ok([fx, fy])
    } else {
        Err("degenerate FOE: not finite".into())
    }
}

/// IRLS FOE: rows normalised to unit length (residual = line distance in pixels), Huber weights.
pub fn foe_irls(vectors: &[FlowVector], huber_px: f64, iterations: usize) -> Result<[f64; 2], String> {
    // Zero-length vectors carry no direction: weight 0.
    let base: Vec<f64> = vectors
        .iter()
        .map(|s| {
            let sq = s.u * s.u + s.v * s.v;
            if sq > 0.0 { 1.0 / sq } else { 0.0 }
        })
        .collect();
    let mut foe = foe_least_squares(vectors, Some(&base))?;
    let mut weights = base.clone();
    for _ in 0..iterations {
        for (i, s) in vectors.iter().enumerate() {
            let distance = ((foe[0] - s.x) * s.v - (foe[1] - s.y) * s.u).abs() / s.length().max(1e-12);
            let huber = if distance <= huber_px {
                1.0
            } else {
                huber_px / distance
            };
            weights[i] = base[i] * huber;
        }
        let next = foe_least_squares(vectors, Some(&weights))?;
        let moved = (next[0] - foe[0]).hypot(next[1] - foe[1]);
        foe = next;
        if moved < 1e-6 {
            break;
        }
    }
    Ok(foe)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The flow of a fronto-parallel approach at TTC `tau_frames` (at the second frame) with the
    /// FOE at `foe`: u = (x - foe) / tau.
    fn radial(foe: [f64; 2], tau_frames: f64) -> Vec<FlowVector> {
        let mut out = Vec::new();
        for j in 0..12 {
            for i in 0..16 {
                let (x, y) = (i as f64 * 20.0, j as f64 * 20.0);
                out.push(FlowVector {
                    x,
                    y,
                    u: (x - foe[0]) / tau_frames,
                    v: (y - foe[1]) / tau_frames,
                });
            }
        }
        out
    }

    #[test]
    fn least_squares_recovers_an_off_centre_foe_and_the_ttc() {
        let foe = [117.3, 94.6];
        let vectors = radial(foe, 25.0);
        let p = TtcFoeParams::default();
        let m = ttc_from_foe(&vectors, &p, 0.1).unwrap();
        assert!(
            (m.foe[0] - foe[0]).abs() < 1e-6 && (m.foe[1] - foe[1]).abs() < 1e-6,
            "{m:?}"
        );
        assert!((m.ttc_s - 2.5).abs() < 1e-9, "{m:?}");
    }

    #[test]
    fn irls_ignores_outliers_that_pull_the_plain_fit() {
        let foe = [160.0, 120.0];
        let mut vectors = radial(foe, 20.0);
        // A fifth of the vectors from an independently moving object: uniform flow to the right.
        for s in vectors.iter_mut().step_by(5) {
            s.u = 12.0;
            s.v = 4.0;
        }
        let plain = foe_least_squares(&vectors, None).unwrap();
        let robust = foe_irls(&vectors, 2.0, 20).unwrap();
        let err = |f: [f64; 2]| (f[0] - foe[0]).hypot(f[1] - foe[1]);
        assert!(err(plain) > 2.0, "plain fit should be pulled: {plain:?}");
        assert!(err(robust) < 0.5, "robust {robust:?} plain {plain:?}");
    }

    #[test]
    fn parallel_flow_is_a_degenerate_foe_not_a_number() {
        let vectors: Vec<FlowVector> = (0..50)
            .map(|i| FlowVector {
                x: f64::from(i) * 3.0,
                y: f64::from(i % 7) * 10.0,
                u: 2.0,
                v: -1.0,
            })
            .collect();
        let e = ttc_from_foe(&vectors, &TtcFoeParams::default(), 0.1).unwrap_err();
        assert!(e.contains("degenerate FOE"), "{e}");
    }

    #[test]
    fn contracting_flow_is_not_approaching() {
        let vectors = radial([160.0, 120.0], -30.0);
        let e = ttc_from_foe(&vectors, &TtcFoeParams::default(), 0.1).unwrap_err();
        assert!(e.contains("not approaching"), "{e}");
    }

    #[test]
    fn too_few_vectors_is_missing_with_reason() {
        let e = ttc_from_foe(&radial([0.0, 0.0], 10.0)[..3], &TtcFoeParams::default(), 0.1).unwrap_err();
        assert!(e.contains("no usable vectors"), "{e}");
    }

    #[test]
    fn filter_lags_a_ramp_by_n_minus_one_samples() {
        // z_n = T - n dt: the steady-state output is z_n + (N-1) dt.
        let (n, dt) = (5, 0.1);
        let mut f = TtcFilter::new(n);
        let mut out = 0.0;
        let mut z = 0.0;
        for k in 0..200 {
            z = 30.0 - f64::from(k) * dt;
            out = f.update(Some(z)).unwrap();
        }
        assert!((out - z - (n as f64 - 1.0) * dt).abs() < 1e-9, "{out} {z}");
        // A missing measurement holds the state.
        assert_eq!(f.update(None), Some(out));
    }

    #[test]
    fn median_handles_even_and_odd_counts() {
        assert_eq!(median_in_place(&mut [3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median_in_place(&mut [4.0, 1.0, 3.0, 2.0]), 2.5);
    }
}
