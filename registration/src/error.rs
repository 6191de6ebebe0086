//! The crate's error type for everything outside the control loop: files, landmarks, the
//! registration pipeline, the command line and iceoryx2 set-up.
//!
//! Errors about files name the file, the line (when the format has lines) and the field.
//! The loop-side errors of the wire message are [`wire::WireError`] (`Copy`, no strings).

use std::path::PathBuf;

/// Everything that can go wrong in `registration` outside the control path.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// The file could not be opened or read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// A value in a file could not be used. `line` is 1-based when the format has lines;
    /// `field` names the column or property (e.g. `y`, `vertex 17 x`, `facet 3`).
    #[error("{}{}: {field}: {reason}", path.display(), line.map(|l| format!(":{l}")).unwrap_or_default())]
    Parse {
        /// The file.
        path: PathBuf,
        /// 1-based line number, when the format has lines.
        line: Option<usize>,
        /// The field, column or element.
        field: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The file as a whole is unusable (wrong format, truncated, empty, unknown extension).
    #[error("{}: {reason}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The coordinates span less than 1 unit: they look like metres, but files are millimetres.
    #[error(
        "{}: the points span only {extent:.4} units; files are in millimetres and this looks like metres (multiply by 1000)",
        path.display()
    )]
    LooksLikeMetres {
        /// The file.
        path: PathBuf,
        /// Largest side of the bounding box, in file units.
        extent: f64,
    },
    /// Fewer than three landmark pairs.
    #[error("preregistration needs at least 3 landmark pairs, got {count}")]
    TooFewLandmarks {
        /// Pairs given.
        count: usize,
    },
    /// Model and data landmark files hold different numbers of points.
    #[error("{model} model landmarks but {data} data landmarks: they must pair up one to one")]
    LandmarkCountMismatch {
        /// Model landmarks.
        model: usize,
        /// Data landmarks.
        data: usize,
    },
    /// The landmarks lie (nearly) on a line: the rotation about that line is undetermined.
    #[error(
        "the {which} landmarks are (nearly) collinear (second spread {second_mm:.2} mm vs first {first_mm:.2} mm): rotation about their line is undetermined; pick landmarks that span a triangle or better a tetrahedron"
    )]
    CollinearLandmarks {
        /// `model` or `data`.
        which: &'static str,
        /// RMS spread along the main axis, mm.
        first_mm: f64,
        /// RMS spread along the second axis, mm.
        second_mm: f64,
    },
    /// The model has fewer points than the data (the paper's restriction on ICP).
    #[error(
        "the model has {model} points but the data {data}: the model must have at least as many points as the data"
    )]
    ModelSmallerThanData {
        /// Model points.
        model: usize,
        /// Data points.
        data: usize,
    },
    /// Too few data points to register (after outlier removal, or as given).
    #[error("{count} data points are too few to register (need at least {min})")]
    TooFewDataPoints {
        /// Points available.
        count: usize,
        /// Points needed.
        min: usize,
    },
    /// A quick re-registration found the bone farther from the previous registration than it
    /// follows ([`crate::reregister`]).
    #[error(
        "the bone moved {moved_mm:.1} mm / {moved_deg:.1}° from the previous registration, more than a quick re-registration can follow ({max_mm:.1} mm / {max_deg:.1}°): register again from landmarks"
    )]
    MovedTooFar {
        /// The move at the new points' centroid, mm.
        moved_mm: f64,
        /// Its rotation, degrees.
        moved_deg: f64,
        /// The bound, mm.
        max_mm: f64,
        /// The bound, degrees.
        max_deg: f64,
    },
    /// A transform read from a file is not rigid.
    #[error("{}: {field}: not a rigid transform: {reason}", path.display())]
    NotRigid {
        /// The file.
        path: PathBuf,
        /// The field holding the matrix.
        field: String,
        /// Why.
        reason: String,
    },
    /// A JSON file could not be parsed.
    #[error("{}:{line}: {source}", path.display(), line = source.line())]
    Json {
        /// The file.
        path: PathBuf,
        /// What serde_json said (it carries line and column).
        source: serde_json::Error,
    },
    /// The computation met a degenerate configuration (e.g. all data points coincide).
    #[error("degenerate geometry: {0}")]
    Degenerate(&'static str),
    /// A command-line option or combination of options is wrong.
    #[error("{0}")]
    Usage(String),
    /// iceoryx2 set-up or transport failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
    /// The wire crate's set-up or file errors (a port, a model's bytes).
    #[error(transparent)]
    Wire(#[from] wire::Error),
}

impl Error {
    /// Shorthand for a [`Error::Parse`].
    pub(crate) fn parse(
        path: &std::path::Path,
        line: Option<usize>,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        Error::Parse {
            path: path.to_path_buf(),
            line,
            field: field.into(),
            reason: reason.into(),
        }
    }

    /// Shorthand for a [`Error::Format`].
    pub(crate) fn format(path: &std::path::Path, reason: impl Into<String>) -> Self {
        Error::Format {
            path: path.to_path_buf(),
            reason: reason.into(),
        }
    }

    /// Shorthand for a [`Error::Io`].
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn parse_error_names_file_line_and_field() {
        let e = Error::parse(Path::new("data.csv"), Some(12), "y", "not a number: 'abc'");
        assert_eq!(e.to_string(), "data.csv:12: y: not a number: 'abc'");
        let e = Error::parse(Path::new("m.ply"), None, "vertex 3 x", "NaN");
        assert_eq!(e.to_string(), "m.ply: vertex 3 x: NaN");
    }
}
