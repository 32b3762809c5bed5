//! The simulated world at one instant: the road and every vehicle with its driver state. The
//! step pipeline (`sim`) advances it; perception, collision and the log read it. The world is
//! plain data: `road` (lanes and geometry), `vehicle` (parameters, state, the body others see),
//! `driver` (disposition, the driver kinds, the lane change under way).

pub mod driver;
pub mod road;
pub mod vehicle;

use driver::{Disposition, Driver, LaneChange};
use road::Road;
use vehicle::{Body, VehicleParams, VehicleState};

/// The label of a prop (a vehicle on a set path, no plugin): the viewer colours by it and the
/// log names it as the vehicle's plugin.
pub const PROP_LABEL: &str = "prop";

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
        matches!(self.driver, Driver::Prop(_)) || self.label == PROP_LABEL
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
        let (sin_h, cos_h) = self.state.heading_rad.sin_cos();
        Body {
            x_m: self.state.x_m,
            y_m: self.state.y_m,
            heading_rad: self.state.heading_rad,
            speed_x_mps: vx,
            accel_mps2: self.state.accel_mps2,
            length_m: self.params.length_m,
            width_m: self.params.width_m,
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
