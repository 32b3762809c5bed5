//! A road's `<lanes>`: lane offsets, lane sections and their lanes (type, links, widths, the
//! first road mark), with the numbering of each side checked.

use roxmltree::Node;

use super::elements::{LaneLinkSite, Reader, Result, RoadSite, child, children};
use crate::road::lanes::{Cubic, Lane, Lanes, Section};

impl Reader<'_, '_> {
    fn cubic(&self, node: Node, s_attr: &str) -> Result<Cubic> {
        Ok(Cubic {
            s: self.num(node, s_attr)?,
            a: self.num_or(node, "a", 0.0)?,
            b: self.num_or(node, "b", 0.0)?,
            c: self.num_or(node, "c", 0.0)?,
            d: self.num_or(node, "d", 0.0)?,
        })
    }

    pub(super) fn lanes(&mut self, node: Node, road_length: f64, site: &mut RoadSite) -> Result<Lanes> {
        let mut lanes = Lanes::default();
        for o in children(node, "laneOffset") {
            lanes.offset.push(self.cubic(o, "s")?);
        }
        lanes.offset.sort_by(|a, b| a.s.total_cmp(&b.s));
        let sections = children(node, "laneSection");
        if sections.is_empty() {
            return Err(self.error(node, "the road has no <laneSection>".into(), None));
        }
        for (i, sec) in sections.iter().enumerate() {
            let s = self.num(*sec, "s")?;
            let before = lanes.sections.last().map_or(-1.0, |p: &Section| p.s);
            if s <= before || s >= road_length || (i == 0 && s.abs() > 1e-6) {
                return Err(self.error(
                    *sec,
                    format!("the section starts at s = {s}"),
                    Some("sections start at 0, in increasing s, each before the road's end"),
                ));
            }
            let mut section = Section {
                s,
                left: vec![],
                right: vec![],
                center_mark: None,
            };
            for side in ["left", "right", "center"] {
                let Some(side_node) = child(*sec, side) else {
                    continue;
                };
                let mut side_lanes = Vec::new();
                for l in children(side_node, "lane") {
                    side_lanes.push(self.lane(l, i, site)?);
                }
                match side {
                    "left" => {
                        side_lanes.sort_by_key(|l| l.id);
                        section.left = side_lanes;
                    }
                    "right" => {
                        side_lanes.sort_by_key(|l| -l.id);
                        section.right = side_lanes;
                    }
                    _ => section.center_mark = side_lanes.first().and_then(|l| l.mark.clone()),
                }
            }
            for (k, l) in section.left.iter().enumerate() {
                if l.id != k as i32 + 1 {
                    return Err(self.error(
                        *sec,
                        format!(
                            "the left lanes are numbered {:?}",
                            section.left.iter().map(|l| l.id).collect::<Vec<_>>()
                        ),
                        Some("left lanes are 1, 2, ... outward, each once"),
                    ));
                }
            }
            for (k, l) in section.right.iter().enumerate() {
                if l.id != -(k as i32) - 1 {
                    return Err(self.error(
                        *sec,
                        format!(
                            "the right lanes are numbered {:?}",
                            section.right.iter().map(|l| l.id).collect::<Vec<_>>()
                        ),
                        Some("right lanes are -1, -2, ... outward, each once"),
                    ));
                }
            }
            lanes.sections.push(section);
        }
        Ok(lanes)
    }

    fn lane(&mut self, node: Node, section: usize, site: &mut RoadSite) -> Result<Lane> {
        let id = self.int(node, "id")?;
        let kind = node.attribute("type").unwrap_or("none").to_string();
        let mut lane = Lane {
            id,
            kind,
            width: vec![],
            predecessor: None,
            successor: None,
            mark: None,
        };
        for c in node.children().filter(|c| c.is_element()) {
            match c.tag_name().name() {
                "link" => {
                    for (name, forward) in [("predecessor", false), ("successor", true)] {
                        if let Some(l) = child(c, name) {
                            let target = self.int(l, "id")?;
                            site.lane_links.push(LaneLinkSite {
                                pos: l.range().start,
                                section,
                                lane: id,
                                forward,
                                target,
                            });
                            if forward {
                                lane.successor = Some(target)
                            } else {
                                lane.predecessor = Some(target)
                            }
                        }
                    }
                }
                "width" if id != 0 => {
                    let w = self.cubic(c, "sOffset")?;
                    if w.s < 0.0 {
                        return Err(self.error(c, format!("sOffset = {} is negative", w.s), None));
                    }
                    site.width.push((c.range().start, section, id, lane.width.len()));
                    lane.width.push(w);
                }
                "border" if id != 0 => {
                    return Err(self.error(
                        c,
                        "lane borders are not read".into(),
                        Some("give the lane's <width> instead (road tools can export widths)"),
                    ));
                }
                "roadMark" => {
                    if lane.mark.is_none() {
                        lane.mark = c.attribute("type").map(str::to_string);
                    }
                }
                "speed" | "access" | "height" | "material" | "visibility" | "rule" => {
                    self.ignore(
                        c,
                        "lane speeds, access rules and surfaces are not modelled; the scenario sets them",
                    );
                }
                _ => self.ignore(c, "not part of what laneplay reads (docs/roads.md)"),
            }
        }
        if id != 0 && lane.width.is_empty() {
            return Err(self.error(
                node,
                format!("lane {id} has no <width>"),
                Some("every lane but the centre lane has a width"),
            ));
        }
        lane.width.sort_by(|a, b| a.s.total_cmp(&b.s));
        Ok(lane)
    }
}
