//! The methods under test, their metrics, and the runner.
//!
//! - [`flow`]: optical-flow methods (dense and sparse) behind the [`flow::DenseFlow`] and
//!   [`flow::SparseFlow`] traits, built by name through the registry.
//! - [`params`]: parameter maps and their typed reader.

pub mod error;
pub mod flow;
pub mod params;

pub use error::MethodError;
pub use params::{ParamMap, ParamReader, ParamValue};
