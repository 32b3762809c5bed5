//! A recorded log served live (`laneplay view`): its messages in file order (each topic in
//! log-time order, as laneplay writes them) at the chosen pace, so a log on a cluster node can be
//! watched from a laptop without copying it. Channels are advertised as the log first uses them.

use std::collections::BTreeSet;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

use super::server::LiveServer;
use crate::log::read::{LogError, LogFile};
use crate::log::sink::ChannelSpec;

/// What was shown.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Played {
    pub messages: u64,
    /// The log time of the last message shown, ns.
    pub last_ns: u64,
    /// A stop (Ctrl-C) ended the playback before the log's end.
    pub stopped: bool,
}

/// Serve every message of `log` through `live`, paced by its control. `stop` (SIGINT/SIGTERM)
/// ends it early.
pub fn play(log: &LogFile, live: &LiveServer, stop: Option<&Arc<AtomicUsize>>) -> Result<Played, LogError> {
    let mut advertised = BTreeSet::new();
    let mut played = Played::default();
    for message in log.messages()? {
        if stop.is_some_and(|s| s.load(Ordering::Relaxed) != 0) {
            played.stopped = true;
            break;
        }
        let message = message?;
        let channel = &message.channel;
        if advertised.insert(channel.id) {
            let (schema_name, schema_encoding, schema): (&str, &str, &[u8]) = match &channel.schema {
                Some(s) => (&s.name, &s.encoding, &s.data),
                None => ("", "", &[]),
            };
            let spec = ChannelSpec {
                topic: &channel.topic,
                schema_name,
                schema_encoding,
                schema,
                message_encoding: &channel.message_encoding,
            };
            live.add_channel(channel.id, &spec)
                .map_err(|e| LogError::io(log.path(), e))?;
        }
        live.publish(channel.id, message.log_time_ns, &message.data);
        played.messages += 1;
        played.last_ns = message.log_time_ns;
    }
    Ok(played)
}
