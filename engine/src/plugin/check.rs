//! Every decision is checked before physics sees it: NaN, infinity, a lane off the road, an
//! unknown mode or a vehicle id that does not echo the observation stop the run with a message
//! naming plugin, vehicle, step and value.

use laneplay_abi::ffi::*;

/// What is wrong with one decision, if anything.
pub fn check_decision(obs: &LpObservation, d: &LpDecision) -> Result<(), String> {
    if d.vehicle_id != obs.vehicle_id {
        return Err(format!(
            "vehicle_id {} does not echo the observation's vehicle_id {} (decision i must answer observation i)",
            d.vehicle_id, obs.vehicle_id
        ));
    }
    if d.target_lane < 1 || d.target_lane > obs.lane_count {
        return Err(format!(
            "target_lane {} is off the road: lanes are 1..={} (1 = leftmost)",
            d.target_lane, obs.lane_count
        ));
    }
    match d.long_mode {
        LP_LONG_ACCEL | LP_LONG_SPEED => {}
        other => {
            return Err(format!(
                "long_mode {other} is unknown: use LP_LONG_ACCEL (0) or LP_LONG_SPEED (1)"
            ));
        }
    }
    if !d.long_value.is_finite() {
        return Err(format!(
            "long_value is {} (must be a finite number)",
            d.long_value
        ));
    }
    if d.long_mode == LP_LONG_SPEED && d.long_value < 0.0 {
        return Err(format!(
            "long_value is a desired speed of {} m/s (must be >= 0)",
            d.long_value
        ));
    }
    if !d.lane_change_duration_s.is_finite() || d.lane_change_duration_s < 0.0 {
        return Err(format!(
            "lane_change_duration_s is {} (must be 0 for the default or a positive number of seconds)",
            d.lane_change_duration_s
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs() -> LpObservation {
        LpObservation {
            vehicle_id: 3,
            lane: 2,
            lane_count: 3,
            ..Default::default()
        }
    }

    fn ok() -> LpDecision {
        LpDecision {
            vehicle_id: 3,
            target_lane: 2,
            long_mode: LP_LONG_ACCEL,
            long_value: 0.5,
            ..Default::default()
        }
    }

    #[test]
    fn decisions_are_checked() {
        assert!(check_decision(&obs(), &ok()).is_ok());
        let bad = [
            (
                LpDecision {
                    long_value: f64::NAN,
                    ..ok()
                },
                "NaN",
            ),
            (
                LpDecision {
                    long_value: f64::INFINITY,
                    ..ok()
                },
                "inf",
            ),
            (
                LpDecision {
                    target_lane: 4,
                    ..ok()
                },
                "off the road",
            ),
            (
                LpDecision {
                    target_lane: 0,
                    ..ok()
                },
                "off the road",
            ),
            (
                LpDecision {
                    vehicle_id: 9,
                    ..ok()
                },
                "does not echo",
            ),
            (LpDecision { long_mode: 7, ..ok() }, "unknown"),
        ];
        for (d, needle) in bad {
            let e = check_decision(&obs(), &d).unwrap_err();
            assert!(e.contains(needle), "{e}");
        }
    }
}
