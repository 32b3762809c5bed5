//! The pace of a live view and what a viewer may ask of it: pause, resume, step one decision
//! period, change the speed. The run's thread asks [`Control::wait_for`] before each message is
//! shown and is held there (real-time pacing, a pause), so pausing stops simulated time without
//! touching the simulation: the log gets the same messages in the same order, only later.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

/// How fast simulated time goes against the wall clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Speed {
    /// Simulated seconds per wall second (1: real time).
    Times(f64),
    /// As fast as the run goes: nothing waits.
    Max,
}

impl Speed {
    /// `max`, or a positive finite factor: what `--speed` and the `/laneplay/speed` service take.
    pub fn parse(text: &str) -> Result<Speed, String> {
        let text = text.trim();
        if text.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match text.parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 && x <= 1e6 => Ok(Speed::Times(x)),
            _ => Err(format!(
                "speed {text:?}: give a factor of real time above 0 and up to 1e6 (0.5, 1, 10) or max"
            )),
        }
    }

    pub fn describe(self) -> String {
        match self {
            Speed::Times(x) => format!("{x}x real time"),
            Speed::Max => "as fast as it goes".to_string(),
        }
    }
}

/// What the viewer sees of the pace: the answer of every control service (`server::encode_state`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PaceState {
    pub paused: bool,
    /// The latest simulated time shown, s.
    pub time_s: f64,
    /// The speed factor; None for `max`.
    pub speed: Option<f64>,
}

struct State {
    paused: bool,
    /// While paused, messages up to this log time may still go (a step asked for).
    step_until_ns: Option<u64>,
    speed: Speed,
    /// Real-time pacing is measured from here: (wall instant, log time then).
    anchor: Option<(Instant, u64)>,
    /// The latest log time let through.
    shown_ns: u64,
}

/// Shared between the run's thread (which waits) and the server's (which asks).
pub struct Control {
    state: Mutex<State>,
    changed: Condvar,
    /// One decision period, ns: what a step lets through.
    step_ns: u64,
    /// Set by SIGINT/SIGTERM (`SimOptions::stop`): a paused run must still stop on Ctrl-C.
    stop: Option<Arc<AtomicUsize>>,
}

/// How often a wait looks at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(50);

impl Control {
    pub fn new(speed: Speed, decision_period_s: f64, stop: Option<Arc<AtomicUsize>>) -> Control {
        Control {
            state: Mutex::new(State {
                paused: false,
                step_until_ns: None,
                speed,
                anchor: None,
                shown_ns: 0,
            }),
            changed: Condvar::new(),
            step_ns: (decision_period_s * 1e9).round().max(1.0) as u64,
            stop,
        }
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A thread that panicked holding the lock left plain data behind; the pace goes on.
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Ctrl-C (or SIGTERM) was pressed.
    pub fn stopping(&self) -> bool {
        self.stop.as_ref().is_some_and(|s| s.load(Ordering::Relaxed) != 0)
    }

    /// Hold the caller until a message of `log_time_ns` may be shown: at its time by the wall
    /// clock at the chosen speed, and not while paused (unless a step lets it through). Returns
    /// at once when the run is being stopped.
    pub fn wait_for(&self, log_time_ns: u64) {
        let mut s = self.lock();
        loop {
            if self.stopping() {
                break;
            }
            if s.paused {
                match s.step_until_ns {
                    Some(until) if log_time_ns <= until => {}
                    _ => {
                        s = self
                            .changed
                            .wait_timeout(s, STOP_POLL)
                            .unwrap_or_else(|p| p.into_inner())
                            .0;
                        continue;
                    }
                }
            }
            let Speed::Times(factor) = s.speed else { break };
            if s.paused {
                // A step goes as fast as it can: the person asked for the next period now.
                break;
            }
            let now = Instant::now();
            let (wall0, log0) = *s.anchor.get_or_insert((now, log_time_ns));
            let ahead_ns = log_time_ns.saturating_sub(log0) as f64 / factor;
            let due = wall0 + Duration::from_nanos(ahead_ns as u64);
            if now >= due {
                break;
            }
            let wait = (due - now).min(STOP_POLL);
            s = self
                .changed
                .wait_timeout(s, wait)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
        s.shown_ns = s.shown_ns.max(log_time_ns);
    }

    /// Pacing starts over from now at the time shown (after a pause or a new speed), so the run
    /// does not rush to catch up with the time it stood still.
    fn reanchor(s: &mut State) {
        s.anchor = Some((Instant::now(), s.shown_ns));
    }

    pub fn pause(&self) -> PaceState {
        let mut s = self.lock();
        s.paused = true;
        s.step_until_ns = None;
        self.changed.notify_all();
        Self::state_of(&s)
    }

    pub fn resume(&self) -> PaceState {
        let mut s = self.lock();
        s.paused = false;
        s.step_until_ns = None;
        Self::reanchor(&mut s);
        self.changed.notify_all();
        Self::state_of(&s)
    }

    /// Let one more decision period through from the time shown, then hold (a running view is
    /// paused by it).
    pub fn step(&self) -> PaceState {
        let mut s = self.lock();
        let from = s.step_until_ns.unwrap_or(0).max(s.shown_ns);
        s.paused = true;
        s.step_until_ns = Some(from + self.step_ns);
        self.changed.notify_all();
        Self::state_of(&s)
    }

    pub fn set_speed(&self, speed: Speed) -> PaceState {
        let mut s = self.lock();
        s.speed = speed;
        Self::reanchor(&mut s);
        self.changed.notify_all();
        Self::state_of(&s)
    }

    pub fn state(&self) -> PaceState {
        Self::state_of(&self.lock())
    }

    fn state_of(s: &State) -> PaceState {
        PaceState {
            paused: s.paused,
            time_s: s.shown_ns as f64 * 1e-9,
            speed: match s.speed {
                Speed::Times(x) => Some(x),
                Speed::Max => None,
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn speeds_parse_and_nonsense_is_refused() {
        assert_eq!(Speed::parse("max"), Ok(Speed::Max));
        assert_eq!(Speed::parse(" 2.5 "), Ok(Speed::Times(2.5)));
        for bad in ["0", "-1", "nan", "inf", "fast", ""] {
            assert!(Speed::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_step_lets_one_decision_period_through_and_holds() {
        let c = Arc::new(Control::new(Speed::Max, 0.1, None));
        c.wait_for(50_000_000);
        c.pause();
        c.step();
        // 0.05 s shown: the step lets through up to 0.15 s.
        c.wait_for(100_000_000);
        c.wait_for(150_000_000);
        let waiter = {
            let c = Arc::clone(&c);
            std::thread::spawn(move || c.wait_for(160_000_000))
        };
        std::thread::sleep(Duration::from_millis(150));
        assert!(!waiter.is_finished(), "past the step the run is held");
        assert!(c.state().paused);
        c.resume();
        waiter.join().unwrap();
        assert_eq!(c.state().time_s, 0.16);
    }

    #[test]
    fn a_stop_releases_a_paused_run() {
        let stop = Arc::new(AtomicUsize::new(0));
        let c = Arc::new(Control::new(Speed::Times(1.0), 0.1, Some(Arc::clone(&stop))));
        c.pause();
        let waiter = {
            let c = Arc::clone(&c);
            std::thread::spawn(move || c.wait_for(1))
        };
        std::thread::sleep(Duration::from_millis(100));
        assert!(!waiter.is_finished());
        stop.store(2, Ordering::Relaxed);
        waiter.join().unwrap();
    }
}
