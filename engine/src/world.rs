//! The simulated world at one instant: the road and every vehicle with its driver state. The
//! step pipeline (`sim`) advances it; perception, collision and the recorder read it.

use crate::control::{Disposition, LaneChange};
use crate::road::Road;
use crate::vehicle::{Body, VehicleParams, VehicleState};

/// How a vehicle is driven.
#[derive(Debug, Clone)]
pub enum Driver {
    /// Driven by a plugin instance (index into the simulation's instances).
    Plugin(PluginDriver),
    /// A prop: a set path at a set speed, no plugin.
    Prop(PropPath),
    /// A log-replay agent (`run --replay-agents`): its state at every step is the log's.
    Replay(ReplayDriver),
}

/// Where a log-replay agent is in its logged track, and the lane-change status the log gives
/// for the current step (carried over, not re-derived, so the new log shows what the old one
/// did).
#[derive(Debug, Clone)]
pub struct ReplayDriver {
    /// Index of its track in the simulation's agent log.
    pub track: usize,
    pub target_lane: u32,
    /// Progress 0..1 of a logged lane change under way.
    pub lane_change_progress: Option<f64>,
    /// The lane that lane change started from (for its end event).
    pub lane_change_from: u32,
}

/// The standing command of a plugin-driven vehicle between decision ticks.
#[derive(Debug, Clone)]
pub struct PluginDriver {
    pub instance: usize,
    pub target_lane: u32,
    pub long_mode: u32,
    pub long_value: f64,
    pub lane_change_duration_s: f64,
    /// The leader the PD headway loop follows in LP_LONG_SPEED mode (vehicle index).
    pub leader: Option<u32>,
}

/// A prop's schedule of lane changes; its speed is constant.
#[derive(Debug, Clone)]
pub struct PropPath {
    pub speed_mps: f64,
    pub lane_changes: Vec<(f64, u32, f64)>,
    pub next: usize,
}

#[derive(Debug, Clone)]
pub struct Vehicle {
    pub id: String,
    /// Plugin id, or "prop": what the viewer colours by and the log names.
    pub label: String,
    pub params: VehicleParams,
    pub state: VehicleState,
    pub disposition: Disposition,
    pub desired_speed_mps: f64,
    /// Lane containing the centre.
    pub lane: u32,
    pub lane_change: Option<LaneChange>,
    pub driver: Driver,
    /// Highest I_col with any other vehicle at the current step.
    pub icol: f64,
    /// Highest I_col so far.
    pub peak_icol: f64,
    pub stats: crate::metrics::VehicleStats,
    /// False once the vehicle has left the road (traffic runs): it keeps its index, so ids stay
    /// stable, but no stage sees it any more.
    pub active: bool,
}

impl Vehicle {
    pub fn target_lane(&self) -> u32 {
        match &self.driver {
            Driver::Replay(r) => r.target_lane,
            _ => self.lane_change.map_or(self.lane, |lc| lc.to_lane),
        }
    }

    /// The progress (0..1) of the lane change under way at time `t`, if any.
    pub fn lane_change_progress(&self, t: f64) -> Option<f64> {
        match &self.driver {
            Driver::Replay(r) => r.lane_change_progress,
            _ => self.lane_change.map(|lc| lc.progress(t)),
        }
    }

    /// A prop of this run, or a replayed agent that was a prop in its log.
    pub fn is_prop(&self) -> bool {
        matches!(self.driver, Driver::Prop(_)) || self.label == "prop"
    }

    /// Driven by a plugin in this run: what the league, vehicle miles and the cumulative
    /// collision possibility count (props and replayed agents only set the scene).
    pub fn is_driven(&self) -> bool {
        matches!(self.driver, Driver::Plugin(_))
    }

    pub fn is_replayed(&self) -> bool {
        matches!(self.driver, Driver::Replay(_))
    }

    pub fn body(&self) -> Body {
        let (vx, _) = self.state.world_velocity();
        let (sin_h, cos_h) = self.state.heading.sin_cos();
        Body {
            x: self.state.x,
            y: self.state.y,
            heading: self.state.heading,
            speed_x: vx,
            accel: self.state.accel,
            length: self.params.length_m,
            width: self.params.width_m,
            lane: self.lane,
            sin_h,
            cos_h,
            active: self.active,
        }
    }
}

#[derive(Debug)]
pub struct World {
    pub road: Road,
    pub vehicles: Vec<Vehicle>,
    /// `vehicles[i].body()`, refreshed once per step.
    pub bodies: Vec<Body>,
    /// Bumped whenever a vehicle enters or leaves, so the recorder knows to rebuild its lists.
    pub roster_version: u64,
    /// How many vehicles are on the road (active), kept as they enter and leave.
    pub on_road: usize,
}

impl World {
    pub fn refresh_bodies(&mut self) {
        self.bodies.clear();
        self.bodies.extend(self.vehicles.iter().map(Vehicle::body));
    }

    /// Indices of the vehicles on the road, in order.
    pub fn active_indices(&self) -> impl Iterator<Item = u32> + '_ {
        self.vehicles
            .iter()
            .enumerate()
            .filter(|(_, v)| v.active)
            .map(|(i, _)| i as u32)
    }
}
