//! `laneplay replay LOG.mcap`: the engine is deterministic, so a log is a test case. Replay
//! re-runs a log from what it carries (the scenario attachment, the seed and duration, the
//! plugins by sha256, the agent log of a `--replay-agents` run) and compares every message the
//! re-run makes with the recorded one as it is made: an unchanged engine and unchanged plugins
//! must give no divergence, and a changed one shows where its behaviour first moved.
//!
//! It sits above the simulation and the log: the re-run is an ordinary [`Simulation`] whose
//! observer is the log's [`Recorder`] writing into a [`Comparison`] instead of a file, so the
//! messages compared are the bytes a logged run would write.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use crate::import;
use crate::log::diff::{DiffReport, MsgView, StreamCompare, read_ahead};
use crate::log::format::{self, metadata, metadata_number};
use crate::log::read::{LogError, LogFile};
use crate::log::sink::{ChannelSpec, MessageSink, RecordError};
use crate::log::tracks;
use crate::log::write::{RecordOptions, Recorder};
use crate::scenario::Scenario;
use crate::sim::{AgentTracks, SimOptions, Simulation};

/// Every failure of `replay`, as one sentence saying what, where and what to do.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ReplayError(pub String);

impl From<LogError> for ReplayError {
    fn from(e: LogError) -> ReplayError {
        ReplayError(e.to_string())
    }
}

fn fail<T>(message: impl Into<String>) -> Result<T, ReplayError> {
    Err(ReplayError(message.into()))
}

/// What `replay` needs from the caller.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// `--plugin NAME=PATH`, as for `laneplay run`.
    pub plugin_overrides: BTreeMap<String, PathBuf>,
    pub tolerance: f64,
    /// `--agents PATH`: where the agent log of a `--replay-agents` run is now.
    pub agents: Option<PathBuf>,
    /// `--threads 1`: the re-run on one thread (any count gives the same run).
    pub threads: crate::sim::Threads,
}

/// The run a replay re-created, and how it compares with the log.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    pub scenario: String,
    pub seed: u64,
    pub duration_s: f64,
    pub report: DiffReport,
}

/// The agent log and egos a `run --replay-agents` log was recorded with. The agents are found
/// at `--agents`, else where the run was given them (from the current folder, then from the
/// log's folder), and must be the same file (sha256): other agents would be another test.
fn agents_of(
    record: &BTreeMap<String, String>,
    log_path: &Path,
    given: Option<&Path>,
    notice: &mut impl FnMut(String),
) -> Result<(AgentTracks, Vec<String>), ReplayError> {
    use metadata::replay_agents as key;
    let p = log_path.display();
    let get = |k: &str| record.get(k).map_or("", String::as_str);
    let (recorded, sha) = (get(key::LOG), get(key::SHA256));
    let egos: Vec<String> = get(key::EGOS)
        .split(',')
        .filter(|e| !e.is_empty())
        .map(String::from)
        .collect();
    let candidates: Vec<PathBuf> = match given {
        Some(g) => vec![g.to_path_buf()],
        None => {
            let beside = log_path.parent().unwrap_or(Path::new(".")).join(recorded);
            let mut c = vec![PathBuf::from(recorded)];
            if beside != c[0] {
                c.push(beside);
            }
            c
        }
    };
    // An imported recording is imported again, the same way, from its files.
    let import = match record.get(key::FORMAT) {
        None => None,
        Some(f) => {
            let Some(format) = import::Format::from_name(f) else {
                return fail(format!(
                    "{p}: its agents were imported from `{f}`, a format this laneplay does not read"
                ));
            };
            let options = import::ImportOptions::from_text(get(key::OPTIONS))
                .map_err(|e| ReplayError(format!("{p}: {e}")))?;
            Some((format, options))
        }
    };
    let mut mismatch = None;
    for path in candidates.iter().filter(|c| c.is_file()) {
        let mut agents = match &import {
            None => tracks::read(path, notice)?,
            Some((format, options)) => {
                import::read(*format, path, options)
                    .map_err(|e| ReplayError(e.to_string()))?
                    .tracks
            }
        };
        if agents.sha256 == sha {
            // The agent log keeps the name the recorded run gave it, wherever it was found, so
            // the log's texts and metadata compare equal.
            agents.name = recorded.to_string();
            let from: u64 = match record.get(key::FROM_STEP) {
                None => 0,
                Some(s) => s
                    .parse()
                    .map_err(|_| ReplayError(format!("{p}: {} `{s}` is not a step", key::FROM_STEP)))?,
            };
            return Ok((agents.starting_at(from), egos));
        }
        mismatch.get_or_insert((path.clone(), agents.sha256));
    }
    if let Some((path, found)) = mismatch {
        return fail(format!(
            "{}: this agent log is not the one {p} was recorded with (sha256 {}… vs {}…): its agents would drive differently\n  help: give the original with --agents PATH",
            path.display(),
            found.chars().take(12).collect::<String>(),
            sha.chars().take(12).collect::<String>()
        ));
    }
    fail(format!(
        "{p} was recorded with log-replay agents from {recorded} (egos {}), and that log is not at {}\n  help: give it with --agents PATH",
        egos.join(","),
        candidates
            .iter()
            .map(|c| c.display().to_string())
            .collect::<Vec<_>>()
            .join(" or ")
    ))
}

/// Replay's message sink: every message the re-run makes is compared with the recorded one as
/// it is made, and nothing is kept.
pub struct Comparison {
    compare: StreamCompare,
    /// Channel id -> topic.
    topics: Vec<String>,
    label: PathBuf,
}

impl MessageSink for Comparison {
    fn path(&self) -> &Path {
        &self.label
    }

    fn add_channel(&mut self, spec: &ChannelSpec<'_>) -> Result<u16, RecordError> {
        let id = u16::try_from(self.topics.len()).map_err(|_| RecordError {
            path: self.label.clone(),
            cause: "too many channels".into(),
        })?;
        self.topics.push(spec.topic.to_string());
        Ok(id)
    }

    fn write(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        let topic = &self.topics[usize::from(channel)];
        self.compare.push_run(
            topic,
            MsgView {
                log_time: log_time_ns,
                data,
            },
        );
        Ok(())
    }

    fn metadata(&mut self, _: &str, _: &BTreeMap<String, String>) -> Result<(), RecordError> {
        Ok(())
    }

    fn finish(&mut self) -> Result<Option<PathBuf>, RecordError> {
        Ok(None)
    }
}

/// `laneplay replay`: re-run `log_path` from its scenario attachment, seed, duration and
/// plugins, and diff the new run against it. `notice` gets what the user should know but that
/// does not stop the replay (a plugin whose file changed, another engine version).
pub fn replay(
    log_path: &Path,
    options: &ReplayOptions,
    mut notice: impl FnMut(String),
) -> Result<ReplayOutcome, ReplayError> {
    let p = log_path.display().to_string();
    let recorded = LogFile::open(log_path)?;
    let head = recorded.summary();
    let meta = head.run_metadata(log_path, &mut notice)?;
    let Some((name, data)) = head.scenario_attachment() else {
        return fail(format!(
            "{p} has no scenario attachment (an {} attachment holding the scenario file): it cannot be replayed",
            format::SCENARIO_MEDIA_TYPE
        ));
    };
    let Ok(text) = std::str::from_utf8(data) else {
        return fail(format!("{p}: the scenario attachment {name} is not UTF-8 text"));
    };
    let seed: u64 = metadata_number(meta, metadata::run::SEED, log_path).map_err(ReplayError)?;
    let duration_s: f64 = metadata_number(meta, metadata::run::DURATION_S, log_path).map_err(ReplayError)?;
    // The road the run drove on, from the log (an OpenDRIVE file need not be where it was).
    let road = match head.road_attachment() {
        Some((road_name, bytes)) => match std::str::from_utf8(bytes) {
            Ok(t) => Some(t),
            Err(_) => return fail(format!("{p}: the road attachment {road_name} is not UTF-8 text")),
        },
        None => None,
    };
    let scenario = Scenario::from_str_with_road(text, None, road)
        .map_err(|e| ReplayError(e.with_file(format!("{p} (attachment {name})")).to_string()))?;

    // Relative plugin paths resolve against the current folder (the scenario text carries no
    // folder of its own), exactly as the simulation below will resolve them.
    let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
    // `./lib.so` joined to `.` reads `././lib.so`; people want the folder it was looked in.
    let shown = |path: &Path| {
        let clean: PathBuf = path
            .components()
            .filter(|c| *c != std::path::Component::CurDir)
            .collect();
        cwd.join(clean).display().to_string()
    };
    for (record, m) in head.metadata.range(metadata::PLUGIN_PREFIX.to_string()..) {
        if !record.starts_with(metadata::PLUGIN_PREFIX) {
            break;
        }
        use metadata::plugin as key;
        let get = |k: &str| m.get(k).map_or("", String::as_str);
        let (reference, id, sha) = (get(key::REFERENCE), get(key::ID), get(key::SHA256));
        let path = crate::plugin::resolve(reference, &options.plugin_overrides, Path::new(".")).map_err(|e| {
            ReplayError(format!(
                "plugin {id} (`{reference}` in the scenario) cannot be found: {e}\n  help: map it with --plugin {reference}=PATH"
            ))
        })?;
        // Only the file's hash: the run below loads it (in process or in its own, as the
        // scenario says).
        let found = crate::plugin::file_sha256(&path).map_err(|e| {
            let cause = match e {
                crate::plugin::PluginError::FileNotFound { .. } => "there is no such file".to_string(),
                other => other.to_string(),
            };
            ReplayError(format!(
                "plugin {id} (`{reference}` in the scenario): looked for {} (replay takes relative plugin paths from the current folder): {cause}\n  help: run replay where the run was made, or map the plugin with --plugin {reference}=PATH (the log recorded the file {})",
                shown(&path),
                get(key::FILE)
            ))
        })?;
        if found != sha {
            let short = |s: &str| s.chars().take(12).collect::<String>();
            notice(format!(
                "plugin {id}: the file differs from the recorded one (sha256 {}… vs {}…, {}): this replay tests the new build",
                short(sha),
                short(&found),
                shown(&path)
            ));
        }
    }

    // The FMUs the vehicles moved by: the run below opens them where the scenario says, from
    // the current folder; their files are checked against the ones the log recorded.
    for (record, m) in head.metadata.range(metadata::FMU_PREFIX.to_string()..) {
        if !record.starts_with(metadata::FMU_PREFIX) {
            break;
        }
        use metadata::fmu as key;
        let get = |k: &str| m.get(k).map_or("", String::as_str);
        let (reference, sha) = (get(key::REFERENCE), get(key::SHA256));
        let path = Path::new(reference);
        let found = crate::plugin::file_sha256(path).map_err(|e| {
            let cause = match e {
                crate::plugin::PluginError::FileNotFound { .. } => "there is no such file".to_string(),
                other => other.to_string(),
            };
            ReplayError(format!(
                "FMU `{reference}` (the scenario's `dynamics.fmu`): looked for {} (replay takes relative paths from the current folder): {cause}\n  help: run replay where the run was made (the log recorded the file {}, sha256 {})",
                shown(path),
                get(key::FILE),
                sha
            ))
        })?;
        if found != sha {
            let short = |s: &str| s.chars().take(12).collect::<String>();
            notice(format!(
                "FMU `{reference}`: the file differs from the recorded one (sha256 {}… vs {}…, {}, instantiation token {}): this replay tests the new file",
                short(sha),
                short(&found),
                shown(path),
                get(key::TOKEN)
            ));
        }
    }

    let sim_options = SimOptions {
        seed: Some(seed),
        duration_s: Some(duration_s),
        plugin_overrides: options.plugin_overrides.clone(),
        // The log's run was made once already, with --allow-large if it needed it; re-running
        // it is what replay is asked to do.
        allow_large: true,
        threads: options.threads,
        ..Default::default()
    };
    let sim = match head.metadata.get(metadata::REPLAY_AGENTS) {
        None => Simulation::new(&scenario, &sim_options),
        Some(a) => {
            let (agents, egos) = agents_of(a, log_path, options.agents.as_deref(), &mut notice)?;
            Simulation::with_replay_agents(&scenario, &sim_options, agents, &egos, &mut notice)
        }
    }
    .map_err(|e| ReplayError(e.to_string()))?;
    // The recorded log is read (and decompressed) on a second thread while the run is made on
    // this one, and every message the run makes is compared with the recorded one as it is
    // made: no second log is written or read back, which is what keeps replay faster than the
    // run it replays. The comparison (which owns the receiving end) lives inside the scope, so
    // however the run ends, an error or a panic, it is dropped before the scope waits for the
    // reader, and the reader's next send fails and ends it.
    let record_options = RecordOptions::of(&scenario);
    let report = std::thread::scope(|scope| {
        let sink = Comparison {
            compare: StreamCompare::new(read_ahead(scope, &recorded)?, options.tolerance),
            topics: Vec::new(),
            label: PathBuf::from("<replay>"),
        };
        let mut recorder = Recorder::new(sink, sim.run_info(), record_options, sim.world())
            .map_err(|e| ReplayError(e.to_string()))?;
        if let Err(e) = sim.run(Some(&mut recorder)) {
            // A log of a failed run replays when the re-run fails the same way, at the same
            // place: then the messages up to there are compared as any others.
            let recorded = head
                .metadata
                .get(metadata::OUTCOME)
                .and_then(|m| m.get(metadata::outcome::REASON));
            if recorded != Some(&e.to_string()) {
                return Err(ReplayError(format!("the replayed run failed: {e}")));
            }
            notice(format!(
                "the recorded run failed, and the replay failed the same way: {e}"
            ));
        }
        Ok::<_, ReplayError>(recorder.into_sink().compare.finish()?)
    })?;
    Ok(ReplayOutcome {
        scenario: scenario.name.clone(),
        seed,
        duration_s,
        report,
    })
}
