//! Shared helpers for the end-to-end tests: where the built binary and bundled plugins are,
//! a scratch folder per test, compiling C fixtures with the system C compiler, and running
//! `laneplay` as a user would.
//!
//! The tests need the workspace built first (`cargo build --workspace`, which the README's test
//! command does): they run the real `laneplay` binary and load the real plugin `.so` files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// target/<profile>, found from the test binary's own path (target/<profile>/deps/...).
pub fn target_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let deps = exe.parent().expect("deps folder");
    deps.parent().expect("profile folder").to_path_buf()
}

pub fn laneplay_bin() -> PathBuf {
    let p = target_dir().join("laneplay");
    assert!(
        p.is_file(),
        "{} is missing: build the workspace first (`cargo build --workspace`)",
        p.display()
    );
    p
}

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A fresh scratch folder for one test.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("laneplay-e2e-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).expect("create scratch dir");
    dir
}

/// Run `laneplay ARGS...` in `cwd`.
pub fn laneplay(cwd: &Path, args: &[&str]) -> Output {
    Command::new(laneplay_bin())
        .args(args)
        .current_dir(cwd)
        .output()
        .expect("run laneplay")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// Compile a C source into a shared library with the system compiler (`$CC`, else `cc`).
pub fn compile_c_plugin(source: &Path, out: &Path, extra: &[&str]) {
    let cc = std::env::var("CC").unwrap_or_else(|_| "cc".into());
    let include = repo_root().join("plugins/abi/include");
    let status = Command::new(&cc)
        .args([
            "-std=c99",
            "-Wall",
            "-Wextra",
            "-Werror",
            "-O2",
            "-fPIC",
            "-shared",
            "-fvisibility=hidden",
        ])
        .arg("-I")
        .arg(&include)
        .args(extra)
        .arg(source)
        .arg("-o")
        .arg(out)
        .status()
        .unwrap_or_else(|e| panic!("cannot run the C compiler `{cc}`: {e}"));
    assert!(status.success(), "{cc} failed on {}", source.display());
}

/// The C example plugin of plugins/examples, built into `dir`.
pub fn build_lane_keeper(dir: &Path) -> PathBuf {
    let out = dir.join("liblane_keeper.so");
    compile_c_plugin(&repo_root().join("plugins/examples/lane_keeper.c"), &out, &[]);
    out
}

/// The misbehaving fixture plugin (tests/fixtures/bad_plugin.c), built into `dir`.
pub fn build_bad_plugin(dir: &Path) -> PathBuf {
    let out = dir.join("libbad_plugin.so");
    compile_c_plugin(&repo_root().join("tests/fixtures/bad_plugin.c"), &out, &[]);
    out
}

/// A scenario text: the demo's road with the given `[[vehicle]]`/`[[prop]]` tables appended.
pub fn scenario_with(duration: f64, vehicles: &str) -> String {
    format!(
        "name = \"e2e\"\nduration = {duration}\nseed = 7\n[road]\nlanes = 3\nlength = 2000.0\n\n{vehicles}"
    )
}
