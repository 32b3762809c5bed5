//! A log's summary for people (`laneplay inspect`): metadata, attachments, topics with their
//! schemas and message counts, and the time span. Uses only the summary section and the
//! indexes, so it is instant on large files.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use super::read::{self, LogError};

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

pub fn overview(path: &Path) -> Result<LogOverview, LogError> {
    let summary = read::summary(path)?;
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
