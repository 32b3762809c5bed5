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
mod cluster;
mod files;
mod output;
mod overrides;
mod plot;
mod run;
mod shard;
mod spec;
mod terms;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::Args;
use laneplay::scenario::ScenarioError;

use crate::args::Outcome;
pub use run::Shard;
use shard::{SHARD_FILE, ShardFile};
use spec::{SweepMeta, SweepSpec};

/// Reading and writing for `laneplay report`, which reads what sweeps write.
pub use bars::{NHTSA_CRASHES_PER_MVMT, NHTSA_NEAR_CRASHES_PER_MVMT};
pub use files::{same_path, write_atomic};

/// A sweep output's runs.jsonl or summary.json: a regular file, in UTF-8, of bounded size.
pub fn read_table(path: &Path) -> Result<String, String> {
    files::read_text(path, files::MAX_TABLE_BYTES)
}

/// The most runs one `laneplay sweep` does without `--allow-large`: every run's line is held in
/// memory until the files are written (about 1-3 KB each), and at a second or more per run
/// this is already a day on a small machine. Shard a larger sweep, or say `--allow-large`.
pub const MAX_RUNS: u64 = 100_000;

/// The most runs even with `--allow-large`: beyond it the lines alone would not fit in memory.
pub const MAX_RUNS_ALLOWED: u64 = 100_000_000;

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
    /// Run more than 100 000 runs in this one invocation (up to 100 000 000).
    #[arg(long)]
    allow_large: bool,
    /// Run only this case (repeat for more): its runs are the ones it has in the whole sweep,
    /// seed for seed.
    #[arg(long = "case", value_name = "NAME", conflicts_with_all = ["shard", "shards"])]
    cases: Vec<String>,
    /// Run the sweep as N shards on a scheduler (with --slurm or --emit): shard K goes to
    /// <out>/shards/K, the merged sweep to <out>/results (docs/experiments.md, "On a cluster").
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..=100_000), conflicts_with = "shard")]
    shards: Option<u64>,
    /// Submit the shards as a Slurm job array (sbatch) and the merge as a job after it. Run the
    /// same command again to resubmit only the shards missing or failing their digests.
    #[arg(long, requires = "shards")]
    slurm: bool,
    /// Write the scheduler's files without submitting: slurm (<out>/slurm/*.sbatch) or k8s
    /// (<out>/k8s/jobs.yaml: an Indexed Job of the shards and the merge Job).
    #[arg(long, value_name = "slurm|k8s", requires = "shards", conflicts_with = "slurm")]
    emit: Option<Emit>,
    /// k8s: the container image, with laneplay on PATH.
    #[arg(long, default_value = "laneplay:latest", requires = "emit")]
    image: String,
    /// k8s: the PersistentVolumeClaim that holds the sweep and its outputs, mounted at the
    /// same path in every pod.
    #[arg(long, default_value = "laneplay-data", requires = "emit")]
    claim: String,
}

/// What `--emit` writes.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Emit {
    Slurm,
    K8s,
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
    if let Some(n) = args.shards {
        return match on_cluster(&args, n) {
            Ok(()) => Ok(ExitCode::SUCCESS),
            Err(SweepError::Usage(m)) => Ok(crate::args::usage(m)),
            Err(e) => Err(e.to_string()),
        };
    }
    let options = SweepOptions {
        runs: args.runs,
        jobs: args.jobs.map(|j| j as usize),
        out: args.out,
        keep_logs: args.keep_logs,
        shard: args.shard,
        allow_large: args.allow_large,
        cases: args.cases,
    };
    finish_command(sweep(&args.sweep, &options))
}

/// `--shards N` with `--slurm` or `--emit`: write the scheduler's files, and submit them.
fn on_cluster(args: &SweepArgs, shards: u64) -> Result<(), SweepError> {
    if !args.slurm && args.emit.is_none() {
        return Err(SweepError::Usage(format!(
            "--shards {shards}: say where they run: --slurm (submit with sbatch), --emit slurm or --emit k8s (write the files)"
        )));
    }
    let mut spec = SweepSpec::from_file(&args.sweep)?;
    if let Some(r) = args.runs {
        spec.meta.runs_per_case = r;
    }
    let absolute =
        |p: &Path| std::path::absolute(p).map_err(|e| SweepError::Input(format!("{}: {e}", p.display())));
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("sweep-{}", spec.meta.name)));
    let plan = cluster::Plan {
        laneplay: std::env::current_exe()
            .map_err(|e| SweepError::Input(format!("cannot find the laneplay binary: {e}")))?,
        sweep: absolute(&args.sweep)?,
        name: spec.meta.name.clone(),
        runs: args.runs,
        shards,
        out: absolute(&out)?,
    };
    let results = plan.results().display().to_string();
    match args.emit {
        Some(Emit::K8s) => {
            let dir = plan.out.join("k8s");
            let path = dir.join("jobs.yaml");
            std::fs::create_dir_all(&dir)
                .map_err(|e| SweepError::Input(format!("cannot create {}: {e}", dir.display())))?;
            write_atomic(
                &path,
                cluster::k8s_jobs(&plan, &args.image, &args.claim).as_bytes(),
            )
            .map_err(SweepError::Input)?;
            outln!(
                "k8s: {} (an Indexed Job of {shards} shards, then the merge Job into {results}): kubectl apply -f it",
                path.display()
            );
        }
        Some(Emit::Slurm) => {
            let pending = cluster::pending(&plan, &spec);
            let (array, merge) = cluster::write_slurm(&plan, &pending)?;
            outln!(
                "slurm: {} ({} of {shards} shards to run: {}) and {}:
  jid=$(sbatch --parsable {}) && sbatch --dependency=afterok:$jid --kill-on-invalid-dep=yes {}",
                array.display(),
                pending.len(),
                cluster::array_list(&pending),
                merge.display(),
                array.display(),
                merge.display()
            );
        }
        None => {
            let s = cluster::submit_slurm(&plan, &spec)?;
            match &s.array_job {
                Some(id) => outln!(
                    "slurm: shards {} of {shards} submitted as array job {id}; the merge as job {} after it, into {results}",
                    cluster::array_list(&s.pending),
                    s.merge_job
                ),
                None => outln!(
                    "slurm: all {shards} shards are done; the merge submitted as job {}, into {results}",
                    s.merge_job
                ),
            }
        }
    }
    Ok(())
}

/// Print what a sweep or merge did, or its error: usage errors exit 2.
fn finish_command(result: Result<SweepReport, SweepError>) -> Outcome {
    match result {
        Ok(report) => {
            out!("{report}");
            Ok(ExitCode::SUCCESS)
        }
        Err(SweepError::Usage(m)) => Ok(crate::args::usage(m)),
        Err(e) => Err(e.to_string()),
    }
}

/// `laneplay merge`: join the shards, print the tables.
pub fn execute_merge(args: MergeArgs) -> Outcome {
    finish_command(merge(&args.dirs, &args.out))
}

#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A mistake at a position in the sweep file.
    #[error(transparent)]
    Located(#[from] ScenarioError),
    #[error("{0}")]
    Input(String),
    /// A mistake on the command line that clap cannot see (an output on an input's path, too
    /// many runs asked for with --runs): exit 2.
    #[error("{0}")]
    Usage(String),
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
    /// Allow up to [`MAX_RUNS_ALLOWED`] runs rather than [`MAX_RUNS`].
    pub allow_large: bool,
    /// Only these cases (all when empty), each with its runs of the whole sweep.
    pub cases: Vec<String>,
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

/// Every file a sweep or merge may write in its folder: none may be an input.
const OUTPUT_FILES: [&str; 11] = [
    "runs.jsonl",
    "runs.csv",
    "summary.json",
    "league.csv",
    "plot.png",
    "plot.svg",
    "populations.png",
    "populations.svg",
    SHARD_FILE,
    "logs",
    ".",
];

/// The fuzz entry for sweep files: everything `laneplay sweep` does with `text` (read from
/// `path`, whose folder locates the case scenarios) before the first run: parsing, the cases,
/// their scenarios with `set`, the `[[vary]]` keys at their ends and as drawn for each case's
/// first run, the `[plot]` terms. Never panics, never allocates by a number in the text, never
/// loops by one; scenario files are read only if regular and at most 64 MB. Plugins the
/// scenarios name are loaded (to check their configs), as the sweep does.
pub fn fuzz_read(text: &str, path: &Path) -> Result<(), String> {
    let spec = SweepSpec::from_str(text, path).map_err(|e| e.to_string())?;
    check_size(&spec, None, None, false).map_err(|e| e.to_string())?;
    Ok(())
}

/// The fuzz entry for shard folders: every check `laneplay merge` makes of one shard's
/// shard.json and runs.jsonl, and when the shard is a whole sweep (1 of 1) every file the merge
/// would write, rendered in memory: returned as (name, bytes), so a fuzzer can tell an edit
/// that changed nothing merge uses from a quietly wrong merge. Never panics; work and memory
/// grow with the texts only.
pub fn fuzz_merge(shard_json: &str, runs_jsonl: &str) -> Result<Vec<(String, Vec<u8>)>, String> {
    let checked = shard::check("shard", shard_json, runs_jsonl.as_bytes())?;
    let joined = shard::join(vec![checked])?;
    let outputs = output::render(&joined.file.meta, &joined.runs, &joined.file.sweep_file)?;
    if let Some(e) = outputs.plot_error {
        return Err(e);
    }
    let mut merged = Vec::new();
    shard::interleave(
        &joined,
        &mut [("shard".into(), runs_jsonl.as_bytes())],
        &mut merged,
        "runs.jsonl",
    )?;
    let mut files = vec![("runs.jsonl".to_owned(), merged)];
    files.extend(outputs.files.into_iter().map(|(n, b)| (n.to_owned(), b)));
    Ok(files)
}

/// The runs this invocation does, refused past the limits: `runs` (from --runs) is a usage
/// error, the file's `runs` an error at its key.
fn check_size(
    spec: &SweepSpec,
    runs: Option<u64>,
    shard: Option<Shard>,
    allow_large: bool,
) -> Result<u64, SweepError> {
    let per_case = spec.meta.runs_per_case;
    let cases = spec.cases.len() as u64;
    let total = cases.saturating_mul(per_case);
    let here = shard.map_or(total, |s| shard::runs_of_shard(total, s.k, s.n));
    let limit = if allow_large { MAX_RUNS_ALLOWED } else { MAX_RUNS };
    if here <= limit {
        return Ok(here);
    }
    let what = format!(
        "{cases} case(s) x {per_case} runs = {}{} is more than the {limit} runs one sweep does{}",
        if total == u64::MAX {
            "more than 2^64".into()
        } else {
            total.to_string()
        },
        shard.map_or(String::new(), |s| format!(" ({here} in shard {}/{})", s.k, s.n)),
        if allow_large {
            " even with --allow-large"
        } else {
            ""
        }
    );
    let help = if allow_large {
        "split it with --shard K/N and join the shards with `laneplay merge`".to_owned()
    } else {
        format!(
            "split it with --shard K/N (and `laneplay merge`), or pass --allow-large to run up to {MAX_RUNS_ALLOWED}"
        )
    };
    Err(match runs {
        Some(r) => SweepError::Usage(format!("--runs {r}: {what}\n  help: {help}")),
        None => SweepError::Located(ScenarioError {
            file: spec.file.clone(),
            line: spec.runs_at.0,
            column: spec.runs_at.1,
            message: what,
            help: Some(help),
        }),
    })
}

/// Refuse an output folder whose files would be an input: the sweep file or a case's scenario.
fn check_out(spec: &SweepSpec, sweep_file: &Path, out: &Path) -> Result<(), SweepError> {
    let inputs = std::iter::once(sweep_file).chain(spec.cases.iter().map(|c| c.scenario_path.as_path()));
    for input in inputs {
        for name in OUTPUT_FILES {
            let output = if name == "." {
                out.to_path_buf()
            } else {
                out.join(name)
            };
            let clash = files::same_path(input, &output)
                || (name == "logs" && input.parent().is_some_and(|p| files::same_path(p, &output)));
            if clash {
                return Err(SweepError::Usage(format!(
                    "--out {}: the sweep would write {} over its input {}\n  help: give an output folder that holds no input of the sweep",
                    out.display(),
                    output.display(),
                    input.display()
                )));
            }
        }
    }
    if out.is_file() {
        return Err(SweepError::Usage(format!(
            "--out {}: is a file, not a folder\n  help: give a folder (it is created if missing)",
            out.display()
        )));
    }
    Ok(())
}

/// Run the sweep in `path`.
pub fn sweep(path: &Path, options: &SweepOptions) -> Result<SweepReport, SweepError> {
    let mut spec = SweepSpec::from_file(path)?;
    if !options.cases.is_empty() {
        if options.shard.is_some() {
            return Err(SweepError::Usage(
                "--case with --shard: a shard is of the whole sweep; run the cases without --shard".into(),
            ));
        }
        spec.keep_cases(&options.cases).map_err(SweepError::Usage)?;
    }
    if let Some(r) = options.runs {
        if r == 0 {
            return Err(SweepError::Usage(
                "--runs 0: a case needs at least one run".into(),
            ));
        }
        spec.meta.runs_per_case = r;
    }
    let jobs = options
        .jobs
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 {
        return Err(SweepError::Usage("--jobs 0: give at least one worker".into()));
    }
    let here = check_size(&spec, options.runs, options.shard, options.allow_large)?;
    let out = options.out.clone().unwrap_or_else(|| match options.shard {
        None => PathBuf::from(format!("sweep-{}", spec.meta.name)),
        Some(s) => PathBuf::from(format!("sweep-{}-{}of{}", spec.meta.name, s.k, s.n)),
    });
    check_out(&spec, path, &out)?;
    let cases = spec.cases.len() as u64;
    eprintln!(
        "sweep `{}`: {cases} case(s) x {} runs = {} runs{}, on {jobs} worker thread(s)",
        spec.meta.name,
        spec.meta.runs_per_case,
        cases.saturating_mul(spec.meta.runs_per_case),
        options.shard.map_or(String::new(), |s| format!(
            " ({here} of them in shard {}/{})",
            s.k, s.n
        ))
    );
    let plan = run::plan(spec.cases.len(), spec.meta.runs_per_case, options.shard);
    let logs = options.keep_logs.then(|| out.join("logs"));
    let lines = run::execute(&spec, &plan, jobs, logs.as_deref())?;
    let runs = parse_lines(&spec.meta, &lines)?;
    let outputs = output::render(&spec.meta, &runs, &spec.file).map_err(SweepError::Input)?;
    let runs_jsonl = output::jsonl(&lines);
    drop(lines);
    let shard_json = match options.shard {
        Some(s) => {
            let shard = ShardFile::new(&spec, s, &runs_jsonl, runs.len());
            let json = serde_json::to_string_pretty(&shard)
                .map_err(|e| SweepError::Input(format!("cannot write {SHARD_FILE}: {e}")))?;
            Some((json + "\n").into_bytes())
        }
        None => {
            remove_shard_file(&out)?;
            None
        }
    };
    let mut files: Vec<(&str, &[u8])> = vec![("runs.jsonl", &runs_jsonl)];
    files.extend(outputs.files.iter().map(|(n, b)| (*n, b.as_slice())));
    // Last, so a shard whose writing was cut short has runs that disagree with its shard.json
    // (or none), and `merge` refuses it.
    if let Some(json) = &shard_json {
        files.push((SHARD_FILE, json));
    }
    output::write(&out, &files).map_err(SweepError::Input)?;
    finish(out, files.iter().map(|(n, _)| *n), runs.len(), &outputs)
}

/// A shard.json left from an earlier sharded run in `out` would make the folder look like a
/// shard to `merge`.
fn remove_shard_file(out: &Path) -> Result<(), SweepError> {
    match std::fs::remove_file(out.join(SHARD_FILE)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(SweepError::Input(format!(
            "cannot remove the old {}: {e}",
            out.join(SHARD_FILE).display()
        ))),
        _ => Ok(()),
    }
}

/// `lines` (runs.jsonl lines in (case, run) order) parsed for the aggregates.
fn parse_lines(meta: &SweepMeta, lines: &[String]) -> Result<Vec<aggregate::Run>, SweepError> {
    lines
        .iter()
        .enumerate()
        .map(|(i, l)| aggregate::parse_line(meta, l, &format!("run {i}")))
        .collect::<Result<Vec<_>, _>>()
        .map_err(SweepError::Input)
}

/// The report of a sweep or merge that wrote the files `names` to `out`.
fn finish<'a>(
    out: PathBuf,
    names: impl Iterator<Item = &'a str>,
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
        files: names.map(str::to_owned).collect(),
        out,
        runs,
        tables: output::tables(outputs),
    })
}

/// A shard folder's shard.json and runs.jsonl, read within bounds and checked as `merge`
/// checks them before it joins a shard (`cluster` asks the same to know a shard is done).
fn read_shard(d: &Path) -> Result<shard::Checked, SweepError> {
    let label = d.display().to_string();
    let p = d.join(SHARD_FILE);
    let shard_json = files::read_text(&p, files::MAX_TOML_BYTES).map_err(|e| {
        SweepError::Input(format!(
            "{label} is not a shard output: {}: {e}\n  help: shards are written by `laneplay sweep FILE --shard K/N`",
            p.display()
        ))
    })?;
    let runs_jsonl = open_runs(d, 1 << 20)?;
    let checked = shard::check(&label, &shard_json, runs_jsonl).map_err(SweepError::Input)?;
    if checked.bytes > files::MAX_TABLE_BYTES {
        return Err(SweepError::Input(format!(
            "{}: it grew past the {} bytes read at most while it was read",
            d.join("runs.jsonl").display(),
            files::MAX_TABLE_BYTES
        )));
    }
    Ok(checked)
}

/// A shard folder's runs.jsonl, opened to be streamed through a buffer of `buffer` bytes (a
/// regular file, within bounds).
fn open_runs(
    d: &Path,
    buffer: usize,
) -> Result<std::io::BufReader<std::io::Take<std::fs::File>>, SweepError> {
    let p = d.join("runs.jsonl");
    laneplay::files::open_bounded(&p, files::MAX_TABLE_BYTES)
        .map(|f| std::io::BufReader::with_capacity(buffer, f))
        .map_err(|e| SweepError::Input(format!("{}: {e}", p.display())))
}

/// Merge shard outputs into the files of the whole sweep.
pub fn merge(dirs: &[PathBuf], out: &Path) -> Result<SweepReport, SweepError> {
    if dirs.is_empty() {
        return Err(SweepError::Usage("give the shard folders to merge".into()));
    }
    for d in dirs {
        if files::same_path(d, out) {
            return Err(SweepError::Usage(format!(
                "--out {} is one of the shard folders: the merge would write over its input\n  help: merge into a new folder",
                out.display()
            )));
        }
    }
    if out.is_file() {
        return Err(SweepError::Usage(format!(
            "--out {}: is a file, not a folder\n  help: give a folder (it is created if missing)",
            out.display()
        )));
    }
    // Every shard is open at once for the second pass, with a small buffer each (1 000 shards
    // are 64 MB of buffers): known before any work.
    laneplay::files::allow_open_files(dirs.len() as u64)
        .map_err(|e| SweepError::Input(format!("cannot merge {} shards: {e}", dirs.len())))?;
    // Two passes over each shard's runs.jsonl: checked and parsed (only the parsed runs are
    // kept), then streamed into the merged runs.jsonl, so memory grows with the runs' numbers
    // and never with the text (docs/performance.md, "Scale on paper").
    // The first pass reads the shards in parallel (each is read by one thread); the first
    // error in the order given is the one reported, whichever thread found it first.
    use rayon::prelude::*;
    let read: Vec<_> = dirs.par_iter().map(|d| read_shard(d)).collect();
    let checked = read.into_iter().collect::<Result<Vec<_>, _>>()?;
    let joined = shard::join(checked).map_err(SweepError::Input)?;
    let outputs = output::render(&joined.file.meta, &joined.runs, &joined.file.sweep_file)
        .map_err(SweepError::Input)?;
    let mut sources = Vec::new();
    for d in dirs {
        sources.push((d.display().to_string(), open_runs(d, 64 << 10)?));
    }
    remove_shard_file(out)?;
    let created = !out.exists();
    std::fs::create_dir_all(out)
        .map_err(|e| SweepError::Input(format!("cannot create {}: {e}", out.display())))?;
    let runs_jsonl = out.join("runs.jsonl");
    let label = runs_jsonl.display().to_string();
    if let Err(e) = files::write_atomic_stream(&runs_jsonl, |w| {
        shard::interleave(&joined, &mut sources, w, &label)
    }) {
        // A folder this merge made stays only with the merge in it (removing fails unless empty).
        if created {
            let _ = std::fs::remove_dir(out);
        }
        return Err(SweepError::Input(e));
    }
    let files: Vec<(&str, &[u8])> = outputs.files.iter().map(|(n, b)| (*n, b.as_slice())).collect();
    output::write(out, &files).map_err(SweepError::Input)?;
    let names = std::iter::once("runs.jsonl").chain(files.iter().map(|(n, _)| *n));
    finish(out.to_path_buf(), names, joined.runs.len(), &outputs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Texts a fuzzer finds first: none may panic, hang or allocate by its numbers.
    #[test]
    fn fuzz_entries_refuse_hostile_text_quickly() {
        let path = Path::new("/nonexistent/fuzz.toml");
        for text in [
            "",
            "runs = 9223372036854775807\n[[case]]\nname = \"a\"\nscenario = \"/dev/zero\"\n",
            "[[case]]\nname = \"a\"\nscenario = \"/proc/self/fd/0\"\n",
            "[[case]]\nname = \"a\"\nscenario = \"/\"\n",
            "seed = -1\n",
            "runs = 0\n",
            "[[vary]]\nkey = \"a\"\nchoice = []\n",
            "[[vary]]\nkey = \"\\\"\"\nuniform = [1e308, -1e308]\n",
            "[plot]\nx = \" - \"\ny = \"\"\n",
            "name = \"../x\"\n",
        ] {
            assert!(fuzz_read(text, path).is_err(), "{text}");
        }
        let mut x: u64 = 1;
        for _ in 0..300 {
            let bytes: Vec<u8> = (0..64)
                .map(|_| {
                    x = x
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    b"[]=\"\n.abc1 {},#"[(x >> 60) as usize % 15]
                })
                .collect();
            let text = String::from_utf8_lossy(&bytes);
            let _ = fuzz_read(&text, path);
            let _ = fuzz_merge(&text, &text);
        }
        let huge = r#"{"format": 2, "sweep": "s", "sweep_file": "s.toml", "sweep_sha256": "", "inputs_sha256": "",
            "engine_version": "0", "shard": 1, "shards": 18446744073709551615, "total_runs": 1000000000000000000,
            "runs_in_shard": 0, "runs_sha256": "", "sha256": "",
            "meta": {"name": "s", "description": "", "seed": 0, "runs_per_case": 1000000000000000000,
                     "cases": ["a"], "seed_cases": [0], "vary": [], "plot": null}}"#;
        let err = fuzz_merge(huge, "").unwrap_err();
        assert!(err.contains("holds 0 of shard 1's 1 runs"), "{err}");
        let err = fuzz_merge(
            &huge.replace("\"shards\": 18446744073709551615", "\"shards\": 1"),
            "",
        )
        .unwrap_err();
        assert!(
            err.contains("missing case `a` run 0, case `a` run 1, case `a` run 2"),
            "{err}"
        );
        for bad in ["{}", "[]", "{\"format\": 2}", "{\"format\": \"2\"}", "null"] {
            assert!(fuzz_merge(bad, "").is_err(), "{bad}");
        }
    }
}
