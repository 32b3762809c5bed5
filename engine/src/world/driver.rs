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

/// A lane change in progress: a quintic lateral reference from (y, ẏ, ÿ) at the start to the
/// target lane's centre at rest laterally. A change from a settled lane starts at rest too; a
/// return (an aborted change, `from_lane == to_lane`) starts from the abandoned change's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneChange {
    pub from_lane: u32,
    pub to_lane: u32,
    pub t_start_s: f64,
    pub duration_s: f64,
    pub y_from_m: f64,
    pub y_to_m: f64,
    /// Lateral speed and acceleration of the reference at the start (0 from a settled lane).
    pub y_dot_from_mps: f64,
    pub y_ddot_from_mps2: f64,
}

/// A change may be given up during this first part of its duration: the return (over half the
/// change's duration) then never takes the centre across the lane line (its widest excursion
/// is 45 % of a lane width, at the end of the window). docs/model.md, "Driver's manipulation".
pub const ABORT_WINDOW: f64 = 0.4;

impl LaneChange {
    /// A change from a settled lane, at rest laterally.
    pub fn new(
        from_lane: u32,
        to_lane: u32,
        t_start_s: f64,
        duration_s: f64,
        y_from_m: f64,
        y_to_m: f64,
    ) -> LaneChange {
        LaneChange {
            from_lane,
            to_lane,
            t_start_s,
            duration_s,
            y_from_m,
            y_to_m,
            y_dot_from_mps: 0.0,
            y_ddot_from_mps2: 0.0,
        }
    }

    /// Back to the origin lane.
    pub fn is_return(&self) -> bool {
        self.from_lane == self.to_lane
    }

    /// Can the change still be given up at `t_s`?
    pub fn can_abort(&self, t_s: f64) -> bool {
        !self.is_return() && self.progress(t_s) < ABORT_WINDOW
    }

    /// The return to the origin lane's centre `y_origin_m` planned at `t_s` from the reference
    /// state `(y, ẏ, ÿ)` of this change then, over half this change's duration.
    pub fn abort(&self, t_s: f64, (y, y_dot, y_ddot): (f64, f64, f64), y_origin_m: f64) -> LaneChange {
        LaneChange {
            from_lane: self.from_lane,
            to_lane: self.from_lane,
            t_start_s: t_s,
            duration_s: self.duration_s / 2.0,
            y_from_m: y,
            y_to_m: y_origin_m,
            y_dot_from_mps: y_dot,
            y_ddot_from_mps2: y_ddot,
        }
    }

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
    /// The host has told the plugin once that it could not take a lane request as asked.
    pub lane_request_noted: bool,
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
