//! `laneplay run`: a scenario (the bundled demo by default) run to the end, its log written,
//! its summary printed (and written as JSON with `--summary-json`). With `--replay-agents` the
//! egos drive among the vehicles of a recorded log.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, AtomicUsize};

use clap::Args;
use laneplay::live::{self, LiveOptions, LiveServer, Speed};
use laneplay::log::{tracks, write};
use laneplay::scenario::Scenario;
use laneplay::sim::work::Work;
use laneplay::sim::{RunFailed, SimError, SimOptions, Simulation, Summary};

use crate::args::{self, plugin_override};
use crate::progress;

/// A run expected to take longer than this (wall seconds) shows its progress on stderr.
const PROGRESS_AFTER_S: f64 = 10.0;

#[derive(Args)]
pub struct RunArgs {
    /// Scenario file (TOML). Default: the bundled demo (the paper's unit-test layout, IDM drivers).
    scenario: Option<PathBuf>,
    /// Output log.
    #[arg(short, long, default_value = "laneplay.mcap")]
    out: PathBuf,
    /// Do not write a log.
    #[arg(long, conflicts_with = "out")]
    no_log: bool,
    /// Run seed (overrides the scenario's).
    #[arg(long)]
    seed: Option<u64>,
    /// Simulated seconds (overrides the scenario's).
    #[arg(long, value_parser = args::duration)]
    duration: Option<f64>,
    /// Run even when the run is far beyond the ordinary (more than 2e8 vehicle-steps: the
    /// estimate of its time, log size and memory is printed first, and it shows progress).
    #[arg(long)]
    allow_large: bool,
    /// Map a plugin name used in the scenario to a shared library: NAME=PATH. Repeatable.
    #[arg(long = "plugin", value_name = "NAME=PATH", value_parser = plugin_override)]
    plugins: Vec<(String, PathBuf)>,
    /// Also write the summary as JSON.
    #[arg(long, value_name = "FILE")]
    summary_json: Option<PathBuf>,
    /// Log-replay agents: every vehicle but the --ego ones follows its trajectory in this
    /// log exactly. Without a scenario, the log's own scenario is run; the seed defaults to
    /// the log's and the run ends where the log ends.
    #[arg(long, value_name = "LOG.mcap", requires = "ego")]
    replay_agents: Option<PathBuf>,
    /// The vehicles the plugins drive in a --replay-agents run.
    #[arg(
        long,
        value_name = "ID[,ID...]",
        value_delimiter = ',',
        requires = "replay_agents"
    )]
    ego: Vec<String>,
    /// Run every plugin in a process of its own (as `isolation = "process"` in its
    /// [plugins.NAME] table): a crash, abort, exit or hang becomes an error and the log is kept.
    #[arg(long)]
    isolate: bool,
    /// Longest a plugin call may take, seconds, for every plugin (0: wait forever). Default:
    /// each plugin's `decide_timeout`, else 30.
    #[arg(long, value_name = "SECONDS", value_parser = args::seconds)]
    decide_timeout: Option<f64>,
    /// Threads for the run's stages (default: one per core). Any count gives the same run and
    /// a byte-identical log; 1 runs every stage on one thread.
    #[arg(long, value_name = "N", value_parser = args::threads)]
    threads: Option<usize>,
    /// Serve the run as it happens over the Foxglove WebSocket protocol (docs/live.md), the log
    /// written as usual: connect Foxglove to ws://ADDR. ADDR: HOST:PORT or a port; default
    /// 127.0.0.1:8765. Give the scenario before --live, or the address after it.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = live::DEFAULT_ADDRESS)]
    live: Option<String>,
    /// Pace of a --live run: a factor of real time (0.5, 1, 10) or max. Default: 1 (real time).
    #[arg(long, value_name = "X|max", value_parser = args::speed, requires = "live")]
    speed: Option<Speed>,
    /// Start a --live run paused, so a viewer can connect first: it goes on when a viewer calls
    /// /laneplay/resume or /laneplay/step.
    #[arg(long, requires = "live")]
    paused: bool,
}

pub fn execute(args: RunArgs) -> args::Outcome {
    let log = (!args.no_log).then(|| args.out.clone());
    if let Some(message) = clashing_paths(&args, log.as_deref()) {
        eprintln!("error: {message}");
        return Ok(ExitCode::from(2));
    }
    // An earlier run's outputs at these paths must not be taken for this run's: they are
    // replaced by this run's, whatever its outcome, or removed if it cannot write them.
    for stale in log.iter().chain(args.summary_json.iter()) {
        match std::fs::remove_file(stale) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(format!("cannot replace {}: {e}", stale.display()));
            }
            _ => {}
        }
    }
    let summary_json = args.summary_json.clone();
    if let Some(path) = &summary_json {
        laneplay::plugin::summary_on_crash(path);
    }
    if let Some(path) = summary_json.clone() {
        // A plugin call that hangs in process ends the process from the watchdog's thread; the
        // run's figures are with its stuck thread, so the summary says how it ended and why.
        laneplay::plugin::watchdog::on_any_hang(Arc::new(move |reason: &str| {
            let json = serde_json::json!({ "outcome": "failed", "reason": reason });
            if let Ok(text) = serde_json::to_string_pretty(&json) {
                let _ = std::fs::write(&path, text + "\n");
            }
        }));
    }
    let threads = args.threads;
    let simulated = args::on_threads(threads, |t| Ok(simulate(args, log.as_deref(), t)))
        .unwrap_or_else(|e| Err(Stopped::Before(e)));
    let (result, code) = match simulated {
        Ok(summary) => (Ok(summary), ExitCode::SUCCESS),
        Err(Stopped::Before(message)) => (Err((message, None)), ExitCode::FAILURE),
        Err(Stopped::Usage(message)) => (Err((message, None)), ExitCode::from(2)),
        Err(Stopped::During(failed)) => {
            let code = match &*failed.error {
                // 128 + the signal, as a shell reports a process the signal ended (130 for
                // SIGINT, 143 for SIGTERM); the log was finished first.
                SimError::Interrupted { signal, .. } => ExitCode::from(128u8.saturating_add(*signal as u8)),
                _ => ExitCode::FAILURE,
            };
            (Err((failed.error.to_string(), Some(*failed.summary))), code)
        }
    };
    let summary = match &result {
        Ok(s) | Err((_, Some(s))) => Some(s),
        Err((_, None)) => None,
    };
    if let Some(s) = summary {
        print_summary(s);
        for w in &s.warnings {
            eprintln!("warning: {w}");
        }
    }
    if let Some(path) = &summary_json {
        let text = match (summary, &result) {
            (Some(s), _) => serde_json::to_string_pretty(s),
            (None, Err((message, _))) => {
                serde_json::to_string_pretty(&serde_json::json!({ "outcome": "failed", "reason": message }))
            }
            (None, Ok(_)) => unreachable!("a run that completed has a summary"),
        }
        .map_err(|e| e.to_string())?;
        laneplay::files::write_atomic(path, (text + "\n").as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    match result {
        Ok(_) => Ok(code),
        Err((message, summary)) => {
            eprintln!("error: {message}");
            if let Some(log) = summary.as_ref().and_then(|s| s.log.as_ref()) {
                eprintln!(
                    "  the log of the run until then is {} (its laneplay.outcome metadata says how it ended)",
                    log.display()
                );
            }
            Ok(code)
        }
    }
}

/// An output on the path of an input, or two outputs on one path: the run would destroy what
/// it reads, or one output the other. A usage error, found before anything is touched.
fn clashing_paths(args: &RunArgs, log: Option<&Path>) -> Option<String> {
    let inputs: Vec<(&str, &Path)> = [
        ("the scenario", args.scenario.as_deref()),
        ("the --replay-agents log", args.replay_agents.as_deref()),
    ]
    .into_iter()
    .filter_map(|(what, p)| p.map(|p| (what, p)))
    .collect();
    let outputs: Vec<(&str, &Path)> = [("-o", log), ("--summary-json", args.summary_json.as_deref())]
        .into_iter()
        .filter_map(|(what, p)| p.map(|p| (what, p)))
        .collect();
    laneplay::files::clash(&inputs, &outputs)
}

/// Why `simulate` stopped: before a simulation existed (bad input, or a usage error), or
/// during the run.
enum Stopped {
    Before(String),
    Usage(String),
    During(RunFailed),
}

fn simulate(args: RunArgs, log: Option<&Path>, threads: laneplay::sim::Threads) -> Result<Summary, Stopped> {
    let before = |e: String| Stopped::Before(e);
    let mut notice = |n: String| eprintln!("notice: {n}");
    let agents = match &args.replay_agents {
        Some(path) => Some(tracks::read(path, &mut notice).map_err(|e| before(e.to_string()))?),
        None => None,
    };
    let scenario = match (&args.scenario, &agents) {
        (Some(path), _) => Scenario::from_file(path).map_err(|e| before(e.to_string()))?,
        (None, Some(log)) => {
            let Some((name, text)) = &log.scenario else {
                return Err(before(format!(
                    "{} has no scenario attachment\n  help: name the scenario to run: laneplay run SCENARIO --replay-agents ...",
                    log.path.display()
                )));
            };
            Scenario::from_str(text, None).map_err(|e| {
                before(
                    e.with_file(format!("{} (attachment {name})", log.path.display()))
                        .to_string(),
                )
            })?
        }
        (None, None) => Scenario::from_str(laneplay::DEMO_SCENARIO, None)
            .map_err(|e| before(e.with_file("<bundled demo.toml>").to_string()))?,
    };
    if let Some(d) = args.duration
        && d < scenario.physics_dt_s
    {
        return Err(Stopped::Usage(format!(
            "--duration {d}: shorter than one physics step of the scenario ({} s), so the run would not take a step\n  help: give at least --duration {}",
            scenario.physics_dt_s, scenario.physics_dt_s
        )));
    }
    let duration_s = args.duration.unwrap_or(scenario.duration_s);
    let work = Work::of(&scenario, duration_s);
    let progress = Arc::new(AtomicU64::new(0));
    let stop = args::stop_on_signals().map_err(before)?;
    let live = match &args.live {
        None => None,
        Some(address) => start_live(address, &args, &scenario, &stop)?,
    };
    let options = SimOptions {
        seed: args.seed,
        duration_s: args.duration,
        plugin_overrides: args.plugins.into_iter().collect::<BTreeMap<_, _>>(),
        stop: Some(stop),
        isolate: args.isolate,
        decide_timeout_s: args.decide_timeout,
        allow_large: args.allow_large,
        progress: Some(Arc::clone(&progress)),
        threads,
    };
    // After the signal handlers are in place: a caller that reacts to this line with SIGINT
    // (the tests do) must find them.
    if !work.is_ordinary() && args.allow_large {
        eprintln!("notice: a large run: {}", work.describe(log.is_some()));
    }
    let sim = match agents {
        None => Simulation::new(&scenario, &options),
        Some(log) => Simulation::with_replay_agents(&scenario, &options, log, &args.ego, notice),
    }
    .map_err(|e| before(e.to_string()))?;
    let shown = (work.seconds(log.is_some()) >= PROGRESS_AFTER_S)
        .then(|| progress::Shown::start(progress, work.steps as u64, scenario.physics_dt_s));
    let record = write::RecordOptions::of(&scenario);
    let result = match &live {
        None => write::run(sim, record, log),
        Some(server) => live::sink::run(sim, record, log, Arc::clone(server)),
    }
    .map_err(Stopped::During);
    if let Some(shown) = shown {
        shown.finish();
    }
    if let Some(server) = live {
        linger(&server, log);
    }
    result
}

/// After a live run: its last state stays served while viewers are connected (until they leave,
/// or Ctrl-C), so the person watching sees how it ended; with nobody connected laneplay ends.
fn linger(server: &LiveServer, log: Option<&Path>) {
    if server.clients() == 0 {
        return;
    }
    let log = log.map_or(String::new(), |l| format!(" (log: {})", l.display()));
    eprintln!(
        "live: the run has ended{log}; its last state stays served until the viewers disconnect or Ctrl-C"
    );
    while server.clients() > 0 && !server.control().stopping() {
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
}

/// The live server of `--live ADDR`, serving before the run starts. An address that is not one
/// is a usage error; one that cannot be bound (a port in use) is said, and the run goes on
/// without the live view, its log written as ever.
fn start_live(
    address: &str,
    args: &RunArgs,
    scenario: &Scenario,
    stop: &Arc<AtomicUsize>,
) -> Result<Option<Arc<LiveServer>>, Stopped> {
    let speed = args.speed.unwrap_or(Speed::Times(1.0));
    let server = LiveServer::start(LiveOptions {
        address: address.to_string(),
        speed,
        decision_period_s: scenario.decision_period_s,
        stop: Some(Arc::clone(stop)),
        name: format!("laneplay run {}", scenario.name),
    });
    match server {
        Ok(server) => {
            let server = Arc::new(server);
            if args.paused {
                server.control().pause();
            }
            eprintln!(
                "live: serving at {} ({}{}); Foxglove: Open connection > Foxglove WebSocket > {}",
                server.url(),
                speed.describe(),
                if args.paused {
                    ", paused until /laneplay/resume"
                } else {
                    ""
                },
                server.url()
            );
            let scenario_arg = args
                .scenario
                .as_ref()
                .map_or(String::new(), |p| format!(" {}", p.display()));
            eprintln!(
                "live: the layout that fits this run: laneplay layout{scenario_arg} -o layout.json, then Layouts > Import from file"
            );
            Ok(Some(server))
        }
        Err(e @ live::LiveError::Address { .. }) => {
            let looks_like_file = address.ends_with(".toml") || Path::new(address).exists();
            let help = if looks_like_file {
                format!(
                    "\n  help: {address} looks like the scenario: give it before --live (laneplay run {address} --live)"
                )
            } else {
                String::new()
            };
            Err(Stopped::Usage(format!("{e}{help}")))
        }
        Err(e) => {
            eprintln!("warning: {e}\n  the run goes on without the live view; its log is written as usual");
            Ok(None)
        }
    }
}

fn print_summary(s: &Summary) {
    outln!("scenario      {} (seed {})", s.scenario, s.seed);
    if let Some(reason) = &s.reason {
        outln!("outcome       {} ({reason})", s.outcome.as_str());
    }
    outln!("vehicles      {}", s.vehicles);
    outln!("steps         {} ({:.2} s simulated)", s.steps, s.simulated_s);
    outln!("lane changes  {}", s.lane_changes.len());
    for lc in &s.lane_changes {
        let end = match lc.t_end {
            None => "(running at end)".to_string(),
            Some(t) if lc.aborted => format!("{t:.2} s given up"),
            Some(t) => format!("{t:.2} s"),
        };
        outln!(
            "  {:<8} {} -> {}  {:.2} s .. {end}",
            lc.vehicle,
            lc.from,
            lc.to,
            lc.t_start
        );
    }
    outln!("crashes       {}", s.crashes);
    outln!("near crashes  {}", s.near_crashes);
    outln!("peak I_col    {:.4}", s.max_icol);
    outln!("wall time     {:.3} s", s.wall_time_s);
    outln!("throughput    {:.3e} vehicle-steps/s", s.vehicle_steps_per_s);
    if let Some(mb) = s.peak_rss_mb {
        outln!("peak memory   {mb:.1} MB");
    }
    if !s.plugins.is_empty() {
        outln!(
            "league        plugin                      vehicles  crashes/MVMT  near/MVMT  mean m/s  lane ch/km  min TTC s  RMS jerk"
        );
        for p in &s.plugins {
            outln!(
                "              {:<27} {:>8}  {:>12.0}  {:>9.0}  {:>8.2}  {:>10.3}  {:>9}  {:>8.3}",
                p.plugin,
                p.vehicles,
                p.crashes_per_mvmt,
                p.near_crashes_per_mvmt,
                p.mean_speed_mps,
                p.lane_changes_per_km,
                p.min_ttc_s.map_or("-".to_string(), |t| format!("{t:.2}")),
                p.rms_jerk_mps3
            );
        }
    }
    if let Some(log) = &s.log {
        outln!("log           {}", log.display());
    }
}
