//! `laneplay diff A.mcap B.mcap` and `laneplay replay LOG.mcap`: the engine is deterministic, so
//! a log is a test case. `diff` says where two runs part ways (the first field that differs,
//! with its time, step, topic and vehicle), and `replay` re-runs a log from what it carries (the
//! scenario attachment, the seed and duration, the plugins by sha256) and diffs the new run
//! against it: an unchanged engine and unchanged plugins must give no divergence, and a changed
//! one shows where its behaviour first moved.
//!
//! Messages are compared per topic in stored order, the i-th of A against the i-th of B. Our
//! own topics are decoded and compared field by field (so the report can name the field);
//! every other topic (foxglove's, plugin traces) is compared as bytes.

use crate::schema as pb;
use prost::Message as _;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Every failure of `diff` or `replay`, as one sentence saying what, where and what to do.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ReplayError(pub String);

fn fail<T>(message: impl Into<String>) -> Result<T, ReplayError> {
    Err(ReplayError(message.into()))
}

/// `--tolerance X`: an absolute tolerance on float fields, a finite number >= 0.
pub fn parse_tolerance(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("expected a finite number >= 0 (e.g. 1e-9), got `{s}`")),
    }
}

/// One message: log time (ns) and its bytes.
#[derive(Debug, Clone)]
pub struct Msg {
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// A message borrowed: what the comparison reads.
#[derive(Debug, Clone, Copy)]
pub struct MsgView<'a> {
    pub log_time: u64,
    pub data: &'a [u8],
}

impl Msg {
    pub fn view(&self) -> MsgView<'_> {
        MsgView {
            log_time: self.log_time,
            data: &self.data,
        }
    }
}

/// What a log's summary section leads to: its metadata records and attachments (the messages
/// are streamed, never held).
#[derive(Debug, Clone, Default)]
pub struct Log {
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// (name, media type, data)
    pub attachments: Vec<(String, String, Vec<u8>)>,
}

/// A log's bytes, refusing a file that is missing or not MCAP.
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, ReplayError> {
    let p = path.display();
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(e) => return fail(format!("cannot read {p}: {e}")),
    };
    if !bytes.starts_with(mcap::MAGIC) {
        return fail(format!(
            "{p} is not an MCAP file (it does not start with the MCAP magic bytes)\n  help: give a log written by `laneplay run`"
        ));
    }
    Ok(bytes)
}

/// How much of a log that ends early could be read.
fn incomplete(path: &Path, cause: &str, count: u64, last_ns: u64) -> ReplayError {
    ReplayError(format!(
        "{} is not a complete MCAP file ({cause}): {count} messages up to t = {:.3} s could be read\n  help: a log that is still being written is named *.mcap.partial; a truncated log can be recovered with `mcap recover` from the MCAP CLI",
        path.display(),
        last_ns as f64 * 1e-9
    ))
}

/// The metadata records and attachments, from the summary section (Err: why it cannot be read).
fn read_summary(bytes: &[u8], log: &mut Log) -> Result<(), String> {
    let summary = match mcap::Summary::read(bytes) {
        Ok(Some(s)) => s,
        Ok(None) => return Err("it has no summary section".into()),
        Err(e) => return Err(e.to_string()),
    };
    for idx in &summary.metadata_indexes {
        let m = mcap::read::metadata(bytes, idx).map_err(|e| format!("metadata record {}: {e}", idx.name))?;
        log.metadata.insert(m.name, m.metadata);
    }
    for idx in &summary.attachment_indexes {
        let a = mcap::read::attachment(bytes, idx).map_err(|e| format!("attachment {}: {e}", idx.name))?;
        log.attachments.push((a.name, a.media_type, a.data.into_owned()));
    }
    Ok(())
}

/// A log's metadata and attachments (its summary section), without its messages; when the
/// summary cannot be read, the error that says how much of the file could be.
pub fn read_head(bytes: &[u8], path: &Path) -> Result<Log, ReplayError> {
    let mut head = Log::default();
    if read_summary(bytes, &mut head).is_ok() {
        return Ok(head);
    }
    // The scan reads past every message it can and says where the file gave out.
    scan_log(bytes, path, |_, _, _| Ok(()))?;
    fail(format!("{}: its summary section cannot be read", path.display()))
}

impl Log {
    /// The scenario file the run attached (an application/toml attachment): name and bytes.
    pub fn scenario_attachment(&self) -> Option<(&str, &[u8])> {
        self.attachments
            .iter()
            .find(|(_, media, _)| media == "application/toml")
            .map(|(name, _, data)| (name.as_str(), data.as_slice()))
    }
}

/// A number from a log's `laneplay` metadata record, naming the log and the key when it is
/// missing or is not a number.
pub fn metadata_number<T: std::str::FromStr>(
    meta: &BTreeMap<String, String>,
    key: &str,
    path: &Path,
) -> Result<T, ReplayError>
where
    T::Err: std::fmt::Display,
{
    let p = path.display();
    let Some(text) = meta.get(key) else {
        return fail(format!("{p}: the `laneplay` metadata record has no `{key}`"));
    };
    text.parse()
        .map_err(|e| ReplayError(format!("{p}: metadata {key}: {e}")))
}

/// Hand every message of the log `bytes` (read from `path`) to `each` in file order, then
/// return its metadata and attachments. A file that ends early or is
/// damaged is refused saying how much could be read; an error from `each` stops the scan.
pub fn scan_log(
    bytes: &[u8],
    path: &Path,
    mut each: impl FnMut(&str, u64, &[u8]) -> Result<(), ReplayError>,
) -> Result<Log, ReplayError> {
    let (mut count, mut last_ns) = (0u64, 0u64);
    let mut stream_error = None;
    match mcap::MessageStream::new(bytes) {
        Ok(stream) => {
            for m in stream {
                match m {
                    Ok(m) => {
                        count += 1;
                        last_ns = last_ns.max(m.log_time);
                        each(&m.channel.topic, m.log_time, &m.data)?;
                    }
                    Err(e) => {
                        stream_error = Some(e.to_string());
                        break;
                    }
                }
            }
        }
        Err(e) => stream_error = Some(e.to_string()),
    }
    if let Some(cause) = stream_error {
        return Err(incomplete(path, &cause, count, last_ns));
    }
    let mut log = Log::default();
    read_summary(bytes, &mut log).map_err(|cause| incomplete(path, &cause, count, last_ns))?;
    Ok(log)
}

#[derive(Debug, Clone, PartialEq)]
enum Val {
    F(f64),
    U(u64),
    I(i64),
    B(bool),
    S(String),
}

impl std::fmt::Display for Val {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            // `{:?}` prints the shortest text that reads back as the same f64, so two values
            // that differ in the last bit never print alike.
            Val::F(x) => write!(f, "{x:?}"),
            Val::U(x) => write!(f, "{x}"),
            Val::I(x) => write!(f, "{x}"),
            Val::B(x) => write!(f, "{x}"),
            Val::S(x) => write!(f, "{x:?}"),
        }
    }
}

fn same(a: &Val, b: &Val, tolerance: f64) -> bool {
    match (a, b) {
        (Val::F(x), Val::F(y)) => x == y || (x.is_nan() && y.is_nan()) || (x - y).abs() <= tolerance,
        _ => a == b,
    }
}

struct Field {
    path: String,
    vehicle: Option<String>,
    val: Val,
}

/// A decoded message as a flat list of (path, value), in a fixed order. A repeated field gives
/// its length before its elements and an optional one its presence before its fields, so while
/// the values agree the paths of A and B stay aligned and a plain walk finds the first difference.
#[derive(Default)]
struct Flat {
    step: Option<u64>,
    fields: Vec<Field>,
    prefix: String,
    vehicle: Option<String>,
}

impl Flat {
    fn put(&mut self, name: &str, val: Val) {
        self.fields.push(Field {
            path: format!("{}{name}", self.prefix),
            vehicle: self.vehicle.clone(),
            val,
        });
    }
    fn f(&mut self, name: &str, v: f64) {
        self.put(name, Val::F(v));
    }
    fn u(&mut self, name: &str, v: u64) {
        self.put(name, Val::U(v));
    }
    fn i(&mut self, name: &str, v: i64) {
        self.put(name, Val::I(v));
    }
    fn b(&mut self, name: &str, v: bool) {
        self.put(name, Val::B(v));
    }
    fn s(&mut self, name: &str, v: &str) {
        self.put(name, Val::S(v.to_string()));
    }
    /// `name[i](label).field` for each item; `is_vehicle` makes the label the vehicle reported.
    fn list<T>(
        &mut self,
        name: &str,
        items: &[T],
        label: impl Fn(&T) -> String,
        is_vehicle: bool,
        mut each: impl FnMut(&mut Flat, &T),
    ) {
        self.u(&format!("{name}.len"), items.len() as u64);
        for (i, item) in items.iter().enumerate() {
            let l = label(item);
            let saved = (self.prefix.clone(), self.vehicle.clone());
            self.prefix = format!("{}{name}[{i}]({l}).", saved.0);
            if is_vehicle {
                self.vehicle = Some(l);
            }
            each(self, item);
            (self.prefix, self.vehicle) = saved;
        }
    }
    fn nested<T>(&mut self, name: &str, item: Option<&T>, each: impl FnOnce(&mut Flat, &T)) {
        self.b(&format!("{name}.present"), item.is_some());
        if let Some(item) = item {
            let saved = self.prefix.clone();
            self.prefix = format!("{saved}{name}.");
            each(self, item);
            self.prefix = saved;
        }
    }
}

fn flat_vehicles(m: &pb::VehicleStates) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.list(
        "vehicles",
        &m.vehicles,
        |v| v.id.clone(),
        true,
        |f, v| {
            f.s("id", &v.id);
            f.u("lane", v.lane.into());
            f.u("target_lane", v.target_lane.into());
            f.f("x", v.x);
            f.f("y", v.y);
            f.f("heading", v.heading);
            f.f("speed", v.speed);
            f.f("lateral_speed", v.lateral_speed);
            f.f("yaw_rate", v.yaw_rate);
            f.f("accel", v.accel);
            f.f("steer", v.steer);
            f.f("q", v.q);
            f.b("lane_change_active", v.lane_change_active);
            f.f("lane_change_progress", v.lane_change_progress);
            f.f("icol", v.icol);
            f.f("peak_icol", v.peak_icol);
            f.s("plugin", &v.plugin);
            f.f("length", v.length);
            f.f("width", v.width);
        },
    );
    f
}

fn flat_decisions(m: &pb::DecisionTick) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.list(
        "decisions",
        &m.decisions,
        |d| d.vehicle.clone(),
        true,
        |f, d| {
            f.s("vehicle", &d.vehicle);
            f.s("plugin", &d.plugin);
            f.u("target_lane", d.target_lane.into());
            f.i("long_mode", d.long_mode.into());
            f.f("long_value", d.long_value);
            f.f("lane_change_duration", d.lane_change_duration);
            f.nested("observation", d.observation.as_ref(), |f, o| {
                f.u("lane", o.lane.into());
                f.u("target_lane", o.target_lane.into());
                f.b("lane_change_active", o.lane_change_active);
                f.f("x", o.x);
                f.f("y", o.y);
                f.f("heading", o.heading);
                f.f("speed", o.speed);
                f.f("accel", o.accel);
                f.f("q", o.q);
                f.f("desired_speed", o.desired_speed);
                f.f("visibility", o.visibility);
                f.list(
                    "neighbors",
                    &o.neighbors,
                    |n| n.vehicle.clone(),
                    false,
                    |f, n| {
                        f.i("slot", n.slot.into());
                        f.s("vehicle", &n.vehicle);
                        f.u("lane", n.lane.into());
                        f.f("gap", n.gap);
                        f.f("rel_x", n.rel_x);
                        f.f("rel_y", n.rel_y);
                        f.f("speed", n.speed);
                        f.f("accel", n.accel);
                    },
                );
            });
        },
    );
    f
}

fn flat_collision(m: &pb::CollisionPairs) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.f("max_icol", m.max_icol);
    f.list(
        "pairs",
        &m.pairs,
        |p| format!("{}-{}", p.a, p.b),
        false,
        |f, p| {
            f.s("a", &p.a);
            f.s("b", &p.b);
            f.f("icol", p.icol);
            f.f("d_col_v", p.d_col_v);
            f.f("d_col_u", p.d_col_u);
            f.b("contact", p.contact);
        },
    );
    f
}

fn flat_event(m: &pb::Event) -> Flat {
    let mut f = Flat {
        step: Some(m.step),
        vehicle: (!m.vehicle.is_empty()).then(|| m.vehicle.clone()),
        ..Default::default()
    };
    f.f("t", m.t);
    f.u("step", m.step);
    f.i("kind", m.kind.into());
    f.s("vehicle", &m.vehicle);
    f.s("other", &m.other);
    f.u("from_lane", m.from_lane.into());
    f.u("to_lane", m.to_lane.into());
    f.f("icol", m.icol);
    f.s("text", &m.text);
    f
}

pub const VEHICLES: &str = "/laneplay/vehicles";
const DECISIONS: &str = "/laneplay/decisions";
const COLLISION: &str = "/laneplay/collision";
const EVENTS: &str = "/laneplay/events";

/// Decode one of our topics' messages; None for a topic compared as bytes.
fn flatten(topic: &str, data: &[u8]) -> Option<Result<Flat, String>> {
    let r = match topic {
        VEHICLES => pb::VehicleStates::decode(data).map(|m| flat_vehicles(&m)),
        DECISIONS => pb::DecisionTick::decode(data).map(|m| flat_decisions(&m)),
        COLLISION => pb::CollisionPairs::decode(data).map(|m| flat_collision(&m)),
        EVENTS => pb::Event::decode(data).map(|m| flat_event(&m)),
        _ => return None,
    };
    Some(r.map_err(|e| e.to_string()))
}

/// Where two logs first part ways on one topic.
#[derive(Debug, Clone)]
pub struct Divergence {
    pub t_ns: u64,
    pub step: Option<u64>,
    pub topic: String,
    /// The i-th message of the topic (0-based).
    pub index: usize,
    pub vehicle: Option<String>,
    /// The field path, e.g. `vehicles[1](v2).speed`; None for byte-compared topics.
    pub field: Option<String>,
    /// e.g. `25.0 (A) vs 25.1 (B)`, `bytes differ`, `only in A`.
    pub what: String,
}

/// The first decision tick at which the runs decided differently.
#[derive(Debug, Clone)]
pub struct DecisionDivergence {
    pub t_ns: u64,
    pub step: u64,
    pub vehicle: Option<String>,
    pub what: String,
}

#[derive(Debug, Clone)]
pub struct TopicRow {
    pub topic: String,
    pub count_a: usize,
    pub count_b: usize,
    /// Pairs that differ plus the messages without a counterpart.
    pub differing: usize,
}

#[derive(Debug, Clone, Default)]
pub struct DiffReport {
    pub rows: Vec<TopicRow>,
    pub only_a: Vec<(String, usize)>,
    pub only_b: Vec<(String, usize)>,
    pub first: Option<Divergence>,
    pub first_decision: Option<DecisionDivergence>,
    pub compared: usize,
}

impl DiffReport {
    pub fn agrees(&self) -> bool {
        self.only_a.is_empty() && self.only_b.is_empty() && self.rows.iter().all(|r| r.differing == 0)
    }

    /// The report for people; `a` and `b` name the two logs.
    pub fn render(&self, a: &str, b: &str) -> String {
        let mut s = String::new();
        if self.agrees() {
            let _ = writeln!(
                s,
                "the logs agree: {} messages on {} topics",
                self.compared,
                self.rows.len()
            );
            return s;
        }
        let _ = writeln!(s, "A = {a}\nB = {b}");
        if let Some(d) = &self.first {
            let step = d.step.map_or(String::new(), |k| format!(", step {k}"));
            let vehicle = d
                .vehicle
                .as_ref()
                .map_or(String::new(), |v| format!(", vehicle {v}"));
            let field = d.field.as_ref().map_or(String::new(), |f| format!(" {f}:"));
            let _ = writeln!(
                s,
                "first divergence: t = {:.3} s{step}, {} (message {}){vehicle}:{field} {}",
                d.t_ns as f64 * 1e-9,
                d.topic,
                d.index + 1,
                d.what
            );
        }
        match &self.first_decision {
            Some(d) => {
                let vehicle = d
                    .vehicle
                    .as_ref()
                    .map_or(String::new(), |v| format!(", vehicle {v}"));
                let _ = writeln!(
                    s,
                    "first decision tick decided differently: t = {:.3} s, step {}{vehicle}: {}",
                    d.t_ns as f64 * 1e-9,
                    d.step,
                    d.what
                );
            }
            None => {
                let _ = writeln!(s, "the runs decided alike at every common decision tick");
            }
        }
        let _ = writeln!(s, "{:<24} {:>9} {:>9} {:>10}", "topic", "A", "B", "differing");
        for r in &self.rows {
            let _ = writeln!(
                s,
                "{:<24} {:>9} {:>9} {:>10}",
                r.topic, r.count_a, r.count_b, r.differing
            );
        }
        for (topic, n) in &self.only_a {
            let _ = writeln!(s, "only in A: {topic} ({n} messages)");
        }
        for (topic, n) in &self.only_b {
            let _ = writeln!(s, "only in B: {topic} ({n} messages)");
        }
        s
    }
}

/// Compare message `i` of `topic`: None when they agree.
fn compare_pair(topic: &str, i: usize, a: MsgView, b: MsgView, tolerance: f64) -> Option<Divergence> {
    if a.data == b.data && a.log_time == b.log_time {
        return None;
    }
    let mut d = Divergence {
        t_ns: a.log_time.min(b.log_time),
        step: None,
        topic: topic.to_string(),
        index: i,
        vehicle: None,
        field: None,
        what: String::new(),
    };
    if a.log_time != b.log_time {
        d.what = format!(
            "log time {:.3} s (A) vs {:.3} s (B)",
            a.log_time as f64 * 1e-9,
            b.log_time as f64 * 1e-9
        );
        return Some(d);
    }
    let (fa, fb) = match (flatten(topic, a.data), flatten(topic, b.data)) {
        (None, _) | (_, None) => {
            d.what = "bytes differ".into();
            return Some(d);
        }
        (Some(Err(e)), _) => {
            d.what = format!("cannot decode A's message: {e}");
            return Some(d);
        }
        (_, Some(Err(e))) => {
            d.what = format!("cannot decode B's message: {e}");
            return Some(d);
        }
        (Some(Ok(fa)), Some(Ok(fb))) => (fa, fb),
    };
    d.step = fa.step;
    for (x, y) in fa.fields.iter().zip(&fb.fields) {
        if x.path != y.path {
            // Cannot happen while the values before agree (lengths come first); said plainly
            // rather than trusted.
            d.field = Some(x.path.clone());
            d.vehicle = x.vehicle.clone();
            d.what = format!("field {} (A) vs {} (B)", x.path, y.path);
            return Some(d);
        }
        if !same(&x.val, &y.val, tolerance) {
            d.field = Some(x.path.clone());
            d.vehicle = x.vehicle.clone();
            d.what = format!("{} (A) vs {} (B)", x.val, y.val);
            return Some(d);
        }
    }
    if fa.fields.len() != fb.fields.len() {
        d.what = format!("{} fields (A) vs {} (B)", fa.fields.len(), fb.fields.len());
        return Some(d);
    }
    None
}

/// The decisions of one tick against the other's: None when they decided alike.
fn compare_decisions(a: MsgView, b: MsgView, tolerance: f64) -> Option<DecisionDivergence> {
    let (Ok(da), Ok(db)) = (pb::DecisionTick::decode(a.data), pb::DecisionTick::decode(b.data)) else {
        return (a.data != b.data).then(|| DecisionDivergence {
            t_ns: a.log_time,
            step: 0,
            vehicle: None,
            what: "a decision tick cannot be decoded".into(),
        });
    };
    let mut out = DecisionDivergence {
        t_ns: a.log_time,
        step: da.step,
        vehicle: None,
        what: String::new(),
    };
    if da.decisions.len() != db.decisions.len() {
        out.what = format!(
            "{} decisions (A) vs {} (B)",
            da.decisions.len(),
            db.decisions.len()
        );
        return Some(out);
    }
    for (x, y) in da.decisions.iter().zip(&db.decisions) {
        out.vehicle = Some(x.vehicle.clone());
        let mode = |m: i32| {
            pb::decision::LongMode::try_from(m).map_or(format!("mode {m}"), |m| m.as_str_name().to_string())
        };
        out.what = if x.vehicle != y.vehicle {
            format!("vehicle {} (A) vs {} (B)", x.vehicle, y.vehicle)
        } else if x.target_lane != y.target_lane {
            format!("target_lane {} (A) vs {} (B)", x.target_lane, y.target_lane)
        } else if x.long_mode != y.long_mode {
            format!("long_mode {} (A) vs {} (B)", mode(x.long_mode), mode(y.long_mode))
        } else if !same(&Val::F(x.long_value), &Val::F(y.long_value), tolerance) {
            format!("long_value {:?} (A) vs {:?} (B)", x.long_value, y.long_value)
        } else {
            continue;
        };
        return Some(out);
    }
    None
}

/// Topics in the order a tie in time is broken: the decisions cause what the others show.
fn topic_rank(topic: &str) -> usize {
    [DECISIONS, VEHICLES, COLLISION, EVENTS]
        .iter()
        .position(|t| *t == topic)
        .unwrap_or(4)
}

/// What the diff knows of one topic so far.
#[derive(Debug, Default)]
struct TopicState {
    count_a: usize,
    count_b: usize,
    differing: usize,
    first: Option<Divergence>,
    /// The first message one side has beyond the other's count: (log time, index, side).
    first_extra: Option<(u64, usize, &'static str)>,
    first_time: Option<u64>,
}

/// Compares two message sequences topic by topic, message by message, as they come (from two
/// logs read whole, or from a recorded log and a run in progress), and builds the report.
#[derive(Debug, Default)]
pub struct Differ {
    tolerance: f64,
    topics: BTreeMap<String, TopicState>,
    first_decision: Option<DecisionDivergence>,
    compared: usize,
}

impl Differ {
    pub fn new(tolerance: f64) -> Differ {
        Differ {
            tolerance,
            ..Default::default()
        }
    }

    /// Message `i` of `topic` from both sides.
    pub fn pair(&mut self, topic: &str, a: MsgView, b: MsgView) {
        let tolerance = self.tolerance;
        let st = self.topic(topic, a.log_time.min(b.log_time));
        let i = st.count_a;
        st.count_a += 1;
        st.count_b += 1;
        if let Some(d) = compare_pair(topic, i, a, b, tolerance) {
            st.differing += 1;
            st.first.get_or_insert(d);
        }
        self.compared += 1;
        // Equal bytes decide alike; decoding every tick (observations and all) would cost more
        // than the run that made them.
        if topic == DECISIONS && self.first_decision.is_none() && a.data != b.data {
            self.first_decision = compare_decisions(a, b, tolerance);
        }
    }

    /// A message of `topic` that only `side` ("A" or "B") has: the other side ran out.
    pub fn extra(&mut self, topic: &str, side: &'static str, m: MsgView) {
        let st = self.topic(topic, m.log_time);
        let index = if side == "A" {
            st.count_a += 1;
            st.count_a - 1
        } else {
            st.count_b += 1;
            st.count_b - 1
        };
        st.differing += 1;
        st.first_extra.get_or_insert((m.log_time, index, side));
    }

    fn topic(&mut self, topic: &str, t_ns: u64) -> &mut TopicState {
        if !self.topics.contains_key(topic) {
            self.topics.insert(topic.to_string(), TopicState::default());
        }
        let st = self.topics.get_mut(topic).expect("inserted above");
        st.first_time = Some(st.first_time.map_or(t_ns, |t| t.min(t_ns)));
        st
    }

    pub fn finish(self) -> DiffReport {
        let mut report = DiffReport {
            compared: self.compared,
            first_decision: self.first_decision,
            ..Default::default()
        };
        for (topic, st) in self.topics {
            // A topic only one run has is a divergence too; its first message says when.
            let only = match (st.count_a, st.count_b) {
                (_, 0) => Some("A"),
                (0, _) => Some("B"),
                _ => None,
            };
            let candidate = if let Some(side) = only {
                let n = st.count_a.max(st.count_b);
                if side == "A" {
                    report.only_a.push((topic.clone(), n));
                } else {
                    report.only_b.push((topic.clone(), n));
                }
                Some(Divergence {
                    t_ns: st.first_time.unwrap_or(0),
                    step: None,
                    topic: topic.clone(),
                    index: 0,
                    vehicle: None,
                    field: None,
                    what: format!("the topic is only in {side}"),
                })
            } else {
                report.rows.push(TopicRow {
                    topic: topic.clone(),
                    count_a: st.count_a,
                    count_b: st.count_b,
                    differing: st.differing,
                });
                st.first.or_else(|| {
                    st.first_extra.map(|(t_ns, index, side)| Divergence {
                        t_ns,
                        step: None,
                        topic: topic.clone(),
                        index,
                        vehicle: None,
                        field: None,
                        what: format!(
                            "only {side} has this message ({} messages in A, {} in B)",
                            st.count_a, st.count_b
                        ),
                    })
                })
            };
            if let Some(d) = candidate {
                let earlier = report
                    .first
                    .as_ref()
                    .is_none_or(|f| (d.t_ns, topic_rank(&d.topic)) < (f.t_ns, topic_rank(&f.topic)));
                if earlier {
                    report.first = Some(d);
                }
            }
        }
        report
    }
}

/// `laneplay diff`: read both logs and compare them.
///
/// Both logs are streamed, each decompressed on its own thread, and compared message by message
/// as they come, so memory holds the two files and what one is ahead of the other by, not the
/// two logs decoded (a 575 MB log of 10 000 vehicles is 1.5 GB of messages).
pub fn diff_files(a: &Path, b: &Path, tolerance: f64) -> Result<DiffReport, ReplayError> {
    let (bytes_a, bytes_b) = (read_bytes(a)?, read_bytes(b)?);
    read_head(&bytes_a, a)?;
    read_head(&bytes_b, b)?;
    let (bytes_a, bytes_b) = (&bytes_a, &bytes_b);
    std::thread::scope(|scope| {
        let (tx_a, rx_a) = std::sync::mpsc::sync_channel::<Batch>(4);
        let (tx_b, rx_b) = std::sync::mpsc::sync_channel::<Batch>(4);
        scope.spawn(move || stream_messages(bytes_a, tx_a));
        scope.spawn(move || stream_messages(bytes_b, tx_b));
        // Returning drops both receivers, which ends both readers.
        let mut compare = StreamCompare::new(rx_a, tolerance);
        for batch in rx_b {
            match batch {
                Ok(messages) => {
                    for (topic, m) in &messages {
                        compare.push_run(topic, m.view());
                    }
                }
                Err((cause, count, last_ns)) => return Err(incomplete(b, &cause, count, last_ns)),
            }
        }
        compare
            .finish()
            .map_err(|(cause, count, last_ns)| incomplete(a, &cause, count, last_ns))
    })
}

/// The log formats this engine reads. A new format number means what is recorded changed, so
/// an older log cannot be compared with a new run field by field. Format 2 added the vehicle
/// footprint (`length`, `width`) to `/laneplay/vehicles` and the start events of props' lane
/// changes, and came with a physics fix (a vehicle that left the road is no longer followed).
pub const LOG_FORMATS: &[&str] = &["2"];

/// The format this engine writes.
pub const LOG_FORMAT: &str = "2";

/// Can this engine re-simulate a log written by `engine_version` in `log_format`? The rule is
/// Cargo's semver rule: the same major version (for 0.x, the same minor) promises the same
/// physics, scenario language and log format, so a divergence is the plugin's or the patch's
/// (noticed, not refused); another major (0.x: minor) version may have changed any of them,
/// so a divergence would say nothing and replay refuses.
pub fn compatibility(
    engine_version: Option<&str>,
    log_format: Option<&str>,
) -> Result<Option<String>, String> {
    let ours = env!("CARGO_PKG_VERSION");
    let help = "\n  help: replay it with the laneplay version that wrote it, or re-record it with this one (`laneplay diff` compares any two logs)";
    let Some(theirs) = engine_version else {
        return Err(format!(
            "the log does not say which laneplay version wrote it (no engine_version in its `laneplay` metadata){help}"
        ));
    };
    match log_format {
        Some(f) if LOG_FORMATS.contains(&f) => {}
        f => {
            return Err(format!(
                "the log has log_format {}, this laneplay ({ours}) reads log_format {}{help}",
                f.unwrap_or("(none)"),
                LOG_FORMATS.join(", ")
            ));
        }
    }
    let series = |v: &str| -> Option<(u64, u64)> {
        let mut parts = v.split(['.', '-', '+']);
        let major = parts.next()?.parse().ok()?;
        let minor = parts.next()?.parse().ok()?;
        Some(if major == 0 { (0, minor) } else { (major, 0) })
    };
    match (series(theirs), series(ours)) {
        (Some(a), Some(b)) if a == b => Ok((theirs != ours).then(|| {
            format!("the log was written by laneplay {theirs}, this is {ours}: a divergence may come from the engine")
        })),
        (Some(_), _) => Err(format!(
            "the log was written by laneplay {theirs}, which is not compatible with this laneplay ({ours}): physics, scenarios or the log format may differ between them{help}"
        )),
        (None, _) => Err(format!(
            "the log's engine_version `{theirs}` is not a version number (MAJOR.MINOR.PATCH){help}"
        )),
    }
}

/// The log's `laneplay` metadata record, once the log is known to be one this engine can
/// re-simulate (see `compatibility`); notices go to `notice`.
pub fn laneplay_metadata<'a>(
    log: &'a Log,
    path: &Path,
    notice: &mut impl FnMut(String),
) -> Result<&'a BTreeMap<String, String>, ReplayError> {
    let p = path.display();
    let Some(meta) = log.metadata.get("laneplay") else {
        return fail(format!(
            "{p} has no `laneplay` metadata record: it was not written by `laneplay run`, so there is nothing to replay"
        ));
    };
    let get = |k: &str| meta.get(k).map(String::as_str);
    match compatibility(get("engine_version"), get("log_format")) {
        Ok(Some(n)) => notice(n),
        Ok(None) => {}
        Err(e) => return fail(format!("{p}: {e}")),
    }
    Ok(meta)
}

/// What `replay` needs from the caller.
#[derive(Debug, Clone, Default)]
pub struct ReplayOptions {
    /// `--plugin NAME=PATH`, as for `laneplay run`.
    pub plugin_overrides: BTreeMap<String, PathBuf>,
    pub tolerance: f64,
    /// `--agents PATH`: where the agent log of a `--replay-agents` run is now.
    pub agents: Option<PathBuf>,
}

/// The agent log and egos a `run --replay-agents` log was recorded with. The agents are found
/// at `--agents`, else where the run was given them (from the current folder, then from the
/// log's folder), and must be the same file (sha256): other agents would be another test.
fn agents_of(
    record: &BTreeMap<String, String>,
    log_path: &Path,
    given: Option<&Path>,
    notice: &mut impl FnMut(String),
) -> Result<(crate::agents::AgentLog, Vec<String>), ReplayError> {
    let p = log_path.display();
    let get = |k: &str| record.get(k).map_or("", String::as_str);
    let (recorded, sha) = (get("log"), get("sha256"));
    let egos: Vec<String> = get("egos")
        .split(',')
        .filter(|e| !e.is_empty())
        .map(String::from)
        .collect();
    let candidates: Vec<PathBuf> = match given {
        Some(g) => vec![g.to_path_buf()],
        None => {
            let beside = log_path.parent().unwrap_or(Path::new(".")).join(recorded);
            let mut c = vec![PathBuf::from(recorded)];
            if beside != c[0] {
                c.push(beside);
            }
            c
        }
    };
    let mut mismatch = None;
    for path in candidates.iter().filter(|c| c.is_file()) {
        let log = crate::agents::AgentLog::read(path, notice)?;
        if log.sha256 == sha {
            return Ok((log, egos));
        }
        mismatch.get_or_insert((path.clone(), log.sha256));
    }
    if let Some((path, found)) = mismatch {
        return fail(format!(
            "{}: this agent log is not the one {p} was recorded with (sha256 {}… vs {}…): its agents would drive differently\n  help: give the original with --agents PATH",
            path.display(),
            found.chars().take(12).collect::<String>(),
            sha.chars().take(12).collect::<String>()
        ));
    }
    fail(format!(
        "{p} was recorded with log-replay agents from {recorded} (egos {}), and that log is not at {}\n  help: give it with --agents PATH",
        egos.join(","),
        candidates
            .iter()
            .map(|c| c.display().to_string())
            .collect::<Vec<_>>()
            .join(" or ")
    ))
}

/// The run a replay re-created, and how it compares with the log.
#[derive(Debug, Clone)]
pub struct ReplayOutcome {
    pub scenario: String,
    pub seed: u64,
    pub duration_s: f64,
    pub report: DiffReport,
}

/// Messages of the recorded log, read ahead in batches: (topic, message); Err ends the stream
/// with why, how many messages were read and the last log time.
type Batch = Result<Vec<(String, Msg)>, (String, u64, u64)>;

/// Read the messages of `bytes` in file order and send them in batches; stops early when the
/// receiver is gone.
fn stream_messages(bytes: &[u8], tx: std::sync::mpsc::SyncSender<Batch>) {
    // A batch is sent at this many messages or bytes, whichever comes first, so the read-ahead
    // (the channel holds a few batches) stays a few MB however large a log's messages are.
    const BATCH: usize = 256;
    const BATCH_BYTES: usize = 1 << 20;
    let mut batch_bytes = 0;
    let (mut count, mut last_ns) = (0u64, 0u64);
    let stream = match mcap::MessageStream::new(bytes) {
        Ok(s) => s,
        Err(e) => {
            let _ = tx.send(Err((e.to_string(), 0, 0)));
            return;
        }
    };
    let mut batch = Vec::with_capacity(BATCH);
    for m in stream {
        match m {
            Ok(m) => {
                count += 1;
                last_ns = last_ns.max(m.log_time);
                batch_bytes += m.data.len();
                batch.push((
                    m.channel.topic.clone(),
                    Msg {
                        log_time: m.log_time,
                        data: m.data.into_owned(),
                    },
                ));
                if (batch.len() == BATCH || batch_bytes >= BATCH_BYTES)
                    && tx
                        .send(Ok(std::mem::replace(&mut batch, Vec::with_capacity(BATCH))))
                        .is_err()
                {
                    return;
                }
                if batch.is_empty() {
                    batch_bytes = 0;
                }
            }
            Err(e) => {
                let _ = tx.send(Ok(batch));
                let _ = tx.send(Err((e.to_string(), count, last_ns)));
                return;
            }
        }
    }
    let _ = tx.send(Ok(batch));
}

/// Pairs each message the run makes (B: a replay's run, or `diff`'s second log) with the next
/// recorded message of its topic (A), reading the recorded log only as far as needed, so memory
/// holds only what one side is ahead by.
struct StreamCompare {
    rx: std::sync::mpsc::Receiver<Batch>,
    differ: Differ,
    /// Recorded messages read but not yet paired, per topic.
    pending: BTreeMap<String, std::collections::VecDeque<Msg>>,
    recorded_done: bool,
    error: Option<(String, u64, u64)>,
}

impl StreamCompare {
    fn new(rx: std::sync::mpsc::Receiver<Batch>, tolerance: f64) -> StreamCompare {
        StreamCompare {
            rx,
            differ: Differ::new(tolerance),
            pending: BTreeMap::new(),
            recorded_done: false,
            error: None,
        }
    }

    /// Read the next batch of recorded messages; false when there are no more.
    fn read_more(&mut self) -> bool {
        if self.recorded_done {
            return false;
        }
        match self.rx.recv() {
            Ok(Ok(batch)) => {
                for (topic, m) in batch {
                    self.pending.entry(topic).or_default().push_back(m);
                }
                true
            }
            Ok(Err(e)) => {
                self.error = Some(e);
                self.recorded_done = true;
                false
            }
            Err(_) => {
                self.recorded_done = true;
                false
            }
        }
    }

    fn push_run(&mut self, topic: &str, m: MsgView) {
        loop {
            if let Some(a) = self.pending.get_mut(topic).and_then(|q| q.pop_front()) {
                self.differ.pair(topic, a.view(), m);
                return;
            }
            if !self.read_more() {
                self.differ.extra(topic, "B", m);
                return;
            }
        }
    }

    /// The report, once the recorded messages the run did not make are counted; Err when the
    /// recorded log ended early.
    fn finish(mut self) -> Result<DiffReport, (String, u64, u64)> {
        while self.read_more() {}
        if let Some(e) = self.error {
            return Err(e);
        }
        for (topic, rest) in std::mem::take(&mut self.pending) {
            for m in &rest {
                self.differ.extra(&topic, "A", m.view());
            }
        }
        Ok(self.differ.finish())
    }
}

/// `laneplay replay`: re-run `log_path` from its scenario attachment, seed, duration and
/// plugins, and diff the new run against it. `notice` gets what the user should know but that
/// does not stop the replay (a plugin whose file changed, another engine version).
pub fn replay(
    log_path: &Path,
    options: &ReplayOptions,
    mut notice: impl FnMut(String),
) -> Result<ReplayOutcome, ReplayError> {
    let p = log_path.display().to_string();
    let bytes = read_bytes(log_path)?;
    let recorded = read_head(&bytes, log_path)?;
    let meta = laneplay_metadata(&recorded, log_path, &mut notice)?;
    let Some((name, data)) = recorded.scenario_attachment() else {
        return fail(format!(
            "{p} has no scenario attachment (an application/toml attachment holding the scenario file): it cannot be replayed"
        ));
    };
    let Ok(text) = std::str::from_utf8(data) else {
        return fail(format!("{p}: the scenario attachment {name} is not UTF-8 text"));
    };
    let seed: u64 = metadata_number(meta, "seed", log_path)?;
    let duration_s: f64 = metadata_number(meta, "duration_s", log_path)?;
    let scenario = crate::scenario::Scenario::from_str(text, None)
        .map_err(|e| ReplayError(e.with_file(format!("{p} (attachment {name})")).to_string()))?;

    // Relative plugin paths resolve against the current folder (the scenario text carries no
    // folder of its own), exactly as the simulation below will resolve them.
    let cwd = std::env::current_dir().unwrap_or_else(|_| PathBuf::from("."));
    // `./lib.so` joined to `.` reads `././lib.so`; people want the folder it was looked in.
    let shown = |path: &Path| {
        let clean: PathBuf = path
            .components()
            .filter(|c| *c != std::path::Component::CurDir)
            .collect();
        cwd.join(clean).display().to_string()
    };
    for (record, m) in recorded.metadata.range("laneplay.plugin.".to_string()..) {
        if !record.starts_with("laneplay.plugin.") {
            break;
        }
        let get = |k: &str| m.get(k).map_or("", String::as_str);
        let (reference, id, sha) = (get("reference"), get("id"), get("sha256"));
        let path = crate::plugin::resolve(reference, &options.plugin_overrides, Path::new("."))
            .map_err(|e| {
                ReplayError(format!(
                    "plugin {id} (`{reference}` in the scenario) cannot be found: {e}\n  help: map it with --plugin {reference}=PATH"
                ))
            })?;
        // Loading hashes the file once; the run below takes the loaded plugin from the registry.
        let loaded = crate::plugin::load(&path).map_err(|e| {
            ReplayError(format!(
                "plugin {id} (`{reference}` in the scenario): looked for {} (relative paths are taken from the current folder) and cannot load it: {e}\n  help: map it with --plugin {reference}=PATH (the log recorded the file {})",
                shown(&path),
                get("file")
            ))
        })?;
        let found = &loaded.sha256;
        if found != sha {
            let short = |s: &str| s.chars().take(12).collect::<String>();
            notice(format!(
                "plugin {id}: the file differs from the recorded one (sha256 {}… vs {}…, {}): this replay tests the new build",
                short(sha),
                short(found),
                shown(&path)
            ));
        }
    }

    let sim_options = crate::sim::SimOptions {
        seed: Some(seed),
        duration_s: Some(duration_s),
        plugin_overrides: options.plugin_overrides.clone(),
    };
    let mut sim = match recorded.metadata.get("laneplay.replay_agents") {
        None => crate::sim::Simulation::new(&scenario, &sim_options),
        Some(a) => {
            let (log, egos) = agents_of(a, log_path, options.agents.as_deref(), &mut notice)?;
            crate::sim::Simulation::with_replay_agents(&scenario, &sim_options, log, &egos, &mut notice)
        }
    }
    .map_err(|e| ReplayError(e.to_string()))?;
    // The agent log keeps the name the recorded run gave it, wherever --agents found it, so
    // the log's texts and metadata compare equal.
    if let (Some(info), Some(a)) = (
        sim.run_info.replay_agents.as_mut(),
        recorded.metadata.get("laneplay.replay_agents"),
    ) {
        info.log = a.get("log").cloned().unwrap_or_default();
    }
    // The recorded log is read (and decompressed) on a second thread while the run is made on
    // this one, and every message the run makes is compared with the recorded one as it is
    // made: no second log is written or read back, which is what keeps replay faster than the
    // run it replays. The comparison (which owns the receiving end) lives inside the scope, so
    // however the run ends, an error or a panic, it is dropped before the scope waits for the
    // reader, and the reader's next send fails and ends it.
    let record_options = crate::record::RecordOptions {
        viewer_every: scenario.record.viewer_every,
        icol_threshold: scenario.record.icol_log_threshold,
    };
    let bytes = &bytes;
    let report = std::thread::scope(|scope| {
        let (tx, rx) = std::sync::mpsc::sync_channel::<Batch>(4);
        scope.spawn(move || stream_messages(bytes, tx));
        let compare = std::sync::Arc::new(std::sync::Mutex::new(StreamCompare::new(rx, options.tolerance)));
        let tap_compare = std::sync::Arc::clone(&compare);
        let tap: crate::record::Tap = Box::new(move |topic: &str, log_time: u64, data: &[u8]| {
            if let Ok(mut c) = tap_compare.lock() {
                c.push_run(topic, MsgView { log_time, data });
            }
        });
        let recorder = crate::record::Recorder::tapped(&sim.run_info, record_options, sim.world(), tap)
            .map_err(|e| ReplayError(e.to_string()))?;
        sim.run(Some(recorder))
            .map_err(|e| ReplayError(format!("the replayed run failed: {e}")))?;
        let compare = std::sync::Arc::try_unwrap(compare)
            .map_err(|_| ReplayError("internal: the run still holds the comparison".into()))?
            .into_inner()
            .map_err(|_| ReplayError("internal: the comparison panicked".into()))?;
        compare
            .finish()
            .map_err(|(cause, count, last_ns)| incomplete(log_path, &cause, count, last_ns))
    })?;
    Ok(ReplayOutcome {
        scenario: scenario.name.clone(),
        seed,
        duration_s,
        report,
    })
}
