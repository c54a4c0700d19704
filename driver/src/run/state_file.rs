//! `state.bin`: a run's full state after some step, written atomically into `DIR.incomplete`, so
//! `fleet run --resume` continues the run exactly where it stopped.
//!
//! The file is a magic line, a format version, the step count, the lengths `metrics.csv`,
//! `trace.jsonl` and `signals.bin` had at that step, a digest of the run's `scene.ron`, the snapshot's parts
//! ([`fleet_framework::snapshot`]) and a checksum of all of it. It is written to `state.bin.tmp`,
//! flushed to disk, then renamed over the previous one: a crash while writing leaves the previous
//! state as it was.

use std::fs::{self, File};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The file's name in a run's directory.
pub const STATE_FILE: &str = "state.bin";
const MAGIC: &[u8] = b"fleet run state\n";
/// What every refusal to resume says to do instead.
pub const START_OVER: &str = "To start the run over instead, run the same command with `--out DIR --force` in place of `--resume DIR`: what the interrupted run wrote is replaced";

/// Raised whenever the layout of the state changes; older files are refused, by name.
/// 4: a physical environment saves its rapier worlds as a list (block pushing splits its fleet).
/// 5: the length of `signals.bin`.
pub const FORMAT: u32 = 5;

/// What `state.bin` holds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Steps done when it was taken.
    pub steps_done: u64,
    /// Bytes of `metrics.csv` then (header and rows of the steps done).
    pub metrics_len: u64,
    /// Bytes of `trace.jsonl` then; `None` when the run writes no trace.
    pub trace_len: Option<u64>,
    /// Bytes of `signals.bin` then; `None` when the run records no signals.
    pub signals_len: Option<u64>,
    /// Bytes of `human_data.bin` then.
    pub human_log_len: u64,
    /// Digest of the run's `scene.ron`.
    pub scene_digest: u64,
    /// The snapshot's parts.
    pub parts: Vec<(String, Vec<u8>)>,
}

/// Why a state file was refused.
#[derive(Debug, thiserror::Error)]
pub enum StateFileError {
    /// It cannot be read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// What failed.
        error: std::io::Error,
    },
    /// It is not a state file, is cut short, or its bytes changed since it was written.
    #[error("{}: {reason}; the run cannot be resumed from it. {START_OVER}", path.display())]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
}

/// A 64-bit FNV-1a digest: enough to tell a changed file from the one written.
pub fn digest(bytes: &[u8]) -> u64 {
    fnv(FNV_START, bytes)
}

const FNV_START: u64 = 0xcbf2_9ce4_8422_2325;

fn fnv(start: u64, bytes: &[u8]) -> u64 {
    bytes.iter().fold(start, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3))
}

/// A writer that digests what passes through it.
struct Digesting {
    file: BufWriter<File>,
    digest: u64,
}

impl Write for Digesting {
    fn write(&mut self, bytes: &[u8]) -> std::io::Result<usize> {
        let n = self.file.write(bytes)?;
        self.digest = fnv(self.digest, &bytes[..n]);
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.file.flush()
    }
}

/// Writes `state` as `dir/state.bin`, atomically: a temporary file flushed to disk, renamed into
/// place, and the directory flushed so the rename survives a crash.
pub fn write(dir: &Path, state: &RunState) -> Result<(), StateFileError> {
    let path = dir.join(STATE_FILE);
    let temporary = dir.join(format!("{STATE_FILE}.tmp"));
    let io = |error| StateFileError::Io { path: path.clone(), error };
    // Encoded straight into the file, the checksum computed on the way: no copy of the state.
    let mut file =
        Digesting { file: BufWriter::new(File::create(&temporary).map_err(io)?), digest: FNV_START };
    file.write_all(MAGIC).and_then(|()| file.write_all(&FORMAT.to_le_bytes())).map_err(io)?;
    if crash_now() {
        // As a crash would: part of the file written, nothing flushed or renamed.
        let _ = file.file.flush();
        std::process::abort();
    }
    let file = fleet_framework::snapshot::encode_to(state, file).map_err(io)?;
    let sum = file.digest.to_le_bytes();
    let mut file = file.file.into_inner().map_err(|e| io(e.into_error()))?;
    file.write_all(&sum).and_then(|()| file.sync_all()).map_err(io)?;
    fs::rename(&temporary, &path).map_err(io)?;
    File::open(dir).and_then(|d| d.sync_all()).map_err(io)
}

/// Whether this write is the one `FLEET_FAILPOINT=state-write:N` (the N-th of the process, from
/// 1) asks to crash in.
fn crash_now() -> bool {
    use std::sync::atomic::{AtomicU64, Ordering};
    static WRITES: AtomicU64 = AtomicU64::new(0);
    failpoint("state-write", WRITES.fetch_add(1, Ordering::Relaxed) + 1)
}

/// Whether `FLEET_FAILPOINT=NAME:N` asks the process to crash at point `NAME` number `n`: a hook
/// for the tests of crash safety (`state-write:N` halfway through the N-th state written,
/// `after-step:N` once step N's rows are written, `session-round:N` once a session's N-th round
/// is on disk, and `session-hold:N` holding the process there instead), inert unless the
/// variable is set.
pub fn failpoint(name: &str, n: u64) -> bool {
    std::env::var("FLEET_FAILPOINT").ok().is_some_and(|v| {
        v.strip_prefix(name).and_then(|r| r.strip_prefix(':')).and_then(|k| k.parse::<u64>().ok()) == Some(n)
    })
}

/// Reads `dir/state.bin`; `Ok(None)` when there is none.
pub fn read(dir: &Path) -> Result<Option<RunState>, StateFileError> {
    let path = dir.join(STATE_FILE);
    let bytes = match fs::read(&path) {
        Ok(bytes) => bytes,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(error) => return Err(StateFileError::Io { path, error }),
    };
    let corrupt = |reason: String| StateFileError::Corrupt { path: path.clone(), reason };
    let Some(body) = bytes.strip_prefix(MAGIC) else {
        return Err(corrupt("not a state file of `fleet run`".into()));
    };
    if body.len() < 12 {
        return Err(corrupt(format!("cut short at {} bytes", bytes.len())));
    }
    let format = u32::from_le_bytes(body[..4].try_into().expect("4 bytes"));
    if format != FORMAT {
        return Err(corrupt(format!(
            "written in state format {format}, this `fleet` reads format {FORMAT} (resume it with the version that wrote it)"
        )));
    }
    let (content, sum) = bytes.split_at(bytes.len() - 8);
    if digest(content).to_le_bytes() != sum {
        return Err(corrupt(
            "its checksum does not match: it was cut short or changed after it was written".into(),
        ));
    }
    let state =
        fleet_framework::snapshot::decode(&content[MAGIC.len() + 4..]).map_err(|e| corrupt(e.to_string()))?;
    Ok(Some(state))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state() -> RunState {
        RunState {
            steps_done: 40,
            metrics_len: 1234,
            trace_len: Some(99),
            signals_len: None,
            human_log_len: 25,
            scene_digest: digest(b"Scene()"),
            parts: vec![("fleet".into(), vec![1, 2, 3]), ("agent".into(), Vec::new())],
        }
    }

    #[test]
    fn a_state_reads_back_and_a_damaged_one_is_refused() {
        let dir = tempfile::tempdir().expect("temp dir");
        assert!(read(dir.path()).expect("none").is_none());
        write(dir.path(), &state()).expect("write");
        assert_eq!(read(dir.path()).expect("read"), Some(state()));
        assert!(!dir.path().join("state.bin.tmp").exists());

        let path = dir.path().join(STATE_FILE);
        let good = fs::read(&path).expect("bytes");
        for (bytes, needle) in [
            (good[..good.len() - 3].to_vec(), "checksum"),
            (good[..10].to_vec(), "not a state file"),
            ([&good[..MAGIC.len() + 2]].concat(), "cut short"),
            (
                {
                    let mut b = good.clone();
                    b[MAGIC.len() + 9] ^= 1;
                    b
                },
                "checksum",
            ),
            (
                {
                    let mut b = good.clone();
                    b[MAGIC.len()] = 9;
                    b
                },
                "state format 9",
            ),
        ] {
            fs::write(&path, &bytes).expect("damage");
            let e = read(dir.path()).expect_err("damaged").to_string();
            assert!(e.contains(needle) && e.contains("state.bin"), "{needle}: {e}");
        }
    }
}
