//! A plugin written in plain C and a Rust plugin drive on the same road in one run, and
//! `laneplay plugins` lists them.

use laneplay::log::schema as pb;
use laneplay_tests::*;
use prost::Message;

#[test]
fn c_and_rust_plugins_share_a_road() {
    let dir = scratch("mixed");
    let so = build_lane_keeper(&dir);
    let scenario = scenario_with(
        10.0,
        r#"
[[vehicle]]
id = "rust-idm"
lane = 2
x = 100.0
speed = 25.0
plugin = "idm"

[[vehicle]]
id = "c-keeper"
lane = 1
x = 100.0
speed = 25.0
plugin = "lane_keeper"
config = { speed = 30.0 }

[[vehicle]]
id = "c-by-path"
lane = 3
x = 100.0
speed = 25.0
plugin = "./liblane_keeper.so"
"#,
    );
    std::fs::write(dir.join("mixed.toml"), scenario).unwrap();
    let map = format!("lane_keeper={}", so.display());
    let out = laneplay(
        &dir,
        &[
            "run",
            "mixed.toml",
            "-o",
            "mixed.mcap",
            "--plugin",
            &map,
            "--summary-json",
            "s.json",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));

    let bytes = std::fs::read(dir.join("mixed.mcap")).unwrap();
    let mut last = None;
    let mut plugins_seen = std::collections::BTreeSet::new();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/laneplay/vehicles" {
            last = Some(pb::VehicleStates::decode(&m.data[..]).unwrap());
        }
        if m.channel.topic == "/laneplay/decisions" {
            for d in pb::DecisionTick::decode(&m.data[..]).unwrap().decisions {
                plugins_seen.insert((d.vehicle, d.plugin));
            }
        }
    }
    let last = last.unwrap();
    let get = |id: &str| last.vehicles.iter().find(|v| v.id == id).unwrap().clone();
    // The C lane keeper tracks its configured 30 m/s with the engine's PD; the one without a
    // config keeps its desired (initial) speed; the IDM driver heads for its v0 = 25 m/s.
    assert!(
        (get("c-keeper").speed - 30.0).abs() < 0.5,
        "{:?}",
        get("c-keeper")
    );
    assert!((get("c-by-path").speed - 25.0).abs() < 0.1);
    assert!((get("rust-idm").speed - 25.0).abs() < 0.1);
    assert_eq!(get("c-keeper").lane, 1);
    assert!(plugins_seen.contains(&("c-keeper".into(), "org.laneplay.examples.lane_keeper".into())));
    assert!(plugins_seen.contains(&("rust-idm".into(), "org.laneplay.idm".into())));

    let o = laneplay(&dir, &["inspect", "mixed.mcap"]);
    let t = stdout(&o);
    assert!(
        t.contains("org.laneplay.examples.lane_keeper") && t.contains("org.laneplay.idm"),
        "{t}"
    );
}

#[test]
fn plugins_subcommand_lists_bundled_and_given() {
    let dir = scratch("list");
    let o = laneplay(&dir, &["plugins"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let t = stdout(&o);
    assert!(
        t.contains("idm") && t.contains("org.laneplay.idm") && t.contains("1.0"),
        "{t}"
    );
    let so = build_lane_keeper(&dir);
    let o = laneplay(&dir, &["plugins", so.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(
        stdout(&o).contains("org.laneplay.examples.lane_keeper"),
        "{}",
        stdout(&o)
    );
}

/// ABI 1.1 traces: a C plugin declares a JSON trace channel and emits one message per tick; the
/// log carries them on its topic with its schema. The same plugin presenting a 1.0-sized
/// descriptor still loads and drives, without traces.
#[test]
fn plugin_traces_reach_the_log_and_abi_1_0_descriptors_still_load() {
    let dir = scratch("traces");
    let src = repo_root().join("tests/fixtures/trace_plugin.c");
    compile_c_plugin(&src, &dir.join("libtrace.so"), &[]);
    compile_c_plugin(&src, &dir.join("libtrace10.so"), &["-DAS_ABI_1_0"]);
    for (lib, expect_traces) in [("./libtrace.so", true), ("./libtrace10.so", false)] {
        let v = format!(
            "[[vehicle]]\nid = \"a\"\nlane = 1\nx = 10.0\nspeed = 20.0\nplugin = \"{lib}\"\n\n[[vehicle]]\nid = \"b\"\nlane = 2\nx = 10.0\nspeed = 22.0\nplugin = \"{lib}\"\n"
        );
        std::fs::write(dir.join("t.toml"), scenario_with(2.0, &v)).unwrap();
        let out = laneplay(&dir, &["run", "t.toml", "-o", "t.mcap"]);
        assert!(out.status.success(), "{lib}: {}", stderr(&out));
        let bytes = std::fs::read(dir.join("t.mcap")).unwrap();
        let mut traces = Vec::new();
        for m in mcap::MessageStream::new(&bytes).unwrap() {
            let m = m.unwrap();
            if m.channel.topic == "/fixture/trace" {
                let schema = m.channel.schema.as_ref().unwrap();
                assert_eq!(
                    (schema.name.as_str(), schema.encoding.as_str()),
                    ("fixture.Trace", "jsonschema")
                );
                assert_eq!(m.channel.message_encoding, "json");
                let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
                assert_eq!(v["vehicles"], 2);
                assert_eq!(v["first"], "a", "vehicle_name gives the scenario id");
                assert_eq!(m.log_time, v["step"].as_u64().unwrap() * 10_000_000);
                traces.push(v);
            }
        }
        if expect_traces {
            assert_eq!(traces.len(), 20, "one trace per decision tick over 2 s");
        } else {
            assert!(traces.is_empty(), "a 1.0 descriptor has no trace channel");
        }
    }
    // Logging off: the plugin is told not to trace, and nothing breaks.
    std::fs::write(
        dir.join("t.toml"),
        scenario_with(
            1.0,
            "[[vehicle]]\nid = \"a\"\nlane = 1\nx = 10.0\nspeed = 20.0\nplugin = \"./libtrace.so\"\n",
        ),
    )
    .unwrap();
    let out = laneplay(&dir, &["run", "t.toml", "--no-log"]);
    assert!(out.status.success(), "{}", stderr(&out));
}
