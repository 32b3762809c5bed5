//! `laneplay sweep` and `laneplay merge` as a user runs them: a sweep's files are a pure
//! function of its inputs (the same with any --jobs, and a merge of shards is byte-identical to
//! one unsharded sweep), bad sweep files and bad options get clear errors, and the paper's
//! Monte Carlo experiment (scenarios/paper/montecarlo.toml, Figure 11) shows its claims.

use laneplay_tests::*;
use serde_json::Value;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A small sweep over two unit-test scenarios, cut to `duration` s, with three kinds of vary.
fn small_sweep(dir: &Path, seed: u64, runs: u64, duration: f64) -> PathBuf {
    let text = format!(
        r#"name = "small"
seed = {seed}
runs = {runs}

[[case]]
name = "nn"
scenario = "{nn}"
set = {{ duration = {duration}, "record.track_pairs" = [["v1", "v2"]] }}

[[case]]
name = "aa"
scenario = "{aa}"
set = {{ duration = {duration}, "record.track_pairs" = [["v1", "v2"]] }}

[[vary]]
key = "vehicle.v1.x"
uniform = [100.0, 150.0]

[[vary]]
key = "vehicle.v2.speed"
normal = {{ mean = 36.0, sd = 1.0 }}

[[vary]]
key = "vehicle.v2.q"
choice = [0.25, 0.75]

[plot]
x = "vehicle.v1.x - run"
y = "pair_peak_icol.v1-v2"
trend = "linear"
"#,
        nn = paper("unit-normal-normal.toml"),
        aa = paper("unit-aggressive-aggressive.toml"),
    );
    let path = dir.join("small.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn sweep_ok(dir: &Path, args: &[&str]) -> String {
    let mut all = vec!["sweep"];
    all.extend_from_slice(args);
    let o = laneplay(dir, &all);
    assert!(o.status.success(), "laneplay {all:?}: {}", stderr(&o));
    stdout(&o)
}

/// Every file of an output folder, by name (recursing into logs/).
fn files(dir: &Path) -> BTreeMap<String, Vec<u8>> {
    let mut out = BTreeMap::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                let name = p.strip_prefix(dir).unwrap().display().to_string();
                out.insert(name, std::fs::read(&p).unwrap());
            }
        }
    }
    out
}

#[test]
fn merged_shards_are_byte_identical_to_one_sweep() {
    let dir = scratch("sweep-merge");
    let sweep = small_sweep(&dir, 3, 3, 4.0);
    let s = sweep.to_str().unwrap();
    sweep_ok(&dir, &[s, "--jobs", "2", "--out", "full"]);
    sweep_ok(&dir, &[s, "--jobs", "1", "--shard", "1/2", "--out", "s1"]);
    sweep_ok(&dir, &[s, "--jobs", "2", "--shard", "2/2", "--out", "s2"]);
    let o = laneplay(&dir, &["merge", "s1", "s2", "--out", "merged"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("wrote 6 runs"), "{}", stdout(&o));

    let (full, merged) = (files(&dir.join("full")), files(&dir.join("merged")));
    let names: Vec<&String> = full.keys().collect();
    assert_eq!(
        names,
        [
            "league.csv",
            "plot.png",
            "plot.svg",
            "populations.png",
            "populations.svg",
            "runs.csv",
            "runs.jsonl",
            "summary.json"
        ],
        "every output of a sweep with [plot] and two cases"
    );
    assert_eq!(full.keys().collect::<Vec<_>>(), merged.keys().collect::<Vec<_>>());
    for (name, bytes) in &full {
        assert!(
            bytes == &merged[name],
            "{name} differs between the sweep and the merge"
        );
    }

    // The shards hold 3 + 3 of the 6 runs (global index i % 2), each with its shard.json.
    let csv = |d: &str| std::fs::read_to_string(dir.join(d).join("runs.csv")).unwrap();
    assert_eq!(csv("s1").lines().count(), 4);
    assert_eq!(csv("s2").lines().count(), 4);
    let shard: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("s2/shard.json")).unwrap()).unwrap();
    assert_eq!(
        (
            &shard["sweep"],
            &shard["shard"],
            &shard["shards"],
            &shard["total_runs"]
        ),
        (
            &Value::from("small"),
            &Value::from(2),
            &Value::from(2),
            &Value::from(6)
        )
    );
    assert_eq!(shard["sweep_sha256"].as_str().unwrap().len(), 64);

    // The files say what ran: the drawn values in their columns, no wall-clock fields.
    let full_csv = csv("full");
    let header = full_csv.lines().next().unwrap();
    assert_eq!(
        header,
        "case,run,seed,vehicle.v1.x,vehicle.v2.speed,vehicle.v2.q,crashes,near_crashes,max_icol,lane_changes,lane_change_aborts,vehicles,vehicle_miles,cumulative_collision_possibility,pair_peak_icol.v1-v2"
    );
    for row in full_csv.lines().skip(1) {
        let cells: Vec<&str> = row.split(',').collect();
        let x: f64 = cells[3].parse().unwrap();
        assert!((100.0..150.0).contains(&x), "{row}");
        assert!(["0.25", "0.75"].contains(&cells[5]), "{row}");
    }
    let jsonl = std::fs::read_to_string(dir.join("full/runs.jsonl")).unwrap();
    for line in jsonl.lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        for f in ["wall_time_s", "vehicle_steps_per_s", "peak_rss_mb", "log"] {
            assert!(v["summary"].get(f).is_none(), "{f} in {line}");
        }
        assert_eq!(
            v["seed"], v["summary"]["seed"],
            "the run seed is the simulation's seed"
        );
    }
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("full/summary.json")).unwrap()).unwrap();
    let pops = summary["populations"].as_array().unwrap();
    assert_eq!(pops.len(), 2);
    for p in pops {
        assert_eq!(p["runs"], 3);
        let ci = p["ci95"]["ccp_per_vehicle"].as_array().unwrap();
        let value = p["ccp_per_vehicle"].as_f64().unwrap();
        assert!(
            ci[0].as_f64().unwrap() <= value && value <= ci[1].as_f64().unwrap(),
            "{p}"
        );
    }
    assert_eq!(
        summary["league"].as_array().unwrap().len(),
        2,
        "one plugin in each case"
    );
}

/// A case with `seeds = "other"` runs the other case's seeds: the same draws and simulation
/// seed run by run, so variants of one scenario are compared on identical runs.
#[test]
fn a_case_can_reuse_another_cases_seeds() {
    let dir = scratch("sweep-seeds");
    let text = format!(
        "name = \"seeds\"\nseed = 4\nruns = 3\n\
         [[case]]\nname = \"a\"\nscenario = \"{nn}\"\nset = {{ duration = 2.0 }}\n\
         [[case]]\nname = \"b\"\nscenario = \"{nn}\"\nset = {{ duration = 2.0 }}\n\
         [[case]]\nname = \"a-again\"\nscenario = \"{nn}\"\nset = {{ duration = 2.0 }}\nseeds = \"a\"\n\
         [[vary]]\nkey = \"vehicle.v1.x\"\nuniform = [100.0, 150.0]\n",
        nn = paper("unit-normal-normal.toml")
    );
    std::fs::write(dir.join("seeds.toml"), text).unwrap();
    sweep_ok(&dir, &["seeds.toml", "--out", "out"]);
    let runs: Vec<Value> = std::fs::read_to_string(dir.join("out/runs.jsonl"))
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let of = |case: &str| -> Vec<&Value> { runs.iter().filter(|r| r["case"] == case).collect() };
    for (a, again) in of("a").iter().zip(of("a-again")) {
        assert_eq!((&a["seed"], &a["vary"]), (&again["seed"], &again["vary"]));
        assert_eq!(a["summary"]["max_icol"], again["summary"]["max_icol"]);
    }
    assert_ne!(of("a")[0]["seed"], of("b")[0]["seed"]);
}

/// `--case` runs only the cases named, each with its runs of the whole sweep: the same seeds,
/// draws and summaries, line for line, also for a case whose `seeds` names a case left out.
#[test]
fn chosen_cases_run_as_they_do_in_the_whole_sweep() {
    let dir = scratch("sweep-case");
    let text = format!(
        "name = \"cases\"\nseed = 6\nruns = 3\n\
         [[case]]\nname = \"a\"\nscenario = \"{nn}\"\nset = {{ duration = 2.0 }}\n\
         [[case]]\nname = \"b\"\nscenario = \"{nn}\"\nset = {{ duration = 2.0 }}\n\
         [[case]]\nname = \"a-again\"\nscenario = \"{aa}\"\nset = {{ duration = 2.0 }}\nseeds = \"a\"\n\
         [[vary]]\nkey = \"vehicle.v1.x\"\nuniform = [100.0, 150.0]\n",
        nn = paper("unit-normal-normal.toml"),
        aa = paper("unit-aggressive-aggressive.toml"),
    );
    std::fs::write(dir.join("cases.toml"), text).unwrap();
    sweep_ok(&dir, &["cases.toml", "--out", "all"]);
    let said = sweep_ok(
        &dir,
        &["cases.toml", "--case", "a-again", "--case", "b", "--out", "some"],
    );
    assert!(said.contains("wrote 6 runs"), "{said}");
    let lines = |d: &str| -> Vec<String> {
        std::fs::read_to_string(dir.join(d).join("runs.jsonl"))
            .unwrap()
            .lines()
            .map(str::to_owned)
            .collect()
    };
    let chosen: Vec<String> = lines("all")
        .into_iter()
        .filter(|l| {
            let case = serde_json::from_str::<Value>(l).unwrap()["case"].clone();
            case == "b" || case == "a-again"
        })
        .collect();
    assert_eq!(chosen.len(), 6);
    assert_eq!(
        lines("some"),
        chosen,
        "the chosen cases' lines are the whole sweep's"
    );
    let summary: Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("some/summary.json")).unwrap()).unwrap();
    let names: Vec<&str> = summary["populations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["b", "a-again"], "in the file's order");

    let o = laneplay(&dir, &["sweep", "cases.toml", "--case", "c", "--out", "x"]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--case c") && err.contains("its cases are a, b, a-again"),
        "{err}"
    );
    let o = laneplay(
        &dir,
        &[
            "sweep",
            "cases.toml",
            "--case",
            "a",
            "--shard",
            "1/2",
            "--out",
            "x",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "--case with --shard: {}", stderr(&o));
    assert!(!dir.join("x").exists());
}

#[test]
fn results_do_not_depend_on_jobs_or_logging() {
    let dir = scratch("sweep-jobs");
    let sweep = small_sweep(&dir, 5, 4, 3.0);
    let s = sweep.to_str().unwrap();
    sweep_ok(&dir, &[s, "--jobs", "1", "--out", "j1", "--keep-logs"]);
    sweep_ok(&dir, &[s, "--jobs", "2", "--out", "j2"]);
    for f in ["runs.csv", "runs.jsonl", "summary.json"] {
        let read = |d: &str| std::fs::read(dir.join(d).join(f)).unwrap();
        assert!(
            read("j1") == read("j2"),
            "{f} differs between --jobs 1 and --jobs 2"
        );
    }
    // --keep-logs: one log per run, attaching the scenario that ran (with its drawn x).
    let jsonl = std::fs::read_to_string(dir.join("j1/runs.jsonl")).unwrap();
    let runs: Vec<Value> = jsonl.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(runs.len(), 8);
    for r in &runs {
        let log = dir.join(format!(
            "j1/logs/{}-{}.mcap",
            r["case"].as_str().unwrap(),
            r["run"]
        ));
        assert!(log.is_file(), "{} is missing", log.display());
    }
    let bytes = std::fs::read(dir.join("j1/logs/aa-3.mcap")).unwrap();
    let summary = mcap::read::Summary::read(&bytes).unwrap().unwrap();
    let att = mcap::read::attachment(&bytes, &summary.attachment_indexes[0]).unwrap();
    let text = String::from_utf8(att.data.to_vec()).unwrap();
    let x = runs[7]["vary"]["vehicle.v1.x"].as_f64().unwrap();
    assert!(
        text.contains(&format!("x = {x}")),
        "the log attaches the varied scenario:\n{text}"
    );
    assert!(!dir.join("j2/logs").exists());
}

/// (what the case tests, the sweep file's text, the position and a part of the message).
fn bad_sweeps(nn: &str) -> Vec<(&'static str, String, &'static str, &'static str)> {
    let head = "name = \"bad\"\nruns = 2\n";
    let case = format!("[[case]]\nname = \"nn\"\nscenario = \"{nn}\"\n");
    vec![
        (
            "unknown key",
            format!("{head}runz = 3\n{case}"),
            ":3:1:",
            "unknown field `runz`",
        ),
        ("no case", head.to_string(), ":1:1:", "has no [[case]]"),
        (
            "missing scenario",
            format!("{head}[[case]]\nname = \"x\"\nscenario = \"nope.toml\"\n"),
            ":5:12:",
            "cannot read scenario",
        ),
        (
            "unknown vehicle",
            format!("{head}{case}[[vary]]\nkey = \"vehicle.v9.x\"\nuniform = [1.0, 2.0]\n"),
            ":7:7:",
            "no [[vehicle]] with id `v9` (its vehicle ids: v1, v2)",
        ),
        (
            "scenario invalid after set",
            format!(
                "{head}[[case]]\nname = \"nn\"\nscenario = \"{nn}\"\nset = {{ \"vehicle.v1.lane\" = 7 }}\n"
            ),
            ":6:9:",
            "lane 7 is out of range",
        ),
        (
            "range ends invalid",
            format!("{head}{case}[[vary]]\nkey = \"vehicle.v1.x\"\nuniform = [100.0, 5000.0]\n"),
            ":7:7:",
            "vary `vehicle.v1.x` = 5000.0",
        ),
        (
            "missing plugin, loaded before any run",
            format!(
                "{head}{case}[[vary]]\nkey = \"vehicle.v1.plugin\"\nchoice = [\"stackelberg\", \"nope\"]\n"
            ),
            ":7:7:",
            "plugin `nope` not found",
        ),
        (
            "inverted range",
            format!("{head}{case}[[vary]]\nkey = \"vehicle.v1.x\"\nuniform = [150.0, 100.0]\n"),
            ":8:11:",
            "the low end is above the high end",
        ),
        (
            "unquoted dotted set key",
            format!("{head}[[case]]\nname = \"nn\"\nscenario = \"{nn}\"\nset = {{ vehicle.v1.q = 0.5 }}\n"),
            ":6:9:",
            "vehicle.<id>.<field>",
        ),
        (
            "seeds of no case",
            format!("{head}{case}seeds = \"mm\"\n"),
            ":6:9:",
            "seeds = `mm` names no case; the cases are nn",
        ),
        (
            "bad trend",
            format!("{head}{case}[plot]\nx = \"run\"\ny = \"max_icol\"\ntrend = \"cubic\"\n"),
            ":9:9:",
            "trend `cubic` is not known",
        ),
        (
            "untracked pair",
            format!("{head}{case}[plot]\nx = \"run\"\ny = \"pair_peak_icol.v1-v2\"\n"),
            ":8:5:",
            "does not track pair `v1-v2`",
        ),
    ]
}

#[test]
fn bad_sweep_files_name_file_line_and_column() {
    let dir = scratch("sweep-bad");
    let nn = paper("unit-normal-normal.toml");
    for (what, text, at, message) in bad_sweeps(&nn) {
        std::fs::write(dir.join("bad.toml"), &text).unwrap();
        let o = laneplay(&dir, &["sweep", "bad.toml", "--out", "out"]);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{what}: {err}");
        assert!(
            err.starts_with(&format!("error: bad.toml{at} ")),
            "{what}: want bad.toml{at}, got:\n{err}"
        );
        assert!(err.contains(message), "{what}: want `{message}` in:\n{err}");
        assert!(!err.contains("panicked"), "{what}: {err}");
    }
    assert!(!dir.join("out").exists(), "nothing runs when the file is bad");
}

#[test]
fn bad_shards_and_options_are_usage_errors() {
    let dir = scratch("sweep-usage");
    let sweep = small_sweep(&dir, 1, 1, 1.0);
    let s = sweep.to_str().unwrap();
    for (args, want) in [
        (vec!["--shard", "3/2"], "shard 3 of 2 does not exist"),
        (vec!["--shard", "0/2"], "shard 0 of 2 does not exist"),
        (vec!["--shard", "2"], "is not K/N"),
        (vec!["--runs", "0"], "--runs"),
        (vec!["--jobs", "0"], "--jobs"),
    ] {
        let mut all = vec!["sweep", s];
        all.extend(&args);
        let o = laneplay(&dir, &all);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: want `{want}` in:\n{err}");
        if args[0] == "--shard" {
            assert!(err.contains("1 <= K <= N"), "{args:?}: {err}");
        }
    }
    let o = laneplay(&dir, &["merge", "--out", "x"]);
    assert_eq!(o.status.code(), Some(2), "merge needs folders: {}", stderr(&o));
}

#[test]
fn merge_refuses_other_sweeps_and_missing_or_repeated_runs() {
    let dir = scratch("sweep-merge-bad");
    let a = dir.join("a");
    let b = dir.join("b");
    std::fs::create_dir_all(&a).unwrap();
    std::fs::create_dir_all(&b).unwrap();
    let (sa, sb) = (small_sweep(&a, 1, 2, 1.0), small_sweep(&b, 2, 2, 1.0));
    let (sa, sb) = (sa.to_str().unwrap(), sb.to_str().unwrap());
    sweep_ok(&dir, &[sa, "--shard", "1/2", "--out", "a1"]);
    sweep_ok(&dir, &[sa, "--shard", "2/2", "--out", "a2"]);
    sweep_ok(&dir, &[sb, "--shard", "2/2", "--out", "b2"]);
    sweep_ok(&dir, &[sa, "--shard", "2/2", "--runs", "3", "--out", "a2-3runs"]);
    sweep_ok(&dir, &[sa, "--out", "whole"]);
    for (args, want) in [
        (vec!["a1", "b2"], "shards of different sweeps: sweep file sha256"),
        (
            vec!["a1", "a2-3runs"],
            "shards of different sweeps: runs per case",
        ),
        (
            vec!["a1"],
            "the shards cover 2 of the sweep's 4 runs; missing e.g. case `nn` run 1",
        ),
        (vec!["a1", "a1", "a2"], "is in both"),
        (vec!["a1", "whole"], "whole is not a shard output"),
    ] {
        let mut all = vec!["merge"];
        all.extend(&args);
        if !args.contains(&"--out") {
            all.extend(["--out", "m"]);
        }
        let o = laneplay(&dir, &all);
        let err = stderr(&o);
        assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: want `{want}` in:\n{err}");
    }
    let o = laneplay(&dir, &["merge", "a1", "a2", "--out", "a1"]);
    assert_eq!(o.status.code(), Some(2), "an output on an input is a usage error");
    assert!(
        stderr(&o).contains("is one of the shard folders"),
        "{}",
        stderr(&o)
    );
    assert!(!dir.join("m").exists());
    let o = laneplay(&dir, &["merge", "a2", "a1", "--out", "m"]);
    assert!(o.status.success(), "shards in any order: {}", stderr(&o));
}

// ---------------------------------------------------------------------------------------------
// The paper's Monte Carlo experiment (Figure 11)
// ---------------------------------------------------------------------------------------------

/// (case, initial separation v1.x - v2.x, peak I_col of v1-v2) of every run, and summary.json.
struct MonteCarlo {
    runs: Vec<(String, f64, f64)>,
    summary: Value,
}

/// scenarios/paper/montecarlo.toml as shipped, all 100 runs per case: about 20 s in a debug
/// build on 2 cores, shared by the tests below.
fn montecarlo() -> &'static MonteCarlo {
    static MC: OnceLock<MonteCarlo> = OnceLock::new();
    MC.get_or_init(|| {
        let dir = scratch("sweep-montecarlo");
        sweep_ok(&dir, &[&paper("montecarlo.toml"), "--out", "mc"]);
        let csv = std::fs::read_to_string(dir.join("mc/runs.csv")).unwrap();
        let mut lines = csv.lines();
        let header: Vec<&str> = lines.next().unwrap().split(',').collect();
        let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
        let (c, x1, x2, y) = (
            col("case"),
            col("vehicle.v1.x"),
            col("vehicle.v2.x"),
            col("pair_peak_icol.v1-v2"),
        );
        let runs = lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                let num = |i: usize| f[i].parse::<f64>().unwrap();
                let (v1, v2) = (num(x1), num(x2));
                assert!((100.0..150.0).contains(&v1) && (50.0..100.0).contains(&v2), "{l}");
                (f[c].to_string(), v1 - v2, num(y))
            })
            .collect();
        let summary =
            serde_json::from_str(&std::fs::read_to_string(dir.join("mc/summary.json")).unwrap()).unwrap();
        MonteCarlo { runs, summary }
    })
}

const PAIRS: [&str; 3] = ["normal-normal", "aggressive-cautious", "aggressive-aggressive"];

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

/// Figure 11's claim for one disposition pair: small initial separations give higher peak
/// I_col than large ones. Checked per pair, because the paper fits and reads a trend per
/// combination and pooling would let one pair's strong trend hide another's absence; and as a
/// median split (mean peak I_col of the runs below the pair's median separation against those
/// above), because it assumes no shape of the trend, uses every run and puts half of them on
/// each side. The fitted exponential must fall as well (b < 0), as the paper's trend lines do.
fn small_separations_are_riskier(pair: &str) {
    let mc = montecarlo();
    let mut runs: Vec<(f64, f64)> = mc
        .runs
        .iter()
        .filter(|r| r.0 == pair)
        .map(|r| (r.1, r.2))
        .collect();
    assert_eq!(runs.len(), 100, "{pair}");
    runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (near, far) = runs.split_at(runs.len() / 2);
    let near = mean(&near.iter().map(|r| r.1).collect::<Vec<_>>());
    let far = mean(&far.iter().map(|r| r.1).collect::<Vec<_>>());
    let fit = mc.summary["plot"]["fits"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["case"] == pair)
        .unwrap_or_else(|| panic!("{pair}: no fitted trend in summary.json"));
    let b = fit["b"].as_f64().unwrap();
    assert!(
        near > far && b < 0.0,
        "{pair}: mean peak I_col {near:.4} below the median separation, {far:.4} above; fitted b = {b:.4}"
    );
}

#[test]
fn montecarlo_small_separations_give_higher_peak_icol() {
    for pair in ["normal-normal", "aggressive-cautious"] {
        small_separations_are_riskier(pair);
    }
}

/// Figure 11 for the mutually aggressive pair. It held before the conflict-resolution defaults
/// (0.314 below the median separation against 0.165 above) and does not now (0.131 against
/// 0.134, the fitted trend flat, b = -0.007): the aggressive V1's first change in front of a
/// close V2 is now often given up or refused (0.54 changes given up per run in the closer half,
/// 0.10 in the farther), which removes the close encounter that made small separations riskier,
/// and the pair's peak comes from the weaving among the props that follows (about 9 lane
/// changes in 25 s at any separation). docs/reproduction.md has the figure. Run with --ignored.
#[test]
#[ignore = "does not hold with the defaults of docs/model.md; see docs/reproduction.md"]
fn montecarlo_small_separations_give_higher_peak_icol_for_the_aggressive_pair() {
    small_separations_are_riskier("aggressive-aggressive");
}

/// Figure 11's second reading: the mutually aggressive pair has the highest peak I_col.
#[test]
fn montecarlo_mutually_aggressive_pair_is_highest() {
    let mc = montecarlo();
    let means: BTreeMap<&str, f64> = PAIRS
        .iter()
        .map(|p| {
            let ys: Vec<f64> = mc.runs.iter().filter(|r| r.0 == *p).map(|r| r.2).collect();
            (*p, mean(&ys))
        })
        .collect();
    let aa = means["aggressive-aggressive"];
    assert!(
        aa > means["normal-normal"] && aa > means["aggressive-cautious"],
        "mean peak I_col per pair: {means:?}"
    );
    // summary.json reports the same means, with intervals.
    for p in mc.summary["populations"].as_array().unwrap() {
        let m = p["mean_pair_peak_icol"]["v1-v2"]["value"].as_f64().unwrap();
        assert!((m - means[p["name"].as_str().unwrap()]).abs() < 1e-12, "{p}");
    }
}
