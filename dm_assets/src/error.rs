//! Errors of this crate.

use std::path::PathBuf;

/// What can go wrong finding, fetching or transforming assets.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum AssetError {
    /// A file the layout promises is not there.
    #[error("{what} not found at {path}: {hint}")]
    Missing {
        /// What was looked for, in words.
        what: String,
        /// Where it was looked for.
        path: PathBuf,
        /// How to provide it.
        hint: String,
    },
    /// Reading or writing a file failed.
    #[error("{action} {path}: {source}")]
    Io {
        /// What we were doing ("reading", "writing", ...).
        action: &'static str,
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// An MJCF file is not the XML we expect.
    #[error("{file}: {message}")]
    Mjcf {
        /// The file (or model) name.
        file: String,
        /// What is wrong with it.
        message: String,
    },
    /// Fetching a wheel failed and no cached copy exists.
    #[error("{0}")]
    Fetch(String),
    /// A wheel is not a zip archive, or lacks a member we need.
    #[error("wheel {path}: {message}")]
    Wheel {
        /// The wheel file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// A swarm layout that cannot be built.
    #[error("invalid drone-swarm layout: {0}")]
    Layout(String),
}

impl AssetError {
    /// Wraps an I/O error with the action and the file.
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        Self::Io {
            action,
            path: path.into(),
            source,
        }
    }
}
