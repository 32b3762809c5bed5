//! Where a vehicle is on a road network: its road, lane and Frenet position, and the lane
//! frame its driver and perception work in. Computed every step from the world pose (the pose
//! and the collision core stay in the world frame); on the straight highway there is no place,
//! and the world frame is the lane frame.
//!
//! The lane frame: x is s along the road, y is lateral with lane k's centre at -(k-1)·w, w the
//! width of the vehicle's own lane, and lanes numbered 1, 2, ... from the left among the lanes
//! driven at that s (`road::Network::driving_lanes`). It is the straight highway's frame laid
//! along the road, so every rule of the straight road (lane-change references, boundary
//! recognition, the plugin ABI's lanes) holds on a curve.

use crate::road::network::{LaneRef, Location, Network};
use crate::world::road::Road;

/// A vehicle's place on the network at one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Place {
    pub at: Location,
    /// Lane number (1 = leftmost driven lane) and how many lanes are driven here.
    pub number: u32,
    pub count: u32,
    /// t of the own lane's centre, and its width.
    pub center_t: f64,
    pub width_m: f64,
    /// The road's heading at s, the curvature of its reference line there and that of the own
    /// lane's centre line.
    pub road_heading: f64,
    pub road_curvature: f64,
    pub curvature: f64,
    /// y in the lane frame.
    pub lane_y: f64,
}

impl Place {
    /// The place of the world point (x, y), near `prev` (the step before) when given. None when
    /// no driven lane holds the point.
    pub fn locate(net: &Network, x: f64, y: f64, prev: Option<&Place>) -> Option<Place> {
        let hint = prev.map(|p| (p.at.lane.road, p.at.s));
        let at = net.locate(x, y, hint)?;
        Place::of(net, at)
    }

    /// The place at a location on the network; None when its lane is not driven there.
    pub fn of(net: &Network, at: Location) -> Option<Place> {
        let lanes = net.driving_lanes(at.lane.road, at.lane.section, at.s);
        let k = lanes.iter().position(|&id| id == at.lane.lane)?;
        let road = &net.roads[at.lane.road];
        let center_t = road.lanes.center_t(at.lane.section, at.lane.lane, at.s);
        let width_m = road.lanes.width(at.lane.section, at.lane.lane, at.s);
        let pose = road.pose_at(at.s);
        let curvature = curvature_at(pose.curvature, center_t);
        let number = k as u32 + 1;
        Some(Place {
            at,
            number,
            count: lanes.len() as u32,
            center_t,
            width_m,
            road_heading: pose.hdg,
            road_curvature: pose.curvature,
            curvature,
            lane_y: lane_center_y(number, width_m) + (at.t - center_t),
        })
    }

    /// The straight road this place's lane frame is: as many lanes as are driven here, each as
    /// wide as the own lane.
    pub fn frame(&self) -> Road {
        Road {
            lanes: self.count,
            lane_width_m: self.width_m,
            length_m: f64::MAX,
        }
    }

    /// The id of the lane numbered `number` here.
    pub fn lane_id(&self, net: &Network, number: u32) -> Option<i32> {
        let lanes = net.driving_lanes(self.at.lane.road, self.at.lane.section, self.at.s);
        lanes.get(number.checked_sub(1)? as usize).copied()
    }

    /// t of the centre of the lane numbered `number` here (the own lane's when there is none).
    pub fn center_t_of(&self, net: &Network, number: u32) -> f64 {
        match self.lane_id(net, number) {
            Some(id) => net.roads[self.at.lane.road]
                .lanes
                .center_t(self.at.lane.section, id, self.at.s),
            None => self.center_t,
        }
    }

    /// The vehicle's lane as a lane of the network.
    pub fn lane(&self) -> LaneRef {
        self.at.lane
    }

    /// A world velocity (vx, vy) resolved along the road and across it (to the left).
    pub fn along_across(&self, vx: f64, vy: f64) -> (f64, f64) {
        let (sin, cos) = self.road_heading.sin_cos();
        (vx * cos + vy * sin, -vx * sin + vy * cos)
    }
}

/// The curvature at `t` of a road whose reference line has curvature `k`: the line moved t
/// along its normal turns by κ/(1 - κ·t).
pub fn curvature_at(k: f64, t: f64) -> f64 {
    let bend = 1.0 - k * t;
    if bend.abs() > 1e-9 { k / bend } else { k }
}

/// Lane k's centre in the lane frame.
pub fn lane_center_y(k: u32, width_m: f64) -> f64 {
    -((k as f64) - 1.0) * width_m
}
