//! Flight speed from flow by ground-plane geometry (`speed-geometric`), beyond the speed paper:
//! the tilt and attitude biases it reports (Tables III) are modelled away instead of ignored.
//!
//! Given the camera tilt (`tilt_deg`, known from the mount), the attitude and body rates (the
//! frame truth stands for an IMU, as the issue allows) and the altitude (`altitude_m`, a
//! barometer's reference):
//! 1. Each flow vector is evaluated at its midpoint m = p + f/2 (second-order accurate over the
//!    frame interval). Its ray r_c = ((x - cx)/f_x, (y - cy)/f_y, 1) is turned to the world by
//!    R_wc = R_wb(roll, pitch, yaw) R_bc(tilt) and intersected with the ground plane down = 0
//!    from the camera at down = -h: lambda = h / (R_wc r_c)_down, the depth Z = lambda along the
//!    optical axis. Rays at or above the horizon are skipped.
//! 2. Derotation: the body rates, turned into camera axes (Omega_c = R_bc^T omega_b), predict the
//!    rotational flow x'y' Ox - (1 + x'^2) Oy + y' Oz and (1 + y'^2) Ox - x'y' Oy - x' Oz (x', y'
//!    normalised coordinates), which is subtracted.
//! 3. The translational field is linear in the camera velocity T: u/(f_x dt) = (-Tx + x' Tz)/Z,
//!    v/(f_y dt) = (-Ty + y' Tz)/Z. T is fitted by least squares with Huber reweighting on the
//!    pixel residual (`huber_px`, `irls_iterations`), then Tukey-biweight rounds
//!    (`tukey_iterations`, cut-off 4.685 x 1.4826 x the median absolute residual, at least
//!    `tukey_min_px` and at most `huber_px`) give zero weight to coherent groups of wrong vectors, such as a dense
//!    method's field smoothed toward zero over a uniform clearing; V_world = R_wc T gives
//!    V_N, V_E.
//!
//! The altitude bias is removed only when `altitude_m` is the true altitude: every depth scales
//! with the reference, so with a wrong one the speed scales by h_ref / h exactly as the median
//! estimator's does. Position is integrated as in [`super::speed`].

use datasets::{Frame, FrameTruth, Intrinsics, SequenceInfo};
use generators::pose::{CameraMount, rotation_body_to_world};
use nalgebra::{Matrix3, Vector3};

use super::flow_input::{FlowChoice, FlowSampler, FlowVector};
use super::speed::{
    PAPER_ALTITUDE_M, PositionIntegrator, SPEED_COLUMNS, paper_farneback_params, speed_columns,
};
use super::{FrameEstimate, ParamSpec, Pipeline, PipelineRun, PipelineSpec};
use crate::error::MethodError;
use crate::params::{ParamMap, ParamReader, ParamValue};

/// The registry name.
pub const NAME: &str = "speed-geometric";

/// Parameters of the geometric speed estimator.
#[derive(Clone, Debug, PartialEq)]
pub struct GeometricParams {
    /// Reference altitude, m (the paper's 100 m).
    pub altitude_m: f64,
    /// Known camera tilt about body y, degrees (positive: axis forward).
    pub tilt_deg: f64,
    /// Use the IMU attitude from the frame truth (`true`) or assume level flight.
    pub use_attitude: bool,
    /// Subtract the rotational flow predicted from the body rates.
    pub derotate: bool,
    /// Grid stride over a dense field, pixels.
    pub flow_step: usize,
    /// Huber threshold on the flow residual, pixels.
    pub huber_px: f64,
    /// Reweighting rounds.
    pub irls_iterations: usize,
    /// Tukey-biweight rounds after the Huber rounds. Huber still pulls the fit toward a
    /// coherent group of wrong vectors: a dense method's field in a uniform patch (a forest
    /// clearing, a city plaza) is smoothed toward zero and biased the tilted forest estimate
    /// by -0.43 m/s. The biweight gives such vectors zero weight.
    pub tukey_iterations: usize,
    /// Floor of the biweight's cut-off, pixels: with near-exact flow the residual scale
    /// collapses and the cut-off would reject rounding noise.
    pub tukey_min_px: f64,
    /// Fewer usable vectors than this is a missing estimate.
    pub min_vectors: usize,
    /// Vectors anchored closer than this to the image border are not used, pixels: dense
    /// methods are least reliable where their window leaves the image (half the paper's
    /// Farneback FilterSize of 60, rounded up).
    pub margin_px: usize,
}

impl Default for GeometricParams {
    fn default() -> Self {
        Self {
            altitude_m: PAPER_ALTITUDE_M,
            tilt_deg: 0.0,
            use_attitude: true,
            derotate: true,
            flow_step: 4,
            huber_px: 0.5,
            irls_iterations: 5,
            tukey_iterations: 5,
            tukey_min_px: 0.1,
            min_vectors: 16,
            margin_px: 32,
        }
    }
}

/// The registry entry.
#[must_use]
pub fn spec() -> PipelineSpec {
    let d = GeometricParams::default();
    PipelineSpec {
        name: NAME,
        summary: "V_N, V_E by back-projecting flow onto the ground (known tilt, IMU attitude and rates)",
        columns: SPEED_COLUMNS.to_vec(),
        labels: Vec::new(),
        params: vec![
            ParamSpec::new(
                "flow",
                "farneback",
                "dense flow method (default: the paper's settings), or `truth`",
            ),
            ParamSpec::new(
                "altitude_m",
                ParamValue::Float(d.altitude_m),
                "reference altitude above the ground, m",
            ),
            ParamSpec::new(
                "tilt_deg",
                ParamValue::Float(d.tilt_deg),
                "known camera tilt about body y, degrees",
            ),
            ParamSpec::new(
                "use_attitude",
                d.use_attitude,
                "use the IMU attitude (frame truth) or assume level",
            ),
            ParamSpec::new("derotate", d.derotate, "subtract the flow of the IMU body rates"),
            ParamSpec::new(
                "flow_step",
                d.flow_step,
                "grid stride over the dense field, pixels",
            ),
            ParamSpec::new(
                "huber_px",
                d.huber_px,
                "Huber threshold on the flow residual, pixels",
            ),
            ParamSpec::new("irls_iterations", d.irls_iterations, "reweighting rounds"),
            ParamSpec::new(
                "tukey_iterations",
                d.tukey_iterations,
                "Tukey-biweight rounds after Huber (cut-off 6.9 MAD, at most huber_px)",
            ),
            ParamSpec::new(
                "tukey_min_px",
                d.tukey_min_px,
                "floor of the biweight cut-off, pixels",
            ),
            ParamSpec::new(
                "min_vectors",
                d.min_vectors,
                "fewer usable vectors: missing estimate",
            ),
            ParamSpec::new(
                "margin_px",
                d.margin_px,
                "vectors this close to the border are not used, pixels",
            ),
        ],
    }
}

/// Builds `speed-geometric`.
pub fn build(params: &ParamMap) -> Result<Box<dyn Pipeline>, MethodError> {
    let d = GeometricParams::default();
    let mut r = ParamReader::new(NAME, params);
    let flow = FlowChoice::read(&mut r, "farneback", paper_farneback_params())?;
    let p = GeometricParams {
        altitude_m: r.float("altitude_m", d.altitude_m, 0.1..=100_000.0)?,
        tilt_deg: r.float("tilt_deg", d.tilt_deg, -80.0..=80.0)?,
        use_attitude: r.bool("use_attitude", d.use_attitude)?,
        derotate: r.bool("derotate", d.derotate)?,
        flow_step: r.usize("flow_step", d.flow_step, 1..=256)?,
        huber_px: r.float("huber_px", d.huber_px, 1e-3..=1e3)?,
        irls_iterations: r.usize("irls_iterations", d.irls_iterations, 0..=100)?,
        tukey_iterations: r.usize("tukey_iterations", d.tukey_iterations, 0..=100)?,
        tukey_min_px: r.float("tukey_min_px", d.tukey_min_px, 1e-4..=1e3)?,
        min_vectors: r.usize("min_vectors", d.min_vectors, 3..=10_000_000)?,
        margin_px: r.usize("margin_px", d.margin_px, 0..=10_000)?,
    };
    r.finish()?;
    Ok(Box::new(GeometricSpeed { flow, params: p }))
}

/// The geometric speed pipeline.
pub struct GeometricSpeed {
    flow: FlowChoice,
    params: GeometricParams,
}

impl Pipeline for GeometricSpeed {
    fn name(&self) -> &str {
        NAME
    }

    fn params(&self) -> ParamMap {
        let p = &self.params;
        let mut m = ParamMap::new();
        m.insert("flow".into(), self.flow.param_value());
        m.insert("altitude_m".into(), ParamValue::Float(p.altitude_m));
        m.insert("tilt_deg".into(), ParamValue::Float(p.tilt_deg));
        m.insert("use_attitude".into(), ParamValue::Bool(p.use_attitude));
        m.insert("derotate".into(), ParamValue::Bool(p.derotate));
        m.insert("flow_step".into(), ParamValue::Int(p.flow_step as i64));
        m.insert("huber_px".into(), ParamValue::Float(p.huber_px));
        m.insert(
            "irls_iterations".into(),
            ParamValue::Int(p.irls_iterations as i64),
        );
        m.insert(
            "tukey_iterations".into(),
            ParamValue::Int(p.tukey_iterations as i64),
        );
        m.insert("tukey_min_px".into(), ParamValue::Float(p.tukey_min_px));
        m.insert("min_vectors".into(), ParamValue::Int(p.min_vectors as i64));
        m.insert("margin_px".into(), ParamValue::Int(p.margin_px as i64));
        m
    }

    fn columns(&self) -> Vec<&'static str> {
        SPEED_COLUMNS.to_vec()
    }

    fn start(&self, info: &SequenceInfo) -> Result<Box<dyn PipelineRun + '_>, MethodError> {
        super::check_sequence(NAME, info, 2)?;
        Ok(Box::new(GeometricRun {
            pipeline: self,
            sampler: self.flow.sampler(self.params.flow_step),
            position: PositionIntegrator::default(),
            intrinsics: info.intrinsics,
            dt: 1.0 / info.fps,
            previous_truth: None,
        }))
    }
}

struct GeometricRun<'a> {
    pipeline: &'a GeometricSpeed,
    sampler: FlowSampler<'a>,
    position: PositionIntegrator,
    intrinsics: Intrinsics,
    dt: f64,
    /// The IMU reading at the first frame of the pair.
    previous_truth: Option<FrameTruth>,
}

impl PipelineRun for GeometricRun<'_> {
    fn push(&mut self, frame: &Frame) -> Result<Option<FrameEstimate>, MethodError> {
        let imu = self.previous_truth.replace(frame.truth.clone());
        let Some(vectors) = self.sampler.push(frame)? else {
            return Ok(None);
        };
        let imu = imu.unwrap_or_else(|| frame.truth.clone());
        let velocity = ground_velocity(&vectors, &self.pipeline.params, &self.intrinsics, &imu, self.dt);
        let position = self.position.step(velocity.as_ref().ok().copied(), self.dt);
        Ok(Some(FrameEstimate {
            frame: frame.truth.index,
            t_s: frame.truth.t_s,
            values: speed_columns(velocity, position),
            labels: Vec::new(),
        }))
    }
}

/// The (V_N, V_E) that best explains `vectors` over the ground plane, or why there is none.
pub fn ground_velocity(
    vectors: &[FlowVector],
    p: &GeometricParams,
    cam: &Intrinsics,
    imu: &FrameTruth,
    dt: f64,
) -> Result<[f64; 2], String> {
    let r_bc = CameraMount::Downward { tilt_deg: p.tilt_deg }.camera_to_body();
    let r_wb = if p.use_attitude {
        let [roll, pitch, yaw] = imu.attitude_deg.map(f64::to_radians);
        rotation_body_to_world(roll, pitch, yaw)
    } else {
        Matrix3::identity()
    };
    let r_wc = r_wb * r_bc;
    let omega_c = if p.derotate {
        r_bc.transpose() * Vector3::from(imu.body_rates_dps.map(f64::to_radians))
    } else {
        Vector3::zeros()
    };
    // Per vector: two rows of the linear system in T (camera axes), in pixels.
    let mut rows: Vec<([f64; 3], f64)> = Vec::with_capacity(2 * vectors.len());
    let margin = p.margin_px as f64;
    let (x_max, y_max) = (cam.width as f64 - 1.0 - margin, cam.height as f64 - 1.0 - margin);
    for s in vectors {
        if s.x < margin || s.y < margin || s.x > x_max || s.y > y_max {
            continue;
        }
        let (mx, my) = (s.x + 0.5 * s.u, s.y + 0.5 * s.v);
        let (xn, yn) = ((mx - cam.cx) / cam.fx, (my - cam.cy) / cam.fy);
        let ray_w = r_wc * Vector3::new(xn, yn, 1.0);
        if ray_w.z <= 1e-6 {
            continue;
        }
        let depth = p.altitude_m / ray_w.z;
        let (ox, oy, oz) = (omega_c.x, omega_c.y, omega_c.z);
        let rot_u = xn * yn * ox - (1.0 + xn * xn) * oy + yn * oz;
        let rot_v = (1.0 + yn * yn) * ox - xn * yn * oy - xn * oz;
        let (ku, kv) = (cam.fx * dt, cam.fy * dt);
        rows.push(([-ku / depth, 0.0, ku * xn / depth], s.u - ku * rot_u));
        rows.push(([0.0, -kv / depth, kv * yn / depth], s.v - kv * rot_v));
    }
    if rows.len() / 2 < p.min_vectors {
        return Err(format!(
            "no usable vectors: {} below the horizon, {} needed",
            rows.len() / 2,
            p.min_vectors
        ));
    }
    let mut weights = vec![1.0; rows.len()];
    let mut t = solve_weighted(&rows, &weights)?;
    for _ in 0..p.irls_iterations {
        for (w, (a, b)) in weights.iter_mut().zip(&rows) {
            let residual = (a[0] * t.x + a[1] * t.y + a[2] * t.z - b).abs();
            *w = if residual <= p.huber_px {
                1.0
            } else {
                p.huber_px / residual
            };
        }
        t = solve_weighted(&rows, &weights)?;
    }
    let mut abs_residuals = vec![0.0; rows.len()];
    for _ in 0..p.tukey_iterations {
        for (r, (a, b)) in abs_residuals.iter_mut().zip(&rows) {
            *r = (a[0] * t.x + a[1] * t.y + a[2] * t.z - b).abs();
        }
        let mut sorted = abs_residuals.clone();
        sorted.sort_by(f64::total_cmp);
        let mad = sorted[sorted.len() / 2];
        // 4.685 sigma gives 95% efficiency under Gaussian noise; 1.4826 MAD estimates sigma.
        // Capped at the Huber threshold: a residual the Huber stage already called an outlier
        // is not let back in because a biased start inflated the scale.
        let cut = (4.685 * 1.4826 * mad).clamp(p.tukey_min_px, p.huber_px.max(p.tukey_min_px));
        for (w, r) in weights.iter_mut().zip(&abs_residuals) {
            let q = r / cut;
            *w = if q < 1.0 { (1.0 - q * q).powi(2) } else { 0.0 };
        }
        t = solve_weighted(&rows, &weights)?;
    }
    let v_world = r_wc * t;
    Ok([v_world.x, v_world.y])
}

fn solve_weighted(rows: &[([f64; 3], f64)], weights: &[f64]) -> Result<Vector3<f64>, String> {
    let mut m = Matrix3::<f64>::zeros();
    let mut rhs = Vector3::<f64>::zeros();
    for ((a, b), w) in rows.iter().zip(weights) {
        let a = Vector3::from(*a);
        m += *w * a * a.transpose();
        rhs += *w * *b * a;
    }
    let scale = m.abs().max();
    if scale.is_nan() || scale <= 0.0 {
        return Err("degenerate velocity fit: no weight".into());
    }
    let chol = (m / scale)
        .cholesky()
        .ok_or("degenerate velocity fit: the flow does not constrain the velocity")?;
    let t = chol.solve(&(rhs / scale));
    if t.iter().all(|x| x.is_finite()) {
        Ok(t)
    } else {
        Err("degenerate velocity fit: not finite".into())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The exact motion field of a camera at altitude h over flat ground, by projecting ground
    /// points at the two instants (no small-motion approximation).
    fn exact_ground_flow(
        cam: &Intrinsics,
        r_wc: &Matrix3<f64>,
        h: f64,
        v_world: Vector3<f64>,
        dt: f64,
    ) -> Vec<FlowVector> {
        let c0 = Vector3::new(0.0, 0.0, -h);
        let c1 = c0 + v_world * dt;
        let mut out = Vec::new();
        for j in (0..cam.height).step_by(6) {
            for i in (0..cam.width).step_by(6) {
                let (x, y) = (i as f64, j as f64);
                let ray = r_wc * Vector3::new((x - cam.cx) / cam.fx, (y - cam.cy) / cam.fy, 1.0);
                if ray.z <= 0.0 {
                    continue;
                }
                let ground = c0 + ray * (h / ray.z);
                let pc = r_wc.transpose() * (ground - c1);
                let [x1, y1] = cam.project([pc.x, pc.y, pc.z]).unwrap();
                out.push(FlowVector {
                    x,
                    y,
                    u: x1 - x,
                    v: y1 - y,
                });
            }
        }
        out
    }

    #[test]
    fn recovers_the_velocity_of_a_tilted_camera_where_the_median_is_biased() {
        let cam = Intrinsics::from_hfov(160, 90, 60.0).unwrap();
        let (h, dt) = (100.0, 1.0 / 30.0);
        for tilt in [-20.0, 0.0, 20.0] {
            let p = GeometricParams {
                tilt_deg: tilt,
                ..GeometricParams::default()
            };
            let r_wc = CameraMount::Downward { tilt_deg: tilt }.camera_to_body();
            let v = Vector3::new(25.0, 3.0, 0.0);
            let flow = exact_ground_flow(&cam, &r_wc, h, v, dt);
            let imu = FrameTruth::default();
            let [vn, ve] = ground_velocity(&flow, &p, &cam, &imu, dt).unwrap();
            assert!(
                (vn - 25.0).abs() < 0.05 && (ve - 3.0).abs() < 0.05,
                "tilt {tilt}: {vn} {ve}"
            );
        }
    }

    /// A quarter of the usable field smoothed to zero (a dense method over a uniform clearing) biases
    /// the Huber fit; the biweight rounds reject it.
    #[test]
    fn the_biweight_rejects_a_coherent_patch_of_zero_flow() {
        let cam = Intrinsics::from_hfov(160, 90, 60.0).unwrap();
        let (h, dt) = (100.0, 1.0 / 30.0);
        let r_wc = CameraMount::Downward { tilt_deg: 20.0 }.camera_to_body();
        let mut flow = exact_ground_flow(&cam, &r_wc, h, Vector3::new(25.0, 0.0, 0.0), dt);
        for f in flow.iter_mut().filter(|f| f.x < 80.0 && f.y > 44.0) {
            (f.u, f.v) = (0.3 * f.u, 0.3 * f.v);
        }
        let imu = FrameTruth::default();
        let huber_only = GeometricParams {
            tilt_deg: 20.0,
            tukey_iterations: 0,
            ..GeometricParams::default()
        };
        let with_biweight = GeometricParams {
            tukey_iterations: 5,
            ..huber_only.clone()
        };
        let [vn_huber, _] = ground_velocity(&flow, &huber_only, &cam, &imu, dt).unwrap();
        let [vn, ve] = ground_velocity(&flow, &with_biweight, &cam, &imu, dt).unwrap();
        // Huber alone lands near 14.5 m/s; the rest is the model error of the exact field.
        assert!(vn_huber < 20.0, "{vn_huber}");
        assert!(
            (vn - 25.0).abs() < 0.1 && ve.abs() < 0.1,
            "{vn} {ve} (huber {vn_huber})"
        );
    }

    #[test]
    fn a_wrong_altitude_reference_scales_the_speed() {
        let cam = Intrinsics::from_hfov(160, 90, 60.0).unwrap();
        let dt = 1.0 / 30.0;
        let flow = exact_ground_flow(
            &cam,
            &Matrix3::identity(),
            120.0,
            Vector3::new(25.0, 0.0, 0.0),
            dt,
        );
        let p = GeometricParams::default();
        let [vn, _] = ground_velocity(&flow, &p, &cam, &FrameTruth::default(), dt).unwrap();
        assert!((vn - 25.0 * 100.0 / 120.0).abs() < 0.05, "{vn}");
    }

    #[test]
    fn body_rates_are_derotated() {
        let cam = Intrinsics::from_hfov(160, 90, 60.0).unwrap();
        let dt = 1.0 / 30.0;
        let mut flow = exact_ground_flow(
            &cam,
            &Matrix3::identity(),
            100.0,
            Vector3::new(20.0, 0.0, 0.0),
            dt,
        );
        // Add the flow of a pitch rate q = 10 deg/s (camera y axis = body y).
        let q = 10f64.to_radians();
        for s in &mut flow {
            let (xn, yn) = ((s.x - cam.cx) / cam.fx, (s.y - cam.cy) / cam.fy);
            s.u += cam.fx * dt * (-(1.0 + xn * xn) * q);
            s.v += cam.fy * dt * (-xn * yn * q);
        }
        let imu = FrameTruth {
            body_rates_dps: [0.0, 10.0, 0.0],
            ..FrameTruth::default()
        };
        let p = GeometricParams::default();
        let [vn, _] = ground_velocity(&flow, &p, &cam, &imu, dt).unwrap();
        assert!((vn - 20.0).abs() < 0.1, "{vn}");
        let off = GeometricParams {
            derotate: false,
            ..GeometricParams::default()
        };
        let [vn_raw, _] = ground_velocity(&flow, &off, &cam, &imu, dt).unwrap();
        assert!((vn_raw - 20.0).abs() > 5.0, "{vn_raw}");
    }
}
