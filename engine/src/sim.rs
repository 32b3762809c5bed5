//! The step pipeline. Data flows one way each physics step (DESIGN.md):
//!
//! ```text
//! clock tick -> perception (per driver) -> plugin decide (batched per plugin instance)
//!            -> control (trajectory + PD) -> dynamics integrate -> collision/metrics -> record
//! ```
//!
//! Vehicles are kept in a fixed order (the scenario's `[[vehicle]]` entries in file order, then
//! its `[[prop]]` entries) and every loop runs in that order, so a run is a pure function of
//! scenario, seed and binaries. One plugin instance drives every vehicle that names the same
//! plugin file with the same config; it gets all of them in one call per tick.

use crate::agents::{AgentLog, ReplayAgentsInfo};
use crate::clock::Clock;
use crate::metrics::{self, PluginStats, VehicleRow};
use crate::perception::{self, LaneIndex, PerceptionModel};
use crate::physics::collision::{self, EventCounter, PairEvent, Rect};
use crate::physics::control::{self, LateralGains, LeaderGap, LongitudinalGains};
use crate::physics::dynamics::integrate;
use crate::plugin::{self, CreateParams, PluginError, PluginInstance};
use crate::record::{EventRecord, PairRecord, PluginInfo, RecordError, Recorder, RunInfo};
use crate::scenario::{SafeGap, Scenario, SourceSpan, SpeedDist, TrafficSpec};
use crate::schema::event::Kind;
use crate::world::driver::{Disposition, LaneChange};
use crate::world::driver::{Driver, PluginDriver, PropPath, ReplayDriver};
use crate::world::road::Road;
use crate::world::vehicle::VehicleState;
use crate::world::{Vehicle, World};
use laneplay_abi::ffi::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
        "{file}: [traffic]: could not place {density} vehicles with safe gaps on a {length} m road (placed {placed} in {attempts} tries)\n  help: lower `density`, lengthen the road, or lower the spawn speeds or `safe_gap`"
    )]
    TrafficPlacement {
        file: String,
        density: u32,
        length: f64,
        placed: u32,
        attempts: u32,
    },
    #[error("{0}")]
    ReplayAgents(String),
    #[error(transparent)]
    Record(#[from] RecordError),
}

/// Overrides from the command line.
#[derive(Debug, Clone, Default)]
pub struct SimOptions {
    pub seed: Option<u64>,
    pub duration_s: Option<f64>,
    /// `--plugin NAME=PATH`
    pub plugin_overrides: BTreeMap<String, PathBuf>,
}

/// One lane change in the summary (scenario ids and lane numbers).
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct LaneChangeSummary {
    pub vehicle: String,
    pub from: u32,
    pub to: u32,
    pub t_start: f64,
    /// None when the run ended mid-change.
    pub t_end: Option<f64>,
}

/// What `laneplay run` prints and writes with `--summary-json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    pub scenario: String,
    pub seed: u64,
    pub vehicles: usize,
    pub steps: u64,
    pub simulated_s: f64,
    pub lane_changes: Vec<LaneChangeSummary>,
    pub crashes: u64,
    pub near_crashes: u64,
    pub max_icol: f64,
    /// Per vehicle: the highest I_col it had with any other vehicle.
    pub peak_icol: BTreeMap<String, f64>,
    /// Distance driven by every plugin-driven vehicle, miles.
    pub vehicle_miles: f64,
    /// Sum over plugin-driven vehicles of each one's peak I_col (the paper's Figure 14).
    pub cumulative_collision_possibility: f64,
    /// Peak I_col of each pair named in `[record] track_pairs`, keyed "a-b".
    pub pair_peak_icol: BTreeMap<String, f64>,
    /// The league table: one row per plugin.
    pub plugins: Vec<PluginStats>,
    pub wall_time_s: f64,
    pub vehicle_steps_per_s: f64,
    /// Peak resident memory of the process so far (Linux: VmHWM), MB.
    pub peak_rss_mb: Option<f64>,
    pub log: Option<PathBuf>,
}

/// Peak resident set size of this process in MB, from /proc (None where that is unavailable).
pub fn peak_rss_mb() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb / 1024.0)
}

struct InstanceSlot {
    instance: PluginInstance,
    vehicles: Vec<u32>,
    observations: Vec<LpObservation>,
    decisions: Vec<LpDecision>,
}

impl InstanceSlot {
    /// Decide for vehicle `vi` too (it entered the road).
    fn add(&mut self, vi: u32) {
        self.vehicles.push(vi);
        self.observations.push(LpObservation::default());
        self.decisions.push(LpDecision::default());
    }

    /// Stop deciding for vehicle `vi` (it left the road, or a log drives it now).
    fn remove(&mut self, vi: u32) {
        self.vehicles.retain(|&k| k != vi);
        self.observations.truncate(self.vehicles.len());
        self.decisions.truncate(self.vehicles.len());
    }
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
    pub run_info: RunInfo,
}

/// A `--replay-agents` run's log and the egos still to come.
struct Agents {
    log: AgentLog,
    /// Egos that were traffic vehicles of the log enter when they entered there:
    /// (step, vehicle index, slot), by step.
    arriving: Vec<(u64, u32, usize)>,
    /// In a traffic scenario an ego leaves at the road's end, as traffic vehicles do.
    exit_at_end: bool,
    /// This step's events held back until a plain run would make them (see `agents_step`).
    ends: Vec<EventRecord>,
    exits: Vec<EventRecord>,
    enters: Vec<EventRecord>,
}

/// SplitMix64: derives independent seeds from the run seed, so each plugin instance's stream
/// depends only on (run seed, instance index), never on creation order elsewhere.
pub fn derive_seed(seed: u64, stream: u64) -> u64 {
    let mut z = seed ^ stream.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// Seed streams: plugin instances use 1.., perception noise PERCEPTION_STREAM + vehicle index.
const PERCEPTION_STREAM: u64 = 1 << 32;

fn spanned_file(s: &Scenario) -> String {
    s.source
        .path
        .as_ref()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|| format!("<{}>", s.name))
}

impl Simulation {
    /// Build the world and load every plugin the scenario names.
    pub fn new(scenario: &Scenario, options: &SimOptions) -> Result<Simulation, SimError> {
        Self::build(scenario, options)?.with_initial_traffic()
    }

    /// A run whose `egos` are driven by their plugins while every other vehicle follows its
    /// track in `log` (log-replay agents). Every plugin the scenario names is loaded as in a
    /// plain run, so each ego's plugin instance gets the same seed as there; the seed defaults
    /// to the log's, and the run ends where the log ends. `notice` gets what the user should
    /// know but that does not stop the run.
    pub fn with_replay_agents(
        scenario: &Scenario,
        options: &SimOptions,
        log: AgentLog,
        egos: &[String],
        mut notice: impl FnMut(String),
    ) -> Result<Simulation, SimError> {
        let lp = log.path.display().to_string();
        let refuse = |m: String| Err(SimError::ReplayAgents(m));
        if log.physics_dt_s != scenario.physics_dt_s {
            return refuse(format!(
                "{lp} was recorded with physics_dt {} s, the scenario steps {} s: log-replay agents need the same physics step\n  help: set `physics_dt = {}` in the scenario's [sim] table",
                log.physics_dt_s, scenario.physics_dt_s, log.physics_dt_s
            ));
        }
        let Some((name, text)) = &log.scenario else {
            return refuse(format!(
                "{lp} has no scenario attachment, so it cannot be checked that its agents drove this scenario's road\n  help: use a log written by `laneplay run`"
            ));
        };
        // The log's own scenario (the usual case, and what runs without SCENARIO) is this one.
        let logged_road = if *text == scenario.source.text {
            scenario.road
        } else {
            match Scenario::from_str(text, None) {
                Ok(s) => s.road,
                Err(e) => return refuse(e.with_file(format!("{lp} (attachment {name})")).to_string()),
            }
        };
        if logged_road != scenario.road {
            let (a, b) = (logged_road, scenario.road);
            return refuse(format!(
                "{lp} was recorded on another road ({} lanes of {} m, {} m long, in {name}) than the scenario's ({} lanes of {} m, {} m long)\n  help: replay agents on the road they drove",
                a.lanes, a.lane_width_m, a.length_m, b.lanes, b.lane_width_m, b.length_m
            ));
        }
        let mut seen = std::collections::BTreeSet::new();
        for ego in egos {
            if !seen.insert(ego) {
                return refuse(format!("--ego names `{ego}` twice"));
            }
        }
        let options = SimOptions {
            seed: options.seed.or(Some(log.seed)),
            ..options.clone()
        };
        let mut sim = Self::build(scenario, &options)?;
        if sim.clock.total_steps > log.last_step {
            notice(format!(
                "the run ends at {:.2} s, where {lp} ends (the scenario asked for {:.2} s)",
                log.duration_s(),
                sim.run_info.duration_s
            ));
            sim.clock.total_steps = log.last_step;
            sim.run_info.duration_s = log.duration_s();
        }
        sim.run_info.replay_agents = Some(ReplayAgentsInfo {
            log: lp.clone(),
            sha256: log.sha256.clone(),
            egos: egos.to_vec(),
        });
        // The log's traffic is the traffic: nothing spawns.
        let populations = sim.traffic.take().map(|t| (t.spec, t.entries));
        sim.attach_agents(log, egos, populations)?;
        Ok(sim)
    }

    /// Turn every vehicle but the egos into a log-replay agent, and add the log's vehicles the
    /// scenario does not list (its traffic).
    fn attach_agents(
        &mut self,
        log: AgentLog,
        egos: &[String],
        populations: Option<(TrafficSpec, Vec<(usize, String)>)>,
    ) -> Result<(), SimError> {
        let lp = log.path.display().to_string();
        let is_ego = |id: &str| egos.iter().any(|e| e == id);
        // A lane off the road would index past the lane tables; refuse it here, with where.
        let lanes = self.world.road.lanes;
        for t in &log.tracks {
            for (k, p) in t.poses.iter().enumerate() {
                for lane in [p.lane, p.target_lane] {
                    if !(1..=lanes).contains(&lane) {
                        return Err(SimError::ReplayAgents(format!(
                            "{lp}: vehicle `{}` is in lane {lane} at step {}, and the road has lanes 1..={lanes}: the log is damaged or not of this road",
                            t.id,
                            t.first_step + k as u64
                        )));
                    }
                }
            }
        }
        let mut used = vec![false; log.tracks.len()];
        for i in 0..self.world.vehicles.len() {
            let id = self.world.vehicles[i].id.clone();
            let track = log.track(&id);
            if is_ego(&id) {
                if !self.world.vehicles[i].is_driven() {
                    return Err(SimError::ReplayAgents(format!(
                        "--ego {id}: `{id}` is a prop of the scenario; an ego is a [[vehicle]] a plugin drives"
                    )));
                }
                // Re-simulated: its logged track is what it is tested against, not what it does.
                if let Some(k) = track {
                    used[k] = true;
                }
                continue;
            }
            let Some(k) = track else {
                return Err(SimError::ReplayAgents(format!(
                    "vehicle `{id}` of the scenario is not in {lp}, and is not an ego: it has neither a track to follow nor a plugin to drive it here\n  help: add it to --ego, or run the scenario the log was recorded from"
                )));
            };
            used[k] = true;
            if let Driver::Plugin(d) = &self.world.vehicles[i].driver {
                self.slots[d.instance].remove(i as u32);
            }
            let t = &log.tracks[k];
            let v = &mut self.world.vehicles[i];
            v.driver = Driver::Replay(ReplayDriver {
                track: k,
                target_lane: v.lane,
                lane_change_progress: None,
                lane_change_from: v.lane,
            });
            v.label = t.plugin.clone();
            v.disposition = Disposition { q: t.q };
            v.params.length_m = t.length_m;
            v.params.width_m = t.width_m;
            v.lane_change = None;
            v.active = set_replay_pose(v, t, 0);
        }
        let mut arriving = Vec::new();
        for (k, t) in log.tracks.iter().enumerate() {
            if used[k] {
                continue;
            }
            let Some(first) = t.poses.first() else { continue };
            let index = self.world.vehicles.len() as u32;
            let vehicle = if is_ego(&t.id) {
                if t.plugin == "prop" {
                    return Err(SimError::ReplayAgents(format!(
                        "--ego {}: `{}` is a prop in {lp}; an ego is a vehicle a plugin drives",
                        t.id, t.id
                    )));
                }
                // A traffic vehicle of the log: its population entry is the one with its plugin,
                // disposition and footprint (the log records no more of it), so two entries
                // that agree on all of those cannot be told apart.
                let matches: Vec<_> = populations
                    .iter()
                    .flat_map(|(spec, entries)| spec.population.iter().zip(entries).enumerate())
                    .filter(|(_, (p, (_, label)))| {
                        *label == t.plugin
                            && p.q == t.q
                            && p.params.length_m == t.length_m
                            && p.params.width_m == t.width_m
                    })
                    .collect();
                // Entries that drive alike (one instance, one vehicle type) are one choice.
                let ambiguous = matches
                    .windows(2)
                    .any(|w| (w[0].1.1.0, w[0].1.0.params) != (w[1].1.1.0, w[1].1.0.params));
                if ambiguous {
                    return Err(SimError::ReplayAgents(format!(
                        "--ego {}: [[traffic.population]] entries {} all have plugin {}, q = {} and a {} x {} m vehicle, so which one drove `{}` cannot be told from the log\n  help: pick an ego that is a [[vehicle]], or make the entries differ in q or vehicle size",
                        t.id,
                        matches
                            .iter()
                            .map(|(k, _)| (k + 1).to_string())
                            .collect::<Vec<_>>()
                            .join(", "),
                        t.plugin,
                        t.q,
                        t.length_m,
                        t.width_m,
                        t.id
                    )));
                }
                let entry = matches.first().map(|(_, e)| *e);
                let Some((p, (slot, label))) = entry else {
                    return Err(SimError::ReplayAgents(format!(
                        "--ego {}: in {lp} `{}` was driven by {} with q = {}, and the scenario has no [[vehicle]] `{}` and no [[traffic.population]] entry with that plugin, q and vehicle size to drive it",
                        t.id, t.id, t.plugin, t.q, t.id
                    )));
                };
                let mut v = plugin_vehicle(
                    t.id.clone(),
                    label.clone(),
                    p.params,
                    &self.world.road,
                    first.lane,
                    first.state.x_m,
                    first.state.speed_mps,
                    first.state.speed_mps,
                    p.q,
                    *slot,
                );
                v.state = first.state;
                v.active = t.first_step == 0;
                if v.active {
                    self.slots[*slot].add(index);
                } else {
                    arriving.push((t.first_step, index, *slot));
                }
                v
            } else {
                let mut v = Vehicle {
                    id: t.id.clone(),
                    label: t.plugin.clone(),
                    params: crate::world::vehicle::VehicleParams {
                        length_m: t.length_m,
                        width_m: t.width_m,
                        ..Default::default()
                    },
                    state: first.state,
                    disposition: Disposition { q: t.q },
                    desired_speed_mps: first.state.speed_mps,
                    lane: first.lane,
                    lane_change: None,
                    driver: Driver::Replay(ReplayDriver {
                        track: k,
                        target_lane: first.lane,
                        lane_change_progress: None,
                        lane_change_from: first.lane,
                    }),
                    icol: 0.0,
                    peak_icol: 0.0,
                    stats: Default::default(),
                    active: true,
                };
                v.active = set_replay_pose(&mut v, t, 0);
                v
            };
            self.world.vehicles.push(vehicle);
            self.perception_rngs.push(ChaCha8Rng::seed_from_u64(derive_seed(
                self.run_info.seed,
                PERCEPTION_STREAM + index as u64,
            )));
        }
        for ego in egos {
            if !self.world.vehicles.iter().any(|v| v.id == *ego) {
                return Err(SimError::ReplayAgents(format!(
                    "--ego {ego}: there is no vehicle `{ego}` in the scenario or in {lp}\n  help: vehicles a plugin can drive here: {}",
                    id_list(
                        self.world
                            .vehicles
                            .iter()
                            .filter(|v| !v.is_prop())
                            .map(|v| v.id.as_str())
                    )
                )));
            }
        }
        for slot in &mut self.slots {
            slot.instance
                .set_vehicle_names(self.world.vehicles.iter().map(|v| v.id.as_str()));
        }
        arriving.sort_by_key(|a| a.0);
        self.world.on_road = self.world.vehicles.iter().filter(|v| v.active).count();
        self.world.roster_version += 1;
        self.world.refresh_bodies();
        self.agents = Some(Agents {
            log,
            arriving,
            exit_at_end: populations.is_some(),
            ends: Vec::new(),
            exits: Vec::new(),
            enters: Vec::new(),
        });
        Ok(())
    }

    /// Move the log-replay agents to their logged poses at the current step, and let them (and
    /// the egos that were traffic in the log) enter and leave. Its events are held back and
    /// given out where a plain run makes them (lane-change ends after `update_lanes`, exits and
    /// entries where `traffic_step` would), so an agent run's event log is in the order of the
    /// run it replays.
    fn agents_step(&mut self) {
        let Some(agents) = self.agents.as_mut() else {
            return;
        };
        let step = self.clock.step;
        let dt = self.clock.dt_s;
        for (i, v) in self.world.vehicles.iter_mut().enumerate() {
            let vi = i as u32;
            let Driver::Replay(r) = &v.driver else { continue };
            let track = &agents.log.tracks[r.track];
            let was_changing = r.lane_change_progress.is_some();
            let (lane_before, from_lane, to_lane) = (v.lane, r.lane_change_from, r.target_lane);
            let was_active = v.active;
            if !set_replay_pose(v, track, step) {
                if was_active {
                    v.active = false;
                    self.world.roster_version += 1;
                    self.world.on_road -= 1;
                    agents
                        .exits
                        .push(vehicle_event(step, Kind::VehicleExit, vi, v.lane, v.lane));
                }
                continue;
            }
            if !was_active {
                self.world.roster_version += 1;
                self.world.on_road += 1;
                agents
                    .enters
                    .push(vehicle_event(step, Kind::VehicleEnter, vi, v.lane, v.lane));
                continue;
            }
            let (vx, _) = v.state.world_velocity();
            v.stats.step(vx, v.state.accel_mps2, dt);
            // A logged lane change starts at the decision step before the first state that
            // shows it, and ends at the first state that no longer does (as `apply_decision`
            // and `update_lanes` time them).
            let changing = v.lane_change_progress(0.0).is_some();
            if changing && !was_changing {
                if let Driver::Replay(r) = &mut v.driver {
                    r.lane_change_from = lane_before;
                }
                let start = step.saturating_sub(1);
                let to = v.target_lane();
                self.events
                    .push(vehicle_event(start, Kind::LaneChangeStart, vi, lane_before, to));
            } else if was_changing && !changing {
                agents
                    .ends
                    .push(vehicle_event(step, Kind::LaneChangeEnd, vi, from_lane, to_lane));
            }
        }
        while let Some(&(at, _, _)) = agents.arriving.first()
            && at <= step
        {
            let (_, vi, slot) = agents.arriving.remove(0);
            let v = &mut self.world.vehicles[vi as usize];
            v.active = true;
            self.world.roster_version += 1;
            self.world.on_road += 1;
            self.slots[slot].add(vi);
            agents
                .enters
                .push(vehicle_event(step, Kind::VehicleEnter, vi, v.lane, v.lane));
        }
    }

    /// The replayed agents' lane-change ends, after the egos' (`update_lanes`).
    fn agents_lane_change_ends(&mut self) {
        if let Some(agents) = self.agents.as_mut() {
            self.events.append(&mut agents.ends);
        }
    }

    /// Where a traffic run's vehicles leave and enter: egos that passed the road's end leave
    /// (in a traffic scenario, as in the logged run), then the exits and entries of this step.
    fn agents_leave_and_enter(&mut self) {
        let Some(agents) = self.agents.as_mut() else {
            return;
        };
        let step = self.clock.step;
        let length = self.world.road.length_m;
        let mut exits = std::mem::take(&mut agents.exits);
        if agents.exit_at_end {
            for (i, v) in self.world.vehicles.iter_mut().enumerate() {
                let Driver::Plugin(d) = &v.driver else { continue };
                if !(v.active && v.state.x_m > length) {
                    continue;
                }
                let vi = i as u32;
                v.active = false;
                self.world.bodies[i].active = false;
                self.world.roster_version += 1;
                self.world.on_road -= 1;
                self.slots[d.instance].remove(vi);
                exits.push(vehicle_event(step, Kind::VehicleExit, vi, v.lane, v.lane));
            }
        }
        // Vehicle order within the step, as `traffic_step` makes them.
        exits.sort_by_key(|e| e.vehicle);
        self.events.append(&mut exits);
        self.events.append(&mut agents.enters);
    }

    /// Everything but the initial traffic.
    fn build(scenario: &Scenario, options: &SimOptions) -> Result<Simulation, SimError> {
        let seed = options.seed.unwrap_or(scenario.seed);
        let duration_s = options.duration_s.unwrap_or(scenario.duration_s);
        let road = Road {
            lanes: scenario.road.lanes,
            lane_width_m: scenario.road.lane_width_m,
            length_m: scenario.road.length_m,
        };
        let file = spanned_file(scenario);
        let base_dir = scenario
            .source
            .path
            .as_ref()
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .unwrap_or_else(|| PathBuf::from("."));

        let mut vehicles = Vec::with_capacity(scenario.vehicles.len() + scenario.props.len());
        let mut builder = SlotBuilder {
            slots: Vec::new(),
            keys: Vec::new(),
            plugins: Vec::new(),
            file: file.clone(),
            base_dir,
            overrides: &options.plugin_overrides,
            create: CreateParams {
                seed: 0,
                lane_count: road.lanes,
                lane_width_m: road.lane_width_m,
                decision_period_s: scenario.decision_period_s,
                physics_dt_s: scenario.physics_dt_s,
            },
            run_seed: seed,
        };
        for spec in &scenario.vehicles {
            let (instance, label) =
                builder.slot_for(&spec.plugin, &spec.config_json, &spec.id, &spec.span)?;
            builder.slots[instance].vehicles.push(vehicles.len() as u32);
            vehicles.push(plugin_vehicle(
                spec.id.clone(),
                label,
                spec.params,
                &road,
                spec.lane,
                spec.x_m,
                spec.speed_mps,
                spec.desired_speed_mps,
                spec.q,
                instance,
            ));
        }
        let traffic = match &scenario.traffic {
            None => None,
            Some(t) => {
                let mut entries = Vec::with_capacity(t.population.len());
                for (i, p) in t.population.iter().enumerate() {
                    let who = format!("traffic population {}", i + 1);
                    entries.push(builder.slot_for(&p.plugin, &p.config_json, &who, &p.span)?);
                }
                Some(Traffic {
                    spec: t.clone(),
                    rng: ChaCha8Rng::seed_from_u64(derive_seed(seed, TRAFFIC_STREAM)),
                    entries,
                    exits: 0,
                    spawned: 0,
                })
            }
        };
        let SlotBuilder {
            mut slots, plugins, ..
        } = builder;
        for spec in &scenario.props {
            vehicles.push(Vehicle {
                id: spec.id.clone(),
                label: "prop".into(),
                params: spec.params,
                state: VehicleState {
                    x_m: spec.x_m,
                    y_m: road.lane_center_y(spec.lane),
                    speed_mps: spec.speed_mps,
                    ..Default::default()
                },
                disposition: Disposition { q: 0.0 },
                desired_speed_mps: spec.speed_mps,
                lane: spec.lane,
                lane_change: None,
                driver: Driver::Prop(PropPath {
                    speed_mps: spec.speed_mps,
                    lane_changes: spec
                        .lane_changes
                        .iter()
                        .map(|c| (c.t_s, c.to_lane, c.duration_s))
                        .collect(),
                    next: 0,
                }),
                icol: 0.0,
                peak_icol: 0.0,
                stats: Default::default(),
                active: true,
            });
        }
        for slot in &mut slots {
            slot.instance
                .set_vehicle_names(vehicles.iter().map(|v| v.id.as_str()));
            let n = slot.vehicles.len();
            slot.observations = vec![LpObservation::default(); n];
            slot.decisions = vec![LpDecision::default(); n];
        }
        let n = vehicles.len();
        let index_of = |id: &str| vehicles.iter().position(|v| v.id == id).map(|i| i as u32);
        let mut tracked_pairs = Vec::new();
        let mut tracked_names = Vec::new();
        for (a, b) in &scenario.record.track_pairs {
            if let (Some(ia), Some(ib)) = (index_of(a), index_of(b)) {
                tracked_pairs.push((ia.min(ib), ia.max(ib)));
                tracked_names.push(format!("{a}-{b}"));
            }
        }
        let tracked_peaks = vec![0.0; tracked_pairs.len()];
        let mut world = World {
            road,
            vehicles,
            bodies: Vec::with_capacity(n),
            roster_version: 0,
            on_road: n,
        };
        world.refresh_bodies();
        let run_info = RunInfo {
            scenario_name: scenario.name.clone(),
            scenario_file_name: scenario
                .source
                .path
                .as_ref()
                .and_then(|p| p.file_name())
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_else(|| format!("{}.toml", scenario.name)),
            scenario_text: scenario.source.text.clone(),
            seed,
            duration_s,
            physics_dt_s: scenario.physics_dt_s,
            decision_period_s: scenario.decision_period_s,
            plugins,
            replay_agents: None,
        };
        Ok(Simulation {
            world,
            clock: Clock::new(scenario.physics_dt_s, scenario.decision_period_s, duration_s),
            slots,
            lane_index: LaneIndex::default(),
            sweep_order: Vec::with_capacity(n),
            xs: Vec::with_capacity(n),
            candidates: Vec::with_capacity(4 * n),
            pairs: Vec::with_capacity(n),
            events: Vec::new(),
            counter: EventCounter::default(),
            lateral: LateralGains::default(),
            longitudinal: LongitudinalGains::default(),
            perception: PerceptionModel {
                visibility_m: scenario.perception.visibility_m,
                noise: scenario.perception.noise,
                boundary_recognition: scenario.perception.boundary_recognition,
            },
            perception_rngs: (0..n)
                .map(|i| ChaCha8Rng::seed_from_u64(derive_seed(seed, PERCEPTION_STREAM + i as u64)))
                .collect(),
            lane_changes: Vec::new(),
            max_icol: 0.0,
            step_max_icol: 0.0,
            tracked_pairs,
            tracked_names,
            tracked_peaks,
            shared_events: BTreeMap::new(),
            traffic,
            vehicle_steps: 0,
            agents: None,
            run_info,
        })
    }

    /// Place a traffic run's first `density` vehicles at random with safe gaps.
    fn with_initial_traffic(mut self) -> Result<Simulation, SimError> {
        let Some(density) = self.traffic.as_ref().map(|t| t.spec.density) else {
            return Ok(self);
        };
        const ATTEMPTS_PER_VEHICLE: u32 = 200;
        let length = self.world.road.length_m;
        let mut attempts = 0;
        let mut placed = 0;
        while placed < density {
            if attempts >= ATTEMPTS_PER_VEHICLE * density {
                return Err(SimError::TrafficPlacement {
                    file: self.run_info.scenario_file_name.clone(),
                    density,
                    length,
                    placed,
                    attempts,
                });
            }
            attempts += 1;
            let Some(t) = self.traffic.as_mut() else { break };
            let (entry, lane, speed) = t.draw();
            let vehicle_length = t.spec.population[entry].params.length_m;
            let gap = t.spec.safe_gap;
            // Draw x uniformly from the positions of the lane where the gaps are safe (not by
            // rejection: at density 8 on 200 m, random tries left the last vehicle unplaced).
            let free = free_positions(&self.world, &gap, lane, vehicle_length, speed);
            let total: f64 = free.iter().map(|(a, b)| b - a).sum();
            if total <= 0.0 {
                continue;
            }
            let mut u = t.rng.random_range(0.0..total);
            let mut x = free[0].0;
            for &(a, b) in &free {
                if u <= b - a {
                    x = a + u;
                    break;
                }
                u -= b - a;
            }
            if has_safe_gap(&self.world, &gap, lane, x, vehicle_length, speed) {
                self.spawn(entry, lane, x, speed);
                placed += 1;
            }
        }
        self.events.clear(); // the initial cast is not "entering"
        Ok(self)
    }

    /// Add a traffic vehicle driven by population entry `entry`.
    fn spawn(&mut self, entry: usize, lane: u32, x: f64, speed: f64) {
        let Some(t) = self.traffic.as_mut() else { return };
        t.spawned += 1;
        let p = &t.spec.population[entry];
        let (slot, label) = t.entries[entry].clone();
        let index = self.world.vehicles.len() as u32;
        let id = format!("t{}", t.spawned);
        self.world.vehicles.push(plugin_vehicle(
            id,
            label,
            p.params,
            &self.world.road,
            lane,
            x,
            speed,
            speed,
            p.q,
            slot,
        ));
        let body = self.world.vehicles[index as usize].body();
        self.world.bodies.push(body);
        self.world.roster_version += 1;
        self.world.on_road += 1;
        self.slots[slot].add(index);
        self.perception_rngs.push(ChaCha8Rng::seed_from_u64(derive_seed(
            self.run_info.seed,
            PERCEPTION_STREAM + index as u64,
        )));
        let names: Vec<&str> = self.world.vehicles.iter().map(|v| v.id.as_str()).collect();
        for s in &mut self.slots {
            s.instance.set_vehicle_names(names.iter().copied());
        }
        let enter = vehicle_event(self.clock.step, Kind::VehicleEnter, index, lane, lane);
        self.events.push(enter);
    }

    /// Traffic runs: vehicles whose centre passed the road's end leave; while fewer than
    /// `density` are on the road, one new vehicle a step tries to enter upstream (rear at
    /// x = 0) in a drawn lane at a drawn speed, and waits for the next step when the gap there
    /// is not safe.
    fn traffic_step(&mut self) {
        let Some(t) = self.traffic.as_mut() else { return };
        let length = self.world.road.length_m;
        let step = self.clock.step;
        for (i, v) in self.world.vehicles.iter_mut().enumerate() {
            if v.active && v.state.x_m > length {
                v.active = false;
                self.world.bodies[i].active = false;
                self.world.roster_version += 1;
                self.world.on_road -= 1;
                t.exits += 1;
                if let Driver::Plugin(d) = &v.driver {
                    self.slots[d.instance].remove(i as u32);
                }
                let exit = vehicle_event(step, Kind::VehicleExit, i as u32, v.lane, v.lane);
                self.events.push(exit);
            }
        }
        if t.done() {
            return;
        }
        if (self.world.on_road as u32) < t.spec.density {
            let (entry, lane, speed) = t.draw();
            let vehicle_length = t.spec.population[entry].params.length_m;
            let x = vehicle_length / 2.0;
            let gap = t.spec.safe_gap;
            if has_safe_gap(&self.world, &gap, lane, x, vehicle_length, speed) {
                self.spawn(entry, lane, x, speed);
            }
        }
    }

    fn finished(&self) -> bool {
        self.clock.finished() || self.traffic.as_ref().is_some_and(Traffic::done)
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    /// Run to the end, recording into `recorder` when given.
    pub fn run(mut self, mut recorder: Option<Recorder>) -> Result<Summary, SimError> {
        let started = Instant::now();
        let result = self.run_steps(recorder.as_mut());
        if let Err(e) = result {
            if let Some(r) = recorder {
                r.abandon();
            }
            return Err(e);
        }
        let log = match recorder {
            Some(r) => r.finish()?,
            None => None,
        };
        let wall = started.elapsed().as_secs_f64();
        let steps = self.clock.step;
        let vehicle_steps = self.vehicle_steps as f64;
        Ok(Summary {
            scenario: self.run_info.scenario_name.clone(),
            seed: self.run_info.seed,
            vehicles: self.world.vehicles.len(),
            steps,
            simulated_s: self.clock.t_s(),
            lane_changes: self.lane_changes.clone(),
            crashes: self.counter.crashes,
            near_crashes: self.counter.near_crashes,
            max_icol: self.max_icol,
            peak_icol: self
                .world
                .vehicles
                .iter()
                .map(|v| (v.id.clone(), v.peak_icol))
                .collect(),
            vehicle_miles: self
                .world
                .vehicles
                .iter()
                .filter(|v| v.is_driven())
                .map(|v| v.stats.distance_m)
                .sum::<f64>()
                / metrics::METRES_PER_MILE,
            cumulative_collision_possibility: self
                .world
                .vehicles
                .iter()
                .filter(|v| v.is_driven())
                .map(|v| v.peak_icol)
                .sum(),
            pair_peak_icol: self
                .tracked_names
                .iter()
                .cloned()
                .zip(self.tracked_peaks.iter().copied())
                .collect(),
            plugins: metrics::league(
                self.world
                    .vehicles
                    .iter()
                    .filter(|v| v.is_driven())
                    .map(|v| VehicleRow {
                        plugin: &v.label,
                        stats: &v.stats,
                    }),
                &self.shared_events,
            ),
            wall_time_s: wall,
            vehicle_steps_per_s: if wall > 0.0 { vehicle_steps / wall } else { 0.0 },
            peak_rss_mb: peak_rss_mb(),
            log,
        })
    }

    fn run_steps(&mut self, mut recorder: Option<&mut Recorder>) -> Result<(), SimError> {
        self.collide();
        if let Some(r) = recorder.as_deref_mut() {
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
            r.record_run_note(0, Kind::RunStart, text)?;
        }
        self.flush(recorder.as_deref_mut())?;
        while !self.finished() {
            self.step(recorder.as_deref_mut())?;
        }
        if let Some(r) = recorder {
            let text = format!(
                "run ended at {:.2} s: {} lane changes, {} crashes, {} near crashes, peak I_col {:.4}",
                self.clock.t_s(),
                self.lane_changes.len(),
                self.counter.crashes,
                self.counter.near_crashes,
                self.max_icol
            );
            r.record_run_note(self.clock.step, Kind::RunEnd, text)?;
        }
        Ok(())
    }

    /// One physics step: decide (on ticks), control, integrate, collide, record.
    pub fn step(&mut self, mut recorder: Option<&mut Recorder>) -> Result<(), SimError> {
        if self.clock.is_decision_tick() {
            self.decide(recorder.as_deref_mut())?;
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
        self.vehicle_steps += self.world.on_road as u64;
        self.flush(recorder)
    }

    fn flush(&mut self, recorder: Option<&mut Recorder>) -> Result<(), SimError> {
        if let Some(r) = recorder {
            r.record_step(self.clock.step, &self.world, &self.pairs, self.step_max_icol)?;
            for e in &self.events {
                r.record_event(e)?;
            }
        }
        self.events.clear();
        Ok(())
    }

    fn decide(&mut self, mut recorder: Option<&mut Recorder>) -> Result<(), SimError> {
        let step = self.clock.step;
        let t = self.clock.t_s();
        let Simulation {
            world,
            slots,
            lane_index,
            perception,
            perception_rngs,
            events,
            lane_changes,
            ..
        } = self;
        lane_index.rebuild(&world.road, &world.bodies);
        let want_traces = recorder.is_some();
        for slot in slots.iter_mut() {
            for (k, &vi) in slot.vehicles.iter().enumerate() {
                let v = &world.vehicles[vi as usize];
                let obs = &mut slot.observations[k];
                fill_own_state(obs, v, vi, &world.road, t, perception.visibility_m);
                perception::observe_neighbors(
                    &world.road,
                    lane_index,
                    &world.bodies,
                    vi as usize,
                    v.disposition.q,
                    perception,
                    &mut perception_rngs[vi as usize],
                    obs,
                );
            }
            let plugin = slot.instance.plugin;
            slot.instance
                .decide(step, t, &slot.observations, &mut slot.decisions, want_traces)
                .map_err(|message| SimError::PluginDecide {
                    plugin: plugin.id.clone(),
                    step,
                    t_s: t,
                    message,
                })?;
            for (k, &vi) in slot.vehicles.iter().enumerate() {
                let (obs, d) = (&slot.observations[k], &slot.decisions[k]);
                plugin::check_decision(obs, d).map_err(|message| SimError::BadDecision {
                    plugin: plugin.id.clone(),
                    vehicle: world.vehicles[vi as usize].id.clone(),
                    step,
                    t_s: t,
                    message,
                })?;
                let road = world.road;
                let v = &mut world.vehicles[vi as usize];
                apply_decision(v, vi, obs, d, &road, t, step, events, lane_changes);
            }
            if let Some(r) = recorder.as_deref_mut() {
                r.add_decisions(world, &slot.vehicles, &slot.observations, &slot.decisions);
                r.record_traces(step, &plugin.id, slot.instance.traces().messages())?;
            }
        }
        if let Some(r) = recorder {
            r.finish_decisions(step)?;
        }
        Ok(())
    }

    fn control_and_integrate(&mut self, t: f64, dt: f64) {
        let World {
            road,
            vehicles,
            bodies,
            ..
        } = &mut self.world;
        for (i, v) in vehicles.iter_mut().enumerate() {
            if !v.active {
                continue;
            }
            match &mut v.driver {
                Driver::Plugin(d) => {
                    let y_ref = match &v.lane_change {
                        Some(lc) => control::lane_change_reference(lc, t),
                        None => (road.lane_center_y(v.lane), 0.0, 0.0),
                    };
                    let steer =
                        control::lateral_steer(&v.params, v.disposition, &self.lateral, &v.state, y_ref);
                    let accel = if d.long_mode == LP_LONG_ACCEL {
                        control::physical_accel(&v.params, d.long_value)
                    } else {
                        let leader = d.leader.and_then(|l| {
                            let b = bodies[l as usize];
                            let gap = b.x_m - v.state.x_m - (b.length_m + v.params.length_m) / 2.0;
                            // A leader that fell behind (we passed it) or left the road is no
                            // longer followed.
                            (b.active && b.x_m > v.state.x_m && l as usize != i).then_some(LeaderGap {
                                gap_m: gap,
                                speed_mps: b.speed_x_mps,
                            })
                        });
                        control::longitudinal_accel(
                            &v.params,
                            v.disposition,
                            &self.longitudinal,
                            v.state.speed_mps,
                            d.long_value,
                            leader,
                        )
                    };
                    integrate(&v.params, &mut v.state, accel, steer, dt);
                }
                Driver::Prop(path) => {
                    if advance_prop(&mut v.state, &mut v.lane_change, v.lane, road, path, t, dt)
                        && let Some(lc) = v.lane_change
                    {
                        let (step, vi) = (self.clock.step, i as u32);
                        let e = vehicle_event(step, Kind::LaneChangeStart, vi, lc.from_lane, lc.to_lane);
                        self.events.push(e);
                    }
                }
                // Moved to its logged pose after the clock advances (`agents_step`).
                Driver::Replay(_) => continue,
            }
            let (vx, _) = v.state.world_velocity();
            v.stats.step(vx, v.state.accel_mps2, dt);
        }
    }

    fn update_lanes(&mut self) {
        let t = self.clock.t_s();
        let step = self.clock.step;
        let road = self.world.road;
        for (i, v) in self.world.vehicles.iter_mut().enumerate() {
            // A replayed agent's lane is the log's (`agents_step`).
            if !v.active || v.is_replayed() {
                continue;
            }
            v.lane = road.lane_at(v.state.y_m);
            if let Some(lc) = v.lane_change
                && lc.is_complete(t)
            {
                v.lane_change = None;
                v.lane = lc.to_lane;
                let end = vehicle_event(step, Kind::LaneChangeEnd, i as u32, lc.from_lane, lc.to_lane);
                self.events.push(end);
                if let Some(s) = self
                    .lane_changes
                    .iter_mut()
                    .rev()
                    .find(|s| s.vehicle == v.id && s.t_end.is_none())
                {
                    s.t_end = Some(t);
                }
            }
        }
    }

    /// Broad phase, I_col for every pair in range, exact contact for close pairs, events.
    fn collide(&mut self) {
        let step = self.clock.step;
        self.xs.clear();
        self.xs.extend(self.world.bodies.iter().map(|b| b.x_m));
        self.candidates.clear();
        let candidates = &mut self.candidates;
        collision::sweep_pairs(&self.xs, &mut self.sweep_order, |a, b| candidates.push((a, b)));
        // Deterministic pair order, independent of how the sweep visited them.
        self.candidates.sort_unstable();
        self.pairs.clear();
        for v in &mut self.world.vehicles {
            v.icol = 0.0;
        }
        self.step_max_icol = 0.0;
        for &(a, b) in &self.candidates {
            let (ba, bb) = (self.world.bodies[a as usize], self.world.bodies[b as usize]);
            if !(ba.active && bb.active) {
                continue;
            }
            let (ra, rb) = (Rect::of(&ba), Rect::of(&bb));
            let idx = collision::collision_index(&ra, &rb);
            let contact = idx.icol > collision::REARM_ICOL && collision::intersects(&ra, &rb);
            let icol = if contact { 1.0 } else { idx.icol };
            for vi in [a, b] {
                let v = &mut self.world.vehicles[vi as usize];
                v.icol = v.icol.max(icol);
                v.peak_icol = v.peak_icol.max(icol);
            }
            if ba.lane == bb.lane {
                let (f, l) = if ba.x_m < bb.x_m { (a, b) } else { (b, a) };
                let (bf, bl) = (self.world.bodies[f as usize], self.world.bodies[l as usize]);
                let gap = bl.x_m - bf.x_m - (bl.length_m + bf.length_m) / 2.0;
                if let Some(ttc) = metrics::time_to_collision(gap, bf.speed_x_mps, bl.speed_x_mps) {
                    self.world.vehicles[f as usize].stats.ttc(ttc);
                }
            }
            for (k, &(pa, pb)) in self.tracked_pairs.iter().enumerate() {
                if (pa, pb) == (a, b) {
                    self.tracked_peaks[k] = self.tracked_peaks[k].max(icol);
                }
            }
            self.step_max_icol = self.step_max_icol.max(icol);
            if let Some(kind) = self.counter.update(a, b, icol, contact) {
                let same_plugin = {
                    let (va, vb) = (&self.world.vehicles[a as usize], &self.world.vehicles[b as usize]);
                    (va.is_driven() && vb.is_driven() && va.label == vb.label).then(|| va.label.clone())
                };
                for vi in [a, b] {
                    let st = &mut self.world.vehicles[vi as usize].stats;
                    match kind {
                        PairEvent::NearCrash => st.near_crashes += 1,
                        PairEvent::Crash { was_near_crash } => {
                            st.crashes += 1;
                            if was_near_crash {
                                st.near_crashes -= 1;
                            }
                        }
                    }
                }
                if let Some(label) = same_plugin {
                    let e = self.shared_events.entry(label).or_default();
                    match kind {
                        PairEvent::NearCrash => e.1 += 1,
                        PairEvent::Crash { was_near_crash } => {
                            e.0 += 1;
                            if was_near_crash {
                                e.1 -= 1;
                            }
                        }
                    }
                }
                self.events.push(EventRecord {
                    step,
                    kind: match kind {
                        PairEvent::NearCrash => Kind::NearCrash,
                        PairEvent::Crash { .. } => Kind::Crash,
                    },
                    vehicle: a,
                    other: Some(b),
                    from_lane: self.world.vehicles[a as usize].lane,
                    to_lane: self.world.vehicles[b as usize].lane,
                    icol,
                });
            }
            self.pairs.push(PairRecord {
                a,
                b,
                icol,
                d_col_v_m: idx.d_col_v_m,
                d_col_u_m: idx.d_col_u_m,
                contact,
            });
        }
        self.max_icol = self.max_icol.max(self.step_max_icol);
    }
}

/// Seed stream of the traffic spawner (lanes, speeds, who drives).
const TRAFFIC_STREAM: u64 = 2 << 32;

/// Resolves, loads and instantiates plugins: one instance per (plugin file, config), shared by
/// every vehicle and traffic population entry that names the same pair.
struct SlotBuilder<'a> {
    slots: Vec<InstanceSlot>,
    keys: Vec<(PathBuf, String)>,
    plugins: Vec<PluginInfo>,
    file: String,
    base_dir: PathBuf,
    overrides: &'a BTreeMap<String, PathBuf>,
    create: CreateParams,
    run_seed: u64,
}

impl SlotBuilder<'_> {
    /// The slot for `reference` with `config_json`, and the plugin's id (the vehicle label).
    fn slot_for(
        &mut self,
        reference: &str,
        config_json: &str,
        who: &str,
        span: &SourceSpan,
    ) -> Result<(usize, String), SimError> {
        let (line, column) = (span.line, span.column);
        let load_err = |source| SimError::PluginLoad {
            file: self.file.clone(),
            line,
            column,
            vehicle: who.to_string(),
            source: Box::new(source),
        };
        let path = plugin::resolve(reference, self.overrides, &self.base_dir).map_err(load_err)?;
        let loaded = plugin::load(&path).map_err(load_err)?;
        if !self
            .plugins
            .iter()
            .any(|p| p.sha256 == loaded.sha256 && p.reference == reference)
        {
            self.plugins.push(PluginInfo {
                trace: loaded.trace.clone(),
                reference: reference.to_string(),
                id: loaded.id.clone(),
                version: loaded.version.clone(),
                sha256: loaded.sha256.clone(),
                file_name: loaded
                    .path
                    .file_name()
                    .map(|f| f.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                abi: format!("{}.{}", loaded.abi_major, loaded.abi_minor),
            });
        }
        let key = (loaded.path.clone(), config_json.to_string());
        if let Some(i) = self.keys.iter().position(|k| *k == key) {
            return Ok((i, loaded.id.clone()));
        }
        let params = CreateParams {
            seed: derive_seed(self.run_seed, self.slots.len() as u64 + 1),
            ..self.create
        };
        let inst = PluginInstance::create(loaded, config_json, params).map_err(|message| {
            SimError::PluginCreate {
                file: self.file.clone(),
                line,
                column,
                plugin: loaded.id.clone(),
                vehicle: who.to_string(),
                message,
            }
        })?;
        self.keys.push(key);
        self.slots.push(InstanceSlot {
            instance: inst,
            vehicles: Vec::new(),
            observations: Vec::new(),
            decisions: Vec::new(),
        });
        Ok((self.slots.len() - 1, loaded.id.clone()))
    }
}

/// A plugin-driven vehicle at the centre of `lane`, heading along the road.
#[allow(clippy::too_many_arguments)]
fn plugin_vehicle(
    id: String,
    label: String,
    params: crate::world::vehicle::VehicleParams,
    road: &Road,
    lane: u32,
    x_m: f64,
    speed_mps: f64,
    desired_speed_mps: f64,
    q: f64,
    instance: usize,
) -> Vehicle {
    Vehicle {
        id,
        label,
        params,
        state: VehicleState {
            x_m: x_m,
            y_m: road.lane_center_y(lane),
            speed_mps: speed_mps,
            ..Default::default()
        },
        disposition: Disposition { q },
        desired_speed_mps,
        lane,
        lane_change: None,
        driver: Driver::Plugin(PluginDriver {
            instance,
            target_lane: lane,
            long_mode: LP_LONG_SPEED,
            long_value: desired_speed_mps,
            lane_change_duration_s: 0.0,
            leader: None,
        }),
        icol: 0.0,
        peak_icol: 0.0,
        stats: Default::default(),
        active: true,
    }
}

/// The state of a traffic run: the spawner's random stream and progress.
struct Traffic {
    spec: TrafficSpec,
    rng: ChaCha8Rng,
    /// (slot, plugin id) per population entry.
    entries: Vec<(usize, String)>,
    exits: u32,
    spawned: u32,
}

impl Traffic {
    fn done(&self) -> bool {
        self.exits >= self.spec.density * self.spec.groups
    }

    /// Draw who drives, lane and speed for one new vehicle.
    fn draw(&mut self) -> (usize, u32, f64) {
        let u: f64 = self.rng.random();
        let mut acc = 0.0;
        let mut entry = self.spec.population.len() - 1;
        for (i, p) in self.spec.population.iter().enumerate() {
            acc += p.share;
            if u < acc {
                entry = i;
                break;
            }
        }
        let lane = self.spec.lanes[self.rng.random_range(0..self.spec.lanes.len())];
        let speed = match self.spec.spawn_speed {
            SpeedDist::Fixed(v) => v,
            SpeedDist::Uniform(lo, hi) => {
                if hi > lo {
                    self.rng.random_range(lo..=hi)
                } else {
                    lo
                }
            }
            SpeedDist::Normal { mean, sd, min } => {
                let z: f64 = self.rng.sample(rand_distr::StandardNormal);
                (mean + sd * z).max(min)
            }
        };
        (entry, lane, speed)
    }
}

/// The intervals of centre positions along the road where a vehicle of `length` at `speed`
/// would have a safe gap in `lane` (the road minus a forbidden zone around each vehicle there).
fn free_positions(world: &World, gap: &SafeGap, lane: u32, length: f64, speed: f64) -> Vec<(f64, f64)> {
    let mut forbidden: Vec<(f64, f64)> = world
        .vehicles
        .iter()
        .zip(&world.bodies)
        .filter(|(v, _)| v.active && (v.lane == lane || v.target_lane() == lane))
        .map(|(_, b)| {
            let half = (b.length_m + length) / 2.0;
            // Behind b the newcomer follows it; ahead of b it leads it.
            let behind = half + gap.needed(speed, b.speed_x_mps);
            let ahead = half + gap.needed(b.speed_x_mps, speed);
            (b.x_m - behind, b.x_m + ahead)
        })
        .collect();
    forbidden.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut free = Vec::new();
    let mut start = length / 2.0;
    let end = world.road.length_m - length / 2.0;
    for (a, b) in forbidden {
        if a > start {
            free.push((start, a.min(end)));
        }
        start = start.max(b);
    }
    if end > start {
        free.push((start, end));
    }
    free.retain(|(a, b)| b > a);
    free
}

/// Is there room for a vehicle of `length` at `x` in `lane` at `speed`: a safe gap to the
/// nearest vehicle ahead and behind in that lane (MODEL.md lesson a)? A vehicle changing into
/// `lane` counts as in it: letting a fast car enter behind a car that is merging into its lane
/// made crashes out of spawning, not out of the drivers (seen at seed 10 of the density-6 run).
fn has_safe_gap(world: &World, gap: &SafeGap, lane: u32, x: f64, length: f64, speed: f64) -> bool {
    world.vehicles.iter().zip(&world.bodies).all(|(v, b)| {
        if !v.active || (v.lane != lane && v.target_lane() != lane) {
            return true;
        }
        let bumper = (b.x_m - x).abs() - (b.length_m + length) / 2.0;
        if b.x_m >= x {
            bumper > gap.needed(speed, b.speed_x_mps)
        } else {
            bumper > gap.needed(b.speed_x_mps, speed)
        }
    })
}

fn fill_own_state(obs: &mut LpObservation, v: &Vehicle, vi: u32, road: &Road, t: f64, visibility: f64) {
    let s = &v.state;
    obs.struct_size = std::mem::size_of::<LpObservation>() as u32;
    obs.flags = if v.lane_change.is_some() {
        LP_OBS_LANE_CHANGE_ACTIVE
    } else {
        0
    };
    obs.vehicle_id = vi as u64;
    obs.lane = v.lane;
    obs.target_lane = v.target_lane();
    obs.lane_count = road.lanes;
    obs.t_s = t;
    obs.x_m = s.x_m;
    obs.y_m = s.y_m;
    obs.heading_rad = s.heading_rad;
    obs.speed_mps = s.speed_mps;
    obs.lateral_speed_mps = s.lateral_speed_mps;
    obs.yaw_rate_radps = s.yaw_rate_radps;
    obs.accel_mps2 = s.accel_mps2;
    obs.length_m = v.params.length_m;
    obs.width_m = v.params.width_m;
    obs.disposition_q = v.disposition.q;
    obs.desired_speed_mps = v.desired_speed_mps;
    obs.lane_width_m = road.lane_width_m;
    obs.lane_center_y_m = road.lane_center_y(v.lane);
    obs.visibility_m = visibility;
}

#[allow(clippy::too_many_arguments)]
fn apply_decision(
    v: &mut Vehicle,
    vi: u32,
    obs: &LpObservation,
    d: &LpDecision,
    road: &Road,
    t: f64,
    step: u64,
    events: &mut Vec<EventRecord>,
    lane_changes: &mut Vec<LaneChangeSummary>,
) {
    let Driver::Plugin(driver) = &mut v.driver else {
        return;
    };
    driver.target_lane = d.target_lane;
    driver.long_mode = d.long_mode;
    driver.long_value = d.long_value;
    driver.lane_change_duration_s = d.lane_change_duration_s;
    // A lane change runs to completion; a new one starts only from a settled lane. A target more
    // than one lane away is approached one lane at a time.
    if v.lane_change.is_none() && d.target_lane != v.lane {
        let to = if d.target_lane > v.lane {
            v.lane + 1
        } else {
            v.lane - 1
        };
        let duration = if d.lane_change_duration_s > 0.0 {
            d.lane_change_duration_s
        } else {
            v.disposition.lane_change_time_s()
        };
        v.lane_change = Some(LaneChange {
            from_lane: v.lane,
            to_lane: to,
            t_start_s: t,
            duration_s: duration,
            y_from_m: v.state.y_m,
            y_to_m: road.lane_center_y(to),
        });
        events.push(vehicle_event(step, Kind::LaneChangeStart, vi, v.lane, to));
        v.stats.lane_changes += 1;
        lane_changes.push(LaneChangeSummary {
            vehicle: v.id.clone(),
            from: v.lane,
            to,
            t_start: t,
            t_end: None,
        });
    }
    // The headway loop follows the perceived own-lane leader; during a lane change the nearer
    // of the leaders in the current and target lanes (MODEL.md, experiments item 1).
    let own = &obs.neighbors[LP_SLOT_OWN_LEADER];
    let mut leader = own.is_present().then_some(*own);
    if let Some(lc) = v.lane_change {
        let slot = if lc.to_lane < v.lane {
            LP_SLOT_LEFT_LEADER
        } else if lc.to_lane > v.lane {
            LP_SLOT_RIGHT_LEADER
        } else {
            LP_SLOT_OWN_LEADER
        };
        let other = obs.neighbors[slot];
        if other.is_present() && leader.is_none_or(|l| other.gap_m < l.gap_m) {
            leader = Some(other);
        }
    }
    driver.leader = leader.map(|n| n.vehicle_id as u32);
}

/// Put a log-replay agent at its logged pose at `step` and mark it on the road; false (and
/// nothing changed) when the log has none: it has not entered yet, or has left.
fn set_replay_pose(v: &mut Vehicle, track: &crate::agents::Track, step: u64) -> bool {
    let Some(p) = track.pose(step) else {
        return false;
    };
    v.active = true;
    v.state = p.state;
    v.lane = p.lane;
    if let Driver::Replay(r) = &mut v.driver {
        r.target_lane = p.target_lane;
        r.lane_change_progress = p.lane_change_progress;
    }
    true
}

/// Up to a dozen ids, comma-separated, for a help line.
fn id_list<'a>(ids: impl Iterator<Item = &'a str>) -> String {
    let ids: Vec<&str> = ids.collect();
    let mut s = ids.iter().take(12).copied().collect::<Vec<_>>().join(", ");
    if ids.len() > 12 {
        s.push_str(&format!(" and {} more", ids.len() - 12));
    }
    s
}

/// An event about one vehicle: entering or leaving (in one lane), a lane change starting or
/// ending (between two).
fn vehicle_event(step: u64, kind: Kind, vehicle: u32, from_lane: u32, to_lane: u32) -> EventRecord {
    EventRecord {
        step,
        kind,
        vehicle,
        other: None,
        from_lane,
        to_lane,
        icol: 0.0,
    }
}

/// Props follow their lane at a set speed, with scheduled quintic lane changes. True when a
/// lane change started this step.
#[allow(clippy::too_many_arguments)]
fn advance_prop(
    state: &mut VehicleState,
    lane_change: &mut Option<LaneChange>,
    lane: u32,
    road: &Road,
    path: &mut PropPath,
    t: f64,
    dt: f64,
) -> bool {
    let mut started = false;
    if lane_change.is_none()
        && let Some(&(at, to, duration)) = path.lane_changes.get(path.next)
        && t >= at - 1e-9
    {
        started = true;
        path.next += 1;
        *lane_change = Some(LaneChange {
            from_lane: lane,
            to_lane: to,
            t_start_s: t,
            duration_s: duration,
            y_from_m: state.y_m,
            y_to_m: road.lane_center_y(to),
        });
    }
    let t1 = t + dt;
    state.x_m += path.speed_mps * dt;
    let (y, y_dot) = match lane_change {
        Some(lc) => {
            let (y, y_dot, _) = control::lane_change_reference(lc, t1);
            (y, y_dot)
        }
        None => (road.lane_center_y(lane), 0.0),
    };
    state.y_m = y;
    state.heading_rad = y_dot.atan2(path.speed_mps.max(1e-6));
    state.speed_mps = path.speed_mps;
    state.lateral_speed_mps = 0.0;
    state.yaw_rate_radps = 0.0;
    state.accel_mps2 = 0.0;
    state.steer_rad = 0.0;
    started
}
