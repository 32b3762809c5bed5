//! Decision ticks: every driver's observation (its own state and what perception shows it),
//! one batched call per plugin instance, every decision checked before physics may use it, and
//! the decision applied as the driver's standing command (docs/model.md, "Driver's
//! manipulation": a lane change runs to completion, one lane at a time).

use laneplay_abi::ffi::*;

use super::{DecisionBatch, EventKind, EventRecord, LaneChangeSummary, Observer, SimError, Simulation};
use crate::perception;
use crate::plugin;
use crate::world::Vehicle;
use crate::world::driver::{Driver, LaneChange};
use crate::world::road::Road;

impl Simulation {
    pub(super) fn decide<'o>(
        &mut self,
        mut observer: Option<&mut (dyn Observer + 'o)>,
    ) -> Result<(), SimError> {
        let step = self.clock.step;
        let t = self.clock.t_s();
        let Simulation {
            world,
            slots,
            lane_index,
            perception,
            perception_rngs,
            events,
            lane_changes,
            ..
        } = self;
        lane_index.rebuild(&world.road, &world.bodies);
        let want_traces = observer.is_some();
        for slot in slots.iter_mut() {
            for (k, &vi) in slot.vehicles.iter().enumerate() {
                let v = &world.vehicles[vi as usize];
                let obs = &mut slot.observations[k];
                fill_own_state(obs, v, vi, &world.road, t, perception.visibility_m);
                perception::observe_neighbors(
                    &world.road,
                    lane_index,
                    &world.bodies,
                    vi as usize,
                    v.disposition.q,
                    perception,
                    &mut perception_rngs[vi as usize],
                    obs,
                );
            }
            let plugin = slot.instance.plugin;
            slot.instance
                .decide(step, t, &slot.observations, &mut slot.decisions, want_traces)
                .map_err(|message| SimError::PluginDecide {
                    plugin: plugin.id.clone(),
                    step,
                    t_s: t,
                    message,
                })?;
            for (k, &vi) in slot.vehicles.iter().enumerate() {
                let (obs, d) = (&slot.observations[k], &slot.decisions[k]);
                plugin::check_decision(obs, d).map_err(|message| SimError::BadDecision {
                    plugin: plugin.id.clone(),
                    vehicle: world.vehicles[vi as usize].id.clone(),
                    step,
                    t_s: t,
                    message,
                })?;
                let road = world.road;
                let v = &mut world.vehicles[vi as usize];
                apply_decision(v, vi, obs, d, &road, t, step, events, lane_changes);
            }
            if let Some(o) = observer.as_deref_mut() {
                let batch = DecisionBatch {
                    step,
                    plugin_id: &plugin.id,
                    vehicles: &slot.vehicles,
                    observations: &slot.observations,
                    decisions: &slot.decisions,
                    traces: slot.instance.traces(),
                };
                o.decided(world, &batch).map_err(SimError::Observer)?;
            }
        }
        if let Some(o) = observer {
            o.tick_decided(step).map_err(SimError::Observer)?;
        }
        Ok(())
    }
}

fn fill_own_state(obs: &mut LpObservation, v: &Vehicle, vi: u32, road: &Road, t: f64, visibility: f64) {
    let s = &v.state;
    obs.struct_size = std::mem::size_of::<LpObservation>() as u32;
    obs.flags = if v.lane_change.is_some() {
        LP_OBS_LANE_CHANGE_ACTIVE
    } else {
        0
    };
    obs.vehicle_id = vi as u64;
    obs.lane = v.lane;
    obs.target_lane = v.target_lane();
    obs.lane_count = road.lanes;
    obs.t_s = t;
    obs.x_m = s.x_m;
    obs.y_m = s.y_m;
    obs.heading_rad = s.heading_rad;
    obs.speed_mps = s.speed_mps;
    obs.lateral_speed_mps = s.lateral_speed_mps;
    obs.yaw_rate_radps = s.yaw_rate_radps;
    obs.accel_mps2 = s.accel_mps2;
    obs.length_m = v.params.length_m;
    obs.width_m = v.params.width_m;
    obs.disposition_q = v.disposition.q;
    obs.desired_speed_mps = v.desired_speed_mps;
    obs.lane_width_m = road.lane_width_m;
    obs.lane_center_y_m = road.lane_center_y(v.lane);
    obs.visibility_m = visibility;
}

#[allow(clippy::too_many_arguments)]
fn apply_decision(
    v: &mut Vehicle,
    vi: u32,
    obs: &LpObservation,
    d: &LpDecision,
    road: &Road,
    t: f64,
    step: u64,
    events: &mut Vec<EventRecord>,
    lane_changes: &mut Vec<LaneChangeSummary>,
) {
    let Driver::Plugin(driver) = &mut v.driver else {
        return;
    };
    driver.target_lane = d.target_lane;
    driver.long_mode = d.long_mode;
    driver.long_value = d.long_value;
    driver.lane_change_duration_s = d.lane_change_duration_s;
    // A lane change runs to completion; a new one starts only from a settled lane. A target more
    // than one lane away is approached one lane at a time.
    if v.lane_change.is_none() && d.target_lane != v.lane {
        let to = if d.target_lane > v.lane {
            v.lane + 1
        } else {
            v.lane - 1
        };
        let duration = if d.lane_change_duration_s > 0.0 {
            d.lane_change_duration_s
        } else {
            v.disposition.lane_change_time_s()
        };
        v.lane_change = Some(LaneChange {
            from_lane: v.lane,
            to_lane: to,
            t_start_s: t,
            duration_s: duration,
            y_from_m: v.state.y_m,
            y_to_m: road.lane_center_y(to),
        });
        events.push(EventRecord::vehicle(
            step,
            EventKind::LaneChangeStart,
            vi,
            v.lane,
            to,
        ));
        v.stats.lane_changes += 1;
        lane_changes.push(LaneChangeSummary {
            vehicle: v.id.clone(),
            from: v.lane,
            to,
            t_start: t,
            t_end: None,
        });
    }
    // The headway loop follows the perceived own-lane leader; during a lane change the nearer
    // of the leaders in the current and target lanes (docs/model.md, "Driver's manipulation").
    let own = &obs.neighbors[LP_SLOT_OWN_LEADER];
    let mut leader = own.is_present().then_some(*own);
    if let Some(lc) = v.lane_change {
        let slot = if lc.to_lane < v.lane {
            LP_SLOT_LEFT_LEADER
        } else if lc.to_lane > v.lane {
            LP_SLOT_RIGHT_LEADER
        } else {
            LP_SLOT_OWN_LEADER
        };
        let other = obs.neighbors[slot];
        if other.is_present() && leader.is_none_or(|l| other.gap_m < l.gap_m) {
            leader = Some(other);
        }
    }
    driver.leader = leader.map(|n| n.vehicle_id as u32);
}
