//! The step pipeline. Data flows one way each physics step (ARCHITECTURE.md):
//!
//! ```text
//! clock tick -> perception (per driver) -> plugin decide (batched per plugin instance)
//!            -> control (trajectory + PD) -> dynamics integrate -> collision/metrics -> observer
//! ```
//!
//! Vehicles are kept in a fixed order (the scenario's `[[vehicle]]` entries in file order, then
//! its `[[prop]]` entries, then traffic or log-replay agents as they appear) and every loop runs
//! in that order, so a run is a pure function of scenario, seed and binaries. One plugin
//! instance drives every vehicle that names the same plugin file with the same config; it gets
//! all of them in one call per tick. What the run shows goes to an [`Observer`]; the simulation
//! knows nothing of logs.
//!
//! One file per stage: `build` makes the world from a scenario, `decide` asks the plugins,
//! `motion` moves every vehicle, `collide` measures every pair, `traffic` lets vehicles enter
//! and leave, `agents` drives log-replay agents, `summary` is what a run reports, `seeds`
//! derives every random stream from the run seed, `vehicles` makes each kind of vehicle.

mod agents;
mod build;
mod collide;
mod decide;
mod motion;
mod observer;
mod seeds;
mod summary;
mod traffic;
mod vehicles;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use rand_chacha::ChaCha8Rng;

use crate::clock::Clock;
use crate::perception::{LaneIndex, PerceptionModel};
use crate::physics::collision::EventCounter;
use crate::physics::control::{LateralGains, LongitudinalGains};
use crate::plugin::PluginError;
use crate::scenario::{ControlSpec, MeasureSpec, Scenario};
use crate::world::{Vehicle, World};

pub use agents::{AgentTracks, Pose, Track};
pub use observer::{
    DecisionBatch, EventKind, EventRecord, Frame, Observer, ObserverError, PairRecord, PluginInfo,
    ReplayAgentsInfo, RunInfo,
};
pub use seeds::derive_seed;
pub use summary::{LaneChangeSummary, Summary, peak_rss_mb};

use agents::Agents;
use build::InstanceSlot;
use traffic::Traffic;

/// Why a run stopped. Each message says what, where and what to do.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    #[error("{file}:{line}:{column}: vehicle `{vehicle}`: {source}")]
    PluginLoad {
        file: String,
        line: usize,
        column: usize,
        vehicle: String,
        source: Box<PluginError>,
    },
    #[error(
        "{file}:{line}:{column}: plugin {plugin} refused the config of vehicle `{vehicle}`: {message}\n  help: fix the vehicle's `config` table"
    )]
    PluginCreate {
        file: String,
        line: usize,
        column: usize,
        plugin: String,
        vehicle: String,
        message: String,
    },
    #[error("plugin {plugin} failed at step {step} (t = {t_s:.2} s): {message}")]
    PluginDecide {
        plugin: String,
        step: u64,
        t_s: f64,
        message: String,
    },
    #[error(
        "plugin {plugin} gave an invalid decision for vehicle `{vehicle}` at step {step} (t = {t_s:.2} s): {message}\n  help: this is a bug in the plugin; the run was stopped before physics used the value"
    )]
    BadDecision {
        plugin: String,
        vehicle: String,
        step: u64,
        t_s: f64,
        message: String,
    },
    #[error(
        "{file}: [traffic]: could not place {density} vehicles with safe gaps on a {length_m} m road (placed {placed} in {attempts} tries; at least half must fit, the rest enter upstream)\n  help: lower `density`, lengthen the road, or lower the spawn speeds or `safe_gap`"
    )]
    TrafficPlacement {
        file: String,
        density: u32,
        length_m: f64,
        placed: u32,
        attempts: u32,
    },
    #[error("{0}")]
    ReplayAgents(String),
    /// The observer (the log writer, a replay's comparison) could not go on.
    #[error(transparent)]
    Observer(ObserverError),
}

/// Overrides from the command line.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    pub seed: Option<u64>,
    pub duration_s: Option<f64>,
    /// `--plugin NAME=PATH`
    pub plugin_overrides: BTreeMap<String, PathBuf>,
}

pub struct Simulation {
    world: World,
    clock: Clock,
    slots: Vec<InstanceSlot>,
    lane_index: LaneIndex,
    sweep_order: Vec<u32>,
    xs: Vec<f64>,
    candidates: Vec<(u32, u32)>,
    pairs: Vec<PairRecord>,
    events: Vec<EventRecord>,
    counter: EventCounter,
    lateral: LateralGains,
    longitudinal: LongitudinalGains,
    perception: PerceptionModel,
    /// `[measure]`: where and from when the summary counts (None: everywhere, always).
    measure: Option<MeasureSpec>,
    /// `[control]`: the engine's responses beyond the paper's controllers.
    control: ControlSpec,
    /// One perception-noise stream per vehicle (index order), seeded from the run seed.
    perception_rngs: Vec<ChaCha8Rng>,
    lane_changes: Vec<LaneChangeSummary>,
    max_icol: f64,
    step_max_icol: f64,
    /// Pairs whose peak I_col the summary reports (`[record] track_pairs`), as (low, high)
    /// vehicle index, with their peaks.
    tracked_pairs: Vec<(u32, u32)>,
    tracked_names: Vec<String>,
    tracked_peaks: Vec<f64>,
    /// Per plugin, (crashes, near crashes) between two of its own vehicles: counted once.
    shared_events: BTreeMap<String, (u64, u64)>,
    /// Inflow and outflow of a `[traffic]` run.
    traffic: Option<Traffic>,
    /// Vehicle-steps actually simulated (vehicles on the road times steps).
    vehicle_steps: u64,
    /// The log-replay agents of a `--replay-agents` run.
    agents: Option<Agents>,
    run_info: RunInfo,
}

impl Simulation {
    /// Build the world and load every plugin the scenario names.
    pub fn new(scenario: &Scenario, options: &SimOptions) -> Result<Simulation, SimError> {
        Self::build(scenario, options)?.with_initial_traffic()
    }

    fn finished(&self) -> bool {
        self.clock.finished() || self.traffic.as_ref().is_some_and(Traffic::done)
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// What the run is: scenario, seed, timing, plugins.
    pub fn run_info(&self) -> &RunInfo {
        &self.run_info
    }

    /// Run to the end, showing every step to `observer` when given. On failure the observer is
    /// told to abandon what it kept.
    pub fn run<'o>(mut self, mut observer: Option<&mut (dyn Observer + 'o)>) -> Result<Summary, SimError> {
        let started = Instant::now();
        if let Err(e) = self.run_steps(observer.as_deref_mut()) {
            if let Some(o) = observer {
                o.abandon();
            }
            return Err(e);
        }
        let log = match observer {
            Some(o) => o.finish().map_err(SimError::Observer)?,
            None => None,
        };
        Ok(self.summary(started.elapsed().as_secs_f64(), log))
    }

    fn run_steps<'o>(&mut self, mut observer: Option<&mut (dyn Observer + 'o)>) -> Result<(), SimError> {
        self.collide();
        if let Some(o) = observer.as_deref_mut() {
            let count = |f: fn(&Vehicle) -> bool| self.world.vehicles.iter().filter(|v| f(v)).count();
            let (driven, replayed) = (count(Vehicle::is_driven), count(Vehicle::is_replayed));
            let props = self.world.vehicles.len() - driven - replayed;
            let agents = match &self.run_info.replay_agents {
                Some(a) => format!(", {replayed} replayed from {}", a.log),
                None => String::new(),
            };
            let text = format!(
                "run started: scenario {}, seed {}, {} vehicles ({driven} plugin-driven, {props} props{agents}), {} s",
                self.run_info.scenario_name,
                self.run_info.seed,
                self.world.vehicles.len(),
                self.run_info.duration_s
            );
            o.run_started(&text).map_err(SimError::Observer)?;
        }
        self.flush(observer.as_deref_mut())?;
        while !self.finished() {
            self.step(observer.as_deref_mut())?;
        }
        if let Some(o) = observer {
            let text = format!(
                "run ended at {:.2} s: {} lane changes, {} crashes, {} near crashes, peak I_col {:.4}",
                self.clock.t_s(),
                self.lane_changes.len(),
                self.counter.crashes,
                self.counter.near_crashes,
                self.max_icol
            );
            o.run_ended(self.clock.step, &text).map_err(SimError::Observer)?;
        }
        Ok(())
    }

    /// One physics step: decide (on ticks), control, integrate, move the agents, update lanes,
    /// let traffic enter and leave, collide, show it to the observer.
    pub fn step<'o>(&mut self, mut observer: Option<&mut (dyn Observer + 'o)>) -> Result<(), SimError> {
        if self.clock.is_decision_tick() {
            self.decide(observer.as_deref_mut())?;
        }
        let t = self.clock.t_s();
        let dt = self.clock.dt_s;
        self.control_and_integrate(t, dt);
        self.clock.advance();
        self.agents_step();
        self.update_lanes();
        self.agents_lane_change_ends();
        self.world.refresh_bodies();
        self.traffic_step();
        self.agents_leave_and_enter();
        self.collide();
        self.vehicle_steps += self.world.on_road.len() as u64;
        self.flush(observer)
    }

    /// Show the step to the observer, and start the next step's events afresh.
    fn flush<'o>(&mut self, observer: Option<&mut (dyn Observer + 'o)>) -> Result<(), SimError> {
        if let Some(o) = observer {
            let frame = Frame {
                step: self.clock.step,
                world: &self.world,
                pairs: &self.pairs,
                max_icol: self.step_max_icol,
                events: &self.events,
            };
            o.stepped(&frame).map_err(SimError::Observer)?;
        }
        self.events.clear();
        Ok(())
    }
}
