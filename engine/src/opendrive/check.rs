//! What a network read from OpenDRIVE must be for a vehicle to drive it, checked once every
//! road and junction is read: each road's pieces follow one another in s and meet in the
//! world (no gap, no corner), the pieces add up to the road's length, no lane's width goes
//! negative, and every lane link names a lane that is there (a junction's lane links are
//! checked as they are read, in `elements`).

use super::OpenDriveError;
use super::elements::{MAX_WIDTH_M, Reader};
use crate::road::geometry::angle_diff;
use crate::road::network::{Contact, Link, Network};

/// Largest gap between one piece's end and the next one's start (m). Files written by road
/// tools meet to 1e-6 m or better; a gap the size of a vehicle's wheel is a broken road.
pub const MAX_GAP_M: f64 = 0.05;
/// Largest corner between one piece's end heading and the next one's start heading (rad, about
/// 3°): a lane centre would turn on the spot.
pub const MAX_KINK_RAD: f64 = 0.05;
/// How far a piece's s may differ from where the one before ends, and the road's length from
/// the pieces' sum (m).
pub const MAX_S_MISMATCH_M: f64 = 0.05;
/// A width this far below 0 is a mistake, not rounding (m).
const NEGATIVE_WIDTH_M: f64 = 1e-6;

pub fn network(reader: &Reader, network: &Network) -> Result<(), OpenDriveError> {
    for (r, road) in network.roads.iter().enumerate() {
        let site = &reader.roads[r];
        let road_label = format!("<road id=\"{}\">", road.id);
        let pieces = &road.line.pieces;
        for (i, w) in pieces.windows(2).enumerate() {
            let pos = site.geometry[i + 1];
            let element = format!("{road_label} <geometry s=\"{}\">", w[1].s);
            let expected = w[0].s + w[0].length;
            if (w[1].s - expected).abs() > MAX_S_MISMATCH_M {
                return Err(reader.error_at(
                    pos,
                    element,
                    format!(
                        "this geometry starts at s = {}, but the one before ends at s = {expected}",
                        w[1].s
                    ),
                    Some("each geometry's s is the one before's s plus its length"),
                ));
            }
            let end = w[0].end();
            let gap = (end.x - w[1].x).hypot(end.y - w[1].y);
            if gap > MAX_GAP_M {
                return Err(reader.error_at(pos, element, format!("a gap of {gap:.3} m: the geometry before ends at ({:.3}, {:.3}), this one starts at ({:.3}, {:.3})", end.x, end.y, w[1].x, w[1].y), Some("each geometry starts where the one before ends")));
            }
            let kink = angle_diff(end.hdg, w[1].hdg).abs();
            if kink > MAX_KINK_RAD {
                return Err(reader.error_at(pos, element, format!("a corner of {:.1}°: the geometry before ends heading {:.4} rad, this one starts heading {:.4}", kink.to_degrees(), end.hdg, w[1].hdg), Some("each geometry starts in the direction the one before ends")));
            }
        }
        let sum: f64 = pieces.iter().map(|p| p.length).sum();
        if (sum - road.length).abs() > MAX_S_MISMATCH_M + 1e-6 * road.length {
            return Err(reader.error_at(
                site.pos,
                road_label.clone(),
                format!(
                    "the road's length is {}, but its geometries add up to {sum}",
                    road.length
                ),
                Some("`length` is the sum of the planView geometries' lengths"),
            ));
        }
        for &(pos, section, lane, k) in &site.width {
            let sec = &road.lanes.sections[section];
            let Some(l) = sec.lane(lane) else { continue };
            let w = l.width[k];
            let until = l
                .width
                .get(k + 1)
                .map_or(road.lanes.section_end(section, road.length) - sec.s, |n| n.s);
            let span = (until - w.s).max(0.0);
            let least = w.min_over(span);
            let element = format!("{road_label} <lane id=\"{lane}\"> <width sOffset=\"{}\">", w.s);
            if least < -NEGATIVE_WIDTH_M {
                return Err(reader.error_at(
                    pos,
                    element,
                    format!(
                        "the width goes down to {least:.3} m between s = {} and {} of the section",
                        w.s,
                        w.s + span
                    ),
                    Some("a lane's width is never negative; a lane that ends goes to 0 and stays there"),
                ));
            }
            let most = w.max_over(span);
            if most > MAX_WIDTH_M {
                return Err(reader.error_at(
                    pos,
                    element,
                    format!("the width reaches {most:.1} m"),
                    Some("a lane is at most 100 m wide: are the coefficients in metres?"),
                ));
            }
        }
        for link in &site.lane_links {
            let last = road.lanes.sections.len() - 1;
            let (target_road, section, where_) = if link.forward && link.section < last {
                (r, link.section + 1, "in the next lane section".to_string())
            } else if !link.forward && link.section > 0 {
                (r, link.section - 1, "in the lane section before".to_string())
            } else {
                let road_link = if link.forward {
                    road.successor
                } else {
                    road.predecessor
                };
                match road_link {
                    Some(Link::Road { road: other, contact }) => {
                        let n = &network.roads[other];
                        let sec = if contact == Contact::Start {
                            0
                        } else {
                            n.lanes.sections.len() - 1
                        };
                        (
                            other,
                            sec,
                            format!(
                                "on road \"{}\" at its {}",
                                n.id,
                                if contact == Contact::Start { "start" } else { "end" }
                            ),
                        )
                    }
                    // Into a junction, the junction's connections say where lanes go.
                    Some(Link::Junction { .. }) => continue,
                    None => {
                        let side = if link.forward { "successor" } else { "predecessor" };
                        return Err(reader.error_at(
                            link.pos,
                            format!("{road_label} <lane id=\"{}\"> <{side}>", link.lane),
                            format!(
                                "lane {}'s {side} is lane {}, but the road has no {side} there",
                                link.lane, link.target
                            ),
                            Some("link the road (<road><link>) or remove the lane's link"),
                        ));
                    }
                }
            };
            if network.roads[target_road].lanes.sections[section]
                .lane(link.target)
                .is_none()
            {
                let side = if link.forward { "successor" } else { "predecessor" };
                return Err(reader.error_at(
                    link.pos,
                    format!("{road_label} <lane id=\"{}\"> <{side}>", link.lane),
                    format!(
                        "lane {}'s {side} is lane {}, which is not there {where_}",
                        link.lane, link.target
                    ),
                    Some("a lane link names a lane of the section it leads into"),
                ));
            }
        }
    }
    Ok(())
}
