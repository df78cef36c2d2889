//! Errors of the verify crate. Solver and prover outcomes are data
//! ([`crate::prover::Verdict`]), not errors; these are for bad inputs and I/O.

use std::path::PathBuf;

/// Everything that can go wrong reading models and certificates.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// A JSON file did not parse (serde's message names the field).
    #[error("{path}:{line}:{column}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// Line (1-based).
        line: usize,
        /// Column (1-based).
        column: usize,
        /// serde's message.
        message: String,
    },
    /// A model's shapes are inconsistent.
    #[error("{path}: {source}")]
    Shape {
        /// The file (or `<memory>`).
        path: PathBuf,
        /// The cause.
        source: symbolic::nn::ShapeError,
    },
    /// Reading or writing a file, or loading a model file, failed (the
    /// error names the file, and the line or field).
    #[error(transparent)]
    File(#[from] koopcert_io::IoError),
    /// A certificate or model field holds an invalid value.
    #[error("{path}: field `{field}`: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// The field.
        field: String,
        /// What is wrong.
        message: String,
    },
}

impl VerifyError {
    /// Wrap a serde_json error with its path.
    pub fn json(path: impl Into<PathBuf>, e: &serde_json::Error) -> Self {
        VerifyError::Json {
            path: path.into(),
            line: e.line(),
            column: e.column(),
            message: e.to_string(),
        }
    }

    /// A bad field value.
    pub fn field(path: impl Into<PathBuf>, field: &str, message: impl Into<String>) -> Self {
        VerifyError::Field {
            path: path.into(),
            field: field.to_string(),
            message: message.into(),
        }
    }
}
