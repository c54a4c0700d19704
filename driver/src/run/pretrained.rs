//! Pretrainings shared between runs: a learner's state after its pretraining depends only on the
//! environment, the agent's config (its offline data's sizes among it), the fleet's N and M and
//! the seed, so runs that agree on those (a sweep's C.U.R., Ensemble, Random and ablation cells
//! of one seed) can pretrain once and start from the same state.
//!
//! A store is a directory (`fleet sweep` uses `SWEEP/pretrained/`) of `<key>.state` files, the
//! agent's saved state ([`Agent::save_state`](fleet_framework::Agent::save_state)) right after
//! pretraining, keyed by a digest of those inputs and of the program that computed it. Runs
//! that start together take turns on the key's lock file: the first pretrains and stores, the
//! others wait for it and restore. Restoring is what resuming a run does for its agent, so a run
//! that reuses a pretraining is byte-identical to one that pretrained on its own (tested). A
//! damaged or unreadable file is pretrained again and replaced, never half-used.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use crate::scene::ResolvedScene;

/// Why a store could not be used.
#[derive(Debug, thiserror::Error)]
#[error("{}: {error}", path.display())]
pub struct StoreError {
    /// The file or directory.
    pub path: PathBuf,
    /// What went wrong.
    pub error: std::io::Error,
}

/// The key of `resolved`'s pretraining: a digest of the agent, the environment, N, M, the seed and
/// the running program, as 16 hex digits.
pub fn key(resolved: &ResolvedScene) -> String {
    let scene = &resolved.scene;
    let text = format!(
        "fleet pretraining 1\nprogram {:016x}\nseed {}\nrobots {}\nhumans {}\nenvironment {}agent {}",
        program_digest(),
        scene.seed,
        scene.fleet.robots,
        scene.fleet.humans,
        fleet_framework::scene::to_ron(&scene.environment),
        fleet_framework::scene::to_ron(&scene.agent),
    );
    format!("{:016x}", crate::run::state_file::digest(text.as_bytes()))
}

/// A digest of the running executable, so that a store is never read by another build.
fn program_digest() -> u64 {
    static DIGEST: OnceLock<u64> = OnceLock::new();
    *DIGEST.get_or_init(|| {
        let bytes = std::env::current_exe().and_then(fs::read).unwrap_or_default();
        crate::run::state_file::digest(&bytes)
    })
}

/// One key's entry in a store, held under its lock until dropped.
pub struct Entry {
    path: PathBuf,
    _lock: File,
}

impl Entry {
    /// Locks `key`'s entry in the store `dir` (created if missing), waiting while another run
    /// holds it (it is pretraining).
    pub fn lock(dir: &Path, key: &str) -> Result<Self, StoreError> {
        let err = |path: &Path| {
            let path = path.to_owned();
            move |error| StoreError { path, error }
        };
        fs::create_dir_all(dir).map_err(err(dir))?;
        let lock_path = dir.join(format!("{key}.lock"));
        let lock = fs::OpenOptions::new().create(true).truncate(false).write(true).open(&lock_path);
        let lock = lock.map_err(err(&lock_path))?;
        lock.lock().map_err(err(&lock_path))?;
        Ok(Self { path: dir.join(format!("{key}.state")), _lock: lock })
    }

    /// The stored state, if there is one that reads whole (a checksum guards it).
    pub fn load(&self) -> Option<Vec<u8>> {
        let mut bytes = fs::read(&self.path).ok()?;
        let body = bytes.len().checked_sub(8)?;
        let sum = u64::from_le_bytes(bytes[body..].try_into().ok()?);
        bytes.truncate(body);
        (crate::run::state_file::digest(&bytes) == sum).then_some(bytes)
    }

    /// Stores `state`, atomically (a temporary file renamed into place).
    pub fn store(&self, state: &[u8]) -> Result<(), StoreError> {
        let temporary = self.path.with_extension("state.tmp");
        let err = |error| StoreError { path: self.path.clone(), error };
        let mut file = File::create(&temporary).map_err(err)?;
        file.write_all(state)
            .and_then(|()| file.write_all(&crate::run::state_file::digest(state).to_le_bytes()))
            .and_then(|()| file.sync_all())
            .map_err(err)?;
        fs::rename(&temporary, &self.path).map_err(err)
    }

    /// Where the state is stored.
    pub fn path(&self) -> &Path {
        &self.path
    }
}
