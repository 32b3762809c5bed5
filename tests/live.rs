//! `laneplay run --live` and `laneplay view` seen by a WebSocket client speaking the Foxglove
//! protocol as a viewer does (the protocol is public: JSON control messages, binary message
//! frames): it gets every message of a run, each decoded by the schema the server advertised,
//! as many per topic as the log holds; a client that joins late gets the road, the scene and
//! the frames at once; pause, step and resume hold and release simulated time, and the log of a
//! run paused and stepped is the bytes of one nobody watched; both names of the protocol
//! connect; garbage, a client cut off mid-request and a port in use are said and the run goes on.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::net::{TcpListener, TcpStream};
use std::path::Path;
use std::process::{Child, ChildStderr, Command, Stdio};
use std::sync::mpsc::channel;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use base64::Engine;
use laneplay_tests::*;
use prost_reflect::{DescriptorPool, DynamicMessage, MessageDescriptor};
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// A `laneplay` process serving live, its stderr collected line by line.
struct Served {
    child: Child,
    lines: Arc<Mutex<Vec<String>>>,
    url: String,
}

fn collect(stderr: ChildStderr, lines: Arc<Mutex<Vec<String>>>, url: std::sync::mpsc::Sender<String>) {
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if let Some(at) = line.find("ws://") {
                let rest = &line[at..];
                let end = rest.find([' ', ')', ';']).unwrap_or(rest.len());
                let _ = url.send(rest[..end].to_string());
            }
            lines.lock().unwrap().push(line);
        }
    });
}

/// `laneplay ARGS` (split at spaces) serving live; returns once it has said where.
fn serve(dir: &Path, args: &str) -> Served {
    let mut child = Command::new(laneplay_bin())
        .args(args.split_whitespace())
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start laneplay");
    let lines = Arc::new(Mutex::new(Vec::new()));
    let (tx, rx) = channel();
    collect(child.stderr.take().unwrap(), Arc::clone(&lines), tx);
    let url = rx.recv_timeout(Duration::from_secs(60)).unwrap_or_else(|_| {
        let _ = child.kill();
        panic!("laneplay printed no ws:// address: {:?}", lines.lock().unwrap())
    });
    Served { child, lines, url }
}

/// A test that fails mid-way must not leave a paused laneplay behind.
impl Drop for Served {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Served {
    fn stderr(&self) -> String {
        self.lines.lock().unwrap().join("\n")
    }

    fn said(&self, needle: &str) -> bool {
        self.stderr().contains(needle)
    }

    fn wait(&mut self) -> (i32, String) {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                // Let the stderr thread take the last lines.
                std::thread::sleep(Duration::from_millis(100));
                return (status.code().unwrap_or(-1), self.stderr());
            }
            if Instant::now() > deadline {
                let _ = self.child.kill();
                panic!("laneplay did not end: {}", self.stderr());
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    fn interrupt(&self) {
        unsafe { libc::kill(self.child.id() as i32, libc::SIGINT) };
    }
}

struct ChannelAd {
    topic: String,
    descriptor: Option<MessageDescriptor>,
}

/// A viewer: the client side of the Foxglove WebSocket protocol.
struct Viewer {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    /// The subprotocol the server answered.
    protocol: String,
    channels: BTreeMap<u64, ChannelAd>,
    services: BTreeMap<String, u32>,
    /// subscription id -> channel id
    subscriptions: BTreeMap<u32, u64>,
    next_call: u32,
    /// Service answers by call id.
    answers: BTreeMap<u32, Result<serde_json::Value, String>>,
    /// Parameter values by request id.
    parameter_values: BTreeMap<String, BTreeMap<String, serde_json::Value>>,
}

/// One message frame received.
struct Frame {
    topic: String,
    log_time_ns: u64,
    payload: Vec<u8>,
}

fn connect(url: &str, protocol: &str) -> Result<Viewer, tungstenite::Error> {
    let mut request = url.into_client_request().unwrap();
    request
        .headers_mut()
        .insert("sec-websocket-protocol", protocol.parse().unwrap());
    let (ws, response) = tungstenite::connect(request)?;
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_millis(50))).unwrap();
    }
    let protocol = response
        .headers()
        .get("sec-websocket-protocol")
        .map(|v| v.to_str().unwrap().to_string())
        .unwrap_or_default();
    Ok(Viewer {
        ws,
        protocol,
        channels: BTreeMap::new(),
        services: BTreeMap::new(),
        subscriptions: BTreeMap::new(),
        next_call: 1,
        answers: BTreeMap::new(),
        parameter_values: BTreeMap::new(),
    })
}

fn descriptor(schema_name: &str, encoding: &str, schema: &str) -> Option<MessageDescriptor> {
    if encoding != "protobuf" {
        return None;
    }
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(schema)
        .expect("a protobuf schema is base64");
    let pool = DescriptorPool::decode(bytes.as_slice()).expect("the schema is a FileDescriptorSet");
    Some(
        pool.get_message_by_name(schema_name)
            .unwrap_or_else(|| panic!("the advertised schema has no {schema_name}")),
    )
}

impl Viewer {
    /// The next message frame, if one comes within the read timeout; control messages on the
    /// way are taken in.
    fn next(&mut self) -> Option<Frame> {
        loop {
            let message = match self.ws.read() {
                Ok(m) => m,
                Err(tungstenite::Error::Io(e))
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) =>
                {
                    return None;
                }
                Err(tungstenite::Error::ConnectionClosed | tungstenite::Error::AlreadyClosed) => return None,
                Err(tungstenite::Error::Protocol(_)) => return None,
                Err(e) => panic!("reading from the live server: {e}"),
            };
            match message {
                Message::Text(text) => self.control(&text),
                Message::Binary(data) => {
                    if let Some(frame) = self.binary(&data) {
                        return Some(frame);
                    }
                }
                Message::Close(_) => return None,
                _ => {}
            }
        }
    }

    fn control(&mut self, text: &str) {
        let v: serde_json::Value = serde_json::from_str(text).expect("control messages are JSON");
        match v["op"].as_str().unwrap_or_default() {
            "advertise" => {
                for c in v["channels"].as_array().unwrap() {
                    let id = c["id"].as_u64().unwrap();
                    let ad = ChannelAd {
                        topic: c["topic"].as_str().unwrap().to_string(),
                        descriptor: descriptor(
                            c["schemaName"].as_str().unwrap_or_default(),
                            c["encoding"].as_str().unwrap_or_default(),
                            c["schema"].as_str().unwrap_or_default(),
                        ),
                    };
                    self.channels.insert(id, ad);
                }
            }
            "advertiseServices" => {
                for s in v["services"].as_array().unwrap() {
                    self.services.insert(
                        s["name"].as_str().unwrap().to_string(),
                        s["id"].as_u64().unwrap() as u32,
                    );
                }
            }
            "parameterValues" => {
                let id = v["id"].as_str().unwrap_or_default().to_string();
                let values = v["parameters"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|p| (p["name"].as_str().unwrap().to_string(), p["value"].clone()))
                    .collect();
                self.parameter_values.insert(id, values);
            }
            "serviceCallFailure" => {
                let call = v["callId"].as_u64().unwrap() as u32;
                self.answers
                    .insert(call, Err(v["message"].as_str().unwrap_or_default().to_string()));
            }
            _ => {}
        }
    }

    fn binary(&mut self, data: &[u8]) -> Option<Frame> {
        let u32_at = |i: usize| u32::from_le_bytes(data[i..i + 4].try_into().unwrap());
        match data[0] {
            // Message data: subscription id, log time, payload.
            1 => {
                let subscription = u32_at(1);
                let log_time_ns = u64::from_le_bytes(data[5..13].try_into().unwrap());
                let channel = self.subscriptions[&subscription];
                Some(Frame {
                    topic: self.channels[&channel].topic.clone(),
                    log_time_ns,
                    payload: data[13..].to_vec(),
                })
            }
            // Service call response: service id, call id, encoding, payload.
            3 => {
                let call = u32_at(5);
                let n = u32_at(9) as usize;
                assert_eq!(&data[13..13 + n], b"ros1");
                self.answers.insert(call, Ok(pace_state(&data[13 + n..])));
                None
            }
            _ => None,
        }
    }

    /// Read until every topic in `topics` is advertised (and a moment more, for the rest).
    fn await_channels(&mut self, topics: &[&str]) {
        let deadline = Instant::now() + Duration::from_secs(30);
        while !topics
            .iter()
            .all(|t| self.channels.values().any(|c| c.topic == *t))
        {
            assert!(Instant::now() < deadline, "channels never advertised: {topics:?}");
            assert!(self.next().is_none(), "a message before any subscription");
        }
        for _ in 0..4 {
            self.next();
        }
    }

    fn subscribe(&mut self, topics: Option<&[&str]>) {
        let mut subs = Vec::new();
        for (id, c) in &self.channels {
            if topics.is_none_or(|t| t.contains(&c.topic.as_str())) {
                let sub = self.subscriptions.len() as u32 + 1;
                self.subscriptions.insert(sub, *id);
                subs.push(serde_json::json!({"id": sub, "channelId": id}));
            }
        }
        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
        self.ws.send(Message::text(msg.to_string())).unwrap();
    }

    /// Call a control service and wait for its answer; frames read meanwhile are handed back.
    fn call(&mut self, service: &str, request: Vec<u8>, frames: &mut Vec<Frame>) -> serde_json::Value {
        self.try_call(service, request, frames)
            .unwrap_or_else(|e| panic!("{service} failed: {e}"))
    }

    fn try_call(
        &mut self,
        service: &str,
        request: Vec<u8>,
        frames: &mut Vec<Frame>,
    ) -> Result<serde_json::Value, String> {
        let deadline = Instant::now() + Duration::from_secs(10);
        while !self.services.contains_key(service) {
            assert!(Instant::now() < deadline, "service {service} never advertised");
            frames.extend(self.next());
        }
        let id = self.services[service];
        let call = self.next_call;
        self.next_call += 1;
        let mut data = vec![2u8];
        data.extend_from_slice(&id.to_le_bytes());
        data.extend_from_slice(&call.to_le_bytes());
        data.extend_from_slice(&4u32.to_le_bytes());
        data.extend_from_slice(b"ros1");
        data.extend_from_slice(&request);
        self.ws.send(Message::binary(data)).unwrap();
        loop {
            if let Some(answer) = self.answers.remove(&call) {
                return answer;
            }
            assert!(Instant::now() < deadline, "no answer from {service}");
            frames.extend(self.next());
        }
    }

    fn send_json(&mut self, message: serde_json::Value) {
        self.ws.send(Message::text(message.to_string())).unwrap();
    }

    /// Every parameter's value, asked for with request id `id`.
    fn parameters(&mut self, id: &str, frames: &mut Vec<Frame>) -> BTreeMap<String, serde_json::Value> {
        self.send_json(serde_json::json!({"op": "getParameters", "id": id, "parameterNames": []}));
        let deadline = Instant::now() + Duration::from_secs(10);
        loop {
            if let Some(values) = self.parameter_values.remove(id) {
                return values;
            }
            assert!(Instant::now() < deadline, "no parameter values");
            frames.extend(self.next());
        }
    }

    /// Frames until none has come for `quiet`.
    fn drain(&mut self, quiet: Duration, frames: &mut Vec<Frame>) {
        let mut last = Instant::now();
        while last.elapsed() < quiet {
            if let Some(f) = self.next() {
                frames.push(f);
                last = Instant::now();
            }
        }
    }

    fn decode_all(&self, frames: &[Frame]) {
        for f in frames {
            let c = self.channels.values().find(|c| c.topic == f.topic).unwrap();
            if let Some(d) = &c.descriptor {
                DynamicMessage::decode(d.clone(), f.payload.as_slice()).unwrap_or_else(|e| {
                    panic!(
                        "a {} message at {} ns does not decode by its schema: {e}",
                        f.topic, f.log_time_ns
                    )
                });
            }
        }
    }

    fn close(mut self) {
        let _ = self.ws.close(None);
        let _ = self.ws.flush();
    }

    /// Frames until laneplay says `needle` on stderr (the run's or the log's end).
    fn read_until(&mut self, served: &Served, needle: &str, frames: &mut Vec<Frame>) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while !served.said(needle) {
            assert!(
                Instant::now() < deadline,
                "never said {needle:?}: {}",
                served.stderr()
            );
            frames.extend(self.next());
        }
    }

    /// Disconnect, and wait for the laneplay that was lingering for this viewer to end.
    fn leave(self, mut served: Served) -> (i32, String) {
        self.close();
        served.wait()
    }
}

/// A control service's answer, ROS 1 serialised `bool paused, float64 time_s, float64 speed`,
/// as JSON (speed null for as fast as it goes).
fn pace_state(p: &[u8]) -> serde_json::Value {
    assert_eq!(p.len(), 17, "bool + 2 float64");
    let f = |i: usize| f64::from_le_bytes(p[i..i + 8].try_into().unwrap());
    let speed = f(9);
    serde_json::json!({"paused": p[0] == 1, "time_s": f(1), "speed": if speed == 0.0 { None } else { Some(speed) }})
}

fn counts(frames: &[Frame]) -> BTreeMap<String, u64> {
    let mut n = BTreeMap::new();
    for f in frames {
        *n.entry(f.topic.clone()).or_insert(0) += 1;
    }
    n
}

fn log_counts(path: &Path) -> BTreeMap<String, u64> {
    let summary = laneplay::log::read::summary(path).unwrap();
    summary
        .channels
        .iter()
        .filter(|c| c.message_count > 0)
        .map(|c| (c.topic.clone(), c.message_count))
        .collect()
}

const TOPICS: [&str; 4] = ["/road", "/scene", "/tf", "/laneplay/vehicles"];

#[test]
fn a_viewer_gets_every_message_of_the_run_decoded_by_its_schema_and_the_log_is_unchanged() {
    let dir = scratch("live-every");
    let served = serve(
        &dir,
        "run --duration 3 -o live.mcap --live 127.0.0.1:0 --paused --speed 20",
    );
    // The name Foxglove Studio 1.x and older Lichtblick offer.
    let mut viewer = connect(&served.url, "foxglove.websocket.v1").unwrap();
    assert_eq!(viewer.protocol, "foxglove.websocket.v1");
    viewer.await_channels(&["/laneplay/events"]);
    viewer.subscribe(None);
    let mut frames = Vec::new();
    let state = viewer.call("/laneplay/state", vec![], &mut frames);
    assert_eq!(state["paused"], true, "{state}");
    viewer.call("/laneplay/resume", vec![], &mut frames);
    viewer.read_until(&served, "the run has ended", &mut frames);
    viewer.drain(Duration::from_millis(500), &mut frames);
    viewer.decode_all(&frames);
    let (code, stderr) = viewer.leave(served);
    assert_eq!(code, 0, "{stderr}");

    assert_eq!(
        counts(&frames),
        log_counts(&dir.join("live.mcap")),
        "what the viewer got and the log"
    );
    // Each topic's frames come in log-time order.
    for topic in counts(&frames).keys() {
        let times: Vec<u64> = frames
            .iter()
            .filter(|f| &f.topic == topic)
            .map(|f| f.log_time_ns)
            .collect();
        assert!(times.windows(2).all(|w| w[0] <= w[1]), "{topic} out of order");
    }
    let plain = laneplay(&dir, &["run", "--duration", "3", "-o", "plain.mcap"]);
    assert!(plain.status.success(), "{}", stderr_of(&plain));
    assert_eq!(
        std::fs::read(dir.join("live.mcap")).unwrap(),
        std::fs::read(dir.join("plain.mcap")).unwrap(),
        "a run served live writes the log a run nobody watched writes"
    );
}

fn stderr_of(o: &std::process::Output) -> String {
    stderr(o)
}

#[test]
fn a_viewer_that_joins_late_gets_the_road_the_scene_and_the_frames_at_once() {
    let dir = scratch("live-late");
    let served = serve(&dir, "run --duration 30 --no-log --live 127.0.0.1:0 --speed 5");
    // The run is well under way when the viewer comes.
    std::thread::sleep(Duration::from_millis(1500));
    let mut viewer = connect(&served.url, "foxglove.sdk.v1").unwrap();
    assert_eq!(viewer.protocol, "foxglove.sdk.v1");
    viewer.await_channels(&TOPICS);
    viewer.subscribe(Some(&TOPICS));
    let subscribed = Instant::now();
    let mut frames = Vec::new();
    let mut firsts: BTreeMap<String, u64> = BTreeMap::new();
    while firsts.len() < TOPICS.len() && subscribed.elapsed() < Duration::from_secs(2) {
        if let Some(f) = viewer.next() {
            firsts.entry(f.topic.clone()).or_insert(f.log_time_ns);
            frames.push(f);
        }
    }
    let keys: Vec<&str> = firsts.keys().map(String::as_str).collect();
    let mut want = TOPICS.to_vec();
    want.sort();
    assert_eq!(keys, want, "a late viewer gets each of these at once");
    // The road is drawn once a simulated second: the late viewer has the latest at once.
    assert!(firsts["/road"] <= firsts["/tf"], "{firsts:?}");
    assert!(
        firsts["/tf"] > 1_000_000_000,
        "the frames are the current ones, not the first: {firsts:?}"
    );
    viewer.decode_all(&frames);
    served.interrupt();
    let (code, stderr) = viewer.leave(served);
    assert_eq!(code, 130, "Ctrl-C ends a live run as it ends any run: {stderr}");
}

#[test]
fn pause_step_and_resume_hold_and_release_simulated_time_and_the_log_is_the_same_bytes() {
    let dir = scratch("live-pause");
    let served = serve(
        &dir,
        "run --duration 2 -o paused.mcap --live 127.0.0.1:0 --paused --speed max",
    );
    let mut viewer = connect(&served.url, "foxglove.sdk.v1").unwrap();
    viewer.await_channels(&TOPICS);
    viewer.subscribe(Some(&["/tf"]));
    let mut frames = Vec::new();
    viewer.drain(Duration::from_millis(300), &mut frames);
    assert!(frames.is_empty(), "a run started paused shows nothing");
    // The demo decides every 0.1 s: a step shows up to 0.1 s and holds there.
    let state = viewer.call("/laneplay/step", vec![], &mut frames);
    assert_eq!(state["paused"], true, "{state}");
    viewer.drain(Duration::from_millis(500), &mut frames);
    let last = frames.iter().map(|f| f.log_time_ns).max().unwrap();
    assert_eq!(last, 100_000_000, "one step shows one decision period");
    let state = viewer.call("/laneplay/state", vec![], &mut frames);
    assert_eq!(state["time_s"].as_f64(), Some(0.1), "{state}");
    viewer.call("/laneplay/step", vec![], &mut frames);
    viewer.drain(Duration::from_millis(500), &mut frames);
    assert_eq!(frames.iter().map(|f| f.log_time_ns).max(), Some(200_000_000));
    // A speed that is none is refused with the reason; a good one is taken.
    let refused = viewer.try_call("/laneplay/speed", (-3f64).to_le_bytes().to_vec(), &mut frames);
    assert!(
        refused.as_ref().is_err_and(|e| e.contains("above 0")),
        "{refused:?}"
    );
    let state = viewer.call("/laneplay/speed", 0f64.to_le_bytes().to_vec(), &mut frames);
    assert_eq!(state["speed"], serde_json::Value::Null, "{state}");
    // The same controls as parameters, for a viewer's parameter panel.
    viewer.send_json(serde_json::json!({"op": "setParameters", "id": "s", "parameters": [{"name": "laneplay.speed", "value": 4.0}]}));
    let values = viewer.parameters("g", &mut frames);
    assert_eq!(values["laneplay.speed"], 4.0, "{values:?}");
    assert_eq!(values["laneplay.paused"], true, "{values:?}");
    assert_eq!(values["laneplay.time_s"], 0.2, "{values:?}");
    let state = viewer.call("/laneplay/state", vec![], &mut frames);
    assert_eq!(state["speed"], 4.0, "{state}");
    let state = viewer.call("/laneplay/resume", vec![], &mut frames);
    assert_eq!(state["paused"], false, "{state}");
    viewer.read_until(&served, "the run has ended", &mut frames);
    let (code, stderr) = viewer.leave(served);
    assert_eq!(code, 0, "{stderr}");
    let plain = laneplay(&dir, &["run", "--duration", "2", "-o", "plain.mcap"]);
    assert!(plain.status.success(), "{}", stderr_of(&plain));
    assert_eq!(
        std::fs::read(dir.join("paused.mcap")).unwrap(),
        std::fs::read(dir.join("plain.mcap")).unwrap(),
        "a run paused and stepped writes the log of a run nobody paused"
    );
}

#[test]
fn garbage_a_client_cut_off_mid_request_and_an_unknown_protocol_are_said_and_the_run_goes_on() {
    let dir = scratch("live-bad-clients");
    let served = serve(
        &dir,
        "run --duration 1 -o bad.mcap --live 127.0.0.1:0 --paused --speed max",
    );
    let address = served.url.trim_start_matches("ws://").to_string();
    // Not HTTP at all: answered 400 and closed.
    let mut garbage = TcpStream::connect(&address).unwrap();
    garbage.write_all(b"\x16\x03\x01\x00\xa5garbage\r\n\r\n").unwrap();
    let mut answer = String::new();
    let _ = BufReader::new(&garbage).read_line(&mut answer);
    assert!(answer.starts_with("HTTP/1.1 400"), "{answer:?}");
    // Half a request, then gone.
    let mut half = TcpStream::connect(&address).unwrap();
    half.write_all(b"GET / HTTP/1.1\r\nHost: 127.0.0.1\r\nUpgr")
        .unwrap();
    drop(half);
    // A WebSocket client that speaks some other protocol.
    match connect(&served.url, "some.other.protocol") {
        Err(tungstenite::Error::Http(response)) => assert_eq!(response.status(), 400),
        Err(e) => panic!("an unknown protocol: {e}"),
        Ok(_) => panic!("a client offering an unknown protocol was taken"),
    }
    // A good viewer still connects, and the run goes on to its end.
    let mut viewer = connect(&served.url, "foxglove.websocket.v1").unwrap();
    let mut frames = Vec::new();
    viewer.call("/laneplay/resume", vec![], &mut frames);
    let (code, stderr) = viewer.leave(served);
    assert_eq!(code, 0, "{stderr}");
    assert!(
        stderr.contains("live: a client at") && stderr.contains("not an HTTP request"),
        "{stderr}"
    );
    assert!(stderr.contains("closed in the middle of its request"), "{stderr}");
    assert!(dir.join("bad.mcap").is_file());
}

#[test]
fn a_port_in_use_is_said_and_the_run_goes_on_and_a_bad_address_is_a_usage_error() {
    let dir = scratch("live-port");
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let address = format!("127.0.0.1:{port}");
    let o = laneplay(
        &dir,
        &["run", "--duration", "1", "-o", "run.mcap", "--live", &address],
    );
    let e = stderr(&o);
    assert!(o.status.success(), "{e}");
    assert!(
        e.contains(&format!("cannot serve the live view on {address}")),
        "{e}"
    );
    assert!(e.contains("the run goes on without the live view"), "{e}");
    assert!(dir.join("run.mcap").is_file());

    let o = laneplay(
        &dir,
        &["run", "--duration", "1", "--no-log", "--live", "no such host:x"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("not an address to listen on"),
        "{}",
        stderr(&o)
    );
    // The scenario given after --live is taken for the address: said so.
    let demo = repo_root().join("scenarios/demo.toml");
    let demo = demo.to_str().unwrap();
    let o = laneplay(&dir, &["run", "--no-log", "--live", demo]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("give it before --live"), "{}", stderr(&o));
    let o = laneplay(&dir, &["run", "--no-log", "--speed", "2"]);
    assert_eq!(o.status.code(), Some(2), "--speed without --live: {}", stderr(&o));
    let o = laneplay(
        &dir,
        &["run", "--no-log", "--live", "127.0.0.1:0", "--speed", "0"],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
}

#[test]
fn view_serves_a_recorded_log_as_a_run_is_served() {
    let dir = scratch("live-view");
    let o = laneplay(&dir, &["run", "--duration", "3", "-o", "rec.mcap"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let served = serve(&dir, "view rec.mcap 127.0.0.1:0 --paused --once --speed 20");
    let mut viewer = connect(&served.url, "foxglove.websocket.v1").unwrap();
    let mut frames = Vec::new();
    viewer.call("/laneplay/state", vec![], &mut frames);
    // Channels are advertised as the log first uses them: step once to see them all.
    viewer.call("/laneplay/step", vec![], &mut frames);
    viewer.await_channels(&["/laneplay/events", "/laneplay/vehicles"]);
    // What came before the subscription is the late-join state; count from the resume on by
    // starting over: a fresh viewer subscribed while paused gets the latched topics at once.
    viewer.subscribe(None);
    viewer.drain(Duration::from_millis(300), &mut frames);
    let latched: BTreeMap<String, u64> = counts(&frames);
    for t in TOPICS {
        assert_eq!(latched.get(t), Some(&1), "the latest {t} at once: {latched:?}");
    }
    frames.clear();
    viewer.call("/laneplay/resume", vec![], &mut frames);
    viewer.read_until(&served, "the end of the log", &mut frames);
    viewer.drain(Duration::from_millis(500), &mut frames);
    viewer.decode_all(&frames);
    let (code, stderr) = viewer.leave(served);
    assert_eq!(code, 0, "{stderr}");
    // Everything after the first decision period, as the log holds it.
    let log = laneplay::log::read::LogFile::open(&dir.join("rec.mcap")).unwrap();
    let mut want = BTreeMap::new();
    for m in log.messages().unwrap() {
        let m = m.unwrap();
        if m.log_time_ns > 100_000_000 {
            *want.entry(m.topic().to_string()).or_insert(0u64) += 1;
        }
    }
    assert_eq!(counts(&frames), want);
}

#[test]
fn the_shipped_layouts_are_what_laneplay_layout_writes_and_fit_their_runs() {
    let dir = scratch("live-layouts");
    let root = repo_root();
    for (scenario, file) in [
        (None, "demo.json"),
        (Some("scenarios/mixed-traffic.toml"), "mixed-traffic.json"),
        (
            Some("scenarios/paper/traffic-section.toml"),
            "paper-traffic-section.json",
        ),
    ] {
        let mut args = vec!["layout".to_string()];
        args.extend(scenario.map(|s| root.join(s).display().to_string()));
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = laneplay(&dir, &args);
        assert!(o.status.success(), "{}", stderr(&o));
        let shipped = std::fs::read_to_string(root.join("docs/layouts").join(file)).unwrap();
        assert_eq!(
            stdout(&o),
            shipped,
            "docs/layouts/{file} is stale: laneplay layout {} -o docs/layouts/{file}",
            scenario.unwrap_or("")
        );
        let layout: serde_json::Value = serde_json::from_str(&shipped).unwrap();
        let panel = &layout["configById"]["3D!laneplay"];
        assert_eq!(
            panel["scene"]["transforms"]["lineWidth"], 0.0,
            "{file}: no transform lines"
        );
        assert_eq!(panel["layers"]["grid"]["visible"], false, "{file}: no grid");
    }
    let demo: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(root.join("docs/layouts/demo.json")).unwrap()).unwrap();
    assert_eq!(
        demo["configById"]["3D!laneplay"]["followTf"], "vehicle/v1",
        "the demo follows its ego"
    );
    // The paper's section is x 200..400 m of a 3-lane road: looked at from above, in its middle.
    let section: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(root.join("docs/layouts/paper-traffic-section.json")).unwrap(),
    )
    .unwrap();
    let camera = &section["configById"]["3D!laneplay"]["cameraState"];
    assert_eq!(camera["targetOffset"], serde_json::json!([300.0, -3.3, 0.0]));
    assert!(camera["phi"].as_f64().unwrap() < 1.0, "from above");
    assert_eq!(section["configById"]["3D!laneplay"]["followTf"], "world");
    // A log gives the layout of its own scenario.
    let o = laneplay(&dir, &["run", "--duration", "1", "-o", "demo.mcap"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let from_log = laneplay(&dir, &["layout", "demo.mcap"]);
    assert_eq!(
        stdout(&from_log),
        std::fs::read_to_string(root.join("docs/layouts/demo.json")).unwrap()
    );
}

#[test]
fn a_viewer_that_reads_nothing_loses_messages_itself_and_holds_up_neither_the_run_nor_the_log() {
    let dir = scratch("live-slow");
    let served = serve(
        &dir,
        "run --duration 120 -o slow.mcap --live 127.0.0.1:0 --paused --speed max",
    );
    let mut viewer = connect(&served.url, "foxglove.sdk.v1").unwrap();
    viewer.await_channels(&["/laneplay/events"]);
    viewer.subscribe(None);
    let mut frames = Vec::new();
    viewer.call("/laneplay/resume", vec![], &mut frames);
    // From here the viewer reads nothing: its socket fills, then its backlog, and the server
    // drops its oldest messages; the run goes on at full speed.
    let deadline = Instant::now() + Duration::from_secs(60);
    while !served.said("the run has ended") {
        assert!(
            Instant::now() < deadline,
            "a viewer that reads nothing held the run up: {}",
            served.stderr()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    viewer.drain(Duration::from_millis(1000), &mut frames);
    let (code, stderr) = viewer.leave(served);
    assert_eq!(code, 0, "{stderr}");
    let logged: u64 = log_counts(&dir.join("slow.mcap")).values().sum();
    assert!(
        (frames.len() as u64) < logged,
        "the viewer got {} of {logged} messages: it must have lost some",
        frames.len()
    );
    let plain = laneplay(&dir, &["run", "--duration", "120", "-o", "plain.mcap"]);
    assert!(plain.status.success(), "{}", stderr_of(&plain));
    assert_eq!(
        std::fs::read(dir.join("slow.mcap")).unwrap(),
        std::fs::read(dir.join("plain.mcap")).unwrap(),
        "the log has every message whatever a viewer takes"
    );
}
