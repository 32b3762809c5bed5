//! The road: a straight highway of `lanes` parallel lanes. World frame (docs/model.md, "Frame,
//! lanes and units"): x along the
//! road in the direction of travel, y to the left, z up. Lane 1 is the leftmost; its centre
//! line is y = 0 and lane k's centre is y = -(k-1)·w, the paper's lateral coordinate negated.

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Road {
    pub lanes: u32,
    pub lane_width_m: f64,
    pub length_m: f64,
}

impl Road {
    /// Centre line of lane `lane` (1-based).
    pub fn lane_center_y(&self, lane: u32) -> f64 {
        -((lane as f64) - 1.0) * self.lane_width_m
    }

    /// The lane whose strip contains `y`, clamped to the road (a vehicle off the road is
    /// attributed to the nearest edge lane).
    pub fn lane_at(&self, y: f64) -> u32 {
        let k = (-y / self.lane_width_m).round() + 1.0;
        k.clamp(1.0, self.lanes as f64) as u32
    }

    /// y of the boundary line between lane `k` and `k+1` (k = 0 is the left road edge).
    pub fn boundary_y(&self, k: u32) -> f64 {
        self.lane_width_m * 0.5 - k as f64 * self.lane_width_m
    }

    pub fn left_edge_y(&self) -> f64 {
        self.boundary_y(0)
    }

    pub fn right_edge_y(&self) -> f64 {
        self.boundary_y(self.lanes)
    }

    /// Lane `lane + offset` when it exists (offset -1 = left, +1 = right).
    pub fn neighbor_lane(&self, lane: u32, offset: i32) -> Option<u32> {
        let l = lane as i64 + offset as i64;
        (l >= 1 && l <= self.lanes as i64).then_some(l as u32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_and_boundaries() {
        let r = Road {
            lanes: 3,
            lane_width_m: 3.3,
            length_m: 1000.0,
        };
        assert_eq!(r.lane_center_y(1), 0.0);
        assert!((r.lane_center_y(3) + 6.6).abs() < 1e-12);
        assert_eq!(r.lane_at(0.0), 1);
        assert_eq!(r.lane_at(-1.6), 1);
        assert_eq!(r.lane_at(-1.7), 2);
        assert_eq!(r.lane_at(-100.0), 3);
        assert!((r.left_edge_y() - 1.65).abs() < 1e-12);
        assert!((r.right_edge_y() + 8.25).abs() < 1e-12);
        assert_eq!(r.neighbor_lane(1, -1), None);
        assert_eq!(r.neighbor_lane(3, 1), None);
        assert_eq!(r.neighbor_lane(2, 1), Some(3));
    }
}
