//! The road network: roads (a reference line with its lanes) joined end to end and through
//! junctions, and the lane graph that follows: which lane a lane runs on into, across section
//! boundaries, road links and junctions. This is what perception walks to find who is ahead
//! in a lane, and what a route is a path through.

use std::collections::BTreeMap;

use super::frenet::{self, Samples};
use super::geometry::{Pose, ReferenceLine};
use super::lanes::Lanes;

/// A lane narrower than this (m) is not there for driving: an acceleration lane before it has
/// opened, a lane after its taper has closed.
pub const MIN_LANE_WIDTH_M: f64 = 0.01;

/// Most lanes one walk of the lane graph visits: a bound on the work of a walk through a
/// network with many short lanes.
const MAX_WALK_LANES: usize = 4096;

/// Which end of a road a link touches.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Contact {
    Start,
    End,
}

/// What a road's end is joined to (indices into the network).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    Road { road: usize, contact: Contact },
    Junction { junction: usize },
}

/// One road of the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Road {
    /// The road's id in its file (OpenDRIVE's `id`, or the native form's name).
    pub id: String,
    pub name: String,
    pub length: f64,
    /// The junction the road belongs to (a connecting road), if any.
    pub junction: Option<usize>,
    pub predecessor: Option<Link>,
    pub successor: Option<Link>,
    pub line: ReferenceLine,
    pub lanes: Lanes,
    /// The speed limit the file gives (m/s), if any.
    pub speed_limit: Option<f64>,
    /// The reference line sampled, for projection and for drawing.
    pub samples: Samples,
    /// How far from the reference line the lanes reach, at most (m): the margin of the box
    /// `Network::locate` tries the road in.
    pub reach: f64,
}

impl Road {
    /// A road ready to locate points on (its reference line sampled).
    pub fn new(id: String, length: f64, line: ReferenceLine, lanes: Lanes) -> Road {
        let samples = Samples::of(&line);
        let reach = reach(&lanes, length);
        Road {
            name: String::new(),
            id,
            length,
            junction: None,
            predecessor: None,
            successor: None,
            line,
            lanes,
            speed_limit: None,
            samples,
            reach,
        }
    }

    /// The world point at (s, t).
    pub fn to_world(&self, s: f64, t: f64) -> (f64, f64) {
        self.line.to_world(s, t)
    }

    /// The reference line's pose at s.
    pub fn pose_at(&self, s: f64) -> Pose {
        self.line.pose_at(s)
    }

    /// (s, t) of a world point, near `hint` (an s) when given.
    pub fn project(&self, x: f64, y: f64, hint: Option<f64>) -> (f64, f64) {
        frenet::project(&self.line, &self.samples, x, y, hint)
    }

    /// The section at the given end of the road.
    fn end_section(&self, contact: Contact) -> usize {
        match contact {
            Contact::Start => 0,
            Contact::End => self.lanes.sections.len().saturating_sub(1),
        }
    }
}

/// One connection of a junction: lanes of `incoming` continue on `connecting` (OpenDRIVE's
/// connecting road, or the linked road of a direct junction), whose end `contact` touches.
#[derive(Debug, Clone, PartialEq)]
pub struct Connection {
    pub incoming: usize,
    pub connecting: usize,
    pub contact: Contact,
    /// (lane of incoming, lane of connecting).
    pub lane_links: Vec<(i32, i32)>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct Junction {
    pub id: String,
    /// True for OpenDRIVE's direct junctions (roads meet without connecting roads).
    pub direct: bool,
    pub connections: Vec<Connection>,
}

/// A lane of the network: road, section, lane id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct LaneRef {
    pub road: usize,
    pub section: usize,
    pub lane: i32,
}

/// Where a lane leads, in the direction of s of its road: the next lane, and whether that lane
/// is entered at its start (`Contact::Start`: its s runs on the same way) or at its end (its s
/// runs back towards us).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Next {
    pub lane: LaneRef,
    pub entered_at: Contact,
}

/// A point of the network: the road and lane it is in, and its s and t on that road.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    pub lane: LaneRef,
    pub s: f64,
    pub t: f64,
}

#[derive(Debug, Clone, PartialEq, Default)]
pub struct Network {
    pub roads: Vec<Road>,
    pub junctions: Vec<Junction>,
}

impl Network {
    /// The road with file id `id`.
    pub fn road_index(&self, id: &str) -> Option<usize> {
        self.roads.iter().position(|r| r.id == id)
    }

    /// The lanes that lane `from` runs into at the far end in the direction of s (`forward`) or
    /// back at its near end (`!forward`): the next section's lane, or across the road's link.
    pub fn lanes_after(&self, from: LaneRef, forward: bool) -> Vec<Next> {
        let Some(road) = self.roads.get(from.road) else {
            return vec![];
        };
        let Some(lane) = road
            .lanes
            .sections
            .get(from.section)
            .and_then(|s| s.lane(from.lane))
        else {
            return vec![];
        };
        let link_id = if forward { lane.successor } else { lane.predecessor };
        // Within the road: the next (or previous) section.
        let inner = if forward {
            (from.section + 1 < road.lanes.sections.len()).then_some(from.section + 1)
        } else {
            from.section.checked_sub(1)
        };
        if let Some(section) = inner {
            let here = LaneRef {
                road: from.road,
                section,
                lane: 0,
            };
            let entered_at = if forward { Contact::Start } else { Contact::End };
            return link_id
                .filter(|&id| road.lanes.sections[section].lane(id).is_some())
                .map(|lane| Next {
                    lane: LaneRef { lane, ..here },
                    entered_at,
                })
                .into_iter()
                .collect();
        }
        let link = if forward { road.successor } else { road.predecessor };
        let mut out = Vec::new();
        match link {
            Some(Link::Road { road: r, contact }) => {
                if let (Some(id), Some(next)) = (link_id, self.roads.get(r)) {
                    let section = next.end_section(contact);
                    if next
                        .lanes
                        .sections
                        .get(section)
                        .and_then(|s| s.lane(id))
                        .is_some()
                    {
                        out.push(Next {
                            lane: LaneRef {
                                road: r,
                                section,
                                lane: id,
                            },
                            entered_at: contact,
                        });
                    }
                }
            }
            Some(Link::Junction { junction }) => {
                out = self.through_junction(from, forward, junction);
            }
            None => {}
        }
        out.sort();
        out.dedup();
        out
    }

    /// Where lane `from` (at the end of its road that joins junction `j`) continues: the
    /// junction's connections from its road, and the roads of the junction whose own lane
    /// links name it (exporters write one or the other, or both).
    fn through_junction(&self, from: LaneRef, forward: bool, j: usize) -> Vec<Next> {
        let Some(junction) = self.junctions.get(j) else {
            return vec![];
        };
        let mut out = Vec::new();
        let mut push = |road: usize, contact: Contact, lane: i32| {
            if let Some(next) = self.roads.get(road) {
                let section = next.end_section(contact);
                if next
                    .lanes
                    .sections
                    .get(section)
                    .and_then(|s| s.lane(lane))
                    .is_some()
                {
                    out.push(Next {
                        lane: LaneRef { road, section, lane },
                        entered_at: contact,
                    });
                }
            }
        };
        let leaving = if forward { Contact::End } else { Contact::Start };
        for c in &junction.connections {
            if c.incoming == from.road {
                for &(a, b) in &c.lane_links {
                    if a == from.lane {
                        push(c.connecting, c.contact, b);
                    }
                }
            }
            // Back through a connection: from the connecting (or, in a direct junction, the
            // linked) road at its contact end to the incoming road's end at the junction.
            if c.connecting == from.road
                && c.contact == leaving
                && let Some(end) = self.junction_end(c.incoming, j)
            {
                for &(a, b) in &c.lane_links {
                    if b == from.lane {
                        push(c.incoming, end, a);
                    }
                }
            }
        }
        // The connecting roads' own links back to `from`'s road.
        for (r, road) in self.roads.iter().enumerate() {
            if road.junction != Some(j) {
                continue;
            }
            for (contact, link) in [(Contact::Start, road.predecessor), (Contact::End, road.successor)] {
                let Some(Link::Road { road: back, .. }) = link else {
                    continue;
                };
                if back != from.road {
                    continue;
                }
                let section = road.end_section(contact);
                for lane in road
                    .lanes
                    .sections
                    .get(section)
                    .into_iter()
                    .flat_map(|s| s.lanes())
                {
                    let named = match contact {
                        Contact::Start => lane.predecessor,
                        Contact::End => lane.successor,
                    };
                    if named == Some(from.lane) {
                        push(r, contact, lane.id);
                    }
                }
            }
        }
        out
    }

    /// The end of road `road` that is linked to junction `j`.
    fn junction_end(&self, road: usize, j: usize) -> Option<Contact> {
        let r = self.roads.get(road)?;
        let at = Some(Link::Junction { junction: j });
        if r.successor == at {
            Some(Contact::End)
        } else if r.predecessor == at {
            Some(Contact::Start)
        } else {
            None
        }
    }

    /// The lane holding the world point (x, y), with its s and t: among roads whose box holds
    /// the point, the one whose lanes hold it; where roads overlap (inside a junction), the one
    /// given as `prefer` first, then the lane whose centre is nearest.
    pub fn locate(&self, x: f64, y: f64, prefer: Option<(usize, f64)>) -> Option<Location> {
        // How far off its lane's centre the point is on road r, when a lane there holds it.
        let on_road = |r: usize, hint: Option<f64>| -> Option<(f64, Location)> {
            let road = &self.roads[r];
            let (s, t) = road.project(x, y, hint);
            // The projection clamps s to the road's ends: a point past an end is not on it.
            if s <= 0.0 || s >= road.length {
                let p = road.pose_at(s);
                let (sin, cos) = p.hdg.sin_cos();
                let along = (x - p.x) * cos + (y - p.y) * sin;
                if (s <= 0.0 && along < -1e-9) || (s >= road.length && along > 1e-9) {
                    return None;
                }
            }
            let (section, lane) = road.lanes.lane_at(s, t)?;
            let off = (t - road.lanes.center_t(section, lane, s)).abs();
            let lane = LaneRef {
                road: r,
                section,
                lane,
            };
            Some((off, Location { lane, s, t }))
        };
        if let Some((r, s)) = prefer.filter(|(r, _)| *r < self.roads.len())
            && let Some((_, at)) = on_road(r, Some(s))
        {
            return Some(at);
        }
        let mut best: Option<(f64, Location)> = None;
        for (r, road) in self.roads.iter().enumerate() {
            let (x0, y0, x1, y1) = road.samples.bounds(road.reach);
            if x < x0 || x > x1 || y < y0 || y > y1 {
                continue;
            }
            if let Some((off, at)) = on_road(r, None)
                && best.as_ref().is_none_or(|(d, _)| off < *d)
            {
                best = Some((off, at));
            }
        }
        best.map(|(_, l)| l)
    }

    /// The lanes of `section` of road `road` a vehicle drives at `s`, from the centre outward:
    /// the right-hand lanes (traffic keeps right and runs along s) of a drivable type that have
    /// a width there. Lane number k of the plugin ABI (1 = leftmost) is entry k - 1.
    pub fn driving_lanes(&self, road: usize, section: usize, s: f64) -> Vec<i32> {
        let Some(r) = self.roads.get(road) else {
            return vec![];
        };
        let Some(sec) = r.lanes.sections.get(section) else {
            return vec![];
        };
        sec.right
            .iter()
            .filter(|l| l.drivable() && r.lanes.width(section, l.id, s) > MIN_LANE_WIDTH_M)
            .map(|l| l.id)
            .collect()
    }

    /// The lanes a vehicle in `lane` goes on to in its direction of travel (along s), entered
    /// at their start.
    pub fn lanes_ahead(&self, lane: LaneRef) -> impl Iterator<Item = LaneRef> {
        self.lanes_after(lane, true)
            .into_iter()
            .filter(|n| n.entered_at == Contact::Start)
            .map(|n| n.lane)
    }

    /// The lanes a vehicle in `lane` came from, left at their end.
    pub fn lanes_behind(&self, lane: LaneRef) -> impl Iterator<Item = LaneRef> {
        self.lanes_after(lane, false)
            .into_iter()
            .filter(|n| n.entered_at == Contact::End)
            .map(|n| n.lane)
    }

    /// Where lane `lane` (its section) starts and ends on its road.
    pub fn lane_span(&self, lane: LaneRef) -> (f64, f64) {
        let r = &self.roads[lane.road];
        (
            r.lanes.sections[lane.section].s,
            r.lanes.section_end(lane.section, r.length),
        )
    }

    /// The distance along the lane graph from (`from`, `s`) forward to (`to`, `to_s`), when `to`
    /// is ahead within `max` m (the shortest way when lanes branch and join).
    pub fn distance_ahead(&self, from: LaneRef, s: f64, to: LaneRef, to_s: f64, max: f64) -> Option<f64> {
        self.shortest_ahead(from, s, max, |lane, entry| {
            (lane == to && to_s >= entry).then_some(to_s - entry)
        })
    }

    /// The distance along the lane graph from (`from`, `s`) to where it first enters road
    /// `road` (0 when it is on it), within `max` m.
    pub fn distance_to_road(&self, from: LaneRef, s: f64, road: usize, max: f64) -> Option<f64> {
        self.shortest_ahead(from, s, max, |lane, _| (lane.road == road).then_some(0.0))
    }

    /// The shortest way ahead along the lane graph from (`from`, `s`), within `max` m, to a lane
    /// where `reached(lane, s it is entered at)` says how much further the target is.
    fn shortest_ahead(
        &self,
        from: LaneRef,
        s: f64,
        max: f64,
        reached: impl Fn(LaneRef, f64) -> Option<f64>,
    ) -> Option<f64> {
        let mut best: Option<f64> = None;
        let mut stack = vec![(from, s, 0.0)];
        let mut seen = 0usize;
        while let Some((lane, entry, done)) = stack.pop() {
            seen += 1;
            if seen > MAX_WALK_LANES {
                break;
            }
            if let Some(rest) = reached(lane, entry) {
                let d = done + rest;
                best = Some(best.map_or(d, |b: f64| b.min(d)));
                continue;
            }
            let (_, end) = self.lane_span(lane);
            let next = done + (end - entry).max(0.0);
            if next > max || best.is_some_and(|b| next >= b) {
                continue;
            }
            for n in self.lanes_ahead(lane) {
                stack.push((n, self.lane_span(n).0, next));
            }
        }
        best.filter(|d| *d <= max)
    }

    /// How far ahead along the lane graph lane `lane` ends, from `s`, for a vehicle that needs
    /// `min_width` m of lane: where the lane narrows below that (a taper), or has no lane to go
    /// on in (a lane drop, the end of an acceleration lane). The end of a road that leads
    /// nowhere (the edge of the network, where traffic leaves) is no lane end. None: no end
    /// within `max` m.
    pub fn lane_end_ahead(&self, lane: LaneRef, s: f64, max: f64, min_width: f64) -> Option<f64> {
        let mut worst: Option<f64> = None;
        let mut stack = vec![(lane, s, 0.0)];
        let mut seen = 0usize;
        while let Some((l, entry, done)) = stack.pop() {
            seen += 1;
            if seen > MAX_WALK_LANES {
                break;
            }
            let (_, end) = self.lane_span(l);
            let road = &self.roads[l.road];
            // Only as far as the look-ahead reaches: a long lane of varying width is not scanned whole.
            let scan_to = end.min(entry + (max - done).max(0.0));
            if let Some(narrow) = narrows(road, l, entry, scan_to, min_width) {
                let at = done + (narrow - entry).max(0.0);
                worst = Some(worst.map_or(at, |w: f64| w.max(at)));
                continue;
            }
            let reach = done + (end - entry).max(0.0);
            let last_section = l.section + 1 == road.lanes.sections.len();
            let next: Vec<LaneRef> = self
                .lanes_ahead(l)
                .filter(|n| {
                    let (start, _) = self.lane_span(*n);
                    self.roads[n.road].lanes.width(n.section, n.lane, start) > MIN_LANE_WIDTH_M
                })
                .collect();
            if next.is_empty() {
                if last_section && road.successor.is_none() {
                    // The edge of the network: the road goes on out of it.
                    return None;
                }
                // Ends here; where lanes branch, the end that is furthest counts (the lane goes
                // on, one way or another, that far).
                worst = Some(worst.map_or(reach, |w: f64| w.max(reach)));
                continue;
            }
            if reach > max {
                return None;
            }
            for n in next {
                stack.push((n, self.lane_span(n).0, reach));
            }
        }
        worst.filter(|d| *d <= max)
    }

    /// Every road's junction links grouped, for tests and the docs: road id -> (predecessor,
    /// successor) as ids.
    pub fn links_by_id(&self) -> BTreeMap<String, (Option<String>, Option<String>)> {
        let name = |l: Option<Link>| {
            l.map(|l| match l {
                Link::Road { road, .. } => self.roads[road].id.clone(),
                Link::Junction { junction } => format!("junction {}", self.junctions[junction].id),
            })
        };
        self.roads
            .iter()
            .map(|r| (r.id.clone(), (name(r.predecessor), name(r.successor))))
            .collect()
    }
}

/// Where lane `l` of `road` first gets narrower than `min_width` between `from` and `to` (its
/// section's stretch), if it does: found in half-metre steps, then to a millimetre by
/// bisection. A lane whose width records are all constant is not searched.
fn narrows(road: &Road, l: LaneRef, from: f64, to: f64, min_width: f64) -> Option<f64> {
    let lane = road.lanes.sections.get(l.section)?.lane(l.lane)?;
    if lane.width.iter().all(|w| w.b == 0.0 && w.c == 0.0 && w.d == 0.0) {
        return (road.lanes.width(l.section, l.lane, from) < min_width).then_some(from);
    }
    let too_narrow = |s: f64| road.lanes.width(l.section, l.lane, s) < min_width;
    let steps = ((to - from) / 0.5).ceil().max(1.0) as usize;
    let mut before = from;
    for i in 0..=steps {
        let s = (from + (to - from) * i as f64 / steps as f64).min(to);
        if too_narrow(s) {
            if i == 0 {
                return Some(from);
            }
            let (mut lo, mut hi) = (before, s);
            while hi - lo > 1e-3 {
                let mid = 0.5 * (lo + hi);
                if too_narrow(mid) { hi = mid } else { lo = mid }
            }
            return Some(lo);
        }
        before = s;
    }
    None
}

/// How far from its reference line a road's lanes reach, at most (m).
fn reach(lanes: &Lanes, length: f64) -> f64 {
    let mut worst: f64 = 0.0;
    for (i, sec) in lanes.sections.iter().enumerate() {
        let end = lanes.section_end(i, length);
        for k in 0..=8 {
            let s = sec.s + (end - sec.s) * k as f64 / 8.0;
            let (l, r) = lanes.edges(s);
            worst = worst.max(l.abs()).max(r.abs());
        }
    }
    worst + 1.0
}
