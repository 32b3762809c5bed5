//! laneplay: a co-simulation engine for driver-decision models on multi-lane highways.
//!
//! The engine owns time (`clock`), the world (`world`: road, vehicles, drivers), road networks
//! with geometry (`road`, read from OpenDRIVE by `opendrive`), the physics a
//! decision goes through (`physics`: control, dynamics, collision), what each driver sees
//! (`perception`) and the run's figures (`metrics`). Decision models are plugins behind a stable
//! C ABI (`plugin`, and the `laneplay-abi` crate); models exported by FMI tools are FMUs that
//! `fmi` masters (FMI 2.0 and 3.0 co-simulation). `sim` is the step pipeline that ties them
//! together, built from a `scenario`; it shows each step to an observer and knows nothing of
//! logs. `log` is the MCAP log as a layer above it (format, writer, the one reader, diff,
//! tracks for log-replay agents), `live` serves a run or a log to a viewer as it goes (the
//! Foxglove WebSocket protocol), `replay` re-runs a log and compares, and `validate` is the
//! conformance check for plugin authors. ARCHITECTURE.md has
//! the layers and the rule that a module uses only the layers below it.
//!
//! The `laneplay` command line (the `laneplay-cli` crate) is one user of this library; a run
//! from code:
//!
//! ```no_run
//! use laneplay::log::write::{self, RecordOptions};
//! use laneplay::scenario::Scenario;
//! use laneplay::sim::Simulation;
//!
//! let scenario = Scenario::from_file("scenarios/demo.toml".as_ref()).unwrap();
//! let sim = Simulation::new(&scenario, &Default::default()).unwrap();
//! let summary = write::run(sim, RecordOptions::of(&scenario), Some("demo.mcap".as_ref())).unwrap();
//! println!("{} crashes", summary.crashes);
//! ```

pub mod accuracy;
pub mod clock;
pub mod files;
pub mod fmi;
pub mod import;
pub mod live;
pub mod log;
pub mod metrics;
pub mod opendrive;
pub mod perception;
pub mod physics;
pub mod plugin;
pub mod replay;
pub mod road;
pub mod scenario;
pub mod score;
pub mod sim;
pub mod validate;
pub mod world;

/// The bundled default scenario: the paper's unit-test layout with mixed drivers.
pub const DEMO_SCENARIO: &str = include_str!("../../scenarios/demo.toml");

/// This engine's version (what a log records as `engine_version`).
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
