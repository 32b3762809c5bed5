//! The reference line of a road: OpenDRIVE's planView pieces (line, arc, clothoid spiral,
//! poly3, paramPoly3), each evaluated in f64 at a distance s along it as a pose (x, y,
//! heading) and a curvature. docs/roads.md, "Geometry", gives the formulas and what each is
//! tested against.
//!
//! Why each piece is evaluated the way it is: lines and arcs in closed form (the arc by its
//! chord, so that a nearly straight arc loses no digits); a spiral as a stretch of the standard
//! clothoid through the Fresnel integrals (Cephes' `fresnl`, the `fresnel` crate); the cubic
//! pieces, whose s is arc length but whose parameter is not, through a table of arc length by
//! Gauss-Legendre quadrature inverted by Newton's method.

use std::f64::consts::PI;

/// A point on a curve: where, which way (radians, counter-clockwise from +x) and how sharply
/// it turns (1/m, positive to the left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub hdg: f64,
    pub curvature: f64,
}

/// What `p` of a paramPoly3 runs over.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamRange {
    /// p in [0, length].
    ArcLength,
    /// p in [0, 1].
    Normalized,
}

/// The shape of one planView piece, with OpenDRIVE's parameters.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    Line,
    Arc {
        curvature: f64,
    },
    /// Curvature changes linearly from `curv_start` to `curv_end` over the piece.
    Spiral {
        curv_start: f64,
        curv_end: f64,
    },
    /// v(u) = a + b·u + c·u² + d·u³ in the piece's own frame (u along its start heading).
    Poly3 {
        a: f64,
        b: f64,
        c: f64,
        d: f64,
    },
    /// u(p) and v(p), each a cubic, in the piece's own frame.
    ParamPoly3 {
        u: [f64; 4],
        v: [f64; 4],
        range: ParamRange,
    },
}

/// One planView `<geometry>`: where it starts on the road (s) and in the world (x, y, hdg), how
/// long it is along the curve, and its shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Piece {
    pub s: f64,
    pub x: f64,
    pub y: f64,
    pub hdg: f64,
    pub length: f64,
    pub shape: Shape,
    /// For the cubic shapes: arc length as a function of the parameter.
    table: Option<ArcTable>,
}

impl Piece {
    /// A piece ready to evaluate. For poly3 and paramPoly3 this builds the arc-length table
    /// (a few hundred evaluations of the cubic), so build once and evaluate many times.
    pub fn new(s: f64, x: f64, y: f64, hdg: f64, length: f64, shape: Shape) -> Piece {
        let table = match &shape {
            Shape::Poly3 { a, b, c, d } => Some(ArcTable::poly3([*a, *b, *c, *d], length)),
            Shape::ParamPoly3 { u, v, range } => {
                let p_end = match range {
                    ParamRange::ArcLength => length,
                    ParamRange::Normalized => 1.0,
                };
                Some(ArcTable::new(Cubic2 { u: *u, v: *v }, p_end))
            }
            _ => None,
        };
        Piece {
            s,
            x,
            y,
            hdg,
            length,
            shape,
            table,
        }
    }

    /// The pose `ds` along the piece (0 <= ds <= length; values outside extend the shape).
    pub fn pose_at(&self, ds: f64) -> Pose {
        match &self.shape {
            Shape::Line => self.arc(0.0, ds),
            Shape::Arc { curvature } => self.arc(*curvature, ds),
            Shape::Spiral { curv_start, curv_end } => self.spiral(*curv_start, *curv_end, ds),
            Shape::Poly3 { .. } | Shape::ParamPoly3 { .. } => match &self.table {
                Some(table) => {
                    // The table's arc length may differ from the length the file states; s is
                    // spread over the curve in proportion, so the piece ends where the curve does.
                    let scale = if self.length > 0.0 {
                        table.total / self.length
                    } else {
                        1.0
                    };
                    let local = table.at_arc_length(ds * scale);
                    self.place(local)
                }
                None => self.arc(0.0, ds),
            },
        }
    }

    /// The pose at the piece's end.
    pub fn end(&self) -> Pose {
        self.pose_at(self.length)
    }

    /// A local pose (in the piece's frame, starting at the origin heading +x) in the world.
    fn place(&self, local: Pose) -> Pose {
        let (sin, cos) = self.hdg.sin_cos();
        Pose {
            x: self.x + cos * local.x - sin * local.y,
            y: self.y + sin * local.x + cos * local.y,
            hdg: self.hdg + local.hdg,
            curvature: local.curvature,
        }
    }

    /// A circular arc of curvature `k` (a line when k = 0), through its chord: the chord of
    /// length 2·sin(k·ds/2)/k points half way between the start and end headings.
    fn arc(&self, k: f64, ds: f64) -> Pose {
        let half = 0.5 * k * ds;
        let chord = ds * sinc(half);
        let dir = self.hdg + half;
        Pose {
            x: self.x + chord * dir.cos(),
            y: self.y + chord * dir.sin(),
            hdg: self.hdg + k * ds,
            curvature: k,
        }
    }

    /// A clothoid whose curvature runs linearly from `k0` to `k1` over the piece: the stretch
    /// of the standard clothoid (curvature c·σ, through the origin at σ = 0) from σ0 = k0/c
    /// to σ0 + ds, turned and moved to start at the piece's pose.
    fn spiral(&self, k0: f64, k1: f64, ds: f64) -> Pose {
        let c = if self.length > 0.0 {
            (k1 - k0) / self.length
        } else {
            0.0
        };
        // Where the clothoid's own third-order term moves a point by less than a nanometre
        // over the piece, it is the arc of its mean curvature there; the Fresnel form would
        // lose its digits to cancellation of two large values.
        if c.abs() * self.length.powi(3) < 1e-9 {
            let mut p = self.arc(k0 + 0.5 * c * ds, ds);
            p.curvature = k0 + c * ds;
            p.hdg = self.hdg + k0 * ds + 0.5 * c * ds * ds;
            return p;
        }
        let sigma0 = k0 / c;
        let (x0, y0) = clothoid(c, sigma0);
        let (x1, y1) = clothoid(c, sigma0 + ds);
        // Heading of the standard clothoid at σ0, turned to the piece's start heading.
        let turn = self.hdg - 0.5 * c * sigma0 * sigma0;
        let (sin, cos) = turn.sin_cos();
        let (dx, dy) = (x1 - x0, y1 - y0);
        Pose {
            x: self.x + cos * dx - sin * dy,
            y: self.y + sin * dx + cos * dy,
            hdg: self.hdg + k0 * ds + 0.5 * c * ds * ds,
            curvature: k0 + c * ds,
        }
    }
}

/// sin(x)/x, exact at 0.
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// The point σ along the standard clothoid of sharpness c (curvature c·σ, heading c·σ²/2):
/// x = ∫cos(cτ²/2)dτ, y = ∫sin(cτ²/2)dτ from 0 to σ, which with a = sqrt(π/|c|) is
/// (a·C(σ/a), ±a·S(σ/a)) in the Fresnel integrals C(x) = ∫cos(πt²/2), S(x) = ∫sin(πt²/2).
pub fn clothoid(c: f64, sigma: f64) -> (f64, f64) {
    let a = (PI / c.abs()).sqrt();
    let (s, cc) = fresnel::fresnl(sigma / a);
    (a * cc, c.signum() * a * s)
}

/// A parametric cubic (u(p), v(p)), coefficients from the constant term up.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Cubic2 {
    u: [f64; 4],
    v: [f64; 4],
}

impl Cubic2 {
    fn point(&self, p: f64) -> (f64, f64) {
        (cubic(&self.u, p), cubic(&self.v, p))
    }
    fn d1(&self, p: f64) -> (f64, f64) {
        (cubic_d1(&self.u, p), cubic_d1(&self.v, p))
    }
    fn d2(&self, p: f64) -> (f64, f64) {
        let d2 = |c: &[f64; 4]| 2.0 * c[2] + 6.0 * c[3] * p;
        (d2(&self.u), d2(&self.v))
    }
    fn speed(&self, p: f64) -> f64 {
        let (du, dv) = self.d1(p);
        du.hypot(dv)
    }
}

fn cubic(c: &[f64; 4], p: f64) -> f64 {
    c[0] + p * (c[1] + p * (c[2] + p * c[3]))
}

fn cubic_d1(c: &[f64; 4], p: f64) -> f64 {
    c[1] + p * (2.0 * c[2] + p * 3.0 * c[3])
}

/// Nodes and weights of 8-point Gauss-Legendre quadrature on [-1, 1] (exact for polynomials of
/// degree 15; the speed |r'(p)| of a cubic is smooth, so a few intervals give 1e-13).
const GAUSS: [(f64, f64); 8] = [
    (-0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
    (-0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (-0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (-0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.183_434_642_495_649_8, 0.362_683_783_378_362),
    (0.525_532_409_916_329, 0.313_706_645_877_887_3),
    (0.796_666_477_413_626_7, 0.222_381_034_453_374_47),
    (0.960_289_856_497_536_3, 0.101_228_536_290_376_26),
];

/// ∫ f from a to b by 8-point Gauss-Legendre.
pub fn gauss_legendre(a: f64, b: f64, f: impl Fn(f64) -> f64) -> f64 {
    let (mid, half) = (0.5 * (a + b), 0.5 * (b - a));
    GAUSS.iter().map(|(x, w)| w * f(mid + half * x)).sum::<f64>() * half
}

/// Arc length of a parametric cubic at evenly spaced parameters, to turn an arc length into
/// the parameter that reaches it.
#[derive(Debug, Clone, PartialEq)]
struct ArcTable {
    curve: Cubic2,
    /// Parameter step between entries.
    dp: f64,
    /// Arc length from p = 0 to p = i·dp.
    cumulative: Vec<f64>,
    total: f64,
}

/// Intervals of the table; each is integrated on its own, so the error stays local.
const TABLE_INTERVALS: usize = 64;

impl ArcTable {
    fn new(curve: Cubic2, p_end: f64) -> ArcTable {
        let p_end = if p_end.is_finite() && p_end > 0.0 {
            p_end
        } else {
            0.0
        };
        let dp = p_end / TABLE_INTERVALS as f64;
        let mut cumulative = Vec::with_capacity(TABLE_INTERVALS + 1);
        let mut sum = 0.0;
        cumulative.push(0.0);
        for i in 0..TABLE_INTERVALS {
            let a = i as f64 * dp;
            sum += gauss_legendre(a, a + dp, |p| curve.speed(p));
            cumulative.push(sum);
        }
        ArcTable {
            curve,
            dp,
            cumulative,
            total: sum,
        }
    }

    /// A poly3 v(u): the parametric cubic (u, v(u)), with u running as far as it takes for the
    /// curve to be `length` long.
    fn poly3(v: [f64; 4], length: f64) -> ArcTable {
        let curve = Cubic2 {
            u: [0.0, 1.0, 0.0, 0.0],
            v,
        };
        // u_end from arc length(u_end) = length; the speed is at least 1, so u_end <= length.
        let mut u_end = length.max(0.0);
        for _ in 0..50 {
            let len = ArcTable::new(curve, u_end).total;
            let step = (len - length) / curve.speed(u_end).max(1.0);
            u_end = (u_end - step).clamp(0.0, length.max(0.0));
            if step.abs() < 1e-12 * length.max(1.0) {
                break;
            }
        }
        ArcTable::new(curve, u_end)
    }

    /// The local pose at arc length `s` from the start (clamped to the curve's ends).
    fn at_arc_length(&self, s: f64) -> Pose {
        let p = self.parameter_at(s);
        let (u, v) = self.curve.point(p);
        let (du, dv) = self.curve.d1(p);
        let (ddu, ddv) = self.curve.d2(p);
        let speed2 = du * du + dv * dv;
        let curvature = if speed2 > 0.0 {
            (du * ddv - dv * ddu) / speed2.powf(1.5)
        } else {
            0.0
        };
        Pose {
            x: u,
            y: v,
            hdg: dv.atan2(du),
            curvature,
        }
    }

    fn parameter_at(&self, s: f64) -> f64 {
        if self.dp <= 0.0 {
            return 0.0;
        }
        let s = s.clamp(0.0, self.total);
        // The interval holding s, then Newton's method on p within it: f(p) = length(p) - s.
        let i = match self
            .cumulative
            .binary_search_by(|c| c.partial_cmp(&s).unwrap_or(std::cmp::Ordering::Less))
        {
            Ok(i) => return i as f64 * self.dp,
            Err(i) => i.saturating_sub(1).min(TABLE_INTERVALS - 1),
        };
        let (p0, s0) = (i as f64 * self.dp, self.cumulative[i]);
        let (lo, hi) = (p0, p0 + self.dp);
        let mut p = p0 + self.dp * (s - s0) / (self.cumulative[i + 1] - s0).max(f64::MIN_POSITIVE);
        for _ in 0..20 {
            let f = s0 + gauss_legendre(p0, p, |q| self.curve.speed(q)) - s;
            let speed = self.curve.speed(p);
            if speed <= 0.0 {
                break;
            }
            let next = (p - f / speed).clamp(lo, hi);
            let done = (next - p).abs() < 1e-14 * hi.max(1.0);
            p = next;
            if done {
                break;
            }
        }
        p
    }
}

/// The whole reference line of a road: its pieces in order of s.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ReferenceLine {
    pub pieces: Vec<Piece>,
}

/// Where two consecutive pieces do not meet: a gap (m) or a kink (rad) at the joint.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Joint {
    /// Index of the piece the joint ends (the next one starts it).
    pub after: usize,
    pub gap_m: f64,
    pub kink_rad: f64,
}

impl ReferenceLine {
    /// The length from the first piece's start to the last one's end.
    pub fn length(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.s + p.length) - self.start()
    }

    fn start(&self) -> f64 {
        self.pieces.first().map_or(0.0, |p| p.s)
    }

    /// The piece holding `s` (the last one starting at or before it).
    pub fn piece_at(&self, s: f64) -> Option<&Piece> {
        let i = self.pieces.partition_point(|p| p.s <= s);
        self.pieces.get(i.saturating_sub(1))
    }

    /// The pose at `s` (clamped to the line's ends).
    pub fn pose_at(&self, s: f64) -> Pose {
        let s = s.clamp(self.start(), self.start() + self.length());
        match self.piece_at(s) {
            Some(piece) => piece.pose_at((s - piece.s).clamp(0.0, piece.length)),
            None => Pose {
                x: 0.0,
                y: 0.0,
                hdg: 0.0,
                curvature: 0.0,
            },
        }
    }

    /// The world point at (s, t): t to the left of the line, along its normal.
    pub fn to_world(&self, s: f64, t: f64) -> (f64, f64) {
        let p = self.pose_at(s);
        let (sin, cos) = p.hdg.sin_cos();
        (p.x - t * sin, p.y + t * cos)
    }

    /// Each joint between consecutive pieces: how far the end of one is from the start of the
    /// next, and how much the heading jumps there.
    pub fn joints(&self) -> Vec<Joint> {
        self.pieces
            .windows(2)
            .enumerate()
            .map(|(i, w)| {
                let end = w[0].end();
                Joint {
                    after: i,
                    gap_m: (end.x - w[1].x).hypot(end.y - w[1].y),
                    kink_rad: angle_diff(end.hdg, w[1].hdg).abs(),
                }
            })
            .collect()
    }
}

/// a - b wrapped into (-π, π].
pub fn angle_diff(a: f64, b: f64) -> f64 {
    let d = (a - b).rem_euclid(2.0 * PI);
    if d > PI { d - 2.0 * PI } else { d }
}

#[cfg(test)]
#[path = "geometry_tests.rs"]
mod tests;
