//! Argument values more than one subcommand takes, parsed once.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize};

use signal_hook::consts::{SIGINT, SIGTERM};
use signal_hook::flag;

/// `--plugin NAME=PATH`: map a plugin name used in a scenario to a shared library.
pub fn plugin_override(s: &str) -> Result<(String, PathBuf), String> {
    match s.split_once('=') {
        Some((name, path)) if !name.is_empty() && !path.is_empty() => {
            Ok((name.to_string(), PathBuf::from(path)))
        }
        _ => Err(format!("expected NAME=PATH (e.g. idm=./libmy_idm.so), got `{s}`")),
    }
}

/// `--tolerance X`: an absolute tolerance on float fields, a finite number >= 0.
pub fn tolerance(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("expected a finite number >= 0 (e.g. 1e-9), got `{s}`")),
    }
}

/// `--decide-timeout SECONDS`: a finite number >= 0.
pub fn seconds(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x >= 0.0 => Ok(x),
        _ => Err(format!("expected a number of seconds >= 0 (e.g. 5), got `{s}`")),
    }
}

/// What a subcommand ends with: an exit code, or the error to print (exit 1).
pub type Outcome = Result<std::process::ExitCode, String>;

/// `--duration SECONDS`: simulated seconds, more than 0 and at most the scenario limit.
pub fn duration(s: &str) -> Result<f64, String> {
    let max = laneplay::scenario::limits::DURATION.max;
    match s.parse::<f64>() {
        Ok(x) if x.is_finite() && x > 0.0 && x <= max => Ok(x),
        _ => Err(format!(
            "expected simulated seconds, more than 0 and at most {max:e} (e.g. 20), got `{s}`"
        )),
    }
}

/// A usage error found after parsing (clap finds the others): printed as clap would, exit 2.
/// `--threads`: 1 to 1024.
/// `--speed`: a factor of real time or `max` (laneplay::live::Speed).
pub fn speed(s: &str) -> Result<laneplay::live::Speed, String> {
    laneplay::live::Speed::parse(s)
}

pub fn threads(s: &str) -> Result<usize, String> {
    match s.parse::<usize>() {
        Ok(n) if (1..=1024).contains(&n) => Ok(n),
        _ => Err(format!(
            "`{s}` is not a thread count: give a whole number from 1 to 1024"
        )),
    }
}

/// Run `f` with a run's stages on `threads` threads (default: one per core). On more than one,
/// `f` itself runs on one of a rayon pool's threads, so the run's own thread does its share of
/// every parallel stage (a thread outside the pool would only wait for it). Whatever the count,
/// the run's results and log are the same (`laneplay::sim::parallel`).
pub fn on_threads<T: Send>(
    threads: Option<usize>,
    f: impl FnOnce(laneplay::sim::Threads) -> Result<T, String> + Send,
) -> Result<T, String> {
    let n = threads.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, usize::from));
    if n <= 1 {
        return f(laneplay::sim::Threads::Serial);
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(n)
        // The main thread's stack, for what the run does on it (reading deep TOML, say).
        .stack_size(8 << 20)
        .thread_name(|i| format!("laneplay-{i}"))
        .build()
        .map_err(|e| format!("cannot start {n} threads: {e}\n  help: give fewer with --threads"))?;
    pool.install(|| f(laneplay::sim::Threads::Ambient))
}

pub fn usage(message: impl std::fmt::Display) -> std::process::ExitCode {
    eprintln!("error: {message}");
    std::process::ExitCode::from(2)
}

/// What `outln!` and `out!` write with. Standard output closed by its reader (`laneplay plugins
/// | head -1`) ends the process quietly with 141, what a shell reports for a program SIGPIPE
/// ended; laneplay cannot take SIGPIPE's default itself, because a plugin process that died
/// would then kill laneplay when it writes to its pipe, where an error is wanted.
pub fn write_out(text: std::fmt::Arguments) {
    use std::io::Write as _;
    if let Err(e) = std::io::stdout().lock().write_fmt(text) {
        if e.kind() == std::io::ErrorKind::BrokenPipe {
            std::process::exit(141);
        }
        eprintln!("error: cannot write to standard output: {e}");
        std::process::exit(1);
    }
}

/// SIGINT and SIGTERM stop the run (or `view`'s playback) after the step under way (a run's log
/// is finished and says it was interrupted); a second one ends the process at once, as the
/// signal would.
pub fn stop_on_signals() -> Result<Arc<AtomicUsize>, String> {
    let which = Arc::new(AtomicUsize::new(0));
    let seen = Arc::new(AtomicBool::new(false));
    for signal in [SIGINT, SIGTERM] {
        let registered = flag::register_conditional_default(signal, Arc::clone(&seen))
            .and_then(|_| flag::register(signal, Arc::clone(&seen)))
            .and_then(|_| flag::register_usize(signal, Arc::clone(&which), signal as usize));
        registered.map_err(|e| format!("cannot handle signal {signal}: {e}"))?;
    }
    Ok(which)
}
