//! The live server: the `foxglove` crate's WebSocket server (on a loopback port of its own),
//! reached through our port (`handshake`), with the log's channels, the pace controls as
//! services, and the latest road, scene, frames and vehicle states kept for clients that join
//! late. [`LiveServer::publish`] is what a run or a log being played calls for every message.

use std::collections::BTreeMap;
use std::net::{SocketAddr, TcpListener as StdListener, ToSocketAddrs};
use std::sync::atomic::AtomicUsize;
use std::sync::{Arc, Mutex};

use foxglove::websocket::service::{Request, Service, ServiceSchema};
use foxglove::websocket::{
    AnyClient, ChannelView, Client, GetParametersResponder, Parameter, ParameterHandler, ParameterValue,
    ServerListener, SetParametersResponder,
};
use foxglove::{ChannelBuilder, Context, PartialMetadata, RawChannel, Schema, WebSocketServer};

use super::control::{Control, PaceState, Speed};
use super::handshake;
use crate::log::format::topic;
use crate::log::sink::ChannelSpec;

/// Where `--live` serves when no address is given.
pub const DEFAULT_ADDRESS: &str = "127.0.0.1:8765";

/// Messages a client may fall behind by before its oldest are dropped (for it alone).
const BACKLOG: usize = 4096;

/// Topics whose latest message a client that joins late is sent at once: what the road looks
/// like now.
const LATCHED: [&str; 4] = [topic::ROAD, topic::SCENE, topic::TF, topic::VEHICLES];

#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error(
        "--live {given}: not an address to listen on ({why})\n  help: give HOST:PORT (127.0.0.1:8765, 0.0.0.0:9000) or a port (8765; 0 for any free port)"
    )]
    Address { given: String, why: String },
    #[error("cannot serve the live view on {address}: {cause}\n  help: {help}")]
    Bind {
        address: String,
        cause: String,
        help: &'static str,
    },
    #[error("the live server could not start: {0}")]
    Server(String),
}

/// What the server needs to know before it starts.
pub struct LiveOptions {
    /// `HOST:PORT` or a port (on 127.0.0.1).
    pub address: String,
    pub speed: Speed,
    /// One decision period: what the step service lets through.
    pub decision_period_s: f64,
    /// The run's SIGINT/SIGTERM flag, so a paused view still stops on Ctrl-C.
    pub stop: Option<Arc<AtomicUsize>>,
    /// Shown by viewers as the server's name.
    pub name: String,
}

/// The resolved address of `--live ADDR`.
pub fn resolve(given: &str) -> Result<SocketAddr, LiveError> {
    let bad = |why: String| LiveError::Address {
        given: given.to_string(),
        why,
    };
    let text = given.trim();
    let with_host = if text.parse::<u16>().is_ok() {
        format!("127.0.0.1:{text}")
    } else if let Some(port) = text.strip_prefix(':') {
        format!("127.0.0.1:{port}")
    } else {
        text.to_string()
    };
    let mut found = with_host.to_socket_addrs().map_err(|e| bad(e.to_string()))?;
    found.next().ok_or_else(|| bad("it names no address".to_string()))
}

/// One channel as the server has it, with the latest message when its topic is latched.
struct Published {
    channel: Arc<RawChannel>,
    latched: bool,
    latest: Option<Latest>,
}

struct Latest {
    log_time_ns: u64,
    data: Vec<u8>,
}

/// Channels by our id (the log's), and by the server's id for the subscribe callback. One lock
/// for both sending and keeping the latest, so a late client never gets an older message after
/// a newer one.
#[derive(Default)]
struct Channels {
    by_id: BTreeMap<u16, Published>,
    by_server_id: BTreeMap<u64, u16>,
}

struct LateJoin(Arc<Mutex<Channels>>);

impl ServerListener for LateJoin {
    fn on_subscribe(&self, client: Client, channel: ChannelView) {
        let channels = self.0.lock().unwrap_or_else(|p| p.into_inner());
        let Some(id) = channels.by_server_id.get(&u64::from(channel.id())) else {
            return;
        };
        if let Some(Published {
            channel,
            latest: Some(latest),
            ..
        }) = channels.by_id.get(id)
        {
            let meta = PartialMetadata {
                log_time: Some(latest.log_time_ns),
            };
            channel.log_with_meta_to_sink(&latest.data, meta, client.sink_id());
        }
    }
}

/// A live view being served. Dropping it stops the server.
pub struct LiveServer {
    // Declared first, dropped first: the server's tasks end before the runtime they run on.
    server: Option<foxglove::WebSocketServerHandle>,
    runtime: tokio::runtime::Runtime,
    context: Arc<Context>,
    channels: Arc<Mutex<Channels>>,
    control: Arc<Control>,
    address: SocketAddr,
}

impl LiveServer {
    /// Listen on the options' address and start the server. A port in use or an address that
    /// cannot be bound is an error that says so; the caller decides whether the run goes on.
    pub fn start(options: LiveOptions) -> Result<LiveServer, LiveError> {
        let wanted = resolve(&options.address)?;
        let listener = StdListener::bind(wanted).map_err(|e| bind_error(wanted, &e))?;
        let address = listener.local_addr().map_err(|e| bind_error(wanted, &e))?;
        listener
            .set_nonblocking(true)
            .map_err(|e| LiveError::Server(e.to_string()))?;
        // Two worker threads: the server's connections are light, and the run keeps its cores.
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(2)
            .thread_name("laneplay-live")
            .enable_all()
            .build()
            .map_err(|e| LiveError::Server(format!("no async runtime: {e}")))?;
        let control = Arc::new(Control::new(
            options.speed,
            options.decision_period_s,
            options.stop,
        ));
        let channels = Arc::new(Mutex::new(Channels::default()));
        let context = Context::new();
        let server = WebSocketServer::new()
            .name(options.name)
            .bind("127.0.0.1", 0)
            .context(&context)
            .tokio_runtime(runtime.handle())
            .message_backlog_size(BACKLOG)
            .services(services(&control))
            .parameter_handler(Arc::new(Parameters(Arc::clone(&control))))
            .listener(Arc::new(LateJoin(Arc::clone(&channels))))
            .start_blocking()
            .map_err(|e| LiveError::Server(e.to_string()))?;
        let upstream = SocketAddr::from(([127, 0, 0, 1], server.port()));
        let listener = {
            let _guard = runtime.enter();
            tokio::net::TcpListener::from_std(listener).map_err(|e| LiveError::Server(e.to_string()))?
        };
        runtime.spawn(handshake::serve(listener, upstream));
        Ok(LiveServer {
            server: Some(server),
            runtime,
            context,
            channels,
            control,
            address,
        })
    }

    /// Where clients connect.
    pub fn address(&self) -> SocketAddr {
        self.address
    }

    /// The URL to give a viewer.
    pub fn url(&self) -> String {
        format!("ws://{}", self.address)
    }

    pub fn control(&self) -> &Arc<Control> {
        &self.control
    }

    /// How many viewers are connected now.
    pub fn clients(&self) -> usize {
        self.server.as_ref().map_or(0, |s| s.client_count())
    }

    /// Advertise a channel under our id `id` (the log's channel id, so the two agree).
    pub fn add_channel(&self, id: u16, spec: &ChannelSpec<'_>) -> Result<(), LiveError> {
        let schema = (!spec.schema_name.is_empty())
            .then(|| Schema::new(spec.schema_name, spec.schema_encoding, spec.schema.to_vec()));
        let channel = ChannelBuilder::new(spec.topic)
            .message_encoding(spec.message_encoding)
            .schema(schema)
            .context(&self.context)
            .build_raw()
            .map_err(|e| LiveError::Server(format!("channel {}: {e}", spec.topic)))?;
        let mut channels = self.lock();
        channels.by_server_id.insert(u64::from(channel.id()), id);
        let latched = LATCHED.contains(&spec.topic);
        channels.by_id.insert(
            id,
            Published {
                channel,
                latched,
                latest: None,
            },
        );
        Ok(())
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Channels> {
        self.channels.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Show one message, when the pace says it is time (this is where a paused run waits).
    /// Never blocks on a client: one that cannot keep up loses its oldest messages.
    pub fn publish(&self, id: u16, log_time_ns: u64, data: &[u8]) {
        self.control.wait_for(log_time_ns);
        let mut channels = self.lock();
        let Some(published) = channels.by_id.get_mut(&id) else {
            return;
        };
        if published.latched {
            let latest = published.latest.get_or_insert_with(|| Latest {
                log_time_ns,
                data: Vec::with_capacity(data.len()),
            });
            latest.log_time_ns = log_time_ns;
            latest.data.clear();
            latest.data.extend_from_slice(data);
        }
        if published.channel.has_sinks() {
            let meta = PartialMetadata {
                log_time: Some(log_time_ns),
            };
            published.channel.log_with_meta(data, meta);
        }
    }
}

impl Drop for LiveServer {
    fn drop(&mut self) {
        if let Some(server) = self.server.take() {
            let shutdown = server.stop();
            let _ = self.runtime.block_on(async {
                tokio::time::timeout(std::time::Duration::from_secs(2), shutdown.wait()).await
            });
        }
    }
}

fn bind_error(address: SocketAddr, e: &std::io::Error) -> LiveError {
    let help = match e.kind() {
        std::io::ErrorKind::AddrInUse => {
            "another program (another laneplay --live?) listens there; give another port (--live 127.0.0.1:8766), or 0 for any free one"
        }
        std::io::ErrorKind::AddrNotAvailable => {
            "that address is not one of this machine's; give 127.0.0.1 (this machine only) or 0.0.0.0 (every interface)"
        }
        std::io::ErrorKind::PermissionDenied => "ports below 1024 need privileges; give a port above 1024",
        _ => "give another address or port",
    };
    LiveError::Bind {
        address: address.to_string(),
        cause: e.to_string(),
        help,
    }
}

/// The pace state as the control services answer it, ROS 1 serialised by [`STATE_MSG`]
/// (`bool` one byte, `float64` eight little-endian bytes).
pub fn encode_state(state: PaceState) -> Vec<u8> {
    let mut out = Vec::with_capacity(17);
    out.push(u8::from(state.paused));
    out.extend_from_slice(&state.time_s.to_le_bytes());
    out.extend_from_slice(&state.speed.unwrap_or(0.0).to_le_bytes());
    out
}

/// The services' answer, as a ROS 1 message definition.
pub const STATE_MSG: &str = "bool paused\nfloat64 time_s\nfloat64 speed  # 0: as fast as it goes\n";
/// `/laneplay/speed`'s request.
pub const SPEED_MSG: &str = "float64 speed  # a factor of real time; 0: as fast as it goes\n";

/// The speed a request or a parameter names: 0 is `max`.
fn speed_of(value: f64) -> Result<Speed, String> {
    if value == 0.0 {
        return Ok(Speed::Max);
    }
    Speed::parse(&value.to_string())
}

/// The control services. ROS 1 messages rather than JSON because the viewers that reach
/// furthest back (Foxglove Studio 1.x) read a service's schema only from the protocol's older
/// `requestSchema` field, which the crate leaves empty when a schema is given the newer way:
/// an empty JSON schema stops Studio 1.x from loading the connection at all, while an empty
/// ROS 1 definition is a message with no fields, which is what these requests are. Newer
/// viewers read the full schemas.
fn services(control: &Arc<Control>) -> Vec<Service> {
    let schema = |name: &str, request: &'static str| {
        ServiceSchema::new(name)
            .with_request(
                "ros1",
                Schema::new(format!("{name}_Request"), "ros1msg", request.as_bytes()),
            )
            .with_response(
                "ros1",
                Schema::new(format!("{name}_Response"), "ros1msg", STATE_MSG.as_bytes()),
            )
    };
    let simple = |name: &str, act: fn(&Control) -> PaceState| {
        let control = Arc::clone(control);
        Service::builder(name, schema("laneplay/Pace", ""))
            .handler_fn(move |_: Request| Ok::<_, String>(encode_state(act(&control))))
    };
    let set_speed = {
        let control = Arc::clone(control);
        Service::builder("/laneplay/speed", schema("laneplay/SetSpeed", SPEED_MSG)).handler_fn(
            move |r: Request| {
                let bytes: [u8; 8] = r.payload().try_into().map_err(|_| {
                    format!(
                        "a request of {} bytes: send one float64 (the speed, 0 for as fast as it goes)",
                        r.payload().len()
                    )
                })?;
                Ok::<_, String>(encode_state(
                    control.set_speed(speed_of(f64::from_le_bytes(bytes))?),
                ))
            },
        )
    };
    vec![
        simple("/laneplay/pause", Control::pause),
        simple("/laneplay/resume", Control::resume),
        simple("/laneplay/step", Control::step),
        simple("/laneplay/state", Control::state),
        set_speed,
    ]
}

/// The same controls as parameters, for viewers' parameter panels: `laneplay.paused` and
/// `laneplay.speed` (0: as fast as it goes) can be set, `laneplay.time_s` is read only.
struct Parameters(Arc<Control>);

const PAUSED: &str = "laneplay.paused";
const SPEED: &str = "laneplay.speed";
const TIME: &str = "laneplay.time_s";

impl Parameters {
    fn values(&self) -> Vec<Parameter> {
        let state = self.0.state();
        vec![
            Parameter::bool(PAUSED, state.paused),
            Parameter::float64(SPEED, state.speed.unwrap_or(0.0)),
            Parameter::float64(TIME, state.time_s),
        ]
    }
}

impl ParameterHandler for Parameters {
    fn get(&self, _: AnyClient, names: Vec<String>, _: Option<String>, responder: GetParametersResponder) {
        let all = self.values();
        responder.respond(
            all.into_iter()
                .filter(|p| names.is_empty() || names.contains(&p.name))
                .collect(),
        );
    }

    fn set(
        &self,
        _: AnyClient,
        parameters: Vec<Parameter>,
        _: Option<String>,
        responder: SetParametersResponder,
    ) {
        for p in &parameters {
            match (p.name.as_str(), &p.value) {
                (PAUSED, Some(ParameterValue::Bool(true))) => {
                    self.0.pause();
                }
                (PAUSED, Some(ParameterValue::Bool(false))) => {
                    self.0.resume();
                }
                (SPEED, Some(ParameterValue::Float64(x))) => {
                    if let Ok(speed) = speed_of(*x) {
                        self.0.set_speed(speed);
                    }
                }
                (SPEED, Some(ParameterValue::Integer(x))) => {
                    if let Ok(speed) = speed_of(*x as f64) {
                        self.0.set_speed(speed);
                    }
                }
                // Anything else (the time, an unknown name, a wrong type) is answered with the
                // values as they stand, which is how a viewer learns it was not taken.
                _ => {}
            }
        }
        let names: Vec<&str> = parameters.iter().map(|p| p.name.as_str()).collect();
        responder.respond(
            self.values()
                .into_iter()
                .filter(|p| names.contains(&p.name.as_str()))
                .collect(),
        );
    }
}
