//! Procedural scenes rendered with exact ground truth.
//!
//! Scenes are defined in world metres and rendered anti-aliased; the truth (flow, depth,
//! poses, TTC, FOE, obstacles) comes from the geometry alone, never from the images.
//! Conventions are those of `datasets` (see its crate docs) and of [`pose`].

pub mod degrade;
pub mod error;
pub mod frontal;
pub mod ground;
pub mod noise;
pub mod pose;
pub mod raster;
pub mod scene;
pub mod texture;

pub use error::GenError;
pub use scene::{Scene, SceneSequence, build_sequence, describe_scene};
