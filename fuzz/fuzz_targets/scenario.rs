//! `cargo fuzz run scenario --features libfuzzer`: arbitrary bytes as a scenario file.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    laneplay_fuzz::scenario(data);
});
