//! Same scenario + same seed + same binaries = byte-identical MCAP (ARCHITECTURE.md, "Determinism").

use laneplay_tests::*;

#[test]
fn same_run_twice_gives_identical_bytes() {
    let dir = scratch("determinism");
    for name in ["a.mcap", "b.mcap"] {
        let out = laneplay(&dir, &["run", "-o", name]);
        assert!(out.status.success(), "{}", stderr(&out));
    }
    let a = std::fs::read(dir.join("a.mcap")).unwrap();
    let b = std::fs::read(dir.join("b.mcap")).unwrap();
    assert!(a.len() > 10_000, "log too small: {} bytes", a.len());
    if a != b {
        let first = a
            .iter()
            .zip(&b)
            .position(|(x, y)| x != y)
            .unwrap_or(a.len().min(b.len()));
        panic!("logs differ at byte {first} (sizes {} and {})", a.len(), b.len());
    }
}

#[test]
fn another_seed_is_recorded_as_such() {
    // The demo has no randomness yet (IDM is deterministic, perception noise arrives with the
    // Stackelberg model), so only the metadata differs; this guards that the seed is honoured.
    let dir = scratch("seed");
    let out = laneplay(&dir, &["run", "-o", "s2.mcap", "--seed", "2"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let o = laneplay(&dir, &["inspect", "s2.mcap"]);
    assert!(stdout(&o).contains("seed = 2"), "{}", stdout(&o));
}

/// Enough vehicles that every stage of the step runs in parallel chunks (`sim::parallel`):
/// mixed traffic with perception noise, lane changes and a prop that changes lane.
const PARALLEL_TRAFFIC: &str = r#"
name = "parallel-traffic"
duration = 3.0
seed = 7
[road]
lanes = 3
length = 10000.0
[traffic]
density = 600
groups = 1000
spawn_speed = { uniform = ["90 km/h", "130 km/h"] }
[[traffic.population]]
share = 0.4
plugin = "stackelberg"
q = 0.5
[[traffic.population]]
share = 0.3
plugin = "idm"
[[traffic.population]]
share = 0.3
plugin = "stackelberg"
q = 1.0
[[prop]]
id = "slow"
lane = 2
x = 5000.0
speed = 20.0
lane_changes = [{ at = 1.0, to = 1, duration = 1.5 }]
"#;

#[test]
fn any_thread_count_gives_the_bytes_of_one_thread() {
    let dir = scratch("threads");
    std::fs::write(dir.join("traffic.toml"), PARALLEL_TRAFFIC).unwrap();
    let mut logs = Vec::new();
    for threads in ["1", "2", "3"] {
        let name = format!("t{threads}.mcap");
        let out = laneplay(&dir, &["run", "traffic.toml", "--threads", threads, "-o", &name]);
        assert!(out.status.success(), "--threads {threads}: {}", stderr(&out));
        logs.push(std::fs::read(dir.join(&name)).unwrap());
    }
    assert!(logs[0].len() > 100_000, "log too small: {} bytes", logs[0].len());
    for (k, log) in logs.iter().enumerate().skip(1) {
        assert!(
            *log == logs[0],
            "the log on {} threads differs from the one-thread log (sizes {} and {})",
            k + 1,
            log.len(),
            logs[0].len()
        );
    }
    // Big enough to run in parallel chunks (`sim::parallel::MIN_PARALLEL` is 256).
    let o = laneplay(&dir, &["inspect", "t2.mcap"]);
    let vehicles: usize = stdout(&o)
        .lines()
        .find_map(|l| l.trim().strip_prefix("vehicles = "))
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(vehicles > 256, "{vehicles} vehicles at the start: {}", stdout(&o));
}

#[test]
fn a_thread_count_that_is_no_count_is_a_usage_error() {
    let dir = scratch("threads-usage");
    for bad in ["0", "two", "100000"] {
        let out = laneplay(&dir, &["run", "--no-log", "--threads", bad]);
        assert_eq!(out.status.code(), Some(2), "--threads {bad}: {}", stderr(&out));
        assert!(
            stderr(&out).contains("is not a thread count: give a whole number from 1 to 1024"),
            "--threads {bad}: {}",
            stderr(&out)
        );
    }
}
