//! `laneplay sweep`, `merge` and `report` against hostile input (issue 12): a shard edited,
//! cut, repeated or moved is refused with the folder, file:line and what differs; errors found
//! after the runs name the sweep file's line and column, the case and the run; report folders
//! given to the wrong flag, outputs on an input's path and bad numbers are usage errors (exit
//! 2) found before anything is written; a sweep too large is refused unless asked for.

use laneplay_tests::*;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A 2-case sweep of 2 runs of 1 s each (4 runs), with `extra` appended.
fn sweep_file(dir: &Path, name: &str, extra: &str) -> PathBuf {
    let text = format!(
        "name = \"tiny\"\nseed = 3\nruns = 2\n\
         [[case]]\nname = \"nn\"\nscenario = \"{nn}\"\nset = {{ duration = 1.0 }}\n\
         [[case]]\nname = \"aa\"\nscenario = \"{aa}\"\nset = {{ duration = 1.0 }}\n\
         [[vary]]\nkey = \"vehicle.v1.x\"\nuniform = [100.0, 150.0]\n{extra}",
        nn = paper("unit-normal-normal.toml"),
        aa = paper("unit-aggressive-aggressive.toml"),
    );
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn run(dir: &Path, args: &[&str]) -> (Option<i32>, String) {
    let o = laneplay(dir, args);
    let err = stderr(&o);
    assert!(!err.contains("panicked"), "{args:?}: {err}");
    (o.status.code(), err)
}

fn expect(dir: &Path, args: &[&str], code: i32, needles: &[&str]) -> String {
    let (got, err) = run(dir, args);
    assert_eq!(got, Some(code), "{args:?}: {err}");
    for n in needles {
        assert!(err.contains(n), "{args:?}: want `{n}` in:\n{err}");
    }
    err
}

/// Two shards of the tiny sweep, written once for the tests that edit copies of them.
fn shards() -> &'static Path {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = scratch("sweep-input-shards");
        let s = sweep_file(&dir, "tiny.toml", "");
        let s = s.to_str().unwrap();
        for k in ["1", "2"] {
            let shard = format!("{k}/2");
            let out = format!("s{k}");
            let (code, err) = run(&dir, &["sweep", s, "--shard", &shard, "--out", &out]);
            assert_eq!(code, Some(0), "{err}");
        }
        dir
    })
}

/// A copy of shard folder `name` as `as_name` in a fresh scratch folder `dir`.
fn copy_shard(dir: &Path, name: &str, as_name: &str) -> PathBuf {
    let to = dir.join(as_name);
    std::fs::create_dir_all(&to).unwrap();
    for f in ["shard.json", "runs.jsonl"] {
        std::fs::copy(shards().join(name).join(f), to.join(f)).unwrap();
    }
    to
}

fn edit(path: &Path, f: impl FnOnce(String) -> String) {
    let text = std::fs::read_to_string(path).unwrap();
    std::fs::write(path, f(text)).unwrap();
}

#[test]
fn edited_dropped_repeated_and_moved_runs_are_refused() {
    // The untouched shards merge.
    let dir = scratch("sweep-input-edits");
    copy_shard(&dir, "s1", "a1");
    copy_shard(&dir, "s2", "a2");
    expect(&dir, &["merge", "a1", "a2", "--out", "ok"], 0, &[]);

    type Edit = fn(&Path);
    let cases: [(&str, Edit, &[&str]); 10] = [
        (
            "seed of line 2",
            |d| {
                edit(&d.join("runs.jsonl"), |t| {
                    let (first, rest) = t.split_once('\n').unwrap();
                    let seed = rest.split("\"seed\":").nth(1).unwrap();
                    let seed: String = seed.chars().take_while(char::is_ascii_digit).collect();
                    let bumped = (seed.parse::<u64>().unwrap() ^ 1).to_string();
                    format!(
                        "{first}\n{}",
                        rest.replacen(&format!("\"seed\":{seed}"), &format!("\"seed\":{bumped}"), 1)
                    )
                })
            },
            &["a1/runs.jsonl:2:", "has seed", "but the sweep seed 3 gives it"],
        ),
        (
            "a summary number",
            |d| {
                edit(&d.join("runs.jsonl"), |t| {
                    t.replacen("\"crashes\":0", "\"crashes\":1", 1)
                })
            },
            &["a1/runs.jsonl: changed since the sweep wrote it", "sha256"],
        ),
        (
            "runs_in_shard",
            |d| {
                edit(&d.join("shard.json"), |t| {
                    t.replace("\"runs_in_shard\": 2", "\"runs_in_shard\": 1")
                })
            },
            &["a1/shard.json", "runs_in_shard = 1, but", "holds 2 runs"],
        ),
        (
            "total_runs",
            |d| {
                edit(&d.join("shard.json"), |t| {
                    t.replace("\"total_runs\": 4", "\"total_runs\": 6")
                })
            },
            &[
                "a1/shard.json",
                "total_runs = 6, but its 2 cases of 2 runs make 4",
            ],
        ),
        (
            "the sweep's name",
            |d| edit(&d.join("shard.json"), |t| t.replacen("\"tiny\"", "\"tinier\"", 1)),
            &["a1/shard.json: changed since the sweep wrote it"],
        ),
        (
            "a dropped line",
            |d| {
                edit(&d.join("runs.jsonl"), |t| {
                    t.split_once('\n').unwrap().1.to_owned()
                })
            },
            &["a1/runs.jsonl: holds 1 of shard 1's 2 runs; missing case `nn` run 0"],
        ),
        (
            "a repeated line",
            |d| {
                edit(&d.join("runs.jsonl"), |t| {
                    let first = t.lines().next().unwrap().to_owned();
                    format!("{t}{first}\n")
                })
            },
            &["a1/runs.jsonl:3:", "case `nn` run 0 is also on line 1"],
        ),
        (
            // A merge streams each shard's lines in order, so order is checked first.
            "two lines swapped",
            |d| {
                edit(&d.join("runs.jsonl"), |t| {
                    let mut lines: Vec<&str> = t.lines().collect();
                    lines.swap(0, 1);
                    lines.join("\n") + "\n"
                })
            },
            &[
                "a1/runs.jsonl:2:",
                "case `nn` run 0 comes after case",
                "in (case, run) order",
            ],
        ),
        (
            "an old shard.json",
            |d| edit(&d.join("shard.json"), |t| t.replacen("\"format\": 2,", "", 1)),
            &["a1/shard.json: written by an older laneplay", "re-run the shard"],
        ),
        (
            "no shard at all",
            |d| edit(&d.join("shard.json"), |_| "{\"shard\": 0, \"shards\": 0}".into()),
            &["a1/shard.json: written by an older laneplay"],
        ),
    ];
    for (what, f, needles) in cases {
        let dir = scratch("sweep-input-edit");
        let a1 = copy_shard(&dir, "s1", "a1");
        copy_shard(&dir, "s2", "a2");
        f(&a1);
        let err = expect(&dir, &["merge", "a1", "a2", "--out", "m"], 1, needles);
        assert!(err.contains("help:"), "{what}: {err}");
        assert!(!dir.join("m").exists(), "{what}: nothing is written");
    }

    // A run moved from one shard to the other: the folder it is in does not own it.
    let dir = scratch("sweep-input-moved");
    let a1 = copy_shard(&dir, "s1", "a1");
    let a2 = copy_shard(&dir, "s2", "a2");
    let moved = std::fs::read_to_string(a1.join("runs.jsonl")).unwrap();
    let (line, rest) = moved.split_once('\n').unwrap();
    std::fs::write(a1.join("runs.jsonl"), rest).unwrap();
    edit(&a2.join("runs.jsonl"), |t| format!("{t}{line}\n"));
    expect(
        &dir,
        &["merge", "a1", "a2", "--out", "m"],
        1,
        &["holds 1 of shard 1's 2 runs; missing case `nn` run 0"],
    );
    expect(
        &dir,
        &["merge", "a2", "a1", "--out", "m"],
        1,
        &["a2/runs.jsonl:3: case `nn` run 0 belongs to shard 1 of 2, but this folder is shard 2"],
    );
    // The same shard under two names.
    let dir = scratch("sweep-input-twice");
    copy_shard(&dir, "s1", "a1");
    copy_shard(&dir, "s1", "b1");
    copy_shard(&dir, "s2", "a2");
    expect(
        &dir,
        &["merge", "a1", "b1", "a2", "--out", "m"],
        1,
        &["shard 1 of 2 is in both a1 and b1"],
    );
}

#[test]
fn an_error_found_after_the_runs_names_the_key_the_case_and_the_run() {
    let dir = scratch("sweep-input-late");
    // A list index is accepted before the runs (a list grows during a run), but these 1 s
    // runs change no lane.
    sweep_file(
        &dir,
        "late.toml",
        "[plot]\nx = \"run\"\ny = \"lane_changes.5.t_start\"\n",
    );
    expect(
        &dir,
        &["sweep", "late.toml", "--out", "out"],
        1,
        &[
            "late.toml:17:5: [plot] y `lane_changes.5.t_start`: case `nn` run 0 (seed ",
            "has no number there",
            "help:",
            "note: every other file was written to out",
        ],
    );
}

#[test]
fn bad_plot_terms_are_found_before_any_run() {
    let dir = scratch("sweep-input-plot");
    for (y, at, want) in [
        (
            "max_icoll",
            ":17:5:",
            "plot term `max_icoll`: a run's summary of case `nn` has nothing there",
        ),
        ("lane_changes", ":17:5:", "it is a list"),
        ("scenario", ":17:5:", "it is text, not a number"),
        ("wall_time_s", ":17:5:", "are left out of runs.jsonl"),
        ("plugins.0.plugin", ":17:5:", "it is text"),
    ] {
        sweep_file(&dir, "bad.toml", &format!("[plot]\nx = \"run\"\ny = \"{y}\"\n"));
        let err = expect(&dir, &["sweep", "bad.toml", "--out", "out"], 1, &[want]);
        assert!(err.starts_with(&format!("error: bad.toml{at} ")), "{y}: {err}");
        assert!(!err.contains("worker thread"), "{y}: nothing ran: {err}");
    }
    sweep_file(
        &dir,
        "bad.toml",
        "[[vary]]\nkey = \"vehicle.v2.plugin\"\nchoice = [\"stackelberg\"]\n[plot]\nx = \"vehicle.v2.plugin\"\ny = \"max_icol\"\n",
    );
    expect(
        &dir,
        &["sweep", "bad.toml", "--out", "out"],
        1,
        &["bad.toml:19:5:", "is not a number"],
    );
    assert!(!dir.join("out").exists(), "nothing runs when a term is bad");
}

#[test]
fn outputs_on_an_input_are_refused_before_anything_is_written() {
    let dir = scratch("sweep-input-clash");
    // A sweep file named like one of its outputs, in the output folder.
    sweep_file(&dir, "summary.json", "");
    let before = std::fs::read(dir.join("summary.json")).unwrap();
    expect(
        &dir,
        &["sweep", "summary.json", "--out", "."],
        2,
        &["over its input summary.json"],
    );
    expect(
        &dir,
        &["sweep", "summary.json", "--out", "summary.json"],
        2,
        &["over its input"],
    );
    assert_eq!(std::fs::read(dir.join("summary.json")).unwrap(), before);
    copy_shard(&dir, "s1", "a1");
    copy_shard(&dir, "s2", "a2");
    let shard = std::fs::read(dir.join("a1/shard.json")).unwrap();
    expect(
        &dir,
        &["merge", "a1", "a2", "--out", "./a1/"],
        2,
        &["is one of the shard folders"],
    );
    assert_eq!(std::fs::read(dir.join("a1/shard.json")).unwrap(), shard);
    // No temporary file is left beside the outputs.
    expect(&dir, &["merge", "a1", "a2", "--out", "m"], 0, &[]);
    let names: Vec<String> = std::fs::read_dir(dir.join("m"))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
}

#[test]
fn numbers_on_the_command_line_are_usage_errors() {
    let dir = scratch("sweep-input-numbers");
    sweep_file(&dir, "tiny.toml", "");
    for (args, want) in [
        (vec!["--shard", "4/3"], "shard 4 of 3 does not exist"),
        (vec!["--shard", "1/0"], "shard 1 of 0 does not exist"),
        (vec!["--shard", "0/3"], "shard 0 of 3 does not exist"),
        (vec!["--shard", "1/x"], "K and N must be whole numbers"),
        (vec!["--runs=-1"], "--runs"),
        (vec!["--runs", "99999999999999999999"], "--runs"),
        (vec!["--jobs", "5000"], "--jobs"),
        (
            vec!["--runs", "50001"],
            "2 case(s) x 50001 runs = 100002 is more than the 100000 runs",
        ),
    ] {
        let mut all = vec!["sweep", "tiny.toml", "--out", "out"];
        all.extend(&args);
        expect(&dir, &all, 2, &[want]);
    }
    assert!(!dir.join("out").exists());
    // The file's own `runs`: an error at its key, with what to do.
    let text = std::fs::read_to_string(dir.join("tiny.toml")).unwrap();
    std::fs::write(
        dir.join("big.toml"),
        text.replace("runs = 2", "runs = 9223372036854775807"),
    )
    .unwrap();
    expect(
        &dir,
        &["sweep", "big.toml", "--out", "out"],
        1,
        &[
            "big.toml:3:8: 2 case(s) x 9223372036854775807 runs",
            "--allow-large",
            "--shard",
        ],
    );
    expect(
        &dir,
        &["sweep", "big.toml", "--out", "out", "--allow-large"],
        1,
        &["even with --allow-large"],
    );
    // The count is said before the runs start.
    expect(
        &dir,
        &["sweep", "tiny.toml", "--out", "out"],
        0,
        &["2 case(s) x 2 runs = 4 runs"],
    );
}

/// A fake sweep output: summary.json naming the sweep, an empty runs.jsonl.
fn fake_output(dir: &Path, folder: &str, name: &str) {
    let d = dir.join(folder);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(
        d.join("summary.json"),
        format!("{{\"name\": \"{name}\", \"runs_per_case\": 1, \"populations\": [], \"league\": []}}"),
    )
    .unwrap();
    std::fs::write(d.join("runs.jsonl"), "").unwrap();
}

#[test]
fn report_refuses_folders_given_to_the_wrong_flag() {
    let dir = scratch("report-input");
    fake_output(&dir, "mc", "montecarlo");
    fake_output(&dir, "t6", "traffic-density6");
    fake_output(&dir, "t8", "traffic-density8");
    let report = |mc: &str, t6: &str, t8: &str, out: &str| {
        vec![
            "report".to_owned(),
            "--montecarlo".into(),
            mc.into(),
            "--traffic6".into(),
            t6.into(),
            "--traffic8".into(),
            t8.into(),
            "-o".into(),
            out.into(),
        ]
    };
    let args = report("t6", "mc", "t8", "doc/reproduction.md");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    expect(
        &dir,
        &args,
        2,
        &[
            "--montecarlo t6: holds the output of sweep `traffic-density6`, but --montecarlo takes that of `montecarlo`",
            "help: it is --traffic6's",
        ],
    );
    let args = report("mc", "t6", "t6", "doc/reproduction.md");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    expect(
        &dir,
        &args,
        2,
        &["--traffic8 t6: holds the output of sweep `traffic-density6`"],
    );
    let args = report("mc", "t6", "t8", "mc/summary.json");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    expect(
        &dir,
        &args,
        2,
        &[
            "-o mc/summary.json: the report would write",
            "an input (--montecarlo mc)",
        ],
    );
    assert!(!dir.join("doc").exists(), "nothing written");
    // A shard is not a whole sweep.
    std::fs::write(dir.join("t8/shard.json"), "{}").unwrap();
    let args = report("mc", "t6", "t8", "doc/reproduction.md");
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    expect(
        &dir,
        &args,
        2,
        &[
            "--traffic8 t8: holds one shard of sweep `traffic-density8`",
            "laneplay merge",
        ],
    );
    std::fs::remove_file(dir.join("t8/shard.json")).unwrap();
    std::fs::create_dir_all(dir.join("doc")).unwrap();
    let o = laneplay(&dir, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.join("doc/reproduction.md").is_file());
}

/// A merge streams every shard at once, so it needs as many files open: under a soft limit
/// below that it raises its own (as far as the hard limit goes) and merges; under a hard limit
/// below it, it says so before writing anything.
#[test]
fn a_merge_of_more_shards_than_the_open_files_limit() {
    let dir = scratch("sweep-input-many-shards");
    let s = sweep_file(&dir, "tiny.toml", "");
    let s = s.to_str().unwrap();
    let n = 100;
    let mut shards = Vec::new();
    for k in 1..=n {
        let out = format!("s{k}");
        let shard = format!("{k}/{n}");
        // 2 cases x 50 runs: a run per shard.
        expect(
            &dir,
            &["sweep", s, "--runs", "50", "--shard", &shard, "--out", &out],
            0,
            &[],
        );
        shards.push(out);
    }
    expect(&dir, &["sweep", s, "--runs", "50", "--out", "whole"], 0, &[]);
    let limited = |limit: &str, out: &str| {
        let script = format!(
            "ulimit {limit} && exec \"$0\" merge {} --out {out}",
            shards.join(" ")
        );
        let o = std::process::Command::new("sh")
            .args(["-c", &script, laneplay_bin().to_str().unwrap()])
            .current_dir(&dir)
            .output()
            .unwrap();
        (o.status.code(), stderr(&o))
    };
    // Soft 50, hard as it was: raised, merged, the one-machine sweep's bytes.
    let (code, err) = limited("-Sn 50", "raised");
    assert_eq!(code, Some(0), "{err}");
    for f in ["runs.jsonl", "runs.csv", "summary.json", "league.csv"] {
        assert_eq!(
            std::fs::read(dir.join("raised").join(f)).unwrap(),
            std::fs::read(dir.join("whole").join(f)).unwrap(),
            "{f}"
        );
    }
    // Soft and hard 50: refused, with the limit and what to do, and nothing written.
    let (code, err) = limited("-n 50", "refused");
    assert_eq!(code, Some(1), "{err}");
    for needle in [
        "cannot merge 100 shards: this needs 164 files open at once (100 and 64 to spare)",
        "at most 50 (`ulimit -Hn`)",
        "help: raise the hard limit of open files",
    ] {
        assert!(err.contains(needle), "want `{needle}` in:\n{err}");
    }
    assert!(!err.contains("panicked"), "{err}");
    assert!(!dir.join("refused").exists(), "nothing is written");
}
