//! One FMU instance through its life: instantiated (parameters may be set), initialized over
//! an experiment's start time, stepped, terminated and freed when dropped. The two FMI
//! versions' calling conventions meet here, so the caller sees one instance whatever the FMU's
//! version; every status other than OK and Warning ends in an `FmiError` with the FMU's log.

use std::ffi::{CString, c_void};
use std::sync::Arc;

use super::{Api, FmiError, Fmu, LogBuffer, LogMessage, Status, fmi2, fmi3};

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    Instantiated,
    Initialized,
    /// After Error or Discard: only terminate and free are called.
    Failed,
    /// After Fatal: nothing more is called, not even free (FMI 2.0 §2.1.3, FMI 3.0 §2.2.4).
    Fatal,
}

/// A live FMU instance.
pub struct Instance {
    api: Api,
    handle: *mut c_void,
    fmu: String,
    name: String,
    phase: Phase,
    /// Where the FMU's logger callback writes; boxed so its address is stable.
    log: Box<LogBuffer>,
    /// FMI 2.0 keeps a pointer to its callbacks for the instance's life.
    _callbacks: Option<Box<fmi2::Callbacks>>,
    /// Messages returned Warning without a log line of their own.
    warnings: Vec<LogMessage>,
    _library: Arc<libloading::Library>,
}

impl std::fmt::Debug for Instance {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Instance")
            .field("fmu", &self.fmu)
            .field("name", &self.name)
            .field("phase", &self.phase)
            .finish_non_exhaustive()
    }
}

// SAFETY: an FMI instance may be called from any thread as long as no two calls overlap (FMI
// 3.0 §2.2.2, "Thread safety"); `&mut self` on every call guarantees that.
unsafe impl Send for Instance {}

fn c_string(fmu: &str, what: &str, s: &str) -> Result<CString, FmiError> {
    CString::new(s).map_err(|_| FmiError::Usage {
        fmu: fmu.to_string(),
        message: format!("its {what} contains a NUL byte, which C strings cannot hold"),
    })
}

impl Instance {
    pub(super) fn new(fmu: &Fmu, name: &str) -> Result<Instance, FmiError> {
        let label = fmu.path().display().to_string();
        let description = fmu.description();
        let c_name = c_string(&label, "instance name", name)?;
        let c_token = c_string(&label, "instantiation token", &description.token)?;
        let log = Box::new(LogBuffer::default());
        let env = &*log as *const LogBuffer as *mut c_void;
        let (handle, callbacks, function) = match fmu.api {
            Api::V3(api) => {
                let mut path = fmu.unpacked.resources.display().to_string();
                if !path.ends_with('/') {
                    path.push('/');
                }
                let c_path = c_string(&label, "resource path", &path)?;
                // SAFETY: FMI 3.0 §2.3.1: strings live for the call; no intermediate variables;
                // `env` is the boxed buffer, which outlives the instance.
                let handle = unsafe {
                    (api.instantiate)(
                        c_name.as_ptr(),
                        c_token.as_ptr(),
                        c_path.as_ptr(),
                        false,
                        true,
                        false,
                        false,
                        std::ptr::null(),
                        0,
                        env,
                        Some(fmi3::log_message),
                        std::ptr::null(),
                    )
                };
                (handle, None, "fmi3InstantiateCoSimulation")
            }
            Api::V2(api) => {
                let uri = fmi2::file_uri(&fmu.unpacked.resources);
                let c_uri = c_string(&label, "resource location", &uri)?;
                let callbacks = Box::new(fmi2::Callbacks::new(&*log));
                // SAFETY: FMI 2.0 §2.1.5; the callbacks are boxed and kept for the instance's life.
                let handle = unsafe {
                    (api.instantiate)(
                        c_name.as_ptr(),
                        fmi2::CO_SIMULATION,
                        c_token.as_ptr(),
                        c_uri.as_ptr(),
                        &*callbacks,
                        0,
                        1,
                    )
                };
                (handle, Some(callbacks), "fmi2Instantiate")
            }
        };
        if handle.is_null() {
            return Err(FmiError::Ended {
                fmu: label,
                instance: name.to_string(),
                message: format!("{function} returned no instance"),
                log: log.take().0,
            });
        }
        Ok(Instance {
            api: fmu.api,
            handle,
            fmu: label,
            name: name.to_string(),
            phase: Phase::Instantiated,
            log,
            _callbacks: callbacks,
            warnings: Vec::new(),
            _library: Arc::clone(&fmu.library),
        })
    }

    /// The FMU file this instance is of, as opened.
    pub fn fmu(&self) -> &str {
        &self.fmu
    }

    /// The FMU's messages since the last call (and any warning it returned without one).
    pub fn take_log(&mut self) -> Vec<LogMessage> {
        if self.warnings.is_empty() && self.log.is_empty() {
            return Vec::new();
        }
        let (mut messages, dropped) = self.log.take();
        if dropped > 0 {
            messages.insert(
                0,
                LogMessage {
                    status: Status::Warning,
                    category: "laneplay".into(),
                    message: format!("{dropped} earlier messages were dropped"),
                },
            );
        }
        messages.append(&mut self.warnings);
        messages
    }

    fn usable(&self, function: &'static str) -> Result<(), FmiError> {
        match self.phase {
            Phase::Instantiated | Phase::Initialized => Ok(()),
            Phase::Failed | Phase::Fatal => Err(FmiError::Usage {
                fmu: self.fmu.clone(),
                message: format!("{function} on instance {} after it failed", self.name),
            }),
        }
    }

    /// OK and Warning go on; anything else fails the instance.
    fn check(&mut self, code: i32, function: &'static str, at: Option<f64>) -> Result<(), FmiError> {
        let status = Status::from_code(code);
        match status {
            Status::Ok => Ok(()),
            Status::Warning => {
                if self.log.is_empty() {
                    self.warnings.push(LogMessage {
                        status,
                        category: "laneplay".into(),
                        message: format!("{function} returned Warning and logged nothing"),
                    });
                }
                Ok(())
            }
            _ => {
                self.phase = if status == Status::Fatal {
                    Phase::Fatal
                } else {
                    Phase::Failed
                };
                Err(FmiError::Call {
                    fmu: self.fmu.clone(),
                    instance: self.name.clone(),
                    function,
                    status,
                    at,
                    log: self.take_log(),
                })
            }
        }
    }

    fn lengths(&self, vrs: usize, values: usize) -> Result<(), FmiError> {
        if vrs == values {
            return Ok(());
        }
        Err(FmiError::Usage {
            fmu: self.fmu.clone(),
            message: format!("{vrs} value references but {values} values"),
        })
    }

    pub fn set_f64(&mut self, vrs: &[u32], values: &[f64]) -> Result<(), FmiError> {
        self.usable("set Float64")?;
        self.lengths(vrs.len(), values.len())?;
        let (code, function) = match self.api {
            // SAFETY: the slices are as long as the counts passed.
            Api::V3(api) => (
                unsafe {
                    (api.set_float64)(
                        self.handle,
                        vrs.as_ptr(),
                        vrs.len(),
                        values.as_ptr(),
                        values.len(),
                    )
                },
                "fmi3SetFloat64",
            ),
            Api::V2(api) => (
                unsafe { (api.set_real)(self.handle, vrs.as_ptr(), vrs.len(), values.as_ptr()) },
                "fmi2SetReal",
            ),
        };
        self.check(code, function, None)
    }

    pub fn get_f64(&mut self, vrs: &[u32], values: &mut [f64]) -> Result<(), FmiError> {
        self.usable("get Float64")?;
        self.lengths(vrs.len(), values.len())?;
        let (code, function) = match self.api {
            // SAFETY: the slices are as long as the counts passed.
            Api::V3(api) => (
                unsafe {
                    (api.get_float64)(
                        self.handle,
                        vrs.as_ptr(),
                        vrs.len(),
                        values.as_mut_ptr(),
                        values.len(),
                    )
                },
                "fmi3GetFloat64",
            ),
            Api::V2(api) => (
                unsafe { (api.get_real)(self.handle, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()) },
                "fmi2GetReal",
            ),
        };
        self.check(code, function, None)
    }

    pub fn set_i32(&mut self, vrs: &[u32], values: &[i32]) -> Result<(), FmiError> {
        self.usable("set Int32")?;
        self.lengths(vrs.len(), values.len())?;
        let (code, function) = match self.api {
            // SAFETY: the slices are as long as the counts passed.
            Api::V3(api) => (
                unsafe {
                    (api.set_int32)(
                        self.handle,
                        vrs.as_ptr(),
                        vrs.len(),
                        values.as_ptr(),
                        values.len(),
                    )
                },
                "fmi3SetInt32",
            ),
            Api::V2(api) => (
                unsafe { (api.set_integer)(self.handle, vrs.as_ptr(), vrs.len(), values.as_ptr()) },
                "fmi2SetInteger",
            ),
        };
        self.check(code, function, None)
    }

    pub fn get_i32(&mut self, vrs: &[u32], values: &mut [i32]) -> Result<(), FmiError> {
        self.usable("get Int32")?;
        self.lengths(vrs.len(), values.len())?;
        let (code, function) = match self.api {
            // SAFETY: the slices are as long as the counts passed.
            Api::V3(api) => (
                unsafe {
                    (api.get_int32)(
                        self.handle,
                        vrs.as_ptr(),
                        vrs.len(),
                        values.as_mut_ptr(),
                        values.len(),
                    )
                },
                "fmi3GetInt32",
            ),
            Api::V2(api) => (
                unsafe { (api.get_integer)(self.handle, vrs.as_ptr(), vrs.len(), values.as_mut_ptr()) },
                "fmi2GetInteger",
            ),
        };
        self.check(code, function, None)
    }

    pub fn get_bool(&mut self, vrs: &[u32], values: &mut [bool]) -> Result<(), FmiError> {
        self.usable("get Boolean")?;
        self.lengths(vrs.len(), values.len())?;
        let (code, function) = match self.api {
            // SAFETY: the slices are as long as the counts passed.
            Api::V3(api) => (
                unsafe {
                    (api.get_boolean)(
                        self.handle,
                        vrs.as_ptr(),
                        vrs.len(),
                        values.as_mut_ptr(),
                        values.len(),
                    )
                },
                "fmi3GetBoolean",
            ),
            Api::V2(api) => {
                // FMI 2.0's Boolean is a C int.
                let mut ints = vec![0i32; values.len()];
                let code =
                    unsafe { (api.get_boolean)(self.handle, vrs.as_ptr(), vrs.len(), ints.as_mut_ptr()) };
                for (b, i) in values.iter_mut().zip(&ints) {
                    *b = *i != 0;
                }
                (code, "fmi2GetBoolean")
            }
        };
        self.check(code, function, None)
    }

    pub fn set_bool(&mut self, vrs: &[u32], values: &[bool]) -> Result<(), FmiError> {
        self.usable("set Boolean")?;
        self.lengths(vrs.len(), values.len())?;
        let (code, function) = match self.api {
            // SAFETY: the slices are as long as the counts passed.
            Api::V3(api) => (
                unsafe {
                    (api.set_boolean)(
                        self.handle,
                        vrs.as_ptr(),
                        vrs.len(),
                        values.as_ptr(),
                        values.len(),
                    )
                },
                "fmi3SetBoolean",
            ),
            Api::V2(api) => {
                // FMI 2.0's Boolean is a C int.
                let ints: Vec<i32> = values.iter().map(|&b| i32::from(b)).collect();
                (
                    unsafe { (api.set_boolean)(self.handle, vrs.as_ptr(), vrs.len(), ints.as_ptr()) },
                    "fmi2SetBoolean",
                )
            }
        };
        self.check(code, function, None)
    }

    /// Enters and leaves initialization mode over an experiment from `start` (to `stop`, with
    /// `tolerance`, where given). Parameters are set before; outputs can be read after.
    pub fn initialize(
        &mut self,
        start: f64,
        stop: Option<f64>,
        tolerance: Option<f64>,
    ) -> Result<(), FmiError> {
        self.usable("initialize")?;
        let (tol_on, tol) = (tolerance.is_some(), tolerance.unwrap_or(0.0));
        let (stop_on, stop) = (stop.is_some(), stop.unwrap_or(0.0));
        match self.api {
            Api::V3(api) => {
                // SAFETY: a live instance in the instantiated state.
                let code = unsafe {
                    (api.enter_initialization_mode)(self.handle, tol_on, tol, start, stop_on, stop)
                };
                self.check(code, "fmi3EnterInitializationMode", Some(start))?;
                let code = unsafe { (api.exit_initialization_mode)(self.handle) };
                self.check(code, "fmi3ExitInitializationMode", Some(start))?;
            }
            Api::V2(api) => {
                // SAFETY: a live instance in the instantiated state.
                let code = unsafe {
                    (api.setup_experiment)(
                        self.handle,
                        i32::from(tol_on),
                        tol,
                        start,
                        i32::from(stop_on),
                        stop,
                    )
                };
                self.check(code, "fmi2SetupExperiment", Some(start))?;
                let code = unsafe { (api.enter_initialization_mode)(self.handle) };
                self.check(code, "fmi2EnterInitializationMode", Some(start))?;
                let code = unsafe { (api.exit_initialization_mode)(self.handle) };
                self.check(code, "fmi2ExitInitializationMode", Some(start))?;
            }
        }
        self.phase = Phase::Initialized;
        Ok(())
    }

    /// One communication step from `t` over `h`. A discarded step, an early return or an FMU
    /// that asks to end the simulation is an error: laneplay's step cannot be redone.
    pub fn do_step(&mut self, t: f64, h: f64) -> Result<(), FmiError> {
        if self.phase != Phase::Initialized {
            self.usable("doStep")?;
            return Err(FmiError::Usage {
                fmu: self.fmu.clone(),
                message: format!("doStep on instance {} before it was initialized", self.name),
            });
        }
        match self.api {
            Api::V3(api) => {
                let (mut event, mut terminate, mut early, mut last) = (false, false, false, t);
                // SAFETY: a live, initialized instance; the out-pointers are valid locals.
                let code = unsafe {
                    (api.do_step)(
                        self.handle,
                        t,
                        h,
                        true,
                        &mut event,
                        &mut terminate,
                        &mut early,
                        &mut last,
                    )
                };
                self.check(code, "fmi3DoStep", Some(t))?;
                if terminate || early {
                    self.phase = Phase::Failed;
                    let why = if terminate {
                        "asked to end the simulation"
                    } else {
                        "returned early from its step"
                    };
                    return Err(FmiError::Ended {
                        fmu: self.fmu.clone(),
                        instance: self.name.clone(),
                        message: format!("fmi3DoStep from t = {t} s over {h} s {why} at t = {last} s"),
                        log: self.take_log(),
                    });
                }
            }
            Api::V2(api) => {
                // SAFETY: a live, initialized instance.
                let code = unsafe { (api.do_step)(self.handle, t, h, 1) };
                if Status::from_code(code) == Status::Discard {
                    let mut note = String::new();
                    if let Some(f) = api.get_real_status {
                        let mut last = f64::NAN;
                        // SAFETY: a live instance; a valid out-pointer.
                        if unsafe { f(self.handle, fmi2::LAST_SUCCESSFUL_TIME, &mut last) } == 0 {
                            note.push_str(&format!("; its last successful time was {last} s"));
                        }
                    }
                    if let Some(f) = api.get_boolean_status {
                        let mut ended = 0;
                        // SAFETY: as above.
                        if unsafe { f(self.handle, fmi2::TERMINATED, &mut ended) } == 0 && ended != 0 {
                            note.push_str("; it asked to end the simulation");
                        }
                    }
                    self.log.push(
                        Status::Discard,
                        "laneplay".into(),
                        format!("the step was discarded{note}"),
                    );
                }
                self.check(code, "fmi2DoStep", Some(t))?;
            }
        }
        Ok(())
    }
}

impl Drop for Instance {
    fn drop(&mut self) {
        if self.phase == Phase::Fatal {
            return;
        }
        // SAFETY: a live instance, freed once; terminate only after initialization.
        unsafe {
            match self.api {
                Api::V3(api) => {
                    if self.phase != Phase::Instantiated {
                        (api.terminate)(self.handle);
                    }
                    (api.free_instance)(self.handle);
                }
                Api::V2(api) => {
                    if self.phase != Phase::Instantiated {
                        (api.terminate)(self.handle);
                    }
                    (api.free_instance)(self.handle);
                }
            }
        }
    }
}
