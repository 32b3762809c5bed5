//! `laneplay plugins`: the bundled plugins (or the given files) with their ABI version, id and
//! version, each loaded as a run would load it.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use laneplay::plugin;

use crate::args::Outcome;

#[derive(Args)]
pub struct PluginsArgs {
    paths: Vec<PathBuf>,
}

pub fn execute(args: PluginsArgs) -> Outcome {
    let paths = if args.paths.is_empty() {
        bundled_plugins()
    } else {
        args.paths
    };
    if paths.is_empty() {
        return Err(format!(
            "no bundled plugins found in {}\n  help: build them with `cargo build --release`",
            plugin::bundled_search_dirs()
                .iter()
                .map(|d| d.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    outln!("{:<10} {:<5} {:<36} {:<9} path", "name", "abi", "id", "version");
    let mut failed = Vec::new();
    for p in paths {
        match plugin::load(&p) {
            Ok(l) => {
                let m = &l.meta;
                outln!(
                    "{:<10} {:<5} {:<36} {:<9} {}",
                    bundled_name(&p).unwrap_or("-"),
                    format!("{}.{}", m.abi_major, m.abi_minor),
                    m.id,
                    m.version,
                    p.display()
                );
                if !m.description.is_empty() {
                    outln!("           {}", m.description);
                }
                if let Some(t) = &m.trace {
                    outln!(
                        "           traces on {} ({}, {} messages)",
                        t.topic,
                        t.schema_name,
                        t.message_encoding
                    );
                }
            }
            Err(e) => failed.push(e.to_string()),
        }
    }
    if failed.is_empty() {
        Ok(ExitCode::SUCCESS)
    } else {
        Err(failed.join("\n"))
    }
}

/// `idm` for `liblaneplay_idm.so`.
fn bundled_name(p: &Path) -> Option<&str> {
    p.file_name()?
        .to_str()?
        .strip_prefix("liblaneplay_")?
        .strip_suffix(".so")
}

/// Every `liblaneplay_*.so` in the bundled search folders, first folder first.
fn bundled_plugins() -> Vec<PathBuf> {
    let mut found: BTreeMap<String, PathBuf> = BTreeMap::new();
    for dir in plugin::bundled_search_dirs() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        paths.sort();
        for p in paths {
            if let Some(name) = bundled_name(&p) {
                found.entry(name.to_string()).or_insert(p);
            }
        }
    }
    found.into_values().collect()
}
