//! Vehicle parameters, the dynamic state the integrator advances, and the `Body` every other
//! stage reads. Defaults are CommonRoad vehicle 2 (BMW 320i) with the physical limits of
//! docs/model.md, "Vehicle dynamics (eq. 1, 2)"; the dynamics themselves are
//! physics::dynamics.

use serde::{Deserialize, Serialize};

const G: f64 = 9.81;

/// Physical parameters of one vehicle type. Defaults: CommonRoad vehicle 2 (BMW 320i),
/// with the physical limits of docs/model.md, "Vehicle dynamics (eq. 1, 2)".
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
        self.fields()
            .into_iter()
            .find(|(_, v)| !(v.is_finite() && *v > 0.0))
    }

    /// Every parameter by its scenario key.
    pub fn fields(&self) -> [(&'static str, f64); 11] {
        [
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
        ]
    }
}

/// The dynamic state of one vehicle (x, y, θ, v_long, v_lat, r of docs/model.md, "Vehicle
/// dynamics (eq. 1, 2)") plus the inputs applied during the last step, which the log records.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct VehicleState {
    /// centre along the road (world x), m
    pub x_m: f64,
    /// centre across the road (world y, left positive), m
    pub y_m: f64,
    pub heading_rad: f64,
    /// longitudinal speed in the body frame (never negative: vehicles do not reverse)
    pub speed_mps: f64,
    /// lateral speed in the body frame
    pub lateral_speed_mps: f64,
    pub yaw_rate_radps: f64,
    /// acceleration applied over the last step
    pub accel_mps2: f64,
    /// front steering angle applied over the last step
    pub steer_rad: f64,
}

impl VehicleState {
    /// Velocity in the world frame, m/s.
    pub fn world_velocity(&self) -> (f64, f64) {
        self.world_velocity_from(self.heading_rad.sin_cos())
    }

    /// [`Self::world_velocity`], given the sine and cosine of the heading.
    pub fn world_velocity_from(&self, (s, c): (f64, f64)) -> (f64, f64) {
        let (v, v_lat) = (self.speed_mps, self.lateral_speed_mps);
        (v * c - v_lat * s, v * s + v_lat * c)
    }
}

/// What the rest of the world sees of a vehicle this step: the inputs of perception and of the
/// collision test, refreshed once per step so neither needs the vehicle's internals.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Body {
    pub x_m: f64,
    pub y_m: f64,
    pub heading_rad: f64,
    /// speed along the road (world x on the straight highway)
    pub speed_x_mps: f64,
    pub accel_mps2: f64,
    pub length_m: f64,
    pub width_m: f64,
    /// lane containing the centre
    pub lane: u32,
    /// The lane change under way: -1 to the left, +1 to the right, 0 none.
    pub changing: i8,
    /// How far it has moved sideways since that change began, m (0 when none is under way).
    pub changed_m: f64,
    /// sin and cos of the heading, computed once per step for every test that needs corners.
    pub sin_h: f64,
    pub cos_h: f64,
    /// On the road (traffic runs remove vehicles that have left).
    pub active: bool,
    /// Where it is on the road network, when the run has one. There, `speed_x_mps` is the speed
    /// along the road and `changed_m` is measured in the lane frame (world::place).
    pub at: Option<crate::road::network::Location>,
}
