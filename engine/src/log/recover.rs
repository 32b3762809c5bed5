//! `laneplay recover`: a log whose process died before finishing it (a plugin that crashed the
//! process, SIGKILL, power loss) has its header, metadata and complete chunks on disk but no
//! summary or indexes. This reads it record by record, as far as it is whole, and writes the
//! same records into a new, indexed log (like the MCAP CLI's `mcap recover`), with a
//! `laneplay.recovered` record saying what was saved and where the file was cut.

use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Read};
use std::path::{Path, PathBuf};

use mcap::records::{Metadata, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::file::write_options;
use super::format::metadata;
use super::read::{LogError, read_some};

/// What `recover` saved.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovered {
    pub out: PathBuf,
    pub messages: u64,
    /// Log time of the last message saved, ns.
    pub last_log_time_ns: u64,
    /// Why the rest could not be read (None: the file was whole).
    pub cut: Option<String>,
    /// The run's `laneplay.outcome`, when the file had one (then it was finished after all).
    pub outcome: Option<String>,
}

/// Rebuild the log in `input` as far as it is whole into `output`.
pub fn recover(input: &Path, output: &Path) -> Result<Recovered, LogError> {
    let io = |p: &Path, e: &dyn std::fmt::Display| LogError::Io {
        path: p.display().to_string(),
        cause: e.to_string(),
    };
    let mut file = File::open(input).map_err(|e| io(input, &e))?;
    let mut magic = [0u8; 8];
    if file.read_exact(&mut magic).is_err() || magic != *mcap::MAGIC {
        return Err(LogError::NotMcap {
            path: input.display().to_string(),
            cause: "it does not begin with the MCAP magic bytes, so there is nothing to recover".into(),
        });
    }
    let mut file = File::open(input).map_err(|e| io(input, &e))?;
    // Written under a temporary name and renamed once finished: a recovery that fails leaves
    // nothing that could be taken for a log.
    let tmp = crate::files::temporary_path(output);
    let result = recover_into(input, &mut file, &tmp, output);
    match result {
        Ok(saved) => {
            std::fs::rename(&tmp, output).map_err(|e| io(output, &e))?;
            Ok(saved)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&tmp);
            Err(e)
        }
    }
}

/// [`recover`] into `tmp`; `output` is the name in messages and the recovered record.
fn recover_into(input: &Path, file: &mut File, tmp: &Path, output: &Path) -> Result<Recovered, LogError> {
    let io = |p: &Path, e: &dyn std::fmt::Display| LogError::Io {
        path: p.display().to_string(),
        cause: e.to_string(),
    };
    let out = File::create(tmp).map_err(|e| io(output, &e))?;
    let mut writer = write_options()
        .create(BufWriter::new(out))
        .map_err(|e| io(output, &e))?;
    // A damaged chunk is found before any of its messages are written.
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_prevalidate_chunk_crcs(true)
            .with_skip_end_magic(false)
            // A length read from a damaged file is refused, not allocated.
            .with_record_length_limit(super::verify::MAX_CHUNK_UNCOMPRESSED as usize),
    );
    let mut saved = Recovered {
        out: output.to_path_buf(),
        messages: 0,
        last_log_time_ns: 0,
        cut: None,
        outcome: None,
    };
    let mut w_err = None;
    while let Some(event) = reader.next_event() {
        let event = match event {
            Ok(e) => e,
            Err(e) => {
                saved.cut = Some(match e {
                    mcap::McapError::UnexpectedEof => {
                        "the file ends inside a record (it was cut there)".to_string()
                    }
                    other => other.to_string(),
                });
                break;
            }
        };
        match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = read_some(file, reader.insert(need)).map_err(|e| io(input, &e))?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = match mcap::parse_record(opcode, data) {
                    Ok(r) => r,
                    Err(e) => {
                        saved.cut = Some(format!("a record does not parse: {e}"));
                        break;
                    }
                };
                let written = match record {
                    Record::Schema { header, data } => writer
                        .add_schema_with_id(header.id, &header.name, &header.encoding, &data)
                        .map(drop),
                    Record::Channel(c) => writer
                        .add_channel_with_id(c.id, c.schema_id, &c.topic, &c.message_encoding, &c.metadata)
                        .map(drop),
                    Record::Message { header, data } => {
                        saved.messages += 1;
                        saved.last_log_time_ns = saved.last_log_time_ns.max(header.log_time);
                        writer.write_to_known_channel(&header, &data)
                    }
                    Record::Metadata(m) => {
                        if m.name == metadata::OUTCOME {
                            saved.outcome = m.metadata.get(metadata::outcome::OUTCOME).cloned();
                        }
                        if m.name == metadata::RECOVERED {
                            Ok(())
                        } else {
                            writer.write_metadata(&m)
                        }
                    }
                    Record::Attachment { header, data, .. } => writer.attach(&mcap::Attachment {
                        log_time: header.log_time,
                        create_time: header.create_time,
                        name: header.name,
                        media_type: header.media_type,
                        data: Cow::Borrowed(&data),
                    }),
                    // Indexes, statistics and the summary are written anew.
                    _ => Ok(()),
                };
                if let Err(e) = written {
                    w_err = Some(e);
                    break;
                }
            }
        }
    }
    if let Some(e) = w_err {
        return Err(io(output, &e));
    }
    use metadata::recovered as k;
    let mut m = BTreeMap::from([
        (k::FROM.to_string(), input.display().to_string()),
        (k::MESSAGES.to_string(), saved.messages.to_string()),
        (
            k::LAST_LOG_TIME_NS.to_string(),
            saved.last_log_time_ns.to_string(),
        ),
    ]);
    if let Some(cut) = &saved.cut {
        m.insert(k::CUT.to_string(), cut.clone());
    }
    writer
        .write_metadata(&Metadata {
            name: metadata::RECOVERED.to_string(),
            metadata: m,
        })
        .map_err(|e| io(output, &e))?;
    if saved.outcome.is_none() {
        use metadata::outcome as o;
        let m = BTreeMap::from([
            (o::OUTCOME.to_string(), "cut".to_string()),
            (
                o::REASON.to_string(),
                "the process ended before it finished the log (a plugin that crashed or exited the process, SIGKILL, power loss); recovered up to the last complete chunk".to_string(),
            ),
        ]);
        writer
            .write_metadata(&Metadata {
                name: metadata::OUTCOME.to_string(),
                metadata: m,
            })
            .map_err(|e| io(output, &e))?;
    }
    writer.finish().map_err(|e| io(output, &e))?;
    Ok(saved)
}
