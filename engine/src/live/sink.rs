//! A run watched live: its recorder's messages go to the log file as ever and, as they are
//! written, to the live server, which holds the run's thread to the chosen pace. The file gets
//! every message whatever a client does, so a run watched (paused, stepped, joined late) writes
//! the bytes a run not watched writes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use super::server::LiveServer;
use crate::log::file::McapFile;
use crate::log::sink::{ChannelSpec, MessageSink, RecordError, SharedSink, err};
use crate::log::write::{RecordOptions, Recorder};
use crate::sim::{RunFailed, SimError, Simulation, Summary};

/// The log file (if any) and the live server, as one [`MessageSink`].
pub struct LiveSink<S: MessageSink> {
    file: Option<S>,
    live: Arc<LiveServer>,
    /// Channel ids when there is no file to give them.
    next_id: u16,
    /// What error messages name when there is no file.
    name: PathBuf,
}

impl<S: MessageSink> LiveSink<S> {
    pub fn new(file: Option<S>, live: Arc<LiveServer>) -> LiveSink<S> {
        let name = PathBuf::from(format!("the live view at {}", live.url()));
        LiveSink {
            file,
            live,
            next_id: 0,
            name,
        }
    }
}

impl<S: MessageSink> MessageSink for LiveSink<S> {
    fn path(&self) -> &Path {
        match &self.file {
            Some(f) => f.path(),
            None => &self.name,
        }
    }

    fn add_channel(&mut self, spec: &ChannelSpec<'_>) -> Result<u16, RecordError> {
        let id = match &mut self.file {
            Some(f) => f.add_channel(spec)?,
            None => {
                self.next_id += 1;
                self.next_id
            }
        };
        self.live.add_channel(id, spec).map_err(|e| err(&self.name, e))?;
        Ok(id)
    }

    fn write(&mut self, channel: u16, log_time_ns: u64, data: &[u8]) -> Result<(), RecordError> {
        if let Some(f) = &mut self.file {
            f.write(channel, log_time_ns, data)?;
        }
        self.live.publish(channel, log_time_ns, data);
        Ok(())
    }

    fn metadata(&mut self, name: &str, entries: &BTreeMap<String, String>) -> Result<(), RecordError> {
        match &mut self.file {
            Some(f) => f.metadata(name, entries),
            None => Ok(()),
        }
    }

    fn finish(&mut self) -> Result<Option<PathBuf>, RecordError> {
        match &mut self.file {
            Some(f) => f.finish(),
            None => Ok(None),
        }
    }

    fn flush(&mut self) -> Result<(), RecordError> {
        match &mut self.file {
            Some(f) => f.flush(),
            None => Ok(()),
        }
    }

    fn shared(&self) -> Option<Arc<dyn SharedSink>> {
        self.file.as_ref().and_then(|f| f.shared())
    }
}

/// Run `sim` to the end served live by `live`, its log written to `log` when given: what
/// `log::write::run` is for a run nobody watches. The server outlives the run, for the caller to
/// keep the last state served as long as it likes.
pub fn run(
    sim: Simulation,
    options: RecordOptions,
    log: Option<&Path>,
    live: Arc<LiveServer>,
) -> Result<Summary, RunFailed> {
    let observer = |e: RecordError| SimError::Observer(Box::new(e));
    let file = match log {
        None => None,
        Some(path) => match McapFile::create(path, sim.run_info(), sim.world().vehicles.len()) {
            Ok(f) => Some(f),
            Err(e) => return Err(sim.failed_before_start(observer(e))),
        },
    };
    match Recorder::new(LiveSink::new(file, live), sim.run_info(), options, sim.world()) {
        Ok(mut recorder) => sim.run(Some(&mut recorder)),
        Err(e) => Err(sim.failed_before_start(observer(e))),
    }
}
