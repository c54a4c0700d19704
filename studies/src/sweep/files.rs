//! The files of a sweep's directory that every part of the sweep writes the same way.

use std::fs;
use std::path::Path;

use super::{SweepError, io};

/// The folder of the cells' scenes as planned (before derived values).
pub(super) const PLANNED: &str = "scenes";

/// Creates `path`'s folder.
pub(super) fn create_dir(path: &Path) -> Result<(), SweepError> {
    io(path, fs::create_dir_all(path))
}

/// Writes `text` to `path` unless it already holds it, through a temporary file renamed into
/// place: a reader (another task of the same sweep on a cluster) sees the old file or the new one,
/// never a part.
pub(crate) fn write_if_changed(path: &Path, text: &str) -> Result<(), SweepError> {
    if fs::read_to_string(path).is_ok_and(|old| old == text) {
        return Ok(());
    }
    let mut name = path.file_name().map(|n| n.to_os_string()).unwrap_or_default();
    name.push(format!(".{}.tmp", std::process::id()));
    let temp = path.with_file_name(name);
    io(&temp, fs::write(&temp, text))?;
    io(path, fs::rename(&temp, path))
}
