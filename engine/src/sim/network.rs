//! The step on a road network (`[road] opendrive`): every vehicle placed on its road and lane
//! from its world pose after it moved, the vehicles that drove out of the network leaving it,
//! and what control needs of the road: the lateral reference in the road's frame, the gap to a
//! leader along the lane graph, and the end of a lane as a standstill to stop at. On the
//! straight highway none of this runs: `motion` keeps the world frame as it always had.

use super::{EventKind, EventRecord, Simulation};
use crate::physics::control::{self, LeaderGap};
use crate::road::Network;
use crate::world::Vehicle;
use crate::world::driver::Driver;
use crate::world::place::Place;
use crate::world::vehicle::Body;

/// How far ahead a leader is followed along the lane graph, and a lane's end looked for (m).
pub const LOOK_AHEAD_M: f64 = 250.0;

/// Width a lane needs beyond a vehicle's own to be driven on (m): 10 cm a side.
pub const LANE_MARGIN_M: f64 = 0.2;

/// The lateral reference (t, ṫ, ẗ) across the road: the own lane's centre, or during a lane
/// change the quintic (eq. 3-5) measured from the target lane's centre here, so that it stays
/// on the target lane across sections and roads and wherever that lane's width changes.
pub(super) fn lane_reference(net: &Network, v: &Vehicle, place: &Place, t: f64) -> (f64, f64, f64) {
    match &v.lane_change {
        Some(lc) => {
            let (y, y_dot, y_ddot) = control::lane_change_reference(lc, t);
            let target = place.center_t_of(net, lc.to_lane);
            (target + (y - lc.y_to_m), y_dot, y_ddot)
        }
        None => (place.center_t, 0.0, 0.0),
    }
}

/// The leader `b` as the longitudinal controller follows it: the bumper gap along the lane
/// graph and its speed along its road. None when it is not ahead within [`LOOK_AHEAD_M`].
pub(super) fn leader_gap(net: &Network, place: &Place, length_m: f64, b: &Body) -> Option<LeaderGap> {
    let at = b.at?;
    let d = net.distance_ahead(place.lane(), place.at.s, at.lane, at.s, LOOK_AHEAD_M)?;
    (d > 0.0).then_some(LeaderGap {
        gap_m: d - (b.length_m + length_m) / 2.0,
        speed_mps: b.speed_x_mps,
    })
}

/// The end of the lane the vehicle drives in (the target lane's during a lane change), as a
/// standstill to stop at: a vehicle does not drive past the end of its lane.
pub(super) fn lane_end(net: &Network, v: &Vehicle, place: &Place) -> Option<LeaderGap> {
    let lane = match &v.lane_change {
        Some(lc) => place
            .lane_id(net, lc.to_lane)
            .map_or(place.lane(), |id| crate::road::LaneRef {
                lane: id,
                ..place.lane()
            }),
        None => place.lane(),
    };
    // The vehicle stops where its lane gets narrower than itself and a margin.
    let d = net.lane_end_ahead(lane, place.at.s, LOOK_AHEAD_M, v.params.width_m + LANE_MARGIN_M)?;
    Some(LeaderGap {
        gap_m: d - v.params.length_m / 2.0,
        speed_mps: 0.0,
    })
}

/// The nearer of two gaps.
pub(super) fn nearer(a: Option<LeaderGap>, b: Option<LeaderGap>) -> Option<LeaderGap> {
    match (a, b) {
        (Some(a), Some(b)) => Some(if b.gap_m < a.gap_m { b } else { a }),
        (a, b) => a.or(b),
    }
}

impl Simulation {
    /// Every vehicle's place from its pose; a vehicle whose centre has passed the end of a road
    /// that leads out of the network leaves it (a `VehicleExit` event, as traffic's outflow).
    /// One that no driven lane holds keeps its last place (its lane and s as they were).
    pub(super) fn locate_on_network(&mut self) {
        let Some(net) = self.world.network.clone() else {
            return;
        };
        let step = self.clock.step;
        let mut leaving = Vec::new();
        for &i in &self.world.on_road {
            let v = &mut self.world.vehicles[i as usize];
            if v.is_replayed() {
                continue;
            }
            if let Some(prev) = v.place
                && out_of_network(&net, &prev, v.state.x_m, v.state.y_m)
            {
                leaving.push(i);
                continue;
            }
            if let Some(p) = Place::locate(&net, v.state.x_m, v.state.y_m, v.place.as_ref()) {
                v.lane = p.number;
                v.place = Some(p);
            }
        }
        for i in leaving {
            let v = &self.world.vehicles[i as usize];
            if let Driver::Plugin(d) = &v.driver {
                self.slots[d.instance].remove(i);
            }
            let exit = EventRecord::vehicle(step, EventKind::VehicleExit, i, v.lane, v.lane);
            self.events.push(exit);
            self.world.leave(i);
        }
    }
}

/// How near the end of its road a vehicle's place must be for it to leave past that end (m):
/// more than a vehicle moves in a step.
const NEAR_END_M: f64 = 10.0;

/// Has the point (x, y) passed the end of the road of `prev`, where that road leads nowhere?
fn out_of_network(net: &Network, prev: &Place, x: f64, y: f64) -> bool {
    let road = &net.roads[prev.at.lane.road];
    // Only near the end: on a road that curves back, a point near its start can lie beyond
    // the end's normal too.
    if road.successor.is_some()
        || prev.at.lane.section + 1 != road.lanes.sections.len()
        || prev.at.s < road.length - NEAR_END_M
    {
        return false;
    }
    let end = road.pose_at(road.length);
    let (sin, cos) = end.hdg.sin_cos();
    (x - end.x) * cos + (y - end.y) * sin > 0.0
}
