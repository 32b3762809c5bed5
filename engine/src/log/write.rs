//! Writing a run's log: [`Recorder`] encodes what the simulation shows it (it is an
//! [`Observer`]) as the messages of every topic (`log::format`), and hands them to a
//! [`MessageSink`]: an MCAP file ([`McapFile`], `log::file`), or replay's comparison with a
//! recorded log, which keeps nothing. Log time is simulation time (ns): nothing from the wall
//! clock enters a message. Messages are built once and updated in place every step, so
//! recording a step allocates nothing per vehicle.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use foxglove::Encode;
use foxglove::messages as fg;
use laneplay_abi::ffi::{
    LP_DECISION_ABORT_LANE_CHANGE, LP_LONG_SPEED, LP_NEIGHBOR_CHANGING_LEFT, LP_NEIGHBOR_CHANGING_RIGHT,
    LP_OBS_LANE_CHANGE_ACTIVE, LP_OBS_RETURNING, LpDecision, LpNeighbor, LpObservation,
};

use super::encode::ListEncoder;
use super::file::McapFile;
use super::format::{self, schema_name, topic, vehicle_frame};
use super::schema as pb;
use super::sink::{ChannelSpec, MessageSink, RecordError, err};
use super::viewer;
use crate::clock::step_to_ns;
use crate::plugin::watchdog::HangHandler;
use crate::scenario::Scenario;
use crate::sim::{
    DecisionBatch, Ending, EventKind, EventRecord, Frame, Observer, ObserverError, Outcome, PairRecord,
    RunFailed, RunInfo, SimError, Simulation, Summary, Threads,
};
use crate::world::{Vehicle, World};

/// What the scenario's `[record]` table asks of a run's log.
#[derive(Debug, Clone, Copy)]
pub struct RecordOptions {
    /// Physics steps between `/tf` messages.
    pub viewer_every: u32,
    /// Pairs with I_col above this go to `/laneplay/collision`.
    pub icol_threshold: f64,
}

impl RecordOptions {
    /// The recorder options of a run of `scenario`: the one place they are read from it.
    pub fn of(scenario: &Scenario) -> RecordOptions {
        RecordOptions {
            viewer_every: scenario.record.viewer_every,
            icol_threshold: scenario.record.icol_log_threshold,
        }
    }
}

/// Run `sim` to the end, with its log written to `log` when given: how a run and its log are put
/// together (`laneplay run`, `sweep`, `bench`).
/// However the run ends, the log is finished up to its last complete step.
pub fn run(sim: Simulation, options: RecordOptions, log: Option<&Path>) -> Result<Summary, RunFailed> {
    let Some(path) = log else {
        return sim.run(None);
    };
    let observer = |e: RecordError| SimError::Observer(Box::new(e));
    let recorder = McapFile::create(path, sim.run_info(), sim.world().vehicles.len())
        .and_then(|file| Recorder::new(file, sim.run_info(), options, sim.world()));
    match recorder {
        Ok(mut recorder) => sim.run(Some(&mut recorder)),
        Err(e) => Err(sim.failed_before_start(observer(e))),
    }
}

struct Channels {
    tf: u16,
    scene: u16,
    road: u16,
    log: u16,
    vehicles: u16,
    decisions: u16,
    collision: u16,
    events: u16,
}

/// Encodes a run as the messages of its log and hands them to a [`MessageSink`].
pub struct Recorder<S: MessageSink> {
    sink: S,
    channels: Channels,
    /// plugin id -> channel of its trace topic
    trace_channels: BTreeMap<String, u16>,
    options: RecordOptions,
    dt_s: f64,
    /// Steps between two flushes of the sink: a simulated second.
    flush_every: u64,
    buf: Vec<u8>,
    lists: ListEncoder,
    // Messages built once and updated in place every step, so recording a step allocates
    // nothing per vehicle.
    states: pb::VehicleStates,
    transforms: fg::FrameTransforms,
    collision: pb::CollisionPairs,
    /// This tick's decisions so far, in order, and the vehicle (index) each is about.
    pending_decisions: Vec<pb::Decision>,
    pending_vehicles: Vec<u32>,
    /// Per vehicle index, its decision entry between ticks (its strings and neighbour lists
    /// keep their buffers), so a decision tick allocates nothing in a steady run.
    decision_pool: Vec<pb::Decision>,
    spare_pairs: Vec<pb::CollisionPair>,
    scene: fg::SceneUpdate,
    road_msg: fg::SceneUpdate,
    ids: Vec<String>,
    /// The vehicles (indices) the per-vehicle lists above hold, in order: those on the road.
    roster: Vec<u32>,
    roster_version: u64,
    /// Per vehicle index, its entry while it is not in the lists (left, or not yet synced), so
    /// a vehicle's strings are built once and a steady run allocates nothing.
    state_pool: Vec<pb::VehicleState>,
    tf_pool: Vec<fg::FrameTransform>,
    entity_pool: Vec<fg::SceneEntity>,
}

fn state_entry(v: &Vehicle) -> pb::VehicleState {
    pb::VehicleState {
        id: v.id.clone(),
        q: v.disposition.q,
        plugin: v.label.clone(),
        length: v.params.length_m,
        width: v.params.width_m,
        ..Default::default()
    }
}

/// Move the entries of `list` (for `old` roster) back to `pool` and fill it for `new`.
fn reroster<T: Default>(list: &mut Vec<T>, pool: &mut [T], old: &[u32], new: &[u32]) {
    for (entry, &i) in list.drain(..).zip(old) {
        pool[i as usize] = entry;
    }
    list.extend(new.iter().map(|&i| std::mem::take(&mut pool[i as usize])));
}

/// `list` becomes the present slots of `slots` as logged neighbours (slot number, vehicle id,
/// what the driver perceives of it), updated in place so the id strings keep their buffers
/// (`clone_from` reuses them).
fn fill_neighbors(list: &mut Vec<pb::Neighbor>, slots: &[LpNeighbor], ids: &[String]) {
    let mut len = 0;
    for (slot, n) in slots.iter().enumerate().filter(|(_, n)| n.is_present()) {
        if len == list.len() {
            list.push(pb::Neighbor::default());
        }
        let m = &mut list[len];
        m.slot = slot as i32;
        match ids.get(n.vehicle_id as usize) {
            Some(id) => m.vehicle.clone_from(id),
            None => m.vehicle.clear(),
        }
        m.lane = n.lane;
        m.gap = n.gap_m;
        m.rel_x = n.rel_x_m;
        m.rel_y = n.rel_y_m;
        m.speed = n.speed_mps;
        m.accel = n.accel_mps2;
        m.changing_left = n.flags & LP_NEIGHBOR_CHANGING_LEFT != 0;
        m.changing_right = n.flags & LP_NEIGHBOR_CHANGING_RIGHT != 0;
        len += 1;
    }
    list.truncate(len);
}

/// The road fields of an observation on a network, for the log (`laneplay.RoadView`).
fn road_view(o: &LpObservation) -> pb::RoadView {
    pb::RoadView {
        lane_count: o.lane_count,
        lane_width: o.lane_width_m,
        lane_center_y: o.lane_center_y_m,
        road_flags: o.road_flags,
        demanded_change: o.demanded_change,
        s: o.s_m,
        t: o.t_m,
        lane_end: o.lane_end_m,
        demanded_change_m: o.demanded_change_m,
        left_lane: o.left_lane_m,
        right_lane: o.right_lane_m,
        curvature: o.curvature_1pm,
        curvature_preview: o.curvature_preview_1pm,
        preview: o.preview_m,
    }
}

fn event_kind(kind: EventKind) -> pb::event::Kind {
    match kind {
        EventKind::LaneChangeStart => pb::event::Kind::LaneChangeStart,
        EventKind::LaneChangeEnd => pb::event::Kind::LaneChangeEnd,
        EventKind::LaneChangeAbort => pb::event::Kind::LaneChangeAbort,
        EventKind::NearCrash => pb::event::Kind::NearCrash,
        EventKind::Crash => pb::event::Kind::Crash,
        EventKind::VehicleEnter => pb::event::Kind::VehicleEnter,
        EventKind::VehicleExit => pb::event::Kind::VehicleExit,
        EventKind::MergeStart => pb::event::Kind::MergeStart,
        EventKind::MergeEnd => pb::event::Kind::MergeEnd,
        EventKind::MergeAbort => pb::event::Kind::MergeAbort,
        EventKind::MergeFail => pb::event::Kind::MergeFail,
    }
}

impl<S: MessageSink> Recorder<S> {
    /// Open every channel on `sink` (the viewer topics, ours, then each plugin's trace topic)
    /// and build the per-vehicle messages for `world`'s vehicles.
    pub fn new(
        mut sink: S,
        info: &RunInfo,
        options: RecordOptions,
        world: &World,
    ) -> Result<Self, RecordError> {
        let foxglove_channel = |sink: &mut S, topic: &str, schema: Option<foxglove::Schema>| {
            let path = sink.path().to_path_buf();
            let schema = schema.ok_or_else(|| err(&path, format!("foxglove has no schema for {topic}")))?;
            sink.add_channel(&ChannelSpec {
                topic,
                schema_name: &schema.name,
                schema_encoding: &schema.encoding,
                schema: &schema.data,
                message_encoding: format::PROTOBUF,
            })
        };
        let tf = foxglove_channel(&mut sink, topic::TF, fg::FrameTransforms::get_schema())?;
        let scene = foxglove_channel(&mut sink, topic::SCENE, fg::SceneUpdate::get_schema())?;
        let road = foxglove_channel(&mut sink, topic::ROAD, fg::SceneUpdate::get_schema())?;
        let log = foxglove_channel(&mut sink, topic::LOG, fg::Log::get_schema())?;
        let own = |sink: &mut S, topic: &str, schema_name: &str| {
            sink.add_channel(&ChannelSpec {
                topic,
                schema_name,
                schema_encoding: format::PROTOBUF,
                schema: pb::DESCRIPTOR_SET,
                message_encoding: format::PROTOBUF,
            })
        };
        let vehicles = own(&mut sink, topic::VEHICLES, schema_name::VEHICLE_STATES)?;
        let decisions = own(&mut sink, topic::DECISIONS, schema_name::DECISION_TICK)?;
        let collision = own(&mut sink, topic::COLLISION, schema_name::COLLISION_PAIRS)?;
        let events = own(&mut sink, topic::EVENTS, schema_name::EVENT)?;

        let mut trace_channels = BTreeMap::new();
        let mut trace_topics: BTreeMap<String, String> = BTreeMap::new();
        for p in &info.plugins {
            let Some(t) = &p.trace else { continue };
            if trace_channels.contains_key(&p.id) {
                continue;
            }
            if let Some(other) = trace_topics.get(&t.topic) {
                return Err(err(
                    sink.path(),
                    format!(
                        "plugins {other} and {} both declare the trace topic {}; give one of them another topic",
                        p.id, t.topic
                    ),
                ));
            }
            let channel = sink.add_channel(&ChannelSpec {
                topic: &t.topic,
                schema_name: &t.schema_name,
                schema_encoding: &t.schema_encoding,
                schema: &t.schema,
                message_encoding: &t.message_encoding,
            })?;
            trace_topics.insert(t.topic.clone(), p.id.clone());
            trace_channels.insert(p.id.clone(), channel);
        }

        let ids: Vec<String> = world.vehicles.iter().map(|v| v.id.clone()).collect();
        let roster: Vec<u32> = world.active_indices().collect();
        // Every vehicle's entries are built now, also for those not on the road yet (log-replay
        // agents that enter later); the lists take those on the road.
        let mut state_pool: Vec<_> = world.vehicles.iter().map(state_entry).collect();
        let mut tf_pool: Vec<_> = world.vehicles.iter().map(viewer::frame_transform).collect();
        let mut entity_pool: Vec<_> = world.vehicles.iter().map(viewer::scene_entity).collect();
        let mut states = pb::VehicleStates::default();
        let mut scene_msg = fg::SceneUpdate::default();
        let mut transforms = fg::FrameTransforms::default();
        reroster(&mut states.vehicles, &mut state_pool, &[], &roster);
        reroster(&mut transforms.transforms, &mut tf_pool, &[], &roster);
        reroster(&mut scene_msg.entities, &mut entity_pool, &[], &roster);
        Ok(Recorder {
            sink,
            channels: Channels {
                tf,
                scene,
                road,
                log,
                vehicles,
                decisions,
                collision,
                events,
            },
            trace_channels,
            options,
            dt_s: info.physics_dt_s,
            flush_every: (1.0 / info.physics_dt_s).round().max(1.0) as u64,
            buf: Vec::with_capacity(1 << 16),
            lists: ListEncoder::default(),
            states,
            transforms,
            roster,
            roster_version: world.roster_version,
            state_pool,
            tf_pool,
            entity_pool,
            collision: pb::CollisionPairs::default(),
            pending_decisions: Vec::new(),
            pending_vehicles: Vec::new(),
            decision_pool: Vec::new(),
            spare_pairs: Vec::new(),
            scene: scene_msg,
            road_msg: match world.network.as_deref() {
                Some(net) => viewer::network_scene(net),
                None => viewer::road_scene(&world.road),
            },
            ids,
        })
    }

    /// The sink, once the run is over.
    pub fn into_sink(self) -> S {
        self.sink
    }

    fn write(&mut self, channel: u16, log_time: u64, msg: &impl prost::Message) -> Result<(), RecordError> {
        // Encoded straight into the buffer the sink keeps, with one for the next message back.
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        msg.encode(&mut buf).map_err(|e| err(self.sink.path(), e))?;
        self.buf = self.sink.write_buffer(channel, log_time, buf)?;
        Ok(())
    }

    /// Write a message that is `head` and then `items` as its field `tag`, the last (see
    /// `log::encode`), encoded on `threads`.
    fn write_list<M: prost::Message + Sync>(
        &mut self,
        channel: u16,
        log_time: u64,
        threads: Threads,
        (head, tag, items): (&impl prost::Message, u32, &[M]),
    ) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        self.lists
            .encode(threads, head, tag, items, &mut buf)
            .map_err(|e| err(self.sink.path(), e))?;
        self.buf = self.sink.write_buffer(channel, log_time, buf)?;
        Ok(())
    }

    /// Record the world's state at `step`, with the pairs above the threshold.
    fn record_step(&mut self, frame: &Frame<'_>) -> Result<(), RecordError> {
        let Frame {
            step,
            world,
            pairs,
            max_icol,
            threads,
            ..
        } = *frame;
        let ns = step_to_ns(step, self.dt_s);
        let t = ns as f64 * 1e-9;
        let roster_changed = self.sync_roster(world);
        self.states.t = t;
        self.states.step = step;
        for (m, &vi) in self.states.vehicles.iter_mut().zip(&self.roster) {
            let v = &world.vehicles[vi as usize];
            m.lane = v.lane;
            m.target_lane = v.target_lane();
            m.x = v.state.x_m;
            m.y = v.state.y_m;
            m.heading = v.state.heading_rad;
            m.speed = v.state.speed_mps;
            m.lateral_speed = v.state.lateral_speed_mps;
            m.yaw_rate = v.state.yaw_rate_radps;
            m.accel = v.state.accel_mps2;
            m.steer = v.state.steer_rad;
            let progress = v.lane_change_progress(t);
            m.lane_change_active = progress.is_some();
            m.lane_change_progress = progress.unwrap_or(0.0);
            m.icol = v.icol;
            m.peak_icol = v.peak_icol;
        }
        // VehicleStates' `vehicles` is its field 3, the last.
        let head = pb::VehicleStates {
            t,
            step,
            vehicles: Vec::new(),
        };
        let list = std::mem::take(&mut self.states.vehicles);
        let r = self.write_list(self.channels.vehicles, ns, threads, (&head, 3, &list));
        self.states.vehicles = list;
        r?;

        self.fill_collision(t, step, max_icol, pairs);
        let collision = std::mem::take(&mut self.collision);
        let r = self.write(self.channels.collision, ns, &collision);
        self.collision = collision;
        r?;

        if step.is_multiple_of(self.options.viewer_every as u64) {
            let ts = viewer::stamp(ns);
            for (tf, &vi) in self.transforms.transforms.iter_mut().zip(&self.roster) {
                let v = &world.vehicles[vi as usize];
                tf.timestamp = Some(ts);
                tf.translation = Some(fg::Vector3 {
                    x: v.state.x_m,
                    y: v.state.y_m,
                    z: 0.0,
                });
                tf.rotation = Some(viewer::quaternion_z(v.state.heading_rad));
            }
            // FrameTransforms' only field, 1.
            let list = std::mem::take(&mut self.transforms.transforms);
            let head = fg::FrameTransforms::default();
            let r = self.write_list(self.channels.tf, ns, threads, (&head, 1, &list));
            self.transforms.transforms = list;
            r?;
        }
        // Once a simulated second (and at t = 0), so every seek position has a road.
        let per_second = (1.0 / self.dt_s).round().max(1.0) as u64;
        if step.is_multiple_of(per_second) || roster_changed {
            for e in &mut self.road_msg.entities {
                e.timestamp = Some(viewer::stamp(ns));
            }
            let road = std::mem::take(&mut self.road_msg);
            let r = self.write(self.channels.road, ns, &road);
            self.road_msg = road;
            r?;
            for e in &mut self.scene.entities {
                e.timestamp = Some(viewer::stamp(ns));
            }
            for d in &mut self.scene.deletions {
                d.timestamp = Some(viewer::stamp(ns));
            }
            let scene = std::mem::take(&mut self.scene);
            let r = self.write(self.channels.scene, ns, &scene);
            self.scene = scene;
            self.scene.deletions.clear();
            r?;
        }
        Ok(())
    }

    /// Follow vehicles entering and leaving (traffic runs): grow the per-vehicle tables, rebuild
    /// the lists for the vehicles on the road, and queue scene deletions for those that left.
    /// True when something changed.
    fn sync_roster(&mut self, world: &World) -> bool {
        if world.roster_version == self.roster_version && world.vehicles.len() == self.ids.len() {
            return false;
        }
        for v in &world.vehicles[self.ids.len()..] {
            self.ids.push(v.id.clone());
            self.state_pool.push(state_entry(v));
            self.tf_pool.push(viewer::frame_transform(v));
            self.entity_pool.push(viewer::scene_entity(v));
        }
        let new: Vec<u32> = world.active_indices().collect();
        for &gone in self.roster.iter().filter(|i| !new.contains(i)) {
            self.scene.deletions.push(fg::SceneEntityDeletion {
                timestamp: None,
                r#type: fg::scene_entity_deletion::Type::MatchingId as i32,
                id: vehicle_frame(&self.ids[gone as usize]),
            });
        }
        reroster(
            &mut self.states.vehicles,
            &mut self.state_pool,
            &self.roster,
            &new,
        );
        reroster(
            &mut self.transforms.transforms,
            &mut self.tf_pool,
            &self.roster,
            &new,
        );
        reroster(
            &mut self.scene.entities,
            &mut self.entity_pool,
            &self.roster,
            &new,
        );
        self.roster = new;
        self.roster_version = world.roster_version;
        true
    }

    /// Update the reused CollisionPairs message in place. Pair entries beyond this step's count
    /// move to a spare pool instead of being dropped, so their id strings keep their buffers and
    /// a steady run allocates nothing here.
    fn fill_collision(&mut self, t: f64, step: u64, max_icol: f64, pairs: &[PairRecord]) {
        let c = &mut self.collision;
        c.t = t;
        c.step = step;
        c.max_icol = max_icol;
        let mut n = 0;
        for p in pairs.iter().filter(|p| p.icol > self.options.icol_threshold) {
            if n == c.pairs.len() {
                c.pairs.push(self.spare_pairs.pop().unwrap_or_default());
            }
            let m = &mut c.pairs[n];
            m.a.clone_from(&self.ids[p.a as usize]);
            m.b.clone_from(&self.ids[p.b as usize]);
            m.icol = p.icol;
            m.d_col_v = p.d_col_v_m;
            m.d_col_u = p.d_col_u_m;
            m.contact = p.contact;
            n += 1;
        }
        while c.pairs.len() > n {
            if let Some(extra) = c.pairs.pop() {
                self.spare_pairs.push(extra);
            }
        }
    }

    /// Add one plugin instance's decisions of this tick, each with the observation it answered,
    /// to the tick's message (written by `finish_decisions`, one message per tick).
    fn add_decisions(
        &mut self,
        world: &World,
        vehicle_of: &[u32],
        observations: &[LpObservation],
        decisions: &[LpDecision],
    ) {
        if self.decision_pool.len() < world.vehicles.len() {
            self.decision_pool
                .resize_with(world.vehicles.len(), Default::default);
        }
        for (&vi, (o, d)) in vehicle_of.iter().zip(observations.iter().zip(decisions)) {
            let v = &world.vehicles[vi as usize];
            let mut m = std::mem::take(&mut self.decision_pool[vi as usize]);
            m.vehicle.clone_from(&v.id);
            m.plugin.clone_from(&v.label);
            m.target_lane = d.target_lane;
            m.long_mode = if d.long_mode == LP_LONG_SPEED {
                pb::decision::LongMode::Speed as i32
            } else {
                pb::decision::LongMode::Accel as i32
            };
            m.long_value = d.long_value;
            m.lane_change_duration = d.lane_change_duration_s;
            m.abort_lane_change = d.flags & LP_DECISION_ABORT_LANE_CHANGE != 0;
            let obs = m.observation.get_or_insert_with(Default::default);
            obs.lane = o.lane;
            obs.target_lane = o.target_lane;
            obs.lane_change_active = o.flags & LP_OBS_LANE_CHANGE_ACTIVE != 0;
            obs.returning = o.flags & LP_OBS_RETURNING != 0;
            obs.x = o.x_m;
            obs.y = o.y_m;
            obs.heading = o.heading_rad;
            obs.speed = o.speed_mps;
            obs.accel = o.accel_mps2;
            obs.q = o.disposition_q;
            obs.desired_speed = o.desired_speed_mps;
            obs.visibility = o.visibility_m;
            fill_neighbors(&mut obs.neighbors, &o.neighbors, &self.ids);
            fill_neighbors(&mut obs.merging, &o.merging, &self.ids);
            obs.road = world.network.is_some().then(|| road_view(o));
            self.pending_decisions.push(m);
            self.pending_vehicles.push(vi);
        }
    }

    /// Write the decision tick gathered by `add_decisions`, and give its entries back to the
    /// pool.
    fn finish_decisions(&mut self, step: u64) -> Result<(), RecordError> {
        let ns = step_to_ns(step, self.dt_s);
        let msg = pb::DecisionTick {
            t: ns as f64 * 1e-9,
            step,
            decisions: std::mem::take(&mut self.pending_decisions),
        };
        let r = self.write(self.channels.decisions, ns, &msg);
        self.pending_decisions = msg.decisions;
        for (m, vi) in self
            .pending_decisions
            .drain(..)
            .zip(self.pending_vehicles.drain(..))
        {
            self.decision_pool[vi as usize] = m;
        }
        r
    }

    /// Record the trace messages a plugin emitted at decision tick `step`, on its trace topic.
    fn record_traces<'m>(
        &mut self,
        step: u64,
        plugin_id: &str,
        messages: impl Iterator<Item = &'m [u8]>,
    ) -> Result<(), RecordError> {
        let Some(&channel) = self.trace_channels.get(plugin_id) else {
            return Ok(());
        };
        let ns = step_to_ns(step, self.dt_s);
        for m in messages {
            self.sink.write(channel, ns, m)?;
        }
        Ok(())
    }

    /// Record a vehicle event on both the machine-readable and the human topic.
    fn record_event(&mut self, e: &EventRecord) -> Result<(), RecordError> {
        let id = self.ids[e.vehicle as usize].clone();
        let other = e.other.map(|o| self.ids[o as usize].clone()).unwrap_or_default();
        let (level, text) = super::event_text::sentence(e, &id, &other);
        let nan = |x: Option<f64>| x.unwrap_or(f64::NAN);
        let msg = pb::Event {
            t: step_to_ns(e.step, self.dt_s) as f64 * 1e-9,
            step: e.step,
            kind: event_kind(e.kind) as i32,
            vehicle: id,
            other,
            from_lane: e.from_lane,
            to_lane: e.to_lane,
            icol: e.icol,
            text,
            merge: e.merge.map(|m| pb::Merge {
                lead_gap: nan(m.lead_gap_m),
                lag_gap: nan(m.lag_gap_m),
                lead_time_gap: nan(m.lead_time_gap_s),
                lag_time_gap: nan(m.lag_time_gap_s),
                s_from_start: nan(m.s_from_start_m),
                wait: nan(m.wait_s),
            }),
            ..Default::default()
        };
        self.write_event(msg, level)
    }

    /// Record the start of the run with a sentence for the viewer's log panel.
    fn record_run_note(&mut self, step: u64, kind: pb::event::Kind, text: String) -> Result<(), RecordError> {
        let msg = pb::Event {
            t: step_to_ns(step, self.dt_s) as f64 * 1e-9,
            step,
            kind: kind as i32,
            text,
            ..Default::default()
        };
        self.write_event(msg, fg::log::Level::Info)
    }

    fn write_event(&mut self, msg: pb::Event, level: fg::log::Level) -> Result<(), RecordError> {
        let ns = step_to_ns(msg.step, self.dt_s);
        self.write(self.channels.events, ns, &msg)?;
        self.write(self.channels.log, ns, &log_line(ns, level, msg.text))
    }
}

/// The run's last event, as `/laneplay/events` and `/log` carry it, and its log time.
fn end_messages(ending: &Ending<'_>, text: &str, dt_s: f64) -> (u64, pb::Event, fg::Log) {
    let ns = step_to_ns(ending.step, dt_s);
    let level = match ending.outcome {
        Outcome::Completed => fg::log::Level::Info,
        Outcome::Failed => fg::log::Level::Error,
        Outcome::Interrupted => fg::log::Level::Warning,
    };
    let event = pb::Event {
        t: ns as f64 * 1e-9,
        step: ending.step,
        kind: pb::event::Kind::RunEnd as i32,
        text: text.to_string(),
        outcome: ending.outcome.as_str().to_string(),
        ..Default::default()
    };
    (ns, event, log_line(ns, level, text.to_string()))
}

/// A sentence for the viewer's log panel.
fn log_line(ns: u64, level: fg::log::Level, message: String) -> fg::Log {
    fg::Log {
        timestamp: Some(viewer::stamp(ns)),
        level: level as i32,
        message,
        name: format::ENGINE.into(),
        file: String::new(),
        line: 0,
    }
}

/// The `laneplay.outcome` record.
fn outcome_record(ending: &Ending<'_>) -> BTreeMap<String, String> {
    use format::metadata::outcome as k;
    let mut m = BTreeMap::from([
        (k::OUTCOME.to_string(), ending.outcome.as_str().to_string()),
        (k::STEP.to_string(), ending.step.to_string()),
        (k::T_S.to_string(), ending.t_s.to_string()),
    ]);
    if let Some(r) = ending.reason {
        m.insert(k::REASON.to_string(), r.to_string());
    }
    m
}

impl<S: MessageSink> Observer for Recorder<S> {
    fn run_started(&mut self, text: &str) -> Result<(), ObserverError> {
        Ok(self.record_run_note(0, pb::event::Kind::RunStart, text.to_string())?)
    }

    fn decided(&mut self, world: &World, batch: &DecisionBatch<'_>) -> Result<(), ObserverError> {
        self.add_decisions(world, batch.vehicles, batch.observations, batch.decisions);
        Ok(self.record_traces(batch.step, batch.plugin_id, batch.traces.messages())?)
    }

    fn tick_decided(&mut self, step: u64) -> Result<(), ObserverError> {
        Ok(self.finish_decisions(step)?)
    }

    fn plugin_warned(&mut self, step: u64, vehicle: Option<&str>, text: &str) -> Result<(), ObserverError> {
        let msg = pb::Event {
            t: step_to_ns(step, self.dt_s) as f64 * 1e-9,
            step,
            kind: pb::event::Kind::PluginWarning as i32,
            vehicle: vehicle.unwrap_or_default().to_string(),
            text: text.to_string(),
            ..Default::default()
        };
        Ok(self.write_event(msg, fg::log::Level::Warning)?)
    }

    fn stepped(&mut self, frame: &Frame<'_>) -> Result<(), ObserverError> {
        self.record_step(frame)?;
        for e in frame.events {
            self.record_event(e)?;
        }
        // A chunk per simulated second, on a step schedule so the bytes stay deterministic: a
        // process that dies loses at most the last second of its log.
        if frame.step > 0 && frame.step.is_multiple_of(self.flush_every) {
            self.sink.flush()?;
        }
        Ok(())
    }

    fn run_ended(&mut self, ending: &Ending<'_>, text: &str) -> Result<(), ObserverError> {
        // Decisions of a tick that did not finish are dropped: the log holds whole steps.
        self.pending_decisions.clear();
        self.pending_vehicles.clear();
        let (ns, event, line) = end_messages(ending, text, self.dt_s);
        self.write(self.channels.events, ns, &event)?;
        self.write(self.channels.log, ns, &line)?;
        Ok(self
            .sink
            .metadata(format::metadata::OUTCOME, &outcome_record(ending))?)
    }

    /// Finish the log from the watchdog's thread: the run's last event and outcome at the last
    /// time written, then the summary and indexes.
    fn hang_handler(&mut self) -> Option<HangHandler> {
        let sink = self.sink.shared()?;
        let (events, log, dt_s) = (self.channels.events, self.channels.log, self.dt_s);
        Some(Arc::new(move |reason: &str| {
            let t_s = sink.last_log_time_ns() as f64 * 1e-9;
            let step = (t_s / dt_s).round() as u64;
            let ending = Ending {
                outcome: Outcome::Failed,
                reason: Some(reason),
                step,
                t_s,
            };
            let text = format!("run failed at {t_s:.2} s (step {step}): {reason}");
            let (ns, event, line) = end_messages(&ending, &text, dt_s);
            // Best effort: the process ends right after.
            let _ = sink.write(events, ns, &prost::Message::encode_to_vec(&event));
            let _ = sink.write(log, ns, &prost::Message::encode_to_vec(&line));
            let _ = sink.metadata(format::metadata::OUTCOME, &outcome_record(&ending));
            let _ = sink.finish();
        }))
    }

    fn finish(&mut self) -> Result<Option<PathBuf>, ObserverError> {
        Ok(self.sink.finish()?)
    }
}
