//! `laneplay view`: serve a recorded log over the Foxglove WebSocket protocol as `run --live`
//! serves a run (the same server, pace and controls), so a log on a remote machine can be
//! watched without copying it. At the log's end the last state stays served until Ctrl-C.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::Duration;

use clap::Args;
use laneplay::live::{self, LiveOptions, LiveServer, Speed};
use laneplay::log::format::{self, metadata};
use laneplay::log::read::LogFile;

use crate::args::{self, Outcome};

#[derive(Args)]
pub struct ViewArgs {
    /// The log to serve.
    log: PathBuf,
    /// Where to listen: HOST:PORT or a port (0: any free port).
    #[arg(default_value = live::DEFAULT_ADDRESS)]
    address: String,
    /// Pace: a factor of real time (0.5, 1, 10) or max.
    #[arg(long, value_name = "X|max", default_value = "1", value_parser = args::speed)]
    speed: Speed,
    /// Start paused: nothing is shown until a viewer calls /laneplay/resume or /laneplay/step.
    #[arg(long)]
    paused: bool,
    /// End when the log has been shown and the viewers have disconnected, instead of serving
    /// its last state until Ctrl-C.
    #[arg(long)]
    once: bool,
}

pub fn execute(args: ViewArgs) -> Outcome {
    let log = LogFile::open(&args.log).map_err(|e| e.to_string())?;
    let decision_period_s = log
        .summary()
        .metadata
        .get(metadata::RUN)
        .and_then(|r| format::metadata_number::<f64>(r, metadata::run::DECISION_PERIOD_S, &args.log).ok())
        .unwrap_or(0.1);
    let stop = args::stop_on_signals()?;
    let server = LiveServer::start(LiveOptions {
        address: args.address.clone(),
        speed: args.speed,
        decision_period_s,
        stop: Some(Arc::clone(&stop)),
        name: format!("laneplay view {}", args.log.display()),
    });
    let server = match server {
        Ok(s) => s,
        Err(e @ live::LiveError::Address { .. }) => return Ok(args::usage(e)),
        Err(e) => return Err(e.to_string()),
    };
    if args.paused {
        server.control().pause();
    }
    eprintln!(
        "view: serving {} at {} ({}{}); Foxglove: Open connection > Foxglove WebSocket > {}",
        args.log.display(),
        server.url(),
        args.speed.describe(),
        if args.paused { ", paused" } else { "" },
        server.url()
    );
    let played = live::play::play(&log, &server, Some(&stop)).map_err(|e| e.to_string())?;
    eprintln!(
        "view: {} messages shown, to {:.2} s{}",
        played.messages,
        played.last_ns as f64 * 1e-9,
        if played.stopped { " (stopped)" } else { "" }
    );
    if !played.stopped {
        let until = if args.once {
            "the viewers disconnect"
        } else {
            "Ctrl-C"
        };
        eprintln!("view: the end of the log; its last state stays served until {until}");
        while stop.load(Ordering::Relaxed) == 0 && (!args.once || server.clients() > 0) {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
    Ok(ExitCode::SUCCESS)
}
