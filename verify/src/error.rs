//! Errors of the verify crate. Solver and prover outcomes are data
//! ([`crate::prover::Verdict`]), not errors; these are for bad inputs and I/O.

use std::path::PathBuf;

/// Everything that can go wrong reading models and certificates.
#[derive(Debug, thiserror::Error)]
pub enum VerifyError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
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
    /// Wrap an I/O error with its path.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        VerifyError::Io {
            path: path.into(),
            source,
        }
    }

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
