//! The methods under test, their metrics, and the runner.
//!
//! - [`flow`]: optical-flow methods (dense and sparse) behind the [`flow::DenseFlow`] and
//!   [`flow::SparseFlow`] traits, built by name through the registry.
//! - [`features`]: corner and keypoint detectors and descriptors.
//! - [`imgproc`]: shared image kernels (filters, pyramids, gradients, resampling).
//! - [`pipelines`]: the seed papers' pipelines over sequences.
//! - [`metrics`]: flow, speed, TTC, detection and runtime metrics.
//! - [`runner`]: suites, sweeps and reproducible parallel runs.
//! - [`results`]: the rows the runner writes and the reports read.
//! - [`params`]: parameter maps and their typed reader.
//! - [`parallel`]: running a method's call with the pool's workers kept awake.

pub mod error;
pub mod features;
pub mod flow;
pub mod imgproc;
pub mod metrics;
pub mod parallel;
pub mod params;
pub mod pipelines;
pub mod results;
pub mod runner;

pub use error::MethodError;
pub use params::{ParamMap, ParamReader, ParamValue};
