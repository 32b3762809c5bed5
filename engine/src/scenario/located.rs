//! Errors that say where: a mistake in a scenario (or sweep) file is reported at
//! `FILE:LINE:COLUMN` with what is wrong and what to do. Columns count characters, not bytes,
//! as editors (and toml's own messages) do. Also the reading of a TOML file itself, which may
//! fail before there is any text to point into.

use std::ops::Range;
use std::path::Path;

use toml::Spanned;

use super::limits::Limit;
use super::raw::Speed;
use super::types::SourceSpan;
use super::units::{SPEED_UNITS_HELP, num, parse_speed};

/// A mistake in a scenario file. `line`/`column` are 1-based and point at the offending value
/// (or at the table, for a missing key or an overlap). They are 0 only when there is no
/// position to give (the file could not be read); Display then leaves them out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}{message}{}", location(file, *line, *column), help_line(help))]
pub struct ScenarioError {
    pub file: String,
    pub line: usize,
    pub column: usize,
    pub message: String,
    pub help: Option<String>,
}

fn location(file: &str, line: usize, column: usize) -> String {
    if line == 0 {
        format!("{file}: ")
    } else {
        format!("{file}:{line}:{column}: ")
    }
}

fn help_line(help: &Option<String>) -> String {
    help.as_ref()
        .map(|h| format!("\n  help: {h}"))
        .unwrap_or_default()
}

impl ScenarioError {
    /// Replaces the file label, for callers whose text has no path (e.g. "<embedded demo>").
    pub fn with_file(mut self, file: impl Into<String>) -> Self {
        self.file = file.into();
        self
    }
}

/// 1-based (line, column) of a byte offset; the column counts characters. Offsets past the
/// end or inside a multi-byte character are clamped rather than panicking, because spans come
/// from another crate.
pub fn line_col(text: &str, byte_offset: usize) -> (usize, usize) {
    let mut offset = byte_offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line = before.matches('\n').count() + 1;
    let column = before[line_start..].chars().count() + 1;
    (line, column)
}

/// The largest scenario or sweep file read: far above any real one (a scenario of thousands of
/// vehicles is a few MB), far below what would exhaust memory.
pub const MAX_TOML_BYTES: u64 = 64 << 20;

/// The text of a TOML file (a scenario or a sweep: `what`), or an error that says why it cannot
/// be read, and for text that is not UTF-8, where.
pub fn read_toml_file(path: &Path, what: &str) -> Result<String, ScenarioError> {
    let file = path.display().to_string();
    // A regular file of a bounded size: /dev/zero or a FIFO would never end or block.
    let bytes = crate::files::read_bytes(path, MAX_TOML_BYTES).map_err(|e| ScenarioError {
        file: file.clone(),
        line: 0,
        column: 0,
        message: format!("cannot read {what} file: {e}"),
        help: Some("check the path and that the file is readable".to_owned()),
    })?;
    String::from_utf8(bytes).map_err(|e| {
        let valid = e.utf8_error().valid_up_to();
        // Only the valid prefix can be measured in characters.
        let prefix = String::from_utf8_lossy(&e.as_bytes()[..valid]);
        let (line, column) = line_col(&prefix, valid);
        ScenarioError {
            file,
            line,
            column,
            message: "the file is not valid UTF-8".to_owned(),
            help: Some("TOML files must be UTF-8; re-save the file with that encoding".into()),
        }
    })
}

/// A scenario's text, its name for messages, and where each line starts: what every located
/// error needs.
pub(super) struct Ctx<'a> {
    pub(super) text: &'a str,
    pub(super) file: String,
    /// The text of the scenario's OpenDRIVE file when it is given rather than read (a replay
    /// takes it from the log).
    pub(super) road: Option<&'a str>,
    /// Byte offset of the start of every line, so the position of each of thousands of
    /// vehicles is a binary search, not a scan from the top of the file.
    pub(super) line_starts: Vec<usize>,
}

pub(super) fn line_starts(text: &str) -> Vec<usize> {
    std::iter::once(0)
        .chain(text.match_indices('\n').map(|(i, _)| i + 1))
        .collect()
}

pub(super) type Result<T, E = ScenarioError> = std::result::Result<T, E>;

impl Ctx<'_> {
    pub(super) fn err(
        &self,
        span: Range<usize>,
        message: impl Into<String>,
        help: Option<String>,
    ) -> ScenarioError {
        let (line, column) = line_col(self.text, span.start);
        ScenarioError {
            file: self.file.clone(),
            line,
            column,
            message: message.into(),
            help,
        }
    }

    pub(super) fn source_span(&self, span: Range<usize>) -> SourceSpan {
        let mut offset = span.start.min(self.text.len());
        while !self.text.is_char_boundary(offset) {
            offset -= 1;
        }
        let line = self.line_starts.partition_point(|&s| s <= offset);
        let start = self.line_starts[line - 1];
        let column = self.text[start..offset].chars().count() + 1;
        SourceSpan { line, column }
    }

    pub(super) fn toml_error(&self, e: &toml::de::Error) -> ScenarioError {
        let message = plain_toml_message(e.message());
        let help = if message.starts_with("unknown field") {
            Some("remove the key or correct its spelling".to_owned())
        } else if let Some(rest) = message.strip_prefix("missing field ") {
            Some(format!("add {} to this table", rest.trim()))
        } else if message.starts_with("invalid type") {
            Some("numbers are written without quotes; only speeds may be strings (\"100 km/h\")".to_owned())
        } else if message.starts_with("string values must be quoted") {
            Some(
                "quote text, e.g. plugin = \"idm\"; durations are plain numbers in s, lengths in m"
                    .to_owned(),
            )
        } else if message.starts_with("duplicate key") {
            Some("each key may appear once per table".to_owned())
        } else {
            None
        };
        self.err(e.span().unwrap_or(0..0), message, help)
    }

    pub(super) fn finite(&self, v: &Spanned<f64>, what: &str) -> Result<f64> {
        let x = *v.get_ref();
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(
                v.span(),
                format!("{what} must be a finite number, not {}", num(x)),
                Some("TOML accepts nan and inf, but a scenario needs an actual value".to_owned()),
            ))
        }
    }

    pub(super) fn positive(&self, v: &Spanned<f64>, what: &str, help: &str) -> Result<f64> {
        let x = self.finite(v, what)?;
        if x > 0.0 {
            Ok(x)
        } else {
            Err(self.err(
                v.span(),
                format!("{what} must be greater than 0, not {}", num(x)),
                Some(help.to_owned()),
            ))
        }
    }

    /// `x` (what `what` names, written at `span`) if it is within laneplay's range for it.
    pub(super) fn within(&self, span: Range<usize>, x: f64, limit: &Limit, what: &str) -> Result<f64> {
        if limit.contains(x) {
            return Ok(x);
        }
        let unit = |v: f64| {
            if limit.unit.is_empty() {
                num(v)
            } else {
                format!("{} {}", num(v), limit.unit)
            }
        };
        Err(self.err(
            span,
            format!(
                "{what} = {} is outside the range laneplay takes for it, {} to {}",
                unit(x),
                unit(limit.min),
                unit(limit.max)
            ),
            Some(format!(
                "{}; docs/scenarios.md, \"Limits\", gives every range",
                limit.why
            )),
        ))
    }

    pub(super) fn speed(&self, v: &Spanned<Speed>, what: &str) -> Result<f64> {
        let mps = match v.get_ref() {
            Speed::Number(x) => *x,
            Speed::Text(s) => parse_speed(s).map_err(|message| {
                self.err(
                    v.span(),
                    format!("{what}: {message}"),
                    Some(SPEED_UNITS_HELP.to_owned()),
                )
            })?,
        };
        if !mps.is_finite() {
            return Err(self.err(
                v.span(),
                format!("{what} must be a finite number, not {}", num(mps)),
                Some("TOML accepts nan and inf, but a scenario needs an actual value".to_owned()),
            ));
        }
        if mps < 0.0 {
            return Err(self.err(
                v.span(),
                format!("{what} must not be negative, not {} m/s", num(mps)),
                Some("vehicles drive in the +x direction; give a speed of 0 or more".to_owned()),
            ));
        }
        self.within(v.span(), mps, &super::limits::SPEED, what)
    }

    pub(super) fn lane(&self, v: &Spanned<i64>, who: &str, lanes: u32) -> Result<u32> {
        let lane = *v.get_ref();
        match u32::try_from(lane) {
            Ok(l) if (1..=lanes).contains(&l) => Ok(l),
            _ => Err(self.err(
                v.span(),
                format!("{who}: lane {lane} is out of range: the road has lanes 1..={lanes} (1 = leftmost)"),
                Some(format!(
                    "use a lane from 1 to {lanes}, or add lanes with `lanes` in [road]"
                )),
            )),
        }
    }
}

/// Rewrites serde's Rust type names, which mean nothing to someone writing TOML.
fn plain_toml_message(message: &str) -> String {
    let mut m = message.trim().replace('\n', "; ");
    for (rust, plain) in [
        ("expected i64", "expected an integer"),
        ("expected u64", "expected an integer"),
        ("expected u32", "expected an integer"),
        ("expected f64", "expected a number"),
    ] {
        m = m.replace(rust, plain);
    }
    m
}
