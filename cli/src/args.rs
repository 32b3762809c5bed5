//! Argument values more than one subcommand takes, parsed once.

use std::path::PathBuf;

/// `--plugin NAME=PATH`: map a plugin name used in a scenario to a shared library.
pub fn plugin_override(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((name, path)) if !name.is_empty() && !path.is_empty() => {
            Ok((name.to_string(), PathBuf::from(path)))
        }
        _ => Err(format!("expected NAME=PATH (e.g. idm=./libmy_idm.so), got `{s}`")),
    }
}

/// `--tolerance X`: an absolute tolerance on float fields, a finite number >= 0.
pub fn tolerance(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("expected a finite number >= 0 (e.g. 1e-9), got `{s}`")),
    }
}

/// `--decide-timeout SECONDS`: a finite number >= 0.
pub fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("expected a number of seconds >= 0 (e.g. 5), got `{s}`")),
    }
}

/// What a subcommand ends with: an exit code, or the error to print (exit 1).
pub type Outcome = Result<std::process::ExitCode, String>;
