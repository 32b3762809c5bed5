//! `cargo fuzz run sweep_file --features libfuzzer`: arbitrary bytes as a sweep file in
//! scenarios/paper/ (so its case scenarios resolve as the bundled sweeps' do).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../scenarios/paper/fuzz.toml");
    laneplay_fuzz::sweep_file(data, &path);
});
