//! The driver's manipulation (paper eq. 3, 4, 5): a decision is executed by a smooth reference
//! and two saturated PD controllers. A lane change follows a quintic lateral profile from the
//! current lane centre to the target centre over T_lc(q); the lateral PD (eq. 4) tracks it with
//! the steering angle; the longitudinal PD (eq. 3) blends a speed loop and a headway loop.
//!
//! Gains (the paper asks for "slightly over-damped"; docs/model.md, "Driver's manipulation"):
//! - lateral: ω = 2.0 rad/s, ζ = 1.2 on the lateral-position error, scheduled by (L + K v²)/v²
//!   so the closed loop has the same poles at every speed, plus the reference's lateral
//!   acceleration as feed-forward. Tracking a 4.5 s quintic at 100 km/h: worst error 4.0 cm
//!   (ω = 1.0 gave 9.8 cm: the tyre lag the feed-forward ignores); no overshoot on a 3.3 m step.
//! - longitudinal speed loop: k_v = 0.5 1/s (P only: the derivative of a speed error is the
//!   acceleration itself, so a D term would be an algebraic loop).
//! - longitudinal headway loop: k_p = 0.1 1/s², k_d = 0.7 1/s (ω_n = 0.32 rad/s, ζ = 1.1).

use crate::world::driver::{Disposition, LaneChange};
use crate::world::place::{Place, curvature_at};
use crate::world::vehicle::{VehicleParams, VehicleState};

const G: f64 = 9.81;

/// The quintic lateral reference (y, ẏ, ÿ) of lane change `lc` at time `t_s`: from the change's
/// initial lateral state to rest at the target centre.
pub fn lane_change_reference(lc: &LaneChange, t_s: f64) -> (f64, f64, f64) {
    if lc.y_dot_from_mps != 0.0 || lc.y_ddot_from_mps2 != 0.0 {
        return moving_start_reference(lc, t_s);
    }
    let tau = lc.progress(t_s);
    let d = lc.y_to_m - lc.y_from_m;
    let big_t = lc.duration_s;
    let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
    let ds = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / big_t;
    let dds = 60.0 * tau * (1.0 - 3.0 * tau + 2.0 * tau * tau) / (big_t * big_t);
    if tau >= 1.0 {
        return (lc.y_to_m, 0.0, 0.0);
    }
    (lc.y_from_m + d * s, d * ds, d * dds)
}

/// The quintic from (y0, v0, a0) to (y1, 0, 0) over T: y(s) = Σ c_k s^k, s = t - t_start, with
/// c0..c2 = y0, v0, a0/2 and c3..c5 from the end conditions (the minimum-jerk boundary-value
/// solution; with v0 = a0 = 0 it is the rest-to-rest profile above).
fn moving_start_reference(lc: &LaneChange, t_s: f64) -> (f64, f64, f64) {
    let big_t = lc.duration_s;
    if t_s - lc.t_start_s >= big_t {
        return (lc.y_to_m, 0.0, 0.0);
    }
    let s = (t_s - lc.t_start_s).max(0.0);
    let (d, v0, a0) = (lc.y_to_m - lc.y_from_m, lc.y_dot_from_mps, lc.y_ddot_from_mps2);
    let (t2, t3) = (big_t * big_t, big_t * big_t * big_t);
    let c3 = (20.0 * d - 12.0 * v0 * big_t - 3.0 * a0 * t2) / (2.0 * t3);
    let c4 = (-30.0 * d + 16.0 * v0 * big_t + 3.0 * a0 * t2) / (2.0 * t3 * big_t);
    let c5 = (12.0 * d - 6.0 * v0 * big_t - a0 * t2) / (2.0 * t3 * t2);
    let y = lc.y_from_m + s * (v0 + s * (a0 / 2.0 + s * (c3 + s * (c4 + s * c5))));
    let y_dot = v0 + s * (a0 + s * (3.0 * c3 + s * (4.0 * c4 + s * 5.0 * c5)));
    let y_ddot = a0 + s * (6.0 * c3 + s * (12.0 * c4 + s * 20.0 * c5));
    (y, y_dot, y_ddot)
}

/// Lateral controller gains (see the module doc).
#[derive(Debug, Clone, Copy)]
pub struct LateralGains {
    /// natural frequency of the lateral loop
    pub omega_radps: f64,
    /// damping ratio
    pub zeta: f64,
}

impl Default for LateralGains {
    fn default() -> Self {
        LateralGains {
            omega_radps: 2.0,
            zeta: 1.2,
        }
    }
}

/// Steering limit: ±min(δ_lat, δ_pl), δ_lat[deg] = a_yl[g] (57.3 L g + K_us v²) / v² (eq. 5,
/// Gillespie), K_us in deg/g.
pub fn steering_limit_rad(p: &VehicleParams, d: Disposition, speed_mps: f64) -> f64 {
    let v = speed_mps;
    if v < 1e-3 {
        return p.max_steer_rad;
    }
    let k_us = p.understeer_deg_per_g();
    let delta_lat_deg = d.lateral_accel_limit_g() * (57.3 * p.wheelbase_m() * G + k_us * v * v) / (v * v);
    delta_lat_deg.to_radians().abs().min(p.max_steer_rad)
}

/// Lateral PD with feed-forward (eq. 4): steering angle that tracks the reference (y, ẏ, ÿ).
/// The lateral acceleration of a steady turn is v² δ / (L + K v²), so scaling the PD output
/// by (L + K v²)/v² makes the loop ÿ = ÿ_ref + ω² e + 2ζω ė at every speed. `heading_sin_cos`
/// is the sine and cosine of the state's heading (the step has them from the vehicle's body).
pub fn lateral_steer(
    p: &VehicleParams,
    d: Disposition,
    gains: &LateralGains,
    s: &VehicleState,
    heading_sin_cos: (f64, f64),
    y_ref: (f64, f64, f64),
) -> f64 {
    let (_, y_dot) = s.world_velocity_from(heading_sin_cos);
    let v = s.speed_mps.max(1.0);
    let e = y_ref.0 - s.y_m;
    let e_dot = y_ref.1 - y_dot;
    let demand =
        y_ref.2 + gains.omega_radps * gains.omega_radps * e + 2.0 * gains.zeta * gains.omega_radps * e_dot;
    if demand == 0.0 && p.lr_m * p.cr_npr >= p.lf_m * p.cf_npr {
        // Nothing to correct (a car on its lane's centre): for a car that does not oversteer the
        // factor below is positive, so the angle is this zero, its sign and all, and no limit
        // changes it. Saves the eight divisions of the gain and the limit.
        return demand;
    }
    let k = p.understeer_rad_per_mps2();
    let delta = demand * (p.wheelbase_m() + k * v * v) / (v * v);
    let limit = steering_limit_rad(p, d, s.speed_mps);
    delta.clamp(-limit, limit)
}

/// The lateral PD of [`lateral_steer`] on a road network, in the road's Frenet frame: the
/// error is the reference t minus the vehicle's t (from its place), its rate the reference's
/// minus the vehicle's velocity across the road. Curvature feed-forward: the steady steer of
/// the lane's curve at the reference, (L + K v²)·κ(t_ref), is added to the PD's so the driver
/// is not always behind on a curve. Eq. 5's comfort limit bounds the manoeuvre (the PD's part);
/// the curve itself takes what the road demands, up to the physical limit δ_pl.
pub fn lateral_steer_on_lane(
    p: &VehicleParams,
    d: Disposition,
    gains: &LateralGains,
    s: &VehicleState,
    heading_sin_cos: (f64, f64),
    place: &Place,
    t_ref: (f64, f64, f64),
) -> f64 {
    let (vx, vy) = s.world_velocity_from(heading_sin_cos);
    let (_, t_dot) = place.along_across(vx, vy);
    let v = s.speed_mps.max(1.0);
    let e = t_ref.0 - place.at.t;
    let e_dot = t_ref.1 - t_dot;
    let demand =
        t_ref.2 + gains.omega_radps * gains.omega_radps * e + 2.0 * gains.zeta * gains.omega_radps * e_dot;
    let k = p.understeer_rad_per_mps2();
    let reach = p.wheelbase_m() + k * v * v;
    let limit = steering_limit_rad(p, d, s.speed_mps);
    let manoeuvre = (demand * reach / (v * v)).clamp(-limit, limit);
    let curve = reach * curvature_at(place.road_curvature, t_ref.0);
    (curve + manoeuvre).clamp(-p.max_steer_rad, p.max_steer_rad)
}

/// Longitudinal PD gains (see the module doc).
#[derive(Debug, Clone, Copy)]
pub struct LongitudinalGains {
    /// speed loop: acceleration per m/s of speed error
    pub k_speed_per_s: f64,
    /// headway loop: acceleration per m of gap error
    pub kp_headway_per_s2: f64,
    /// headway loop: acceleration per m/s of closing speed
    pub kd_headway_per_s: f64,
}

impl Default for LongitudinalGains {
    fn default() -> Self {
        LongitudinalGains {
            k_speed_per_s: 0.5,
            kp_headway_per_s2: 0.1,
            kd_headway_per_s: 0.7,
        }
    }
}

/// The leader the headway loop follows: bumper gap and its speed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LeaderGap {
    pub gap_m: f64,
    pub speed_mps: f64,
}

/// Acceleration bounds of eq. 3 with both sides saturated (the paper's `min` bounds only one side;
/// docs/model.md, "Deviations and open choices"): a ∈ [max(-b_l(q), -g_pl_brake), min(g_l(q), g_pl)].
pub fn driver_accel_bounds(p: &VehicleParams, d: Disposition) -> (f64, f64) {
    (
        -d.brake_limit_mps2().min(p.max_brake_mps2),
        d.accel_limit_mps2().min(p.max_accel_mps2),
    )
}

/// Longitudinal PD (eq. 3): weighted mean of a speed loop and a headway loop.
/// d_ref = 2 m + v T_h(q); weight w = 1 when the leader is closer than d_ref, 0 beyond 2 d_ref,
/// linear between.
pub fn longitudinal_accel(
    p: &VehicleParams,
    d: Disposition,
    gains: &LongitudinalGains,
    speed_mps: f64,
    desired_speed_mps: f64,
    leader: Option<LeaderGap>,
) -> f64 {
    let (v, v_desired) = (speed_mps, desired_speed_mps);
    let a_speed = gains.k_speed_per_s * (v_desired - v);
    let a = match leader {
        None => a_speed,
        Some(l) => {
            let d_ref = 2.0 + v * d.headway_time_s();
            let w = (2.0 - l.gap_m / d_ref).clamp(0.0, 1.0);
            let a_headway =
                gains.kp_headway_per_s2 * (l.gap_m - d_ref) + gains.kd_headway_per_s * (l.speed_mps - v);
            w * a_headway + (1.0 - w) * a_speed
        }
    };
    let (lo, hi) = driver_accel_bounds(p, d);
    a.clamp(lo, hi)
}

/// The bumper gap an emergency stop aims to keep: short of contact, with room for the tenth of
/// a second before the next look.
pub const EMERGENCY_MARGIN_M: f64 = 1.0;

/// Emergency braking beyond the driver's comfort limit (not in the paper; docs/model.md,
/// "Deviations and open choices"). The deceleration that stops the closing on `leader` (held at
/// its speed) before the gap falls to `EMERGENCY_MARGIN_M` is Δv² / (2 (gap - margin)). When
/// that exceeds what the driver would do, b_l(q), the comfort limit cannot avoid contact and
/// the driver brakes as hard as needed, up to the vehicle's physical limit: Some(that
/// acceleration, negative). None while comfort braking suffices or the gap is opening.
pub fn emergency_accel(p: &VehicleParams, d: Disposition, speed_mps: f64, leader: LeaderGap) -> Option<f64> {
    let closing = speed_mps - leader.speed_mps;
    if closing <= 0.0 {
        return None;
    }
    let room = leader.gap_m - EMERGENCY_MARGIN_M;
    let needed = if room > 0.0 {
        closing * closing / (2.0 * room)
    } else {
        f64::INFINITY
    };
    (needed > d.brake_limit_mps2().min(p.max_brake_mps2)).then(|| -needed.min(p.max_brake_mps2))
}

/// A plugin's direct acceleration command `wanted`, held back for a standstill ahead (the end
/// of a lane, which the plugin may not know of): where the headway loop of
/// [`longitudinal_accel`] would weigh the standstill (a gap under twice the reference gap),
/// its approach is blended with the command in the same proportion, and the result never
/// exceeds the command. Far from the standstill the command is untouched.
pub fn approach_stop(
    p: &VehicleParams,
    d: Disposition,
    gains: &LongitudinalGains,
    speed_mps: f64,
    wanted: f64,
    stop: LeaderGap,
) -> f64 {
    let v = speed_mps;
    let d_ref = 2.0 + v * d.headway_time_s();
    let w = (2.0 - stop.gap_m / d_ref).clamp(0.0, 1.0);
    if w <= 0.0 {
        return wanted;
    }
    let a_headway =
        gains.kp_headway_per_s2 * (stop.gap_m - d_ref) + gains.kd_headway_per_s * (stop.speed_mps - v);
    let (lo, hi) = driver_accel_bounds(p, d);
    (w * a_headway + (1.0 - w) * wanted).clamp(lo, hi).min(wanted)
}

/// Clamp a plugin's direct acceleration command to the vehicle's physical limits only: a plugin
/// that commands accelerations owns its comfort limits.
pub fn physical_accel(p: &VehicleParams, a: f64) -> f64 {
    a.clamp(-p.max_brake_mps2, p.max_accel_mps2)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::dynamics::integrate;
    use crate::world::driver::ABORT_WINDOW;

    #[test]
    fn quintic_reference_is_smooth_at_both_ends() {
        let lc = LaneChange::new(2, 3, 1.0, 4.5, -3.3, -6.6);
        assert_eq!(lane_change_reference(&lc, 1.0), (-3.3, 0.0, 0.0));
        let (y, dy, ddy) = lane_change_reference(&lc, 5.5);
        assert_eq!((y, dy, ddy), (-6.6, 0.0, 0.0));
        let (ym, _, ddym) = lane_change_reference(&lc, 3.25);
        assert!((ym + 4.95).abs() < 1e-12);
        assert!(ddym.abs() < 1e-12);
    }

    /// A return planned mid-change starts exactly where the change was (position, lateral speed
    /// and acceleration: the reference stays smooth) and ends at rest on the origin centre; an
    /// abort at the end of the window never takes the reference past the lane line.
    #[test]
    fn a_return_continues_the_change_smoothly_and_stays_in_the_lane() {
        let lc = LaneChange::new(2, 3, 1.0, 4.5, -3.3, -6.6);
        let t = 1.0 + ABORT_WINDOW * 4.5 - 1e-9;
        let at_abort = lane_change_reference(&lc, t);
        let back = lc.abort(t, at_abort, -3.3);
        assert!(back.is_return() && !back.can_abort(t));
        assert_eq!(back.duration_s, 2.25);
        let start = lane_change_reference(&back, t);
        for (a, b) in [
            (start.0, at_abort.0),
            (start.1, at_abort.1),
            (start.2, at_abort.2),
        ] {
            assert!((a - b).abs() < 1e-12, "{start:?} vs {at_abort:?}");
        }
        assert!(at_abort.1 < -1.0, "it was moving right, {} m/s", at_abort.1);
        assert_eq!(lane_change_reference(&back, t + 2.25), (-3.3, 0.0, 0.0));
        let widest = (0..=2250)
            .map(|k| lane_change_reference(&back, t + k as f64 * 1e-3).0)
            .fold(f64::INFINITY, f64::min);
        let line = -3.3 - 1.65;
        assert!(
            widest > line,
            "the centre stays in lane 2: {widest} vs the line at {line}"
        );
        assert!(-(widest + 3.3) / 3.3 > 0.44, "it first carries on: {widest}");
        // The end is smooth too: just before it, nearly at rest.
        let (y, dy, _) = lane_change_reference(&back, t + 2.25 - 1e-3);
        assert!((y + 3.3).abs() < 1e-6 && dy.abs() < 1e-4);
    }

    /// A 3.3 m lateral step (the reference jumps to the next lane centre): the PD must settle
    /// without overshooting by more than 2 % (docs/model.md: slightly over-damped).
    #[test]
    fn lateral_step_response_overshoot_below_2_percent() {
        let p = VehicleParams::default();
        for (v, q) in [(27.78, 0.5), (36.11, 1.0), (15.0, 0.0)] {
            let d = Disposition { q };
            let gains = LateralGains::default();
            let mut s = VehicleState {
                speed_mps: v,
                ..Default::default()
            };
            let target = -3.3;
            let mut min_y: f64 = 0.0;
            for _ in 0..3000 {
                let delta = lateral_steer(&p, d, &gains, &s, s.heading_rad.sin_cos(), (target, 0.0, 0.0));
                integrate(&p, &mut s, 0.0, delta, 0.01);
                min_y = min_y.min(s.y_m);
            }
            let overshoot = (target - min_y) / target.abs();
            assert!(overshoot < 0.02, "v {v}: overshoot {:.2} %", overshoot * 100.0);
            assert!((s.y_m - target).abs() < 0.01, "v {v}: settled at {}", s.y_m);
        }
    }

    #[test]
    fn lane_change_tracks_the_quintic() {
        let p = VehicleParams::default();
        let d = Disposition { q: 0.5 };
        let lc = LaneChange::new(2, 3, 0.0, d.lane_change_time_s(), -3.3, -6.6);
        let mut s = VehicleState {
            y_m: -3.3,
            speed_mps: 27.78,
            ..Default::default()
        };
        let mut worst: f64 = 0.0;
        for k in 0..800 {
            let t = k as f64 * 0.01;
            let r = lane_change_reference(&lc, t);
            worst = worst.max((r.0 - s.y_m).abs());
            let delta = lateral_steer(&p, d, &LateralGains::default(), &s, s.heading_rad.sin_cos(), r);
            integrate(&p, &mut s, 0.0, delta, 0.01);
        }
        assert!(worst < 0.05, "tracking error {worst} m");
        assert!((s.y_m + 6.6).abs() < 0.01);
    }

    /// Speed step 25 -> 30 m/s on a free road: monotone approach (no overshoot beyond 2 %),
    /// acceleration inside the driver's bounds.
    #[test]
    fn speed_loop_step_response() {
        let p = VehicleParams::default();
        let d = Disposition { q: 0.5 };
        let g = LongitudinalGains::default();
        let mut v: f64 = 25.0;
        let mut max_v: f64 = v;
        for _ in 0..6000 {
            let a = longitudinal_accel(&p, d, &g, v, 30.0, None);
            let (lo, hi) = driver_accel_bounds(&p, d);
            assert!(a >= lo && a <= hi);
            v += a * 0.01;
            max_v = max_v.max(v);
        }
        assert!((v - 30.0).abs() < 0.01);
        assert!(max_v <= 30.0 + 0.02 * 5.0);
    }

    /// Following a leader at constant speed from too close: the gap settles at d_ref without
    /// overshooting by more than 2 % of the step.
    #[test]
    fn headway_loop_step_response() {
        let p = VehicleParams::default();
        let d = Disposition { q: 0.5 };
        let g = LongitudinalGains::default();
        let u = 25.0;
        let d_ref = 2.0 + u * d.headway_time_s();
        let (mut gap, mut v) = (d_ref * 0.7, u);
        let step = d_ref - gap;
        let mut max_gap: f64 = gap;
        for _ in 0..20000 {
            let a = longitudinal_accel(
                &p,
                d,
                &g,
                v,
                40.0,
                Some(LeaderGap {
                    gap_m: gap,
                    speed_mps: u,
                }),
            );
            v += a * 0.01;
            gap += (u - v) * 0.01;
            max_gap = max_gap.max(gap);
        }
        assert!((gap - d_ref).abs() < 0.05, "gap {gap} d_ref {d_ref}");
        assert!(max_gap - d_ref < 0.02 * step, "overshoot {}", max_gap - d_ref);
    }

    /// A follower at 30 m/s that finds a car at 10 m/s 25 m ahead (a cut-in): comfort braking,
    /// b_l(0.5) = 4.5 m/s², would need 400 / (2 · 24) = 8.3 m/s², so it cannot avoid contact.
    /// The emergency response brakes at the physical limit and the cars never touch; without it
    /// they collide. Gap closing only slowly, or opening: no emergency.
    #[test]
    fn emergency_braking_avoids_what_comfort_braking_cannot() {
        let p = VehicleParams::default();
        let d = Disposition { q: 0.5 };
        let g = LongitudinalGains::default();
        let closes = |emergency: bool| -> f64 {
            let (mut gap, mut v, lead) = (25.0, 30.0, 10.0);
            let mut min_gap = gap;
            for _ in 0..1000 {
                let leader = LeaderGap {
                    gap_m: gap,
                    speed_mps: lead,
                };
                let mut a = longitudinal_accel(&p, d, &g, v, 30.0, Some(leader));
                if emergency && let Some(e) = emergency_accel(&p, d, v, leader) {
                    a = a.min(e);
                }
                v = (v + a * 0.01).max(0.0);
                gap += (lead - v) * 0.01;
                min_gap = min_gap.min(gap);
            }
            min_gap
        };
        assert!(
            closes(false) < 0.0,
            "comfort braking alone collides: {}",
            closes(false)
        );
        let kept = closes(true);
        assert!(kept > 0.0 && kept < EMERGENCY_MARGIN_M + 0.5, "kept {kept} m");
        let at = |gap_m, speed_mps| emergency_accel(&p, d, 30.0, LeaderGap { gap_m, speed_mps });
        assert_eq!(
            at(25.0, 10.0),
            Some(-p.max_brake_mps2),
            "8.3 m/s² needed, 8 available"
        );
        assert_eq!(at(60.0, 25.0), None, "25 / (2 · 59) = 0.2 m/s²: comfort suffices");
        assert_eq!(at(5.0, 31.0), None, "the gap opens");
        assert_eq!(
            at(0.5, 20.0),
            Some(-p.max_brake_mps2),
            "inside the margin: full braking"
        );
        let needed = at(40.0, 10.0).expect("20² / (2 · 39) = 5.1 > 4.5");
        assert!((needed + 400.0 / 78.0).abs() < 1e-12, "{needed}");
        let moderate = at(60.0, 5.0).map(|a| -a);
        assert!(
            moderate.is_some_and(|a| (a - 625.0 / 118.0).abs() < 1e-12),
            "{moderate:?}"
        );
    }

    #[test]
    fn steering_limit_shrinks_with_speed() {
        let p = VehicleParams::default();
        let d = Disposition { q: 0.5 };
        assert_eq!(steering_limit_rad(&p, d, 0.0), p.max_steer_rad);
        let fast = steering_limit_rad(&p, d, 30.0);
        // a_y = 0.35 g at 30 m/s on a neutral car: δ = a_y L / v².
        let expected = (0.35 * 57.3 * p.wheelbase_m() * 9.81 / 900.0f64).to_radians();
        assert!((fast - expected).abs() / expected < 1e-3, "{fast} vs {expected}");
        assert!(steering_limit_rad(&p, d, 10.0) > fast);
    }
}
