//! Feature detectors and descriptors: corners for the trackers, SURF-like keypoints for the
//! scale-expansion detector.

pub mod corners;
pub mod fast;
pub mod surf;
