//! Typed errors of the library. Each variant names the offending option, file
//! or line so the command line can print it as one line and exit 2.

use std::path::PathBuf;

/// Everything that can go wrong before or around a solve. Non-convergence of a
/// solver is *not* an error: it is a [`crate::equilibrium::Status`].
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Error {
    /// A setting is out of its valid range.
    #[error("invalid {name}: {reason}")]
    InvalidSetting {
        /// Option or field name, as the user spells it (e.g. `--rmin`).
        name: String,
        /// What is wrong with it.
        reason: String,
    },
    /// A file could not be read or written.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A file was read but its content is malformed.
    #[error("{}{}: {reason}", path.display(), line.map(|l| format!(" line {l}")).unwrap_or_default())]
    Format {
        /// The file.
        path: PathBuf,
        /// One-based line number, when it is known.
        line: Option<usize>,
        /// What is wrong.
        reason: String,
    },
    /// Stage 1 could not place a disk.
    #[error("placement failed: {0}")]
    Placement(String),
}

impl Error {
    /// Shorthand for [`Error::InvalidSetting`].
    pub fn setting(name: impl Into<String>, reason: impl Into<String>) -> Self {
        Error::InvalidSetting {
            name: name.into(),
            reason: reason.into(),
        }
    }
}

/// Result alias of the library.
pub type Result<T, E = Error> = std::result::Result<T, E>;
