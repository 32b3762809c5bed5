//! `laneplay inspect`: a log's metadata, attachments, topics and counts, from its summary alone
//! (checked against its CRC); with `--verify`, every byte of the file checked instead.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;

use crate::args::Outcome;

#[derive(Args)]
pub struct InspectArgs {
    log: PathBuf,
    /// Check the whole file instead: every record's framing, every chunk (decompressed, against
    /// its CRC), the data-section, summary and attachment CRCs, and the statistics and indexes
    /// against the messages present. Prints "OK: ..." (exit 0) or each problem and where it is
    /// (exit 1).
    #[arg(long)]
    verify: bool,
}

pub fn execute(args: InspectArgs) -> Outcome {
    if args.verify {
        let v = laneplay::log::inspect::verify(&args.log).map_err(|e| e.to_string())?;
        if v.ok() {
            out!("{}", v.render());
            return Ok(ExitCode::SUCCESS);
        }
        let help = if v.cut && v.problems.len() == 1 {
            format!(
                "`laneplay recover {}` turns a log whose writing was cut short back into a log",
                args.log.display()
            )
        } else {
            "a damaged log cannot be repaired (`laneplay recover` only finishes a log whose writing was cut short); run the scenario again to make it anew".into()
        };
        return Err(format!("{}  help: {help}", v.render()));
    }
    let overview = laneplay::log::inspect::overview(&args.log).map_err(|e| e.to_string())?;
    out!("{}", overview.render());
    Ok(ExitCode::SUCCESS)
}
