//! What the host guards around every call into a plugin in this process: the floating-point
//! environment (a plugin that changes the rounding mode or flushes denormals would silently
//! change every vehicle's physics), one line naming the plugin and the step when a plugin
//! crashes or exits the process (the process cannot survive that; the line is written with
//! async-signal-safe calls only), and the process's resident memory (so a leak stops the run
//! with a message instead of the machine).

use std::cell::Cell;
use std::ffi::CString;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Once, OnceLock};

/// The floating-point control state of this thread: rounding mode, flush-to-zero and
/// denormals-are-zero, exception masks. Status flags (which ordinary arithmetic sets) are not
/// part of it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FpEnv {
    #[cfg(target_arch = "x86_64")]
    mxcsr: u32,
    #[cfg(target_arch = "x86_64")]
    x87: u16,
    #[cfg(target_arch = "aarch64")]
    fpcr: u64,
}

#[cfg(target_arch = "x86_64")]
const MXCSR_STATUS_FLAGS: u32 = 0x3f;

impl FpEnv {
    /// The current thread's control state.
    pub fn current() -> FpEnv {
        #[cfg(target_arch = "x86_64")]
        {
            let mut mxcsr: u32 = 0;
            let mut x87: u16 = 0;
            // SAFETY: both store the control registers into the given locals; nothing else.
            unsafe {
                std::arch::asm!("stmxcsr [{}]", in(reg) &mut mxcsr, options(nostack));
                std::arch::asm!("fnstcw [{}]", in(reg) &mut x87, options(nostack));
            }
            FpEnv {
                mxcsr: mxcsr & !MXCSR_STATUS_FLAGS,
                x87,
            }
        }
        #[cfg(target_arch = "aarch64")]
        {
            let fpcr: u64;
            // SAFETY: reads the control register.
            unsafe { std::arch::asm!("mrs {}, fpcr", out(reg) fpcr, options(nomem, nostack)) };
            FpEnv { fpcr }
        }
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        FpEnv {}
    }

    /// Put this state back on the current thread.
    pub fn restore(self) {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: loads control values that were read from these registers.
        unsafe {
            std::arch::asm!("ldmxcsr [{}]", in(reg) &self.mxcsr, options(nostack));
            std::arch::asm!("fldcw [{}]", in(reg) &self.x87, options(nostack));
        }
        #[cfg(target_arch = "aarch64")]
        // SAFETY: writes back a value read from the register.
        unsafe {
            std::arch::asm!("msr fpcr, {}", in(reg) self.fpcr, options(nomem, nostack))
        };
    }

    /// What differs from `before`, for people ("rounding mode upward, flush-to-zero on").
    pub fn describe_change(self, before: FpEnv) -> String {
        #[cfg(target_arch = "x86_64")]
        {
            let rounding = |m: u32| match (m >> 13) & 3 {
                0 => "to nearest",
                1 => "downward",
                2 => "upward",
                _ => "toward zero",
            };
            let mut parts = Vec::new();
            if (self.mxcsr ^ before.mxcsr) & 0x6000 != 0 || (self.x87 ^ before.x87) & 0x0c00 != 0 {
                parts.push(format!("rounding mode {}", rounding(self.mxcsr)));
            }
            if (self.mxcsr ^ before.mxcsr) & 0x8000 != 0 {
                parts.push(format!("flush-to-zero {}", on_off(self.mxcsr & 0x8000 != 0)));
            }
            if (self.mxcsr ^ before.mxcsr) & 0x40 != 0 {
                parts.push(format!("denormals-are-zero {}", on_off(self.mxcsr & 0x40 != 0)));
            }
            if parts.is_empty() {
                parts.push(format!(
                    "MXCSR {:#06x} -> {:#06x}, x87 control word {:#06x} -> {:#06x}",
                    before.mxcsr, self.mxcsr, before.x87, self.x87
                ));
            }
            parts.join(", ")
        }
        #[cfg(target_arch = "aarch64")]
        {
            format!("FPCR {:#x} -> {:#x}", before.fpcr, self.fpcr)
        }
        #[cfg(not(any(target_arch = "x86_64", target_arch = "aarch64")))]
        {
            let _ = before;
            String::new()
        }
    }
}

#[cfg(target_arch = "x86_64")]
fn on_off(on: bool) -> &'static str {
    if on { "on" } else { "off" }
}

/// Resident memory of process `pid` (None: this one), bytes, from /proc; None where that
/// cannot be read. Reads into a stack buffer: no allocation, so a step stays allocation-free.
pub fn resident_bytes(pid: Option<u32>) -> Option<u64> {
    use std::io::{Read, Write};
    let mut path = [0u8; 32];
    let path = match pid {
        None => "/proc/self/statm",
        Some(pid) => {
            let mut w = &mut path[..];
            write!(w, "/proc/{pid}/statm").ok()?;
            let n = 32 - w.len();
            std::str::from_utf8(&path[..n]).ok()?
        }
    };
    let mut buf = [0u8; 128];
    let n = std::fs::File::open(path).ok()?.read(&mut buf).ok()?;
    let text = std::str::from_utf8(&buf[..n]).ok()?;
    let pages: u64 = text.split_whitespace().nth(1)?.parse().ok()?;
    Some(pages * page_size())
}

/// Peak resident memory of this process so far, bytes: one system call (getrusage), no file,
/// so it can be read around every plugin call.
pub fn peak_resident_bytes() -> Option<u64> {
    // SAFETY: getrusage fills the zeroed struct it is given.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    let ok = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) } == 0;
    ok.then(|| u64::try_from(usage.ru_maxrss).unwrap_or(0) * 1024)
}

fn page_size() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    u64::try_from(n).unwrap_or(4096)
}

/// Which call of a plugin is under way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Phase {
    Create = 1,
    Decide = 2,
    Destroy = 3,
    /// An FMU's step (`sim::fmu`): the same guard and watchdog serve FMUs.
    Step = 4,
}

impl Phase {
    pub(super) fn from_u8(v: u8) -> Option<Phase> {
        match v {
            1 => Some(Phase::Create),
            2 => Some(Phase::Decide),
            3 => Some(Phase::Destroy),
            4 => Some(Phase::Step),
            _ => None,
        }
    }
}

/// A call under way, as a report names it: "plugin X (libx.so) in decide at step S (t = T s)".
/// Kept as fields and written out only when a report needs it, by hand, without `core::fmt` or
/// allocation, so a signal handler can write it and a call costs a few stores.
#[derive(Debug, Clone, Copy)]
pub struct Site {
    /// "plugin X (libx.so)": owned by the instance, alive while its call is.
    name: *const u8,
    name_len: usize,
    phase: Phase,
    step: u64,
    t_s: f64,
}

impl Site {
    pub fn new(name: &str, phase: Phase, step: u64, t_s: f64) -> Site {
        Site {
            name: name.as_ptr(),
            name_len: name.len(),
            phase,
            step,
            t_s,
        }
    }

    /// Write the site into `buf`; the bytes written.
    pub fn write_into(&self, buf: &mut [u8]) -> usize {
        // SAFETY: the name lives as long as the instance whose call this is.
        let name = unsafe { std::slice::from_raw_parts(self.name, self.name_len) };
        write_site(buf, name, self.phase, self.step, self.t_s)
    }
}

/// "NAME in PHASE[ at step S (t = T s)]" into `buf`, by hand (async-signal-safe).
pub(super) fn write_site(buf: &mut [u8], name: &[u8], phase: Phase, step: u64, t_s: f64) -> usize {
    let mut w = Out { buf, n: 0 };
    w.put(name);
    match phase {
        Phase::Create => w.put(b" in create"),
        Phase::Destroy => w.put(b" in destroy"),
        Phase::Decide | Phase::Step => {
            w.put(if phase == Phase::Step {
                b" in doStep at step "
            } else {
                b" in decide at step "
            });
            w.num(step);
            w.put(b" (t = ");
            let centis = (t_s.max(0.0) * 100.0).round() as u64;
            w.num(centis / 100);
            w.put(b".");
            w.put(&[b'0' + (centis % 100 / 10) as u8, b'0' + (centis % 10) as u8]);
            w.put(b" s)");
        }
    }
    w.n
}

struct Out<'a> {
    buf: &'a mut [u8],
    n: usize,
}

impl Out<'_> {
    fn put(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if self.n < self.buf.len() {
                self.buf[self.n] = b;
                self.n += 1;
            }
        }
    }

    fn num(&mut self, mut v: u64) {
        let mut digits = [0u8; 20];
        let mut k = digits.len();
        loop {
            k -= 1;
            digits[k] = b'0' + (v % 10) as u8;
            v /= 10;
            if v == 0 {
                break;
            }
        }
        self.put(&digits[k..]);
    }
}

thread_local! {
    /// The call under way on this thread, if any.
    static SITE: Cell<Option<Site>> = const { Cell::new(None) };
}

/// Marks a call as under way on this thread for the crash report, until dropped.
pub struct CallSite;

impl CallSite {
    pub fn enter(site: Site) -> CallSite {
        install_crash_report();
        SITE.with(|s| s.set(Some(site)));
        CallSite
    }
}

impl Drop for CallSite {
    fn drop(&mut self) {
        SITE.with(|s| s.set(None));
    }
}

/// The documented exit code of a process a plugin crashed or exited inside a call.
pub const EXIT_PLUGIN_KILLED_PROCESS: i32 = 70;

static INSTALL: Once = Once::new();

/// Set in an isolated plugin's process: there the host reports the signal or exit status from
/// outside, so the process must die of what killed it.
static NO_CRASH_REPORT: AtomicBool = AtomicBool::new(false);

/// Never install the crash report in this process.
pub fn disable_crash_report() {
    NO_CRASH_REPORT.store(true, Ordering::SeqCst);
}

/// The previous handlers, called when a fatal signal is not a plugin's (Rust's own stack
/// overflow report, a debugger's).
static mut PREVIOUS: [Option<libc::sigaction>; 5] = [None; 5];
const FATAL: [libc::c_int; 5] = [
    libc::SIGSEGV,
    libc::SIGBUS,
    libc::SIGILL,
    libc::SIGFPE,
    libc::SIGABRT,
];

/// Install, once per process, the handlers that report a plugin that crashes (a fatal signal)
/// or calls `exit` during a call.
fn install_crash_report() {
    if NO_CRASH_REPORT.load(Ordering::Relaxed) {
        return;
    }
    INSTALL.call_once(|| {
        for (k, &signal) in FATAL.iter().enumerate() {
            // SAFETY: sigaction with a zeroed struct and a handler of the SA_SIGINFO signature;
            // PREVIOUS is written only here, before any handler can run.
            unsafe {
                let mut action: libc::sigaction = std::mem::zeroed();
                action.sa_sigaction = on_fatal_signal as *const () as usize;
                action.sa_flags = libc::SA_SIGINFO | libc::SA_ONSTACK;
                libc::sigemptyset(&mut action.sa_mask);
                let mut old: libc::sigaction = std::mem::zeroed();
                if libc::sigaction(signal, &action, &mut old) == 0 {
                    (*std::ptr::addr_of_mut!(PREVIOUS))[k] = Some(old);
                }
            }
        }
        // SAFETY: registering a plain extern "C" fn.
        unsafe { libc::atexit(on_exit) };
    });
}

/// Write the report line with write(2) only.
/// Logs being written in this process: the crash report says where the log so far is only
/// when there is one.
static UNFINISHED_LOGS: AtomicUsize = AtomicUsize::new(0);

/// A log file was opened (`true`) or finished (`false`).
pub fn log_opened(open: bool) {
    if open {
        UNFINISHED_LOGS.fetch_add(1, Ordering::Relaxed);
    } else {
        UNFINISHED_LOGS.fetch_sub(1, Ordering::Relaxed);
    }
}

/// Where to write the run's summary if a plugin crashes the process (`--summary-json`).
static CRASH_SUMMARY: OnceLock<CString> = OnceLock::new();

/// If a plugin crashes or exits the process, also write `{"outcome": "failed", "reason": ...}`
/// to `path` (with open(2) and write(2), from the signal handler).
pub fn summary_on_crash(path: &std::path::Path) {
    use std::os::unix::ffi::OsStrExt;
    if let Ok(c) = CString::new(path.as_os_str().as_bytes()) {
        let _ = CRASH_SUMMARY.set(c);
    }
}

/// The crash summary, by hand: JSON-escape what needs it (quotes, backslashes, control bytes).
fn write_crash_summary(site: &[u8], what: &[u8]) {
    let Some(path) = CRASH_SUMMARY.get() else { return };
    let mut buf = [0u8; 1024];
    let mut w = Out { buf: &mut buf, n: 0 };
    w.put(b"{\n  \"outcome\": \"failed\",\n  \"reason\": \"");
    for part in [site, b": ", what] {
        for &b in part {
            match b {
                b'"' | b'\\' => w.put(&[b'\\', b]),
                0..=0x1f => w.put(b" "),
                _ => w.put(&[b]),
            }
        }
    }
    w.put(b"\"\n}\n");
    let n = w.n;
    // SAFETY: open(2), write(2) and close(2) are async-signal-safe; the buffers are valid.
    unsafe {
        let fd = libc::open(
            path.as_ptr(),
            libc::O_WRONLY | libc::O_CREAT | libc::O_TRUNC,
            0o644,
        );
        if fd >= 0 {
            libc::write(fd, buf.as_ptr().cast(), n);
            libc::close(fd);
        }
    }
}

fn report(what: &[u8]) -> bool {
    let Some(site) = SITE.try_with(Cell::get).ok().flatten() else {
        return false;
    };
    let mut line = [0u8; 512];
    let n = site.write_into(&mut line);
    write_crash_summary(&line[..n], what);
    let log: &[u8] = if UNFINISHED_LOGS.load(Ordering::Relaxed) > 0 {
        b"; the log so far is in its .partial file (laneplay recover)\n"
    } else {
        b"\n"
    };
    let help: &[u8] = if site.phase == Phase::Step {
        b"; the process cannot go on\n  help: an FMU runs in laneplay's process; debug it on its own (fmusim, FMPy) or with gdb"
    } else {
        b"; the process cannot go on\n  help: run it with isolation = \"process\" (or --isolate) to keep the log and get a clear error"
    };
    let parts: [&[u8]; 6] = [b"\nerror: ", &line[..n], b": ", what, help, log];
    for p in parts {
        // SAFETY: write(2) is async-signal-safe; the buffers are valid.
        unsafe { libc::write(2, p.as_ptr().cast(), p.len()) };
    }
    true
}

extern "C" fn on_fatal_signal(signal: libc::c_int, info: *mut libc::siginfo_t, ctx: *mut libc::c_void) {
    let what: &[u8] = match signal {
        libc::SIGSEGV => b"it crashed (SIGSEGV, a bad memory access)",
        libc::SIGBUS => b"it crashed (SIGBUS)",
        libc::SIGILL => b"it crashed (SIGILL, an illegal instruction)",
        libc::SIGFPE => b"it crashed (SIGFPE)",
        _ => b"it aborted (SIGABRT: abort() or a failed assertion)",
    };
    if report(what) {
        // SAFETY: _exit is async-signal-safe.
        unsafe { libc::_exit(EXIT_PLUGIN_KILLED_PROCESS) };
    }
    // Not a plugin's: hand it to whoever handled it before, or die of it.
    let k = FATAL.iter().position(|&s| s == signal).unwrap_or(0);
    // SAFETY: PREVIOUS was written before the handler was installed and never again.
    let previous = unsafe { (*std::ptr::addr_of!(PREVIOUS))[k] };
    // SAFETY: calling the previous handler as it was registered, or restoring the default and
    // re-raising; both are what the signal would have done without us.
    unsafe {
        match previous {
            Some(old) if old.sa_sigaction != libc::SIG_DFL && old.sa_sigaction != libc::SIG_IGN => {
                if old.sa_flags & libc::SA_SIGINFO != 0 {
                    let f: extern "C" fn(libc::c_int, *mut libc::siginfo_t, *mut libc::c_void) =
                        std::mem::transmute(old.sa_sigaction);
                    f(signal, info, ctx);
                } else {
                    let f: extern "C" fn(libc::c_int) = std::mem::transmute(old.sa_sigaction);
                    f(signal);
                }
            }
            _ => {
                libc::signal(signal, libc::SIG_DFL);
                libc::raise(signal);
            }
        }
    }
}

extern "C" fn on_exit() {
    if report(b"it called exit()") {
        // SAFETY: ends the process with the documented code instead of the plugin's.
        unsafe { libc::_exit(EXIT_PLUGIN_KILLED_PROCESS) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_changed_rounding_mode_is_seen_and_put_back() {
        let before = FpEnv::current();
        assert_eq!(before, FpEnv::current(), "reading it changes nothing");
        let _ = 1.0f64 / 3.0; // sets the inexact status flag, which is not part of the state
        assert_eq!(before, FpEnv::current());
        unsafe extern "C" {
            fn fesetround(mode: libc::c_int) -> libc::c_int;
        }
        #[cfg(target_arch = "x86_64")]
        const FE_UPWARD: libc::c_int = 0x800;
        #[cfg(target_arch = "aarch64")]
        const FE_UPWARD: libc::c_int = 0x400000;
        #[cfg(any(target_arch = "x86_64", target_arch = "aarch64"))]
        {
            // SAFETY: changes this thread's rounding mode, which the test puts back.
            unsafe { fesetround(FE_UPWARD) };
            let after = FpEnv::current();
            before.restore();
            assert_ne!(after, before);
            #[cfg(target_arch = "x86_64")]
            assert_eq!(after.describe_change(before), "rounding mode upward");
            assert_eq!(FpEnv::current(), before, "restored");
        }
    }

    #[test]
    fn a_site_is_written_by_hand_as_format_would() {
        let mut buf = [0u8; 128];
        let n = write_site(&mut buf, b"plugin p (libp.so)", Phase::Decide, 1234, 12.345);
        assert_eq!(
            &buf[..n],
            b"plugin p (libp.so) in decide at step 1234 (t = 12.35 s)"
        );
        let n = write_site(&mut buf, b"plugin p (libp.so)", Phase::Decide, 0, 0.0);
        assert_eq!(&buf[..n], b"plugin p (libp.so) in decide at step 0 (t = 0.00 s)");
        let n = write_site(&mut buf, b"plugin p (libp.so)", Phase::Create, 0, 0.0);
        assert_eq!(&buf[..n], b"plugin p (libp.so) in create");
        let mut short = [0u8; 10];
        assert_eq!(
            write_site(&mut short, b"plugin p (libp.so)", Phase::Destroy, 0, 0.0),
            10,
            "cut, never past the end"
        );
    }

    #[test]
    fn resident_memory_is_read() {
        let own = resident_bytes(None).expect("/proc/self/statm");
        assert!(own > 1 << 20, "{own}");
        assert!(resident_bytes(Some(std::process::id())).is_some());
        assert!(
            peak_resident_bytes().is_some_and(|peak| peak >= own / 2),
            "the peak is read"
        );
    }
}
