//! `laneplay plot`: a log drawn the way the paper draws its unit tests, so a run can be set
//! beside Yoo & Langari's Figures 7-10 and read at a glance, with no viewer or notebook.
//!
//! ```text
//! laneplay plot run.mcap -o fig.png            # or fig.svg
//! laneplay plot run.mcap -o fig.svg --vehicles v1,v2 --width 1400 --height 1000
//! ```
//!
//! The figure (`figure`) has three panels on one time axis, one colour per vehicle and a
//! legend of ids: lateral position, in the paper's convention (the road frame's `-y`: lane 1's
//! centre at 0, lane k's at (k-1)·w); speed in km/h; and the collision possibility index I_col
//! with the near-crash threshold 0.5 as a dashed red line. The title is the scenario's name
//! from the log's metadata. By default the plugin-driven vehicles are drawn, since props only
//! follow their script; `--all` adds the props and `--vehicles` picks ids.
//!
//! The log is read in one streaming pass with the library's reader, so memory does not grow
//! with the log: only the series being drawn are kept, each capped at [`MAX_POINTS`] points by
//! min/max decimation ([`Series`]). Both formats are written with `std::fs`, so a bad output
//! path gets the operating system's own reason.

pub mod canvas;
mod figure;
mod series;

use std::collections::HashMap;
use std::path::Path;

use clap::Args;
use prost::Message as _;

use laneplay::log::format::{PROP_LABEL, PROTOBUF, metadata, schema_name, topic::VEHICLES};
use laneplay::log::read::{LogError, LogFile};
use laneplay::log::schema::VehicleStates;
use laneplay::scenario::Scenario;
pub use series::{MAX_POINTS, Series};

/// `laneplay plot`'s arguments.
#[derive(Args)]
pub struct PlotArgs {
    /// Log written by `laneplay run`.
    log: std::path::PathBuf,
    /// Output figure; the format comes from the extension: .png or .svg.
    #[arg(short, long)]
    out: std::path::PathBuf,
    /// Only these vehicles (comma-separated ids). Default: every plugin-driven vehicle.
    #[arg(long, value_delimiter = ',', value_name = "IDS", conflicts_with = "all")]
    vehicles: Option<Vec<String>>,
    /// Draw the props as well as the plugin-driven vehicles.
    #[arg(long)]
    all: bool,
    /// Figure width, pixels.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(400..=10000))]
    width: u32,
    /// Figure height, pixels.
    #[arg(long, default_value_t = 900, value_parser = clap::value_parser!(u32).range(400..=10000))]
    height: u32,
}

/// `laneplay plot LOG -o FIG`: draw, then say what was drawn in one line.
pub fn execute(args: PlotArgs) -> crate::args::Outcome {
    let options = PlotOptions {
        vehicles: args.vehicles,
        include_props: args.all,
        width: args.width,
        height: args.height,
    };
    if let Some(clash) = laneplay::files::clash(&[("the log", &args.log)], &[("-o", &args.out)]) {
        return Ok(crate::args::usage(clash));
    }
    let report = plot(&args.log, &args.out, &options).map_err(|e| e.to_string())?;
    let drawn = match report.vehicles.len() {
        n if n <= 8 => report.vehicles.join(", "),
        n => format!("{n} vehicles, {} ...", report.vehicles[..4].join(", ")),
    };
    outln!(
        "wrote {} ({}x{}): {drawn} ({} samples each{})",
        args.out.display(),
        options.width,
        options.height,
        report.samples,
        if report.decimated {
            format!(", drawn as at most {MAX_POINTS} points")
        } else {
            String::new()
        }
    );
    Ok(std::process::ExitCode::SUCCESS)
}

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
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(
        "{path} has no {VEHICLES} topic (its topics: {topics})\n  help: `laneplay plot` reads the logs written by `laneplay run`"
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
    let bytes = figure::render(&figure, format, options.width, options.height)?;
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
    laneplay::files::write_atomic(out, &bytes).map_err(write_err)?;
    Ok(PlotReport {
        vehicles: figure.vehicles.iter().map(|v| v.id.clone()).collect(),
        samples: figure
            .vehicles
            .iter()
            .map(|v| v.lateral.samples())
            .max()
            .unwrap_or(0),
        decimated: figure.vehicles.iter().any(|v| v.lateral.is_decimated()),
    })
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

    let file = LogFile::open(log)?;
    let head = file.summary();
    let Some(channel) = head.channel(VEHICLES) else {
        let topics: Vec<&str> = head.channels.iter().map(|c| c.topic.as_str()).collect();
        return Err(PlotError::NoVehicleTopic {
            path,
            topics: if topics.is_empty() {
                "none".into()
            } else {
                topics.join(", ")
            },
        });
    };
    if channel.message_encoding != PROTOBUF || channel.schema_name != schema_name::VEHICLE_STATES {
        return Err(PlotError::BadVehicles {
            path: path.clone(),
            cause: format!(
                "{VEHICLES} carries `{}` ({}), not {} ({PROTOBUF})",
                channel.schema_name,
                channel.message_encoding,
                schema_name::VEHICLE_STATES
            ),
        });
    }
    let title = head
        .metadata
        .get(metadata::RUN)
        .and_then(|m| m.get(metadata::run::SCENARIO))
        .cloned();
    // The road of the attached scenario, to draw its full width; the log plots without it.
    let road = head
        .scenario_attachment()
        .and_then(|(_, data)| Scenario::from_str(std::str::from_utf8(data).ok()?, None).ok())
        .map(|s| s.road);

    let mut seen: HashMap<String, Seen> = HashMap::new();
    let mut seen_order: Vec<String> = Vec::new();
    let mut drawn: Vec<VehicleSeries> = match &wanted {
        Some(ids) => ids.iter().map(|id| VehicleSeries::new(id)).collect(),
        None => Vec::new(),
    };
    let mut messages = 0usize;
    for m in file.messages()? {
        let m = m?;
        if m.channel.id != channel.id {
            continue;
        }
        let states = VehicleStates::decode(m.data.as_slice()).map_err(|e| PlotError::BadVehicles {
            path: path.clone(),
            cause: format!(
                "message {} on {VEHICLES} is not a {}: {e}",
                messages + 1,
                schema_name::VEHICLE_STATES
            ),
        })?;
        messages += 1;
        for v in &states.vehicles {
            let entry = match seen.get(&v.id) {
                Some(e) => e,
                None => {
                    let is_prop = v.plugin == PROP_LABEL;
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

    if messages == 0 {
        return Err(PlotError::NothingToDraw(format!(
            "{path} has no messages on {VEHICLES}: the run logged no step"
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
        lanes: road.map(|r| r.lanes),
        lane_width: road.map_or(laneplay::scenario::DEFAULT_LANE_WIDTH_M, |r| r.lane_width_m),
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn format_from_extension() {
        assert_eq!(Format::of(Path::new("a/fig.PNG")), Some(Format::Png));
        assert_eq!(Format::of(Path::new("fig.svg")), Some(Format::Svg));
        assert_eq!(Format::of(Path::new("fig.jpg")), None);
        assert_eq!(Format::of(Path::new("fig")), None);
    }
}
