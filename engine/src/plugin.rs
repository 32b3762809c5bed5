//! Loading and calling decision plugins through the C ABI (plugins/abi/include/laneplay_plugin.h).
//!
//! Rules this module enforces (docs/plugins.md; ARCHITECTURE.md, "The plugin ABI"):
//! - `dlopen(RTLD_NOW | RTLD_LOCAL)`: a missing symbol fails at load, not mid-run, and plugins
//!   that all export the same entry name do not see each other.
//! - Libraries are never unloaded (Rust TLS destructors in a dlclosed library crash the
//!   process); a process-lifetime registry keeps each one, loaded once per path.
//! - The host owns every buffer; the plugin's error text is copied out of the host's buffer
//!   right after the call.
//! - Every decision is checked before physics sees it: NaN, infinity, a lane off the road, an
//!   unknown mode or a vehicle id that does not echo the observation stop the run with a
//!   message naming plugin, vehicle, step and value.

use std::collections::BTreeMap;
use std::ffi::{CStr, CString, c_void};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

use laneplay_abi::ffi::*;
use libloading::os::unix::{Library, RTLD_LOCAL, RTLD_NOW};
use sha2::{Digest, Sha256};

/// Why a plugin could not be loaded or run. Each message says what, where, and what to do.
#[derive(Debug, thiserror::Error)]
pub enum PluginError {
    #[error(
        "plugin `{name}` not found: looked for {file} in {searched}\n  help: build the bundled plugins with `cargo build --release`, give a path (`plugin = \"path/to/lib.so\"`), or map the name with `--plugin {name}=PATH`"
    )]
    NotFound {
        name: String,
        file: String,
        searched: String,
    },
    #[error(
        "plugin file {path} does not exist\n  help: check the path (relative paths are taken from the scenario file's folder)"
    )]
    FileNotFound { path: PathBuf },
    #[error(
        "{path} is not a loadable shared library: {cause}\n  help: a plugin is a .so built as a cdylib (Rust) or with `cc -shared -fPIC` (C)"
    )]
    NotSharedLibrary { path: PathBuf, cause: String },
    #[error(
        "{path} has no entry symbol `laneplay_plugin_entry_v1`: {cause}\n  help: export it with `laneplay_abi::export_plugin!` (Rust) or define it with LP_EXPORT (C); see docs/plugins.md"
    )]
    NoEntrySymbol { path: PathBuf, cause: String },
    #[error(
        "{path} was built for plugin ABI major version {plugin_major}, this laneplay speaks major version {host_major}\n  help: rebuild the plugin against plugins/abi/include/laneplay_plugin.h of this laneplay"
    )]
    AbiMismatch {
        path: PathBuf,
        plugin_major: u32,
        host_major: u32,
    },
    #[error(
        "{path}: bad plugin descriptor: {what}\n  help: fill every field of lp_plugin_v1 (see docs/plugins.md)"
    )]
    BadDescriptor { path: PathBuf, what: String },
    #[error("cannot read plugin file {path}: {cause}")]
    Io { path: PathBuf, cause: String },
}

/// A loaded plugin library: its descriptor and identity (recorded in the log's metadata).
#[derive(Debug)]
pub struct LoadedPlugin {
    pub path: PathBuf,
    pub id: String,
    pub version: String,
    pub description: String,
    pub abi_major: u32,
    pub abi_minor: u32,
    pub sha256: String,
    /// The trace channel the plugin declares (ABI 1.1), if any.
    pub trace: Option<TraceSpec>,
    create: LpCreateFn,
    decide: LpDecideFn,
    destroy: LpDestroyFn,
    // Kept only so the library is never unloaded; see the module doc.
    _library: Library,
}

// SAFETY: the descriptor's function pointers are `[any thread]` / per-instance-serialised by
// the ABI's rules, and the strings were copied out; the Library handle itself is thread-safe.
unsafe impl Sync for LoadedPlugin {}
unsafe impl Send for LoadedPlugin {}

/// A plugin's trace channel: where its `emit_trace` messages go in the log.
#[derive(Debug, Clone, PartialEq)]
pub struct TraceSpec {
    pub topic: String,
    pub schema_name: String,
    pub schema_encoding: String,
    pub message_encoding: String,
    pub schema: Vec<u8>,
}

fn registry() -> &'static Mutex<BTreeMap<PathBuf, &'static LoadedPlugin>> {
    static REGISTRY: OnceLock<Mutex<BTreeMap<PathBuf, &'static LoadedPlugin>>> = OnceLock::new();
    REGISTRY.get_or_init(|| Mutex::new(BTreeMap::new()))
}

/// The file a bundled plugin name maps to, e.g. `idm` -> `liblaneplay_idm.so`.
pub fn bundled_file_name(name: &str) -> String {
    format!("liblaneplay_{name}.so")
}

/// Folders searched for bundled plugins: `$LANEPLAY_PLUGIN_DIR` (colon-separated), the folder
/// of the running binary, and its parent (test binaries live in target/*/deps).
pub fn bundled_search_dirs() -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(env) = std::env::var_os("LANEPLAY_PLUGIN_DIR") {
        dirs.extend(std::env::split_paths(&env));
    }
    if let Some(dir) = std::env::current_exe()
        .ok()
        .and_then(|e| e.parent().map(Path::to_path_buf))
    {
        if let Some(parent) = dir.parent() {
            dirs.push(dir.clone());
            dirs.push(parent.to_path_buf());
        } else {
            dirs.push(dir);
        }
    }
    dirs
}

/// True when a plugin reference is a path rather than a bundled name.
pub fn is_path(reference: &str) -> bool {
    reference.contains('/') || reference.ends_with(".so")
}

/// Resolve a scenario's plugin reference to a file: `--plugin NAME=PATH` overrides first, then a
/// path (relative to `base_dir`), then a bundled name.
pub fn resolve(
    reference: &str,
    overrides: &BTreeMap<String, PathBuf>,
    base_dir: &Path,
) -> Result<PathBuf, PluginError> {
    if let Some(path) = overrides.get(reference) {
        return Ok(path.clone());
    }
    if is_path(reference) {
        let p = Path::new(reference);
        return Ok(if p.is_absolute() {
            p.to_path_buf()
        } else {
            base_dir.join(p)
        });
    }
    let file = bundled_file_name(reference);
    let dirs = bundled_search_dirs();
    for d in &dirs {
        let candidate = d.join(&file);
        if candidate.is_file() {
            return Ok(candidate);
        }
    }
    Err(PluginError::NotFound {
        name: reference.to_string(),
        file,
        searched: dirs
            .iter()
            .map(|d| d.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
    })
}

fn c_string(ptr: *const std::ffi::c_char) -> String {
    if ptr.is_null() {
        return String::new();
    }
    // SAFETY: the ABI requires NUL-terminated static strings in the descriptor.
    unsafe { CStr::from_ptr(ptr) }.to_string_lossy().into_owned()
}

/// Load (or fetch from the registry) the plugin library at `path`.
pub fn load(path: &Path) -> Result<&'static LoadedPlugin, PluginError> {
    if !path.exists() {
        return Err(PluginError::FileNotFound {
            path: path.to_path_buf(),
        });
    }
    let canonical = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    let mut reg = registry().lock().unwrap_or_else(|e| e.into_inner());
    if let Some(p) = reg.get(&canonical) {
        return Ok(p);
    }
    let bytes = std::fs::read(&canonical).map_err(|e| PluginError::Io {
        path: path.to_path_buf(),
        cause: e.to_string(),
    })?;
    let sha256 = format!("{:x}", Sha256::digest(&bytes));
    // SAFETY: loading runs the library's initialisers; that is the trust a user gives a plugin.
    let library = unsafe { Library::open(Some(&canonical), RTLD_NOW | RTLD_LOCAL) }.map_err(|e| {
        PluginError::NotSharedLibrary {
            path: path.to_path_buf(),
            cause: e.to_string(),
        }
    })?;
    // SAFETY: the symbol's type is fixed by the header.
    let entry: Result<libloading::os::unix::Symbol<LpEntryV1Fn>, _> =
        unsafe { library.get(LP_ENTRY_SYMBOL_V1) };
    let entry = match entry {
        Ok(e) => *e,
        Err(e) => {
            // A plugin built for another major exports laneplay_plugin_entry_vN instead.
            for major in (1..=16u32).filter(|m| *m != LP_ABI_MAJOR) {
                let name = format!("laneplay_plugin_entry_v{major}\0");
                // SAFETY: only probing for presence; never called.
                if unsafe { library.get::<*const c_void>(name.as_bytes()) }.is_ok() {
                    return Err(PluginError::AbiMismatch {
                        path: path.to_path_buf(),
                        plugin_major: major,
                        host_major: LP_ABI_MAJOR,
                    });
                }
            }
            return Err(PluginError::NoEntrySymbol {
                path: path.to_path_buf(),
                cause: e.to_string(),
            });
        }
    };
    // SAFETY: calling the entry is the ABI's first step; it returns a static descriptor or NULL.
    let desc_ptr = unsafe { entry() };
    let bad = |what: &str| PluginError::BadDescriptor {
        path: path.to_path_buf(),
        what: what.to_string(),
    };
    if desc_ptr.is_null() {
        return Err(bad(
            "laneplay_plugin_entry_v1 returned NULL (the plugin refused to load)",
        ));
    }
    // A descriptor may come from an older (shorter) or newer (longer) header: read only the
    // bytes both sides know and take the rest as zero (OBS-style size-stamped structs).
    // SAFETY: a non-null descriptor starts with at least struct_size and abi_major.
    let (struct_size, abi_major) = unsafe { ((*desc_ptr).struct_size, (*desc_ptr).abi_major) };
    if abi_major != LP_ABI_MAJOR {
        return Err(PluginError::AbiMismatch {
            path: path.to_path_buf(),
            plugin_major: abi_major,
            host_major: LP_ABI_MAJOR,
        });
    }
    if (struct_size as usize) < LP_PLUGIN_V1_0_SIZE {
        return Err(bad(&format!(
            "struct_size is {struct_size}, lp_plugin_v1 needs at least {LP_PLUGIN_V1_0_SIZE} (ABI 1.0)"
        )));
    }
    let desc = {
        let mut d = std::mem::MaybeUninit::<LpPluginV1>::zeroed();
        let n = (struct_size as usize).min(std::mem::size_of::<LpPluginV1>());
        // SAFETY: the plugin promises struct_size readable bytes; all-zero is a valid descriptor
        // (null pointers, no functions).
        unsafe {
            std::ptr::copy_nonoverlapping(desc_ptr.cast::<u8>(), d.as_mut_ptr().cast::<u8>(), n);
            d.assume_init()
        }
    };
    let (Some(create), Some(decide), Some(destroy)) = (desc.create, desc.decide, desc.destroy) else {
        return Err(bad("create, decide and destroy must all be set"));
    };
    let id = c_string(desc.plugin_id);
    if id.is_empty() {
        return Err(bad("plugin_id is empty"));
    }
    let trace = if desc.trace_topic.is_null() {
        None
    } else {
        let spec = TraceSpec {
            topic: c_string(desc.trace_topic),
            schema_name: c_string(desc.trace_schema_name),
            schema_encoding: c_string(desc.trace_schema_encoding),
            message_encoding: c_string(desc.trace_message_encoding),
            schema: if desc.trace_schema_data.is_null() {
                Vec::new()
            } else {
                // SAFETY: the descriptor promises trace_schema_len static bytes.
                unsafe { std::slice::from_raw_parts(desc.trace_schema_data, desc.trace_schema_len as usize) }
                    .to_vec()
            },
        };
        if !spec.topic.starts_with('/') || spec.schema_name.is_empty() || spec.message_encoding.is_empty() {
            return Err(bad(&format!(
                "trace channel needs a topic starting with '/', a schema name and a message encoding (got topic `{}`, schema `{}`, encoding `{}`)",
                spec.topic, spec.schema_name, spec.message_encoding
            )));
        }
        Some(spec)
    };
    let loaded: &'static LoadedPlugin = Box::leak(Box::new(LoadedPlugin {
        path: canonical.clone(),
        id,
        version: c_string(desc.plugin_version),
        description: c_string(desc.description),
        abi_major: desc.abi_major,
        abi_minor: desc.abi_minor,
        sha256,
        trace,
        create,
        decide,
        destroy,
        _library: library,
    }));
    reg.insert(canonical, loaded);
    Ok(loaded)
}

/// What a plugin instance is created with.
#[derive(Debug, Clone, Copy)]
pub struct CreateParams {
    pub seed: u64,
    pub lane_count: u32,
    pub lane_width_m: f64,
    pub decision_period_s: f64,
    pub physics_dt_s: f64,
}

const ERROR_CAPACITY: usize = 4096;

/// One live instance of a plugin, destroyed on drop.
pub struct PluginInstance {
    pub plugin: &'static LoadedPlugin,
    handle: *mut c_void,
    error: Vec<u8>,
    /// What the plugin's host callbacks reach through `host_ctx`.
    call: CallContext,
}

/// The host side of `lp_batch_out.host_ctx`: trace messages emitted during the last decide call
/// (reused buffers) and the vehicle names `vehicle_name` answers with.
#[derive(Debug, Default)]
struct CallContext {
    traces: TraceBuffer,
    names: Vec<CString>,
}

/// Collects `emit_trace` calls. Buffers are kept between ticks so a steady run reuses them.
#[derive(Debug, Default)]
pub struct TraceBuffer {
    messages: Vec<Vec<u8>>,
    used: usize,
}

impl TraceBuffer {
    fn clear(&mut self) {
        self.used = 0;
    }

    fn push(&mut self, bytes: &[u8]) {
        if self.used == self.messages.len() {
            self.messages.push(Vec::new());
        }
        let m = &mut self.messages[self.used];
        m.clear();
        m.extend_from_slice(bytes);
        self.used += 1;
    }

    /// The messages of the last decide call, in emission order.
    pub fn messages(&self) -> impl Iterator<Item = &[u8]> {
        self.messages[..self.used].iter().map(Vec::as_slice)
    }
}

/// The host side of `lp_batch_out.emit_trace`: copy the plugin's bytes into the instance's
/// buffer. Never unwinds into the plugin.
unsafe extern "C" fn emit_trace(host_ctx: *mut c_void, data: *const u8, len: u64) {
    if host_ctx.is_null() || (data.is_null() && len > 0) {
        return;
    }
    let _ = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        // SAFETY: host_ctx is the &mut CallContext this host passed for the current call.
        let buf = unsafe { &mut (*host_ctx.cast::<CallContext>()).traces };
        let bytes = if len == 0 {
            &[][..]
        } else {
            // SAFETY: the plugin promises `len` readable bytes for the call.
            unsafe { std::slice::from_raw_parts(data, len as usize) }
        };
        buf.push(bytes);
    }));
}

/// The host side of `lp_batch_out.vehicle_name`.
unsafe extern "C" fn vehicle_name(host_ctx: *mut c_void, vehicle_id: u64) -> *const std::ffi::c_char {
    if host_ctx.is_null() {
        return std::ptr::null();
    }
    // SAFETY: host_ctx is the CallContext this host passed for the current call; only read.
    let names = unsafe { &(*host_ctx.cast::<CallContext>()).names };
    usize::try_from(vehicle_id)
        .ok()
        .and_then(|i| names.get(i))
        .map_or(std::ptr::null(), |n| n.as_ptr())
}

impl std::fmt::Debug for PluginInstance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PluginInstance")
            .field("plugin", &self.plugin.id)
            .finish()
    }
}

impl PluginInstance {
    /// Create an instance; an error carries the plugin's own message.
    pub fn create(
        plugin: &'static LoadedPlugin,
        config_json: &str,
        params: CreateParams,
    ) -> Result<PluginInstance, String> {
        let config = CString::new(config_json).map_err(|_| "the config contains a NUL byte".to_string())?;
        let info = LpCreateInfo {
            struct_size: std::mem::size_of::<LpCreateInfo>() as u32,
            lane_count: params.lane_count,
            config_json: config.as_ptr(),
            config_len: config_json.len() as u64,
            seed: params.seed,
            decision_period_s: params.decision_period_s,
            lane_width_m: params.lane_width_m,
            physics_dt_s: params.physics_dt_s,
        };
        let mut error = vec![0u8; ERROR_CAPACITY];
        let mut buf = LpErrorBuf {
            message: error.as_mut_ptr().cast(),
            capacity: ERROR_CAPACITY as u32,
            _pad: 0,
        };
        let mut handle: *mut c_void = std::ptr::null_mut();
        // SAFETY: every pointer is valid for the call, as the header requires.
        let status = unsafe { (plugin.create)(&info, &mut handle, &mut buf) };
        if status != LP_STATUS_OK {
            return Err(take_message(&mut error, status));
        }
        if handle.is_null() {
            return Err("create returned LP_STATUS_OK but no instance".to_string());
        }
        Ok(PluginInstance {
            plugin,
            handle,
            error,
            call: CallContext::default(),
        })
    }

    /// One decide call for a batch. `decisions` must be as long as `observations`; the host
    /// presets struct_size, vehicle_id and target_lane (= current lane) as the header promises.
    pub fn decide(
        &mut self,
        step: u64,
        t_s: f64,
        observations: &[LpObservation],
        decisions: &mut [LpDecision],
        want_traces: bool,
    ) -> Result<(), String> {
        debug_assert_eq!(observations.len(), decisions.len());
        for (o, d) in observations.iter().zip(decisions.iter_mut()) {
            *d = LpDecision {
                struct_size: std::mem::size_of::<LpDecision>() as u32,
                target_lane: o.lane,
                vehicle_id: o.vehicle_id,
                ..Default::default()
            };
        }
        let input = LpBatchIn {
            struct_size: std::mem::size_of::<LpBatchIn>() as u32,
            count: observations.len() as u32,
            step,
            t_s,
            observations: observations.as_ptr(),
            observation_stride: std::mem::size_of::<LpObservation>() as u32,
            _pad: 0,
            flags: if want_traces { LP_BATCH_TRACE_WANTED } else { 0 },
            _pad2: 0,
        };
        self.call.traces.clear();
        let tracing = want_traces && self.plugin.trace.is_some();
        let mut output = LpBatchOut {
            struct_size: std::mem::size_of::<LpBatchOut>() as u32,
            count: decisions.len() as u32,
            decisions: decisions.as_mut_ptr(),
            decision_stride: std::mem::size_of::<LpDecision>() as u32,
            _pad: 0,
            host_ctx: (&mut self.call as *mut CallContext).cast(),
            emit_trace: if tracing { Some(emit_trace) } else { None },
            vehicle_name: Some(vehicle_name),
        };
        self.error[0] = 0;
        let mut buf = LpErrorBuf {
            message: self.error.as_mut_ptr().cast(),
            capacity: ERROR_CAPACITY as u32,
            _pad: 0,
        };
        // SAFETY: the buffers outlive the call and their lengths are in the batch structs.
        let status = unsafe { (self.plugin.decide)(self.handle, &input, &mut output, &mut buf) };
        if status != LP_STATUS_OK {
            return Err(take_message(&mut self.error, status));
        }
        Ok(())
    }

    /// Trace messages the plugin emitted during the last `decide`.
    pub fn traces(&self) -> &TraceBuffer {
        &self.call.traces
    }

    /// The scenario ids the `vehicle_name` callback answers with, indexed by vehicle_id. Ids
    /// with a NUL byte (the scenario forbids none, but C cannot hold them) are cut there.
    pub fn set_vehicle_names<'a>(&mut self, names: impl Iterator<Item = &'a str>) {
        self.call.names = names
            .map(|n| {
                let cut = n.split('\0').next().unwrap_or_default();
                CString::new(cut).unwrap_or_default()
            })
            .collect();
    }
}

impl Drop for PluginInstance {
    fn drop(&mut self) {
        // SAFETY: the handle came from this plugin's create and is destroyed exactly once.
        unsafe { (self.plugin.destroy)(self.handle) };
    }
}

fn take_message(buf: &mut [u8], status: LpStatus) -> String {
    let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
    let text = String::from_utf8_lossy(&buf[..end]).into_owned();
    buf[0] = 0;
    if text.is_empty() {
        format!("status {status} with no message")
    } else {
        text
    }
}

/// What is wrong with one decision, if anything.
pub fn check_decision(obs: &LpObservation, d: &LpDecision) -> Result<(), String> {
    if d.vehicle_id != obs.vehicle_id {
        return Err(format!(
            "vehicle_id {} does not echo the observation's vehicle_id {} (decision i must answer observation i)",
            d.vehicle_id, obs.vehicle_id
        ));
    }
    if d.target_lane < 1 || d.target_lane > obs.lane_count {
        return Err(format!(
            "target_lane {} is off the road: lanes are 1..={} (1 = leftmost)",
            d.target_lane, obs.lane_count
        ));
    }
    match d.long_mode {
        LP_LONG_ACCEL | LP_LONG_SPEED => {}
        other => {
            return Err(format!(
                "long_mode {other} is unknown: use LP_LONG_ACCEL (0) or LP_LONG_SPEED (1)"
            ));
        }
    }
    if !d.long_value.is_finite() {
        return Err(format!(
            "long_value is {} (must be a finite number)",
            d.long_value
        ));
    }
    if d.long_mode == LP_LONG_SPEED && d.long_value < 0.0 {
        return Err(format!(
            "long_value is a desired speed of {} m/s (must be >= 0)",
            d.long_value
        ));
    }
    if !d.lane_change_duration_s.is_finite() || d.lane_change_duration_s < 0.0 {
        return Err(format!(
            "lane_change_duration_s is {} (must be 0 for the default or a positive number of seconds)",
            d.lane_change_duration_s
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs() -> LpObservation {
        LpObservation {
            vehicle_id: 3,
            lane: 2,
            lane_count: 3,
            ..Default::default()
        }
    }

    fn ok() -> LpDecision {
        LpDecision {
            vehicle_id: 3,
            target_lane: 2,
            long_mode: LP_LONG_ACCEL,
            long_value: 0.5,
            ..Default::default()
        }
    }

    #[test]
    fn decisions_are_checked() {
        assert!(check_decision(&obs(), &ok()).is_ok());
        let bad = [
            (
                LpDecision {
                    long_value: f64::NAN,
                    ..ok()
                },
                "NaN",
            ),
            (
                LpDecision {
                    long_value: f64::INFINITY,
                    ..ok()
                },
                "inf",
            ),
            (
                LpDecision {
                    target_lane: 4,
                    ..ok()
                },
                "off the road",
            ),
            (
                LpDecision {
                    target_lane: 0,
                    ..ok()
                },
                "off the road",
            ),
            (
                LpDecision {
                    vehicle_id: 9,
                    ..ok()
                },
                "does not echo",
            ),
            (LpDecision { long_mode: 7, ..ok() }, "unknown"),
        ];
        for (d, needle) in bad {
            let e = check_decision(&obs(), &d).unwrap_err();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn unknown_bundled_name_says_where_it_looked() {
        let e = resolve("nope", &BTreeMap::new(), Path::new("."))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("liblaneplay_nope.so") && e.contains("--plugin nope=PATH"),
            "{e}"
        );
    }

    #[test]
    fn missing_and_non_library_files() {
        let e = load(Path::new("/nonexistent/libx.so")).unwrap_err().to_string();
        assert!(e.contains("does not exist"), "{e}");
        let dir = std::env::temp_dir().join(format!("laneplay-plugin-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let f = dir.join("libfake.so");
        std::fs::write(&f, b"this is not an ELF file").unwrap();
        let e = load(&f).unwrap_err().to_string();
        assert!(e.contains("not a loadable shared library"), "{e}");
    }
}
