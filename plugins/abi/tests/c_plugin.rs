//! A plugin written in plain C against the header alone (plugins/examples/lane_keeper.c) is
//! built with the system C compiler exactly as docs/plugins.md says, loaded the way the engine
//! loads plugins, and driven through its descriptor.

mod common;

use std::ffi::{CStr, c_char, c_void};
use std::mem::size_of;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::ptr;

use common::{Scratch, c_compiler, crate_dir, include_dir, run};
use laneplay_abi::ffi::*;
use libloading::os::unix::{Library, RTLD_LOCAL, RTLD_NOW};

fn lane_keeper_source() -> PathBuf {
    crate_dir().join("../examples/lane_keeper.c")
}

/// The documented build line, run from a scratch dir.
fn build_lane_keeper(dir: &Scratch) -> PathBuf {
    let lib = dir.path().join("liblane_keeper.so");
    run(Command::new(c_compiler())
        .args(["-std=c99", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared"])
        .arg("-fvisibility=hidden")
        .arg("-I")
        .arg(include_dir())
        .arg(lane_keeper_source())
        .arg("-o")
        .arg(&lib));
    lib
}

/// Loaded as the engine does (RTLD_NOW so a missing symbol fails here, RTLD_LOCAL because
/// every plugin exports the same name) and never unloaded (see the header).
fn load(path: &Path) -> &'static LpPluginV1 {
    let path = path.to_str().expect("UTF-8 temp path");
    // SAFETY: our own test plugin; its initialisers are the C runtime's.
    let lib = unsafe { Library::open(Some(path), RTLD_NOW | RTLD_LOCAL) }
        .unwrap_or_else(|e| panic!("dlopen {path}: {e}"));
    // SAFETY: the header gives the symbol this type.
    let entry: LpEntryV1Fn = unsafe { *lib.get::<LpEntryV1Fn>(LP_ENTRY_SYMBOL_V1).unwrap() };
    std::mem::forget(lib);
    // SAFETY: the entry returns null or a static descriptor.
    let descriptor = unsafe { entry() };
    assert!(!descriptor.is_null(), "entry returned NULL");
    // SAFETY: static for the life of the never-unloaded library.
    unsafe { &*descriptor }
}

fn c_str(p: *const c_char) -> String {
    assert!(!p.is_null());
    // SAFETY: the descriptor's strings are static and NUL-terminated.
    unsafe { CStr::from_ptr(p) }.to_str().unwrap().to_string()
}

fn create(plugin: &LpPluginV1, config: &str) -> Result<*mut c_void, String> {
    let info = LpCreateInfo {
        struct_size: size_of::<LpCreateInfo>() as u32,
        lane_count: 3,
        config_json: config.as_ptr().cast(),
        config_len: config.len() as u64,
        seed: 1,
        decision_period_s: 0.1,
        lane_width_m: 3.3,
        physics_dt_s: 0.01,
    };
    let mut message = vec![0u8; 512];
    let mut err = LpErrorBuf {
        message: message.as_mut_ptr().cast(),
        capacity: message.len() as u32,
        _pad: 0,
    };
    let mut instance = ptr::null_mut();
    // SAFETY: valid pointers for the call.
    let status = unsafe { (plugin.create.unwrap())(&info, &mut instance, &mut err) };
    if status == LP_STATUS_OK {
        assert!(!instance.is_null());
        Ok(instance)
    } else {
        let text = CStr::from_bytes_until_nul(&message).expect("NUL-terminated error");
        Err(text.to_str().expect("UTF-8 error").to_string())
    }
}

fn observation(vehicle_id: u64, lane: u32, desired_speed_mps: f64) -> LpObservation {
    LpObservation {
        struct_size: size_of::<LpObservation>() as u32,
        vehicle_id,
        lane,
        target_lane: lane,
        lane_count: 3,
        speed_mps: 20.0,
        desired_speed_mps,
        ..Default::default()
    }
}

/// Decide on two observations passed with a stride 16 bytes larger than the struct, as a
/// newer host would send them: the plugin must step by the stride, not by sizeof.
fn decide_two(plugin: &LpPluginV1, instance: *mut c_void) -> [LpDecision; 2] {
    const PAD: usize = 16;
    #[repr(C)]
    #[derive(Clone, Copy)]
    struct Wider {
        obs: LpObservation,
        newer_fields: [u8; PAD],
    }
    let observations = [
        Wider {
            obs: observation(101, 1, 30.0),
            newer_fields: [0x77; PAD],
        },
        Wider {
            obs: observation(102, 3, 33.0),
            newer_fields: [0x77; PAD],
        },
    ];
    assert_eq!(size_of::<Wider>(), size_of::<LpObservation>() + PAD);
    let mut decisions = [LpDecision::default(); 2];
    for (d, w) in decisions.iter_mut().zip(&observations) {
        d.struct_size = size_of::<LpDecision>() as u32;
        d.vehicle_id = w.obs.vehicle_id;
    }
    let input = LpBatchIn {
        struct_size: size_of::<LpBatchIn>() as u32,
        count: 2,
        step: 100,
        t_s: 1.0,
        observations: observations.as_ptr().cast(),
        observation_stride: size_of::<Wider>() as u32,
        _pad: 0,
        flags: 0,
        _pad2: 0,
    };
    let mut output = LpBatchOut {
        struct_size: size_of::<LpBatchOut>() as u32,
        count: 2,
        decisions: decisions.as_mut_ptr(),
        decision_stride: size_of::<LpDecision>() as u32,
        _pad: 0,
        host_ctx: std::ptr::null_mut(),
        emit_trace: None,
        vehicle_name: None,
        warn: None,
    };
    let mut message = [0u8; 256];
    let mut err = LpErrorBuf {
        message: message.as_mut_ptr().cast(),
        capacity: message.len() as u32,
        _pad: 0,
    };
    // SAFETY: valid pointers for the call.
    let status = unsafe { (plugin.decide.unwrap())(instance, &input, &mut output, &mut err) };
    assert_eq!(status, LP_STATUS_OK, "{:?}", CStr::from_bytes_until_nul(&message));
    decisions
}

#[test]
fn c_plugin_builds_loads_and_decides() {
    let dir = Scratch::new("c-plugin");
    let plugin = load(&build_lane_keeper(&dir));

    assert_eq!(plugin.abi_major, LP_ABI_MAJOR);
    assert_eq!(plugin.abi_minor, LP_ABI_MINOR);
    assert!(plugin.struct_size as usize >= size_of::<LpPluginV1>());
    assert_eq!(c_str(plugin.plugin_id), "org.laneplay.examples.lane_keeper");
    assert_eq!(c_str(plugin.plugin_version), "0.1.0");
    assert!(!c_str(plugin.description).is_empty());

    // With "speed": every driver asks for it, in its own lane.
    let instance = create(plugin, r#"{"speed": 25.5, "note": "x"}"#).unwrap();
    let decisions = decide_two(plugin, instance);
    for (d, (id, lane)) in decisions.iter().zip([(101, 1), (102, 3)]) {
        assert_eq!(d.vehicle_id, id);
        assert_eq!(d.target_lane, lane);
        assert_eq!(d.long_mode, LP_LONG_SPEED);
        assert_eq!(d.long_value, 25.5);
        assert_eq!(d.struct_size as usize, size_of::<LpDecision>());
    }
    // SAFETY: made by create, destroyed once.
    unsafe { (plugin.destroy.unwrap())(instance) };

    // Without it: each driver's desired speed.
    let instance = create(plugin, "{}").unwrap();
    let speeds = decide_two(plugin, instance).map(|d| d.long_value);
    assert_eq!(speeds, [30.0, 33.0]);
    // SAFETY: as above.
    unsafe { (plugin.destroy.unwrap())(instance) };

    for bad in [r#"{"speed": "fast"}"#, r#"{"speed": -3}"#] {
        let e = create(plugin, bad).unwrap_err();
        assert!(
            e.contains("\"speed\""),
            "error for {bad} should name the key: {e}"
        );
    }
}

/// The header says a plugin exports exactly one symbol; with -fvisibility=hidden and
/// LP_EXPORT on the entry, that is what the C example should show.
#[test]
fn c_plugin_exports_only_the_entry_symbol() {
    let dir = Scratch::new("c-plugin-nm");
    let lib = build_lane_keeper(&dir);
    let out = match Command::new("nm")
        .args(["-D", "--defined-only"])
        .arg(&lib)
        .output()
    {
        Ok(out) if out.status.success() => out,
        _ => {
            println!("note: `nm -D` unavailable, skipping the exported-symbol check");
            return;
        }
    };
    // Older linkers also export these section markers; they are not ours.
    let linker_symbols = ["_init", "_fini", "__bss_start", "_edata", "_end"];
    let exported: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().last().map(str::to_string))
        .filter(|s| !linker_symbols.contains(&s.as_str()))
        .collect();
    assert_eq!(exported, ["laneplay_plugin_entry_v1"]);
}
