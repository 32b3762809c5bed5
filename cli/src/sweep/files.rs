//! Reading and writing the files of sweeps, merges and reports so that no input can hang them,
//! exhaust memory or lose a file: inputs are read only from regular files and only up to a
//! size, outputs are written under a temporary name in their own folder and renamed into place
//! (an interrupted write leaves the old file or none, never half a file under the real name),
//! and an output is compared with the inputs before anything is written.

use std::path::Path;

pub use laneplay::files::{read_text, same_file as same_path};

pub(crate) use laneplay::scenario::MAX_TOML_BYTES;

/// The largest runs.jsonl or summary.json read: a 100 000-run sweep writes about 300 MB.
pub(crate) const MAX_TABLE_BYTES: u64 = 8 << 30;

/// Write `bytes` to `path` through a temporary file in the same folder, renamed into place
/// (`laneplay::files::write_atomic`), with the path in the error.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    laneplay::files::write_atomic(path, bytes).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

/// Write `path` as [`write_atomic`] does, but from a stream: `write` is given a buffered
/// writer on the temporary file, which is renamed into place only when `write` succeeds and
/// the bytes are on disk (a merge's runs.jsonl is too big to hold in memory first).
pub(crate) fn write_atomic_stream(
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> Result<(), String>,
) -> Result<(), String> {
    let tmp = laneplay::files::temporary_path(path);
    let io = |e: std::io::Error| format!("cannot write {}: {e}", path.display());
    let result = (|| {
        let file = std::fs::File::create(&tmp).map_err(io)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, file);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| io(e.into_error()))?;
        file.sync_all().map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}
