//! The reader on the bundled esmini samples (each loads, its pieces meet, its lanes join up)
//! and on broken files, each of which must give a located error, never a panic.

use super::*;
use crate::road::network::{Contact, LaneRef, Link};

const SAMPLES: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/roads/opendrive");

fn sample(name: &str) -> Read {
    let path = Path::new(SAMPLES).join(name);
    read_file(&path).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn sample_text(name: &str) -> String {
    std::fs::read_to_string(Path::new(SAMPLES).join(name)).expect("a bundled sample")
}

#[test]
fn every_bundled_sample_loads_with_its_pieces_meeting() {
    for name in [
        "straight_500m.xodr",
        "curve_r100.xodr",
        "curves.xodr",
        "highway_example_with_merge_and_split.xodr",
        "highway_merge.xodr",
        "highway_exit.xodr",
    ] {
        let read = sample(name);
        assert!(!read.network.roads.is_empty(), "{name}");
        for road in &read.network.roads {
            // The files' coordinates are their tool's arithmetic, written to 16 digits; they
            // agree with ours to a few micrometres (ours is checked against closed forms in
            // road::geometry's tests).
            for j in road.line.joints() {
                assert!(
                    j.gap_m < 1e-4 && j.kink_rad < 1e-6,
                    "{name} road {}: {j:?}",
                    road.id
                );
            }
            let sum: f64 = road.line.pieces.iter().map(|p| p.length).sum();
            assert!((sum - road.length).abs() < 1e-6, "{name} road {}", road.id);
        }
    }
}

#[test]
fn the_straight_road_has_its_lanes_where_the_file_puts_them() {
    let read = sample("straight_500m.xodr");
    assert_eq!(read.version, (1, 4));
    let road = &read.network.roads[0];
    assert_eq!(road.length, 500.0);
    let sec = &road.lanes.sections[0];
    let ids: Vec<i32> = sec.lanes().map(|l| l.id).collect();
    assert_eq!(ids, vec![3, 2, 1, -1, -2, -3]);
    assert!(sec.lane(-1).is_some_and(|l| l.drivable()));
    assert!(
        sec.lane(-2).is_some_and(|l| !l.drivable()),
        "a shoulder is not driven on"
    );
    // Lane -1's centre is half its width right of the reference line.
    let w = road.lanes.width(0, -1, 100.0);
    assert!((road.lanes.center_t(0, -1, 100.0) + w / 2.0).abs() < 1e-12);
    // Its elevation is flat: nothing about it is in the notices.
    assert!(
        read.notices.iter().all(|n| n.element != "elevation"),
        "{:?}",
        read.notices
    );
}

#[test]
fn the_curve_is_an_arc_of_radius_100() {
    let road = &sample("curve_r100.xodr").network.roads[0];
    let arc = road
        .line
        .pieces
        .iter()
        .find(|p| matches!(p.shape, crate::road::Shape::Arc { .. }))
        .expect("an arc");
    let k = arc.pose_at(arc.length / 2.0).curvature;
    assert!((k.abs() - 0.01).abs() < 1e-12, "curvature {k}");
}

#[test]
fn the_motorway_ramps_join_the_main_road_through_their_junctions() {
    let read = sample("highway_merge.xodr");
    let net = &read.network;
    let idx = |id: &str| net.road_index(id).expect(id);
    // The ramp (road 1, one lane) runs through connecting road 4 into lane -3 of road 2.
    let ramp = LaneRef {
        road: idx("1"),
        section: 0,
        lane: -1,
    };
    let next = net.lanes_after(ramp, true);
    assert_eq!(next.len(), 1, "{next:?}");
    assert_eq!(next[0].lane.road, idx("4"));
    assert_eq!(next[0].entered_at, Contact::Start);
    let after = net.lanes_after(next[0].lane, true);
    assert_eq!(
        after
            .iter()
            .map(|n| (n.lane.road, n.lane.lane))
            .collect::<Vec<_>>(),
        vec![(idx("2"), -3)]
    );
    // The main road's lane -2 goes on in lane -2 through connecting road 3.
    let main = net.lanes_after(
        LaneRef {
            road: idx("0"),
            section: 0,
            lane: -2,
        },
        true,
    );
    assert_eq!(
        main.iter()
            .map(|n| (n.lane.road, n.lane.lane))
            .collect::<Vec<_>>(),
        vec![(idx("3"), -2)]
    );
    assert_eq!(net.roads[idx("3")].junction, Some(0));
    assert_eq!(
        net.roads[idx("3")].predecessor,
        Some(Link::Road {
            road: idx("0"),
            contact: Contact::End
        })
    );
    // Back from road 2's lane -3: the connecting road of the ramp.
    let back = net.lanes_after(
        LaneRef {
            road: idx("2"),
            section: 0,
            lane: -3,
        },
        false,
    );
    assert_eq!(
        back.iter().map(|n| n.lane.road).collect::<Vec<_>>(),
        vec![idx("4")]
    );
    assert_eq!(net.roads[idx("0")].speed_limit, Some(33.33));
}

#[test]
fn a_point_is_located_on_its_road_and_lane() {
    let read = sample("highway_example_with_merge_and_split.xodr");
    let net = &read.network;
    for (r, road) in net.roads.iter().enumerate() {
        if road.junction.is_some() {
            continue;
        }
        for (sec_i, sec) in road.lanes.sections.iter().enumerate() {
            let end = road.lanes.section_end(sec_i, road.length);
            let s = 0.5 * (sec.s + end);
            for lane in sec.lanes().filter(|l| road.lanes.width(sec_i, l.id, s) > 1.0) {
                let t = road.lanes.center_t(sec_i, lane.id, s);
                let (x, y) = road.to_world(s, t);
                let at = net.locate(x, y, Some((r, s))).expect("located");
                assert_eq!(
                    (at.lane.road, at.lane.lane),
                    (r, lane.id),
                    "road {} lane {}",
                    road.id,
                    lane.id
                );
                assert!((at.s - s).abs() < 1e-6 && (at.t - t).abs() < 1e-6);
            }
        }
    }
}

/// The error for `text`, which must be located (line > 0) unless `unlocated`.
fn error_of(text: &str) -> OpenDriveError {
    match read_str(text, "broken.xodr") {
        Ok(_) => panic!("read without an error:\n{text}"),
        Err(e) => e,
    }
}

fn line_of(text: &str, needle: &str) -> u32 {
    text.lines().position(|l| l.contains(needle)).expect(needle) as u32 + 1
}

#[test]
fn a_gap_between_pieces_is_located_at_the_piece_after_it() {
    let good = sample_text("curves.xodr");
    // Move the third geometry 2 m east.
    let third = good
        .match_indices("<geometry")
        .nth(2)
        .expect("a third geometry")
        .0;
    let x_at = third + good[third..].find(" x=\"").expect("x") + 4;
    let x_end = x_at + good[x_at..].find('"').expect("end of x");
    let x: f64 = good[x_at..x_end].parse().expect("a number");
    let text = format!("{}{}{}", &good[..x_at], x + 2.0, &good[x_end..]);
    let e = error_of(&text);
    let line = text[..third].lines().count() as u32;
    assert_eq!(e.line, line, "{e}");
    assert!(e.message.contains("a gap of 2.000 m"), "{e}");
    assert!(e.to_string().starts_with(&format!("broken.xodr:{line}:")), "{e}");
}

#[test]
fn a_negative_width_is_located_at_its_record() {
    let good = sample_text("highway_merge.xodr");
    let text = good.replacen("<width a=\"3\" b=\"0\"", "<width a=\"3\" b=\"-0.1\"", 1);
    let e = error_of(&text);
    assert_eq!(e.line, line_of(&text, "b=\"-0.1\""), "{e}");
    assert!(e.message.contains("width goes down to"), "{e}");
}

#[test]
fn a_lane_link_to_nowhere_is_located_at_the_link() {
    let good = sample_text("highway_merge.xodr");
    let text = good.replacen("<successor id=\"-3\"/>", "<successor id=\"-7\"/>", 1);
    let e = error_of(&text);
    assert_eq!(e.line, line_of(&text, "<successor id=\"-7\"/>"), "{e}");
    assert!(
        e.message.contains("lane -7, which is not there on road \"2\""),
        "{e}"
    );
    let text = good.replacen(
        "elementType=\"road\" elementId=\"2\"",
        "elementType=\"road\" elementId=\"9\"",
        1,
    );
    let e = error_of(&text);
    assert!(
        e.message.contains("road \"9\", which the file does not have"),
        "{e}"
    );
    assert_eq!(e.line, line_of(&text, "elementId=\"9\""), "{e}");
}

#[test]
fn cut_short_not_xml_and_too_large_are_errors_not_panics() {
    let good = sample_text("highway_exit.xodr");
    for cut in [1, 10, good.len() / 3, good.len() / 2, good.len() - 20] {
        let mut at = cut;
        while !good.is_char_boundary(at) {
            at -= 1;
        }
        let e = error_of(&good[..at]);
        assert!(e.line > 0, "cut at {cut}: {e}");
    }
    let e = error_of("laneplay = \"a scenario, not a road\"\n");
    assert!(e.message.contains("not well-formed XML"), "{e}");
    let e = error_of("<road/>");
    assert!(e.message.contains("not <OpenDRIVE>"), "{e}");
    // A file over the bound is refused before it is read: a sparse file of 1 GB.
    let dir = std::env::temp_dir().join(format!("laneplay-xodr-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a folder");
    let big = dir.join("big.xodr");
    let f = std::fs::File::create(&big).expect("a file");
    f.set_len(1 << 30).expect("sparse");
    let e = read_file(&big).expect_err("too large");
    assert!(e.message.contains("more than the"), "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn unsupported_features_are_refused_or_noticed() {
    let good = sample_text("straight_500m.xodr");
    let text = good.replacen(
        "<width sOffset",
        "<border sOffset=\"0\" a=\"1\"/><width sOffset",
        1,
    );
    let e = error_of(&text);
    assert!(e.message.contains("lane borders are not read"), "{e}");
    let text = good.replacen(
        "<elevation s=\"0.0000000000000000e+00\" a=\"0.0000000000000000e+00\" b=\"0.0000000000000000e+00\"",
        "<elevation s=\"0\" a=\"0\" b=\"0.02\"",
        1,
    );
    let read = read_str(&text, "hill.xodr").expect("read");
    assert!(
        read.notices
            .iter()
            .any(|n| n.element == "elevation" && n.reason.contains("flat")),
        "{:?}",
        read.notices
    );
}
