//! The 3-person Stackelberg game of paper III.E, solved by backward induction over a payoff
//! table of at most 27 joint actions.
//!
//! ```text
//! S3(γ1; γ2) = argmax_γ3 U3(γ1, γ2, γ3)
//! S2(γ1)     = argmax_γ2 min_{γ3 ∈ S3(γ1; γ2)} U2(γ1, γ2, γ3)
//! γ1*        = argmax_γ1 min_{γ2 ∈ S2(γ1)} min_{γ3 ∈ S3(γ1; γ2)} U1(γ1, γ2, γ3)
//! ```
//!
//! When a follower is indifferent between several answers, P1 counts on the worst of them for
//! itself (the min runs over every tied answer: the pessimistic reading of the equilibrium
//! equations, and what they say as printed). The answers P1 *predicts* and the action it takes
//! are then picked from the tied sets by the paper's order: straight over a lane change, and
//! between L and R the lower lane number, which is always L.
//!
//! [`solve`] is a pure function of a `Copy` table and allocates nothing: it runs for every
//! vehicle at every decision tick.

use std::fmt;

/// A player's action: change towards lane 1 (`L`), keep the lane (`S`), change towards the
/// last lane (`R`). The discriminant indexes the payoff table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Action {
    /// Towards lane 1, the leftmost.
    L = 0,
    /// Keep the lane.
    S = 1,
    /// Towards the last lane.
    R = 2,
}

impl Action {
    /// In table order.
    pub const ALL: [Action; 3] = [Action::L, Action::S, Action::R];
    /// The tie-break order: straight first, then the lower lane number.
    pub const PREFERENCE: [Action; 3] = [Action::S, Action::L, Action::R];

    /// Index into the payoff table.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The change of lane number.
    pub fn lane_delta(self) -> i32 {
        self as i32 - 1
    }

    /// "L", "S" or "R".
    pub fn as_str(self) -> &'static str {
        match self {
            Action::L => "L",
            Action::S => "S",
            Action::R => "R",
        }
    }
}

impl fmt::Display for Action {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A set of actions (a bit per action), e.g. the tied best answers S2(γ1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct ActionSet(u8);

impl ActionSet {
    /// No action.
    pub const EMPTY: ActionSet = ActionSet(0);
    /// {L, S, R}.
    pub const ALL: ActionSet = ActionSet(0b111);
    /// {S}: the only "action" of a player who is not in the game.
    pub const STRAIGHT: ActionSet = ActionSet(1 << Action::S as u8);

    /// The set holding the given actions.
    pub fn of(actions: &[Action]) -> ActionSet {
        actions.iter().fold(ActionSet::EMPTY, |s, &a| s.with(a))
    }

    /// This set plus `a`.
    pub fn with(self, a: Action) -> ActionSet {
        ActionSet(self.0 | 1 << a as u8)
    }

    /// Whether `a` is in the set.
    pub fn contains(self, a: Action) -> bool {
        self.0 & (1 << a as u8) != 0
    }

    /// Whether the set is empty.
    pub fn is_empty(self) -> bool {
        self.0 == 0
    }

    /// The members in table order (L, S, R).
    pub fn iter(self) -> impl Iterator<Item = Action> {
        Action::ALL.into_iter().filter(move |&a| self.contains(a))
    }

    /// The member the tie-break picks: S, else L, else R. S for the empty set, which the
    /// solver never builds (every allowed set has a maximum).
    pub fn preferred(self) -> Action {
        Action::PREFERENCE
            .into_iter()
            .find(|&a| self.contains(a))
            .unwrap_or(Action::S)
    }
}

impl fmt::Display for ActionSet {
    /// "L,S" style, in table order.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, a) in self.iter().enumerate() {
            if i > 0 {
                f.write_str(",")?;
            }
            f.write_str(a.as_str())?;
        }
        Ok(())
    }
}

/// Utilities closer than this (m) are a tie. Symmetric situations (two empty lanes) give
/// exactly equal utilities, but the same number reached by different sums can differ in the
/// last bit, and a tie-break must not hang on rounding.
pub const TIE_TOLERANCE: f64 = 1e-9;

/// The payoffs of one game: for each joint action (γ1, γ2, γ3), the utilities (U1, U2, U3) as
/// P1 models them. A game with fewer players uses only the rows where the missing players go
/// straight (`S`); their utilities there are 0 and never read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PayoffTable {
    players: usize,
    u: [[[[f64; 3]; 3]; 3]; 3],
}

impl PayoffTable {
    /// An all-zero table for a game of `players` (1, 2 or 3; other values are clamped).
    pub fn new(players: usize) -> PayoffTable {
        PayoffTable {
            players: players.clamp(1, 3),
            u: [[[[0.0; 3]; 3]; 3]; 3],
        }
    }

    /// 1 (P1 alone), 2 or 3.
    pub fn players(&self) -> usize {
        self.players
    }

    /// The actions player `p` (0 = P1) may take in this game.
    pub fn actions_of(&self, p: usize) -> ActionSet {
        if p < self.players {
            ActionSet::ALL
        } else {
            ActionSet::STRAIGHT
        }
    }

    /// (U1, U2, U3) of a joint action.
    pub fn get(&self, joint: [Action; 3]) -> [f64; 3] {
        self.u[joint[0].index()][joint[1].index()][joint[2].index()]
    }

    /// Set (U1, U2, U3) of a joint action. A NaN is stored as -∞, so it never wins.
    pub fn set(&mut self, joint: [Action; 3], utilities: [f64; 3]) {
        self.u[joint[0].index()][joint[1].index()][joint[2].index()] =
            utilities.map(|u| if u.is_nan() { f64::NEG_INFINITY } else { u });
    }

    /// The joint actions of this game in table order: 27, 9 or 3 of them.
    pub fn joint_actions(&self) -> impl Iterator<Item = [Action; 3]> + '_ {
        let (s2, s3) = (self.actions_of(1), self.actions_of(2));
        Action::ALL.into_iter().flat_map(move |a1| {
            s2.iter()
                .flat_map(move |a2| s3.iter().map(move |a3| [a1, a2, a3]))
        })
    }
}

impl fmt::Display for PayoffTable {
    /// One row per joint action: `R S L   u1 65.49  u2 ...`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for joint in self.joint_actions() {
            let u = self.get(joint);
            write!(f, "{} {} {}  ", joint[0], joint[1], joint[2])?;
            for (p, u) in u.iter().enumerate().take(self.players) {
                write!(f, "  u{} {:>8.2}", p + 1, u)?;
            }
            writeln!(f)?;
        }
        Ok(())
    }
}

/// What P1 predicts its followers answer to one of its actions.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Response {
    /// P1's action γ1.
    pub p1: Action,
    /// The tied best answers of P2, S2(γ1).
    pub p2_best: ActionSet,
    /// P2's predicted answer: the tie-break's pick from `p2_best`.
    pub p2: Action,
    /// The tied best answers of P3 to (γ1, `p2`), S3(γ1; p2).
    pub p3_best: ActionSet,
    /// P3's predicted answer: the tie-break's pick from `p3_best`.
    pub p3: Action,
    /// min over S2(γ1) and S3 of U1: what P1 counts on with γ1.
    pub u1_worst: f64,
}

/// The solved game.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Solution {
    /// The equilibrium (γ1*, γ2*, γ3*) after the tie-breaks; players not in the game get `S`.
    pub chosen: [Action; 3],
    /// P1's security value U1* = `responses[γ1*].u1_worst`.
    pub value: f64,
    /// Every γ1 that reaches `value` (γ1* is the tie-break's pick).
    pub p1_best: ActionSet,
    /// The predicted answers to each γ1, in table order (L, S, R).
    pub responses: [Response; 3],
}

fn or_neg_inf(u: f64) -> f64 {
    if u.is_nan() { f64::NEG_INFINITY } else { u }
}

/// The actions of `allowed` whose value is within [`TIE_TOLERANCE`] of the best. All of
/// `allowed` when every value is -∞, so the tie-break still picks S.
fn argmax(values: [f64; 3], allowed: ActionSet) -> ActionSet {
    let best = allowed
        .iter()
        .map(|a| or_neg_inf(values[a.index()]))
        .fold(f64::NEG_INFINITY, f64::max);
    allowed
        .iter()
        .filter(|a| or_neg_inf(values[a.index()]) >= best - TIE_TOLERANCE)
        .fold(ActionSet::EMPTY, ActionSet::with)
}

/// Backward induction over the table (see the module doc).
pub fn solve(table: &PayoffTable) -> Solution {
    let (allowed2, allowed3) = (table.actions_of(1), table.actions_of(2));
    let mut worst = [f64::NEG_INFINITY; 3];
    let mut responses = [Response {
        p1: Action::S,
        p2_best: ActionSet::STRAIGHT,
        p2: Action::S,
        p3_best: ActionSet::STRAIGHT,
        p3: Action::S,
        u1_worst: f64::NEG_INFINITY,
    }; 3];
    for a1 in Action::ALL {
        // P3's best answers to every (γ1, γ2), and what P2 can count on against them.
        let mut s3 = [ActionSet::STRAIGHT; 3];
        let mut u2_worst = [f64::NEG_INFINITY; 3];
        for a2 in allowed2.iter() {
            let u3 = Action::ALL.map(|a3| table.get([a1, a2, a3])[2]);
            s3[a2.index()] = argmax(u3, allowed3);
            u2_worst[a2.index()] = s3[a2.index()]
                .iter()
                .map(|a3| or_neg_inf(table.get([a1, a2, a3])[1]))
                .fold(f64::INFINITY, f64::min);
        }
        let s2 = argmax(u2_worst, allowed2);
        let u1_worst = s2
            .iter()
            .flat_map(|a2| s3[a2.index()].iter().map(move |a3| (a2, a3)))
            .map(|(a2, a3)| or_neg_inf(table.get([a1, a2, a3])[0]))
            .fold(f64::INFINITY, f64::min);
        let p2 = s2.preferred();
        let p3_best = s3[p2.index()];
        worst[a1.index()] = u1_worst;
        responses[a1.index()] = Response {
            p1: a1,
            p2_best: s2,
            p2,
            p3_best,
            p3: p3_best.preferred(),
            u1_worst,
        };
    }
    let p1_best = argmax(worst, ActionSet::ALL);
    let r = responses[p1_best.preferred().index()];
    Solution {
        chosen: [r.p1, r.p2, r.p3],
        value: r.u1_worst,
        p1_best,
        responses,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use Action::{L, R, S};

    const NEG: f64 = f64::NEG_INFINITY;

    /// A 3-player table from a function of the joint action.
    fn table3(f: impl Fn(Action, Action, Action) -> [f64; 3]) -> PayoffTable {
        let mut t = PayoffTable::new(3);
        for a1 in Action::ALL {
            for a2 in Action::ALL {
                for a3 in Action::ALL {
                    t.set([a1, a2, a3], f(a1, a2, a3));
                }
            }
        }
        t
    }

    /// A 2-player table: `u[γ1][γ2] = (U1, U2)`.
    fn table2(u: [[(f64, f64); 3]; 3]) -> PayoffTable {
        let mut t = PayoffTable::new(2);
        for a1 in Action::ALL {
            for a2 in Action::ALL {
                let (u1, u2) = u[a1.index()][a2.index()];
                t.set([a1, a2, S], [u1, u2, 0.0]);
            }
        }
        t
    }

    fn table1(u: [f64; 3]) -> PayoffTable {
        let mut t = PayoffTable::new(1);
        for a1 in Action::ALL {
            t.set([a1, S, S], [u[a1.index()], 0.0, 0.0]);
        }
        t
    }

    #[test]
    fn action_basics() {
        assert_eq!(Action::ALL.map(Action::lane_delta), [-1, 0, 1]);
        assert_eq!(ActionSet::of(&[R, L]).to_string(), "L,R");
        assert_eq!(ActionSet::of(&[R, L]).preferred(), L);
        assert_eq!(ActionSet::of(&[R, S, L]).preferred(), S);
        assert_eq!(ActionSet::of(&[R]).preferred(), R);
        assert_eq!(PayoffTable::new(3).joint_actions().count(), 27);
        assert_eq!(PayoffTable::new(2).joint_actions().count(), 9);
        assert_eq!(PayoffTable::new(1).joint_actions().count(), 3);
    }

    #[test]
    fn one_player_maximises_its_own_utility() {
        // U1 = (L 30, S 50, R 70): R.
        let s = solve(&table1([30.0, 50.0, 70.0]));
        assert_eq!(s.chosen, [R, S, S]);
        assert_eq!(s.value, 70.0);
        assert_eq!(s.p1_best, ActionSet::of(&[R]));
        // The absent followers are predicted to go straight.
        assert!(s.responses.iter().all(|r| r.p2 == S && r.p3 == S));
    }

    #[test]
    fn ties_prefer_straight_then_left() {
        // All three equal: S.
        let s = solve(&table1([50.0, 50.0, 50.0]));
        assert_eq!((s.chosen[0], s.p1_best), (S, ActionSet::ALL));
        // L and R equal and better than S: L (the lower lane number).
        let s = solve(&table1([60.0, 50.0, 60.0]));
        assert_eq!((s.chosen[0], s.p1_best), (L, ActionSet::of(&[L, R])));
        // S and R tied at the top: S.
        assert_eq!(solve(&table1([10.0, 60.0, 60.0])).chosen[0], S);
        // Within the tolerance is a tie; beyond it is not.
        assert_eq!(solve(&table1([0.0, 60.0, 60.0 + 1e-12])).chosen[0], S);
        assert_eq!(solve(&table1([0.0, 60.0, 60.0 + 1e-6])).chosen[0], R);
    }

    #[test]
    fn edge_lanes_never_leave_the_road() {
        // Lane 1: L is off the road (-∞) even though S and R are poor.
        let s = solve(&table1([NEG, -100.0, -200.0]));
        assert_eq!(s.chosen[0], S);
        // The last lane, where S is the worst on-road action: L, never R.
        let s = solve(&table1([-10.0, -50.0, NEG]));
        assert_eq!((s.chosen[0], s.value), (L, -10.0));
        // A one-lane road: both changes are off the road.
        assert_eq!(solve(&table1([NEG, -1e9, NEG])).chosen[0], S);
        // A follower in lane 1 never answers L: P2's L row is -∞ for P2.
        // U[γ1][γ2] = (U1, U2); P2 gets 10 for S, 5 for R.
        let t = table2([
            [(0.0, NEG), (0.0, 10.0), (0.0, 5.0)],
            [(50.0, NEG), (50.0, 10.0), (40.0, 5.0)],
            [(0.0, NEG), (0.0, 10.0), (0.0, 5.0)],
        ]);
        let s = solve(&t);
        assert!(s.responses.iter().all(|r| r.p2 == S));
        assert_eq!(s.chosen, [S, S, S]);
        // NaN counts as -∞.
        assert_eq!(solve(&table1([f64::NAN, 0.0, f64::NAN])).chosen[0], S);
        // Everything -∞ (cannot come from the model): still S, never off the road.
        assert_eq!(solve(&table1([NEG; 3])).chosen[0], S);
    }

    #[test]
    fn two_player_game_uses_the_followers_answer() {
        // (U1, U2) by [γ1][γ2]. For every γ1, P2's best answer is marked *.
        //   γ1 = L: P2 S* (20)          -> U1 = 30
        //   γ1 = S: P2 S* (25)          -> U1 = 50
        //   γ1 = R: P2 L* (40), S (30)  -> U1 = 45 (not 70, which needs P2 to stay)
        // P1 takes S with 50.
        let t = table2([
            [(10.0, 10.0), (30.0, 20.0), (35.0, 5.0)],
            [(55.0, 10.0), (50.0, 25.0), (40.0, NEG)],
            [(45.0, 40.0), (70.0, 30.0), (20.0, NEG)],
        ]);
        let s = solve(&t);
        assert_eq!(s.responses[R.index()].p2, L);
        assert_eq!(s.responses[R.index()].u1_worst, 45.0);
        assert_eq!(s.responses[L.index()].u1_worst, 30.0);
        assert_eq!(s.chosen, [S, S, S]);
        assert_eq!(s.value, 50.0);
    }

    /// The true Stackelberg effect: P1's best action depends on the answer it predicts, and
    /// differs from the best reply to followers that simply keep going straight.
    #[test]
    fn predicted_answer_changes_p1s_best_action() {
        // Case A, the answer spoils a lane change (an abstract table: in the model itself a
        // follower's move can only clear P1's target lane, see case B).
        //   If P2 stayed (S), R would pay P1 80 > S's 60: a myopic P1 changes lanes.
        //   Given R, P2 prefers L (35 > 30 for S), which leaves P1 with 40 < 60: keep the lane.
        let t = table2([
            [(10.0, 30.0), (10.0, 30.0), (10.0, 30.0)],
            [(60.0, 10.0), (60.0, 30.0), (60.0, 20.0)],
            [(40.0, 35.0), (80.0, 30.0), (40.0, NEG)],
        ]);
        let myopic = Action::ALL
            .into_iter()
            .max_by(|&a, &b| t.get([a, S, S])[0].total_cmp(&t.get([b, S, S])[0]));
        assert_eq!(myopic, Some(R));
        let s = solve(&t);
        assert_eq!(s.responses[R.index()].p2, L);
        assert_eq!(s.chosen, [S, S, S]);
        assert_eq!(s.value, 60.0);

        // Case B, the answer makes a lane change worth it. Moving L, P1 pushes P2 (the left
        // follower) to answer R (worth 50 to P2 vs 20 for staying), which clears P1's target
        // lane: U1(L, R) = 75 > S's 60, although U1(L, S) = 30 < 60.
        let t = table2([
            [(10.0, NEG), (30.0, 20.0), (75.0, 50.0)],
            [(60.0, NEG), (60.0, 30.0), (60.0, 10.0)],
            [(0.0, NEG), (0.0, 30.0), (0.0, 10.0)],
        ]);
        assert!(t.get([L, S, S])[0] < t.get([S, S, S])[0]);
        let s = solve(&t);
        assert_eq!(s.chosen, [L, R, S]);
        assert_eq!(s.value, 75.0);
    }

    #[test]
    fn tied_follower_answers_are_read_pessimistically() {
        // Given R, P2 is indifferent between L and S (30 to it either way). U1(R, L) = 90 but
        // U1(R, S) = 40: P1 counts on the worse, 40, and keeps its lane (S = 50). An optimist
        // (max over the tie) would have taken R for 90.
        let t = table2([
            [(0.0, 0.0), (0.0, 0.0), (0.0, 0.0)],
            [(50.0, 0.0), (50.0, 0.0), (50.0, 0.0)],
            [(40.0, 30.0), (90.0, 30.0), (0.0, 10.0)],
        ]);
        let s = solve(&t);
        let r = s.responses[R.index()];
        assert_eq!(r.p2_best, ActionSet::of(&[L, S]));
        assert_eq!(r.p2, S, "the tie-break predicts S");
        assert_eq!(r.u1_worst, 40.0, "but P1 counts on the worse of the tied answers");
        assert_eq!(s.chosen[0], S);
    }

    #[test]
    fn three_player_backward_induction() {
        // P1 in lane 2, P2 the left follower (lane 1), P3 the right follower (lane 3).
        // The utilities are made up so every level matters:
        //  - P3 likes to go L (to lane 2) unless P2 went R there: U3 = 20 for L, 10 for S
        //    (R off the road), but 0 for L when γ2 = R.
        //  - P2 likes R (to lane 2) = 30 unless P3 also comes (then 5); S = 15; L off.
        //  - U1 = 60 for S if nobody enters lane 2, else 20; R (to lane 3) = 50 always;
        //    L (to lane 1) = 40 if P2 leaves lane 1 (γ2 = R), else 10.
        // Induction:
        //   any γ1, γ2 = R: P3 answers S (10 > 0); P2 gets 30.
        //   any γ1, γ2 = S: P3 answers L (20); P2 gets 15. So S2 = {R}, S3(·; R) = {S}.
        //   U1: L -> (L, R, S) = 40; S -> (S, R, S) = 20 (P2 enters); R -> (R, R, S) = 50.
        // P1 takes R with 50; myopically, S (60 if everyone stayed) would have looked best.
        let t = table3(|a1, a2, a3| {
            let u3 = match (a3, a2) {
                (R, _) => NEG,
                (L, R) => 0.0,
                (L, _) => 20.0,
                (S, _) => 10.0,
            };
            let u2 = match (a2, a3) {
                (L, _) => NEG,
                (R, L) => 5.0,
                (R, _) => 30.0,
                (S, _) => 15.0,
            };
            let entered = a2 == R || a3 == L;
            let u1 = match a1 {
                S if !entered => 60.0,
                S => 20.0,
                R => 50.0,
                L if a2 == R => 40.0,
                L => 10.0,
            };
            [u1, u2, u3]
        });
        let s = solve(&t);
        for r in s.responses {
            assert_eq!((r.p2, r.p3), (R, S), "{r:?}");
            assert_eq!(r.p3_best, ActionSet::of(&[S]));
        }
        assert_eq!(s.responses.map(|r| r.u1_worst), [40.0, 20.0, 50.0]);
        assert_eq!(s.chosen, [R, R, S]);
        assert_eq!(s.value, 50.0);
    }

    #[test]
    fn two_player_table_ignores_rows_of_the_absent_player() {
        // Garbage in the γ3 ≠ S rows of a 2-player table must not matter.
        let mut t = table2([
            [(0.0, 0.0), (1.0, 0.0), (0.0, 0.0)],
            [(5.0, 0.0), (5.0, 1.0), (5.0, 0.0)],
            [(0.0, 0.0), (0.0, 1.0), (0.0, 0.0)],
        ]);
        t.set([R, S, L], [1e9, 1e9, 1e9]);
        let s = solve(&t);
        assert_eq!(s.chosen, [S, S, S]);
        assert_eq!(s.value, 5.0);
    }
}
