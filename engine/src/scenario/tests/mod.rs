//! The scenario module's tests: valid files get the documented values and defaults
//! (`valid`), every mistake gets its message at its position (`errors`).

mod errors;
mod valid;

use super::units::parse_speed;
use super::*;
use crate::world::vehicle::VehicleParams;

pub(super) const KMH: f64 = 1.0 / 3.6;

pub(super) fn parse(text: &str) -> Scenario {
    match Scenario::from_str(text, None) {
        Ok(s) => s,
        Err(e) => panic!("expected the scenario to parse, got:\n{e}"),
    }
}

pub(super) fn parse_err(text: &str) -> ScenarioError {
    match Scenario::from_str(text, None) {
        Ok(_) => panic!("expected an error for:\n{text}"),
        Err(e) => e,
    }
}

/// 1-based position of the first occurrence of `needle`, to state where an error must
/// point without counting columns by hand (`line_col` itself is checked by hand below).
pub(super) fn pos(text: &str, needle: &str) -> (usize, usize) {
    let offset = text
        .find(needle)
        .unwrap_or_else(|| panic!("{needle:?} not in text"));
    line_col(text, offset)
}

#[track_caller]
pub(super) fn check(e: &ScenarioError, at: (usize, usize), message: &str, help: Option<&str>) {
    assert_eq!(e.file, "<scenario>", "{e}");
    assert_eq!((e.line, e.column), at, "position of: {e}");
    assert!(
        e.message.contains(message),
        "message {:?} lacks {message:?}",
        e.message
    );
    match (help, &e.help) {
        (None, None) => {}
        (Some(want), Some(got)) => assert!(got.contains(want), "help {got:?} lacks {want:?}"),
        (want, got) => panic!("help: wanted {want:?}, got {got:?}"),
    }
}

/// A valid scenario around one [[vehicle]] table whose body is `vehicle`.
pub(super) fn with_vehicle(vehicle: &str) -> String {
    format!("[road]\nlanes = 3\nlength = 1000.0\n\n[[vehicle]]\n{vehicle}\n")
}

pub(super) const V1: &str = "id = \"v1\"\nlane = 2\nx = 100.0\nspeed = 20.0\nplugin = \"idm\"";
