//! Who drives a vehicle and how: the driver's disposition q (the paper's driver model is
//! parameterised by it), the kind of driver (a plugin, a prop's set path, a log-replay agent)
//! with the state each keeps between steps, and the lane change under way.

/// Disposition-dependent limits and times (docs/model.md, Driver's manipulation). q ∈ [0, 1], 0 cautious, 1 aggressive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Disposition {
    pub q: f64,
}

impl Disposition {
    /// T_lc(q) = 6 - 3q s, the duration of a lane change.
    pub fn lane_change_time_s(&self) -> f64 {
        6.0 - 3.0 * self.q
    }
    /// a_yl(q) = 0.2 + 0.3q, lateral acceleration limit in g (eq. 5).
    pub fn lateral_accel_limit_g(&self) -> f64 {
        0.2 + 0.3 * self.q
    }
    /// g_l(q) = 1 + 2q m/s², the driver's acceleration limit (eq. 3).
    pub fn accel_limit_mps2(&self) -> f64 {
        1.0 + 2.0 * self.q
    }
    /// b_l(q) = 3 + 3q m/s², the driver's braking limit (eq. 3).
    pub fn brake_limit_mps2(&self) -> f64 {
        3.0 + 3.0 * self.q
    }
    /// T_h(q) = 2.2 - 1.6q s, the headway time of d_ref (eq. 3).
    pub fn headway_time_s(&self) -> f64 {
        2.2 - 1.6 * self.q
    }
}

/// A lane change in progress: a quintic lateral reference (zero lateral speed and acceleration
/// at both ends).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneChange {
    pub from_lane: u32,
    pub to_lane: u32,
    pub t_start_s: f64,
    pub duration_s: f64,
    pub y_from_m: f64,
    pub y_to_m: f64,
}

impl LaneChange {
    /// Progress in [0, 1].
    pub fn progress(&self, t_s: f64) -> f64 {
        ((t_s - self.t_start_s) / self.duration_s).clamp(0.0, 1.0)
    }

    pub fn is_complete(&self, t_s: f64) -> bool {
        t_s >= self.t_start_s + self.duration_s - 1e-9
    }
}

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
    /// Where it started across the road, m (the origin lane's centre).
    pub lane_change_from_y_m: f64,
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
    /// In time order.
    pub lane_changes: Vec<ScheduledLaneChange>,
    /// The next one to start.
    pub next: usize,
}

/// A lane change a prop makes at a set time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScheduledLaneChange {
    pub at_s: f64,
    pub to_lane: u32,
    pub duration_s: f64,
}
