//! Run metrics beyond the collision counts: per-vehicle accumulators updated every step
//! (distance, time, jerk, time-to-collision, lane changes, crash and near-crash involvement)
//! and the per-plugin league table built from them at the end, so models that drive on the
//! same road can be compared on the same numbers.
//!
//! Definitions:
//! - vehicle miles: distance along the road (world x) driven by the plugin's vehicles.
//! - crashes / near crashes per MVMT: events the plugin's vehicles were involved in (an event
//!   between two vehicles of the same plugin counts once for it), per million vehicle miles.
//! - mean speed: distance over time, m/s.
//! - lane changes per km: started lane changes per km driven.
//! - minimum time-to-collision: over every step and every same-lane follower-leader pair within
//!   the collision broad phase where the follower is faster, gap / closing speed, s.
//! - RMS jerk: root mean square of the change of applied acceleration per physics step, m/s³.

use std::collections::BTreeMap;

use serde::Serialize;

pub const METRES_PER_MILE: f64 = 1609.344;

/// One vehicle's accumulators.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleStats {
    pub distance_m: f64,
    pub time_s: f64,
    pub jerk_sq_sum: f64,
    pub jerk_samples: u64,
    pub min_ttc_s: f64,
    pub lane_changes: u32,
    /// Lane changes given up (started ones, counted in `lane_changes` too).
    pub lane_change_aborts: u32,
    pub crashes: u32,
    pub near_crashes: u32,
    /// Highest I_col with any other vehicle where and when the run measures.
    pub peak_icol: f64,
    last_accel: Option<f64>,
}

impl Default for VehicleStats {
    fn default() -> Self {
        VehicleStats {
            distance_m: 0.0,
            time_s: 0.0,
            jerk_sq_sum: 0.0,
            jerk_samples: 0,
            min_ttc_s: f64::INFINITY,
            lane_changes: 0,
            lane_change_aborts: 0,
            crashes: 0,
            near_crashes: 0,
            peak_icol: 0.0,
            last_accel: None,
        }
    }
}

impl VehicleStats {
    /// Account one physics step of `dt` at world speed `speed_x` with applied `accel`.
    pub fn step(&mut self, speed_x: f64, accel: f64, dt: f64) {
        self.distance_m += speed_x.max(0.0) * dt;
        self.time_s += dt;
        if let Some(last) = self.last_accel {
            let jerk = (accel - last) / dt;
            self.jerk_sq_sum += jerk * jerk;
            self.jerk_samples += 1;
        }
        self.last_accel = Some(accel);
    }

    /// A step that is not measured (outside the section or before the warm-up): nothing is
    /// accounted, and the next measured step starts a new jerk series.
    pub fn pause(&mut self) {
        self.last_accel = None;
    }

    pub fn ttc(&mut self, ttc_s: f64) {
        self.min_ttc_s = self.min_ttc_s.min(ttc_s);
    }
}

/// Time-to-collision of a follower behind a leader in the same lane, when it is closing in.
pub fn time_to_collision(gap_m: f64, follower_speed: f64, leader_speed: f64) -> Option<f64> {
    let closing = follower_speed - leader_speed;
    (gap_m > 0.0 && closing > 0.0).then(|| gap_m / closing)
}

/// One row of the league table.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct PluginStats {
    pub plugin: String,
    pub vehicles: usize,
    pub vehicle_miles: f64,
    pub crashes: u64,
    pub near_crashes: u64,
    pub crashes_per_mvmt: f64,
    pub near_crashes_per_mvmt: f64,
    pub mean_speed_mps: f64,
    pub lane_changes: u64,
    pub lane_changes_per_km: f64,
    /// Of `lane_changes`, those given up.
    pub lane_change_aborts: u64,
    /// None when no vehicle of the plugin ever closed in on a leader.
    pub min_ttc_s: Option<f64>,
    pub rms_jerk_mps3: f64,
}

/// Per-vehicle facts the league table needs, in vehicle order.
#[derive(Debug, Clone, Copy)]
pub struct VehicleRow<'a> {
    pub plugin: &'a str,
    pub stats: &'a VehicleStats,
}

/// Aggregate per plugin (sorted by plugin id). Crashes between two vehicles of one plugin
/// count once for it: `shared` gives, per plugin, the number of such events to subtract.
pub fn league<'a>(
    rows: impl Iterator<Item = VehicleRow<'a>>,
    shared: &BTreeMap<String, (u64, u64)>,
) -> Vec<PluginStats> {
    #[derive(Default)]
    struct Acc {
        vehicles: usize,
        distance_m: f64,
        time_s: f64,
        crashes: u64,
        near: u64,
        lane_changes: u64,
        aborts: u64,
        min_ttc_s: f64,
        jerk_sq: f64,
        jerk_n: u64,
    }
    let mut by: BTreeMap<&str, Acc> = BTreeMap::new();
    for r in rows {
        let a = by.entry(r.plugin).or_insert_with(|| Acc {
            min_ttc_s: f64::INFINITY,
            ..Default::default()
        });
        a.vehicles += 1;
        a.distance_m += r.stats.distance_m;
        a.time_s += r.stats.time_s;
        a.crashes += r.stats.crashes as u64;
        a.near += r.stats.near_crashes as u64;
        a.lane_changes += r.stats.lane_changes as u64;
        a.aborts += r.stats.lane_change_aborts as u64;
        a.min_ttc_s = a.min_ttc_s.min(r.stats.min_ttc_s);
        a.jerk_sq += r.stats.jerk_sq_sum;
        a.jerk_n += r.stats.jerk_samples;
    }
    by.into_iter()
        .map(|(plugin, a)| {
            let (shared_crashes, shared_near) = shared.get(plugin).copied().unwrap_or((0, 0));
            let crashes = a.crashes - shared_crashes.min(a.crashes);
            let near = a.near - shared_near.min(a.near);
            let miles = a.distance_m / METRES_PER_MILE;
            let per_mvmt = |n: u64| if miles > 0.0 { n as f64 / miles * 1e6 } else { 0.0 };
            PluginStats {
                plugin: plugin.to_string(),
                vehicles: a.vehicles,
                vehicle_miles: miles,
                crashes,
                near_crashes: near,
                crashes_per_mvmt: per_mvmt(crashes),
                near_crashes_per_mvmt: per_mvmt(near),
                mean_speed_mps: if a.time_s > 0.0 {
                    a.distance_m / a.time_s
                } else {
                    0.0
                },
                lane_changes: a.lane_changes,
                lane_changes_per_km: if a.distance_m > 0.0 {
                    a.lane_changes as f64 / (a.distance_m / 1000.0)
                } else {
                    0.0
                },
                lane_change_aborts: a.aborts,
                min_ttc_s: a.min_ttc_s.is_finite().then_some(a.min_ttc_s),
                rms_jerk_mps3: if a.jerk_n > 0 {
                    (a.jerk_sq / a.jerk_n as f64).sqrt()
                } else {
                    0.0
                },
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_accumulate_distance_jerk_and_ttc() {
        let mut s = VehicleStats::default();
        // 1 s at 20 m/s, acceleration stepping 0 -> 1 m/s² once: one jerk sample of 100 m/s³
        // among 99.
        for k in 0..100 {
            s.step(20.0, if k < 50 { 0.0 } else { 1.0 }, 0.01);
        }
        assert!((s.distance_m - 20.0).abs() < 1e-9);
        assert!((s.time_s - 1.0).abs() < 1e-9);
        assert_eq!(s.jerk_samples, 99);
        assert!((s.jerk_sq_sum - 100.0 * 100.0).abs() < 1e-6);
        assert_eq!(time_to_collision(10.0, 25.0, 20.0), Some(2.0));
        assert_eq!(time_to_collision(10.0, 20.0, 25.0), None);
        assert_eq!(time_to_collision(-1.0, 25.0, 20.0), None);
        s.ttc(3.0);
        s.ttc(5.0);
        assert_eq!(s.min_ttc_s, 3.0);
    }

    #[test]
    fn league_aggregates_per_plugin() {
        let a = VehicleStats {
            distance_m: METRES_PER_MILE,
            time_s: 60.0,
            crashes: 1,
            lane_changes: 2,
            min_ttc_s: 4.0,
            ..Default::default()
        };
        let mut b = a;
        b.min_ttc_s = 2.0;
        b.crashes = 1;
        let c = VehicleStats {
            distance_m: 500.0,
            time_s: 20.0,
            ..Default::default()
        };
        let rows = [
            VehicleRow {
                plugin: "x",
                stats: &a,
            },
            VehicleRow {
                plugin: "x",
                stats: &b,
            },
            VehicleRow {
                plugin: "y",
                stats: &c,
            },
        ];
        // a and b crashed into each other: one crash for plugin x, not two.
        let shared = BTreeMap::from([("x".to_string(), (1, 0))]);
        let t = league(rows.into_iter(), &shared);
        assert_eq!(t.len(), 2);
        let x = &t[0];
        assert_eq!((x.plugin.as_str(), x.vehicles, x.crashes), ("x", 2, 1));
        assert!((x.vehicle_miles - 2.0).abs() < 1e-12);
        assert!((x.crashes_per_mvmt - 0.5e6).abs() < 1e-6);
        assert!((x.mean_speed_mps - 2.0 * METRES_PER_MILE / 120.0).abs() < 1e-9);
        assert!((x.lane_changes_per_km - 4.0 / (2.0 * METRES_PER_MILE / 1000.0)).abs() < 1e-9);
        assert_eq!(x.min_ttc_s, Some(2.0));
        assert_eq!(t[1].min_ttc_s, None);
        assert_eq!(t[1].mean_speed_mps, 25.0);
    }
}
