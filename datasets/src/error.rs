//! The one error type of the data-model crate. Every variant that concerns a file carries its
//! path, so a user is told which file is at fault.

use std::path::PathBuf;

/// Errors from reading, writing or validating uavflow data.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// The operating system refused a read or write.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A `.flo` file does not start with the Middlebury tag 202021.25.
    #[error("{path}: not a Middlebury .flo file (tag {found:?}, expected 202021.25)")]
    BadFloTag { path: PathBuf, found: f32 },
    /// A header gives dimensions that are zero, negative or too large.
    #[error("{path}: impossible dimensions {width}x{height} (each side must be 1..={max})")]
    BadDimensions {
        path: PathBuf,
        width: i64,
        height: i64,
        max: usize,
    },
    /// The file is shorter or longer than its header says.
    #[error("{path}: file is {found} bytes but its header implies {expected}")]
    WrongLength {
        path: PathBuf,
        expected: u64,
        found: u64,
    },
    /// An image file could not be decoded or encoded.
    #[error("{path}: {message}")]
    Image { path: PathBuf, message: String },
    /// A JSON or TOML document is malformed or does not match the expected schema.
    #[error("{path}: {message}")]
    Parse { path: PathBuf, message: String },
    /// Two things that must agree (frame sizes, flow and image sizes) do not.
    #[error("{what}: size {found_width}x{found_height} does not match {expected_width}x{expected_height}")]
    SizeMismatch {
        what: String,
        expected_width: usize,
        expected_height: usize,
        found_width: usize,
        found_height: usize,
    },
    /// A parameter or scenario field has an impossible value.
    #[error("{field}: {reason}")]
    InvalidParameter { field: String, reason: String },
    /// A sequence directory is missing a file it needs or has a gap.
    #[error("{path}: {message}")]
    Sequence { path: PathBuf, message: String },
}

impl DatasetError {
    /// Shorthand for an I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            path: path.into(),
            source,
        }
    }

    /// Shorthand for an invalid parameter named `field`.
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidParameter {
            field: field.into(),
            reason: reason.into(),
        }
    }
}
