//! The accuracy contract of the physics (docs/performance.md, "The accuracy contract"): how far
//! the integrator's states are from a reference solution of the same model, so a faster scheme
//! can be shown to be at least as accurate before it replaces the one the contract was set against.
//!
//! A scenario is run as usual. Every step, each driven vehicle's commands (the acceleration and
//! steering angle the step applied, which its state records) are fed to a reference integration
//! of the same model from the same initial state: RK4 at `substeps` times the step, the
//! speed-dependent lateral system evaluated at every stage's own speed
//! (`dynamics::integrate_reference`), the inputs held over the physics step as the model holds
//! them. The errors are the largest differences, over every vehicle and
//! logged step until the first contact (a crash changes states outside the integrator), in
//! position, heading, speed and yaw rate. With `substeps = 1` the reference is the scheme
//! itself, and the errors are exactly zero: the check that nothing else moved a vehicle.

use std::collections::HashMap;

use crate::physics::dynamics::{integrate, integrate_reference};
use crate::scenario::Scenario;
use crate::sim::{SimError, SimOptions, Simulation, Threads};
use crate::world::vehicle::VehicleState;

/// The reference's substeps per physics step (the contract's "a hundredth of the step").
pub const REFERENCE_SUBSTEPS: u32 = 100;

/// The contract's scenarios, as paths from the repository's root, with the seconds each is
/// measured for (None: the scenario's own duration): a lane change at 30 m/s, a hard brake to
/// rest, the paper's four unit tests and 60 s of the paper's traffic.
pub const CONTRACT: &[(&str, Option<f64>)] = &[
    ("scenarios/accuracy/lane-change-30.toml", None),
    ("scenarios/accuracy/hard-brake.toml", None),
    ("scenarios/paper/unit-normal-normal.toml", None),
    ("scenarios/paper/unit-aggressive-aggressive.toml", None),
    ("scenarios/paper/unit-aggressive-cautious.toml", None),
    ("scenarios/paper/unit-cautious-cautious.toml", None),
    ("scenarios/paper/traffic-section.toml", Some(60.0)),
];

/// The contract's floors: a scheme whose error is within these is accurate enough whatever
/// the bound is.
pub const FLOOR: Errors = Errors {
    position_m: 1e-3,
    heading_rad: 1e-5,
    speed_mps: 1e-4,
    yaw_rate_radps: 1e-4,
};

/// The contract's bounds: the errors of the scheme it was set against (RK4 at 0.01 s, the
/// lateral system frozen at the step's starting speed; `dynamics::integrate_baseline`) on the
/// contract's scenarios, as `laneplay accuracy` measured them at commit 54d7790 (rounded up in
/// the third digit). A new scheme must stay within these, or within [`FLOOR`], on each
/// scenario and field.
pub const BOUNDS: &[(&str, Errors)] = &[
    (
        "accuracy-lane-change-30",
        errors(9.92e-3, 3.60e-5, 4.18e-12, 1.68e-5),
    ),
    ("accuracy-hard-brake", errors(3.93e-6, 0.0, 2.56e-11, 0.0)),
    ("unit-normal-normal", errors(2.41e-2, 4.15e-5, 1.79e-11, 2.07e-5)),
    (
        "unit-aggressive-aggressive",
        errors(2.91e-2, 7.13e-5, 9.98e-12, 4.24e-5),
    ),
    (
        "unit-aggressive-cautious",
        errors(4.43e-9, 1.30e-9, 3.90e-11, 1.01e-8),
    ),
    ("unit-cautious-cautious", errors(4.49e-10, 0.0, 1.08e-11, 0.0)),
    ("traffic-section", errors(1.40e-2, 4.85e-5, 2.26e-11, 2.46e-5)),
];

const fn errors(position_m: f64, heading_rad: f64, speed_mps: f64, yaw_rate_radps: f64) -> Errors {
    Errors {
        position_m,
        heading_rad,
        speed_mps,
        yaw_rate_radps,
    }
}

/// The contract's bound for the scenario named `name`, if it is one of the contract's.
pub fn bound(name: &str) -> Option<Errors> {
    BOUNDS.iter().find(|(n, _)| *n == name).map(|(_, e)| *e)
}

/// The largest differences from the reference.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Errors {
    pub position_m: f64,
    pub heading_rad: f64,
    pub speed_mps: f64,
    pub yaw_rate_radps: f64,
}

impl Errors {
    fn widen(&mut self, s: &VehicleState, r: &VehicleState) {
        self.position_m = self.position_m.max((s.x_m - r.x_m).hypot(s.y_m - r.y_m));
        self.heading_rad = self
            .heading_rad
            .max(crate::road::geometry::angle_diff(s.heading_rad, r.heading_rad).abs());
        self.speed_mps = self.speed_mps.max((s.speed_mps - r.speed_mps).abs());
        self.yaw_rate_radps = self
            .yaw_rate_radps
            .max((s.yaw_rate_radps - r.yaw_rate_radps).abs());
    }

    /// Field by field, each at least as small as `bound`'s or within the floor.
    pub fn within(&self, bound: &Errors) -> bool {
        let ok = |e: f64, b: f64, floor: f64| e <= b.max(floor);
        ok(self.position_m, bound.position_m, FLOOR.position_m)
            && ok(self.heading_rad, bound.heading_rad, FLOOR.heading_rad)
            && ok(self.speed_mps, bound.speed_mps, FLOOR.speed_mps)
            && ok(self.yaw_rate_radps, bound.yaw_rate_radps, FLOOR.yaw_rate_radps)
    }
}

/// One scenario's measurement.
#[derive(Debug, Clone)]
pub struct Report {
    pub scenario: String,
    pub physics_dt_s: f64,
    pub vehicles: usize,
    /// Vehicle-steps compared.
    pub compared: u64,
    /// Simulated seconds compared (the run's end, or its first contact).
    pub until_s: f64,
    pub stopped_at_contact: bool,
    pub max: Errors,
}

/// Measure the integrator on `scenario` (for `duration_s` when given) against RK4 at
/// `substeps` per step.
pub fn measure(scenario: &Scenario, duration_s: Option<f64>, substeps: u32) -> Result<Report, SimError> {
    let options = SimOptions {
        duration_s,
        threads: Threads::Serial,
        ..Default::default()
    };
    let mut sim = Simulation::new(scenario, &options)?;
    let dt = scenario.physics_dt_s;
    let mut reference: HashMap<u32, VehicleState> = HashMap::new();
    let mut seen = std::collections::BTreeSet::new();
    let mut max = Errors::default();
    let mut compared = 0;
    let mut stopped = false;
    sim.begin(None)?;
    while !sim.is_finished() {
        sim.step(None)?;
        if sim.crashes_so_far() > 0 {
            stopped = true;
            break;
        }
        let world = sim.world();
        for &vi in &world.on_road {
            let v = &world.vehicles[vi as usize];
            if !v.is_driven() {
                continue;
            }
            seen.insert(vi);
            match reference.get_mut(&vi) {
                // Entered this step: the reference starts from its state.
                None => {
                    reference.insert(vi, v.state);
                }
                Some(r) if substeps <= 1 => {
                    // The scheme itself: the check that nothing but the integrator moved it.
                    integrate(&v.params, r, v.state.accel_mps2, v.state.steer_rad, dt);
                    max.widen(&v.state, r);
                    compared += 1;
                }
                Some(r) => {
                    integrate_reference(&v.params, r, v.state.accel_mps2, v.state.steer_rad, dt, substeps);
                    max.widen(&v.state, r);
                    compared += 1;
                }
            }
        }
        reference.retain(|vi, _| world.vehicles[*vi as usize].active);
    }
    Ok(Report {
        scenario: scenario.name.clone(),
        physics_dt_s: dt,
        vehicles: seen.len(),
        compared,
        until_s: sim.time_s(),
        stopped_at_contact: stopped,
        max,
    })
}
