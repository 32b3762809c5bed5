//! `cargo fuzz run opendrive --features libfuzzer`: arbitrary bytes as an OpenDRIVE file.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    laneplay_fuzz::opendrive(data);
});
