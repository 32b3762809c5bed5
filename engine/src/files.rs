//! Writing outputs so that nothing a user has is lost by accident: an output goes to a temporary
//! name beside its final one and is renamed into place once complete (an interrupted or failed
//! write never leaves a half file under the real name, nor destroys the file it replaces), and
//! an output on the path of an input is found before anything is written.

use std::io::Write as _;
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
    let tmp = temporary_path(path);
    let written = std::fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    match written.and_then(|()| std::fs::rename(&tmp, path)) {
        Ok(()) => Ok(()),
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// The same file, whether or not it exists yet (an output usually does not): compared by
/// canonical path where it exists, else by absolute path.
pub fn same_file(a: &Path, b: &Path) -> bool {
    let resolve = |p: &Path| p.canonicalize().or_else(|_| std::path::absolute(p));
    match (resolve(a), resolve(b)) {
        (Ok(x), Ok(y)) => x == y,
        _ => a == b,
    }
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
