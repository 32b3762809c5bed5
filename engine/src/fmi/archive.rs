//! An `.fmu` file opened: the zip read, its `modelDescription.xml` parsed, the Linux x86-64
//! co-simulation binary and the resources unpacked into a folder of the run's own (removed when
//! the FMU is dropped), and the file's sha256 taken for the log's metadata. What it cannot run
//! (no co-simulation interface, no binary for this platform) is refused here, saying what the
//! FMU has.

use std::io::Read;
use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use super::FmiError;
use super::description::{self, MAX_DESCRIPTION_BYTES, ModelDescription};

/// The most an FMU may unpack to (bytes): its binary and resources. A vehicle model with maps
/// and tables is tens of megabytes; an archive that unpacks past this is refused, not unpacked.
pub const MAX_UNPACKED_BYTES: u64 = 4 << 30;

/// An FMU ready to be instantiated.
#[derive(Debug)]
pub struct Unpacked {
    /// The `.fmu` as the scenario named it.
    pub path: PathBuf,
    pub description: ModelDescription,
    /// The co-simulation library, inside `dir`.
    pub library: PathBuf,
    /// `resources/` inside `dir` (it exists, possibly empty).
    pub resources: PathBuf,
    /// sha256 of the `.fmu` file, hex.
    pub sha256: String,
    /// Where it was unpacked; removed on drop.
    pub dir: tempfile::TempDir,
}

fn archive_error(path: &Path, cause: impl Into<String>, help: &str) -> FmiError {
    FmiError::Archive {
        path: path.to_path_buf(),
        cause: cause.into(),
        help: help.to_string(),
    }
}

/// Opens the FMU at `path`.
pub fn open(path: &Path) -> Result<Unpacked, FmiError> {
    let mut file = std::fs::File::open(path).map_err(|e| {
        let cause = match e.kind() {
            std::io::ErrorKind::NotFound => "there is no such file".to_string(),
            _ => e.to_string(),
        };
        archive_error(
            path,
            cause,
            "check the path (relative paths are taken from the scenario file's folder)",
        )
    })?;
    let mut hasher = Sha256::new();
    std::io::copy(&mut file, &mut hasher)
        .map_err(|e| archive_error(path, e.to_string(), "check the file"))?;
    let sha256 = format!("{:x}", hasher.finalize());
    let mut zip = zip::ZipArchive::new(file).map_err(|e| {
        archive_error(
            path,
            format!("not a zip archive: {e}"),
            "an FMU is a zip file with modelDescription.xml at its root; export it again from its tool",
        )
    })?;
    let label = format!("{}!modelDescription.xml", path.display());
    let text = {
        let entry = zip.by_name("modelDescription.xml").map_err(|_| {
            archive_error(
                path,
                "there is no modelDescription.xml at the archive's root",
                "an FMU is a zip file with modelDescription.xml at its root; export it again from its tool",
            )
        })?;
        if entry.size() > MAX_DESCRIPTION_BYTES {
            return Err(archive_error(
                path,
                format!(
                    "modelDescription.xml is {} bytes, over the {MAX_DESCRIPTION_BYTES} laneplay reads",
                    entry.size()
                ),
                "this is not a model description",
            ));
        }
        let mut bytes = Vec::new();
        entry
            .take(MAX_DESCRIPTION_BYTES)
            .read_to_end(&mut bytes)
            .map_err(|e| {
                archive_error(
                    path,
                    format!("modelDescription.xml cannot be read: {e}"),
                    "the archive is damaged",
                )
            })?;
        String::from_utf8(bytes)
            .map_err(|_| archive_error(path, "modelDescription.xml is not UTF-8", "FMI requires UTF-8"))?
    };
    let description = description::parse(&text, &label)?;
    let Some(cs) = &description.co_simulation else {
        return Err(FmiError::Unsupported {
            path: path.to_path_buf(),
            what: "it is not a co-simulation FMU".into(),
            has: description.interfaces(),
            help: "export it for co-simulation: laneplay is a co-simulation master, and a model-exchange FMU needs a solver it does not have".into(),
        });
    };
    let platform = description.version.linux_platform();
    let binary = format!("binaries/{platform}/{}.so", cs.model_identifier);
    if zip.index_for_name(&binary).is_none() {
        let mut platforms: Vec<String> = zip
            .file_names()
            .filter_map(|n| n.strip_prefix("binaries/"))
            .filter_map(|rest| rest.split('/').next())
            .filter(|p| !p.is_empty())
            .map(str::to_string)
            .collect();
        platforms.sort();
        platforms.dedup();
        let has = if platforms.is_empty() {
            "no binaries (a source-only FMU)".to_string()
        } else {
            let binaries: Vec<String> = zip
                .file_names()
                .filter(|n| n.starts_with("binaries/") && !n.ends_with('/'))
                .map(str::to_string)
                .collect();
            format!("binaries for {} ({})", platforms.join(", "), binaries.join(", "))
        };
        return Err(FmiError::Unsupported {
            path: path.to_path_buf(),
            what: format!("it has no Linux x86-64 binary {binary}"),
            has,
            help: format!("export the FMU with a binary for {platform} (or build its sources for it)"),
        });
    }
    let dir = tempfile::Builder::new()
        .prefix("laneplay-fmu-")
        .tempdir()
        .map_err(|e| {
            archive_error(
                path,
                format!("no folder to unpack into: {e}"),
                "check that the temporary folder is writable",
            )
        })?;
    let mut unpacked = 0u64;
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).map_err(|e| {
            archive_error(
                path,
                format!("entry {i} cannot be read: {e}"),
                "the archive is damaged",
            )
        })?;
        let name = entry.name().to_string();
        if name != binary && !name.starts_with("resources/") {
            continue;
        }
        // A name that climbs out of the folder (`../x`) or is absolute is not unpacked.
        let Some(relative) = entry.enclosed_name() else {
            return Err(archive_error(
                path,
                format!("entry {name} points outside the archive's folder"),
                "the archive is malformed or hostile; do not use it",
            ));
        };
        let target = dir.path().join(relative);
        if entry.is_dir() {
            std::fs::create_dir_all(&target)
                .map_err(|e| archive_error(path, e.to_string(), "check the disk"))?;
            continue;
        }
        unpacked = unpacked.saturating_add(entry.size());
        if unpacked > MAX_UNPACKED_BYTES {
            return Err(archive_error(
                path,
                format!("it unpacks to more than {MAX_UNPACKED_BYTES} bytes"),
                "laneplay unpacks at most that much of an FMU (its binary and resources)",
            ));
        }
        if let Some(parent) = target.parent() {
            std::fs::create_dir_all(parent)
                .map_err(|e| archive_error(path, e.to_string(), "check the disk"))?;
        }
        let mut out = std::fs::File::create(&target)
            .map_err(|e| archive_error(path, e.to_string(), "check the disk"))?;
        let size = entry.size();
        std::io::copy(&mut (&mut entry).take(size), &mut out).map_err(|e| {
            archive_error(
                path,
                format!("{name} cannot be unpacked: {e}"),
                "the archive is damaged",
            )
        })?;
    }
    let resources = dir.path().join("resources");
    std::fs::create_dir_all(&resources).map_err(|e| archive_error(path, e.to_string(), "check the disk"))?;
    Ok(Unpacked {
        path: path.to_path_buf(),
        library: dir.path().join(&binary),
        resources,
        description,
        sha256,
        dir,
    })
}
