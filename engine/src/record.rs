//! The MCAP log: every physics step, streamed to disk with the `mcap` crate (zstd chunks, chunk
//! and message indexes, summary, statistics), so viewers seek instantly and `laneplay replay`
//! needs nothing else.
//!
//! Topics (all protobuf; each channel's schema is a FileDescriptorSet):
//! - `/tf`     foxglove.FrameTransforms: the pose of each vehicle's frame `vehicle/<id>` in
//!   `world`, every `viewer_every` steps.
//! - `/scene`   foxglove.SceneUpdate: vehicles as cubes coloured by plugin (hue) and
//!   disposition (darker = more aggressive), with id labels, frame-locked to their
//!   `vehicle/<id>` frames, so the viewer moves them with `/tf` and the entities themselves
//!   only need publishing once a simulated second (so a viewer that seeks anywhere has them).
//!   Sending whole entities every step instead doubled the cost of logging.
//! - `/road`    foxglove.SceneUpdate: road surface and lane lines, once a simulated second.
//! - `/log`     foxglove.Log: lane change start/end, near crash, crash, for people.
//! - `/laneplay/vehicles`   laneplay.VehicleStates: full state and controls, every step.
//! - `/laneplay/decisions`  laneplay.DecisionTick: each decision with its observation.
//! - `/laneplay/collision`  laneplay.CollisionPairs: pairs with I_col above the threshold.
//! - `/laneplay/events`     laneplay.Event: the same events as `/log`, machine-readable.
//!
//! Log time is simulation time (ns); nothing from the wall clock enters the file, and zstd runs
//! with a fixed worker count, so the same run gives the same bytes. The file is written as
//! `NAME.partial` and renamed on success: a failed run never leaves a log that looks complete.

use crate::clock::step_to_ns;
use crate::schema as pb;
use crate::world::World;
use crate::world::road::Road;
use foxglove::Encode;
use foxglove::messages as fg;
use laneplay_abi::ffi::{LP_LONG_SPEED, LP_OBS_LANE_CHANGE_ACTIVE, LpDecision, LpObservation};
use mcap::records::{MessageHeader, Metadata};
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
#[error("cannot write log {path}: {cause}")]
pub struct RecordError {
    pub path: PathBuf,
    pub cause: String,
}

/// What the log's metadata and attachment carry about the run.
#[derive(Debug, Clone)]
pub struct RunInfo {
    pub scenario_name: String,
    pub scenario_file_name: String,
    pub scenario_text: String,
    pub seed: u64,
    pub duration_s: f64,
    pub physics_dt_s: f64,
    pub decision_period_s: f64,
    /// (plugin id, version, sha256, path, abi "major.minor")
    pub plugins: Vec<PluginInfo>,
    /// The log the agents of a `--replay-agents` run came from.
    pub replay_agents: Option<crate::agents::ReplayAgentsInfo>,
}

#[derive(Debug, Clone)]
pub struct PluginInfo {
    /// The trace channel the plugin declares (ABI 1.1).
    pub trace: Option<crate::plugin::TraceSpec>,
    pub reference: String,
    pub id: String,
    pub version: String,
    pub sha256: String,
    pub file_name: String,
    pub abi: String,
}

/// Options from the scenario's `[record]` table.
#[derive(Debug, Clone, Copy)]
pub struct RecordOptions {
    pub viewer_every: u32,
    pub icol_threshold: f64,
}

/// A pair above the logging threshold this step.
#[derive(Debug, Clone, Copy)]
pub struct PairRecord {
    pub a: u32,
    pub b: u32,
    pub icol: f64,
    pub d_col_v_m: f64,
    pub d_col_u_m: f64,
    pub contact: bool,
}

/// An event the step produced, with vehicle indices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRecord {
    pub step: u64,
    pub kind: pb::event::Kind,
    pub vehicle: u32,
    pub other: Option<u32>,
    pub from_lane: u32,
    pub to_lane: u32,
    pub icol: f64,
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

/// Where the MCAP bytes go: the log file, or nowhere (a replay compares each message with the
/// recorded one as it is made, through a `Tap`, and needs no file).
enum Out {
    File(BufWriter<File>),
    Discard { pos: u64 },
}

impl Write for Out {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        match self {
            Out::File(f) => f.write(buf),
            Out::Discard { pos } => {
                *pos += buf.len() as u64;
                Ok(buf.len())
            }
        }
    }

    fn flush(&mut self) -> std::io::Result<()> {
        match self {
            Out::File(f) => f.flush(),
            Out::Discard { .. } => Ok(()),
        }
    }
}

impl Seek for Out {
    fn seek(&mut self, to: SeekFrom) -> std::io::Result<u64> {
        match self {
            Out::File(f) => f.seek(to),
            // Nothing is kept, so every position is the end.
            Out::Discard { pos } => {
                *pos = match to {
                    SeekFrom::Start(n) => n,
                    SeekFrom::Current(d) | SeekFrom::End(d) => pos.saturating_add_signed(d),
                };
                Ok(*pos)
            }
        }
    }
}

/// Gets every message as it is written: topic, log time (ns), encoded bytes.
pub type Tap = Box<dyn FnMut(&str, u64, &[u8]) + Send>;

pub struct Recorder {
    writer: mcap::Writer<Out>,
    /// Channel id -> topic, for the tap.
    topics: BTreeMap<u16, String>,
    tap: Option<Tap>,
    final_path: PathBuf,
    partial_path: PathBuf,
    channels: Channels,
    sequence: BTreeMap<u16, u32>,
    /// plugin id -> channel of its trace topic
    trace_channels: BTreeMap<String, u16>,
    options: RecordOptions,
    dt_s: f64,
    buf: Vec<u8>,
    // Messages built once and updated in place every step, so recording a step allocates
    // nothing per vehicle.
    states: pb::VehicleStates,
    transforms: fg::FrameTransforms,
    collision: pb::CollisionPairs,
    pending_decisions: Vec<pb::Decision>,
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

fn state_entry(v: &crate::world::Vehicle) -> pb::VehicleState {
    pb::VehicleState {
        id: v.id.clone(),
        q: v.disposition.q,
        plugin: v.label.clone(),
        length: v.params.length_m,
        width: v.params.width_m,
        ..Default::default()
    }
}

fn frame_transform(v: &crate::world::Vehicle) -> fg::FrameTransform {
    fg::FrameTransform {
        timestamp: Some(stamp(0)),
        parent_frame_id: "world".into(),
        child_frame_id: vehicle_frame(&v.id),
        translation: None,
        rotation: None,
    }
}

fn scene_entity(v: &crate::world::Vehicle) -> fg::SceneEntity {
    let color = vehicle_color(&v.label, v.disposition.q, v.is_prop());
    let mut label = if v.is_prop() {
        format!("{} (prop)", v.id)
    } else {
        format!(
            "{} {} q={}",
            v.id,
            v.label.rsplit('.').next().unwrap_or(&v.label),
            v.disposition.q
        )
    };
    if v.is_replayed() {
        // The viewer should tell the logged agents from the egos driving in this run.
        label.push_str(" [log]");
    }
    fg::SceneEntity {
        timestamp: Some(stamp(0)),
        frame_id: vehicle_frame(&v.id),
        id: vehicle_frame(&v.id),
        lifetime: None,
        frame_locked: true,
        metadata: vec![fg::KeyValuePair {
            key: "plugin".into(),
            value: v.label.clone(),
        }],
        arrows: vec![],
        cubes: vec![fg::CubePrimitive {
            pose: Some(pose(0.0, 0.0, VEHICLE_HEIGHT_M / 2.0, 0.0)),
            size: Some(fg::Vector3 {
                x: v.params.length_m,
                y: v.params.width_m,
                z: VEHICLE_HEIGHT_M,
            }),
            color: Some(color),
        }],
        spheres: vec![],
        cylinders: vec![],
        lines: vec![],
        triangles: vec![],
        texts: vec![fg::TextPrimitive {
            pose: Some(pose(0.0, 0.0, VEHICLE_HEIGHT_M + 1.0, 0.0)),
            billboard: true,
            font_size: 14.0,
            scale_invariant: true,
            color: Some(fg::Color {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            }),
            text: label,
        }],
        models: vec![],
    }
}

/// Move the entries of `list` (for `old` roster) back to `pool` and fill it for `new`.
fn reroster<T: Default>(list: &mut Vec<T>, pool: &mut [T], old: &[u32], new: &[u32]) {
    for (entry, &i) in list.drain(..).zip(old) {
        pool[i as usize] = entry;
    }
    list.extend(new.iter().map(|&i| std::mem::take(&mut pool[i as usize])));
}

fn err(path: &Path, e: impl std::fmt::Display) -> RecordError {
    RecordError {
        path: path.to_path_buf(),
        cause: e.to_string(),
    }
}

/// Timestamp of step `k` for foxglove messages.
fn stamp(ns: u64) -> fg::Timestamp {
    fg::Timestamp::new((ns / 1_000_000_000) as u32, (ns % 1_000_000_000) as u32)
}

/// Viewer colour: hue from the plugin label (stable hash), value from the disposition.
pub fn vehicle_color(label: &str, q: f64, is_prop: bool) -> fg::Color {
    if is_prop {
        return fg::Color {
            r: 0.6,
            g: 0.6,
            b: 0.6,
            a: 1.0,
        };
    }
    // FNV-1a: a fixed hash keeps colours identical across runs and machines.
    let mut h: u32 = 0x811c_9dc5;
    for b in label.bytes() {
        h = (h ^ b as u32).wrapping_mul(0x0100_0193);
    }
    let hue = (h % 360) as f64;
    let value = 1.0 - 0.5 * q.clamp(0.0, 1.0);
    let (r, g, b) = hsv_to_rgb(hue, 0.75, value);
    fg::Color { r, g, b, a: 1.0 }
}

fn hsv_to_rgb(h: f64, s: f64, v: f64) -> (f64, f64, f64) {
    let c = v * s;
    let hp = h / 60.0;
    let x = c * (1.0 - (hp % 2.0 - 1.0).abs());
    let (r, g, b) = match hp as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    (r + m, g + m, b + m)
}

fn quaternion_z(yaw: f64) -> fg::Quaternion {
    let (s, c) = (yaw / 2.0).sin_cos();
    fg::Quaternion {
        x: 0.0,
        y: 0.0,
        z: s,
        w: c,
    }
}

fn pose(x: f64, y: f64, z: f64, yaw: f64) -> fg::Pose {
    fg::Pose {
        position: Some(fg::Vector3 { x, y, z }),
        orientation: Some(quaternion_z(yaw)),
    }
}

const VEHICLE_HEIGHT_M: f64 = 1.5;

/// The viewer frame a vehicle's entity is locked to.
pub fn vehicle_frame(id: &str) -> String {
    format!("vehicle/{id}")
}

fn road_scene(road: &Road) -> fg::SceneUpdate {
    let lane_line = |y: f64, dashed: bool| -> fg::LinePrimitive {
        let mut points = Vec::new();
        if dashed {
            // 3 m dashes every 12 m, the usual highway pattern.
            let mut x = 0.0;
            while x < road.length_m {
                points.push(fg::Point3 { x, y, z: 0.02 });
                points.push(fg::Point3 {
                    x: (x + 3.0).min(road.length_m),
                    y,
                    z: 0.02,
                });
                x += 12.0;
            }
        } else {
            points.push(fg::Point3 { x: 0.0, y, z: 0.02 });
            points.push(fg::Point3 {
                x: road.length_m,
                y,
                z: 0.02,
            });
        }
        fg::LinePrimitive {
            r#type: fg::line_primitive::Type::LineList as i32,
            pose: Some(pose(0.0, 0.0, 0.0, 0.0)),
            thickness: 0.15,
            scale_invariant: false,
            points,
            color: Some(fg::Color {
                r: 1.0,
                g: 1.0,
                b: 1.0,
                a: 1.0,
            }),
            colors: vec![],
            indices: vec![],
        }
    };
    let mut lines = Vec::new();
    for k in 0..=road.lanes {
        let edge = k == 0 || k == road.lanes;
        lines.push(lane_line(road.boundary_y(k), !edge));
    }
    let width = road.lanes as f64 * road.lane_width_m;
    let surface = fg::CubePrimitive {
        pose: Some(pose(
            road.length_m / 2.0,
            (road.left_edge_y() + road.right_edge_y()) / 2.0,
            -0.05,
            0.0,
        )),
        size: Some(fg::Vector3 {
            x: road.length_m,
            y: width,
            z: 0.1,
        }),
        color: Some(fg::Color {
            r: 0.22,
            g: 0.22,
            b: 0.24,
            a: 1.0,
        }),
    };
    fg::SceneUpdate {
        deletions: vec![],
        entities: vec![fg::SceneEntity {
            timestamp: Some(stamp(0)),
            frame_id: "world".into(),
            id: "road".into(),
            lifetime: None,
            frame_locked: false,
            metadata: vec![],
            arrows: vec![],
            cubes: vec![surface],
            spheres: vec![],
            cylinders: vec![],
            lines,
            triangles: vec![],
            texts: vec![],
            models: vec![],
        }],
    }
}

impl Recorder {
    /// Open `path` (as `path.partial`) and write the header, channels, metadata and the
    /// scenario attachment.
    pub fn create(
        path: &Path,
        info: &RunInfo,
        options: RecordOptions,
        world: &World,
    ) -> Result<Recorder, RecordError> {
        let partial_path = {
            let mut p = path.as_os_str().to_owned();
            p.push(".partial");
            PathBuf::from(p)
        };
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|e| err(path, e))?;
        }
        let file = File::create(&partial_path).map_err(|e| err(path, e))?;
        let writer = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .compression_level(1)
            // A fixed worker count keeps the compressed bytes identical on every machine.
            .compression_threads(1)
            .chunk_size(Some(4 * 1024 * 1024))
            .library(format!("laneplay {}", env!("CARGO_PKG_VERSION")))
            .create(Out::File(BufWriter::with_capacity(1 << 20, file)))
            .map_err(|e| err(path, e))?;
        Self::with_writer(writer, path, partial_path, info, options, world, None)
    }

    /// A recorder that writes no file and hands every message to `tap` as it is made (what
    /// `laneplay replay` compares with the recorded log). Messages are built exactly as for a
    /// file, so they are the bytes a logged run would have written.
    pub fn tapped(
        info: &RunInfo,
        options: RecordOptions,
        world: &World,
        tap: Tap,
    ) -> Result<Recorder, RecordError> {
        let name = Path::new("<replay>");
        // Only the header records (schemas, channels) go through the writer, to number the
        // channels as a file would.
        let writer = mcap::WriteOptions::new()
            .use_chunks(false)
            .create(Out::Discard { pos: 0 })
            .map_err(|e| err(name, e))?;
        Self::with_writer(writer, name, PathBuf::new(), info, options, world, Some(tap))
    }

    fn with_writer(
        mut writer: mcap::Writer<Out>,
        path: &Path,
        partial_path: PathBuf,
        info: &RunInfo,
        options: RecordOptions,
        world: &World,
        tap: Option<Tap>,
    ) -> Result<Recorder, RecordError> {
        // Metadata and attachments live outside chunks; writing them first keeps the first chunk
        // from holding only schema and channel records, which has no message index (Foxglove
        // refuses such a chunk).
        let mut meta = BTreeMap::new();
        meta.insert("engine".to_string(), "laneplay".to_string());
        meta.insert(
            "engine_version".to_string(),
            env!("CARGO_PKG_VERSION").to_string(),
        );
        meta.insert("log_format".to_string(), crate::replay::LOG_FORMAT.to_string());
        meta.insert("scenario".to_string(), info.scenario_name.clone());
        meta.insert("scenario_file".to_string(), info.scenario_file_name.clone());
        meta.insert("seed".to_string(), info.seed.to_string());
        meta.insert("duration_s".to_string(), info.duration_s.to_string());
        meta.insert("physics_dt_s".to_string(), info.physics_dt_s.to_string());
        meta.insert(
            "decision_period_s".to_string(),
            info.decision_period_s.to_string(),
        );
        meta.insert("vehicles".to_string(), world.vehicles.len().to_string());
        meta.insert("plugins".to_string(), info.plugins.len().to_string());
        writer
            .write_metadata(&Metadata {
                name: "laneplay".into(),
                metadata: meta,
            })
            .map_err(|e| err(path, e))?;
        for (i, p) in info.plugins.iter().enumerate() {
            let mut m = BTreeMap::new();
            m.insert("reference".to_string(), p.reference.clone());
            m.insert("id".to_string(), p.id.clone());
            m.insert("version".to_string(), p.version.clone());
            m.insert("sha256".to_string(), p.sha256.clone());
            m.insert("file".to_string(), p.file_name.clone());
            m.insert("abi".to_string(), p.abi.clone());
            writer
                .write_metadata(&Metadata {
                    name: format!("laneplay.plugin.{i}"),
                    metadata: m,
                })
                .map_err(|e| err(path, e))?;
        }
        if let Some(a) = &info.replay_agents {
            let m = BTreeMap::from([
                ("log".to_string(), a.log.clone()),
                ("sha256".to_string(), a.sha256.clone()),
                ("egos".to_string(), a.egos.join(",")),
            ]);
            writer
                .write_metadata(&Metadata {
                    name: "laneplay.replay_agents".into(),
                    metadata: m,
                })
                .map_err(|e| err(path, e))?;
        }
        writer
            .attach(&mcap::Attachment {
                log_time: 0,
                create_time: 0,
                name: info.scenario_file_name.clone(),
                media_type: "application/toml".into(),
                data: Cow::Borrowed(info.scenario_text.as_bytes()),
            })
            .map_err(|e| err(path, e))?;

        let fg_channel = |writer: &mut mcap::Writer<_>, topic: &str, schema: foxglove::Schema| {
            let sid = writer.add_schema(&schema.name, &schema.encoding, &schema.data)?;
            writer.add_channel(sid, topic, "protobuf", &BTreeMap::new())
        };
        let scene_schema = fg::SceneUpdate::get_schema().expect("foxglove ships the SceneUpdate schema");
        let log_schema = fg::Log::get_schema().expect("foxglove ships the Log schema");
        let tf_schema = fg::FrameTransforms::get_schema().expect("foxglove ships the FrameTransforms schema");
        let tf = fg_channel(&mut writer, "/tf", tf_schema).map_err(|e| err(path, e))?;
        let scene = fg_channel(&mut writer, "/scene", scene_schema.clone()).map_err(|e| err(path, e))?;
        let road_ch = fg_channel(&mut writer, "/road", scene_schema).map_err(|e| err(path, e))?;
        let log = fg_channel(&mut writer, "/log", log_schema).map_err(|e| err(path, e))?;
        let own = |writer: &mut mcap::Writer<_>, topic: &str, name: &str| {
            let sid = writer.add_schema(name, "protobuf", pb::DESCRIPTOR_SET)?;
            writer.add_channel(sid, topic, "protobuf", &BTreeMap::new())
        };
        let vehicles =
            own(&mut writer, "/laneplay/vehicles", "laneplay.VehicleStates").map_err(|e| err(path, e))?;
        let decisions =
            own(&mut writer, "/laneplay/decisions", "laneplay.DecisionTick").map_err(|e| err(path, e))?;
        let collision =
            own(&mut writer, "/laneplay/collision", "laneplay.CollisionPairs").map_err(|e| err(path, e))?;
        let events = own(&mut writer, "/laneplay/events", "laneplay.Event").map_err(|e| err(path, e))?;

        let mut trace_channels = BTreeMap::new();
        let mut trace_topics: BTreeMap<String, String> = BTreeMap::new();
        for p in &info.plugins {
            let Some(t) = &p.trace else { continue };
            if trace_channels.contains_key(&p.id) {
                continue;
            }
            if let Some(other) = trace_topics.get(&t.topic) {
                return Err(err(
                    path,
                    format!(
                        "plugins {other} and {} both declare the trace topic {}; give one of them another topic",
                        p.id, t.topic
                    ),
                ));
            }
            let sid = writer
                .add_schema(&t.schema_name, &t.schema_encoding, &t.schema)
                .map_err(|e| err(path, e))?;
            let cid = writer
                .add_channel(sid, &t.topic, &t.message_encoding, &BTreeMap::new())
                .map_err(|e| err(path, e))?;
            trace_topics.insert(t.topic.clone(), p.id.clone());
            trace_channels.insert(p.id.clone(), cid);
        }

        let ids: Vec<String> = world.vehicles.iter().map(|v| v.id.clone()).collect();
        let roster: Vec<u32> = world.active_indices().collect();
        // Every vehicle's entries are built now, also for those not on the road yet (log-replay
        // agents that enter later); the lists take those on the road.
        let mut state_pool: Vec<_> = world.vehicles.iter().map(state_entry).collect();
        let mut tf_pool: Vec<_> = world.vehicles.iter().map(frame_transform).collect();
        let mut entity_pool: Vec<_> = world.vehicles.iter().map(scene_entity).collect();
        let mut states = pb::VehicleStates {
            t: 0.0,
            step: 0,
            vehicles: Vec::new(),
        };
        let mut scene_msg = fg::SceneUpdate {
            deletions: vec![],
            entities: Vec::new(),
        };
        let mut transforms = fg::FrameTransforms {
            transforms: Vec::new(),
        };
        reroster(&mut states.vehicles, &mut state_pool, &[], &roster);
        reroster(&mut transforms.transforms, &mut tf_pool, &[], &roster);
        reroster(&mut scene_msg.entities, &mut entity_pool, &[], &roster);
        let mut topics: BTreeMap<u16, String> = [
            (tf, "/tf"),
            (scene, "/scene"),
            (road_ch, "/road"),
            (log, "/log"),
            (vehicles, "/laneplay/vehicles"),
            (decisions, "/laneplay/decisions"),
            (collision, "/laneplay/collision"),
            (events, "/laneplay/events"),
        ]
        .into_iter()
        .map(|(c, t)| (c, t.to_string()))
        .collect();
        for (topic, plugin) in &trace_topics {
            if let Some(&c) = trace_channels.get(plugin) {
                topics.insert(c, topic.clone());
            }
        }
        Ok(Recorder {
            writer,
            topics,
            tap,
            final_path: path.to_path_buf(),
            partial_path,
            channels: Channels {
                tf,
                scene,
                road: road_ch,
                log,
                vehicles,
                decisions,
                collision,
                events,
            },
            sequence: BTreeMap::new(),
            trace_channels,
            options,
            dt_s: info.physics_dt_s,
            buf: Vec::with_capacity(1 << 16),
            states,
            transforms,
            roster,
            roster_version: world.roster_version,
            state_pool,
            tf_pool,
            entity_pool,
            collision: pb::CollisionPairs::default(),
            pending_decisions: Vec::new(),
            spare_pairs: Vec::new(),
            scene: scene_msg,
            road_msg: road_scene(&world.road),
            ids,
        })
    }

    fn write(&mut self, channel: u16, log_time: u64, msg: &impl prost::Message) -> Result<(), RecordError> {
        let mut buf = std::mem::take(&mut self.buf);
        buf.clear();
        let r = match msg.encode(&mut buf) {
            Ok(()) => self.put(channel, log_time, &buf),
            Err(e) => Err(err(&self.final_path, e)),
        };
        self.buf = buf;
        r
    }

    /// One encoded message on `channel`: to the tap of a tapped recorder (which keeps nothing),
    /// else numbered and into the file.
    fn put(&mut self, channel: u16, log_time: u64, data: &[u8]) -> Result<(), RecordError> {
        if let Some(tap) = &mut self.tap {
            tap(&self.topics[&channel], log_time, data);
            return Ok(());
        }
        let seq = self.sequence.entry(channel).or_insert(0);
        *seq += 1;
        let header = MessageHeader {
            channel_id: channel,
            sequence: *seq,
            log_time,
            publish_time: log_time,
        };
        self.writer
            .write_to_known_channel(&header, data)
            .map_err(|e| err(&self.final_path, e))
    }

    /// Record the world's state at `step`, with the pairs above the threshold.
    pub fn record_step(
        &mut self,
        step: u64,
        world: &World,
        pairs: &[PairRecord],
        max_icol: f64,
    ) -> Result<(), RecordError> {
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
        let states = std::mem::take(&mut self.states);
        let r = self.write(self.channels.vehicles, ns, &states);
        self.states = states;
        r?;

        self.fill_collision(t, step, max_icol, pairs);
        let collision = std::mem::take(&mut self.collision);
        let r = self.write(self.channels.collision, ns, &collision);
        self.collision = collision;
        r?;

        if step.is_multiple_of(self.options.viewer_every as u64) {
            let ts = stamp(ns);
            for (tf, &vi) in self.transforms.transforms.iter_mut().zip(&self.roster) {
                let v = &world.vehicles[vi as usize];
                tf.timestamp = Some(ts);
                tf.translation = Some(fg::Vector3 {
                    x: v.state.x_m,
                    y: v.state.y_m,
                    z: 0.0,
                });
                tf.rotation = Some(quaternion_z(v.state.heading_rad));
            }
            let transforms = std::mem::take(&mut self.transforms);
            let r = self.write(self.channels.tf, ns, &transforms);
            self.transforms = transforms;
            r?;
        }
        // Once a simulated second (and at t = 0), so every seek position has a road.
        let per_second = (1.0 / self.dt_s).round().max(1.0) as u64;
        if step.is_multiple_of(per_second) || roster_changed {
            for e in &mut self.road_msg.entities {
                e.timestamp = Some(stamp(ns));
            }
            let road = std::mem::take(&mut self.road_msg);
            let r = self.write(self.channels.road, ns, &road);
            self.road_msg = road;
            r?;
            for e in &mut self.scene.entities {
                e.timestamp = Some(stamp(ns));
            }
            for d in &mut self.scene.deletions {
                d.timestamp = Some(stamp(ns));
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
            self.tf_pool.push(frame_transform(v));
            self.entity_pool.push(scene_entity(v));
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
            m.a.clear();
            m.a.push_str(&self.ids[p.a as usize]);
            m.b.clear();
            m.b.push_str(&self.ids[p.b as usize]);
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
    pub fn add_decisions(
        &mut self,
        world: &World,
        vehicle_of: &[u32],
        observations: &[LpObservation],
        decisions: &[LpDecision],
    ) {
        let ids = &self.ids;
        self.pending_decisions
            .extend(
                vehicle_of
                    .iter()
                    .zip(observations.iter().zip(decisions))
                    .map(|(&vi, (o, d))| {
                        let v = &world.vehicles[vi as usize];
                        pb::Decision {
                            vehicle: v.id.clone(),
                            plugin: v.label.clone(),
                            target_lane: d.target_lane,
                            long_mode: if d.long_mode == LP_LONG_SPEED {
                                pb::decision::LongMode::Speed as i32
                            } else {
                                pb::decision::LongMode::Accel as i32
                            },
                            long_value: d.long_value,
                            lane_change_duration: d.lane_change_duration_s,
                            observation: Some(pb::Observation {
                                lane: o.lane,
                                target_lane: o.target_lane,
                                lane_change_active: o.flags & LP_OBS_LANE_CHANGE_ACTIVE != 0,
                                x: o.x_m,
                                y: o.y_m,
                                heading: o.heading_rad,
                                speed: o.speed_mps,
                                accel: o.accel_mps2,
                                q: o.disposition_q,
                                desired_speed: o.desired_speed_mps,
                                visibility: o.visibility_m,
                                neighbors: o
                                    .neighbors
                                    .iter()
                                    .enumerate()
                                    .filter(|(_, n)| n.is_present())
                                    .map(|(slot, n)| pb::Neighbor {
                                        slot: slot as i32,
                                        vehicle: ids.get(n.vehicle_id as usize).cloned().unwrap_or_default(),
                                        lane: n.lane,
                                        gap: n.gap_m,
                                        rel_x: n.rel_x_m,
                                        rel_y: n.rel_y_m,
                                        speed: n.speed_mps,
                                        accel: n.accel_mps2,
                                    })
                                    .collect(),
                            }),
                        }
                    }),
            );
    }

    /// Write the decision tick gathered by `add_decisions`.
    pub fn finish_decisions(&mut self, step: u64) -> Result<(), RecordError> {
        let ns = step_to_ns(step, self.dt_s);
        let msg = pb::DecisionTick {
            t: ns as f64 * 1e-9,
            step,
            decisions: std::mem::take(&mut self.pending_decisions),
        };
        let r = self.write(self.channels.decisions, ns, &msg);
        self.pending_decisions = msg.decisions;
        self.pending_decisions.clear();
        r
    }

    /// Record the trace messages a plugin emitted at decision tick `step`, on its trace topic.
    pub fn record_traces<'m>(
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
            self.put(channel, ns, m)?;
        }
        Ok(())
    }

    /// Record a vehicle event on both the machine-readable and the human topic.
    pub fn record_event(&mut self, e: &EventRecord) -> Result<(), RecordError> {
        use pb::event::Kind;
        let id = self.ids[e.vehicle as usize].clone();
        let other = e.other.map(|o| self.ids[o as usize].clone()).unwrap_or_default();
        let (level, text) = match e.kind {
            Kind::LaneChangeStart => (
                fg::log::Level::Info,
                format!("{id}: lane change {} -> {} started", e.from_lane, e.to_lane),
            ),
            Kind::LaneChangeEnd => (
                fg::log::Level::Info,
                format!("{id}: lane change {} -> {} completed", e.from_lane, e.to_lane),
            ),
            Kind::NearCrash => (
                fg::log::Level::Warning,
                format!("near crash: {id} and {other}, I_col {:.3}", e.icol),
            ),
            Kind::Crash => (
                fg::log::Level::Error,
                format!("crash: {id} and {other} in contact"),
            ),
            Kind::VehicleEnter => (
                fg::log::Level::Info,
                format!("{id} entered in lane {}", e.to_lane),
            ),
            Kind::VehicleExit => (fg::log::Level::Info, format!("{id} left the road")),
            Kind::RunStart | Kind::RunEnd | Kind::Unspecified => (fg::log::Level::Info, String::new()),
        };
        let msg = pb::Event {
            t: step_to_ns(e.step, self.dt_s) as f64 * 1e-9,
            step: e.step,
            kind: e.kind as i32,
            vehicle: id,
            other,
            from_lane: e.from_lane,
            to_lane: e.to_lane,
            icol: e.icol,
            text,
        };
        self.write_event(msg, level)
    }

    /// Record the start or end of the run with a sentence for the viewer's log panel.
    pub fn record_run_note(
        &mut self,
        step: u64,
        kind: pb::event::Kind,
        text: String,
    ) -> Result<(), RecordError> {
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
        let log = fg::Log {
            timestamp: Some(stamp(ns)),
            level: level as i32,
            message: msg.text,
            name: "laneplay".into(),
            file: String::new(),
            line: 0,
        };
        self.write(self.channels.log, ns, &log)
    }

    /// Write the summary and indexes, then move the file into place; its path (None for a
    /// tapped recorder, which writes no file).
    pub fn finish(mut self) -> Result<Option<PathBuf>, RecordError> {
        self.writer.finish().map_err(|e| err(&self.final_path, e))?;
        let Out::File(inner) = self.writer.into_inner() else {
            return Ok(None);
        };
        let file = inner.into_inner().map_err(|e| err(&self.final_path, e.error()))?;
        file.sync_all().map_err(|e| err(&self.final_path, e))?;
        std::fs::rename(&self.partial_path, &self.final_path).map_err(|e| err(&self.final_path, e))?;
        Ok(Some(self.final_path))
    }

    /// Remove the partial file of a run that failed.
    pub fn abandon(self) {
        let partial = self.partial_path.clone();
        drop(self);
        if !partial.as_os_str().is_empty() {
            let _ = std::fs::remove_file(partial);
        }
    }
}
