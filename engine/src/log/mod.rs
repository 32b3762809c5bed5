//! The log as a layer: everything that knows the log is MCAP lives here, and the simulation
//! knows nothing of it. `format` names every topic, schema and metadata key once; `schema` is
//! the generated protobuf; `viewer` and `write` turn what a run shows into messages (`encode`
//! encodes the long vehicle lists on the run's threads), `sink` is where messages go and `file`
//! the MCAP file that is one;
//! `read` is the one reader, which `diff` (with `flat`), `tracks` and `inspect` build on, and
//! `verify` what it checks a file's bytes against (`inspect` runs all of it: `--verify`);
//! `layout` makes the Foxglove layout that fits a run; `recover` rebuilds a log from a file its process could not finish; `session` is a run driven
//! step by step from outside (the Python package), logged as `write::run` logs it.
//! docs/log-format.md describes the same for people.

pub mod diff;
mod encode;
mod event_text;
pub mod file;
mod flat;
pub mod format;
pub mod inspect;
pub mod layout;
pub mod read;
pub mod recover;
pub mod schema;
pub mod session;
pub mod sink;
pub mod tracks;
pub mod verify;
mod viewer;
pub mod write;

pub use read::LogError;
