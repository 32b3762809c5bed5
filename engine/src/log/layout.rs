//! Foxglove layouts that fit a run, made from its scenario: a traffic run is looked at from
//! above over its whole measured section (the road's middle, not the world origin); a unit
//! scenario follows the pair under test with their speeds and I_col plotted beside; a run on a
//! road network looks at the whole network from above. Both hide
//! the grid and the lines `/tf` draws from the world to every vehicle frame, which on a road
//! of many cars is a fan of yellow lines and nothing else. `laneplay layout` writes one; the
//! layouts in docs/layouts/ are these for the bundled scenarios (tests/live.rs checks they
//! are current). Foxglove cannot be sent a layout over the live protocol, so `--live` says which
//! to import.

use serde_json::{Value, json};

use super::format::{WORLD_FRAME, topic, vehicle_frame};
use crate::scenario::Scenario;

/// The layout's 3D panel, and how the screen is split.
const PANEL: &str = "3D!laneplay";

/// What a layout is fitted to.
#[derive(Debug, Clone, PartialEq)]
pub enum Fit {
    /// A road of traffic: x from..to and the lanes' middle, from above.
    Section { from_m: f64, to_m: f64, middle_y_m: f64 },
    /// A hand-placed scenario: follow `ego`, plot it and `other`.
    Pair { ego: String, other: Option<String> },
    /// A road network: all of it from above, centred on the middle of its box, the box's
    /// larger side in view.
    Network {
        center_x_m: f64,
        center_y_m: f64,
        size_m: f64,
    },
}

impl Fit {
    pub fn of(s: &Scenario) -> Fit {
        if let Some(n) = &s.network {
            let (mut x0, mut y0, mut x1, mut y1) =
                (f64::INFINITY, f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
            for road in &n.network.roads {
                let (a, b, c, d) = road.samples.bounds(road.reach);
                (x0, y0, x1, y1) = (x0.min(a), y0.min(b), x1.max(c), y1.max(d));
            }
            if x0.is_finite() && y1.is_finite() {
                return Fit::Network {
                    center_x_m: (x0 + x1) / 2.0,
                    center_y_m: (y0 + y1) / 2.0,
                    size_m: (x1 - x0).max((y1 - y0) * 1.9),
                };
            }
        }
        let middle_y_m = -(f64::from(s.road.lanes.max(1)) - 1.0) * s.road.lane_width_m / 2.0;
        if s.traffic.is_some() || s.vehicles.is_empty() {
            let (from_m, to_m) = match &s.measure {
                Some(m) => (m.from_m.max(0.0), m.to_m.min(s.road.length_m)),
                None => (0.0, s.road.length_m),
            };
            return Fit::Section {
                from_m,
                to_m,
                middle_y_m,
            };
        }
        Fit::Pair {
            ego: s.vehicles[0].id.clone(),
            other: s.vehicles.get(1).map(|v| v.id.clone()),
        }
    }
}

/// Transforms drawn as nothing: no axes, no labels, no lines between frames.
fn hidden_transforms() -> Value {
    json!({
        "showLabel": false,
        "editable": false,
        "axisScale": 0.0,
        "lineWidth": 0.0,
        "lineColor": "#00000000",
    })
}

fn topics_shown() -> Value {
    json!({
        (topic::ROAD): { "visible": true },
        (topic::SCENE): { "visible": true },
        (topic::TF): { "visible": true },
    })
}

fn plot(title: &str, paths: Vec<(String, String)>) -> Value {
    let paths: Vec<Value> = paths
        .into_iter()
        .map(|(value, label)| json!({ "value": value, "enabled": true, "timestampMethod": "receiveTime", "label": label }))
        .collect();
    json!({
        "title": title,
        "paths": paths,
        "showXAxisLabels": true,
        "showYAxisLabels": true,
        "showLegend": true,
        "legendDisplay": "floating",
        "showPlotValuesInLegend": true,
        "isSynced": true,
        "xAxisVal": "timestamp",
    })
}

fn vehicle_field(id: &str, field: &str) -> String {
    format!("{}.vehicles[:]{{id==\"{id}\"}}.{field}", topic::VEHICLES)
}

/// The layout (Foxglove's layout JSON, as Layouts > Import from file takes it) for a run of `s`.
pub fn for_scenario(s: &Scenario) -> Value {
    match Fit::of(s) {
        Fit::Section {
            from_m,
            to_m,
            middle_y_m,
        } => section(from_m, to_m, middle_y_m),
        Fit::Pair { ego, other } => pair(&ego, other.as_deref()),
        // The section's view, of the network's box: x across the panel's width, y scaled to it.
        Fit::Network {
            center_x_m,
            center_y_m,
            size_m,
        } => {
            let mut layout = section(center_x_m - size_m / 2.0, center_x_m + size_m / 2.0, center_y_m);
            layout["configById"][PANEL]["cameraState"]["targetOffset"] =
                json!([center_x_m.round(), center_y_m.round(), 0.0]);
            layout
        }
    }
}

fn section(from_m: f64, to_m: f64, middle_y_m: f64) -> Value {
    let length = (to_m - from_m).max(10.0);
    // A 45° vertical field of view on a panel about 1.9 times as wide as high sees 1.6 times the
    // distance across; a tenth more keeps the section's ends inside.
    let distance = (length / 1.6 * 1.1).round();
    let camera = json!({
        "distance": distance,
        "perspective": true,
        "phi": 0.001,
        "thetaOffset": 0.0,
        "target": [0.0, 0.0, 0.0],
        "targetOffset": [((from_m + to_m) / 2.0).round(), middle_y_m, 0.0],
        "targetOrientation": [0.0, 0.0, 0.0, 1.0],
        "fovy": 45.0,
        "near": 0.5,
        "far": (distance * 4.0).max(5000.0),
    });
    let panel = json!({
        "cameraState": camera,
        "followMode": "follow-none",
        "followTf": WORLD_FRAME,
        "scene": { "labelScaleFactor": 0, "transforms": hidden_transforms() },
        "topics": topics_shown(),
        "layers": { "grid": { "visible": false, "layerId": "foxglove.Grid", "instanceId": "grid", "label": "Grid" } },
    });
    let icol = plot(
        "highest collision possibility I_col",
        vec![(
            format!("{}.max_icol", topic::COLLISION),
            "max I_col of any pair".to_string(),
        )],
    );
    json!({
        "configById": {
            (PANEL): panel,
            "Plot!icol": icol,
            "RosOut!events": { "searchTerms": [], "minLogLevel": 1, "topicToRender": topic::LOG },
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": { "speed": 1 },
        "layout": {
            "direction": "column",
            "splitPercentage": 72,
            "first": PANEL,
            "second": { "direction": "row", "splitPercentage": 60, "first": "Plot!icol", "second": "RosOut!events" },
        },
    })
}

fn pair(ego: &str, other: Option<&str>) -> Value {
    let ids: Vec<&str> = std::iter::once(ego).chain(other).collect();
    let camera = json!({
        "distance": 55.0,
        "perspective": true,
        "phi": 50.0,
        "thetaOffset": 90.0,
        "target": [0.0, 0.0, 0.0],
        "targetOffset": [0.0, 0.0, 0.0],
        "targetOrientation": [0.0, 0.0, 0.0, 1.0],
        "fovy": 45.0,
        "near": 0.5,
        "far": 5000.0,
    });
    let panel = json!({
        "cameraState": camera,
        "followMode": "follow-position",
        "followTf": vehicle_frame(ego),
        "scene": { "labelScaleFactor": 1, "transforms": hidden_transforms() },
        "topics": topics_shown(),
        "layers": { "grid": { "visible": false, "layerId": "foxglove.Grid", "instanceId": "grid", "label": "Grid" } },
    });
    let speed = plot(
        "speed (m/s)",
        ids.iter()
            .map(|id| (vehicle_field(id, "speed"), id.to_string()))
            .collect(),
    );
    let mut icol_paths = vec![(
        format!("{}.max_icol", topic::COLLISION),
        "max I_col of any pair".to_string(),
    )];
    icol_paths.extend(ids.iter().map(|id| (vehicle_field(id, "icol"), id.to_string())));
    let mut icol = plot("collision possibility I_col", icol_paths);
    icol["minYValue"] = json!(0);
    icol["maxYValue"] = json!(1);
    json!({
        "configById": {
            (PANEL): panel,
            "Plot!speed": speed,
            "Plot!icol": icol,
            "RosOut!events": { "searchTerms": [], "minLogLevel": 1, "topicToRender": topic::LOG },
            // The Stackelberg plugin's trace topic: the ego's game, and why it chose what it did.
            "RawMessages!game": {
                "topicPath": format!("/game.games[:]{{vehicle==\"{ego}\"}}"),
                "diffEnabled": false,
                "expansion": "none",
            },
        },
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": { "speed": 1 },
        "layout": {
            "direction": "row",
            "splitPercentage": 60,
            "first": { "direction": "column", "splitPercentage": 70, "first": PANEL, "second": "RosOut!events" },
            "second": {
                "direction": "column",
                "splitPercentage": 33,
                "first": "Plot!speed",
                "second": { "direction": "column", "splitPercentage": 50, "first": "Plot!icol", "second": "RawMessages!game" },
            },
        },
    })
}

/// The layout as the file `laneplay layout` writes (pretty JSON and a newline).
pub fn to_text(layout: &Value) -> String {
    let mut text = serde_json::to_string_pretty(layout).unwrap_or_default();
    text.push('\n');
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_demo_follows_its_pair_and_traffic_looks_at_its_section() {
        let demo = Scenario::from_str(crate::DEMO_SCENARIO, None).unwrap();
        assert_eq!(
            Fit::of(&demo),
            Fit::Pair {
                ego: "v1".into(),
                other: Some("v2".into())
            }
        );
        let layout = for_scenario(&demo);
        assert_eq!(layout["configById"][PANEL]["followTf"], "vehicle/v1");
        assert_eq!(
            layout["configById"][PANEL]["scene"]["transforms"]["lineWidth"],
            0.0
        );
    }

    #[test]
    fn a_network_is_fitted_whole() {
        let dir = std::env::temp_dir().join(format!("laneplay-layout-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let xodr = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../scenarios/roads/opendrive/curve_r100.xodr"
        );
        let text = format!(
            "name = \"n\"\n[road]\nopendrive = \"{xodr}\"\n[[vehicle]]\nid = \"a\"\nlane = 1\nx = 10.0\nspeed = 20.0\nplugin = \"idm\"\n"
        );
        let s = Scenario::from_str(&text, Some(&dir.join("s.toml"))).unwrap();
        let Fit::Network {
            center_x_m,
            center_y_m,
            size_m,
        } = Fit::of(&s)
        else {
            panic!("{:?}", Fit::of(&s));
        };
        // The road runs 500 m east, turns a quarter circle of radius 100 m north, then 100 m on:
        // its box is about 600 m by 200 m (plus the lanes' reach).
        assert!(
            (center_x_m - 300.0).abs() < 10.0 && (center_y_m - 100.0).abs() < 10.0,
            "{center_x_m} {center_y_m}"
        );
        assert!((600.0..700.0).contains(&size_m), "{size_m}");
        let layout = for_scenario(&s);
        let offset = &layout["configById"][PANEL]["cameraState"]["targetOffset"];
        assert_eq!(offset[0], json!(center_x_m.round()));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
