//! `cargo fuzz run log --features libfuzzer`: arbitrary bytes as a log file.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("laneplay-fuzz-log-{}.mcap", std::process::id()));
    laneplay_fuzz::log(data, &path);
});
