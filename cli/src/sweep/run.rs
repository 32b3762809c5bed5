//! Executing a sweep's runs: the plan (which (case, run) pairs, after `--shard`), each run's seed
//! and drawn values, the parallel pool, and one `runs.jsonl` line per run.
//!
//! A run is a pure function of the sweep file, the binaries and its (case, run) index: run k of
//! case c gets the seed `derive_seed(derive_seed(sweep_seed, c + 1), k + 1)` (c: the case its
//! `seeds` names, if it names one), its `[[vary]]`
//! values come from a ChaCha8 stream seeded with that seed (in `[[vary]]` order), and the same
//! seed is the simulation's. Nothing depends on which thread ran it or on what ran before, so
//! `--jobs` and `--shard` cannot change a result. rayon's indexed `collect` keeps the (case, run)
//! order whatever order the runs finish in.

use std::path::Path;

use indicatif::{ProgressBar, ProgressStyle};
use laneplay::log::write::{self, RecordOptions};
use laneplay::sim::{SimOptions, Simulation};
use rayon::prelude::*;
use serde::Serialize;
use serde_json::Value as Json;

use super::SweepError;
use super::spec::{Located, SweepSpec, draws, realize_error, run_seed};
use super::terms::pure_summary;

/// `--shard K/N`: run the runs whose global index i has i % N == K - 1.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    pub k: u64,
    pub n: u64,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Shard, String> {
        let usage = "write K/N with 1 <= K <= N, e.g. --shard 1/4 for the first of four shards";
        let (k, n) = s
            .split_once('/')
            .ok_or_else(|| format!("`{s}` is not K/N: {usage}"))?;
        let (k, n): (u64, u64) = match (k.trim().parse(), n.trim().parse()) {
            (Ok(k), Ok(n)) => (k, n),
            _ => return Err(format!("`{s}`: K and N must be whole numbers: {usage}")),
        };
        if n == 0 || k == 0 || k > n {
            return Err(format!("shard {k} of {n} does not exist: {usage}"));
        }
        Ok(Shard { k, n })
    }
}

/// One run to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Planned {
    pub case: usize,
    pub run: u64,
}

/// Every (case, run) in order, keeping only this shard's.
pub(crate) fn plan(cases: usize, runs: u64, shard: Option<Shard>) -> Vec<Planned> {
    let mut out = Vec::new();
    for case in 0..cases {
        for run in 0..runs {
            let global = case as u64 * runs + run;
            if shard.is_none_or(|s| global % s.n == s.k - 1) {
                out.push(Planned { case, run });
            }
        }
    }
    out
}

#[derive(Serialize)]
struct Line<'a> {
    case: &'a str,
    run: u64,
    seed: u64,
    vary: serde_json::Map<String, Json>,
    summary: Json,
}

/// Run `plan` on `jobs` threads; one `runs.jsonl` line per run, in plan order. With `logs`,
/// each run writes `logs/<case>-<run>.mcap`.
pub(crate) fn execute(
    spec: &SweepSpec,
    plan: &[Planned],
    jobs: usize,
    logs: Option<&Path>,
) -> Result<Vec<String>, SweepError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(jobs)
        .build()
        .map_err(|e| SweepError::Input(format!("cannot start {jobs} worker threads: {e}")))?;
    let bar = ProgressBar::new(plan.len() as u64);
    if let Ok(style) = ProgressStyle::with_template(
        "{prefix} [{bar:40}] {pos}/{len} runs, {elapsed} elapsed, about {eta} to go",
    ) {
        bar.set_style(style.progress_chars("=> "));
    }
    bar.set_prefix(spec.meta.name.clone());
    let lines = pool.install(|| {
        plan.par_iter()
            .map(|p| {
                let line = one(spec, *p, logs);
                bar.inc(1);
                line
            })
            .collect::<Result<Vec<String>, SweepError>>()
    });
    bar.finish_and_clear();
    lines
}

fn one(spec: &SweepSpec, p: Planned, logs: Option<&Path>) -> Result<String, SweepError> {
    let case = &spec.cases[p.case];
    let seed = run_seed(spec.meta.seed, case.seed_case, p.run);
    let overrides = draws(&spec.vary, seed);
    let at = Located {
        file: &spec.file,
        text: &spec.text,
        vary: &spec.vary,
    };
    let (_, scenario) = case
        .realize(&overrides)
        .map_err(|e| realize_error(&at, case, p.run, seed, &overrides, e))?;
    let rewritten = format!("{}:", case.scenario_path.display());
    let failed = |e: String| {
        // Scenario positions in engine errors point into the text rewritten with this run's
        // overrides (what the log attaches), not into the file on disk.
        let note = if e.starts_with(&rewritten) {
            format!(
                "\n  note: positions in {} are those of the scenario rewritten with this run's overrides (as its log attaches it)",
                case.scenario_path.display()
            )
        } else {
            String::new()
        };
        let (line, column) = laneplay::scenario::line_col(&spec.text, case.span.start);
        SweepError::Input(format!(
            "{}:{line}:{column}: case `{}` run {} (seed {seed}): {e}{note}",
            spec.file, case.name, p.run
        ))
    };
    let options = SimOptions {
        seed: Some(seed),
        ..Default::default()
    };
    let sim = Simulation::new(&scenario, &options).map_err(|e| failed(e.to_string()))?;
    let log = logs.map(|dir| dir.join(format!("{}-{}.mcap", case.name, p.run)));
    let summary =
        write::run(sim, RecordOptions::of(&scenario), log.as_deref()).map_err(|e| failed(e.to_string()))?;
    let vary = spec
        .vary
        .iter()
        .zip(&overrides)
        .map(|(v, o)| (v.key.clone(), toml_to_json(&o.value)))
        .collect();
    let line = Line {
        case: &case.name,
        run: p.run,
        seed,
        vary,
        summary: pure_summary(&summary).map_err(failed)?,
    };
    serde_json::to_string(&line).map_err(|e| failed(format!("cannot write its result as JSON: {e}")))
}

pub(crate) fn toml_to_json(v: &toml::Value) -> Json {
    match v {
        toml::Value::String(s) => Json::String(s.clone()),
        toml::Value::Integer(i) => Json::from(*i),
        toml::Value::Float(f) => serde_json::Number::from_f64(*f).map_or(Json::Null, Json::Number),
        toml::Value::Boolean(b) => Json::Bool(*b),
        toml::Value::Datetime(d) => Json::String(d.to_string()),
        toml::Value::Array(a) => Json::Array(a.iter().map(toml_to_json).collect()),
        toml::Value::Table(t) => Json::Object(t.iter().map(|(k, v)| (k.clone(), toml_to_json(v))).collect()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_partition_the_runs() {
        let all = plan(3, 5, None);
        assert_eq!(all.len(), 15);
        let mut joined: Vec<Planned> = (1..=4)
            .flat_map(|k| plan(3, 5, Some(Shard { k, n: 4 })))
            .collect();
        joined.sort_by_key(|p| (p.case, p.run));
        assert_eq!(joined, all);
        assert_eq!(plan(1, 2, Some(Shard { k: 3, n: 3 })), vec![]);
    }

    #[test]
    fn shard_syntax() {
        assert_eq!("2/3".parse::<Shard>(), Ok(Shard { k: 2, n: 3 }));
        for bad in ["3/2", "0/2", "1/0", "1", "a/b", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn run_seeds_are_distinct_per_case_and_run() {
        let seeds: std::collections::BTreeSet<u64> = (0..3)
            .flat_map(|c| (0..100).map(move |k| run_seed(1, c, k)))
            .collect();
        assert_eq!(seeds.len(), 300);
    }
}
