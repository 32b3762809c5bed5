//! Reading and writing the files of sweeps, merges and reports so that no input can hang them,
//! exhaust memory or lose a file: inputs are read only from regular files and only up to a
//! size, outputs are written under a temporary name in their own folder and renamed into place
//! (an interrupted write leaves the old file or none, never half a file under the real name),
//! and an output is compared with the inputs before anything is written.

use std::io::Read as _;
use std::path::{Path, PathBuf};

/// The largest sweep file or scenario read: far above any real one (a scenario of thousands
/// of vehicles is a few MB), far below what would exhaust memory.
pub(crate) const MAX_TOML_BYTES: u64 = 64 << 20;

/// The largest runs.jsonl or summary.json read: a 100 000-run sweep writes about 300 MB.
pub(crate) const MAX_TABLE_BYTES: u64 = 8 << 30;

/// The text of `path`, which must be a regular file (a FIFO or /dev/zero would block or never
/// end) of at most `max` bytes, in UTF-8. The error says which of these failed, without the
/// path (callers put it where their messages put places).
pub(crate) fn read_text(path: &Path, max: u64) -> Result<String, String> {
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let meta = file.metadata().map_err(|e| format!("cannot read it: {e}"))?;
    if !meta.is_file() {
        return Err("it is not a regular file".into());
    }
    if meta.len() > max {
        return Err(format!(
            "it is {} bytes, more than the {max} read at most",
            meta.len()
        ));
    }
    let mut bytes = Vec::new();
    // The file may grow between the size check and the read.
    file.take(max + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read it: {e}"))?;
    if bytes.len() as u64 > max {
        return Err(format!("it is more than the {max} bytes read at most"));
    }
    String::from_utf8(bytes)
        .map_err(|e| format!("it is not valid UTF-8 (byte {})", e.utf8_error().valid_up_to()))
}

/// The same file or folder, whether or not it exists yet (an output usually does not).
pub fn same_path(a: &Path, b: &Path) -> bool {
    match (resolve(a), resolve(b)) {
        (Some(x), Some(y)) => x == y,
        _ => a == b,
    }
}

/// `p` with symbolic links, `.` and `..` resolved as far as it exists: a path that does not
/// exist yet is its existing ancestor resolved, with the rest appended.
fn resolve(p: &Path) -> Option<PathBuf> {
    let abs = std::path::absolute(p).ok()?;
    let mut rest = Vec::new();
    let mut head = abs.as_path();
    loop {
        if let Ok(c) = head.canonicalize() {
            let mut out = c;
            for part in rest.iter().rev() {
                out.push(part);
            }
            return Some(out);
        }
        rest.push(head.file_name()?.to_owned());
        head = head.parent()?;
    }
}

/// Write `bytes` to `path` through a temporary file in the same folder, renamed into place.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let name = path
        .file_name()
        .ok_or_else(|| format!("cannot write {}: it names no file", path.display()))?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp-{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let written = std::fs::write(&tmp, bytes).and_then(|()| std::fs::rename(&tmp, path));
    written.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        format!("cannot write {}: {e}", path.display())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_what_is_not_a_small_regular_file() {
        assert!(
            read_text(Path::new("/dev/zero"), 10)
                .unwrap_err()
                .contains("not a regular file")
        );
        let dir = std::env::temp_dir().join(format!("laneplay-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("a.txt");
        write_atomic(&f, b"hello").unwrap();
        assert_eq!(read_text(&f, 5).unwrap(), "hello");
        assert!(read_text(&f, 4).unwrap_err().contains("more than"));
        assert!(same_path(&f, &dir.join(".").join("a.txt")));
        assert!(same_path(
            &dir.join("new/x"),
            &dir.join(".").join("new").join("x")
        ));
        assert!(!same_path(&f, &dir.join("b.txt")));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
