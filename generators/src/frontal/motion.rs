//! Trajectories of the frontal scenes, all in closed form so the truth is exact at every
//! frame time (and at the sub-frame times of motion blur).
//!
//! - [`ConstantRateMotion`] (in `pose`): forward, lateral and vertical body speed with
//!   constant roll, pitch and yaw rates.
//! - [`ProfileMotion`]: a velocity profile, piecewise constant body velocity with the same
//!   body rates; each piece is a `ConstantRateMotion` started from the exact end state of the
//!   one before.
//! - [`WaypointMotion`]: piecewise-linear positions between timed waypoints at a constant
//!   attitude (the sideways dodge of the frontal-obstacle paper keeps its heading).
//! - [`VibratingMotion`]: flapping vibration on top of any motion: pitch
//!   theta(t) = A sin(2 pi f t) about body y and heave h(t) = H sin(2 pi f t) along world down
//!   (the TTC paper's FWMAV flaps at 19 Hz). With R = R_base R_y(theta) the body rates are
//!   R_y(theta)^T w_base + theta' e_y (from R' = R \[w\]x), the velocity is the base velocity
//!   plus h' along down.

use nalgebra::{Matrix3, Rotation3, Vector3};

use datasets::Scenario;
use datasets::scenario::{VelocityStep, Waypoint};

use crate::error::GenError;
use crate::pose::{BodyState, ConstantRateMotion, Motion, rotation_body_to_world};

/// Piecewise constant body velocity with constant body rates.
#[derive(Clone, Debug, PartialEq)]
pub struct ProfileMotion {
    /// (start time, motion of that piece relative to its start time), in time order.
    pieces: Vec<(f64, ConstantRateMotion)>,
}

impl ProfileMotion {
    /// `initial` holds until the first step; each step's velocity holds from its `t_s` on.
    pub fn new(initial: ConstantRateMotion, steps: &[VelocityStep]) -> Result<Self, GenError> {
        let mut pieces = vec![(f64::NEG_INFINITY, initial)];
        let mut last_t = 0.0f64;
        for (i, step) in steps.iter().enumerate() {
            if !(step.t_s.is_finite() && step.t_s >= 0.0 && (i == 0 || step.t_s > last_t)) {
                return Err(GenError::invalid(
                    format!("velocity_profile[{i}].t_s"),
                    format!("{}: times must be finite, >= 0 and increasing", step.t_s),
                ));
            }
            for (name, v) in [
                ("speed_mps", step.speed_mps),
                ("lateral_mps", step.lateral_mps),
                ("vertical_mps", step.vertical_mps),
            ] {
                if !v.is_finite() {
                    return Err(GenError::invalid(
                        format!("velocity_profile[{i}].{name}"),
                        format!("{v}: must be finite"),
                    ));
                }
            }
            last_t = step.t_s;
            let (start_t, previous) = pieces.last().expect("at least the initial piece");
            let local = if start_t.is_finite() {
                step.t_s - start_t
            } else {
                step.t_s
            };
            let s = previous.state_at(local);
            pieces.push((
                step.t_s,
                ConstantRateMotion {
                    start_position: s.position,
                    start_rotation: s.rotation,
                    velocity_body: Vector3::new(step.speed_mps, step.lateral_mps, step.vertical_mps),
                    rates_body: initial.rates_body,
                },
            ));
        }
        Ok(Self { pieces })
    }
}

impl Motion for ProfileMotion {
    fn state_at(&self, t_s: f64) -> BodyState {
        let k = self.pieces.partition_point(|(start, _)| *start <= t_s).max(1) - 1;
        let (start, m) = &self.pieces[k];
        let local = if start.is_finite() { t_s - start } else { t_s };
        m.state_at(local)
    }
}

/// Piecewise-linear flight through timed waypoints at a constant attitude; at rest before
/// the first and after the last.
#[derive(Clone, Debug, PartialEq)]
pub struct WaypointMotion {
    waypoints: Vec<Waypoint>,
    rotation: Matrix3<f64>,
}

impl WaypointMotion {
    /// Checks that the times increase and the positions are finite.
    pub fn new(waypoints: &[Waypoint], rotation: Matrix3<f64>) -> Result<Self, GenError> {
        for (i, w) in waypoints.iter().enumerate() {
            if !(w.t_s.is_finite() && (i == 0 || w.t_s > waypoints[i - 1].t_s)) {
                return Err(GenError::invalid(
                    format!("waypoints[{i}].t_s"),
                    format!("{}: times must be finite and increasing", w.t_s),
                ));
            }
            if !(w.north_m.is_finite() && w.east_m.is_finite() && w.down_m.is_finite()) {
                return Err(GenError::invalid(
                    format!("waypoints[{i}]"),
                    "positions must be finite",
                ));
            }
            if w.down_m >= 0.0 {
                return Err(GenError::invalid(
                    format!("waypoints[{i}].down_m"),
                    format!("{}: must be < 0 (above the ground)", w.down_m),
                ));
            }
        }
        if waypoints.is_empty() {
            return Err(GenError::invalid("waypoints", "at least one waypoint is needed"));
        }
        Ok(Self {
            waypoints: waypoints.to_vec(),
            rotation,
        })
    }
}

fn waypoint_position(w: &Waypoint) -> Vector3<f64> {
    Vector3::new(w.north_m, w.east_m, w.down_m)
}

impl Motion for WaypointMotion {
    fn state_at(&self, t_s: f64) -> BodyState {
        let w = &self.waypoints;
        let k = w.partition_point(|p| p.t_s <= t_s);
        let (position, velocity_world) = if k == 0 {
            (waypoint_position(&w[0]), Vector3::zeros())
        } else if k == w.len() {
            (waypoint_position(&w[k - 1]), Vector3::zeros())
        } else {
            let (a, b) = (&w[k - 1], &w[k]);
            let v = (waypoint_position(b) - waypoint_position(a)) / (b.t_s - a.t_s);
            (waypoint_position(a) + v * (t_s - a.t_s), v)
        };
        BodyState {
            position,
            rotation: self.rotation,
            velocity_body: self.rotation.transpose() * velocity_world,
            rates_body: Vector3::zeros(),
        }
    }
}

/// Flapping vibration (pitch and heave) on top of a base motion.
pub struct VibratingMotion {
    pub base: Box<dyn Motion>,
    pub frequency_hz: f64,
    pub pitch_amplitude_rad: f64,
    pub heave_amplitude_m: f64,
}

impl Motion for VibratingMotion {
    fn state_at(&self, t_s: f64) -> BodyState {
        let b = self.base.state_at(t_s);
        let omega = std::f64::consts::TAU * self.frequency_hz;
        let (s, c) = (omega * t_s).sin_cos();
        let theta = self.pitch_amplitude_rad * s;
        let theta_dot = self.pitch_amplitude_rad * omega * c;
        let heave = self.heave_amplitude_m * s;
        let heave_dot = self.heave_amplitude_m * omega * c;
        let ry = *Rotation3::from_axis_angle(&Vector3::y_axis(), theta).matrix();
        let rotation = b.rotation * ry;
        let velocity_world = b.velocity_world() + Vector3::new(0.0, 0.0, heave_dot);
        BodyState {
            position: b.position + Vector3::new(0.0, 0.0, heave),
            rotation,
            velocity_body: rotation.transpose() * velocity_world,
            rates_body: ry.transpose() * b.rates_body + Vector3::new(0.0, theta_dot, 0.0),
        }
    }
}

/// The motion a frontal scenario describes: the start at north 0, east `lateral_offset_m`,
/// `camera_height_m` above the ground, with the scenario's attitude, body velocity and rates;
/// a waypoint list or a velocity profile replaces the constant velocity; vibration on top.
pub fn motion_from_scenario(s: &Scenario) -> Result<Box<dyn Motion>, GenError> {
    let rotation = rotation_body_to_world(
        s.roll_deg.to_radians(),
        s.pitch_deg.to_radians(),
        s.yaw_deg.to_radians(),
    );
    let constant = ConstantRateMotion {
        start_position: Vector3::new(0.0, s.lateral_offset_m, -s.camera_height_m),
        start_rotation: rotation,
        velocity_body: Vector3::new(s.speed_mps, s.lateral_mps, s.vertical_mps),
        rates_body: Vector3::new(
            s.roll_rate_dps.to_radians(),
            s.pitch_rate_dps.to_radians(),
            s.yaw_rate_dps.to_radians(),
        ),
    };
    let base: Box<dyn Motion> = if !s.waypoints.is_empty() {
        Box::new(WaypointMotion::new(&s.waypoints, rotation)?)
    } else if !s.velocity_profile.is_empty() {
        Box::new(ProfileMotion::new(constant, &s.velocity_profile)?)
    } else {
        Box::new(constant)
    };
    let v = &s.vibration;
    if v.pitch_amplitude_deg > 0.0 || v.heave_amplitude_m > 0.0 {
        Ok(Box::new(VibratingMotion {
            base,
            frequency_hz: v.frequency_hz,
            pitch_amplitude_rad: v.pitch_amplitude_deg.to_radians(),
            heave_amplitude_m: v.heave_amplitude_m,
        }))
    } else {
        Ok(base)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central difference of a motion's position and rotation, to check the closed forms.
    fn numeric_rates(m: &dyn Motion, t: f64) -> (Vector3<f64>, Vector3<f64>) {
        let h = 1e-6;
        let (a, b) = (m.state_at(t - h), m.state_at(t + h));
        let v = (b.position - a.position) / (2.0 * h);
        let s = m.state_at(t);
        let rdot = (b.rotation - a.rotation) / (2.0 * h);
        let k = s.rotation.transpose() * rdot;
        (v, Vector3::new(k[(2, 1)], k[(0, 2)], k[(1, 0)]))
    }

    #[test]
    fn vibration_velocity_and_rates_match_derivatives() {
        let m = VibratingMotion {
            base: Box::new(ConstantRateMotion {
                start_position: Vector3::new(0.0, 0.0, -1.0),
                start_rotation: Matrix3::identity(),
                velocity_body: Vector3::new(0.5, 0.1, 0.0),
                rates_body: Vector3::new(0.1, 0.0, 0.2),
            }),
            frequency_hz: 19.0,
            pitch_amplitude_rad: 0.05,
            heave_amplitude_m: 0.01,
        };
        for t in [0.0, 0.013, 0.2] {
            let s = m.state_at(t);
            let (v, w) = numeric_rates(&m, t);
            assert!(
                (s.velocity_world() - v).norm() < 1e-5,
                "{t}: {} vs {v}",
                s.velocity_world()
            );
            assert!((s.rates_body - w).norm() < 1e-5, "{t}: {} vs {w}", s.rates_body);
        }
    }

    #[test]
    fn profile_is_continuous_and_changes_speed() {
        let initial = ConstantRateMotion {
            start_position: Vector3::new(0.0, 0.0, -1.0),
            start_rotation: Matrix3::identity(),
            velocity_body: Vector3::new(1.0, 0.0, 0.0),
            rates_body: Vector3::zeros(),
        };
        let steps = [VelocityStep {
            t_s: 1.0,
            speed_mps: 2.0,
            lateral_mps: 0.5,
            vertical_mps: 0.0,
        }];
        let m = ProfileMotion::new(initial, &steps).unwrap();
        assert!((m.state_at(1.0).position - Vector3::new(1.0, 0.0, -1.0)).norm() < 1e-12);
        assert!((m.state_at(2.0).position - Vector3::new(3.0, 0.5, -1.0)).norm() < 1e-12);
        assert!((m.state_at(0.5).position.x - 0.5).abs() < 1e-12);
        let bad = [steps[0], steps[0]];
        assert!(ProfileMotion::new(initial, &bad).is_err());
    }

    #[test]
    fn waypoints_interpolate_linearly() {
        let w = [
            Waypoint {
                t_s: 0.0,
                north_m: 0.0,
                east_m: 0.0,
                down_m: -1.0,
            },
            Waypoint {
                t_s: 2.0,
                north_m: 2.0,
                east_m: 1.0,
                down_m: -1.0,
            },
        ];
        let m = WaypointMotion::new(&w, Matrix3::identity()).unwrap();
        let s = m.state_at(1.0);
        assert!((s.position - Vector3::new(1.0, 0.5, -1.0)).norm() < 1e-12);
        assert!((s.velocity_body - Vector3::new(1.0, 0.5, 0.0)).norm() < 1e-12);
        assert_eq!(m.state_at(5.0).velocity_body, Vector3::zeros());
    }
}
