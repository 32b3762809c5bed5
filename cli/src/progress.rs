//! The progress of a long run on stderr: a bar on a terminal (indicatif), and a plain line at
//! every tenth of the run otherwise (a log file or CI keeps those). The simulation only stores
//! its step number in an atomic (`SimOptions::progress`); this thread reads it, so showing
//! progress costs the run nothing.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};

/// The thread showing a run's progress; [`Shown::finish`] ends it.
pub struct Shown {
    done: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl Shown {
    /// Show `step` (the last finished step) against `total` steps of `dt_s` each.
    pub fn start(step: Arc<AtomicU64>, total: u64, dt_s: f64) -> Shown {
        let done = Arc::new(AtomicBool::new(false));
        let thread = {
            let done = Arc::clone(&done);
            std::thread::spawn(move || show(&step, total.max(1), dt_s, &done))
        };
        Shown {
            done,
            thread: Some(thread),
        }
    }

    pub fn finish(mut self) {
        self.done.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn show(step: &AtomicU64, total: u64, dt_s: f64, done: &AtomicBool) {
    let started = Instant::now();
    let target = ProgressDrawTarget::stderr();
    let bar = (!target.is_hidden()).then(|| {
        let bar = ProgressBar::with_draw_target(Some(total), target);
        if let Ok(style) = ProgressStyle::with_template(
            "{bar:40} {percent:>3} % t = {msg} s, {elapsed} elapsed, about {eta} left",
        ) {
            bar.set_style(style);
        }
        bar
    });
    let mut next_tenth = 1;
    while !done.load(Ordering::Relaxed) {
        std::thread::sleep(Duration::from_millis(250));
        let now = step.load(Ordering::Relaxed).min(total);
        match &bar {
            Some(bar) => {
                bar.set_position(now);
                bar.set_message(format!("{:.1}", now as f64 * dt_s));
            }
            None => {
                if now * 10 >= next_tenth * total {
                    let elapsed = started.elapsed().as_secs_f64();
                    let left = elapsed * (total - now) as f64 / now.max(1) as f64;
                    eprintln!(
                        "progress: {:>3} % (t = {:.1} of {:.1} s simulated, {} elapsed, about {} left)",
                        now * 100 / total,
                        now as f64 * dt_s,
                        total as f64 * dt_s,
                        laneplay::sim::work::duration(elapsed),
                        laneplay::sim::work::duration(left)
                    );
                    next_tenth = now * 10 / total + 1;
                }
            }
        }
    }
    if let Some(bar) = bar {
        bar.finish_and_clear();
    }
}
