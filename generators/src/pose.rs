//! Rigid-body motion and camera poses.
//!
//! # Frames
//! - World: NED (north, east, down), metres; the ground is the plane down = 0, so a body at
//!   altitude h has down = -h.
//! - Body: FRD (x forward, y right, z down). Attitude is ZYX Euler (yaw, then pitch, then
//!   roll) taking NED to body; [`rotation_body_to_world`] builds R_wb so that v_w = R_wb v_b.
//! - Downward camera: camera x = body x, y = body y, z = body z (down), then tilted about
//!   body y by `tilt_deg`; positive tilt turns the optical axis toward the flight direction.
//! - Forward camera: camera z = body x, camera x = body y, camera y = body z.
//!
//! Motion with constant body velocity and constant body rates has a closed form:
//! R(t) = R0 exp(t \[w\]x) and p(t) = p0 + R0 (t I + (1 - cos wt)/w^2 K + (t - sin(wt)/w)/w^2 K^2) v_b
//! with K = \[w\]x, which the truth uses so that it is exact at every frame.

use nalgebra::{Matrix3, Rotation3, Vector3};

use datasets::{FrameTruth, Intrinsics};

/// Body-to-world rotation from ZYX Euler angles in radians.
#[must_use]
pub fn rotation_body_to_world(roll: f64, pitch: f64, yaw: f64) -> Matrix3<f64> {
    *Rotation3::from_euler_angles(roll, pitch, yaw).matrix()
}

/// (roll, pitch, yaw) in radians of a body-to-world rotation.
#[must_use]
pub fn euler_from_rotation(r: &Matrix3<f64>) -> (f64, f64, f64) {
    Rotation3::from_matrix_unchecked(*r).euler_angles()
}

/// The cross-product matrix \[w\]x.
#[must_use]
pub fn skew(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// State of the body at one instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BodyState {
    /// Position in NED, metres.
    pub position: Vector3<f64>,
    /// Body-to-world rotation R_wb.
    pub rotation: Matrix3<f64>,
    /// Velocity in body axes, m/s.
    pub velocity_body: Vector3<f64>,
    /// Body rates (p, q, r), rad/s.
    pub rates_body: Vector3<f64>,
}

impl BodyState {
    /// Velocity in NED, m/s.
    #[must_use]
    pub fn velocity_world(&self) -> Vector3<f64> {
        self.rotation * self.velocity_body
    }
}

/// A trajectory: the body state at any time.
pub trait Motion: Send + Sync {
    /// The state at time `t_s` seconds.
    fn state_at(&self, t_s: f64) -> BodyState;
}

/// Constant body velocity and constant body rates, integrated in closed form.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ConstantRateMotion {
    pub start_position: Vector3<f64>,
    pub start_rotation: Matrix3<f64>,
    pub velocity_body: Vector3<f64>,
    pub rates_body: Vector3<f64>,
}

impl Motion for ConstantRateMotion {
    fn state_at(&self, t: f64) -> BodyState {
        let w = self.rates_body;
        let wn = w.norm();
        let k = skew(&w);
        let (exp_k, integral) = if wn * t.abs() < 1e-9 {
            // Series limits: exp = I + tK, integral = tI + t^2/2 K.
            (
                Matrix3::identity() + k * t,
                Matrix3::identity() * t + k * (t * t / 2.0),
            )
        } else {
            let th = wn * t;
            let k2 = k * k;
            let exp = Matrix3::identity() + k * (th.sin() / wn) + k2 * ((1.0 - th.cos()) / (wn * wn));
            let int = Matrix3::identity() * t
                + k * ((1.0 - th.cos()) / (wn * wn))
                + k2 * ((t - th.sin() / wn) / (wn * wn));
            (exp, int)
        };
        BodyState {
            position: self.start_position + self.start_rotation * integral * self.velocity_body,
            rotation: self.start_rotation * exp_k,
            velocity_body: self.velocity_body,
            rates_body: w,
        }
    }
}

/// How the camera is mounted on the body.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum CameraMount {
    /// Looking down, tilted about body y by this many degrees (positive: axis forward).
    Downward { tilt_deg: f64 },
    /// Looking forward along body x.
    Forward,
}

impl CameraMount {
    /// The camera-to-body rotation R_bc.
    #[must_use]
    pub fn camera_to_body(&self) -> Matrix3<f64> {
        match *self {
            Self::Downward { tilt_deg } => {
                *Rotation3::from_axis_angle(&Vector3::y_axis(), tilt_deg.to_radians()).matrix()
            }
            Self::Forward => Matrix3::new(0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0),
        }
    }

    /// The tilt recorded in truth (0 for the forward camera).
    #[must_use]
    pub fn tilt_deg(&self) -> f64 {
        match *self {
            Self::Downward { tilt_deg } => tilt_deg,
            Self::Forward => 0.0,
        }
    }
}

/// A camera pose: position and camera-to-world rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    pub position: Vector3<f64>,
    /// R_wc: columns are the camera axes in world coordinates.
    pub rotation: Matrix3<f64>,
}

impl CameraPose {
    /// The pose of a camera mounted on a body in `state`.
    #[must_use]
    pub fn from_body(state: &BodyState, mount: &CameraMount) -> Self {
        Self {
            position: state.position,
            rotation: state.rotation * mount.camera_to_body(),
        }
    }

    /// A world point in camera coordinates.
    #[must_use]
    #[inline]
    pub fn world_to_camera(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation.transpose() * (p - self.position)
    }

    /// The world direction of the ray through image point (x, y), scaled so that its
    /// camera-frame z component is 1 (the ray parameter is then depth along the optical axis).
    #[must_use]
    #[inline]
    pub fn ray_world(&self, cam: &Intrinsics, x: f64, y: f64) -> Vector3<f64> {
        let r = cam.ray(x, y);
        self.rotation * Vector3::new(r[0], r[1], r[2])
    }

    /// The focus of expansion for a world velocity: the image of the translation direction,
    /// `None` when the translation is (nearly) parallel to the image plane or points backward.
    #[must_use]
    pub fn focus_of_expansion(&self, cam: &Intrinsics, velocity_world: &Vector3<f64>) -> Option<[f64; 2]> {
        let v = self.rotation.transpose() * velocity_world;
        let n = v.norm();
        if n < 1e-12 || v.z <= 1e-6 * n {
            return None;
        }
        cam.project([v.x, v.y, v.z])
    }
}

/// Fills the pose and motion fields of a frame's truth.
#[must_use]
pub fn frame_truth(
    index: usize,
    t_s: f64,
    state: &BodyState,
    mount: &CameraMount,
    cam: &Intrinsics,
) -> FrameTruth {
    let pose = CameraPose::from_body(state, mount);
    let (roll, pitch, yaw) = euler_from_rotation(&state.rotation);
    let v_w = state.velocity_world();
    let r = pose.rotation;
    FrameTruth {
        index,
        t_s,
        position_ned_m: state.position.into(),
        velocity_ned_mps: v_w.into(),
        velocity_body_mps: state.velocity_body.into(),
        attitude_deg: [roll.to_degrees(), pitch.to_degrees(), yaw.to_degrees()],
        body_rates_dps: [
            state.rates_body.x.to_degrees(),
            state.rates_body.y.to_degrees(),
            state.rates_body.z.to_degrees(),
        ],
        altitude_m: -state.position.z,
        tilt_deg: mount.tilt_deg(),
        camera_to_world: [
            [r[(0, 0)], r[(0, 1)], r[(0, 2)]],
            [r[(1, 0)], r[(1, 1)], r[(1, 2)]],
            [r[(2, 0)], r[(2, 1)], r[(2, 2)]],
        ],
        foe_px: pose.focus_of_expansion(cam, &v_w),
        ttc_s: None,
        obstacles: Vec::new(),
        events: Vec::new(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: &Vector3<f64>, b: &Vector3<f64>, tol: f64) -> bool {
        (a - b).norm() < tol
    }

    #[test]
    fn constant_rate_matches_fine_euler_integration() {
        let m = ConstantRateMotion {
            start_position: Vector3::new(1.0, 2.0, -50.0),
            start_rotation: rotation_body_to_world(0.1, -0.05, 0.7),
            velocity_body: Vector3::new(10.0, 1.0, -0.5),
            rates_body: Vector3::new(0.2, -0.3, 0.5),
        };
        let (mut p, mut r) = (m.start_position, m.start_rotation);
        let n = 200_000;
        let dt = 2.0 / n as f64;
        for _ in 0..n {
            // Midpoint step for the position, exact exponential for the rotation.
            let half = r * (Matrix3::identity() + skew(&m.rates_body) * (dt / 2.0));
            p += half * m.velocity_body * dt;
            r *= *Rotation3::from_scaled_axis(m.rates_body * dt).matrix();
        }
        let s = m.state_at(2.0);
        assert!(close(&s.position, &p, 1e-6), "{} vs {}", s.position, p);
        assert!((s.rotation - r).norm() < 1e-9);
    }

    #[test]
    fn mounts_point_where_the_conventions_say() {
        let down = CameraMount::Downward { tilt_deg: 0.0 }.camera_to_body();
        assert!(close(&(down * Vector3::z()), &Vector3::z(), 1e-12));
        let tilted = CameraMount::Downward { tilt_deg: 30.0 }.camera_to_body() * Vector3::z();
        assert!(
            tilted.x > 0.49 && tilted.z > 0.86,
            "positive tilt turns the axis forward: {tilted}"
        );
        let fwd = CameraMount::Forward.camera_to_body();
        assert!(close(&(fwd * Vector3::z()), &Vector3::x(), 1e-12));
        assert!(close(&(fwd * Vector3::x()), &Vector3::y(), 1e-12));
        assert!(close(&(fwd * Vector3::y()), &Vector3::z(), 1e-12));
    }

    #[test]
    fn foe_of_straight_forward_flight_is_the_principal_point() {
        let cam = Intrinsics::from_hfov(640, 480, 62.0).unwrap();
        let m = ConstantRateMotion {
            start_position: Vector3::new(0.0, 0.0, -1.0),
            start_rotation: Matrix3::identity(),
            velocity_body: Vector3::new(1.0, 0.0, 0.0),
            rates_body: Vector3::zeros(),
        };
        let t = frame_truth(0, 0.0, &m.state_at(0.0), &CameraMount::Forward, &cam);
        let foe = t.foe_px.unwrap();
        assert!((foe[0] - cam.cx).abs() < 1e-9 && (foe[1] - cam.cy).abs() < 1e-9);
        let t = frame_truth(
            0,
            0.0,
            &m.state_at(0.0),
            &CameraMount::Downward { tilt_deg: 0.0 },
            &cam,
        );
        assert!(
            t.foe_px.is_none(),
            "translation parallel to the image plane has no FOE"
        );
        assert_eq!(t.altitude_m, 1.0);
    }

    #[test]
    fn euler_round_trip() {
        let r = rotation_body_to_world(0.3, -0.2, 1.1);
        let (a, b, c) = euler_from_rotation(&r);
        assert!((a - 0.3).abs() < 1e-12 && (b + 0.2).abs() < 1e-12 && (c - 1.1).abs() < 1e-12);
    }
}
