//! Tables, plots, the HTML index and the regression gate.
//!
//! - [`results_io`]: the runner's rows ([`harness::results`]) to polars DataFrames to
//!   CSV/Parquet and back ([`write_results`], [`read_results`]).
//! - [`published`]: the papers' published numbers, citing table and paper.
//! - [`lookup`]: indexed results and the metric names and method-label rules the tables use.
//! - [`table`]: a table (DataFrame + display) rendered to Markdown and LaTeX.
//! - [`paper_tables`]: the paper tables beside the published values.
//! - [`plots`], [`figures`]: plotters figures (PNG + SVG, embedded font) and their data.
//! - [`report`]: `uavflow report DIR` ([`build_report`]): tables, plots, `index.html`.
//! - [`gate`]: `uavflow regress`, the summary against a committed baseline.

pub mod error;
pub mod figures;
pub mod gate;
pub mod lookup;
pub mod paper_tables;
pub mod plots;
pub mod published;
pub mod report;
pub mod results_io;
pub mod samples;
pub mod table;

pub use error::ReportError;
pub use polars;
pub use report::{ReportSummary, SuiteReport, build_report};
pub use results_io::{read_results, write_results};
