//! Every mistake in a scenario file: one error, at the right place, saying what to do.

use super::*;

// --- the error type ---------------------------------------------------------------------

#[test]
fn line_col_counts_lines_and_characters_from_one() {
    let text = "abc\ndé=f\n";
    assert_eq!(line_col(text, 0), (1, 1));
    assert_eq!(line_col(text, 2), (1, 3));
    assert_eq!(line_col(text, 3), (1, 4)); // the newline itself ends line 1
    assert_eq!(line_col(text, 4), (2, 1));
    assert_eq!(line_col(text, 7), (2, 3)); // `=` after the two-byte é
    assert_eq!(line_col(text, 6), (2, 2)); // inside é: clamped back to its start
    assert_eq!(line_col(text, 999), (3, 1)); // past the end: clamped
    assert_eq!(line_col("", 5), (1, 1));
    assert_eq!(line_col("a\r\nb", 3), (2, 1));
}

#[test]
fn display_is_file_line_col_message_then_help() {
    let mut e = ScenarioError {
        file: "s.toml".into(),
        line: 3,
        column: 7,
        message: "bad".into(),
        help: Some("fix it".into()),
    };
    assert_eq!(e.to_string(), "s.toml:3:7: bad\n  help: fix it");
    e.help = None;
    assert_eq!(e.to_string(), "s.toml:3:7: bad");
    e.line = 0;
    assert_eq!(e.to_string(), "s.toml: bad");
    assert_eq!(e.with_file("<embedded demo>").file, "<embedded demo>");
}

#[test]
fn errors_name_the_path_when_there_is_one() {
    let e = Scenario::from_str("[road]\nlanes = 0\n", Some(Path::new("x/s.toml")));
    let e = e.err().map(|e| e.to_string());
    assert_eq!(
        e.as_deref(),
        Some(
            "x/s.toml:2:9: `lanes` must be at least 1, not 0\n  help: the number of lanes of the road, e.g. 3"
        )
    );
}

#[test]
fn from_file_reads_the_file_and_keeps_its_text_and_path() {
    let path = std::env::temp_dir().join(format!("laneplay-scenario-{}.toml", std::process::id()));
    let text = "name = \"from-file\"\n";
    std::fs::write(&path, text).unwrap();
    let s = Scenario::from_file(&path);
    std::fs::remove_file(&path).unwrap();
    let s = s.unwrap();
    assert_eq!((s.name.as_str(), s.source.text.as_str()), ("from-file", text));
    assert_eq!(s.source.path.as_deref(), Some(path.as_path()));
}

#[test]
fn from_file_read_error_names_the_path_and_the_os_cause() {
    let path = Path::new("/nonexistent/laneplay/missing.toml");
    let e = Scenario::from_file(path).unwrap_err();
    assert_eq!(
        (e.file.as_str(), e.line, e.column),
        ("/nonexistent/laneplay/missing.toml", 0, 0)
    );
    assert!(e.message.starts_with("cannot read scenario file: "), "{e}");
    let os_cause = std::fs::read(path)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(!os_cause.is_empty() && e.message.ends_with(&os_cause), "{e}");
    assert!(
        e.to_string()
            .starts_with("/nonexistent/laneplay/missing.toml: cannot read")
    );
    assert_eq!(
        e.help.as_deref(),
        Some("check the path and that the file is readable")
    );
}

#[test]
fn from_file_reports_where_invalid_utf8_starts() {
    let path = std::env::temp_dir().join(format!("laneplay-scenario-utf8-{}.toml", std::process::id()));
    std::fs::write(&path, b"name = \"a\"\nx = \"\xc3\xa9\xff\"\n").unwrap();
    let e = Scenario::from_file(&path);
    std::fs::remove_file(&path).unwrap();
    let e = e.unwrap_err();
    assert_eq!(
        (e.line, e.column, e.message.as_str()),
        (2, 7, "the file is not valid UTF-8")
    );
    assert!(e.help.as_deref().unwrap_or("").contains("UTF-8"));
}

// --- toml and serde errors --------------------------------------------------------------

#[test]
fn toml_syntax_error_points_at_the_problem() {
    let e = parse_err("name = \"demo\"\nduration = 20.0 s\n");
    check(
        &e,
        (2, 12),
        "string values must be quoted",
        Some("durations are plain numbers"),
    );
    let e = parse_err("[road\nlanes = 3\n");
    check(&e, (1, 6), "unclosed table, expected `]`", None);
    let e = parse_err("name = \"a\"\nname = \"b\"\n");
    check(
        &e,
        (2, 1),
        "duplicate key",
        Some("each key may appear once per table"),
    );
}

#[test]
fn unknown_key_lists_the_valid_keys() {
    let e = parse_err("[road]\nlanes = 3\nwidth = 3.3\n");
    check(
        &e,
        (3, 1),
        "unknown field `width`, expected one of `lanes`, `lane_width`, `length`",
        Some("remove the key or correct its spelling"),
    );
    let e = parse_err("[[prop]]\nid = \"p\"\nlane = 1\nx = 0\nspeed = 1\nplugin = \"idm\"\n");
    check(
        &e,
        (6, 1),
        "unknown field `plugin`, expected one of `id`, `type`, `lane`",
        None.or(Some("remove")),
    );
    let e = parse_err("[vehicle_types.truck]\nlength = 12.0\n");
    check(
        &e,
        (2, 1),
        "unknown field `length`, expected one of `mass_kg`",
        Some("spelling"),
    );
}

#[test]
fn wrong_type_is_reported_in_plain_words() {
    let e = parse_err("[road]\nlanes = \"three\"\n");
    check(
        &e,
        (2, 9),
        "invalid type: string \"three\", expected an integer",
        Some("numbers are written without quotes"),
    );
    let e = parse_err(&with_vehicle(
        "id = \"v1\"\nlane = 2\nx = 1\nspeed = true\nplugin = \"idm\"",
    ));
    check(
        &e,
        (9, 9),
        "expected a speed: a number in m/s or a string",
        Some("without quotes"),
    );
}

#[test]
fn missing_required_key_points_at_the_table() {
    let e = parse_err("duration = 5.0\n\n[[vehicle]]\nid = \"v1\"\nlane = 1\nx = 0.0\nspeed = 10.0\n");
    check(
        &e,
        (3, 1),
        "missing field `plugin`",
        Some("add `plugin` to this table"),
    );
}

// --- semantic errors --------------------------------------------------------------------

#[test]
fn lane_out_of_range() {
    let text = with_vehicle("id = \"v1\"\nlane = 4\nx = 100.0\nspeed = 20.0\nplugin = \"idm\"");
    let e = parse_err(&text);
    assert_eq!(
        e.to_string(),
        "<scenario>:7:8: vehicle `v1`: lane 4 is out of range: the road has lanes 1..=3 (1 = leftmost)\n  \
         help: use a lane from 1 to 3, or add lanes with `lanes` in [road]"
    );
    let text = with_vehicle("id = \"v1\"\nlane = 0\nx = 100.0\nspeed = 20.0\nplugin = \"idm\"");
    check(
        &parse_err(&text),
        (7, 8),
        "vehicle `v1`: lane 0 is out of range: the road has lanes 1..=3",
        Some("from 1 to 3"),
    );
    let text = "[road]\nlanes = 2\n[[prop]]\nid = \"p1\"\nlane = -1\nx = 0\nspeed = 1\n";
    check(
        &parse_err(text),
        (5, 8),
        "prop `p1`: lane -1 is out of range: the road has lanes 1..=2 (1 = leftmost)",
        Some("from 1 to 2"),
    );
}

#[test]
fn non_positive_road_and_timing_values() {
    let cases: [(&str, &str, &str, &str); 7] = [
        (
            "[road]\nlength = 0.0\n",
            "0.0",
            "`length` must be greater than 0, not 0",
            "metres",
        ),
        (
            "[road]\nlane_width = -3.3\n",
            "-3.3",
            "`lane_width` must be greater than 0, not -3.3",
            "metres",
        ),
        (
            "[road]\nlanes = 0\n",
            "0",
            "`lanes` must be at least 1, not 0",
            "number of lanes",
        ),
        (
            "duration = 0\n",
            "0",
            "`duration` must be greater than 0, not 0",
            "seconds",
        ),
        (
            "[sim]\nphysics_dt = 0.0\n",
            "0.0",
            "`physics_dt` must be greater than 0, not 0",
            "0.01",
        ),
        (
            "[sim]\ndecision_period = -0.1\n",
            "-0.1",
            "`decision_period` must be greater than 0, not -0.1",
            "10 Hz",
        ),
        (
            "[record]\nviewer_every = 0\n",
            "0",
            "`viewer_every` must be at least 1, not 0",
            "every physics step",
        ),
    ];
    for (text, value, message, help) in cases {
        let at = line_col(text, text.rfind(value).unwrap_or(0));
        check(&parse_err(text), at, message, Some(help));
    }
}

#[test]
fn duration_shorter_than_one_step() {
    let e = parse_err("duration = 0.001\n");
    check(
        &e,
        (1, 12),
        "`duration` (0.001 s) is shorter than one physics step (0.01 s)",
        Some("longer"),
    );
}

#[test]
fn invalid_vehicle_type_parameter_points_at_the_field() {
    let text = "[vehicle_types.truck]\nlength_m = 12.0\nmass_kg = 0.0\n";
    check(
        &parse_err(text),
        (3, 11),
        "vehicle type `truck`: `mass_kg` must be a positive finite number, not 0",
        Some("SI values greater than 0"),
    );
    let text = "[vehicle_types]\ncar.width_m = -1\n";
    check(
        &parse_err(text),
        (2, 15),
        "vehicle type `car`: `width_m` must be a positive finite number, not -1",
        Some("SI"),
    );
    let text = "[vehicle_types.bus]\nmax_steer_rad = inf\n";
    check(
        &parse_err(text),
        (2, 17),
        "`max_steer_rad` must be a positive finite number, not inf",
        Some("SI"),
    );
}

#[test]
fn non_finite_numbers_are_rejected() {
    let finite_help = Some("TOML accepts nan and inf");
    let e = parse_err(&with_vehicle(
        "id = \"v1\"\nlane = 2\nx = nan\nspeed = 20.0\nplugin = \"idm\"",
    ));
    check(
        &e,
        (8, 5),
        "vehicle `v1`: `x` must be a finite number, not NaN",
        finite_help,
    );
    check(
        &parse_err("duration = inf\n"),
        (1, 12),
        "`duration` must be a finite number, not inf",
        finite_help,
    );
    check(
        &parse_err("[road]\nlength = -inf\n"),
        (2, 10),
        "`length` must be a finite number, not -inf",
        finite_help,
    );
    check(
        &parse_err("[record]\nicol_threshold = nan\n"),
        (2, 18),
        "`icol_threshold` must be a finite number",
        finite_help,
    );
    let e = parse_err(&with_vehicle(&format!("{V1}\nq = nan")));
    check(
        &e,
        (11, 5),
        "vehicle `v1`: `q` must be a finite number",
        finite_help,
    );
    let e = parse_err(&with_vehicle(
        "id = \"v1\"\nlane = 2\nx = 1\nspeed = inf\nplugin = \"idm\"",
    ));
    check(
        &e,
        (9, 9),
        "vehicle `v1`: `speed` must be a finite number, not inf",
        finite_help,
    );
    let e = parse_err(&with_vehicle(&format!("{V1}\nconfig = {{ gain = nan }}")));
    check(
        &e,
        (11, 10),
        "vehicle `v1`: `config.gain` is NaN, which JSON cannot represent",
        Some("finite"),
    );
}

#[test]
fn negative_speeds_are_rejected() {
    let help = Some("give a speed of 0 or more");
    let e = parse_err(&with_vehicle(
        "id = \"v1\"\nlane = 2\nx = 1\nspeed = -1\nplugin = \"idm\"",
    ));
    check(
        &e,
        (9, 9),
        "vehicle `v1`: `speed` must not be negative, not -1 m/s",
        help,
    );
    let e = parse_err(&with_vehicle(&format!("{V1}\ndesired_speed = \"-36 km/h\"")));
    check(
        &e,
        (11, 17),
        "vehicle `v1`: `desired_speed` must not be negative, not -10 m/s",
        help,
    );
    let e = parse_err("[[prop]]\nid = \"p1\"\nlane = 1\nx = 0\nspeed = \"-1 mph\"\n");
    check(&e, (5, 9), "prop `p1`: `speed` must not be negative", help);
}

#[test]
fn bad_speed_strings_say_which_units_are_accepted() {
    let help = Some("km/h (or kph), m/s, mph");
    let at = (9, 9);
    let body = |speed: &str| {
        with_vehicle(&format!(
            "id = \"v1\"\nlane = 2\nx = 1\nspeed = {speed}\nplugin = \"idm\""
        ))
    };
    let e = parse_err(&body("\"100 kmh\""));
    check(
        &e,
        at,
        "vehicle `v1`: `speed`: unknown speed unit \"kmh\" in \"100 kmh\"",
        help,
    );
    let e = parse_err(&body("\"fast\""));
    check(
        &e,
        at,
        "cannot read \"fast\" as a speed: it must start with a number",
        help,
    );
    let e = parse_err(&body("\"100\""));
    check(&e, at, "speed \"100\" has no unit", help);
    let e = parse_err(&body("\"inf km/h\""));
    check(&e, at, "it must start with a number", help);
}

#[test]
fn q_outside_zero_one() {
    let help = Some("0 = cautious, 0.5 = normal, 1 = aggressive");
    let e = parse_err(&with_vehicle(&format!("{V1}\nq = 1.5")));
    check(&e, (11, 5), "vehicle `v1`: `q` must be in [0, 1], not 1.5", help);
    let e = parse_err(&with_vehicle(&format!("{V1}\nq = -0.1")));
    check(&e, (11, 5), "vehicle `v1`: `q` must be in [0, 1], not -0.1", help);
}

#[test]
fn unknown_vehicle_type_lists_the_known_ones() {
    let text = format!(
        "[vehicle_types.truck]\nlength_m = 12.0\n{}type = \"bus\"\n",
        with_vehicle(V1)
    );
    check(
        &parse_err(&text),
        (13, 8),
        "vehicle `v1`: unknown vehicle type `bus`; known types: car, truck",
        Some("define it in a [vehicle_types.bus] table"),
    );
}

#[test]
fn duplicate_ids_across_vehicles_and_props() {
    let text = format!(
        "{}\n[[prop]]\nid = \"v1\"\nlane = 1\nx = 500\nspeed = 1\n",
        with_vehicle(V1)
    );
    check(
        &parse_err(&text),
        (13, 6),
        "duplicate id `v1`: the vehicle at line 6 already uses it",
        Some("every vehicle and prop needs its own id"),
    );
    let text = format!("{}\n[[vehicle]]\n{V1}\n", with_vehicle(V1));
    check(
        &parse_err(&text),
        (13, 6),
        "duplicate id `v1`: the vehicle at line 6",
        Some("own id"),
    );
}

#[test]
fn empty_ids_and_plugins_are_rejected() {
    let e = parse_err(&with_vehicle(
        "id = \"\"\nlane = 2\nx = 1\nspeed = 1\nplugin = \"idm\"",
    ));
    check(&e, (6, 6), "vehicle `id` must not be empty", Some("unique id"));
    let e = parse_err(&with_vehicle(
        "id = \"v1\"\nlane = 2\nx = 1\nspeed = 1\nplugin = \" \"",
    ));
    check(
        &e,
        (10, 10),
        "vehicle `v1`: `plugin` must not be empty",
        Some("\"idm\""),
    );
    check(
        &parse_err("name = \"\"\n"),
        (1, 8),
        "`name` must not be empty",
        Some("file name"),
    );
}

#[test]
fn overlapping_vehicles_are_reported_at_the_later_one() {
    let text = format!(
        "{}\n[[prop]]\nid = \"p1\"\nlane = 2\nx = 103.0\nspeed = 1\n",
        with_vehicle(V1)
    );
    let e = parse_err(&text);
    assert_eq!(
        e.to_string(),
        "<scenario>:12:1: prop `p1` overlaps vehicle `v1` in lane 2 at t = 0: their centres are \
         3 m apart, but their lengths (4.508 m and 4.508 m) need at least 4.508 m\n  \
         help: move `p1` to x <= 95.492 or x >= 104.508, or put it in another lane"
    );
    // The prop comes first in the file, so the vehicle is "the second one".
    let text = "[vehicle_types.truck]\nlength_m = 12.0\n\
                [[prop]]\nid = \"t\"\ntype = \"truck\"\nlane = 1\nx = 100\nspeed = 1\n\
                [[vehicle]]\nid = \"a\"\nlane = 1\nx = 95\nspeed = 1\nplugin = \"idm\"\n";
    check(
        &parse_err(text),
        (9, 1),
        "vehicle `a` overlaps prop `t` in lane 1 at t = 0: their centres are 5 m apart, but \
         their lengths (12 m and 4.508 m) need at least 8.254 m",
        Some("move `a` to x <= 91.746 or x >= 108.254"),
    );
}

#[test]
fn vehicles_off_the_road() {
    let help = Some("place it within 0..=1000 or lengthen the road");
    let e = parse_err(&with_vehicle(
        "id = \"v1\"\nlane = 2\nx = -1.0\nspeed = 1\nplugin = \"idm\"",
    ));
    check(
        &e,
        (8, 5),
        "vehicle `v1` is off the road: x = -1 m, but the road runs from x = 0 to x = 1000 m",
        help,
    );
    let e = parse_err("[[prop]]\nid = \"p\"\nlane = 1\nx = 1000.5\nspeed = 1\n");
    check(&e, (4, 5), "prop `p` is off the road: x = 1000.5 m", help);
}

#[test]
fn decision_period_not_a_multiple_of_physics_dt() {
    let e = parse_err("[sim]\nphysics_dt = 0.01\ndecision_period = 0.025\n");
    assert_eq!(
        e.to_string(),
        "<scenario>:3:19: decision_period (0.025 s) is not a whole multiple of physics_dt (0.01 s)\n  \
         help: drivers decide every n physics steps; use e.g. decision_period = 0.02 s or 0.03 s"
    );
    let e = parse_err("[sim]\nphysics_dt = 0.01\ndecision_period = 0.005\n");
    check(
        &e,
        (3, 19),
        "decision_period (0.005 s) is not a whole multiple of physics_dt (0.01 s)",
        Some("= 0.01 s"),
    );
    // Only physics_dt was written, so it is what the error points at.
    let e = parse_err("[sim]\nphysics_dt = 0.03\n");
    check(
        &e,
        (2, 14),
        "decision_period (0.1 s) is not a whole multiple of physics_dt (0.03 s)",
        Some("0.09 s or 0.12 s"),
    );
}

#[test]
fn config_must_be_a_table() {
    let help = Some("config = { T = 1.5 }");
    let e = parse_err(&with_vehicle(&format!("{V1}\nconfig = 3")));
    check(
        &e,
        (11, 10),
        "vehicle `v1`: `config` must be a table, not an integer",
        help,
    );
    let e = parse_err(&with_vehicle(&format!("{V1}\nconfig = \"T=1.5\"")));
    check(
        &e,
        (11, 10),
        "vehicle `v1`: `config` must be a table, not a string",
        help,
    );
}

#[test]
fn other_range_checks() {
    let e = parse_err("seed = -1\n");
    check(
        &e,
        (1, 8),
        "`seed` must be 0 or more, not -1",
        Some("non-negative integer"),
    );
    let e = parse_err("[record]\nicol_threshold = 1.5\n");
    check(
        &e,
        (2, 18),
        "`icol_threshold` must be in [0, 1], not 1.5",
        Some("from 0 to 1"),
    );
}

#[test]
fn bad_prop_lane_changes() {
    let prop = |changes: &str| {
        format!("[[prop]]\nid = \"p\"\nlane = 1\nx = 0\nspeed = 10\nlane_changes = [{changes}]\n")
    };
    let text = prop("{ at = 1.0, to = 2 }, { at = 3.0, to = 3 }");
    check(
        &parse_err(&text),
        pos(&text, "3.0"),
        "prop `p`: the lane change at 3 s starts before the one at 1 s ends (5 s)",
        Some("start it at 5 s or later"),
    );
    let text = prop("{ at = 1.0, to = 2 }, { at = 6.0, to = 2 }");
    check(
        &parse_err(&text),
        line_col(&text, text.rfind("2 }").unwrap_or(0)),
        "prop `p`: the lane change at 6 s goes to lane 2, the lane it is already in",
        Some("different `to`"),
    );
    let text = prop("{ at = 1.0, to = 1 }");
    check(
        &parse_err(&text),
        pos(&text, "1 }"),
        "the lane change at 1 s goes to lane 1",
        Some("different `to`"),
    );
    let text = prop("{ at = 1.0, to = 4 }");
    check(
        &parse_err(&text),
        pos(&text, "4 }"),
        "prop `p`: lane change `to`: lane 4 is out of range: the road has lanes 1..=3 (1 = leftmost)",
        Some("from 1 to 3"),
    );
    let text = prop("{ at = 1.0, to = 2, duration = 0.0 }");
    check(
        &parse_err(&text),
        pos(&text, "0.0"),
        "prop `p`: lane change `duration` must be greater than 0",
        Some("default 4.0"),
    );
    let text = prop("{ at = -1.0, to = 2 }");
    check(
        &parse_err(&text),
        pos(&text, "-1.0"),
        "lane change `at` must be 0 or more, not -1 s",
        Some("simulation time"),
    );
    let text = prop("{ to = 2 }");
    check(
        &parse_err(&text),
        pos(&text, "{ to"),
        "missing field `at`",
        Some("add `at`"),
    );
}

#[test]
fn measure_section_and_warm_up() {
    let s = parse("[road]\nlength = 800.0\n[measure]\nsection = [300.0, 500.0]\nwarm_up = 20.0\n");
    assert_eq!(
        s.measure,
        Some(MeasureSpec {
            from_m: 300.0,
            to_m: 500.0,
            warm_up_s: 20.0
        })
    );
    assert_eq!(parse("").measure, None);
    let whole = parse("[road]\nlength = 800.0\n[measure]\nwarm_up = 5.0\n").measure;
    assert_eq!(whole.map(|m| (m.from_m, m.to_m)), Some((0.0, 800.0)));
    for (text, needle) in [
        (
            "[measure]\nsection = [300.0, 2000.0]\n",
            "is not a stretch of the road",
        ),
        (
            "[measure]\nsection = [500.0, 300.0]\n",
            "is not a stretch of the road",
        ),
        ("[measure]\nsection = [300.0]\n", "must be [from, to]"),
        ("[measure]\nwarm_up = -1.0\n", "must be 0 or more"),
    ] {
        let e = parse_err(text);
        assert!(e.message.contains(needle), "{text}: {e}");
        assert_eq!(e.line, 2, "{text}: {e}");
    }
}

// --- [plugins.NAME] ------------------------------------------------------------------------

#[test]
fn plugin_run_tables_are_checked_where_they_are_written() {
    let base = with_vehicle(V1);
    let t = format!("{base}\n[plugins.stackelberg]\nisolation = \"process\"\n");
    check(
        &parse_err(&t),
        pos(&t, "stackelberg]"),
        "no vehicle or traffic population uses plugin `stackelberg`",
        Some("idm"),
    );
    let t = format!("{base}\n[plugins.idm]\nisolation = \"fork\"\n");
    check(
        &parse_err(&t),
        pos(&t, "\"fork\""),
        "`isolation` = \"fork\" is not a way to run a plugin",
        Some("\"process\""),
    );
    let t = format!("{base}\n[plugins.idm]\ndecide_timeout = -1.0\n");
    check(
        &parse_err(&t),
        pos(&t, "-1.0"),
        "`decide_timeout` = -1 is negative",
        Some("0 to wait forever"),
    );
    let t = format!("{base}\n[plugins.idm]\nmemory_limit_mb = -5\n");
    check(
        &parse_err(&t),
        pos(&t, "-5"),
        "`memory_limit_mb` = -5 is negative",
        Some("0 for no limit"),
    );
    let t = format!("{base}\n[plugins.idm]\nisolate = true\n");
    let e = parse_err(&t);
    assert!(e.message.contains("unknown field `isolate`"), "{e}");
}
