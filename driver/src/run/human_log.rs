//! `human_data.bin`: every teleoperated pair (s, π_H(s)) of a run, appended as the step that
//! produced it ends and handed to the operating system before the step is reported (its
//! `metrics.csv` row written), so that a crash of the run loses no intervention. The file is
//! flushed to disk with every saved state and at the end; a resumed run cuts it back to its
//! length at the state, and the replayed steps append the same pairs again.
//!
//! Layout (little-endian): the magic line `fleet human data 2\n`, then `u32` observation and
//! action dimensions, then one record per pair: `u64` step index t, `u32` robot index, `u32`
//! index of the human who gave it (a person's seat is their human index), the observation's and
//! the action's `f32` values, and a `u64` FNV-1a checksum of the record's bytes before it (a
//! record cut short by a crash fails its checksum and is not read).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use fleet_framework::{HumanDataset, Spaces, StepTransitions};

use crate::run::state_file::digest;

/// The file's name in a run's directory.
pub const HUMAN_LOG: &str = "human_data.bin";
const MAGIC: &[u8] = b"fleet human data 2\n";
/// The first format's magic, without the human of each record.
const MAGIC_1: &[u8] = b"fleet human data\n";

/// One teleoperated pair as read back.
#[derive(Clone, Debug, PartialEq)]
pub struct HumanPair {
    /// The step it was taken in.
    pub t: u64,
    /// The robot.
    pub robot: u32,
    /// The human who gave it.
    pub human: u32,
    /// s.
    pub observation: Vec<f32>,
    /// π_H(s).
    pub action: Vec<f32>,
}

/// The log being written.
pub struct HumanLog {
    file: BufWriter<File>,
    logged: usize,
    observation_dims: usize,
    action_dims: usize,
}

impl HumanLog {
    /// A new log for pairs of the environment's spaces.
    pub fn create(path: &Path, spaces: &Spaces) -> std::io::Result<Self> {
        let (observation_dims, action_dims) = (spaces.observation_dims, spaces.action.dims());
        let mut file = BufWriter::new(File::create(path)?);
        file.write_all(MAGIC)?;
        file.write_all(&(observation_dims as u32).to_le_bytes())?;
        file.write_all(&(action_dims as u32).to_le_bytes())?;
        Ok(Self { file, logged: 0, observation_dims, action_dims })
    }

    /// The log of a resumed run, already cut back to its length at the state, positioned at its
    /// end, with `logged` pairs of D in it.
    pub fn reopen(file: File, logged: usize, spaces: &Spaces) -> Self {
        let (observation_dims, action_dims) = (spaces.observation_dims, spaces.action.dims());
        Self { file: BufWriter::new(file), logged, observation_dims, action_dims }
    }

    /// Appends the pairs D gained in step `t` (the teleoperated transitions of `transitions`, in
    /// robot order, as they joined D) and hands them to the operating system.
    pub fn append(
        &mut self,
        t: u64,
        transitions: &StepTransitions,
        dataset: &HumanDataset,
    ) -> std::io::Result<()> {
        if dataset.len == self.logged {
            return Ok(()); // no teleoperation this step
        }
        debug_assert_eq!(self.logged + dataset.added(), dataset.len, "every step's pairs are logged");
        let robots = transitions.robots.iter().zip(&transitions.teleop).filter(|(_, teleop)| **teleop);
        let (o, a) = (self.observation_dims, self.action_dims);
        let mut record = Vec::new();
        for (k, (&robot, _)) in (0..dataset.added()).zip(robots) {
            record.clear();
            record.extend_from_slice(&t.to_le_bytes());
            record.extend_from_slice(&(robot as u32).to_le_bytes());
            record.extend_from_slice(&dataset.humans[k].to_le_bytes());
            for v in
                dataset.observations[k * o..(k + 1) * o].iter().chain(&dataset.actions[k * a..(k + 1) * a])
            {
                record.extend_from_slice(&v.to_le_bytes());
            }
            let sum = digest(&record);
            self.file.write_all(&record)?;
            self.file.write_all(&sum.to_le_bytes())?;
        }
        self.logged = dataset.len;
        self.file.flush()
    }

    /// Flushes the log to disk and returns its length.
    pub fn sync(&mut self) -> std::io::Result<u64> {
        self.file.flush()?;
        self.file.get_ref().sync_data()?;
        Ok(self.file.get_ref().metadata()?.len())
    }
}

/// Why a human-data log does not read.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    /// The file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// What failed.
        source: std::io::Error,
    },
    /// The file is not a log this program reads.
    #[error("{}: {what}", path.display())]
    Unreadable {
        /// The file.
        path: std::path::PathBuf,
        /// What is wrong with it.
        what: LogProblem,
    },
}

/// What is wrong with a file read as a human-data log.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum LogProblem {
    /// Written by an older fleet.
    #[error("a human-data log of an older fleet (format 1, without the human of each pair)")]
    OldFormat,
    /// Not a human-data log at all.
    #[error("not a human-data log")]
    NotALog,
    /// Shorter than its header.
    #[error("cut short in its header")]
    ShortHeader,
    /// A complete record whose checksum does not match: the file was damaged.
    #[error("record {record} does not match its checksum")]
    Checksum {
        /// The record's index.
        record: usize,
    },
}

/// Reads a log: its complete records, in order (a last record cut short is left out).
pub fn read(path: &Path) -> Result<Vec<HumanPair>, LogError> {
    read_with_dimensions(path).map(|(_, pairs)| pairs)
}

/// [`read`], with the log's observation and action dimensions (what an empty log still says).
pub fn read_with_dimensions(path: &Path) -> Result<((usize, usize), Vec<HumanPair>), LogError> {
    let wrong = |what| LogError::Unreadable { path: path.to_owned(), what };
    let bytes = std::fs::read(path).map_err(|e| LogError::Io { path: path.to_owned(), source: e })?;
    if bytes.starts_with(MAGIC_1) {
        return Err(wrong(LogProblem::OldFormat));
    }
    let body = bytes.strip_prefix(MAGIC).ok_or_else(|| wrong(LogProblem::NotALog))?;
    if body.len() < 8 {
        return Err(wrong(LogProblem::ShortHeader));
    }
    let dims = |k: usize| u32::from_le_bytes(body[k..k + 4].try_into().expect("4 bytes")) as usize;
    let (o, a) = (dims(0), dims(4));
    let size = 8 + 4 + 4 + 4 * (o + a);
    let mut out = Vec::new();
    for chunk in body[8..].chunks(size + 8) {
        if chunk.len() < size + 8 {
            break;
        }
        let (record, sum) = chunk.split_at(size);
        if digest(record).to_le_bytes() != sum {
            return Err(wrong(LogProblem::Checksum { record: out.len() }));
        }
        let floats: Vec<f32> =
            record[16..].chunks(4).map(|c| f32::from_le_bytes(c.try_into().expect("4 bytes"))).collect();
        out.push(HumanPair {
            t: u64::from_le_bytes(record[..8].try_into().expect("8 bytes")),
            robot: u32::from_le_bytes(record[8..12].try_into().expect("4 bytes")),
            human: u32::from_le_bytes(record[12..16].try_into().expect("4 bytes")),
            observation: floats[..o].to_vec(),
            action: floats[o..].to_vec(),
        });
    }
    Ok(((o, a), out))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A log of one observation and one action dimension holding `pairs` records, by hand.
    fn log_bytes(pairs: u64) -> Vec<u8> {
        let mut bytes = [MAGIC, &1u32.to_le_bytes(), &1u32.to_le_bytes()].concat();
        for t in 0..pairs {
            let record = [
                &t.to_le_bytes()[..],
                &2u32.to_le_bytes(),
                &0u32.to_le_bytes(),
                &0.5f32.to_le_bytes(),
                &(-1f32).to_le_bytes(),
            ]
            .concat();
            bytes.extend_from_slice(&record);
            bytes.extend_from_slice(&digest(&record).to_le_bytes());
        }
        bytes
    }

    #[test]
    fn a_damaged_or_foreign_file_says_what_is_wrong_with_it() {
        let dir = tempfile::tempdir().expect("dir");
        let path = dir.path().join(HUMAN_LOG);
        let problem = |bytes: &[u8]| {
            std::fs::write(&path, bytes).expect("write");
            match read(&path) {
                Err(LogError::Unreadable { what, .. }) => what,
                other => panic!("{other:?}"),
            }
        };
        std::fs::write(&path, log_bytes(3)).expect("write");
        let pairs = read(&path).expect("read");
        assert_eq!(pairs.iter().map(|p| p.t).collect::<Vec<_>>(), [0, 1, 2]);
        assert_eq!((pairs[1].robot, &pairs[1].action[..]), (2, &[-1.0][..]));

        let mut damaged = log_bytes(3);
        let second_record = MAGIC.len() + 8 + (8 + 4 + 4 + 8 + 8) + 5;
        damaged[second_record] ^= 1;
        assert_eq!(problem(&damaged), LogProblem::Checksum { record: 1 });
        assert_eq!(problem(b"fleet human data\n\x01\0\0\0"), LogProblem::OldFormat);
        assert_eq!(problem(b"something else"), LogProblem::NotALog);
        assert_eq!(problem(MAGIC), LogProblem::ShortHeader);
        assert!(matches!(read(&dir.path().join("missing.bin")), Err(LogError::Io { .. })));
    }
}
