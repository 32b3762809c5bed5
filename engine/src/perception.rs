//! What each driver perceives: for the lanes to its left, its own lane and to its right, the
//! nearest leader and follower within its visibility distance d_v (paper II.A, III.D). This is
//! the observation handed to plugins, built once in the engine so every model sees the same
//! world.
//!
//! A vehicle is attributed to the lane that contains its centre. The observation leaves room for
//! the perception errors and the boundary-recognition rule of MODEL.md (σ_d, σ_v, Figure 4):
//! every neighbour field is "as perceived", and `lp_neighbor.lane` is the lane the driver sees
//! it in; those rules arrive with the Stackelberg model.

use crate::road::Road;
use crate::vehicle::Body;
use laneplay_abi::ffi::{LP_NEIGHBOR_PRESENT, LpNeighbor, LpObservation};

/// Default visibility distance d_v (MODEL.md).
pub const DEFAULT_VISIBILITY_M: f64 = 100.0;

/// Vehicles bucketed by lane and sorted by (x, index). Buckets are reused across ticks, so a
/// tick allocates nothing once they have grown.
#[derive(Debug, Default)]
pub struct LaneIndex {
    buckets: Vec<Vec<u32>>,
}

impl LaneIndex {
    pub fn rebuild(&mut self, road: &Road, bodies: &[Body]) {
        self.buckets.resize_with(road.lanes as usize, Vec::new);
        for b in &mut self.buckets {
            b.clear();
        }
        for (i, body) in bodies.iter().enumerate() {
            self.buckets[(body.lane - 1) as usize].push(i as u32);
        }
        for b in &mut self.buckets {
            b.sort_unstable_by(|&p, &q| {
                bodies[p as usize]
                    .x
                    .total_cmp(&bodies[q as usize].x)
                    .then(p.cmp(&q))
            });
        }
    }

    /// Nearest vehicle ahead of and behind `me` in `lane` within `visibility` (centre distance).
    pub fn leader_follower(
        &self,
        bodies: &[Body],
        me: usize,
        lane: u32,
        visibility: f64,
    ) -> (Option<u32>, Option<u32>) {
        let bucket = &self.buckets[(lane - 1) as usize];
        let x = bodies[me].x;
        // First index that is "ahead of me" in (x, index) order.
        let split = bucket.partition_point(|&j| {
            let xj = bodies[j as usize].x;
            xj < x || (xj == x && (j as usize) <= me)
        });
        let leader = bucket[split..]
            .first()
            .copied()
            .filter(|&j| bodies[j as usize].x - x <= visibility);
        let follower = bucket[..split]
            .iter()
            .rev()
            .find(|&&j| j as usize != me)
            .copied()
            .filter(|&j| x - bodies[j as usize].x <= visibility);
        (leader, follower)
    }
}

/// Fill the neighbour slots of `obs` for driver `me` (ground truth; see the module doc).
pub fn observe_neighbors(
    road: &Road,
    index: &LaneIndex,
    bodies: &[Body],
    me: usize,
    visibility: f64,
    obs: &mut LpObservation,
) {
    let own = bodies[me];
    for (slot_pair, offset) in [(0usize, -1i32), (2, 0), (4, 1)] {
        obs.neighbors[slot_pair] = LpNeighbor::default();
        obs.neighbors[slot_pair + 1] = LpNeighbor::default();
        let Some(lane) = road.neighbor_lane(own.lane, offset) else {
            continue;
        };
        let (leader, follower) = index.leader_follower(bodies, me, lane, visibility);
        for (slot, other) in [(slot_pair, leader), (slot_pair + 1, follower)] {
            if let Some(j) = other {
                let b = bodies[j as usize];
                let rel_x = b.x - own.x;
                obs.neighbors[slot] = LpNeighbor {
                    flags: LP_NEIGHBOR_PRESENT,
                    lane,
                    vehicle_id: j as u64,
                    gap_m: rel_x.abs() - (b.length + own.length) / 2.0,
                    rel_x_m: rel_x,
                    rel_y_m: b.y - own.y,
                    speed_mps: b.speed_x,
                    accel_mps2: b.accel,
                    length_m: b.length,
                    width_m: b.width,
                };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use laneplay_abi::ffi::*;

    fn body(x: f64, lane: u32, road: &Road) -> Body {
        Body {
            x,
            y: road.lane_center_y(lane),
            speed_x: 20.0,
            length: 4.0,
            width: 1.6,
            lane,
            ..Default::default()
        }
    }

    #[test]
    fn slots_hold_nearest_leader_and_follower_per_lane() {
        let road = Road {
            lanes: 3,
            lane_width_m: 3.3,
            length_m: 1000.0,
        };
        let bodies = vec![
            body(100.0, 2, &road), // me
            body(130.0, 2, &road), // own leader
            body(180.0, 2, &road), // further leader: not the nearest
            body(90.0, 2, &road),  // own follower
            body(250.0, 1, &road), // left leader, beyond visibility
            body(60.0, 1, &road),  // left follower
            body(100.0, 3, &road), // right: same x, higher index -> leader
        ];
        let mut index = LaneIndex::default();
        index.rebuild(&road, &bodies);
        let mut obs = LpObservation::default();
        observe_neighbors(&road, &index, &bodies, 0, 100.0, &mut obs);
        let id = |s: usize| {
            obs.neighbors[s]
                .is_present()
                .then_some(obs.neighbors[s].vehicle_id)
        };
        assert_eq!(id(LP_SLOT_OWN_LEADER), Some(1));
        assert_eq!(id(LP_SLOT_OWN_FOLLOWER), Some(3));
        assert_eq!(id(LP_SLOT_LEFT_LEADER), None);
        assert_eq!(id(LP_SLOT_LEFT_FOLLOWER), Some(5));
        assert_eq!(id(LP_SLOT_RIGHT_LEADER), Some(6));
        assert_eq!(id(LP_SLOT_RIGHT_FOLLOWER), None);
        assert!((obs.neighbors[LP_SLOT_OWN_LEADER].gap_m - 26.0).abs() < 1e-12);
        assert_eq!(obs.neighbors[LP_SLOT_LEFT_FOLLOWER].lane, 1);
    }

    #[test]
    fn edge_lanes_have_no_outer_neighbours() {
        let road = Road {
            lanes: 1,
            lane_width_m: 3.3,
            length_m: 1000.0,
        };
        let bodies = vec![body(0.0, 1, &road), body(10.0, 1, &road)];
        let mut index = LaneIndex::default();
        index.rebuild(&road, &bodies);
        let mut obs = LpObservation::default();
        observe_neighbors(&road, &index, &bodies, 1, 100.0, &mut obs);
        assert!(!obs.neighbors[LP_SLOT_LEFT_FOLLOWER].is_present());
        assert!(!obs.neighbors[LP_SLOT_RIGHT_FOLLOWER].is_present());
        assert_eq!(obs.neighbors[LP_SLOT_OWN_FOLLOWER].vehicle_id, 0);
    }
}
