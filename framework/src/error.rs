//! The framework's error type.

use std::path::PathBuf;

/// Errors of the framework: scene loading and the I/O of agents.
#[derive(Debug, thiserror::Error)]
pub enum FrameworkError {
    /// A scene, or an override of it, is not valid.
    #[error("{0}")]
    Scene(#[from] crate::scene::SceneError),
    /// Reading or writing a file failed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        source: std::io::Error,
    },
    /// Anything an agent reports on save or load.
    #[error("{0}")]
    Agent(String),
}
