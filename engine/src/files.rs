//! Writing outputs so that nothing a user has is lost by accident: an output goes to a temporary
//! name beside its final one and is renamed into place once complete (an interrupted or failed
//! write never leaves a half file under the real name, nor destroys the file it replaces), and
//! an output on the path of an input is found before anything is written.

use std::path::{Path, PathBuf};

/// The temporary name `path` is written under: hidden, beside it (so the rename stays on one
/// file system), and named for this process (two processes never share one).
pub fn temporary_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    path.with_file_name(format!(".{name}.{}.tmp", std::process::id()))
}

/// Write `bytes` to `path` through [`temporary_path`]: complete and renamed into place, or not
/// there at all (the temporary file is removed on failure).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

/// [`write_atomic`] from a stream, for outputs too big to hold in memory first: `write` is
/// given a buffered writer on the temporary file, which is renamed into place only when `write`
/// succeeds and the bytes are on disk.
pub fn write_atomic_with<E: From<std::io::Error>>(
    path: &Path,
    write: impl FnOnce(&mut dyn std::io::Write) -> Result<(), E>,
) -> Result<(), E> {
    let tmp = temporary_path(path);
    let written = (|| -> Result<(), E> {
        let mut w = std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(&tmp)?);
        write(&mut w)?;
        let file = w.into_inner().map_err(|e| e.into_error())?;
        file.sync_all()?;
        Ok(std::fs::rename(&tmp, path)?)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// The same file or folder, whether or not it exists yet (an output usually does not).
pub fn same_file(a: &Path, b: &Path) -> bool {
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

/// The text of `path`, which must be a regular file (a FIFO or /dev/zero would block or never
/// end) of at most `max` bytes, in UTF-8. The error says which of these failed, without the
/// path (callers put it where their messages put places).
pub fn read_text(path: &Path, max: u64) -> Result<String, String> {
    String::from_utf8(read_bytes(path, max)?)
        .map_err(|e| format!("it is not valid UTF-8 (byte {})", e.utf8_error().valid_up_to()))
}

/// The bytes of `path`, a regular file of at most `max` bytes (see [`read_text`]).
pub fn read_bytes(path: &Path, max: u64) -> Result<Vec<u8>, String> {
    use std::io::Read as _;
    let mut bytes = Vec::new();
    open_bounded(path, max)?
        .read_to_end(&mut bytes)
        .map_err(|e| format!("cannot read it: {e}"))?;
    if bytes.len() as u64 > max {
        return Err(format!("it is more than the {max} bytes read at most"));
    }
    Ok(bytes)
}

/// `path` opened for reading as [`read_bytes`] checks it (a regular file of at most `max`
/// bytes), for a reader that streams it: the reader ends after `max + 1` bytes, so one that
/// reads more than `max` knows the file grew past the bound after the check.
pub fn open_bounded(path: &Path, max: u64) -> Result<std::io::Take<std::fs::File>, String> {
    use std::io::Read as _;
    let file = std::fs::File::open(path).map_err(|e| e.to_string())?;
    let meta = file.metadata().map_err(|e| format!("cannot read it: {e}"))?;
    if meta.is_dir() {
        return Err("it is a folder".into());
    }
    if !meta.is_file() {
        return Err("it is not a regular file".into());
    }
    if meta.len() > max {
        return Err(format!(
            "it is {} bytes, more than the {max} read at most",
            meta.len()
        ));
    }
    Ok(file.take(max + 1))
}

/// Make sure this process may hold `n` more files open at once, raising its soft limit
/// (`ulimit -n`) towards the hard one if it must: `laneplay merge` keeps every shard open while
/// it streams them, and a default soft limit of 1024 is below a 1000-shard sweep's needs. The
/// error says what the limits are and what to do.
// rlim_t is u64 on Linux but not on every Unix: the casts are kept.
#[allow(clippy::unnecessary_cast)]
pub fn allow_open_files(n: u64) -> Result<(), String> {
    // Standard streams, plugins, the output and its temporary file, and what the runtime holds.
    const MARGIN: u64 = 64;
    let want = n.saturating_add(MARGIN);
    let mut limit = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes one rlimit through a valid pointer.
    if unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut limit) } != 0 {
        return Err(format!(
            "cannot read the open-files limit: {}",
            std::io::Error::last_os_error()
        ));
    }
    if limit.rlim_cur == libc::RLIM_INFINITY || limit.rlim_cur as u64 >= want {
        return Ok(());
    }
    let hard = limit.rlim_max;
    if hard != libc::RLIM_INFINITY && (hard as u64) < want {
        return Err(format!(
            "this needs {want} files open at once ({n} and {MARGIN} to spare), and this process may open at most {hard} (`ulimit -Hn`)\n  help: raise the hard limit of open files (limits.conf, or `ulimit -Hn` as root)"
        ));
    }
    limit.rlim_cur = want as libc::rlim_t;
    // SAFETY: setrlimit reads one rlimit through a valid pointer; the soft limit stays at or
    // below the hard one.
    if unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &limit) } != 0 {
        return Err(format!(
            "this needs {want} files open at once ({n} and {MARGIN} to spare), above the open-files limit, which cannot be raised here: {}\n  help: raise it with `ulimit -n {want}` before running",
            std::io::Error::last_os_error()
        ));
    }
    Ok(())
}

/// The first output that is an input, or two outputs on one path, as a usage message; None when
/// all differ. `inputs` and `outputs` are (what the user called it, e.g. "-o", path).
pub fn clash(inputs: &[(&str, &Path)], outputs: &[(&str, &Path)]) -> Option<String> {
    for (i, (name, out)) in outputs.iter().enumerate() {
        if let Some((what, _)) = inputs.iter().find(|(_, input)| same_file(input, out)) {
            return Some(format!(
                "{name} {} is {what}: this would overwrite its own input\n  help: give the output another name",
                out.display()
            ));
        }
        if let Some((other, _)) = outputs[..i].iter().find(|(_, o)| same_file(o, out)) {
            return Some(format!(
                "{other} and {name} are both {}: one would overwrite the other\n  help: give them different names",
                out.display()
            ));
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_write_replaces_whole_or_not_at_all() {
        let dir = std::env::temp_dir().join(format!("laneplay-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let path = dir.join("out.json");
        write_atomic(&path, b"first").expect("write");
        write_atomic(&path, b"second").expect("write");
        assert_eq!(std::fs::read(&path).expect("read"), b"second");
        // A folder where the output should go: the write fails and leaves nothing behind.
        let blocked = dir.join("blocked");
        std::fs::create_dir_all(blocked.join("x")).expect("dir");
        assert!(write_atomic(&blocked, b"x").is_err());
        assert!(!temporary_path(&blocked).exists());
        let names: Vec<_> = std::fs::read_dir(&dir)
            .expect("list")
            .map(|e| e.expect("entry").file_name())
            .collect();
        assert_eq!(names.len(), 2, "{names:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn only_small_regular_files_are_read_and_paths_compare_resolved() {
        assert!(
            read_text(Path::new("/dev/zero"), 10)
                .unwrap_err()
                .contains("not a regular file")
        );
        let dir = std::env::temp_dir().join(format!("laneplay-read-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let f = dir.join("a.txt");
        write_atomic(&f, b"hello").expect("write");
        assert_eq!(read_text(&f, 5).expect("read"), "hello");
        assert!(read_text(&f, 4).unwrap_err().contains("more than"));
        assert!(same_file(&f, &dir.join(".").join("a.txt")));
        assert!(same_file(
            &dir.join("new/x"),
            &dir.join(".").join("new").join("x")
        ));
        assert!(!same_file(&f, &dir.join("b.txt")));
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn clashes_name_both_sides() {
        let (a, b) = (Path::new("a.toml"), Path::new("./a.toml"));
        let said = clash(&[("the scenario", a)], &[("-o", b)]).expect("clash");
        assert!(said.starts_with("-o ./a.toml is the scenario"), "{said}");
        let said = clash(&[], &[("-o", a), ("--summary-json", b)]).expect("clash");
        assert!(
            said.starts_with("-o and --summary-json are both ./a.toml"),
            "{said}"
        );
        assert!(clash(&[("the scenario", a)], &[("-o", Path::new("b.mcap"))]).is_none());
    }
}
