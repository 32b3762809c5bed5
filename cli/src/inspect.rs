//! `laneplay inspect`: a log's metadata, attachments, topics and counts, from its summary alone.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use crate::args::Outcome;

#[derive(Args)]
pub struct InspectArgs {
    log: PathBuf,
}

pub fn execute(args: InspectArgs) -> Outcome {
    let overview = laneplay::log::inspect::overview(&args.log).map_err(|e| e.to_string())?;
    out!("{}", overview.render());
    Ok(ExitCode::SUCCESS)
}
