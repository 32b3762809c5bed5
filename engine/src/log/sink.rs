//! Where a recorder's encoded messages go: a [`MessageSink`] opens channels and takes messages.
//! The MCAP file (`log::file`) is one; replay's comparison with a recorded log is another.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Debug, thiserror::Error)]
#[error("cannot write log {path}: {cause}")]
pub struct RecordError {
    pub path: PathBuf,
    pub cause: String,
}

pub(crate) fn err(path: &Path, e: impl std::fmt::Display) -> RecordError {
    RecordError {
        path: path.to_path_buf(),
        cause: e.to_string(),
    }
}

/// A channel to open: its topic, its messages' schema and encodings.
#[derive(Debug, Clone, Copy)]
pub struct ChannelSpec<'a> {
    pub topic: &'a str,
    pub schema_name: &'a str,
    pub schema_encoding: &'a str,
    pub schema: &'a [u8],
    pub message_encoding: &'a str,
}

/// Where a recorder's encoded messages go.
pub trait MessageSink {
    /// What the messages go to, for error messages.
    fn path(&self) -> &Path;
    /// Open a channel; its id, by which `write` names it.
    fn add_channel(&mut self, spec: &ChannelSpec<'_>) -> Result<u16, RecordError>;
    /// One message: its channel, its log time and its bytes.
    fn write(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError>;
    /// One message in a buffer the sink may keep, and a buffer for the next one in return: a
    /// sink that hands messages to another thread (the MCAP file) takes the buffer itself
    /// instead of a copy. By default, `write` and the same buffer back.
    fn write_buffer(
        &mut self,
        channel: u16,
        log_time_ns: u64,
        data: Vec<u8>,
    ) -> Result<Vec<u8>, RecordError> {
        self.write(channel, log_time_ns, &data)?;
        Ok(data)
    }
    /// A metadata record (name and key-value pairs), e.g. how the run ended.
    fn metadata(&mut self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError>;
    /// Every message is written: the file they are kept in, if any.
    fn finish(&mut self) -> Result<Option<PathBuf>, RecordError>;
    /// Put what was written so far where it survives the process (the MCAP file closes its
    /// chunk); called every simulated second.
    fn flush(&mut self) -> Result<(), RecordError> {
        Ok(())
    }
    /// The same destination, for another thread to finish if the run's own thread cannot (a
    /// plugin call that hangs). None: nothing worth finishing.
    fn shared(&self) -> Option<Arc<dyn SharedSink>> {
        None
    }
}

/// A sink another thread can write to and finish (the watchdog's way to the log).
pub trait SharedSink: Send + Sync {
    fn write(&self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError>;
    fn metadata(&self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError>;
    fn finish(&self) -> Result<PathBuf, RecordError>;
    /// The latest log time written, ns.
    fn last_log_time_ns(&self) -> u64;
}
