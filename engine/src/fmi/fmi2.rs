//! The FMI 2.0 co-simulation functions the master calls, as function pointers loaded from the
//! FMU's library (their C types are `fmi2FunctionTypes.h`'s, BSD-2-Clause, Modelica
//! Association), and the callbacks an FMI 2.0 instance is given. Its logger is variadic, so a
//! few lines of C (`fmi2_logger.c`) format the message and call `laneplay_fmi2_log` here.

use std::ffi::{c_char, c_void};

use libloading::Library;

use super::{LogBuffer, symbol};

pub type Component = *mut c_void;
type Env = *mut c_void;

/// `fmi2Type`'s co-simulation value.
pub const CO_SIMULATION: i32 = 1;
/// `fmi2StatusKind`'s `fmi2Terminated` and `fmi2LastSuccessfulTime`.
pub const TERMINATED: i32 = 3;
pub const LAST_SUCCESSFUL_TIME: i32 = 2;

unsafe extern "C" {
    /// fmi2_logger.c: formats and forwards to `laneplay_fmi2_log`.
    fn laneplay_fmi2_logger(
        env: Env,
        instance: *const c_char,
        status: i32,
        category: *const c_char,
        message: *const c_char,
        ...
    );
    fn calloc(n: usize, size: usize) -> *mut c_void;
    fn free(p: *mut c_void);
}

/// `fmi2CallbackFunctions`; the instance keeps a pointer to it, so it lives as long as the instance.
#[repr(C)]
pub struct Callbacks {
    logger: unsafe extern "C" fn(Env, *const c_char, i32, *const c_char, *const c_char, ...),
    allocate: unsafe extern "C" fn(usize, usize) -> *mut c_void,
    free: unsafe extern "C" fn(*mut c_void),
    step_finished: *const c_void,
    env: Env,
}

impl Callbacks {
    /// Callbacks whose logger writes into `buffer`.
    pub fn new(buffer: *const LogBuffer) -> Callbacks {
        Callbacks {
            logger: laneplay_fmi2_logger,
            allocate: calloc,
            free,
            step_finished: std::ptr::null(),
            env: buffer as Env,
        }
    }
}

type Instantiate = unsafe extern "C" fn(
    *const c_char,
    i32,
    *const c_char,
    *const c_char,
    *const Callbacks,
    i32,
    i32,
) -> Component;
type FreeInstance = unsafe extern "C" fn(Component);
type SetupExperiment = unsafe extern "C" fn(Component, i32, f64, f64, i32, f64) -> i32;
type NoArgs = unsafe extern "C" fn(Component) -> i32;
type GetReal = unsafe extern "C" fn(Component, *const u32, usize, *mut f64) -> i32;
type SetReal = unsafe extern "C" fn(Component, *const u32, usize, *const f64) -> i32;
type GetInteger = unsafe extern "C" fn(Component, *const u32, usize, *mut i32) -> i32;
type SetInteger = unsafe extern "C" fn(Component, *const u32, usize, *const i32) -> i32;
type DoStep = unsafe extern "C" fn(Component, f64, f64, i32) -> i32;
type GetBooleanStatus = unsafe extern "C" fn(Component, i32, *mut i32) -> i32;
type GetRealStatus = unsafe extern "C" fn(Component, i32, *mut f64) -> i32;

/// The functions, loaded once per FMU. FMI 2.0's Boolean is a C int, so Integer's functions
/// serve it too.
#[derive(Clone, Copy)]
pub struct Api {
    pub instantiate: Instantiate,
    pub free_instance: FreeInstance,
    pub setup_experiment: SetupExperiment,
    pub enter_initialization_mode: NoArgs,
    pub exit_initialization_mode: NoArgs,
    pub terminate: NoArgs,
    pub get_real: GetReal,
    pub set_real: SetReal,
    pub get_integer: GetInteger,
    pub set_integer: SetInteger,
    pub get_boolean: GetInteger,
    pub set_boolean: SetInteger,
    pub do_step: DoStep,
    pub get_boolean_status: Option<GetBooleanStatus>,
    pub get_real_status: Option<GetRealStatus>,
}

impl Api {
    pub fn load(library: &Library) -> Result<Api, String> {
        // SAFETY: every type is the one the FMI 2.0 header gives its name.
        unsafe {
            Ok(Api {
                instantiate: symbol(library, b"fmi2Instantiate\0")?,
                free_instance: symbol(library, b"fmi2FreeInstance\0")?,
                setup_experiment: symbol(library, b"fmi2SetupExperiment\0")?,
                enter_initialization_mode: symbol(library, b"fmi2EnterInitializationMode\0")?,
                exit_initialization_mode: symbol(library, b"fmi2ExitInitializationMode\0")?,
                terminate: symbol(library, b"fmi2Terminate\0")?,
                get_real: symbol(library, b"fmi2GetReal\0")?,
                set_real: symbol(library, b"fmi2SetReal\0")?,
                get_integer: symbol(library, b"fmi2GetInteger\0")?,
                set_integer: symbol(library, b"fmi2SetInteger\0")?,
                get_boolean: symbol(library, b"fmi2GetBoolean\0")?,
                set_boolean: symbol(library, b"fmi2SetBoolean\0")?,
                do_step: symbol(library, b"fmi2DoStep\0")?,
                // Only asked after a discarded step, to say whether the FMU ended and when.
                get_boolean_status: symbol(library, b"fmi2GetBooleanStatus\0").ok(),
                get_real_status: symbol(library, b"fmi2GetRealStatus\0").ok(),
            })
        }
    }
}

/// Called by fmi2_logger.c with the formatted message; `env` is the instance's `LogBuffer`.
#[unsafe(no_mangle)]
pub unsafe extern "C" fn laneplay_fmi2_log(
    env: Env,
    status: i32,
    category: *const c_char,
    message: *const c_char,
) {
    // SAFETY: fmi2_logger.c passes the instance's environment and strings that live for the call.
    unsafe { super::log_to(env, status, category, message) }
}

/// A file URI for FMI 2.0's `fmuResourceLocation` (RFC 8089; bytes outside the unreserved set
/// percent-encoded).
pub fn file_uri(path: &std::path::Path) -> String {
    use std::os::unix::ffi::OsStrExt;
    let mut uri = String::from("file://");
    for &b in path.as_os_str().as_bytes() {
        if b.is_ascii_alphanumeric() || b"-._~/".contains(&b) {
            uri.push(char::from(b));
        } else {
            uri.push_str(&format!("%{b:02X}"));
        }
    }
    if !uri.ends_with('/') {
        uri.push('/');
    }
    uri
}

#[cfg(test)]
mod tests {
    #[test]
    fn resource_locations_are_file_uris() {
        let p = std::path::Path::new("/tmp/laneplay fmu/résources");
        assert_eq!(super::file_uri(p), "file:///tmp/laneplay%20fmu/r%C3%A9sources/");
    }
}
