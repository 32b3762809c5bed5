//! A full decision for one vehicle: build the 27-entry payoff table of a 3-player game from an
//! observation with all six neighbour slots filled, and solve it. The budget is 2 µs: the
//! engine calls this for every Stackelberg vehicle at every decision tick. The three parts
//! (reading the observation, the table, the induction) are timed apart too, to show where the
//! time goes.

use criterion::{Criterion, criterion_group, criterion_main};
use laneplay_abi::{LP_NEIGHBOR_PRESENT, LP_NEIGHBOR_SLOTS, LpNeighbor, LpObservation};
use laneplay_stackelberg::{Config, choose, scene::Scene, solve};
use std::hint::black_box;

/// P1 in lane 2 of 3 at 100 km/h with a vehicle in every slot: a 3-player game.
fn busy_observation() -> LpObservation {
    let mut o = LpObservation {
        vehicle_id: 1,
        lane: 2,
        target_lane: 2,
        lane_count: 3,
        speed_mps: 27.78,
        desired_speed_mps: 27.78,
        length_m: 4.508,
        width_m: 1.61,
        disposition_q: 0.5,
        visibility_m: 100.0,
        ..Default::default()
    };
    // (lane, rel_x, speed) per slot: left leader/follower, own, right.
    let slots: [(u32, f64, f64); LP_NEIGHBOR_SLOTS] = [
        (1, 60.0, 27.78),
        (1, -30.0, 30.0),
        (2, 45.0, 25.0),
        (2, -25.0, 27.0),
        (3, 90.0, 27.78),
        (3, -50.0, 36.11),
    ];
    for (slot, (lane, rel_x, speed)) in slots.into_iter().enumerate() {
        o.neighbors[slot] = LpNeighbor {
            flags: LP_NEIGHBOR_PRESENT,
            lane,
            vehicle_id: 10 + slot as u64,
            gap_m: rel_x.abs() - 4.508,
            rel_x_m: rel_x,
            speed_mps: speed,
            length_m: 4.508,
            width_m: 1.61,
            ..Default::default()
        };
    }
    o
}

fn bench(c: &mut Criterion) {
    let config = Config::default();
    let obs = busy_observation();
    let scene = Scene::new(&config, &obs).expect("a valid observation");
    assert_eq!(scene.players, 3);
    c.bench_function("decision (27-entry table + solve)", |b| {
        b.iter(|| choose(black_box(&config), black_box(&obs)).map(|c| c.target_lane))
    });
    c.bench_function("scene only", |b| {
        b.iter(|| Scene::new(black_box(&config), black_box(&obs)).map(|s| s.count))
    });
    c.bench_function("table only (27 entries)", |b| {
        b.iter(|| black_box(&scene).payoff_table())
    });
    let table = scene.payoff_table();
    c.bench_function("solve only (27 entries)", |b| b.iter(|| solve(black_box(&table))));
}

criterion_group!(benches, bench);
criterion_main!(benches);
