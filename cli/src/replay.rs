//! `laneplay replay LOG`: the log re-run from what it carries and compared message by message.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use laneplay::replay::{ReplayOptions, replay};

use crate::args::{Outcome, plugin_override, tolerance};

#[derive(Args)]
pub struct ReplayArgs {
    log: PathBuf,
    /// Map a plugin name used in the scenario to a shared library: NAME=PATH. Repeatable.
    #[arg(long = "plugin", value_name = "NAME=PATH", value_parser = plugin_override)]
    plugins: Vec<(String, PathBuf)>,
    /// Float fields within this absolute difference count as equal. Default: exact.
    #[arg(long, default_value_t = 0.0, value_parser = tolerance)]
    tolerance: f64,
    /// For a log recorded with --replay-agents: where its agent log is now (default: where
    /// the run was given it).
    #[arg(long, value_name = "LOG.mcap")]
    agents: Option<PathBuf>,
    /// Threads for the re-run's stages (default: one per core); any count gives the same run.
    #[arg(long, value_name = "N", value_parser = crate::args::threads)]
    threads: Option<usize>,
}

pub fn execute(args: ReplayArgs) -> Outcome {
    let log = &args.log;
    let (plugin_overrides, agents) = (args.plugins.into_iter().collect(), args.agents);
    let outcome = crate::args::on_threads(args.threads, |threads| {
        let options = ReplayOptions {
            plugin_overrides,
            tolerance: args.tolerance,
            agents,
            threads,
        };
        replay(log, &options, |n| eprintln!("notice: {n}")).map_err(|e| e.to_string())
    })?;
    outln!(
        "replayed {} (scenario {}, seed {}, {} s)",
        log.display(),
        outcome.scenario,
        outcome.seed,
        outcome.duration_s
    );
    out!(
        "{}",
        outcome.report.render(&log.display().to_string(), "the replay")
    );
    Ok(if outcome.report.agrees() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
