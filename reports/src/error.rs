//! The one error type of the reports crate. Every variant names the file (or field) at fault.

use std::path::PathBuf;

/// What can go wrong while writing or reading results, building a report or gating.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A results or baseline file exists but does not parse.
    #[error("{path}: corrupt or unreadable: {message}")]
    Corrupt { path: PathBuf, message: String },
    /// A column or field holds a value outside its domain.
    #[error("{path}: field `{field}`: {message}")]
    BadField {
        path: PathBuf,
        field: String,
        message: String,
    },
    /// A directory holds no results the command could use.
    #[error("{path}: {message}")]
    NoResults { path: PathBuf, message: String },
    /// A polars operation failed while building a table in memory.
    #[error("table `{table}`: {message}")]
    Table { table: String, message: String },
    /// Drawing a plot failed.
    #[error("plot {path}: {message}")]
    Plot { path: PathBuf, message: String },
}

impl ReportError {
    /// An IO error on `path`.
    pub(crate) fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// A corrupt file.
    pub(crate) fn corrupt(path: impl Into<PathBuf>, message: impl std::fmt::Display) -> Self {
        Self::Corrupt {
            path: path.into(),
            message: message.to_string(),
        }
    }

    /// A polars error while building a table.
    pub(crate) fn table(table: &str, message: impl std::fmt::Display) -> Self {
        Self::Table {
            table: table.to_string(),
            message: message.to_string(),
        }
    }
}
