//! Log-replay agents (`laneplay run --replay-agents LOG --ego IDS`): the egos are driven by their
//! plugins while every other vehicle follows its logged track exactly, state for state, as
//! nuPlan's and Waymax's log-replay agents do. The tracks come in as plain data
//! ([`AgentTracks`], read from a log by `log::tracks`); this module swaps the non-ego vehicles'
//! drivers for their tracks and moves them every step. Replayed agents do not react to the egos:
//! that is what makes a run comparable with its log, and its limit.

use std::collections::BTreeSet;
use std::path::PathBuf;

use super::seeds::perception_rng;
use super::vehicles::plugin_vehicle;
use super::{EventKind, EventRecord, ReplayAgentsInfo, SimError, SimOptions, Simulation};
use crate::scenario::{Scenario, TrafficSpec};
use crate::world::driver::{Disposition, Driver, ReplayDriver};
use crate::world::vehicle::{VehicleParams, VehicleState};
use crate::world::{PROP_LABEL, Vehicle};

/// One vehicle at one logged step.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    pub state: VehicleState,
    pub lane: u32,
    pub target_lane: u32,
    /// Progress 0..1 of the lane change under way, None when there is none.
    pub lane_change_progress: Option<f64>,
}

/// One vehicle's unbroken stretch of the log: from the step it first appears to the step it
/// last appears.
#[derive(Debug, Clone)]
pub struct Track {
    pub id: String,
    /// The plugin id that drove it in the logged run, or "prop".
    pub plugin: String,
    pub q: f64,
    pub length_m: f64,
    pub width_m: f64,
    pub first_step: u64,
    pub poses: Vec<Pose>,
}

impl Track {
    /// The fastest it went, m/s (0 for a track without poses): a recorded person's desired
    /// speed, which the data does not otherwise give.
    pub fn top_speed_mps(&self) -> f64 {
        self.poses.iter().map(|p| p.state.speed_mps).fold(0.0, f64::max)
    }

    /// Its pose at `step`; None before it entered and after it left.
    pub fn pose(&self, step: u64) -> Option<&Pose> {
        let k = step.checked_sub(self.first_step)?;
        self.poses.get(usize::try_from(k).ok()?)
    }
}

/// Every vehicle track of a log, in the order the vehicles first appear (which is the logged
/// run's vehicle order, so perception-noise streams keep their vehicles).
#[derive(Debug, Clone)]
pub struct AgentTracks {
    /// Where the tracks were read from (for messages).
    pub path: PathBuf,
    /// How the run's log names the agent log (the path as the run was given it).
    pub name: String,
    pub sha256: String,
    pub seed: u64,
    pub physics_dt_s: f64,
    /// The last step the log has states for.
    pub last_step: u64,
    pub tracks: Vec<Track>,
    /// The scenario the log was recorded from (its attachment): (file name, text).
    pub scenario: Option<(String, String)>,
    /// Set when the tracks were imported from a recording (`import`), not read from a log.
    pub import: Option<ImportOrigin>,
    /// The log's step that is step 0 here (`from_step`): a run that replays only a part of a
    /// long recording starts there.
    pub from_step: u64,
}

/// How a recording was imported: its format and the importer's options, so a replay can import
/// it again the same way.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOrigin {
    pub format: String,
    pub options: String,
}

/// A log is interpolated to at most this many scenario steps per logged state.
pub const MAX_REFINE: u64 = 100;

impl AgentTracks {
    /// The tracks with `k` states per logged state (the scenario's step `dt_s` = the log's / k),
    /// interpolated linearly between logged states: positions, speeds, yaw rate and
    /// acceleration, the heading the short way round, a lane change's progress toward the next
    /// state's. The lane is the earlier state's until the next one is reached.
    pub fn refined(mut self, k: u64, dt_s: f64) -> AgentTracks {
        for t in &mut self.tracks {
            let mut poses = Vec::with_capacity(t.poses.len() * k as usize);
            for w in t.poses.windows(2) {
                for j in 0..k {
                    poses.push(between(&w[0], &w[1], j as f64 / k as f64));
                }
            }
            poses.extend(t.poses.last().copied());
            t.poses = poses;
            t.first_step *= k;
        }
        self.last_step *= k;
        self.physics_dt_s = dt_s;
        self
    }

    /// The tracks from the log's step `from` on, that step becoming step 0: a closed-loop run in
    /// one person's place replays a long recording from where that person entered. Tracks that
    /// ended before it are left out.
    pub fn starting_at(mut self, from: u64) -> AgentTracks {
        let from = from.min(self.last_step);
        self.tracks.retain_mut(|t| {
            let skip = from.saturating_sub(t.first_step) as usize;
            if skip >= t.poses.len() {
                return false;
            }
            t.poses.drain(..skip);
            t.first_step = t.first_step.saturating_sub(from);
            true
        });
        self.last_step -= from;
        self.from_step += from;
        self
    }

    pub fn track(&self, id: &str) -> Option<usize> {
        self.tracks.iter().position(|t| t.id == id)
    }

    /// Simulated seconds the log covers.
    pub fn duration_s(&self) -> f64 {
        self.last_step as f64 * self.physics_dt_s
    }
}

/// A `--replay-agents` run's log and the egos still to come.
pub(super) struct Agents {
    pub(super) log: AgentTracks,
    /// Egos that were traffic vehicles of the log enter when they entered there:
    /// (step, vehicle index, slot), by step.
    pub(super) arriving: Vec<(u64, u32, usize)>,
    /// In a traffic scenario an ego leaves at the road's end, as traffic vehicles do.
    pub(super) exit_at_end: bool,
    /// This step's events held back until a plain run would make them (see `agents_step`).
    pub(super) ends: Vec<EventRecord>,
    pub(super) exits: Vec<EventRecord>,
    pub(super) enters: Vec<EventRecord>,
    /// Agents whose track starts or ends this step (scratch, kept between steps).
    pub(super) entering: Vec<u32>,
    pub(super) leaving: Vec<u32>,
}

impl Simulation {
    /// A run whose `egos` are driven by their plugins while every other vehicle follows its
    /// track in `log` (log-replay agents). Every plugin the scenario names is loaded as in a
    /// plain run, so each ego's plugin instance gets the same seed as there; the seed defaults
    /// to the log's, and the run ends where the log ends. `notice` gets what the user should
    /// know but that does not stop the run.
    pub fn with_replay_agents(
        scenario: &Scenario,
        options: &SimOptions,
        log: AgentTracks,
        egos: &[String],
        mut notice: impl FnMut(String),
    ) -> Result<Simulation, SimError> {
        let lp = log.path.display().to_string();
        let refuse = |m: String| Err(SimError::ReplayAgents(m));
        // A recording sampled coarser than the scenario steps, by a whole factor, is interpolated
        // to the scenario's step (a recording at 10 Hz replayed around a driver at 100 Hz).
        let ratio = log.physics_dt_s / scenario.physics_dt_s;
        let k = ratio.round();
        let log = if log.physics_dt_s == scenario.physics_dt_s {
            log
        } else if k >= 2.0 && (ratio - k).abs() < 1e-9 * k && k <= MAX_REFINE as f64 {
            notice(format!(
                "{lp} has a state every {} s and the scenario steps {} s: its tracks are interpolated linearly between its states",
                log.physics_dt_s, scenario.physics_dt_s
            ));
            log.refined(k as u64, scenario.physics_dt_s)
        } else {
            return refuse(format!(
                "{lp} was recorded with physics_dt {} s, the scenario steps {} s: log-replay agents need the same physics step, or a whole fraction of it (up to 1/{MAX_REFINE})\n  help: set `physics_dt = {}` in the scenario's [sim] table",
                log.physics_dt_s, scenario.physics_dt_s, log.physics_dt_s
            ));
        };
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
        let mut seen = BTreeSet::new();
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
            log: log.name.clone(),
            sha256: log.sha256.clone(),
            egos: egos.to_vec(),
            import: log.import.clone(),
            from_step: log.from_step,
        });
        // The log's traffic is the traffic: nothing spawns.
        let populations = sim.traffic.take().map(|t| (t.spec, t.entries));
        sim.attach_agents(log, egos, populations)?;
        Ok(sim)
    }

    /// Turn every vehicle but the egos into a log-replay agent, and add the log's vehicles the
    /// scenario does not list (its traffic).
    pub(super) fn attach_agents(
        &mut self,
        log: AgentTracks,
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
        let mut arriving = Vec::new();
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
                    // In place of a recorded driver (an imported recording): it starts where
                    // and when the person did, in the state they were in, and drives from there.
                    let t = &log.tracks[k];
                    if let (true, Some(first)) = (t.plugin == crate::world::RECORDED_LABEL, t.poses.first()) {
                        let v = &mut self.world.vehicles[i];
                        v.state = first.state;
                        v.lane = first.lane;
                        v.lane_change = None;
                        if t.first_step > 0
                            && let Driver::Plugin(d) = &v.driver
                        {
                            let slot = d.instance;
                            v.active = false;
                            self.slots[slot].remove(i as u32);
                            arriving.push((t.first_step, i as u32, slot));
                        }
                    }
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
            let road = self.world.road;
            let v = &mut self.world.vehicles[i];
            v.driver = Driver::Replay(ReplayDriver {
                track: k,
                target_lane: v.lane,
                lane_change_progress: None,
                lane_change_from: v.lane,
                lane_change_from_y_m: road.lane_center_y(v.lane),
            });
            v.label = t.plugin.clone();
            v.disposition = Disposition { q: t.q };
            v.params.length_m = t.length_m;
            v.params.width_m = t.width_m;
            v.lane_change = None;
            v.active = set_replay_pose(v, t, 0);
        }
        for (k, t) in log.tracks.iter().enumerate() {
            if used[k] {
                continue;
            }
            let Some(first) = t.poses.first() else { continue };
            let index = self.world.vehicles.len() as u32;
            let vehicle = if is_ego(&t.id) {
                if t.plugin == PROP_LABEL {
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
                    params: VehicleParams {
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
                        lane_change_from_y_m: self.world.road.lane_center_y(first.lane),
                    }),
                    icol: 0.0,
                    peak_icol: 0.0,
                    stats: Default::default(),
                    active: true,
                    place: None,
                    route: None,
                    fmu_dynamics: false,
                };
                v.active = set_replay_pose(&mut v, t, 0);
                v
            };
            self.world.push(vehicle);
            self.perception_rngs
                .push(perception_rng(self.run_info.seed, index as usize));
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
                .set_vehicle_names(self.world.vehicles.iter().map(|v| v.id.clone()).collect());
        }
        arriving.sort_by_key(|a| a.0);
        self.world.recount_on_road();
        self.refresh_bodies();
        self.agents = Some(Agents {
            log,
            arriving,
            exit_at_end: populations.is_some(),
            ends: Vec::new(),
            exits: Vec::new(),
            enters: Vec::new(),
            entering: Vec::new(),
            leaving: Vec::new(),
        });
        Ok(())
    }

    /// Move the log-replay agents to their logged poses at the current step, and let them (and
    /// the egos that were traffic in the log) enter and leave. Its events are held back and
    /// given out where a plain run makes them (lane-change ends after `update_lanes`, exits and
    /// entries where `traffic_step` would), so an agent run's event log is in the order of the
    /// run it replays.
    pub(super) fn agents_step(&mut self) {
        let Some(agents) = self.agents.as_mut() else {
            return;
        };
        let step = self.clock.step;
        let dt = self.clock.dt_s;
        let measure = self.measure;
        let road = self.world.road;
        for (i, v) in self.world.vehicles.iter_mut().enumerate() {
            let vi = i as u32;
            let Driver::Replay(r) = &v.driver else { continue };
            let track = &agents.log.tracks[r.track];
            let was_changing = r.lane_change_progress.is_some();
            let (lane_before, from_lane, to_lane) = (v.lane, r.lane_change_from, r.target_lane);
            let was_active = v.active;
            if !set_replay_pose(v, track, step) {
                if was_active {
                    agents.leaving.push(vi);
                    agents.exits.push(EventRecord::vehicle(
                        step,
                        EventKind::VehicleExit,
                        vi,
                        v.lane,
                        v.lane,
                    ));
                }
                continue;
            }
            if !was_active {
                agents.entering.push(vi);
                agents.enters.push(EventRecord::vehicle(
                    step,
                    EventKind::VehicleEnter,
                    vi,
                    v.lane,
                    v.lane,
                ));
                continue;
            }
            if measure.is_none_or(|m| m.counts(step as f64 * dt, v.state.x_m)) {
                let (vx, _) = v.state.world_velocity();
                v.stats.step(vx, v.state.accel_mps2, dt);
            } else {
                v.stats.pause();
            }
            // A logged lane change starts at the decision step before the first state that
            // shows it, and ends at the first state that no longer does (as `apply_decision`
            // and `update_lanes` time them).
            let changing = v.lane_change_progress(0.0).is_some();
            if changing && !was_changing {
                if let Driver::Replay(r) = &mut v.driver {
                    r.lane_change_from = lane_before;
                    r.lane_change_from_y_m = road.lane_center_y(lane_before);
                }
                let start = step.saturating_sub(1);
                let to = v.target_lane();
                self.events.push(EventRecord::vehicle(
                    start,
                    EventKind::LaneChangeStart,
                    vi,
                    lane_before,
                    to,
                ));
            } else if changing && to_lane != from_lane && v.target_lane() == from_lane {
                // Given up: the logged target went back to the origin lane (a return).
                self.events.push(EventRecord::vehicle(
                    step.saturating_sub(1),
                    EventKind::LaneChangeAbort,
                    vi,
                    from_lane,
                    to_lane,
                ));
            } else if was_changing && !changing && to_lane != from_lane {
                agents.ends.push(EventRecord::vehicle(
                    step,
                    EventKind::LaneChangeEnd,
                    vi,
                    from_lane,
                    to_lane,
                ));
            }
        }
        for vi in agents.leaving.drain(..) {
            self.world.leave(vi);
        }
        for vi in agents.entering.drain(..) {
            self.world.enter(vi);
        }
        while let Some(&(at, _, _)) = agents.arriving.first()
            && at <= step
        {
            let (_, vi, slot) = agents.arriving.remove(0);
            self.world.enter(vi);
            let v = &self.world.vehicles[vi as usize];
            self.slots[slot].add(vi);
            agents.enters.push(EventRecord::vehicle(
                step,
                EventKind::VehicleEnter,
                vi,
                v.lane,
                v.lane,
            ));
        }
    }

    /// The replayed agents' lane-change ends, after the egos' (`update_lanes`).
    pub(super) fn agents_lane_change_ends(&mut self) {
        if let Some(agents) = self.agents.as_mut() {
            self.events.append(&mut agents.ends);
        }
    }

    /// Where a traffic run's vehicles leave and enter: egos that passed the road's end leave
    /// (in a traffic scenario, as in the logged run), then the exits and entries of this step.
    pub(super) fn agents_leave_and_enter(&mut self) {
        let Some(agents) = self.agents.as_mut() else {
            return;
        };
        let step = self.clock.step;
        let length = self.world.road.length_m;
        let mut exits = std::mem::take(&mut agents.exits);
        if agents.exit_at_end {
            let world = &mut self.world;
            for k in (0..world.on_road.len()).rev() {
                let vi = world.on_road[k];
                let v = &world.vehicles[vi as usize];
                let Driver::Plugin(d) = &v.driver else { continue };
                if v.state.x_m <= length {
                    continue;
                }
                self.slots[d.instance].remove(vi);
                exits.push(EventRecord::vehicle(
                    step,
                    EventKind::VehicleExit,
                    vi,
                    v.lane,
                    v.lane,
                ));
                world.leave(vi);
            }
        }
        // Vehicle order within the step, as `traffic_step` makes them.
        exits.sort_by_key(|e| e.vehicle);
        self.events.append(&mut exits);
        self.events.append(&mut agents.enters);
    }
}

/// Put a log-replay agent at its logged pose at `step`; false (and nothing changed) when the
/// log has none: it has not entered yet, or has left. Whether it is on the road is the
/// caller's to change (`World::enter`, `World::leave`).
fn set_replay_pose(v: &mut Vehicle, track: &Track, step: u64) -> bool {
    let Some(p) = track.pose(step) else {
        return false;
    };
    v.state = p.state;
    v.lane = p.lane;
    if let Driver::Replay(r) = &mut v.driver {
        r.target_lane = p.target_lane;
        r.lane_change_progress = p.lane_change_progress;
    }
    true
}

/// The pose a fraction `f` of the way from `a` to `b`.
fn between(a: &Pose, b: &Pose, f: f64) -> Pose {
    let mix = |p: f64, q: f64| p + (q - p) * f;
    let (s, e) = (&a.state, &b.state);
    Pose {
        state: VehicleState {
            x_m: mix(s.x_m, e.x_m),
            y_m: mix(s.y_m, e.y_m),
            heading_rad: s.heading_rad + crate::road::geometry::angle_diff(e.heading_rad, s.heading_rad) * f,
            speed_mps: mix(s.speed_mps, e.speed_mps),
            lateral_speed_mps: mix(s.lateral_speed_mps, e.lateral_speed_mps),
            yaw_rate_radps: mix(s.yaw_rate_radps, e.yaw_rate_radps),
            accel_mps2: mix(s.accel_mps2, e.accel_mps2),
            steer_rad: mix(s.steer_rad, e.steer_rad),
        },
        lane: a.lane,
        target_lane: a.target_lane,
        lane_change_progress: match (a.lane_change_progress, b.lane_change_progress) {
            (Some(p), Some(q)) => Some(mix(p, q)),
            (Some(p), None) => Some(mix(p, 1.0).min(1.0 - 1e-9)),
            (None, _) => None,
        },
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    fn track(first_step: u64, n: usize) -> Track {
        let pose = Pose {
            state: VehicleState::default(),
            lane: 1,
            target_lane: 1,
            lane_change_progress: None,
        };
        Track {
            id: "a".into(),
            plugin: "prop".into(),
            q: 0.0,
            length_m: 4.5,
            width_m: 1.8,
            first_step,
            poses: vec![pose; n],
        }
    }

    #[test]
    fn a_track_has_a_pose_only_while_the_vehicle_was_on_the_road() {
        let t = track(5, 3);
        assert!(t.pose(4).is_none());
        assert!(t.pose(5).is_some());
        assert!(t.pose(7).is_some());
        assert!(t.pose(8).is_none());
        assert!(track(0, 1).pose(0).is_some());
    }
}
