//! What a log's bytes are checked against before anything in them is used; `laneplay inspect
//! --verify` (inspect.rs) runs all of it at once.
//!
//! MCAP protects its parts with CRC-32s: one per chunk (of its uncompressed records), one of the
//! whole data section (in the Data End record), one of the summary section (in the footer), one
//! per attachment. A CRC of 0 means "not written" in MCAP; laneplay's writer always writes them,
//! so in a log whose header names laneplay as its writer a 0 CRC is damage, and in an MCAP file
//! from another writer it is a check that cannot be made.
//!
//! Lengths come from the file and are untrusted: [`walk`] follows the file record by record
//! (opcode and length) and checks every length against the bytes that are left before
//! anything is read or allocated for it, and a chunk's uncompressed size against
//! [`MAX_CHUNK_UNCOMPRESSED`]. The mcap crate's readers then run with a record length limit
//! no larger than the largest length the walk accepted, so they never reserve what a damaged
//! length asks for. The walk also hashes every byte on its way, so it checks the data-section
//! and summary CRCs in the same pass.

use std::collections::BTreeMap;
use std::fmt;
use std::fs::File;
use std::io::{self, BufReader, Read, Seek, SeekFrom};

use crc32fast::Hasher;
use mcap::records::{Record, op};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

/// A chunk that says it holds more than this uncompressed is refused as damaged before a byte
/// is reserved for it: laneplay closes its chunks at 4 MiB (file.rs), and one flipped bit in
/// the size field must not make a reader reserve gigabytes.
pub const MAX_CHUNK_UNCOMPRESSED: u64 = 256 << 20;

/// The header record is a profile and a library name; more than this is damage, not a name.
const MAX_HEADER: u64 = 1 << 20;

/// The footer record and the end magic, the last bytes of a complete MCAP file.
pub(super) const FOOTER_AND_MAGIC: u64 = 1 + 8 + 20 + 8;

/// One damaged place in a log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Where in the file, in bytes from its start.
    pub offset: u64,
    pub what: String,
}

impl fmt::Display for Problem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "byte {}: {}", self.offset, self.what)
    }
}

pub(super) fn problem(offset: u64, what: impl Into<String>) -> Problem {
    Problem {
        offset,
        what: what.into(),
    }
}

/// A chunk as its header describes it: what an error inside it is reported with.
#[derive(Debug, Clone)]
pub(super) struct ChunkFrame {
    /// The chunk record's first byte (its opcode).
    pub offset: u64,
    /// The byte after the record.
    pub end: u64,
    pub start_ns: u64,
    pub end_ns: u64,
}

impl fmt::Display for ChunkFrame {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "the chunk at byte {} (log time {:.3} s .. {:.3} s)",
            self.offset,
            self.start_ns as f64 * 1e-9,
            self.end_ns as f64 * 1e-9
        )
    }
}

/// What the messages actually present are, counted by a walk that decodes the chunks.
#[derive(Debug, Clone, Default)]
pub(super) struct Decoded {
    pub per_channel: BTreeMap<u16, u64>,
    pub messages: u64,
    /// (first, last) log time over all messages.
    pub span: Option<(u64, u64)>,
    /// Message index entries per channel, over all message index records.
    pub indexed: BTreeMap<u16, u64>,
    pub message_indexes: u64,
    pub attachments: u64,
    pub metadata: u64,
}

/// What [`walk`] found.
#[derive(Debug, Default)]
pub(super) struct Walk {
    /// The header's library names laneplay: every CRC must be there.
    pub requires_crcs: bool,
    pub chunks: Vec<ChunkFrame>,
    pub problems: Vec<Problem>,
    /// The file ends before its footer (and does not end like a complete file): cut short,
    /// which `laneplay recover` is for, rather than damaged.
    pub cut: Option<Problem>,
    /// The largest record, or uncompressed chunk, the walk accepted: what the mcap readers may
    /// buffer.
    pub max_len: u64,
    pub decoded: Decoded,
}

impl Walk {
    /// The record length limit for the mcap readers.
    pub fn record_limit(&self) -> usize {
        usize::try_from(self.max_len.clamp(1 << 16, MAX_CHUNK_UNCOMPRESSED)).unwrap_or(usize::MAX)
    }
}

/// The file read from the start, every byte through the hashers that are on.
struct Src {
    r: BufReader<File>,
    pos: u64,
    len: u64,
    data: Option<Hasher>,
    summary: Option<Hasher>,
}

impl Src {
    fn left(&self) -> u64 {
        self.len - self.pos.min(self.len)
    }

    fn hash(&mut self, b: &[u8]) {
        if let Some(h) = &mut self.data {
            h.update(b);
        }
        if let Some(h) = &mut self.summary {
            h.update(b);
        }
    }

    /// Read without hashing; the caller hashes (or not) once it knows what the bytes are.
    fn raw(&mut self, buf: &mut [u8]) -> io::Result<()> {
        self.r.read_exact(buf)?;
        self.pos += buf.len() as u64;
        Ok(())
    }

    fn read(&mut self, buf: &mut [u8]) -> io::Result<()> {
        self.raw(buf)?;
        self.hash(buf);
        Ok(())
    }

    /// `n` bytes, which the caller has checked are in the file.
    fn vec(&mut self, n: u64) -> io::Result<Vec<u8>> {
        let mut v = vec![0; usize::try_from(n).map_err(io::Error::other)?];
        self.read(&mut v)?;
        Ok(v)
    }

    fn skip(&mut self, mut n: u64) -> io::Result<()> {
        let mut buf = [0u8; 1 << 16];
        while n > 0 {
            let k = n.min(buf.len() as u64) as usize;
            self.read(&mut buf[..k])?;
            n -= k as u64;
        }
        Ok(())
    }
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0u8; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}

fn opcode_name(opcode: u8) -> String {
    let name = match opcode {
        op::HEADER => "header",
        op::FOOTER => "footer",
        op::SCHEMA => "schema",
        op::CHANNEL => "channel",
        op::MESSAGE => "message",
        op::CHUNK => "chunk",
        op::MESSAGE_INDEX => "message index",
        op::CHUNK_INDEX => "chunk index",
        op::ATTACHMENT => "attachment",
        op::ATTACHMENT_INDEX => "attachment index",
        op::STATISTICS => "statistics",
        op::METADATA => "metadata",
        op::METADATA_INDEX => "metadata index",
        op::SUMMARY_OFFSET => "summary offset",
        op::DATA_END => "data end",
        _ => return format!("record with unknown opcode 0x{opcode:02x}"),
    };
    format!("{name} record")
}

/// Whether the file ends the way a finished MCAP file does: a footer record, then the magic.
/// A file that does is complete, so a length that runs past its end is damage, not a cut.
pub(super) fn ends_complete(file: &mut File, len: u64) -> io::Result<bool> {
    if len < 8 + FOOTER_AND_MAGIC {
        return Ok(false);
    }
    let mut tail = [0u8; FOOTER_AND_MAGIC as usize];
    file.seek(SeekFrom::Start(len - FOOTER_AND_MAGIC))?;
    file.read_exact(&mut tail)?;
    Ok(tail[0] == op::FOOTER && tail[FOOTER_AND_MAGIC as usize - 8..] == *mcap::MAGIC)
}

/// Walk `file` (`len` bytes) record by record from its start: check the magic, every record's
/// length against what is left of the file, chunk headers, attachment CRCs, the data-section
/// CRC and the summary CRC. With `decode`, also decompress every chunk and check its CRC, and
/// count the messages, message index entries, attachments and metadata records; without, chunk
/// contents are left to the reader that streams them. Err only when the file cannot be read.
pub(super) fn walk(mut file: File, len: u64, decode: bool) -> io::Result<Walk> {
    let complete = ends_complete(&mut file, len)?;
    file.seek(SeekFrom::Start(0))?;
    let mut w = Walk::default();
    let mut s = Src {
        r: BufReader::with_capacity(1 << 20, file),
        pos: 0,
        len,
        data: Some(Hasher::new()),
        summary: None,
    };
    // A length that runs past the end: a cut file ends so; in a complete one it is damage.
    let past_end = |w: &mut Walk, p: Problem| {
        if complete {
            w.problems.push(p);
        } else {
            w.cut = Some(Problem {
                what: format!(
                    "the file ends inside this record ({}): it was cut short; `laneplay recover` finishes such a log",
                    p.what
                ),
                ..p
            });
        }
    };
    // The record before the one being read: a wrong length there is what makes the walk land
    // where no record starts.
    let mut previous: Option<(u64, String)> = None;
    let mut magic = [0u8; 8];
    if len < 8 {
        w.cut = Some(problem(0, "the file is shorter than the MCAP magic bytes"));
        return Ok(w);
    }
    s.read(&mut magic)?;
    if magic != *mcap::MAGIC {
        w.problems
            .push(problem(0, "the file does not begin with the MCAP magic bytes"));
        return Ok(w);
    }
    let mut data_end_at = None;
    loop {
        let at = s.pos;
        if s.left() == 0 {
            w.cut = Some(problem(at, "the file ends here, before its footer"));
            break;
        }
        if s.left() < 9 {
            let p = problem(
                at,
                format!(
                    "the file ends {} bytes into a record's opcode and length",
                    s.left()
                ),
            );
            past_end(&mut w, p);
            break;
        }
        let mut head = [0u8; 9];
        s.raw(&mut head)?;
        let opcode = head[0];
        let rec_len = u64_at(&head, 1);
        let what = opcode_name(opcode);
        let mut data_crc = None;
        if opcode == op::DATA_END {
            // The data-section CRC covers every byte before the Data End record.
            data_crc = s.data.take().map(Hasher::finalize);
        } else {
            s.hash(&head);
        }
        if w.requires_crcs && !(op::HEADER..=op::DATA_END).contains(&opcode) {
            // laneplay writes no other records, so no record starts here.
            let before = previous.as_ref().map_or(String::new(), |(at, what)| {
                format!(": the length of the {what} before it, at byte {at}, must be damaged")
            });
            w.problems.push(problem(
                at,
                format!("no record starts here (opcode 0x{opcode:02x}){before}"),
            ));
            break;
        }
        if rec_len > s.left() {
            let before = match &previous {
                Some((p_at, p_what)) if complete => format!(
                    " (or no record starts here, and the length of the {p_what} before it, at byte {p_at}, is damaged)"
                ),
                _ => String::new(),
            };
            let p = problem(
                at,
                format!(
                    "the {what} says it is {rec_len} bytes long, but the file has {} bytes after it{before}",
                    s.left()
                ),
            );
            past_end(&mut w, p);
            break;
        }
        let end = s.pos + rec_len;
        previous = Some((at, what.clone()));
        match opcode {
            op::HEADER => {
                if rec_len > MAX_HEADER {
                    w.problems
                        .push(problem(at, format!("the header record is {rec_len} bytes long")));
                    s.skip(rec_len)?;
                } else {
                    let body = s.vec(rec_len)?;
                    match mcap::parse_record(op::HEADER, &body) {
                        Ok(Record::Header(h)) => {
                            w.requires_crcs = h.library.starts_with(super::format::ENGINE)
                        }
                        Ok(_) => {}
                        Err(e) => w
                            .problems
                            .push(problem(at, format!("the header record cannot be read: {e}"))),
                    }
                }
            }
            op::CHUNK => chunk(&mut s, &mut w, at, rec_len, head, decode)?,
            op::ATTACHMENT => {
                let body = s.vec(rec_len)?;
                w.decoded.attachments += 1;
                match mcap::parse_record(op::ATTACHMENT, &body) {
                    Ok(Record::Attachment { header, crc, .. }) => {
                        if crc == 0 && w.requires_crcs {
                            w.problems.push(problem(
                                at,
                                format!("attachment {}: its CRC is 0 (not written), but laneplay always writes one", header.name),
                            ));
                        }
                    }
                    Ok(_) => {}
                    Err(mcap::McapError::BadAttachmentCrc { .. }) => w.problems.push(problem(
                        at,
                        "the attachment's content does not match its CRC (a byte inside it changed)",
                    )),
                    Err(e) => w
                        .problems
                        .push(problem(at, format!("the attachment record cannot be read: {e}"))),
                }
            }
            op::MESSAGE_INDEX if decode => {
                let body = s.vec(rec_len)?;
                w.decoded.message_indexes += 1;
                match mcap::parse_record(op::MESSAGE_INDEX, &body) {
                    Ok(Record::MessageIndex(ix)) => {
                        *w.decoded.indexed.entry(ix.channel_id).or_default() += ix.records.len() as u64
                    }
                    Ok(_) => {}
                    Err(e) => w.problems.push(problem(
                        at,
                        format!("the message index record cannot be read: {e}"),
                    )),
                }
            }
            op::MESSAGE if decode => {
                let body = s.vec(rec_len)?;
                match mcap::parse_record(op::MESSAGE, &body) {
                    Ok(Record::Message { header, .. }) => {
                        count(&mut w.decoded, header.channel_id, header.log_time)
                    }
                    Ok(_) => {}
                    Err(e) => w
                        .problems
                        .push(problem(at, format!("the message record cannot be read: {e}"))),
                }
            }
            op::METADATA if decode => {
                let body = s.vec(rec_len)?;
                w.decoded.metadata += 1;
                if let Err(e) = mcap::parse_record(op::METADATA, &body) {
                    w.problems
                        .push(problem(at, format!("the metadata record cannot be read: {e}")));
                }
            }
            op::DATA_END => {
                if rec_len < 4 {
                    w.problems.push(problem(
                        at,
                        format!("the data end record is {rec_len} bytes long, not 4"),
                    ));
                    s.skip(rec_len)?;
                } else {
                    let mut crc = [0u8; 4];
                    s.read(&mut crc)?;
                    s.skip(rec_len - 4)?;
                    let saved = u32::from_le_bytes(crc);
                    if saved == 0 {
                        if w.requires_crcs {
                            w.problems.push(problem(
                                at,
                                "the data-section CRC is 0 (not written), but laneplay always writes one",
                            ));
                        }
                    } else if data_crc.is_some_and(|c| c != saved) {
                        w.problems.push(problem(
                            at,
                            "the data section does not match its CRC (in the data end record): a byte of it changed, in a chunk (whose own CRC then fails too) or outside the chunks (the header, a metadata record, an attachment, a chunk header or a message index)",
                        ));
                    }
                }
                data_end_at = Some(s.pos);
                // The summary CRC covers everything from here through the footer's fields.
                s.summary = Some(Hasher::new());
            }
            op::FOOTER => {
                if rec_len != 20 {
                    w.problems.push(problem(
                        at,
                        format!("the footer record is {rec_len} bytes long, not 20"),
                    ));
                    break;
                }
                let mut body = [0u8; 20];
                s.raw(&mut body)?;
                s.hash(&body[..16]);
                let summary_start = u64_at(&body, 0);
                let saved = u32_at(&body, 16);
                if summary_start != 0 && Some(summary_start) != data_end_at {
                    w.problems.push(problem(
                        at,
                        format!(
                            "the footer says the summary starts at byte {summary_start}, but the data section ends at byte {}",
                            data_end_at.map_or("(no data end record)".into(), |d| d.to_string())
                        ),
                    ));
                }
                let calculated = s.summary.take().map(Hasher::finalize);
                if saved == 0 {
                    if w.requires_crcs {
                        w.problems.push(problem(
                            at,
                            "the summary CRC is 0 (not written), but laneplay always writes one",
                        ));
                    }
                } else if calculated.is_some_and(|c| c != saved) {
                    w.problems.push(problem(
                        summary_start.max(data_end_at.unwrap_or(0)),
                        "the summary section does not match its CRC (in the footer): a byte of the channels, schemas, statistics or indexes changed",
                    ));
                }
                if s.left() < 8 {
                    past_end(&mut w, problem(s.pos, "the file ends inside the end magic bytes"));
                } else {
                    let mut magic = [0u8; 8];
                    s.raw(&mut magic)?;
                    if magic != *mcap::MAGIC {
                        w.problems.push(problem(
                            s.pos - 8,
                            "the file does not end with the MCAP magic bytes",
                        ));
                    } else if s.left() > 0 {
                        w.problems
                            .push(problem(s.pos, format!("{} bytes follow the end magic", s.left())));
                    }
                }
                break;
            }
            _ => s.skip(rec_len)?,
        }
        if opcode != op::CHUNK {
            w.max_len = w.max_len.max(rec_len);
        }
        debug_assert_eq!(s.pos, end);
    }
    Ok(w)
}

fn count(d: &mut Decoded, channel: u16, t: u64) {
    *d.per_channel.entry(channel).or_default() += 1;
    d.messages += 1;
    d.span = Some(d.span.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
}

/// The fixed fields of a chunk header before its compression name, and after it.
const CHUNK_FIXED: u64 = 8 + 8 + 8 + 4 + 4;

fn chunk(s: &mut Src, w: &mut Walk, at: u64, rec_len: u64, head: [u8; 9], decode: bool) -> io::Result<()> {
    if rec_len < CHUNK_FIXED + 8 {
        w.problems.push(problem(
            at,
            format!("the chunk record is {rec_len} bytes long, shorter than a chunk header"),
        ));
        return s.skip(rec_len);
    }
    let mut header = s.vec(CHUNK_FIXED)?;
    let (start_ns, end_ns) = (u64_at(&header, 0), u64_at(&header, 8));
    let uncompressed = u64_at(&header, 16);
    let crc = u32_at(&header, 24);
    let name_len = u64::from(u32_at(&header, 28));
    let frame = ChunkFrame {
        offset: at,
        end: at + 9 + rec_len,
        start_ns,
        end_ns,
    };
    if name_len > rec_len - CHUNK_FIXED - 8 {
        w.problems.push(problem(
            at,
            format!("{frame}: its compression name is {name_len} bytes long, more than the chunk holds"),
        ));
        w.chunks.push(frame);
        return s.skip(rec_len - CHUNK_FIXED);
    }
    header.extend(s.vec(name_len + 8)?);
    let compressed = u64_at(&header, header.len() - 8);
    let compression = String::from_utf8_lossy(&header[CHUNK_FIXED as usize..header.len() - 8]).into_owned();
    let rest = rec_len - header.len() as u64;
    let mut bad = None;
    if compressed > rest {
        bad = Some(format!(
            "{frame}: it says its data is {compressed} bytes, but the chunk holds {rest}"
        ));
    } else if uncompressed > MAX_CHUNK_UNCOMPRESSED {
        bad = Some(format!(
            "{frame}: it says it holds {uncompressed} bytes uncompressed, more than any log holds in one chunk ({MAX_CHUNK_UNCOMPRESSED})"
        ));
    } else if !matches!(compression.as_str(), "" | "zstd" | "lz4") {
        bad = Some(format!(
            "{frame}: it is compressed with `{compression}`, which laneplay cannot read"
        ));
    } else if crc == 0 && w.requires_crcs {
        bad = Some(format!(
            "{frame}: its CRC is 0 (not written), but laneplay always writes one"
        ));
    }
    if let Some(what) = bad {
        w.problems.push(problem(at, what));
        w.chunks.push(frame);
        return s.skip(rest);
    }
    w.max_len = w.max_len.max(uncompressed).max(compressed);
    if decode {
        let mut record = head.to_vec();
        record.extend_from_slice(&header);
        record.extend(s.vec(rest)?);
        match decode_chunk(&record) {
            Ok(messages) => {
                for &(channel, t) in &messages {
                    count(&mut w.decoded, channel, t);
                    if t < start_ns || t > end_ns {
                        w.problems.push(problem(
                            at,
                            format!("{frame}: it holds a message at t = {:.3} s, outside the time span in its header", t as f64 * 1e-9),
                        ));
                        break;
                    }
                }
            }
            Err(e) => w.problems.push(problem(at, format!("{frame}: {e}"))),
        }
    } else {
        s.skip(rest)?;
    }
    w.chunks.push(frame);
    Ok(())
}

/// Decompress one chunk record (opcode and length included) and check its CRC: the (channel,
/// log time) of each message in it, or what is wrong with it.
fn decode_chunk(record: &[u8]) -> Result<Vec<(u16, u64)>, String> {
    let options = LinearReaderOptions::default()
        .with_skip_start_magic(true)
        .with_skip_end_magic(true)
        .with_prevalidate_chunk_crcs(true)
        .with_record_length_limit(MAX_CHUNK_UNCOMPRESSED as usize);
    let mut reader = LinearReader::new_with_options(options);
    let mut fed = false;
    let mut out = Vec::new();
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| chunk_error(&e))? {
            LinearReadEvent::ReadRequest(_) if fed => reader.notify_read(0),
            LinearReadEvent::ReadRequest(_) => {
                reader.insert(record.len()).copy_from_slice(record);
                reader.notify_read(record.len());
                fed = true;
            }
            LinearReadEvent::Record { data, opcode } => {
                if opcode == op::MESSAGE {
                    match mcap::parse_record(opcode, data) {
                        Ok(Record::Message { header, .. }) => out.push((header.channel_id, header.log_time)),
                        Ok(_) => {}
                        Err(e) => return Err(format!("a message in it cannot be read: {e}")),
                    }
                }
            }
        }
    }
    Ok(out)
}

/// mcap's error inside a chunk, said for people.
pub(super) fn chunk_error(e: &mcap::McapError) -> String {
    match e {
        mcap::McapError::BadChunkCrc { .. } => {
            "its content does not match its CRC (a byte inside it changed)".into()
        }
        mcap::McapError::DecompressionError(d) => format!("it does not decompress ({d})"),
        other => format!("it cannot be read ({other})"),
    }
}
