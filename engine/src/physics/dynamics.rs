//! The single-track dynamics (paper eq. 1, 2), advanced over one fixed physics step.
//!
//! The lateral dynamics are the linear single-track ("bicycle") model in the standard form of
//! Gillespie and Rajamani, which fixes the sign typo in the paper's (2,1) entry (docs/model.md,
//! "Vehicle dynamics (eq. 1, 2)"). It is singular at v = 0, so below `KINEMATIC_BELOW_MPS` the
//! state is advanced with the kinematic bicycle instead. The inputs (acceleration, steering
//! angle) are held constant across the step.
//!
//! The scheme (docs/model.md, "The integration scheme"): the speed is exact (v' = a is held);
//! the lateral system is frozen at the step's mid-point speed, where its error against the
//! speed-varying model is second order, and solved with its matrix exponential's series, which
//! at highway speeds is exact to rounding; heading and position follow from the same series,
//! the position by Simpson's rule with the heading's rotation done by small-angle series. The
//! step therefore calls no trigonometric function: the start's sine and cosine come with the
//! vehicle's body. Its error against RK4 at a hundredth of the step is the accuracy contract's
//! (`accuracy`, docs/performance.md).

use nalgebra::{Matrix2, Vector2, Vector6};

use crate::world::vehicle::{VehicleParams, VehicleState};

/// Below this longitudinal speed the dynamic model (which divides by v) is replaced by the
/// kinematic bicycle (docs/model.md, "Vehicle dynamics (eq. 1, 2)").
pub const KINEMATIC_BELOW_MPS: f64 = 2.0;

/// Powers of A dt the step keeps. ‖A dt‖ is about 0.07 at 30 m/s and 1 at 2 m/s (the default
/// car at 0.01 s), so the first omitted term of exp(A dt) is 2e-11 of the step's change at
/// highway speeds and 2e-4 at the kinematic threshold; RK4 on this system keeps powers to 4,
/// and omits 8e-3 there.
const POWERS: usize = 6;

/// The step's two functions of M = A dt as power series Σ c_k M^k, k < POWERS, [φ1, φ2] per
/// power: φ1(M) = Σ M^k/(k+1)! and φ2(M) = Σ M^k/(k+2)!.
const SERIES: [[f64; 2]; POWERS] = {
    let mut c = [[0.0; 2]; POWERS];
    let (mut fact1, mut fact2) = (1.0, 2.0);
    let mut k = 0;
    while k < POWERS {
        // fact1 = (k+1)!, fact2 = (k+2)!
        c[k] = [1.0 / fact1, 1.0 / fact2];
        k += 1;
        fact1 *= (k + 1) as f64;
        fact2 *= (k + 2) as f64;
    }
    c
};

/// Linear lateral system of the single-track model at speed v (eq. 1, Rajamani's form):
/// d/dt [v_lat, r] = A [v_lat, r] + B δ.
fn lateral_system(p: &VehicleParams, speed_mps: f64) -> (Matrix2<f64>, Vector2<f64>) {
    let v = speed_mps;
    let (lf, lr, cf, cr) = (p.lf_m, p.lr_m, p.cf_npr, p.cr_npr);
    // Three divisions, the rest products: divisions dominate a step's cost.
    let (inv_m, inv_iz, inv_v) = (1.0 / p.mass_kg, 1.0 / p.yaw_inertia_kgm2, 1.0 / v);
    let (per_mv, per_izv) = (inv_m * inv_v, inv_iz * inv_v);
    let a = Matrix2::new(
        -(cf + cr) * per_mv,
        (-lf * cf + lr * cr) * per_mv - v,
        (-lf * cf + lr * cr) * per_izv,
        -(lf * lf * cf + lr * lr * cr) * per_izv,
    );
    let b = Vector2::new(cf * inv_m, lf * cf * inv_iz);
    (a, b)
}

/// State derivative of the dynamic model (eq. 1, 2) for the state vector
/// [x, y, θ, v, v_lat, r], given A and B (the reference evaluates them at the state's own speed).
fn dynamic_derivative(
    s: &Vector6<f64>,
    sin_cos: (f64, f64),
    a_sys: &Matrix2<f64>,
    b_sys: &Vector2<f64>,
    accel_mps2: f64,
    steer_rad: f64,
) -> Vector6<f64> {
    let (sin, cos) = sin_cos;
    let lat = a_sys * Vector2::new(s[4], s[5]) + b_sys * steer_rad;
    Vector6::new(
        s[3] * cos - s[4] * sin,
        s[3] * sin + s[4] * cos,
        s[5],
        accel_mps2,
        lat[0],
        lat[1],
    )
}

/// The state vector [x, y, θ, v, v_lat, r] of eq. 1-2.
fn state_vector(s: &VehicleState) -> Vector6<f64> {
    Vector6::new(
        s.x_m,
        s.y_m,
        s.heading_rad,
        s.speed_mps,
        s.lateral_speed_mps,
        s.yaw_rate_radps,
    )
}

fn set_state(s: &mut VehicleState, x: &Vector6<f64>) {
    (s.x_m, s.y_m, s.heading_rad) = (x[0], x[1], x[2]);
    (s.speed_mps, s.lateral_speed_mps, s.yaw_rate_radps) = (x[3], x[4], x[5]);
}

/// The acceleration a step applies: a vehicle at rest cannot brake into reverse.
fn applied_accel(s: &VehicleState, accel_mps2: f64) -> f64 {
    if s.speed_mps <= 0.0 && accel_mps2 < 0.0 {
        0.0
    } else {
        accel_mps2
    }
}

/// Advance one vehicle by `dt_s` with acceleration `accel_mps2` and steering angle `steer_rad`
/// held constant (zero-order hold): the scheme of the module's header; the kinematic bicycle
/// below `KINEMATIC_BELOW_MPS`.
pub fn integrate(p: &VehicleParams, s: &mut VehicleState, accel_mps2: f64, steer_rad: f64, dt_s: f64) {
    integrate_from(p, s, accel_mps2, steer_rad, dt_s, s.heading_rad.sin_cos());
}

/// [`integrate`], given the sine and cosine of the starting heading (the step has them from the
/// vehicle's body), so the step does no trigonometry.
pub fn integrate_from(
    p: &VehicleParams,
    s: &mut VehicleState,
    accel_mps2: f64,
    steer_rad: f64,
    dt_s: f64,
    heading_sin_cos: (f64, f64),
) {
    let (steer, dt) = (steer_rad, dt_s);
    let accel = applied_accel(s, accel_mps2);
    if s.speed_mps < KINEMATIC_BELOW_MPS {
        integrate_kinematic(p, s, accel, steer, dt);
    } else {
        integrate_dynamic(p, s, accel, steer, dt, heading_sin_cos);
    }
    if s.speed_mps < 0.0 {
        s.speed_mps = 0.0;
    }
    s.accel_mps2 = accel;
    s.steer_rad = steer;
}

/// The dynamic model over one step (eq. 1, 2). With z = [v_lat, r] and A, B frozen at the
/// mid-point speed, z' = A z + B δ is solved exactly by z(t) = z0 + t φ1(A t) f0 with
/// f0 = A z0 + B δ, and the heading by θ(t) = θ0 + t r0 + t² [φ2(A t) f0]_r. By Cayley-Hamilton
/// every power of the 2 × 2 matrix M is p_k M + q_k I, so each series is two scalar sums. The
/// position is the world velocity w's integral by the end-corrected trapezoidal rule,
/// h/2 (w0 + w1) + h²/12 (w0' - w1'), exact for cubics as Simpson's is, from the step's two ends.
fn integrate_dynamic(
    p: &VehicleParams,
    s: &mut VehicleState,
    accel: f64,
    steer: f64,
    dt: f64,
    (sin0, cos0): (f64, f64),
) {
    let v0 = s.speed_mps;
    let v1 = v0 + accel * dt;
    if s.lateral_speed_mps == 0.0 && s.yaw_rate_radps == 0.0 && steer == 0.0 {
        // No lateral motion and none commanded (a car keeping the centre of a straight lane
        // it started on): the lateral state stays zero and the car runs along its heading.
        // What the general case below computes for it, term for term, without the series.
        let half = 0.5 * dt;
        s.x_m += half * (v0 * cos0 + v1 * cos0) + 0.0;
        s.y_m += half * (v0 * sin0 + v1 * sin0) + 0.0;
        s.speed_mps = v1;
        return;
    }
    // The mid-point speed, kept away from the singular v = 0 for steps long enough to brake
    // through half the starting speed.
    let v_mid = (v0 + 0.5 * accel * dt).max(0.5 * v0);
    let (a_sys, b_sys) = lateral_system(p, v_mid);
    let z0 = Vector2::new(s.lateral_speed_mps, s.yaw_rate_radps);
    let m = a_sys * dt;
    let f0 = a_sys * z0 + b_sys * steer;
    let f = f0 * dt;
    let (tr, det) = (m.trace(), m.determinant());
    // Σ c_k M^k = (Σ c_k p_k) M + (Σ c_k q_k) I, with M^0 = I and M^(k+1) = M M^k.
    let (mut pk, mut qk) = (0.0, 1.0);
    let (mut on_m, mut on_i) = ([0.0; 2], [0.0; 2]);
    for c in SERIES {
        for j in 0..2 {
            on_m[j] += c[j] * pk;
            on_i[j] += c[j] * qk;
        }
        (pk, qk) = (tr * pk + qk, -det * pk);
    }
    let mf = m * f;
    let z1 = z0 + mf * on_m[0] + f * on_i[0];
    let turned = dt * (z0[1] + mf[1] * on_m[1] + f[1] * on_i[1]);
    let f1 = a_sys * z1 + b_sys * steer;
    // Eq. 2's first two rows: w = R(θ) u with u = (v, v_lat) in the body, and
    // w' = R(θ) (u' + r (-v_lat, v)).
    let rotate = |(sin, cos): (f64, f64), (bx, by): (f64, f64)| (bx * cos - by * sin, bx * sin + by * cos);
    let (start, end) = ((sin0, cos0), rotated(sin0, cos0, turned));
    let w0 = rotate(start, (v0, z0[0]));
    let w1 = rotate(end, (v1, z1[0]));
    let dw0 = rotate(start, (accel - z0[1] * z0[0], f0[0] + z0[1] * v0));
    let dw1 = rotate(end, (accel - z1[1] * z1[0], f1[0] + z1[1] * v1));
    let (half, twelfth) = (0.5 * dt, dt * dt * (1.0 / 12.0));
    s.x_m += half * (w0.0 + w1.0) + twelfth * (dw0.0 - dw1.0);
    s.y_m += half * (w0.1 + w1.1) + twelfth * (dw0.1 - dw1.1);
    s.heading_rad += turned;
    s.speed_mps = v1;
    s.lateral_speed_mps = z1[0];
    s.yaw_rate_radps = z1[1];
}

/// The sine and cosine of θ0 + ε from those of θ0. A step turns a car by milliradians, where
/// the series to ε⁷ is exact to rounding; beyond 0.1 rad (no car on a road at 0.01 s) the
/// functions themselves.
fn rotated(sin0: f64, cos0: f64, eps: f64) -> (f64, f64) {
    let (se, ce) = if eps.abs() > 0.1 {
        eps.sin_cos()
    } else {
        // Horner's form of ε - ε³/3! + ε⁵/5! - ε⁷/7! and 1 - ε²/2! + ε⁴/4! - ε⁶/6! + ε⁸/8!,
        // multiplied by reciprocals (a division costs as much as the rest of the step).
        let e2 = eps * eps;
        let se = eps * (1.0 - e2 * (1.0 / 6.0) * (1.0 - e2 * (1.0 / 20.0) * (1.0 - e2 * (1.0 / 42.0))));
        let ce = 1.0
            - e2 * 0.5 * (1.0 - e2 * (1.0 / 12.0) * (1.0 - e2 * (1.0 / 30.0) * (1.0 - e2 * (1.0 / 56.0))));
        (se, ce)
    };
    (sin0 * ce + cos0 * se, cos0 * ce - sin0 * se)
}

/// The scheme before issue 29, kept as the accuracy contract's baseline (its errors are the
/// contract's bounds, `accuracy::BOUNDS`) and the benchmarks' (`benches/step.rs`): classic RK4
/// over the step with the lateral system frozen at the step's starting speed. Not used by runs.
pub fn integrate_baseline(
    p: &VehicleParams,
    s: &mut VehicleState,
    accel_mps2: f64,
    steer_rad: f64,
    dt_s: f64,
    heading_sin_cos: (f64, f64),
) {
    let (steer, dt) = (steer_rad, dt_s);
    let accel = applied_accel(s, accel_mps2);
    if s.speed_mps < KINEMATIC_BELOW_MPS {
        integrate_kinematic(p, s, accel, steer, dt);
    } else {
        let (a_sys, b_sys) = lateral_system(p, s.speed_mps);
        let x0 = state_vector(s);
        let stage = |x: Vector6<f64>| dynamic_derivative(&x, x[2].sin_cos(), &a_sys, &b_sys, accel, steer);
        let k1 = dynamic_derivative(&x0, heading_sin_cos, &a_sys, &b_sys, accel, steer);
        let k2 = stage(x0 + k1 * (dt / 2.0));
        let k3 = stage(x0 + k2 * (dt / 2.0));
        let k4 = stage(x0 + k3 * dt);
        let x1 = x0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
        set_state(s, &x1);
    }
    s.speed_mps = s.speed_mps.max(0.0);
    s.accel_mps2 = accel;
    s.steer_rad = steer;
}

/// The accuracy contract's reference (`accuracy`): the same model, eq. 1-2, advanced over `dt_s`
/// in `substeps` RK4 steps with the lateral system evaluated at each stage's own speed (the
/// model itself; the scheme freezes it at the step's starting speed), the inputs held as the
/// scheme holds them, and the kinematic bicycle below `KINEMATIC_BELOW_MPS` as in the scheme.
pub fn integrate_reference(
    p: &VehicleParams,
    s: &mut VehicleState,
    accel_mps2: f64,
    steer_rad: f64,
    dt_s: f64,
    substeps: u32,
) {
    let h = dt_s / f64::from(substeps.max(1));
    let accel = applied_accel(s, accel_mps2);
    for _ in 0..substeps.max(1) {
        if s.speed_mps < KINEMATIC_BELOW_MPS {
            integrate_kinematic(p, s, accel, steer_rad, h);
            continue;
        }
        let f = |x: &Vector6<f64>| {
            let (a_sys, b_sys) = lateral_system(p, x[3]);
            dynamic_derivative(x, x[2].sin_cos(), &a_sys, &b_sys, accel, steer_rad)
        };
        let x0 = state_vector(s);
        let k1 = f(&x0);
        let k2 = f(&(x0 + k1 * (h / 2.0)));
        let k3 = f(&(x0 + k2 * (h / 2.0)));
        let k4 = f(&(x0 + k3 * h));
        let x1 = x0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
        set_state(s, &x1);
        s.speed_mps = s.speed_mps.max(0.0);
    }
    s.accel_mps2 = accel;
    s.steer_rad = steer_rad;
}

/// Kinematic bicycle at the centre of gravity: slip angle β = atan(lr tan δ / L); the lateral
/// speed and yaw rate are algebraic (v_lat = v tan β, r = v tan β / lr), so switching back to
/// the dynamic model starts from a consistent state.
fn integrate_kinematic(p: &VehicleParams, s: &mut VehicleState, accel_mps2: f64, steer_rad: f64, dt_s: f64) {
    let (accel, steer, dt) = (accel_mps2, steer_rad, dt_s);
    let tan_beta = p.lr_m * steer.tan() / p.wheelbase_m();
    let v0 = s.speed_mps;
    let v1 = (v0 + accel * dt).max(0.0);
    let v_mid = 0.5 * (v0 + v1);
    let r = v_mid * tan_beta / p.lr_m;
    let heading_mid = s.heading_rad + 0.5 * r * dt;
    let (sin, cos) = heading_mid.sin_cos();
    let v_lat = v_mid * tan_beta;
    s.x_m += (v_mid * cos - v_lat * sin) * dt;
    s.y_m += (v_mid * sin + v_lat * cos) * dt;
    s.heading_rad += r * dt;
    s.speed_mps = v1;
    s.lateral_speed_mps = v1 * tan_beta;
    s.yaw_rate_radps = v1 * tan_beta / p.lr_m;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at_speed(v: f64) -> VehicleState {
        VehicleState {
            speed_mps: v,
            ..Default::default()
        }
    }

    #[test]
    fn coasting_goes_straight_at_constant_speed() {
        let p = VehicleParams::default();
        let mut s = at_speed(30.0);
        for _ in 0..1000 {
            integrate(&p, &mut s, 0.0, 0.0, 0.01);
        }
        assert!((s.x_m - 300.0).abs() < 1e-9, "x = {}", s.x_m);
        assert_eq!(s.y_m, 0.0);
        assert_eq!(s.heading_rad, 0.0);
        assert_eq!(s.speed_mps, 30.0);
    }

    /// Closed form of the linear model's steady state: r = v δ / (L + K v²) (Rajamani eq. 3.25),
    /// checked on the neutral default car and on an understeering variant.
    #[test]
    fn steady_state_yaw_rate_matches_linear_model() {
        let neutral = VehicleParams::default();
        let understeer = VehicleParams {
            cr_npr: 160_000.0,
            ..neutral
        };
        assert!(understeer.understeer_rad_per_mps2() > 1e-3);
        for p in [neutral, understeer] {
            for v in [10.0, 25.0] {
                let delta = 0.01;
                let mut s = at_speed(v);
                for _ in 0..2000 {
                    integrate(&p, &mut s, 0.0, delta, 0.01);
                }
                let expected = v * delta / (p.wheelbase_m() + p.understeer_rad_per_mps2() * v * v);
                assert!(
                    (s.yaw_rate_radps - expected).abs() < 1e-6 * expected.abs().max(1.0),
                    "v {v}: r {} expected {expected}",
                    s.yaw_rate_radps
                );
            }
        }
    }

    #[test]
    fn default_car_is_neutral_steer() {
        // CommonRoad vehicle 2 scales both axles' stiffness by static load, so K_us ≈ 0.
        assert!(VehicleParams::default().understeer_deg_per_g().abs() < 0.01);
    }

    #[test]
    fn low_speed_uses_kinematic_fallback() {
        let p = VehicleParams::default();
        let mut s = at_speed(1.0);
        let delta = 0.2;
        integrate(&p, &mut s, 0.0, delta, 0.01);
        // Kinematic yaw rate v tan β / lr with tan β = lr tan δ / L, i.e. v tan δ / L.
        let expected = 1.0 * delta.tan() / p.wheelbase_m();
        assert!((s.yaw_rate_radps - expected).abs() < 1e-12);
        assert!(s.lateral_speed_mps.is_finite() && s.yaw_rate_radps.is_finite());
        // From rest, braking does nothing and the state stays finite.
        let mut rest = at_speed(0.0);
        for _ in 0..100 {
            integrate(&p, &mut rest, -5.0, 0.3, 0.01);
        }
        assert_eq!(rest.speed_mps, 0.0);
        assert_eq!((rest.x_m, rest.y_m), (0.0, 0.0));
        // Accelerating through the threshold switches models without a jump.
        let mut s = at_speed(1.9);
        let mut last = s;
        for _ in 0..50 {
            integrate(&p, &mut s, 2.0, 0.01, 0.01);
            assert!(
                (s.yaw_rate_radps - last.yaw_rate_radps).abs() < 0.01,
                "yaw rate jumped"
            );
            last = s;
        }
        assert!(s.speed_mps > KINEMATIC_BELOW_MPS);
    }

    #[test]
    fn braking_stops_at_zero() {
        let p = VehicleParams::default();
        let mut s = at_speed(3.0);
        for _ in 0..200 {
            integrate(&p, &mut s, -8.0, 0.0, 0.01);
        }
        assert_eq!(s.speed_mps, 0.0);
    }
}
