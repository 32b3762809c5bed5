//! A log's summary for people (`laneplay inspect`): metadata, attachments, topics with their
//! schemas and message counts, and the time span, from the summary section, once a walk of the
//! file has found every CRC whole (nothing is decompressed). `inspect --verify` ([`verify`])
//! also decompresses every chunk and checks the indexes; [`read_all`] runs every reader, for
//! fuzzing.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use sha2::{Digest, Sha256};

use super::read::{self, LogError, LogFile};
use super::verify::{Problem, Walk, problem, walk};

/// What `inspect` reports, also usable from tests.
#[derive(Debug, Clone, Default)]
pub struct LogOverview {
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// (name, bytes)
    pub attachments: Vec<(String, u64)>,
    /// topic -> (schema name, message encoding, message count)
    pub topics: BTreeMap<String, (String, String, u64)>,
    pub message_count: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub chunk_count: u32,
}

/// The overview of a log whose every CRC holds: the file is walked once first (a sequential
/// read at disk speed, nothing decompressed), because the metadata records it shows lie in the
/// data section, covered only by its CRC; a damaged log is never shown as if it were whole.
pub fn overview(path: &Path) -> Result<LogOverview, LogError> {
    let summary = read::LogFile::open(path)?.summary().clone();
    let Some(stats) = summary.stats else {
        return Err(LogError::Incomplete {
            path: path.display().to_string(),
            cause: "it has no statistics record".into(),
            read: None,
        });
    };
    Ok(LogOverview {
        message_count: stats.message_count,
        start_ns: stats.start_ns,
        end_ns: stats.end_ns,
        chunk_count: stats.chunk_count,
        attachments: summary
            .attachments
            .iter()
            .map(|a| (a.name.clone(), a.data.len() as u64))
            .collect(),
        topics: summary
            .channels
            .iter()
            .map(|c| {
                let row = (c.schema_name.clone(), c.message_encoding.clone(), c.message_count);
                (c.topic.clone(), row)
            })
            .collect(),
        metadata: summary.metadata,
    })
}

impl LogOverview {
    pub fn render(&self) -> String {
        let mut s = String::new();
        let dur = (self.end_ns.saturating_sub(self.start_ns)) as f64 * 1e-9;
        let _ = writeln!(
            s,
            "messages: {}  chunks: {}  time: {:.3} s .. {:.3} s ({dur:.3} s)",
            self.message_count,
            self.chunk_count,
            self.start_ns as f64 * 1e-9,
            self.end_ns as f64 * 1e-9
        );
        for (name, kv) in &self.metadata {
            let _ = writeln!(s, "metadata {name}:");
            for (k, v) in kv {
                let _ = writeln!(s, "  {k} = {v}");
            }
        }
        for (name, size) in &self.attachments {
            let _ = writeln!(s, "attachment: {name} ({size} bytes)");
        }
        let _ = writeln!(s, "topics:");
        for (topic, (schema, enc, count)) in &self.topics {
            let _ = writeln!(s, "  {topic:<22} {count:>9}  {schema} ({enc})");
        }
        s
    }
}

fn counted(n: u64, what: &str) -> String {
    if n == 1 {
        format!("1 {what}")
    } else {
        format!("{n} {what}s")
    }
}

/// What `laneplay inspect --verify` found.
#[derive(Debug, Clone)]
pub struct Verification {
    pub path: String,
    pub messages: u64,
    pub chunks: u64,
    pub channels: u64,
    pub attachments: u64,
    pub metadata: u64,
    /// Every damaged place, in file order; empty for a log that is intact.
    pub problems: Vec<Problem>,
    /// The file was cut short (the last problem says where), which `laneplay recover` is for.
    pub cut: bool,
}

impl Verification {
    pub fn ok(&self) -> bool {
        self.problems.is_empty()
    }

    /// "OK: ..." for an intact log, else one line per problem.
    pub fn render(&self) -> String {
        if self.ok() {
            return format!(
                "OK: {}, {}, {}, {}, {}: every record is framed, every chunk decompresses and matches its CRC, the data-section, summary and attachment CRCs match, and the indexes and statistics agree with the messages\n",
                counted(self.messages, "message"),
                counted(self.channels, "channel"),
                counted(self.chunks, "chunk"),
                counted(self.attachments, "attachment"),
                counted(self.metadata, "metadata record"),
            );
        }
        let mut s = format!(
            "{} is damaged: {}\n",
            self.path,
            counted(self.problems.len() as u64, "problem")
        );
        for p in &self.problems {
            s.push_str(&format!("  {p}\n"));
        }
        s
    }
}

/// Check the whole of the file at `path`: magic, the framing of every record, every chunk
/// (decompressed, against its CRC), the data-section, summary and attachment CRCs, and the
/// statistics, chunk indexes and message indexes against the messages actually present. Err
/// only when the file cannot be read or is not MCAP at all; every damage is a [`Problem`].
pub fn verify(path: &Path) -> Result<Verification, LogError> {
    let (file, len) = read::open_mcap(path)?;
    let mut w = walk(file, len, true).map_err(|e| LogError::io(path, e))?;
    let mut problems = std::mem::take(&mut w.problems);
    problems.extend(w.cut.clone());
    let d = &w.decoded;
    let mut v = Verification {
        path: path.display().to_string(),
        messages: d.messages,
        chunks: w.chunks.len() as u64,
        channels: 0,
        attachments: d.attachments,
        metadata: d.metadata,
        problems: Vec::new(),
        cut: w.cut.is_some(),
    };
    // The summary says what the data section holds; it is only compared with a data section
    // that could be walked to its end.
    if problems.is_empty() {
        match read::checked_summary(path) {
            Ok((summary, at)) => {
                v.channels = summary.channels.len() as u64;
                consistency(&summary, at.summary_start, &w, &mut problems);
            }
            Err(f) => problems.push(f.into_problem()),
        }
    }
    problems.sort_by_key(|p| p.offset);
    problems.dedup();
    v.problems = problems;
    Ok(v)
}

/// The summary's statistics and indexes against the messages the walk counted.
fn consistency(summary: &mcap::Summary, summary_start: u64, w: &Walk, problems: &mut Vec<Problem>) {
    let d = &w.decoded;
    let mut bad = |what: String| problems.push(problem(summary_start, what));
    if let Some(stats) = &summary.stats {
        if stats.message_count != d.messages {
            bad(format!(
                "the statistics count {} messages, the chunks hold {}",
                stats.message_count, d.messages
            ));
        }
        let counted: BTreeMap<u16, u64> = stats
            .channel_message_counts
            .iter()
            .filter(|(_, n)| **n > 0)
            .map(|(c, n)| (*c, *n))
            .collect();
        if counted != d.per_channel {
            bad(format!(
                "the statistics' message counts per channel {counted:?} are not those of the messages present {:?}",
                d.per_channel
            ));
        }
        if let Some((first, last)) = d.span
            && (stats.message_start_time, stats.message_end_time) != (first, last)
        {
            bad(format!(
                "the statistics give the time span {} .. {} ns, the messages span {first} .. {last} ns",
                stats.message_start_time, stats.message_end_time
            ));
        }
        if u64::from(stats.chunk_count) != w.chunks.len() as u64 {
            bad(format!(
                "the statistics count {} chunks, the file holds {}",
                stats.chunk_count,
                w.chunks.len()
            ));
        }
        if stats.attachment_count as u64 != d.attachments {
            bad(format!(
                "the statistics count {} attachments, the file holds {}",
                stats.attachment_count, d.attachments
            ));
        }
        if stats.metadata_count as u64 != d.metadata {
            bad(format!(
                "the statistics count {} metadata records, the file holds {}",
                stats.metadata_count, d.metadata
            ));
        }
    } else if w.requires_crcs {
        bad("the summary has no statistics record, which laneplay always writes".into());
    }
    if !summary.chunk_indexes.is_empty() || w.requires_crcs {
        if summary.chunk_indexes.len() != w.chunks.len() {
            bad(format!(
                "the summary indexes {} chunks, the file holds {}",
                summary.chunk_indexes.len(),
                w.chunks.len()
            ));
        }
        for (ix, c) in summary.chunk_indexes.iter().zip(&w.chunks) {
            if (ix.chunk_start_offset, ix.message_start_time, ix.message_end_time)
                != (c.offset, c.start_ns, c.end_ns)
                || ix.chunk_start_offset + ix.chunk_length != c.end
            {
                problems.push(problem(
                    c.offset,
                    format!("{c}: its chunk index in the summary does not describe it"),
                ));
            }
        }
    }
    if d.message_indexes > 0 && d.indexed != d.per_channel {
        problems.push(problem(
            summary_start,
            format!(
                "the message indexes list {:?} messages per channel, the chunks hold {:?}",
                d.indexed, d.per_channel
            ),
        ));
    }
}

/// What every reader made of a file: [`read_all`]'s answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReadAll {
    /// `laneplay inspect`'s output, from the summary alone.
    pub inspect: String,
    /// (messages, last log time in ns), streamed after [`LogFile::open`].
    pub messages: (u64, u64),
    /// sha256 over every message's topic, log time and data, in file order.
    pub messages_sha256: String,
    /// `laneplay inspect --verify`'s output.
    pub verify: String,
    /// Vehicles and last step of the log's tracks, as log-replay agents read them (or why
    /// they cannot be).
    pub tracks: Result<(usize, u64), String>,
}

/// The fuzzing entry: every path a command reads a log by (the summary as `inspect` reads
/// it, [`LogFile::open`] and all its messages as `plot`, `replay` and `diff` do, `inspect
/// --verify`, and the tracks log-replay agents read), run on the file at `path`, whatever its
/// bytes. It must never panic, abort or hang, and it reserves memory only for lengths it has
/// checked against the file.
///
/// Ok only when every reader read the file and found nothing wrong with it; the first error
/// otherwise (every path is run even after one fails, so each is exercised). An Ok on a damaged
/// file would be a quietly wrong answer: a fuzzer can assert that an Ok answer is that of the
/// undamaged file.
pub fn read_all(path: &Path) -> Result<ReadAll, LogError> {
    let inspect = overview(path).map(|o| o.render());
    let streamed = (|| {
        let log = LogFile::open(path)?;
        let mut hasher = Sha256::new();
        let mut messages = log.messages()?;
        for m in &mut messages {
            let m = m?;
            hasher.update(m.topic().as_bytes());
            hasher.update(m.log_time_ns.to_le_bytes());
            hasher.update((m.data.len() as u64).to_le_bytes());
            hasher.update(&m.data);
        }
        Ok::<_, LogError>((messages.read_so_far(), format!("{:x}", hasher.finalize())))
    })();
    let verified = verify(path);
    let tracks = super::tracks::read(path, &mut |_| {}).map(|t| (t.tracks.len(), t.last_step));
    let (messages, messages_sha256) = streamed?;
    let verify = verified?;
    if let Some(p) = verify.problems.first() {
        return Err(LogError::damaged(path, p, None));
    }
    Ok(ReadAll {
        inspect: inspect?,
        messages,
        messages_sha256,
        verify: verify.render(),
        tracks: tracks.map_err(|e| e.to_string()),
    })
}
