//! A run watched as it happens, and a recorded log served the same way: the Foxglove WebSocket
//! protocol, served by the `foxglove` crate's live server, with the log's own channels and
//! schemas (a client sees what the log holds). `server` is the server and its late-join
//! latching, `handshake` lets viewers that know the protocol by its old name connect,
//! `control` is the pace (real time, a factor, max) and the pause/resume/step services, `sink`
//! the recorder's sink that writes the log and serves it at once, `play` a recorded log.
//! docs/live.md describes it for people. Layers: above `log` and `sim`, below the command line.

pub mod control;
pub mod handshake;
pub mod play;
pub mod server;
pub mod sink;

pub use control::{Control, PaceState, Speed};
pub use server::{DEFAULT_ADDRESS, LiveError, LiveOptions, LiveServer};
