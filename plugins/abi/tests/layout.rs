//! The header is the contract and src/ffi.rs is a hand-written copy of it, so this test proves
//! they agree: it builds tests/layout.c with the system C compiler, runs it, and compares every
//! size, offset, field type and constant with what Rust sees. It also compiles the header alone
//! under strict C99/C11 and C++17, since plugin authors include it with their own flags.

mod common;

use std::collections::BTreeMap;
use std::ffi::c_char;
use std::mem::{offset_of, size_of};
use std::process::Command;

use common::{Scratch, c_compiler, crate_dir, cxx_compiler, include_dir, run};
use laneplay_abi::ffi::*;

/// The C type category of a field, spelled as tests/layout.c's `KIND` prints it.
trait Kind {
    fn kind() -> String;
}

macro_rules! kind {
    ($($t:ty => $k:literal),* $(,)?) => {
        $(impl Kind for $t { fn kind() -> String { $k.to_string() } })*
    };
}

kind! {
    i32 => "i32",
    u32 => "u32",
    u64 => "u64",
    f64 => "f64",
    *mut c_char => "*mut char",
    *const c_char => "*const char",
    *const LpObservation => "*const lp_observation",
    *mut LpDecision => "*mut lp_decision",
    // The signatures behind these names are written out in layout.c; keep them in step with
    // LpCreateFn/LpDecideFn/LpDestroyFn.
    Option<LpCreateFn> => "create_fn",
    Option<LpDecideFn> => "decide_fn",
    Option<LpDestroyFn> => "destroy_fn",
    Option<LpEmitTraceFn> => "emit_trace_fn",
    Option<LpVehicleNameFn> => "vehicle_name_fn",
    Option<LpWarnFn> => "warn_fn",
    *mut std::ffi::c_void => "*mut void",
    *const u8 => "*const u8",
}

impl<const N: usize> Kind for [LpNeighbor; N] {
    fn kind() -> String {
        format!("lp_neighbor[{N}]")
    }
}

fn field_size<S, F>(_: fn(&S) -> &F) -> usize {
    size_of::<F>()
}

fn field_kind<S, F: Kind>(_: fn(&S) -> &F) -> String {
    F::kind()
}

/// The lines layout.c should print for one struct, computed from the Rust mirror.
macro_rules! layout {
    ($facts:ident, $ty:ty, $c_name:literal, [$($field:ident),* $(,)?]) => {
        $facts.push(format!("size {} {}", $c_name, size_of::<$ty>()));
        $(
            $facts.push(format!(
                "field {} {} {} {} {}",
                $c_name,
                stringify!($field),
                offset_of!($ty, $field),
                field_size(|s: &$ty| &s.$field),
                field_kind(|s: &$ty| &s.$field),
            ));
        )*
    };
}

fn rust_facts() -> Vec<String> {
    let mut facts = vec![format!("typedef lp_status {}", LpStatus::kind())];
    layout!(facts, LpErrorBuf, "lp_error_buf", [message, capacity, _pad]);
    layout!(
        facts,
        LpCreateInfo,
        "lp_create_info",
        [
            struct_size,
            lane_count,
            config_json,
            config_len,
            seed,
            decision_period_s,
            lane_width_m,
            physics_dt_s,
        ]
    );
    layout!(
        facts,
        LpNeighbor,
        "lp_neighbor",
        [
            flags, lane, vehicle_id, gap_m, rel_x_m, rel_y_m, speed_mps, accel_mps2, length_m, width_m,
        ]
    );
    layout!(
        facts,
        LpObservation,
        "lp_observation",
        [
            struct_size,
            flags,
            vehicle_id,
            lane,
            target_lane,
            lane_count,
            _pad,
            t_s,
            x_m,
            y_m,
            heading_rad,
            speed_mps,
            lateral_speed_mps,
            yaw_rate_radps,
            accel_mps2,
            length_m,
            width_m,
            disposition_q,
            desired_speed_mps,
            lane_width_m,
            lane_center_y_m,
            visibility_m,
            neighbors,
            merging,
            road_flags,
            demanded_change,
            s_m,
            t_m,
            lane_end_m,
            demanded_change_m,
            left_lane_m,
            right_lane_m,
            curvature_1pm,
            curvature_preview_1pm,
            preview_m,
        ]
    );
    layout!(
        facts,
        LpDecision,
        "lp_decision",
        [
            struct_size,
            target_lane,
            vehicle_id,
            long_mode,
            _pad,
            long_value,
            lane_change_duration_s,
            flags,
            _pad2,
        ]
    );
    layout!(
        facts,
        LpBatchIn,
        "lp_batch_in",
        [
            struct_size,
            count,
            step,
            t_s,
            observations,
            observation_stride,
            _pad,
            flags,
            _pad2,
        ]
    );
    layout!(
        facts,
        LpBatchOut,
        "lp_batch_out",
        [
            struct_size,
            count,
            decisions,
            decision_stride,
            _pad,
            host_ctx,
            emit_trace,
            vehicle_name,
            warn,
        ]
    );
    layout!(
        facts,
        LpPluginV1,
        "lp_plugin_v1",
        [
            struct_size,
            abi_major,
            abi_minor,
            _pad,
            plugin_id,
            plugin_version,
            description,
            create,
            decide,
            destroy,
            trace_topic,
            trace_schema_name,
            trace_schema_encoding,
            trace_message_encoding,
            trace_schema_data,
            trace_schema_len,
        ]
    );

    let constants: [(&str, i64); 37] = [
        ("LP_ABI_MAJOR", LP_ABI_MAJOR.into()),
        ("LP_ABI_MINOR", LP_ABI_MINOR.into()),
        ("LP_CREATE_INFO_V1_0_SIZE", LP_CREATE_INFO_V1_0_SIZE as i64),
        ("LP_OBSERVATION_V1_0_SIZE", LP_OBSERVATION_V1_0_SIZE as i64),
        ("LP_DECISION_V1_0_SIZE", LP_DECISION_V1_0_SIZE as i64),
        ("LP_BATCH_IN_V1_0_SIZE", LP_BATCH_IN_V1_0_SIZE as i64),
        ("LP_BATCH_OUT_V1_0_SIZE", LP_BATCH_OUT_V1_0_SIZE as i64),
        ("LP_PLUGIN_V1_0_SIZE", LP_PLUGIN_V1_0_SIZE as i64),
        ("LP_BATCH_TRACE_WANTED", LP_BATCH_TRACE_WANTED.into()),
        ("LP_STATUS_OK", LP_STATUS_OK.into()),
        ("LP_STATUS_ERROR", LP_STATUS_ERROR.into()),
        ("LP_STATUS_WARNING", LP_STATUS_WARNING.into()),
        ("LP_BATCH_OUT_V1_2_SIZE", LP_BATCH_OUT_V1_2_SIZE as i64),
        // UINT64_MAX, as C's (long long) shows it.
        ("LP_NO_VEHICLE", LP_NO_VEHICLE as i64),
        ("LP_SLOT_LEFT_LEADER", LP_SLOT_LEFT_LEADER as i64),
        ("LP_SLOT_LEFT_FOLLOWER", LP_SLOT_LEFT_FOLLOWER as i64),
        ("LP_SLOT_OWN_LEADER", LP_SLOT_OWN_LEADER as i64),
        ("LP_SLOT_OWN_FOLLOWER", LP_SLOT_OWN_FOLLOWER as i64),
        ("LP_SLOT_RIGHT_LEADER", LP_SLOT_RIGHT_LEADER as i64),
        ("LP_SLOT_RIGHT_FOLLOWER", LP_SLOT_RIGHT_FOLLOWER as i64),
        ("LP_NEIGHBOR_SLOTS", LP_NEIGHBOR_SLOTS as i64),
        ("LP_NEIGHBOR_PRESENT", LP_NEIGHBOR_PRESENT.into()),
        ("LP_NEIGHBOR_CHANGING_LEFT", LP_NEIGHBOR_CHANGING_LEFT.into()),
        ("LP_NEIGHBOR_CHANGING_RIGHT", LP_NEIGHBOR_CHANGING_RIGHT.into()),
        ("LP_MERGING_LEFT", LP_MERGING_LEFT as i64),
        ("LP_MERGING_RIGHT", LP_MERGING_RIGHT as i64),
        ("LP_MERGING_SLOTS", LP_MERGING_SLOTS as i64),
        ("LP_ROAD_LANE_LEFT", LP_ROAD_LANE_LEFT.into()),
        ("LP_ROAD_LANE_RIGHT", LP_ROAD_LANE_RIGHT.into()),
        ("LP_DEMAND_NONE", LP_DEMAND_NONE.into()),
        ("LP_DEMAND_LEFT", LP_DEMAND_LEFT.into()),
        ("LP_DEMAND_RIGHT", LP_DEMAND_RIGHT.into()),
        ("LP_OBS_LANE_CHANGE_ACTIVE", LP_OBS_LANE_CHANGE_ACTIVE.into()),
        ("LP_OBS_RETURNING", LP_OBS_RETURNING.into()),
        (
            "LP_DECISION_ABORT_LANE_CHANGE",
            LP_DECISION_ABORT_LANE_CHANGE.into(),
        ),
        ("LP_LONG_ACCEL", LP_LONG_ACCEL.into()),
        ("LP_LONG_SPEED", LP_LONG_SPEED.into()),
    ];
    facts.extend(constants.iter().map(|(n, v)| format!("const {n} {v}")));
    let symbol = std::str::from_utf8(LP_ENTRY_SYMBOL_V1.strip_suffix(b"\0").expect("NUL")).expect("UTF-8");
    facts.push(format!("string LP_ENTRY_SYMBOL_V1 {symbol}"));
    facts
}

/// "field lp_x f 0 4 u32" -> ("field lp_x f", "0 4 u32"): the name part and the value part.
fn split_fact(line: &str) -> (String, String) {
    let words: Vec<&str> = line.split_whitespace().collect();
    let name_words = if words.first() == Some(&"field") { 3 } else { 2 };
    let n = name_words.min(words.len());
    (words[..n].join(" "), words[n..].join(" "))
}

fn facts_by_name(lines: &[String]) -> BTreeMap<String, String> {
    let mut map = BTreeMap::new();
    for line in lines {
        let (name, value) = split_fact(line);
        assert!(
            map.insert(name.clone(), value).is_none(),
            "`{name}` is listed twice"
        );
    }
    map
}

fn describe(name: &str, value: &str) -> String {
    let words: Vec<&str> = name.split(' ').collect();
    match words.as_slice() {
        ["field", s, f] => {
            let v: Vec<&str> = value.splitn(3, ' ').collect();
            match v.as_slice() {
                [off, size, kind] => format!("{s}.{f}: offset {off}, size {size}, type {kind}"),
                _ => format!("{s}.{f}: {value}"),
            }
        }
        ["size", s] => format!("sizeof({s}) = {value}"),
        [_, n] => format!("{n} = {value}"),
        _ => format!("{name} {value}"),
    }
}

fn compile_and_run_layout_program(dir: &Scratch) -> Vec<String> {
    let exe = dir.path().join("layout");
    run(Command::new(c_compiler())
        .args(["-std=c11", "-Wall", "-Wextra", "-Werror", "-I"])
        .arg(include_dir())
        .arg(crate_dir().join("tests/layout.c"))
        .arg("-o")
        .arg(&exe));
    let out = run(&mut Command::new(&exe));
    String::from_utf8(out.stdout)
        .expect("layout program prints UTF-8")
        .lines()
        .map(str::to_string)
        .collect()
}

#[test]
fn rust_mirror_matches_the_c_header() {
    let dir = Scratch::new("layout");
    let c = facts_by_name(&compile_and_run_layout_program(&dir));
    let rust = facts_by_name(&rust_facts());

    let mut problems = Vec::new();
    for (name, c_value) in &c {
        match rust.get(name) {
            None => problems.push(format!(
                "in C but not checked on the Rust side: {}",
                describe(name, c_value)
            )),
            Some(r) if r != c_value => problems.push(format!(
                "mismatch: C has {}, Rust has {}",
                describe(name, c_value),
                describe(name, r)
            )),
            Some(_) => {}
        }
    }
    for (name, r) in &rust {
        if !c.contains_key(name) {
            problems.push(format!(
                "in Rust but not printed by layout.c: {}",
                describe(name, r)
            ));
        }
    }
    assert!(
        problems.is_empty(),
        "src/ffi.rs does not match include/laneplay_plugin.h:\n  {}",
        problems.join("\n  ")
    );
}

/// A field appended to the header (and to ffi.rs) but forgotten in layout.c would pass the
/// comparison above. The header promises explicit padding, so the fields listed for a struct
/// must tile it exactly; a gap means a field is missing from the check (or hidden padding).
#[test]
fn listed_fields_cover_every_byte_of_every_struct() {
    let dir = Scratch::new("tiling");
    let lines = compile_and_run_layout_program(&dir);
    let mut sizes: BTreeMap<String, usize> = BTreeMap::new();
    let mut fields: BTreeMap<String, Vec<(usize, usize, String)>> = BTreeMap::new();
    for line in &lines {
        let w: Vec<&str> = line.split_whitespace().collect();
        match w.as_slice() {
            ["size", s, n] => {
                sizes.insert(s.to_string(), n.parse().unwrap());
            }
            ["field", s, f, off, size, ..] => fields.entry(s.to_string()).or_default().push((
                off.parse().unwrap(),
                size.parse().unwrap(),
                f.to_string(),
            )),
            _ => {}
        }
    }
    for (s, size) in &sizes {
        let mut list = fields.remove(s).unwrap_or_default();
        list.sort();
        let mut end = 0;
        for (off, len, f) in &list {
            assert_eq!(
                *off, end,
                "{s}.{f} starts at {off} but the previous field ends at {end}: a field between \
                 them is missing from tests/layout.c, or the header has implicit padding"
            );
            end = off + len;
        }
        assert_eq!(
            end, *size,
            "{s}: the fields in tests/layout.c end at {end} but sizeof is {size}"
        );
    }
}

/// Every #define and struct in the header must appear in layout.c's output, so a new constant
/// or struct cannot slip past the comparison.
#[test]
fn layout_program_covers_every_constant_and_struct_in_the_header() {
    let header = std::fs::read_to_string(include_dir().join("laneplay_plugin.h")).unwrap();
    let dir = Scratch::new("coverage");
    let printed = facts_by_name(&compile_and_run_layout_program(&dir));
    let not_values = ["LANEPLAY_PLUGIN_H", "LP_EXPORT"];
    for line in header.lines() {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["#define", name, ..] if !not_values.contains(name) => {
                let covered = printed.contains_key(&format!("const {name}"))
                    || printed.contains_key(&format!("string {name}"));
                assert!(
                    covered,
                    "#define {name} is not checked: add it to tests/layout.c and tests/layout.rs"
                );
            }
            ["typedef", "struct", name, ..] => assert!(
                printed.contains_key(&format!("size {name}")),
                "struct {name} is not checked: add it to tests/layout.c and tests/layout.rs"
            ),
            _ => {}
        }
    }
}

/// Uses every declaration, so that the strict flags see all of them.
const HEADER_USER: &str = r#"
#include "laneplay_plugin.h"

int laneplay_header_check(const lp_plugin_v1 *p, const lp_batch_in *in, lp_batch_out *out);
int laneplay_header_check(const lp_plugin_v1 *p, const lp_batch_in *in, lp_batch_out *out) {
    lp_plugin_entry_v1_fn entry = laneplay_plugin_entry_v1;
    lp_error_buf err = {0, 0, 0};
    lp_create_info info;
    void *instance = NULL;
    info.struct_size = (uint32_t)sizeof info;
    info.config_json = "{}";
    if (entry == NULL || p->create(&info, &instance, &err) != LP_STATUS_OK) return 1;
    if (in->observations[0].neighbors[LP_SLOT_OWN_LEADER].flags & LP_NEIGHBOR_PRESENT) {
        out->decisions[0].long_mode = LP_LONG_SPEED;
    }
    return p->decide(instance, in, out, &err) == LP_STATUS_ERROR ? (int)LP_ABI_MAJOR : 0;
}
"#;

fn compile_header_user(compiler: &str, std: &str, language: &str, dir: &Scratch) {
    let src = dir.path().join(format!("header_user_{language}_{std}.txt"));
    std::fs::write(&src, HEADER_USER).unwrap();
    run(Command::new(compiler)
        .args(["-x", language])
        .arg(format!("-std={std}"))
        .args(["-Wall", "-Wextra", "-Wpedantic", "-Werror", "-c", "-I"])
        .arg(include_dir())
        .arg(&src)
        .arg("-o")
        .arg(dir.path().join(format!("header_user_{language}_{std}.o"))));
}

#[test]
fn header_compiles_as_strict_c99_and_c11() {
    let dir = Scratch::new("c99");
    for std in ["c99", "c11"] {
        compile_header_user(&c_compiler(), std, "c", &dir);
    }
}

#[test]
fn header_compiles_as_strict_cxx17() {
    let Some(cxx) = cxx_compiler() else {
        println!("note: no C++ compiler (c++ or $CXX), skipping the C++17 header check");
        return;
    };
    let dir = Scratch::new("cxx17");
    compile_header_user(&cxx, "c++17", "c++", &dir);
}
