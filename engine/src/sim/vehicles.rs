//! The vehicles a run is made of, each at its starting state with its driver: a plugin-driven
//! vehicle, a prop on its set path.

use laneplay_abi::ffi::LP_LONG_SPEED;

use crate::road::network::{LaneRef, Location, Network};
use crate::scenario::PropSpec;
use crate::world::driver::{Disposition, Driver, PluginDriver, PropPath, ScheduledLaneChange};
use crate::world::place::Place;
use crate::world::road::Road;
use crate::world::vehicle::{VehicleParams, VehicleState};
use crate::world::{PROP_LABEL, Vehicle};

/// A plugin-driven vehicle at the centre of `lane`, heading along the road.
#[allow(clippy::too_many_arguments)]
pub(super) fn plugin_vehicle(
    id: String,
    label: String,
    params: VehicleParams,
    road: &Road,
    lane: u32,
    x_m: f64,
    speed_mps: f64,
    desired_speed_mps: f64,
    q: f64,
    instance: usize,
) -> Vehicle {
    Vehicle {
        id,
        label,
        params,
        state: VehicleState {
            x_m,
            y_m: road.lane_center_y(lane),
            speed_mps,
            ..Default::default()
        },
        disposition: Disposition { q },
        desired_speed_mps,
        lane,
        lane_change: None,
        driver: Driver::Plugin(PluginDriver {
            instance,
            target_lane: lane,
            long_mode: LP_LONG_SPEED,
            long_value: desired_speed_mps,
            lane_change_duration_s: 0.0,
            leader: None,
            lane_request_noted: false,
        }),
        icol: 0.0,
        peak_icol: 0.0,
        stats: Default::default(),
        active: true,
        place: None,
        route: None,
        fmu_dynamics: false,
    }
}

/// Put vehicle `v` at the centre of lane `number` (1 = leftmost driven lane) at `s` along road
/// `road` of `net`, heading along the lane: its world pose from the road's geometry, and its
/// place. False when no such lane is driven there (the scenario's checks make that not happen).
pub(super) fn place_on_network(v: &mut Vehicle, net: &Network, road: usize, number: u32, s: f64) -> bool {
    let r = &net.roads[road];
    let section = r.lanes.section_at(s);
    let Some(&id) = net
        .driving_lanes(road, section, s)
        .get(number.saturating_sub(1) as usize)
    else {
        return false;
    };
    let t = r.lanes.center_t(section, id, s);
    let (x, y) = r.to_world(s, t);
    let at = Location {
        lane: LaneRef {
            road,
            section,
            lane: id,
        },
        s,
        t,
    };
    let Some(place) = Place::of(net, at) else {
        return false;
    };
    v.state.x_m = x;
    v.state.y_m = y;
    v.state.heading_rad = place.road_heading;
    v.lane = place.number;
    v.place = Some(place);
    if let Driver::Plugin(d) = &mut v.driver {
        d.target_lane = place.number;
    }
    true
}

/// A prop of the scenario at the centre of its lane, on its schedule of lane changes.
pub(super) fn prop_vehicle(spec: &PropSpec, road: &Road) -> Vehicle {
    Vehicle {
        id: spec.id.clone(),
        label: PROP_LABEL.into(),
        params: spec.params,
        state: VehicleState {
            x_m: spec.x_m,
            y_m: road.lane_center_y(spec.lane),
            speed_mps: spec.speed_mps,
            ..Default::default()
        },
        disposition: Disposition { q: 0.0 },
        desired_speed_mps: spec.speed_mps,
        lane: spec.lane,
        lane_change: None,
        driver: Driver::Prop(PropPath {
            speed_mps: spec.speed_mps,
            lane_changes: spec
                .lane_changes
                .iter()
                .map(|c| ScheduledLaneChange {
                    at_s: c.t_s,
                    to_lane: c.to_lane,
                    duration_s: c.duration_s,
                })
                .collect(),
            next: 0,
        }),
        icol: 0.0,
        peak_icol: 0.0,
        stats: Default::default(),
        active: true,
        place: None,
        route: None,
        fmu_dynamics: false,
    }
}
