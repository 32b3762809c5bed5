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
