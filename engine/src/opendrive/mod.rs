//! OpenDRIVE in: an `.xodr` file (ASAM OpenDRIVE 1.4 to 1.8, as road tools write them) read
//! into a `road::Network`. roxmltree parses the XML (every node keeps its byte range, so a
//! mistake is reported at its line and column); `elements`, `plan_view` and `lanes` turn each
//! element into the road model, and `check` holds the network to what a vehicle can drive: pieces that meet, widths
//! that are not negative, links that lead somewhere.
//!
//! What is read and what is left out (with the reason a user is told) is docs/roads.md, "What
//! is read"; `Read::notices` carries the features a file used that were ignored.
//!
//! ```no_run
//! let read = laneplay::opendrive::read_file("roads/x.xodr".as_ref()).unwrap();
//! println!("{} roads", read.network.roads.len());
//! ```

mod check;
mod elements;
mod lanes;
mod plan_view;

use std::path::Path;

use crate::road::Network;

/// The largest file read (bytes). A motorway network of a whole region is a few MB; the
/// bound keeps a wrong path (a 1 GB log, a device) from being parsed.
pub const MAX_BYTES: u64 = 64 << 20;

/// The most XML nodes parsed: a 64 MB file of OpenDRIVE holds well under this.
pub const MAX_NODES: u32 = 4_000_000;

/// A mistake in an OpenDRIVE file, where it is: `file:line:column`, the element, what is
/// wrong and what to do. `line` is 0 when there is no position (the file could not be read).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{}{message}{}", location(file, *line, *column), element_label(element), help_line(help))]
pub struct OpenDriveError {
    pub file: String,
    pub line: u32,
    pub column: u32,
    /// The element the mistake is in (`<road id="3">`), empty when it is the file itself.
    pub element: String,
    pub message: String,
    pub help: Option<String>,
}

fn location(file: &str, line: u32, column: u32) -> String {
    if line == 0 {
        format!("{file}: ")
    } else {
        format!("{file}:{line}:{column}: ")
    }
}

fn element_label(element: &str) -> String {
    if element.is_empty() {
        String::new()
    } else {
        format!("{element}: ")
    }
}

fn help_line(help: &Option<String>) -> String {
    help.as_ref()
        .map(|h| format!("\n  help: {h}"))
        .unwrap_or_default()
}

/// A feature of the file that was read past: what, where it first appears, how often, why.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    pub element: String,
    pub line: u32,
    pub count: usize,
    pub reason: String,
}

impl std::fmt::Display for Notice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let times = if self.count > 1 {
            format!(" ({} times)", self.count)
        } else {
            String::new()
        };
        write!(
            f,
            "line {}: <{}>{times} ignored: {}",
            self.line, self.element, self.reason
        )
    }
}

/// A file read: the network, and what was ignored on the way.
#[derive(Debug, Clone)]
pub struct Read {
    pub network: Network,
    /// OpenDRIVE's version as the header gives it (1, minor).
    pub version: (u32, u32),
    pub notices: Vec<Notice>,
}

/// Reads the OpenDRIVE file at `path` (at most [`MAX_BYTES`]).
pub fn read_file(path: &Path) -> Result<Read, OpenDriveError> {
    let file = path.display().to_string();
    let text = crate::files::read_text(path, MAX_BYTES).map_err(|why| OpenDriveError {
        file: file.clone(),
        line: 0,
        column: 0,
        element: String::new(),
        message: format!("cannot read the OpenDRIVE file: {why}"),
        help: Some("give the path of an .xodr file".into()),
    })?;
    read_str(&text, &file)
}

/// Reads OpenDRIVE from `text`; `file` names it in errors.
pub fn read_str(text: &str, file: &str) -> Result<Read, OpenDriveError> {
    if text.len() as u64 > MAX_BYTES {
        return Err(OpenDriveError {
            file: file.into(),
            line: 0,
            column: 0,
            element: String::new(),
            message: format!(
                "the text is {} bytes, more than the {MAX_BYTES} read at most",
                text.len()
            ),
            help: None,
        });
    }
    let options = roxmltree::ParsingOptions {
        allow_dtd: false,
        nodes_limit: MAX_NODES,
        ..roxmltree::ParsingOptions::default()
    };
    let doc = roxmltree::Document::parse_with_options(text, options).map_err(|e| {
        let pos = e.pos();
        OpenDriveError {
            file: file.into(),
            line: pos.row,
            column: pos.col,
            element: String::new(),
            message: format!("this is not well-formed XML: {e}"),
            help: Some(
                "an OpenDRIVE file is XML with <OpenDRIVE> at its root; a file cut short ends \
                 inside an element"
                    .into(),
            ),
        }
    })?;
    let mut reader = elements::Reader::new(&doc, file);
    let (network, version) = reader.network()?;
    check::network(&reader, &network)?;
    Ok(Read {
        network,
        version,
        notices: reader.into_notices(),
    })
}

#[cfg(test)]
mod tests;
