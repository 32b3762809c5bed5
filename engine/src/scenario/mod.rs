//! Scenario files: TOML in, a validated [`Scenario`] out.
//!
//! A scenario is the whole input of a run besides the binaries: road, timing, recording
//! options, vehicle types, the plugin-driven vehicles and the props (vehicles on a set path
//! at a set speed). The file text is kept verbatim in [`ScenarioSource`] because the log
//! attaches it, so `laneplay replay` can re-run exactly what was run.
//!
//! # File layout
//!
//! ```toml
//! name = "demo"              # optional; defaults to the file stem ("scenario" without a path)
//! description = "..."        # optional
//! duration = 20.0            # s, default 20
//! seed = 1                   # integer >= 0, default 0; the CLI may override it
//!
//! [sim]
//! physics_dt = 0.01          # s, default 0.01
//! decision_period = 0.1      # s, default 0.1; a whole multiple of physics_dt
//!
//! [road]
//! lanes = 3                  # default 3; lane 1 is the leftmost
//! lane_width = 3.3           # m, default 3.3
//! length = 2000.0            # m, default 1000
//!
//! [record]
//! viewer_every = 1           # physics steps between viewer messages, default 1
//! icol_threshold = 0.01      # log collision-index pairs above this, default 0.01, in [0, 1]
//! track_pairs = [["v1", "v2"]] # the summary reports these pairs' peak I_col
//!
//! [perception]               # what drivers see (MODEL.md, Perception)
//! visibility = 100.0         # d_v, m, default 100
//! noise = true               # seeded Gaussian errors on perceived gaps and speeds, default on
//! boundary_recognition = true # Figure 4's rule for straddling vehicles, default on
//!
//! [vehicle_types.truck]      # any VehicleParams field; the rest keep the BMW 320i defaults
//! length_m = 12.0
//! mass_kg = 9000.0
//!
//! [[vehicle]]                # a vehicle driven by a plugin; one table per vehicle
//! id = "v1"                  # required, unique among vehicles and props
//! type = "car"               # default "car"
//! lane = 2                   # required, 1..=lanes
//! x = 0.0                    # required, m, centre of the vehicle, within [0, road length]
//! speed = "100 km/h"         # required; a number is m/s
//! desired_speed = "120 km/h" # default: the initial speed
//! q = 0.5                    # disposition in [0, 1], default 0.5
//! plugin = "idm"             # required: a bundled plugin name or a path to a .so
//! config = { T = 1.5 }       # a table, handed to the plugin as a JSON object; default {}
//!
//! [[prop]]                   # a vehicle on a set path at a set speed, no plugin
//! id = "p1"
//! type = "car"
//! lane = 1
//! x = 60.0
//! speed = "100 km/h"         # constant
//! lane_changes = [{ at = 5.0, to = 2, duration = 4.0 }]  # duration default 4 s
//! ```
//!
//! Rules that are choices rather than obvious consequences of the layout:
//!
//! - Speeds (`speed`, `desired_speed`) are a number in m/s or a string with a unit:
//!   `km/h` (or `kph`), `m/s`, `mph`, case-insensitive, space optional. A string without a
//!   unit is an error rather than silently m/s, because "100" most likely meant km/h.
//!   Every other quantity is a plain number in s or m.
//! - Every `[vehicle_types.NAME]` starts from `VehicleParams::default()` (BMW 320i), not
//!   from an overridden `car`, so one type's overrides never leak into another's.
//!   `[vehicle_types.car]` overrides the built-in car.
//! - Props' `lane_changes` may be written in any order; they are sorted by `at` and then
//!   checked: each goes to a lane in range that differs from the lane before it, and none
//!   starts before the previous one has finished. A change may skip lanes.
//! - Two vehicles (or props) overlap when they share a lane at t = 0 and
//!   |x1 - x2| < (len1 + len2) / 2; touching bumpers are allowed. The error is reported at
//!   whichever of the two comes later in the file.
//! - Validation stops at the first error: one clear message beats a cascade of follow-ups
//!   caused by the first mistake.
//!
//! Columns in error positions count characters, not bytes, as editors (and toml's own
//! messages) do.

use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use serde::Deserialize;
use serde::de::{self, Visitor};
use toml::Spanned;

use crate::world::vehicle::VehicleParams;

pub mod generated;

const DEFAULT_DURATION_S: f64 = 20.0;
const DEFAULT_PHYSICS_DT_S: f64 = 0.01;
const DEFAULT_DECISION_PERIOD_S: f64 = 0.1;
const DEFAULT_LANES: u32 = 3;
pub const DEFAULT_LANE_WIDTH_M: f64 = 3.3;
const DEFAULT_ROAD_LENGTH_M: f64 = 1000.0;
const DEFAULT_VIEWER_EVERY: u32 = 1;
const DEFAULT_ICOL_LOG_THRESHOLD: f64 = 0.01;
const DEFAULT_Q: f64 = 0.5;
const DEFAULT_LANE_CHANGE_DURATION_S: f64 = 4.0;
const DEFAULT_VEHICLE_TYPE: &str = "car";
/// Tolerance for "decision_period is a whole multiple of physics_dt": decimal steps such as
/// 0.1 / 0.01 are not exact in binary floating point.
const MULTIPLE_REL_TOL: f64 = 1e-9;
/// File label used in errors when the text did not come from a file.
const NO_PATH_LABEL: &str = "<scenario>";
const SPEED_UNITS_HELP: &str = "write a number in m/s (27.8) or a string with one of the units \
     km/h (or kph), m/s, mph, e.g. \"100 km/h\"";

// ---------------------------------------------------------------------------------------------
// Resolved types (what the engine uses)
// ---------------------------------------------------------------------------------------------

/// A validated scenario. Every value is in SI units and has passed the checks in this module.
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    pub duration_s: f64,
    pub seed: u64,
    pub physics_dt_s: f64,
    pub decision_period_s: f64,
    /// decision_period_s / physics_dt_s as an exact integer (>= 1), so the clock never has to
    /// compare floating-point times to decide when drivers decide.
    pub decision_every_steps: u32,
    pub road: RoadSpec,
    pub record: RecordSpec,
    pub perception: PerceptionSpec,
    /// `[traffic]`: density held by inflow and outflow (paper IV.D); None for a fixed cast.
    pub traffic: Option<TrafficSpec>,
    /// Every vehicle type by name, including the built-in `car`, resolved to parameters; the
    /// traffic experiments spawn vehicles by type name.
    pub vehicle_types: BTreeMap<String, VehicleParams>,
    pub vehicles: Vec<VehicleSpec>,
    pub props: Vec<PropSpec>,
    pub source: ScenarioSource,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RoadSpec {
    pub lanes: u32,
    pub lane_width_m: f64,
    pub length_m: f64,
}

/// `[traffic]`: the paper's micro-simulation section (IV.D). `density` vehicles are kept on the
/// road: placed with safe gaps at t = 0, and each one that leaves downstream (its centre passes
/// the road's end) is replaced by one entering upstream (rear at x = 0) as soon as its lane has
/// a safe gap. A run is one group passing: it ends when `density × groups` vehicles have left
/// (or at `duration`, whichever comes first).
#[derive(Debug, Clone, PartialEq)]
pub struct TrafficSpec {
    pub density: u32,
    pub groups: u32,
    pub spawn_speed: SpeedDist,
    /// Lanes a new vehicle may take, chosen uniformly.
    pub lanes: Vec<u32>,
    pub safe_gap: SafeGap,
    /// Who drives: each new vehicle draws an entry with probability `share`.
    pub population: Vec<PopulationEntry>,
}

/// How spawn speeds are drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SpeedDist {
    Fixed(f64),
    Uniform(f64, f64),
    /// Normal, truncated at `min` (never below 1 m/s).
    Normal {
        mean: f64,
        sd: f64,
        min: f64,
    },
}

/// Gap a vehicle needs to enter: gap > standstill + headway · v + closing · max(0, v - v_leader)
/// (MODEL.md, micro-simulation lesson a: 2 m + 1.5 s · v + 3 s · closing speed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SafeGap {
    pub standstill_m: f64,
    pub headway_s: f64,
    pub closing_s: f64,
}

impl Default for SafeGap {
    fn default() -> Self {
        SafeGap {
            standstill_m: 2.0,
            headway_s: 1.5,
            closing_s: 3.0,
        }
    }
}

impl SafeGap {
    /// The gap a follower at `v_follower` needs behind a leader at `v_leader`.
    pub fn needed(&self, v_follower: f64, v_leader: f64) -> f64 {
        self.standstill_m + self.headway_s * v_follower + self.closing_s * (v_follower - v_leader).max(0.0)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct PopulationEntry {
    pub share: f64,
    pub plugin: String,
    pub q: f64,
    pub config_json: String,
    pub vehicle_type: String,
    pub params: VehicleParams,
    pub span: SourceSpan,
}

/// `[perception]`: what drivers see (MODEL.md, Perception).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceptionSpec {
    /// d_v, the visibility distance (centre to centre), m. Default 100.
    pub visibility_m: f64,
    /// Seeded Gaussian errors on perceived gaps and speeds. Default on.
    pub noise: bool,
    /// The boundary-recognition rule of Figure 4 (a straddling vehicle is seen in the lane its
    /// recognition point has entered). Default on; off = a vehicle is in the lane of its centre.
    pub boundary_recognition: bool,
}

impl Default for PerceptionSpec {
    fn default() -> Self {
        PerceptionSpec {
            visibility_m: 100.0,
            noise: true,
            boundary_recognition: true,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub struct RecordSpec {
    /// Physics steps between viewer-topic messages (scene/road); 1 = every step.
    pub viewer_every: u32,
    /// Collision-index pairs above this are logged.
    pub icol_log_threshold: f64,
    /// Pairs of vehicle ids whose peak I_col the run summary reports (`pair_peak_icol`).
    pub track_pairs: Vec<(String, String)>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct VehicleSpec {
    pub id: String,
    pub vehicle_type: String,
    pub params: VehicleParams,
    /// 1 = leftmost.
    pub lane: u32,
    /// Longitudinal position of the centre.
    pub x_m: f64,
    pub speed_mps: f64,
    pub desired_speed_mps: f64,
    pub q: f64,
    pub plugin: String,
    /// The `config` table as a JSON object string.
    pub config_json: String,
    /// Where this vehicle's table starts (the `[[vehicle]]` header).
    pub span: SourceSpan,
}

/// A vehicle on a set path at a set speed, with no plugin.
#[derive(Debug, Clone, PartialEq)]
pub struct PropSpec {
    pub id: String,
    pub vehicle_type: String,
    pub params: VehicleParams,
    pub lane: u32,
    pub x_m: f64,
    /// Constant.
    pub speed_mps: f64,
    /// Sorted by time, non-overlapping, each to a lane other than the one before it.
    pub lane_changes: Vec<PropLaneChange>,
    pub span: SourceSpan,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PropLaneChange {
    pub t_s: f64,
    pub to_lane: u32,
    pub duration_s: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ScenarioSource {
    pub path: Option<PathBuf>,
    /// The exact file text.
    pub text: String,
}

/// A position in the scenario text, 1-based.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct SourceSpan {
    pub line: usize,
    pub column: usize,
}

/// A mistake in a scenario file. `line`/`column` are 1-based and point at the offending value
/// (or at the table, for a missing key or an overlap). They are 0 only when there is no
/// position to give (the file could not be read); Display then leaves them out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{message}{}", location(file, *line, *column), help_line(help))]
pub struct ScenarioError {
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub message: String,
    pub help: Option<String>,
}

fn location(file: &str, line: usize, column: usize) -> String {
    if line == 0 {
        format!("{file}: ")
    } else {
        format!("{file}:{line}:{column}: ")
    }
}

fn help_line(help: &Option<String>) -> String {
    help.as_ref()
        .map(|h| format!("\n  help: {h}"))
        .unwrap_or_default()
}

impl ScenarioError {
    /// Replaces the file label, for callers whose text has no path (e.g. "<embedded demo>").
    pub fn with_file(mut self, file: impl Into<String>) -> Self {
        self.file = file.into();
        self
    }
}

/// 1-based (line, column) of a byte offset; the column counts characters. Offsets past the
/// end or inside a multi-byte character are clamped rather than panicking, because spans come
/// from another crate.
pub fn line_col(text: &str, byte_offset: usize) -> (usize, usize) {
    let mut offset = byte_offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = before.matches('\n').count() + 1;
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

impl Scenario {
    /// Parses and validates scenario text. `path` is only used for error messages, the
    /// default name and [`ScenarioSource::path`]; nothing is read from it.
    pub fn from_str(text: &str, path: Option<&Path>) -> Result<Scenario, ScenarioError> {
        let ctx = Ctx {
            text,
            file: path.map_or_else(|| NO_PATH_LABEL.to_owned(), |p| p.display().to_string()),
            line_starts: line_starts(text),
        };
        let raw: RawScenario = toml::from_str(text).map_err(|e| ctx.toml_error(&e))?;
        resolve(&ctx, raw, path)
    }

    /// Reads and parses a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = read_toml_file(path, "scenario")?;
        Scenario::from_str(&text, Some(path))
    }
}

/// The text of a TOML file (a scenario or a sweep: `what`), or an error that says why it cannot
/// be read, and for text that is not UTF-8, where.
pub fn read_toml_file(path: &Path, what: &str) -> Result<String, ScenarioError> {
    let file = path.display().to_string();
    let bytes = std::fs::read(path).map_err(|e| ScenarioError {
        file: file.clone(),
        line: 0,
        column: 0,
        message: format!("cannot read {what} file: {e}"),
        help: Some("check the path and that the file is readable".to_owned()),
    })?;
    String::from_utf8(bytes).map_err(|e| {
        let valid = e.utf8_error().valid_up_to();
        // Only the valid prefix can be measured in characters.
        let prefix = String::from_utf8_lossy(&e.as_bytes()[..valid]);
        let (line, column) = line_col(&prefix, valid);
        ScenarioError {
            file,
            line,
            column,
            message: "the file is not valid UTF-8".to_owned(),
            help: Some("TOML files must be UTF-8; re-save the file with that encoding".into()),
        }
    })
}

// ---------------------------------------------------------------------------------------------
// Raw serde types (what the file says), with spans where validation needs them
// ---------------------------------------------------------------------------------------------

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: Option<Spanned<String>>,
    description: Option<String>,
    duration: Option<Spanned<f64>>,
    seed: Option<Spanned<i64>>,
    sim: Option<RawSim>,
    road: Option<RawRoad>,
    record: Option<RawRecord>,
    perception: Option<RawPerception>,
    traffic: Option<Spanned<RawTraffic>>,
    #[serde(default)]
    vehicle_types: BTreeMap<Spanned<String>, Spanned<VehicleParams>>,
    #[serde(default)]
    vehicle: Vec<Spanned<RawVehicle>>,
    #[serde(default)]
    prop: Vec<Spanned<RawProp>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawSim {
    physics_dt: Option<Spanned<f64>>,
    decision_period: Option<Spanned<f64>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawRoad {
    // Integers are read as i64 (TOML's integer type) so that a negative value gets this
    // module's message instead of serde's "expected u32".
    lanes: Option<Spanned<i64>>,
    lane_width: Option<Spanned<f64>>,
    length: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTraffic {
    density: Spanned<i64>,
    groups: Option<Spanned<i64>>,
    spawn_speed: Spanned<RawSpeedDist>,
    lanes: Option<Spanned<Vec<i64>>>,
    safe_gap: Option<RawSafeGap>,
    #[serde(default)]
    population: Vec<Spanned<RawPopulation>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpeedDist {
    fixed: Option<Spanned<Speed>>,
    uniform: Option<Vec<Spanned<Speed>>>,
    normal: Option<RawNormalSpeed>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawNormalSpeed {
    mean: Spanned<Speed>,
    sd: Spanned<Speed>,
    min: Option<Spanned<Speed>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSafeGap {
    standstill: Option<Spanned<f64>>,
    headway: Option<Spanned<f64>>,
    closing: Option<Spanned<f64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawPopulation {
    share: Spanned<f64>,
    plugin: Spanned<String>,
    q: Option<Spanned<f64>>,
    config: Option<Spanned<toml::Value>>,
    #[serde(rename = "type")]
    vehicle_type: Option<Spanned<String>>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawPerception {
    visibility: Option<Spanned<f64>>,
    noise: Option<bool>,
    boundary_recognition: Option<bool>,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RawRecord {
    viewer_every: Option<Spanned<i64>>,
    icol_threshold: Option<Spanned<f64>>,
    track_pairs: Option<Vec<Spanned<(String, String)>>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawVehicle {
    id: Spanned<String>,
    #[serde(rename = "type")]
    vehicle_type: Option<Spanned<String>>,
    lane: Spanned<i64>,
    x: Spanned<f64>,
    speed: Spanned<Speed>,
    desired_speed: Option<Spanned<Speed>>,
    q: Option<Spanned<f64>>,
    plugin: Spanned<String>,
    config: Option<Spanned<toml::Value>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawProp {
    id: Spanned<String>,
    #[serde(rename = "type")]
    vehicle_type: Option<Spanned<String>>,
    lane: Spanned<i64>,
    x: Spanned<f64>,
    speed: Spanned<Speed>,
    #[serde(default)]
    lane_changes: Vec<Spanned<RawLaneChange>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawLaneChange {
    at: Spanned<f64>,
    to: Spanned<i64>,
    duration: Option<Spanned<f64>>,
}

/// A speed as written: the unit is resolved during validation, where the span is at hand.
enum Speed {
    Number(f64),
    Text(String),
}

impl<'de> Deserialize<'de> for Speed {
    fn deserialize<D: de::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct SpeedVisitor;
        impl Visitor<'_> for SpeedVisitor {
            type Value = Speed;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a speed: a number in m/s or a string with a unit such as \"100 km/h\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Speed, E> {
                Ok(Speed::Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Speed, E> {
                Ok(Speed::Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Speed, E> {
                Ok(Speed::Number(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Speed, E> {
                Ok(Speed::Text(v.to_owned()))
            }
        }
        deserializer.deserialize_any(SpeedVisitor)
    }
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

struct Ctx<'a> {
    text: &'a str,
    file: String,
    /// Byte offset of the start of every line, so the position of each of thousands of
    /// vehicles is a binary search, not a scan from the top of the file.
    line_starts: Vec<usize>,
}

fn line_starts(text: &str) -> Vec<usize> {
    std::iter::once(0)
        .chain(text.match_indices('\n').map(|(i, _)| i + 1))
        .collect()
}

type Result<T, E = ScenarioError> = std::result::Result<T, E>;

impl Ctx<'_> {
    fn err(&self, span: Range<usize>, message: impl Into<String>, help: Option<String>) -> ScenarioError {
        let (line, column) = line_col(self.text, span.start);
        ScenarioError {
            file: self.file.clone(),
            line,
            column,
            message: message.into(),
            help,
        }
    }

    fn source_span(&self, span: Range<usize>) -> SourceSpan {
        let mut offset = span.start.min(self.text.len());
        while !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let line = self.line_starts.partition_point(|&s| s <= offset);
        let start = self.line_starts[line - 1];
        let column = self.text[start..offset].chars().count() + 1;
        SourceSpan { line, column }
    }

    fn toml_error(&self, e: &toml::de::Error) -> ScenarioError {
        let message = plain_toml_message(e.message());
        let help = if message.starts_with("unknown field") {
            Some("remove the key or correct its spelling".to_owned())
        } else if let Some(rest) = message.strip_prefix("missing field ") {
            Some(format!("add {} to this table", rest.trim()))
        } else if message.starts_with("invalid type") {
            Some("numbers are written without quotes; only speeds may be strings (\"100 km/h\")".to_owned())
        } else if message.starts_with("string values must be quoted") {
            Some(
                "quote text, e.g. plugin = \"idm\"; durations are plain numbers in s, lengths in m"
                    .to_owned(),
            )
        } else if message.starts_with("duplicate key") {
            Some("each key may appear once per table".to_owned())
        } else {
            None
        };
        self.err(e.span().unwrap_or(0..0), message, help)
    }

    fn finite(&self, v: &Spanned<f64>, what: &str) -> Result<f64> {
        let x = *v.get_ref();
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(
                v.span(),
                format!("{what} must be a finite number, not {}", num(x)),
                Some("TOML accepts nan and inf, but a scenario needs an actual value".to_owned()),
            ))
        }
    }

    fn positive(&self, v: &Spanned<f64>, what: &str, help: &str) -> Result<f64> {
        let x = self.finite(v, what)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(
                v.span(),
                format!("{what} must be greater than 0, not {}", num(x)),
                Some(help.to_owned()),
            ))
        }
    }

    fn speed(&self, v: &Spanned<Speed>, what: &str) -> Result<f64> {
        let mps = match v.get_ref() {
            Speed::Number(x) => *x,
            Speed::Text(s) => parse_speed(s).map_err(|message| {
                self.err(
                    v.span(),
                    format!("{what}: {message}"),
                    Some(SPEED_UNITS_HELP.to_owned()),
                )
            })?,
        };
        if !mps.is_finite() {
            return Err(self.err(
                v.span(),
                format!("{what} must be a finite number, not {}", num(mps)),
                Some("TOML accepts nan and inf, but a scenario needs an actual value".to_owned()),
            ));
        }
        if mps < 0.0 {
            return Err(self.err(
                v.span(),
                format!("{what} must not be negative, not {} m/s", num(mps)),
                Some("vehicles drive in the +x direction; give a speed of 0 or more".to_owned()),
            ));
        }
        Ok(mps)
    }

    fn lane(&self, v: &Spanned<i64>, who: &str, lanes: u32) -> Result<u32> {
        let lane = *v.get_ref();
        match u32::try_from(lane) {
            Ok(l) if (1..=lanes).contains(&l) => Ok(l),
            _ => Err(self.err(
                v.span(),
                format!("{who}: lane {lane} is out of range: the road has lanes 1..={lanes} (1 = leftmost)"),
                Some(format!(
                    "use a lane from 1 to {lanes}, or add lanes with `lanes` in [road]"
                )),
            )),
        }
    }
}

/// Rewrites serde's Rust type names, which mean nothing to someone writing TOML.
fn plain_toml_message(message: &str) -> String {
    let mut m = message.trim().replace('\n', "; ");
    for (rust, plain) in [
        ("expected i64", "expected an integer"),
        ("expected u64", "expected an integer"),
        ("expected u32", "expected an integer"),
        ("expected f64", "expected a number"),
    ] {
        m = m.replace(rust, plain);
    }
    m
}

fn with_article(noun: &str) -> String {
    let article = if noun.starts_with(['a', 'e', 'i', 'o', 'u']) {
        "an"
    } else {
        "a"
    };
    format!("{article} {noun}")
}

/// Formats a number for messages: 9 significant decimals at most, so 3 * 0.01 prints as
/// 0.03 rather than 0.030000000000000002.
fn num(x: f64) -> String {
    if !x.is_finite() {
        return format!("{x}");
    }
    let s = format!("{x:.9}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" { "0".to_owned() } else { s.to_owned() }
}

/// Converts "100 km/h", "27.8m/s", "60 MPH" to m/s. The error text names what was wrong.
fn parse_speed(s: &str) -> Result<f64, String> {
    let t = s.trim();
    let split = t
        .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '+' | '-' | 'e' | 'E')))
        .unwrap_or(t.len());
    let (number, unit) = t.split_at(split);
    let unit: String = unit.chars().filter(|c| !c.is_whitespace()).collect();
    let Ok(value) = number.parse::<f64>() else {
        return Err(format!(
            "cannot read {s:?} as a speed: it must start with a number"
        ));
    };
    let factor = match unit.to_ascii_lowercase().as_str() {
        "m/s" => 1.0,
        "km/h" | "kph" => 1.0 / 3.6,
        "mph" => 0.44704,
        "" => {
            return Err(format!(
                "speed {s:?} has no unit (a quoted speed needs one; a bare number is m/s)"
            ));
        }
        _ => return Err(format!("unknown speed unit {unit:?} in {s:?}")),
    };
    Ok(value * factor)
}

/// The TOML value as JSON. Datetimes become their TOML text; non-finite floats have no JSON
/// form and are refused rather than turned into null behind the plugin's back.
fn toml_to_json(v: &toml::Value, path: &str) -> Result<serde_json::Value, String> {
    use serde_json::Value as J;
    Ok(match v {
        toml::Value::String(s) => J::String(s.clone()),
        toml::Value::Integer(i) => J::from(*i),
        toml::Value::Float(f) => match serde_json::Number::from_f64(*f) {
            Some(n) => J::Number(n),
            None => return Err(format!("`{path}` is {f}, which JSON cannot represent")),
        },
        toml::Value::Boolean(b) => J::Bool(*b),
        toml::Value::Datetime(d) => J::String(d.to_string()),
        toml::Value::Array(a) => J::Array(
            a.iter()
                .enumerate()
                .map(|(i, x)| toml_to_json(x, &format!("{path}[{i}]")))
                .collect::<Result<_, _>>()?,
        ),
        toml::Value::Table(t) => J::Object(
            t.iter()
                .map(|(k, x)| Ok((k.clone(), toml_to_json(x, &format!("{path}.{k}"))?)))
                .collect::<Result<_, String>>()?,
        ),
    })
}

/// Span of `vehicle_types.TYPE.FIELD`, found by re-parsing into toml's spanned document
/// tree. Only done on the error path; deserialising `VehicleParams` directly keeps the
/// accepted fields in step with the struct.
fn vehicle_type_field_span(text: &str, type_name: &str, field: &str) -> Option<Range<usize>> {
    let root = toml::de::DeTable::parse(text).ok()?;
    let types = root.get_ref().get("vehicle_types")?.get_ref().as_table()?;
    let ty = types.get(type_name)?.get_ref().as_table()?;
    Some(ty.get(field)?.span())
}

/// What the placement checks need from a vehicle or a prop.
struct Placed<'a> {
    kind: &'static str,
    id: &'a Spanned<String>,
    table: Range<usize>,
    lane: u32,
    x_m: f64,
    length_m: f64,
}

fn resolve(ctx: &Ctx, raw: RawScenario, path: Option<&Path>) -> Result<Scenario> {
    let name = match &raw.name {
        Some(n) if n.get_ref().trim().is_empty() => {
            return Err(ctx.err(
                n.span(),
                "`name` must not be empty",
                Some("give the scenario a short name, or leave `name` out to use the file name".into()),
            ));
        }
        Some(n) => n.get_ref().clone(),
        None => path
            .and_then(|p| p.file_stem())
            .map_or_else(|| "scenario".to_owned(), |s| s.to_string_lossy().into_owned()),
    };

    let physics_dt_s = match &raw.sim.as_ref().and_then(|s| s.physics_dt.as_ref()) {
        Some(v) => ctx.positive(v, "`physics_dt`", "the physics step is in seconds, e.g. 0.01")?,
        None => DEFAULT_PHYSICS_DT_S,
    };
    let decision_period_s = match &raw.sim.as_ref().and_then(|s| s.decision_period.as_ref()) {
        Some(v) => ctx.positive(
            v,
            "`decision_period`",
            "the decision period is in seconds, e.g. 0.1 (10 Hz)",
        )?,
        None => DEFAULT_DECISION_PERIOD_S,
    };
    let decision_every_steps = {
        let ratio = decision_period_s / physics_dt_s;
        let n = ratio.round();
        let whole = n >= 1.0
            && n <= f64::from(u32::MAX)
            && (decision_period_s - n * physics_dt_s).abs() <= MULTIPLE_REL_TOL * decision_period_s;
        if !whole {
            // With both defaults the check passes, so at least one of the two was written.
            let sim = raw.sim.as_ref();
            let span = sim
                .and_then(|s| s.decision_period.as_ref())
                .or(sim.and_then(|s| s.physics_dt.as_ref()))
                .map_or(0..0, |v| v.span());
            let lo = ratio.floor().max(1.0);
            let suggestion = if lo == ratio.ceil().max(1.0) {
                format!("{} s", num(lo * physics_dt_s))
            } else {
                format!(
                    "{} s or {} s",
                    num(lo * physics_dt_s),
                    num(ratio.ceil() * physics_dt_s)
                )
            };
            return Err(ctx.err(
                span,
                format!(
                    "decision_period ({} s) is not a whole multiple of physics_dt ({} s)",
                    num(decision_period_s),
                    num(physics_dt_s)
                ),
                Some(format!(
                    "drivers decide every n physics steps; use e.g. decision_period = {suggestion}"
                )),
            ));
        }
        n as u32
    };

    let duration_s = match &raw.duration {
        Some(v) => {
            let d = ctx.positive(v, "`duration`", "the run length is in seconds, e.g. 20.0")?;
            if d < physics_dt_s {
                return Err(ctx.err(
                    v.span(),
                    format!(
                        "`duration` ({} s) is shorter than one physics step ({} s)",
                        num(d),
                        num(physics_dt_s)
                    ),
                    Some("the run would not take a single step; make it longer".to_owned()),
                ));
            }
            d
        }
        None => DEFAULT_DURATION_S,
    };

    let seed = match &raw.seed {
        Some(v) => u64::try_from(*v.get_ref()).map_err(|_| {
            ctx.err(
                v.span(),
                format!("`seed` must be 0 or more, not {}", v.get_ref()),
                Some("any non-negative integer works; the same seed gives the same run".into()),
            )
        })?,
        None => 0,
    };

    let road_raw = raw.road.unwrap_or_default();
    let lanes = match &road_raw.lanes {
        Some(v) => match u32::try_from(*v.get_ref()) {
            Ok(l) if l >= 1 => l,
            _ => {
                return Err(ctx.err(
                    v.span(),
                    format!("`lanes` must be at least 1, not {}", v.get_ref()),
                    Some("the number of lanes of the road, e.g. 3".to_owned()),
                ));
            }
        },
        None => DEFAULT_LANES,
    };
    let road = RoadSpec {
        lanes,
        lane_width_m: match &road_raw.lane_width {
            Some(v) => ctx.positive(v, "`lane_width`", "the lane width is in metres, e.g. 3.3")?,
            None => DEFAULT_LANE_WIDTH_M,
        },
        length_m: match &road_raw.length {
            Some(v) => ctx.positive(v, "`length`", "the road length is in metres, e.g. 1000.0")?,
            None => DEFAULT_ROAD_LENGTH_M,
        },
    };

    let record_raw = raw.record.unwrap_or_default();
    let record = RecordSpec {
        viewer_every: match &record_raw.viewer_every {
            Some(v) => match u32::try_from(*v.get_ref()) {
                Ok(n) if n >= 1 => n,
                _ => {
                    return Err(ctx.err(
                        v.span(),
                        format!("`viewer_every` must be at least 1, not {}", v.get_ref()),
                        Some("1 sends viewer messages every physics step, 10 every tenth".into()),
                    ));
                }
            },
            None => DEFAULT_VIEWER_EVERY,
        },
        icol_log_threshold: match &record_raw.icol_threshold {
            Some(v) => {
                let t = ctx.finite(v, "`icol_threshold`")?;
                if !(0.0..=1.0).contains(&t) {
                    return Err(ctx.err(
                        v.span(),
                        format!("`icol_threshold` must be in [0, 1], not {}", num(t)),
                        Some("the collision possibility index runs from 0 to 1 (overlap)".into()),
                    ));
                }
                t
            }
            None => DEFAULT_ICOL_LOG_THRESHOLD,
        },
        track_pairs: Vec::new(),
    };
    let track_pairs_raw = record_raw.track_pairs.clone().unwrap_or_default();

    let perception_raw = raw.perception.unwrap_or_default();
    let perception_default = PerceptionSpec::default();
    let perception = PerceptionSpec {
        visibility_m: match &perception_raw.visibility {
            Some(v) => ctx.positive(
                v,
                "`visibility`",
                "the visibility distance d_v is in metres, e.g. 100.0",
            )?,
            None => perception_default.visibility_m,
        },
        noise: perception_raw.noise.unwrap_or(perception_default.noise),
        boundary_recognition: perception_raw
            .boundary_recognition
            .unwrap_or(perception_default.boundary_recognition),
    };

    let mut vehicle_types = BTreeMap::from([(DEFAULT_VEHICLE_TYPE.to_owned(), VehicleParams::default())]);
    for (type_name, params) in &raw.vehicle_types {
        if let Some((field, value)) = params.get_ref().first_invalid() {
            let span = vehicle_type_field_span(ctx.text, type_name.get_ref(), field)
                .unwrap_or_else(|| params.span());
            return Err(ctx.err(
                span,
                format!(
                    "vehicle type `{}`: `{field}` must be a positive finite number, not {}",
                    type_name.get_ref(),
                    num(value)
                ),
                Some("vehicle parameters are SI values greater than 0; the unit ends the name".into()),
            ));
        }
        vehicle_types.insert(type_name.get_ref().clone(), *params.get_ref());
    }
    let resolve_type = |t: &Option<Spanned<String>>, who: &str| -> Result<(String, VehicleParams)> {
        let Some(t) = t else {
            // `car` is always in the map; the fallback only avoids an index that could panic.
            let car = vehicle_types
                .get(DEFAULT_VEHICLE_TYPE)
                .copied()
                .unwrap_or_default();
            return Ok((DEFAULT_VEHICLE_TYPE.to_owned(), car));
        };
        match vehicle_types.get(t.get_ref()) {
            Some(p) => Ok((t.get_ref().clone(), *p)),
            None => {
                let known: Vec<&str> = vehicle_types.keys().map(String::as_str).collect();
                Err(ctx.err(
                    t.span(),
                    format!(
                        "{who}: unknown vehicle type `{}`; known types: {}",
                        t.get_ref(),
                        known.join(", ")
                    ),
                    Some(format!(
                        "use one of the known types or define it in a [vehicle_types.{}] table",
                        t.get_ref()
                    )),
                ))
            }
        }
    };
    let check_id = |id: &Spanned<String>, kind: &str| -> Result<()> {
        if id.get_ref().trim().is_empty() {
            return Err(ctx.err(
                id.span(),
                format!("{kind} `id` must not be empty"),
                Some("give every vehicle and prop a short unique id such as \"v1\"".into()),
            ));
        }
        Ok(())
    };
    let check_x = |x: &Spanned<f64>, who: &str| -> Result<f64> {
        let v = ctx.finite(x, &format!("{who}: `x`"))?;
        if !(0.0..=road.length_m).contains(&v) {
            return Err(ctx.err(
                x.span(),
                format!(
                    "{who} is off the road: x = {} m, but the road runs from x = 0 to x = {} m",
                    num(v),
                    num(road.length_m)
                ),
                Some(format!(
                    "place it within 0..={} or lengthen the road with `length` in [road]",
                    num(road.length_m)
                )),
            ));
        }
        Ok(v)
    };

    let mut vehicles = Vec::with_capacity(raw.vehicle.len());
    for table in &raw.vehicle {
        let v = table.get_ref();
        check_id(&v.id, "vehicle")?;
        let who = format!("vehicle `{}`", v.id.get_ref());
        let (vehicle_type, params) = resolve_type(&v.vehicle_type, &who)?;
        let lane = ctx.lane(&v.lane, &who, road.lanes)?;
        let x_m = check_x(&v.x, &who)?;
        let speed_mps = ctx.speed(&v.speed, &format!("{who}: `speed`"))?;
        let desired_speed_mps = match &v.desired_speed {
            Some(d) => ctx.speed(d, &format!("{who}: `desired_speed`"))?,
            None => speed_mps,
        };
        let q = match &v.q {
            Some(q) => check_q(ctx, q, &who)?,
            None => DEFAULT_Q,
        };
        if v.plugin.get_ref().trim().is_empty() {
            return Err(ctx.err(
                v.plugin.span(),
                format!("{who}: `plugin` must not be empty"),
                Some("name a bundled plugin such as \"idm\" or give a path to a .so".into()),
            ));
        }
        let config_json = config_to_json(ctx, v.config.as_ref(), &who)?;
        vehicles.push(VehicleSpec {
            id: v.id.get_ref().clone(),
            vehicle_type,
            params,
            lane,
            x_m,
            speed_mps,
            desired_speed_mps,
            q,
            plugin: v.plugin.get_ref().clone(),
            config_json,
            span: ctx.source_span(table.span()),
        });
    }

    let traffic = match &raw.traffic {
        None => None,
        Some(t) => Some(resolve_traffic(ctx, t, road.lanes, &resolve_type)?),
    };

    let mut props = Vec::with_capacity(raw.prop.len());
    for table in &raw.prop {
        let p = table.get_ref();
        check_id(&p.id, "prop")?;
        let who = format!("prop `{}`", p.id.get_ref());
        let (vehicle_type, params) = resolve_type(&p.vehicle_type, &who)?;
        let lane = ctx.lane(&p.lane, &who, road.lanes)?;
        let x_m = check_x(&p.x, &who)?;
        let speed_mps = ctx.speed(&p.speed, &format!("{who}: `speed`"))?;
        let lane_changes = resolve_lane_changes(ctx, &p.lane_changes, &who, lane, road.lanes)?;
        props.push(PropSpec {
            id: p.id.get_ref().clone(),
            vehicle_type,
            params,
            lane,
            x_m,
            speed_mps,
            lane_changes,
            span: ctx.source_span(table.span()),
        });
    }

    // Vehicles and props may be interleaved in the file; "the second one" means the later
    // one in the file, so order them by position before the pairwise checks.
    let mut placed: Vec<Placed> = raw
        .vehicle
        .iter()
        .zip(&vehicles)
        .map(|(t, v)| Placed {
            kind: "vehicle",
            id: &t.get_ref().id,
            table: t.span(),
            lane: v.lane,
            x_m: v.x_m,
            length_m: v.params.length_m,
        })
        .chain(raw.prop.iter().zip(&props).map(|(t, p)| Placed {
            kind: "prop",
            id: &t.get_ref().id,
            table: t.span(),
            lane: p.lane,
            x_m: p.x_m,
            length_m: p.params.length_m,
        }))
        .collect();
    placed.sort_by_key(|p| p.table.start);
    check_placement(ctx, &placed)?;
    let mut record = record;
    for pair in &track_pairs_raw {
        let (a, b) = pair.get_ref();
        for id in [a, b] {
            if !placed.iter().any(|p| p.id.get_ref() == id) {
                return Err(ctx.err(
                    pair.span(),
                    format!("`track_pairs` names `{id}`, which is no vehicle or prop of this scenario"),
                    Some("write pairs of ids from the [[vehicle]] and [[prop]] tables, e.g. [[\"v1\", \"v2\"]]".into()),
                ));
            }
        }
        if a == b {
            return Err(ctx.err(
                pair.span(),
                format!("`track_pairs` pairs `{a}` with itself"),
                None,
            ));
        }
        record.track_pairs.push((a.clone(), b.clone()));
    }

    Ok(Scenario {
        name,
        description: raw.description.unwrap_or_default(),
        duration_s,
        seed,
        physics_dt_s,
        decision_period_s,
        decision_every_steps,
        road,
        record,
        perception,
        traffic,
        vehicle_types,
        vehicles,
        props,
        source: ScenarioSource {
            path: path.map(Path::to_path_buf),
            text: ctx.text.to_owned(),
        },
    })
}

fn resolve_lane_changes(
    ctx: &Ctx,
    raw: &[Spanned<RawLaneChange>],
    who: &str,
    start_lane: u32,
    lanes: u32,
) -> Result<Vec<PropLaneChange>> {
    let mut checked = Vec::with_capacity(raw.len());
    for c in raw {
        let c = c.get_ref();
        let at = ctx.finite(&c.at, &format!("{who}: lane change `at`"))?;
        if at < 0.0 {
            return Err(ctx.err(
                c.at.span(),
                format!("{who}: lane change `at` must be 0 or more, not {} s", num(at)),
                Some("`at` is the simulation time in seconds when the change starts".into()),
            ));
        }
        let duration_s = match &c.duration {
            Some(d) => ctx.positive(
                d,
                &format!("{who}: lane change `duration`"),
                "the time the lane change takes, in seconds (default 4.0)",
            )?,
            None => DEFAULT_LANE_CHANGE_DURATION_S,
        };
        let to_lane = ctx.lane(&c.to, &format!("{who}: lane change `to`"), lanes)?;
        checked.push((
            c,
            PropLaneChange {
                t_s: at,
                to_lane,
                duration_s,
            },
        ));
    }
    // Stable, so changes written at the same time keep file order and then fail the overlap
    // check below with a message about the second one.
    checked.sort_by(|a, b| a.1.t_s.total_cmp(&b.1.t_s));

    let mut lane = start_lane;
    let mut previous: Option<PropLaneChange> = None;
    for (raw_change, change) in &checked {
        if let Some(prev) = previous {
            let prev_end = prev.t_s + prev.duration_s;
            if change.t_s < prev_end {
                return Err(ctx.err(
                    raw_change.at.span(),
                    format!(
                        "{who}: the lane change at {} s starts before the one at {} s ends ({} s)",
                        num(change.t_s),
                        num(prev.t_s),
                        num(prev_end)
                    ),
                    Some(format!(
                        "start it at {} s or later, or shorten the earlier change's `duration`",
                        num(prev_end)
                    )),
                ));
            }
        }
        if change.to_lane == lane {
            return Err(ctx.err(
                raw_change.to.span(),
                format!(
                    "{who}: the lane change at {} s goes to lane {lane}, the lane it is already in",
                    num(change.t_s)
                ),
                Some("remove this change or give it a different `to`".into()),
            ));
        }
        lane = change.to_lane;
        previous = Some(*change);
    }
    Ok(checked.into_iter().map(|(_, c)| c).collect())
}

/// A disposition value in [0, 1].
fn check_q(ctx: &Ctx, q: &Spanned<f64>, who: &str) -> Result<f64> {
    let x = ctx.finite(q, &format!("{who}: `q`"))?;
    if !(0.0..=1.0).contains(&x) {
        return Err(ctx.err(
            q.span(),
            format!("{who}: `q` must be in [0, 1], not {}", num(x)),
            Some("q is the disposition: 0 = cautious, 0.5 = normal, 1 = aggressive".into()),
        ));
    }
    Ok(x)
}

/// A plugin `config` table as the JSON object string plugins receive ("{}" when absent).
fn config_to_json(ctx: &Ctx, config: Option<&Spanned<toml::Value>>, who: &str) -> Result<String> {
    match config {
        None => Ok("{}".to_owned()),
        Some(c) => {
            let toml::Value::Table(_) = c.get_ref() else {
                return Err(ctx.err(
                    c.span(),
                    format!(
                        "{who}: `config` must be a table, not {}",
                        with_article(c.get_ref().type_str())
                    ),
                    Some("write the plugin's settings as a table, e.g. config = { T = 1.5 }".into()),
                ));
            };
            let json = toml_to_json(c.get_ref(), "config").map_err(|m| {
                ctx.err(
                    c.span(),
                    format!("{who}: {m}"),
                    Some("plugins get their config as JSON; use a finite number".into()),
                )
            })?;
            serde_json::to_string(&json).map_err(|e| {
                ctx.err(
                    c.span(),
                    format!("{who}: cannot encode `config` as JSON: {e}"),
                    None,
                )
            })
        }
    }
}

/// Looks up a vehicle type by name (the `type` key), for who = the table's description.
type TypeResolver<'a> = dyn Fn(&Option<Spanned<String>>, &str) -> Result<(String, VehicleParams)> + 'a;

fn resolve_traffic(
    ctx: &Ctx,
    raw: &Spanned<RawTraffic>,
    lanes: u32,
    resolve_type: &TypeResolver,
) -> Result<TrafficSpec> {
    let t = raw.get_ref();
    let whole = |v: &Spanned<i64>, what: &str, help: &str| -> Result<u32> {
        match u32::try_from(*v.get_ref()) {
            Ok(n) if n >= 1 => Ok(n),
            _ => Err(ctx.err(
                v.span(),
                format!(
                    "[traffic] `{what}` must be a whole number of at least 1, not {}",
                    v.get_ref()
                ),
                Some(help.into()),
            )),
        }
    };
    let density = whole(
        &t.density,
        "density",
        "the number of vehicles kept on the road, e.g. 6",
    )?;
    let groups = match &t.groups {
        Some(g) => whole(
            g,
            "groups",
            "a run ends after density × groups vehicles have left",
        )?,
        None => 1,
    };
    let d = t.spawn_speed.get_ref();
    let spawn_speed = match (&d.fixed, &d.uniform, &d.normal) {
        (Some(v), None, None) => SpeedDist::Fixed(ctx.speed(v, "[traffic] `spawn_speed.fixed`")?),
        (None, Some(range), None) if range.len() == 2 => {
            let lo = ctx.speed(&range[0], "[traffic] `spawn_speed.uniform`")?;
            let hi = ctx.speed(&range[1], "[traffic] `spawn_speed.uniform`")?;
            if hi < lo {
                return Err(ctx.err(
                    t.spawn_speed.span(),
                    "[traffic] `spawn_speed.uniform` must be [low, high] with low <= high",
                    None,
                ));
            }
            SpeedDist::Uniform(lo, hi)
        }
        (None, None, Some(n)) => SpeedDist::Normal {
            mean: ctx.speed(&n.mean, "[traffic] `spawn_speed.normal.mean`")?,
            sd: ctx.speed(&n.sd, "[traffic] `spawn_speed.normal.sd`")?,
            min: match &n.min {
                Some(m) => ctx.speed(m, "[traffic] `spawn_speed.normal.min`")?.max(1.0),
                None => 1.0,
            },
        },
        _ => {
            return Err(ctx.err(
                t.spawn_speed.span(),
                "[traffic] `spawn_speed` needs exactly one of `fixed`, `uniform = [low, high]` or `normal = { mean, sd }`",
                Some("e.g. spawn_speed = { uniform = [\"90 km/h\", \"120 km/h\"] }".into()),
            ));
        }
    };
    let lanes_allowed = match &t.lanes {
        None => (1..=lanes).collect(),
        Some(l) => {
            let mut out = Vec::new();
            for &lane in l.get_ref() {
                match u32::try_from(lane) {
                    Ok(v) if (1..=lanes).contains(&v) && !out.contains(&v) => out.push(v),
                    _ => {
                        return Err(ctx.err(
                            l.span(),
                            format!(
                                "[traffic] `lanes` must list distinct lanes of 1..={lanes}, found {lane}"
                            ),
                            None,
                        ));
                    }
                }
            }
            if out.is_empty() {
                return Err(ctx.err(l.span(), "[traffic] `lanes` must not be empty", None));
            }
            out
        }
    };
    let mut safe_gap = SafeGap::default();
    if let Some(g) = &t.safe_gap {
        for (field, target) in [
            (&g.standstill, &mut safe_gap.standstill_m),
            (&g.headway, &mut safe_gap.headway_s),
            (&g.closing, &mut safe_gap.closing_s),
        ] {
            if let Some(v) = field {
                let x = ctx.finite(v, "[traffic] `safe_gap`")?;
                if x < 0.0 {
                    return Err(ctx.err(v.span(), "[traffic] `safe_gap` terms must not be negative", None));
                }
                *target = x;
            }
        }
    }
    if t.population.is_empty() {
        return Err(ctx.err(
            raw.span(),
            "[traffic] needs at least one [[traffic.population]] entry: who drives the new vehicles",
            Some("e.g. [[traffic.population]] share = 1.0, plugin = \"stackelberg\", q = 0.5".into()),
        ));
    }
    let mut population = Vec::new();
    let mut total = 0.0;
    for (i, entry) in t.population.iter().enumerate() {
        let p = entry.get_ref();
        let who = format!("traffic population {}", i + 1);
        let share = ctx.finite(&p.share, &format!("{who}: `share`"))?;
        if !(share > 0.0 && share <= 1.0) {
            return Err(ctx.err(
                p.share.span(),
                format!("{who}: `share` must be in (0, 1], not {}", num(share)),
                None,
            ));
        }
        total += share;
        if p.plugin.get_ref().trim().is_empty() {
            return Err(ctx.err(
                p.plugin.span(),
                format!("{who}: `plugin` must not be empty"),
                None,
            ));
        }
        let (vehicle_type, params) = resolve_type(&p.vehicle_type, &who)?;
        population.push(PopulationEntry {
            share,
            plugin: p.plugin.get_ref().clone(),
            q: match &p.q {
                Some(q) => check_q(ctx, q, &who)?,
                None => DEFAULT_Q,
            },
            config_json: config_to_json(ctx, p.config.as_ref(), &who)?,
            vehicle_type,
            params,
            span: ctx.source_span(entry.span()),
        });
    }
    if (total - 1.0).abs() > 1e-6 {
        return Err(ctx.err(
            raw.span(),
            format!("[traffic] population shares add up to {}, not 1", num(total)),
            Some("give each entry's fraction of the new vehicles, e.g. 0.5 and 0.5".into()),
        ));
    }
    Ok(TrafficSpec {
        density,
        groups,
        spawn_speed,
        lanes: lanes_allowed,
        safe_gap,
        population,
    })
}

fn check_placement(ctx: &Ctx, placed: &[Placed]) -> Result<()> {
    // Both checks report the first entry in file order that clashes with an earlier one, and
    // run in O(n log n) so a scenario of ten thousand vehicles validates instantly.
    let mut first_use: BTreeMap<&str, usize> = BTreeMap::new();
    for (i, b) in placed.iter().enumerate() {
        if let Some(&ai) = first_use.get(b.id.get_ref().as_str()) {
            let a = &placed[ai];
            let (line, _) = line_col(ctx.text, a.id.span().start);
            return Err(ctx.err(
                b.id.span(),
                format!(
                    "duplicate id `{}`: the {} at line {line} already uses it",
                    b.id.get_ref(),
                    a.kind
                ),
                Some("every vehicle and prop needs its own id".into()),
            ));
        }
        first_use.insert(b.id.get_ref().as_str(), i);
    }
    // Overlapping pairs: sort by (lane, x) and look ahead only as far as the longest vehicle
    // could reach; report the pair whose later entry comes first in the file.
    let longest = placed.iter().map(|p| p.length_m).fold(0.0, f64::max);
    let mut order: Vec<usize> = (0..placed.len()).collect();
    order.sort_by(|&i, &j| {
        placed[i]
            .lane
            .cmp(&placed[j].lane)
            .then(placed[i].x_m.total_cmp(&placed[j].x_m))
    });
    let mut clash: Option<(usize, usize)> = None; // (later, earlier) in file order
    for (k, &i) in order.iter().enumerate() {
        for &j in &order[k + 1..] {
            let (p, q) = (&placed[i], &placed[j]);
            if q.lane != p.lane || q.x_m - p.x_m >= (p.length_m + longest) / 2.0 {
                break;
            }
            if q.x_m - p.x_m < (p.length_m + q.length_m) / 2.0 {
                let pair = (i.max(j), i.min(j));
                if clash.is_none_or(|c| pair < c) {
                    clash = Some(pair);
                }
            }
        }
    }
    if let Some((bi, ai)) = clash {
        let (a, b) = (&placed[ai], &placed[bi]);
        let need = (a.length_m + b.length_m) / 2.0;
        let gap = (a.x_m - b.x_m).abs();
        return Err(ctx.err(
            b.table.clone(),
            format!(
                "{} `{}` overlaps {} `{}` in lane {} at t = 0: their centres are {} m apart, \
                         but their lengths ({} m and {} m) need at least {} m",
                b.kind,
                b.id.get_ref(),
                a.kind,
                a.id.get_ref(),
                b.lane,
                num(gap),
                num(a.length_m),
                num(b.length_m),
                num(need)
            ),
            Some(format!(
                "move `{}` to x <= {} or x >= {}, or put it in another lane",
                b.id.get_ref(),
                num(a.x_m - need),
                num(a.x_m + need)
            )),
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const KMH: f64 = 1.0 / 3.6;

    fn parse(text: &str) -> Scenario {
        match Scenario::from_str(text, None) {
            Ok(s) => s,
            Err(e) => panic!("expected the scenario to parse, got:\n{e}"),
        }
    }

    fn parse_err(text: &str) -> ScenarioError {
        match Scenario::from_str(text, None) {
            Ok(_) => panic!("expected an error for:\n{text}"),
            Err(e) => e,
        }
    }

    /// 1-based position of the first occurrence of `needle`, to state where an error must
    /// point without counting columns by hand (`line_col` itself is checked by hand below).
    fn pos(text: &str, needle: &str) -> (usize, usize) {
        let offset = text
            .find(needle)
            .unwrap_or_else(|| panic!("{needle:?} not in text"));
        line_col(text, offset)
    }

    #[track_caller]
    fn check(e: &ScenarioError, at: (usize, usize), message: &str, help: Option<&str>) {
        assert_eq!(e.file, "<scenario>", "{e}");
        assert_eq!((e.line, e.column), at, "position of: {e}");
        assert!(
            e.message.contains(message),
            "message {:?} lacks {message:?}",
            e.message
        );
        match (help, &e.help) {
            (None, None) => {}
            (Some(want), Some(got)) => assert!(got.contains(want), "help {got:?} lacks {want:?}"),
            (want, got) => panic!("help: wanted {want:?}, got {got:?}"),
        }
    }

    /// A valid scenario around one [[vehicle]] table whose body is `vehicle`.
    fn with_vehicle(vehicle: &str) -> String {
        format!("[road]\nlanes = 3\nlength = 1000.0\n\n[[vehicle]]\n{vehicle}\n")
    }

    const V1: &str = "id = \"v1\"\nlane = 2\nx = 100.0\nspeed = 20.0\nplugin = \"idm\"";

    // --- valid files -------------------------------------------------------------------------

    #[test]
    fn track_pairs_name_known_vehicles() {
        let base = "[[vehicle]]\nid = \"a\"\nlane = 1\nx = 10.0\nspeed = 20.0\nplugin = \"idm\"\n\
                    [[vehicle]]\nid = \"b\"\nlane = 2\nx = 10.0\nspeed = 20.0\nplugin = \"idm\"\n";
        let s =
            Scenario::from_str(&format!("[record]\ntrack_pairs = [[\"a\", \"b\"]]\n{base}"), None).unwrap();
        assert_eq!(s.record.track_pairs, [("a".to_string(), "b".to_string())]);
        let e = Scenario::from_str(&format!("[record]\ntrack_pairs = [[\"a\", \"z\"]]\n{base}"), None)
            .unwrap_err();
        assert_eq!((e.line, e.column), (2, 16), "{e}");
        assert!(e.message.contains("`z`"), "{e}");
    }

    #[test]
    fn perception_table_defaults_and_overrides() {
        let s = Scenario::from_str("duration = 1.0\n", None).unwrap();
        assert_eq!(s.perception, PerceptionSpec::default());
        let s = Scenario::from_str(
            "[perception]\nvisibility = 80.0\nnoise = false\nboundary_recognition = false\n",
            None,
        )
        .unwrap();
        assert_eq!(
            s.perception,
            PerceptionSpec {
                visibility_m: 80.0,
                noise: false,
                boundary_recognition: false
            }
        );
        let e = Scenario::from_str("[perception]\nvisibility = -1.0\n", None).unwrap_err();
        assert_eq!((e.line, e.column), (2, 14));
        assert!(e.message.contains("`visibility`"), "{e}");
    }

    #[test]
    fn demo_file_parses_to_the_mixed_unit_test_layout() {
        let text = include_str!("../../../scenarios/demo.toml");
        let s = parse(text);
        assert_eq!(s.name, "demo");
        assert_eq!(s.seed, 1);
        assert_eq!(s.duration_s, 20.0);
        assert_eq!(s.decision_every_steps, 10);
        assert_eq!(
            s.road,
            RoadSpec {
                lanes: 3,
                lane_width_m: 3.3,
                length_m: 2000.0
            }
        );
        let v: Vec<_> = s
            .vehicles
            .iter()
            .map(|v| (v.id.as_str(), v.lane, v.x_m))
            .collect();
        assert_eq!(
            v,
            [
                ("v1", 2, 100.0),
                ("v2", 3, 50.0),
                ("a1", 1, 0.0),
                ("c1", 3, 0.0),
                ("i1", 1, 55.0),
                ("i2", 2, 30.0)
            ]
        );
        assert!((s.vehicles[0].speed_mps - 100.0 * KMH).abs() < 1e-12);
        assert!((s.vehicles[1].speed_mps - 130.0 * KMH).abs() < 1e-12);
        let drivers: Vec<_> = s.vehicles.iter().map(|v| (v.plugin.as_str(), v.q)).collect();
        assert_eq!(
            drivers,
            [
                ("stackelberg", 0.5),
                ("stackelberg", 0.5),
                ("stackelberg", 1.0),
                ("stackelberg", 0.0),
                ("idm", 0.5),
                ("idm", 0.5)
            ]
        );
        assert_eq!(s.vehicles[5].config_json, r#"{"T":1.2}"#);
        for v in &s.vehicles {
            assert_eq!(v.desired_speed_mps, v.speed_mps);
            assert_eq!(v.params, VehicleParams::default());
        }
        let p: Vec<_> = s.props.iter().map(|p| (p.id.as_str(), p.lane, p.x_m)).collect();
        assert_eq!(p, [("p1", 1, 160.0), ("p2", 2, 160.0), ("p3", 3, 190.0)]);
        for p in &s.props {
            assert!((p.speed_mps - 100.0 * KMH).abs() < 1e-12);
            assert!(p.lane_changes.is_empty());
        }
        assert_eq!(s.source.text, text);
        let first_vehicle = line_col(text, text.find("\n[[vehicle]]").map_or(0, |i| i + 1));
        assert_eq!(
            (s.vehicles[0].span.line, s.vehicles[0].span.column),
            first_vehicle
        );
    }

    #[test]
    fn module_doc_layout_parses() {
        let text = r#"name = "demo"
description = "..."
duration = 20.0
seed = 1
[sim]
physics_dt = 0.01
decision_period = 0.1
[road]
lanes = 3
lane_width = 3.3
length = 2000.0
[record]
viewer_every = 1
icol_threshold = 0.01
[vehicle_types.truck]
length_m = 12.0
mass_kg = 9000.0
[[vehicle]]
id = "v1"
type = "car"
lane = 2
x = 0.0
speed = "100 km/h"
desired_speed = "120 km/h"
q = 0.5
plugin = "idm"
config = { T = 1.5 }
[[prop]]
id = "p1"
type = "truck"
lane = 1
x = 60.0
speed = "100 km/h"
lane_changes = [{ at = 5.0, to = 2, duration = 4.0 }]
"#;
        let s = parse(text);
        let truck = VehicleParams {
            length_m: 12.0,
            mass_kg: 9000.0,
            ..VehicleParams::default()
        };
        assert_eq!(s.vehicle_types.keys().collect::<Vec<_>>(), ["car", "truck"]);
        assert_eq!(s.vehicle_types["truck"], truck);
        let v = &s.vehicles[0];
        assert_eq!(v.config_json, r#"{"T":1.5}"#);
        assert!((v.desired_speed_mps - 120.0 * KMH).abs() < 1e-12);
        assert_eq!(v.span, SourceSpan { line: 18, column: 1 });
        let p = &s.props[0];
        assert_eq!((p.vehicle_type.as_str(), p.params), ("truck", truck));
        assert_eq!(
            p.lane_changes,
            [PropLaneChange {
                t_s: 5.0,
                to_lane: 2,
                duration_s: 4.0
            }]
        );
        assert_eq!(p.span, SourceSpan { line: 28, column: 1 });
    }

    #[test]
    fn minimal_file_gets_the_documented_defaults() {
        let s = parse("[[vehicle]]\nid = \"a\"\nlane = 1\nx = 0\nspeed = 10\nplugin = \"idm\"\n");
        assert_eq!(s.name, "scenario");
        assert_eq!(s.description, "");
        assert_eq!((s.duration_s, s.seed), (20.0, 0));
        assert_eq!(
            (s.physics_dt_s, s.decision_period_s, s.decision_every_steps),
            (0.01, 0.1, 10)
        );
        assert_eq!(
            s.road,
            RoadSpec {
                lanes: 3,
                lane_width_m: 3.3,
                length_m: 1000.0
            }
        );
        assert_eq!(
            s.record,
            RecordSpec {
                viewer_every: 1,
                icol_log_threshold: 0.01,
                track_pairs: vec![]
            }
        );
        let v = &s.vehicles[0];
        assert_eq!(
            (v.vehicle_type.as_str(), v.q, v.config_json.as_str()),
            ("car", 0.5, "{}")
        );
        assert_eq!((v.speed_mps, v.desired_speed_mps), (10.0, 10.0));
        assert_eq!(s.source.path, None);
        assert!(s.props.is_empty());

        let named = Scenario::from_str("", Some(Path::new("dir/highway.toml")));
        assert_eq!(named.map(|s| s.name).ok().as_deref(), Some("highway"));
    }

    #[test]
    fn vehicle_span_points_at_its_table_in_either_syntax() {
        let text = format!(
            "{}\n\n[[vehicle]]\nid = \"v2\"\nlane = 1\nx = 50\nspeed = 1\nplugin = \"idm\"\n",
            with_vehicle(V1)
        );
        let s = parse(&text);
        assert_eq!(s.vehicles[0].span, SourceSpan { line: 5, column: 1 });
        assert_eq!(s.vehicles[1].span, SourceSpan { line: 13, column: 1 });

        let inline = "vehicle = [{ id = \"v\", lane = 1, x = 0, speed = 1, plugin = \"idm\" }]\n";
        assert_eq!(parse(inline).vehicles[0].span, SourceSpan { line: 1, column: 12 });
    }

    #[test]
    fn vehicle_types_start_from_the_default_car_and_car_can_be_overridden() {
        let text = format!(
            "[vehicle_types.car]\nwidth_m = 2.0\n[vehicle_types.van]\nlength_m = 6.0\n{}type = \"van\"\n",
            with_vehicle(V1)
        );
        let s = parse(&text);
        assert_eq!(s.vehicle_types["car"].width_m, 2.0);
        let van = s.vehicles[0].params;
        assert_eq!(
            (van.length_m, van.width_m),
            (6.0, VehicleParams::default().width_m)
        );
        let s = parse(&with_vehicle(V1));
        assert_eq!(s.vehicles[0].params, VehicleParams::default());
    }

    #[test]
    fn config_table_becomes_a_json_object() {
        let text = with_vehicle(&format!(
            "{V1}\nconfig = {{ T = 1.5, name = \"x\", list = [1, 2], sub = {{ on = true }}, when = 1979-05-27 }}"
        ));
        assert_eq!(
            parse(&text).vehicles[0].config_json,
            r#"{"T":1.5,"list":[1,2],"name":"x","sub":{"on":true},"when":"1979-05-27"}"#
        );
    }

    #[test]
    fn speeds_accept_numbers_and_the_documented_units() {
        let cases = [
            ("100 km/h", 100.0 * KMH),
            ("100km/h", 100.0 * KMH),
            ("100 kph", 100.0 * KMH),
            (" 100 KM/H ", 100.0 * KMH),
            ("27.8 m/s", 27.8),
            ("27.8m/s", 27.8),
            ("60 mph", 60.0 * 0.44704),
            ("60 MPH", 60.0 * 0.44704),
            ("1e2 km/h", 100.0 * KMH),
        ];
        for (text, want) in cases {
            let got = parse_speed(text).unwrap_or_else(|e| panic!("{text}: {e}"));
            assert!((got - want).abs() < 1e-12, "{text}: {got} != {want}");
        }
        let s = parse(&with_vehicle(
            "id = \"v1\"\nlane = 2\nx = 1\nspeed = 30\nplugin = \"idm\"",
        ));
        assert_eq!(s.vehicles[0].speed_mps, 30.0);
    }

    #[test]
    fn prop_lane_changes_are_sorted_and_default_to_four_seconds() {
        let text = "[[prop]]\nid = \"p\"\nlane = 1\nx = 0\nspeed = 10\n\
                    lane_changes = [{ at = 10.0, to = 1 }, { at = 2.0, to = 3, duration = 3.0 }]\n";
        assert_eq!(
            parse(text).props[0].lane_changes,
            [
                PropLaneChange {
                    t_s: 2.0,
                    to_lane: 3,
                    duration_s: 3.0
                },
                PropLaneChange {
                    t_s: 10.0,
                    to_lane: 1,
                    duration_s: 4.0
                },
            ]
        );
    }

    #[test]
    fn decision_period_that_is_a_decimal_multiple_is_accepted() {
        let s = parse("[sim]\nphysics_dt = 0.1\ndecision_period = 0.3\n");
        assert_eq!(s.decision_every_steps, 3);
        let s = parse("[sim]\nphysics_dt = 0.001\ndecision_period = 0.1\n");
        assert_eq!(s.decision_every_steps, 100);
    }

    #[test]
    fn touching_vehicles_and_vehicles_in_other_lanes_do_not_overlap() {
        // Lengths 4 and 12 are exact in binary, so "touching" is exactly 8 m apart.
        let text = "[vehicle_types.car]\nlength_m = 4.0\n[vehicle_types.truck]\nlength_m = 12.0\n\
                    [[vehicle]]\nid = \"a\"\nlane = 1\nx = 100\nspeed = 1\nplugin = \"idm\"\n\
                    [[prop]]\nid = \"b\"\ntype = \"truck\"\nlane = 1\nx = 108\nspeed = 1\n\
                    [[prop]]\nid = \"c\"\nlane = 2\nx = 100\nspeed = 1\n";
        assert_eq!(parse(text).props.len(), 2);
    }

    #[test]
    fn vehicles_at_the_ends_of_the_road_are_on_it() {
        let text = "[road]\nlength = 500\n[[prop]]\nid = \"a\"\nlane = 1\nx = 0\nspeed = 1\n\
                    [[prop]]\nid = \"b\"\nlane = 1\nx = 500\nspeed = 1\n";
        assert_eq!(parse(text).props.len(), 2);
    }

    // --- the error type ---------------------------------------------------------------------

    #[test]
    fn line_col_counts_lines_and_characters_from_one() {
        let text = "abc\ndé=f\n";
        assert_eq!(line_col(text, 0), (1, 1));
        assert_eq!(line_col(text, 2), (1, 3));
        assert_eq!(line_col(text, 3), (1, 4)); // the newline itself ends line 1
        assert_eq!(line_col(text, 4), (2, 1));
        assert_eq!(line_col(text, 7), (2, 3)); // `=` after the two-byte é
        assert_eq!(line_col(text, 6), (2, 2)); // inside é: clamped back to its start
        assert_eq!(line_col(text, 999), (3, 1)); // past the end: clamped
        assert_eq!(line_col("", 5), (1, 1));
        assert_eq!(line_col("a\r\nb", 3), (2, 1));
    }

    #[test]
    fn display_is_file_line_col_message_then_help() {
        let mut e = ScenarioError {
            file: "s.toml".into(),
            line: 3,
            column: 7,
            message: "bad".into(),
            help: Some("fix it".into()),
        };
        assert_eq!(e.to_string(), "s.toml:3:7: bad\n  help: fix it");
        e.help = None;
        assert_eq!(e.to_string(), "s.toml:3:7: bad");
        e.line = 0;
        assert_eq!(e.to_string(), "s.toml: bad");
        assert_eq!(e.with_file("<embedded demo>").file, "<embedded demo>");
    }

    #[test]
    fn errors_name_the_path_when_there_is_one() {
        let e = Scenario::from_str("[road]\nlanes = 0\n", Some(Path::new("x/s.toml")));
        let e = e.err().map(|e| e.to_string());
        assert_eq!(
            e.as_deref(),
            Some(
                "x/s.toml:2:9: `lanes` must be at least 1, not 0\n  help: the number of lanes of the road, e.g. 3"
            )
        );
    }

    #[test]
    fn from_file_reads_the_file_and_keeps_its_text_and_path() {
        let path = std::env::temp_dir().join(format!("laneplay-scenario-{}.toml", std::process::id()));
        let text = "name = \"from-file\"\n";
        std::fs::write(&path, text).unwrap();
        let s = Scenario::from_file(&path);
        std::fs::remove_file(&path).unwrap();
        let s = s.unwrap();
        assert_eq!((s.name.as_str(), s.source.text.as_str()), ("from-file", text));
        assert_eq!(s.source.path.as_deref(), Some(path.as_path()));
    }

    #[test]
    fn from_file_read_error_names_the_path_and_the_os_cause() {
        let path = Path::new("/nonexistent/laneplay/missing.toml");
        let e = Scenario::from_file(path).unwrap_err();
        assert_eq!(
            (e.file.as_str(), e.line, e.column),
            ("/nonexistent/laneplay/missing.toml", 0, 0)
        );
        assert!(e.message.starts_with("cannot read scenario file: "), "{e}");
        let os_cause = std::fs::read(path)
            .err()
            .map(|e| e.to_string())
            .unwrap_or_default();
        assert!(!os_cause.is_empty() && e.message.ends_with(&os_cause), "{e}");
        assert!(
            e.to_string()
                .starts_with("/nonexistent/laneplay/missing.toml: cannot read")
        );
        assert_eq!(
            e.help.as_deref(),
            Some("check the path and that the file is readable")
        );
    }

    #[test]
    fn from_file_reports_where_invalid_utf8_starts() {
        let path = std::env::temp_dir().join(format!("laneplay-scenario-utf8-{}.toml", std::process::id()));
        std::fs::write(&path, b"name = \"a\"\nx = \"\xc3\xa9\xff\"\n").unwrap();
        let e = Scenario::from_file(&path);
        std::fs::remove_file(&path).unwrap();
        let e = e.unwrap_err();
        assert_eq!(
            (e.line, e.column, e.message.as_str()),
            (2, 7, "the file is not valid UTF-8")
        );
        assert!(e.help.as_deref().unwrap_or("").contains("UTF-8"));
    }

    // --- toml and serde errors --------------------------------------------------------------

    #[test]
    fn toml_syntax_error_points_at_the_problem() {
        let e = parse_err("name = \"demo\"\nduration = 20.0 s\n");
        check(
            &e,
            (2, 12),
            "string values must be quoted",
            Some("durations are plain numbers"),
        );
        let e = parse_err("[road\nlanes = 3\n");
        check(&e, (1, 6), "unclosed table, expected `]`", None);
        let e = parse_err("name = \"a\"\nname = \"b\"\n");
        check(
            &e,
            (2, 1),
            "duplicate key",
            Some("each key may appear once per table"),
        );
    }

    #[test]
    fn unknown_key_lists_the_valid_keys() {
        let e = parse_err("[road]\nlanes = 3\nwidth = 3.3\n");
        check(
            &e,
            (3, 1),
            "unknown field `width`, expected one of `lanes`, `lane_width`, `length`",
            Some("remove the key or correct its spelling"),
        );
        let e = parse_err("[[prop]]\nid = \"p\"\nlane = 1\nx = 0\nspeed = 1\nplugin = \"idm\"\n");
        check(
            &e,
            (6, 1),
            "unknown field `plugin`, expected one of `id`, `type`, `lane`",
            None.or(Some("remove")),
        );
        let e = parse_err("[vehicle_types.truck]\nlength = 12.0\n");
        check(
            &e,
            (2, 1),
            "unknown field `length`, expected one of `mass_kg`",
            Some("spelling"),
        );
    }

    #[test]
    fn wrong_type_is_reported_in_plain_words() {
        let e = parse_err("[road]\nlanes = \"three\"\n");
        check(
            &e,
            (2, 9),
            "invalid type: string \"three\", expected an integer",
            Some("numbers are written without quotes"),
        );
        let e = parse_err(&with_vehicle(
            "id = \"v1\"\nlane = 2\nx = 1\nspeed = true\nplugin = \"idm\"",
        ));
        check(
            &e,
            (9, 9),
            "expected a speed: a number in m/s or a string",
            Some("without quotes"),
        );
    }

    #[test]
    fn missing_required_key_points_at_the_table() {
        let e = parse_err("duration = 5.0\n\n[[vehicle]]\nid = \"v1\"\nlane = 1\nx = 0.0\nspeed = 10.0\n");
        check(
            &e,
            (3, 1),
            "missing field `plugin`",
            Some("add `plugin` to this table"),
        );
    }

    // --- semantic errors --------------------------------------------------------------------

    #[test]
    fn lane_out_of_range() {
        let text = with_vehicle("id = \"v1\"\nlane = 4\nx = 100.0\nspeed = 20.0\nplugin = \"idm\"");
        let e = parse_err(&text);
        assert_eq!(
            e.to_string(),
            "<scenario>:7:8: vehicle `v1`: lane 4 is out of range: the road has lanes 1..=3 (1 = leftmost)\n  \
             help: use a lane from 1 to 3, or add lanes with `lanes` in [road]"
        );
        let text = with_vehicle("id = \"v1\"\nlane = 0\nx = 100.0\nspeed = 20.0\nplugin = \"idm\"");
        check(
            &parse_err(&text),
            (7, 8),
            "vehicle `v1`: lane 0 is out of range: the road has lanes 1..=3",
            Some("from 1 to 3"),
        );
        let text = "[road]\nlanes = 2\n[[prop]]\nid = \"p1\"\nlane = -1\nx = 0\nspeed = 1\n";
        check(
            &parse_err(text),
            (5, 8),
            "prop `p1`: lane -1 is out of range: the road has lanes 1..=2 (1 = leftmost)",
            Some("from 1 to 2"),
        );
    }

    #[test]
    fn non_positive_road_and_timing_values() {
        let cases: [(&str, &str, &str, &str); 7] = [
            (
                "[road]\nlength = 0.0\n",
                "0.0",
                "`length` must be greater than 0, not 0",
                "metres",
            ),
            (
                "[road]\nlane_width = -3.3\n",
                "-3.3",
                "`lane_width` must be greater than 0, not -3.3",
                "metres",
            ),
            (
                "[road]\nlanes = 0\n",
                "0",
                "`lanes` must be at least 1, not 0",
                "number of lanes",
            ),
            (
                "duration = 0\n",
                "0",
                "`duration` must be greater than 0, not 0",
                "seconds",
            ),
            (
                "[sim]\nphysics_dt = 0.0\n",
                "0.0",
                "`physics_dt` must be greater than 0, not 0",
                "0.01",
            ),
            (
                "[sim]\ndecision_period = -0.1\n",
                "-0.1",
                "`decision_period` must be greater than 0, not -0.1",
                "10 Hz",
            ),
            (
                "[record]\nviewer_every = 0\n",
                "0",
                "`viewer_every` must be at least 1, not 0",
                "every physics step",
            ),
        ];
        for (text, value, message, help) in cases {
            let at = line_col(text, text.rfind(value).unwrap_or(0));
            check(&parse_err(text), at, message, Some(help));
        }
    }

    #[test]
    fn duration_shorter_than_one_step() {
        let e = parse_err("duration = 0.001\n");
        check(
            &e,
            (1, 12),
            "`duration` (0.001 s) is shorter than one physics step (0.01 s)",
            Some("longer"),
        );
    }

    #[test]
    fn invalid_vehicle_type_parameter_points_at_the_field() {
        let text = "[vehicle_types.truck]\nlength_m = 12.0\nmass_kg = 0.0\n";
        check(
            &parse_err(text),
            (3, 11),
            "vehicle type `truck`: `mass_kg` must be a positive finite number, not 0",
            Some("SI values greater than 0"),
        );
        let text = "[vehicle_types]\ncar.width_m = -1\n";
        check(
            &parse_err(text),
            (2, 15),
            "vehicle type `car`: `width_m` must be a positive finite number, not -1",
            Some("SI"),
        );
        let text = "[vehicle_types.bus]\nmax_steer_rad = inf\n";
        check(
            &parse_err(text),
            (2, 17),
            "`max_steer_rad` must be a positive finite number, not inf",
            Some("SI"),
        );
    }

    #[test]
    fn non_finite_numbers_are_rejected() {
        let finite_help = Some("TOML accepts nan and inf");
        let e = parse_err(&with_vehicle(
            "id = \"v1\"\nlane = 2\nx = nan\nspeed = 20.0\nplugin = \"idm\"",
        ));
        check(
            &e,
            (8, 5),
            "vehicle `v1`: `x` must be a finite number, not NaN",
            finite_help,
        );
        check(
            &parse_err("duration = inf\n"),
            (1, 12),
            "`duration` must be a finite number, not inf",
            finite_help,
        );
        check(
            &parse_err("[road]\nlength = -inf\n"),
            (2, 10),
            "`length` must be a finite number, not -inf",
            finite_help,
        );
        check(
            &parse_err("[record]\nicol_threshold = nan\n"),
            (2, 18),
            "`icol_threshold` must be a finite number",
            finite_help,
        );
        let e = parse_err(&with_vehicle(&format!("{V1}\nq = nan")));
        check(
            &e,
            (11, 5),
            "vehicle `v1`: `q` must be a finite number",
            finite_help,
        );
        let e = parse_err(&with_vehicle(
            "id = \"v1\"\nlane = 2\nx = 1\nspeed = inf\nplugin = \"idm\"",
        ));
        check(
            &e,
            (9, 9),
            "vehicle `v1`: `speed` must be a finite number, not inf",
            finite_help,
        );
        let e = parse_err(&with_vehicle(&format!("{V1}\nconfig = {{ gain = nan }}")));
        check(
            &e,
            (11, 10),
            "vehicle `v1`: `config.gain` is NaN, which JSON cannot represent",
            Some("finite"),
        );
    }

    #[test]
    fn negative_speeds_are_rejected() {
        let help = Some("give a speed of 0 or more");
        let e = parse_err(&with_vehicle(
            "id = \"v1\"\nlane = 2\nx = 1\nspeed = -1\nplugin = \"idm\"",
        ));
        check(
            &e,
            (9, 9),
            "vehicle `v1`: `speed` must not be negative, not -1 m/s",
            help,
        );
        let e = parse_err(&with_vehicle(&format!("{V1}\ndesired_speed = \"-36 km/h\"")));
        check(
            &e,
            (11, 17),
            "vehicle `v1`: `desired_speed` must not be negative, not -10 m/s",
            help,
        );
        let e = parse_err("[[prop]]\nid = \"p1\"\nlane = 1\nx = 0\nspeed = \"-1 mph\"\n");
        check(&e, (5, 9), "prop `p1`: `speed` must not be negative", help);
    }

    #[test]
    fn bad_speed_strings_say_which_units_are_accepted() {
        let help = Some("km/h (or kph), m/s, mph");
        let at = (9, 9);
        let body = |speed: &str| {
            with_vehicle(&format!(
                "id = \"v1\"\nlane = 2\nx = 1\nspeed = {speed}\nplugin = \"idm\""
            ))
        };
        let e = parse_err(&body("\"100 kmh\""));
        check(
            &e,
            at,
            "vehicle `v1`: `speed`: unknown speed unit \"kmh\" in \"100 kmh\"",
            help,
        );
        let e = parse_err(&body("\"fast\""));
        check(
            &e,
            at,
            "cannot read \"fast\" as a speed: it must start with a number",
            help,
        );
        let e = parse_err(&body("\"100\""));
        check(&e, at, "speed \"100\" has no unit", help);
        let e = parse_err(&body("\"inf km/h\""));
        check(&e, at, "it must start with a number", help);
    }

    #[test]
    fn q_outside_zero_one() {
        let help = Some("0 = cautious, 0.5 = normal, 1 = aggressive");
        let e = parse_err(&with_vehicle(&format!("{V1}\nq = 1.5")));
        check(&e, (11, 5), "vehicle `v1`: `q` must be in [0, 1], not 1.5", help);
        let e = parse_err(&with_vehicle(&format!("{V1}\nq = -0.1")));
        check(&e, (11, 5), "vehicle `v1`: `q` must be in [0, 1], not -0.1", help);
    }

    #[test]
    fn unknown_vehicle_type_lists_the_known_ones() {
        let text = format!(
            "[vehicle_types.truck]\nlength_m = 12.0\n{}type = \"bus\"\n",
            with_vehicle(V1)
        );
        check(
            &parse_err(&text),
            (13, 8),
            "vehicle `v1`: unknown vehicle type `bus`; known types: car, truck",
            Some("define it in a [vehicle_types.bus] table"),
        );
    }

    #[test]
    fn duplicate_ids_across_vehicles_and_props() {
        let text = format!(
            "{}\n[[prop]]\nid = \"v1\"\nlane = 1\nx = 500\nspeed = 1\n",
            with_vehicle(V1)
        );
        check(
            &parse_err(&text),
            (13, 6),
            "duplicate id `v1`: the vehicle at line 6 already uses it",
            Some("every vehicle and prop needs its own id"),
        );
        let text = format!("{}\n[[vehicle]]\n{V1}\n", with_vehicle(V1));
        check(
            &parse_err(&text),
            (13, 6),
            "duplicate id `v1`: the vehicle at line 6",
            Some("own id"),
        );
    }

    #[test]
    fn empty_ids_and_plugins_are_rejected() {
        let e = parse_err(&with_vehicle(
            "id = \"\"\nlane = 2\nx = 1\nspeed = 1\nplugin = \"idm\"",
        ));
        check(&e, (6, 6), "vehicle `id` must not be empty", Some("unique id"));
        let e = parse_err(&with_vehicle(
            "id = \"v1\"\nlane = 2\nx = 1\nspeed = 1\nplugin = \" \"",
        ));
        check(
            &e,
            (10, 10),
            "vehicle `v1`: `plugin` must not be empty",
            Some("\"idm\""),
        );
        check(
            &parse_err("name = \"\"\n"),
            (1, 8),
            "`name` must not be empty",
            Some("file name"),
        );
    }

    #[test]
    fn overlapping_vehicles_are_reported_at_the_later_one() {
        let text = format!(
            "{}\n[[prop]]\nid = \"p1\"\nlane = 2\nx = 103.0\nspeed = 1\n",
            with_vehicle(V1)
        );
        let e = parse_err(&text);
        assert_eq!(
            e.to_string(),
            "<scenario>:12:1: prop `p1` overlaps vehicle `v1` in lane 2 at t = 0: their centres are \
             3 m apart, but their lengths (4.508 m and 4.508 m) need at least 4.508 m\n  \
             help: move `p1` to x <= 95.492 or x >= 104.508, or put it in another lane"
        );
        // The prop comes first in the file, so the vehicle is "the second one".
        let text = "[vehicle_types.truck]\nlength_m = 12.0\n\
                    [[prop]]\nid = \"t\"\ntype = \"truck\"\nlane = 1\nx = 100\nspeed = 1\n\
                    [[vehicle]]\nid = \"a\"\nlane = 1\nx = 95\nspeed = 1\nplugin = \"idm\"\n";
        check(
            &parse_err(text),
            (9, 1),
            "vehicle `a` overlaps prop `t` in lane 1 at t = 0: their centres are 5 m apart, but \
             their lengths (12 m and 4.508 m) need at least 8.254 m",
            Some("move `a` to x <= 91.746 or x >= 108.254"),
        );
    }

    #[test]
    fn vehicles_off_the_road() {
        let help = Some("place it within 0..=1000 or lengthen the road");
        let e = parse_err(&with_vehicle(
            "id = \"v1\"\nlane = 2\nx = -1.0\nspeed = 1\nplugin = \"idm\"",
        ));
        check(
            &e,
            (8, 5),
            "vehicle `v1` is off the road: x = -1 m, but the road runs from x = 0 to x = 1000 m",
            help,
        );
        let e = parse_err("[[prop]]\nid = \"p\"\nlane = 1\nx = 1000.5\nspeed = 1\n");
        check(&e, (4, 5), "prop `p` is off the road: x = 1000.5 m", help);
    }

    #[test]
    fn decision_period_not_a_multiple_of_physics_dt() {
        let e = parse_err("[sim]\nphysics_dt = 0.01\ndecision_period = 0.025\n");
        assert_eq!(
            e.to_string(),
            "<scenario>:3:19: decision_period (0.025 s) is not a whole multiple of physics_dt (0.01 s)\n  \
             help: drivers decide every n physics steps; use e.g. decision_period = 0.02 s or 0.03 s"
        );
        let e = parse_err("[sim]\nphysics_dt = 0.01\ndecision_period = 0.005\n");
        check(
            &e,
            (3, 19),
            "decision_period (0.005 s) is not a whole multiple of physics_dt (0.01 s)",
            Some("= 0.01 s"),
        );
        // Only physics_dt was written, so it is what the error points at.
        let e = parse_err("[sim]\nphysics_dt = 0.03\n");
        check(
            &e,
            (2, 14),
            "decision_period (0.1 s) is not a whole multiple of physics_dt (0.03 s)",
            Some("0.09 s or 0.12 s"),
        );
    }

    #[test]
    fn config_must_be_a_table() {
        let help = Some("config = { T = 1.5 }");
        let e = parse_err(&with_vehicle(&format!("{V1}\nconfig = 3")));
        check(
            &e,
            (11, 10),
            "vehicle `v1`: `config` must be a table, not an integer",
            help,
        );
        let e = parse_err(&with_vehicle(&format!("{V1}\nconfig = \"T=1.5\"")));
        check(
            &e,
            (11, 10),
            "vehicle `v1`: `config` must be a table, not a string",
            help,
        );
    }

    #[test]
    fn other_range_checks() {
        let e = parse_err("seed = -1\n");
        check(
            &e,
            (1, 8),
            "`seed` must be 0 or more, not -1",
            Some("non-negative integer"),
        );
        let e = parse_err("[record]\nicol_threshold = 1.5\n");
        check(
            &e,
            (2, 18),
            "`icol_threshold` must be in [0, 1], not 1.5",
            Some("from 0 to 1"),
        );
    }

    #[test]
    fn bad_prop_lane_changes() {
        let prop = |changes: &str| {
            format!("[[prop]]\nid = \"p\"\nlane = 1\nx = 0\nspeed = 10\nlane_changes = [{changes}]\n")
        };
        let text = prop("{ at = 1.0, to = 2 }, { at = 3.0, to = 3 }");
        check(
            &parse_err(&text),
            pos(&text, "3.0"),
            "prop `p`: the lane change at 3 s starts before the one at 1 s ends (5 s)",
            Some("start it at 5 s or later"),
        );
        let text = prop("{ at = 1.0, to = 2 }, { at = 6.0, to = 2 }");
        check(
            &parse_err(&text),
            line_col(&text, text.rfind("2 }").unwrap_or(0)),
            "prop `p`: the lane change at 6 s goes to lane 2, the lane it is already in",
            Some("different `to`"),
        );
        let text = prop("{ at = 1.0, to = 1 }");
        check(
            &parse_err(&text),
            pos(&text, "1 }"),
            "the lane change at 1 s goes to lane 1",
            Some("different `to`"),
        );
        let text = prop("{ at = 1.0, to = 4 }");
        check(
            &parse_err(&text),
            pos(&text, "4 }"),
            "prop `p`: lane change `to`: lane 4 is out of range: the road has lanes 1..=3 (1 = leftmost)",
            Some("from 1 to 3"),
        );
        let text = prop("{ at = 1.0, to = 2, duration = 0.0 }");
        check(
            &parse_err(&text),
            pos(&text, "0.0"),
            "prop `p`: lane change `duration` must be greater than 0",
            Some("default 4.0"),
        );
        let text = prop("{ at = -1.0, to = 2 }");
        check(
            &parse_err(&text),
            pos(&text, "-1.0"),
            "lane change `at` must be 0 or more, not -1 s",
            Some("simulation time"),
        );
        let text = prop("{ to = 2 }");
        check(
            &parse_err(&text),
            pos(&text, "{ to"),
            "missing field `at`",
            Some("add `at`"),
        );
    }
}
