//! What each driver perceives: for the lanes to its left, its own lane and to its right, the
//! nearest leader and follower within its visibility distance d_v (paper II.A, III.D). This is
//! the observation handed to plugins, built once in the engine so every model sees the same
//! world.
//!
//! Three rules (docs/model.md, "Perception (II.A, III.D, Figure 4)"), each a scenario switch
//! (`[perception]`):
//! - Visibility: only vehicles within d_v (centre to centre along x) are seen.
//! - Boundary recognition (Figure 4): a vehicle is seen in the lane of its centre, and also in
//!   the adjacent lane once its recognition point has crossed the boundary into it. The point
//!   runs from the nearest front corner (attentive driver, q = 0) to the planar centre (q = 1),
//!   linear in q, on the other vehicle's rectangle magnified by 1 + 0.3(1 - q): an attentive
//!   driver reacts to a neighbour's lane change earlier.
//! - Noise: perceived gaps and speeds carry Gaussian errors σ_d = 0.02 d (0.5 + q) and
//!   σ_v = 0.3 m/s (0.5 + q), drawn from the driver's own seeded stream, so an inattentive
//!   driver misjudges more. d is the true bumper gap. A perceived gap never goes below zero
//!   while the true one is not (no phantom overlaps); rel_x moves with the gap.

use laneplay_abi::ffi::{
    LP_MERGING_LEFT, LP_MERGING_RIGHT, LP_MERGING_SLOTS, LP_NEIGHBOR_CHANGING_LEFT,
    LP_NEIGHBOR_CHANGING_RIGHT, LP_NEIGHBOR_PRESENT, LpNeighbor, LpObservation,
};
use rand::Rng;
use rand_distr::StandardNormal;

use crate::world::road::Road;
use crate::world::vehicle::Body;

pub mod network;

/// Default visibility distance d_v (docs/model.md, "Perception").
pub const DEFAULT_VISIBILITY_M: f64 = 100.0;

/// The switches and range of the perception model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerceptionModel {
    pub visibility_m: f64,
    pub noise: bool,
    pub boundary_recognition: bool,
    /// Lane-change cues (ABI 1.2): a neighbour's change is perceived from its lateral motion,
    /// and so is a vehicle two lanes away heading for the lane beside the driver.
    pub lane_change_cues: bool,
}

impl Default for PerceptionModel {
    fn default() -> Self {
        PerceptionModel {
            visibility_m: DEFAULT_VISIBILITY_M,
            noise: true,
            boundary_recognition: true,
            lane_change_cues: true,
        }
    }
}

/// How far a neighbour must have moved sideways into its lane change before a driver with
/// disposition `q` perceives it: 0.2 m for the attentive (q = 0) to 0.8 m for the inattentive
/// (q = 1), linear between (not in the paper; docs/model.md, "Perception").
pub fn lane_change_cue_m(q: f64) -> f64 {
    0.2 + 0.6 * q
}

/// Does an observer with disposition `q` perceive that `b` is changing lanes, and which way?
fn perceived_change(b: &Body, q: f64) -> Option<i8> {
    (b.changing != 0 && b.changed_m >= lane_change_cue_m(q)).then_some(b.changing)
}

/// Vehicles bucketed by the lane of their centre and sorted by (x, index). Buckets are reused
/// across ticks, so a tick allocates nothing once they have grown.
#[derive(Debug, Default)]
pub struct LaneIndex {
    /// Per lane, (x, index) of the bodies centred in it, by x then index: the searches read x
    /// from here, contiguous, not from the bodies.
    buckets: Vec<Vec<(f64, u32)>>,
    /// Per lane, the same for the bodies that might protrude into the lane below it ([0]) or
    /// above it ([1]) for some observer: the few a search of a neighbouring lane has to try
    /// (boundary recognition), instead of every body within visibility.
    edges: Vec<[Vec<(f64, u32)>; 2]>,
}

/// Magnification of the other vehicle's rectangle for the recognition test (Figure 4).
pub fn magnification(q: f64) -> f64 {
    1.0 + 0.3 * (1.0 - q)
}

/// Does an observer with disposition `q` see `b` in `lane`? Always in the lane of its centre;
/// in an adjacent lane once the recognition point has crossed the boundary into it.
pub fn seen_in_lane(road: &Road, b: &Body, lane: u32, q: f64, boundary_recognition: bool) -> bool {
    if b.lane == lane {
        return true;
    }
    if !boundary_recognition || b.lane.abs_diff(lane) != 1 {
        return false;
    }
    past_boundary(road, b, lane, q) > 0.0
}

/// How far the recognition point of `b` (centred in a lane beside `lane`) is past the boundary
/// into `lane`, for an observer with disposition `q`: positive when it is seen there.
fn past_boundary(road: &Road, b: &Body, lane: u32, q: f64) -> f64 {
    let k = magnification(q);
    let (s, c) = (b.sin_h, b.cos_h);
    // y of the two front corners of the magnified rectangle.
    let front_y = b.y_m + s * (k * b.length_m / 2.0);
    let half_across = c * (k * b.width_m / 2.0);
    let (left_corner_y, right_corner_y) = (front_y + half_across, front_y - half_across);
    if lane < b.lane {
        let corner = left_corner_y.max(right_corner_y);
        let point = (1.0 - q) * corner + q * b.y_m;
        point - road.boundary_y(lane)
    } else {
        let corner = left_corner_y.min(right_corner_y);
        let point = (1.0 - q) * corner + q * b.y_m;
        road.boundary_y(b.lane) - point
    }
}

/// Might some observer see `b` in `lane` (beside its own)? The recognition point is
/// y + (1 - q) k(q) D with k(q) = 1 + 0.3 (1 - q) and D fixed by the body's pose, so over
/// q in [0, 1] it lies furthest out at q = 0 (D > 0) or q = 1 (D ≤ 0); a micrometre of margin
/// keeps rounding on the side of trying.
fn might_protrude(road: &Road, b: &Body, lane: u32) -> bool {
    const MARGIN_M: f64 = 1e-6;
    past_boundary(road, b, lane, 0.0) > -MARGIN_M || past_boundary(road, b, lane, 1.0) > -MARGIN_M
}

impl LaneIndex {
    /// Bucket the bodies `on_road` names (indices into `bodies`).
    pub fn rebuild(&mut self, road: &Road, bodies: &[Body], on_road: &[u32]) {
        self.buckets.resize_with(road.lanes as usize, Vec::new);
        self.edges.resize_with(road.lanes as usize, Default::default);
        for b in self.buckets.iter_mut().chain(self.edges.iter_mut().flatten()) {
            b.clear();
        }
        for &i in on_road {
            let body = &bodies[i as usize];
            if !body.active {
                continue;
            }
            let at = (body.lane - 1) as usize;
            self.buckets[at].push((body.x_m, i));
            for (side, offset) in [(0, -1), (1, 1)] {
                if let Some(lane) = road.neighbor_lane(body.lane, offset)
                    && might_protrude(road, body, lane)
                {
                    self.edges[at][side].push((body.x_m, i));
                }
            }
        }
        for b in self.buckets.iter_mut().chain(self.edges.iter_mut().flatten()) {
            b.sort_unstable_by(|p, q| p.0.total_cmp(&q.0).then(p.1.cmp(&q.1)));
        }
    }

    /// The vehicle centred in `lane` nearest to `me` along x (within `visibility`; ties to the
    /// lower index) that the observer perceives changing `toward` (-1 left, +1 right).
    pub fn nearest_changing(
        &self,
        bodies: &[Body],
        me: usize,
        lane: u32,
        toward: i8,
        q: f64,
        visibility: f64,
    ) -> Option<u32> {
        let x = bodies[me].x_m;
        let bucket = &self.buckets[(lane - 1) as usize];
        let from = bucket.partition_point(|&(xj, _)| xj < x - visibility);
        let mut best: Option<(f64, u32)> = None;
        for &(xj, j) in &bucket[from..] {
            if xj > x + visibility {
                break;
            }
            if j as usize == me || perceived_change(&bodies[j as usize], q) != Some(toward) {
                continue;
            }
            let d = (xj - x).abs();
            if best.is_none_or(|(bd, bj)| d < bd || (d == bd && j < bj)) {
                best = Some((d, j));
            }
        }
        best.map(|(_, j)| j)
    }

    /// Nearest vehicle ahead of and behind `me` that the observer sees in `lane`, within
    /// `visibility` (centre distance). Candidates are the vehicles centred in `lane` and, with
    /// boundary recognition, those centred in the lanes beside it that protrude into it.
    #[allow(clippy::too_many_arguments)]
    pub fn leader_follower(
        &self,
        road: &Road,
        bodies: &[Body],
        me: usize,
        lane: u32,
        q: f64,
        model: &PerceptionModel,
    ) -> (Option<u32>, Option<u32>) {
        let x = bodies[me].x_m;
        let ahead = |&(xj, j): &(f64, u32)| xj > x || (xj == x && j as usize > me);
        let mut leader: Option<u32> = None;
        let mut follower: Option<u32> = None;
        let lanes = [
            Some(lane),
            road.neighbor_lane(lane, -1),
            road.neighbor_lane(lane, 1),
        ];
        for (n, bucket_lane) in lanes.into_iter().enumerate() {
            let Some(bucket_lane) = bucket_lane else { continue };
            if n > 0 && !model.boundary_recognition {
                break;
            }
            // Beside the lane, only the bodies that might protrude into it can be seen there:
            // the first one seen is the same as in the whole bucket.
            let at = (bucket_lane - 1) as usize;
            let bucket = match n {
                0 => &self.buckets[at],
                _ => &self.edges[at][usize::from(bucket_lane < lane)],
            };
            let split = bucket.partition_point(|e| !ahead(e));
            let visible = |e: &&(f64, u32)| (e.0 - x).abs() <= model.visibility_m;
            let sees = |e: &&(f64, u32)| {
                e.1 as usize != me
                    && seen_in_lane(road, &bodies[e.1 as usize], lane, q, model.boundary_recognition)
            };
            if let Some(&(_, j)) = bucket[split..].iter().take_while(visible).find(sees) {
                leader = Some(match leader {
                    Some(l) if !closer_ahead(bodies, j, l) => l,
                    _ => j,
                });
            }
            if let Some(&(_, j)) = bucket[..split].iter().rev().take_while(visible).find(sees) {
                follower = Some(match follower {
                    Some(f) if !closer_behind(bodies, j, f) => f,
                    _ => j,
                });
            }
        }
        (leader, follower)
    }
}

/// Is `a` a nearer leader than `b` (smaller x, then smaller index)?
fn closer_ahead(bodies: &[Body], a: u32, b: u32) -> bool {
    let (xa, xb) = (bodies[a as usize].x_m, bodies[b as usize].x_m);
    xa < xb || (xa == xb && a < b)
}

/// Is `a` a nearer follower than `b` (larger x, then larger index)?
fn closer_behind(bodies: &[Body], a: u32, b: u32) -> bool {
    let (xa, xb) = (bodies[a as usize].x_m, bodies[b as usize].x_m);
    xa > xb || (xa == xb && a > b)
}

/// Fill the neighbour slots of `obs` for driver `me` with disposition `q`, drawing perception
/// errors from `rng` when the model has noise on.
#[allow(clippy::too_many_arguments)]
pub fn observe_neighbors(
    road: &Road,
    index: &LaneIndex,
    bodies: &[Body],
    me: usize,
    q: f64,
    model: &PerceptionModel,
    rng: &mut impl Rng,
    obs: &mut LpObservation,
) {
    let own = bodies[me];
    for (slot_pair, offset) in [(0usize, -1i32), (2, 0), (4, 1)] {
        obs.neighbors[slot_pair] = LpNeighbor::default();
        obs.neighbors[slot_pair + 1] = LpNeighbor::default();
        let Some(lane) = road.neighbor_lane(own.lane, offset) else {
            continue;
        };
        let (leader, follower) = index.leader_follower(road, bodies, me, lane, q, model);
        for (slot, other) in [(slot_pair, leader), (slot_pair + 1, follower)] {
            let Some(j) = other else { continue };
            obs.neighbors[slot] = perceive(&own, &bodies[j as usize], j, lane, q, model, rng);
        }
    }
    obs.merging = [LpNeighbor::default(); LP_MERGING_SLOTS];
    if !model.lane_change_cues {
        return;
    }
    // Two lanes away, heading for the lane beside the driver: a merge into the same gap.
    for (slot, offset, toward) in [(LP_MERGING_LEFT, -2i32, 1i8), (LP_MERGING_RIGHT, 2, -1)] {
        let Some(lane) = road.neighbor_lane(own.lane, offset) else {
            continue;
        };
        if let Some(j) = index.nearest_changing(bodies, me, lane, toward, q, model.visibility_m) {
            obs.merging[slot] = perceive(&own, &bodies[j as usize], j, lane, q, model, rng);
        }
    }
}

/// What a driver with disposition `q` perceives of `b` (vehicle `j`) seen in `lane`: the gap
/// and speed with the model's noise, and the lane change it is perceived making.
#[allow(clippy::too_many_arguments)]
fn perceive(
    own: &Body,
    b: &Body,
    j: u32,
    lane: u32,
    q: f64,
    model: &PerceptionModel,
    rng: &mut impl Rng,
) -> LpNeighbor {
    let rel_x = b.x_m - own.x_m;
    let gap = rel_x.abs() - (b.length_m + own.length_m) / 2.0;
    let (mut gap_p, mut rel_x_p, mut speed_p) = (gap, rel_x, b.speed_x_mps);
    if model.noise {
        let e_d: f64 = rng.sample::<f64, _>(StandardNormal) * 0.02 * gap.abs() * (0.5 + q);
        let e_v: f64 = rng.sample::<f64, _>(StandardNormal) * 0.3 * (0.5 + q);
        gap_p = gap + e_d;
        if gap >= 0.0 {
            gap_p = gap_p.max(0.0);
        }
        rel_x_p = rel_x + rel_x.signum() * (gap_p - gap);
        speed_p = b.speed_x_mps + e_v;
    }
    let changing = match perceived_change(b, q).filter(|_| model.lane_change_cues) {
        Some(-1) => LP_NEIGHBOR_CHANGING_LEFT,
        Some(_) => LP_NEIGHBOR_CHANGING_RIGHT,
        None => 0,
    };
    LpNeighbor {
        flags: LP_NEIGHBOR_PRESENT | changing,
        lane,
        vehicle_id: j as u64,
        gap_m: gap_p,
        rel_x_m: rel_x_p,
        rel_y_m: b.y_m - own.y_m,
        speed_mps: speed_p,
        accel_mps2: b.accel_mps2,
        length_m: b.length_m,
        width_m: b.width_m,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use laneplay_abi::ffi::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn road(lanes: u32) -> Road {
        Road {
            lanes,
            lane_width_m: 3.3,
            length_m: 1000.0,
        }
    }

    fn body(x: f64, lane: u32, road: &Road) -> Body {
        Body {
            x_m: x,
            y_m: road.lane_center_y(lane),
            speed_x_mps: 20.0,
            length_m: 4.0,
            width_m: 1.6,
            lane,
            cos_h: 1.0,
            active: true,
            ..Default::default()
        }
    }

    /// Every body's index: all of them are on the road.
    fn all(bodies: &[Body]) -> Vec<u32> {
        (0..bodies.len() as u32).collect()
    }

    const EXACT: PerceptionModel = PerceptionModel {
        visibility_m: 100.0,
        noise: false,
        boundary_recognition: true,
        lane_change_cues: false,
    };

    fn observe(road: &Road, bodies: &[Body], me: usize, q: f64, model: &PerceptionModel) -> LpObservation {
        let mut index = LaneIndex::default();
        index.rebuild(road, bodies, &all(bodies));
        let mut obs = LpObservation::default();
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        observe_neighbors(road, &index, bodies, me, q, model, &mut rng, &mut obs);
        obs
    }

    fn id(obs: &LpObservation, s: usize) -> Option<u64> {
        obs.neighbors[s]
            .is_present()
            .then_some(obs.neighbors[s].vehicle_id)
    }

    /// The short lists hold every body some observer sees beside its lane: random poses near
    /// the boundaries, every q on a fine grid.
    #[test]
    fn every_body_seen_beside_its_lane_might_protrude() {
        let road = road(3);
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let (mut seen, mut listed) = (0, 0);
        for _ in 0..20_000 {
            let lane = rng.random_range(1..=3u32);
            let heading: f64 = rng.random_range(-0.4..0.4);
            let b = Body {
                y_m: road.lane_center_y(lane) + rng.random_range(-1.6..1.6),
                heading_rad: heading,
                sin_h: heading.sin(),
                cos_h: heading.cos(),
                length_m: rng.random_range(3.0..12.0),
                width_m: rng.random_range(1.4..2.6),
                lane,
                active: true,
                ..Default::default()
            };
            for offset in [-1, 1] {
                let Some(other) = road.neighbor_lane(lane, offset) else {
                    continue;
                };
                let might = might_protrude(&road, &b, other);
                listed += usize::from(might);
                for k in 0..=100 {
                    let q = f64::from(k) / 100.0;
                    if seen_in_lane(&road, &b, other, q, true) {
                        seen += 1;
                        assert!(might, "{b:?} seen in lane {other} at q = {q} but not listed");
                    }
                }
            }
        }
        assert!(seen > 1000 && listed > 100, "{seen} seen, {listed} listed");
    }

    #[test]
    fn slots_hold_nearest_leader_and_follower_per_lane() {
        let road = road(3);
        let bodies = vec![
            body(100.0, 2, &road), // me
            body(130.0, 2, &road), // own leader
            body(180.0, 2, &road), // further leader: not the nearest
            body(90.0, 2, &road),  // own follower
            body(250.0, 1, &road), // left leader, beyond visibility
            body(60.0, 1, &road),  // left follower
            body(100.0, 3, &road), // right: same x, higher index -> leader
        ];
        let obs = observe(&road, &bodies, 0, 0.5, &EXACT);
        assert_eq!(id(&obs, LP_SLOT_OWN_LEADER), Some(1));
        assert_eq!(id(&obs, LP_SLOT_OWN_FOLLOWER), Some(3));
        assert_eq!(id(&obs, LP_SLOT_LEFT_LEADER), None);
        assert_eq!(id(&obs, LP_SLOT_LEFT_FOLLOWER), Some(5));
        assert_eq!(id(&obs, LP_SLOT_RIGHT_LEADER), Some(6));
        assert_eq!(id(&obs, LP_SLOT_RIGHT_FOLLOWER), None);
        assert!((obs.neighbors[LP_SLOT_OWN_LEADER].gap_m - 26.0).abs() < 1e-12);
        assert_eq!(obs.neighbors[LP_SLOT_LEFT_FOLLOWER].lane, 1);
    }

    #[test]
    fn edge_lanes_have_no_outer_neighbours() {
        let road = road(1);
        let bodies = vec![body(0.0, 1, &road), body(10.0, 1, &road)];
        let obs = observe(&road, &bodies, 1, 0.5, &EXACT);
        assert!(!obs.neighbors[LP_SLOT_LEFT_FOLLOWER].is_present());
        assert!(!obs.neighbors[LP_SLOT_RIGHT_FOLLOWER].is_present());
        assert_eq!(id(&obs, LP_SLOT_OWN_FOLLOWER), Some(0));
    }

    /// Figure 4: a vehicle in lane 3 drifting left, its centre 1.0 m from its lane centre
    /// (lane 3 centre y = -6.6, boundary with lane 2 at y = -4.95). Its front-left corner, at
    /// heading 0, is at y = -5.6 + 0.8 k. The attentive driver (q = 0, k = 1.3) uses that corner:
    /// -5.6 + 1.04 = -4.56 > -4.95, so it sees the vehicle in lane 2 already. The inattentive one
    /// (q = 1) uses the centre, -5.6 < -4.95: not yet.
    #[test]
    fn attentive_drivers_see_a_lane_change_earlier() {
        let road = road(3);
        let me = body(100.0, 2, &road);
        let mut drifting = body(130.0, 3, &road);
        drifting.y_m = -5.6;
        let bodies = vec![me, drifting];
        let attentive = observe(&road, &bodies, 0, 0.0, &EXACT);
        assert_eq!(
            id(&attentive, LP_SLOT_OWN_LEADER),
            Some(1),
            "q = 0 sees it in lane 2"
        );
        assert_eq!(
            id(&attentive, LP_SLOT_RIGHT_LEADER),
            Some(1),
            "and still in lane 3"
        );
        let inattentive = observe(&road, &bodies, 0, 1.0, &EXACT);
        assert_eq!(id(&inattentive, LP_SLOT_OWN_LEADER), None, "q = 1 does not yet");
        assert_eq!(id(&inattentive, LP_SLOT_RIGHT_LEADER), Some(1));
        let off = PerceptionModel {
            boundary_recognition: false,
            ..EXACT
        };
        assert_eq!(
            id(&observe(&road, &bodies, 0, 0.0, &off), LP_SLOT_OWN_LEADER),
            None
        );
        // The threshold itself: with q = 0.5 the point is 0.5 (corner) + 0.5 (centre) with
        // k = 1.15: y = -5.6 + 0.5 · 0.8 · 1.15 = -5.14, short of the boundary.
        assert!(!seen_in_lane(&road, &drifting, 2, 0.5, true));
        drifting.y_m = -5.2; // point = -5.2 + 0.46 = -4.74 > -4.95
        assert!(seen_in_lane(&road, &drifting, 2, 0.5, true));
    }

    #[test]
    fn a_straddler_is_a_nearer_leader_than_one_centred_further_ahead() {
        let road = road(3);
        let mut cutting_in = body(120.0, 1, &road);
        cutting_in.y_m = -1.2; // front-right corner at -1.2 - 0.8·1.3 = -2.24 < -1.65
        let bodies = vec![body(100.0, 2, &road), body(150.0, 2, &road), cutting_in];
        let obs = observe(&road, &bodies, 0, 0.0, &EXACT);
        assert_eq!(id(&obs, LP_SLOT_OWN_LEADER), Some(2));
        assert_eq!(id(&obs, LP_SLOT_LEFT_LEADER), Some(2));
    }

    /// Errors scale with (0.5 + q): over many draws the spread of the perceived gap of a leader
    /// 50 m ahead is 0.02 · 50 · (0.5 + q) m and of its speed 0.3 (0.5 + q) m/s.
    #[test]
    fn noise_has_the_model_spread_and_is_seeded() {
        let road = road(1);
        let bodies = vec![body(0.0, 1, &road), body(54.0, 1, &road)]; // gap 50 m
        let noisy = PerceptionModel { noise: true, ..EXACT };
        let mut index = LaneIndex::default();
        index.rebuild(&road, &bodies, &all(&bodies));
        for q in [0.0, 1.0] {
            let mut rng = ChaCha8Rng::seed_from_u64(9);
            let (mut gaps, mut speeds) = (Vec::new(), Vec::new());
            for _ in 0..20_000 {
                let mut obs = LpObservation::default();
                observe_neighbors(&road, &index, &bodies, 0, q, &noisy, &mut rng, &mut obs);
                let n = obs.neighbors[LP_SLOT_OWN_LEADER];
                assert!(
                    (n.rel_x_m - n.gap_m - 4.0).abs() < 1e-9,
                    "rel_x moves with the gap"
                );
                gaps.push(n.gap_m);
                speeds.push(n.speed_mps);
            }
            let sd = |v: &[f64]| {
                let m = v.iter().sum::<f64>() / v.len() as f64;
                (v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / v.len() as f64).sqrt()
            };
            let (want_d, want_v) = (0.02 * 50.0 * (0.5 + q), 0.3 * (0.5 + q));
            assert!(
                (sd(&gaps) / want_d - 1.0).abs() < 0.03,
                "q {q}: σ_d {} want {want_d}",
                sd(&gaps)
            );
            assert!(
                (sd(&speeds) / want_v - 1.0).abs() < 0.03,
                "q {q}: σ_v {} want {want_v}",
                sd(&speeds)
            );
        }
        // Same seed, same draws.
        let draw = |seed| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let mut obs = LpObservation::default();
            observe_neighbors(&road, &index, &bodies, 0, 0.5, &noisy, &mut rng, &mut obs);
            obs.neighbors[LP_SLOT_OWN_LEADER].gap_m
        };
        assert_eq!(draw(3), draw(3));
        assert_ne!(draw(3), draw(4));
    }

    /// A neighbour's lane change is perceived once it has moved 0.2 m (q = 0) to 0.8 m (q = 1)
    /// sideways; before that, or with the cues off, no flag is set.
    #[test]
    fn a_lane_change_is_perceived_sooner_by_the_attentive() {
        let road = road(3);
        let cues = PerceptionModel {
            lane_change_cues: true,
            ..EXACT
        };
        let flags = |changing: i8, changed_m: f64, q: f64, model: &PerceptionModel| {
            let mut l = body(130.0, 2, &road);
            l.changing = changing;
            l.changed_m = changed_m;
            l.y_m -= changed_m;
            observe(&road, &[body(100.0, 2, &road), l], 0, q, model).neighbors[LP_SLOT_OWN_LEADER].flags
        };
        let right = LP_NEIGHBOR_PRESENT | LP_NEIGHBOR_CHANGING_RIGHT;
        assert_eq!(flags(1, 0.5, 0.0, &cues), right);
        assert_eq!(
            flags(1, 0.5, 1.0, &cues),
            LP_NEIGHBOR_PRESENT,
            "q = 1 needs 0.8 m"
        );
        assert_eq!(flags(1, 0.9, 1.0, &cues), right);
        assert_eq!(
            flags(1, 0.1, 0.0, &cues),
            LP_NEIGHBOR_PRESENT,
            "q = 0 needs 0.2 m"
        );
        assert_eq!(flags(1, 2.0, 0.0, &EXACT), LP_NEIGHBOR_PRESENT, "cues off");
        let left = LP_NEIGHBOR_PRESENT | LP_NEIGHBOR_CHANGING_LEFT;
        assert_eq!(flags(-1, 0.5, 0.0, &cues), left);
        assert_eq!(lane_change_cue_m(0.5), 0.5);
    }

    /// A driver in lane 1 sees a car in lane 3 changing left, towards lane 2, in its right merging
    /// slot (the nearer of two); a car in lane 3 that keeps its lane, or changes right, is not
    /// there, and neither is anything on the left of lane 1.
    #[test]
    fn a_merge_from_two_lanes_away_is_seen() {
        let road = road(3);
        let cues = PerceptionModel {
            lane_change_cues: true,
            ..EXACT
        };
        let merging = |x: f64, changing: i8| {
            let mut b = body(x, 3, &road);
            b.changing = changing;
            b.changed_m = 1.0;
            b
        };
        let bodies = vec![
            body(100.0, 1, &road),
            merging(140.0, -1),
            merging(110.0, -1),
            merging(101.0, 1),
            body(100.5, 3, &road),
            merging(250.0, -1),
        ];
        let obs = observe(&road, &bodies, 0, 0.5, &cues);
        let right = obs.merging[LP_MERGING_RIGHT];
        assert!(right.is_present());
        assert_eq!((right.vehicle_id, right.lane), (2, 3));
        assert_eq!(right.flags, LP_NEIGHBOR_PRESENT | LP_NEIGHBOR_CHANGING_LEFT);
        assert!((right.gap_m - 6.0).abs() < 1e-12);
        assert!(!obs.merging[LP_MERGING_LEFT].is_present());
        assert!(!observe(&road, &bodies, 0, 0.5, &EXACT).merging[LP_MERGING_RIGHT].is_present());
    }

    #[test]
    fn visibility_limits_what_is_seen() {
        let road = road(1);
        let bodies = vec![body(0.0, 1, &road), body(79.0, 1, &road), body(-81.0, 1, &road)];
        let near = PerceptionModel {
            visibility_m: 80.0,
            ..EXACT
        };
        let obs = observe(&road, &bodies, 0, 0.5, &near);
        assert_eq!(id(&obs, LP_SLOT_OWN_LEADER), Some(1));
        assert_eq!(id(&obs, LP_SLOT_OWN_FOLLOWER), None);
    }
}
