//! The paper's bulk-experiment trends (section IV.D, Table 2, Figures 13-14) on the real sweep
//! files `scenarios/paper/traffic-density{6,8}.toml`, 500 runs per population as docs/model.md asks
//! (at 50 runs the ordering was noise). Trends, not exact numbers. docs/reproduction.md shows the
//! numbers; the Monte Carlo trend (small separations riskier) is in tests/sweep.rs.

use laneplay_tests::*;
use serde_json::Value;
use std::sync::OnceLock;

fn sweep(density: u32) -> &'static Value {
    static D6: OnceLock<Value> = OnceLock::new();
    static D8: OnceLock<Value> = OnceLock::new();
    let cell = if density == 6 { &D6 } else { &D8 };
    cell.get_or_init(|| {
        let dir = scratch(&format!("repro-{density}"));
        let file = repo_root().join(format!("scenarios/paper/traffic-density{density}.toml"));
        let out = laneplay(&dir, &["sweep", file.to_str().unwrap(), "--out", "out"]);
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap()
    })
}

fn pop<'a>(s: &'a Value, name: &str) -> &'a Value {
    s["populations"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap()
}

fn ccp(s: &Value, name: &str) -> f64 {
    pop(s, name)["ccp_per_vehicle"].as_f64().unwrap()
}

fn events(s: &Value, name: &str) -> u64 {
    let p = pop(s, name);
    p["crashes"].as_u64().unwrap() + p["near_crashes"].as_u64().unwrap()
}

#[test]
fn aggressive_populations_accumulate_more_collision_possibility() {
    for d in [6, 8] {
        let s = sweep(d);
        let (nn, at, aa) = (
            ccp(s, "normal-normal"),
            ccp(s, "aggressive-timid"),
            ccp(s, "aggressive-aggressive"),
        );
        assert!(
            aa > at,
            "density {d}: CCP per vehicle aggressive-aggressive {aa} > aggressive-timid {at}"
        );
        assert!(
            aa > nn,
            "density {d}: CCP per vehicle aggressive-aggressive {aa} > normal-normal {nn}"
        );
    }
}

/// Figure 14: normal-normal < aggressive-timid. With the paper's measurement and no conflict
/// resolution it did not come out (density 6: 0.058 vs 0.060; density 8: 0.073 vs 0.087): the
/// timid half's low peaks pulled the mixed population below the normal one. Measured in a
/// section after a warm-up and with the conflict-resolution defaults it holds (2000-run figures
/// in docs/reproduction.md): the normal drivers' conflicts are now resolved, the aggressive
/// half's much less so.
#[test]
fn aggressive_timid_accumulates_more_than_normal_normal() {
    for d in [6, 8] {
        let s = sweep(d);
        assert!(
            ccp(s, "aggressive-timid") > ccp(s, "normal-normal"),
            "density {d}"
        );
    }
}

#[test]
fn density_8_is_riskier_per_vehicle_than_density_6() {
    let (s6, s8) = (sweep(6), sweep(8));
    for p in s6["populations"].as_array().unwrap() {
        let name = p["name"].as_str().unwrap();
        assert!(
            ccp(s8, name) > ccp(s6, name),
            "{name}: CCP per vehicle {} (8) vs {} (6)",
            ccp(s8, name),
            ccp(s6, name)
        );
    }
}

#[test]
fn inattentive_drivers_have_at_least_as_many_crashes_and_near_crashes() {
    for d in [6, 8] {
        let s = sweep(d);
        let (a, i) = (events(s, "attentive"), events(s, "inattentive"));
        assert!(
            i >= a,
            "density {d}: inattentive {i} vs attentive {a} crashes + near crashes"
        );
    }
}

#[test]
fn populations_carry_the_issue_fields() {
    let s = sweep(6);
    let names: Vec<&str> = s["populations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "normal-normal",
            "aggressive-timid",
            "aggressive-aggressive",
            "attentive",
            "inattentive"
        ]
    );
    for p in s["populations"].as_array().unwrap() {
        for key in [
            "name",
            "runs",
            "vehicles",
            "vehicle_miles",
            "crashes",
            "near_crashes",
            "crashes_per_mvmt",
            "near_crashes_per_mvmt",
            "cumulative_collision_possibility",
        ] {
            assert!(!p[key].is_null(), "{} lacks {key}", p["name"]);
        }
        assert_eq!(p["runs"], 500);
    }
}

/// The conflict-resolution ablation on its real sweep file (`scenarios/paper/ablation.toml`), at
/// 300 runs per variant here (docs/reproduction.md has 2000): the effects large enough to be
/// significant at that size, as trends. Every variant of a population runs the same seeds. Only
/// the six cases the tests below compare are run (`--case`), at 27 % of the work of all 22: each
/// case's runs are its runs in the whole sweep, seed for seed, so every rate is the whole sweep's
/// (its bootstrap interval is drawn from other resamples of the same runs: the resamples are
/// seeded by a case's place among the cases run).
fn ablation() -> &'static Value {
    static A: OnceLock<Value> = OnceLock::new();
    A.get_or_init(|| {
        let dir = scratch("repro-ablation");
        let file = repo_root().join("scenarios/paper/ablation.toml");
        let mut args = vec!["sweep", file.to_str().unwrap(), "--runs", "300", "--out", "out"];
        for case in [
            "attentive-measured",
            "attentive-abort",
            "attentive-all",
            "inattentive-measured",
            "inattentive-abort",
            "inattentive-all",
        ] {
            args.extend(["--case", case]);
        }
        let out = laneplay(&dir, &args);
        assert!(out.status.success(), "{}", stderr(&out));
        serde_json::from_str(&std::fs::read_to_string(dir.join("out/summary.json")).unwrap()).unwrap()
    })
}

fn crash_rate(s: &Value, case: &str) -> (f64, [f64; 2]) {
    let p = pop(s, case);
    let ci = &p["ci95"]["crashes_per_mvmt"];
    (
        p["crashes_per_mvmt"].as_f64().unwrap(),
        [ci[0].as_f64().unwrap(), ci[1].as_f64().unwrap()],
    )
}

/// `a` has fewer crashes per MVMT than `b`, with disjoint 95 % intervals.
fn significantly_fewer(s: &Value, a: &str, b: &str) {
    let ((va, ca), (vb, cb)) = (crash_rate(s, a), crash_rate(s, b));
    assert!(
        va < vb && ca[1] < cb[0],
        "{a}: {va:.0} {ca:?} against {b}: {vb:.0} {cb:?} crashes per MVMT"
    );
}

#[test]
fn all_five_changes_together_leave_fewer_crashes_than_the_measured_baseline() {
    let s = ablation();
    for p in ["attentive", "inattentive"] {
        significantly_fewer(s, &format!("{p}-all"), &format!("{p}-measured"));
    }
}

#[test]
fn giving_a_change_up_alone_leaves_fewer_crashes() {
    let s = ablation();
    for p in ["attentive", "inattentive"] {
        significantly_fewer(s, &format!("{p}-abort"), &format!("{p}-measured"));
    }
}
