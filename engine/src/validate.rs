//! A conformance check for plugin authors, in the spirit of clap-validator: each check loads the
//! plugin, drives it through one part of the ABI's contract (docs/plugins.md) and says pass or
//! fail with the reason. `laneplay validate-plugin` runs every check in a process of its own, so a
//! plugin that crashes or hangs in one check fails that check and the others still run.
//!
//! The observations the checks replay are real: six vehicles driven by the plugin itself on a
//! three-lane road for three seconds, as the simulation perceives them (the `decisions` check).

use std::path::Path;
use std::time::Instant;

use laneplay_abi::ffi::{LpDecision, LpObservation};

use crate::plugin::{self, CallError, CreateParams, LoadedPlugin, PluginInstance};
use crate::scenario::Scenario;
use crate::sim::{DecisionBatch, Ending, Frame, Observer, ObserverError, SimOptions, Simulation};
use crate::world::World;

/// One check: its name (what `--check` takes) and what it makes sure of.
#[derive(Debug, Clone, Copy)]
pub struct Check {
    pub name: &'static str,
    pub what: &'static str,
}

/// Every check, in the order they run.
pub const CHECKS: &[Check] = &[
    Check {
        name: "descriptor",
        what: "entry symbol and descriptor: sizes, ABI version, id, version, trace channel",
    },
    Check {
        name: "create-empty",
        what: "create with {} accepts it or refuses it with a message",
    },
    Check {
        name: "create-malformed",
        what: "create with malformed JSON refuses it with a message (or accepts it)",
    },
    Check {
        name: "decide-empty",
        what: "decide with 0 observations",
    },
    Check {
        name: "decisions",
        what: "six vehicles for 3 s: echoed vehicle ids, lanes on the road, finite values",
    },
    Check {
        name: "roads",
        what: "on a curved highway with an on-ramp (ABI 1.3's road fields, the lane frame): valid decisions",
    },
    Check {
        name: "wider-stride",
        what: "observations 64 bytes further apart (a newer host): the same decisions",
    },
    Check {
        name: "deterministic",
        what: "two instances with the same seed: identical decisions",
    },
    Check {
        name: "threads",
        what: "two instances deciding on two threads at once: the same decisions as alone",
    },
    Check {
        name: "fp-environment",
        what: "the floating-point environment is left as it was",
    },
    Check {
        name: "timing",
        what: "time per decision, and no overrun or leak over 20 rounds",
    },
];

/// What a check found.
#[derive(Debug, Clone, PartialEq)]
pub enum Verdict {
    Pass(String),
    Fail(String),
}

const SEED: u64 = 42;

fn params(seed: u64) -> CreateParams {
    CreateParams {
        seed,
        lane_count: 3,
        lane_width_m: 3.75,
        decision_period_s: 0.1,
        physics_dt_s: 0.01,
    }
}

/// Run check `name` on the plugin at `path`, creating instances with `config_json`.
pub fn run_check(name: &str, path: &Path, config_json: &str) -> Verdict {
    match run(name, path, config_json) {
        Ok(found) => Verdict::Pass(found),
        Err(why) => Verdict::Fail(why),
    }
}

fn run(name: &str, path: &Path, config: &str) -> Result<String, String> {
    let loaded = plugin::load(path).map_err(|e| e.to_string())?;
    match name {
        "descriptor" => descriptor(loaded),
        "create-empty" => create_refuses_cleanly(loaded, "{}"),
        "create-malformed" => create_refuses_cleanly(loaded, "{\"laneplay-validate\": [1, 2"),
        "decide-empty" => {
            let mut i = create(loaded, config, SEED)?;
            i.decide(0, 0.0, &[], &mut [], false).map_err(call_failed)?;
            Ok("returned OK".into())
        }
        "decisions" => batches(path, config).map(|b| {
            let n: usize = b.iter().map(|(_, _, o)| o.len()).sum();
            format!("{n} decisions in {} ticks, all valid", b.len())
        }),
        "roads" => batches_on(ROADS, path, config).map(|b| {
            let n: usize = b.iter().map(|(_, _, o)| o.len()).sum();
            let ends = b
                .iter()
                .flat_map(|(_, _, o)| o)
                .filter(|o| o.lane_end_m.is_finite())
                .count();
            format!(
                "{n} decisions in {} ticks ({ends} with the own lane ending ahead), all valid",
                b.len()
            )
        }),
        "wider-stride" => {
            let b = batches(path, config)?;
            let mut plain = create(loaded, config, SEED)?;
            let mut wide = create(loaded, config, SEED)?;
            for (step, t, obs) in &b {
                let (mut x, mut y) = (blank(obs), blank(obs));
                plain.decide(*step, *t, obs, &mut x, false).map_err(call_failed)?;
                wide.decide_with_wider_stride(*step, *t, obs, 64, &mut y)
                    .map_err(call_failed)?;
                same(&x, &y, *step, "with a 64-byte wider observation stride")?;
            }
            Ok(format!("{} ticks decided alike", b.len()))
        }
        "deterministic" => {
            let b = batches(path, config)?;
            let reference = decide_all(loaded, config, &b)?;
            let again = decide_all(loaded, config, &b)?;
            for ((step, _, _), (x, y)) in b.iter().zip(reference.iter().zip(&again)) {
                same(x, y, *step, "by a second instance with the same seed")?;
            }
            Ok(format!("{} ticks decided alike", b.len()))
        }
        "threads" => {
            let b = batches(path, config)?;
            let reference = decide_all(loaded, config, &b)?;
            let results = std::thread::scope(|s| {
                let runs: Vec<_> = (0..2)
                    .map(|_| {
                        s.spawn(|| {
                            (0..10)
                                .map(|_| decide_all(loaded, config, &b))
                                .collect::<Vec<_>>()
                        })
                    })
                    .collect();
                runs.into_iter()
                    .map(|r| r.join().map_err(|_| "a thread panicked".to_string()))
                    .collect::<Result<Vec<_>, _>>()
            })?;
            for round in results.into_iter().flatten() {
                let round = round?;
                for ((step, _, _), (x, y)) in b.iter().zip(reference.iter().zip(&round)) {
                    same(x, y, *step, "on two threads at once")?;
                }
            }
            Ok("2 threads x 10 rounds decided as one instance alone".into())
        }
        "fp-environment" => {
            let b = batches(path, config)?;
            let mut i = create(loaded, config, SEED)?;
            fp_untouched(&i)?;
            for (step, t, obs) in &b {
                let mut d = blank(obs);
                i.decide(*step, *t, obs, &mut d, false).map_err(call_failed)?;
                fp_untouched(&i)?;
            }
            Ok("untouched".into())
        }
        "timing" => {
            let b = batches(path, config)?;
            let mut i = PluginInstance::create(loaded, config, params(SEED), Some(1024), None)
                .map_err(|e| format!("create failed: {e}"))?;
            let mut decisions = 0usize;
            let started = Instant::now();
            for _ in 0..20 {
                for (step, t, obs) in &b {
                    let mut d = blank(obs);
                    i.decide(*step, *t, obs, &mut d, false).map_err(call_failed)?;
                    decisions += obs.len();
                }
            }
            let us = started.elapsed().as_secs_f64() * 1e6 / decisions.max(1) as f64;
            Ok(format!("{us:.2} µs per decision ({decisions} decisions)"))
        }
        other => Err(format!(
            "no check named `{other}`; the checks are {}",
            CHECKS.iter().map(|c| c.name).collect::<Vec<_>>().join(", ")
        )),
    }
}

fn descriptor(l: &LoadedPlugin) -> Result<String, String> {
    let m = &l.meta;
    if m.version.trim().is_empty() {
        return Err("plugin_version is empty: give a version, e.g. \"0.1.0\"".into());
    }
    if !m.id.contains('.') {
        return Err(format!(
            "plugin_id `{}` is not reverse-DNS (e.g. org.example.{}): ids must not collide across plugins",
            m.id, m.id
        ));
    }
    let mut found = format!("{} {} (ABI {}.{})", m.id, m.version, m.abi_major, m.abi_minor);
    if m.description.is_empty() {
        found.push_str("; no description (it helps `laneplay plugins`)");
    }
    if let Some(t) = &m.trace {
        found.push_str(&format!("; traces on {} ({})", t.topic, t.schema_name));
    }
    Ok(found)
}

fn create_refuses_cleanly(l: &'static LoadedPlugin, config: &str) -> Result<String, String> {
    match PluginInstance::create(l, config, params(SEED), None, None) {
        Ok(_) => Ok("accepted (and destroyed)".into()),
        Err(m) if m.starts_with("status ") && m.ends_with("with no message") => Err(format!(
            "refused without a message ({m}): say which key is wrong and what to do"
        )),
        Err(m) if m.contains("no instance") => Err(m),
        Err(m) => Ok(format!("refused: {m}")),
    }
}

fn create(l: &'static LoadedPlugin, config: &str, seed: u64) -> Result<PluginInstance, String> {
    PluginInstance::create(l, config, params(seed), None, None).map_err(|e| {
        format!(
            "create with the config {config} failed: {e}\n  help: give a config it accepts with --config JSON"
        )
    })
}

fn call_failed(e: CallError) -> String {
    format!("decide failed: {e}")
}

fn blank(obs: &[LpObservation]) -> Vec<LpDecision> {
    vec![LpDecision::default(); obs.len()]
}

fn fp_untouched(i: &PluginInstance) -> Result<(), String> {
    match i.warnings().iter().find(|w| w.message.contains("floating-point")) {
        Some(w) => Err(w.message.clone()),
        None => Ok(()),
    }
}

/// Byte-for-byte the same decisions.
fn same(a: &[LpDecision], b: &[LpDecision], step: u64, how: &str) -> Result<(), String> {
    for (k, (x, y)) in a.iter().zip(b).enumerate() {
        let bits = |d: &LpDecision| {
            (
                d.vehicle_id,
                d.target_lane,
                d.long_mode,
                d.long_value.to_bits(),
                d.lane_change_duration_s.to_bits(),
                d.flags,
            )
        };
        if bits(x) != bits(y) {
            return Err(format!(
                "step {step}, decision {k}: decided differently {how}: {x:?} vs {y:?}"
            ));
        }
    }
    Ok(())
}

fn decide_all(
    l: &'static LoadedPlugin,
    config: &str,
    b: &[(u64, f64, Vec<LpObservation>)],
) -> Result<Vec<Vec<LpDecision>>, String> {
    let mut i = create(l, config, SEED)?;
    b.iter()
        .map(|(step, t, obs)| {
            let mut d = blank(obs);
            i.decide(*step, *t, obs, &mut d, false).map_err(call_failed)?;
            Ok(d)
        })
        .collect()
}

/// The road the checks' observations come from: six vehicles over three lanes, close enough to
/// see each other, driven by the plugin under test.
const ROAD: &str = r#"name = "validate-plugin"
duration = 3.0
seed = 42
[road]
lanes = 3
length = 2000.0
[[vehicle]]
id = "v1"
lane = 1
x = 60.0
speed = 30.0
plugin = "P"
[[vehicle]]
id = "v2"
lane = 2
x = 40.0
speed = 27.0
plugin = "P"
[[vehicle]]
id = "v3"
lane = 3
x = 80.0
speed = 24.0
plugin = "P"
[[vehicle]]
id = "v4"
lane = 2
x = 95.0
speed = 22.0
plugin = "P"
[[vehicle]]
id = "v5"
lane = 1
x = 20.0
speed = 33.0
plugin = "P"
[[vehicle]]
id = "v6"
lane = 3
x = 30.0
speed = 26.0
q = 0.8
plugin = "P"
"#;

/// Every decision tick's observations from a short run the plugin drives: (step, t, batch).
/// The run checks every decision as any run does, so a bad one fails here with its message.
fn batches(path: &Path, config: &str) -> Result<Vec<(u64, f64, Vec<LpObservation>)>, String> {
    batches_on(ROAD, path, config)
}

/// A curved highway with an on-ramp (`road::highway`): two drivers on the acceleration lane,
/// whose end ABI 1.3 tells them, and four on the main road ahead of and into the curve.
const ROADS: &str = r#"name = "validate-plugin-roads"
duration = 6.0
seed = 42
[road]
lanes = 2
length = 1500.0
[[road.on_ramp]]
at = 200.0
length = 120.0
taper = 40.0
[[road.curve]]
at = 450.0
length = 400.0
radius = 200.0
[[vehicle]]
id = "r1"
road = "main-1"
lane = 3
x = 40.0
speed = 22.0
plugin = "P"
[[vehicle]]
id = "r2"
road = "main-1"
lane = 3
x = 10.0
speed = 20.0
plugin = "P"
[[vehicle]]
id = "m1"
road = "main-1"
lane = 1
x = 150.0
speed = 25.0
plugin = "P"
[[vehicle]]
id = "m2"
road = "main-1"
lane = 2
x = 120.0
speed = 24.0
plugin = "P"
[[vehicle]]
id = "m3"
road = "main-1"
lane = 2
x = 60.0
speed = 27.0
plugin = "P"
[[vehicle]]
id = "m4"
lane = 1
x = 150.0
speed = 28.0
plugin = "P"
"#;

fn batches_on(road: &str, path: &Path, config: &str) -> Result<Vec<(u64, f64, Vec<LpObservation>)>, String> {
    let text = road.replace(
        "plugin = \"P\"",
        &format!("plugin = {:?}", path.display().to_string()),
    );
    let mut scenario = Scenario::from_str(&text, None).map_err(|e| e.to_string())?;
    for v in &mut scenario.vehicles {
        v.config_json = config.to_string();
    }
    // A leak stops the run soon, rather than after gigabytes.
    let spec = crate::scenario::PluginRunSpec {
        memory_limit_mb: Some(1024),
        ..Default::default()
    };
    scenario.plugins.insert(path.display().to_string(), spec);
    let options = SimOptions {
        decide_timeout_s: Some(0.0),
        ..Default::default()
    };
    let sim = Simulation::new(&scenario, &options).map_err(|e| e.to_string())?;
    let mut capture = Capture::default();
    sim.run(Some(&mut capture)).map_err(|e| e.to_string())?;
    Ok(capture.batches)
}

#[derive(Default)]
struct Capture {
    batches: Vec<(u64, f64, Vec<LpObservation>)>,
}

impl Observer for Capture {
    fn run_started(&mut self, _: &str) -> Result<(), ObserverError> {
        Ok(())
    }
    fn decided(&mut self, _: &World, batch: &DecisionBatch<'_>) -> Result<(), ObserverError> {
        let t = batch.observations.first().map_or(0.0, |o| o.t_s);
        self.batches.push((batch.step, t, batch.observations.to_vec()));
        Ok(())
    }
    fn tick_decided(&mut self, _: u64) -> Result<(), ObserverError> {
        Ok(())
    }
    fn stepped(&mut self, _: &Frame<'_>) -> Result<(), ObserverError> {
        Ok(())
    }
    fn run_ended(&mut self, _: &Ending<'_>, _: &str) -> Result<(), ObserverError> {
        Ok(())
    }
    fn finish(&mut self) -> Result<Option<std::path::PathBuf>, ObserverError> {
        Ok(None)
    }
}
