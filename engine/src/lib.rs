//! laneplay: a co-simulation engine for driver-decision models on multi-lane highways.
//!
//! The engine owns time (`clock`), the road (`road`), vehicle physics (`vehicle`), the driver's
//! manipulation (`control`), what each driver sees (`perception`) and the collision core
//! (`collision`). Decision models are plugins behind a stable C ABI (`plugin`, and the
//! `laneplay-abi` crate); every step is logged to MCAP (`record`). `sim` is the step pipeline
//! that ties them together, reading a `scenario`; `replay` re-runs and compares logs, and
//! `agents` turns a log into log-replay agents.
//!
//! Use it through the `laneplay` binary (`laneplay run scenarios/demo.toml -o run.mcap`) or as a
//! library:
//!
//! ```no_run
//! let scenario = laneplay::scenario::Scenario::from_file("scenarios/demo.toml".as_ref()).unwrap();
//! let sim = laneplay::sim::Simulation::new(&scenario, &Default::default()).unwrap();
//! let summary = sim.run(None).unwrap();
//! println!("{} crashes", summary.crashes);
//! ```

pub mod agents;
pub mod clock;
pub mod inspect;
pub mod metrics;
pub mod perception;
pub mod physics;
pub mod plugin;
pub mod record;
pub mod replay;
pub mod scenario;
pub mod schema;
pub mod sim;
pub mod world;

/// The bundled default scenario: the paper's unit-test layout with IDM drivers.
pub const DEMO_SCENARIO: &str = include_str!("../../scenarios/demo.toml");
