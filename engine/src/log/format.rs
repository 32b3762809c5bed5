//! The log format, written down once: every topic, schema name, metadata record and key the
//! log carries, the format version and which logs this engine can re-simulate. Every writer and
//! reader of a log takes its names from here (docs/log-format.md is the same for people).

use std::collections::BTreeMap;

/// Our own topics (protobuf, schemas/laneplay.proto) and the viewer topics (Foxglove's schemas).
pub mod topic {
    /// `laneplay.VehicleStates`, every physics step.
    pub const VEHICLES: &str = "/laneplay/vehicles";
    /// `laneplay.DecisionTick`, every decision tick.
    pub const DECISIONS: &str = "/laneplay/decisions";
    /// `laneplay.CollisionPairs`, every physics step.
    pub const COLLISION: &str = "/laneplay/collision";
    /// `laneplay.Event`, on event.
    pub const EVENTS: &str = "/laneplay/events";
    /// `foxglove.FrameTransforms`, every `viewer_every` steps (default 20 Hz).
    pub const TF: &str = "/tf";
    /// `foxglove.SceneUpdate`: the vehicles, once a simulated second.
    pub const SCENE: &str = "/scene";
    /// `foxglove.SceneUpdate`: the road, once a simulated second.
    pub const ROAD: &str = "/road";
    /// `foxglove.Log`: the events as sentences.
    pub const LOG: &str = "/log";
}

/// Schema names of our own topics' messages.
pub mod schema_name {
    pub const VEHICLE_STATES: &str = "laneplay.VehicleStates";
    pub const DECISION_TICK: &str = "laneplay.DecisionTick";
    pub const COLLISION_PAIRS: &str = "laneplay.CollisionPairs";
    pub const EVENT: &str = "laneplay.Event";
}

/// The message and schema encoding of every topic laneplay writes itself.
pub const PROTOBUF: &str = "protobuf";

/// The viewer frames: the world, and one per vehicle that its entity is locked to.
pub const WORLD_FRAME: &str = "world";
pub fn vehicle_frame(id: &str) -> String {
    format!("vehicle/{id}")
}

/// The `plugin` a prop is logged with (props have no plugin).
pub use crate::world::PROP_LABEL;

/// Metadata records and their keys.
pub mod metadata {
    /// The run: engine, format, scenario, seed, timing, counts.
    pub const RUN: &str = "laneplay";
    /// One record per plugin file, `laneplay.plugin.0`, `.1`, ...
    pub const PLUGIN_PREFIX: &str = "laneplay.plugin.";
    /// The agent log of a `--replay-agents` run.
    pub const REPLAY_AGENTS: &str = "laneplay.replay_agents";
    /// How the run ended, written last: every finished log has it.
    pub const OUTCOME: &str = "laneplay.outcome";
    /// Written by `laneplay recover` on the log it rebuilt from a cut file.
    pub const RECOVERED: &str = "laneplay.recovered";

    pub fn plugin_record(index: usize) -> String {
        format!("{PLUGIN_PREFIX}{index}")
    }

    /// One record per FMU file the run's vehicles move by (docs/fmi.md): `laneplay.fmu.0`, ...
    pub const FMU_PREFIX: &str = "laneplay.fmu.";

    pub fn fmu_record(index: usize) -> String {
        format!("{FMU_PREFIX}{index}")
    }

    /// Keys of a `laneplay.fmu.N` record.
    pub mod fmu {
        /// The scenario's `fmu = ...` value.
        pub const REFERENCE: &str = "reference";
        pub const FILE: &str = "file";
        pub const MODEL_NAME: &str = "model_name";
        /// FMI 2.0's guid, FMI 3.0's instantiation token.
        pub const TOKEN: &str = "instantiation_token";
        pub const FMI_VERSION: &str = "fmi_version";
        pub const GENERATION_TOOL: &str = "generation_tool";
        pub const SHA256: &str = "sha256";
    }

    /// Keys of the `laneplay` record.
    pub mod run {
        pub const ENGINE: &str = "engine";
        pub const ENGINE_VERSION: &str = "engine_version";
        pub const LOG_FORMAT: &str = "log_format";
        pub const SCENARIO: &str = "scenario";
        pub const SCENARIO_FILE: &str = "scenario_file";
        pub const SEED: &str = "seed";
        pub const DURATION_S: &str = "duration_s";
        pub const PHYSICS_DT_S: &str = "physics_dt_s";
        pub const DECISION_PERIOD_S: &str = "decision_period_s";
        pub const VEHICLES: &str = "vehicles";
        pub const PLUGINS: &str = "plugins";
    }

    /// Keys of a `laneplay.plugin.N` record.
    pub mod plugin {
        /// The scenario's `plugin = ...` value.
        pub const REFERENCE: &str = "reference";
        pub const ID: &str = "id";
        pub const VERSION: &str = "version";
        pub const SHA256: &str = "sha256";
        pub const FILE: &str = "file";
        pub const ABI: &str = "abi";
    }

    /// Keys of the `laneplay.outcome` record.
    pub mod outcome {
        /// completed, failed or interrupted.
        pub const OUTCOME: &str = "outcome";
        /// Why it did not complete (absent when it did).
        pub const REASON: &str = "reason";
        /// The last step written.
        pub const STEP: &str = "step";
        pub const T_S: &str = "t_s";
    }

    /// Keys of the `laneplay.recovered` record.
    pub mod recovered {
        /// The cut file it was rebuilt from.
        pub const FROM: &str = "from";
        /// How many messages, and up to which log time (ns), were saved.
        pub const MESSAGES: &str = "messages";
        pub const LAST_LOG_TIME_NS: &str = "last_log_time_ns";
        /// Why the rest could not be read.
        pub const CUT: &str = "cut";
    }

    /// Keys of the `laneplay.replay_agents` record.
    pub mod replay_agents {
        /// The agent log as the run was given it.
        pub const LOG: &str = "log";
        pub const SHA256: &str = "sha256";
        /// Comma-separated ids.
        pub const EGOS: &str = "egos";
        /// Set when the agents are a recording imported by `laneplay import` (`log` is then the
        /// recording's file, `sha256` the digest of its files): its format (`highd`, `ngsim`,
        /// `commonroad`) and the importer's options.
        pub const FORMAT: &str = "format";
        pub const OPTIONS: &str = "options";
        /// Set when the run replays the agent log from one of its steps on (a closed-loop run in
        /// a person's place starts where they entered): that step, in the agent log's steps.
        pub const FROM_STEP: &str = "from_step";
    }
}

/// The value of the `engine` key.
pub const ENGINE: &str = "laneplay";

/// This engine's version, written as `engine_version`.
pub const ENGINE_VERSION: &str = env!("CARGO_PKG_VERSION");

/// The MCAP header's library string.
pub fn library() -> String {
    format!("{ENGINE} {ENGINE_VERSION}")
}

/// The media type of the scenario attachment (the scenario file, verbatim).
pub const SCENARIO_MEDIA_TYPE: &str = "application/toml";

/// The media type of the road attachment: the OpenDRIVE file the scenario's road was read from,
/// verbatim, named by its path as the scenario gives it (a run on the straight highway or the
/// native `[road]` shapes has none).
pub const ROAD_MEDIA_TYPE: &str = "application/x-opendrive+xml";

/// The log formats this engine reads. A new format number means what is recorded changed, so
/// an older log cannot be compared with a new run field by field. Format 2 added the vehicle
/// footprint (`length`, `width`) to `/laneplay/vehicles` and the start events of props' lane
/// changes, and came with a physics fix (a vehicle that left the road is no longer followed).
pub const LOG_FORMATS: &[&str] = &["2"];

/// The format this engine writes.
pub const LOG_FORMAT: &str = "2";

/// Can this engine re-simulate a log written by `engine_version` in `log_format`? The rule is
/// Cargo's semver rule: the same major version (for 0.x, the same minor) promises the same
/// physics, scenario language and log format, so a divergence is the plugin's or the patch's
/// (noticed, not refused); another major (0.x: minor) version may have changed any of them,
/// so a divergence would say nothing and replay refuses.
pub fn compatibility(
    engine_version: Option<&str>,
    log_format: Option<&str>,
) -> Result<Option<String>, String> {
    let ours = ENGINE_VERSION;
    let help = "\n  help: replay it with the laneplay version that wrote it, or re-record it with this one (`laneplay diff` compares any two logs)";
    let Some(theirs) = engine_version else {
        return Err(format!(
            "the log does not say which laneplay version wrote it (no engine_version in its `laneplay` metadata){help}"
        ));
    };
    match log_format {
        Some(f) if LOG_FORMATS.contains(&f) => {}
        f => {
            return Err(format!(
                "the log has log_format {}, this laneplay ({ours}) reads log_format {}{help}",
                f.unwrap_or("(none)"),
                LOG_FORMATS.join(", ")
            ));
        }
    }
    let series = |v: &str| -> Option<(u64, u64)> {
        let mut parts = v.split(['.', '-', '+']);
        let major = parts.next()?.parse().ok()?;
        let minor = parts.next()?.parse().ok()?;
        Some(if major == 0 { (0, minor) } else { (major, 0) })
    };
    match (series(theirs), series(ours)) {
        (Some(a), Some(b)) if a == b => Ok((theirs != ours).then(|| {
            format!("the log was written by laneplay {theirs}, this is {ours}: a divergence may come from the engine")
        })),
        (Some(_), _) => Err(format!(
            "the log was written by laneplay {theirs}, which is not compatible with this laneplay ({ours}): physics, scenarios or the log format may differ between them{help}"
        )),
        (None, _) => Err(format!(
            "the log's engine_version `{theirs}` is not a version number (MAJOR.MINOR.PATCH){help}"
        )),
    }
}

/// A number from a metadata record, or why it cannot be had (`path` names the log).
pub fn metadata_number<T: std::str::FromStr>(
    record: &BTreeMap<String, String>,
    key: &str,
    path: &std::path::Path,
) -> Result<T, String>
where
    T::Err: std::fmt::Display,
{
    let p = path.display();
    let Some(text) = record.get(key) else {
        return Err(format!("{p}: the `laneplay` metadata record has no `{key}`"));
    };
    text.parse().map_err(|e| format!("{p}: metadata {key}: {e}"))
}
