//! Collisions: parry2d's exact intersection test of the vehicles' oriented rectangles, and the
//! paper's collision possibility index I_col (eq. 6, 7, 8) for every pair in range
//! (docs/model.md, "Collision (eq. 6, 7, 8)").
//!
//! I_col comes from separating-axis gaps: for rectangle A with edge vectors v1, v2 from one
//! corner, every corner of B (relative to that corner) is projected on each unit v_i; the gap
//! on axis i is the distance from B's projection interval to [0, |v_i|] (eq. 6). D_col,v is the
//! norm of the two gaps (eq. 8), D_col,u the same with A and B swapped, and
//! I_col = exp(-sqrt((D_col,v² + D_col,u²) / 2)) (eq. 7). The projections are taken in closed
//! form: B's interval on A's axis u is centred at (c_B - c_A)·u with half-width
//! l_B/2 |u·u_B| + w_B/2 |u·u_B⊥|, so the gap is |(c_B - c_A)·u| - (A's half side) - that
//! half-width (the corners themselves are the test's reference). Two rectangles are disjoint exactly
//! when one of their four edge normals separates them, so I_col = 1 exactly on overlap; parry2d
//! confirms contact independently and the two are tested against each other.
//!
//! Broad phase: sort-and-sweep along x. Pairs whose centres are more than `BROAD_PHASE_M`
//! apart are skipped: their gap exceeds 25 m, so I_col < e^-25 ≈ 1e-11. Of the rest, a pair
//! whose I_col is below `ICOL_FLOOR` counts as 0 (`index_above_floor`, which then skips the
//! exponential and the contact test).

use std::collections::BTreeMap;

use nalgebra::{Isometry2, Vector2};
use parry2d_f64::query;
use parry2d_f64::shape::Cuboid;

pub const BROAD_PHASE_M: f64 = 30.0;
/// I_col below this is not computed and counts as 0: a gap of more than 13.8 m, where the
/// near-crash threshold is a gap of 0.69 m (docs/model.md, "Collision").
pub const ICOL_FLOOR: f64 = 1e-6;
/// Near crash: I_col above this (paper IV.D).
pub const NEAR_CRASH_ICOL: f64 = 0.5;
/// An event on a pair re-arms only once I_col has fallen below this (docs/model.md, "Collision").
pub const REARM_ICOL: f64 = NEAR_CRASH_ICOL - 0.05;

/// An oriented rectangle: centre, heading (with its sine and cosine, so the per-pair tests do
/// no trigonometry), full length (along heading) and width.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    sin_h: f64,
    cos_h: f64,
    pub length_m: f64,
    pub width_m: f64,
}

impl Rect {
    pub fn new(x_m: f64, y_m: f64, heading_rad: f64, length_m: f64, width_m: f64) -> Rect {
        let (sin_h, cos_h) = heading_rad.sin_cos();
        Rect {
            x_m,
            y_m,
            heading_rad,
            sin_h,
            cos_h,
            length_m,
            width_m,
        }
    }

    /// The rectangle of a body, reusing the sine and cosine computed with it.
    pub fn of(b: &crate::world::vehicle::Body) -> Rect {
        Rect {
            x_m: b.x_m,
            y_m: b.y_m,
            heading_rad: b.heading_rad,
            sin_h: b.sin_h,
            cos_h: b.cos_h,
            length_m: b.length_m,
            width_m: b.width_m,
        }
    }

    /// Scale both sides about the centre (the perception model's magnified rectangle, Fig. 4).
    pub fn scaled(&self, k: f64) -> Rect {
        Rect {
            length_m: self.length_m * k,
            width_m: self.width_m * k,
            ..*self
        }
    }

    /// Rear-right corner and the two edge vectors (along the length, along the width).
    fn corner_and_edges(&self) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
        let (s, c) = (self.sin_h, self.cos_h);
        let along = Vector2::new(c, s);
        let across = Vector2::new(-s, c);
        let origin =
            Vector2::new(self.x_m, self.y_m) - along * (self.length_m / 2.0) - across * (self.width_m / 2.0);
        (origin, along * self.length_m, across * self.width_m)
    }

    pub fn corners(&self) -> [Vector2<f64>; 4] {
        let (o, e1, e2) = self.corner_and_edges();
        [o, o + e1, o + e1 + e2, o + e2]
    }
}

/// The collision possibility index of a pair, with its two gap norms.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PairIndex {
    pub icol: f64,
    pub d_col_v_m: f64,
    pub d_col_u_m: f64,
}

/// D_col,v² and D_col,u² of two rectangles (eq. 6, 8), in closed form (the module's header).
fn gap_norms_sq(a: &Rect, b: &Rect) -> (f64, f64) {
    let (dx, dy) = (b.x_m - a.x_m, b.y_m - a.y_m);
    // |cos| and |sin| of the heading difference: |u_A·u_B| and |u_A·u_B⊥|.
    let cos_d = (a.cos_h * b.cos_h + a.sin_h * b.sin_h).abs();
    let sin_d = (a.sin_h * b.cos_h - a.cos_h * b.sin_h).abs();
    let gap = |along: f64, own_half: f64, other_long: f64, other_short: f64, lean: (f64, f64)| {
        let g = along.abs() - own_half - 0.5 * (other_long * lean.0 + other_short * lean.1);
        g.max(0.0)
    };
    // A's axes (cos, sin) and (-sin, cos); B's sides project with (|cos|, |sin|) on A's length
    // axis and (|sin|, |cos|) on its width axis; the same from B.
    let a1 = gap(
        dx * a.cos_h + dy * a.sin_h,
        0.5 * a.length_m,
        b.length_m,
        b.width_m,
        (cos_d, sin_d),
    );
    let a2 = gap(
        dy * a.cos_h - dx * a.sin_h,
        0.5 * a.width_m,
        b.length_m,
        b.width_m,
        (sin_d, cos_d),
    );
    let b1 = gap(
        dx * b.cos_h + dy * b.sin_h,
        0.5 * b.length_m,
        a.length_m,
        a.width_m,
        (cos_d, sin_d),
    );
    let b2 = gap(
        dy * b.cos_h - dx * b.sin_h,
        0.5 * b.width_m,
        a.length_m,
        a.width_m,
        (sin_d, cos_d),
    );
    (a1 * a1 + a2 * a2, b1 * b1 + b2 * b2)
}

/// I_col of two rectangles (eq. 7); symmetric in A and B.
pub fn collision_index(a: &Rect, b: &Rect) -> PairIndex {
    let (v_sq, u_sq) = gap_norms_sq(a, b);
    pair_index(v_sq, u_sq, (v_sq + u_sq) * 0.5)
}

/// Eq. 7 from the squared gap norms and their half sum.
fn pair_index(v_sq: f64, u_sq: f64, half: f64) -> PairIndex {
    PairIndex {
        icol: (-half.sqrt()).exp(),
        d_col_v_m: v_sq.sqrt(),
        d_col_u_m: u_sq.sqrt(),
    }
}

/// [`collision_index`], or None when I_col is below `ICOL_FLOOR` (decided without the
/// exponential).
pub fn index_above_floor(a: &Rect, b: &Rect) -> Option<PairIndex> {
    // -ln(ICOL_FLOOR)², so the test needs neither the square root nor the exponential.
    const EXPONENT_SQ: f64 = 13.815510557964274 * 13.815510557964274;
    let (v_sq, u_sq) = gap_norms_sq(a, b);
    let half = (v_sq + u_sq) * 0.5;
    (half <= EXPONENT_SQ).then(|| pair_index(v_sq, u_sq, half))
}

/// Exact intersection of two rectangles (parry2d), touching counts.
pub fn intersects(a: &Rect, b: &Rect) -> bool {
    let shape_a = Cuboid::new(Vector2::new(a.length_m / 2.0, a.width_m / 2.0));
    let shape_b = Cuboid::new(Vector2::new(b.length_m / 2.0, b.width_m / 2.0));
    let iso_a = Isometry2::new(Vector2::new(a.x_m, a.y_m), a.heading_rad);
    let iso_b = Isometry2::new(Vector2::new(b.x_m, b.y_m), b.heading_rad);
    query::intersection_test(&iso_a, &shape_a, &iso_b, &shape_b).unwrap_or(false)
}

/// What happened to a pair this step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PairEvent {
    NearCrash,
    /// `was_near_crash`: the episode had been counted as a near crash, which it no longer is.
    Crash {
        was_near_crash: bool,
    },
}

#[derive(Debug, Clone, Copy, Default)]
struct Episode {
    near_counted: bool,
    crash_counted: bool,
    /// The episode's near crash is in the totals (it happened where and when counting is on).
    near_in_totals: bool,
}

/// Counts crashes and near crashes per pair with hysteresis: an episode starts when I_col
/// exceeds 0.5 and ends when it falls below 0.45; within one episode a pair gives at most one
/// near-crash event and one crash event. An episode that reaches contact counts as a crash and
/// not as a near crash (NHTSA's categories are exclusive).
#[derive(Debug, Default)]
pub struct EventCounter {
    episodes: BTreeMap<(u32, u32), Episode>,
    pub crashes: u64,
    pub near_crashes: u64,
}

impl EventCounter {
    /// This step's I_col of pair (a, b) and whether it is in contact; the event it makes, if any.
    pub fn update(&mut self, a: u32, b: u32, icol: f64, contact: bool) -> Option<PairEvent> {
        self.update_counted(a, b, icol, contact, true)
    }

    /// As `update`, with `counted` false where the event happens outside what the totals
    /// measure (a section of the road, after a warm-up): the episode is followed all the same,
    /// so it gives one event either way, but the totals do not count it. `was_near_crash` of a
    /// crash says that a near crash of its episode is in the totals and has just been taken out.
    pub fn update_counted(
        &mut self,
        a: u32,
        b: u32,
        icol: f64,
        contact: bool,
        counted: bool,
    ) -> Option<PairEvent> {
        let key = (a.min(b), a.max(b));
        if icol < REARM_ICOL && !contact {
            self.episodes.remove(&key);
            return None;
        }
        if icol <= NEAR_CRASH_ICOL && !contact && !self.episodes.contains_key(&key) {
            return None;
        }
        let ep = self.episodes.entry(key).or_default();
        if contact && !ep.crash_counted {
            ep.crash_counted = true;
            let was_near_crash = counted && ep.near_in_totals;
            if counted {
                self.crashes += 1;
            }
            if was_near_crash {
                self.near_crashes -= 1;
                ep.near_in_totals = false;
            }
            return Some(PairEvent::Crash { was_near_crash });
        }
        if !ep.near_counted && !ep.crash_counted {
            ep.near_counted = true;
            if counted {
                ep.near_in_totals = true;
                self.near_crashes += 1;
            }
            return Some(PairEvent::NearCrash);
        }
        None
    }
}

/// The broad phase's scratch, reused across steps: the bodies in x order (nearly sorted from the
/// step before, so the insertion sort is linear in practice and allocates nothing), each
/// body's rank in it, and one body's partners.
#[derive(Debug, Default)]
pub struct Sweep {
    order: Vec<u32>,
    rank: Vec<u32>,
    partners: Vec<u32>,
}

impl Sweep {
    pub fn with_capacity(n: usize) -> Sweep {
        Sweep {
            order: Vec::with_capacity(n),
            rank: Vec::with_capacity(n),
            partners: Vec::new(),
        }
    }
}

/// Sort-and-sweep broad phase over centres along x: every pair (a, b), a < b, whose centres are
/// at most `BROAD_PHASE_M` apart, visited in ascending (a, b) order (the order the collision
/// accounting keeps). Each body looks both ways along the x order for its partners with a
/// larger index, so the order comes from sorting each body's few partners, not the whole list.
pub fn sweep_pairs(xs: &[f64], sweep: &mut Sweep, mut visit: impl FnMut(u32, u32)) {
    let Sweep {
        order,
        rank,
        partners,
    } = sweep;
    if order.len() != xs.len() {
        order.clear();
        order.extend(0..xs.len() as u32);
        order.sort_unstable_by(|&a, &b| xs[a as usize].total_cmp(&xs[b as usize]));
    }
    for i in 1..order.len() {
        let mut j = i;
        while j > 0 && xs[order[j - 1] as usize] > xs[order[j] as usize] {
            order.swap(j - 1, j);
            j -= 1;
        }
    }
    rank.resize(order.len(), 0);
    for (r, &i) in order.iter().enumerate() {
        rank[i as usize] = r as u32;
    }
    for a in 0..xs.len() as u32 {
        let r = rank[a as usize] as usize;
        let x = xs[a as usize];
        partners.clear();
        // Ahead in x: the gap is the higher x minus the lower, as the sweep from the lower one
        // computes it; behind, the same subtraction the other way round.
        for &b in &order[r + 1..] {
            if xs[b as usize] - x > BROAD_PHASE_M {
                break;
            }
            if b > a {
                partners.push(b);
            }
        }
        for &b in order[..r].iter().rev() {
            if x - xs[b as usize] > BROAD_PHASE_M {
                break;
            }
            if b > a {
                partners.push(b);
            }
        }
        partners.sort_unstable();
        for &b in partners.iter() {
            visit(a, b);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded uniform draw in [0, 1) (a 64-bit LCG's top 53 bits), so the random tests need
    /// no generator of their own.
    fn uniform(mut seed: u64) -> impl FnMut() -> f64 {
        move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn car(x: f64, y: f64, heading: f64) -> Rect {
        Rect::new(x, y, heading, 4.5, 1.6)
    }

    #[test]
    fn overlap_gives_exactly_one() {
        let a = car(0.0, 0.0, 0.0);
        let b = car(3.0, 0.5, 0.3);
        assert!(intersects(&a, &b));
        assert_eq!(collision_index(&a, &b).icol, 1.0);
    }

    #[test]
    fn rear_end_gap_gives_exp_minus_gap() {
        // Same lane, gap g bumper to bumper: both gap norms are g, so I_col = e^-g.
        for g in [0.5, 2.0, 10.0] {
            let a = car(0.0, 0.0, 0.0);
            let b = car(4.5 + g, 0.0, 0.0);
            let i = collision_index(&a, &b);
            assert!((i.d_col_v_m - g).abs() < 1e-9 && (i.d_col_u_m - g).abs() < 1e-9);
            assert!((i.icol - (-g).exp()).abs() < 1e-12);
            assert!(!intersects(&a, &b));
        }
    }

    #[test]
    fn diagonal_gap_combines_both_axes() {
        // Offset by 3 m along x beyond contact and 1 m across: D = sqrt(3² + 1²) both ways.
        let a = car(0.0, 0.0, 0.0);
        let b = car(4.5 + 3.0, 1.6 + 1.0, 0.0);
        let i = collision_index(&a, &b);
        let d = (9.0f64 + 1.0).sqrt();
        assert!((i.icol - (-d).exp()).abs() < 1e-12);
    }

    #[test]
    fn symmetric_and_agrees_with_parry() {
        let mut rnd = uniform(12345);
        for _ in 0..2000 {
            let a = car(rnd() * 10.0, rnd() * 4.0, (rnd() - 0.5) * 0.6);
            let b = car(rnd() * 10.0, rnd() * 4.0, (rnd() - 0.5) * 0.6);
            let ab = collision_index(&a, &b);
            let ba = collision_index(&b, &a);
            assert!((ab.icol - ba.icol).abs() < 1e-12);
            assert_eq!(ab.icol == 1.0, intersects(&a, &b), "{a:?} {b:?} {ab:?}");
        }
    }

    /// Eq. 6 and 8 as written: every corner of B projected on A's unit edges, relative to A's
    /// corner; the gap on each axis from B's interval to [0, side].
    fn gap_norm_by_corners(a: &Rect, b: &Rect) -> f64 {
        let (o, e1, e2) = a.corner_and_edges();
        let mut sum = 0.0;
        for (edge, len) in [(e1, a.length_m), (e2, a.width_m)] {
            let unit = edge / len;
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            for c in &b.corners() {
                let p = (c - o).dot(&unit);
                lo = lo.min(p);
                hi = hi.max(p);
            }
            let gap = (lo - len).max(-hi).max(0.0);
            sum += gap * gap;
        }
        sum.sqrt()
    }

    #[test]
    fn the_closed_form_agrees_with_the_corners() {
        let mut rnd = uniform(4242);
        for _ in 0..20_000 {
            let a = Rect::new(
                rnd() * 10.0,
                rnd() * 6.0,
                (rnd() - 0.5) * 7.0,
                2.0 + rnd() * 10.0,
                1.0 + rnd(),
            );
            let b = Rect::new(
                rnd() * 30.0,
                rnd() * 6.0,
                (rnd() - 0.5) * 7.0,
                2.0 + rnd() * 10.0,
                1.0 + rnd(),
            );
            let i = collision_index(&a, &b);
            let (v, u) = (gap_norm_by_corners(&a, &b), gap_norm_by_corners(&b, &a));
            assert!(
                (i.d_col_v_m - v).abs() < 1e-9 && (i.d_col_u_m - u).abs() < 1e-9,
                "{a:?} {b:?}"
            );
            let icol = (-((v * v + u * u) / 2.0).sqrt()).exp();
            assert!((i.icol - icol).abs() < 1e-12, "{a:?} {b:?}");
        }
    }

    /// The floor drops exactly the pairs below it: random pairs across the broad phase's range,
    /// at headings a highway sees and beyond.
    #[test]
    fn the_floor_drops_exactly_the_pairs_below_it() {
        let mut rnd = uniform(987654321);
        let (mut skipped, mut near_floor) = (0, 0);
        for _ in 0..200_000 {
            let a = car(0.0, rnd() * 12.0 - 6.0, (rnd() - 0.5) * 1.0);
            let b = car(rnd() * BROAD_PHASE_M, rnd() * 12.0 - 6.0, (rnd() - 0.5) * 1.0);
            let icol = collision_index(&a, &b).icol;
            match index_above_floor(&a, &b) {
                None => {
                    skipped += 1;
                    assert!(
                        icol < ICOL_FLOOR * (1.0 + 1e-12),
                        "{a:?} {b:?}: I_col {icol} skipped"
                    );
                }
                Some(i) => {
                    assert_eq!(i, collision_index(&a, &b));
                    assert!(
                        icol >= ICOL_FLOOR * (1.0 - 1e-12),
                        "{a:?} {b:?}: I_col {icol} kept"
                    );
                    near_floor += usize::from(icol < 10.0 * ICOL_FLOOR);
                }
            }
        }
        // It does skip, and the pairs it keeps reach down to the floor.
        assert!(
            skipped > 20_000 && near_floor > 100,
            "{skipped} skipped, {near_floor} near"
        );
    }

    #[test]
    fn events_count_once_per_episode() {
        let mut c = EventCounter::default();
        assert_eq!(c.update(0, 1, 0.4, false), None);
        assert_eq!(c.update(0, 1, 0.6, false), Some(PairEvent::NearCrash));
        assert_eq!(c.update(0, 1, 0.7, false), None);
        assert_eq!(c.update(0, 1, 0.47, false), None); // inside the hysteresis band
        assert_eq!(c.update(0, 1, 0.6, false), None);
        assert_eq!(c.update(0, 1, 0.3, false), None); // re-armed
        assert_eq!(c.update(1, 0, 0.55, false), Some(PairEvent::NearCrash));
        assert_eq!((c.crashes, c.near_crashes), (0, 2));
        assert_eq!(
            c.update(0, 1, 1.0, true),
            Some(PairEvent::Crash { was_near_crash: true })
        );
        assert_eq!(c.update(0, 1, 1.0, true), None);
        // The second episode became a crash, so it is no longer a near crash.
        assert_eq!((c.crashes, c.near_crashes), (1, 1));
    }

    #[test]
    fn sweep_finds_only_nearby_pairs() {
        let xs = [0.0, 100.0, 10.0, 35.0];
        let mut pairs = Vec::new();
        sweep_pairs(&xs, &mut Sweep::default(), |a, b| pairs.push((a, b)));
        assert_eq!(pairs, vec![(0, 2), (2, 3)]);
    }

    /// The pairs in (a, b) order, exactly those of every pair within range: random crowds with
    /// ties, moved between calls so the x order is reused and repaired, as steps do.
    #[test]
    fn sweep_gives_every_pair_in_range_in_order() {
        let mut rnd = uniform(99);
        let mut sweep = Sweep::default();
        let mut xs: Vec<f64> = (0..300).map(|_| (rnd() * 2000.0).round() / 4.0).collect();
        for _ in 0..20 {
            for x in xs.iter_mut() {
                *x += (rnd() * 8.0).round() / 4.0;
            }
            let mut pairs = Vec::new();
            sweep_pairs(&xs, &mut sweep, |a, b| pairs.push((a, b)));
            let mut expected = Vec::new();
            for a in 0..xs.len() {
                for b in a + 1..xs.len() {
                    let (lo, hi) = if xs[a] <= xs[b] {
                        (xs[a], xs[b])
                    } else {
                        (xs[b], xs[a])
                    };
                    if hi - lo <= BROAD_PHASE_M {
                        expected.push((a as u32, b as u32));
                    }
                }
            }
            assert_eq!(pairs, expected);
        }
    }
}
