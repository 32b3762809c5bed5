//! The paper's lane-change model (Yoo & Langari, "A Game-Theoretic Model of Human Driving and
//! Application to Discretionary Lane-Changes", section III) as a laneplay plugin: each driver,
//! at every decision tick, plays a 3-person Stackelberg game as the leader P1 against the
//! perceived followers in the adjacent lanes, predicts their answers to each of its actions
//! and takes the action whose worst predicted outcome is best. It is the model the engine
//! exists to study; IDM (plugins/idm) is the baseline that never changes lanes.
//!
//! ```toml
//! [[vehicle]]
//! id = "v1"
//! lane = 2
//! x = 100.0
//! speed = "100 km/h"
//! q = 0.5                     # 0 cautious .. 1 aggressive
//! plugin = "stackelberg"      # liblaneplay_stackelberg.so
//! config = { c0 = 40.0 }      # every key optional, see `Config`
//! ```
//!
//! Per vehicle and tick: [`Scene::new`] reads the observation (players, positions, gaps),
//! [`Scene::payoff_table`] evaluates the utilities of eq. 9-11 for every joint action (at most
//! 27), and [`solve`] runs the backward induction of III.E. The answer is the target lane and
//! `LP_LONG_SPEED` at the driver's desired speed, which the engine's PD controller tracks
//! while keeping a headway. While a lane change is under way no new one is decided; with
//! `abort_changes` the game is re-played and the change given up when going on has become
//! infeasible ([`Scene::change_is_infeasible`]). When the run is logged, every game goes to the `/game` trace
//! ([`trace`]) with its whole payoff table.
//!
//! Where docs/model.md fixes what the paper leaves open, the code follows it and says so;
//! [`choose`] is the whole decision, allocation-free, for tests and benchmarks.
#![deny(unsafe_code)]

pub mod config;
pub mod game;
pub mod memory;
pub mod merging;
pub mod scene;
pub mod trace;
pub mod utility;

use laneplay_abi::{
    CreateContext, DriverModel, LP_DECISION_ABORT_LANE_CHANGE, LP_LONG_SPEED, LP_OBS_LANE_CHANGE_ACTIVE,
    LP_OBS_RETURNING, LpDecision, LpObservation, Tick,
};

pub use config::{AlphaShape, Config};
pub use game::{Action, ActionSet, PayoffTable, Response, Solution, solve};
pub use scene::{Infeasible, Scene};

/// A game P1 played: its setting, payoffs and solution.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Played {
    /// Players and perceived vehicles.
    pub scene: Scene,
    /// Every joint action's utilities.
    pub table: PayoffTable,
    /// The equilibrium and the predicted answers.
    pub solution: Solution,
}

/// One driver's decision at one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// The lane to drive to (the current one to keep it).
    pub target_lane: u32,
    /// The game behind it; `None` when a lane change is under way and was not re-decided.
    pub game: Option<Played>,
    /// Give up the change under way, and why (`abort_changes`).
    pub abort: Option<Infeasible>,
}

/// Decide for one observation: the game, or the lane change already under way (judged, when it
/// is, as if it had just begun: [`choose_at`] knows how long it has been under way).
pub fn choose(config: &Config, obs: &LpObservation) -> Result<Choice, String> {
    choose_at(config, obs, 0.0)
}

/// [`choose`] for a driver whose lane change under way began `change_age_s` ago: going on is
/// judged over what is left of the prediction horizon.
pub fn choose_at(config: &Config, obs: &LpObservation, change_age_s: f64) -> Result<Choice, String> {
    // A lane change is not re-decided (docs/model.md): a new game halfway would let a driver
    // swerve back and forth across the boundary. It may only be given up, in its first part
    // (while the centre is still in the origin lane), when going on has become infeasible.
    if obs.flags & LP_OBS_LANE_CHANGE_ACTIVE != 0 {
        let on_road = (1..=obs.lane_count).contains(&obs.target_lane);
        let carry_on = if on_road { obs.target_lane } else { obs.lane };
        let replay = config.abort_changes
            && on_road
            && obs.flags & LP_OBS_RETURNING == 0
            && obs.target_lane.abs_diff(obs.lane) == 1;
        if !replay {
            return Ok(Choice {
                target_lane: carry_on,
                game: None,
                abort: None,
            });
        }
        let scene = Scene::new(config, obs)?;
        let table = scene.payoff_table();
        let solution = solve(&table);
        let going = if obs.target_lane < obs.lane {
            Action::L
        } else {
            Action::R
        };
        let abort = scene.change_is_infeasible(going, change_age_s);
        return Ok(Choice {
            target_lane: if abort.is_some() { obs.lane } else { carry_on },
            game: Some(Played {
                scene,
                table,
                solution,
            }),
            abort,
        });
    }
    let scene = Scene::new(config, obs)?;
    let table = scene.payoff_table();
    let solution = solve(&table);
    // Off-road actions are -∞ and never chosen; the clamp only guards the ABI's lane range.
    let target = (scene.bodies[0].lane + solution.chosen[0].lane_delta()).clamp(1, scene.lane_count);
    Ok(Choice {
        target_lane: target as u32,
        game: Some(Played {
            scene,
            table,
            solution,
        }),
        abort: None,
    })
}

/// One plugin instance: every vehicle with the same config.
#[derive(Debug)]
pub struct Stackelberg {
    config: Config,
    /// For a host that leaves `lp_observation.lane_count` at 0.
    lane_count: u32,
    /// When each driver's change began; who holds off after giving one up.
    memory: memory::Memory,
}

impl DriverModel for Stackelberg {
    fn create(ctx: &CreateContext) -> Result<Self, String> {
        let config: Config = ctx.config()?;
        config.validate()?;
        Ok(Stackelberg {
            config,
            lane_count: ctx.lane_count,
            memory: memory::Memory::default(),
        })
    }

    fn decide(
        &mut self,
        tick: &Tick,
        observations: &[LpObservation],
        decisions: &mut [LpDecision],
    ) -> Result<(), String> {
        let tracing = tick.trace_wanted();
        let name = |id: u64| {
            tick.vehicle_name(id)
                .map_or_else(|| format!("#{id}"), str::to_owned)
        };
        let mut games = Vec::new();
        for (o, d) in observations.iter().zip(decisions) {
            // A host that leaves the lane count out (before ABI 1.1) gets the configured one;
            // the observation is copied (it is large) only then.
            let filled;
            let o = if o.lane_count == 0 {
                filled = LpObservation {
                    lane_count: self.lane_count,
                    ..*o
                };
                &filled
            } else {
                o
            };
            let desired = o.desired_speed_mps;
            if !(desired >= 0.0 && desired.is_finite()) {
                return Err(format!(
                    "vehicle {}: desired speed is {desired} m/s; give the vehicle a desired speed >= 0",
                    name(o.vehicle_id)
                ));
            }
            let settled = o.flags & LP_OBS_LANE_CHANGE_ACTIVE == 0;
            if settled {
                self.memory.settled(o.vehicle_id);
            }
            // The merging game, as the merging driver or as the lag driver answering one.
            let merge = (settled && self.config.merging)
                .then(|| {
                    merging::decide(&self.config, o).or_else(|| {
                        let merger =
                            self.memory
                                .yielding_to(o.vehicle_id, o.t_s, merging::YIELD_COMMITMENT_S)?;
                        merging::go_on_yielding(&self.config, o, merger)
                    })
                })
                .flatten();
            if let Some(mut m) = merge {
                if m.scene.seen_by_p2
                    && m.solution.p2 == merging::LagMove::Y
                    && m.long_mode == laneplay_abi::LP_LONG_ACCEL
                {
                    let committed = self
                        .memory
                        .yielding_to(o.vehicle_id, o.t_s, merging::YIELD_COMMITMENT_S);
                    // A fresh yield (the game said so) restarts the commitment; one carried on
                    // by it does not.
                    if committed.is_none() || merging::decide(&self.config, o).is_some() {
                        self.memory.yielded(o.vehicle_id, m.scene.p1.vehicle_id, o.t_s);
                    }
                }
                // After giving a merge up, the driver holds off that lane for a while, as after
                // any change given up: it adjusts its speed meanwhile (the game's best move but M).
                let held = self
                    .memory
                    .at(o.vehicle_id, o.t_s)
                    .filter(|h| m.target_lane == h.lane && !m.scene.seen_by_p2);
                if held.is_some() {
                    m = m.without_merging_now(&self.config, o);
                }
                d.target_lane = m.target_lane;
                d.long_mode = m.long_mode;
                d.long_value = m.long_value;
                d.lane_change_duration_s = self.config.lane_change_duration.unwrap_or(0.0);
                if m.target_lane != o.lane {
                    self.memory.change_started(o.vehicle_id, o.t_s);
                }
                if tracing {
                    games.push(trace::merging(
                        o.t_s,
                        &m.scene,
                        &m.table,
                        &m.solution,
                        (o.lane, m.target_lane),
                        m.sentence(&name),
                        &name,
                    ));
                }
                continue;
            }
            let age = self.memory.change_age(o.vehicle_id, o.t_s);
            let mut choice = choose_at(&self.config, o, age)
                .map_err(|e| format!("vehicle {}: {e}", name(o.vehicle_id)))?;
            // A merge the lag car is seen yielding to goes on, though the gap is still closing.
            if matches!(choice.abort, Some(Infeasible::Closing { .. }))
                && self.config.merging
                && merging::lag_is_yielding(&self.config, o)
            {
                choice.abort = None;
                choice.target_lane = o.target_lane;
            }
            if choice.abort.is_some() {
                let change_s = self.config.lane_change_time(o.disposition_q);
                self.memory.gave_up(
                    o.vehicle_id,
                    o.target_lane,
                    o.t_s,
                    tick.step,
                    change_s / 2.0,
                    change_s,
                );
            }
            let hold = self
                .memory
                .at(o.vehicle_id, o.t_s)
                .filter(|h| settled && choice.target_lane == h.lane);
            if hold.is_some() {
                choice.target_lane = o.lane;
            }
            let dead_end = if settled && self.config.merging {
                merging::ends_sooner(o, choice.target_lane)
            } else {
                None
            };
            if dead_end.is_some() {
                choice.target_lane = o.lane;
            }
            if settled && choice.target_lane != o.lane {
                self.memory.change_started(o.vehicle_id, o.t_s);
            }
            d.target_lane = choice.target_lane;
            d.long_mode = LP_LONG_SPEED;
            d.long_value = desired;
            // 0: the engine's T_lc(q) = 6 - 3q, which `Config::lane_change_time` mirrors.
            d.lane_change_duration_s = self.config.lane_change_duration.unwrap_or(0.0);
            if choice.abort.is_some() {
                d.flags |= LP_DECISION_ABORT_LANE_CHANGE;
            }
            if tracing {
                games.push(match &choice.game {
                    Some(g) if o.flags & LP_OBS_LANE_CHANGE_ACTIVE != 0 => trace::replayed(
                        o.t_s,
                        &g.scene,
                        &g.table,
                        &g.solution,
                        choice.target_lane,
                        choice.abort,
                        &name,
                    ),
                    Some(g) => {
                        let mut game =
                            trace::played(o.t_s, &g.scene, &g.table, &g.solution, choice.target_lane, &name);
                        if let Some(h) = hold {
                            game.decision += &format!(
                                "; holding off lane {} after giving a change to it up, until t = {:.2} s",
                                h.lane, h.until_s
                            );
                        }
                        if let Some((lane, ends_m)) = dead_end {
                            game.decision += &format!(
                                "; but not into lane {lane}: it ends {ends_m:.0} m ahead, before this one (keeping the lane)"
                            );
                        }
                        game
                    }
                    None => trace::skipped(o.t_s, name(o.vehicle_id), o.lane, choice.target_lane),
                });
            }
        }
        if tracing {
            tick.emit_trace(&trace::tick(tick.t_s, tick.step, games));
        }
        Ok(())
    }
}

laneplay_abi::export_plugin!(
    Stackelberg,
    id = "org.laneplay.stackelberg",
    version = env!("CARGO_PKG_VERSION"),
    description = "Yoo & Langari's 3-player Stackelberg lane-change game (section III)",
    trace = {
        topic = "/game",
        schema_name = "laneplay.stackelberg.GameTick",
        schema_encoding = "protobuf",
        message_encoding = "protobuf",
        schema = trace::DESCRIPTOR_SET,
    },
);

#[cfg(test)]
mod tests {
    use super::*;
    use laneplay_abi::{LP_NEIGHBOR_PRESENT, LP_SLOT_OWN_LEADER, LP_SLOT_RIGHT_FOLLOWER, LpNeighbor};
    use prost::Message;

    fn observation() -> LpObservation {
        let mut o = LpObservation {
            vehicle_id: 1,
            lane: 2,
            target_lane: 2,
            lane_count: 3,
            t_s: 1.5,
            speed_mps: 25.0,
            desired_speed_mps: 27.0,
            length_m: 4.5,
            width_m: 1.6,
            disposition_q: 0.5,
            visibility_m: 100.0,
            ..Default::default()
        };
        // A slow leader close ahead and an empty right lane but for a far follower: go R.
        o.neighbors[LP_SLOT_OWN_LEADER] = LpNeighbor {
            flags: LP_NEIGHBOR_PRESENT,
            lane: 2,
            vehicle_id: 2,
            gap_m: 20.0,
            rel_x_m: 24.5,
            speed_mps: 20.0,
            length_m: 4.5,
            width_m: 1.6,
            ..Default::default()
        };
        o.neighbors[LP_SLOT_RIGHT_FOLLOWER] = LpNeighbor {
            flags: LP_NEIGHBOR_PRESENT,
            lane: 3,
            vehicle_id: 3,
            gap_m: 60.0,
            rel_x_m: -64.5,
            speed_mps: 25.0,
            length_m: 4.5,
            width_m: 1.6,
            ..Default::default()
        };
        o
    }

    #[test]
    fn decide_sets_lane_and_speed_and_skips_during_a_lane_change() {
        let mut model = Stackelberg::create(&CreateContext::new("{}")).unwrap();
        let mut busy = observation();
        busy.flags = LP_OBS_LANE_CHANGE_ACTIVE;
        busy.target_lane = 1; // under way towards lane 1, although R would now look better
        let obs = [observation(), busy];
        let mut dec = [LpDecision::default(); 2];
        model.decide(&Tick::new(150, 1.5), &obs, &mut dec).unwrap();
        // Lane 1 and lane 3 are both empty of leaders: (100 - 20) each; the tie goes to L.
        assert_eq!(dec[0].target_lane, 1);
        assert_eq!((dec[0].long_mode, dec[0].long_value), (LP_LONG_SPEED, 27.0));
        assert_eq!(dec[1].target_lane, 1);
        assert_eq!(dec[1].long_value, 27.0);
    }

    /// With `abort_changes` (the default), a change whose target lane has a car beside P1 is given up (the
    /// decision carries LP_DECISION_ABORT_LANE_CHANGE and the origin lane), and once back the
    /// driver holds off that lane; without the key the change goes on.
    #[test]
    fn a_change_with_a_car_beside_in_the_target_lane_is_given_up() {
        let mut busy = observation();
        busy.flags = LP_OBS_LANE_CHANGE_ACTIVE;
        busy.target_lane = 3;
        busy.neighbors[LP_SLOT_RIGHT_FOLLOWER].gap_m = -1.0;
        busy.neighbors[LP_SLOT_RIGHT_FOLLOWER].rel_x_m = -3.0;
        let mut dec = [LpDecision::default()];
        let mut keep_on = Stackelberg::create(&CreateContext::new(r#"{"abort_changes": false}"#)).unwrap();
        keep_on.decide(&Tick::new(10, 1.0), &[busy], &mut dec).unwrap();
        assert_eq!((dec[0].target_lane, dec[0].flags), (3, 0));
        let mut model = Stackelberg::create(&CreateContext::new("{}")).unwrap();
        model.decide(&Tick::new(10, 1.0), &[busy], &mut dec).unwrap();
        assert_eq!(
            (dec[0].target_lane, dec[0].flags),
            (2, LP_DECISION_ABORT_LANE_CHANGE)
        );
        let choice = choose(&model.config, &busy).unwrap();
        assert_eq!(choice.abort, Some(Infeasible::Beside(1)));
        // Back in lane 2, the right lane free again and a car close ahead in lane 1: the game
        // wants lane 3, which is held off until the return and the drawn wait are over.
        let mut settled = observation();
        settled.neighbors[LP_SLOT_RIGHT_FOLLOWER] = LpNeighbor::default();
        settled.neighbors[laneplay_abi::LP_SLOT_LEFT_LEADER] = LpNeighbor {
            lane: 1,
            gap_m: 5.0,
            rel_x_m: 9.5,
            ..settled.neighbors[LP_SLOT_OWN_LEADER]
        };
        settled.t_s = 3.3;
        let wants = choose(&model.config, &settled).unwrap().target_lane;
        assert_eq!(wants, 3);
        model.decide(&Tick::new(33, 3.3), &[settled], &mut dec).unwrap();
        assert_eq!(dec[0].target_lane, 2, "held off lane 3");
        settled.t_s = busy.t_s + 2.25 + 4.5;
        model
            .decide(&Tick::new(83, settled.t_s), &[settled], &mut dec)
            .unwrap();
        assert_eq!(dec[0].target_lane, wants, "the hold is over");
    }

    #[test]
    fn bad_config_and_bad_observation_are_errors() {
        let e = Stackelberg::create(&CreateContext::new(r#"{"c0": -1}"#)).unwrap_err();
        assert!(e.contains("`c0`"), "{e}");
        let mut model = Stackelberg::create(&CreateContext::new("{}")).unwrap();
        let mut o = observation();
        o.disposition_q = f64::NAN;
        let mut dec = [LpDecision::default()];
        let e = model.decide(&Tick::new(0, 0.0), &[o], &mut dec).unwrap_err();
        assert!(e.starts_with("vehicle #1: the disposition q = NaN"), "{e}");
        let mut o = observation();
        o.desired_speed_mps = f64::INFINITY;
        let e = model.decide(&Tick::new(0, 0.0), &[o], &mut dec).unwrap_err();
        assert!(e.contains("desired speed"), "{e}");
    }

    #[test]
    fn trace_record_reads_back() {
        let config = Config::default();
        let choice = choose(&config, &observation()).unwrap();
        let g = choice.game.unwrap();
        let name = |id: u64| format!("v{id}");
        let game = trace::played(1.5, &g.scene, &g.table, &g.solution, choice.target_lane, &name);
        let bytes = trace::tick(1.5, 150, vec![game, trace::skipped(1.5, "v9".into(), 2, 3)]);
        let back = trace::proto::GameTick::decode(bytes.as_slice()).unwrap();
        assert_eq!((back.t, back.step, back.games.len()), (1.5, 150, 2));
        let game = &back.games[0];
        assert_eq!((game.vehicle.as_str(), game.lane, game.target_lane), ("v1", 2, 1));
        assert_eq!(game.player_count, 2);
        assert_eq!(game.players.len(), 2);
        assert_eq!(
            (game.players[1].role.as_str(), game.players[1].vehicle.as_str()),
            ("P2", "v3")
        );
        assert_eq!(game.players[1].slot, "right follower");
        assert_eq!(game.others.len(), 1);
        assert_eq!(game.others[0].slot, "own leader");
        assert_eq!(game.joint_actions.len(), 9);
        // A player off the road is -inf, and the row says where each player ends.
        let off = game.joint_actions.iter().find(|j| j.p2 == "R").unwrap();
        assert_eq!(off.u2, f64::NEG_INFINITY);
        assert_eq!(off.p2_lane, 4);
        assert_eq!(off.p3, "");
        assert!(off.u3_terms.is_none());
        assert_eq!(game.predicted_responses.len(), 3);
        let chosen = game.chosen.as_ref().unwrap();
        assert_eq!((chosen.p1.as_str(), chosen.target_lane), ("L", 1));
        assert_eq!(chosen.p1_best, "L,R");
        // L and R both give 100 - 20 = 80 (no leader in either, P2 60 m back at the same
        // speed is no risk); staying behind the leader 20 m ahead gives 20. The tie goes to L.
        assert_eq!(
            game.decision,
            "change to lane 1 (L): U1 = 80.00 counting on P2 S (S: 20.00, R: 80.00)"
        );
        assert!(back.games[1].skipped_lane_change_active);
        assert!(back.games[1].joint_actions.is_empty());
    }

    /// Just enough of descriptor.proto to read the FileDescriptorSet back (tags from
    /// google/protobuf/descriptor.proto), without a prost-types dependency for one test.
    #[derive(Clone, PartialEq, prost::Message)]
    struct FileDescriptorSet {
        #[prost(message, repeated, tag = "1")]
        file: Vec<FileDescriptorProto>,
    }
    #[derive(Clone, PartialEq, prost::Message)]
    struct FileDescriptorProto {
        #[prost(string, optional, tag = "2")]
        package: Option<String>,
        #[prost(message, repeated, tag = "4")]
        message_type: Vec<DescriptorProto>,
    }
    #[derive(Clone, PartialEq, prost::Message)]
    struct DescriptorProto {
        #[prost(string, optional, tag = "1")]
        name: Option<String>,
        #[prost(message, repeated, tag = "2")]
        field: Vec<FieldDescriptorProto>,
    }
    #[derive(Clone, PartialEq, prost::Message)]
    struct FieldDescriptorProto {
        #[prost(string, optional, tag = "1")]
        name: Option<String>,
    }

    #[test]
    fn descriptor_set_holds_the_trace_message() {
        let fds = FileDescriptorSet::decode(trace::DESCRIPTOR_SET).unwrap();
        assert_eq!(fds.file.len(), 1);
        let file = &fds.file[0];
        assert_eq!(file.package.as_deref(), Some("laneplay.stackelberg"));
        let (package, message) = trace::SCHEMA_NAME.rsplit_once('.').unwrap();
        assert_eq!(Some(package), file.package.as_deref());
        let tick = file
            .message_type
            .iter()
            .find(|m| m.name.as_deref() == Some(message))
            .unwrap();
        let fields: Vec<_> = tick.field.iter().filter_map(|f| f.name.as_deref()).collect();
        assert_eq!(fields, ["t", "step", "games"]);
        let game = file
            .message_type
            .iter()
            .find(|m| m.name.as_deref() == Some("Game"))
            .unwrap();
        let fields: Vec<_> = game.field.iter().filter_map(|f| f.name.as_deref()).collect();
        for f in [
            "vehicle",
            "joint_actions",
            "predicted_responses",
            "chosen",
            "skipped_lane_change_active",
        ] {
            assert!(fields.contains(&f), "Game lacks {f}: {fields:?}");
        }
    }

    #[test]
    #[allow(unsafe_code)]
    fn exports_the_descriptor_with_the_game_trace() {
        use std::ffi::CStr;
        // SAFETY: the entry returns a pointer to a static with static C strings and data.
        let d = unsafe { &*laneplay_plugin_entry_v1() };
        let s = |p: *const std::ffi::c_char| unsafe { CStr::from_ptr(p) }.to_str().unwrap();
        assert_eq!(s(d.plugin_id), "org.laneplay.stackelberg");
        assert_eq!(d.abi_major, laneplay_abi::LP_ABI_MAJOR);
        assert_eq!(s(d.trace_topic), trace::TOPIC);
        assert_eq!(s(d.trace_schema_name), trace::SCHEMA_NAME);
        assert_eq!(s(d.trace_schema_encoding), "protobuf");
        assert_eq!(s(d.trace_message_encoding), "protobuf");
        // SAFETY: trace_schema_data/len describe the static DESCRIPTOR_SET.
        let schema = unsafe { std::slice::from_raw_parts(d.trace_schema_data, d.trace_schema_len as usize) };
        assert_eq!(schema, trace::DESCRIPTOR_SET);
    }
}
