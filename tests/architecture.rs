//! The layout ARCHITECTURE.md describes holds in the source: every library module uses only the
//! layers above it in the page's layer table, no module of any crate forms an import loop with
//! another, every source file opens with a module doc, imports come in one order (std, external
//! crates, our own), and no file grows past about 800 lines unless the page lists it.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use laneplay_tests::repo_root;

/// Files longer than this must be listed in ARCHITECTURE.md as one cohesive thing.
const MAX_LINES: usize = 800;

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let mut entries: Vec<PathBuf> = std::fs::read_dir(&d)
            .unwrap_or_else(|e| panic!("{}: {e}", d.display()))
            .map(|e| e.expect("dir entry").path())
            .collect();
        entries.sort();
        for p in entries {
            if p.is_dir() {
                stack.push(p);
            } else if p.extension().is_some_and(|x| x == "rs") {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// The source with comments and string literals blanked out, so only code is searched.
fn code_of(text: &str) -> String {
    let b = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if b[i] == b'\'' && (b.get(i + 2) == Some(&b'\'') || b.get(i + 1) == Some(&b'\\')) {
            // A char literal such as '"' or '\'': skipped whole, so its quote opens no string.
            let close = if b[i + 1] == b'\\' {
                b[i + 3..]
                    .iter()
                    .position(|&c| c == b'\'')
                    .map_or(b.len(), |k| i + 4 + k)
            } else {
                i + 3
            };
            out.push_str("' '");
            i = close;
        } else if b[i] == b'"' {
            // A raw string r"..." or r#"..."# is blanked the same way: up to its closing quote.
            let hashes = {
                let mut k = 0;
                while i > k && b[i - 1 - k] == b'#' {
                    k += 1;
                }
                if i > k && b[i - 1 - k] == b'r' {
                    k
                } else {
                    usize::MAX
                }
            };
            i += 1;
            while i < b.len() {
                if hashes == usize::MAX && b[i] == b'\\' {
                    i += 2;
                    continue;
                }
                if b[i] == b'"' {
                    let n = if hashes == usize::MAX { 0 } else { hashes };
                    if b[i + 1..].iter().take(n).all(|&c| c == b'#') {
                        i += 1 + n;
                        break;
                    }
                }
                if b[i] == b'\n' {
                    out.push('\n');
                }
                i += 1;
            }
            out.push_str("\"\"");
        } else {
            out.push(b[i] as char);
            i += 1;
        }
    }
    out
}

/// Every `prefix::name` path in `code`: the names that follow `prefix::`.
fn paths_after<'a>(code: &'a str, prefix: &str) -> Vec<&'a str> {
    let mut out = Vec::new();
    let pat = format!("{prefix}::");
    let mut rest = code;
    while let Some(k) = rest.find(&pat) {
        let before = rest[..k].chars().next_back();
        rest = &rest[k + pat.len()..];
        if before.is_some_and(|c| c.is_alphanumeric() || c == '_' || c == ':') {
            continue;
        }
        let end = rest
            .find(|c: char| !(c.is_alphanumeric() || c == '_'))
            .unwrap_or(rest.len());
        out.push(&rest[..end]);
    }
    out
}

/// The top-level module a file of `src` belongs to (`world` for src/world/road.rs), None for
/// the crate root.
fn top_module(src: &Path, file: &Path) -> Option<String> {
    let rel = file.strip_prefix(src).expect("file under src");
    let first = rel.components().next()?.as_os_str().to_str()?.to_string();
    match first.strip_suffix(".rs") {
        Some("lib" | "main") => None,
        Some(m) => Some(m.to_string()),
        None => Some(first),
    }
}

/// module -> layer, from ARCHITECTURE.md's layer table.
fn layers() -> BTreeMap<String, u32> {
    let page = std::fs::read_to_string(repo_root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let section = page
        .split("\n## Layers")
        .nth(1)
        .expect("ARCHITECTURE.md has a `## Layers` section");
    let mut out = BTreeMap::new();
    for line in section.lines().take_while(|l| !l.starts_with("## ")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let (Some(layer), Some(modules)) = (cells.get(1), cells.get(2)) else {
            continue;
        };
        let Ok(layer) = layer.parse::<u32>() else { continue };
        for m in modules.split('`').skip(1).step_by(2) {
            out.insert(m.to_string(), layer);
        }
    }
    assert!(!out.is_empty(), "no rows in ARCHITECTURE.md's layer table");
    out
}

/// A loop in `graph`, as the path that closes it.
fn find_cycle(graph: &BTreeMap<String, BTreeSet<String>>) -> Option<Vec<String>> {
    fn visit(
        n: &str,
        graph: &BTreeMap<String, BTreeSet<String>>,
        state: &mut BTreeMap<String, u8>,
        path: &mut Vec<String>,
    ) -> Option<Vec<String>> {
        match state.get(n) {
            Some(2) => return None,
            Some(1) => {
                let start = path.iter().position(|p| p == n).unwrap_or(0);
                let mut cycle = path[start..].to_vec();
                cycle.push(n.to_string());
                return Some(cycle);
            }
            _ => {}
        }
        state.insert(n.to_string(), 1);
        path.push(n.to_string());
        for m in graph.get(n).into_iter().flatten() {
            if let Some(c) = visit(m, graph, state, path) {
                return Some(c);
            }
        }
        path.pop();
        state.insert(n.to_string(), 2);
        None
    }
    let mut state = BTreeMap::new();
    for n in graph.keys() {
        if let Some(c) = visit(n, graph, &mut state, &mut Vec::new()) {
            return Some(c);
        }
    }
    None
}

/// Within each folder module of `src`, the graph of its files' `super::sibling` uses.
fn sibling_graphs(src: &Path) -> BTreeMap<PathBuf, BTreeMap<String, BTreeSet<String>>> {
    let mut out: BTreeMap<PathBuf, BTreeMap<String, BTreeSet<String>>> = BTreeMap::new();
    for file in rust_files(src) {
        let dir = file.parent().expect("parent").to_path_buf();
        let stem = file.file_stem().and_then(|s| s.to_str()).unwrap_or_default();
        if dir == src || stem == "mod" {
            continue;
        }
        let siblings: BTreeSet<String> = std::fs::read_dir(&dir)
            .expect("read dir")
            .filter_map(|e| e.ok())
            .filter_map(|e| {
                let p = e.path();
                let name = p.file_stem()?.to_str()?.to_string();
                (p.extension().is_some_and(|x| x == "rs") && name != "mod").then_some(name)
            })
            .collect();
        let code = code_of(&std::fs::read_to_string(&file).expect("read"));
        let uses: BTreeSet<String> = paths_after(&code, "super")
            .into_iter()
            .filter(|m| siblings.contains(*m) && *m != stem)
            .map(String::from)
            .collect();
        out.entry(dir).or_default().insert(stem.to_string(), uses);
    }
    out
}

#[test]
fn library_modules_use_only_the_layers_above_them() {
    let layers = layers();
    let src = repo_root().join("engine/src");
    let mut problems = Vec::new();
    let mut seen = BTreeSet::new();
    for file in rust_files(&src) {
        // engine/src/bin holds binaries (laneplay-plugin-host), which use the library from
        // outside, as `laneplay::`.
        if file.starts_with(src.join("bin")) {
            continue;
        }
        let Some(module) = top_module(&src, &file) else {
            continue;
        };
        seen.insert(module.clone());
        let Some(&own) = layers.get(&module) else {
            problems.push(format!(
                "engine/src/{module} is not in ARCHITECTURE.md's layer table"
            ));
            continue;
        };
        let code = code_of(&std::fs::read_to_string(&file).expect("read"));
        for used in paths_after(&code, "crate").into_iter().collect::<BTreeSet<_>>() {
            if used == module || used.chars().next().is_some_and(char::is_uppercase) {
                continue;
            }
            match layers.get(used) {
                Some(&l) if l < own => {}
                Some(&l) => problems.push(format!(
                    "{}: `{module}` (layer {own}) uses `{used}` (layer {l})",
                    file.strip_prefix(repo_root()).unwrap_or(&file).display()
                )),
                None => problems.push(format!(
                    "{}: uses `crate::{used}`, which is not in the layer table",
                    file.display()
                )),
            }
        }
    }
    for m in layers.keys() {
        if !seen.contains(m) {
            problems.push(format!(
                "ARCHITECTURE.md lists `{m}`, which engine/src does not have"
            ));
        }
    }
    assert!(problems.is_empty(), "{}", problems.join("\n"));
}

#[test]
fn no_module_forms_an_import_loop() {
    let root = repo_root();
    let mut problems = Vec::new();
    // The command line's top-level modules.
    let cli = root.join("cli/src");
    let mut graph: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
    for file in rust_files(&cli) {
        let Some(module) = top_module(&cli, &file) else {
            continue;
        };
        let code = code_of(&std::fs::read_to_string(&file).expect("read"));
        let entry = graph.entry(module.clone()).or_default();
        for used in paths_after(&code, "crate") {
            if used != module {
                entry.insert(used.to_string());
            }
        }
    }
    if let Some(c) = find_cycle(&graph) {
        problems.push(format!("cli/src: {}", c.join(" -> ")));
    }
    // The files of every folder module of every crate.
    for src in [
        "engine/src",
        "cli/src",
        "plugins/abi/src",
        "plugins/features/src",
        "plugins/idm/src",
        "plugins/stackelberg/src",
        "plugins/onnx/src",
    ] {
        for (dir, g) in sibling_graphs(&root.join(src)) {
            if let Some(c) = find_cycle(&g) {
                let d = dir.strip_prefix(&root).unwrap_or(&dir).display().to_string();
                problems.push(format!("{d}: {}", c.join(" -> ")));
            }
        }
    }
    assert!(problems.is_empty(), "import loops:\n{}", problems.join("\n"));
}

fn source_dirs() -> Vec<PathBuf> {
    let root = repo_root();
    [
        "engine/src",
        "cli/src",
        "plugins/abi/src",
        "plugins/features/src",
        "plugins/idm/src",
        "plugins/stackelberg/src",
        "plugins/onnx/src",
        "python/src",
    ]
    .iter()
    .map(|d| root.join(d))
    .collect()
}

#[test]
fn every_module_opens_with_why_it_exists() {
    let mut missing = Vec::new();
    for file in source_dirs().iter().flat_map(|d| rust_files(d)) {
        let text = std::fs::read_to_string(&file).expect("read");
        let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or_default();
        // Generated code included from OUT_DIR documents itself in the including module.
        if !first.starts_with("//!") {
            missing.push(
                file.strip_prefix(repo_root())
                    .unwrap_or(&file)
                    .display()
                    .to_string(),
            );
        }
    }
    assert!(
        missing.is_empty(),
        "files without a module doc (`//!`):\n{}",
        missing.join("\n")
    );
}

#[test]
fn no_file_is_longer_than_the_page_allows() {
    let page = std::fs::read_to_string(repo_root().join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let allowed: BTreeSet<&str> = page
        .lines()
        .filter_map(|l| l.strip_prefix("<!-- long files:"))
        .flat_map(|l| l.trim_end_matches("-->").split_whitespace())
        .filter(|f| *f != "none")
        .collect();
    let mut long = Vec::new();
    for file in source_dirs().iter().flat_map(|d| rust_files(d)) {
        let rel = file
            .strip_prefix(repo_root())
            .unwrap_or(&file)
            .display()
            .to_string();
        let n = std::fs::read_to_string(&file).expect("read").lines().count();
        if n > MAX_LINES && !allowed.contains(rel.as_str()) {
            long.push(format!("{rel}: {n} lines"));
        }
    }
    assert!(
        long.is_empty(),
        "files over {MAX_LINES} lines (split them, or list them in ARCHITECTURE.md with the reason):\n{}",
        long.join("\n")
    );
}

#[test]
fn imports_come_std_then_external_then_our_own() {
    let mut problems = Vec::new();
    for file in source_dirs().iter().flat_map(|d| rust_files(d)) {
        let text = std::fs::read_to_string(&file).expect("read");
        let local_mods: BTreeSet<&str> = text
            .lines()
            .filter_map(|l| l.strip_prefix("pub mod ").or(l.strip_prefix("mod ")))
            .filter_map(|l| l.strip_suffix(';'))
            .collect();
        let group = |path: &str| -> u8 {
            let first = path
                .split("::")
                .next()
                .unwrap_or_default()
                .trim_start_matches('{');
            match first {
                "std" | "core" | "alloc" => 0,
                "crate" | "super" | "self" => 2,
                m if local_mods.contains(m) => 2,
                _ => 1,
            }
        };
        let mut last = 0;
        for line in text.lines() {
            // Only the file's own imports: those of a `mod tests` block are indented.
            let Some(path) = line.strip_prefix("use ").or(line.strip_prefix("pub use ")) else {
                continue;
            };
            let g = group(path);
            if g < last {
                problems.push(format!(
                    "{}: `{line}` comes after an import of a later group",
                    file.strip_prefix(repo_root()).unwrap_or(&file).display()
                ));
            }
            last = last.max(g);
        }
    }
    assert!(
        problems.is_empty(),
        "imports must come std, then external crates, then our own:\n{}",
        problems.join("\n")
    );
}

/// The checks above find what they look for: paths in code but not in comments or strings,
/// and a loop in a graph.
#[test]
fn the_checks_find_what_they_look_for() {
    let code = code_of(
        "use crate::sim::World; // crate::log is only mentioned\nlet s = \"crate::replay\"; let c = '\"'; x::crate::no;\nuse crate::world;\n",
    );
    assert_eq!(paths_after(&code, "crate"), ["sim", "world"]);
    let graph = |edges: &[(&str, &str)]| {
        let mut g: BTreeMap<String, BTreeSet<String>> = BTreeMap::new();
        for (a, b) in edges {
            g.entry(a.to_string()).or_default().insert(b.to_string());
            g.entry(b.to_string()).or_default();
        }
        g
    };
    assert_eq!(find_cycle(&graph(&[("a", "b"), ("b", "c")])), None);
    let cycle = find_cycle(&graph(&[("a", "b"), ("b", "c"), ("c", "a")])).expect("a loop");
    assert_eq!(cycle.first(), cycle.last());
    assert_eq!(cycle.len(), 4);
    assert_eq!(
        top_module(Path::new("src"), Path::new("src/world/road.rs")),
        Some("world".into())
    );
    assert_eq!(
        top_module(Path::new("src"), Path::new("src/clock.rs")),
        Some("clock".into())
    );
    assert_eq!(top_module(Path::new("src"), Path::new("src/lib.rs")), None);
}
