//! Scenarios made in code rather than read from a file: the long road of `laneplay bench`, also
//! used by the tests that need many vehicles (the allocation-free step, the memory bound of a
//! logged run). Each function returns scenario text, so the result goes through the same
//! parser and validation as a file and a log attaches it like any other scenario.

use std::fmt::Write as _;

/// `n` IDM vehicles spread over 3 lanes, 50 m apart in each lane (above IDM's equilibrium gap
/// of 39.5 m at 25 m/s, so the road starts in steady traffic), with desired speeds in a fixed
/// 24-30 m/s pattern so drivers interact; `seconds` long.
pub fn highway(n: usize, seconds: f64) -> String {
    highway_with(n, seconds, "idm", None)
}

/// The same road driven by `plugin`, with dispositions cycling through 0, 0.25 .. 1 so a
/// game-theoretic model meets every kind of driver. `config`, when given, is the inside of the
/// TOML inline table every vehicle gets as `config = { ... }` (e.g. `model = "bc"`).
pub fn highway_with(n: usize, seconds: f64, plugin: &str, config: Option<&str>) -> String {
    let per_lane = n.div_ceil(3);
    let length = per_lane as f64 * 50.0 + 100.0 + seconds * 40.0;
    let mut s = String::new();
    let _ = writeln!(
        s,
        "name = \"bench-{n}\"\nduration = {seconds}\nseed = 1\n[road]\nlanes = 3\nlength = {length}\n"
    );
    for i in 0..n {
        let lane = i % 3 + 1;
        let x = 50.0 + (i / 3) as f64 * 50.0;
        let desired = 24.0 + (i * 7 % 13) as f64 * 0.5;
        let q = (i % 5) as f64 * 0.25;
        let _ = writeln!(
            s,
            "[[vehicle]]\nid = \"v{i}\"\nlane = {lane}\nx = {x}\nspeed = 25.0\ndesired_speed = {desired}\nq = {q}\nplugin = \"{plugin}\""
        );
        if let Some(config) = config {
            let _ = writeln!(s, "config = {{ {config} }}");
        }
        s.push('\n');
    }
    s
}
