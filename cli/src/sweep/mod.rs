//! Bulk runs. `laneplay sweep SWEEP.toml` runs one or more scenarios many times, with values
//! drawn per run, on all cores, and writes per-run tables and per-case aggregates with
//! bootstrap confidence intervals; `laneplay merge` joins the outputs of a sweep split over
//! machines with `--shard K/N` into exactly the files one unsharded sweep writes. The paper's
//! Monte Carlo experiment (Figure 11) is `scenarios/paper/montecarlo.toml`.
//!
//! ```text
//! laneplay sweep scenarios/paper/montecarlo.toml --out /tmp/mc --jobs 2
//! laneplay sweep big.toml --shard 1/2 --out s1   # on one machine
//! laneplay sweep big.toml --shard 2/2 --out s2   # on another
//! laneplay merge s1 s2 --out big                 # == `laneplay sweep big.toml --out big`
//! ```
//!
//! The pipeline, one module each: [`spec`] reads the sweep file and its cases' scenarios and
//! checks them; [`run`] executes the runs in parallel, each a pure function of its (case, run)
//! index, and gives one `runs.jsonl` line per run; [`aggregate`] and [`output`] turn the lines
//! into the other files, [`plot`] draws the `[plot]`. Everything after the runs is computed from
//! the lines as written, which is all a merge has, so a merge cannot differ from a sweep.
//! The file format is in docs/experiments.md ("Bulk runs") and `scenarios/paper/montecarlo.toml`.

mod aggregate;
mod bars;
mod output;
mod overrides;
mod plot;
mod run;
mod spec;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use laneplay::scenario::ScenarioError;
use serde::{Deserialize, Serialize};

use crate::args::Outcome;
pub use run::Shard;
use spec::{SweepMeta, SweepSpec};

#[derive(Args)]
pub struct SweepArgs {
    /// Sweep file (TOML; see docs/experiments.md, "Bulk runs").
    sweep: PathBuf,
    /// Runs per case (overrides the file's `runs`).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    runs: Option<u64>,
    /// Worker threads. Default: the machine's cores.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    jobs: Option<u64>,
    /// Output folder. Default: sweep-<name> (sweep-<name>-<K>of<N> with --shard).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Also write every run's log to <out>/logs/<case>-<run>.mcap.
    #[arg(long)]
    keep_logs: bool,
    /// Run only shard K of N (runs whose index i over (case, run) has i % N == K - 1);
    /// join the shards with `laneplay merge`.
    #[arg(long, value_name = "K/N", value_parser = |s: &str| s.parse::<Shard>())]
    shard: Option<Shard>,
}

#[derive(Args)]
pub struct MergeArgs {
    /// Shard output folders (each has a shard.json).
    #[arg(required = true)]
    dirs: Vec<PathBuf>,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
}

/// `laneplay sweep`: run it, print the tables and where the files went.
pub fn execute_sweep(args: SweepArgs) -> Outcome {
    let options = SweepOptions {
        runs: args.runs,
        jobs: args.jobs.map(|j| j as usize),
        out: args.out,
        keep_logs: args.keep_logs,
        shard: args.shard,
    };
    let report = sweep(&args.sweep, &options).map_err(|e| e.to_string())?;
    print!("{report}");
    Ok(ExitCode::SUCCESS)
}

/// `laneplay merge`: join the shards, print the tables.
pub fn execute_merge(args: MergeArgs) -> Outcome {
    let report = merge(&args.dirs, &args.out).map_err(|e| e.to_string())?;
    print!("{report}");
    Ok(ExitCode::SUCCESS)
}

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A mistake at a position in the sweep file.
    #[error(transparent)]
    Located(#[from] ScenarioError),
    #[error("{0}")]
    Input(String),
}

/// `laneplay sweep`'s options besides the file.
#[derive(Debug, Clone, Default)]
pub struct SweepOptions {
    /// Runs per case (the file's `runs` otherwise).
    pub runs: Option<u64>,
    /// Worker threads (the machine's cores otherwise).
    pub jobs: Option<usize>,
    /// Output folder (`sweep-<name>` otherwise, `sweep-<name>-<K>of<N>` for a shard).
    pub out: Option<PathBuf>,
    pub keep_logs: bool,
    pub shard: Option<Shard>,
}

/// What a sweep or merge did, for the command line.
#[derive(Debug, Clone)]
pub struct SweepReport {
    pub out: PathBuf,
    pub files: Vec<String>,
    pub runs: usize,
    /// Aligned text tables: populations, tracked pairs, league.
    pub tables: String,
}

/// The tables, then where the files went: what the command line prints.
impl std::fmt::Display for SweepReport {
    fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
        write!(f, "{}", self.tables)?;
        writeln!(
            f,
            "\nwrote {} runs to {}: {}",
            self.runs,
            self.out.display(),
            self.files.join(", ")
        )
    }
}

/// `shard.json`: which sweep a shard output came from and which part of it it holds.
#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct ShardFile {
    sweep: String,
    /// sha256 of the sweep file.
    sweep_sha256: String,
    /// sha256 of the sweep file and every case's scenario text: a changed scenario is a
    /// different sweep even when the sweep file is the same.
    inputs_sha256: String,
    engine_version: String,
    shard: u64,
    shards: u64,
    total_runs: u64,
    runs_in_shard: usize,
    meta: SweepMeta,
}

const SHARD_FILE: &str = "shard.json";

/// Run the sweep in `path`.
pub fn sweep(path: &Path, options: &SweepOptions) -> Result<SweepReport, SweepError> {
    let mut spec = SweepSpec::from_file(path)?;
    if let Some(r) = options.runs {
        if r == 0 {
            return Err(SweepError::Input(
                "--runs 0: a case needs at least one run".into(),
            ));
        }
        spec.meta.runs_per_case = r;
    }
    let jobs = options
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(SweepError::Input("--jobs 0: give at least one worker".into()));
    }
    let out = options.out.clone().unwrap_or_else(|| match options.shard {
        None => PathBuf::from(format!("sweep-{}", spec.meta.name)),
        Some(s) => PathBuf::from(format!("sweep-{}-{}of{}", spec.meta.name, s.k, s.n)),
    });
    if out.is_file() {
        return Err(SweepError::Input(format!(
            "--out {}: is a file, not a folder",
            out.display()
        )));
    }
    let plan = run::plan(spec.cases.len(), spec.meta.runs_per_case, options.shard);
    let logs = options.keep_logs.then(|| out.join("logs"));
    let lines = run::execute(&spec, &plan, jobs, logs.as_deref())?;
    let parsed = lines
        .iter()
        .enumerate()
        .map(|(i, l)| aggregate::parse_line(&spec.meta, l, &format!("run {i}")))
        .collect::<Result<Vec<_>, _>>()
        .map_err(SweepError::Input)?;
    let outputs = output::render(&spec.meta, &lines, &parsed).map_err(SweepError::Input)?;
    let mut files = outputs
        .files
        .iter()
        .map(|(n, b)| (*n, b.clone()))
        .collect::<Vec<_>>();
    match options.shard {
        Some(s) => {
            let shard = ShardFile {
                sweep: spec.meta.name.clone(),
                sweep_sha256: spec.sha256.clone(),
                inputs_sha256: spec.inputs_sha256.clone(),
                engine_version: laneplay::VERSION.into(),
                shard: s.k,
                shards: s.n,
                total_runs: spec.cases.len() as u64 * spec.meta.runs_per_case,
                runs_in_shard: lines.len(),
                meta: spec.meta.clone(),
            };
            let json = serde_json::to_string_pretty(&shard)
                .map_err(|e| SweepError::Input(format!("cannot write {SHARD_FILE}: {e}")))?;
            files.push((SHARD_FILE, (json + "\n").into_bytes()));
        }
        None => {
            // A shard.json left from an earlier sharded run here would make this folder look
            // like a shard to `merge`.
            let _ = std::fs::remove_file(out.join(SHARD_FILE));
        }
    }
    output::write(&out, &files).map_err(SweepError::Input)?;
    finish(out, &files, lines.len(), &outputs)
}

fn finish(
    out: PathBuf,
    files: &[(&str, Vec<u8>)],
    runs: usize,
    outputs: &output::Outputs,
) -> Result<SweepReport, SweepError> {
    if let Some(e) = &outputs.plot_error {
        return Err(SweepError::Input(format!(
            "{e}\n  note: every other file was written to {}",
            out.display()
        )));
    }
    Ok(SweepReport {
        files: files.iter().map(|(n, _)| n.to_string()).collect(),
        out,
        runs,
        tables: output::tables(outputs),
    })
}

/// Merge shard outputs into the files of the whole sweep.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<SweepReport, SweepError> {
    let input = |m: String| SweepError::Input(m);
    if dirs.is_empty() {
        return Err(input("give the shard folders to merge".into()));
    }
    let out_abs = std::path::absolute(out).unwrap_or_else(|_| out.to_path_buf());
    let mut shards: Vec<(PathBuf, ShardFile)> = Vec::new();
    for d in dirs {
        if std::path::absolute(d).is_ok_and(|a| a == out_abs) {
            return Err(input(format!(
                "--out {} is one of the shard folders; merge into a new folder",
                out.display()
            )));
        }
        let p = d.join(SHARD_FILE);
        let text = std::fs::read_to_string(&p).map_err(|e| {
            input(format!(
                "{} is not a shard output: cannot read {}: {e}\n  help: shards are written by `laneplay sweep FILE --shard K/N`",
                d.display(),
                p.display()
            ))
        })?;
        let s: ShardFile = serde_json::from_str(&text)
            .map_err(|e| input(format!("{}: not a shard file: {e}", p.display())))?;
        shards.push((d.clone(), s));
    }
    let (first_dir, first) = &shards[0];
    for (d, s) in &shards[1..] {
        let differs = |what: &str, a: &str, b: &str| {
            input(format!(
                "{} and {} are shards of different sweeps: {what} {a} vs {b}\n  help: merge only the shards of one sweep file, run with the same --runs and the same binaries",
                first_dir.display(),
                d.display()
            ))
        };
        if s.sweep != first.sweep {
            return Err(differs("sweep", &first.sweep, &s.sweep));
        }
        if s.sweep_sha256 != first.sweep_sha256 {
            return Err(differs("sweep file sha256", &first.sweep_sha256, &s.sweep_sha256));
        }
        if s.inputs_sha256 != first.inputs_sha256 {
            return Err(differs(
                "sha256 of the sweep file and its scenarios",
                &first.inputs_sha256,
                &s.inputs_sha256,
            ));
        }
        if s.engine_version != first.engine_version {
            return Err(differs(
                "engine version",
                &first.engine_version,
                &s.engine_version,
            ));
        }
        if s.shards != first.shards {
            return Err(differs(
                "shard count N",
                &first.shards.to_string(),
                &s.shards.to_string(),
            ));
        }
        if s.meta != first.meta {
            return Err(differs(
                "runs per case",
                &first.meta.runs_per_case.to_string(),
                &format!("{} (or another setting)", s.meta.runs_per_case),
            ));
        }
    }
    let meta = first.meta.clone();
    let n = first.shards;
    let runs_per_case = meta.runs_per_case;
    // (case, run) -> (line, folder): every run exactly once, each in the shard that owns it.
    let mut found: BTreeMap<(usize, u64), (String, &Path)> = BTreeMap::new();
    for (d, s) in &shards {
        let p = d.join("runs.jsonl");
        let text =
            std::fs::read_to_string(&p).map_err(|e| input(format!("cannot read {}: {e}", p.display())))?;
        for (i, line) in text.lines().enumerate() {
            let at = format!("{}:{}", p.display(), i + 1);
            let r = aggregate::parse_line(&meta, line, &at).map_err(input)?;
            if r.line.run >= runs_per_case {
                return Err(input(format!(
                    "{at}: run {} of case `{}` is beyond the sweep's {runs_per_case} runs per case",
                    r.line.run, r.line.case
                )));
            }
            let global = r.case as u64 * runs_per_case + r.line.run;
            if global % n != s.shard - 1 {
                return Err(input(format!(
                    "{at}: case `{}` run {} belongs to shard {} of {n}, but this folder is shard {}",
                    r.line.case,
                    r.line.run,
                    global % n + 1,
                    s.shard
                )));
            }
            if let Some((_, other)) = found.insert((r.case, r.line.run), (line.to_owned(), d)) {
                return Err(input(format!(
                    "case `{}` run {} is in both {} and {}: give each shard once",
                    r.line.case,
                    r.line.run,
                    other.display(),
                    d.display()
                )));
            }
        }
    }
    let total = meta.cases.len() as u64 * runs_per_case;
    if (found.len() as u64) < total {
        let mut missing = Vec::new();
        let mut missing_shards = std::collections::BTreeSet::new();
        for (c, name) in meta.cases.iter().enumerate() {
            for k in 0..runs_per_case {
                if !found.contains_key(&(c, k)) {
                    missing_shards.insert((c as u64 * runs_per_case + k) % n + 1);
                    if missing.len() < 5 {
                        missing.push(format!("case `{name}` run {k}"));
                    }
                }
            }
        }
        return Err(input(format!(
            "the shards cover {} of the sweep's {total} runs; missing e.g. {}\n  help: add the output of shard(s) {} of {n}",
            found.len(),
            missing.join(", "),
            missing_shards
                .iter()
                .map(u64::to_string)
                .collect::<Vec<_>>()
                .join(", ")
        )));
    }
    let lines: Vec<String> = found.into_values().map(|(l, _)| l).collect();
    let parsed = lines
        .iter()
        .enumerate()
        .map(|(i, l)| aggregate::parse_line(&meta, l, &format!("run {i}")))
        .collect::<Result<Vec<_>, _>>()
        .map_err(input)?;
    let outputs = output::render(&meta, &lines, &parsed).map_err(input)?;
    let files = outputs
        .files
        .iter()
        .map(|(n, b)| (*n, b.clone()))
        .collect::<Vec<_>>();
    let _ = std::fs::remove_file(out.join(SHARD_FILE));
    output::write(out, &files).map_err(input)?;
    finish(out.to_path_buf(), &files, lines.len(), &outputs)
}
