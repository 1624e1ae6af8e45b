//! Tables, plots, the HTML index and the regression gate.
pub use polars;
