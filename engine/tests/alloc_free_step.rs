//! The step allocates nothing per vehicle (issue: performance). A counting global allocator
//! sees every allocation the engine makes in this test binary (plugins are separate shared
//! libraries and are not counted); after a warm-up, stepping 300 IDM vehicles through ten
//! decision ticks with logging off must not allocate at all, whether the plugin is called on the
//! simulation's thread (no `decide_timeout`) or on its own thread under the watchdog (the
//! default), and whether the step's stages run on one thread or in parallel chunks on a rayon
//! pool that the run is started on, as `laneplay run` starts it (`sim::parallel`; 300 vehicles
//! are above its threshold). A library caller that steps on a thread outside any pool has its
//! parallel stages handed to rayon's global pool, whose queue of injected jobs allocates a
//! block every 63 jobs; `--threads 1` (`Threads::Serial`) never touches rayon. An isolated
//! plugin's messages are framed per call and are not covered.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

use laneplay::sim::Threads;

struct Counting;
static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_allocates_nothing_after_warm_up() {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
    // 0: called directly, no watchdog; None: the default watchdog thread.
    for timeout in [Some(0.0), None] {
        steps_allocate_nothing(timeout, Threads::Serial);
        pool.install(|| steps_allocate_nothing(timeout, Threads::Ambient));
    }
}

fn steps_allocate_nothing(decide_timeout_s: Option<f64>, threads: Threads) {
    let text = laneplay::scenario::generated::highway(300, 5.0);
    let scenario = laneplay::scenario::Scenario::from_str(&text, None).unwrap();
    let options = laneplay::sim::SimOptions {
        decide_timeout_s,
        threads,
        ..Default::default()
    };
    let mut sim = match laneplay::sim::Simulation::new(&scenario, &options) {
        Ok(s) => s,
        Err(e) => panic!("{e}\n(build the workspace first: `cargo build --workspace`)"),
    };
    for _ in 0..50 {
        sim.step(None).unwrap();
    }
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for _ in 0..100 {
        sim.step(None).unwrap();
    }
    let allocations = ALLOCATIONS.load(Ordering::Relaxed) - before;
    assert_eq!(
        allocations, 0,
        "100 steps of 300 vehicles allocated {allocations} times (decide_timeout {decide_timeout_s:?}, {threads:?})"
    );
}
