//! The highway shapes built into a network: its pieces meet, the ramps join their lanes, the
//! lane graph runs from a ramp into the acceleration lane and from the deceleration lane onto
//! the exit, and lanes that taper away end where they should.

use super::super::network::{LaneRef, Location};
use super::*;

fn shapes() -> Highway {
    Highway {
        lanes: 3,
        lane_width_m: 3.5,
        length_m: 2000.0,
        curves: vec![Curve {
            at_m: 200.0,
            length_m: 500.0,
            radius_m: 400.0,
            spiral_m: 80.0,
        }],
        on_ramps: vec![OnRamp {
            at_m: 400.0,
            length_m: 250.0,
            taper_m: 50.0,
            ramp_m: 200.0,
        }],
        exits: vec![Exit {
            at_m: 1500.0,
            length_m: 150.0,
            taper_m: 40.0,
            ramp_m: 200.0,
        }],
        lane_drops: vec![LaneDrop {
            at_m: 1000.0,
            taper_m: 100.0,
        }],
    }
}

fn idx(net: &Network, id: &str) -> usize {
    net.road_index(id).unwrap_or_else(|| panic!("no road {id}"))
}

#[test]
fn the_main_road_is_cut_at_the_ramps_and_its_pieces_meet() {
    let net = shapes().network();
    let ids: Vec<&str> = net.roads.iter().map(|r| r.id.as_str()).collect();
    assert_eq!(ids, ["main-0", "main-1", "main-2", "ramp-0", "exit-0"]);
    for road in &net.roads {
        for j in road.line.joints() {
            assert!(j.gap_m < 1e-9 && j.kink_rad < 1e-12, "{}: {j:?}", road.id);
        }
        let sum: f64 = road.line.pieces.iter().map(|p| p.length).sum();
        assert!((sum - road.length).abs() < 1e-9, "{}", road.id);
    }
    // Consecutive stretches of the main road meet end to start, in position and heading.
    for k in 0..2 {
        let (a, b) = (&net.roads[k], &net.roads[k + 1]);
        let (end, start) = (a.pose_at(a.length), b.pose_at(0.0));
        assert!((end.x - start.x).hypot(end.y - start.y) < 1e-9);
        assert!((end.hdg - start.hdg).abs() < 1e-12);
    }
    // The curve turns the road by its arc's angle plus half of each spiral's: 340/400 + 80/400.
    let last = &net.roads[2];
    let hdg = last.pose_at(last.length).hdg;
    assert!((hdg - (340.0 / 400.0 + 80.0 / 400.0)).abs() < 1e-12, "{hdg}");
}

#[test]
fn a_ramp_runs_into_the_acceleration_lane_which_then_ends() {
    let net = shapes().network();
    let (ramp, main1) = (idx(&net, "ramp-0"), idx(&net, "main-1"));
    // The ramp's lane ends where the acceleration lane (lane -4, right of the three) begins.
    let r = &net.roads[ramp];
    let (x, y) = r.to_world(r.length, r.lanes.center_t(0, -1, r.length));
    let m = &net.roads[main1];
    let (mx, my) = m.to_world(0.0, m.lanes.center_t(0, -4, 0.0));
    assert!(
        (x - mx).hypot(y - my) < 1e-9,
        "ramp end ({x}, {y}) vs acceleration lane ({mx}, {my})"
    );
    assert!(
        (r.pose_at(r.length).hdg - m.pose_at(0.0).hdg).abs() < 1e-12,
        "the ramp joins tangentially"
    );
    let from = LaneRef {
        road: ramp,
        section: 0,
        lane: -1,
    };
    let next: Vec<LaneRef> = net.lanes_ahead(from).collect();
    assert_eq!(
        next,
        [LaneRef {
            road: main1,
            section: 0,
            lane: -4
        }]
    );
    assert_eq!(net.lanes_behind(next[0]).collect::<Vec<_>>(), [from]);
    // 250 m at full width and 50 m of taper: it ends 300 m after the ramp joins; the three
    // main lanes go on.
    let end = net.lane_end_ahead(next[0], 0.0, 1000.0, 0.0).expect("an end");
    assert!((end - 300.0).abs() < 1e-9, "{end}");
    // A car 1.8 m wide stops where the taper leaves it less than that: the cubic taper from 3.5
    // m to 0 over 50 m is 1.8 m wide at 25.7 m into it.
    let end = net.lane_end_ahead(next[0], 0.0, 1000.0, 1.8).expect("an end");
    let x = (end - 250.0) / 50.0;
    let width = 3.5 + (0.0 - 3.5) * (3.0 * x * x - 2.0 * x * x * x);
    assert!((width - 1.8).abs() < 1e-3, "{end} m: {width} m wide");
    assert_eq!(net.driving_lanes(main1, 0, 10.0), [-1, -2, -3, -4]);
    let s = 100.0;
    let (x, y) = m.to_world(s, m.lanes.center_t(0, -4, s));
    let at = net.locate(x, y, None).expect("located");
    assert_eq!((at.lane.road, at.lane.lane), (main1, -4));
}

#[test]
fn a_dropped_lane_ends_and_an_exit_leaves_from_its_deceleration_lane() {
    let net = shapes().network();
    let main1 = idx(&net, "main-1");
    // Lane -3 of main-1 (the rightmost of the three) ends at the drop, 1000 m along the road.
    let s = 700.0 - 400.0;
    let sec = net.roads[main1].lanes.section_at(s);
    let end = net
        .lane_end_ahead(
            LaneRef {
                road: main1,
                section: sec,
                lane: -3,
            },
            s,
            2000.0,
            0.0,
        )
        .expect("the drop");
    assert!((end - (1000.0 - 700.0)).abs() < 1e-9, "{end}");
    // Lane -1 goes on to the end of the network: no end.
    assert_eq!(
        net.lane_end_ahead(
            LaneRef {
                road: main1,
                section: sec,
                lane: -1
            },
            s,
            5000.0,
            0.0
        ),
        None
    );
    // Before the exit, two lanes and the deceleration lane; it leads onto the exit road.
    let m = &net.roads[main1];
    let s = 1500.0 - 400.0 - 50.0;
    let sec = m.lanes.section_at(s);
    assert_eq!(net.driving_lanes(main1, sec, s), [-1, -2, -3]);
    let decel = LaneRef {
        road: main1,
        section: sec,
        lane: -3,
    };
    let next: Vec<LaneRef> = net.lanes_ahead(decel).collect();
    assert_eq!(
        next,
        [LaneRef {
            road: idx(&net, "exit-0"),
            section: 0,
            lane: -1
        }]
    );
    // The lanes that go on, go on into main-2.
    let through: Vec<usize> = net
        .lanes_ahead(LaneRef { lane: -1, ..decel })
        .map(|l| l.road)
        .collect();
    assert_eq!(through, [idx(&net, "main-2")]);
    let _ = Location {
        lane: decel,
        s,
        t: 0.0,
    };
}

#[test]
fn a_straight_highway_is_one_road_of_equal_lanes() {
    let net = Highway {
        lanes: 3,
        lane_width_m: 3.3,
        length_m: 1000.0,
        ..Highway::default()
    }
    .network();
    assert_eq!(net.roads.len(), 1);
    let r = &net.roads[0];
    assert_eq!(net.driving_lanes(0, 0, 500.0), [-1, -2, -3]);
    // Lane -k's centre is the straight road's lane k: y = -(k - 1)·w - w/2 from the left edge.
    let (_, y) = r.to_world(500.0, r.lanes.center_t(0, -2, 500.0));
    assert!((y + 1.5 * 3.3).abs() < 1e-12);
}
