//! Ground truth records: per frame ([`FrameTruth`], serialised into `truth.json`) and per
//! frame pair ([`PairTruth`], dense maps kept as images and `.flo` files).
//!
//! Truth is computed by the generators from the scene geometry, never from the images.

use serde::{Deserialize, Serialize};

use crate::flow::FlowField;
use crate::image::{DepthMap, ImageF32};

/// Truth for one frame: camera pose and motion, and what the frontal scenes add.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FrameTruth {
    /// Frame index k.
    pub index: usize,
    /// Time of the frame, k / fps, in seconds.
    pub t_s: f64,
    /// Body (and camera) position in world NED, metres.
    pub position_ned_m: [f64; 3],
    /// Velocity in world NED, m/s.
    pub velocity_ned_mps: [f64; 3],
    /// Velocity in body FRD axes (u, v, w), m/s.
    pub velocity_body_mps: [f64; 3],
    /// Body attitude (roll, pitch, yaw) in degrees, ZYX Euler angles NED -> body.
    pub attitude_deg: [f64; 3],
    /// Body rates (p, q, r) in degrees per second.
    pub body_rates_dps: [f64; 3],
    /// Height of the camera above the ground plane z = 0, metres.
    pub altitude_m: f64,
    /// Camera tilt about body y in degrees (positive turns the optical axis forward).
    pub tilt_deg: f64,
    /// Rotation from camera axes to world NED, row-major (columns are the camera axes).
    pub camera_to_world: [[f64; 3]; 3],
    /// The focus of expansion in pixels, absent when the translation is parallel to the image plane
    /// or points away from the scene.
    pub foe_px: Option<[f64; 2]>,
    /// Time to contact at the principal point (depth / closing speed along the optical axis), s.
    pub ttc_s: Option<f64>,
    /// The obstacles of a frontal scene.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub obstacles: Vec<ObstacleTruth>,
    /// Degradation events applied to this frame's image (e.g. "dropped", "frozen", "tear@123").
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<String>,
}

/// Truth for one obstacle in one frame.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleTruth {
    /// Obstacle id as used in the id mask (1-based; 0 means no obstacle).
    pub id: u32,
    /// Distance along the motion direction to the obstacle's surface, metres.
    pub distance_m: f64,
    /// Signed bearing of the obstacle centre, degrees, positive to the right.
    pub bearing_deg: f64,
    /// Angular width, degrees.
    pub angular_width_deg: f64,
    /// Apparent expansion ratio between this frame and the next (None for the last frame).
    pub expansion_ratio: Option<f64>,
    /// Time to contact at the current velocity, s (None when not approaching).
    pub ttc_s: Option<f64>,
    /// Whether the obstacle lies inside the frontal gate.
    pub in_gate: bool,
}

/// Dense truth from frame t to frame t+1 (absent for the last frame of a sequence).
#[derive(Clone, Debug, PartialEq)]
pub struct PairTruth {
    /// Forward flow at pixel centres, with invalid pixels where the point leaves the view or
    /// is occluded at t+1.
    pub flow: FlowField,
    /// Depth along the optical axis at frame t, metres (infinite for sky); absent for
    /// sequences read from disk, whose directory format stores flow only.
    pub depth: Option<DepthMap>,
    /// Per-pixel time to contact at frame t, s (infinite where not approaching), when the scene
    /// defines it.
    pub ttc: Option<ImageF32>,
    /// Obstacle id per pixel at frame t (0 = background), when the scene has obstacles.
    pub obstacle_ids: Option<Vec<u16>>,
}
