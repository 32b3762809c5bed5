//! The one log reader: every part of laneplay that reads a log (replay, diff, log-replay agents,
//! plot, inspect) reads it through this module, so a log that cannot be read gets the same
//! message wherever it is given.
//!
//! The file is read, never held: the summary section by seeking to the footer (instant on a
//! log of any size), the messages by streaming them in file order with `mcap::io::MessageReader`
//! (memory holds one chunk at a time). Four things can be wrong with a file, each one error:
//! it cannot be read at all ([`LogError::Io`]), it is not MCAP ([`LogError::NotMcap`]: no
//! magic bytes at the start), it is MCAP but cut short ([`LogError::Incomplete`]: its writer
//! died), or it is damaged ([`LogError::Damaged`]: a byte changed after it was written; the
//! message says where). Both of the last say how many messages could be read when that was
//! measured.
//!
//! Nothing from a file is used before it is checked (verify.rs says how): [`summary`] checks
//! the summary CRC and that every index points inside the file; [`LogFile::open`] walks the
//! whole file first, checking every record's length and the data-section and summary CRCs;
//! [`LogFile::messages`] checks each chunk's CRC before it gives out a message of it.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use std::sync::atomic::{AtomicU64, Ordering};

use mcap::records::{Record, op};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader, SummaryReaderOptions};
use sha2::{Digest, Sha256};

use super::format::{self, metadata};
use super::verify::{self, ChunkFrame, FOOTER_AND_MAGIC, Problem};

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
    #[error(
        "{path} is damaged at byte {offset}: {what}{}\n  help: a byte of the log changed after it was written (a disk or copy error); `laneplay recover` cannot repair that, it only finishes a log whose writing was cut short. Run the scenario again to make the log anew; `laneplay inspect --verify {path}` lists every damaged place",
        read_so_far(*.read)
    )]
    Damaged {
        path: String,
        /// Where the damage is, in bytes from the start of the file.
        offset: u64,
        what: String,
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
    pub(crate) fn io(path: &Path, e: impl std::fmt::Display) -> LogError {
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

    pub(super) fn damaged(path: &Path, p: &Problem, read: Option<(u64, u64)>) -> LogError {
        LogError::Damaged {
            path: path.display().to_string(),
            offset: p.offset,
            what: p.what.clone(),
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

    /// The OpenDRIVE file the run's road was read from, if it had one: (name, bytes).
    pub fn road_attachment(&self) -> Option<(&str, &[u8])> {
        self.attachments
            .iter()
            .find(|a| a.media_type == format::ROAD_MEDIA_TYPE)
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
/// shows, instant on a log of any size. The summary is checked against its CRC, and every
/// metadata record and attachment it leads to is checked to be the record its index names
/// (attachments against their own CRC). A file without a summary is reported as incomplete,
/// without measuring how much of it could be read (that takes a scan: [`LogFile::open`]).
///
/// Metadata records live in the data section, which only the data-section CRC covers; that
/// takes reading the whole file, which [`LogFile::open`] and `inspect --verify` do and this
/// does not.
pub fn summary(path: &Path) -> Result<LogSummary, LogError> {
    // A file that cannot be opened at all is an I/O error, not a missing summary.
    let mut file = open_file(path)?;
    let (summary, at) = checked_summary(path).map_err(|f| f.into_error(path))?;
    let damaged = |offset: u64, what: String| LogError::damaged(path, &Problem { offset, what }, None);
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
        let what = |e: String| format!("metadata record {}: {e}", idx.name);
        let bytes = record_at(&mut file, at.len, idx.offset, idx.length, op::METADATA)
            .map_err(|e| damaged(idx.offset, what(e)))?;
        match mcap::parse_record(op::METADATA, &bytes[9..]) {
            Ok(Record::Metadata(m)) if m.name == idx.name => {
                out.metadata.insert(m.name, m.metadata);
            }
            Ok(_) => {
                return Err(damaged(
                    idx.offset,
                    what("the record there has another name".into()),
                ));
            }
            Err(e) => return Err(damaged(idx.offset, what(e.to_string()))),
        }
    }
    for idx in &summary.attachment_indexes {
        let what = |e: String| format!("attachment {}: {e}", idx.name);
        let bytes = record_at(&mut file, at.len, idx.offset, idx.length, op::ATTACHMENT)
            .map_err(|e| damaged(idx.offset, what(e)))?;
        match mcap::parse_record(op::ATTACHMENT, &bytes[9..]) {
            Ok(Record::Attachment { crc: 0, .. }) if at.requires_crcs => {
                return Err(damaged(
                    idx.offset,
                    what("its CRC is 0 (not written), but laneplay always writes one".into()),
                ));
            }
            Ok(Record::Attachment { header, data, .. }) if header.name == idx.name => {
                out.attachments.push(Attachment {
                    name: header.name,
                    media_type: header.media_type,
                    data: data.into_owned(),
                })
            }
            Ok(_) => {
                return Err(damaged(
                    idx.offset,
                    what("the record there has another name".into()),
                ));
            }
            Err(mcap::McapError::BadAttachmentCrc { .. }) => {
                return Err(damaged(
                    idx.offset,
                    what("its content does not match its CRC (a byte inside it changed)".into()),
                ));
            }
            Err(e) => return Err(damaged(idx.offset, what(e.to_string()))),
        }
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

/// Why a summary cannot be used: missing (the file was cut short, or never had one), or
/// damaged at `offset`.
pub(super) struct SummaryFault {
    pub offset: u64,
    pub what: String,
    pub damaged: bool,
}

impl SummaryFault {
    fn missing(offset: u64, what: impl Into<String>) -> SummaryFault {
        SummaryFault {
            offset,
            what: what.into(),
            damaged: false,
        }
    }

    fn damaged(offset: u64, what: impl Into<String>) -> SummaryFault {
        SummaryFault {
            offset,
            what: what.into(),
            damaged: true,
        }
    }

    fn into_error(self, path: &Path) -> LogError {
        match self.damaged {
            true => LogError::damaged(
                path,
                &Problem {
                    offset: self.offset,
                    what: self.what,
                },
                None,
            ),
            false => LogError::incomplete(path, self.what, None),
        }
    }

    pub(super) fn into_problem(self) -> Problem {
        Problem {
            offset: self.offset,
            what: self.what,
        }
    }
}

/// Where a checked summary is, and what the file's header says about its CRCs.
pub(super) struct SummaryAt {
    pub len: u64,
    pub summary_start: u64,
    /// laneplay wrote the file (its header says so), so every CRC must be there.
    pub requires_crcs: bool,
}

/// The summary section, checked against the footer's CRC before the mcap crate reads it (and
/// then read with every length bounded by the file's size).
pub(super) fn checked_summary(path: &Path) -> Result<(mcap::Summary, SummaryAt), SummaryFault> {
    let io = |e: std::io::Error| SummaryFault::missing(0, e.to_string());
    let mut file = File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    if len < 8 + FOOTER_AND_MAGIC {
        return Err(SummaryFault::missing(len, "it is too short to hold a footer"));
    }
    let footer_at = len - FOOTER_AND_MAGIC;
    let mut tail = [0u8; FOOTER_AND_MAGIC as usize];
    file.seek(SeekFrom::Start(footer_at)).map_err(io)?;
    file.read_exact(&mut tail).map_err(io)?;
    if tail[FOOTER_AND_MAGIC as usize - 8..] != *mcap::MAGIC {
        return Err(SummaryFault::missing(
            len,
            "it does not end with the MCAP magic bytes",
        ));
    }
    let field = |at: usize| {
        let mut a = [0u8; 8];
        a.copy_from_slice(&tail[at..at + 8]);
        u64::from_le_bytes(a)
    };
    if tail[0] != op::FOOTER || field(1) != 20 {
        return Err(SummaryFault::damaged(
            footer_at,
            "the record before the end magic bytes is not a footer",
        ));
    }
    let summary_start = field(9);
    let saved = u32::from_le_bytes([tail[25], tail[26], tail[27], tail[28]]);
    if summary_start == 0 {
        return Err(SummaryFault::missing(footer_at, "it has no summary section"));
    }
    if summary_start < 8 || summary_start > footer_at {
        return Err(SummaryFault::damaged(
            footer_at,
            format!(
                "the footer says the summary starts at byte {summary_start}, which is not between the start magic and the footer"
            ),
        ));
    }
    let requires_crcs = header_library(&mut file, len).is_some_and(|l| l.starts_with(format::ENGINE));
    if saved == 0 {
        if requires_crcs {
            return Err(SummaryFault::damaged(
                footer_at,
                "the summary CRC is 0 (not written), but laneplay always writes one",
            ));
        }
    } else {
        // The CRC covers the summary and the footer up to its CRC field.
        let mut hasher = crc32fast::Hasher::new();
        file.seek(SeekFrom::Start(summary_start)).map_err(io)?;
        let mut left = footer_at + 25 - summary_start;
        let mut buf = [0u8; 1 << 16];
        while left > 0 {
            let k = left.min(buf.len() as u64) as usize;
            file.read_exact(&mut buf[..k]).map_err(io)?;
            hasher.update(&buf[..k]);
            left -= k as u64;
        }
        if hasher.finalize() != saved {
            return Err(SummaryFault::damaged(
                summary_start,
                "the summary section does not match its CRC (in the footer): a byte of the channels, schemas, statistics or indexes changed",
            ));
        }
    }
    let summary = read_summary(&mut file, len).map_err(|e| {
        SummaryFault::damaged(summary_start, format!("the summary section cannot be read: {e}"))
    })?;
    Ok((
        summary,
        SummaryAt {
            len,
            summary_start,
            requires_crcs,
        },
    ))
}

/// The library named in the header record, if the file starts with a readable one.
fn header_library(file: &mut File, len: u64) -> Option<String> {
    let mut head = [0u8; 9];
    file.seek(SeekFrom::Start(8)).ok()?;
    file.read_exact(&mut head).ok()?;
    let n = u64::from_le_bytes(head[1..9].try_into().ok()?);
    if head[0] != op::HEADER || n > (1 << 20) || n > len.saturating_sub(17) {
        return None;
    }
    let mut body = vec![0; usize::try_from(n).ok()?];
    file.read_exact(&mut body).ok()?;
    match mcap::parse_record(op::HEADER, &body) {
        Ok(Record::Header(h)) => Some(h.library),
        _ => None,
    }
}

/// Drive mcap's sans-io summary reader over the file; Err says why there is no summary.
fn read_summary(file: &mut File, len: u64) -> Result<mcap::Summary, String> {
    let options = SummaryReaderOptions::default()
        .with_file_size(len)
        .with_record_length_limit(usize::try_from(len).unwrap_or(usize::MAX));
    let mut reader = SummaryReader::new_with_options(options);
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

/// The record an index points at, opcode and length included, once it is known to lie inside
/// the file and to be an `opcode` record of the indexed length; Err says what is wrong.
fn record_at(file: &mut File, len: u64, offset: u64, length: u64, opcode: u8) -> Result<Vec<u8>, String> {
    if length < 9 || offset.checked_add(length).is_none_or(|end| end > len) {
        return Err(format!(
            "its index points at {length} bytes at byte {offset}, which are not inside the file ({len} bytes)"
        ));
    }
    let mut bytes = vec![0; usize::try_from(length).map_err(|e| e.to_string())?];
    file.seek(SeekFrom::Start(offset)).map_err(|e| e.to_string())?;
    file.read_exact(&mut bytes).map_err(|e| e.to_string())?;
    let inner = u64::from_le_bytes(bytes[1..9].try_into().map_err(|_| "short record".to_string())?);
    if bytes[0] != opcode || inner != length - 9 {
        return Err("its index does not point at it (the bytes there are another record)".into());
    }
    Ok(bytes)
}

/// The file at `path`, at its start, and its length, once it is known to begin as MCAP does.
pub(super) fn open_mcap(path: &Path) -> Result<(File, u64), LogError> {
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
    let len = file.metadata().map_err(|e| LogError::io(path, e))?.len();
    file.seek(SeekFrom::Start(0)).map_err(|e| LogError::io(path, e))?;
    Ok((file, len))
}

/// A complete log, opened: known to be MCAP, walked from end to end without damage, with its
/// summary read.
#[derive(Debug, Clone)]
pub struct LogFile {
    path: PathBuf,
    summary: LogSummary,
    /// Every chunk the walk found, in file order: where an error inside one is reported.
    chunks: Arc<[ChunkFrame]>,
    /// The largest record the readers may buffer (verify.rs).
    limit: usize,
}

impl LogFile {
    /// Open a log: a file that does not start with the MCAP magic bytes is refused as not MCAP.
    /// The whole file is then walked (one sequential read, verify.rs): every record's length,
    /// every chunk header, the attachments, the data-section and summary CRCs. A damaged file
    /// or one cut short is scanned to say how many of its messages can be read.
    pub fn open(path: &Path) -> Result<LogFile, LogError> {
        let (file, len) = open_mcap(path)?;
        let walk = verify::walk(file, len, false).map_err(|e| LogError::io(path, e))?;
        let mut log = LogFile {
            path: path.to_path_buf(),
            summary: LogSummary::default(),
            chunks: walk.chunks.clone().into(),
            limit: walk.record_limit(),
        };
        if let Some(p) = walk.problems.first() {
            let (read, in_chunk) = log.readable()?;
            // The data-section CRC says only that a byte changed; the chunk whose own CRC
            // fails says where.
            let located = walk.chunks.iter().any(|c| c.offset == p.offset);
            return Err(match in_chunk {
                Some(e) if !located => e,
                _ => LogError::damaged(path, p, Some(read)),
            });
        }
        if let Some(cut) = &walk.cut {
            let cause = match summary(path) {
                Err(LogError::Incomplete { cause, .. }) => cause,
                _ => format!("{} (byte {})", cut.what, cut.offset),
            };
            return Err(LogError::incomplete(path, cause, Some(log.readable()?.0)));
        }
        log.summary = summary(path)?;
        Ok(log)
    }

    /// (messages, last log time) that can be read before the first error, and that error when
    /// it is damage inside a chunk.
    fn readable(&self) -> Result<((u64, u64), Option<LogError>), LogError> {
        let mut messages = self.messages()?;
        let mut in_chunk = None;
        for m in &mut messages {
            if let Err(e) = m {
                in_chunk = messages.in_chunk.then_some(e);
                break;
            }
        }
        Ok((messages.read_so_far(), in_chunk))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    pub fn summary(&self) -> &LogSummary {
        &self.summary
    }

    /// Every message in file order (laneplay writes each topic in log-time order). A file that
    /// ends early or is damaged ends the stream with an error that says where and how much
    /// could be read. Each chunk's CRC is checked before any of its messages is given out, so
    /// damage inside a compressed chunk is an error, not a stream of wrong messages.
    pub fn messages(&self) -> Result<Messages, LogError> {
        let file = open_file(&self.path)?;
        let options = mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_record_length_limit(self.limit);
        let pos = Arc::new(AtomicU64::new(0));
        let source = Counting {
            inner: BufReader::with_capacity(1 << 16, file),
            pos: pos.clone(),
        };
        Ok(Messages {
            path: self.path.clone(),
            reader: mcap::io::MessageReader::new_with_options(source, options),
            chunks: self.chunks.clone(),
            pos,
            count: 0,
            last_ns: 0,
            in_chunk: false,
        })
    }
}

/// A reader that counts the bytes it has given out: where the mcap reader is in the file when
/// it meets an error, so the error can name the chunk.
struct Counting {
    inner: BufReader<File>,
    pos: Arc<AtomicU64>,
}

impl Read for Counting {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.pos.fetch_add(n as u64, Ordering::Relaxed);
        Ok(n)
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
    reader: mcap::io::MessageReader<Counting>,
    chunks: Arc<[ChunkFrame]>,
    pos: Arc<AtomicU64>,
    count: u64,
    last_ns: u64,
    /// The error that ended the stream was inside a chunk.
    in_chunk: bool,
}

impl Messages {
    /// (messages read, the latest log time among them in ns).
    pub fn read_so_far(&self) -> (u64, u64) {
        (self.count, self.last_ns)
    }

    fn error(&mut self, e: &mcap::McapError) -> LogError {
        let pos = self.pos.load(Ordering::Relaxed);
        let read = Some(self.read_so_far());
        let damaged = |offset, what| LogError::damaged(&self.path, &Problem { offset, what }, read);
        if let Some(c) = self.chunks.iter().find(|c| c.offset < pos && pos <= c.end) {
            self.in_chunk = true;
            return damaged(c.offset, format!("{c}: {}", verify::chunk_error(e)));
        }
        match e {
            mcap::McapError::BadDataCrc { .. } => damaged(
                pos,
                "the data section does not match its CRC (in the data end record): a byte outside the chunks changed (the header, a metadata record, an attachment, a chunk header or a message index)".into(),
            ),
            mcap::McapError::UnexpectedEof | mcap::McapError::UnexpectedEoc => {
                LogError::incomplete(&self.path, plain(e), read)
            }
            mcap::McapError::Io(io) if io.kind() == std::io::ErrorKind::UnexpectedEof => {
                LogError::incomplete(&self.path, plain(e), read)
            }
            other => damaged(pos, plain(other)),
        }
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
            Err(e) => Some(Err(self.error(&e))),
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
