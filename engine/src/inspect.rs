//! Reading a log's summary for people (`laneplay inspect`): metadata, attachments, topics with
//! their schemas and message counts, and the time span. Uses only the summary section and the
//! indexes, so it is instant on large files.

use mcap::read::Summary;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

#[derive(Debug, thiserror::Error)]
pub enum InspectError {
    #[error("cannot read {path}: {cause}")]
    Io { path: String, cause: String },
    #[error(
        "{path} is not a complete MCAP file: {cause}\n  help: a log that is still being written is named *.mcap.partial; a truncated log can be recovered with `mcap recover` from the MCAP CLI"
    )]
    NotMcap { path: String, cause: String },
}

/// What `inspect` reports, also usable from tests.
#[derive(Debug, Clone, Default)]
pub struct LogOverview {
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    pub attachments: Vec<(String, u64)>,
    /// topic -> (schema name, message encoding, message count)
    pub topics: BTreeMap<String, (String, String, u64)>,
    pub message_count: u64,
    pub start_ns: u64,
    pub end_ns: u64,
    pub chunk_count: u32,
}

pub fn overview(path: &Path) -> Result<LogOverview, InspectError> {
    let p = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| InspectError::Io {
        path: p.clone(),
        cause: e.to_string(),
    })?;
    let not_mcap = |cause: String| InspectError::NotMcap {
        path: p.clone(),
        cause,
    };
    let summary = Summary::read(&bytes)
        .map_err(|e| not_mcap(e.to_string()))?
        .ok_or_else(|| not_mcap("it has no summary section".into()))?;
    let stats = summary
        .stats
        .clone()
        .ok_or_else(|| not_mcap("it has no statistics record".into()))?;
    let mut out = LogOverview {
        message_count: stats.message_count,
        start_ns: stats.message_start_time,
        end_ns: stats.message_end_time,
        chunk_count: stats.chunk_count,
        ..Default::default()
    };
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(&bytes, idx).map_err(|e| not_mcap(e.to_string()))?;
        out.metadata.insert(m.name, m.metadata);
    }
    for idx in &summary.attachment_indexes {
        out.attachments.push((idx.name.clone(), idx.data_size));
    }
    for (id, ch) in &summary.channels {
        let count = stats.channel_message_counts.get(id).copied().unwrap_or(0);
        let schema = ch.schema.as_ref().map(|s| s.name.clone()).unwrap_or_default();
        out.topics
            .insert(ch.topic.clone(), (schema, ch.message_encoding.clone(), count));
    }
    Ok(out)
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
