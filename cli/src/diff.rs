//! `laneplay diff A B`: where two logs part ways, and how many messages differ per topic.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use crate::args::{Outcome, tolerance};

#[derive(Args)]
pub struct DiffArgs {
    a: PathBuf,
    b: PathBuf,
    /// Float fields within this absolute difference count as equal. Default: exact.
    #[arg(long, default_value_t = 0.0, value_parser = tolerance)]
    tolerance: f64,
}

pub fn execute(args: DiffArgs) -> Outcome {
    let report =
        laneplay::log::diff::diff_files(&args.a, &args.b, args.tolerance).map_err(|e| e.to_string())?;
    out!(
        "{}",
        report.render(&args.a.display().to_string(), &args.b.display().to_string())
    );
    Ok(if report.agrees() {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    })
}
