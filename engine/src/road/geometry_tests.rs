//! The planView pieces against closed forms: a line and an arc exactly, a clothoid against
//! published values of the Fresnel integrals and against quadrature of its heading, the cubic
//! pieces against their own arc length.

use super::*;

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

/// ∫ (cos θ, sin θ) ds from 0 to `len` for a heading θ(s), by composite Gauss-Legendre: the
/// position of any curve given by its heading, computed without Fresnel integrals.
fn integrate_heading(len: f64, theta: impl Fn(f64) -> f64) -> (f64, f64) {
    let n = 400;
    let h = len / n as f64;
    let mut x = 0.0;
    let mut y = 0.0;
    for i in 0..n {
        let a = i as f64 * h;
        x += gauss_legendre(a, a + h, |s| theta(s).cos());
        y += gauss_legendre(a, a + h, |s| theta(s).sin());
    }
    (x, y)
}

#[test]
fn a_line_goes_straight_along_its_heading() {
    let p = Piece::new(10.0, 1.0, 2.0, 0.5, 100.0, Shape::Line);
    let e = p.pose_at(40.0);
    assert!(close(e.x, 1.0 + 40.0 * 0.5f64.cos(), 1e-12));
    assert!(close(e.y, 2.0 + 40.0 * 0.5f64.sin(), 1e-12));
    assert_eq!((e.hdg, e.curvature), (0.5, 0.0));
}

#[test]
fn an_arc_keeps_its_radius_and_turns_by_length_over_radius() {
    for k in [1.0 / 100.0, -1.0 / 250.0, 1e-9] {
        let h = 0.3;
        let p = Piece::new(0.0, 5.0, -3.0, h, 150.0, Shape::Arc { curvature: k });
        // The centre is 1/k to the left of the start.
        let (cx, cy) = (5.0 - h.sin() / k, -3.0 + h.cos() / k);
        for ds in [0.0, 10.0, 75.0, 150.0] {
            let e = p.pose_at(ds);
            let r = (e.x - cx).hypot(e.y - cy);
            // Relative to the radius: at k = 1e-9 the radius is 1e9 m.
            assert!(
                close(r, 1.0 / k.abs(), 1e-9 / k.abs().min(1.0)),
                "k {k} ds {ds}: r {r}"
            );
            assert!(close(e.hdg, h + k * ds, 1e-14));
            assert_eq!(e.curvature, k);
        }
        // The chord of an arc of angle φ = k·L is 2·sin(φ/2)/k.
        let e = p.end();
        let chord = (e.x - 5.0).hypot(e.y + 3.0);
        assert!(close(chord, 2.0 * (0.5 * k * 150.0).sin().abs() / k.abs(), 1e-9));
    }
}

#[test]
fn a_clothoid_from_rest_ends_at_its_fresnel_values() {
    // Sharpness c = π, so a = sqrt(π/c) = 1 and the point σ along it is (C(σ), S(σ)).
    // C and S at 1 and 2 from Abramowitz & Stegun, Table 7.7 (and mpmath to 16 digits).
    let table = [
        (1.0, 0.779_893_400_376_822_8, 0.438_259_147_390_354_8),
        (2.0, 0.488_253_406_075_340_8, 0.343_415_678_363_698_2),
    ];
    for (sigma, c_val, s_val) in table {
        let p = Piece::new(
            0.0,
            0.0,
            0.0,
            0.0,
            sigma,
            Shape::Spiral {
                curv_start: 0.0,
                curv_end: PI * sigma,
            },
        );
        let e = p.end();
        assert!(close(e.x, c_val, 1e-14), "x {} vs C {c_val}", e.x);
        assert!(close(e.y, s_val, 1e-14), "y {} vs S {s_val}", e.y);
        // Heading c·σ²/2, curvature c·σ.
        assert!(close(e.hdg, 0.5 * PI * sigma * sigma, 1e-14));
        assert!(close(e.curvature, PI * sigma, 1e-14));
    }
}

#[test]
fn a_spiral_between_two_curvatures_matches_quadrature_of_its_heading() {
    // Entry spirals as motorway designers lay them (curvature 0 -> 1/250 over 80 m), a spiral
    // leaving a curve, and one that reverses the direction of turn.
    for (k0, k1, len, h) in [
        (0.0, 1.0 / 250.0, 80.0, 0.2),
        (1.0 / 100.0, 0.0, 60.0, -1.0),
        (-1.0 / 300.0, 1.0 / 150.0, 120.0, 3.0),
        (0.001, 0.02, 30.0, 0.0),
    ] {
        let p = Piece::new(
            0.0,
            100.0,
            -50.0,
            h,
            len,
            Shape::Spiral {
                curv_start: k0,
                curv_end: k1,
            },
        );
        let c = (k1 - k0) / len;
        for ds in [len * 0.25, len * 0.5, len] {
            let theta = |s: f64| h + k0 * s + 0.5 * c * s * s;
            let (dx, dy) = integrate_heading(ds, theta);
            let e = p.pose_at(ds);
            assert!(
                close(e.x, 100.0 + dx, 1e-9),
                "k0 {k0} ds {ds}: x {} vs {}",
                e.x,
                100.0 + dx
            );
            assert!(
                close(e.y, -50.0 + dy, 1e-9),
                "k0 {k0} ds {ds}: y {} vs {}",
                e.y,
                dy - 50.0
            );
            assert!(close(e.hdg, theta(ds), 1e-13));
            assert!(close(e.curvature, k0 + c * ds, 1e-15));
        }
    }
}

/// The distance covered per unit of s: 1 along any piece when s is arc length.
fn speed_along(p: &Piece, ds: f64) -> f64 {
    let h = 1e-4;
    let a = p.pose_at(ds - h);
    let b = p.pose_at(ds + h);
    (b.x - a.x).hypot(b.y - a.y) / (2.0 * h)
}

#[test]
fn cubic_pieces_are_parameterised_by_arc_length() {
    let poly = Piece::new(
        0.0,
        0.0,
        0.0,
        0.1,
        50.0,
        Shape::Poly3 {
            a: 0.0,
            b: 0.05,
            c: 0.002,
            d: -2e-5,
        },
    );
    let param = Piece::new(
        0.0,
        0.0,
        0.0,
        0.0,
        40.0,
        Shape::ParamPoly3 {
            u: [0.0, 38.0, 1.0, 0.5],
            v: [0.0, 0.0, 6.0, -2.0],
            range: ParamRange::Normalized,
        },
    );
    for piece in [&poly, &param] {
        for ds in [1.0, 10.0, 20.0, 39.0] {
            let v = speed_along(piece, ds);
            // The file states 40 m; the cubic is not exactly that long, and s is spread in
            // proportion, so |dP/ds| is the true length over the stated one, the same all along.
            let table = piece.table.as_ref().expect("a table");
            let ratio = table.total / piece.length;
            assert!(close(v, ratio, 1e-7), "{:?} at {ds}: {v} vs {ratio}", piece.shape);
        }
    }
    // The poly3 is exactly as long as it says: its u range is found to make it so.
    let t = poly.table.as_ref().expect("a table");
    assert!(close(t.total, 50.0, 1e-9), "{}", t.total);
    // A poly3 of slope b is a line at atan(b), and its heading is that.
    let ramp = Piece::new(
        0.0,
        0.0,
        0.0,
        0.0,
        10.0,
        Shape::Poly3 {
            a: 0.0,
            b: 0.75,
            c: 0.0,
            d: 0.0,
        },
    );
    let e = ramp.end();
    assert!(close(e.x, 8.0, 1e-9) && close(e.y, 6.0, 1e-9), "{e:?}");
    assert!(close(e.hdg, 0.75f64.atan(), 1e-12));
    assert!(close(e.curvature, 0.0, 1e-12));
}

#[test]
fn a_param_poly3_quarter_circle_has_the_circles_curvature() {
    // The cubic Bézier closest to a quarter circle of radius 100 (control arm 0.5523·r): within
    // 0.03 % of the radius from the circle's centre all along, heading from 0 to π/2, curvature
    // within 3 % of 1/100 (2 % off at the ends, where the Bézier is known to be flattest).
    let r = 100.0;
    let k = 0.552_284_749_8 * r;
    // Bézier control points (0,0), (k,0), (r, r-k), (r, r) in power form.
    let u = [0.0, 3.0 * k, 3.0 * (r - 2.0 * k), 3.0 * k - 2.0 * r];
    let v = [0.0, 0.0, 3.0 * (r - k), -2.0 * r + 3.0 * k];
    let p = Piece::new(
        0.0,
        0.0,
        0.0,
        0.0,
        PI * r / 2.0,
        Shape::ParamPoly3 {
            u,
            v,
            range: ParamRange::Normalized,
        },
    );
    let e = p.end();
    assert!(close(e.x, r, 1e-9) && close(e.y, r, 1e-9), "{e:?}");
    assert!(close(e.hdg, PI / 2.0, 1e-9));
    for i in 0..=10 {
        let at = p.pose_at(i as f64 * p.length / 10.0);
        let from_centre = at.x.hypot(at.y - r);
        assert!(close(from_centre, r, 3e-4 * r), "radius {from_centre}");
        assert!(
            close(at.curvature, 1.0 / r, 0.03 / r),
            "curvature {}",
            at.curvature
        );
    }
}

#[test]
fn a_road_laid_piece_after_piece_is_continuous_at_every_joint() {
    // Line, entry spiral, arc, exit spiral, line: each piece starts at the end of the one
    // before, as a road designer (and an OpenDRIVE exporter) lays them.
    let shapes = [
        (100.0, Shape::Line),
        (
            60.0,
            Shape::Spiral {
                curv_start: 0.0,
                curv_end: 1.0 / 250.0,
            },
        ),
        (
            200.0,
            Shape::Arc {
                curvature: 1.0 / 250.0,
            },
        ),
        (
            60.0,
            Shape::Spiral {
                curv_start: 1.0 / 250.0,
                curv_end: 0.0,
            },
        ),
        (100.0, Shape::Line),
    ];
    let mut line = ReferenceLine::default();
    let (mut s, mut at) = (
        0.0,
        Pose {
            x: 0.0,
            y: 0.0,
            hdg: 0.0,
            curvature: 0.0,
        },
    );
    for (len, shape) in shapes {
        let piece = Piece::new(s, at.x, at.y, at.hdg, len, shape);
        at = piece.end();
        s += len;
        line.pieces.push(piece);
    }
    assert!(close(line.length(), 520.0, 1e-12));
    for j in line.joints() {
        assert!(j.gap_m < 1e-12 && j.kink_rad < 1e-15, "{j:?}");
    }
    // Curvature is continuous too (the point of the spirals).
    for joint_s in [100.0, 160.0, 360.0, 420.0] {
        let before = line.pose_at(joint_s - 1e-9);
        let after = line.pose_at(joint_s + 1e-9);
        assert!(close(before.curvature, after.curvature, 1e-9));
        assert!(close(before.hdg, after.hdg, 1e-9));
    }
    // The whole turn is the arc's angle plus half of each spiral's.
    let end = line.pose_at(520.0);
    assert!(close(end.hdg, 200.0 / 250.0 + 60.0 / 250.0, 1e-12));
    // Past the ends, the line is clamped.
    assert_eq!(line.pose_at(1e6), end);
    // t is to the left of the line.
    let (x, y) = line.to_world(50.0, 2.0);
    assert!(close(x, 50.0, 1e-12) && close(y, 2.0, 1e-12));
}

#[test]
fn angle_differences_wrap() {
    assert!(close(angle_diff(0.1, 2.0 * PI - 0.1), 0.2, 1e-12));
    assert!(close(angle_diff(-3.0, 3.0), 2.0 * PI - 6.0, 1e-12));
}
