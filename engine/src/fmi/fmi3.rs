//! The FMI 3.0 co-simulation functions the master calls, as function pointers loaded from the
//! FMU's library (their C types are `fmi3FunctionTypes.h`'s, BSD-2-Clause, Modelica
//! Association), and the logger callback that gathers the FMU's messages.

use std::ffi::{c_char, c_void};

use libloading::Library;

use super::symbol;

pub type Instance = *mut c_void;
type Env = *mut c_void;
type LogCallback =
    unsafe extern "C" fn(env: Env, status: i32, category: *const c_char, message: *const c_char);

type InstantiateCoSimulation = unsafe extern "C" fn(
    name: *const c_char,
    token: *const c_char,
    resource_path: *const c_char,
    visible: bool,
    logging_on: bool,
    event_mode_used: bool,
    early_return_allowed: bool,
    required_intermediate: *const u32,
    n_required_intermediate: usize,
    env: Env,
    log: Option<LogCallback>,
    intermediate_update: *const c_void,
) -> Instance;
type FreeInstance = unsafe extern "C" fn(Instance);
type EnterInitializationMode = unsafe extern "C" fn(Instance, bool, f64, f64, bool, f64) -> i32;
type NoArgs = unsafe extern "C" fn(Instance) -> i32;
type GetFloat64 = unsafe extern "C" fn(Instance, *const u32, usize, *mut f64, usize) -> i32;
type SetFloat64 = unsafe extern "C" fn(Instance, *const u32, usize, *const f64, usize) -> i32;
type GetInt32 = unsafe extern "C" fn(Instance, *const u32, usize, *mut i32, usize) -> i32;
type SetInt32 = unsafe extern "C" fn(Instance, *const u32, usize, *const i32, usize) -> i32;
type GetBoolean = unsafe extern "C" fn(Instance, *const u32, usize, *mut bool, usize) -> i32;
type SetBoolean = unsafe extern "C" fn(Instance, *const u32, usize, *const bool, usize) -> i32;
type DoStep =
    unsafe extern "C" fn(Instance, f64, f64, bool, *mut bool, *mut bool, *mut bool, *mut f64) -> i32;

/// The functions, loaded once per FMU.
#[derive(Clone, Copy)]
pub struct Api {
    pub instantiate: InstantiateCoSimulation,
    pub free_instance: FreeInstance,
    pub enter_initialization_mode: EnterInitializationMode,
    pub exit_initialization_mode: NoArgs,
    pub terminate: NoArgs,
    pub get_float64: GetFloat64,
    pub set_float64: SetFloat64,
    pub get_int32: GetInt32,
    pub set_int32: SetInt32,
    pub get_boolean: GetBoolean,
    pub set_boolean: SetBoolean,
    pub do_step: DoStep,
}

/// Looks up one function; `name` ends in NUL.
impl Api {
    pub fn load(library: &Library) -> Result<Api, String> {
        // SAFETY: every type is the one the FMI 3.0 header gives its name.
        unsafe {
            Ok(Api {
                instantiate: symbol(library, b"fmi3InstantiateCoSimulation\0")?,
                free_instance: symbol(library, b"fmi3FreeInstance\0")?,
                enter_initialization_mode: symbol(library, b"fmi3EnterInitializationMode\0")?,
                exit_initialization_mode: symbol(library, b"fmi3ExitInitializationMode\0")?,
                terminate: symbol(library, b"fmi3Terminate\0")?,
                get_float64: symbol(library, b"fmi3GetFloat64\0")?,
                set_float64: symbol(library, b"fmi3SetFloat64\0")?,
                get_int32: symbol(library, b"fmi3GetInt32\0")?,
                set_int32: symbol(library, b"fmi3SetInt32\0")?,
                get_boolean: symbol(library, b"fmi3GetBoolean\0")?,
                set_boolean: symbol(library, b"fmi3SetBoolean\0")?,
                do_step: symbol(library, b"fmi3DoStep\0")?,
            })
        }
    }
}

/// `fmi3LogMessageCallback`: `env` is the instance's `LogBuffer`.
pub unsafe extern "C" fn log_message(env: Env, status: i32, category: *const c_char, message: *const c_char) {
    // SAFETY: FMI 3.0 §2.3.1: the strings live for the call; `env` is what the instance was
    // created with.
    unsafe { super::log_to(env, status, category, message) }
}
