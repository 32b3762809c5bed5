//! Every bad input gets one clear message (what, where, what to do), exit code 1 (2 for usage),
//! and no panic trace and no log presented as good.

use laneplay_tests::*;
use std::path::Path;

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

const ONE_IDM: &str = "[[vehicle]]\nid = \"a\"\nlane = 2\nx = 100.0\nspeed = 25.0\nplugin = \"idm\"\n";

#[test]
fn scenario_errors_name_file_line_column() {
    let dir = scratch("scenario-errors");
    let cases: &[(&str, &str, &[&str])] = &[
        (
            "unknown.toml",
            "name = \"x\"\nlaness = 3\n",
            &["unknown.toml:2:1", "laness"],
        ),
        ("type.toml", "[road]\nlanes = \"three\"\n", &["type.toml:2:9"]),
        (
            "lane.toml",
            "[[vehicle]]\nid = \"a\"\nlane = 4\nx = 10.0\nspeed = 20.0\nplugin = \"idm\"\n",
            &["lane.toml:3:8", "lane 4 is out of range", "1..=3"],
        ),
        (
            "overlap.toml",
            "[[vehicle]]\nid = \"a\"\nlane = 1\nx = 10.0\nspeed = 20.0\nplugin = \"idm\"\n[[vehicle]]\nid = \"b\"\nlane = 1\nx = 12.0\nspeed = 20.0\nplugin = \"idm\"\n",
            &["overlap.toml:7:", "`a`", "`b`"],
        ),
        (
            "size.toml",
            "[road]\nlength = -5.0\n",
            &["size.toml:2:10", "length"],
        ),
        (
            "unit.toml",
            "[[vehicle]]\nid = \"a\"\nlane = 1\nx = 10.0\nspeed = \"100 furlongs\"\nplugin = \"idm\"\n",
            &["unit.toml:5:9", "km/h"],
        ),
    ];
    for (name, text, needles) in cases {
        write(&dir, name, text);
        expect_error(&dir, &["run", name, "-o", "x.mcap"], needles);
        assert!(
            !dir.join("x.mcap").exists(),
            "{name}: a log was written for a bad scenario"
        );
    }
    expect_error(&dir, &["run", "missing.toml"], &["missing.toml"]);
}

#[test]
fn plugin_load_errors_name_the_file_and_cause() {
    let dir = scratch("load-errors");
    let src = repo_root().join("tests/fixtures/bad_plugin.c");
    compile_c_plugin(&src, &dir.join("libnoentry.so"), &["-DBAD_NO_ENTRY"]);
    compile_c_plugin(
        &src,
        &dir.join("libv2.so"),
        &["-DBAD_ENTRY_NAME=laneplay_plugin_entry_v2"],
    );
    compile_c_plugin(&src, &dir.join("libv2field.so"), &["-DBAD_ABI_FIELD"]);
    write(&dir, "libtext.so", "not a library");
    let cases: &[(&str, &[&str])] = &[
        (
            "nosuchplugin",
            &[
                "plugin `nosuchplugin` not found",
                "liblaneplay_nosuchplugin.so",
                "--plugin nosuchplugin=PATH",
            ],
        ),
        ("./libmissing.so", &["libmissing.so does not exist"]),
        ("./libtext.so", &["libtext.so is not a loadable shared library"]),
        (
            "./libnoentry.so",
            &["has no entry symbol `laneplay_plugin_entry_v1`"],
        ),
        ("./libv2.so", &["ABI major version 2", "major version 1"]),
        ("./libv2field.so", &["ABI major version 2", "major version 1"]),
    ];
    for (plugin, needles) in cases {
        let text = scenario_with(1.0, &ONE_IDM.replace("\"idm\"", &format!("\"{plugin}\"")));
        write(&dir, "s.toml", &text);
        let err = expect_error(&dir, &["run", "s.toml", "-o", "x.mcap"], needles);
        assert!(
            err.contains("s.toml:8:1") && err.contains("vehicle `a`"),
            "{plugin}: no location:\n{err}"
        );
        assert!(!dir.join("x.mcap").exists());
    }
}

#[test]
fn bad_decisions_stop_the_run_naming_plugin_vehicle_step_value() {
    let dir = scratch("bad-decisions");
    let so = build_bad_plugin(&dir);
    let map = format!("bad={}", so.display());
    let cases: &[(&str, &[&str])] = &[
        (
            "nan",
            &[
                "org.laneplay.tests.bad",
                "vehicle `a`",
                "step 10",
                "long_value is NaN",
            ],
        ),
        ("inf", &["long_value is inf"]),
        ("lane", &["target_lane 4 is off the road", "1..=3"]),
        ("id", &["vehicle_id 1000 does not echo"]),
        (
            "error",
            &[
                "plugin org.laneplay.tests.bad failed at step 10",
                "sensor model diverged",
            ],
        ),
        (
            "create",
            &[
                "s.toml:8:1",
                "refused the config of vehicle `a`",
                "refusing to start",
            ],
        ),
    ];
    for (fault, needles) in cases {
        let v = ONE_IDM.replace("\"idm\"", "\"bad\"") + &format!("config = {{ fault = \"{fault}\" }}\n");
        write(&dir, "s.toml", &scenario_with(2.0, &v));
        expect_error(
            &dir,
            &["run", "s.toml", "-o", "x.mcap", "--plugin", &map],
            needles,
        );
        // A run that fails mid-way keeps its log up to the failure (tests/faults.rs checks
        // what is in it); one that fails before its first step writes none.
        let log = dir.join("x.mcap");
        assert_eq!(log.exists(), *fault != "create", "{fault}: the log at -o");
        assert!(
            !dir.join("x.mcap.partial").exists(),
            "{fault}: a .partial was left"
        );
        let _ = std::fs::remove_file(&log);
    }
}

#[test]
fn idm_config_errors_name_the_key() {
    let dir = scratch("idm-config");
    let v = ONE_IDM.to_string() + "config = { T = -1.0 }\n";
    write(&dir, "s.toml", &scenario_with(1.0, &v));
    expect_error(
        &dir,
        &["run", "s.toml", "--no-log"],
        &["s.toml:8:1", "org.laneplay.idm", "T"],
    );
}

#[test]
fn usage_errors_exit_2() {
    let dir = scratch("usage");
    for args in [
        &["run", "--plugin", "nopath"][..],
        &["frobnicate"][..],
        &["run", "--seed", "x"][..],
    ] {
        let out = laneplay(&dir, args);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {}", stderr(&out));
    }
    // A negative duration is refused by its parser (issue 12: it used to be exit 1).
    let out = laneplay(&dir, &["run", "--duration=-3"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
}

#[test]
fn corrupt_logs_are_reported_not_panicked() {
    let dir = scratch("corrupt");
    write(&dir, "junk.mcap", "definitely not mcap");
    expect_error(
        &dir,
        &["inspect", "junk.mcap"],
        // inspect opens the file as every reader does, magic bytes first.
        &["junk.mcap is not an MCAP file (it does not begin with the MCAP magic bytes)"],
    );
    expect_error(&dir, &["inspect", "nope.mcap"], &["cannot read nope.mcap"]);
}
