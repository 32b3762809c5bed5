//! Comparing two runs message by message: `laneplay diff A.mcap B.mcap`, and the comparison
//! `laneplay replay` makes between a recorded log and its re-run. Messages are compared per
//! topic in stored order, the i-th of A against the i-th of B (laneplay writes every topic in
//! log-time order). Our own topics are decoded and compared field by field (`flat`), so the
//! report names the first field that differs with its time, step and vehicle; every other
//! topic is compared as bytes.
//!
//! `laneplay diff` also gives the largest difference of every field that differs (the field's
//! path with its indices and labels taken out, `vehicles[].speed`), with where it was: what a
//! change of arithmetic (docs/performance.md, "The accuracy contract") is summed up by.
//!
//! Both sides stream: a recorded log is read and decompressed on its own thread
//! ([`read_ahead`]) and paired with the other side as that comes ([`StreamCompare`]), so memory
//! holds what one side is ahead by, not two decoded logs.

use std::collections::{BTreeMap, VecDeque};
use std::fmt::Write as _;
use std::path::Path;
use std::sync::mpsc::{Receiver, SyncSender};

use prost::Message as _;

use super::flat::{Val, flatten, same};
use super::format::topic;
use super::read::{LogError, LogFile};
use super::schema as pb;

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
    /// Per topic and field (indices and labels taken out), the largest difference; only when
    /// the differ was asked for it ([`Differ::with_largest`]).
    pub largest: BTreeMap<(String, String), Largest>,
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
        if !self.largest.is_empty() {
            let _ = writeln!(s, "largest difference per field:");
            for ((topic, field), l) in &self.largest {
                let by = l.by.map_or("not a number".to_string(), |d| format!("{d:.3e}"));
                let vehicle = l
                    .vehicle
                    .as_ref()
                    .map_or(String::new(), |v| format!(", vehicle {v}"));
                let _ = writeln!(
                    s,
                    "  {topic} {field}: {by} ({} (A) vs {} (B), t = {:.3} s{vehicle}; differs in {} messages)",
                    l.a,
                    l.b,
                    l.t_ns as f64 * 1e-9,
                    l.messages
                );
            }
        }
        s
    }
}

/// The largest difference of one field over the messages compared.
#[derive(Debug, Clone, PartialEq)]
pub struct Largest {
    /// |A - B| of a number field; None for a field that is not a number (a lane, a name).
    pub by: Option<f64>,
    pub a: String,
    pub b: String,
    pub t_ns: u64,
    pub vehicle: Option<String>,
    /// Messages in which the field differs.
    pub messages: usize,
}

/// `vehicles[3](v2).speed` → `vehicles[].speed`: the field, whichever element it is.
fn generic_path(path: &str) -> String {
    let mut out = String::with_capacity(path.len());
    let mut depth = 0;
    for ch in path.chars() {
        match ch {
            '[' | '(' => {
                if depth == 0 && ch == '[' {
                    out.push_str("[]");
                }
                depth += 1;
            }
            ']' | ')' => depth -= 1,
            _ if depth == 0 => out.push(ch),
            _ => {}
        }
    }
    out
}

/// Widen `largest` with the fields of message pair (a, b) of `topic`, while the two messages'
/// fields stay aligned (their paths the same).
fn widen_largest(largest: &mut BTreeMap<(String, String), Largest>, topic: &str, a: MsgView, b: MsgView) {
    let (Some(Ok(fa)), Some(Ok(fb))) = (flatten(topic, a.data), flatten(topic, b.data)) else {
        return;
    };
    let mut seen = std::collections::BTreeSet::new();
    for (x, y) in fa.fields.iter().zip(&fb.fields) {
        if x.path != y.path {
            break;
        }
        if x.val == y.val {
            continue;
        }
        let by = match (&x.val, &y.val) {
            (Val::F(p), Val::F(q)) => Some((p - q).abs()),
            _ => None,
        };
        let key = (topic.to_string(), generic_path(&x.path));
        let first_here = seen.insert(key.clone());
        let entry = largest.entry(key).or_insert_with(|| Largest {
            by: None,
            a: String::new(),
            b: String::new(),
            t_ns: a.log_time,
            vehicle: None,
            messages: 0,
        });
        if first_here {
            entry.messages += 1;
        }
        let larger = entry.a.is_empty() || matches!((by, entry.by), (Some(n), Some(o)) if n > o);
        if larger {
            (entry.by, entry.a, entry.b) = (by, x.val.to_string(), y.val.to_string());
            (entry.t_ns, entry.vehicle) = (a.log_time, x.vehicle.clone());
        }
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
    [topic::DECISIONS, topic::VEHICLES, topic::COLLISION, topic::EVENTS]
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
    /// Some when asked for the largest difference per field.
    largest: Option<BTreeMap<(String, String), Largest>>,
}

impl Differ {
    pub fn new(tolerance: f64) -> Differ {
        Differ {
            tolerance,
            ..Default::default()
        }
    }

    /// Also gather the largest difference per field (decoding every message that differs).
    pub fn with_largest(mut self) -> Differ {
        self.largest = Some(BTreeMap::new());
        self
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
            if let Some(largest) = &mut self.largest {
                widen_largest(largest, topic, a, b);
            }
        }
        self.compared += 1;
        // Equal bytes decide alike; decoding every tick (observations and all) would cost more
        // than the run that made them.
        if topic == topic::DECISIONS && self.first_decision.is_none() && a.data != b.data {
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
            largest: self.largest.unwrap_or_default(),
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

/// `laneplay diff`: stream both logs, each decompressed on its own thread, and compare them as
/// they come, so memory holds what one is ahead of the other by, not the two logs decoded (a
/// 575 MB log of 10 000 vehicles is 1.5 GB of messages).
pub fn diff_files(a: &Path, b: &Path, tolerance: f64) -> Result<DiffReport, LogError> {
    let (log_a, log_b) = (LogFile::open(a)?, LogFile::open(b)?);
    std::thread::scope(|scope| {
        let rx_a = read_ahead(scope, &log_a)?;
        let rx_b = read_ahead(scope, &log_b)?;
        // Returning drops both receivers, which ends both readers.
        let mut compare = StreamCompare::new(rx_a, tolerance);
        compare.differ = std::mem::take(&mut compare.differ).with_largest();
        for batch in rx_b {
            for m in &batch? {
                compare.push_run(&m.topic, m.msg.view());
            }
        }
        compare.finish()
    })
}

/// A message of a recorded log, with its topic, as the reader thread sends it.
#[derive(Debug, Clone)]
pub struct TopicMsg {
    pub topic: String,
    pub msg: Msg,
}

/// Messages read ahead in batches; an error ends the stream with why and how much was read.
pub type Batch = Result<Vec<TopicMsg>, LogError>;

/// Read `log`'s messages in file order on a thread of `scope` and send them in batches. The
/// reader stops early when the receiver is gone.
pub fn read_ahead<'scope>(
    scope: &'scope std::thread::Scope<'scope, '_>,
    log: &LogFile,
) -> Result<Receiver<Batch>, LogError> {
    let messages = log.messages()?;
    let (tx, rx) = std::sync::mpsc::sync_channel::<Batch>(4);
    scope.spawn(move || send_batches(messages, tx));
    Ok(rx)
}

fn send_batches(messages: super::read::Messages, tx: SyncSender<Batch>) {
    // A batch is sent at this many messages or bytes, whichever comes first, so the read-ahead
    // (the channel holds a few batches) stays a few MB however large a log's messages are.
    const BATCH: usize = 256;
    const BATCH_BYTES: usize = 1 << 20;
    let mut batch = Vec::with_capacity(BATCH);
    let mut batch_bytes = 0;
    for m in messages {
        match m {
            Ok(m) => {
                batch_bytes += m.data.len();
                batch.push(TopicMsg {
                    topic: m.topic().to_string(),
                    msg: Msg {
                        log_time: m.log_time_ns,
                        data: m.data,
                    },
                });
                if batch.len() == BATCH || batch_bytes >= BATCH_BYTES {
                    let full = std::mem::replace(&mut batch, Vec::with_capacity(BATCH));
                    batch_bytes = 0;
                    if tx.send(Ok(full)).is_err() {
                        return;
                    }
                }
            }
            Err(e) => {
                let _ = tx.send(Ok(batch));
                let _ = tx.send(Err(e));
                return;
            }
        }
    }
    let _ = tx.send(Ok(batch));
}

/// Pairs each message of one side (B: a replay's run, or `diff`'s second log) with the next
/// recorded message of its topic (A), reading the recorded log only as far as needed, so memory
/// holds only what one side is ahead by.
pub struct StreamCompare {
    rx: Receiver<Batch>,
    differ: Differ,
    /// Recorded messages read but not yet paired, per topic.
    pending: BTreeMap<String, VecDeque<Msg>>,
    recorded_done: bool,
    error: Option<LogError>,
}

impl StreamCompare {
    pub fn new(rx: Receiver<Batch>, tolerance: f64) -> StreamCompare {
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
                for m in batch {
                    self.pending.entry(m.topic).or_default().push_back(m.msg);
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

    /// The next message of the other side.
    pub fn push_run(&mut self, topic: &str, m: MsgView) {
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

    /// The report, once the recorded messages the other side did not have are counted; Err
    /// when the recorded log ended early.
    pub fn finish(mut self) -> Result<DiffReport, LogError> {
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
