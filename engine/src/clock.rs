//! Fixed-step simulation time. The engine owns time: physics advances by a fixed `dt`, drivers
//! decide every `decision_every` physics steps, and simulation time is the only time that
//! reaches the log. Time is derived from the integer step count (never accumulated), so
//! t = k·dt has no drift and is identical on every machine.

/// The engine's clock: step index plus the two periods.
#[derive(Debug, Clone, Copy)]
pub struct Clock {
    pub dt_s: f64,
    pub decision_every: u64,
    pub step: u64,
    pub total_steps: u64,
}

impl Clock {
    /// `decision_period_s` must be a whole multiple of `dt_s` (the scenario checks this).
    pub fn new(dt_s: f64, decision_period_s: f64, duration_s: f64) -> Clock {
        let decision_every = ((decision_period_s / dt_s).round() as u64).max(1);
        let total_steps = (duration_s / dt_s).round() as u64;
        Clock {
            dt_s,
            decision_every,
            step: 0,
            total_steps,
        }
    }

    /// Simulation time of the current step.
    pub fn t_s(&self) -> f64 {
        self.step as f64 * self.dt_s
    }

    /// Simulation time in integer nanoseconds, the MCAP log time.
    pub fn t_ns(&self) -> u64 {
        step_to_ns(self.step, self.dt_s)
    }

    pub fn is_decision_tick(&self) -> bool {
        self.step.is_multiple_of(self.decision_every)
    }

    pub fn finished(&self) -> bool {
        self.step >= self.total_steps
    }

    pub fn advance(&mut self) {
        self.step += 1;
    }
}

/// Nanoseconds of step `k`; rounding once per step keeps log times exact multiples of dt.
pub fn step_to_ns(step: u64, dt_s: f64) -> u64 {
    (step as f64 * dt_s * 1e9).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_and_ticks() {
        let mut c = Clock::new(0.01, 0.1, 1.0);
        assert_eq!(c.total_steps, 100);
        assert_eq!(c.decision_every, 10);
        let mut ticks = 0;
        while !c.finished() {
            if c.is_decision_tick() {
                ticks += 1;
            }
            c.advance();
        }
        assert_eq!(ticks, 10);
        assert_eq!(c.t_ns(), 1_000_000_000);
    }
}
