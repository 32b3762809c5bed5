//! Drawing a log the way the paper draws its unit tests (`laneplay plot`), so a run can be set
//! beside Yoo & Langari's Figures 7-10 and read at a glance, with no viewer or notebook.
//!
//! ```text
//! laneplay plot run.mcap -o fig.png            # or fig.svg
//! laneplay plot run.mcap -o fig.svg --vehicles v1,v2 --width 1400 --height 1000
//! ```
//!
//! or from code: `laneplay::plot::plot(log, out, &PlotOptions::default())`.
//!
//! The figure has three panels on one time axis, one colour per vehicle and a legend of ids:
//! lateral position, in the paper's convention (the road frame's `-y`: lane 1's centre at 0,
//! lane k's at (k-1)·w); speed in km/h; and the collision possibility index I_col with the
//! near-crash threshold 0.5 as a dashed red line. The title is the scenario's name from the
//! log's metadata. By default the plugin-driven vehicles are drawn, since props only follow
//! their script; `--all` adds the props and `--vehicles` picks ids.
//!
//! The log is read in one streaming pass (mcap's sans-io [`LinearReader`] fed from the file), so
//! memory does not grow with the log: only the series being drawn are kept, each capped at
//! [`MAX_POINTS`] points by min/max decimation (see [`Series`]).
//!
//! Text uses Noto Sans (the `ttf-noto-sans` crate) compiled into the binary, not system fonts
//! through fontconfig: a fresh CI machine or container has no fonts, and the figure must still
//! have its labels. plotters measures text with it (its `ab_glyph` feature, `register_font`);
//! PNG text is rasterized by `GlyphText` here, as plotters 0.3.7 misplaces ab_glyph glyphs;
//! an SVG names the font family and leaves drawing to the viewer. PNG is encoded with the `png`
//! crate from the RGB buffer, and both formats are written with `std::fs`, so a bad output path
//! gets the operating system's own reason.

use ab_glyph::{Font as _, FontRef, Glyph, GlyphId, PxScale, ScaleFont as _, point};
use mcap::sans_io::{LinearReadEvent, LinearReader};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use prost::Message as _;

// Not `BackendStyle`: in scope, it would make `Color::stroke_width` ambiguous.
use plotters_backend::{BackendColor, BackendCoord, BackendTextStyle, DrawingErrorKind};

use std::collections::HashMap;
use std::io::Read as _;
use std::ops::Range;
use std::path::Path;

use laneplay::schema::VehicleStates;

/// The topic the figure is drawn from.
pub const VEHICLES_TOPIC: &str = "/laneplay/vehicles";

/// I_col at and above which the engine counts a near crash; drawn as the dashed red line.
pub const NEAR_CRASH_ICOL: f64 = 0.5;

/// At most this many points are drawn per series; a longer series is decimated.
pub const MAX_POINTS: usize = 4000;

pub(crate) const FONT: &str = "sans-serif";

/// What to draw and how big.
#[derive(Debug, Clone)]
pub struct PlotOptions {
    /// Only these vehicle ids, in this order. `None`: every plugin-driven vehicle (and the
    /// props too with `include_props`), in the log's order.
    pub vehicles: Option<Vec<String>>,
    pub include_props: bool,
    pub width: u32,
    pub height: u32,
}

impl Default for PlotOptions {
    fn default() -> Self {
        PlotOptions {
            vehicles: None,
            include_props: false,
            width: 1000,
            height: 900,
        }
    }
}

/// What was drawn, for the command line's one-line report.
#[derive(Debug, Clone)]
pub struct PlotReport {
    pub vehicles: Vec<String>,
    /// Samples per vehicle (the number of `/laneplay/vehicles` messages it appears in).
    pub samples: usize,
    /// Whether the series were thinned to [`MAX_POINTS`] points for drawing.
    pub decimated: bool,
}

#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    #[error("cannot tell the figure format of {path}: the file name must end in .png or .svg")]
    Format { path: String },
    #[error("cannot read {path}: {cause}")]
    Read { path: String, cause: String },
    #[error(
        "{path} is not an MCAP file ({cause})\n  help: `laneplay plot` reads the logs written by `laneplay run`"
    )]
    NotMcap { path: String, cause: String },
    #[error(
        "{path} is not a complete MCAP file: {cause}\n  help: a log that is still being written is named *.mcap.partial; a truncated log can be recovered with `mcap recover` from the MCAP CLI"
    )]
    Incomplete { path: String, cause: String },
    #[error(
        "{path} has no {VEHICLES_TOPIC} topic (its topics: {topics})\n  help: `laneplay plot` reads the logs written by `laneplay run`"
    )]
    NoVehicleTopic { path: String, topics: String },
    #[error("{path}: {cause}")]
    BadVehicles { path: String, cause: String },
    #[error("--vehicles: {unknown} not in the log; its vehicles are {known}")]
    UnknownVehicles { unknown: String, known: String },
    #[error("{0}")]
    NothingToDraw(String),
    #[error("cannot write {path}: {cause}")]
    Write { path: String, cause: String },
    #[error("cannot draw the figure: {0}")]
    Draw(String),
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Format {
    Png,
    Svg,
}

impl Format {
    fn of(path: &Path) -> Option<Format> {
        let ext = path.extension()?.to_str()?.to_ascii_lowercase();
        match ext.as_str() {
            "png" => Some(Format::Png),
            "svg" => Some(Format::Svg),
            _ => None,
        }
    }
}

/// Read `log` and draw its figure to `out` (.png or .svg, from the file name).
pub fn plot(log: &Path, out: &Path, options: &PlotOptions) -> Result<PlotReport, PlotError> {
    let out_name = out.display().to_string();
    // Both checks come before reading, which can take a while on a long log.
    let format = Format::of(out).ok_or_else(|| PlotError::Format {
        path: out_name.clone(),
    })?;
    if out.is_dir() {
        return Err(PlotError::Write {
            path: out_name,
            cause: "it is a folder".into(),
        });
    }
    let figure = read_log(log, options)?;
    let bytes = render(&figure, format, options.width, options.height)?;
    let write_err = |e: std::io::Error| PlotError::Write {
        path: out_name.clone(),
        cause: e.to_string(),
    };
    // Like `laneplay run -o`, a missing output folder is made rather than refused.
    if let Some(dir) = out.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| {
            // The OS says "File exists" when a file stands where a folder is wanted.
            match dir.ancestors().find(|a| a.is_file()) {
                Some(file) => PlotError::Write {
                    path: out_name.clone(),
                    cause: format!("{} is a file, not a folder", file.display()),
                },
                None => write_err(e),
            }
        })?;
    }
    std::fs::write(out, bytes).map_err(write_err)?;
    Ok(PlotReport {
        vehicles: figure.vehicles.iter().map(|v| v.id.clone()).collect(),
        samples: figure
            .vehicles
            .iter()
            .map(|v| v.lateral.samples)
            .max()
            .unwrap_or(0),
        decimated: figure.vehicles.iter().any(|v| v.lateral.per_bucket > 1),
    })
}

/// One series being collected, decimated as it streams in because its length is unknown
/// until the end of the file.
///
/// Up to [`MAX_POINTS`] samples every sample is kept, so short runs are drawn exactly. Past
/// that, consecutive samples are grouped into buckets of `per_bucket` (a power of two) and each
/// bucket is drawn as its lowest and its highest sample, in time order: the line keeps its
/// envelope, so a brief I_col spike over the threshold or the start of a lane change is never
/// thinned away, which drawing every k-th sample could do. When the buckets would exceed
/// `MAX_POINTS / 2`, neighbours are merged and `per_bucket` doubles, so memory stays bounded
/// however long the log is. The first and last samples are kept as well, so the line still
/// spans the whole run when they are neither extreme of their bucket.
#[derive(Debug, Clone)]
pub struct Series {
    buckets: Vec<Bucket>,
    per_bucket: usize,
    samples: usize,
    first: Option<(f64, f64)>,
    last: Option<(f64, f64)>,
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    n: usize,
    lo: (f64, f64),
    hi: (f64, f64),
}

impl Bucket {
    fn merge(self, other: Bucket) -> Bucket {
        Bucket {
            n: self.n + other.n,
            lo: if other.lo.1 < self.lo.1 { other.lo } else { self.lo },
            hi: if other.hi.1 > self.hi.1 { other.hi } else { self.hi },
        }
    }
}

impl Default for Series {
    fn default() -> Self {
        Series {
            buckets: Vec::new(),
            per_bucket: 1,
            samples: 0,
            first: None,
            last: None,
        }
    }
}

impl Series {
    pub fn push(&mut self, t: f64, v: f64) {
        if !(t.is_finite() && v.is_finite()) {
            return;
        }
        self.samples += 1;
        self.first.get_or_insert((t, v));
        self.last = Some((t, v));
        match self.buckets.last_mut() {
            Some(b) if b.n < self.per_bucket => {
                *b = b.merge(Bucket {
                    n: 1,
                    lo: (t, v),
                    hi: (t, v),
                })
            }
            _ => {
                self.buckets.push(Bucket {
                    n: 1,
                    lo: (t, v),
                    hi: (t, v),
                });
                if self.per_bucket == 1 && self.buckets.len() > MAX_POINTS {
                    // Raw samples are one point each, buckets two: 4 samples a bucket halves
                    // the points, where 2 would change nothing.
                    self.compact(4);
                } else if self.per_bucket > 1 && self.buckets.len() > MAX_POINTS / 2 {
                    self.compact(2);
                }
            }
        }
    }

    fn compact(&mut self, factor: usize) {
        let merged: Vec<Bucket> = self
            .buckets
            .chunks(factor)
            .map(|group| {
                group
                    .iter()
                    .copied()
                    .reduce(Bucket::merge)
                    .expect("chunks are not empty")
            })
            .collect();
        self.buckets = merged;
        self.per_bucket *= factor;
    }

    /// The points to draw, in time order.
    pub fn points(&self) -> impl Iterator<Item = (f64, f64)> + Clone + '_ {
        let inner = self.buckets.iter().flat_map(|b| {
            let (first, second) = if b.lo.0 <= b.hi.0 {
                (b.lo, b.hi)
            } else {
                (b.hi, b.lo)
            };
            std::iter::once(first).chain((first.0 != second.0).then_some(second))
        });
        let (start, end) = match (self.buckets.first(), self.buckets.last()) {
            (Some(a), Some(b)) => (a.lo.0.min(a.hi.0), b.lo.0.max(b.hi.0)),
            _ => (f64::NAN, f64::NAN),
        };
        // Already among the bucket points when they are an extreme of their bucket.
        let first = self.first.filter(|p| p.0 < start);
        let last = self.last.filter(|p| p.0 > end);
        first.into_iter().chain(inner).chain(last)
    }

    #[cfg(test)]
    pub fn samples(&self) -> usize {
        self.samples
    }

    fn value_range(&self) -> Option<(f64, f64)> {
        self.buckets.iter().fold(None, |acc, b| match acc {
            None => Some((b.lo.1, b.hi.1)),
            Some((lo, hi)) => Some((lo.min(b.lo.1), hi.max(b.hi.1))),
        })
    }

    fn time_range(&self) -> Option<(f64, f64)> {
        Some((self.first?.0, self.last?.0))
    }
}

#[derive(Debug, Clone)]
struct VehicleSeries {
    id: String,
    /// The paper's lateral position, -y, m.
    lateral: Series,
    /// km/h.
    speed: Series,
    icol: Series,
}

impl VehicleSeries {
    fn new(id: &str) -> Self {
        VehicleSeries {
            id: id.to_string(),
            lateral: Series::default(),
            speed: Series::default(),
            icol: Series::default(),
        }
    }
}

#[derive(Debug, Clone)]
struct Figure {
    title: String,
    vehicles: Vec<VehicleSeries>,
    /// From the scenario attached to the log, to draw the road's full width and name the
    /// lane spacing; the log still plots without them.
    lanes: Option<u32>,
    lane_width: f64,
}

/// Where a vehicle id seen in the log goes: its index in the drawn series, or nowhere.
struct Seen {
    slot: Option<usize>,
    is_prop: bool,
}

fn read_log(log: &Path, options: &PlotOptions) -> Result<Figure, PlotError> {
    let path = log.display().to_string();
    let read_err = |cause: String| PlotError::Read {
        path: path.clone(),
        cause,
    };
    let mut file = std::fs::File::open(log).map_err(|e| read_err(e.to_string()))?;
    if file.metadata().is_ok_and(|m| m.is_dir()) {
        return Err(read_err("it is a folder".into()));
    }

    let mut reader = LinearReader::new();
    let mut header_seen = false;
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut topics: Vec<String> = Vec::new();
    let mut vehicles_channel: Option<u16> = None;
    let mut title: Option<String> = None;
    let mut lanes: Option<u32> = None;
    let mut lane_width = 3.3;
    let mut messages = 0usize;

    // Ids as typed, less blanks and repeats (`--vehicles v1,,v1`), which would draw nothing.
    let wanted: Option<Vec<String>> = options.vehicles.as_ref().map(|ids| {
        let mut unique: Vec<String> = Vec::new();
        for id in ids.iter().map(|id| id.trim()).filter(|id| !id.is_empty()) {
            if !unique.iter().any(|u| u == id) {
                unique.push(id.to_string());
            }
        }
        unique
    });
    if wanted.as_ref().is_some_and(Vec::is_empty) {
        return Err(PlotError::NothingToDraw(
            "--vehicles names no vehicle: give ids separated by commas, e.g. --vehicles v1,v2".into(),
        ));
    }
    let mut seen: HashMap<String, Seen> = HashMap::new();
    let mut seen_order: Vec<String> = Vec::new();
    let mut drawn: Vec<VehicleSeries> = match &wanted {
        Some(ids) => ids.iter().map(|id| VehicleSeries::new(id)).collect(),
        None => Vec::new(),
    };

    while let Some(event) = reader.next_event() {
        let event = event.map_err(|e| {
            if header_seen {
                PlotError::Incomplete {
                    path: path.clone(),
                    cause: e.to_string(),
                }
            } else {
                // Before the header the reader has only looked for the magic bytes; its own
                // words ("ended in the middle of a record") would puzzle someone who passed
                // a text file.
                let cause = match e {
                    mcap::McapError::BadMagic | mcap::McapError::UnexpectedEof => {
                        if file.metadata().is_ok_and(|m| m.len() == 0) {
                            "it is empty".to_string()
                        } else {
                            "it does not begin with the MCAP magic bytes".to_string()
                        }
                    }
                    other => other.to_string(),
                };
                PlotError::NotMcap {
                    path: path.clone(),
                    cause,
                }
            }
        })?;
        let (opcode, data) = match event {
            LinearReadEvent::ReadRequest(need) => {
                let n = loop {
                    match file.read(reader.insert(need)) {
                        Ok(n) => break n,
                        Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                        Err(e) => return Err(read_err(e.to_string())),
                    }
                };
                reader.notify_read(n);
                continue;
            }
            LinearReadEvent::Record { opcode, data } => (opcode, data),
        };
        let record = mcap::parse_record(opcode, data).map_err(|e| PlotError::Incomplete {
            path: path.clone(),
            cause: e.to_string(),
        })?;
        match record {
            mcap::records::Record::Header(_) => header_seen = true,
            mcap::records::Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            mcap::records::Record::Channel(ch) => {
                if !topics.contains(&ch.topic) {
                    topics.push(ch.topic.clone());
                }
                if ch.topic == VEHICLES_TOPIC && vehicles_channel.is_none() {
                    let schema = schemas.get(&ch.schema_id).map(String::as_str).unwrap_or("");
                    if ch.message_encoding != "protobuf" || schema != "laneplay.VehicleStates" {
                        return Err(PlotError::BadVehicles {
                            path: path.clone(),
                            cause: format!(
                                "{VEHICLES_TOPIC} carries `{schema}` ({}), not laneplay.VehicleStates (protobuf)",
                                ch.message_encoding
                            ),
                        });
                    }
                    vehicles_channel = Some(ch.id);
                }
            }
            mcap::records::Record::Metadata(m) if m.name == "laneplay" => {
                title = m.metadata.get("scenario").cloned();
            }
            mcap::records::Record::Attachment { header, data, .. }
                if header.media_type == "application/toml" =>
            {
                if let Some((n, w)) = road_of(&data) {
                    lanes = n;
                    lane_width = w;
                }
            }
            mcap::records::Record::Message { header, data }
                if Some(header.channel_id) == vehicles_channel =>
            {
                let states = VehicleStates::decode(data.as_ref()).map_err(|e| PlotError::BadVehicles {
                    path: path.clone(),
                    cause: format!(
                        "message {} on {VEHICLES_TOPIC} is not a laneplay.VehicleStates: {e}",
                        messages + 1
                    ),
                })?;
                messages += 1;
                for v in &states.vehicles {
                    let entry = match seen.get(&v.id) {
                        Some(e) => e,
                        None => {
                            let is_prop = v.plugin == "prop";
                            let slot = match &wanted {
                                Some(ids) => ids.iter().position(|id| *id == v.id),
                                None if is_prop && !options.include_props => None,
                                None => {
                                    drawn.push(VehicleSeries::new(&v.id));
                                    Some(drawn.len() - 1)
                                }
                            };
                            seen_order.push(v.id.clone());
                            seen.entry(v.id.clone()).or_insert(Seen { slot, is_prop })
                        }
                    };
                    if let Some(i) = entry.slot {
                        let s = &mut drawn[i];
                        s.lateral.push(states.t, -v.y);
                        s.speed.push(states.t, v.speed * 3.6);
                        s.icol.push(states.t, v.icol);
                    }
                }
            }
            _ => {}
        }
    }

    if vehicles_channel.is_none() {
        return Err(PlotError::NoVehicleTopic {
            path,
            topics: if topics.is_empty() {
                "none".into()
            } else {
                topics.join(", ")
            },
        });
    }
    if messages == 0 {
        return Err(PlotError::NothingToDraw(format!(
            "{path} has no messages on {VEHICLES_TOPIC}: the run logged no step"
        )));
    }
    if let Some(ids) = &wanted {
        let unknown: Vec<&str> = ids
            .iter()
            .filter(|id| !seen.contains_key(*id))
            .map(String::as_str)
            .collect();
        if !unknown.is_empty() {
            return Err(PlotError::UnknownVehicles {
                unknown: unknown
                    .iter()
                    .map(|id| format!("`{id}`"))
                    .collect::<Vec<_>>()
                    .join(", ")
                    + if unknown.len() == 1 { " is" } else { " are" },
                known: list_ids(&seen_order, &seen),
            });
        }
    }
    if seen.is_empty() {
        return Err(PlotError::NothingToDraw(format!(
            "{path} has no vehicles to draw"
        )));
    }
    if drawn.is_empty() {
        return Err(PlotError::NothingToDraw(format!(
            "{path} has no plugin-driven vehicles, only props ({})\n  help: add --all to draw the props, or pick ids with --vehicles",
            list_ids(&seen_order, &seen)
        )));
    }
    Ok(Figure {
        title: title.unwrap_or_else(|| {
            log.file_stem()
                .map_or_else(|| path.clone(), |s| s.to_string_lossy().into_owned())
        }),
        vehicles: drawn,
        lanes,
        lane_width,
    })
}

/// The ids for an error message: all of them for a small road, the first ones of a big one.
fn list_ids(order: &[String], seen: &HashMap<String, Seen>) -> String {
    const SHOWN: usize = 20;
    let mut s = order
        .iter()
        .take(SHOWN)
        .map(|id| {
            if seen.get(id).is_some_and(|e| e.is_prop) {
                format!("{id} (prop)")
            } else {
                id.clone()
            }
        })
        .collect::<Vec<_>>()
        .join(", ");
    if order.len() > SHOWN {
        s += &format!(" and {} more", order.len() - SHOWN);
    }
    s
}

/// `[road] lanes` and `lane_width` of the attached scenario, with the scenario's defaults.
fn road_of(toml_bytes: &[u8]) -> Option<(Option<u32>, f64)> {
    let table: toml::Table = std::str::from_utf8(toml_bytes).ok()?.parse().ok()?;
    let road = table.get("road").and_then(|r| r.as_table());
    let lanes = road
        .and_then(|r| r.get("lanes"))
        .map_or(Some(3), |v| v.as_integer().and_then(|n| u32::try_from(n).ok()));
    let width = road
        .and_then(|r| r.get("lane_width"))
        .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
        .filter(|w| w.is_finite() && *w > 0.0)
        .unwrap_or(3.3);
    Some((lanes, width))
}

pub(crate) fn register_font() -> Result<(), PlotError> {
    static REGISTERED: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
    let ok = *REGISTERED.get_or_init(|| {
        plotters::style::register_font(FONT, FontStyle::Normal, ttf_noto_sans::REGULAR).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(PlotError::Draw("the embedded Noto Sans font did not load".into()))
    }
}

fn render(figure: &Figure, format: Format, width: u32, height: u32) -> Result<Vec<u8>, PlotError> {
    register_font()?;
    let draw_err = |e: String| PlotError::Draw(e);
    match format {
        Format::Png => {
            let font = FontRef::try_from_slice(ttf_noto_sans::REGULAR)
                .map_err(|_| draw_err("the embedded Noto Sans font did not load".into()))?;
            let mut rgb = vec![0u8; width as usize * height as usize * 3];
            {
                let bitmap = BitMapBackend::with_buffer(&mut rgb, (width, height));
                let root = GlyphText { inner: bitmap, font }.into_drawing_area();
                draw(&root, figure).map_err(|e| draw_err(e.to_string()))?;
                root.present().map_err(|e| draw_err(e.to_string()))?;
            }
            encode_png(&rgb, width, height).map_err(|e| draw_err(format!("PNG encoding: {e}")))
        }
        Format::Svg => {
            let mut svg = String::new();
            {
                let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
                draw(&root, figure).map_err(|e| draw_err(e.to_string()))?;
                root.present().map_err(|e| draw_err(e.to_string()))?;
            }
            Ok(svg.into_bytes())
        }
    }
}

/// A bitmap backend whose text is laid out and rasterized here with ab_glyph; everything else
/// goes to `inner`. plotters 0.3.7 draws ab_glyph glyphs without their left side bearing, so
/// letters shift by varying amounts ("lane1  centre" for "lane 1 centre").
pub(crate) struct GlyphText<DB> {
    pub(crate) inner: DB,
    pub(crate) font: FontRef<'static>,
}

impl<DB> GlyphText<DB> {
    /// The glyphs of `text` at `size` px (plotters' font size, the line height), positioned in a
    /// box whose top-left is (0, 0), and the box's size.
    fn layout(&self, text: &str, size: f64) -> (Vec<Glyph>, (u32, u32)) {
        let font = self.font.as_scaled(PxScale::from(size as f32));
        let mut caret = 0.0f32;
        let mut prev: Option<GlyphId> = None;
        let mut glyphs = Vec::with_capacity(text.len());
        for c in text.chars() {
            let id = font.glyph_id(c);
            if let Some(p) = prev {
                caret += font.kern(p, id);
            }
            glyphs.push(id.with_scale_and_position(font.scale(), point(caret, font.ascent())));
            caret += font.h_advance(id);
            prev = Some(id);
        }
        (glyphs, (caret.ceil() as u32, font.height().ceil() as u32))
    }
}

impl<DB: DrawingBackend> DrawingBackend for GlyphText<DB> {
    type ErrorType = DB::ErrorType;

    fn get_size(&self) -> (u32, u32) {
        self.inner.get_size()
    }
    fn ensure_prepared(&mut self) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.ensure_prepared()
    }
    fn present(&mut self) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.present()
    }
    fn draw_pixel(
        &mut self,
        p: BackendCoord,
        c: BackendColor,
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.draw_pixel(p, c)
    }
    fn draw_line<S: plotters_backend::BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.draw_line(from, to, style)
    }
    fn draw_rect<S: plotters_backend::BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.draw_rect(upper_left, bottom_right, style, fill)
    }
    fn draw_path<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.draw_path(path, style)
    }
    fn draw_circle<S: plotters_backend::BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.draw_circle(center, radius, style, fill)
    }
    fn fill_polygon<S: plotters_backend::BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.fill_polygon(vert, style)
    }
    fn blit_bitmap(
        &mut self,
        pos: BackendCoord,
        size: (u32, u32),
        src: &[u8],
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        self.inner.blit_bitmap(pos, size, src)
    }

    fn estimate_text_size<S: BackendTextStyle>(
        &self,
        text: &str,
        style: &S,
    ) -> Result<(u32, u32), DrawingErrorKind<DB::ErrorType>> {
        Ok(self.layout(text, style.size()).1)
    }

    fn draw_text<S: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &S,
        pos: BackendCoord,
    ) -> Result<(), DrawingErrorKind<DB::ErrorType>> {
        let colour = style.color();
        if colour.alpha == 0.0 {
            return Ok(());
        }
        let (glyphs, (w, h)) = self.layout(text, style.size());
        let (w, h) = (w as i32, h as i32);
        let anchor = style.anchor();
        let dx = match anchor.h_pos {
            HPos::Left => 0,
            HPos::Center => -w / 2,
            HPos::Right => -w,
        };
        let dy = match anchor.v_pos {
            VPos::Top => 0,
            VPos::Center => -h / 2,
            VPos::Bottom => -h,
        };
        let turn = style.transform();
        for glyph in glyphs {
            let Some(outline) = self.font.outline_glyph(glyph) else {
                continue;
            };
            let min = outline.px_bounds().min;
            let (x0, y0) = (min.x as i32 + dx, min.y as i32 + dy);
            let mut result = Ok(());
            outline.draw(|x, y, coverage| {
                if result.is_ok() {
                    let (tx, ty) = turn.transform(x0 + x as i32, y0 + y as i32);
                    let c = BackendColor {
                        alpha: colour.alpha * f64::from(coverage),
                        rgb: colour.rgb,
                    };
                    result = self.inner.draw_pixel((pos.0 + tx, pos.1 + ty), c);
                }
            });
            result?;
        }
        Ok(())
    }
}

pub(crate) fn encode_png(rgb: &[u8], width: u32, height: u32) -> Result<Vec<u8>, png::EncodingError> {
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(rgb)?;
    writer.finish()?;
    Ok(out)
}

/// Tableau 10 without its red, which is the threshold's colour; blue first, as the paper draws
/// its I_col.
const COLOURS: [RGBColor; 9] = [
    RGBColor(31, 119, 180),
    RGBColor(255, 127, 14),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
    RGBColor(227, 119, 194),
    RGBColor(127, 127, 127),
    RGBColor(188, 189, 34),
    RGBColor(23, 190, 207),
];
const THRESHOLD_COLOUR: RGBColor = RGBColor(214, 39, 40);

pub(crate) fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

type DrawResult<DB> = Result<(), DrawingAreaErrorKind<<DB as DrawingBackend>::ErrorType>>;

fn draw<DB: DrawingBackend>(root: &DrawingArea<DB, Shift>, figure: &Figure) -> DrawResult<DB> {
    root.fill(&WHITE)?;
    let root = root.titled(&figure.title, (FONT, 24))?;

    let label_style: TextStyle = (FONT, 14).into();
    let (width, _) = root.dim_in_pixel();
    let legend_w = figure
        .vehicles
        .iter()
        .map(|v| v.id.as_str())
        .chain(["near-crash", "I_col = 0.5"])
        .map(|s| root.estimate_text_size(s, &label_style).map(|(w, _)| w))
        .try_fold(0u32, |acc, w| w.map(|w| acc.max(w)))?
        .saturating_add(56)
        .min(width / 3);
    let (plots, legend) = root.split_horizontally(width.saturating_sub(legend_w));
    let panels = plots.split_evenly((3, 1));

    let (t0, t1) = figure
        .vehicles
        .iter()
        .filter_map(|v| v.lateral.time_range())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (lo, hi)| {
            (a.min(lo), b.max(hi))
        });
    let t = if t1 > t0 { t0..t1 } else { t0 - 0.5..t0 + 0.5 };

    let w = figure.lane_width;
    let mut lateral = span(figure.vehicles.iter().map(|v| &v.lateral), w, 0.08);
    if let Some(n) = figure.lanes {
        // The whole road, edge to edge, so a lane change reads against the lanes it crosses.
        lateral = lateral.start.min(-w / 2.0)..lateral.end.max((f64::from(n) - 0.5) * w);
    }
    let speed = span(figure.vehicles.iter().map(|v| &v.speed), 10.0, 0.08);
    let icol = 0.0..1.05;

    panel(
        &panels[0],
        &format!("Lateral position (lane 1 centre = 0 m, lane k at (k\u{2212}1)\u{b7}{w} m)"),
        "lateral position \u{2212}y (m)",
        None,
        (t.clone(), lateral),
        figure,
        |v| &v.lateral,
        None,
    )?;
    panel(
        &panels[1],
        "Speed",
        "speed (km/h)",
        None,
        (t.clone(), speed),
        figure,
        |v| &v.speed,
        None,
    )?;
    panel(
        &panels[2],
        "Collision possibility index",
        "I_col (0..1)",
        Some("time t (s)"),
        (t, icol),
        figure,
        |v| &v.icol,
        Some(NEAR_CRASH_ICOL),
    )?;

    let (_, panel_h) = panels[0].dim_in_pixel();
    draw_legend(&legend, figure, panel_h as i32, &label_style)
}

/// The value range of some series, widened to at least `min_span` and padded by `pad` of
/// its width on each side, so flat traces do not lie on the frame.
fn span<'a>(series: impl Iterator<Item = &'a Series>, min_span: f64, pad: f64) -> Range<f64> {
    let (lo, hi) = series
        .filter_map(Series::value_range)
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), (lo, hi)| {
            (a.min(lo), b.max(hi))
        });
    if !(lo.is_finite() && hi.is_finite()) {
        return 0.0..1.0;
    }
    let extra = ((min_span - (hi - lo)) / 2.0).max(0.0);
    let (lo, hi) = (lo - extra, hi + extra);
    let pad = (hi - lo) * pad;
    lo - pad..hi + pad
}

#[allow(clippy::too_many_arguments)]
fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    caption: &str,
    y_desc: &str,
    x_desc: Option<&str>,
    (t, y): (Range<f64>, Range<f64>),
    figure: &Figure,
    pick: impl Fn(&VehicleSeries) -> &Series,
    threshold: Option<f64>,
) -> DrawResult<DB> {
    let t_range = t.clone();
    let mut chart = ChartBuilder::on(area)
        .caption(caption, (FONT, 16))
        .margin_top(4)
        .margin_bottom(4)
        .margin_left(8)
        .margin_right(12)
        .x_label_area_size(if x_desc.is_some() { 44 } else { 26 })
        .y_label_area_size(62)
        .build_cartesian_2d(t, y)?;
    let mut mesh = chart.configure_mesh();
    mesh.y_desc(y_desc)
        .label_style((FONT, 13))
        .axis_desc_style((FONT, 14))
        .bold_line_style(RGBColor(225, 225, 225))
        .light_line_style(RGBColor(244, 244, 244))
        .x_labels(12)
        .y_labels(6);
    if let Some(d) = x_desc {
        mesh.x_desc(d);
    }
    mesh.draw()?;
    let n = figure.vehicles.len();
    for (i, v) in figure.vehicles.iter().enumerate() {
        // A pair's I_col is the same for both of its vehicles, so traces often coincide: with
        // few vehicles the earlier ones are drawn wider, beneath, and stay visible.
        let width = if n <= 3 { 2 + 2 * (n - 1 - i) as u32 } else { 2 };
        chart.draw_series(LineSeries::new(pick(v).points(), colour(i).stroke_width(width)))?;
    }
    if let Some(level) = threshold {
        chart.draw_series(DashedLineSeries::new(
            [(t_range.start, level), (t_range.end, level)],
            10,
            6,
            THRESHOLD_COLOUR.stroke_width(2),
        ))?;
    }
    Ok(())
}

/// The legend sits in its own column right of the panels rather than inside one, where it
/// would hide the traces it names.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    figure: &Figure,
    panel_h: i32,
    style: &TextStyle,
) -> DrawResult<DB> {
    const ROW: i32 = 22;
    let left = style.pos(Pos::new(HPos::Left, VPos::Center));
    let sample = |y: i32, c: RGBColor| PathElement::new(vec![(4, y), (32, y)], c.stroke_width(3));
    let top = 34;
    // Vehicles may fill the column down to where the threshold's entry begins.
    let rows = ((2 * panel_h + 20 - top) / ROW).max(1) as usize;
    let n = figure.vehicles.len();
    let shown = if n > rows { rows - 1 } else { n };
    for (i, v) in figure.vehicles.iter().take(shown).enumerate() {
        let y = top + i as i32 * ROW;
        area.draw(&sample(y, colour(i)))?;
        area.draw_text(&v.id, &left, (40, y))?;
    }
    if shown < n {
        area.draw_text(
            &format!("+{} more", n - shown),
            &left,
            (8, top + shown as i32 * ROW),
        )?;
    }
    let y = 2 * panel_h + 40;
    for x in [4, 15, 26] {
        area.draw(&PathElement::new(
            vec![(x, y), (x + 7, y)],
            THRESHOLD_COLOUR.stroke_width(2),
        ))?;
    }
    area.draw_text("near-crash", &left, (40, y))?;
    area.draw_text(&format!("I_col = {NEAR_CRASH_ICOL}"), &left, (40, y + ROW - 4))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_series_are_exact() {
        let mut s = Series::default();
        for i in 0..MAX_POINTS {
            s.push(i as f64, (i % 7) as f64);
        }
        let pts: Vec<_> = s.points().collect();
        assert_eq!(pts.len(), MAX_POINTS);
        assert_eq!(pts[10], (10.0, 3.0));
    }

    #[test]
    fn long_series_keep_their_extremes_within_the_cap() {
        let mut s = Series::default();
        let n = 1_000_003;
        for i in 0..n {
            let v = if i == 777_777 {
                0.9
            } else {
                0.1 * ((i as f64) * 0.001).sin()
            };
            s.push(i as f64 * 0.01, v);
        }
        assert_eq!(s.samples(), n);
        let pts: Vec<_> = s.points().collect();
        assert!(pts.len() <= MAX_POINTS, "{} points", pts.len());
        assert!(pts.len() > MAX_POINTS / 4, "{} points", pts.len());
        assert!(pts.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        assert!(pts.contains(&(777_777.0 * 0.01, 0.9)), "the spike survives");
        assert_eq!(pts.first().unwrap().0, 0.0);
        assert_eq!(pts.last().unwrap().0, (n - 1) as f64 * 0.01);
    }

    #[test]
    fn format_from_extension() {
        assert_eq!(Format::of(Path::new("a/fig.PNG")), Some(Format::Png));
        assert_eq!(Format::of(Path::new("fig.svg")), Some(Format::Svg));
        assert_eq!(Format::of(Path::new("fig.jpg")), None);
        assert_eq!(Format::of(Path::new("fig")), None);
    }
}
