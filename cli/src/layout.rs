//! `laneplay layout`: the Foxglove layout that fits a run (engine `log::layout`), for a
//! scenario or a log (its scenario attachment), on stdout or to a file; import it in Foxglove
//! with Layouts > Import from file, for a log or a live view.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::Args;
use laneplay::log::{layout, read};
use laneplay::scenario::Scenario;

use crate::args::Outcome;

#[derive(Args)]
pub struct LayoutArgs {
    /// A scenario (TOML) or a log (.mcap, its scenario attachment). Default: the bundled demo.
    input: Option<PathBuf>,
    /// Write the layout here instead of to standard output.
    #[arg(short, long, value_name = "FILE")]
    out: Option<PathBuf>,
}

pub fn execute(args: LayoutArgs) -> Outcome {
    let scenario = match &args.input {
        None => Scenario::from_str(laneplay::DEMO_SCENARIO, None)
            .map_err(|e| e.with_file("<bundled demo.toml>").to_string())?,
        Some(path) if path.extension().is_some_and(|e| e == "mcap") => {
            let summary = read::summary(path).map_err(|e| e.to_string())?;
            let Some((name, bytes)) = summary.scenario_attachment() else {
                return Err(format!(
                    "{} has no scenario attachment\n  help: give the scenario file instead",
                    path.display()
                ));
            };
            let text = String::from_utf8_lossy(bytes);
            // The road of a run on an OpenDRIVE file is in the log too.
            let road = summary
                .road_attachment()
                .map(|(_, b)| String::from_utf8_lossy(b).into_owned());
            Scenario::from_str_with_road(&text, None, road.as_deref()).map_err(|e| {
                e.with_file(format!("{} (attachment {name})", path.display()))
                    .to_string()
            })?
        }
        Some(path) => Scenario::from_file(path).map_err(|e| e.to_string())?,
    };
    let text = layout::to_text(&layout::for_scenario(&scenario));
    match &args.out {
        None => out!("{text}"),
        Some(path) => laneplay::files::write_atomic(path, text.as_bytes())
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?,
    }
    Ok(ExitCode::SUCCESS)
}
