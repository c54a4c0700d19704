//! fleet's servers for people in browsers: [`serve`] lets people supervise a live fleet (seats
//! for the humans' places and a dashboard), [`station`] is the operator station of a corrective
//! session (`fleet schedule --serve`). Both are axum on a single-threaded tokio runtime, with
//! the token-guarded pages and sockets of `serve`'s HTTP layer.

pub mod serve;
pub mod station;

use std::net::SocketAddr;

use fleet_driver::run::RunError;

/// Why a server failed: `fleet serve` and the operator station alike.
#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    /// The scene does not describe what the server serves (seats for people, a session for one
    /// operator).
    #[error("{path}: {reason}")]
    Scene {
        /// The scene file.
        path: String,
        /// What is missing.
        reason: String,
    },
    /// The server could not start.
    #[error("cannot serve on {bind}: {error}")]
    Bind {
        /// The address.
        bind: SocketAddr,
        /// What went wrong.
        error: std::io::Error,
    },
    /// The run or the session failed, or its outputs could not be written.
    #[error(transparent)]
    Run(#[from] RunError),
}
