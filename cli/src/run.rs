//! `laneplay run`: a scenario (the bundled demo by default) run to the end, its log written,
//! its summary printed (and written as JSON with `--summary-json`). With `--replay-agents` the
//! egos drive among the vehicles of a recorded log.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use laneplay::log::{tracks, write};
use laneplay::scenario::Scenario;
use laneplay::sim::{SimOptions, Simulation, Summary};

use crate::args::{Outcome, plugin_override};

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
    #[arg(long)]
    duration: Option<f64>,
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
}

pub fn execute(args: RunArgs) -> Outcome {
    let mut notice = |n: String| eprintln!("notice: {n}");
    let agents = match &args.replay_agents {
        Some(path) => Some(tracks::read(path, &mut notice).map_err(|e| e.to_string())?),
        None => None,
    };
    let scenario = match (&args.scenario, &agents) {
        (Some(path), _) => Scenario::from_file(path).map_err(|e| e.to_string())?,
        (None, Some(log)) => {
            let Some((name, text)) = &log.scenario else {
                return Err(format!(
                    "{} has no scenario attachment\n  help: name the scenario to run: laneplay run SCENARIO --replay-agents ...",
                    log.path.display()
                ));
            };
            Scenario::from_str(text, None).map_err(|e| {
                e.with_file(format!("{} (attachment {name})", log.path.display()))
                    .to_string()
            })?
        }
        (None, None) => Scenario::from_str(laneplay::DEMO_SCENARIO, None)
            .map_err(|e| e.with_file("<bundled demo.toml>").to_string())?,
    };
    if let Some(d) = args.duration
        && !(d.is_finite() && d > 0.0)
    {
        return Err(format!("--duration {d}: must be a positive number of seconds"));
    }
    let options = SimOptions {
        seed: args.seed,
        duration_s: args.duration,
        plugin_overrides: args.plugins.into_iter().collect::<BTreeMap<_, _>>(),
    };
    let sim = match agents {
        None => Simulation::new(&scenario, &options),
        Some(log) => Simulation::with_replay_agents(&scenario, &options, log, &args.ego, notice),
    }
    .map_err(|e| e.to_string())?;
    let log = (!args.no_log).then_some(args.out.as_path());
    let summary = write::run(sim, write::RecordOptions::of(&scenario), log).map_err(|e| e.to_string())?;
    print_summary(&summary);
    if let Some(path) = args.summary_json {
        let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
        std::fs::write(&path, json + "\n").map_err(|e| format!("cannot write {}: {e}", path.display()))?;
    }
    Ok(ExitCode::SUCCESS)
}

fn print_summary(s: &Summary) {
    println!("scenario      {} (seed {})", s.scenario, s.seed);
    println!("vehicles      {}", s.vehicles);
    println!("steps         {} ({:.2} s simulated)", s.steps, s.simulated_s);
    println!("lane changes  {}", s.lane_changes.len());
    for lc in &s.lane_changes {
        let end = match lc.t_end {
            None => "(running at end)".to_string(),
            Some(t) if lc.aborted => format!("{t:.2} s given up"),
            Some(t) => format!("{t:.2} s"),
        };
        println!(
            "  {:<8} {} -> {}  {:.2} s .. {end}",
            lc.vehicle, lc.from, lc.to, lc.t_start
        );
    }
    println!("crashes       {}", s.crashes);
    println!("near crashes  {}", s.near_crashes);
    println!("peak I_col    {:.4}", s.max_icol);
    println!("wall time     {:.3} s", s.wall_time_s);
    println!("throughput    {:.3e} vehicle-steps/s", s.vehicle_steps_per_s);
    if let Some(mb) = s.peak_rss_mb {
        println!("peak memory   {mb:.1} MB");
    }
    if !s.plugins.is_empty() {
        println!(
            "league        plugin                      vehicles  crashes/MVMT  near/MVMT  mean m/s  lane ch/km  min TTC s  RMS jerk"
        );
        for p in &s.plugins {
            println!(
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
        println!("log           {}", log.display());
    }
}
