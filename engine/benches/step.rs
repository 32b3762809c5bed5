//! The step and its parts, for docs/performance.md: one physics step of 1000 IDM vehicles on
//! the bench highway (`scenario::generated::highway`) on one thread and on rayon's pool, the
//! same step with every message encoded (to a sink that keeps nothing, so the encoding is
//! timed without the compression), and the two innermost kernels, one vehicle's RK4 step and
//! one pair's I_col. `laneplay bench` times whole runs; this says where a step's time goes.
//!
//! Run after `cargo build --release` (the step loads the IDM plugin from target/release):
//! `cargo bench -p laneplay --bench step`.

use std::collections::BTreeMap;
use std::hint::black_box;
use std::path::{Path, PathBuf};

use criterion::{Criterion, criterion_group, criterion_main};
use laneplay::log::sink::{ChannelSpec, MessageSink, RecordError};
use laneplay::log::write::{RecordOptions, Recorder};
use laneplay::physics::collision::{Rect, collision_index};
use laneplay::physics::dynamics::{integrate_baseline, integrate_from};
use laneplay::scenario::{Scenario, generated};
use laneplay::sim::{SimOptions, Simulation, Threads};
use laneplay::world::vehicle::{VehicleParams, VehicleState};

/// Vehicles on the bench road.
const VEHICLES: usize = 1000;

fn simulation(threads: Threads) -> (Simulation, Scenario) {
    // A long road, so the vehicles stay on it however many steps criterion takes.
    let text = generated::highway(VEHICLES, 3600.0);
    let scenario = Scenario::from_str(&text, None).expect("the bench scenario");
    let options = SimOptions {
        threads,
        // The plugin on the simulation's thread: the step, not the watchdog's hand-over.
        decide_timeout_s: Some(0.0),
        // An hour of 1000 vehicles is beyond the ordinary; the bench takes only its first steps.
        allow_large: true,
        ..Default::default()
    };
    let sim = Simulation::new(&scenario, &options)
        .unwrap_or_else(|e| panic!("{e}\n(build the plugins first: `cargo build --release`)"));
    (sim, scenario)
}

/// Takes every message and keeps nothing.
struct Discard(PathBuf);

impl MessageSink for Discard {
    fn path(&self) -> &Path {
        &self.0
    }
    fn add_channel(&mut self, _: &ChannelSpec<'_>) -> Result<u16, RecordError> {
        Ok(0)
    }
    fn write(&mut self, _: u16, _: u64, data: &[u8]) -> Result<(), RecordError> {
        black_box(data);
        Ok(())
    }
    fn metadata(&mut self, _: &str, _: &BTreeMap<String, String>) -> Result<(), RecordError> {
        Ok(())
    }
    fn finish(&mut self) -> Result<Option<PathBuf>, RecordError> {
        Ok(None)
    }
}

fn step(c: &mut Criterion) {
    let mut g = c.benchmark_group("step (1000 vehicles)");
    for (name, threads) in [("one thread", Threads::Serial), ("rayon pool", Threads::Ambient)] {
        let (mut sim, _) = simulation(threads);
        g.bench_function(name, |b| b.iter(|| sim.step(None).expect("step")));
    }
    let (mut sim, scenario) = simulation(Threads::Serial);
    let mut recorder = Recorder::new(
        Discard(PathBuf::from("discard")),
        sim.run_info(),
        RecordOptions::of(&scenario),
        sim.world(),
    )
    .expect("recorder");
    g.bench_function("one thread, every message encoded", |b| {
        b.iter(|| sim.step(Some(&mut recorder)).expect("step"))
    });
    g.finish();
}

fn kernels(c: &mut Criterion) {
    // A thousand independent vehicles, as a step integrates them (their latencies overlap), in
    // a lane change's range of states; the scheme and the one it replaced.
    let p = VehicleParams::default();
    let fleet: Vec<VehicleState> = (0..1000)
        .map(|i| VehicleState {
            speed_mps: 20.0 + f64::from(i % 15),
            heading_rad: 0.001 * f64::from(i % 7),
            lateral_speed_mps: 0.05 * f64::from(i % 5),
            yaw_rate_radps: 0.01 * f64::from(i % 3),
            ..Default::default()
        })
        .collect();
    let sin_cos: Vec<(f64, f64)> = fleet.iter().map(|s| s.heading_rad.sin_cos()).collect();
    let mut states = fleet.clone();
    c.bench_function("integrate 1000 vehicles", |b| {
        b.iter(|| {
            states.copy_from_slice(&fleet);
            for (s, sc) in states.iter_mut().zip(&sin_cos) {
                integrate_from(&p, s, 0.5, 0.001, 0.01, *sc);
            }
            black_box(&states);
        })
    });
    c.bench_function("integrate 1000 vehicles, the RK4 it replaced", |b| {
        b.iter(|| {
            states.copy_from_slice(&fleet);
            for (s, sc) in states.iter_mut().zip(&sin_cos) {
                integrate_baseline(&p, s, 0.5, 0.001, 0.01, *sc);
            }
            black_box(&states);
        })
    });
    let a = Rect::new(0.0, 0.0, 0.0, 4.5, 1.8);
    let other = Rect::new(8.0, 1.2, 0.02, 4.5, 1.8);
    c.bench_function("I_col of one pair", |b| {
        b.iter(|| collision_index(black_box(&a), black_box(&other)))
    });
}

criterion_group!(benches, step, kernels);
criterion_main!(benches);
