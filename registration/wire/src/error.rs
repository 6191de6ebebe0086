//! The crate's error for set-up and files (not the control path: a received message's defects
//! are [`crate::WireError`], `Copy` and string-free).

use std::path::PathBuf;

/// What can go wrong opening iceoryx2 ports, reading a model's bytes or using a port wrongly.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A file could not be read or a folder not created.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// What the operating system said.
        source: std::io::Error,
    },
    /// A port was used against its contract (e.g. a result for another bone than the
    /// publisher's, a heartbeat rate that is not positive).
    #[error("{0}")]
    Usage(String),
    /// iceoryx2 set-up or transport failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

impl Error {
    /// Shorthand for an [`Error::Io`].
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}
