//! The `laneplay` command line: run a scenario, list plugins, inspect a log, benchmark.
//! Exit codes: 0 ok, 1 simulation or input error, 2 usage error (clap's own).

mod bench;
mod plot;
mod report;
mod sweep;

use clap::{Parser, Subcommand};
use laneplay::record::{RecordOptions, Recorder};
use laneplay::scenario::Scenario;
use laneplay::sim::{SimOptions, Simulation, Summary};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "laneplay",
    version,
    about = "Co-simulation of driver-decision models on multi-lane highways"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scenario and write its MCAP log (the bundled demo when no scenario is given).
    Run {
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
        #[arg(long = "plugin", value_name = "NAME=PATH", value_parser = parse_plugin_override)]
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
    },
    /// List plugins (the bundled ones, or the given files) with ABI version, id and version.
    Plugins { paths: Vec<PathBuf> },
    /// Show a log's metadata, topics, message counts and duration.
    Inspect { log: PathBuf },
    /// Measure throughput: IDM traffic on a long 3-lane road, logging off and on.
    Bench {
        /// Vehicle counts.
        #[arg(long, value_delimiter = ',', default_values_t = [10usize, 100, 1000, 10000])]
        sizes: Vec<usize>,
        /// Simulated seconds per run.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Folder for the temporary logs (default: the system temp folder).
        #[arg(long)]
        dir: Option<PathBuf>,
        /// The plugin that drives every vehicle (a bundled name or a path).
        #[arg(long, default_value = "idm")]
        plugin: String,
    },
    /// Draw a log as the paper's Figures 7-10: lateral position, speed and I_col against time.
    Plot {
        /// Log written by `laneplay run`.
        log: PathBuf,
        /// Output figure; the format comes from the extension: .png or .svg.
        #[arg(short, long)]
        out: PathBuf,
        /// Only these vehicles (comma-separated ids). Default: every plugin-driven vehicle.
        #[arg(long, value_delimiter = ',', value_name = "IDS", conflicts_with = "all")]
        vehicles: Option<Vec<String>>,
        /// Draw the props as well as the plugin-driven vehicles.
        #[arg(long)]
        all: bool,
        /// Figure width, pixels.
        #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u32).range(400..=10000))]
        width: u32,
        /// Figure height, pixels.
        #[arg(long, default_value_t = 900, value_parser = clap::value_parser!(u32).range(400..=10000))]
        height: u32,
    },
    /// Run a sweep file: every case's scenario many times with drawn values, in parallel;
    /// writes runs.csv, runs.jsonl, summary.json, league.csv (and the [plot]) to --out.
    Sweep {
        /// Sweep file (TOML; see README, "Bulk runs").
        sweep: PathBuf,
        /// Runs per case (overrides the file's `runs`).
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
        runs: Option<u64>,
        /// Worker threads. Default: the machine's cores.
        #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
        jobs: Option<u64>,
        /// Output folder. Default: sweep-<name> (sweep-<name>-<K>of<N> with --shard).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Also write every run's log to <out>/logs/<case>-<run>.mcap.
        #[arg(long)]
        keep_logs: bool,
        /// Run only shard K of N (runs whose index i over (case, run) has i % N == K - 1);
        /// join the shards with `laneplay merge`.
        #[arg(long, value_name = "K/N", value_parser = |s: &str| s.parse::<sweep::Shard>())]
        shard: Option<sweep::Shard>,
    },
    /// Merge the outputs of `sweep --shard K/N` into the files of the whole sweep.
    Merge {
        /// Shard output folders (each has a shard.json).
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// Output folder.
        #[arg(long)]
        out: PathBuf,
    },
    /// Write docs/reproduction.md from the paper's sweeps (see scripts/reproduce.sh).
    Report {
        /// Output folder of `sweep scenarios/paper/montecarlo.toml`.
        #[arg(long)]
        montecarlo: PathBuf,
        /// Output folder of `sweep scenarios/paper/traffic-density6.toml`.
        #[arg(long)]
        traffic6: PathBuf,
        /// Output folder of `sweep scenarios/paper/traffic-density8.toml`.
        #[arg(long)]
        traffic8: PathBuf,
        /// The document to write.
        #[arg(short, long, default_value = "docs/reproduction.md")]
        out: PathBuf,
    },
    /// Compare two logs message by message per topic: the first divergence (time, step, topic,
    /// vehicle, field, both values), differing messages per topic. Exit 0 when they agree, 1 when not.
    Diff {
        a: PathBuf,
        b: PathBuf,
        /// Float fields within this absolute difference count as equal. Default: exact.
        #[arg(long, default_value_t = 0.0, value_parser = laneplay::replay::parse_tolerance)]
        tolerance: f64,
    },
    /// Re-run a log from its scenario attachment, seed, duration and plugins, and diff the new
    /// run against it. Exit 0 when identical, 1 with the first divergence otherwise.
    Replay {
        log: PathBuf,
        /// Map a plugin name used in the scenario to a shared library: NAME=PATH. Repeatable.
        #[arg(long = "plugin", value_name = "NAME=PATH", value_parser = parse_plugin_override)]
        plugins: Vec<(String, PathBuf)>,
        /// Float fields within this absolute difference count as equal. Default: exact.
        #[arg(long, default_value_t = 0.0, value_parser = laneplay::replay::parse_tolerance)]
        tolerance: f64,
        /// For a log recorded with --replay-agents: where its agent log is now (default: where
        /// the run was given it).
        #[arg(long, value_name = "LOG.mcap")]
        agents: Option<PathBuf>,
    },
}

fn parse_plugin_override(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((name, path)) if !name.is_empty() && !path.is_empty() => {
            Ok((name.to_string(), PathBuf::from(path)))
        }
        _ => Err(format!("expected NAME=PATH (e.g. idm=./libmy_idm.so), got `{s}`")),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match execute(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(message) => {
            eprintln!("error: {message}");
            ExitCode::from(1)
        }
    }
}

fn execute(command: Command) -> Result<(), String> {
    match command {
        Command::Run {
            scenario,
            out,
            no_log,
            seed,
            duration,
            plugins,
            summary_json,
            replay_agents,
            ego,
        } => {
            let notice = |n: String| eprintln!("notice: {n}");
            let agents = match &replay_agents {
                Some(path) => {
                    Some(laneplay::agents::AgentLog::read(path, &mut { notice }).map_err(|e| e.to_string())?)
                }
                None => None,
            };
            let scenario = match (&scenario, &agents) {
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
            if let Some(d) = duration
                && !(d.is_finite() && d > 0.0)
            {
                return Err(format!("--duration {d}: must be a positive number of seconds"));
            }
            let options = SimOptions {
                seed,
                duration_s: duration,
                plugin_overrides: plugins.into_iter().collect::<BTreeMap<_, _>>(),
            };
            let sim = match agents {
                None => Simulation::new(&scenario, &options),
                Some(log) => Simulation::with_replay_agents(&scenario, &options, log, &ego, notice),
            }
            .map_err(|e| e.to_string())?;
            let recorder = if no_log {
                None
            } else {
                Some(
                    Recorder::create(
                        &out,
                        &sim.run_info,
                        RecordOptions {
                            viewer_every: scenario.record.viewer_every,
                            icol_threshold: scenario.record.icol_log_threshold,
                        },
                        sim.world(),
                    )
                    .map_err(|e| e.to_string())?,
                )
            };
            let summary = sim.run(recorder).map_err(|e| e.to_string())?;
            print_summary(&summary);
            if let Some(path) = summary_json {
                let json = serde_json::to_string_pretty(&summary).map_err(|e| e.to_string())?;
                std::fs::write(&path, json + "\n")
                    .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
            }
            Ok(())
        }
        Command::Plugins { paths } => {
            let paths = if paths.is_empty() {
                bundled_plugins()
            } else {
                paths
            };
            if paths.is_empty() {
                return Err(format!(
                    "no bundled plugins found in {}\n  help: build them with `cargo build --release`",
                    laneplay::plugin::bundled_search_dirs()
                        .iter()
                        .map(|d| d.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ));
            }
            println!("{:<10} {:<5} {:<36} {:<9} path", "name", "abi", "id", "version");
            let mut failed = Vec::new();
            for p in paths {
                match laneplay::plugin::load(&p) {
                    Ok(l) => println!(
                        "{:<10} {:<5} {:<36} {:<9} {}",
                        bundled_name(&p).unwrap_or("-"),
                        format!("{}.{}", l.abi_major, l.abi_minor),
                        l.id,
                        l.version,
                        p.display()
                    ),
                    Err(e) => failed.push(e.to_string()),
                }
            }
            if failed.is_empty() {
                Ok(())
            } else {
                Err(failed.join("\n"))
            }
        }
        Command::Inspect { log } => {
            let o = laneplay::inspect::overview(&log).map_err(|e| e.to_string())?;
            print!("{}", o.render());
            Ok(())
        }
        Command::Bench {
            sizes,
            seconds,
            dir,
            plugin,
        } => {
            let dir = dir.unwrap_or_else(std::env::temp_dir);
            let mut rows = Vec::new();
            for n in sizes {
                eprintln!("bench: {n} {plugin} vehicles, {seconds} s ...");
                rows.push(bench::run_size(n, seconds, &plugin, &dir)?);
            }
            print!("{}", bench::render(&rows));
            Ok(())
        }
        Command::Plot {
            log,
            out,
            vehicles,
            all,
            width,
            height,
        } => {
            let options = plot::PlotOptions {
                vehicles,
                include_props: all,
                width,
                height,
            };
            let report = plot::plot(&log, &out, &options).map_err(|e| e.to_string())?;
            let drawn = match report.vehicles.len() {
                n if n <= 8 => report.vehicles.join(", "),
                n => format!("{n} vehicles, {} ...", report.vehicles[..4].join(", ")),
            };
            println!(
                "wrote {} ({}x{}): {drawn} ({} samples each{})",
                out.display(),
                width,
                height,
                report.samples,
                if report.decimated {
                    format!(", drawn as at most {} points", plot::MAX_POINTS)
                } else {
                    String::new()
                }
            );
            Ok(())
        }
        Command::Sweep {
            sweep,
            runs,
            jobs,
            out,
            keep_logs,
            shard,
        } => {
            let options = sweep::SweepOptions {
                runs,
                jobs: jobs.map(|j| j as usize),
                out,
                keep_logs,
                shard,
            };
            let report = sweep::sweep(&sweep, &options).map_err(|e| e.to_string())?;
            print!("{report}");
            Ok(())
        }
        Command::Merge { dirs, out } => {
            let report = sweep::merge(&dirs, &out).map_err(|e| e.to_string())?;
            print!("{report}");
            Ok(())
        }
        Command::Report {
            montecarlo,
            traffic6,
            traffic8,
            out,
        } => {
            report::write(
                &montecarlo,
                &traffic6,
                &traffic8,
                &out,
                "bash scripts/reproduce.sh",
            )
            .map_err(|e| e.to_string())?;
            println!("wrote {}", out.display());
            Ok(())
        }
        Command::Diff { a, b, tolerance } => {
            let report = laneplay::replay::diff_files(&a, &b, tolerance).map_err(|e| e.to_string())?;
            print!(
                "{}",
                report.render(&a.display().to_string(), &b.display().to_string())
            );
            if !report.agrees() {
                let _ = std::io::Write::flush(&mut std::io::stdout());
                std::process::exit(1);
            }
            Ok(())
        }
        Command::Replay {
            log,
            plugins,
            tolerance,
            agents,
        } => {
            let options = laneplay::replay::ReplayOptions {
                plugin_overrides: plugins.into_iter().collect(),
                tolerance,
                agents,
            };
            let outcome = laneplay::replay::replay(&log, &options, |n| eprintln!("notice: {n}"))
                .map_err(|e| e.to_string())?;
            println!(
                "replayed {} (scenario {}, seed {}, {} s)",
                log.display(),
                outcome.scenario,
                outcome.seed,
                outcome.duration_s
            );
            print!(
                "{}",
                outcome.report.render(&log.display().to_string(), "the replay")
            );
            if !outcome.report.agrees() {
                let _ = std::io::Write::flush(&mut std::io::stdout());
                std::process::exit(1);
            }
            Ok(())
        }
    }
}

fn bundled_name(p: &std::path::Path) -> Option<&str> {
    p.file_name()?
        .to_str()?
        .strip_prefix("liblaneplay_")?
        .strip_suffix(".so")
}

/// Every `liblaneplay_*.so` in the bundled search folders, first folder first.
fn bundled_plugins() -> Vec<PathBuf> {
    let mut found: BTreeMap<String, PathBuf> = BTreeMap::new();
    for dir in laneplay::plugin::bundled_search_dirs() {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        let mut paths: Vec<PathBuf> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
        paths.sort();
        for p in paths {
            if let Some(name) = bundled_name(&p) {
                found.entry(name.to_string()).or_insert(p);
            }
        }
    }
    found.into_values().collect()
}

fn print_summary(s: &Summary) {
    println!("scenario      {} (seed {})", s.scenario, s.seed);
    println!("vehicles      {}", s.vehicles);
    println!("steps         {} ({:.2} s simulated)", s.steps, s.simulated_s);
    println!("lane changes  {}", s.lane_changes.len());
    for lc in &s.lane_changes {
        let end = lc
            .t_end
            .map_or("(running at end)".to_string(), |t| format!("{t:.2} s"));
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
