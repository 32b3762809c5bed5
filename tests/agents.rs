//! Log-replay agents (`laneplay run --replay-agents LOG --ego IDs`): egos driven by the plugins
//! that drove them reproduce the logged run exactly (so the agents are exact and the egos see
//! the world they saw); an agent does not react to an ego it was never logged with, and their
//! collision counts; a traffic vehicle can be the ego; `replay` of such a log finds its agents;
//! every bad input gets one clear error.

use laneplay::log::schema as pb;
use laneplay_tests::*;
use prost::Message as _;
use std::path::Path;

fn run_ok(dir: &Path, args: &[&str]) -> String {
    let o = laneplay(dir, args);
    assert!(o.status.success(), "{args:?}\n{}\n{}", stdout(&o), stderr(&o));
    stderr(&o)
}

/// `laneplay diff` of two logs: the "differing" column per topic.
fn differing(dir: &Path, a: &str, b: &str) -> std::collections::BTreeMap<String, u64> {
    let o = laneplay(dir, &["diff", a, b]);
    let text = stdout(&o);
    text.lines()
        .filter(|l| l.starts_with('/'))
        .map(|l| {
            let cols: Vec<&str> = l.split_whitespace().collect();
            (cols[0].to_string(), cols[3].parse().unwrap())
        })
        .collect()
}

/// Every message of `topic` in a log, decoded.
fn messages<M: prost::Message + Default>(path: &Path, topic: &str) -> Vec<M> {
    let bytes = std::fs::read(path).unwrap();
    let mut out = Vec::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == topic {
            out.push(M::decode(&m.data[..]).unwrap());
        }
    }
    out
}

fn states(path: &Path) -> Vec<pb::VehicleStates> {
    messages(path, "/laneplay/vehicles")
}

/// The events of a log but the run's start and end notes (whose texts say how it was run).
fn events(path: &Path) -> Vec<pb::Event> {
    messages::<pb::Event>(path, "/laneplay/events")
        .into_iter()
        .filter(|e| {
            let k = pb::event::Kind::try_from(e.kind).unwrap();
            !matches!(k, pb::event::Kind::RunStart | pb::event::Kind::RunEnd)
        })
        .collect()
}

#[test]
fn egos_driven_by_their_logged_plugins_reproduce_the_logged_run_exactly() {
    let dir = scratch("agents-exact");
    run_ok(&dir, &["run", "-o", "a.mcap", "--duration", "6"]);
    // One ego: every vehicle state and every collision pair is the logged one, to the bit.
    run_ok(
        &dir,
        &["run", "--replay-agents", "a.mcap", "--ego", "v1", "-o", "b.mcap"],
    );
    let d = differing(&dir, "a.mcap", "b.mcap");
    assert_eq!(d["/laneplay/vehicles"], 0, "{d:?}");
    assert_eq!(d["/laneplay/collision"], 0, "{d:?}");
    assert!(d["/laneplay/decisions"] > 0, "only v1 decides in B: {d:?}");
    // The replayed vehicles' lane changes (v2 starts one at 2.6 s) are in the event log, in order.
    let (ea, eb) = (events(&dir.join("a.mcap")), events(&dir.join("b.mcap")));
    assert!(ea.iter().any(|e| e.vehicle == "v2"), "{ea:?}");
    assert_eq!(ea, eb);
    // Every plugin vehicle an ego (the props replayed): the decisions are the logged ones too.
    run_ok(
        &dir,
        &[
            "run",
            "--replay-agents",
            "a.mcap",
            "--ego",
            "v1,v2,a1,c1,i1,i2",
            "-o",
            "c.mcap",
        ],
    );
    let d = differing(&dir, "a.mcap", "c.mcap");
    for topic in [
        "/laneplay/vehicles",
        "/laneplay/collision",
        "/laneplay/decisions",
        "/game",
    ] {
        assert_eq!(d[topic], 0, "{topic}: {d:?}");
    }
    assert_eq!(events(&dir.join("a.mcap")), events(&dir.join("c.mcap")));
    // Deterministic like any run.
    run_ok(
        &dir,
        &["run", "--replay-agents", "a.mcap", "--ego", "v1", "-o", "b2.mcap"],
    );
    assert!(std::fs::read(dir.join("b.mcap")).unwrap() == std::fs::read(dir.join("b2.mcap")).unwrap());
}

const MERGE: &str = r#"
[[vehicle]]
id = "lead"
lane = 2
x = 400.0
speed = 25.0
plugin = "idm"

[[prop]]
id = "m"
lane = 1
x = 50.0
speed = 20.0
lane_changes = [{ at = 1.0, to = 2, duration = 3.0 }]
"#;

const EGO_ALONGSIDE: &str = r#"
[[vehicle]]
id = "e"
lane = 2
x = 50.0
speed = 20.0
desired_speed = 20.0
plugin = "idm"
"#;

#[test]
fn a_replayed_agent_does_not_react_and_its_collision_with_the_ego_counts() {
    let dir = scratch("agents-merge");
    std::fs::write(dir.join("logged.toml"), scenario_with(6.0, MERGE)).unwrap();
    std::fs::write(
        dir.join("with-ego.toml"),
        scenario_with(6.0, &format!("{MERGE}{EGO_ALONGSIDE}")),
    )
    .unwrap();
    run_ok(
        &dir,
        &[
            "run",
            "logged.toml",
            "-o",
            "logged.mcap",
            "--summary-json",
            "logged.json",
        ],
    );
    let logged: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("logged.json")).unwrap()).unwrap();
    assert_eq!(logged["crashes"], 0, "the logged run has nobody to hit");
    // `e` is not in the log: a new ego driving beside the prop that merges into its lane.
    run_ok(
        &dir,
        &[
            "run",
            "with-ego.toml",
            "--replay-agents",
            "logged.mcap",
            "--ego",
            "e",
            "-o",
            "new.mcap",
            "--summary-json",
            "new.json",
        ],
    );
    let new: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("new.json")).unwrap()).unwrap();
    assert!(new["crashes"].as_u64().unwrap() >= 1, "{new}");
    let league = new["plugins"].as_array().unwrap();
    assert_eq!(league.len(), 1, "only the ego is in the league: {new}");
    assert_eq!(league[0]["vehicles"], 1, "{new}");
    assert!(league[0]["crashes"].as_u64().unwrap() >= 1, "{new}");
    // The merging prop drove exactly its logged path through the crash, as did `lead`.
    let (a, b) = (states(&dir.join("logged.mcap")), states(&dir.join("new.mcap")));
    assert_eq!(a.len(), b.len());
    for (x, y) in a.iter().zip(&b) {
        for id in ["m", "lead"] {
            let find = |s: &pb::VehicleStates| s.vehicles.iter().find(|v| v.id == id).cloned().unwrap();
            let (u, mut w) = (find(x), find(y));
            // I_col is this run's (it now includes the ego); the path is the log's.
            w.icol = u.icol;
            w.peak_icol = u.peak_icol;
            assert_eq!(u, w, "{id} at step {}", x.step);
        }
    }
}

#[test]
fn a_traffic_vehicle_that_enters_mid_run_can_be_the_ego() {
    let dir = scratch("agents-traffic");
    let scenario = repo_root().join("scenarios/paper/traffic-section.toml");
    let scenario = scenario.to_str().unwrap();
    run_ok(&dir, &["run", scenario, "-o", "t.mcap"]);
    let logged = states(&dir.join("t.mcap"));
    let at_start: Vec<&str> = logged[0].vehicles.iter().map(|v| v.id.as_str()).collect();
    let later = logged
        .iter()
        .flat_map(|s| &s.vehicles)
        .map(|v| v.id.as_str())
        .find(|id| !at_start.contains(id))
        .expect("the traffic run lets a vehicle in");
    let egos = format!("{},{later}", at_start[0]);
    let notices = run_ok(
        &dir,
        &[
            "run",
            scenario,
            "--replay-agents",
            "t.mcap",
            "--ego",
            &egos,
            "-o",
            "e.mcap",
        ],
    );
    assert!(notices.contains("where t.mcap ends"), "{notices}");
    let d = differing(&dir, "t.mcap", "e.mcap");
    assert_eq!(d["/laneplay/vehicles"], 0, "{d:?}");
    assert_eq!(d["/laneplay/collision"], 0, "{d:?}");
    // Entries, exits and lane changes of egos and agents alike, in the logged run's order.
    let (ea, eb) = (events(&dir.join("t.mcap")), events(&dir.join("e.mcap")));
    let kinds = |k: pb::event::Kind| ea.iter().filter(|e| e.kind == k as i32).count();
    assert!(kinds(pb::event::Kind::VehicleEnter) > 0 && kinds(pb::event::Kind::VehicleExit) > 0);
    // An agent's lane change is read from its logged states one step late, so on a step where
    // an ego and an agent both begin one the two can be recorded in either order
    // (docs/replay.md): the events agree step by step, in the logged order otherwise.
    let by_step = |v: &[pb::Event]| {
        let mut v = v.to_vec();
        v.sort_by(|a, b| (a.step, &a.vehicle, a.kind).cmp(&(b.step, &b.vehicle, b.kind)));
        v
    };
    assert_eq!(by_step(&ea), by_step(&eb));
    // And the agent run is itself a regression test.
    let o = laneplay(&dir, &["replay", "e.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
}

#[test]
fn replay_of_a_log_with_agents_finds_them_by_checksum() {
    let dir = scratch("agents-replay");
    run_ok(&dir, &["run", "-o", "a.mcap", "--duration", "3"]);
    run_ok(
        &dir,
        &["run", "-o", "other.mcap", "--duration", "3", "--seed", "2"],
    );
    run_ok(
        &dir,
        &["run", "--replay-agents", "a.mcap", "--ego", "v2", "-o", "b.mcap"],
    );
    let o = laneplay(&dir, &["replay", "b.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("the logs agree"), "{}", stdout(&o));
    // Moved away from its agents: the error says what it looked for and how to point at it.
    let away = dir.join("away");
    std::fs::create_dir_all(&away).unwrap();
    std::fs::copy(dir.join("b.mcap"), away.join("b.mcap")).unwrap();
    let o = laneplay(&away, &["replay", "b.mcap"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("a.mcap") && e.contains("--agents"), "{e}");
    let o = laneplay(&away, &["replay", "b.mcap", "--agents", "../a.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
    // A different a.mcap in the current folder does not hide the right one beside the log.
    std::fs::copy(dir.join("other.mcap"), away.join("a.mcap")).unwrap();
    let nested = away.join("logs");
    std::fs::create_dir_all(&nested).unwrap();
    std::fs::copy(dir.join("b.mcap"), nested.join("b.mcap")).unwrap();
    std::fs::copy(dir.join("a.mcap"), nested.join("a.mcap")).unwrap();
    let o = laneplay(&away, &["replay", "logs/b.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
    // Other agents would be another test.
    let o = laneplay(&away, &["replay", "b.mcap", "--agents", "../other.mcap"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("not the one b.mcap was recorded with"), "{e}");
}

#[test]
fn bad_agent_runs_get_one_clear_error() {
    let dir = scratch("agents-bad");
    run_ok(&dir, &["run", "-o", "a.mcap", "--duration", "2"]);
    std::fs::write(dir.join("extra.toml"), {
        let demo = laneplay::DEMO_SCENARIO.replace("duration = 20.0", "duration = 2.0");
        format!("{demo}\n{EGO_ALONGSIDE}")
    })
    .unwrap();
    std::fs::write(
        dir.join("coarse.toml"),
        laneplay::DEMO_SCENARIO.replace("physics_dt = 0.01", "physics_dt = 0.02"),
    )
    .unwrap();
    std::fs::write(
        dir.join("narrow.toml"),
        scenario_with(2.0, EGO_ALONGSIDE).replace("lanes = 3", "lanes = 2"),
    )
    .unwrap();
    std::fs::write(dir.join("notmcap.mcap"), "hello").unwrap();
    let cases: [(&[&str], &str); 7] = [
        (&["--ego", "nobody"], "there is no vehicle `nobody`"),
        (&["--ego", "p1"], "`p1` is a prop"),
        (&["--ego", "v1,v1"], "names `v1` twice"),
        (
            &["extra.toml", "--ego", "v1"],
            "vehicle `e` of the scenario is not in a.mcap",
        ),
        (&["coarse.toml", "--ego", "v1"], "physics_dt"),
        (&["narrow.toml", "--ego", "e"], "another road"),
        (
            &["--ego", "v1", "--replay-agents", "notmcap.mcap"],
            "is not an MCAP file",
        ),
    ];
    for (extra, expected) in cases {
        let mut args = vec!["run", "--no-log"];
        if !extra.contains(&"--replay-agents") {
            args.extend(["--replay-agents", "a.mcap"]);
        }
        args.extend_from_slice(extra);
        expect_one_error(&dir, &args, &[expected]);
    }
    // The two flags need each other (a usage error: exit 2).
    for args in [&["run", "--ego", "v1"][..], &["run", "--replay-agents", "a.mcap"]] {
        let o = laneplay(&dir, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
    }
}

/// The `laneplay` metadata of a hand-made agent log of `duration` seconds at 0.01 s steps.
fn agent_log_meta(duration: &str) -> [(&str, &str); 5] {
    [
        ("engine_version", env!("CARGO_PKG_VERSION")),
        ("log_format", "2"),
        ("seed", "1"),
        ("duration_s", duration),
        ("physics_dt_s", "0.01"),
    ]
}

#[test]
fn a_log_without_footprints_cannot_give_agents() {
    let dir = scratch("agents-old-log");
    let msg = pb::VehicleStates {
        t: 0.0,
        step: 0,
        vehicles: vec![pb::VehicleState {
            id: "v2".into(),
            lane: 3,
            ..Default::default()
        }],
    };
    let vehicles = [("/laneplay/vehicles", 0, msg.encode_to_vec())];
    handmade_log(&dir.join("old.mcap"), &agent_log_meta("1"), true, &vehicles);
    let o = laneplay(
        &dir,
        &["run", "--no-log", "--replay-agents", "old.mcap", "--ego", "v1"],
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("vehicle `v2` has no footprint"), "{e}");
    assert!(e.contains("help: re-record it"), "{e}");
}

#[test]
fn a_lane_off_the_road_in_an_agent_log_is_refused_not_a_panic() {
    let dir = scratch("agents-bad-lane");
    let vehicles: Vec<_> = (0..3u64)
        .map(|step| {
            let msg = pb::VehicleStates {
                t: step as f64 * 0.01,
                step,
                vehicles: vec![pb::VehicleState {
                    id: "v2".into(),
                    lane: if step == 2 { 9 } else { 3 },
                    target_lane: 3,
                    length: 4.5,
                    width: 1.8,
                    ..Default::default()
                }],
            };
            ("/laneplay/vehicles", step * 10_000_000, msg.encode_to_vec())
        })
        .collect();
    handmade_log(&dir.join("lanes.mcap"), &agent_log_meta("0.02"), true, &vehicles);
    let o = laneplay(
        &dir,
        &["run", "--no-log", "--replay-agents", "lanes.mcap", "--ego", "v1"],
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("vehicle `v2` is in lane 9 at step 2"), "{e}");
    assert!(!e.contains("panicked"), "{e}");
}
