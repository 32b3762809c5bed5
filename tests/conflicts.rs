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

/// What a run left in its log: the events, v1's decisions (t, decision) and v1's games.
struct Logged {
    events: Vec<pb::Event>,
    decisions: Vec<(f64, pb::Decision)>,
    games: Vec<laneplay_stackelberg::trace::proto::Game>,
    /// (t, lane, y) of v1.
    track: Vec<(f64, u32, f64)>,
    summary: serde_json::Value,
}

fn run_logged(dir: &std::path::Path, name: &str, scenario: &str) -> Logged {
    std::fs::write(dir.join(format!("{name}.toml")), scenario).unwrap();
    let (log, json) = (format!("{name}.mcap"), format!("{name}.json"));
    let out = laneplay(
        dir,
        &[
            "run",
            &format!("{name}.toml"),
            "-o",
            &log,
            "--summary-json",
            &json,
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let mut logged = Logged {
        events: Vec::new(),
        decisions: Vec::new(),
        games: Vec::new(),
        track: Vec::new(),
        summary: serde_json::from_str(&std::fs::read_to_string(dir.join(json)).unwrap()).unwrap(),
    };
    for m in LogFile::open(&dir.join(log)).unwrap().messages().unwrap() {
        let m = m.unwrap();
        match m.topic() {
            topic::EVENTS => logged.events.push(pb::Event::decode(m.data.as_slice()).unwrap()),
            topic::DECISIONS => {
                let tick = pb::DecisionTick::decode(m.data.as_slice()).unwrap();
                let mine = tick.decisions.into_iter().filter(|d| d.vehicle == "v1");
                logged.decisions.extend(mine.map(|d| (tick.t, d)));
            }
            topic::VEHICLES => {
                let states = pb::VehicleStates::decode(m.data.as_slice()).unwrap();
                for v in states.vehicles.iter().filter(|v| v.id == "v1") {
                    logged.track.push((states.t, v.lane, v.y));
                }
            }
            "/game" => {
                let tick = laneplay_stackelberg::trace::proto::GameTick::decode(m.data.as_slice()).unwrap();
                logged
                    .games
                    .extend(tick.games.into_iter().filter(|g| g.vehicle == "v1"));
            }
            _ => {}
        }
    }
    logged
}

fn kind(e: &pb::Event) -> pb::event::Kind {
    pb::event::Kind::try_from(e.kind).unwrap()
}

/// A Stackelberg driver (q = 0.5, a 4.5 s change) in lane 1 behind a slow car changes to the
/// empty lane 2 at t = 0; a prop in lane 3, 8 m behind it and faster, starts changing to lane 2
/// at 0.5 s. With the cues and `abort_changes`, v1 perceives the merge, finds a car beside it in
/// the target lane and gives the change up within its first 40 %: it returns to lane 1.
fn merge_against_a_prop(give_up: bool) -> String {
    format!(
        "duration = 8.0\n[road]\nlength = 1000.0\nlanes = 3\n\
         [perception]\nnoise = false\nlane_change_cues = {give_up}\n\
         [[vehicle]]\nid = \"v1\"\nlane = 1\nx = 100.0\nspeed = 25.0\ndesired_speed = 30.0\nq = 0.5\n\
         plugin = \"stackelberg\"\nconfig = {{ abort_changes = {give_up} }}\n\
         [[prop]]\nid = \"slow\"\nlane = 1\nx = 130.0\nspeed = 20.0\n\
         [[prop]]\nid = \"m\"\nlane = 3\nx = 92.0\nspeed = 27.0\n\
         lane_changes = [{{ at = 0.5, to = 2, duration = 3.0 }}]\n"
    )
}

#[test]
fn a_lane_change_given_up_returns_to_the_origin_lane() {
    let dir = scratch("conflict-abort");
    let base = run_logged(&dir, "base", &merge_against_a_prop(false));
    let abort = run_logged(&dir, "abort", &merge_against_a_prop(true));
    let starts = |l: &Logged| {
        l.events
            .iter()
            .filter(|e| e.vehicle == "v1" && kind(e) == pb::event::Kind::LaneChangeStart)
            .count()
    };
    assert!(
        starts(&base) >= 1 && starts(&abort) >= 1,
        "both start the change at t = 0"
    );
    let aborts: Vec<&pb::Event> = abort
        .events
        .iter()
        .filter(|e| kind(e) == pb::event::Kind::LaneChangeAbort)
        .collect();
    assert_eq!(aborts.len(), 1, "{:?}", abort.events);
    let given_up = aborts[0];
    assert_eq!(
        (given_up.vehicle.as_str(), given_up.from_lane, given_up.to_lane),
        ("v1", 1, 2)
    );
    assert!(
        given_up.t < 0.4 * 4.5,
        "within the first 40 % of the change: t = {}",
        given_up.t
    );
    assert!(
        !base
            .events
            .iter()
            .any(|e| kind(e) == pb::event::Kind::LaneChangeAbort)
    );
    // The decision that gave it up says so; its game says why.
    let (t, d) = abort
        .decisions
        .iter()
        .find(|(_, d)| d.abort_lane_change)
        .expect("an abort decision");
    assert!((t - given_up.t).abs() < 1e-9);
    assert_eq!(d.target_lane, 1);
    let merging = &d.observation.as_ref().unwrap().merging;
    assert_eq!(
        merging.iter().map(|n| n.vehicle.as_str()).collect::<Vec<_>>(),
        ["m"],
        "seen merging"
    );
    let game = abort
        .games
        .iter()
        .find(|g| g.aborted)
        .expect("the game that gave it up");
    assert!(game.replayed_during_change);
    assert!(
        game.decision.contains("m (merging from the right) is beside"),
        "{}",
        game.decision
    );
    // The return: back on lane 1's centre (y = 0) within half the change's duration, never
    // across the line at 1.875 m, and the observation says so meanwhile.
    let back_by = given_up.t + 2.25;
    for &(t, lane, y) in abort
        .track
        .iter()
        .filter(|&&(t, _, _)| t > given_up.t && t < back_by + 0.5)
    {
        assert_eq!(lane, 1, "t = {t}: y = {y}");
        if t >= back_by {
            assert!(y.abs() < 0.05, "settled on lane 1's centre at t = {t}: y = {y}");
        }
    }
    let returning = abort
        .decisions
        .iter()
        .filter(|(t, _)| *t > given_up.t && *t < back_by - 0.05);
    assert!(returning.clone().count() >= 20);
    assert!(
        returning
            .clone()
            .all(|(_, d)| d.observation.as_ref().unwrap().returning)
    );
    // Giving up keeps the two apart: the baseline comes within a near crash of the merging car.
    let peak = |l: &Logged| l.summary["peak_icol"]["v1"].as_f64().unwrap();
    assert!(peak(&base) > 0.5, "baseline peak I_col {}", peak(&base));
    assert!(peak(&abort) < 0.3, "peak I_col after giving up {}", peak(&abort));
    assert_eq!(abort.summary["lane_changes"][0]["aborted"], true);
}

/// Two Stackelberg drivers alike (q = 0.5) in lanes 1 and 3, side by side behind slow cars,
/// both change to the empty lane 2 at t = 0. Without cues they cannot see each other coming
/// and collide in lane 2; with the cues and `abort_changes` each perceives the other merging
/// (its `merging` slot), both give way, and the hold-off after a return lets one go first.
fn merge_from_both_sides(cues: bool) -> String {
    let driver = |id: &str, lane: u32, x: f64| {
        format!(
            "[[vehicle]]\nid = \"{id}\"\nlane = {lane}\nx = {x}\nspeed = 25.0\ndesired_speed = 30.0\nq = 0.5\n\
             plugin = \"stackelberg\"\nconfig = {{ abort_changes = {cues} }}\n"
        )
    };
    format!(
        "duration = 12.0\n[road]\nlength = 1000.0\nlanes = 3\n\
         [perception]\nnoise = false\nlane_change_cues = {cues}\n{}{}\
         [[prop]]\nid = \"slow1\"\nlane = 1\nx = 130.0\nspeed = 20.0\n\
         [[prop]]\nid = \"slow3\"\nlane = 3\nx = 130.0\nspeed = 20.0\n",
        driver("v1", 1, 100.0),
        driver("v2", 3, 102.0)
    )
}

#[test]
fn two_cars_merging_from_lanes_1_and_3_see_each_other_and_give_way() {
    let dir = scratch("conflict-two-merges");
    let blind = run_logged(&dir, "blind", &merge_from_both_sides(false));
    assert_eq!(blind.summary["crashes"], 1, "unseen, the two meet in lane 2");
    let seen = run_logged(&dir, "seen", &merge_from_both_sides(true));
    assert_eq!(
        (
            seen.summary["crashes"].as_u64(),
            seen.summary["near_crashes"].as_u64()
        ),
        (Some(0), Some(0))
    );
    // v1 saw v2 in its right merging slot, heading left for lane 2.
    let (t, d) = seen
        .decisions
        .iter()
        .find(|(_, d)| !d.observation.as_ref().unwrap().merging.is_empty())
        .expect("v1 perceives v2 merging");
    let m = &d.observation.as_ref().unwrap().merging[0];
    assert_eq!(
        (m.vehicle.as_str(), m.lane, m.changing_left),
        ("v2", 3, true),
        "at t = {t}"
    );
    // Both gave way, each once, in the first part of its change; then exactly one went.
    let changes = seen.summary["lane_changes"].as_array().unwrap();
    let given_up: Vec<&str> = changes
        .iter()
        .filter(|c| c["aborted"] == true)
        .map(|c| c["vehicle"].as_str().unwrap())
        .collect();
    assert_eq!(given_up, ["v1", "v2"], "{changes:?}");
    let completed: Vec<&serde_json::Value> = changes
        .iter()
        .filter(|c| c["aborted"] != true && c["t_end"].is_number())
        .collect();
    assert_eq!(completed.len(), 1, "one goes first, the other stays: {changes:?}");
    assert!(
        completed[0]["t_start"].as_f64().unwrap() > 2.25,
        "after its return and hold-off"
    );
}

/// The paper's gap acceptance against a fast car close behind in the target lane: v1 (q = 0.5)
/// in lane 2 behind a car 60 m ahead at 20 m/s; in lane 1 a car 10 m behind v1 at 30 m/s.
fn short_gap(config: &str) -> String {
    format!(
        "duration = 8.0\n[road]\nlength = 1000.0\nlanes = 3\n[perception]\nnoise = false\n\
         [[vehicle]]\nid = \"v1\"\nlane = 2\nx = 100.0\nspeed = 25.0\ndesired_speed = 30.0\nq = 0.5\n\
         plugin = \"stackelberg\"\nconfig = {{ {config} }}\n\
         [[prop]]\nid = \"slow\"\nlane = 2\nx = 165.0\nspeed = 20.0\n\
         [[prop]]\nid = \"f\"\nlane = 1\nx = 90.0\nspeed = 30.0\n\
         [[prop]]\nid = \"r\"\nlane = 3\nx = 100.0\nspeed = 25.0\n"
    )
}

#[test]
fn a_change_into_a_short_gap_is_refused_when_eq_10_judges_it_as_it_is() {
    let dir = scratch("conflict-short-gap");
    // As the paper has it: T(0.5) = 1.75 s, and the game counts on the follower moving over to
    // lane 2 out of v1's way, so eq. 10 charges nothing: v1 cuts in, and the prop, which never
    // brakes, runs into it.
    let paper = run_logged(
        &dir,
        "paper",
        &short_gap("gaps_now = false, prediction_covers_change = false, abort_changes = false"),
    );
    let first = &paper.decisions[0];
    assert_eq!(
        (first.0, first.1.target_lane),
        (0.0, 1),
        "the paper's driver cuts in at t = 0"
    );
    assert_eq!(paper.summary["crashes"], 1);
    let game = &paper.games[0];
    assert!(game.decision.contains("counting on P2 R"), "{}", game.decision);
    // Judged against the follower where it is, over the whole change (T = T_lc(0.5) = 4.5 s):
    // 5 m/s faster and a few metres behind, eq. 10 charges gap - 5 × 4.5 - D_suf, and v1 stays.
    let strict = run_logged(
        &dir,
        "strict",
        &short_gap("gaps_now = true, prediction_covers_change = true"),
    );
    assert!(
        strict
            .decisions
            .iter()
            .filter(|(t, _)| *t < 2.0)
            .all(|(_, d)| d.target_lane == 2),
        "no cut-in while the follower is close"
    );
    assert_eq!(
        (
            strict.summary["crashes"].as_u64(),
            strict.summary["near_crashes"].as_u64()
        ),
        (Some(0), Some(0))
    );
    let p1 = &strict.games[0].players[0];
    assert_eq!(p1.prediction_time, 4.5);
    let cut_in = strict.games[0]
        .joint_actions
        .iter()
        .filter(|j| j.p1 == "L")
        .map(|j| j.u1_terms.as_ref().unwrap().lane_change)
        .fold(f64::INFINITY, f64::min);
    let f = &strict.games[0].players[1];
    assert_eq!((f.vehicle.as_str(), f.speed - p1.speed), ("f", 5.0));
    let expected = f.gap - 5.0 * 4.5 - p1.d_suf;
    assert!(
        (cut_in - expected).abs() < 1e-9,
        "eq. 10 now: {cut_in} vs {expected}"
    );
}
