//! The ONNX plugin end to end: a hand-made model (known weights) drives a short run through
//! `laneplay run`, logs its `/policy` trace, and the log replays without divergence; a bundled
//! model is found by name beside the plugin's library; a model that breaks the contract stops
//! the run at create with a message naming the file; `validate-plugin` passes it.
//!
//! The models are tests/fixtures/onnx/*.onnx, written by `laneplay_onnx::fixture` (a test in
//! plugins/onnx checks they are what it writes; `LANEPLAY_BLESS=1` rewrites them), so this
//! crate does not link tract.

use std::path::{Path, PathBuf};

use laneplay_tests::*;

/// The feature version the plugin computes (laneplay_features::VERSION).
const VERSION: &str = "laneplay.features.v1";

fn fixture(name: &str) -> PathBuf {
    repo_root().join("tests/fixtures/onnx").join(name)
}

fn put(name: &str, to: &Path) {
    std::fs::copy(fixture(name), to).unwrap_or_else(|e| panic!("{name}: {e}"));
}

const VEHICLES: &str = r#"
[[vehicle]]
id = "learned-1"
lane = 2
x = 100.0
speed = 25.0
plugin = "onnx"
config = { model = "policy.onnx" }

[[vehicle]]
id = "learned-2"
lane = 1
x = 160.0
speed = 22.0
plugin = "onnx"
config = { model = "policy.onnx" }

[[vehicle]]
id = "idm"
lane = 2
x = 200.0
speed = 20.0
plugin = "idm"
"#;

/// The `/policy` messages of a log, as JSON.
fn policy_messages(log: &Path) -> Vec<serde_json::Value> {
    let bytes = std::fs::read(log).unwrap();
    mcap::MessageStream::new(&bytes)
        .unwrap()
        .map(|m| m.unwrap())
        .filter(|m| m.channel.topic == "/policy")
        .map(|m| {
            assert_eq!(m.channel.message_encoding, "json");
            serde_json::from_slice(&m.data).unwrap()
        })
        .collect()
}

#[test]
fn a_model_drives_a_run_that_replays() {
    let dir = scratch("onnx-run");
    put("policy.onnx", &dir.join("policy.onnx"));
    std::fs::write(dir.join("s.toml"), scenario_with(5.0, VEHICLES)).unwrap();
    let out = laneplay(&dir, &["run", "s.toml", "-o", "s.mcap"]);
    assert!(out.status.success(), "{}", stderr(&out));

    let ticks = policy_messages(&dir.join("s.mcap"));
    assert!(
        ticks.len() >= 40,
        "one trace per decision tick, got {}",
        ticks.len()
    );
    // One instance, one batch: both learned vehicles in every tick.
    let vehicles = ticks[0]["vehicles"].as_array().unwrap();
    let names: Vec<&str> = vehicles.iter().map(|v| v["vehicle"].as_str().unwrap()).collect();
    assert_eq!(names, ["learned-1", "learned-2"]);
    for v in vehicles {
        let p: f64 = ["p_keep", "p_left", "p_right"]
            .iter()
            .map(|k| v[*k].as_f64().unwrap())
            .sum();
        assert!((p - 1.0).abs() < 1e-5, "{v}");
        assert!(["keep", "left", "right"].contains(&v["action"].as_str().unwrap()));
        assert_eq!(v["long_mode"], "accel");
    }

    let o = laneplay(&dir, &["replay", "s.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("the logs agree"), "{}", stdout(&o));

    // --no-log: no trace is wanted, and the run still drives.
    let out = laneplay(&dir, &["run", "s.toml", "--no-log"]);
    assert!(out.status.success(), "{}", stderr(&out));
}

#[test]
fn a_bundled_model_is_found_beside_the_plugin() {
    let dir = scratch("onnx-bundled");
    let plugins = dir.join("plugins");
    std::fs::create_dir_all(plugins.join("models")).unwrap();
    std::fs::copy(
        target_dir().join("liblaneplay_onnx.so"),
        plugins.join("liblaneplay_onnx.so"),
    )
    .expect("liblaneplay_onnx.so is built with the workspace (`cargo build --workspace`)");
    put("policy.onnx", &plugins.join("models/tiny.onnx"));
    let vehicles = VEHICLES
        .replace("plugin = \"onnx\"", "plugin = \"plugins/liblaneplay_onnx.so\"")
        .replace("model = \"policy.onnx\"", "model = \"tiny\"");
    std::fs::write(dir.join("s.toml"), scenario_with(2.0, &vehicles)).unwrap();
    let out = laneplay(&dir, &["run", "s.toml", "-o", "s.mcap"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(!policy_messages(&dir.join("s.mcap")).is_empty());
}

#[test]
fn a_model_on_other_features_stops_the_run_at_create() {
    let dir = scratch("onnx-refused");
    put("policy-features-v0.onnx", &dir.join("policy.onnx"));
    std::fs::write(dir.join("s.toml"), scenario_with(2.0, VEHICLES)).unwrap();
    expect_error(
        &dir,
        &["run", "s.toml", "-o", "s.mcap"],
        &["policy.onnx", "laneplay.features.v0", VERSION],
    );
}

#[test]
fn validate_plugin_passes_it_with_a_model() {
    let dir = scratch("onnx-validate");
    let model = dir.join("policy.onnx");
    put("policy.onnx", &model);
    let config = serde_json::json!({ "model": model.display().to_string() }).to_string();
    let lib = target_dir().join("liblaneplay_onnx.so").display().to_string();
    let out = laneplay(&dir, &["validate-plugin", &lib, "--config", &config]);
    assert!(out.status.success(), "{}{}", stdout(&out), stderr(&out));
    assert!(
        stdout(&out).contains("11 of 11 checks passed"),
        "{}",
        stdout(&out)
    );
}

#[test]
fn the_bundled_clone_drives_mixed_traffic_replays_and_is_in_the_league() {
    // The bundled model by name, found in plugins/onnx/models/ (the debug build has no models/
    // folder beside its plugin), in the competition's scenario cut to 40 s.
    let dir = scratch("onnx-bc");
    let text = std::fs::read_to_string(repo_root().join("scenarios/learned-vs-teacher.toml")).unwrap();
    assert!(text.contains("config = { model = \"bc\" }"));
    std::fs::write(
        dir.join("s.toml"),
        text.replace("duration = 120.0", "duration = 40.0"),
    )
    .unwrap();
    let out = laneplay(
        &dir,
        &["run", "s.toml", "-o", "s.mcap", "--summary-json", "s.json"],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    let plugins: Vec<&str> = summary["plugins"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["plugin"].as_str().unwrap())
        .collect();
    assert_eq!(
        plugins,
        [
            "org.laneplay.idm",
            "org.laneplay.onnx",
            "org.laneplay.stackelberg"
        ]
    );
    let learned = &summary["plugins"][1];
    assert!(learned["vehicles"].as_u64().unwrap() > 0 && learned["vehicle_miles"].as_f64().unwrap() > 0.0);
    assert!(!policy_messages(&dir.join("s.mcap")).is_empty());

    let o = laneplay(&dir, &["replay", "s.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("the logs agree"), "{}", stdout(&o));
}
