//! How much work a run is, known before it starts: its physics steps times the vehicles on the
//! road. Each value of a scenario is within its stated range (`scenario::limits`), but their
//! product need not be ordinary: `duration = 1e6` with `physics_dt = 1e-4` is ten billion steps.
//! A run beyond [`ORDINARY_VEHICLE_STEPS`] is refused, with the estimate, unless
//! `SimOptions::allow_large` says the user means it (`laneplay run --allow-large`).

use crate::scenario::Scenario;

/// Vehicle-steps a run may have without `allow_large`: a few minutes of simulation and a log of
/// about 10 GB on a two-core machine (docs/performance.md), 30 times the largest bundled run.
pub const ORDINARY_VEHICLE_STEPS: f64 = 2e8;

/// Vehicle-steps per second with every step logged and without a log, roughly, from
/// `laneplay bench` on a two-core machine (docs/performance.md): only to say how long.
const RATE_LOGGED: f64 = 1e6;
const RATE_UNLOGGED: f64 = 4e6;
/// Log bytes per vehicle-step with every step logged (docs/performance.md).
const LOG_BYTES_PER_VEHICLE_STEP: f64 = 49.0;
/// Memory per vehicle on the road: state, perception, plugin batches (a generous figure).
const MEMORY_PER_VEHICLE: f64 = 8192.0;

/// The size of a run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Work {
    /// Physics steps to the end of `duration` (a traffic run may end sooner).
    pub steps: f64,
    /// Vehicles on the road at once, at most: placed ones, props and the traffic density.
    pub vehicles: f64,
}

impl Work {
    /// The work of `scenario` run for `duration_s` (its own, or an override).
    pub fn of(scenario: &Scenario, duration_s: f64) -> Work {
        let traffic = scenario.traffic.as_ref().map_or(0, |t| t.density);
        Work {
            steps: (duration_s / scenario.physics_dt_s).ceil(),
            vehicles: (scenario.vehicles.len() + scenario.props.len()) as f64 + f64::from(traffic),
        }
    }

    pub fn vehicle_steps(&self) -> f64 {
        self.steps * self.vehicles.max(1.0)
    }

    pub fn is_ordinary(&self) -> bool {
        self.vehicle_steps() <= ORDINARY_VEHICLE_STEPS
    }

    /// Rough seconds of wall time.
    pub fn seconds(&self, logged: bool) -> f64 {
        self.vehicle_steps() / if logged { RATE_LOGGED } else { RATE_UNLOGGED }
    }

    /// "1.0e10 vehicle-steps (1.0e8 steps × 100 vehicles): about 2.8 h, a log of about 490 GB
    /// and 1 MB of memory", for people.
    pub fn describe(&self, logged: bool) -> String {
        let log = if logged {
            format!(
                ", a log of about {}",
                bytes(self.vehicle_steps() * LOG_BYTES_PER_VEHICLE_STEP)
            )
        } else {
            String::new()
        };
        format!(
            "{:.1e} vehicle-steps ({:.1e} steps × {} vehicles): about {}{log} and {} of memory",
            self.vehicle_steps(),
            self.steps,
            self.vehicles,
            duration(self.seconds(logged)),
            bytes(self.vehicles * MEMORY_PER_VEHICLE + 64e6),
        )
    }
}

fn bytes(b: f64) -> String {
    match b {
        b if b >= 1e12 => format!("{:.0} TB", b / 1e12),
        b if b >= 1e9 => format!("{:.0} GB", b / 1e9),
        b => format!("{:.0} MB", (b / 1e6).max(1.0)),
    }
}

/// Seconds as "40 s", "12 min", "3.5 h", "20 days", "3e4 years".
pub fn duration(s: f64) -> String {
    match s {
        s if s < 120.0 => format!("{s:.0} s"),
        s if s < 7200.0 => format!("{:.0} min", s / 60.0),
        s if s < 172_800.0 => format!("{:.1} h", s / 3600.0),
        s if s < 3.2e7 => format!("{:.0} days", s / 86_400.0),
        s => format!("{:.1e} years", s / 3.156e7),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scenario(text: &str) -> Scenario {
        Scenario::from_str(text, None).expect("valid scenario")
    }

    #[test]
    fn the_bundled_sizes_are_ordinary_and_a_day_of_dense_traffic_is_not() {
        let demo = scenario(crate::DEMO_SCENARIO);
        assert!(Work::of(&demo, demo.duration_s).is_ordinary());
        let dense = scenario(
            "duration = 86400.0\n[road]\nlength = 2000.0\n[traffic]\ndensity = 400\nspawn_speed = { fixed = 30.0 }\n[[traffic.population]]\nshare = 1.0\nplugin = \"idm\"\n",
        );
        let work = Work::of(&dense, dense.duration_s);
        assert_eq!(work.steps, 8_640_000.0);
        assert_eq!(work.vehicles, 400.0);
        assert!(!work.is_ordinary());
        let said = work.describe(true);
        assert!(
            said.starts_with(
                "3.5e9 vehicle-steps (8.6e6 steps × 400 vehicles): about 58 min, a log of about 169 GB"
            ),
            "{said}"
        );
    }
}
