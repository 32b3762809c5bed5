//! A run driven step by step from outside the engine (the Python package, its Gymnasium
//! environment), its log written exactly as `laneplay run` writes it: the same recorder, so the
//! same scenario and seed give the same bytes however the steps were asked for.

use std::path::Path;
use std::time::Instant;

use super::file::McapFile;
use super::write::{RecordOptions, Recorder};
use crate::sim::{Observer, RunFailed, SimError, Simulation, Summary};

/// A simulation begun, with its recorder when it is logged. Call [`Session::step`] until the
/// simulation is finished (or a step fails), then [`Session::end`], which finishes the log.
pub struct Session {
    sim: Simulation,
    recorder: Option<Recorder<McapFile>>,
    started: Instant,
}

impl Session {
    /// Open the log at `log` (when given) and begin the run: step 0 is shown and logged.
    pub fn start(sim: Simulation, options: RecordOptions, log: Option<&Path>) -> Result<Session, RunFailed> {
        let started = Instant::now();
        let recorder = match log {
            None => None,
            Some(path) => {
                let recorder = McapFile::create(path, sim.run_info(), sim.world().vehicles.len())
                    .and_then(|file| Recorder::new(file, sim.run_info(), options, sim.world()));
                match recorder {
                    Ok(r) => Some(r),
                    Err(e) => return Err(sim.failed_before_start(SimError::Observer(Box::new(e)))),
                }
            }
        };
        let mut session = Session {
            sim,
            recorder,
            started,
        };
        let Session { sim, recorder, .. } = &mut session;
        match sim.begin(recorder.as_mut().map(|r| r as &mut dyn Observer)) {
            Ok(()) => Ok(session),
            Err(e) => match session.end(Some(e)) {
                Err(failed) => Err(failed),
                Ok(_) => unreachable!("a run ended with an error fails"),
            },
        }
    }

    /// One physics step (deciding on decision ticks). After an error, call `end` with it.
    pub fn step(&mut self) -> Result<(), SimError> {
        let Session { sim, recorder, .. } = self;
        sim.step(recorder.as_mut().map(|r| r as &mut dyn Observer))
    }

    pub fn simulation(&self) -> &Simulation {
        &self.sim
    }

    /// The simulation, for what changes nothing it shows (`Simulation::next_observation`).
    pub fn simulation_mut(&mut self) -> &mut Simulation {
        &mut self.sim
    }

    /// End the run: completed when `error` is None (even before its duration), else failed
    /// with it. The log is finished either way; the error carries the summary until then.
    pub fn end(mut self, error: Option<SimError>) -> Result<Summary, RunFailed> {
        let wall_s = self.started.elapsed().as_secs_f64();
        let observer = self.recorder.as_mut().map(|r| r as &mut dyn Observer);
        self.sim.end(observer, error, wall_s)
    }
}
