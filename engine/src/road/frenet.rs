//! Frenet coordinates on a reference line: a world point's s (along the line) and t (to its
//! left), the inverse of `ReferenceLine::to_world`. A sampled polyline finds the stretch that
//! is nearest; Newton's method on the foot point condition (the point minus the line's point
//! is normal to the line) then makes it exact.

use super::geometry::ReferenceLine;

/// Samples at most this far apart (m): fine enough that the nearest polyline segment lies on
/// the stretch of the true nearest point for any curve a road has (radius above a few metres).
pub const SAMPLE_STEP_M: f64 = 2.0;

/// How far either side of a hint (the s of the step before) the search looks (m): more than a
/// vehicle moves in a step.
pub const HINT_WINDOW_M: f64 = 60.0;

/// A reference line sampled along s, at every joint and at most [`SAMPLE_STEP_M`] apart.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Samples {
    pub s: Vec<f64>,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
}

impl Samples {
    pub fn of(line: &ReferenceLine) -> Samples {
        let mut out = Samples::default();
        for piece in &line.pieces {
            let n = (piece.length / SAMPLE_STEP_M).ceil().max(1.0) as usize;
            for i in 0..n {
                let ds = piece.length * i as f64 / n as f64;
                let p = piece.pose_at(ds);
                out.push(piece.s + ds, p.x, p.y);
            }
        }
        if let Some(last) = line.pieces.last() {
            let p = last.end();
            out.push(last.s + last.length, p.x, p.y);
        }
        out
    }

    fn push(&mut self, s: f64, x: f64, y: f64) {
        self.s.push(s);
        self.x.push(x);
        self.y.push(y);
    }

    /// The smallest box holding every sample, grown by `margin`: (min x, min y, max x, max y).
    pub fn bounds(&self, margin: f64) -> (f64, f64, f64, f64) {
        let fold = |v: &[f64], f: fn(f64, f64) -> f64, start: f64| v.iter().copied().fold(start, f);
        (
            fold(&self.x, f64::min, f64::INFINITY) - margin,
            fold(&self.y, f64::min, f64::INFINITY) - margin,
            fold(&self.x, f64::max, f64::NEG_INFINITY) + margin,
            fold(&self.y, f64::max, f64::NEG_INFINITY) + margin,
        )
    }

    /// The s of the point nearest (x, y) on the polyline, among segments within the hint's
    /// window when there is one.
    fn nearest_s(&self, x: f64, y: f64, hint: Option<f64>) -> f64 {
        let n = self.s.len();
        if n < 2 {
            return self.s.first().copied().unwrap_or(0.0);
        }
        let (lo, hi) = match hint {
            Some(h) => (
                self.s
                    .partition_point(|&s| s < h - HINT_WINDOW_M)
                    .saturating_sub(1),
                self.s.partition_point(|&s| s <= h + HINT_WINDOW_M).min(n - 1),
            ),
            None => (0, n - 1),
        };
        let mut best = (f64::INFINITY, self.s[lo]);
        for i in lo..hi.max(lo + 1).min(n - 1) {
            let (ax, ay, bx, by) = (self.x[i], self.y[i], self.x[i + 1], self.y[i + 1]);
            let (dx, dy) = (bx - ax, by - ay);
            let len2 = dx * dx + dy * dy;
            let u = if len2 > 0.0 {
                (((x - ax) * dx + (y - ay) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (px, py) = (ax + u * dx, ay + u * dy);
            let d2 = (x - px).powi(2) + (y - py).powi(2);
            if d2 < best.0 {
                best = (d2, self.s[i] + u * (self.s[i + 1] - self.s[i]));
            }
        }
        best.1
    }
}

/// (s, t) of the world point (x, y) on `line`: s of the foot point (where the line's normal
/// passes through the point), t the signed distance along that normal, positive to the left.
/// Beyond the line's ends, s is clamped and t is measured from the end point's normal.
/// `hint`: the s found the step before, to search near it only.
pub fn project(line: &ReferenceLine, samples: &Samples, x: f64, y: f64, hint: Option<f64>) -> (f64, f64) {
    let start = line.pieces.first().map_or(0.0, |p| p.s);
    let end = start + line.length();
    let mut s = samples.nearest_s(x, y, hint);
    for _ in 0..12 {
        let p = line.pose_at(s);
        let (sin, cos) = p.hdg.sin_cos();
        let (dx, dy) = (x - p.x, y - p.y);
        // g(s) = (P - C(s))·T(s); g'(s) = -1 + κ(s)·(P - C(s))·N(s).
        let along = dx * cos + dy * sin;
        let across = -dx * sin + dy * cos;
        let mut slope = -1.0 + p.curvature * across;
        if slope > -0.1 {
            // Near the centre of curvature the condition is flat: step as on a straight line.
            slope = -1.0;
        }
        let next = (s - along / slope).clamp(start, end);
        let done = (next - s).abs() < 1e-11;
        s = next;
        if done {
            break;
        }
    }
    let p = line.pose_at(s);
    let (sin, cos) = p.hdg.sin_cos();
    (s, -(x - p.x) * sin + (y - p.y) * cos)
}

#[cfg(test)]
mod tests {
    use super::super::geometry::{Piece, Pose, Shape};
    use super::*;

    /// Line, spiral, arc (radius 100), spiral, line: the pieces of a motorway curve, joined.
    fn curve() -> ReferenceLine {
        let shapes = [
            (80.0, Shape::Line),
            (
                50.0,
                Shape::Spiral {
                    curv_start: 0.0,
                    curv_end: 0.01,
                },
            ),
            (150.0, Shape::Arc { curvature: 0.01 }),
            (
                50.0,
                Shape::Spiral {
                    curv_start: 0.01,
                    curv_end: -0.004,
                },
            ),
            (
                90.0,
                Shape::Poly3 {
                    a: 0.0,
                    b: 0.0,
                    c: 0.001,
                    d: -1e-5,
                },
            ),
        ];
        let mut line = ReferenceLine::default();
        let (mut s, mut at) = (
            0.0,
            Pose {
                x: 20.0,
                y: -10.0,
                hdg: 0.4,
                curvature: 0.0,
            },
        );
        for (len, shape) in shapes {
            let piece = Piece::new(s, at.x, at.y, at.hdg, len, shape);
            at = piece.end();
            s += len;
            line.pieces.push(piece);
        }
        line
    }

    #[test]
    fn world_to_frenet_and_back_is_within_a_micrometre() {
        let line = curve();
        let samples = Samples::of(&line);
        let mut worst: f64 = 0.0;
        for i in 0..=420 {
            let s = i as f64;
            for t in [-12.0, -5.25, -1.75, 0.0, 1.75, 8.0] {
                let (x, y) = line.to_world(s, t);
                for hint in [None, Some(s + 20.0)] {
                    let (s2, t2) = project(&line, &samples, x, y, hint);
                    let (x2, y2) = line.to_world(s2, t2);
                    worst = worst.max((x2 - x).hypot(y2 - y));
                    assert!((s2 - s).abs() < 1e-6, "s {s} t {t}: found {s2}");
                    assert!((t2 - t).abs() < 1e-6, "s {s} t {t}: found t {t2}");
                }
            }
        }
        // The bar is 1 mm; the round trip does far better.
        assert!(worst < 1e-6, "worst round trip {worst} m");
    }

    #[test]
    fn points_beyond_the_ends_are_clamped_to_them() {
        let line = curve();
        let samples = Samples::of(&line);
        let (x, y) = line.to_world(0.0, 0.0);
        let back = (x - 10.0 * 0.4f64.cos(), y - 10.0 * 0.4f64.sin());
        let (s, t) = project(&line, &samples, back.0, back.1, None);
        assert_eq!(s, 0.0);
        assert!(t.abs() < 1e-9);
    }
}
