//! Traffic runs (`[traffic]`): the density is held by inflow and outflow, vehicles enter with a
//! safe gap, a run ends when one group has passed, and the spawner is seeded.

use laneplay::log::schema as pb;
use laneplay_tests::*;
use prost::Message;
use serde_json::Value;

fn traffic(density: u32, population: &str, extra: &str) -> String {
    format!(
        "name = \"t\"\nduration = 120.0\nseed = 3\n[road]\nlanes = 3\nlength = 200.0\n{extra}\n[traffic]\ndensity = {density}\nspawn_speed = {{ uniform = [\"90 km/h\", \"130 km/h\"] }}\n{population}"
    )
}

const IDM: &str = "[[traffic.population]]\nshare = 1.0\nplugin = \"idm\"\n";

fn run(dir: &std::path::Path, text: &str, seed: &str) -> (Value, Vec<u8>) {
    std::fs::write(dir.join("t.toml"), text).unwrap();
    let out = laneplay(
        dir,
        &[
            "run",
            "t.toml",
            "-o",
            "t.mcap",
            "--seed",
            seed,
            "--summary-json",
            "s.json",
        ],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let s = serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    (s, std::fs::read(dir.join("t.mcap")).unwrap())
}

#[test]
fn density_is_held_and_a_group_passes() {
    let dir = scratch("traffic-held");
    let (s, log) = run(&dir, &traffic(6, IDM, ""), "3");
    let mut max_on_road = 0;
    let mut entered = 0;
    let mut left = 0;
    let mut last_step = 0;
    let mut states_by_step = std::collections::BTreeMap::new();
    for m in mcap::MessageStream::new(&log).unwrap() {
        let m = m.unwrap();
        match m.channel.topic.as_str() {
            "/laneplay/vehicles" => {
                let v = pb::VehicleStates::decode(&m.data[..]).unwrap();
                max_on_road = max_on_road.max(v.vehicles.len());
                last_step = v.step;
                states_by_step.insert(v.step, v);
            }
            "/laneplay/events" => {
                let e = pb::Event::decode(&m.data[..]).unwrap();
                if e.kind == pb::event::Kind::VehicleEnter as i32 {
                    entered += 1;
                    // It entered with a safe gap to whoever was ahead in its lane.
                    let st = &states_by_step[&e.step];
                    let me = st.vehicles.iter().find(|v| v.id == e.vehicle).unwrap();
                    for other in st
                        .vehicles
                        .iter()
                        .filter(|o| o.id != me.id && o.lane == me.lane && o.x > me.x)
                    {
                        let gap = other.x - me.x - 4.508;
                        let need = 2.0 + 1.5 * me.speed + 3.0 * (me.speed - other.speed).max(0.0);
                        assert!(
                            gap > need,
                            "{} entered {gap:.1} m behind {} (needs {need:.1})",
                            me.id,
                            other.id
                        );
                    }
                }
                if e.kind == pb::event::Kind::VehicleExit as i32 {
                    left += 1;
                }
            }
            _ => {}
        }
    }
    assert_eq!(max_on_road, 6, "never more than the density on the road");
    assert_eq!(left, 6, "the run is one group of 6 passing");
    assert_eq!(
        s["vehicles"].as_u64().unwrap(),
        6 + entered,
        "the initial 6 plus those that entered"
    );
    assert!(entered >= 1);
    assert_eq!(s["steps"].as_u64().unwrap(), last_step);
    assert!(
        last_step < 12_000,
        "ended when the group had passed, before the 120 s bound"
    );
    assert!(s["vehicle_miles"].as_f64().unwrap() > 0.0);
}

#[test]
fn idm_traffic_does_not_crash_from_spawning() {
    // IDM never changes lane, so with safe gaps at entry nothing should ever touch.
    let dir = scratch("traffic-idm");
    for seed in ["1", "2", "3", "4", "5"] {
        let (s, _) = run(&dir, &traffic(8, IDM, ""), seed);
        assert_eq!(s["crashes"], 0, "seed {seed}: {s:#}");
    }
}

#[test]
fn same_seed_same_traffic_other_seed_other_traffic() {
    let dir = scratch("traffic-seed");
    let text = traffic(
        6,
        "[[traffic.population]]\nshare = 0.5\nplugin = \"stackelberg\"\nq = 1.0\n[[traffic.population]]\nshare = 0.5\nplugin = \"stackelberg\"\nq = 0.0\n",
        "",
    );
    let (_, a) = run(&dir, &text, "7");
    let (_, b) = run(&dir, &text, "7");
    let (_, c) = run(&dir, &text, "8");
    assert!(a == b, "same seed, same log");
    assert!(a != c, "another seed, other traffic");
}

#[test]
fn bad_traffic_tables_are_reported() {
    let dir = scratch("traffic-bad");
    let cases: &[(String, &[&str])] = &[
        (
            traffic(6, "[[traffic.population]]\nshare = 0.5\nplugin = \"idm\"\n", ""),
            &["population shares add up to 0.5, not 1"],
        ),
        (
            traffic(0, IDM, ""),
            &["`density` must be a whole number of at least 1"],
        ),
        (traffic(6, "", ""), &["needs at least one [[traffic.population]]"]),
        (
            traffic(60, IDM, ""),
            &[
                "could not place 60 vehicles with safe gaps on a 200 m road",
                "lower `density`",
            ],
        ),
    ];
    for (text, needles) in cases {
        std::fs::write(dir.join("t.toml"), text).unwrap();
        let out = laneplay(&dir, &["run", "t.toml", "--no-log"]);
        assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
        for n in *needles {
            assert!(stderr(&out).contains(n), "lacks `{n}`:\n{}", stderr(&out));
        }
    }
}
