//! A damaged log is refused by every reader, with where the damage is: a flipped bit inside a
//! compressed chunk, in a chunk's length or uncompressed size, in an attachment's length, in
//! the summary's channel, statistics or metadata index records, in a metadata record, or a cut
//! file. Every command exits 1 (never 101 or 134) and names the damage and its offset;
//! `inspect --verify` passes every golden log. And a loop over a few hundred single-bit flips
//! of a golden log: no reader panics, and no reader answers Ok with anything but the undamaged
//! answer.

use std::path::{Path, PathBuf};

use laneplay_tests::{expect_one_error, laneplay, repo_root, scratch, stderr, stdout};

/// (offset, opcode, length) of every top-level record, from a log known to be intact.
fn records(bytes: &[u8]) -> Vec<(usize, u8, usize)> {
    let mut out = Vec::new();
    let mut pos = 8;
    while pos + 9 <= bytes.len() - 8 {
        let op = bytes[pos];
        let len = u64::from_le_bytes(bytes[pos + 1..pos + 9].try_into().unwrap()) as usize;
        out.push((pos, op, len));
        if op == 0x02 {
            break;
        }
        pos += 9 + len;
    }
    out
}

fn first(recs: &[(usize, u8, usize)], op: u8) -> (usize, usize) {
    let r = recs.iter().find(|r| r.1 == op).expect("record in log");
    (r.0, r.2)
}

fn flipped(bytes: &[u8], at: usize, bit: u8) -> Vec<u8> {
    let mut b = bytes.to_vec();
    b[at] ^= 1 << bit;
    b
}

/// A fresh demo log with a chunk per simulated second.
fn demo(dir: &Path) -> Vec<u8> {
    let o = laneplay(dir, &["run", "-o", "a.mcap", "--seed", "1", "--duration", "6"]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read(dir.join("a.mcap")).unwrap()
}

/// Every reader refuses `name` (written into `dir`) with one message holding `needles`.
fn every_reader_refuses(dir: &Path, name: &str, needles: &[&str]) {
    for args in [
        vec!["inspect", name],
        vec!["plot", name, "-o", "fig.png"],
        vec!["replay", name],
        vec!["diff", "a.mcap", name],
        vec!["run", "--replay-agents", name, "--ego", "v1", "-o", "agents.mcap"],
    ] {
        expect_one_error(dir, &args, needles);
    }
    let o = laneplay(dir, &["inspect", "--verify", name]);
    assert_eq!(o.status.code(), Some(1), "verify {name}: {}", stdout(&o));
    assert!(stderr(&o).contains("byte "), "{}", stderr(&o));
}

#[test]
fn verify_passes_every_golden_log() {
    let golden = repo_root().join("tests/golden");
    let dir = scratch("verify-golden");
    for entry in std::fs::read_dir(&golden).unwrap() {
        let path = entry.unwrap().path();
        let o = laneplay(&dir, &["inspect", "--verify", path.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(0), "{}: {}", path.display(), stderr(&o));
        assert!(stdout(&o).starts_with("OK: "), "{}", stdout(&o));
    }
}

#[test]
fn a_flipped_bit_inside_a_compressed_chunk_is_damage_in_that_chunk() {
    let dir = scratch("damaged-chunk-data");
    let bytes = demo(&dir);
    let recs = records(&bytes);
    let chunks: Vec<_> = recs.iter().filter(|r| r.1 == 0x06).collect();
    assert!(chunks.len() >= 3, "a chunk per second: {chunks:?}");
    // The middle of the third chunk's data: the first two still read. Whether zstd notices a
    // flipped bit itself ("does not decompress") or only the chunk's CRC does depends on the
    // bytes around it, so the test takes the first byte from the middle on where the CRC is
    // what catches it (zstd's own detection is in the single-bit loop below).
    let (at, _, len) = *chunks[2];
    let crc_caught = (0..256).find(|k| {
        std::fs::write(dir.join("d.mcap"), flipped(&bytes, at + len / 2 + k, 4)).unwrap();
        stderr(&laneplay(&dir, &["inspect", "d.mcap"])).contains("does not match its CRC")
    });
    assert!(
        crc_caught.is_some(),
        "no flip in 256 bytes left the chunk decompressible"
    );
    let where_ = format!("is damaged at byte {at}: the chunk at byte {at} (log time ");
    every_reader_refuses(
        &dir,
        "d.mcap",
        &[
            &where_,
            "does not match its CRC",
            "could be read",
            "inspect --verify d.mcap",
        ],
    );
    let e = expect_one_error(&dir, &["plot", "d.mcap", "-o", "fig.png"], &[]);
    assert!(!e.contains(": 0 messages"), "the chunks before it read: {e}");
    let o = laneplay(&dir, &["inspect", "--verify", "d.mcap"]);
    assert!(
        stderr(&o).contains(&format!("byte {at}: the chunk at byte {at}")),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_flipped_bit_in_a_chunk_length_or_size_is_refused_before_anything_is_allocated() {
    let dir = scratch("damaged-chunk-length");
    let bytes = demo(&dir);
    let (at, _) = first(&records(&bytes), 0x06);
    // The length's sixth byte: 2^42 bytes more.
    std::fs::write(dir.join("len.mcap"), flipped(&bytes, at + 6, 2)).unwrap();
    every_reader_refuses(
        &dir,
        "len.mcap",
        &[
            &format!("is damaged at byte {at}: the chunk record says it is"),
            "bytes after it",
        ],
    );
    // uncompressed_size follows the two times; its fifth byte: 2^32 bytes more.
    std::fs::write(dir.join("size.mcap"), flipped(&bytes, at + 9 + 16 + 4, 0)).unwrap();
    every_reader_refuses(
        &dir,
        "size.mcap",
        &[
            &format!("is damaged at byte {at}: the chunk at byte {at}"),
            "bytes uncompressed",
        ],
    );
}

#[test]
fn a_flipped_bit_in_an_attachment_length_is_damage() {
    let dir = scratch("damaged-attachment");
    let bytes = demo(&dir);
    let (at, _) = first(&records(&bytes), 0x09);
    std::fs::write(dir.join("d.mcap"), flipped(&bytes, at + 3, 1)).unwrap();
    every_reader_refuses(
        &dir,
        "d.mcap",
        &[&format!(
            "the length of the attachment record before it, at byte {at}"
        )],
    );
}

#[test]
fn a_flipped_bit_in_the_summary_is_refused_by_inspect() {
    let dir = scratch("damaged-summary");
    let bytes = demo(&dir);
    let recs = records(&bytes);
    let (data_end, _) = first(&recs, 0x0f);
    let summary_start = data_end + 9 + 4;
    for (name, op) in [
        ("channel.mcap", 0x04),
        ("stats.mcap", 0x0b),
        ("mdindex.mcap", 0x0d),
    ] {
        let (at, _) = first(&recs, op);
        std::fs::write(dir.join(name), flipped(&bytes, at + 9 + 2, 0)).unwrap();
        let needles =
            [&format!("is damaged at byte {summary_start}: the summary section does not match its CRC")[..]];
        every_reader_refuses(&dir, name, &needles);
    }
}

#[test]
fn a_flipped_bit_in_a_metadata_record_is_caught_by_the_data_section_crc() {
    let dir = scratch("damaged-metadata");
    let bytes = demo(&dir);
    let recs = records(&bytes);
    let (at, len) = first(&recs, 0x0c);
    let (data_end, _) = first(&recs, 0x0f);
    // The last byte of the record's last value: the record still parses.
    std::fs::write(dir.join("d.mcap"), flipped(&bytes, at + 9 + len - 1, 0)).unwrap();
    every_reader_refuses(
        &dir,
        "d.mcap",
        &[&format!(
            "is damaged at byte {data_end}: the data section does not match its CRC"
        )],
    );
}

#[test]
fn a_cut_log_is_incomplete_not_damaged() {
    let dir = scratch("damaged-cut");
    let bytes = demo(&dir);
    std::fs::write(dir.join("cut.mcap"), &bytes[..bytes.len() / 2]).unwrap();
    every_reader_refuses(
        &dir,
        "cut.mcap",
        &[
            "cut.mcap is not a complete MCAP file",
            "could be read",
            "laneplay recover cut.mcap",
        ],
    );
    let o = laneplay(&dir, &["inspect", "--verify", "cut.mcap"]);
    assert!(stderr(&o).contains("it was cut short"), "{}", stderr(&o));
}

/// Every reader, in process, on a few hundred single-bit flips spread over a golden log.
#[test]
fn no_flipped_bit_makes_a_reader_panic_or_answer_wrongly() {
    use laneplay::log::inspect::read_all;
    use laneplay::log::read::summary;
    let golden = repo_root().join("tests/golden/demo.mcap");
    let bytes = std::fs::read(&golden).unwrap();
    let clean = read_all(&golden).expect("the golden log reads");
    let clean_overview = laneplay::log::inspect::overview(&golden).unwrap().render();
    let dir = scratch("flip-loop");
    let path: PathBuf = dir.join("f.mcap");
    let step = bytes.len() / 300;
    for (i, at) in (0..bytes.len()).step_by(step).enumerate() {
        let bit = (i % 8) as u8;
        std::fs::write(&path, flipped(&bytes, at, bit)).unwrap();
        let got = std::panic::catch_unwind(|| {
            (
                read_all(&path),
                laneplay::log::inspect::overview(&path).map(|o| o.render()),
                summary(&path).is_ok(),
            )
        });
        let Ok((all, overview, _)) = got else {
            panic!("a reader panicked on bit {bit} of byte {at}");
        };
        if let Ok(all) = all {
            assert_eq!(
                all, clean,
                "bit {bit} of byte {at}: Ok, and not the undamaged answer"
            );
        }
        if let Ok(o) = overview {
            assert_eq!(o, clean_overview, "inspect, bit {bit} of byte {at}");
        }
    }
}
