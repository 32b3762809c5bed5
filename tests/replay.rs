//! `laneplay replay` and `laneplay diff`: an unchanged log replays with no divergence, runs with
//! different seeds or a swapped plugin build part ways at a named time, topic and field, and bad
//! logs (truncated, not MCAP, no scenario attachment, another engine version) get one clear
//! error, never a panic.

use laneplay_tests::*;
use std::path::Path;

/// The bundled demo (perception noise, Stackelberg and IDM drivers), shortened, written to `out`.
fn run_demo(dir: &Path, out: &str, seed: &str) {
    let o = laneplay(dir, &["run", "-o", out, "--seed", seed, "--duration", "6"]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn replay_of_the_demo_log_agrees() {
    let dir = scratch("replay-demo");
    run_demo(&dir, "demo.mcap", "1");
    let o = laneplay(&dir, &["replay", "demo.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("the logs agree"), "{}", stdout(&o));
    assert!(!stderr(&o).contains("differs"), "{}", stderr(&o));
}

#[test]
fn diff_of_a_log_with_itself_agrees() {
    let dir = scratch("diff-self");
    run_demo(&dir, "a.mcap", "1");
    let o = laneplay(&dir, &["diff", "a.mcap", "a.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));
    assert!(stdout(&o).contains("the logs agree"), "{}", stdout(&o));
}

#[test]
fn diff_of_two_seeds_names_the_first_divergence() {
    let dir = scratch("diff-seeds");
    run_demo(&dir, "a.mcap", "1");
    run_demo(&dir, "b.mcap", "2");
    let o = laneplay(&dir, &["diff", "a.mcap", "b.mcap"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{}", stderr(&o));
    let first = out
        .lines()
        .find(|l| l.starts_with("first divergence: t = "))
        .unwrap_or_else(|| panic!("no first divergence line:\n{out}"));
    assert!(first.contains("/laneplay/"), "{first}");
    assert!(first.contains(" (A) vs "), "{first}");
    assert!(
        out.contains("first decision tick decided differently: t = "),
        "perception noise makes seeds decide differently:\n{out}"
    );
    assert!(out.contains("/laneplay/vehicles"), "the per-topic table:\n{out}");
    // The largest difference of each field that differs, with where: the speed differs by a
    // number, the run-start sentence's seed is named too.
    let speed = out
        .lines()
        .find(|l| l.starts_with("  /laneplay/vehicles vehicles[].speed: "))
        .unwrap_or_else(|| panic!("no largest speed difference:\n{out}"));
    let by: f64 = speed["  /laneplay/vehicles vehicles[].speed: ".len()..]
        .split(' ')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{speed}"));
    assert!(by > 0.0 && speed.contains(", vehicle "), "{speed}");
    // A tolerance larger than any value makes every float field agree: the vehicle states then
    // match, while the run-start sentence still names the other seed.
    let o = laneplay(&dir, &["diff", "a.mcap", "b.mcap", "--tolerance", "1e9"]);
    let out = stdout(&o);
    assert_eq!(o.status.code(), Some(1), "{out}\n{}", stderr(&o));
    let vehicles = out
        .lines()
        .find(|l| l.starts_with("/laneplay/vehicles"))
        .unwrap_or_default();
    assert!(vehicles.ends_with(" 0"), "{out}");
    assert!(out.contains("seed 1") && out.contains("seed 2"), "{out}");
    let o = laneplay(&dir, &["diff", "a.mcap", "b.mcap", "--tolerance", "-1"]);
    assert_eq!(o.status.code(), Some(2), "a negative tolerance is a usage error");
}

#[test]
fn replay_with_a_swapped_plugin_build_warns_and_diverges() {
    let dir = scratch("replay-swap");
    let src = repo_root().join("tests/fixtures/trace_plugin.c");
    compile_c_plugin(&src, &dir.join("libtrace.so"), &[]);
    let v = "[[vehicle]]\nid = \"a\"\nlane = 1\nx = 10.0\nspeed = 20.0\nplugin = \"./libtrace.so\"\n\n[[vehicle]]\nid = \"b\"\nlane = 2\nx = 10.0\nspeed = 22.0\nplugin = \"./libtrace.so\"\n";
    std::fs::write(dir.join("t.toml"), scenario_with(2.0, v)).unwrap();
    let o = laneplay(&dir, &["run", "t.toml", "-o", "t.mcap"]);
    assert!(o.status.success(), "{}", stderr(&o));

    // Unchanged: identical.
    let o = laneplay(&dir, &["replay", "t.mcap"]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));

    // From another folder the relative path is not found: the error names what and where.
    let elsewhere = dir.join("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let o = laneplay(&elsewhere, &["replay", "../t.mcap"]);
    assert_eq!(o.status.code(), Some(1));
    let e = stderr(&o);
    assert!(e.contains("./libtrace.so") && e.contains("--plugin"), "{e}");
    // ... and --plugin maps it.
    let map = format!("./libtrace.so={}", dir.join("libtrace.so").display());
    let o = laneplay(&elsewhere, &["replay", "../t.mcap", "--plugin", &map]);
    assert_eq!(o.status.code(), Some(0), "{}\n{}", stdout(&o), stderr(&o));

    // The ABI 1.0 build of the same source emits no traces.
    compile_c_plugin(&src, &dir.join("libtrace.so"), &["-DAS_ABI_1_0"]);
    let o = laneplay(&dir, &["replay", "t.mcap"]);
    let (out, err) = (stdout(&o), stderr(&o));
    assert_eq!(o.status.code(), Some(1), "{out}\n{err}");
    assert!(
        err.contains("the file differs from the recorded one (sha256 ")
            && err.contains("this replay tests the new build"),
        "{err}"
    );
    assert!(out.contains("first divergence: t = "), "{out}");
    assert!(out.contains("/fixture/trace"), "{out}");
}

#[test]
fn truncated_and_non_mcap_logs_give_one_clear_error() {
    let dir = scratch("replay-bad");
    run_demo(&dir, "a.mcap", "1");
    let bytes = std::fs::read(dir.join("a.mcap")).unwrap();
    std::fs::write(dir.join("half.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    std::fs::write(dir.join("text.mcap"), "this is not a log\n").unwrap();
    for args in [
        &["diff", "half.mcap", "a.mcap"][..],
        &["replay", "half.mcap"],
        &["diff", "a.mcap", "text.mcap"],
        &["replay", "text.mcap"],
        &["replay", "missing.mcap"],
    ] {
        let o = laneplay(&dir, args);
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{args:?}: {e}");
        assert_eq!(
            e.lines().filter(|l| l.starts_with("error:")).count(),
            1,
            "{args:?}: {e}"
        );
        if args.contains(&"half.mcap") {
            assert!(
                e.contains("not a complete MCAP file") && e.contains("could be read"),
                "{e}"
            );
        } else if args.contains(&"text.mcap") {
            assert!(e.contains("is not an MCAP file"), "{e}");
        } else {
            assert!(e.contains("cannot read missing.mcap"), "{e}");
        }
    }
}

#[test]
fn a_replay_whose_run_fails_reports_it_promptly() {
    // The reader of the recorded log runs ahead on its own thread; a run that stops early must
    // not leave it (and the replay) waiting.
    let dir = scratch("replay-fails");
    let good = build_bad_plugin(&dir);
    let failing = dir.join("libbad_failing.so");
    compile_c_plugin(
        &repo_root().join("tests/fixtures/bad_plugin.c"),
        &failing,
        &["-DBAD_DEFAULT_FAULT=\"error\""],
    );
    let good = good.to_str().unwrap().to_string();
    let scenario = scenario_with(
        20.0,
        &format!("[[vehicle]]\nid = \"b\"\nlane = 2\nx = 0.0\nspeed = 20.0\nplugin = \"{good}\"\n"),
    );
    std::fs::write(dir.join("s.toml"), scenario).unwrap();
    let o = laneplay(&dir, &["run", "s.toml", "-o", "a.mcap"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let mapping = format!("{good}={}", failing.display());
    let mut child = std::process::Command::new(laneplay_bin())
        .args(["replay", "a.mcap", "--plugin", &mapping])
        .current_dir(&dir)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let started = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if started.elapsed() > std::time::Duration::from_secs(120) {
            let _ = child.kill();
            panic!("replay of a failing run did not end within 120 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let o = child.wait_with_output().unwrap();
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("the replayed run failed") && e.contains("sensor model diverged"),
        "{e}"
    );
    assert!(
        e.contains("differs from the recorded one"),
        "the new build is noticed: {e}"
    );
}

#[test]
fn a_log_damaged_inside_a_chunk_is_reported_not_replayed() {
    // The summary at the end is intact, so replay starts and meets the damage while it streams
    // the recorded messages against the run.
    let dir = scratch("replay-damaged");
    run_demo(&dir, "a.mcap", "1");
    let mut bytes = std::fs::read(dir.join("a.mcap")).unwrap();
    let middle = bytes.len() / 2;
    for b in &mut bytes[middle..middle + 64] {
        *b ^= 0x5a;
    }
    std::fs::write(dir.join("damaged.mcap"), &bytes).unwrap();
    let o = laneplay(&dir, &["replay", "damaged.mcap"]);
    let (out, e) = (stdout(&o), stderr(&o));
    assert_eq!(o.status.code(), Some(1), "{out}\n{e}");
    assert!(!e.contains("panicked"), "{e}");
    assert!(
        e.contains("is damaged at byte") && e.contains("messages up to t =") && e.contains("could be read"),
        "says where and how much could be read: {out}\n{e}"
    );
}

/// A minimal MCAP with a `laneplay` metadata record of `meta`, one message, and the demo
/// scenario attached when `attach`.
fn bare_log(path: &Path, meta: &[(&str, &str)], attach: bool) {
    handmade_log(path, meta, attach, &[("/x", 0, b"{}".to_vec())]);
}

const OURS: &str = env!("CARGO_PKG_VERSION");

#[test]
fn a_log_without_the_scenario_attachment_cannot_be_replayed() {
    let dir = scratch("replay-noscenario");
    let meta = [
        ("engine_version", OURS),
        ("log_format", "2"),
        ("seed", "1"),
        ("duration_s", "1"),
    ];
    bare_log(&dir.join("bare.mcap"), &meta, false);
    let o = laneplay(&dir, &["replay", "bare.mcap"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(e.contains("has no scenario attachment"), "{e}");
}

#[test]
fn a_log_from_an_incompatible_engine_version_is_refused_with_both_versions() {
    let dir = scratch("replay-version");
    // Another major version (for 0.x, another minor), an unknown log format, no version at all.
    let (major, minor) = {
        let mut p = OURS.split('.').map(|x| x.parse::<u64>().unwrap());
        (p.next().unwrap(), p.next().unwrap())
    };
    let other = if major == 0 {
        format!("0.{}.0", minor + 1)
    } else {
        format!("{}.0.0", major + 1)
    };
    type Case<'a> = (&'a str, Vec<(&'a str, &'a str)>, &'a str);
    let cases: [Case; 3] = [
        (
            "newer.mcap",
            vec![("engine_version", &other), ("log_format", "2")],
            "is not compatible with this laneplay",
        ),
        (
            "format.mcap",
            // Written before the footprint fields and the left-the-road fix.
            vec![("engine_version", OURS), ("log_format", "1")],
            "has log_format 1, this laneplay",
        ),
        (
            "unversioned.mcap",
            vec![("log_format", "2")],
            "does not say which laneplay version wrote it",
        ),
    ];
    for (name, mut meta, expected) in cases {
        meta.extend([("seed", "1"), ("duration_s", "1"), ("physics_dt_s", "0.01")]);
        bare_log(&dir.join(name), &meta, true);
        for args in [
            vec!["replay", name],
            vec!["run", "--replay-agents", name, "--ego", "v1", "--no-log"],
        ] {
            expect_one_error(&dir, &args, &[expected, "help:"]);
        }
        if name == "newer.mcap" {
            let o = laneplay(&dir, &["replay", name]);
            let e = stderr(&o);
            assert!(e.contains(&other) && e.contains(OURS), "names both versions: {e}");
        }
    }
    // A patch release of the same series replays, with a notice.
    let patch = format!("{major}.{minor}.999");
    assert!(
        laneplay::log::format::compatibility(Some(&patch), Some("2"))
            .unwrap()
            .is_some_and(|n| n.contains(&patch)),
        "a patch release is compatible, with a notice"
    );
    assert_eq!(
        laneplay::log::format::compatibility(Some(OURS), Some("2")),
        Ok(None)
    );
}
