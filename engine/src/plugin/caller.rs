//! The watchdog for plugins in this process: each instance lives on a thread of its own, which
//! creates it, makes every call and destroys it; the simulation hands it each batch and waits at
//! most `decide_timeout`. A plugin that never returns becomes a run error naming the plugin and
//! the step, the log is finished, and the stuck thread is left to end with the process.
//!
//! The batch's buffers are moved to the thread and back (no copies, no shared references), so a
//! call the simulation stopped waiting for cannot write into memory the simulation still uses.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender};
use std::thread::JoinHandle;
use std::time::Duration;

use laneplay_abi::ffi::{LpDecision, LpObservation};

use super::instance::{CreateParams, PluginInstance};
use super::load::LoadedPlugin;
use super::{CallError, TraceBuffer, Warning};

enum Job {
    Decide(Batch),
    Names(Vec<String>),
}

/// A batch on its way to the plugin's thread and back.
pub(super) struct Batch {
    pub step: u64,
    pub t_s: f64,
    pub want_traces: bool,
    pub observations: Vec<LpObservation>,
    pub decisions: Vec<LpDecision>,
    /// Swapped with the instance's own buffers after the call, so both keep their capacity.
    pub traces: TraceBuffer,
    pub warnings: Vec<Warning>,
    pub result: Result<(), CallError>,
}

/// An instance on its own thread.
pub(super) struct Caller {
    jobs: Option<SyncSender<Job>>,
    done: Receiver<Batch>,
    thread: Option<JoinHandle<()>>,
    timeout: Duration,
    /// A call timed out: the thread is stuck in the plugin and is never joined.
    stuck: bool,
}

impl Caller {
    /// Start the thread and create the instance on it; waits at most `timeout` for create.
    pub(super) fn spawn(
        plugin: &'static LoadedPlugin,
        config_json: &str,
        params: CreateParams,
        memory_limit_mb: Option<u64>,
        timeout: Duration,
    ) -> Result<Caller, CallError> {
        let (jobs, job_rx) = mpsc::sync_channel::<Job>(1);
        let (done_tx, done) = mpsc::sync_channel::<Batch>(1);
        let (created_tx, created) = mpsc::sync_channel::<Result<(), String>>(1);
        let config = config_json.to_string();
        let thread = std::thread::Builder::new()
            .name(format!("plugin {}", plugin.meta.id))
            .spawn(move || {
                let mut instance = match PluginInstance::create(plugin, &config, params, memory_limit_mb) {
                    Ok(i) => {
                        let _ = created_tx.send(Ok(()));
                        i
                    }
                    Err(e) => {
                        let _ = created_tx.send(Err(e));
                        return;
                    }
                };
                while let Ok(job) = job_rx.recv() {
                    match job {
                        Job::Names(names) => instance.set_vehicle_names(&names),
                        Job::Decide(mut b) => {
                            b.result = instance.decide(
                                b.step,
                                b.t_s,
                                &b.observations,
                                &mut b.decisions,
                                b.want_traces,
                            );
                            instance.swap_outputs(&mut b.traces, &mut b.warnings);
                            if done_tx.send(b).is_err() {
                                break;
                            }
                        }
                    }
                }
            })
            .map_err(|e| CallError::Host(format!("cannot start the plugin's thread: {e}")))?;
        let mut caller = Caller {
            jobs: Some(jobs),
            done,
            thread: Some(thread),
            timeout,
            stuck: false,
        };
        match created.recv_timeout(timeout) {
            Ok(Ok(())) => Ok(caller),
            Ok(Err(message)) => Err(CallError::Status(message)),
            Err(RecvTimeoutError::Timeout) => {
                caller.stuck = true;
                Err(CallError::Timeout {
                    seconds: timeout.as_secs_f64(),
                })
            }
            Err(RecvTimeoutError::Disconnected) => {
                Err(CallError::Host("the plugin's thread ended during create".into()))
            }
        }
    }

    /// Hand a batch to the plugin and wait for it, at most the timeout. On a timeout the batch's
    /// buffers stay with the stuck call.
    pub(super) fn decide(&mut self, batch: Batch) -> Result<Batch, CallError> {
        let timeout = CallError::Timeout {
            seconds: self.timeout.as_secs_f64(),
        };
        if self.stuck {
            return Err(timeout);
        }
        let jobs = self
            .jobs
            .as_ref()
            .ok_or_else(|| CallError::Host("the plugin's thread is gone".into()))?;
        jobs.send(Job::Decide(batch))
            .map_err(|_| CallError::Host("the plugin's thread is gone".into()))?;
        match self.done.recv_timeout(self.timeout) {
            Ok(b) => Ok(b),
            Err(RecvTimeoutError::Timeout) => {
                self.stuck = true;
                Err(timeout)
            }
            Err(RecvTimeoutError::Disconnected) => Err(CallError::Host("the plugin's thread ended".into())),
        }
    }

    pub(super) fn set_vehicle_names(&mut self, names: Vec<String>) {
        if let (false, Some(jobs)) = (self.stuck, &self.jobs) {
            let _ = jobs.send(Job::Names(names));
        }
    }
}

impl Drop for Caller {
    fn drop(&mut self) {
        // Closing the queue ends the thread's loop; it destroys the instance and returns.
        drop(self.jobs.take());
        if let Some(t) = self.thread.take()
            && !self.stuck
        {
            let _ = t.join();
        }
    }
}
