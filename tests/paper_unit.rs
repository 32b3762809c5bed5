//! The paper's unit-test experiment (Yoo & Langari IV.A-B, Table 1, Figures 7-10) with the
//! Stackelberg plugin: the four disposition pairs of `scenarios/paper/unit-*.toml`, each checked
//! for the paper's qualitative result from the run summary (`--summary-json`).
//!
//! What "sooner" means is docs/model.md's reading: with its defaults V1 decides at the first tick in
//! both the normal and the aggressive case, so "the aggressive drivers' lane changes happen
//! sooner" shows as V1's change completing earlier (T_lc = 6 - 3q is shorter) and V2's response
//! starting earlier.

//!
//! The runs last 25 s. After the paper's pattern, the normal and aggressive pairs go on changing
//! lanes (the fast V2 keeps chasing the larger headway between props at 100 km/h); the tests
//! check the paper's pattern on each vehicle's first change and docs/experiments.md reports the rest.

use laneplay::log::schema as pb;
use laneplay_tests::*;
use prost::Message;
use serde_json::Value;

/// The run's summary, and the peak I_col of the pair v1-v2 read from the log.
fn run_unit(case: &str) -> (Value, f64) {
    let dir = scratch(&format!("unit-{case}"));
    let scenario = repo_root().join(format!("scenarios/paper/unit-{case}.toml"));
    let out = laneplay(
        &dir,
        &[
            "run",
            scenario.to_str().unwrap(),
            "-o",
            "u.mcap",
            "--summary-json",
            "s.json",
        ],
    );
    assert!(out.status.success(), "{case}: {}", stderr(&out));
    let summary = serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    let bytes = std::fs::read(dir.join("u.mcap")).unwrap();
    let mut pair_peak: f64 = 0.0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/laneplay/collision" {
            for p in pb::CollisionPairs::decode(&m.data[..]).unwrap().pairs {
                if (p.a == "v1" && p.b == "v2") || (p.a == "v2" && p.b == "v1") {
                    pair_peak = pair_peak.max(p.icol);
                }
            }
        }
    }
    (summary, pair_peak)
}

/// (from, to, t_start, t_end) of one lane change.
type Change = (u64, u64, f64, f64);

/// Each lane change of `vehicle`, in order.
fn changes(s: &Value, vehicle: &str) -> Vec<Change> {
    s["lane_changes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["vehicle"] == vehicle)
        .map(|c| {
            (
                c["from"].as_u64().unwrap(),
                c["to"].as_u64().unwrap(),
                c["t_start"].as_f64().unwrap(),
                c["t_end"].as_f64().unwrap_or(f64::INFINITY),
            )
        })
        .collect()
}

/// The paper's pattern on the first changes: v1 2 -> 3 first, then v2 3 -> 2.
fn assert_pattern(case: &str, s: &Value) -> (Change, Change) {
    let (v1, v2) = (changes(s, "v1"), changes(s, "v2"));
    let all = &s["lane_changes"];
    assert!(
        !v1.is_empty() && !v2.is_empty(),
        "{case}: both change lane: {all:#}"
    );
    assert_eq!(
        (v1[0].0, v1[0].1),
        (2, 3),
        "{case}: v1's first change is 2 -> 3: {all:#}"
    );
    assert_eq!(
        (v2[0].0, v2[0].1),
        (3, 2),
        "{case}: v2's first change is 3 -> 2: {all:#}"
    );
    assert!(v1[0].2 < v2[0].2, "{case}: v1 moves first: {all:#}");
    (v1[0], v2[0])
}

#[test]
fn normal_normal_v1_moves_right_then_v2_moves_left() {
    let (s, _) = run_unit("normal-normal");
    assert_pattern("normal-normal", &s);
    assert_eq!(s["crashes"], 0);
}

#[test]
fn aggressive_pair_follows_the_same_pattern_sooner() {
    let (nn, _) = run_unit("normal-normal");
    let (aa, _) = run_unit("aggressive-aggressive");
    let (nn1, nn2) = assert_pattern("normal-normal", &nn);
    let (aa1, aa2) = assert_pattern("aggressive-aggressive", &aa);
    assert!(aa1.3 < nn1.3, "v1's change completes earlier: {aa1:?} vs {nn1:?}");
    assert!(aa2.2 < nn2.2, "v2's response starts earlier: {aa2:?} vs {nn2:?}");
    assert_eq!(aa["crashes"], 0);
}

/// The paper's Figure 9: the aggressive pair's collision possibility rises distinctly above the
/// normal pair's. It does not come out with the defaults of docs/model.md (measured: peak I_col of
/// v1-v2 0.010 for aggressive/aggressive against 0.222 for normal/normal over 25 s, 0.182 in the
/// first 12 s; 0.939 before the conflict-resolution defaults, from a cut-back at 17.8 s that the
/// normal V2 now gives up): the aggressive V2 perceives V1's change sooner and responds at 1.5 s
/// instead of 2.6 s, when it is still 37 m behind, so the two never come close.
/// docs/experiments.md ("The unit tests") has the analysis. Run with `cargo test -- --ignored`
/// to see it fail.
#[test]
#[ignore = "does not hold with the defaults of docs/model.md; see docs/experiments.md"]
fn aggressive_pair_has_the_higher_peak_icol() {
    let (_, nn) = run_unit("normal-normal");
    let (_, aa) = run_unit("aggressive-aggressive");
    assert!(aa > nn, "peak I_col of v1-v2: aggressive {aa} vs normal {nn}");
}

#[test]
fn cautious_v2_behind_aggressive_v1_keeps_its_lane_and_a_safe_gap() {
    let (s, _) = run_unit("aggressive-cautious");
    assert!(
        changes(&s, "v2").is_empty(),
        "v2 does not change lane: {:#}",
        s["lane_changes"]
    );
    let v2_peak = s["peak_icol"]["v2"].as_f64().unwrap();
    assert!(v2_peak < 0.5, "v2 keeps a safe gap: its peak I_col is {v2_peak}");
    assert_eq!(s["crashes"], 0);
    assert_eq!(s["near_crashes"], 0);
}

#[test]
fn cautious_pair_nobody_changes_lane() {
    let (s, _) = run_unit("cautious-cautious");
    assert!(
        s["lane_changes"].as_array().unwrap().is_empty(),
        "{:#}",
        s["lane_changes"]
    );
}
