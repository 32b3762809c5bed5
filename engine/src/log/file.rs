//! The MCAP file a run writes (the `mcap` crate): zstd chunks, chunk and message indexes, a
//! summary and statistics, so viewers seek instantly and `laneplay replay` needs nothing else.
//! Header, metadata and the scenario attachment are written on creation, then the channels and
//! messages the recorder hands over, then the summary at the end, all on the file's own writer
//! thread (`McapFile`). zstd runs on that thread with no workers of its own, so the same run
//! gives the same bytes on every machine. The file is written as `NAME.partial` and renamed when
//! it is finished, whether the run completed, failed or was interrupted (its `laneplay.outcome`
//! metadata says which); a `.partial` left behind means the process itself died (`laneplay
//! recover` turns it into a log). The recorder closes a chunk every simulated second and waits
//! until it is written (and the header is written out at once), so such a file loses at most
//! the last second.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, sync_channel};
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
        // zstd on the writer thread itself (no zstd workers): the bytes are the same on every
        // machine, and each message costs no hand-over to a zstd worker.
        .compression_threads(0)
        .chunk_size(Some(4 * 1024 * 1024))
        .library(format::library())
}

/// An MCAP log file: header, metadata and the scenario attachment on creation, then the
/// channels and messages, and the summary and indexes at the end.
///
/// The file is written by a thread of its own: the run's thread hands each encoded message over
/// and goes on simulating while the writer thread indexes and compresses (zstd is most of what
/// logging costs). The hand-over is a bounded queue of [`QUEUE_MESSAGES`] messages, so a disk
/// slower than the simulation holds the simulation back instead of filling memory, and the
/// message buffers travel back to be reused, so a steady run allocates nothing for them. The
/// writer thread takes the records in the order they were handed over, so the file's bytes are
/// exactly those of writing them in turn on one thread.
///
/// Another thread can finish the file through a [`FileHandle`]: the watchdog does, when a plugin
/// call hangs and the run's own thread cannot. Its records go through the same queue, after
/// everything the run handed over.
pub struct McapFile {
    handle: FileHandle,
    /// Buffers the writer thread is done with.
    spare: Receiver<Vec<u8>>,
}

/// Messages the run may be ahead of the writer thread by: at 1000 vehicles a second of
/// simulated time is about 100 messages, each at most about 120 bytes a vehicle.
pub const QUEUE_MESSAGES: usize = 64;

/// The open file, shared: what writes to it and what finishes it.
#[derive(Clone)]
pub struct FileHandle {
    queue: SyncSender<Record>,
    /// The first error the writer thread met: every later call says it.
    failed: Arc<Mutex<Option<String>>>,
    /// The latest log time handed over.
    last_log_time_ns: Arc<AtomicU64>,
    final_path: PathBuf,
}

/// What the run's thread hands the writer thread, in order.
enum Record {
    Message {
        channel: u16,
        log_time_ns: u64,
        data: Vec<u8>,
    },
    Metadata(Metadata),
    Channel {
        spec: OwnedChannel,
        reply: SyncSender<Result<u16, String>>,
    },
    /// Close the chunk under way and write it out, then reply.
    Flush(SyncSender<Result<(), String>>),
    /// Write the summary and indexes and move the file into place.
    Finish(SyncSender<Result<PathBuf, String>>),
}

struct OwnedChannel {
    topic: String,
    schema_name: String,
    schema_encoding: String,
    schema: Vec<u8>,
    message_encoding: String,
}

/// The writer thread's side: the file, and per channel id the last message sequence number.
struct Writer {
    writer: Option<mcap::Writer<BufWriter<File>>>,
    sequence: BTreeMap<u16, u32>,
    final_path: PathBuf,
    partial_path: PathBuf,
    failed: Arc<Mutex<Option<String>>>,
    spare: SyncSender<Vec<u8>>,
}

impl Writer {
    fn run(mut self, queue: Receiver<Record>) {
        for record in queue {
            let result = match record {
                Record::Message {
                    channel,
                    log_time_ns,
                    data,
                } => {
                    let r = self.message(channel, log_time_ns, &data);
                    // The run's thread reuses it; when it has enough, the buffer is dropped.
                    let _ = self.spare.try_send(data);
                    r
                }
                Record::Metadata(m) => self.with(|w| w.write_metadata(&m)),
                Record::Channel { spec, reply } => {
                    let id = self.with(|w| {
                        let schema = w.add_schema(&spec.schema_name, &spec.schema_encoding, &spec.schema)?;
                        w.add_channel(schema, &spec.topic, &spec.message_encoding, &BTreeMap::new())
                    });
                    let _ = reply.send(id.clone());
                    id.map(|_| ())
                }
                Record::Flush(reply) => {
                    let r = self.with(|w| w.flush());
                    let _ = reply.send(r.clone());
                    r
                }
                Record::Finish(reply) => {
                    let r = self.finish();
                    let _ = reply.send(r.clone());
                    r.map(|_| ())
                }
            };
            if let Err(e) = result {
                let mut failed = self.failed.lock().unwrap_or_else(|e| e.into_inner());
                failed.get_or_insert(e);
            }
        }
    }

    fn with<T>(
        &mut self,
        f: impl FnOnce(&mut mcap::Writer<BufWriter<File>>) -> Result<T, mcap::McapError>,
    ) -> Result<T, String> {
        if let Some(e) = self.failed.lock().unwrap_or_else(|e| e.into_inner()).clone() {
            return Err(e);
        }
        let w = self.writer.as_mut().ok_or("the log is already finished")?;
        f(w).map_err(|e| e.to_string())
    }

    fn message(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), String> {
        let seq = self.sequence.entry(channel).or_insert(0);
        *seq += 1;
        let header = MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        self.with(|w| w.write_to_known_channel(&header, data))
    }

    /// Finishing twice is finishing once. A file whose writing failed is still finished as far
    /// as it goes: what was written before the failure is kept.
    fn finish(&mut self) -> Result<PathBuf, String> {
        let path = self.final_path.clone();
        let Some(mut writer) = self.writer.take() else {
            return Ok(path);
        };
        crate::plugin::log_opened(false);
        writer.finish().map_err(|e| e.to_string())?;
        let file = writer
            .into_inner()
            .into_inner()
            .map_err(|e| e.error().to_string())?;
        file.sync_all().map_err(|e| e.to_string())?;
        std::fs::rename(&self.partial_path, &path).map_err(|e| e.to_string())?;
        match self.failed.lock().unwrap_or_else(|e| e.into_inner()).clone() {
            Some(e) => Err(e),
            None => Ok(path),
        }
    }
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
        for (i, f) in info.fmus.iter().enumerate() {
            use metadata::fmu as fk;
            let m = BTreeMap::from([
                (fk::REFERENCE, f.reference.clone()),
                (fk::FILE, f.file_name.clone()),
                (fk::MODEL_NAME, f.model_name.clone()),
                (fk::TOKEN, f.token.clone()),
                (fk::FMI_VERSION, f.fmi_version.clone()),
                (fk::GENERATION_TOOL, f.generation_tool.clone()),
                (fk::SHA256, f.sha256.clone()),
            ]);
            records.push((metadata::fmu_record(i), m));
        }
        if let Some(a) = &info.replay_agents {
            let mut m = BTreeMap::from([
                (ak::LOG, a.log.clone()),
                (ak::SHA256, a.sha256.clone()),
                (ak::EGOS, a.egos.join(",")),
            ]);
            if let Some(i) = &a.import {
                m.insert(ak::FORMAT, i.format.clone());
                m.insert(ak::OPTIONS, i.options.clone());
            }
            if a.from_step > 0 {
                m.insert(ak::FROM_STEP, a.from_step.to_string());
            }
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
        if let Some((name, text)) = &info.road_file {
            writer
                .attach(&mcap::Attachment {
                    log_time: 0,
                    create_time: 0,
                    name: name.clone(),
                    media_type: format::ROAD_MEDIA_TYPE.into(),
                    data: Cow::Borrowed(text.as_bytes()),
                })
                .map_err(|e| err(path, e))?;
        }
        // On disk at once: a process that dies later leaves a file `laneplay recover` can read.
        writer.flush().map_err(|e| err(path, e))?;
        crate::plugin::log_opened(true);
        let failed = Arc::new(Mutex::new(None));
        let (queue, records) = sync_channel(QUEUE_MESSAGES);
        let (spare_tx, spare) = sync_channel(QUEUE_MESSAGES + 2);
        let thread = Writer {
            writer: Some(writer),
            sequence: BTreeMap::new(),
            final_path: path.to_path_buf(),
            partial_path,
            failed: Arc::clone(&failed),
            spare: spare_tx,
        };
        std::thread::Builder::new()
            .name("laneplay-log".into())
            .spawn(move || thread.run(records))
            .map_err(|e| err(path, format!("cannot start the log's writer thread: {e}")))?;
        Ok(McapFile {
            handle: FileHandle {
                queue,
                failed,
                last_log_time_ns: Arc::new(AtomicU64::new(0)),
                final_path: path.to_path_buf(),
            },
            spare,
        })
    }
}

impl FileHandle {
    /// Hand `record` to the writer thread (waiting while its queue is full).
    fn send(&self, record: Record) -> Result<(), RecordError> {
        if let Some(e) = self.failed.lock().unwrap_or_else(|e| e.into_inner()).clone() {
            return Err(err(&self.final_path, e));
        }
        self.queue
            .send(record)
            .map_err(|_| err(&self.final_path, "the log's writer thread has stopped"))
    }

    pub fn path(&self) -> &Path {
        &self.final_path
    }

    /// The latest log time written, ns.
    pub fn last_log_time_ns(&self) -> u64 {
        self.last_log_time_ns.load(Ordering::Relaxed)
    }

    fn write_owned(&self, channel: u16, log_time_ns: u64, data: Vec<u8>) -> Result<(), RecordError> {
        self.last_log_time_ns.fetch_max(log_time_ns, Ordering::Relaxed);
        self.send(Record::Message {
            channel,
            log_time_ns,
            data,
        })
    }

    pub fn write(&self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        self.write_owned(channel, log_time_ns, data.to_vec())
    }

    pub fn metadata(&self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError> {
        self.send(Record::Metadata(Metadata {
            name: name.to_string(),
            metadata: entries.clone(),
        }))
    }

    /// Wait for a reply of the writer thread.
    fn reply<T>(&self, rx: Receiver<Result<T, String>>) -> Result<T, RecordError> {
        rx.recv()
            .map_err(|_| err(&self.final_path, "the log's writer thread has stopped"))?
            .map_err(|e| err(&self.final_path, e))
    }

    /// Write everything handed over, the summary and indexes, then move the file into place.
    /// Finishing twice is finishing once.
    pub fn finish(&self) -> Result<PathBuf, RecordError> {
        let (tx, rx) = sync_channel(1);
        self.queue
            .send(Record::Finish(tx))
            .map_err(|_| err(&self.final_path, "the log's writer thread has stopped"))?;
        self.reply(rx)
    }
}

impl MessageSink for McapFile {
    fn path(&self) -> &Path {
        &self.handle.final_path
    }

    fn add_channel(&mut self, spec: &ChannelSpec<'_>) -> Result<u16, RecordError> {
        let (reply, rx) = sync_channel(1);
        let spec = OwnedChannel {
            topic: spec.topic.into(),
            schema_name: spec.schema_name.into(),
            schema_encoding: spec.schema_encoding.into(),
            schema: spec.schema.to_vec(),
            message_encoding: spec.message_encoding.into(),
        };
        self.handle.send(Record::Channel { spec, reply })?;
        self.handle.reply(rx)
    }

    fn write(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        // A buffer back from the writer thread, else a new one (only until enough are in use).
        let mut buf = self.spare.try_recv().unwrap_or_default();
        buf.clear();
        buf.extend_from_slice(data);
        self.handle.write_owned(channel, log_time_ns, buf)
    }

    fn write_buffer(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        data: Vec<u8>,
    ) -> Result<Vec<u8>, RecordError> {
        let len = data.len();
        self.handle.write_owned(channel, log_time_ns, data)?;
        // A buffer back from the writer thread, else a new one as large as this message.
        Ok(self.spare.try_recv().unwrap_or_else(|_| Vec::with_capacity(len)))
    }

    fn finish(&mut self) -> Result<Option<PathBuf>, RecordError> {
        self.handle.finish().map(Some)
    }

    fn metadata(&mut self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError> {
        self.handle.metadata(name, entries)
    }

    /// Close the chunk under way and write it out, and wait until it is: what was shown up to
    /// here survives the process dying (a plugin's crash in process), as the module promises.
    fn flush(&mut self) -> Result<(), RecordError> {
        let (reply, rx) = sync_channel(1);
        self.handle.send(Record::Flush(reply))?;
        self.handle.reply(rx)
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
