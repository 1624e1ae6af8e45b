//! Per-obstacle truth of one frame ([`ObstacleTruth`]).
//!
//! # Definitions
//! Let o be the camera position and m the unit horizontal direction of motion (of the body's
//! forward axis when hovering).
//! - `distance_m`: how far the vehicle travels along m before its path line touches the
//!   obstacle's surface (for a cylinder whose axis is e from the line, e < r: s - sqrt(r^2 - e^2)
//!   with s the along-track distance of the axis; for a box, the line's entry into the
//!   footprint). An obstacle the line misses gets the along-track distance of its closest
//!   approach (the axis for a cylinder, the nearest corner along the track for a box).
//! - `bearing_deg`: atan2(X, Z) of the obstacle's centre at camera height in camera axes,
//!   positive to the right.
//! - `angular_width_deg`: the angle between the silhouette's extreme horizontal rays (the two
//!   tangents of a cylinder, the outermost edges of a box).
//! - `expansion_ratio`: the ratio of the silhouette's image width, f (X/Z)_right -
//!   f (X/Z)_left, at t+1 over that at t: what a scale-expansion detector measures. For a
//!   cylinder straight ahead it is sqrt(D_t^2 - r^2) / sqrt(D_t+1^2 - r^2) with D the distance to
//!   the axis, the ratio of the tangent distances (Mori and Scherer's Fig. 2 relation).
//! - `ttc_s`: `distance_m` / horizontal speed, when approaching.
//! - `in_gate`: ahead (`distance_m` > 0) and the surface within
//!   [`FRONTAL_GATE_HALF_WIDTH_M`] of the path line: the obstacles a vehicle flying straight on
//!   would hit or graze. The detector's own image gate is a parameter of the pipelines; this is
//!   the truth it is scored against.
//!
//! Obstacles whose centre is behind the camera or more than [`MAX_LISTED_DISTANCE_M`] away are
//! not listed.

use nalgebra::Vector3;

use datasets::ObstacleTruth;

use super::geometry::{Shape, World};
use crate::pose::{BodyState, CameraPose};

/// Half-width of the truth's frontal gate, metres: the AR.Drone's half-span with its indoor
/// hull (about 0.26 m; Mori and Scherer fly an AR.Drone) plus a 0.24 m margin.
pub const FRONTAL_GATE_HALF_WIDTH_M: f64 = 0.5;
/// Obstacles farther than this (horizontal distance of the centre) are not listed, metres.
pub const MAX_LISTED_DISTANCE_M: f64 = 60.0;

/// Horizontal silhouette points (north, east) of a shape seen from (n, e); `None` from inside.
fn silhouette(shape: &Shape, n: f64, e: f64) -> Option<Vec<[f64; 2]>> {
    match shape {
        Shape::Cylinder(c) => {
            let (rn, re) = (c.north_m - n, c.east_m - e);
            let dist = rn.hypot(re);
            if dist <= c.radius_m {
                return None;
            }
            let half = (c.radius_m / dist).asin();
            let phi = re.atan2(rn);
            let tangent = (dist * dist - c.radius_m * c.radius_m).sqrt();
            Some(
                [phi - half, phi + half]
                    .iter()
                    .map(|a| [n + tangent * a.cos(), e + tangent * a.sin()])
                    .collect(),
            )
        }
        Shape::Box(b) => {
            if shape.horizontal_distance(n, e) <= 0.0 {
                return None;
            }
            Some(b.footprint_corners().to_vec())
        }
    }
}

/// Image-plane width (in units of f) of the silhouette, `None` when part is behind the camera.
fn image_width(shape: &Shape, pose: &CameraPose) -> Option<f64> {
    let o = pose.position;
    let points = silhouette(shape, o.x, o.y)?;
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for [n, e] in points {
        let q = pose.world_to_camera(&Vector3::new(n, e, o.z));
        if q.z <= 0.0 {
            return None;
        }
        lo = lo.min(q.x / q.z);
        hi = hi.max(q.x / q.z);
    }
    Some(hi - lo)
}

/// Distance along the path line to the surface and the clearance of the surface from the
/// line (negative or zero when the line meets the obstacle).
fn along_track(shape: &Shape, o: &Vector3<f64>, m: [f64; 2]) -> (f64, f64) {
    let along = |n: f64, e: f64| (n - o.x) * m[0] + (e - o.y) * m[1];
    let across = |n: f64, e: f64| -(n - o.x) * m[1] + (e - o.y) * m[0];
    match shape {
        Shape::Cylinder(c) => {
            let s = along(c.north_m, c.east_m);
            let offset = across(c.north_m, c.east_m).abs();
            if offset < c.radius_m {
                (
                    s - (c.radius_m * c.radius_m - offset * offset).sqrt(),
                    offset - c.radius_m,
                )
            } else {
                (s, offset - c.radius_m)
            }
        }
        Shape::Box(b) => {
            let corners = b.footprint_corners();
            let sides: Vec<f64> = corners.iter().map(|&[n, e]| across(n, e)).collect();
            let crosses = sides.iter().any(|&p| p <= 0.0) && sides.iter().any(|&p| p >= 0.0);
            if crosses {
                // Entry of the 2-D line into the footprint by the slab method.
                let mut enter = f64::NEG_INFINITY;
                for (lo, hi, oo, dd) in [(b.min.x, b.max.x, o.x, m[0]), (b.min.y, b.max.y, o.y, m[1])] {
                    if dd != 0.0 {
                        let (t0, t1) = ((lo - oo) / dd, (hi - oo) / dd);
                        enter = enter.max(t0.min(t1));
                    }
                }
                (enter, 0.0)
            } else {
                let front = corners
                    .iter()
                    .map(|&[n, e]| along(n, e))
                    .fold(f64::INFINITY, f64::min);
                let clearance = sides.iter().map(|p| p.abs()).fold(f64::INFINITY, f64::min);
                (front, clearance)
            }
        }
    }
}

/// The truth of every listed obstacle (`ids[i] > 0`) seen from `pose`.
#[must_use]
pub fn obstacle_truths(
    world: &World,
    ids: &[u16],
    pose: &CameraPose,
    next: Option<&CameraPose>,
    state: &BodyState,
) -> Vec<ObstacleTruth> {
    let o = pose.position;
    let v = state.velocity_world();
    let speed = v.x.hypot(v.y);
    let m = if speed > 1e-9 {
        [v.x / speed, v.y / speed]
    } else {
        let fwd = state.rotation.column(0);
        let n = fwd.x.hypot(fwd.y).max(1e-12);
        [fwd.x / n, fwd.y / n]
    };
    let mut out = Vec::new();
    for (shape, &id) in world.solids.iter().zip(ids) {
        if id == 0 {
            continue;
        }
        let [cn, ce] = shape.centre();
        if (cn - o.x).hypot(ce - o.y) > MAX_LISTED_DISTANCE_M {
            continue;
        }
        let centre = pose.world_to_camera(&Vector3::new(cn, ce, o.z));
        if centre.z <= 0.0 {
            continue;
        }
        let Some(points) = silhouette(shape, o.x, o.y) else {
            continue;
        };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for [n, e] in points {
            let q = pose.world_to_camera(&Vector3::new(n, e, o.z));
            let b = q.x.atan2(q.z);
            lo = lo.min(b);
            hi = hi.max(b);
        }
        let (distance, clearance) = along_track(shape, &o, m);
        let expansion_ratio = next.and_then(|nx| {
            let now = image_width(shape, pose)?;
            let then = image_width(shape, nx)?;
            (now > 0.0).then(|| then / now)
        });
        out.push(ObstacleTruth {
            id: u32::from(id),
            distance_m: distance,
            bearing_deg: centre.x.atan2(centre.z).to_degrees(),
            angular_width_deg: (hi - lo).to_degrees(),
            expansion_ratio,
            ttc_s: (distance > 0.0 && speed > 1e-9).then(|| distance / speed),
            in_gate: distance > 0.0 && clearance <= FRONTAL_GATE_HALF_WIDTH_M,
        });
    }
    out
}
