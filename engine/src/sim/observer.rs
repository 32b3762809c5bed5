//! What a run shows to whoever watches it. The simulation hands every decision tick, every
//! physics step and every event to an [`Observer`], as rapier's `step` hands collision events
//! to its `EventHandler`, so it knows nothing of who listens: the MCAP writer (`log::write`) is
//! one, `replay`'s comparison with a recorded log is another, a live view can be a third.

use std::path::PathBuf;

use laneplay_abi::ffi::{LpDecision, LpObservation};

use crate::plugin::watchdog::HangHandler;
use crate::plugin::{TraceBuffer, TraceSpec};
use crate::world::World;

/// Why an observer stopped the run; its message is the run's error.
pub type ObserverError = Box<dyn std::error::Error + Send + Sync>;

/// Watches a run. Calls come in this order: `run_started`; then, per physics step, on decision
/// ticks one `decided` per plugin instance and one `tick_decided`, then `stepped`; at the end
/// `run_ended` and `finish`, however the run ended (completed, failed, interrupted): what was
/// shown up to then is kept, never dropped.
pub trait Observer {
    /// Before the first step: `text` says for people what runs.
    fn run_started(&mut self, text: &str) -> Result<(), ObserverError>;
    /// One plugin instance decided for its vehicles.
    fn decided(&mut self, world: &World, batch: &DecisionBatch<'_>) -> Result<(), ObserverError>;
    /// Every plugin instance has decided at decision tick `step`.
    fn tick_decided(&mut self, step: u64) -> Result<(), ObserverError>;
    /// A plugin warned (ABI 1.2), or the host warns about a plugin; `text` says it all for
    /// people, `vehicle` is the vehicle it is about, if any.
    fn plugin_warned(&mut self, step: u64, vehicle: Option<&str>, text: &str) -> Result<(), ObserverError> {
        let _ = (step, vehicle, text);
        Ok(())
    }
    /// The world after physics step `frame.step` (step 0 is the initial state).
    fn stepped(&mut self, frame: &Frame<'_>) -> Result<(), ObserverError>;
    /// After the last step, or when the run stopped: how it ended, and `text` saying it for
    /// people.
    fn run_ended(&mut self, ending: &Ending<'_>, text: &str) -> Result<(), ObserverError>;
    /// The run is over: write out what is pending. The file the run was kept in, if any.
    fn finish(&mut self) -> Result<Option<PathBuf>, ObserverError>;
    /// What to do, from another thread, if a plugin call hangs past its `decide_timeout` and
    /// the run cannot go on: finish what was kept (the log writer does). None: nothing to keep.
    fn hang_handler(&mut self) -> Option<HangHandler> {
        None
    }
}

/// How a run ended: in the summary's `outcome` and the log's `laneplay.outcome` metadata.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// It ran to its end.
    Completed,
    /// It stopped on an error (a plugin's, a bad decision, the log writer's).
    Failed,
    /// SIGINT or SIGTERM stopped it.
    Interrupted,
}

impl Outcome {
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Completed => "completed",
            Outcome::Failed => "failed",
            Outcome::Interrupted => "interrupted",
        }
    }
}

/// The end of a run as an observer is told it.
#[derive(Debug, Clone, Copy)]
pub struct Ending<'a> {
    pub outcome: Outcome,
    /// Why it stopped (None when it completed).
    pub reason: Option<&'a str>,
    /// The step the run stopped at: the observer was shown every step before it, and this one
    /// too unless showing it is what failed.
    pub step: u64,
    pub t_s: f64,
}

/// One plugin instance's decisions at one tick, each with the observation it answered.
#[derive(Debug, Clone, Copy)]
pub struct DecisionBatch<'a> {
    pub step: u64,
    pub plugin_id: &'a str,
    /// Vehicle indices, one per observation and decision.
    pub vehicles: &'a [u32],
    pub observations: &'a [LpObservation],
    pub decisions: &'a [LpDecision],
    /// Trace messages the plugin emitted in this call.
    pub traces: &'a TraceBuffer,
}

/// The world after one physics step, with what the collision stage found and the step's events.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub step: u64,
    pub world: &'a World,
    /// Every pair in collision range (the observer applies its own threshold).
    pub pairs: &'a [PairRecord],
    /// Highest I_col of any pair this step.
    pub max_icol: f64,
    pub events: &'a [EventRecord],
    /// The run's threads, for an observer's own work per vehicle (the log's encoding).
    pub threads: super::Threads,
}

/// A pair the collision stage measured this step (vehicle indices, low first).
#[derive(Debug, Clone, Copy)]
pub struct PairRecord {
    pub a: u32,
    pub b: u32,
    pub icol: f64,
    pub d_col_v_m: f64,
    pub d_col_u_m: f64,
    pub contact: bool,
}

/// What happened.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    LaneChangeStart,
    LaneChangeEnd,
    /// A lane change given up (from_lane, to_lane: the change abandoned); the return follows.
    LaneChangeAbort,
    NearCrash,
    Crash,
    VehicleEnter,
    VehicleExit,
    /// A lane change the road demands began (`sim::merges`): `merge` has the accepted gaps,
    /// `other` the lag vehicle.
    MergeStart,
    /// A demanded change was completed: `merge` has where and after how long.
    MergeEnd,
    /// A demanded change was given up.
    MergeAbort,
    /// The vehicle came to rest at its lane's end with the change not made.
    MergeFail,
}

/// An event the step produced, with vehicle indices.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EventRecord {
    pub step: u64,
    pub kind: EventKind,
    pub vehicle: u32,
    pub other: Option<u32>,
    pub from_lane: u32,
    pub to_lane: u32,
    pub icol: f64,
    /// Merge events: their facts.
    pub merge: Option<MergeFacts>,
}

/// What a merge event carries to the log (`laneplay.Event.merge`): the accepted gaps at its
/// start; at its end also where and after how long.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct MergeFacts {
    pub lead_gap_m: Option<f64>,
    pub lag_gap_m: Option<f64>,
    pub lead_time_gap_s: Option<f64>,
    pub lag_time_gap_s: Option<f64>,
    pub s_from_start_m: Option<f64>,
    pub wait_s: Option<f64>,
}

impl EventRecord {
    /// An event about one vehicle: entering or leaving (in one lane), a lane change starting or
    /// ending (between two).
    pub fn vehicle(step: u64, kind: EventKind, vehicle: u32, from_lane: u32, to_lane: u32) -> EventRecord {
        EventRecord {
            step,
            kind,
            vehicle,
            other: None,
            from_lane,
            to_lane,
            icol: 0.0,
            merge: None,
        }
    }
}

/// What a run is: its scenario, seed, timing and plugins (what a log's metadata and attachment
/// carry about it).
#[derive(Debug, Clone)]
pub struct RunInfo {
    pub scenario_name: String,
    pub scenario_file_name: String,
    pub scenario_text: String,
    pub seed: u64,
    pub duration_s: f64,
    pub physics_dt_s: f64,
    pub decision_period_s: f64,
    pub plugins: Vec<PluginInfo>,
    /// The FMUs the run's vehicles move by (`dynamics = { fmu = ... }`), one per file.
    pub fmus: Vec<super::FmuInfo>,
    /// The log the agents of a `--replay-agents` run came from.
    pub replay_agents: Option<ReplayAgentsInfo>,
    /// The OpenDRIVE file the scenario's road is read from: (its path as the scenario writes
    /// it, its text), for the log to attach.
    pub road_file: Option<(String, std::sync::Arc<str>)>,
}

/// One plugin file a run loaded, as the scenario named it.
#[derive(Debug, Clone)]
pub struct PluginInfo {
    /// The trace channel the plugin declares (ABI 1.1).
    pub trace: Option<TraceSpec>,
    /// The scenario's `plugin = ...` value.
    pub reference: String,
    pub id: String,
    pub version: String,
    pub sha256: String,
    pub file_name: String,
    /// "major.minor"
    pub abi: String,
}

/// The agent log of a run with log-replay agents, so a replay can find the same agents again.
#[derive(Debug, Clone)]
pub struct ReplayAgentsInfo {
    /// The agent log as it was given on the command line.
    pub log: String,
    pub sha256: String,
    pub egos: Vec<String>,
    /// When the agents were imported from a recording: its format and options.
    pub import: Option<super::ImportOrigin>,
    /// The agent log's step the run's step 0 is (`AgentTracks::starting_at`).
    pub from_step: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scenario::Scenario;
    use crate::sim::{SimError, Simulation};

    /// Writes down every call, and fails at step `fail_at` when given.
    #[derive(Default)]
    struct Calls {
        seen: Vec<String>,
        fail_at: Option<u64>,
    }

    impl Observer for Calls {
        fn run_started(&mut self, text: &str) -> Result<(), ObserverError> {
            assert!(
                text.starts_with("run started: scenario s, seed 0, 1 vehicles"),
                "{text}"
            );
            self.seen.push("start".into());
            Ok(())
        }
        fn decided(&mut self, _: &World, batch: &DecisionBatch<'_>) -> Result<(), ObserverError> {
            self.seen.push(format!("decided {}", batch.step));
            Ok(())
        }
        fn tick_decided(&mut self, step: u64) -> Result<(), ObserverError> {
            self.seen.push(format!("tick {step}"));
            Ok(())
        }
        fn stepped(&mut self, frame: &Frame<'_>) -> Result<(), ObserverError> {
            if self.fail_at == Some(frame.step) {
                return Err("the disk is full".into());
            }
            assert_eq!(frame.world.vehicles.len(), 1);
            self.seen.push(format!("step {}", frame.step));
            Ok(())
        }
        fn run_ended(&mut self, ending: &Ending<'_>, _: &str) -> Result<(), ObserverError> {
            self.seen
                .push(format!("end {} {}", ending.step, ending.outcome.as_str()));
            Ok(())
        }
        fn finish(&mut self) -> Result<Option<PathBuf>, ObserverError> {
            self.seen.push("finish".into());
            Ok(Some(PathBuf::from("kept.mcap")))
        }
    }

    /// A prop alone, 12 steps of 0.01 s, decisions every 10 steps: no plugin is needed.
    fn sim() -> Simulation {
        let text = "name = \"s\"\nduration = 0.12\n[[prop]]\nid = \"p\"\nlane = 1\nx = 10.0\nspeed = 20.0\n";
        let scenario = Scenario::from_str(text, None).expect("scenario");
        Simulation::new(&scenario, &Default::default()).expect("simulation")
    }

    #[test]
    fn an_observer_sees_the_run_in_order() {
        let mut calls = Calls::default();
        let summary = sim().run(Some(&mut calls)).expect("run");
        let mut want = vec!["start".to_string(), "step 0".into(), "tick 0".into()];
        for k in 1..=12 {
            want.push(format!("step {k}"));
            if k == 10 {
                want.push("tick 10".into());
            }
        }
        want.extend(["end 12 completed".into(), "finish".into()]);
        assert_eq!(calls.seen, want);
        assert_eq!(
            summary.log,
            Some(PathBuf::from("kept.mcap")),
            "the summary names what finish kept"
        );
        assert_eq!(summary.steps, 12);
    }

    #[test]
    fn an_observer_that_fails_stops_the_run_and_keeps_what_it_was_shown() {
        let mut calls = Calls {
            fail_at: Some(3),
            ..Default::default()
        };
        let e = sim().run(Some(&mut calls)).expect_err("the observer failed");
        assert!(matches!(*e.error, SimError::Observer(_)), "{e:?}");
        assert_eq!(e.to_string(), "the disk is full");
        let tail: Vec<_> = calls.seen.iter().rev().take(2).rev().cloned().collect();
        assert_eq!(
            tail,
            ["end 3 failed", "finish"],
            "told how it ended, then finished"
        );
        assert!(calls.seen.contains(&"step 2".to_string()) && !calls.seen.contains(&"step 3".to_string()));
        assert_eq!(e.summary.outcome, Outcome::Failed);
        assert_eq!(e.summary.reason.as_deref(), Some("the disk is full"));
        assert_eq!(e.summary.steps, 3, "the summary counts the steps simulated");
    }

    #[test]
    fn a_stop_request_interrupts_the_run_between_steps() {
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicUsize::new(0));
        let text = "name = \"s\"\nduration = 0.12\n[[prop]]\nid = \"p\"\nlane = 1\nx = 10.0\nspeed = 20.0\n";
        let scenario = Scenario::from_str(text, None).expect("scenario");
        let options = crate::sim::SimOptions {
            stop: Some(stop.clone()),
            ..Default::default()
        };
        let sim = Simulation::new(&scenario, &options).expect("simulation");
        stop.store(15, std::sync::atomic::Ordering::SeqCst);
        let mut calls = Calls::default();
        let e = sim.run(Some(&mut calls)).expect_err("interrupted");
        assert!(matches!(*e.error, SimError::Interrupted { .. }), "{e:?}");
        assert!(e.to_string().contains("SIGTERM"), "{e}");
        assert_eq!(e.summary.outcome, Outcome::Interrupted);
        assert_eq!(calls.seen.last().map(String::as_str), Some("finish"));
        assert!(
            calls.seen.iter().any(|c| c == "end 0 interrupted"),
            "{:?}",
            calls.seen
        );
    }
}
