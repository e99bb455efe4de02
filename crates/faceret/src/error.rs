//! One error type for the whole library: every variant names the file (when there is one)
//! and the problem, so a CLI can show it to a user as it is.

use std::path::{Path, PathBuf};

/// Everything that can go wrong in faceret. Never a panic on bad input: an `Error`.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be read or written at all.
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A problem in a text file at a known line (OBJ, CSV).
    #[error("{path}:{line}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A problem in a file that is not tied to one line (glTF, JSON, a folder of frames).
    #[error("{path}: {message}")]
    Format { path: PathBuf, message: String },
    /// A mesh, animation or landmark set that is well formed as a file but unusable.
    #[error("{context}: {message}")]
    Invalid { context: String, message: String },
}

pub type Result<T> = std::result::Result<T, Error>;

impl Error {
    pub fn io(path: &Path, source: std::io::Error) -> Self {
        Error::Io {
            path: path.to_path_buf(),
            source,
        }
    }

    pub fn parse(path: &Path, line: usize, message: impl Into<String>) -> Self {
        Error::Parse {
            path: path.to_path_buf(),
            line,
            message: message.into(),
        }
    }

    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        Error::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }

    pub fn invalid(context: impl Into<String>, message: impl Into<String>) -> Self {
        Error::Invalid {
            context: context.into(),
            message: message.into(),
        }
    }
}
