//! How the engine answers a conflict once a lane change has begun (docs/model.md, "Deviations
//! and open choices"), each mechanism on a hand-built scenario, with and without its switch.

use laneplay::log::format::topic;
use laneplay::log::read::LogFile;
use laneplay::log::schema as pb;
use laneplay_tests::*;
use prost::Message as _;

/// A lane keeper (the C example, which commands its desired speed and so is driven by the
/// engine's controllers) at 30 m/s in lane 2, and a prop at 20 m/s in lane 1, 25 m ahead, that
/// cuts in at 0.5 s over 2 s. Perception is exact, so only the engine's response is tested.
fn cut_in(emergency_braking: bool) -> String {
    format!(
        "duration = 6.0\n[control]\nemergency_braking = {emergency_braking}\n[road]\nlength = 500.0\n\
         [perception]\nnoise = false\n\
         [[vehicle]]\nid = \"v1\"\nlane = 2\nx = 100.0\nspeed = 30.0\nplugin = \"./liblane_keeper.so\"\n\
         [[prop]]\nid = \"p1\"\nlane = 1\nx = 125.0\nspeed = 20.0\n\
         lane_changes = [{{ at = 0.5, to = 2, duration = 2.0 }}]\n"
    )
}

/// (crashes, peak I_col of v1, v1's hardest braking in m/s² as a negative acceleration).
fn run(dir: &std::path::Path, name: &str, scenario: &str) -> (u64, f64, f64) {
    std::fs::write(dir.join(format!("{name}.toml")), scenario).unwrap();
    let out = laneplay(
        dir,
        &[
            "run",
            &format!("{name}.toml"),
            "-o",
            &format!("{name}.mcap"),
            "--summary-json",
            &format!("{name}.json"),
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join(format!("{name}.json"))).unwrap()).unwrap();
    let log = LogFile::open(&dir.join(format!("{name}.mcap"))).unwrap();
    let mut hardest: f64 = 0.0;
    for m in log.messages().unwrap() {
        let m = m.unwrap();
        if m.topic() == topic::VEHICLES {
            let states = pb::VehicleStates::decode(m.data.as_slice()).unwrap();
            for v in states.vehicles.iter().filter(|v| v.id == "v1") {
                hardest = hardest.min(v.accel);
            }
        }
    }
    (
        summary["crashes"].as_u64().unwrap(),
        summary["peak_icol"]["v1"].as_f64().unwrap(),
        hardest,
    )
}

/// Comfort braking (b_l(0.5) = 4.5 m/s²) cannot avoid the car that cuts in; emergency braking,
/// up to the physical 8 m/s², can, and stops short of it by about its margin.
#[test]
fn a_cut_in_is_answered_by_braking_beyond_the_comfort_limit() {
    let dir = scratch("conflict-cut-in");
    build_lane_keeper(&dir);
    let (crashes, peak, hardest) = run(&dir, "comfort", &cut_in(false));
    assert_eq!(crashes, 1, "comfort braking alone: the cut-in ends in contact");
    assert_eq!(peak, 1.0);
    assert!(
        hardest >= -4.5 - 1e-9,
        "comfort braking stays within b_l(q): {hardest}"
    );
    let (crashes, peak, hardest) = run(&dir, "emergency", &cut_in(true));
    assert_eq!(crashes, 0, "emergency braking avoids the contact");
    assert!(peak < 0.5, "not even a near crash: peak I_col {peak}");
    assert!(
        (-8.0..-4.5).contains(&hardest),
        "it brakes beyond the comfort limit, within the physical one: {hardest}"
    );
}

/// The lane keeper in lane 1 and a prop in lane 3, 30 m ahead, that changes to lane 2 at 0.5 s
/// over 3 s: with lane-change cues, the lane keeper perceives it in its right merging slot
/// (ABI 1.2) once it has moved far enough sideways, and sees it changing left; without, never.
fn merge_from_two_lanes(cues: bool) -> String {
    format!(
        "duration = 3.0\n[road]\nlength = 500.0\nlanes = 3\n\
         [perception]\nnoise = false\nlane_change_cues = {cues}\n\
         [[vehicle]]\nid = \"v1\"\nlane = 1\nx = 100.0\nspeed = 25.0\nplugin = \"./liblane_keeper.so\"\n\
         [[prop]]\nid = \"p1\"\nlane = 3\nx = 130.0\nspeed = 25.0\n\
         lane_changes = [{{ at = 0.5, to = 2, duration = 3.0 }}]\n"
    )
}

/// The decision ticks (t, the merging neighbours) of v1 in a log.
fn merging_seen(dir: &std::path::Path, name: &str, scenario: &str) -> Vec<(f64, Vec<pb::Neighbor>)> {
    std::fs::write(dir.join(format!("{name}.toml")), scenario).unwrap();
    let out = laneplay(
        dir,
        &["run", &format!("{name}.toml"), "-o", &format!("{name}.mcap")],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let log = LogFile::open(&dir.join(format!("{name}.mcap"))).unwrap();
    let mut ticks = Vec::new();
    for m in log.messages().unwrap() {
        let m = m.unwrap();
        if m.topic() == topic::DECISIONS {
            let tick = pb::DecisionTick::decode(m.data.as_slice()).unwrap();
            for d in tick.decisions.iter().filter(|d| d.vehicle == "v1") {
                ticks.push((tick.t, d.observation.clone().unwrap_or_default().merging));
            }
        }
    }
    ticks
}

#[test]
fn a_merge_into_the_lane_beside_is_perceived_with_lane_change_cues() {
    let dir = scratch("conflict-merge-cue");
    build_lane_keeper(&dir);
    let ticks = merging_seen(&dir, "cues", &merge_from_two_lanes(true));
    assert!(ticks.len() >= 20, "v1 decides every 0.1 s: {} ticks", ticks.len());
    let first = ticks
        .iter()
        .find(|(_, m)| !m.is_empty())
        .expect("the merge is perceived");
    // Before the change begins nobody is merging; v1 (q drawn by the scenario) perceives it
    // once the prop has moved 0.2..0.8 m sideways, within a second of its start.
    assert!(first.0 > 0.5 && first.0 < 1.5, "perceived at t = {}", first.0);
    let n = &first.1[0];
    assert_eq!(
        (n.slot, n.vehicle.as_str(), n.lane),
        (1, "p1", 3),
        "right merging slot"
    );
    assert!(n.changing_left && !n.changing_right, "it heads left, for lane 2");
    assert!(
        (n.rel_x - 30.0).abs() < 1e-6,
        "30 m ahead at equal speeds: {}",
        n.rel_x
    );
    // Once it is perceived it stays perceived while its centre is still in lane 3.
    let last_in_lane_3 = ticks.iter().rposition(|(_, m)| !m.is_empty()).unwrap();
    let first_at = ticks.iter().position(|(_, m)| !m.is_empty()).unwrap();
    assert!(ticks[first_at..=last_in_lane_3].iter().all(|(_, m)| m.len() == 1));
    // Cues off: the same run never fills the slot.
    let off = merging_seen(&dir, "no-cues", &merge_from_two_lanes(false));
    assert_eq!(off.len(), ticks.len());
    assert!(off.iter().all(|(_, m)| m.is_empty()));
}
