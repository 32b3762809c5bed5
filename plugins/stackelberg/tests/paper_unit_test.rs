//! The paper's unit test (section IV.A, Table 1, Figures 7-10) at the decision level: the
//! observations the drivers have at the first tick, built by hand, and the decisions docs/model.md
//! expects from them. The engine runs the whole scenario (scenarios/paper/); this checks the
//! model alone, with every number worked out: the paper's model (`Config::paper()`, T(q) =
//! 3 - 2.5q over the joint placement), and at the end the same first decisions under the
//! defaults' gap acceptance (T ≥ T_lc, the cars where they are).
//!
//! Layout (docs/experiments.md, the unit tests): V1 in lane 2 at 100 km/h; V2 in lane 3,
//! 50 m behind, at 130 km/h; props at 100 km/h in lanes 1 and 2 at +60 m and in lane 3 at
//! +90 m. Every car is 4.508 m × 1.610 m (diagonal 4.787 m, D_suf = 7.180 m); d_v = 100 m.
//!
//! Run with `--nocapture` to see the payoff tables.

use laneplay_abi::{
    LP_NEIGHBOR_PRESENT, LP_SLOT_LEFT_LEADER, LP_SLOT_OWN_LEADER, LP_SLOT_RIGHT_FOLLOWER,
    LP_SLOT_RIGHT_LEADER, LpNeighbor, LpObservation,
};
use laneplay_stackelberg::{Action, Choice, Config, choose};

const LENGTH: f64 = 4.508;
const WIDTH: f64 = 1.610;
const KMH_100: f64 = 100.0 / 3.6;
const KMH_130: f64 = 130.0 / 3.6;

fn car(lane: u32, speed: f64, q: f64) -> LpObservation {
    LpObservation {
        vehicle_id: 1,
        lane,
        target_lane: lane,
        lane_count: 3,
        speed_mps: speed,
        desired_speed_mps: speed,
        length_m: LENGTH,
        width_m: WIDTH,
        disposition_q: q,
        visibility_m: 100.0,
        ..Default::default()
    }
}

/// A car of the same size at `rel_x` (centre to centre), as the engine's perception fills it.
fn put(o: &mut LpObservation, slot: usize, id: u64, lane: u32, rel_x: f64, speed: f64) {
    o.neighbors[slot] = LpNeighbor {
        flags: LP_NEIGHBOR_PRESENT,
        lane,
        vehicle_id: id,
        gap_m: rel_x.abs() - LENGTH,
        rel_x_m: rel_x,
        speed_mps: speed,
        length_m: LENGTH,
        width_m: WIDTH,
        ..Default::default()
    };
}

/// V1's first observation: the three props ahead, V2 behind on the right.
fn v1_at_start(q: f64) -> LpObservation {
    let mut o = car(2, KMH_100, q);
    put(&mut o, LP_SLOT_LEFT_LEADER, 11, 1, 60.0, KMH_100);
    put(&mut o, LP_SLOT_OWN_LEADER, 12, 2, 60.0, KMH_100);
    put(&mut o, LP_SLOT_RIGHT_LEADER, 13, 3, 90.0, KMH_100);
    put(&mut o, LP_SLOT_RIGHT_FOLLOWER, 2, 3, -50.0, KMH_130);
    o
}

fn decide(o: &LpObservation, what: &str) -> Choice {
    decide_with(&Config::paper(), o, what)
}

fn decide_with(config: &Config, o: &LpObservation, what: &str) -> Choice {
    let choice = choose(config, o).unwrap();
    let game = choice.game.unwrap();
    println!(
        "{what}: {} player(s), target lane {}",
        game.scene.players, choice.target_lane
    );
    print!("{}", game.table);
    for r in game.solution.responses {
        println!(
            "  if P1 {}: P2 answers {} (best {}), U1 counted on {:.2}",
            r.p1, r.p2, r.p2_best, r.u1_worst
        );
    }
    choice
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 0.01
}

/// Normal V1 (q = 0.5): α = 1, T = 1.75 s, c_lc = 20. A 2-player game with V2 as P2.
///   S: U_h = 60 - 4.508 = 55.49 (own-lane prop).
///   L: the lane-1 prop is as close: 55.49 + 0 - 20 = 35.49.
///   R: U_h = 90 - 4.508 = 85.49; margins: to V2 45.49 - (36.11 - 27.78) 1.75 - 7.18 = 23.73,
///      to the prop 85.49 - 7.18 = 78.31, both > 0 so U_l = 0; U1 = 85.49 - 20 = 65.49.
///   V2's answer to R: stay behind V1 (U2 = 45.49) or go to lane 2, now free up to its prop
///   110 - 4.508 = 105.49 m ahead (capped at d_v = 100): 100 - 20 = 80. It goes L, which does
///   not change U1 (its margin was positive anyway). P1 takes R: 65.49 > 55.49.
#[test]
fn normal_v1_changes_to_lane_3_at_the_first_tick() {
    let choice = decide(&v1_at_start(0.5), "V1 normal");
    assert_eq!(choice.target_lane, 3);
    let g = choice.game.unwrap();
    assert_eq!(g.scene.players, 2);
    assert_eq!(g.solution.chosen, [Action::R, Action::L, Action::S]);
    let u = g.solution.responses.map(|r| r.u1_worst);
    assert!(
        close(u[0], 35.49) && close(u[1], 55.49) && close(u[2], 65.49),
        "{u:?}"
    );
    assert!(close(g.table.get([Action::R, Action::L, Action::S])[1], 80.0));
    assert!(close(g.table.get([Action::R, Action::S, Action::S])[1], 45.49));
}

/// Cautious V1 (q = 0): α = 0.5 caps U_h at 50, T = 3 s, c_lc = 40.
///   S: min(55.49, 50) = 50.
///   R: min(85.49, 50) = 50; margin to V2 45.49 - 8.33 × 3 - 7.18 = 13.31 > 0, U_l = 0;
///      U1 = 50 - 40 = 10. L: 50 - 40 = 10. The open road in lane 3 is worth nothing more
///      to a driver content with 50 m, so it stays.
#[test]
fn cautious_v1_stays() {
    let choice = decide(&v1_at_start(0.0), "V1 cautious");
    assert_eq!(choice.target_lane, 2);
    let u = choice.game.unwrap().solution.responses.map(|r| r.u1_worst);
    assert!(
        close(u[0], 10.0) && close(u[1], 50.0) && close(u[2], 10.0),
        "{u:?}"
    );
}

/// Aggressive V1 (q = 1): α = 1.5, T = 0.5 s, no effort. R: 85.49 (below d_v) against S's
/// 55.49: it changes too, and sooner in the engine (T_lc = 3 s instead of 4.5 s).
#[test]
fn aggressive_v1_changes_to_lane_3() {
    let choice = decide(&v1_at_start(1.0), "V1 aggressive");
    assert_eq!(choice.target_lane, 3);
    assert!(close(choice.game.unwrap().solution.value, 85.49));
}

/// V2 at the first tick, any disposition: nothing visible ahead in lane 3 (the prop is 140 m
/// ahead, beyond d_v), so S already gives its full U_h; lane 2 has V1 45.49 m ahead. No
/// follower in lane 2: P1 alone. It stays.
#[test]
fn v2_stays_at_the_first_tick() {
    for q in [0.0, 0.5, 1.0] {
        let mut o = car(3, KMH_130, q);
        o.vehicle_id = 2;
        put(&mut o, LP_SLOT_LEFT_LEADER, 1, 2, 50.0, KMH_100);
        let choice = decide(&o, &format!("V2 q = {q}"));
        assert_eq!(choice.target_lane, 3, "q = {q}");
        assert_eq!(choice.game.unwrap().scene.players, 1);
    }
}

/// V2 once V1 is in lane 3 ahead of it, about 2 s in: V1 ~27 m ahead in lane 3, the lane-2
/// prop ~91 m ahead (gap 86.8), nothing else visible.
///   Normal V2 (α = 1, c_lc = 20): S 27 against L 86.8 - 20 = 66.8 (margin to the prop
///   86.8 - 8.33 × 1.75 - 7.18 > 0): it moves to lane 2, the paper's Figure 7 pattern.
///   Cautious V2 (α = 0.5, c_lc = 40): S 27 against L min(86.8, 50) - 40 = 10: it stays
///   behind V1 and drops back (Figure 8).
#[test]
fn v2_then_moves_to_lane_2_unless_cautious() {
    let behind_v1 = |q: f64| {
        let mut o = car(3, KMH_130, q);
        o.vehicle_id = 2;
        put(&mut o, LP_SLOT_OWN_LEADER, 1, 3, 27.0 + LENGTH, KMH_100);
        put(&mut o, LP_SLOT_LEFT_LEADER, 12, 2, 86.8 + LENGTH, KMH_100);
        o
    };
    assert_eq!(decide(&behind_v1(0.5), "V2 normal behind V1").target_lane, 2);
    assert_eq!(decide(&behind_v1(1.0), "V2 aggressive behind V1").target_lane, 2);
    assert_eq!(decide(&behind_v1(0.0), "V2 cautious behind V1").target_lane, 3);
}

/// The defaults judge eq. 10 over the whole change against the cars where they are. At the
/// first tick that changes no decision: the normal V1's margin to V2 over T_lc(0.5) = 4.5 s is
/// 45.49 - 8.33 × 4.5 - 7.18 = 0.83 > 0 (U_l still 0, U1(R) still 65.49); the aggressive one's
/// over 3 s is 13.3; the cautious V1 is charged 45.49 - 8.33 × 6 - 7.18 = -11.69 on R and stays
/// all the more (U1(R) = 50 - 11.69 - 40 = -1.69).
#[test]
fn the_defaults_gap_acceptance_keeps_the_first_decisions() {
    let defaults = Config::default();
    for (q, target, r) in [(0.5, 3, 65.49), (1.0, 3, 85.49), (0.0, 2, -1.69)] {
        let choice = decide_with(&defaults, &v1_at_start(q), &format!("V1 q = {q}, defaults"));
        assert_eq!(choice.target_lane, target, "q = {q}");
        let u = choice.game.unwrap().solution.responses[Action::R.index()].u1_worst;
        assert!(close(u, r), "q = {q}: U1(R) = {u}");
    }
}
