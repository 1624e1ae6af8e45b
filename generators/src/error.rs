//! The generators' error type.

/// Errors from building or rendering a scene.
#[derive(Debug, thiserror::Error)]
pub enum GenError {
    /// A scenario field has an impossible value; `field` names it as the CLI and files do.
    #[error("{field}: {reason}")]
    InvalidParameter { field: String, reason: String },
    /// An error from the data model (validation, files).
    #[error(transparent)]
    Dataset(#[from] datasets::DatasetError),
}

impl GenError {
    /// Shorthand for an invalid field.
    pub fn invalid(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self::InvalidParameter {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

impl From<GenError> for datasets::DatasetError {
    fn from(e: GenError) -> Self {
        match e {
            GenError::InvalidParameter { field, reason } => {
                datasets::DatasetError::InvalidParameter { field, reason }
            }
            GenError::Dataset(d) => d,
        }
    }
}
