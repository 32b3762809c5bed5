//! `laneplay recover`: turn a log its process could not finish (`NAME.mcap.partial` after a
//! crash, SIGKILL or power loss) back into an indexed log, up to its last complete chunk.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use crate::args::Outcome;

#[derive(Args)]
pub struct RecoverArgs {
    /// The unfinished log (e.g. laneplay.mcap.partial).
    file: PathBuf,
    /// Where to write the recovered log. Default: the name without `.partial`, or
    /// NAME.recovered.mcap.
    #[arg(short, long)]
    out: Option<PathBuf>,
}

pub fn execute(args: RecoverArgs) -> Outcome {
    let out = args.out.unwrap_or_else(|| {
        let name = args.file.to_string_lossy();
        match name.strip_suffix(".partial") {
            Some(stem) => PathBuf::from(stem),
            None => PathBuf::from(format!("{}.recovered.mcap", name.trim_end_matches(".mcap"))),
        }
    });
    // Never replaced: it may be the input itself, or a log recovered before.
    if out.exists() {
        return Ok(crate::args::usage(format!(
            "{} exists already{}\n  help: give another name with -o, or remove it",
            out.display(),
            if laneplay::files::same_file(&out, &args.file) {
                " (it is the file to recover)"
            } else {
                ""
            }
        )));
    }
    let saved = laneplay::log::recover::recover(&args.file, &out).map_err(|e| e.to_string())?;
    outln!(
        "recovered {} messages up to t = {:.3} s into {}",
        saved.messages,
        saved.last_log_time_ns as f64 * 1e-9,
        out.display()
    );
    match (&saved.cut, &saved.outcome) {
        (Some(cut), _) => outln!("the rest is lost: {cut}"),
        (None, Some(o)) => outln!("the file was a finished log (outcome {o}); nothing was lost"),
        (None, None) => outln!("the file was whole"),
    }
    Ok(ExitCode::SUCCESS)
}
