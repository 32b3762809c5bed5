//! Vehicle state, parameters and the single-track dynamics (paper eq. 1, 2).
//!
//! The lateral dynamics are the linear single-track ("bicycle") model in the standard form of
//! Gillespie and Rajamani, which MODEL.md adopts because it fixes the sign typo in the paper's
//! (2,1) entry. It is singular at v = 0, so below `KINEMATIC_BELOW_MPS` the state is advanced
//! with the kinematic bicycle instead. Integration is classic RK4 over one fixed physics step
//! with the inputs (acceleration, steering angle) held constant across the step.

use nalgebra::{Matrix2, Vector2, Vector6};
use serde::{Deserialize, Serialize};

/// Below this longitudinal speed the dynamic model (which divides by v) is replaced by the
/// kinematic bicycle (MODEL.md: "Below 2 m/s the model is singular").
pub const KINEMATIC_BELOW_MPS: f64 = 2.0;

const G: f64 = 9.81;

/// Physical parameters of one vehicle type. Defaults: CommonRoad vehicle 2 (BMW 320i),
/// reference/model-parameters.md §4; physical limits from MODEL.md.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// m, kg
    pub mass_kg: f64,
    /// Iz, kg m²
    pub yaw_inertia_kgm2: f64,
    /// lf: centre of gravity to front axle, m
    pub lf_m: f64,
    /// lr: centre of gravity to rear axle, m
    pub lr_m: f64,
    /// Cf: front axle cornering stiffness, N/rad
    pub cf_npr: f64,
    /// Cr: rear axle cornering stiffness, N/rad
    pub cr_npr: f64,
    pub length_m: f64,
    pub width_m: f64,
    /// g_pl, the physical acceleration limit, m/s² (> 0)
    pub max_accel_mps2: f64,
    /// the physical braking limit as a positive number, m/s²
    pub max_brake_mps2: f64,
    /// δ_pl, the physical steering limit, rad
    pub max_steer_rad: f64,
}

impl Default for VehicleParams {
    fn default() -> Self {
        VehicleParams {
            mass_kg: 1093.3,
            yaw_inertia_kgm2: 1791.6,
            lf_m: 1.156,
            lr_m: 1.423,
            cf_npr: 129_697.0,
            cr_npr: 105_400.0,
            length_m: 4.508,
            width_m: 1.610,
            max_accel_mps2: 3.5,
            max_brake_mps2: 8.0,
            max_steer_rad: 30f64.to_radians(),
        }
    }
}

impl VehicleParams {
    /// Wheelbase L = lf + lr.
    pub fn wheelbase_m(&self) -> f64 {
        self.lf_m + self.lr_m
    }

    /// Understeer gradient in rad/(m/s²): K = m/L (lr/Cf - lf/Cr) (Rajamani eq. 3.27).
    pub fn understeer_rad_per_mps2(&self) -> f64 {
        self.mass_kg / self.wheelbase_m() * (self.lr_m / self.cf_npr - self.lf_m / self.cr_npr)
    }

    /// Understeer gradient in Gillespie's units, deg/g (used by eq. 5).
    pub fn understeer_deg_per_g(&self) -> f64 {
        self.understeer_rad_per_mps2().to_degrees() * G
    }

    /// Length of the rectangle's diagonal (D_suf is a multiple of it).
    pub fn diagonal_m(&self) -> f64 {
        self.length_m.hypot(self.width_m)
    }

    /// Names the first parameter that is not a positive finite number, for scenario validation.
    pub fn first_invalid(&self) -> Option<(&'static str, f64)> {
        let fields = [
            ("mass_kg", self.mass_kg),
            ("yaw_inertia_kgm2", self.yaw_inertia_kgm2),
            ("lf_m", self.lf_m),
            ("lr_m", self.lr_m),
            ("cf_npr", self.cf_npr),
            ("cr_npr", self.cr_npr),
            ("length_m", self.length_m),
            ("width_m", self.width_m),
            ("max_accel_mps2", self.max_accel_mps2),
            ("max_brake_mps2", self.max_brake_mps2),
            ("max_steer_rad", self.max_steer_rad),
        ];
        fields.into_iter().find(|(_, v)| !(v.is_finite() && *v > 0.0))
    }
}

/// The dynamic state of one vehicle (MODEL.md: x, y, θ, v_long, v_lat, r) plus the inputs
/// applied during the last step, which the log records.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleState {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    /// longitudinal speed in the body frame, m/s (never negative: vehicles do not reverse)
    pub v: f64,
    /// lateral speed in the body frame, m/s
    pub v_lat: f64,
    /// yaw rate, rad/s
    pub r: f64,
    /// acceleration applied over the last step, m/s²
    pub accel: f64,
    /// front steering angle applied over the last step, rad
    pub steer: f64,
}

impl VehicleState {
    /// Velocity in the world frame.
    pub fn world_velocity(&self) -> (f64, f64) {
        let (s, c) = self.heading.sin_cos();
        (self.v * c - self.v_lat * s, self.v * s + self.v_lat * c)
    }
}

/// Linear lateral system of the single-track model at speed v (eq. 2, Rajamani's form):
/// d/dt [v_lat, r] = A [v_lat, r] + B δ.
fn lateral_system(p: &VehicleParams, v: f64) -> (Matrix2<f64>, Vector2<f64>) {
    let (m, iz, lf, lr, cf, cr) = (p.mass_kg, p.yaw_inertia_kgm2, p.lf_m, p.lr_m, p.cf_npr, p.cr_npr);
    let a = Matrix2::new(
        -(cf + cr) / (m * v),
        (-lf * cf + lr * cr) / (m * v) - v,
        (-lf * cf + lr * cr) / (iz * v),
        -(lf * lf * cf + lr * lr * cr) / (iz * v),
    );
    let b = Vector2::new(cf / m, lf * cf / iz);
    (a, b)
}

/// State derivative of the dynamic model (eq. 1, 2) for the state vector
/// [x, y, θ, v, v_lat, r], with A and B frozen at the step's starting speed (the model is
/// linear-parameter-varying in v; freezing it over 10 ms is the usual discretisation).
fn dynamic_derivative(
    s: &Vector6<f64>,
    a_sys: &Matrix2<f64>,
    b_sys: &Vector2<f64>,
    accel: f64,
    steer: f64,
) -> Vector6<f64> {
    let (sin, cos) = s[2].sin_cos();
    let lat = a_sys * Vector2::new(s[4], s[5]) + b_sys * steer;
    Vector6::new(
        s[3] * cos - s[4] * sin,
        s[3] * sin + s[4] * cos,
        s[5],
        accel,
        lat[0],
        lat[1],
    )
}

/// Advance one vehicle by `dt` with acceleration `accel` and steering angle `steer` held
/// constant (zero-order hold). RK4 for the dynamic model; the kinematic bicycle below
/// `KINEMATIC_BELOW_MPS`.
pub fn integrate(p: &VehicleParams, s: &mut VehicleState, accel: f64, steer: f64, dt: f64) {
    // A vehicle at rest cannot brake into reverse.
    let accel = if s.v <= 0.0 && accel < 0.0 { 0.0 } else { accel };
    if s.v < KINEMATIC_BELOW_MPS {
        integrate_kinematic(p, s, accel, steer, dt);
    } else {
        let (a_sys, b_sys) = lateral_system(p, s.v);
        let x0 = Vector6::new(s.x, s.y, s.heading, s.v, s.v_lat, s.r);
        let k1 = dynamic_derivative(&x0, &a_sys, &b_sys, accel, steer);
        let k2 = dynamic_derivative(&(x0 + k1 * (dt / 2.0)), &a_sys, &b_sys, accel, steer);
        let k3 = dynamic_derivative(&(x0 + k2 * (dt / 2.0)), &a_sys, &b_sys, accel, steer);
        let k4 = dynamic_derivative(&(x0 + k3 * dt), &a_sys, &b_sys, accel, steer);
        let x1 = x0 + (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (dt / 6.0);
        s.x = x1[0];
        s.y = x1[1];
        s.heading = x1[2];
        s.v = x1[3];
        s.v_lat = x1[4];
        s.r = x1[5];
    }
    if s.v < 0.0 {
        s.v = 0.0;
    }
    s.accel = accel;
    s.steer = steer;
}

/// Kinematic bicycle at the centre of gravity: slip angle β = atan(lr tan δ / L); the lateral
/// speed and yaw rate are algebraic (v_lat = v tan β, r = v tan β / lr), so switching back to
/// the dynamic model starts from a consistent state.
fn integrate_kinematic(p: &VehicleParams, s: &mut VehicleState, accel: f64, steer: f64, dt: f64) {
    let tan_beta = p.lr_m * steer.tan() / p.wheelbase_m();
    let v0 = s.v;
    let v1 = (v0 + accel * dt).max(0.0);
    let v_mid = 0.5 * (v0 + v1);
    let r = v_mid * tan_beta / p.lr_m;
    let heading_mid = s.heading + 0.5 * r * dt;
    let (sin, cos) = heading_mid.sin_cos();
    let v_lat = v_mid * tan_beta;
    s.x += (v_mid * cos - v_lat * sin) * dt;
    s.y += (v_mid * sin + v_lat * cos) * dt;
    s.heading += r * dt;
    s.v = v1;
    s.v_lat = v1 * tan_beta;
    s.r = v1 * tan_beta / p.lr_m;
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at_speed(v: f64) -> VehicleState {
        VehicleState {
            v,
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
        assert!((s.x - 300.0).abs() < 1e-9, "x = {}", s.x);
        assert_eq!(s.y, 0.0);
        assert_eq!(s.heading, 0.0);
        assert_eq!(s.v, 30.0);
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
                    (s.r - expected).abs() < 1e-6 * expected.abs().max(1.0),
                    "v {v}: r {} expected {expected}",
                    s.r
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
        assert!((s.r - expected).abs() < 1e-12);
        assert!(s.v_lat.is_finite() && s.r.is_finite());
        // From rest, braking does nothing and the state stays finite.
        let mut rest = at_speed(0.0);
        for _ in 0..100 {
            integrate(&p, &mut rest, -5.0, 0.3, 0.01);
        }
        assert_eq!(rest.v, 0.0);
        assert_eq!((rest.x, rest.y), (0.0, 0.0));
        // Accelerating through the threshold switches models without a jump.
        let mut s = at_speed(1.9);
        let mut last = s;
        for _ in 0..50 {
            integrate(&p, &mut s, 2.0, 0.01, 0.01);
            assert!((s.r - last.r).abs() < 0.01, "yaw rate jumped");
            last = s;
        }
        assert!(s.v > KINEMATIC_BELOW_MPS);
    }

    #[test]
    fn braking_stops_at_zero() {
        let p = VehicleParams::default();
        let mut s = at_speed(3.0);
        for _ in 0..200 {
            integrate(&p, &mut s, -8.0, 0.0, 0.01);
        }
        assert_eq!(s.v, 0.0);
    }
}

/// What the rest of the world sees of a vehicle this step: the inputs of perception and of the
/// collision test, refreshed once per step so neither needs the vehicle's internals.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Body {
    pub x: f64,
    pub y: f64,
    pub heading: f64,
    /// speed along the road (world x), m/s
    pub speed_x: f64,
    pub accel: f64,
    pub length: f64,
    pub width: f64,
    /// lane containing the centre
    pub lane: u32,
    /// sin and cos of the heading, computed once per step for every test that needs corners.
    pub sin_h: f64,
    pub cos_h: f64,
    /// On the road (traffic runs remove vehicles that have left).
    pub active: bool,
}
