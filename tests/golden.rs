//! Golden logs: small logs of bundled scenarios (6 s each, the 18-vehicle traffic run 3 s;
//! under 500 KB) kept in tests/golden/.
//! Each is replayed and must show no divergence, so any change to physics, perception, control or
//! a bundled plugin that changes behaviour fails here with `laneplay replay`'s first-divergence
//! report. When a change is meant, re-bless them (docs/replay.md, "Golden logs"):
//!
//!     cargo build --workspace && LANEPLAY_BLESS=1 cargo test -p laneplay-tests --test golden
//!
//! Only the messages are compared: a golden log blessed by another build of the same plugins
//! replays with a sha256 notice, not a failure.

use laneplay_tests::*;

/// (golden file, scenario relative to the repo root or "" for the bundled demo, seconds).
const GOLDEN: &[(&str, &str, &str)] = &[
    ("demo.mcap", "", "6"),
    (
        "unit-normal-normal.mcap",
        "scenarios/paper/unit-normal-normal.toml",
        "6",
    ),
    (
        "traffic-section.mcap",
        "scenarios/paper/traffic-section.toml",
        "3",
    ),
];

#[test]
fn golden_logs_replay_without_divergence() {
    let root = repo_root();
    let dir = root.join("tests/golden");
    if std::env::var_os("LANEPLAY_BLESS").is_some() {
        for (file, scenario, seconds) in GOLDEN {
            let out = dir.join(file);
            let mut args = vec!["run"];
            if !scenario.is_empty() {
                args.push(scenario);
            }
            args.extend(["--duration", seconds, "-o", out.to_str().unwrap()]);
            let o = laneplay(&root, &args);
            assert!(o.status.success(), "blessing {file}: {}", stderr(&o));
            eprintln!("blessed tests/golden/{file}");
        }
    }
    for (file, _, _) in GOLDEN {
        let path = dir.join(file);
        let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
        assert!(
            size > 0 && size < 500_000,
            "tests/golden/{file}: {size} bytes (must exist and stay under 500 KB)"
        );
        let o = laneplay(&root, &["replay", path.to_str().unwrap()]);
        assert!(
            o.status.success(),
            "tests/golden/{file} diverges from this build:\n{}{}\nif the change is meant, re-bless: LANEPLAY_BLESS=1 cargo test -p laneplay-tests --test golden",
            stdout(&o),
            stderr(&o)
        );
        assert!(stdout(&o).contains("the logs agree"), "{}", stdout(&o));
    }
}
