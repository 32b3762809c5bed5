//! `laneplay run` on the bundled demo, and the log read back with the `mcap` crate: every
//! channel has a schema, every message decodes with that schema's type, the counts match the
//! file's statistics, and the metadata and attachment let the run be reproduced.

use laneplay::log::schema as pb;
use laneplay_tests::*;
use prost::Message;
use std::collections::BTreeMap;

#[test]
fn demo_run_writes_a_complete_log() {
    let dir = scratch("demo");
    let out = laneplay(
        &dir,
        &["run", "-o", "demo.mcap", "--summary-json", "summary.json"],
    );
    assert!(out.status.success(), "run failed: {}", stderr(&out));
    let text = stdout(&out);
    for needle in [
        "vehicles      9",
        "steps         2000",
        "crashes",
        "near crashes",
        "peak I_col",
        "vehicle-steps/s",
    ] {
        assert!(text.contains(needle), "summary lacks `{needle}`:\n{text}");
    }

    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["vehicles"], 9);
    assert_eq!(summary["steps"], 2000);
    // The mixed demo: v1 (Stackelberg, normal) opens with the paper's 2 -> 3; IDM never changes.
    let changes = summary["lane_changes"].as_array().unwrap();
    let first = &changes[0];
    assert_eq!(
        (
            first["vehicle"].as_str(),
            first["from"].as_u64(),
            first["to"].as_u64()
        ),
        (Some("v1"), Some(2), Some(3))
    );
    assert!(
        changes
            .iter()
            .all(|c| !c["vehicle"].as_str().unwrap_or("").starts_with('i')),
        "IDM drivers keep their lanes: {changes:?}"
    );
    assert!(summary["crashes"].as_u64().is_some() && summary["near_crashes"].as_u64().is_some());
    assert!(summary["max_icol"].as_f64().unwrap() > 0.0);
    assert!(summary["vehicle_steps_per_s"].as_f64().unwrap() > 0.0);

    let bytes = std::fs::read(dir.join("demo.mcap")).unwrap();
    let s = mcap::read::Summary::read(&bytes)
        .unwrap()
        .expect("summary section");
    let stats = s.stats.clone().expect("statistics");
    assert!(!s.chunk_indexes.is_empty(), "chunk indexes");
    let topics: BTreeMap<u16, String> = s.channels.iter().map(|(id, c)| (*id, c.topic.clone())).collect();
    for ch in s.channels.values() {
        let schema = ch
            .schema
            .as_ref()
            .unwrap_or_else(|| panic!("{} has no schema", ch.topic));
        assert_eq!(schema.encoding, "protobuf");
        assert!(
            !schema.data.is_empty(),
            "{} schema has no FileDescriptorSet",
            ch.topic
        );
        assert_eq!(ch.message_encoding, "protobuf");
    }

    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_vehicles = None;
    let mut events: Vec<pb::Event> = Vec::new();
    let mut game_ticks = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let topic = m.channel.topic.as_str();
        *counts.entry(topic.to_string()).or_default() += 1;
        let data = &m.data[..];
        let schema = m.channel.schema.as_ref().unwrap().name.as_str();
        match schema {
            "foxglove.SceneUpdate" => {
                foxglove::messages::SceneUpdate::decode(data).unwrap();
            }
            "foxglove.FrameTransforms" => {
                let tf = foxglove::messages::FrameTransforms::decode(data).unwrap();
                assert_eq!(tf.transforms.len(), 9);
            }
            "foxglove.Log" => {
                foxglove::messages::Log::decode(data).unwrap();
            }
            "laneplay.VehicleStates" => last_vehicles = Some(pb::VehicleStates::decode(data).unwrap()),
            "laneplay.DecisionTick" => {
                let d = pb::DecisionTick::decode(data).unwrap();
                assert_eq!(
                    d.decisions.len(),
                    6,
                    "the six plugin-driven vehicles decide every tick"
                );
            }
            "laneplay.CollisionPairs" => {
                pb::CollisionPairs::decode(data).unwrap();
            }
            "laneplay.Event" => events.push(pb::Event::decode(data).unwrap()),
            "laneplay.stackelberg.GameTick" => {
                // Decoded from the schema in the file alone: the payoff tables are readable by
                // any protobuf reader (the Python check does the same in CI).
                let fds = <prost_types::FileDescriptorSet as Message>::decode(
                    &m.channel.schema.as_ref().unwrap().data[..],
                )
                .unwrap();
                assert!(fds.file.iter().any(|f| f.package() == "laneplay.stackelberg"));
                game_ticks += 1;
            }
            other => panic!("unexpected schema {other} on {topic}"),
        }
        assert_eq!(m.log_time, m.publish_time);
    }
    // Counts match the statistics record, channel by channel.
    let total: u64 = counts.values().sum();
    assert_eq!(total, stats.message_count);
    for (id, n) in &stats.channel_message_counts {
        assert_eq!(counts[&topics[id]], *n, "count of {}", topics[id]);
    }
    // Every physics step is recorded: 2000 steps plus the initial state.
    assert_eq!(counts["/laneplay/vehicles"], 2001);
    assert_eq!(counts["/laneplay/collision"], 2001);
    assert_eq!(counts["/tf"], 2001);
    assert_eq!(
        counts["/scene"], 21,
        "entities are frame-locked and republished once a second"
    );
    assert_eq!(
        counts["/log"], counts["/laneplay/events"],
        "every event also as a sentence"
    );
    assert_eq!(
        counts["/laneplay/decisions"], 200,
        "one message per decision tick"
    );
    assert_eq!(
        game_ticks, 200,
        "one /game message per tick from the Stackelberg instance"
    );
    assert_eq!(counts["/road"], 21);
    assert_eq!(stats.message_end_time, 20_000_000_000);
    assert!(
        events.len() >= 4,
        "run start/end and v1's lane change start/end: {events:?}"
    );
    assert!(
        events[0]
            .text
            .contains("run started: scenario demo, seed 1, 9 vehicles"),
        "{:?}",
        events[0]
    );
    let last_event = events.last().unwrap();
    assert!(last_event.text.contains("run ended at 20.00 s"), "{last_event:?}");
    assert!(
        events.iter().any(|e| e.text == "v1: lane change 2 -> 3 started"),
        "{events:?}"
    );
    let last = last_vehicles.unwrap();
    assert_eq!(last.vehicles.len(), 9);
    assert_eq!(last.step, 2000);
    let v2 = last.vehicles.iter().find(|v| v.id == "v2").unwrap();
    assert!(
        v2.speed < 36.11,
        "v2 slowed behind the prop ahead ({} m/s)",
        v2.speed
    );

    // Reproducibility: engine version, seed, plugin identity and the scenario itself.
    let mut meta = BTreeMap::new();
    for idx in &s.metadata_indexes {
        let m = mcap::read::metadata(&bytes, idx).unwrap();
        meta.insert(m.name.clone(), m.metadata);
    }
    let run = &meta["laneplay"];
    assert_eq!(run["seed"], "1");
    assert_eq!(run["scenario"], "demo");
    assert!(run.contains_key("engine_version"));
    let ids: Vec<&str> = (0..2)
        .map(|i| meta[&format!("laneplay.plugin.{i}")]["id"].as_str())
        .collect();
    assert_eq!(
        ids,
        ["org.laneplay.stackelberg", "org.laneplay.idm"],
        "in order of first use"
    );
    assert_eq!(meta["laneplay.plugin.0"]["sha256"].len(), 64);
    assert_eq!(s.attachment_indexes.len(), 1);
    let att = mcap::read::attachment(&bytes, &s.attachment_indexes[0]).unwrap();
    assert_eq!(&att.data[..], laneplay::DEMO_SCENARIO.as_bytes());

    // `inspect` reports the same.
    let o = laneplay(&dir, &["inspect", "demo.mcap"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = stdout(&o);
    assert!(
        t.contains("/laneplay/vehicles") && t.contains("2001") && t.contains("20.000 s"),
        "{t}"
    );
    assert!(t.contains("org.laneplay.idm"), "{t}");
}

/// The official Python readers (`mcap`, `mcap-protobuf-support`) decode every message using only
/// the schemas in the file. `.ci/run` installs them into a venv and sets LANEPLAY_PYTHON; outside
/// CI the test says it was skipped.
#[test]
fn python_reader_decodes_every_message() {
    let Some(python) = std::env::var_os("LANEPLAY_PYTHON") else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must set LANEPLAY_PYTHON (see .ci/run) so the log is checked with the Python readers"
        );
        eprintln!("skipped: set LANEPLAY_PYTHON to a python with mcap and mcap-protobuf-support");
        return;
    };
    let dir = scratch("python");
    let out = laneplay(&dir, &["run", "-o", "demo.mcap"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let check = std::process::Command::new(python)
        .arg(repo_root().join("tests/python/read_log.py"))
        .arg(dir.join("demo.mcap"))
        .output()
        .unwrap();
    assert!(
        check.status.success(),
        "python reader failed:\n{}\n{}",
        stdout(&check),
        stderr(&check)
    );
    assert!(stdout(&check).contains("decoded"), "{}", stdout(&check));
}

/// The log is streamed, never held in memory: 1 M vehicle-steps (1000 vehicles, 1000 steps)
/// with every step logged stays under 200 MB of resident memory.
#[test]
fn one_million_vehicle_steps_stream_in_bounded_memory() {
    let dir = scratch("rss");
    std::fs::write(
        dir.join("big.toml"),
        laneplay::scenario::generated::highway(1000, 10.0),
    )
    .unwrap();
    let out = laneplay(
        &dir,
        &["run", "big.toml", "-o", "big.mcap", "--summary-json", "s.json"],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    assert_eq!(
        s["steps"].as_u64().unwrap() * s["vehicles"].as_u64().unwrap(),
        1_000_000
    );
    let rss = s["peak_rss_mb"].as_f64().expect("peak_rss_mb on Linux");
    let log_mb = std::fs::metadata(dir.join("big.mcap")).unwrap().len() as f64 / 1e6;
    assert!(
        rss < 200.0,
        "peak RSS {rss:.1} MB for 1 M vehicle-steps (log {log_mb:.1} MB)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
