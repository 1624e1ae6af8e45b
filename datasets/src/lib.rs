//! The uavflow data model and its file formats.
//!
//! Everything the rest of the harness exchanges lives here: gray frames ([`GrayImage`]),
//! float images ([`ImageF32`]), dense flow with validity ([`FlowField`]), depth maps
//! ([`DepthMap`]), pinhole intrinsics ([`Intrinsics`]), per-frame and per-pair truth
//! ([`FrameTruth`], [`PairTruth`]) and streamed sequences ([`Sequence`]), together with the
//! scenario description ([`Scenario`]) a generator turns into a sequence.
//!
//! # Conventions (shared by every crate)
//! - Image coordinates: x = column to the right, y = row downward, pixel centres at integers,
//!   the principal point at ((w-1)/2, (h-1)/2) unless the camera says otherwise; the focal
//!   length in pixels follows from the horizontal field of view, f = (w/2) / tan(hfov/2).
//! - Flow is forward flow from frame t to frame t+1 in pixels, (u, v) along (x, y).
//! - World frame NED (north, east, down) in metres; body frame FRD (x forward, y right, z down).
//! - Frame k is at t = k / fps. Time to contact tau = depth / closing speed, in seconds.
//! - Names carry units: `altitude_m`, `speed_mps`, `tilt_deg`, `ttc_s`, `fps`, `hfov_deg`.
//!
//! # Example
//! ```
//! use datasets::{FlowField, flo};
//! let mut flow = FlowField::new(4, 3);
//! flow.set(1, 2, 0.5, -0.25);
//! let dir = tempfile::tempdir().unwrap();
//! let path = dir.path().join("pair.flo");
//! flo::write_flo(&path, &flow).unwrap();
//! let back = flo::read_flo(&path).unwrap();
//! assert_eq!(back.get(1, 2), Some((0.5, -0.25)));
//! assert_eq!(back.get(0, 0), None); // unset vectors are invalid
//! ```

pub mod camera;
pub mod error;
pub mod flo;
pub mod flow;
pub mod image;
pub mod kitti;
pub mod names;
pub mod png_io;
pub mod scenario;
pub mod seqdir;
pub mod sequence;
pub mod suite;
pub mod truth;

pub use camera::Intrinsics;
pub use error::DatasetError;
pub use flow::FlowField;
pub use image::{DepthMap, GrayImage, ImageF32};
pub use scenario::{Degradation, Scenario, SceneKind};
pub use sequence::{Frame, Sequence, SequenceInfo, VecSequence};
pub use truth::{FrameTruth, ObstacleTruth, PairTruth};

/// Largest accepted image side in pixels, for files and for scenarios alike.
pub const MAX_IMAGE_SIDE: usize = 16384;
