//! What the host guards around every call into a plugin in this process: the floating-point
//! environment (a plugin that changes the rounding mode or flushes denormals would silently
//! change every vehicle's physics), one line naming the plugin and the step when a plugin
//! crashes or exits the process (the process cannot survive that; the line is written with
//! async-signal-safe calls only), and the process's resident memory (so a leak stops the run
//! with a message instead of the machine).

use std::cell::Cell;
use std::io::Write;
use std::sync::Once;
use std::sync::atomic::{AtomicBool, Ordering};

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
    use std::io::Read;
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

fn page_size() -> u64 {
    // SAFETY: sysconf has no preconditions.
    let n = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    u64::try_from(n).unwrap_or(4096)
}

/// The line printed if the process dies inside a plugin call, prepared before each call.
const SITE_CAPACITY: usize = 240;

thread_local! {
    /// The call under way on this thread (its length; 0: none) and its line.
    static SITE_LEN: Cell<usize> = const { Cell::new(0) };
    static SITE: Cell<[u8; SITE_CAPACITY]> = const { Cell::new([0; SITE_CAPACITY]) };
}

/// What a crash report says about the call under way: "plugin X (libx.so) in decide at step S
/// (t = T s)". Formatted into a fixed buffer, so a call allocates nothing.
pub struct CallSite;

impl CallSite {
    /// Mark a call as under way on this thread.
    pub fn enter(args: std::fmt::Arguments<'_>) -> CallSite {
        install_crash_report();
        let mut buf = [0u8; SITE_CAPACITY];
        let mut w = &mut buf[..];
        let _ = w.write_fmt(args);
        let n = SITE_CAPACITY - w.len();
        SITE.with(|s| s.set(buf));
        SITE_LEN.with(|l| l.set(n));
        CallSite
    }
}

impl Drop for CallSite {
    fn drop(&mut self) {
        SITE_LEN.with(|l| l.set(0));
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
fn report(what: &[u8]) -> bool {
    let n = SITE_LEN.try_with(Cell::get).unwrap_or(0);
    if n == 0 {
        return false;
    }
    let site = SITE.try_with(Cell::get).unwrap_or([0; SITE_CAPACITY]);
    let parts: [&[u8]; 5] = [
        b"\nerror: ",
        &site[..n.min(SITE_CAPACITY)],
        b": ",
        what,
        b"; the process cannot go on\n  help: run it with isolation = \"process\" (or --isolate) to keep the log and get a clear error; the log so far is in the .partial file (laneplay recover)\n",
    ];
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
    fn resident_memory_is_read() {
        let own = resident_bytes(None).expect("/proc/self/statm");
        assert!(own > 1 << 20, "{own}");
        assert!(resident_bytes(Some(std::process::id())).is_some());
    }
}
