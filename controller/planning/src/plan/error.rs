//! Errors of plan loading and validation. These happen before any motion, off the real-time
//! path, so they carry text: the file, the line and the field.

use std::path::PathBuf;

/// Why a plan (or a registration file) was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlanError {
    /// The file could not be read.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's message.
        message: String,
    },
    /// The file is not valid TOML or JSON, or a field has the wrong type.
    #[error("{path}:{line}: {message}")]
    Syntax {
        /// The file.
        path: PathBuf,
        /// 1-based line (0 when unknown).
        line: usize,
        /// The parser's message.
        message: String,
    },
    /// A field has a value the plan cannot accept.
    #[error("{path}:{line}: {field}: {message}")]
    Field {
        /// The file.
        path: PathBuf,
        /// 1-based line of the field (0 when unknown).
        line: usize,
        /// The field, as a path: `planes[2].normal`, `cutting.layer_thickness_mm`.
        field: String,
        /// What is wrong and what is expected.
        message: String,
    },
}

impl PlanError {
    /// The offending field's path, for `Field` errors.
    pub fn field(&self) -> Option<&str> {
        match self {
            PlanError::Field { field, .. } => Some(field),
            PlanError::Io { .. } | PlanError::Syntax { .. } => None,
        }
    }
}
