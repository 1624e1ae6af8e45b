//! Tables, plots, the HTML index and the regression gate.
//!
//! - [`results_io`]: the runner's rows ([`harness::results`]) to polars DataFrames to
//!   CSV/Parquet and back ([`write_results`], [`read_results`]).
//! - [`published`]: the papers' published numbers, citing table and paper.
//! - [`lookup`]: indexed results and the metric names and method-label rules the tables use.
//! - [`table`]: a table (DataFrame + display) rendered to Markdown and LaTeX.
//! - [`paper_tables`]: the paper tables beside the published values.

pub mod error;
pub mod gate;
pub mod lookup;
pub mod paper_tables;
pub mod plots;
pub mod published;
pub mod results_io;
pub mod table;

pub use error::ReportError;
pub use polars;
pub use results_io::{read_results, write_results};
