//! The framework's error type.

/// Errors of the framework as one type, for a program that uses several of its parts and
/// propagates with `?`: each part's own error converts into it.
#[derive(Debug, thiserror::Error)]
pub enum FrameworkError {
    /// A scene, or an override of it, is not valid.
    #[error("{0}")]
    Scene(#[from] crate::scene::SceneError),
    /// A part's configuration is not valid.
    #[error("{0}")]
    Config(#[from] crate::config::ConfigError),
    /// A snapshot could not be taken or restored.
    #[error("{0}")]
    Snapshot(#[from] crate::snapshot::SnapshotError),
    /// A type's state could not be saved or restored.
    #[error("{0}")]
    State(#[from] crate::snapshot::StateError),
    /// What an agent reports when its checkpoint cannot be written or read
    /// ([`Agent::save`](crate::Agent::save), [`Agent::load`](crate::Agent::load)).
    #[error("{0}")]
    Checkpoint(#[from] crate::agent::CheckpointError),
}
