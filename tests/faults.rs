//! A plugin that crashes, hangs, scribbles or leaks, beside one IDM vehicle, logging on: every
//! fault of tests/fixtures/bad_plugin.c in both modes (in process, and `--isolate`), with the
//! message, the exit code and the log that is left. SIGINT and SIGTERM on a running logged run;
//! `laneplay recover` on a file cut at several offsets; stale outputs of an earlier run.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use laneplay_tests::*;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write scenario");
    p
}

/// The fixture driving `a` with `fault` from t = 2 s, an IDM vehicle `b` beside it, 4 s.
fn fault_scenario(so: &Path, fault: &str) -> String {
    format!(
        "{}\n[plugins.\"{so}\"]\nmemory_limit_mb = 300\n",
        scenario_with(
            4.0,
            &format!(
                "[[vehicle]]\nid = \"a\"\nplugin = \"{so}\"\nlane = 2\nx = 50.0\nspeed = 25.0\nconfig = {{ fault = \"{fault}\", at = 2.0 }}\n\n[[vehicle]]\nid = \"b\"\nplugin = \"idm\"\nlane = 1\nx = 20.0\nspeed = 25.0\n",
                so = so.display()
            )
        ),
        so = so.display()
    )
}

/// The log's `laneplay.outcome` record and its /laneplay/vehicles message count and end time.
fn outcome_of(log: &Path) -> (std::collections::BTreeMap<String, String>, u64, f64) {
    let s = laneplay::log::read::summary(log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
    let outcome = s
        .metadata
        .get("laneplay.outcome")
        .cloned()
        .expect("a laneplay.outcome record");
    let vehicles = s
        .channels
        .iter()
        .find(|c| c.topic == "/laneplay/vehicles")
        .map_or(0, |c| c.message_count);
    let end_s = s.stats.map_or(0.0, |st| st.end_ns as f64 * 1e-9);
    (outcome, vehicles, end_s)
}

/// The official Python readers open it and decode every message (in CI; skipped elsewhere).
fn python_reads(log: &Path) {
    let Some(python) = std::env::var_os("LANEPLAY_PYTHON") else {
        assert!(std::env::var_os("CI").is_none(), "CI must set LANEPLAY_PYTHON");
        return;
    };
    let check = Command::new(python)
        .arg(repo_root().join("tests/python/read_log.py"))
        .arg(log)
        .output()
        .expect("run python");
    assert!(
        check.status.success(),
        "{}: the Python reader failed:\n{}{}",
        log.display(),
        stdout(&check),
        stderr(&check)
    );
}

#[test]
fn every_fault_is_reported_in_both_modes_and_the_log_keeps_the_steps_before_it() {
    let dir = scratch("faults");
    let so = build_bad_plugin(&dir);
    // (fault, in-process exit code and needles, isolated exit code and needles)
    type Case<'a> = (&'a str, i32, &'a [&'a str], i32, &'a [&'a str]);
    let cases: &[Case] = &[
        (
            "error",
            1,
            &["sensor model diverged"],
            1,
            &["sensor model diverged"],
        ),
        (
            "nan",
            1,
            &["long_value is NaN", "vehicle `a`"],
            1,
            &["long_value is NaN"],
        ),
        (
            "segv",
            70,
            &["it crashed (SIGSEGV"],
            1,
            &["killed by signal 11 (SIGSEGV"],
        ),
        (
            "abort",
            70,
            &["it aborted (SIGABRT"],
            1,
            &["killed by signal 6 (SIGABRT"],
        ),
        ("exit", 70, &["it called exit()"], 1, &["exited with status 3"]),
        (
            "hang",
            1,
            &["did not return within 2 s (decide_timeout)"],
            1,
            &["did not return within 2 s"],
        ),
        (
            "overrun",
            1,
            &["wrote past the end of its 1 decisions"],
            1,
            &["wrote past the end of its 1 decisions"],
        ),
        (
            "leak",
            1,
            &["over its memory limit of 300 MB"],
            1,
            &["its process holds", "over its memory limit of 300 MB"],
        ),
    ];
    for &(fault, in_code, in_needles, iso_code, iso_needles) in cases {
        write(&dir, "s.toml", &fault_scenario(&so, fault));
        for isolate in [false, true] {
            let (code, needles) = if isolate {
                (iso_code, iso_needles)
            } else {
                (in_code, in_needles)
            };
            let what = format!("{fault} ({})", if isolate { "isolated" } else { "in process" });
            let mut args = vec![
                "run",
                "s.toml",
                "-o",
                "x.mcap",
                "--summary-json",
                "s.json",
                "--decide-timeout",
                "2",
            ];
            if isolate {
                args.push("--isolate");
            }
            let started = Instant::now();
            let out = laneplay(&dir, &args);
            let err = stderr(&out);
            assert!(
                started.elapsed() < Duration::from_secs(60),
                "{what}: took {:?}",
                started.elapsed()
            );
            assert_eq!(out.status.code(), Some(code), "{what}: exit code; stderr:\n{err}");
            assert!(!err.contains("panicked"), "{what}: a panic:\n{err}");
            // The leak passes its limit a few calls after it starts.
            let when: &[&str] = if fault == "leak" {
                &["at step 2"]
            } else {
                &["step 200", "t = 2.00 s"]
            };
            for n in needles.iter().chain(&["org.laneplay.tests.bad"]).chain(when) {
                assert!(err.contains(n), "{what}: stderr lacks `{n}`:\n{err}");
            }
            let log = dir.join("x.mcap");
            let partial = dir.join("x.mcap.partial");
            if code == 70 {
                // The process died with the plugin: one line, the partial file, and a summary
                // that says how it ended (written from the signal handler).
                assert!(err.contains("laneplay recover"), "{what}: {err}");
                assert!(partial.exists() && !log.exists(), "{what}: the .partial is left");
                let json: serde_json::Value =
                    serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
                assert_eq!(json["outcome"], "failed", "{what}");
                assert!(
                    json["reason"].as_str().unwrap().contains(needles[0]),
                    "{what}: {json}"
                );
                // A chunk is closed every simulated second: the steps up to 2 s are on disk.
                let o = laneplay(&dir, &["recover", "x.mcap.partial"]);
                assert!(o.status.success(), "{what}: {}", stderr(&o));
                let s = laneplay::log::read::summary(&log).unwrap();
                let vehicles = s
                    .channels
                    .iter()
                    .find(|c| c.topic == "/laneplay/vehicles")
                    .map_or(0, |c| c.message_count);
                assert_eq!(vehicles, 201, "{what}: steps 0..=200 recovered");
                assert_eq!(s.metadata["laneplay.outcome"]["outcome"], "cut");
                python_reads(&log);
                std::fs::remove_file(&partial).unwrap();
                std::fs::remove_file(&log).unwrap();
                continue;
            }
            assert!(
                log.exists() && !partial.exists(),
                "{what}: the log is finished at -o"
            );
            let (outcome, vehicles, end_s) = outcome_of(&log);
            assert_eq!(outcome["outcome"], "failed", "{what}");
            assert!(outcome["reason"].contains(needles[0]), "{what}: {outcome:?}");
            let step: u64 = outcome["step"].parse().unwrap();
            assert!((200..=240).contains(&step), "{what}: stopped at step {step}");
            // Every physics step before the fault, from step 0.
            assert!(
                vehicles > step && (end_s - step as f64 * 0.01).abs() < 1e-9,
                "{what}: {vehicles} states up to {end_s} s"
            );
            python_reads(&log);
            let json: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
            assert_eq!(json["outcome"], "failed", "{what}");
            if fault != "hang" || isolate {
                // A hang in process ends the process from the watchdog's thread, without the
                // run's figures (they are with its stuck thread): outcome and reason only.
                assert_eq!(json["steps"].as_u64(), Some(step), "{what}");
            }
            assert!(json["reason"].as_str().unwrap().contains(needles[0]), "{what}");
        }
    }
}

#[test]
fn a_lane_request_the_host_changes_is_said_once_per_vehicle() {
    let dir = scratch("far");
    let so = build_bad_plugin(&dir);
    // `a` in lane 2 asks for lane 3, then for lane 1 during that change; `c` in lane 1 asks
    // for lane 3.
    let text = fault_scenario(&so, "far").replace(
        "[[vehicle]]\nid = \"b\"",
        &format!(
            "[[vehicle]]\nid = \"c\"\nplugin = \"{}\"\nlane = 1\nx = 300.0\nspeed = 25.0\nconfig = {{ fault = \"far\", at = 2.0 }}\n\n[[vehicle]]\nid = \"b\"",
            so.display()
        ),
    );
    write(&dir, "s.toml", &text);
    let out = laneplay(
        &dir,
        &["run", "s.toml", "-o", "x.mcap", "--summary-json", "s.json"],
    );
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    let one = "vehicle `c` asked for lane 3 from lane 1: a change goes one lane at a time, so it changes to lane 2 first";
    let during = "vehicle `a` asked for lane 1 during its change from lane 2 to 3";
    for n in [one, during] {
        assert_eq!(err.matches(n).count(), 1, "once: `{n}`\n{err}");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    let changes = json["lane_changes"].as_array().unwrap();
    assert!(
        changes
            .iter()
            .any(|c| c["vehicle"] == "c" && c["from"] == 1 && c["to"] == 2),
        "one lane at a time: {changes:?}"
    );
}

#[test]
fn a_changed_fp_environment_and_a_plugin_warning_are_logged_and_the_run_goes_on() {
    let dir = scratch("warnings");
    let so = build_bad_plugin(&dir);
    for isolate in [false, true] {
        for (fault, needles) in [
            (
                "fenv",
                &["changed the floating-point environment in decide (rounding mode upward)"][..],
            ),
            (
                "warn",
                &[
                    "warned about vehicle `a` at step 200 (t = 2.00 s): sensor noise is high",
                    "warned at step 210 (t = 2.10 s): falling back to the previous estimate",
                ][..],
            ),
        ] {
            write(&dir, "s.toml", &fault_scenario(&so, fault));
            let mut args = vec!["run", "s.toml", "-o", "x.mcap", "--summary-json", "s.json"];
            if isolate {
                args.push("--isolate");
            }
            let out = laneplay(&dir, &args);
            let err = stderr(&out);
            assert!(out.status.success(), "{fault} isolate={isolate}: {err}");
            for n in needles {
                assert_eq!(
                    err.matches(n).count(),
                    1,
                    "{fault} isolate={isolate}: once on stderr: `{n}`\n{err}"
                );
            }
            let json: serde_json::Value =
                serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
            let warnings = json["warnings"].as_array().unwrap();
            assert_eq!(warnings.len(), needles.len(), "{json}");
            assert_eq!(json["outcome"], "completed");
            // The warnings are events of the log too (its /log panel shows them).
            let overview = laneplay::log::inspect::overview(&dir.join("x.mcap"))
                .unwrap()
                .render();
            assert!(overview.contains("outcome = completed"), "{overview}");
        }
    }
}

/// A long logged run, and the signal once it is under way.
fn interrupt(signal: &str, code: i32) {
    let dir = scratch(&format!("signal-{signal}"));
    write(
        &dir,
        "long.toml",
        &laneplay::scenario::generated::highway(200, 600.0),
    );
    let child = Command::new(laneplay_bin())
        .args(["run", "long.toml", "-o", "x.mcap", "--summary-json", "s.json"])
        .current_dir(&dir)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start laneplay");
    // Wait until the run is under way: the partial log has grown past its header.
    let partial = dir.join("x.mcap.partial");
    let until = Instant::now() + Duration::from_secs(60);
    while std::fs::metadata(&partial).map_or(0, |m| m.len()) < 1 && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(700));
    let sent = Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(child.id().to_string())
        .status()
        .unwrap();
    assert!(sent.success());
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(code), "{signal}: {err}");
    assert!(err.contains(&format!("interrupted by SIG{signal}")), "{err}");
    let log = dir.join("x.mcap");
    assert!(log.exists() && !partial.exists(), "{signal}: the log is finished");
    let (outcome, vehicles, _) = outcome_of(&log);
    assert_eq!(outcome["outcome"], "interrupted", "{outcome:?}");
    assert!(vehicles > 0);
    python_reads(&log);
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    assert_eq!(json["outcome"], "interrupted");
    assert!(json["steps"].as_u64().unwrap() < 60_000, "it stopped early");
}

#[test]
fn sigint_finishes_the_log_and_exits_130() {
    interrupt("INT", 130);
}

#[test]
fn sigterm_finishes_the_log_and_exits_143() {
    interrupt("TERM", 143);
}

#[test]
fn recover_rebuilds_a_cut_log_up_to_its_last_complete_chunk() {
    let dir = scratch("recover");
    // 300 vehicles for 10 s: several 4 MB chunks.
    write(
        &dir,
        "big.toml",
        &laneplay::scenario::generated::highway(300, 10.0),
    );
    let out = laneplay(&dir, &["run", "big.toml", "-o", "whole.mcap"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let whole = std::fs::read(dir.join("whole.mcap")).unwrap();
    let total = laneplay::log::read::summary(&dir.join("whole.mcap"))
        .unwrap()
        .stats
        .unwrap()
        .message_count;
    let chunks = laneplay::log::read::summary(&dir.join("whole.mcap"))
        .unwrap()
        .stats
        .unwrap()
        .chunk_count;
    assert!(chunks >= 3, "{chunks} chunks");

    // Cut in the header, in the middle, near the end, and not at all.
    let mut last = 0;
    for (k, fraction) in [0.0005, 0.5, 0.9, 1.0].into_iter().enumerate() {
        let cut = ((whole.len() as f64) * fraction) as usize;
        let name = format!("cut{k}.mcap.partial");
        std::fs::write(dir.join(&name), &whole[..cut]).unwrap();
        if fraction < 1.0 {
            // inspect says what the file is and what to do.
            let o = laneplay(&dir, &["inspect", &name]);
            assert_eq!(o.status.code(), Some(1));
            assert!(
                stderr(&o).contains(&format!("laneplay recover {name}")),
                "{}",
                stderr(&o)
            );
        }
        let o = laneplay(&dir, &["recover", &name]);
        assert!(o.status.success(), "{}", stderr(&o));
        let rebuilt = dir.join(format!("cut{k}.mcap"));
        let s = laneplay::log::read::summary(&rebuilt).unwrap_or_else(|e| panic!("{fraction}: {e}"));
        let n = s.stats.map_or(0, |st| st.message_count);
        assert!(
            n >= last && n <= total,
            "{fraction}: {n} messages (before {last}, whole {total})"
        );
        last = n;
        let rec = &s.metadata["laneplay.recovered"];
        assert_eq!(rec["messages"], n.to_string());
        assert!(s.metadata.contains_key("laneplay"), "the run's metadata is kept");
        if fraction == 1.0 {
            assert_eq!(n, total, "a whole file loses nothing");
            assert_eq!(s.metadata["laneplay.outcome"]["outcome"], "completed");
            assert!(!rec.contains_key("cut"));
            python_reads(&rebuilt);
        } else {
            assert!(rec["cut"].contains("cut"), "{rec:?}");
            assert_eq!(s.metadata["laneplay.outcome"]["outcome"], "cut");
            if fraction >= 0.5 {
                assert!(n > 0 && n < total, "{fraction}: {n} of {total}");
                python_reads(&rebuilt);
            }
        }
    }
    // It never overwrites: a usage error.
    let o = laneplay(&dir, &["recover", "cut1.mcap.partial"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("exists already"), "{}", stderr(&o));
    // A file that is not MCAP is refused.
    std::fs::write(dir.join("junk.partial"), b"not a log").unwrap();
    let o = laneplay(&dir, &["recover", "junk.partial"]);
    assert!(
        stderr(&o).contains("does not begin with the MCAP magic bytes"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_failed_run_leaves_no_earlier_output_looking_current() {
    let dir = scratch("stale");
    let out = laneplay(&dir, &["run", "-o", "x.mcap", "--summary-json", "s.json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(dir.join("x.mcap").exists());
    write(&dir, "bad.toml", "name = \"bad\"\nduration = -1.0\n");
    let out = laneplay(
        &dir,
        &["run", "bad.toml", "-o", "x.mcap", "--summary-json", "s.json"],
    );
    assert_eq!(out.status.code(), Some(1));
    assert!(!dir.join("x.mcap").exists(), "the earlier log was removed");
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s.json")).unwrap()).unwrap();
    assert_eq!(json["outcome"], "failed");
    assert!(json["reason"].as_str().unwrap().contains("bad.toml"), "{json}");
}

#[test]
fn validate_plugin_passes_the_bundled_plugins_and_fails_each_fault_for_its_reason() {
    let dir = scratch("validate");
    let bundled = [
        target_dir().join("liblaneplay_idm.so"),
        target_dir().join("liblaneplay_stackelberg.so"),
        build_lane_keeper(&dir),
    ];
    for lib in &bundled {
        let out = laneplay(&dir, &["validate-plugin", &lib.display().to_string()]);
        assert!(
            out.status.success(),
            "{}:\n{}{}",
            lib.display(),
            stdout(&out),
            stderr(&out)
        );
        assert!(
            stdout(&out).contains("11 of 11 checks passed"),
            "{}",
            stdout(&out)
        );
    }
    let so = build_bad_plugin(&dir);
    // (fault, the check that must fail, what it must say)
    let cases = [
        ("nan", "decisions", "long_value is NaN"),
        ("id", "decisions", "does not echo"),
        ("lane", "decisions", "off the road"),
        ("error", "decide-empty", "sensor model diverged"),
        ("create", "decide-empty", "refusing to start"),
        ("segv", "decide-empty", "it crashed (SIGSEGV"),
        ("abort", "decide-empty", "it aborted (SIGABRT"),
        ("exit", "decide-empty", "it called exit()"),
        ("hang", "decide-empty", "did not finish within 3 s"),
        ("overrun", "decide-empty", "wrote past the end of its 0 decisions"),
        ("leak", "timing", "over its memory limit of 1024 MB"),
        ("fenv", "fp-environment", "changed the floating-point environment"),
    ];
    for (fault, check, needle) in cases {
        let config = format!("{{\"fault\": \"{fault}\", \"at\": 0}}");
        let lib = so.display().to_string();
        let out = laneplay(
            &dir,
            &[
                "validate-plugin",
                &lib,
                "--config",
                &config,
                "--check-timeout",
                "3",
            ],
        );
        let text = stdout(&out);
        assert_eq!(
            out.status.code(),
            Some(1),
            "{fault}: exit 1\n{text}{}",
            stderr(&out)
        );
        let row = text
            .lines()
            .find(|l| l.starts_with(&format!("{check} ")))
            .unwrap_or_else(|| panic!("{fault}: no row for {check}:\n{text}"));
        assert!(
            row.contains("FAIL") && row.contains(needle),
            "{fault}: {row}\n{text}"
        );
        assert!(
            text.lines()
                .any(|l| l.starts_with("descriptor ") && l.contains("pass")),
            "{fault}: {text}"
        );
    }
}

#[test]
fn the_log_of_a_failed_run_replays_when_the_failure_does() {
    let dir = scratch("replay-failed");
    let so = build_bad_plugin(&dir);
    write(&dir, "s.toml", &fault_scenario(&so, "error"));
    let out = laneplay(&dir, &["run", "s.toml", "-o", "x.mcap"]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    let out = laneplay(&dir, &["replay", "x.mcap"]);
    let err = stderr(&out);
    assert!(out.status.success(), "{}{err}", stdout(&out));
    assert!(
        err.contains("the recorded run failed, and the replay failed the same way"),
        "{err}"
    );
}

#[test]
fn an_output_on_an_input_or_on_another_output_is_a_usage_error_and_touches_nothing() {
    let dir = scratch("clash");
    let scenario = "name = \"s\"\nduration = 0.5\n";
    write(&dir, "s.toml", scenario);
    let cases: &[(&[&str], &str)] = &[
        (&["run", "s.toml", "-o", "s.toml"], "-o s.toml is the scenario"),
        (&["run", "s.toml", "-o", "./s.toml"], "is the scenario"),
        (
            &["run", "s.toml", "--summary-json", "s.toml", "--no-log"],
            "--summary-json s.toml is the scenario",
        ),
        (
            &["run", "s.toml", "-o", "x.mcap", "--summary-json", "x.mcap"],
            "one would overwrite the other",
        ),
    ];
    for (args, needle) in cases {
        let out = laneplay(&dir, args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
        assert!(stderr(&out).contains(needle), "{args:?}: {}", stderr(&out));
        assert_eq!(
            std::fs::read_to_string(dir.join("s.toml")).unwrap(),
            scenario,
            "{args:?}: the input is untouched"
        );
    }
    // A log given as agents and as the output.
    let out = laneplay(&dir, &["run", "s.toml", "-o", "a.mcap"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let before = std::fs::read(dir.join("a.mcap")).unwrap();
    let out = laneplay(
        &dir,
        &["run", "--replay-agents", "a.mcap", "--ego", "x", "-o", "a.mcap"],
    );
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("is the --replay-agents log"),
        "{}",
        stderr(&out)
    );
    assert_eq!(
        std::fs::read(dir.join("a.mcap")).unwrap(),
        before,
        "the agent log is untouched"
    );
}
