//! The Rust SDK: implement [`DriverModel`] for a type, invoke [`export_plugin!`](crate::export_plugin)
//! once, and the crate becomes a laneplay plugin without a line of `unsafe`.
//!
//! Everything that touches raw pointers lives here, in the generic trampolines
//! ([`create_trampoline`], [`decide_trampoline`], [`destroy_trampoline`]) that the macro
//! instantiates for the plugin's type. They enforce the header's rules so a model cannot get
//! them wrong:
//!
//! - Every entry point runs inside `catch_unwind`. A panic becomes `LP_STATUS_ERROR` with
//!   `"plugin panicked: <message>"` in the error buffer, and the instance is poisoned: its state
//!   may be half-updated, so every later `decide` on it fails (the host stops the run on the
//!   first error anyway). `destroy` still frees it.
//! - Errors are written into the host's [`LpErrorBuf`], truncated at a UTF-8 character boundary
//!   to `capacity - 1` bytes and NUL-terminated. A null or zero-capacity buffer is skipped.
//! - Null pointers, misaligned pointers, a `count` without an array, a `struct_size` smaller
//!   than v1.0's and mismatched counts are reported as errors, never dereferenced.
//! - Strides: an array whose stride equals `size_of` of our struct (and is aligned) is used in
//!   place. Any other stride of at least the v1.0 size is copied element by element, `min(stride,
//!   size_of)` bytes into zeroed structs, and decisions are copied back the same way. So a plugin
//!   built against a newer header (bigger structs) runs on an older host, and the reverse; the
//!   fields one side lacks read as zero. A stride below the v1.0 size cannot come from any
//!   conforming host and is rejected rather than read as zeros.
#![deny(missing_docs)]

use std::any::Any;
use std::borrow::Cow;
use std::ffi::{CStr, c_char, c_void};
use std::mem::size_of;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::ptr;

use serde::de::DeserializeOwned;

use crate::ffi::{
    LP_ABI_MAJOR, LP_ABI_MINOR, LP_BATCH_TRACE_WANTED, LP_NO_VEHICLE, LP_STATUS_ERROR, LP_STATUS_OK,
    LpBatchIn, LpBatchOut, LpCreateFn, LpCreateInfo, LpDecideFn, LpDecision, LpDestroyFn, LpEmitTraceFn,
    LpErrorBuf, LpObservation, LpPluginV1, LpStatus, LpVehicleNameFn, LpWarnFn,
};

/// Sizes of the structs as ABI v1.0 defined them (the header's `LP_*_V1_0_SIZE`): the smallest
/// a conforming host can send. Minor versions append fields; these stay put.
pub const CREATE_INFO_V1_0_SIZE: usize = crate::ffi::LP_CREATE_INFO_V1_0_SIZE;
/// See [`CREATE_INFO_V1_0_SIZE`].
pub const OBSERVATION_V1_0_SIZE: usize = crate::ffi::LP_OBSERVATION_V1_0_SIZE;
/// See [`CREATE_INFO_V1_0_SIZE`].
pub const DECISION_V1_0_SIZE: usize = crate::ffi::LP_DECISION_V1_0_SIZE;
/// See [`CREATE_INFO_V1_0_SIZE`].
pub const BATCH_IN_V1_0_SIZE: usize = crate::ffi::LP_BATCH_IN_V1_0_SIZE;
/// See [`CREATE_INFO_V1_0_SIZE`].
pub const BATCH_OUT_V1_0_SIZE: usize = crate::ffi::LP_BATCH_OUT_V1_0_SIZE;

/// A driver-decision model. One value is one plugin instance: the host creates one per
/// (plugin, config) pair and it drives every vehicle that uses them, one batch per tick.
///
/// `Send` because the host may call an instance from a different thread each tick (never two
/// at once); `'static` because the instance outlives every borrow the host hands in.
pub trait DriverModel: Sized + Send + 'static {
    /// Build an instance. On `Err`, say what in the config is wrong and what to do; the
    /// message reaches the user verbatim.
    fn create(ctx: &CreateContext) -> Result<Self, String>;

    /// Decide for every vehicle of this tick: `decisions[i]` answers `observations[i]`.
    ///
    /// The decisions come pre-filled: `struct_size`, `vehicle_id`, `target_lane` = the
    /// observation's current lane, `long_mode` = `LP_LONG_ACCEL` and `long_value` = 0. So a
    /// model that only sets `long_value` keeps its lane.
    fn decide(
        &mut self,
        tick: &Tick,
        observations: &[LpObservation],
        decisions: &mut [LpDecision],
    ) -> Result<(), String>;
}

/// What the host tells a plugin at creation ([`LpCreateInfo`], made safe).
///
/// `#[non_exhaustive]` because minor ABI versions append fields; build one with
/// [`CreateContext::new`] in tests.
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub struct CreateContext<'a> {
    /// The plugin's config from the scenario: a JSON object, `"{}"` when the scenario has none.
    pub config_json: &'a str,
    /// Seed for any randomness, derived by the host from the run seed and the instance.
    pub seed: u64,
    /// Lanes on the road, numbered `1..=lane_count` from the left.
    pub lane_count: u32,
    /// Lane width (m).
    pub lane_width_m: f64,
    /// Time between two `decide` calls (s).
    pub decision_period_s: f64,
    /// The engine's integration step (s), for information.
    pub physics_dt_s: f64,
}

impl<'a> CreateContext<'a> {
    /// A context for tests: the given config, seed 0, 3 lanes of 3.3 m, a decision every 0.1 s,
    /// physics at 0.01 s.
    pub fn new(config_json: &'a str) -> Self {
        CreateContext {
            config_json,
            seed: 0,
            lane_count: 3,
            lane_width_m: 3.3,
            decision_period_s: 0.1,
            physics_dt_s: 0.01,
        }
    }

    /// Parse the config into `T`. An empty (or `null`) config gives `T::default()`; give `T`
    /// `#[serde(default)]` so `"{}"` and partial configs fill in defaults too, and
    /// `#[serde(deny_unknown_fields)]` so a misspelt key is an error rather than ignored.
    /// Anything but a JSON object is rejected.
    ///
    /// The error names the offending key when it can (``config key `T`: invalid type: ...``)
    /// and gives the JSON line and column of parse and type errors.
    pub fn config<T: DeserializeOwned + Default>(&self) -> Result<T, String> {
        let text = self.config_json;
        let trimmed = text.trim();
        if trimmed.is_empty() || trimmed == "null" {
            return Ok(T::default());
        }
        // serde accepts `[1, 2]` for a struct (fields by position), which no one means.
        if !trimmed.starts_with('{') {
            return Err(format!(
                "config must be a JSON object like {{\"key\": value}}, got `{}`",
                trimmed.chars().take(40).collect::<String>()
            ));
        }
        serde_json::from_str::<T>(text).map_err(|e| describe_config_error::<T>(text, &e))
    }
}

/// The tick a batch belongs to, and the way to log traces from it.
#[derive(Debug, Clone, Copy)]
#[non_exhaustive]
pub struct Tick {
    /// Physics step index of this tick.
    pub step: u64,
    /// Simulation time of this tick (s).
    pub t_s: f64,
    trace_wanted: bool,
    host_ctx: *mut c_void,
    emit: Option<LpEmitTraceFn>,
    name: Option<LpVehicleNameFn>,
    warn: Option<LpWarnFn>,
}

impl Tick {
    /// A tick, for tests (no traces wanted).
    pub fn new(step: u64, t_s: f64) -> Self {
        Tick {
            step,
            t_s,
            trace_wanted: false,
            host_ctx: ptr::null_mut(),
            emit: None,
            name: None,
            warn: None,
        }
    }

    /// Warn without stopping the run (ABI 1.2): the host logs `message` on `/log` with the
    /// plugin, the step and `vehicle_id` (an observation's, or None for the whole batch).
    /// Returns false where the host cannot take warnings (older than 1.2); then nothing is
    /// logged and the plugin decides whether that matters.
    pub fn warn(&self, vehicle_id: Option<u64>, message: &str) -> bool {
        let Some(warn) = self.warn else { return false };
        let text = std::ffi::CString::new(message.replace('\0', " ")).unwrap_or_default();
        // SAFETY: the host's callback and context are valid during this decide call; it copies
        // the message before returning.
        unsafe { warn(self.host_ctx, vehicle_id.unwrap_or(LP_NO_VEHICLE), text.as_ptr()) };
        true
    }

    /// The scenario's id of a vehicle (an observation's or a neighbour's `vehicle_id`), for
    /// traces a person reads; None on a 1.0 host or for an unknown id.
    pub fn vehicle_name(&self, vehicle_id: u64) -> Option<&str> {
        let name = self.name?;
        // SAFETY: the host's callback and context are valid during this decide call; the
        // returned string lives until the call returns, which outlives &self.
        let p = unsafe { name(self.host_ctx, vehicle_id) };
        if p.is_null() {
            return None;
        }
        // SAFETY: the host returns a NUL-terminated string valid for the call.
        unsafe { CStr::from_ptr(p) }.to_str().ok()
    }

    /// True when the host records traces this run (ABI 1.1 and the log is on). Build a trace only
    /// then: it costs time the unlogged run should not pay.
    pub fn trace_wanted(&self) -> bool {
        self.trace_wanted
    }

    /// Log one trace message (bytes in the encoding declared with `export_plugin!`'s `trace`).
    /// Does nothing when no trace is wanted.
    pub fn emit_trace(&self, bytes: &[u8]) {
        if let (true, Some(emit)) = (self.trace_wanted, self.emit) {
            // SAFETY: the host gave this callback and context for the duration of this decide
            // call, which is the only time a Tick exists; it copies the bytes before returning.
            unsafe { emit(self.host_ctx, bytes.as_ptr(), bytes.len() as u64) };
        }
    }
}

/// The trace channel a plugin declares (ABI 1.1): MCAP topic, schema and encodings.
#[derive(Debug, Clone, Copy)]
pub struct TraceChannel {
    /// MCAP topic, e.g. `/game`.
    pub topic: &'static CStr,
    /// Schema name, e.g. `laneplay.stackelberg.GameTick`.
    pub schema_name: &'static CStr,
    /// MCAP schema encoding: `protobuf` or `jsonschema`.
    pub schema_encoding: &'static CStr,
    /// MCAP message encoding: `protobuf` or `json`.
    pub message_encoding: &'static CStr,
    /// For protobuf, a serialized FileDescriptorSet.
    pub schema: &'static [u8],
}

/// Read a host struct whose `struct_size` is `size`: copy what both sides know, zero the rest.
///
/// # Safety
/// `p` points to at least `size` readable bytes, and all-zero is a valid `T`.
unsafe fn read_prefix<T>(p: *const T, size: usize) -> T {
    let mut out = std::mem::MaybeUninit::<T>::zeroed();
    let n = size.min(size_of::<T>());
    // SAFETY: n bytes are readable at p and writable in out; they do not overlap.
    unsafe {
        ptr::copy_nonoverlapping(p.cast::<u8>(), out.as_mut_ptr().cast::<u8>(), n);
        out.assume_init()
    }
}

fn describe_config_error<T: DeserializeOwned>(text: &str, e: &serde_json::Error) -> String {
    use serde_json::error::Category;
    // serde_json appends " at line L column C" to its message; we print the position our way.
    let full = e.to_string();
    let suffix = format!(" at line {} column {}", e.line(), e.column());
    let what = full.strip_suffix(&suffix).unwrap_or(&full);
    let at = format!("line {}, column {}", e.line(), e.column());
    match e.classify() {
        Category::Data => match culprit_key::<T>(text) {
            Some(key) if !what.contains(&format!("`{key}`")) => {
                format!("config key `{key}`: {what} (config JSON {at})")
            }
            _ => format!("config: {what} (config JSON {at})"),
        },
        Category::Syntax | Category::Eof | Category::Io => {
            format!("config is not valid JSON: {what} (config JSON {at})")
        }
    }
}

/// serde_json's type errors ("invalid type: string, expected f64") do not say which key they
/// are about. For the usual flat config with defaults, deserializing each top-level key on its
/// own finds the culprit without a path-tracking deserializer.
fn culprit_key<T: DeserializeOwned>(text: &str) -> Option<String> {
    use serde_json::{Map, Value};
    let Ok(Value::Object(map)) = serde_json::from_str::<Value>(text) else {
        return None;
    };
    // If an empty object already fails (a required key), every single key would be blamed.
    T::deserialize(Value::Object(Map::new())).ok()?;
    map.iter()
        .find(|(key, value)| {
            let alone = Map::from_iter([((*key).clone(), (*value).clone())]);
            T::deserialize(Value::Object(alone)).is_err()
        })
        .map(|(key, _)| key.clone())
}

/// A live instance: the model plus whether a panic may have left it half-updated.
struct Instance<T> {
    model: T,
    poisoned: bool,
}

/// Build the static descriptor for `T`. [`export_plugin!`](crate::export_plugin) calls this;
/// it is public so a test can build a descriptor without exporting the entry symbol.
pub const fn descriptor<T: DriverModel>(
    plugin_id: &'static CStr,
    plugin_version: &'static CStr,
    description: Option<&'static CStr>,
    trace: Option<TraceChannel>,
) -> LpPluginV1 {
    LpPluginV1 {
        struct_size: size_of::<LpPluginV1>() as u32,
        abi_major: LP_ABI_MAJOR,
        abi_minor: LP_ABI_MINOR,
        _pad: 0,
        plugin_id: plugin_id.as_ptr(),
        plugin_version: plugin_version.as_ptr(),
        description: match description {
            Some(d) => d.as_ptr(),
            None => ptr::null(),
        },
        create: Some(create_trampoline::<T> as LpCreateFn),
        decide: Some(decide_trampoline::<T> as LpDecideFn),
        destroy: Some(destroy_trampoline::<T> as LpDestroyFn),
        trace_topic: match trace {
            Some(t) => t.topic.as_ptr(),
            None => ptr::null(),
        },
        trace_schema_name: match trace {
            Some(t) => t.schema_name.as_ptr(),
            None => ptr::null(),
        },
        trace_schema_encoding: match trace {
            Some(t) => t.schema_encoding.as_ptr(),
            None => ptr::null(),
        },
        trace_message_encoding: match trace {
            Some(t) => t.message_encoding.as_ptr(),
            None => ptr::null(),
        },
        trace_schema_data: match trace {
            Some(t) => t.schema.as_ptr(),
            None => ptr::null(),
        },
        trace_schema_len: match trace {
            Some(t) => t.schema.len() as u64,
            None => 0,
        },
    }
}

/// `concat!(s, "\0")` to `&CStr` at compile time, so a NUL inside an id is a build error.
#[doc(hidden)]
pub const fn __static_cstr(s: &'static str) -> &'static CStr {
    match CStr::from_bytes_with_nul(s.as_bytes()) {
        Ok(c) => c,
        Err(_) => panic!("plugin id, version and description must not contain a NUL byte"),
    }
}

/// The `create` entry point for `T`.
///
/// # Safety
/// Called by the host per the header: each pointer is null or valid for the call.
pub unsafe extern "C" fn create_trampoline<T: DriverModel>(
    info: *const LpCreateInfo,
    out_instance: *mut *mut c_void,
    err: *mut LpErrorBuf,
) -> LpStatus {
    let result = catch_unwind(AssertUnwindSafe(|| {
        if out_instance.is_null() || !out_instance.is_aligned() {
            return Err("create: out_instance is null or misaligned".to_string());
        }
        // SAFETY: checked non-null and aligned; the host owns it for the call.
        unsafe { out_instance.write(ptr::null_mut()) };
        // SAFETY: the host passes a valid lp_create_info or null (checked inside).
        let info = unsafe { read_create_info(info) }?;
        // SAFETY: read_create_info checked config_json/config_len; valid for the call.
        let config_json = unsafe { config_str(&info) }?;
        let ctx = CreateContext {
            config_json,
            seed: info.seed,
            lane_count: info.lane_count,
            lane_width_m: info.lane_width_m,
            decision_period_s: info.decision_period_s,
            physics_dt_s: info.physics_dt_s,
        };
        let model = T::create(&ctx)?;
        let instance = Box::new(Instance {
            model,
            poisoned: false,
        });
        // SAFETY: as above.
        unsafe { out_instance.write(Box::into_raw(instance).cast()) };
        Ok(())
    }));
    // SAFETY: `err` is null or a valid host buffer.
    unsafe { finish(result, err) }
}

/// The `decide` entry point for `T`.
///
/// # Safety
/// Called by the host per the header: `instance` came from `create_trampoline::<T>` and is
/// not destroyed; the other pointers are null or valid for the call.
pub unsafe extern "C" fn decide_trampoline<T: DriverModel>(
    instance: *mut c_void,
    input: *const LpBatchIn,
    output: *mut LpBatchOut,
    err: *mut LpErrorBuf,
) -> LpStatus {
    let instance = instance.cast::<Instance<T>>();
    if instance.is_null() || !instance.is_aligned() {
        // SAFETY: `err` is null or a valid host buffer.
        return unsafe { fail(err, "decide: instance is null or misaligned") };
    }
    // SAFETY: the host never calls one instance from two threads at once, so this is the only
    // reference for the duration of the call.
    let instance = unsafe { &mut *instance };
    if instance.poisoned {
        // SAFETY: as above.
        return unsafe {
            fail(
                err,
                "decide: this instance panicked earlier and cannot be used again",
            )
        };
    }
    let model = &mut instance.model;
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: host pointers, checked inside.
        unsafe { decide_batch(model, input, output) }
    }));
    if result.is_err() {
        instance.poisoned = true;
    }
    // SAFETY: `err` is null or a valid host buffer.
    unsafe { finish(result, err) }
}

/// The `destroy` entry point for `T`.
///
/// # Safety
/// `instance` came from `create_trampoline::<T>` and is destroyed once (or is null).
pub unsafe extern "C" fn destroy_trampoline<T: DriverModel>(instance: *mut c_void) {
    let instance = instance.cast::<Instance<T>>();
    if instance.is_null() || !instance.is_aligned() {
        return;
    }
    // destroy returns nothing, so a panicking Drop can only be contained, not reported.
    let result = catch_unwind(AssertUnwindSafe(|| {
        // SAFETY: made by Box::into_raw in create_trampoline::<T>; the host destroys it once.
        drop(unsafe { Box::from_raw(instance) });
    }));
    if let Err(payload) = result {
        // See `finish`: dropping a payload may itself panic.
        std::mem::forget(payload);
    }
}

/// # Safety
/// `info` is null or points to a host `lp_create_info` of at least `struct_size` bytes.
unsafe fn read_create_info(info: *const LpCreateInfo) -> Result<LpCreateInfo, String> {
    if info.is_null() || !info.is_aligned() {
        return Err("create: create_info is null or misaligned".to_string());
    }
    // SAFETY: struct_size is the first field of every version, so it is always readable.
    let size = unsafe { ptr::addr_of!((*info).struct_size).read() } as usize;
    check_struct_size("create_info", size, CREATE_INFO_V1_0_SIZE)?;
    // SAFETY: the host's struct is at least as big as ours (v1.0 is all we know).
    Ok(unsafe { info.read() })
}

/// # Safety
/// `info.config_json` is null or valid for `config_len` bytes for the call.
unsafe fn config_str(info: &LpCreateInfo) -> Result<&str, String> {
    if info.config_json.is_null() {
        return if info.config_len == 0 {
            Ok("")
        } else {
            Err("create: config_json is null but config_len is not 0".to_string())
        };
    }
    let len = usize::try_from(info.config_len)
        .ok()
        .filter(|&n| n <= isize::MAX as usize)
        .ok_or_else(|| format!("create: config_len {} is too big", info.config_len))?;
    // SAFETY: the host guarantees config_len readable bytes at config_json.
    let bytes = unsafe { std::slice::from_raw_parts(info.config_json.cast::<u8>(), len) };
    std::str::from_utf8(bytes).map_err(|e| format!("config is not valid UTF-8: {e}"))
}

/// # Safety
/// `input`/`output` are null or valid host batches for the call.
unsafe fn decide_batch<T: DriverModel>(
    model: &mut T,
    input: *const LpBatchIn,
    output: *mut LpBatchOut,
) -> Result<(), String> {
    if input.is_null() || !input.is_aligned() {
        return Err("decide: batch_in is null or misaligned".to_string());
    }
    if output.is_null() || !output.is_aligned() {
        return Err("decide: batch_out is null or misaligned".to_string());
    }
    // SAFETY: struct_size is the first field of every version.
    let in_size = unsafe { ptr::addr_of!((*input).struct_size).read() } as usize;
    check_struct_size("batch_in", in_size, BATCH_IN_V1_0_SIZE)?;
    // SAFETY: as above.
    let out_size = unsafe { ptr::addr_of!((*output).struct_size).read() } as usize;
    check_struct_size("batch_out", out_size, BATCH_OUT_V1_0_SIZE)?;
    // SAFETY: each is at least v1.0-sized; read_prefix reads only what the host wrote and
    // zero-fills fields a 1.0 host does not have (flags, host_ctx, emit_trace).
    let (input, output) = unsafe {
        (
            read_prefix(input, in_size),
            read_prefix(output.cast_const(), out_size),
        )
    };
    if output.count != input.count {
        return Err(format!(
            "decide: batch_out.count {} differs from batch_in.count {}",
            output.count, input.count
        ));
    }
    let count = input.count as usize;
    // SAFETY: the host guarantees `count` elements `observation_stride` bytes apart.
    let observations = unsafe {
        read_array(
            input.observations,
            count,
            input.observation_stride,
            OBSERVATION_V1_0_SIZE,
            "observations",
        )
    }?;
    // SAFETY: the host guarantees `count` elements `decision_stride` bytes apart.
    let mut decisions = unsafe {
        DecisionArray::open(
            output.decisions,
            count,
            output.decision_stride,
            DECISION_V1_0_SIZE,
        )
    }?;
    let slots = decisions.as_mut_slice();
    for (d, o) in slots.iter_mut().zip(observations.iter()) {
        prefill(d, o);
    }
    model.decide(
        &Tick {
            step: input.step,
            t_s: input.t_s,
            trace_wanted: input.flags & LP_BATCH_TRACE_WANTED != 0 && output.emit_trace.is_some(),
            host_ctx: output.host_ctx,
            emit: output.emit_trace,
            name: output.vehicle_name,
            warn: output.warn,
        },
        &observations,
        slots,
    )?;
    // SAFETY: same buffer as `open` saw, still valid during the call.
    unsafe { decisions.write_back() };
    Ok(())
}

/// The header has the host preset struct_size and vehicle_id; an older or careless host may
/// not, and a zero target_lane (no such lane) would make a lane-keeping model fail.
fn prefill(d: &mut LpDecision, o: &LpObservation) {
    if d.struct_size == 0 {
        d.struct_size = size_of::<LpDecision>() as u32;
    }
    if d.vehicle_id == 0 {
        d.vehicle_id = o.vehicle_id;
    }
    if d.target_lane == 0 {
        d.target_lane = o.lane;
    }
}

fn check_struct_size(what: &str, size: usize, v1_0: usize) -> Result<(), String> {
    if size < v1_0 {
        return Err(format!(
            "{what}.struct_size is {size}, below the {v1_0} bytes of ABI v1.0 (the host must set it)"
        ));
    }
    Ok(())
}

fn check_array(
    base_is_null: bool,
    count: usize,
    stride: u32,
    v1_0: usize,
    what: &str,
) -> Result<usize, String> {
    if base_is_null {
        return Err(format!("decide: {what} is null but count is {count}"));
    }
    let stride = stride as usize;
    if stride < v1_0 {
        return Err(format!(
            "decide: {what} stride is {stride}, below the {v1_0} bytes of ABI v1.0"
        ));
    }
    if count.checked_mul(stride).is_none_or(|n| n > isize::MAX as usize) {
        return Err(format!(
            "decide: {what} count {count} x stride {stride} overflows"
        ));
    }
    Ok(stride)
}

/// # Safety
/// When `count > 0`, `base` points to `count` elements `stride` bytes apart, valid for reads
/// during `'a`.
unsafe fn read_array<'a, T: Copy + Default>(
    base: *const T,
    count: usize,
    stride: u32,
    v1_0: usize,
    what: &str,
) -> Result<Cow<'a, [T]>, String> {
    if count == 0 {
        return Ok(Cow::Borrowed(&[]));
    }
    let stride = check_array(base.is_null(), count, stride, v1_0, what)?;
    if stride == size_of::<T>() && base.is_aligned() {
        // SAFETY: same layout as a Rust slice; valid per the caller.
        return Ok(Cow::Borrowed(unsafe { std::slice::from_raw_parts(base, count) }));
    }
    let n = stride.min(size_of::<T>());
    let mut items = vec![T::default(); count];
    for (i, item) in items.iter_mut().enumerate() {
        // SAFETY: element i spans stride >= n bytes inside the host's array; byte copies need
        // no alignment; T is plain old data, and zero-filled bytes past n are valid for it.
        unsafe {
            ptr::copy_nonoverlapping(
                base.cast::<u8>().add(i * stride),
                ptr::from_mut(item).cast::<u8>(),
                n,
            );
        }
    }
    Ok(Cow::Owned(items))
}

/// The host's decision array, either borrowed in place or copied out and back.
enum DecisionArray<'a> {
    InPlace(&'a mut [LpDecision]),
    Copied {
        items: Vec<LpDecision>,
        base: *mut u8,
        stride: usize,
    },
}

impl DecisionArray<'_> {
    /// # Safety
    /// When `count > 0`, `base` points to `count` elements `stride` bytes apart, valid for
    /// reads and writes, and not otherwise referenced, until `write_back`.
    unsafe fn open(base: *mut LpDecision, count: usize, stride: u32, v1_0: usize) -> Result<Self, String> {
        if count == 0 {
            return Ok(DecisionArray::InPlace(&mut []));
        }
        let stride = check_array(base.is_null(), count, stride, v1_0, "decisions")?;
        if stride == size_of::<LpDecision>() && base.is_aligned() {
            // SAFETY: per the caller.
            return Ok(DecisionArray::InPlace(unsafe {
                std::slice::from_raw_parts_mut(base, count)
            }));
        }
        // SAFETY: per the caller; the host's presets (vehicle_id, ...) come along.
        let items =
            unsafe { read_array(base.cast_const(), count, stride as u32, v1_0, "decisions") }?.into_owned();
        Ok(DecisionArray::Copied {
            items,
            base: base.cast(),
            stride,
        })
    }

    fn as_mut_slice(&mut self) -> &mut [LpDecision] {
        match self {
            DecisionArray::InPlace(s) => s,
            DecisionArray::Copied { items, .. } => items,
        }
    }

    /// # Safety
    /// The buffer given to `open` is still valid.
    unsafe fn write_back(self) {
        if let DecisionArray::Copied { items, base, stride } = self {
            // Bytes past our struct stay as the host left them (zero, or its newer defaults).
            let n = stride.min(size_of::<LpDecision>());
            for (i, item) in items.iter().enumerate() {
                // SAFETY: element i spans stride >= n writable bytes; byte copies need no
                // alignment.
                unsafe {
                    ptr::copy_nonoverlapping(ptr::from_ref(item).cast::<u8>(), base.add(i * stride), n);
                }
            }
        }
    }
}

/// # Safety
/// `err` is null or a valid host error buffer.
unsafe fn finish(result: Result<Result<(), String>, Box<dyn Any + Send>>, err: *mut LpErrorBuf) -> LpStatus {
    match result {
        Ok(Ok(())) => LP_STATUS_OK,
        // SAFETY: per the caller.
        Ok(Err(message)) => unsafe { fail(err, &message) },
        Err(payload) => {
            let message = format!("plugin panicked: {}", panic_message(payload.as_ref()));
            // A payload whose Drop panics would unwind out of extern "C" and abort.
            std::mem::forget(payload);
            // SAFETY: per the caller.
            unsafe { fail(err, &message) }
        }
    }
}

fn panic_message(payload: &(dyn Any + Send)) -> &str {
    if let Some(s) = payload.downcast_ref::<&'static str>() {
        s
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s
    } else {
        "(a panic payload that is not a string)"
    }
}

/// Write `message` into the host's buffer and return `LP_STATUS_ERROR`.
///
/// # Safety
/// `err` is null or points to an `lp_error_buf` whose `message` is null or valid for
/// `capacity` bytes.
unsafe fn fail(err: *mut LpErrorBuf, message: &str) -> LpStatus {
    if err.is_null() || !err.is_aligned() {
        return LP_STATUS_ERROR;
    }
    // SAFETY: per the caller.
    let (dst, capacity) = unsafe { ((*err).message, (*err).capacity as usize) };
    if dst.is_null() || capacity == 0 {
        return LP_STATUS_ERROR;
    }
    let n = floor_char_boundary(message, capacity - 1);
    // SAFETY: n + 1 <= capacity bytes are writable at dst.
    unsafe {
        ptr::copy_nonoverlapping(message.as_ptr(), dst.cast::<u8>(), n);
        dst.add(n).write(0 as c_char);
    }
    LP_STATUS_ERROR
}

/// The longest prefix of `s` of at most `max` bytes that ends on a character boundary, so the
/// host never receives half a UTF-8 sequence.
fn floor_char_boundary(s: &str, max: usize) -> usize {
    if max >= s.len() {
        return s.len();
    }
    (0..=max).rev().find(|&i| s.is_char_boundary(i)).unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ffi::LpNeighbor;

    #[test]
    fn v1_0_sizes_are_todays_sizes() {
        // 1.1 appended fields to lp_batch_in, lp_batch_out and lp_plugin_v1; 1.2 the two
        // merging slots to lp_observation, flags to lp_decision and warn to lp_batch_out; 1.3
        // the road (two u32 and nine f64) to lp_observation.
        assert_eq!(CREATE_INFO_V1_0_SIZE, size_of::<LpCreateInfo>());
        assert_eq!(OBSERVATION_V1_0_SIZE + 2 * 72 + 80, size_of::<LpObservation>());
        assert_eq!(DECISION_V1_0_SIZE + 8, size_of::<LpDecision>());
        assert_eq!(BATCH_IN_V1_0_SIZE + 8, size_of::<LpBatchIn>());
        assert_eq!(BATCH_OUT_V1_0_SIZE + 32, size_of::<LpBatchOut>());
        assert_eq!(crate::ffi::LP_PLUGIN_V1_0_SIZE + 48, size_of::<LpPluginV1>());
        assert_eq!(size_of::<LpNeighbor>(), 72);
    }

    #[test]
    fn floor_char_boundary_never_splits_a_character() {
        let s = "aé€😀"; // 1 + 2 + 3 + 4 bytes
        let cuts: Vec<usize> = (0..=11).map(|m| floor_char_boundary(s, m)).collect();
        assert_eq!(cuts, [0, 1, 1, 3, 3, 3, 6, 6, 6, 6, 10, 10]);
    }

    #[derive(Debug, Default, serde::Deserialize, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Cfg {
        gain: f64,
        name: String,
    }

    #[test]
    fn config_defaults_and_errors() {
        assert_eq!(CreateContext::new("").config::<Cfg>(), Ok(Cfg::default()));
        assert_eq!(CreateContext::new("{}").config::<Cfg>(), Ok(Cfg::default()));
        let cfg: Cfg = CreateContext::new(r#"{"gain": 2}"#).config().unwrap();
        assert_eq!(cfg.gain, 2.0);

        let e = CreateContext::new("{\n  \"name\": \"x\",\n  \"gain\": \"high\"\n}")
            .config::<Cfg>()
            .unwrap_err();
        assert!(e.starts_with("config key `gain`: invalid type: string"), "{e}");
        assert!(e.contains("line 3, column"), "{e}");

        let e = CreateContext::new(r#"{"gian": 1}"#).config::<Cfg>().unwrap_err();
        assert!(e.contains("unknown field `gian`"), "{e}");

        let e = CreateContext::new("[1, \"x\"]").config::<Cfg>().unwrap_err();
        assert!(e.starts_with("config must be a JSON object"), "{e}");

        let e = CreateContext::new(r#"{"gain": 1,}"#).config::<Cfg>().unwrap_err();
        assert!(e.starts_with("config is not valid JSON:"), "{e}");
        assert!(e.contains("line 1, column 12"), "{e}");
    }
}
