//! Lanes across a road, as OpenDRIVE lays them: the road's reference line carries a lane
//! offset (a cubic in s); along it, lane sections; in each, lanes numbered outward from the
//! centre (1, 2, ... to the left, -1, -2, ... to the right), each with a width that is a
//! cubic in s, so that a lane can open (an acceleration lane) and close (a taper, a lane
//! drop). A lane's t runs from its inner boundary (towards the centre) to its outer one.

/// One record of a quantity that is a cubic in s: a + b·ds + c·ds² + d·ds³ with ds = s - `s`,
/// valid from `s` to where the next record starts. For lane widths `s` is counted from the
/// section's start (OpenDRIVE's sOffset), for the lane offset from the road's.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cubic {
    pub s: f64,
    pub a: f64,
    pub b: f64,
    pub c: f64,
    pub d: f64,
}

impl Cubic {
    pub fn at(&self, s: f64) -> f64 {
        let ds = s - self.s;
        self.a + ds * (self.b + ds * (self.c + ds * self.d))
    }

    /// The least value over [s, s + len]: at an end or where the derivative b + 2c·x + 3d·x²
    /// is zero.
    pub fn min_over(&self, len: f64) -> f64 {
        let mut candidates = vec![0.0, len];
        let (qa, qb, qc) = (3.0 * self.d, 2.0 * self.c, self.b);
        if qa.abs() > 1e-300 {
            let disc = qb * qb - 4.0 * qa * qc;
            if disc >= 0.0 {
                let r = disc.sqrt();
                candidates.push((-qb + r) / (2.0 * qa));
                candidates.push((-qb - r) / (2.0 * qa));
            }
        } else if qb.abs() > 1e-300 {
            candidates.push(-qc / qb);
        }
        candidates
            .into_iter()
            .filter(|x| (0.0..=len).contains(x))
            .map(|x| self.at(self.s + x))
            .fold(f64::INFINITY, f64::min)
    }

    /// The greatest value over [s, s + len].
    pub fn max_over(&self, len: f64) -> f64 {
        let upside_down = Cubic {
            s: self.s,
            a: -self.a,
            b: -self.b,
            c: -self.c,
            d: -self.d,
        };
        -upside_down.min_over(len)
    }
}

/// The value at `s` of a run of records: the last record starting at or before `s` (the first
/// one before them all). No records is 0.
pub fn at(records: &[Cubic], s: f64) -> f64 {
    let i = records.partition_point(|r| r.s <= s);
    records.get(i.saturating_sub(1)).map_or(0.0, |r| r.at(s))
}

/// One lane of a section.
#[derive(Debug, Clone, PartialEq)]
pub struct Lane {
    pub id: i32,
    /// OpenDRIVE's lane type ("driving", "entry", "shoulder", ...).
    pub kind: String,
    /// Width records, their s counted from the section's start.
    pub width: Vec<Cubic>,
    /// The lane this one continues from and into, in the direction of s (OpenDRIVE's lane
    /// link; across a section boundary or a road link).
    pub predecessor: Option<i32>,
    pub successor: Option<i32>,
    /// The first road mark's type on the lane's outer boundary ("solid", "broken", ...).
    pub mark: Option<String>,
}

/// Lane types a vehicle drives on. The rest (shoulder, border, median, sidewalk, parking,
/// bus and taxi lanes, ...) shape the road and are drawn, but no driver enters them.
pub const DRIVABLE: [&str; 10] = [
    "driving",
    "entry",
    "exit",
    "onRamp",
    "offRamp",
    "connectingRamp",
    "mwyEntry",
    "mwyExit",
    "slipLane",
    "bidirectional",
];

impl Lane {
    pub fn drivable(&self) -> bool {
        DRIVABLE.contains(&self.kind.as_str())
    }
}

/// A stretch of road over which the set of lanes stays the same (their widths may vary).
#[derive(Debug, Clone, PartialEq)]
pub struct Section {
    /// Where it starts on the road.
    pub s: f64,
    /// Lanes 1, 2, ... from the centre outward.
    pub left: Vec<Lane>,
    /// Lanes -1, -2, ... from the centre outward.
    pub right: Vec<Lane>,
    /// The centre line's road mark.
    pub center_mark: Option<String>,
}

impl Section {
    /// Lane `id`, when the section has it.
    pub fn lane(&self, id: i32) -> Option<&Lane> {
        let side = if id > 0 { &self.left } else { &self.right };
        let k = id.unsigned_abs() as usize;
        side.get(k.checked_sub(1)?).filter(|l| l.id == id)
    }

    /// Every lane, left outermost first, then right from the centre.
    pub fn lanes(&self) -> impl Iterator<Item = &Lane> {
        self.left.iter().rev().chain(self.right.iter())
    }
}

/// All the lanes of one road.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Lanes {
    /// Lateral shift of the centre lane from the reference line, s from the road's start.
    pub offset: Vec<Cubic>,
    /// In order of s; the first starts at 0.
    pub sections: Vec<Section>,
}

impl Lanes {
    /// The index of the section holding `s`.
    pub fn section_at(&self, s: f64) -> usize {
        self.sections.partition_point(|sec| sec.s <= s).saturating_sub(1)
    }

    /// Where section `i` ends: where the next starts, or the road's end.
    pub fn section_end(&self, i: usize, road_length: f64) -> f64 {
        self.sections.get(i + 1).map_or(road_length, |n| n.s)
    }

    /// The width of lane `id` of section `sec` at road position `s` (never below 0).
    pub fn width(&self, sec: usize, id: i32, s: f64) -> f64 {
        let Some(section) = self.sections.get(sec) else {
            return 0.0;
        };
        section
            .lane(id)
            .map_or(0.0, |l| at(&l.width, s - section.s).max(0.0))
    }

    /// t of lane `id`'s inner and outer boundaries at `s` (t to the left of the reference line).
    pub fn boundaries(&self, sec: usize, id: i32, s: f64) -> (f64, f64) {
        let base = at(&self.offset, s);
        let sign = if id > 0 { 1.0 } else { -1.0 };
        let inner: f64 = (1..id.unsigned_abs() as i32)
            .map(|k| self.width(sec, sign as i32 * k, s))
            .sum();
        let inner_t = base + sign * inner;
        (inner_t, inner_t + sign * self.width(sec, id, s))
    }

    /// t of lane `id`'s centre line at `s`.
    pub fn center_t(&self, sec: usize, id: i32, s: f64) -> f64 {
        let (a, b) = self.boundaries(sec, id, s);
        0.5 * (a + b)
    }

    /// t of the road's left and right edges at `s` (the outer boundaries of the outermost
    /// lanes; the centre lane's line where a side has none).
    pub fn edges(&self, s: f64) -> (f64, f64) {
        let sec = self.section_at(s);
        let Some(section) = self.sections.get(sec) else {
            let t = at(&self.offset, s);
            return (t, t);
        };
        let outer = |lanes: &Vec<Lane>| {
            lanes
                .last()
                .map_or(at(&self.offset, s), |l| self.boundaries(sec, l.id, s).1)
        };
        (outer(&section.left), outer(&section.right))
    }

    /// The lane of section `sec` whose strip holds t at `s` (a lane of zero width holds
    /// nothing).
    pub fn lane_at(&self, s: f64, t: f64) -> Option<(usize, i32)> {
        let sec = self.section_at(s);
        let section = self.sections.get(sec)?;
        section.lanes().find_map(|l| {
            let (a, b) = self.boundaries(sec, l.id, s);
            let (lo, hi) = if a < b { (a, b) } else { (b, a) };
            (t >= lo && t < hi).then_some((sec, l.id))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lane(id: i32, width: Vec<Cubic>) -> Lane {
        Lane {
            id,
            kind: "driving".into(),
            width,
            predecessor: None,
            successor: None,
            mark: None,
        }
    }

    fn constant(w: f64) -> Vec<Cubic> {
        vec![Cubic {
            s: 0.0,
            a: w,
            b: 0.0,
            c: 0.0,
            d: 0.0,
        }]
    }

    /// A taper as OpenDRIVE exporters write one: the cubic with zero slope at both ends that
    /// takes the width from w0 to w1 over `len`.
    fn taper(s: f64, w0: f64, w1: f64, len: f64) -> Cubic {
        let dw = w1 - w0;
        Cubic {
            s,
            a: w0,
            b: 0.0,
            c: 3.0 * dw / (len * len),
            d: -2.0 * dw / (len * len * len),
        }
    }

    #[test]
    fn a_lane_opens_and_closes_as_its_width_cubic_says() {
        // An acceleration lane: opens over 0..50, is 3.5 wide from 50 to 250, closes by 300.
        let widths = vec![
            taper(0.0, 0.0, 3.5, 50.0),
            taper(50.0, 3.5, 3.5, 200.0),
            taper(250.0, 3.5, 0.0, 50.0),
        ];
        let lanes = Lanes {
            offset: vec![],
            sections: vec![Section {
                s: 100.0,
                left: vec![],
                right: vec![lane(-1, constant(3.5)), lane(-2, widths)],
                center_mark: None,
            }],
        };
        // Section-relative s: 100 + x.
        let w = |x: f64| lanes.width(0, -2, 100.0 + x);
        assert_eq!(w(0.0), 0.0);
        assert!(
            (w(25.0) - 1.75).abs() < 1e-12,
            "half way up the taper: {}",
            w(25.0)
        );
        assert!((w(50.0) - 3.5).abs() < 1e-12);
        assert!((w(150.0) - 3.5).abs() < 1e-12);
        assert!((w(275.0) - 1.75).abs() < 1e-12);
        assert!(w(300.0).abs() < 1e-12);
        // Lane -2 lies outside lane -1.
        let (inner, outer) = lanes.boundaries(0, -2, 100.0 + 150.0);
        assert!((inner + 3.5).abs() < 1e-12 && (outer + 7.0).abs() < 1e-12);
        assert!((lanes.center_t(0, -2, 250.0) + 5.25).abs() < 1e-12);
        assert_eq!(lanes.lane_at(250.0, -6.0), Some((0, -2)));
        assert_eq!(lanes.lane_at(250.0, -1.0), Some((0, -1)));
        assert_eq!(lanes.lane_at(250.0, 1.0), None);
        // Where the lane has no width, nothing is in it.
        assert_eq!(lanes.lane_at(100.0, -3.6), None);
        assert_eq!(lanes.edges(250.0), (0.0, -7.0));
        // A taper's width never dips below 0 nor rises above its ends.
        let down = taper(0.0, 3.5, 0.0, 50.0);
        assert!(down.min_over(50.0).abs() < 1e-12);
    }

    #[test]
    fn the_least_value_of_a_cubic_is_found_between_its_ends() {
        // (x-2)² - 1 on [0, 5]: least -1 at x = 2, though both ends are positive.
        let c = Cubic {
            s: 0.0,
            a: 3.0,
            b: -4.0,
            c: 1.0,
            d: 0.0,
        };
        assert!((c.min_over(5.0) + 1.0).abs() < 1e-12);
        // A cubic dipping in the middle: x³ - 3x + 3 on [0, 2] has its least value 1 at x = 1.
        let d = Cubic {
            s: 0.0,
            a: 3.0,
            b: -3.0,
            c: 0.0,
            d: 1.0,
        };
        assert!((d.min_over(2.0) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_lane_offset_moves_every_lane() {
        let lanes = Lanes {
            offset: vec![Cubic {
                s: 0.0,
                a: 1.0,
                b: 0.01,
                c: 0.0,
                d: 0.0,
            }],
            sections: vec![Section {
                s: 0.0,
                left: vec![lane(1, constant(3.0))],
                right: vec![lane(-1, constant(3.0))],
                center_mark: None,
            }],
        };
        // At s = 100 the centre lane is at t = 2.
        assert!((lanes.center_t(0, 1, 100.0) - 3.5).abs() < 1e-12);
        assert!((lanes.center_t(0, -1, 100.0) - 0.5).abs() < 1e-12);
        assert_eq!(lanes.edges(100.0), (5.0, -1.0));
    }
}
