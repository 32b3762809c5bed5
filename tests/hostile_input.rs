//! One regression test per class of the hostile-input campaign (issue 12) that lies outside
//! logs (tests/damaged_logs.rs) and sweeps (tests/sweep_input.rs): a scenario value that
//! panicked, a number that was allocated, work without bound or progress, an output over an
//! input, an error without its place, a usage error that did not exit 2, a closed pipe.

use std::io::{BufRead as _, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};

use laneplay_tests::*;

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

/// mixed-traffic.toml with one line changed.
fn mixed_with(from: &str, to: &str) -> String {
    let text = std::fs::read_to_string(repo_root().join("scenarios/mixed-traffic.toml")).unwrap();
    assert!(text.contains(from), "{from}");
    text.replacen(from, to, 1)
}

#[test]
fn scenario_values_out_of_range_are_located_errors_not_panics_or_aborts() {
    let dir = scratch("hostile-values");
    let cases: &[(&str, String, &[&str])] = &[
        (
            "spawn.toml",
            mixed_with("\"130 km/h\"", "\"1e308 km/h\""),
            &[
                "spawn.toml:24:",
                "`spawn_speed.uniform`",
                "0 m/s to 100 m/s",
                "Limits",
            ],
        ),
        (
            "lanes.toml",
            mixed_with("lanes = 3", "lanes = 2147483648"),
            &["lanes.toml:18:9", "`lanes` = 2147483648", "1 to 16"],
        ),
        (
            "dt.toml",
            format!(
                "{}[sim]\nphysics_dt = 1e-9\ndecision_period = 0.1\n",
                scenario_with(1.0, "")
            ),
            &["dt.toml:9:14", "`physics_dt`", "0.0001 s to 0.1 s"],
        ),
        (
            "duration.toml",
            mixed_with("duration = 120.0", "duration = 1e9"),
            &["duration.toml:14:12", "`duration` = 1000000000 s"],
        ),
        (
            "groups.toml",
            mixed_with("groups = 1", "groups = 4294967295"),
            &["groups.toml:23:10", "`groups` = 4294967295", "1 to 1000000"],
        ),
    ];
    for (name, text, needles) in cases {
        write(&dir, name, text);
        expect_one_error(&dir, &["run", name, "-o", "x.mcap"], needles);
        assert!(
            !dir.join("x.mcap").exists(),
            "{name}: a log for a refused scenario"
        );
    }
}

/// A scenario of `vehicles` IDM vehicles (one a lane, up to 3) for `duration` s at 1e-4 s a step.
fn fine_steps(duration: f64, vehicles: usize) -> String {
    let cars: String = (1..=vehicles)
        .map(|lane| {
            format!(
                "[[vehicle]]\nid = \"v{lane}\"\nlane = {lane}\nx = 100.0\nspeed = 25.0\nplugin = \"idm\"\n"
            )
        })
        .collect();
    format!("duration = {duration}\n{cars}[sim]\nphysics_dt = 0.0001\ndecision_period = 0.1\n")
}

/// Start `laneplay ARGS` in `dir` and give back its stderr lines as they come.
fn spawn(
    dir: &Path,
    args: &[&str],
) -> (
    std::process::Child,
    std::io::Lines<BufReader<std::process::ChildStderr>>,
) {
    let mut child = Command::new(laneplay_bin())
        .current_dir(dir)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let lines = BufReader::new(child.stderr.take().unwrap()).lines();
    (child, lines)
}

/// SIGINT, then the exit code and the rest of stderr.
fn interrupt(
    mut child: std::process::Child,
    lines: std::io::Lines<BufReader<std::process::ChildStderr>>,
) -> (Option<i32>, Vec<String>) {
    let pid = child.id().to_string();
    assert!(
        Command::new("kill")
            .args(["-INT", &pid])
            .status()
            .unwrap()
            .success()
    );
    let rest: Vec<String> = lines.map_while(Result::ok).collect();
    (child.wait().unwrap().code(), rest)
}

#[test]
fn a_run_far_beyond_the_ordinary_needs_allow_large() {
    let dir = scratch("hostile-large");
    // 1e8 steps of 3 vehicles: 3e8 vehicle-steps.
    write(&dir, "big.toml", &fine_steps(10_000.0, 3));
    expect_one_error(
        &dir,
        &["run", "big.toml", "--no-log"],
        &[
            "big.toml: the run is far beyond the ordinary: 3.0e8 vehicle-steps (1.0e8 steps × 3 vehicles)",
            "a log of about 15 GB",
            "--allow-large",
        ],
    );
    // With the flag it runs and says how large it is first; SIGINT ends it, its log finished.
    let (child, mut lines) = spawn(&dir, &["run", "big.toml", "--allow-large", "-o", "big.mcap"]);
    let notice = lines.next().unwrap().unwrap();
    assert!(
        notice.starts_with("notice: a large run: 3.0e8 vehicle-steps"),
        "{notice}"
    );
    let (code, rest) = interrupt(child, lines);
    assert_eq!(code, Some(130), "{rest:?}");
    assert!(
        dir.join("big.mcap").exists(),
        "the interrupted run's log is finished"
    );
}

#[test]
fn a_long_run_shows_its_progress() {
    let dir = scratch("hostile-progress");
    // 8e7 vehicle-steps without a log: by the estimate long enough that progress is shown, and
    // several seconds on the build machine (a lane-keeping car is cheap since issue 29), so the
    // interrupt comes mid-run.
    write(&dir, "long.toml", &fine_steps(8000.0, 1));
    let (child, mut lines) = spawn(&dir, &["run", "long.toml", "--no-log"]);
    let first = lines.next().unwrap().unwrap();
    // The first line comes once a tenth is done; how many tenths by then depends on the
    // machine's speed (it is looked at every 250 ms).
    let percent: Option<u32> = first
        .strip_prefix("progress: ")
        .and_then(|r| r.split(" % ").next())
        .and_then(|p| p.trim().parse().ok());
    assert!(
        percent.is_some_and(|p| (10..100).contains(&p))
            && first.contains(" % (t = ")
            && first.contains(" of 8000.0 s simulated, "),
        "{first}"
    );
    assert!(
        first.contains(" elapsed, about ") && first.ends_with(" left)"),
        "{first}"
    );
    let (code, rest) = interrupt(child, lines);
    assert_eq!(code, Some(130), "{rest:?}");
}

#[test]
fn outputs_never_overwrite_inputs() {
    let dir = scratch("hostile-overwrite");
    write(
        &dir,
        "s.toml",
        &scenario_with(1.0, &ONE_IDM.replace("lane = 2", "lane = 1")),
    );
    let before = std::fs::read(dir.join("s.toml")).unwrap();
    let usage = |args: &[&str], needle: &str| {
        let o = laneplay(&dir, args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(stderr(&o).contains(needle), "{args:?}: {}", stderr(&o));
    };
    usage(&["run", "s.toml", "-o", "s.toml"], "-o s.toml is the scenario");
    usage(&["run", "s.toml", "-o", "./s.toml"], "is the scenario");
    usage(
        &["run", "s.toml", "--summary-json", "s.toml"],
        "--summary-json s.toml is the scenario",
    );
    usage(
        &["run", "s.toml", "-o", "x.json", "--summary-json", "x.json"],
        "-o and --summary-json are both x.json",
    );
    assert_eq!(std::fs::read(dir.join("s.toml")).unwrap(), before);
    let o = laneplay(
        &dir,
        &["run", "s.toml", "-o", "s.mcap", "--summary-json", "s.json"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let log = std::fs::read(dir.join("s.mcap")).unwrap();
    usage(
        &["run", "--replay-agents", "s.mcap", "--ego", "a", "-o", "s.mcap"],
        "is the --replay-agents log",
    );
    usage(&["plot", "s.mcap", "-o", "s.mcap"], "-o s.mcap is the log");
    usage(
        &["recover", "s.mcap", "-o", "s.mcap"],
        "exists already (it is the file to recover)",
    );
    assert_eq!(std::fs::read(dir.join("s.mcap")).unwrap(), log);
    // Outputs go through a temporary name: none is left behind.
    let left: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.file_name().to_string_lossy().into_owned()))
        .filter(|n| n.ends_with(".tmp"))
        .collect();
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn a_traffic_that_does_not_fit_is_reported_at_its_density() {
    let dir = scratch("hostile-placement");
    write(&dir, "dense.toml", &mixed_with("density = 10", "density = 400"));
    expect_one_error(
        &dir,
        &["run", "dense.toml", "--no-log"],
        &[
            "dense.toml:22:11: [traffic]: could not place 400 vehicles",
            "help: lower `density`",
        ],
    );
}

#[test]
fn usage_errors_exit_2_with_the_accepted_range() {
    let dir = scratch("hostile-usage");
    for d in ["0", "nan", "inf", "-1", "1e308"] {
        let o = laneplay(&dir, &["run", "--no-log", &format!("--duration={d}")]);
        assert_eq!(o.status.code(), Some(2), "--duration {d}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("more than 0 and at most 1e6"),
            "{}",
            stderr(&o)
        );
    }
    let o = laneplay(&dir, &["run", "--no-log", "--duration", "1e-9"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("shorter than one physics step"),
        "{}",
        stderr(&o)
    );
    for args in [
        ["bench", "--seconds", "0"],
        ["bench", "--sizes", "0"],
        ["bench", "--sizes", "10,-5"],
    ] {
        let o = laneplay(&dir, &args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        assert!(!stdout(&o).contains("NaN"), "{args:?}");
    }
}

/// A pipe whose read end is already closed: every write to the other end fails with EPIPE, so
/// the test does not race laneplay's first write against closing the reader.
fn closed_pipe() -> std::fs::File {
    use std::os::fd::FromRawFd as _;
    let mut fds = [0; 2];
    // SAFETY: pipe fills both descriptors on success; each is owned exactly once below.
    assert_eq!(unsafe { libc::pipe(fds.as_mut_ptr()) }, 0, "pipe");
    // SAFETY: fds[0] is the read end just created, closed at once.
    unsafe { libc::close(fds[0]) };
    // SAFETY: fds[1] is the write end just created, owned by the File from here.
    unsafe { std::fs::File::from_raw_fd(fds[1]) }
}

#[test]
fn a_closed_pipe_ends_quietly() {
    let dir = scratch("hostile-pipe");
    let golden = repo_root().join("tests/golden/demo.mcap");
    let golden = golden.to_str().unwrap();
    for args in [&["plugins"][..], &["inspect", golden][..]] {
        // `laneplay ... | head -c 0`, with the reader gone before laneplay writes.
        let out = Command::new(laneplay_bin())
            .current_dir(&dir)
            .args(args)
            .stdout(Stdio::from(closed_pipe()))
            .stderr(Stdio::piped())
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(141), "{args:?}: {err}");
        assert!(err.is_empty(), "{args:?}: nothing on stderr, got {err}");
    }
}

const ONE_IDM: &str = "[[vehicle]]\nid = \"a\"\nlane = 2\nx = 100.0\nspeed = 25.0\nplugin = \"idm\"\n";
