//! The paper's utilities (section III.C) for one player in one joint placement: headway
//! (eq. 9), lane-change feasibility (eq. 10) and their sum (eq. 11), with docs/model.md's
//! lane-change effort and its "negative part only" reading of eq. 10.
//!
//! Every utility is in metres: of open road ahead, less the shortfall of a safe gap.

use crate::config::Config;

/// How P1 values one player's outcomes: the disposition-dependent constants of eq. 9-11.
/// P1 uses its own q for itself and `assumed_q` for P2 and P3, whose q it cannot know, so the
/// payoffs are P1's model of the game, not shared ones (paper III.B).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlayerModel {
    /// The disposition used, 0 cautious .. 1 aggressive.
    pub q: f64,
    /// Visibility distance d_v, m.
    pub d_v: f64,
    /// α(q) d_v, the most headway utility eq. 9 can give, m.
    pub headway_cap: f64,
    /// T(q), s.
    pub prediction_time: f64,
    /// D_suf, m: the room a lane change needs.
    pub d_suf: f64,
    /// c_lc(q), m of utility.
    pub lane_change_cost: f64,
    /// Eq. 10 as printed (`literal_ul`).
    pub literal_ul: bool,
    /// A competitor beside the player (gap < 0) makes the change infeasible.
    pub occupied_infeasible: bool,
    /// Eq. 10 against the cars in the target lane now (`Config::gaps_now`).
    pub gaps_now: bool,
}

impl PlayerModel {
    /// The model of a player with disposition `q` and a `length` × `width` m rectangle.
    pub fn new(config: &Config, q: f64, d_v: f64, length: f64, width: f64) -> PlayerModel {
        PlayerModel {
            q,
            d_v,
            headway_cap: config.alpha.alpha(q) * d_v,
            prediction_time: config.prediction_time(q),
            d_suf: config.d_suf_diagonals * length.hypot(width),
            lane_change_cost: config.lane_change_cost(q),
            literal_ul: config.literal_ul,
            occupied_infeasible: config.occupied_infeasible,
            gaps_now: config.gaps_now,
        }
    }
}

/// A vehicle in the lane a player ends in: its bumper-to-bumper gap to the player and its speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Competitor {
    /// m, negative when the rectangles overlap along x.
    pub gap: f64,
    /// m/s.
    pub speed: f64,
}

/// U_h, eq. 9: min(d_r, α(q) d_v), d_r the gap to the nearest vehicle ahead, d_v when there
/// is none. A vehicle farther than d_v ahead counts as none (d_r is capped at d_v): the paper
/// ignores what lies beyond the visibility distance, and otherwise a far leader that P1 can
/// place for a follower would be worth more than an empty lane.
pub fn headway_utility(model: &PlayerModel, leader_gap: Option<f64>) -> f64 {
    let d_r = leader_gap.map_or(model.d_v, |gap| gap.min(model.d_v));
    d_r.min(model.headway_cap)
}

/// U_l, eq. 10, for a player at `speed` changing into a lane whose nearest follower and leader
/// (after the joint placement) are given: the smaller of
/// `gap - (v_follower - v) T(q) - D_suf` and `gap - (v - v_leader) T(q) - D_suf`.
///
/// With no competitor there is no collision risk, so U_l = 0. Unless `literal_ul`, only the
/// negative part counts (docs/model.md): a safe gap makes a lane change feasible, not desirable.
///
/// With `occupied_infeasible` (the default) a competitor that overlaps the player along x
/// (gap < 0: it is beside it) makes the change -∞, like leaving the road: the space is taken.
/// Eq. 10 alone charges that only gap - v_r T - D_suf, about -7 m for two cars side by side,
/// which a 30 m headway gain outweighs: in the normal/normal unit test that had V2 steer into V1
/// beside it at t = 13.8 s and crash at 16.1 s.
pub fn lane_change_utility(
    model: &PlayerModel,
    speed: f64,
    follower: Option<Competitor>,
    leader: Option<Competitor>,
) -> f64 {
    let occupied = |c: &Competitor| model.occupied_infeasible && c.gap < 0.0;
    if follower.iter().chain(leader.iter()).any(occupied) {
        return f64::NEG_INFINITY;
    }
    let margin =
        |c: Competitor, closing_speed: f64| c.gap - closing_speed * model.prediction_time - model.d_suf;
    let from_follower = follower.map(|f| margin(f, f.speed - speed));
    let from_leader = leader.map(|l| margin(l, speed - l.speed));
    let u_l = match (from_follower, from_leader) {
        (None, None) => return 0.0,
        (Some(f), None) => f,
        (None, Some(l)) => l,
        (Some(f), Some(l)) => f.min(l),
    };
    if model.literal_ul { u_l } else { u_l.min(0.0) }
}

/// One player's utility in one joint action, by term, so a trace can show why.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Terms {
    /// U_h, eq. 9 (-∞ off the road).
    pub headway: f64,
    /// U_l, eq. 10 (0 going straight).
    pub lane_change: f64,
    /// c_lc (0 going straight).
    pub effort: f64,
}

impl Terms {
    /// Leaving the road (left of lane 1, right of the last lane): the centre line or the
    /// shoulder, which the paper gives the least payoff (III.F).
    pub const OFF_ROAD: Terms = Terms {
        headway: f64::NEG_INFINITY,
        lane_change: 0.0,
        effort: 0.0,
    };

    /// U = U_h + U_l - c_lc (eq. 11 plus docs/model.md's effort).
    pub fn total(&self) -> f64 {
        self.headway + self.lane_change - self.effort
    }
}

/// Eq. 11 for a player at `speed` that ends in a lane with the given nearest `leader` and
/// `follower`; `changes_lane` says whether it got there by a lane change.
pub fn utility(
    model: &PlayerModel,
    speed: f64,
    changes_lane: bool,
    leader: Option<Competitor>,
    follower: Option<Competitor>,
) -> Terms {
    let headway = headway_utility(model, leader.map(|l| l.gap));
    if !changes_lane {
        return Terms {
            headway,
            lane_change: 0.0,
            effort: 0.0,
        };
    }
    Terms {
        headway,
        lane_change: lane_change_utility(model, speed, follower, leader),
        effort: model.lane_change_cost,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::AlphaShape;

    /// A 3 m × 4 m rectangle has a 5 m diagonal, so D_suf = 1.5 × 5 = 7.5 m.
    fn model(q: f64) -> PlayerModel {
        PlayerModel::new(&Config::paper(), q, 100.0, 3.0, 4.0)
    }

    fn c(gap: f64, speed: f64) -> Option<Competitor> {
        Some(Competitor { gap, speed })
    }

    #[test]
    fn model_constants_by_disposition() {
        let m = model(0.5);
        assert_eq!(m.headway_cap, 100.0); // α = 1
        assert_eq!(m.prediction_time, 1.75); // 3 - 2.5 × 0.5
        assert_eq!(m.d_suf, 7.5);
        assert_eq!(m.lane_change_cost, 20.0); // (1 - 0.5) × 40
        let cautious = model(0.0);
        assert_eq!(
            (
                cautious.headway_cap,
                cautious.prediction_time,
                cautious.lane_change_cost
            ),
            (50.0, 3.0, 40.0)
        );
        let aggressive = model(1.0);
        assert_eq!(
            (
                aggressive.headway_cap,
                aggressive.prediction_time,
                aggressive.lane_change_cost
            ),
            (150.0, 0.5, 0.0)
        );
    }

    #[test]
    fn headway_is_capped_at_alpha_d_v() {
        // Normal driver, cap 100 m: a 55.5 m gap counts in full, an empty lane is d_v = 100.
        assert_eq!(headway_utility(&model(0.5), Some(55.5)), 55.5);
        assert_eq!(headway_utility(&model(0.5), None), 100.0);
        // Cautious, cap α(0) d_v = 50 m: more road than 50 m is worth nothing more.
        assert_eq!(headway_utility(&model(0.0), Some(55.5)), 50.0);
        assert_eq!(headway_utility(&model(0.0), Some(30.0)), 30.0);
        // Aggressive, cap 150 m, but an empty lane is only d_v = 100 m and so is a leader
        // 120 m ahead (beyond sight counts as none).
        assert_eq!(headway_utility(&model(1.0), None), 100.0);
        assert_eq!(headway_utility(&model(1.0), Some(120.0)), 100.0);
        // The tailgater's α(1) = 0.5: cap 50 m.
        let config = Config {
            alpha: AlphaShape::Decreasing,
            ..Config::paper()
        };
        let tailgater = PlayerModel::new(&config, 1.0, 100.0, 3.0, 4.0);
        assert_eq!(headway_utility(&tailgater, Some(80.0)), 50.0);
        // Overlap: a negative gap is a negative utility.
        assert_eq!(headway_utility(&model(0.5), Some(-1.0)), -1.0);
    }

    #[test]
    fn lane_change_margin_to_follower_and_leader() {
        let m = model(0.5); // T = 1.75 s, D_suf = 7.5 m
        // Follower 20 m behind at 30 m/s, me at 25: 20 - (30 - 25) 1.75 - 7.5 = 3.75 > 0.
        let follower = c(20.0, 30.0);
        assert_eq!(lane_change_utility(&m, 25.0, follower, None), 0.0);
        // Leader 10 m ahead at 20 m/s: 10 - (25 - 20) 1.75 - 7.5 = -6.25.
        let leader = c(10.0, 20.0);
        assert_eq!(lane_change_utility(&m, 25.0, None, leader), -6.25);
        // Both: the smaller.
        assert_eq!(lane_change_utility(&m, 25.0, follower, leader), -6.25);
        // An empty lane: no risk.
        assert_eq!(lane_change_utility(&m, 25.0, None, None), 0.0);
        // A leader pulling away helps: 10 - (25 - 30) 1.75 - 7.5 = 11.25, floored to 0.
        assert_eq!(lane_change_utility(&m, 25.0, None, c(10.0, 30.0)), 0.0);
        // The cautious driver looks further ahead: 20 - 5 × 3 - 7.5 = -2.5.
        assert_eq!(lane_change_utility(&model(0.0), 25.0, follower, None), -2.5);
    }

    #[test]
    fn literal_ul_keeps_the_bonus() {
        let config = Config {
            literal_ul: true,
            ..Config::paper()
        };
        let m = PlayerModel::new(&config, 0.5, 100.0, 3.0, 4.0);
        assert_eq!(lane_change_utility(&m, 25.0, c(20.0, 30.0), None), 3.75);
        assert_eq!(lane_change_utility(&m, 25.0, c(20.0, 30.0), c(10.0, 20.0)), -6.25);
        assert_eq!(lane_change_utility(&m, 25.0, None, None), 0.0);
    }

    /// A car beside the player in the target lane (gap -4.37 m: the normal/normal case that
    /// crashed) makes the change infeasible by default; eq. 10 alone gives
    /// -4.37 - (30.2 - 28.1)·1.75 - D_suf(7.5) = -15.545 here.
    #[test]
    fn a_car_alongside_makes_the_change_infeasible() {
        let m = model(0.5);
        assert_eq!(
            lane_change_utility(&m, 30.2, None, c(-4.37, 28.1)),
            f64::NEG_INFINITY
        );
        assert_eq!(
            lane_change_utility(&m, 28.1, c(-0.01, 30.2), None),
            f64::NEG_INFINITY
        );
        // Touching bumpers (gap 0) is not overlap: only the margin deficit counts.
        assert!(lane_change_utility(&m, 25.0, c(0.0, 25.0), None).is_finite());
        let literal = PlayerModel::new(
            &Config {
                occupied_infeasible: false,
                ..Config::paper()
            },
            0.5,
            100.0,
            3.0,
            4.0,
        );
        let u = lane_change_utility(&literal, 30.2, None, c(-4.37, 28.1));
        assert!((u - (-4.37 - 2.1 * 1.75 - 7.5)).abs() < 1e-9, "{u}");
    }

    #[test]
    fn total_adds_headway_and_margin_and_charges_the_effort() {
        let m = model(0.5);
        // Straight: U_h only, the follower does not matter.
        let straight = utility(&m, 25.0, false, c(40.0, 25.0), c(1.0, 40.0));
        assert_eq!(
            straight,
            Terms {
                headway: 40.0,
                lane_change: 0.0,
                effort: 0.0
            }
        );
        assert_eq!(straight.total(), 40.0);
        // Lane change behind a leader 10 m ahead at 20 m/s: 10 + (-6.25) - 20 = -16.25.
        let change = utility(&m, 25.0, true, c(10.0, 20.0), c(20.0, 30.0));
        assert_eq!(change.total(), -16.25);
        // Into an empty lane: d_v - c_lc = 100 - 20 = 80.
        assert_eq!(utility(&m, 25.0, true, None, None).total(), 80.0);
        // Aggressive: no effort, 100 m of road.
        assert_eq!(utility(&model(1.0), 25.0, true, None, None).total(), 100.0);
        // c0 = 0 is the paper's form.
        let paper = Config {
            c0: 0.0,
            ..Config::paper()
        };
        let m = PlayerModel::new(&paper, 0.0, 100.0, 3.0, 4.0);
        assert_eq!(utility(&m, 25.0, true, None, None).total(), 50.0);
        assert_eq!(Terms::OFF_ROAD.total(), f64::NEG_INFINITY);
    }
}
