//! The MCAP file a run writes (the `mcap` crate): zstd chunks, chunk and message indexes, a
//! summary and statistics, so viewers seek instantly and `laneplay replay` needs nothing else.
//! Header, metadata and the scenario attachment are written on creation, then the channels and
//! messages the recorder hands over, then the summary at the end. zstd runs with a fixed worker
//! count, so the same run gives the same bytes. The file is written as `NAME.partial` and
//! renamed when it is finished, whether the run completed, failed or was interrupted (its
//! `laneplay.outcome` metadata says which); a `.partial` left behind means the process itself
//! died (`laneplay recover` turns it into a log). The recorder closes a chunk every simulated
//! second (and the header is written out at once), so such a file loses at most the last second.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};

use mcap::records::{MessageHeader, Metadata};

use super::format::{self, metadata};
use super::sink::{ChannelSpec, MessageSink, RecordError, SharedSink, err};
use crate::sim::RunInfo;

/// How every log laneplay writes is laid out (`laneplay recover` writes its logs the same way).
pub fn write_options() -> mcap::WriteOptions {
    mcap::WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(1)
        // A fixed worker count keeps the compressed bytes identical on every machine.
        .compression_threads(1)
        .chunk_size(Some(4 * 1024 * 1024))
        .library(format::library())
}

/// An MCAP log file: header, metadata and the scenario attachment on creation, then the
/// channels and messages, and the summary and indexes at the end.
///
/// The file is behind a lock so that another thread can finish it through a [`FileHandle`]:
/// the watchdog does, when a plugin call hangs and the run's own thread cannot.
pub struct McapFile {
    handle: FileHandle,
}

/// The open file, shared: what writes to it and what finishes it.
#[derive(Clone)]
pub struct FileHandle {
    state: Arc<Mutex<State>>,
    final_path: PathBuf,
    partial_path: PathBuf,
}

struct State {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    /// Per channel id, the last message sequence number.
    sequence: BTreeMap<u16, u32>,
    /// The latest log time written.
    last_log_time_ns: u64,
}

impl McapFile {
    /// Open `path` (as `path.partial`) and write the header, the run's metadata and the
    /// scenario attachment. `vehicles` is the number of vehicles the run starts with.
    pub fn create(path: &Path, info: &RunInfo, vehicles: usize) -> Result<McapFile, RecordError> {
        let partial_path = {
            let mut p = path.as_os_str().to_owned();
            p.push(".partial");
            PathBuf::from(p)
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(path, e))?;
        }
        let file = File::create(&partial_path).map_err(|e| err(path, e))?;
        let mut writer = write_options()
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| err(path, e))?;
        // Metadata and attachments live outside chunks; writing them first keeps the first chunk
        // from holding only schema and channel records, which has no message index (Foxglove
        // refuses such a chunk).
        use metadata::{plugin as pk, replay_agents as ak, run as rk};
        let run = BTreeMap::from([
            (rk::ENGINE, format::ENGINE.to_string()),
            (rk::ENGINE_VERSION, format::ENGINE_VERSION.to_string()),
            (rk::LOG_FORMAT, format::LOG_FORMAT.to_string()),
            (rk::SCENARIO, info.scenario_name.clone()),
            (rk::SCENARIO_FILE, info.scenario_file_name.clone()),
            (rk::SEED, info.seed.to_string()),
            (rk::DURATION_S, info.duration_s.to_string()),
            (rk::PHYSICS_DT_S, info.physics_dt_s.to_string()),
            (rk::DECISION_PERIOD_S, info.decision_period_s.to_string()),
            (rk::VEHICLES, vehicles.to_string()),
            (rk::PLUGINS, info.plugins.len().to_string()),
        ]);
        let mut records = vec![(metadata::RUN.to_string(), run)];
        for (i, p) in info.plugins.iter().enumerate() {
            let m = BTreeMap::from([
                (pk::REFERENCE, p.reference.clone()),
                (pk::ID, p.id.clone()),
                (pk::VERSION, p.version.clone()),
                (pk::SHA256, p.sha256.clone()),
                (pk::FILE, p.file_name.clone()),
                (pk::ABI, p.abi.clone()),
            ]);
            records.push((metadata::plugin_record(i), m));
        }
        if let Some(a) = &info.replay_agents {
            let m = BTreeMap::from([
                (ak::LOG, a.log.clone()),
                (ak::SHA256, a.sha256.clone()),
                (ak::EGOS, a.egos.join(",")),
            ]);
            records.push((metadata::REPLAY_AGENTS.to_string(), m));
        }
        for (name, m) in records {
            let metadata = m.into_iter().map(|(k, v)| (k.to_string(), v)).collect();
            writer
                .write_metadata(&Metadata { name, metadata })
                .map_err(|e| err(path, e))?;
        }
        writer
            .attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: info.scenario_file_name.clone(),
                media_type: format::SCENARIO_MEDIA_TYPE.into(),
                data: Cow::Borrowed(info.scenario_text.as_bytes()),
            })
            .map_err(|e| err(path, e))?;
        // On disk at once: a process that dies later leaves a file `laneplay recover` can read.
        writer.flush().map_err(|e| err(path, e))?;
        crate::plugin::log_opened(true);
        Ok(McapFile {
            handle: FileHandle {
                state: Arc::new(Mutex::new(State {
                    writer: Some(writer),
                    sequence: BTreeMap::new(),
                    last_log_time_ns: 0,
                })),
                final_path: path.to_path_buf(),
                partial_path,
            },
        })
    }
}

impl FileHandle {
    /// Run `f` on the writer, if the file is not finished yet.
    fn with<T>(
        &self,
        f: impl FnOnce(&mut State, &mut mcap::Writer<BufWriter<File>>) -> Result<T, mcap::McapError>,
    ) -> Result<T, RecordError> {
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let mut writer = state
            .writer
            .take()
            .ok_or_else(|| err(&self.final_path, "the log is already finished"))?;
        let r = f(&mut state, &mut writer);
        state.writer = Some(writer);
        r.map_err(|e| err(&self.final_path, e))
    }

    pub fn path(&self) -> &Path {
        &self.final_path
    }

    /// The latest log time written, ns.
    pub fn last_log_time_ns(&self) -> u64 {
        self.state
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .last_log_time_ns
    }

    pub fn write(&self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        self.with(|state, w| {
            let seq = state.sequence.entry(channel).or_insert(0);
            *seq += 1;
            state.last_log_time_ns = state.last_log_time_ns.max(log_time_ns);
            let header = MessageHeader {
                channel_id: channel,
                sequence: *seq,
                log_time: log_time_ns,
                publish_time: log_time_ns,
            };
            w.write_to_known_channel(&header, data)
        })
    }

    pub fn metadata(&self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError> {
        let record = Metadata {
            name: name.to_string(),
            metadata: entries.clone(),
        };
        self.with(|_, w| w.write_metadata(&record))
    }

    /// Write the summary and indexes, then move the file into place. Finishing twice is
    /// finishing once.
    pub fn finish(&self) -> Result<PathBuf, RecordError> {
        let path = self.final_path.clone();
        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let Some(mut writer) = state.writer.take() else {
            return Ok(path);
        };
        crate::plugin::log_opened(false);
        writer.finish().map_err(|e| err(&path, e))?;
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| err(&path, e.error()))?;
        file.sync_all().map_err(|e| err(&path, e))?;
        std::fs::rename(&self.partial_path, &path).map_err(|e| err(&path, e))?;
        Ok(path)
    }
}

impl MessageSink for McapFile {
    fn path(&self) -> &Path {
        &self.handle.final_path
    }

    fn add_channel(&mut self, spec: &ChannelSpec<'_>) -> Result<u16, RecordError> {
        self.handle.with(|_, w| {
            let schema = w.add_schema(spec.schema_name, spec.schema_encoding, spec.schema)?;
            w.add_channel(schema, spec.topic, spec.message_encoding, &BTreeMap::new())
        })
    }

    fn write(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        self.handle.write(channel, log_time_ns, data)
    }

    fn finish(&mut self) -> Result<Option<PathBuf>, RecordError> {
        self.handle.finish().map(Some)
    }

    fn metadata(&mut self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError> {
        self.handle.metadata(name, entries)
    }

    /// Close the chunk under way and write it out.
    fn flush(&mut self) -> Result<(), RecordError> {
        self.handle.with(|_, w| w.flush())
    }

    fn shared(&self) -> Option<Arc<dyn SharedSink>> {
        Some(Arc::new(self.handle.clone()))
    }
}

impl SharedSink for FileHandle {
    fn write(&self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        FileHandle::write(self, channel, log_time_ns, data)
    }
    fn metadata(&self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError> {
        FileHandle::metadata(self, name, entries)
    }
    fn finish(&self) -> Result<PathBuf, RecordError> {
        FileHandle::finish(self)
    }
    fn last_log_time_ns(&self) -> u64 {
        FileHandle::last_log_time_ns(self)
    }
}
