//! Tables, plots, the HTML index and the regression gate.
//!
//! - [`results_io`]: the runner's rows ([`harness::results`]) to polars DataFrames to
//!   CSV/Parquet and back ([`write_results`], [`read_results`]).

pub mod error;
pub mod results_io;

pub use error::ReportError;
pub use polars;
pub use results_io::{read_results, write_results};
