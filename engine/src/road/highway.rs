//! The common highway shapes as a road network, without OpenDRIVE: a main road of `lanes`
//! lanes, straight or with curves (arcs entered and left by clothoid spirals), on-ramps that
//! join it as an acceleration lane which then tapers away, lane drops (the rightmost lane
//! tapers to nothing), and exits (a deceleration lane opens and leaves as a ramp). The scenario's
//! native `[road]` form (docs/scenarios.md) is read into a [`Highway`]; [`Highway::network`]
//! builds the same kind of network an OpenDRIVE file gives: the main road is cut where a ramp
//! joins or leaves, and the pieces meet the ramps in direct junctions.

use super::geometry::{Piece, Pose, ReferenceLine, Shape};
use super::lanes::{Cubic, Lane, Lanes, Section};
use super::network::{Connection, Contact, Junction, Link, Network, Road};

/// A curve of the main road: from `at_m`, `length_m` long, of radius `radius_m` (positive turns
/// left), entered and left by spirals of `spiral_m` each (inside the length).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Curve {
    pub at_m: f64,
    pub length_m: f64,
    pub radius_m: f64,
    pub spiral_m: f64,
}

/// An on-ramp: a one-lane ramp of `ramp_m` joins the main road at `at_m` as a lane on its
/// right, at full width for `length_m` (the acceleration lane), which then tapers to nothing over
/// `taper_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OnRamp {
    pub at_m: f64,
    pub length_m: f64,
    pub taper_m: f64,
    pub ramp_m: f64,
}

/// An exit: a lane opens on the right over `taper_m`, runs at full width for `length_m` (the
/// deceleration lane) and leaves the main road at `at_m` as a one-lane ramp of `ramp_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exit {
    pub at_m: f64,
    pub length_m: f64,
    pub taper_m: f64,
    pub ramp_m: f64,
}

/// A lane drop: the rightmost lane narrows to nothing over `taper_m` and has ended at `at_m`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaneDrop {
    pub at_m: f64,
    pub taper_m: f64,
}

/// A highway described by its shapes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Highway {
    pub lanes: u32,
    pub lane_width_m: f64,
    pub length_m: f64,
    pub curves: Vec<Curve>,
    pub on_ramps: Vec<OnRamp>,
    pub exits: Vec<Exit>,
    pub lane_drops: Vec<LaneDrop>,
}

/// How sharply a ramp meets the main road: it runs at this angle to it, then turns onto it
/// along an arc of [`RAMP_TURN_M`] (rad, about 4°).
pub const RAMP_ANGLE_RAD: f64 = 0.07;
/// The arc over which a ramp turns onto (or off) the main road (m).
pub const RAMP_TURN_M: f64 = 60.0;

/// The ids of the roads a highway is built of, for placing vehicles: `main-K` for the K-th
/// stretch of the main road (from 0), `ramp-K` for on-ramp K, `exit-K` for exit K.
pub fn main_id(k: usize) -> String {
    format!("main-{k}")
}

impl Highway {
    /// The main road's reference line, end to end: lines, and each curve as spiral, arc,
    /// spiral.
    fn main_line(&self) -> ReferenceLine {
        let mut curves = self.curves.clone();
        curves.sort_by(|a, b| a.at_m.total_cmp(&b.at_m));
        let mut line = ReferenceLine::default();
        let mut at = Pose {
            x: 0.0,
            y: 0.0,
            hdg: 0.0,
            curvature: 0.0,
        };
        let mut s = 0.0;
        let push = |line: &mut ReferenceLine, s: &mut f64, at: &mut Pose, len: f64, shape: Shape| {
            if len > 1e-9 {
                let piece = Piece::new(*s, at.x, at.y, at.hdg, len, shape);
                *at = piece.end();
                *s += len;
                line.pieces.push(piece);
            }
        };
        for c in curves {
            let straight = c.at_m - s;
            push(&mut line, &mut s, &mut at, straight, Shape::Line);
            let k = 1.0 / c.radius_m;
            let spiral = c.spiral_m.min(c.length_m / 2.0);
            push(
                &mut line,
                &mut s,
                &mut at,
                spiral,
                Shape::Spiral {
                    curv_start: 0.0,
                    curv_end: k,
                },
            );
            push(
                &mut line,
                &mut s,
                &mut at,
                c.length_m - 2.0 * spiral,
                Shape::Arc { curvature: k },
            );
            push(
                &mut line,
                &mut s,
                &mut at,
                spiral,
                Shape::Spiral {
                    curv_start: k,
                    curv_end: 0.0,
                },
            );
        }
        let rest = self.length_m - s;
        push(&mut line, &mut s, &mut at, rest, Shape::Line);
        line
    }

    /// The network: the main road cut at each ramp, the ramps, and a direct junction at each
    /// cut.
    pub fn network(&self) -> Network {
        let main = self.main_line();
        let w = self.lane_width_m;
        // Where the main road is cut: where an on-ramp joins, where an exit leaves.
        let mut cuts: Vec<f64> = self
            .on_ramps
            .iter()
            .map(|r| r.at_m)
            .chain(self.exits.iter().map(|e| e.at_m))
            .filter(|&c| c > 0.0 && c < self.length_m)
            .collect();
        cuts.sort_by(f64::total_cmp);
        cuts.dedup();
        let bounds: Vec<f64> = std::iter::once(0.0)
            .chain(cuts.iter().copied())
            .chain([self.length_m])
            .collect();
        let mut net = Network::default();
        for (k, span) in bounds.windows(2).enumerate() {
            let (a, b) = (span[0], span[1]);
            let line = slice(&main, a, b);
            let lanes = self.main_lanes(a, b);
            net.roads.push(Road::new(main_id(k), b - a, line, lanes));
        }
        for (k, &cut) in cuts.iter().enumerate() {
            let j = net.junctions.len();
            net.roads[k].successor = Some(Link::Junction { junction: j });
            net.roads[k + 1].predecessor = Some(Link::Junction { junction: j });
            let before = &net.roads[k];
            let last = before.lanes.sections.len() - 1;
            let after_first = &net.roads[k + 1].lanes.sections[0];
            let through: Vec<(i32, i32)> = before.lanes.sections[last]
                .right
                .iter()
                .filter(|l| {
                    after_first.lane(l.id).is_some() && before.lanes.width(last, l.id, before.length) > 1e-6
                })
                .map(|l| (l.id, l.id))
                .collect();
            let mut junction = Junction {
                id: format!("j{k}"),
                direct: true,
                connections: vec![Connection {
                    incoming: k,
                    connecting: k + 1,
                    contact: Contact::Start,
                    lane_links: through,
                }],
            };
            let end = main.pose_at(cut);
            let n_here = self.base_lanes_at(cut) as i32;
            if let Some((i, r)) = self.on_ramps.iter().enumerate().find(|(_, r)| r.at_m == cut) {
                // The ramp ends on the acceleration lane's left edge, heading along the main road.
                let (x, y) = main.to_world(cut, -(n_here as f64) * w);
                let line = ramp_line(
                    Pose {
                        x,
                        y,
                        hdg: end.hdg,
                        curvature: 0.0,
                    },
                    r.ramp_m,
                    true,
                );
                let mut road = Road::new(format!("ramp-{i}"), r.ramp_m, line, one_lane(w));
                road.successor = Some(Link::Junction { junction: j });
                net.roads.push(road);
                junction.connections.push(Connection {
                    incoming: net.roads.len() - 1,
                    connecting: k + 1,
                    contact: Contact::Start,
                    lane_links: vec![(-1, -(n_here + 1))],
                });
            }
            if let Some((i, e)) = self.exits.iter().enumerate().find(|(_, e)| e.at_m == cut) {
                let (x, y) = main.to_world(cut, -(n_here as f64) * w);
                let line = ramp_line(
                    Pose {
                        x,
                        y,
                        hdg: end.hdg,
                        curvature: 0.0,
                    },
                    e.ramp_m,
                    false,
                );
                let mut road = Road::new(format!("exit-{i}"), e.ramp_m, line, one_lane(w));
                road.predecessor = Some(Link::Junction { junction: j });
                net.roads.push(road);
                junction.connections.push(Connection {
                    incoming: k,
                    connecting: net.roads.len() - 1,
                    contact: Contact::Start,
                    lane_links: vec![(-(n_here + 1), -1)],
                });
            }
            net.junctions.push(junction);
        }
        net
    }

    /// Lanes of the main road before any lane drop at `s` has ended (the base lanes there).
    fn base_lanes_at(&self, s: f64) -> u32 {
        let dropped = self.lane_drops.iter().filter(|d| d.at_m <= s + 1e-9).count() as u32;
        self.lanes.saturating_sub(dropped).max(1)
    }

    /// The lanes of the main road's stretch from `a` to `b`: a section wherever a lane opens,
    /// reaches its full width, starts to taper or ends.
    fn main_lanes(&self, a: f64, b: f64) -> Lanes {
        let w = self.lane_width_m;
        let mut marks = vec![a];
        for r in &self.on_ramps {
            marks.extend([r.at_m, r.at_m + r.length_m, r.at_m + r.length_m + r.taper_m]);
        }
        for e in &self.exits {
            marks.extend([e.at_m - e.length_m - e.taper_m, e.at_m - e.length_m, e.at_m]);
        }
        for d in &self.lane_drops {
            marks.extend([d.at_m - d.taper_m, d.at_m]);
        }
        let mut marks: Vec<f64> = marks.into_iter().filter(|&m| m >= a && m < b - 1e-6).collect();
        marks.sort_by(f64::total_cmp);
        marks.dedup_by(|x, y| (*x - *y).abs() < 1e-6);
        let mut lanes = Lanes::default();
        for (i, &s0) in marks.iter().enumerate() {
            let s1 = marks.get(i + 1).copied().unwrap_or(b);
            let mid = 0.5 * (s0 + s1);
            let base = self.base_lanes_at(mid);
            let mut right: Vec<Lane> = (1..=base as i32).map(|k| lane(-k, vec![flat(w)])).collect();
            // The rightmost base lane narrowing towards a drop.
            if let Some(d) = self
                .lane_drops
                .iter()
                .find(|d| mid > d.at_m - d.taper_m && mid < d.at_m)
                && let Some(last) = right.last_mut()
            {
                last.width = vec![taper(s0 - (d.at_m - d.taper_m), w, 0.0, d.taper_m)];
            }
            // An extra lane on the right: an acceleration lane after a ramp, or a deceleration
            // lane before an exit.
            let extra = self
                .on_ramps
                .iter()
                .find(|r| mid > r.at_m && mid < r.at_m + r.length_m + r.taper_m)
                .map(|r| {
                    if mid < r.at_m + r.length_m {
                        flat(w)
                    } else {
                        taper(s0 - (r.at_m + r.length_m), w, 0.0, r.taper_m)
                    }
                })
                .or_else(|| {
                    self.exits
                        .iter()
                        .find(|e| mid > e.at_m - e.length_m - e.taper_m && mid < e.at_m)
                        .map(|e| {
                            if mid < e.at_m - e.length_m {
                                taper(s0 - (e.at_m - e.length_m - e.taper_m), 0.0, w, e.taper_m)
                            } else {
                                flat(w)
                            }
                        })
                });
            if let Some(width) = extra {
                right.push(lane(-(base as i32) - 1, vec![width]));
            }
            lanes.sections.push(Section {
                s: s0 - a,
                left: vec![],
                right,
                center_mark: Some("solid".into()),
            });
        }
        // Lane links between sections: the same id goes on where the next section has it and
        // this one does not end (a dropped lane and a closed taper have no successor).
        let n = lanes.sections.len();
        for i in 0..n {
            let end = if i + 1 < n { lanes.sections[i + 1].s } else { b - a };
            let ids: Vec<i32> = lanes.sections[i].right.iter().map(|l| l.id).collect();
            for id in ids {
                let width_at_end = lanes.width(i, id, end - 1e-9);
                let goes_on = i + 1 < n && lanes.sections[i + 1].lane(id).is_some() && width_at_end > 1e-6;
                let lane_in_next = i + 1 < n && lanes.sections[i + 1].lane(id).is_some();
                if let Some(l) = lanes.sections[i].right.iter_mut().find(|l| l.id == id) {
                    l.successor = if goes_on || (i + 1 == n) { Some(id) } else { None };
                }
                if goes_on
                    && lane_in_next
                    && let Some(l) = lanes.sections[i + 1].right.iter_mut().find(|l| l.id == id)
                {
                    l.predecessor = Some(id);
                }
            }
            if i == 0 {
                for l in &mut lanes.sections[0].right {
                    l.predecessor = Some(l.id);
                }
            }
        }
        lanes
    }
}

fn lane(id: i32, width: Vec<Cubic>) -> Lane {
    Lane {
        id,
        kind: "driving".into(),
        width,
        predecessor: None,
        successor: None,
        mark: Some("broken".into()),
    }
}

fn flat(w: f64) -> Cubic {
    Cubic {
        s: 0.0,
        a: w,
        b: 0.0,
        c: 0.0,
        d: 0.0,
    }
}

/// The width from `w0` to `w1` over `len` with zero slope at both ends (a cubic), starting
/// `offset` m before the section's start (a taper cut by a section boundary goes on as one).
fn taper(offset: f64, w0: f64, w1: f64, len: f64) -> Cubic {
    let dw = w1 - w0;
    Cubic {
        s: -offset,
        a: w0,
        b: 0.0,
        c: 3.0 * dw / (len * len),
        d: -2.0 * dw / (len * len * len),
    }
}

/// A one-lane ramp road: its lane -1.
fn one_lane(w: f64) -> Lanes {
    let mut l = lane(-1, vec![flat(w)]);
    l.predecessor = Some(-1);
    l.successor = Some(-1);
    Lanes {
        offset: vec![],
        sections: vec![Section {
            s: 0.0,
            left: vec![],
            right: vec![l],
            center_mark: Some("solid".into()),
        }],
    }
}

/// A ramp's reference line of length `len` meeting the main road at `at` (its left edge there,
/// heading along the main road): an on-ramp runs at [`RAMP_ANGLE_RAD`] towards the main road and
/// turns onto it, ending at `at`; an exit starts at `at` and turns off to the right.
fn ramp_line(at: Pose, len: f64, joins: bool) -> ReferenceLine {
    let turn = RAMP_TURN_M.min(len / 2.0);
    let k = RAMP_ANGLE_RAD / turn;
    if joins {
        // Laid from a start at the origin heading `RAMP_ANGLE_RAD` to the left, then moved so
        // that its end is `at`.
        let first = Piece::new(0.0, 0.0, 0.0, RAMP_ANGLE_RAD, len - turn, Shape::Line);
        let e = first.end();
        let second = Piece::new(len - turn, e.x, e.y, e.hdg, turn, Shape::Arc { curvature: -k });
        let end = second.end();
        let (sin, cos) = at.hdg.sin_cos();
        let place = |p: &Piece| {
            let (dx, dy) = (p.x - end.x, p.y - end.y);
            Piece::new(
                p.s,
                at.x + cos * dx - sin * dy,
                at.y + sin * dx + cos * dy,
                p.hdg + at.hdg,
                p.length,
                p.shape.clone(),
            )
        };
        ReferenceLine {
            pieces: vec![place(&first), place(&second)],
        }
    } else {
        let first = Piece::new(0.0, at.x, at.y, at.hdg, turn, Shape::Arc { curvature: -k });
        let e = first.end();
        let second = Piece::new(turn, e.x, e.y, e.hdg, len - turn, Shape::Line);
        ReferenceLine {
            pieces: vec![first, second],
        }
    }
}

/// The stretch of `line` from `a` to `b`, as a line of its own starting at s = 0: each piece
/// that overlaps it, cut to it (lines, arcs and spirals: a spiral cut keeps its curvature).
pub fn slice(line: &ReferenceLine, a: f64, b: f64) -> ReferenceLine {
    let mut out = ReferenceLine::default();
    for p in &line.pieces {
        let (p0, p1) = (p.s.max(a), (p.s + p.length).min(b));
        if p1 - p0 <= 1e-9 {
            continue;
        }
        let start = p.pose_at(p0 - p.s);
        let shape = match p.shape {
            Shape::Spiral { .. } => Shape::Spiral {
                curv_start: start.curvature,
                curv_end: p.pose_at(p1 - p.s).curvature,
            },
            ref other => other.clone(),
        };
        out.pieces
            .push(Piece::new(p0 - a, start.x, start.y, start.hdg, p1 - p0, shape));
    }
    out
}

#[cfg(test)]
#[path = "highway_tests.rs"]
mod tests;
