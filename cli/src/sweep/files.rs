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

/// Write `path` from a stream as [`laneplay::files::write_atomic_with`] does, with the path in
/// a write's error; `write`'s own errors are passed on as they are.
pub(crate) fn write_atomic_stream(
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> Result<(), String>,
) -> Result<(), String> {
    enum Failed {
        Io(std::io::Error),
        Stream(String),
    }
    impl From<std::io::Error> for Failed {
        fn from(e: std::io::Error) -> Failed {
            Failed::Io(e)
        }
    }
    laneplay::files::write_atomic_with(path, |w| write(w).map_err(Failed::Stream)).map_err(|e| match e {
        Failed::Io(e) => format!("cannot write {}: {e}", path.display()),
        Failed::Stream(e) => e,
    })
}
