//! The one log reader: every part of laneplay that reads a log (replay, diff, log-replay agents,
//! plot, inspect) reads it through this module, so a log that cannot be read gets the same
//! message wherever it is given.
//!
//! The file is read, never held: the summary section by seeking to the footer (instant on a
//! log of any size), the messages by streaming them in file order with `mcap::io::MessageReader`
//! (memory holds one chunk at a time). Three things can be wrong with a file, each one error:
//! it cannot be read at all ([`LogError::Io`]), it is not MCAP ([`LogError::NotMcap`]: no
//! magic bytes at the start), or it is MCAP but not complete ([`LogError::Incomplete`]: cut
//! short or damaged; the message says how many messages could be read when that was measured).

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use sha2::{Digest, Sha256};

use super::format::{self, metadata};

/// Why a log cannot be used. Each message says what, where and what to do.
#[derive(Debug, thiserror::Error)]
pub enum LogError {
    #[error("cannot read {path}: {cause}")]
    Io { path: String, cause: String },
    #[error("{path} is not an MCAP file ({cause})\n  help: give a log written by `laneplay run`")]
    NotMcap { path: String, cause: String },
    #[error(
        "{path} is not a complete MCAP file ({cause}){}\n  help: a log laneplay is still writing is named *.mcap.partial; one whose process died (a crash, SIGKILL, power loss) is turned back into a log by `laneplay recover {path}`",
        read_so_far(*.read)
    )]
    Incomplete {
        path: String,
        cause: String,
        /// (messages, last log time in ns) that could be read, when the messages were scanned.
        read: Option<(u64, u64)>,
    },
    /// A readable MCAP file whose content is not what laneplay needs (no laneplay metadata, a
    /// message that does not decode, a log from an incompatible engine, ...).
    #[error("{0}")]
    Invalid(String),
}

fn read_so_far(read: Option<(u64, u64)>) -> String {
    match read {
        Some((count, last_ns)) => format!(
            ": {count} messages up to t = {:.3} s could be read",
            last_ns as f64 * 1e-9
        ),
        None => String::new(),
    }
}

impl LogError {
    fn io(path: &Path, e: impl std::fmt::Display) -> LogError {
        LogError::Io {
            path: path.display().to_string(),
            cause: e.to_string(),
        }
    }

    fn incomplete(path: &Path, cause: impl std::fmt::Display, read: Option<(u64, u64)>) -> LogError {
        LogError::Incomplete {
            path: path.display().to_string(),
            cause: cause.to_string(),
            read,
        }
    }
}

/// One channel of a log, from its summary.
#[derive(Debug, Clone)]
pub struct ChannelInfo {
    pub id: u16,
    pub topic: String,
    /// Empty for a channel without a schema.
    pub schema_name: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub message_count: u64,
}

/// An attachment of a log.
#[derive(Debug, Clone)]
pub struct Attachment {
    pub name: String,
    pub media_type: String,
    pub data: Vec<u8>,
}

/// The statistics record: message count, time span, chunks.
#[derive(Debug, Clone, Copy, Default)]
pub struct Stats {
    pub message_count: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub chunk_count: u32,
}

/// What a log's summary section leads to: metadata records, attachments, channels, statistics.
#[derive(Debug, Clone, Default)]
pub struct LogSummary {
    /// record name -> its key/value pairs
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub attachments: Vec<Attachment>,
    /// In channel id order, which is the order the log created them.
    pub channels: Vec<ChannelInfo>,
    pub stats: Option<Stats>,
}

impl LogSummary {
    /// The scenario file the run attached: name and bytes.
    pub fn scenario_attachment(&self) -> Option<(&str, &[u8])> {
        self.attachments
            .iter()
            .find(|a| a.media_type == format::SCENARIO_MEDIA_TYPE)
            .map(|a| (a.name.as_str(), a.data.as_slice()))
    }

    /// The channel of `topic`, if the log has one.
    pub fn channel(&self, topic: &str) -> Option<&ChannelInfo> {
        self.channels.iter().find(|c| c.topic == topic)
    }

    /// The `laneplay` metadata record, once the log is known to be one this engine can
    /// re-simulate (`format::compatibility`); what the user should know but that does not stop
    /// anything goes to `notice`. `path` names the log in messages.
    pub fn run_metadata(
        &self,
        path: &Path,
        notice: &mut impl FnMut(String),
    ) -> Result<&BTreeMap<String, String>, LogError> {
        let p = path.display();
        let Some(meta) = self.metadata.get(metadata::RUN) else {
            return Err(LogError::Invalid(format!(
                "{p} has no `{}` metadata record: it was not written by `laneplay run`, so there is nothing to replay",
                metadata::RUN
            )));
        };
        let get = |k: &str| meta.get(k).map(String::as_str);
        match format::compatibility(get(metadata::run::ENGINE_VERSION), get(metadata::run::LOG_FORMAT)) {
            Ok(Some(n)) => notice(n),
            Ok(None) => {}
            Err(e) => return Err(LogError::Invalid(format!("{p}: {e}"))),
        }
        Ok(meta)
    }
}

fn open_file(path: &Path) -> Result<File, LogError> {
    let file = File::open(path).map_err(|e| LogError::io(path, e))?;
    if file.metadata().is_ok_and(|m| m.is_dir()) {
        return Err(LogError::io(path, "it is a folder"));
    }
    Ok(file)
}

/// The summary section alone, without looking at a single message: what `laneplay inspect`
/// shows, instant on a log of any size. A file whose summary cannot be read is reported as
/// incomplete, without measuring how much of it could be read (that takes a scan: [`LogFile::open`]).
pub fn summary(path: &Path) -> Result<LogSummary, LogError> {
    let mut file = open_file(path)?;
    let summary = read_summary(&mut file).map_err(|cause| LogError::incomplete(path, cause, None))?;
    let mut out = LogSummary {
        stats: summary.stats.as_ref().map(|s| Stats {
            message_count: s.message_count,
            start_ns: s.message_start_time,
            end_ns: s.message_end_time,
            chunk_count: s.chunk_count,
        }),
        ..Default::default()
    };
    for idx in &summary.metadata_indexes {
        let bytes = read_record(&mut file, idx.offset, idx.length)
            .map_err(|e| LogError::incomplete(path, format!("metadata record {}: {e}", idx.name), None))?;
        let index = mcap::records::MetadataIndex {
            offset: 0,
            ..idx.clone()
        };
        let m = mcap::read::metadata(&bytes, &index)
            .map_err(|e| LogError::incomplete(path, format!("metadata record {}: {e}", idx.name), None))?;
        out.metadata.insert(m.name, m.metadata);
    }
    for idx in &summary.attachment_indexes {
        let bytes = read_record(&mut file, idx.offset, idx.length)
            .map_err(|e| LogError::incomplete(path, format!("attachment {}: {e}", idx.name), None))?;
        let index = mcap::records::AttachmentIndex {
            offset: 0,
            ..idx.clone()
        };
        let a = mcap::read::attachment(&bytes, &index)
            .map_err(|e| LogError::incomplete(path, format!("attachment {}: {e}", idx.name), None))?;
        out.attachments.push(Attachment {
            name: a.name,
            media_type: a.media_type,
            data: a.data.into_owned(),
        });
    }
    let counts = summary.stats.as_ref().map(|s| &s.channel_message_counts);
    let mut channels: Vec<_> = summary.channels.values().collect();
    channels.sort_by_key(|c| c.id);
    out.channels = channels
        .into_iter()
        .map(|c| ChannelInfo {
            id: c.id,
            topic: c.topic.clone(),
            schema_name: c.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default(),
            schema_encoding: c.schema.as_ref().map(|s| s.encoding.clone()).unwrap_or_default(),
            message_encoding: c.message_encoding.clone(),
            message_count: counts.and_then(|m| m.get(&c.id)).copied().unwrap_or(0),
        })
        .collect();
    Ok(out)
}

/// Drive mcap's sans-io summary reader over the file; Err says why there is no summary.
fn read_summary(file: &mut File) -> Result<mcap::Summary, String> {
    let mut reader = SummaryReader::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| plain(&e))? {
            SummaryReadEvent::ReadRequest(need) => {
                let n = read_some(file, reader.insert(need)).map_err(|e| e.to_string())?;
                reader.notify_read(n);
            }
            SummaryReadEvent::SeekRequest(to) => {
                let pos = file.seek(to).map_err(|e| e.to_string())?;
                reader.notify_seeked(pos);
            }
        }
    }
    reader
        .finish()
        .ok_or_else(|| "it has no summary section".to_string())
}

/// mcap's words for the errors a person meets, where they would puzzle.
fn plain(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::BadMagic => "it does not end with the MCAP magic bytes".into(),
        other => other.to_string(),
    }
}

pub(super) fn read_some(file: &mut File, buf: &mut [u8]) -> std::io::Result<usize> {
    loop {
        match file.read(buf) {
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            r => return r,
        }
    }
}

fn read_record(file: &mut File, offset: u64, length: u64) -> std::io::Result<Vec<u8>> {
    file.seek(SeekFrom::Start(offset))?;
    let mut bytes = vec![0; usize::try_from(length).map_err(std::io::Error::other)?];
    file.read_exact(&mut bytes)?;
    Ok(bytes)
}

/// A complete log, opened: known to be MCAP, with its summary read.
#[derive(Debug, Clone)]
pub struct LogFile {
    path: PathBuf,
    summary: LogSummary,
}

impl LogFile {
    /// Open a log: a file that does not start with the MCAP magic bytes is refused as not MCAP;
    /// one whose summary cannot be read is scanned to say how many of its messages can be.
    pub fn open(path: &Path) -> Result<LogFile, LogError> {
        let mut file = open_file(path)?;
        let mut magic = [0u8; 8];
        let got = read_some(&mut file, &mut magic).map_err(|e| LogError::io(path, e))?;
        if got == 0 {
            return Err(LogError::NotMcap {
                path: path.display().to_string(),
                cause: "it is empty".into(),
            });
        }
        // A short first read of a regular file is its end.
        if got < magic.len() || magic != *mcap::MAGIC {
            return Err(LogError::NotMcap {
                path: path.display().to_string(),
                cause: "it does not begin with the MCAP magic bytes".into(),
            });
        }
        match summary(path) {
            Ok(summary) => Ok(LogFile {
                path: path.to_path_buf(),
                summary,
            }),
            Err(LogError::Incomplete { cause, .. }) => {
                let log = LogFile {
                    path: path.to_path_buf(),
                    summary: LogSummary::default(),
                };
                let mut messages = log.messages()?;
                for m in &mut messages {
                    m?;
                }
                Err(LogError::incomplete(path, cause, Some(messages.read_so_far())))
            }
            Err(e) => Err(e),
        }
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn summary(&self) -> &LogSummary {
        &self.summary
    }

    /// Every message in file order (laneplay writes each topic in log-time order). A file that
    /// ends early or is damaged ends the stream with an [`LogError::Incomplete`] that says how
    /// much could be read. Each chunk's CRC is checked before any of its messages is given out,
    /// so damage inside a compressed chunk is an error, not a stream of wrong messages.
    pub fn messages(&self) -> Result<Messages, LogError> {
        let file = open_file(&self.path)?;
        let options =
            mcap::sans_io::linear_reader::LinearReaderOptions::default().with_prevalidate_chunk_crcs(true);
        Ok(Messages {
            path: self.path.clone(),
            reader: mcap::io::MessageReader::new_with_options(
                BufReader::with_capacity(1 << 16, file),
                options,
            ),
            count: 0,
            last_ns: 0,
        })
    }
}

/// One message of a log.
#[derive(Debug, Clone)]
pub struct LogMessage {
    pub channel: Arc<mcap::Channel<'static>>,
    pub log_time_ns: u64,
    pub data: Vec<u8>,
}

impl LogMessage {
    pub fn topic(&self) -> &str {
        &self.channel.topic
    }
}

/// The messages of a log as they stream past; see [`LogFile::messages`].
pub struct Messages {
    path: PathBuf,
    reader: mcap::io::MessageReader<BufReader<File>>,
    count: u64,
    last_ns: u64,
}

impl Messages {
    /// (messages read, the latest log time among them in ns).
    pub fn read_so_far(&self) -> (u64, u64) {
        (self.count, self.last_ns)
    }
}

impl Iterator for Messages {
    type Item = Result<LogMessage, LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        match self.reader.next()? {
            Ok(m) => {
                self.count += 1;
                self.last_ns = self.last_ns.max(m.log_time);
                Some(Ok(LogMessage {
                    channel: m.channel,
                    log_time_ns: m.log_time,
                    data: m.data.into_owned(),
                }))
            }
            Err(e) => Some(Err(LogError::incomplete(
                &self.path,
                plain(&e),
                Some(self.read_so_far()),
            ))),
        }
    }
}

/// The sha256 of a file, hex: what identifies an agent log.
pub fn sha256(path: &Path) -> Result<String, LogError> {
    let mut file = open_file(path)?;
    let mut hasher = Sha256::new();
    std::io::copy(&mut file, &mut hasher).map_err(|e| LogError::io(path, e))?;
    Ok(format!("{:x}", hasher.finalize()))
}
