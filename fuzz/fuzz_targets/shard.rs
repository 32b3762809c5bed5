//! `cargo fuzz run shard --features libfuzzer`: arbitrary bytes as a shard folder's
//! shard.json and runs.jsonl (split at the first NUL byte).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    laneplay_fuzz::shard(data);
});
