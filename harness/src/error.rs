//! The harness's error type for methods, pipelines and parameters.

/// Errors from building or running a method or pipeline.
#[derive(Debug, thiserror::Error)]
pub enum MethodError {
    /// No method or pipeline has this name.
    #[error("unknown {kind} `{name}`{}", suggestion_text(.suggestion))]
    UnknownMethod {
        kind: &'static str,
        name: String,
        suggestion: Option<String>,
    },
    /// The method has no parameter of this name.
    #[error("{method}: unknown parameter `{name}`{}", suggestion_text(.suggestion))]
    UnknownParameter {
        method: String,
        name: String,
        suggestion: Option<String>,
    },
    /// A parameter has the wrong type or is out of range.
    #[error("{method}{}parameter `{name}`: {reason}", if .method.is_empty() { "" } else { ": " })]
    BadParameter {
        method: String,
        name: String,
        reason: String,
    },
    /// The two frames differ in size.
    #[error("{method}: frames differ in size ({prev_width}x{prev_height} and {next_width}x{next_height})")]
    SizeMismatch {
        method: String,
        prev_width: usize,
        prev_height: usize,
        next_width: usize,
        next_height: usize,
    },
    /// The image is too small for the window or pyramid the parameters ask for.
    #[error("{method}: a {width}x{height} image is too small: {reason}")]
    ImageTooSmall {
        method: String,
        width: usize,
        height: usize,
        reason: String,
    },
    /// The input sequence cannot be used (too short, missing truth the pipeline needs).
    #[error("{method}: {reason}")]
    BadInput { method: String, reason: String },
    /// The method ran and failed.
    #[error("{method}: {message}")]
    Failed { method: String, message: String },
    /// A data-model error (reading frames or files).
    #[error(transparent)]
    Dataset(#[from] datasets::DatasetError),
}

fn suggestion_text(s: &Option<String>) -> String {
    s.as_ref()
        .map(|s| format!(" (did you mean `{s}`?)"))
        .unwrap_or_default()
}

impl MethodError {
    /// Checks that two frames have the same size.
    pub fn check_same_size(
        method: &str,
        prev: &datasets::GrayImage,
        next: &datasets::GrayImage,
    ) -> Result<(), Self> {
        if prev.dimensions() == next.dimensions() {
            Ok(())
        } else {
            Err(Self::SizeMismatch {
                method: method.to_string(),
                prev_width: prev.width(),
                prev_height: prev.height(),
                next_width: next.width(),
                next_height: next.height(),
            })
        }
    }
}
