//! The plugin's config and where its model files are. A plugin is not told where the scenario
//! file is (`lp_create_info` has no such field), so a relative model path cannot be taken from
//! the scenario's folder as plugin paths are; it is taken from the folder laneplay runs in,
//! and a bare name is a bundled model: beside the plugin's own library, or in this crate's
//! `models/` folder.

use std::ffi::{CStr, OsStr, c_void};
use std::os::unix::ffi::OsStrExt;
use std::path::{Path, PathBuf};

use serde::Deserialize;

/// The config table of the vehicles or population that use the plugin (JSON).
#[derive(Debug, Clone, Default, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct OnnxConfig {
    /// One model with both outputs.
    pub model: Option<String>,
    /// A model with the lane output only (a classifier).
    pub lane_model: Option<String>,
    /// A model with the longitudinal output only (a regressor).
    pub long_model: Option<String>,
    /// A lane change is taken only when its probability is at least this (0..1); below it the
    /// driver keeps its lane. 0: the most probable action, always.
    pub min_change_probability: f64,
    /// Seconds a lane change takes; 0: the engine's default for the driver (6 - 3q s).
    pub lane_change_duration: f64,
}

impl OnnxConfig {
    /// Which config key holds a model, and its reference.
    pub fn models(&self) -> Result<Vec<(&'static str, &str)>, String> {
        let given = [
            ("model", self.model.as_deref()),
            ("lane_model", self.lane_model.as_deref()),
            ("long_model", self.long_model.as_deref()),
        ];
        let models: Vec<(&'static str, &str)> =
            given.iter().filter_map(|(k, v)| v.map(|v| (*k, v))).collect();
        if models.is_empty() {
            return Err(
                "config needs a model: `model = \"policy.onnx\"` (lane and longitudinal \
                        outputs in one file), or `lane_model` and/or `long_model` (one output \
                        each); see docs/plugins.md, \"The ONNX plugin\""
                    .into(),
            );
        }
        if self.model.is_some() && models.len() > 1 {
            return Err(
                "config key `model` gives both outputs, so `lane_model` and `long_model` \
                        cannot be given with it; use `model` alone, or the two others"
                    .into(),
            );
        }
        if let Some((key, _)) = models.iter().find(|(_, v)| v.trim().is_empty()) {
            return Err(format!(
                "config key `{key}` is empty; give a path to an .onnx file or a bundled model's name"
            ));
        }
        let p = self.min_change_probability;
        if !(0.0..=1.0).contains(&p) {
            return Err(format!(
                "config key `min_change_probability` must be within 0..1 (a probability), got {p}"
            ));
        }
        let d = self.lane_change_duration;
        if !(d >= 0.0 && d.is_finite()) {
            return Err(format!(
                "config key `lane_change_duration` must be seconds >= 0 (0: the engine's default), got {d}"
            ));
        }
        Ok(models)
    }
}

/// True when a model reference is a path (absolute, or relative to the current folder), not a
/// bundled model's name.
pub fn is_path(reference: &str) -> bool {
    reference.contains('/') || reference.ends_with(".onnx")
}

/// The file a model reference means: a path as it is (relative paths from the current
/// folder), a name as `models/NAME.onnx` in the folder of the plugin's library.
pub fn resolve(key: &str, reference: &str) -> Result<PathBuf, String> {
    if is_path(reference) {
        let path = PathBuf::from(reference);
        if !path.is_file() {
            let cwd = std::env::current_dir()
                .map(|d| d.display().to_string())
                .unwrap_or_else(|_| "?".into());
            return Err(format!(
                "config key `{key}`: model file {reference} does not exist (a relative path is \
                 taken from the folder laneplay runs in, {cwd}, not the scenario's: a plugin is \
                 not told where the scenario is); give an absolute path or run from its folder"
            ));
        }
        return Ok(path);
    }
    let candidates: Vec<PathBuf> = bundled_places()
        .iter()
        .map(|dir| bundled_model(dir, reference))
        .collect();
    if let Some(path) = candidates.iter().find(|p| p.is_file()) {
        return Ok(path.clone());
    }
    let looked: Vec<String> = candidates.iter().map(|p| p.display().to_string()).collect();
    Err(format!(
        "config key `{key}`: bundled model `{reference}` not found: looked for {} (a name \
         without `/` or `.onnx` is a bundled model); put the file there, or give a path \
         (absolute, or relative to the folder laneplay runs in)",
        looked.join(" and ")
    ))
}

/// The folders bundled models are looked for in, in order: `models/` beside the plugin's own
/// library (an installed plugin carries its models there), then the `models/` folder of this
/// crate's source, where the repository keeps them (training/README.md), so a plugin built in
/// a clone finds them with nothing copied.
pub fn bundled_places() -> Vec<PathBuf> {
    let mut places: Vec<PathBuf> = library_dir().into_iter().collect();
    places.push(PathBuf::from(env!("CARGO_MANIFEST_DIR")));
    places
}

/// Where a bundled model named `name` is, beside the plugin library in `dir`.
pub fn bundled_model(dir: &Path, name: &str) -> PathBuf {
    dir.join("models").join(format!("{name}.onnx"))
}

/// The folder of the shared library this code is in (the plugin's `.so`; in a test binary,
/// the binary's folder).
#[allow(unsafe_code)]
pub fn library_dir() -> Option<PathBuf> {
    // SAFETY: Dl_info is plain data for which all zeros is valid; dladdr only writes it.
    let mut info: libc::Dl_info = unsafe { std::mem::zeroed() };
    let here = library_dir as *const c_void;
    // SAFETY: `here` is an address inside this library, `info` a valid place to write.
    if unsafe { libc::dladdr(here, &mut info) } == 0 || info.dli_fname.is_null() {
        return None;
    }
    // SAFETY: dladdr gives a NUL-terminated path that lives as long as the library is loaded,
    // which the host keeps for the process.
    let file = unsafe { CStr::from_ptr(info.dli_fname) };
    let path = Path::new(OsStr::from_bytes(file.to_bytes()));
    let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    path.parent().map(Path::to_path_buf)
}
