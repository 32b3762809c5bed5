//! `[traffic]` runs (the paper's micro-simulation, docs/model.md "Props and traffic runs"):
//! the initial cast placed where the gaps are safe, vehicles leaving at the road's end and new
//! ones entering upstream when their lane has a safe gap, who drives each drawn from the
//! population shares.

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use super::seeds::perception_rng;
use super::vehicles::plugin_vehicle;
use super::{EventKind, EventRecord, SimError, Simulation};
use crate::scenario::{Arrivals, SafeGap, SpeedDist, TrafficEntry, TrafficSpec};
use crate::world::World;
use crate::world::driver::Driver;

impl Simulation {
    /// Place a traffic run's first `density` vehicles at random with safe gaps. Random placement
    /// jams near three quarters of what the road holds at the drawn speeds and gaps (Rényi's
    /// parking constant, 0.748), so at a high density the last few may find no safe place:
    /// those enter upstream instead, like every later vehicle, once their lane has a safe gap
    /// (the warm-up of `[measure]` covers their arrival). Fewer than half placed is an error:
    /// the density is more than the road can hold.
    pub(super) fn with_initial_traffic(mut self) -> Result<Simulation, SimError> {
        let Some((density, at, file)) = self
            .traffic
            .as_ref()
            .map(|t| (t.spec.density, t.spec.density_at, t.file.clone()))
        else {
            return Ok(self);
        };
        if self.world.network.is_some() {
            return self.network_initial_traffic(density, at.line, at.column, file);
        }
        let length = self.world.road.length_m;
        let mut attempts = 0;
        let mut placed = 0;
        while placed < density {
            if attempts >= ATTEMPTS_PER_VEHICLE * density {
                if 2 * placed >= density {
                    break;
                }
                return Err(SimError::TrafficPlacement {
                    file,
                    line: at.line,
                    column: at.column,
                    density,
                    length_m: length,
                    placed,
                    attempts,
                });
            }
            attempts += 1;
            let Some(t) = self.traffic.as_mut() else { break };
            let (entry, lane, speed) = t.draw();
            let vehicle_length = t.spec.population[entry].params.length_m;
            let gap = t.spec.safe_gap;
            // Draw x uniformly from the positions of the lane where the gaps are safe (not by
            // rejection: at density 8 on 200 m, random tries left the last vehicle unplaced).
            let free = free_positions(&self.world, &gap, lane, vehicle_length, speed);
            let total: f64 = free.iter().map(|(a, b)| b - a).sum();
            if total <= 0.0 {
                continue;
            }
            let mut u = t.rng.random_range(0.0..total);
            let mut x = free[0].0;
            for &(a, b) in &free {
                if u <= b - a {
                    x = a + u;
                    break;
                }
                u -= b - a;
            }
            if has_safe_gap(&self.world, &gap, lane, x, vehicle_length, speed) {
                self.spawn(entry, lane, x, speed);
                placed += 1;
            }
        }
        self.events.clear(); // the initial cast is not "entering"
        Ok(self)
    }

    /// Add a traffic vehicle driven by population entry `entry`.
    pub(super) fn spawn(&mut self, entry: usize, lane: u32, x: f64, speed: f64) {
        let Some(t) = self.traffic.as_mut() else { return };
        t.spawned += 1;
        let p = &t.spec.population[entry];
        let (slot, label) = t.entries[entry].clone();
        let id = format!("t{}", t.spawned);
        let index = self.world.push(plugin_vehicle(
            id,
            label,
            p.params,
            &self.world.road,
            lane,
            x,
            speed,
            speed,
            p.q,
            slot,
        ));
        self.slots[slot].add(index);
        if let Some(&Some(mapping)) = self.fmu.population.get(entry) {
            // Started after the step's traffic, once the vehicle is where it starts.
            self.fmu.queue(index, mapping);
        }
        self.perception_rngs
            .push(perception_rng(self.run_info.seed, index as usize));
        let names: Vec<String> = self.world.vehicles.iter().map(|v| v.id.clone()).collect();
        for s in &mut self.slots {
            s.instance.set_vehicle_names(names.clone());
        }
        let enter = EventRecord::vehicle(self.clock.step, EventKind::VehicleEnter, index, lane, lane);
        self.events.push(enter);
    }

    /// Traffic runs: vehicles whose centre passed the road's end leave; while fewer than
    /// `density` are on the road, one new vehicle a step tries to enter upstream (rear at
    /// x = 0) in a drawn lane at a drawn speed, and waits for the next step when the gap there
    /// is not safe.
    pub(super) fn traffic_step(&mut self) {
        if self.world.network.is_some() {
            return self.network_traffic_step();
        }
        let Some(t) = self.traffic.as_mut() else { return };
        let length = self.world.road.length_m;
        let step = self.clock.step;
        let world = &mut self.world;
        // Walked backwards, so a vehicle leaving does not shift the ones still to look at.
        let first_exit = self.events.len();
        for k in (0..world.on_road.len()).rev() {
            let i = world.on_road[k];
            let v = &world.vehicles[i as usize];
            if v.state.x_m <= length {
                continue;
            }
            t.exits += 1;
            if let Driver::Plugin(d) = &v.driver {
                self.slots[d.instance].remove(i);
            }
            let exit = EventRecord::vehicle(step, EventKind::VehicleExit, i, v.lane, v.lane);
            self.events.push(exit);
            world.leave(i);
        }
        // The exit events in vehicle order.
        self.events[first_exit..].reverse();
        if t.done() {
            return;
        }
        if (self.world.on_road.len() as u32) < t.spec.density {
            let (entry, lane, speed) = t.draw();
            let vehicle_length = t.spec.population[entry].params.length_m;
            let x = vehicle_length / 2.0;
            let gap = t.spec.safe_gap;
            if has_safe_gap(&self.world, &gap, lane, x, vehicle_length, speed) {
                self.spawn(entry, lane, x, speed);
            }
        }
    }
}

/// How many tries, per vehicle, traffic placement makes before giving up.
pub(super) const ATTEMPTS_PER_VEHICLE: u32 = 200;

/// The state of a traffic run: the spawner's random stream and progress.
pub(super) struct Traffic {
    pub(super) spec: TrafficSpec,
    pub(super) rng: ChaCha8Rng,
    /// (slot, plugin id) per population entry.
    pub(super) entries: Vec<(usize, String)>,
    pub(super) exits: u64,
    /// The scenario's path, for errors located in its [traffic] table.
    pub(super) file: String,
    pub(super) spawned: u32,
    /// Flows on the entries (`sim::flows`); empty when a density is held.
    pub(super) flows: Vec<FlowEntry>,
}

impl Traffic {
    pub(super) fn done(&self) -> bool {
        // Flows run for the scenario's duration.
        if !self.flows.is_empty() {
            return false;
        }
        // u64: density × groups may pass u32::MAX (both are in range, their product need not be).
        self.exits >= u64::from(self.spec.density) * u64::from(self.spec.groups)
    }

    /// Draw who drives, lane and speed for one new vehicle.
    pub(super) fn draw(&mut self) -> (usize, u32, f64) {
        let u: f64 = self.rng.random();
        let mut acc = 0.0;
        let mut entry = self.spec.population.len() - 1;
        for (i, p) in self.spec.population.iter().enumerate() {
            acc += p.share;
            if u < acc {
                entry = i;
                break;
            }
        }
        let lane = self.spec.lanes[self.rng.random_range(0..self.spec.lanes.len())];
        let speed = match self.spec.spawn_speed {
            SpeedDist::Fixed(v) => v,
            SpeedDist::Uniform(lo, hi) => {
                if hi > lo {
                    self.rng.random_range(lo..=hi)
                } else {
                    lo
                }
            }
            SpeedDist::Normal {
                mean_mps: mean,
                sd_mps: sd,
                min_mps: min,
            } => {
                let z: f64 = self.rng.sample(rand_distr::StandardNormal);
                (mean + sd * z).max(min)
            }
        };
        (entry, lane, speed)
    }
}

/// The intervals of centre positions along the road where a vehicle of `length` at `speed`
/// would have a safe gap in `lane` (the road minus a forbidden zone around each vehicle there).
fn free_positions(world: &World, gap: &SafeGap, lane: u32, length: f64, speed: f64) -> Vec<(f64, f64)> {
    let mut forbidden: Vec<(f64, f64)> = world
        .on_road
        .iter()
        .map(|&i| (&world.vehicles[i as usize], &world.bodies[i as usize]))
        .filter(|(v, _)| v.lane == lane || v.target_lane() == lane)
        .map(|(_, b)| {
            let half = (b.length_m + length) / 2.0;
            // Behind b the newcomer follows it; ahead of b it leads it.
            let behind = half + gap.needed(speed, b.speed_x_mps);
            let ahead = half + gap.needed(b.speed_x_mps, speed);
            (b.x_m - behind, b.x_m + ahead)
        })
        .collect();
    forbidden.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut free = Vec::new();
    let mut start = length / 2.0;
    let end = world.road.length_m - length / 2.0;
    for (a, b) in forbidden {
        if a > start {
            free.push((start, a.min(end)));
        }
        start = start.max(b);
    }
    if end > start {
        free.push((start, end));
    }
    free.retain(|(a, b)| b > a);
    free
}

/// Is there room for a vehicle of `length` at `x` in `lane` at `speed`: a safe gap to the
/// nearest vehicle ahead and behind in that lane (docs/model.md, "Props and traffic runs")? A vehicle changing into
/// `lane` counts as in it: letting a fast car enter behind a car that is merging into its lane
/// made crashes out of spawning, not out of the drivers (seen at seed 10 of the density-6 run).
fn has_safe_gap(world: &World, gap: &SafeGap, lane: u32, x: f64, length: f64, speed: f64) -> bool {
    world.on_road.iter().all(|&i| {
        let (v, b) = (&world.vehicles[i as usize], &world.bodies[i as usize]);
        if v.lane != lane && v.target_lane() != lane {
            return true;
        }
        let bumper = (b.x_m - x).abs() - (b.length_m + length) / 2.0;
        if b.x_m >= x {
            bumper > gap.needed(speed, b.speed_x_mps)
        } else {
            bumper > gap.needed(b.speed_x_mps, speed)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::vehicles::plugin_vehicle;
    use crate::world::road::Road;
    use crate::world::vehicle::VehicleParams;

    /// One 4.508 m car at x = 500 m in lane 2 at 25 m/s on a 1000 m road.
    fn world() -> World {
        let road = Road {
            lanes: 3,
            lane_width_m: 3.3,
            length_m: 1000.0,
        };
        let car = plugin_vehicle(
            "a".into(),
            "p".into(),
            VehicleParams::default(),
            &road,
            2,
            500.0,
            25.0,
            25.0,
            0.5,
            0,
        );
        World::new(road, vec![car])
    }

    /// The safe gap is 2 m + 1.5 s · v + 3 s · closing speed (docs/model.md): a newcomer at
    /// 25 m/s behind the car needs 39.5 m of bumper gap, one at 30 m/s 2 + 45 + 15 = 62 m.
    #[test]
    fn safe_gaps_are_the_model_formula_in_both_directions() {
        let world = world();
        let gap = SafeGap::default();
        let len = 4.508;
        let x_behind = |bumper: f64| 500.0 - len - bumper;
        assert!(has_safe_gap(&world, &gap, 2, x_behind(39.6), len, 25.0));
        assert!(!has_safe_gap(&world, &gap, 2, x_behind(39.4), len, 25.0));
        assert!(has_safe_gap(&world, &gap, 2, x_behind(62.1), len, 30.0));
        assert!(!has_safe_gap(&world, &gap, 2, x_behind(61.9), len, 30.0));
        // Ahead of the car, the car is the follower: a slow newcomer needs its closing term.
        let x_ahead = |bumper: f64| 500.0 + len + bumper;
        assert!(has_safe_gap(
            &world,
            &gap,
            2,
            x_ahead(39.6 + 3.0 * 5.0),
            len,
            20.0
        ));
        assert!(!has_safe_gap(
            &world,
            &gap,
            2,
            x_ahead(39.4 + 3.0 * 5.0),
            len,
            20.0
        ));
        // Other lanes are free.
        assert!(has_safe_gap(&world, &gap, 1, 500.0, len, 25.0));
    }

    /// The free intervals are the road minus the car's forbidden zone, and every position in
    /// them has a safe gap.
    #[test]
    fn free_positions_are_exactly_where_the_gap_is_safe() {
        let world = world();
        let gap = SafeGap::default();
        let len = 4.508;
        let free = free_positions(&world, &gap, 2, len, 25.0);
        assert_eq!(free.len(), 2, "{free:?}");
        let (behind_end, ahead_start) = (free[0].1, free[1].0);
        assert!((behind_end - (500.0 - len - 39.5)).abs() < 1e-9, "{free:?}");
        assert!((ahead_start - (500.0 + len + 39.5)).abs() < 1e-9, "{free:?}");
        assert_eq!((free[0].0, free[1].1), (len / 2.0, 1000.0 - len / 2.0));
        for x in [free[0].0, behind_end - 0.01, ahead_start + 0.01, free[1].1] {
            assert!(has_safe_gap(&world, &gap, 2, x, len, 25.0), "x = {x}");
        }
        assert_eq!(
            free_positions(&world, &gap, 1, len, 25.0),
            [(len / 2.0, 1000.0 - len / 2.0)]
        );
    }
}

/// One flow entry's arrivals.
#[derive(Debug, Clone, PartialEq)]
pub(super) struct FlowEntry {
    pub road: usize,
    pub flow_vph: f64,
    /// When the next vehicle arrives (s).
    pub next_s: f64,
    /// Arrived and not yet entered.
    pub waiting: u32,
    pub entered: u32,
}

impl FlowEntry {
    /// The flow entries of a scenario's entries (none without flows). The first arrival is one
    /// headway in for uniform arrivals, as SUMO's first `vehsPerHour` vehicle departs at begin.
    pub(super) fn of(entries: &[TrafficEntry]) -> Vec<FlowEntry> {
        entries
            .iter()
            .filter_map(|e| {
                e.flow_vph.map(|flow_vph| FlowEntry {
                    road: e.road,
                    flow_vph,
                    next_s: 0.0,
                    waiting: 0,
                    entered: 0,
                })
            })
            .collect()
    }

    pub(super) fn headway_s(&self, arrivals: Arrivals, rng: &mut impl rand::Rng) -> f64 {
        let mean = 3600.0 / self.flow_vph;
        match arrivals {
            Arrivals::Uniform => mean,
            // Inverse transform; 1 - u is in (0, 1], so the logarithm is finite.
            Arrivals::Poisson => -mean * (1.0 - rng.random::<f64>()).ln(),
        }
    }
}
