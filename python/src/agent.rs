//! The Gymnasium agent's driver: a plugin behind the same C ABI as every other, exported by this
//! extension module itself (`laneplay_plugin_entry_v1`), so the ego goes through the engine's own
//! plugin path (its observation, the decision checks, the log's `/laneplay/decisions`, the league
//! row) like any driver. The environment names this module's file as the ego's plugin; the engine
//! loads the file Python already loaded, so the plugin and the environment share [`BOARDS`]. The
//! board an instance reads is the one the environment was creating the simulation for
//! ([`CREATING`]), so nothing of it is in the scenario, and the log of an episode depends only on
//! the scenario, the seed and the actions. Before each decision tick the environment posts the agent's
//! action and the observation it chose it from (`Simulation::next_observation`); at the tick the
//! plugin takes the action, checks that the engine showed it exactly that observation, and turns
//! the action into a decision with `laneplay_features::target_lane`, as the ONNX plugin does.

use std::cell::Cell;
use std::collections::BTreeMap;
use std::sync::{Mutex, MutexGuard};

use laneplay_abi::ffi::{LP_LONG_ACCEL, LpDecision, LpObservation};
use laneplay_abi::sdk::{CreateContext, DriverModel, Tick};

/// The plugin's id, as logs and the league name it.
pub const AGENT_ID: &str = "org.laneplay.agent";

/// An action as the plugin applies it: a lane action (0 keep, 1 left, 2 right) and a
/// longitudinal acceleration, m/s².
#[derive(Debug, Clone, Copy)]
pub struct Action {
    pub lane: usize,
    pub accel_mps2: f64,
}

/// What one environment and its plugin instance share, by vehicle index.
#[derive(Default)]
pub struct Board {
    /// The action for each agent vehicle's next decision, with the observation it was chosen
    /// from.
    pub pending: BTreeMap<u64, (Action, LpObservation)>,
}

/// Every environment's board, by number.
pub static BOARDS: Mutex<BTreeMap<u64, Board>> = Mutex::new(BTreeMap::new());

thread_local! {
    /// The board of the simulation being built on this thread (plugins are created while it is
    /// built, on the thread that builds it).
    pub static CREATING: Cell<Option<u64>> = const { Cell::new(None) };
}

/// The boards, also after a panic elsewhere held the lock (a board is plain data).
pub fn boards() -> MutexGuard<'static, BTreeMap<u64, Board>> {
    BOARDS.lock().unwrap_or_else(|e| e.into_inner())
}

/// One instance: the board its decisions come from.
pub struct AgentDriver {
    board: u64,
    lane_count: u32,
}

impl DriverModel for AgentDriver {
    fn create(ctx: &CreateContext) -> Result<Self, String> {
        let board = CREATING
            .with(Cell::get)
            .filter(|b| boards().contains_key(b))
            .ok_or_else(|| {
                format!(
                    "{AGENT_ID} is the Python package's agent: it drives only inside laneplay.gym's \
                 environment, which gives it its actions; use another plugin in a scenario"
                )
            })?;
        Ok(AgentDriver {
            board,
            lane_count: ctx.lane_count,
        })
    }

    fn decide(
        &mut self,
        tick: &Tick,
        observations: &[LpObservation],
        decisions: &mut [LpDecision],
    ) -> Result<(), String> {
        let mut boards = boards();
        let board = boards
            .get_mut(&self.board)
            .ok_or_else(|| format!("board {} was closed during the run", self.board))?;
        for (o, d) in observations.iter().zip(decisions.iter_mut()) {
            let name = tick
                .vehicle_name(o.vehicle_id)
                .map_or_else(|| format!("#{}", o.vehicle_id), str::to_owned);
            let (action, seen) = board.pending.remove(&o.vehicle_id).ok_or_else(|| {
                format!(
                    "no action for vehicle `{name}` at step {}: the environment gives one before every decision tick",
                    tick.step
                )
            })?;
            if seen != *o {
                return Err(format!(
                    "vehicle `{name}` at step {}: the engine showed the agent another observation than the one its action was chosen from; this is a bug in laneplay, please report it",
                    tick.step
                ));
            }
            d.target_lane = laneplay_features::target_lane(o, action.lane, self.lane_count);
            d.long_mode = LP_LONG_ACCEL;
            d.long_value = action.accel_mps2;
        }
        Ok(())
    }
}

laneplay_abi::export_plugin!(
    AgentDriver,
    id = "org.laneplay.agent",
    version = env!("CARGO_PKG_VERSION"),
    description = "the agent of laneplay.gym: its decisions come from Python"
);
