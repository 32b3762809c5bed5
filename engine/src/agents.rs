//! Log-replay agents: `laneplay run [SCENARIO] --replay-agents LOG.mcap --ego ID[,ID...]` drives
//! the egos with their plugins while every other vehicle follows its logged trajectory exactly,
//! as the log-replay agents of nuPlan and Waymax do. A researcher tests a new model against the
//! traffic of a recorded run: the replayed agents do not react to the ego (that is both the
//! point and the limit of open-loop agents), and a collision between an ego and a replayed agent
//! counts like any other.
//!
//! `/laneplay/vehicles` carries every vehicle's full state and footprint at every physics step,
//! so the log alone gives the agents. This module reads it into one track per vehicle; `sim`
//! swaps the non-ego vehicles' drivers for their tracks.

use crate::replay::{ReplayError, VEHICLES, metadata_number, read_bytes, read_head, scan_log};
use crate::schema as pb;
use crate::world::vehicle::VehicleState;
use prost::Message as _;
use sha2::{Digest, Sha256};
use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// One vehicle at one logged step.
#[derive(Debug, Clone, Copy)]
pub struct Pose {
    pub state: VehicleState,
    pub lane: u32,
    pub target_lane: u32,
    /// Progress 0..1 of the lane change under way, None when there is none.
    pub lane_change_progress: Option<f64>,
}

/// One vehicle's unbroken stretch of the log: from the step it first appears to the step it
/// last appears.
#[derive(Debug, Clone)]
pub struct Track {
    pub id: String,
    /// The plugin id that drove it in the logged run, or "prop".
    pub plugin: String,
    pub q: f64,
    pub length_m: f64,
    pub width_m: f64,
    pub first_step: u64,
    pub poses: Vec<Pose>,
}

impl Track {
    /// Its pose at `step`; None before it entered and after it left.
    pub fn pose(&self, step: u64) -> Option<&Pose> {
        let k = step.checked_sub(self.first_step)?;
        self.poses.get(usize::try_from(k).ok()?)
    }
}

/// Every vehicle track of a log, in the order the vehicles first appear (which is the logged
/// run's vehicle order, so perception-noise streams keep their vehicles).
#[derive(Debug, Clone)]
pub struct AgentLog {
    pub path: PathBuf,
    pub sha256: String,
    pub seed: u64,
    pub physics_dt_s: f64,
    /// The last step the log has states for.
    pub last_step: u64,
    pub tracks: Vec<Track>,
    /// The scenario the log was recorded from (its attachment): (file name, text).
    pub scenario: Option<(String, String)>,
}

fn fail<T>(message: String) -> Result<T, ReplayError> {
    Err(ReplayError(message))
}

impl AgentLog {
    /// Read the tracks of `path`, refusing a log this engine cannot read (see
    /// `replay::compatibility`) or one whose tracks are incomplete.
    pub fn read(path: &Path, notice: &mut impl FnMut(String)) -> Result<AgentLog, ReplayError> {
        let p = path.display();
        let bytes = read_bytes(path)?;
        let sha256 = format!("{:x}", Sha256::digest(&bytes));
        // Which engine wrote it decides whether its tracks can be read at all, so that comes
        // first.
        let head = read_head(&bytes, path)?;
        let meta = crate::replay::laneplay_metadata(&head, path, notice)?;
        let seed: u64 = metadata_number(meta, "seed", path)?;
        let physics_dt_s: f64 = metadata_number(meta, "physics_dt_s", path)?;
        // Tracks are built as the messages stream past: a large log is never held decoded.
        let mut tracks: Vec<Track> = Vec::new();
        let mut by_id: HashMap<String, usize> = HashMap::new();
        let mut last_step = None;
        let mut index = 0usize;
        scan_log(&bytes, path, |topic, log_time, data| {
            if topic != VEHICLES {
                return Ok(());
            }
            let i = index;
            index += 1;
            let states = pb::VehicleStates::decode(data).map_err(|e| {
                ReplayError(format!(
                    "{p}: {VEHICLES} message {i} (t = {:.3} s) cannot be decoded: {e}",
                    log_time as f64 * 1e-9
                ))
            })?;
            add_states(&mut tracks, &mut by_id, &mut last_step, states)
                .map_err(|e| ReplayError(format!("{p}: {e}")))
        })?;
        let Some(last_step) = last_step else {
            return fail(format!(
                "{p} has no {} messages: there are no trajectories to replay",
                VEHICLES
            ));
        };
        let scenario = head
            .scenario_attachment()
            .and_then(|(name, data)| Some((name.to_string(), String::from_utf8(data.to_vec()).ok()?)));
        Ok(AgentLog {
            path: path.to_path_buf(),
            sha256,
            seed,
            physics_dt_s,
            last_step,
            tracks,
            scenario,
        })
    }

    pub fn track(&self, id: &str) -> Option<usize> {
        self.tracks.iter().position(|t| t.id == id)
    }

    /// Simulated seconds the log covers.
    pub fn duration_s(&self) -> f64 {
        self.last_step as f64 * self.physics_dt_s
    }
}

/// Add one `/laneplay/vehicles` message to the tracks; Err says what is wrong with the log.
fn add_states(
    tracks: &mut Vec<Track>,
    by_id: &mut HashMap<String, usize>,
    last_step: &mut Option<u64>,
    states: pb::VehicleStates,
) -> Result<(), String> {
    let step = states.step;
    // Poses are looked up by step, so the log must hold every step once, in order.
    match *last_step {
        None if step != 0 => {
            return Err(format!(
                "{VEHICLES} starts at step {step} (t = {:.3} s), not at step 0: log-replay agents need a state at every physics step from the start",
                states.t
            ));
        }
        Some(last) if step != last + 1 => {
            return Err(format!(
                "{VEHICLES} jumps from step {last} to step {step} (t = {:.3} s): log-replay agents need a state at every physics step",
                states.t
            ));
        }
        _ => {}
    }
    *last_step = Some(step);
    for v in states.vehicles {
        if !(v.length > 0.0 && v.width > 0.0) {
            return Err(format!(
                "vehicle `{}` has no footprint (length/width) in {VEHICLES}: the log is older than log-replay agents\n  help: re-record it with `laneplay run`",
                v.id
            ));
        }
        let pose = Pose {
            state: VehicleState {
                x_m: v.x,
                y_m: v.y,
                heading_rad: v.heading,
                speed_mps: v.speed,
                lateral_speed_mps: v.lateral_speed,
                yaw_rate_radps: v.yaw_rate,
                accel_mps2: v.accel,
                steer_rad: v.steer,
            },
            lane: v.lane,
            target_lane: v.target_lane,
            lane_change_progress: v.lane_change_active.then_some(v.lane_change_progress),
        };
        match by_id.get(&v.id) {
            Some(&k) => {
                let t = &mut tracks[k];
                if t.first_step + t.poses.len() as u64 == step + 1 {
                    return Err(format!(
                        "vehicle `{}` appears twice at step {step}: vehicle ids must be unique",
                        v.id
                    ));
                }
                if t.first_step + t.poses.len() as u64 != step {
                    return Err(format!(
                        "vehicle `{}` leaves the log at step {} and comes back at step {step}: log-replay agents need an unbroken track per vehicle",
                        v.id,
                        t.first_step + t.poses.len() as u64
                    ));
                }
                t.poses.push(pose);
            }
            None => {
                by_id.insert(v.id.clone(), tracks.len());
                tracks.push(Track {
                    id: v.id,
                    plugin: v.plugin,
                    q: v.q,
                    length_m: v.length,
                    width_m: v.width,
                    first_step: step,
                    poses: vec![pose],
                });
            }
        }
    }
    Ok(())
}

/// What the recorder writes about a run with log-replay agents (metadata record
/// `laneplay.replay_agents`), so `laneplay replay` can find the same agents again.
#[derive(Debug, Clone)]
pub struct ReplayAgentsInfo {
    /// The agent log as it was given on the command line.
    pub log: String,
    pub sha256: String,
    pub egos: Vec<String>,
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(first_step: u64, n: usize) -> Track {
        let pose = Pose {
            state: VehicleState::default(),
            lane: 1,
            target_lane: 1,
            lane_change_progress: None,
        };
        Track {
            id: "a".into(),
            plugin: "prop".into(),
            q: 0.0,
            length_m: 4.5,
            width_m: 1.8,
            first_step,
            poses: vec![pose; n],
        }
    }

    #[test]
    fn a_track_has_a_pose_only_while_the_vehicle_was_on_the_road() {
        let t = track(5, 3);
        assert!(t.pose(4).is_none());
        assert!(t.pose(5).is_some());
        assert!(t.pose(7).is_some());
        assert!(t.pose(8).is_none());
        assert!(track(0, 1).pose(0).is_some());
    }
}
