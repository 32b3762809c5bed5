//! `laneplay bench`: throughput of the whole step pipeline on a long 3-lane road of IDM (or
//! `--plugin`) drivers, with logging off and with every step logged, with logging off and the
//! plugin in a process of its own (`--isolate`), and of `laneplay replay` of the logged run. A benchmark, not a test: it prints figures (vehicle-steps
//! per second, log MB per second, replay speed as a ratio to the run) for docs/performance.md, and asserts
//! nothing.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use clap::Args;
use laneplay::log::write::{self, RecordOptions};
use laneplay::scenario::{Scenario, generated};
use laneplay::sim::{RunFailed, SimError, SimOptions, Simulation, Threads};

use crate::args::Outcome;

#[derive(Args)]
pub struct BenchArgs {
    /// Vehicle counts.
    #[arg(long, value_delimiter = ',', default_values_t = [10usize, 100, 1000, 10000], value_parser = vehicles)]
    sizes: Vec<usize>,
    /// Simulated seconds per run.
    #[arg(long, default_value_t = 10.0, value_parser = crate::args::duration)]
    seconds: f64,
    /// Folder for the temporary logs (default: the system temp folder).
    #[arg(long)]
    dir: Option<PathBuf>,
    /// The plugin that drives every vehicle (a bundled name or a path).
    #[arg(long, default_value = "idm")]
    plugin: String,
    /// The plugin's config for every vehicle, as the inside of a TOML inline table, e.g.
    /// `--plugin onnx --config 'model = "bc"'`.
    #[arg(long, value_name = "TOML")]
    config: Option<String>,
    /// Seconds a plugin call may take (default 30: each instance on its watchdog thread; 0:
    /// called on the simulation's thread, no watchdog), to measure what the watchdog costs.
    #[arg(long, value_name = "SECONDS", value_parser = crate::args::seconds)]
    decide_timeout: Option<f64>,
    /// Threads for each run's stages (default: one per core), as `laneplay run --threads`.
    #[arg(long, value_name = "N", value_parser = crate::args::threads)]
    threads: Option<usize>,
}

/// `--sizes`: vehicle counts from 1 to 100 000 (the highway is 50 m a vehicle per lane).
fn vehicles(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=100_000).contains(&n) => Ok(n),
        _ => Err(format!("expected a vehicle count from 1 to 100000, got `{s}`")),
    }
}

pub fn execute(args: BenchArgs) -> Outcome {
    let dir = args.dir.unwrap_or_else(std::env::temp_dir);
    let threads = args.threads;
    let rows = crate::args::on_threads(threads, |threads| {
        let mut rows = Vec::new();
        for &n in &args.sizes {
            eprintln!("bench: {n} {} vehicles, {} s ...", args.plugin, args.seconds);
            let size = Size {
                n,
                seconds: args.seconds,
                plugin: &args.plugin,
                config: args.config.as_deref(),
                decide_timeout_s: args.decide_timeout,
                threads,
            };
            rows.push(run_size(&size, &dir)?);
        }
        Ok(rows)
    })?;
    out!("{}", render(&rows));
    Ok(ExitCode::SUCCESS)
}

/// One row of the bench: its road and how it runs.
struct Size<'a> {
    n: usize,
    seconds: f64,
    plugin: &'a str,
    config: Option<&'a str>,
    decide_timeout_s: Option<f64>,
    threads: Threads,
}

#[derive(Debug, Clone)]
struct BenchRow {
    vehicles: usize,
    steps: u64,
    off_vsps: f64,
    /// Logging off, the plugin isolated in its own process.
    isolated_vsps: f64,
    on_vsps: f64,
    log_mb: f64,
    log_mb_per_s: f64,
    /// Vehicle-steps per second of `laneplay replay` of the logged run (read the log, load the
    /// plugins, re-run, compare).
    replay_vsps: f64,
    /// Wall time of the logged run (plugin loading included) over that of its replay: above 1,
    /// replay is the faster.
    replay_speedup: f64,
}

/// Run one size with logging off and on; the log goes to `dir` and is deleted afterwards.
fn run_size(size: &Size<'_>, dir: &Path) -> Result<BenchRow, String> {
    let Size {
        n,
        seconds,
        plugin,
        config,
        decide_timeout_s,
        threads,
    } = *size;
    let text = generated::highway_with(n, seconds, plugin, config);
    let scenario = Scenario::from_str(&text, None).map_err(|e| e.to_string())?;
    let opts = SimOptions {
        decide_timeout_s,
        threads,
        ..Default::default()
    };
    let e = |e: SimError| e.to_string();
    let failed = |e: RunFailed| e.to_string();
    let off = Simulation::new(&scenario, &opts)
        .map_err(e)?
        .run(None)
        .map_err(failed)?;
    let isolate = SimOptions {
        isolate: true,
        threads,
        ..Default::default()
    };
    let isolated = Simulation::new(&scenario, &isolate)
        .map_err(e)?
        .run(None)
        .map_err(failed)?;
    let path = dir.join(format!("bench-{n}.mcap"));
    let loading = Instant::now();
    let sim = Simulation::new(&scenario, &opts).map_err(e)?;
    let started = Instant::now();
    let on = write::run(sim, RecordOptions::of(&scenario), Some(&path)).map_err(failed)?;
    let wall = started.elapsed().as_secs_f64();
    // What `laneplay run` costs, loading the plugins included, as replay's time includes them.
    let run_wall = loading.elapsed().as_secs_f64();
    let bytes = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0) as f64;
    let started = Instant::now();
    let replayed = laneplay::replay::replay(
        &path,
        &laneplay::replay::ReplayOptions {
            threads,
            ..Default::default()
        },
        |_| {},
    );
    let replay_wall = started.elapsed().as_secs_f64();
    let _ = std::fs::remove_file(&path);
    let replayed = replayed.map_err(|e| e.to_string())?;
    if !replayed.report.agrees() {
        return Err(format!(
            "bench: the replay of the {n}-vehicle log diverged:\n{}",
            replayed.report.render("the logged run", "the replay")
        ));
    }
    let vehicle_steps = on.steps as f64 * n as f64;
    Ok(BenchRow {
        vehicles: n,
        steps: on.steps,
        off_vsps: off.vehicle_steps_per_s,
        isolated_vsps: isolated.vehicle_steps_per_s,
        on_vsps: vehicle_steps / wall,
        log_mb: bytes / 1e6,
        log_mb_per_s: bytes / 1e6 / wall,
        replay_vsps: vehicle_steps / replay_wall,
        replay_speedup: run_wall / replay_wall,
    })
}

fn render(rows: &[BenchRow]) -> String {
    let mut s = String::from(
        "vehicles  steps  logging off (veh-steps/s)  isolated, off (veh-steps/s)  isolated/in process  logging on (veh-steps/s)  on/off  log MB  log MB/s  replay (veh-steps/s)  run/replay time\n",
    );
    for r in rows {
        let _ = writeln!(
            s,
            "{:>8}  {:>5}  {:>25.3e}  {:>28.3e}  {:>19.2}  {:>24.3e}  {:>6.2}  {:>6.1}  {:>8.1}  {:>20.3e}  {:>15.2}",
            r.vehicles,
            r.steps,
            r.off_vsps,
            r.isolated_vsps,
            r.isolated_vsps / r.off_vsps,
            r.on_vsps,
            r.on_vsps / r.off_vsps,
            r.log_mb,
            r.log_mb_per_s,
            r.replay_vsps,
            r.replay_speedup
        );
    }
    s
}
