//! OpenDRIVE's elements, one function each, into the road model: the header, roads (links,
//! type; the planView and lanes are `plan_view` and `lanes`) and junctions. Every number is checked where it is read (present,
//! finite, in range) and every link is resolved to an index, so `check` and the network see
//! only values that mean something; where each element sits is kept for `check`'s errors.

use std::collections::BTreeMap;

use roxmltree::{Document, Node};

use super::{Notice, OpenDriveError};
use crate::road::network::{Connection, Contact, Junction, Link, Network, Road};

/// Largest coordinate accepted (m): a road 10 000 km from its origin is a unit mistake.
pub const MAX_COORD_M: f64 = 1e7;
/// Sharpest curvature accepted (1/m): a radius of 1 m, tighter than any road's.
pub const MAX_CURVATURE: f64 = 1.0;
/// Widest lane accepted (m).
pub const MAX_WIDTH_M: f64 = 100.0;
/// Longest road accepted (m). Roads are sampled every 2 m to be located on, so the length
/// bounds the memory and time a file can ask for; exporters cut long roads far below this.
pub const MAX_ROAD_LENGTH_M: f64 = 1e5;
/// Most road length in one file (m): 2 000 km of roads, a country's motorways.
pub const MAX_NETWORK_LENGTH_M: f64 = 2e6;

/// A lane link as written, for `check` to test once every road is read.
#[derive(Debug, Clone)]
pub struct LaneLinkSite {
    pub pos: usize,
    pub section: usize,
    pub lane: i32,
    /// True for `<successor>`.
    pub forward: bool,
    pub target: i32,
}

/// Where a road's parts sit in the file.
#[derive(Debug, Clone, Default)]
pub struct RoadSite {
    pub pos: usize,
    pub geometry: Vec<usize>,
    pub width: Vec<(usize, usize, i32, usize)>,
    pub lane_links: Vec<LaneLinkSite>,
}

pub struct Reader<'a, 'input> {
    doc: &'a Document<'input>,
    pub file: String,
    notices: BTreeMap<(String, String), Notice>,
    pub roads: Vec<RoadSite>,
    /// The length of the roads read so far.
    total_length: f64,
}

pub(super) type Result<T> = std::result::Result<T, OpenDriveError>;

/// The element as a user finds it in the file: `<road id="3">`.
pub(super) fn label(node: Node) -> String {
    let name = node.tag_name().name();
    match node.attribute("id") {
        Some(id) => format!("<{name} id=\"{id}\">"),
        None => format!("<{name}>"),
    }
}

pub(super) fn children<'a, 'input>(node: Node<'a, 'input>, name: &str) -> Vec<Node<'a, 'input>> {
    node.children()
        .filter(|c| c.is_element() && c.tag_name().name() == name)
        .collect()
}

pub(super) fn child<'a, 'input>(node: Node<'a, 'input>, name: &str) -> Option<Node<'a, 'input>> {
    node.children()
        .find(|c| c.is_element() && c.tag_name().name() == name)
}

/// Children of a road this reader does not use, and why: told once per kind in the notices.
const IGNORED_IN_ROAD: [(&str, &str); 6] = [
    (
        "objects",
        "laneplay's drivers react to vehicles and lanes, not to roadside objects",
    ),
    (
        "signals",
        "laneplay has no signals or signs: speed comes from the scenario",
    ),
    (
        "surface",
        "the road surface is not modelled (friction comes from the scenario)",
    ),
    ("railroad", "laneplay has no railways"),
    (
        "lateralProfile",
        "laneplay's world is flat: superelevation and crossfall are not modelled",
    ),
    ("userData", "vendor data has no meaning to laneplay"),
];

impl<'a, 'input> Reader<'a, 'input> {
    pub fn new(doc: &'a Document<'input>, file: &str) -> Self {
        Reader {
            doc,
            file: file.into(),
            notices: BTreeMap::new(),
            roads: Vec::new(),
            total_length: 0.0,
        }
    }

    pub fn into_notices(self) -> Vec<Notice> {
        let mut v: Vec<Notice> = self.notices.into_values().collect();
        v.sort_by_key(|n| n.line);
        v
    }

    /// An error at byte `pos` in element `element`.
    pub fn error_at(
        &self,
        pos: usize,
        element: String,
        message: String,
        help: Option<&str>,
    ) -> OpenDriveError {
        let p = self.doc.text_pos_at(pos);
        OpenDriveError {
            file: self.file.clone(),
            line: p.row,
            column: p.col,
            element,
            message,
            help: help.map(str::to_string),
        }
    }

    pub(super) fn error(&self, node: Node, message: String, help: Option<&str>) -> OpenDriveError {
        self.error_at(node.range().start, label(node), message, help)
    }

    pub fn line_of(&self, pos: usize) -> u32 {
        self.doc.text_pos_at(pos).row
    }

    pub(super) fn ignore(&mut self, node: Node, reason: &str) {
        let line = self.line_of(node.range().start);
        let key = (node.tag_name().name().to_string(), reason.to_string());
        self.notices
            .entry(key)
            .and_modify(|n| n.count += 1)
            .or_insert(Notice {
                element: node.tag_name().name().into(),
                line,
                count: 1,
                reason: reason.into(),
            });
    }

    /// A required number attribute, finite.
    pub(super) fn num(&self, node: Node, attr: &str) -> Result<f64> {
        match node.attribute(attr) {
            Some(_) => self.num_or(node, attr, 0.0),
            None => Err(self.error(
                node,
                format!("the attribute `{attr}` is missing"),
                Some("OpenDRIVE requires it on this element"),
            )),
        }
    }

    /// An optional number attribute (`default` when absent), finite.
    pub(super) fn num_or(&self, node: Node, attr: &str, default: f64) -> Result<f64> {
        let Some(text) = node.attribute(attr) else {
            return Ok(default);
        };
        match text.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.error(node, format!("`{attr}` is \"{text}\", not a finite number"), None)),
        }
    }

    pub(super) fn int(&self, node: Node, attr: &str) -> Result<i32> {
        let text = node
            .attribute(attr)
            .ok_or_else(|| self.error(node, format!("the attribute `{attr}` is missing"), None))?;
        text.trim()
            .parse::<i32>()
            .map_err(|_| self.error(node, format!("`{attr}` is \"{text}\", not a whole number"), None))
    }

    pub(super) fn text<'n>(&self, node: Node<'n, 'input>, attr: &str) -> Result<&'n str> {
        node.attribute(attr).ok_or_else(|| {
            self.error(
                node,
                format!("the attribute `{attr}` is missing"),
                Some("OpenDRIVE requires it on this element"),
            )
        })
    }

    /// The whole file.
    pub fn network(&mut self) -> Result<(Network, (u32, u32))> {
        let root = self.doc.root_element();
        if root.tag_name().name() != "OpenDRIVE" {
            return Err(self.error(
                root,
                format!(
                    "the root element is <{}>, not <OpenDRIVE>",
                    root.tag_name().name()
                ),
                Some("give an OpenDRIVE (.xodr) file"),
            ));
        }
        let header =
            child(root, "header").ok_or_else(|| self.error(root, "there is no <header>".into(), None))?;
        let version = self.header(header)?;
        let road_nodes = children(root, "road");
        if road_nodes.is_empty() {
            return Err(self.error(root, "the file has no <road>".into(), None));
        }
        let mut raw_links = Vec::new();
        let mut network = Network::default();
        for node in &road_nodes {
            let (road, links) = self.road(*node)?;
            if network.road_index(&road.id).is_some() {
                return Err(self.error(
                    *node,
                    format!("a second road with id \"{}\"", road.id),
                    Some("road ids are unique in a file"),
                ));
            }
            network.roads.push(road);
            raw_links.push(links);
        }
        let junction_nodes = children(root, "junction");
        let junction_ids: Vec<String> = junction_nodes
            .iter()
            .map(|j| j.attribute("id").unwrap_or_default().to_string())
            .collect();
        // Road links and road-to-junction membership, now that every id is known.
        for (r, links) in raw_links.into_iter().enumerate() {
            let (pred, succ, junction) = links;
            network.roads[r].predecessor = self.resolve(pred, &network, &junction_ids)?;
            network.roads[r].successor = self.resolve(succ, &network, &junction_ids)?;
            if let Some((node_pos, id)) = junction {
                let j = junction_ids.iter().position(|j| *j == id).ok_or_else(|| {
                    self.error_at(
                        node_pos,
                        format!("<road id=\"{}\">", network.roads[r].id),
                        format!("the road belongs to junction \"{id}\", which the file does not have"),
                        Some("`junction` is -1 for a road outside junctions"),
                    )
                })?;
                network.roads[r].junction = Some(j);
            }
        }
        for (j, node) in junction_nodes.iter().enumerate() {
            let junction = self.junction(*node, j, &network)?;
            network.junctions.push(junction);
        }
        for node in root.children().filter(|c| c.is_element()) {
            match node.tag_name().name() {
                "header" | "road" | "junction" => {}
                "controller" => self.ignore(node, "laneplay has no traffic lights"),
                "junctionGroup" => self.ignore(node, "junction groups only name junctions"),
                "station" => self.ignore(node, "laneplay has no railways"),
                _ => self.ignore(node, "not part of what laneplay reads (docs/roads.md)"),
            }
        }
        Ok((network, version))
    }

    fn header(&mut self, node: Node) -> Result<(u32, u32)> {
        let major = self.int(node, "revMajor")?;
        let minor = self.int(node, "revMinor")?;
        if major != 1 {
            return Err(self.error(
                node,
                format!("OpenDRIVE {major}.{minor} is not read"),
                Some("laneplay reads OpenDRIVE 1.4 to 1.8"),
            ));
        }
        if !(4..=8).contains(&minor) {
            let reason =
                format!("OpenDRIVE 1.{minor} is read as 1.4-1.8; what it has beyond them is left out");
            self.ignore(node, &reason);
        }
        for c in node.children().filter(|c| c.is_element()) {
            match c.tag_name().name() {
                "geoReference" => self.ignore(c, "laneplay's world frame is the file's local x/y; the projection only places it on Earth"),
                "offset" => self.ignore(c, "the header's offset moves the whole map and is not applied; coordinates are taken as written"),
                _ => self.ignore(c, "header data has no meaning to laneplay"),
            }
        }
        Ok((major as u32, minor as u32))
    }

    #[allow(clippy::type_complexity)]
    fn road(
        &mut self,
        node: Node,
    ) -> Result<(Road, (Option<RawLink>, Option<RawLink>, Option<(usize, String)>))> {
        let id = self.text(node, "id")?.to_string();
        let length = self.num(node, "length")?;
        if length <= 0.0 || length > MAX_ROAD_LENGTH_M {
            return Err(self.error(
                node,
                format!("the road's length is {length} m"),
                Some("a road is longer than 0 and at most 100 km long"),
            ));
        }
        self.total_length += length;
        if self.total_length > MAX_NETWORK_LENGTH_M {
            return Err(self.error(
                node,
                format!(
                    "with this road the file has more than {} km of roads",
                    MAX_NETWORK_LENGTH_M / 1e3
                ),
                Some("laneplay reads at most 2 000 km of roads from one file"),
            ));
        }
        let junction = match node.attribute("junction").map(str::trim) {
            None | Some("-1") | Some("") => None,
            Some(j) => Some((node.range().start, j.to_string())),
        };
        let mut site = RoadSite {
            pos: node.range().start,
            ..RoadSite::default()
        };
        if let Some(rule) = node.attribute("rule")
            && rule != "RHT"
        {
            return Err(self.error(
                node,
                format!("rule=\"{rule}\": left-hand traffic is not driven yet"),
                Some("laneplay drives on the right: vehicles take the right lanes in the direction of s"),
            ));
        }
        let plan = child(node, "planView")
            .ok_or_else(|| self.error(node, "the road has no <planView>".into(), None))?;
        let line = self.plan_view(plan, length, &mut site)?;
        let lanes_node =
            child(node, "lanes").ok_or_else(|| self.error(node, "the road has no <lanes>".into(), None))?;
        let lanes = self.lanes(lanes_node, length, &mut site)?;
        let mut road = Road::new(id, length, line, lanes);
        road.name = node.attribute("name").unwrap_or_default().to_string();
        let mut links = (None, None);
        for c in node.children().filter(|c| c.is_element()) {
            match c.tag_name().name() {
                "link" => {
                    if let Some(p) = child(c, "predecessor") {
                        links.0 = Some(self.raw_link(p)?);
                    }
                    if let Some(s) = child(c, "successor") {
                        links.1 = Some(self.raw_link(s)?);
                    }
                    for n in c.children().filter(|n| n.is_element()) {
                        if n.tag_name().name() == "neighbor" {
                            self.ignore(n, "neighbour links (OpenDRIVE 1.4) are not needed: both directions are one road");
                        }
                    }
                }
                "type" => road.speed_limit = road.speed_limit.or(self.speed(c)?),
                "elevationProfile" => {
                    for e in children(c, "elevation") {
                        let slope = ["b", "c", "d"]
                            .iter()
                            .map(|k| self.num_or(e, k, 0.0))
                            .collect::<Result<Vec<_>>>()?;
                        if slope.iter().any(|v| *v != 0.0) {
                            self.ignore(e, "laneplay's world is flat: grades and heights are not modelled");
                        }
                    }
                }
                "planView" | "lanes" => {}
                name => {
                    if let Some((_, why)) = IGNORED_IN_ROAD.iter().find(|(n, _)| *n == name) {
                        self.ignore(c, why);
                    } else {
                        self.ignore(c, "not part of what laneplay reads (docs/roads.md)");
                    }
                }
            }
        }
        self.roads.push(site);
        Ok((road, (links.0, links.1, junction)))
    }

    /// `<type><speed max unit>`: the limit in m/s.
    fn speed(&self, node: Node) -> Result<Option<f64>> {
        let Some(speed) = child(node, "speed") else {
            return Ok(None);
        };
        let Some(max) = speed.attribute("max") else {
            return Ok(None);
        };
        if matches!(max, "no limit" | "undefined") {
            return Ok(None);
        }
        let v = self.num(speed, "max")?;
        let factor = match speed.attribute("unit").unwrap_or("m/s") {
            "m/s" => 1.0,
            "km/h" => 1.0 / 3.6,
            "mph" => 0.44704,
            u => {
                return Err(self.error(
                    speed,
                    format!("the speed unit \"{u}\" is not one of m/s, km/h, mph"),
                    None,
                ));
            }
        };
        Ok((v > 0.0).then_some(v * factor))
    }

    fn raw_link(&self, node: Node) -> Result<RawLink> {
        let kind = self.text(node, "elementType")?;
        let id = self.text(node, "elementId")?.to_string();
        let contact = match node.attribute("contactPoint") {
            Some("start") => Some(Contact::Start),
            Some("end") => Some(Contact::End),
            None => None,
            Some(c) => {
                return Err(self.error(
                    node,
                    format!("contactPoint=\"{c}\" is neither start nor end"),
                    None,
                ));
            }
        };
        let to_road = match kind {
            "road" => true,
            "junction" => false,
            k => {
                return Err(self.error(
                    node,
                    format!("elementType=\"{k}\" is neither road nor junction"),
                    None,
                ));
            }
        };
        if to_road && contact.is_none() {
            return Err(self.error(
                node,
                "a link to a road needs its contactPoint".into(),
                Some("contactPoint=\"start\" or \"end\": which end of the other road this one meets"),
            ));
        }
        Ok(RawLink {
            pos: node.range().start,
            element: label(node),
            to_road,
            id,
            contact,
        })
    }

    fn resolve(&self, raw: Option<RawLink>, network: &Network, junctions: &[String]) -> Result<Option<Link>> {
        let Some(raw) = raw else { return Ok(None) };
        if raw.to_road {
            let road = network.road_index(&raw.id).ok_or_else(|| {
                self.error_at(
                    raw.pos,
                    raw.element.clone(),
                    format!("it links to road \"{}\", which the file does not have", raw.id),
                    None,
                )
            })?;
            Ok(Some(Link::Road {
                road,
                contact: raw.contact.unwrap_or(Contact::Start),
            }))
        } else {
            let junction = junctions.iter().position(|j| *j == raw.id).ok_or_else(|| {
                self.error_at(
                    raw.pos,
                    raw.element.clone(),
                    format!(
                        "it links to junction \"{}\", which the file does not have",
                        raw.id
                    ),
                    None,
                )
            })?;
            Ok(Some(Link::Junction { junction }))
        }
    }

    fn junction(&mut self, node: Node, j: usize, network: &Network) -> Result<Junction> {
        let id = self.text(node, "id")?.to_string();
        let direct = match node.attribute("type").unwrap_or("default") {
            "default" => false,
            "direct" => true,
            t => {
                return Err(self.error(
                    node,
                    format!("type=\"{t}\" junctions are not read"),
                    Some("laneplay reads default junctions (with connecting roads) and direct ones"),
                ));
            }
        };
        let mut connections = Vec::new();
        for c in children(node, "connection") {
            let road_of = |attr: &str| -> Result<usize> {
                let rid = self.text(c, attr)?;
                network
                    .road_index(rid)
                    .ok_or_else(|| self.error(c, format!("{attr}=\"{rid}\" is not a road of the file"), None))
            };
            let incoming = road_of("incomingRoad")?;
            let connecting = if c.attribute("connectingRoad").is_some() {
                road_of("connectingRoad")?
            } else {
                road_of("linkedRoad")?
            };
            let contact = match self.text(c, "contactPoint")? {
                "start" => Contact::Start,
                "end" => Contact::End,
                p => {
                    return Err(self.error(
                        c,
                        format!("contactPoint=\"{p}\" is neither start nor end"),
                        None,
                    ));
                }
            };
            // The sections where the two roads meet: the incoming road's end that is linked to
            // this junction (a direct junction's roads are linked to it; a connecting road's
            // neighbours too), and the connecting road's end `contact`.
            let inc = &network.roads[incoming];
            let ends: Vec<usize> = [
                (inc.predecessor, 0),
                (inc.successor, inc.lanes.sections.len() - 1),
            ]
            .into_iter()
            .filter(|(l, _)| *l == Some(Link::Junction { junction: j }))
            .map(|(_, sec)| sec)
            .collect();
            let ends = if ends.is_empty() {
                vec![0, inc.lanes.sections.len() - 1]
            } else {
                ends
            };
            let conn = &network.roads[connecting];
            let conn_end = &conn.lanes.sections[if contact == Contact::Start {
                0
            } else {
                conn.lanes.sections.len() - 1
            }];
            let in_incoming = |id: i32| ends.iter().any(|&e| inc.lanes.sections[e].lane(id).is_some());
            let mut lane_links = Vec::new();
            for l in children(c, "laneLink") {
                let (from, to) = (self.int(l, "from")?, self.int(l, "to")?);
                if in_incoming(from) && conn_end.lane(to).is_some() {
                    lane_links.push((from, to));
                } else if in_incoming(to) && conn_end.lane(from).is_some() {
                    // Some exporters write the lanes of traffic leaving the junction this way
                    // round; the lanes it joins are the same.
                    self.ignore(
                        l,
                        "laneLink from the connecting road to the incoming road: read the other way round",
                    );
                    lane_links.push((to, from));
                } else {
                    let end = if contact == Contact::Start { "start" } else { "end" };
                    return Err(self.error(l, format!("lane {from} of road \"{}\" does not meet lane {to} of road \"{}\" at its {end}", inc.id, conn.id), Some("`from` is a lane of the incoming road where it meets the junction, `to` a lane of the connecting road at its contactPoint")));
                }
            }
            connections.push(Connection {
                incoming,
                connecting,
                contact,
                lane_links,
            });
        }
        for c in node.children().filter(|c| c.is_element()) {
            match c.tag_name().name() {
                "connection" => {}
                "priority" => self.ignore(
                    c,
                    "priorities in a junction are not modelled: drivers yield by their own model",
                ),
                "controller" => self.ignore(c, "laneplay has no traffic lights"),
                _ => self.ignore(c, "not part of what laneplay reads (docs/roads.md)"),
            }
        }
        Ok(Junction {
            id,
            direct,
            connections,
        })
    }
}

/// A road link as written, before ids are resolved.
pub struct RawLink {
    pos: usize,
    element: String,
    to_road: bool,
    id: String,
    contact: Option<Contact>,
}
