//! The policies crate's error type.

/// What can go wrong in an agent.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// A tensor operation failed (a shape bug, or out of memory).
    #[error("tensor operation failed: {0}")]
    Tensor(#[from] candle_core::Error),
    /// A checkpoint could not be written or read.
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    /// The configuration does not fit the environment.
    #[error("{0}")]
    Config(String),
    /// A kernel was asked for that this CPU cannot run.
    #[error("{0}")]
    Unsupported(&'static str),
    /// A snapshot's state does not read or does not fit this agent.
    #[error("{0}")]
    State(#[from] fleet_framework::StateError),
}

impl From<PolicyError> for fleet_framework::StateError {
    /// What a run's snapshot reports: a state's own error as it is, any other (a tensor of the
    /// wrong shape, a counter that does not fit) as a state that is not this agent's.
    fn from(e: PolicyError) -> Self {
        match e {
            PolicyError::State(e) => e,
            other => fleet_framework::StateError::Mismatch(other.to_string()),
        }
    }
}
