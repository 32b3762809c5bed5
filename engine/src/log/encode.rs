//! A message with one long repeated field (a vehicle list: `/laneplay/vehicles`, `/tf`),
//! encoded on the run's threads with the bytes prost's own `encode` gives.
//!
//! Protobuf writes a message's fields in tag order, and a repeated message field as its items in
//! turn, each a key, a length and the item's own bytes. When the list is the message's last
//! field, the encoding is therefore the rest of the message (the list left empty) followed by
//! the items' records. Every item's record length is taken first, so the output buffer can be
//! cut into one disjoint slice per chunk of items, and the chunks are encoded at once
//! (`sim::parallel`'s halving). Nothing depends on which thread encodes what, so the log's bytes
//! stay those of one thread. A list too short for the stages to run in parallel, or a run with
//! no core to spare beside its log's own thread, is encoded on the calling thread, straight onto
//! the buffer.

use prost::Message;
use prost::encoding::message;

use crate::sim::Threads;

/// Items per chunk at the leaves of the halving.
const CHUNK: usize = 128;

/// The fewest threads in the run's pool for the lists to be encoded in parallel. The log has a
/// thread of its own beside the run's (the file's writer, compressing; replay's reader), busy
/// about as long as the run's: on two cores the pool's second thread would take that core, and
/// the run's thread would wait for the half it stole. Measured on two cores, the bench road
/// logged at N = 1000 took 2.34-2.85 s encoded in parallel and 1.83-2.42 s on the run's thread
/// (six alternations; docs/performance.md).
const MIN_THREADS: usize = 3;

/// Reused between messages: the items' record lengths.
#[derive(Debug, Default)]
pub struct ListEncoder {
    lens: Vec<usize>,
}

impl ListEncoder {
    /// `buf` (cleared) gets `head` followed by `items` as field `tag` of the same message: the
    /// bytes of encoding the whole message, when `head` is that message with its list (field
    /// `tag`, its highest) empty.
    pub fn encode<M: Message + Sync>(
        &mut self,
        threads: Threads,
        head: &impl Message,
        tag: u32,
        items: &[M],
        buf: &mut Vec<u8>,
    ) -> Result<(), prost::EncodeError> {
        buf.clear();
        head.encode(buf)?;
        if !threads.parallel(items.len()) || rayon::current_num_threads() < MIN_THREADS {
            // One thread: each record straight onto the end, its length taken once (prost's
            // `encode` of the whole message takes every item's length twice).
            for m in items {
                message::encode(tag, m, buf);
            }
            return Ok(());
        }
        let start = buf.len();
        threads.map_into(items, &mut self.lens, &|m| message::encoded_len(tag, m));
        let total: usize = self.lens.iter().sum();
        buf.resize(start + total, 0);
        halve(tag, items, &self.lens, &mut buf[start..]);
        Ok(())
    }
}

/// Encode `items` (record lengths `lens`) into `out`, which is exactly as long as they are,
/// halving while the chunks are large.
fn halve<M: Message + Sync>(tag: u32, items: &[M], lens: &[usize], mut out: &mut [u8]) {
    if items.len() <= CHUNK {
        for m in items {
            message::encode(tag, m, &mut out);
        }
        return;
    }
    let mid = items.len() / 2;
    let cut = lens[..mid].iter().sum();
    let (lo, hi) = out.split_at_mut(cut);
    rayon::join(
        || halve(tag, &items[..mid], &lens[..mid], lo),
        || halve(tag, &items[mid..], &lens[mid..], hi),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::log::schema as pb;

    fn states(n: usize) -> pb::VehicleStates {
        pb::VehicleStates {
            t: 12.34,
            step: 1234,
            vehicles: (0..n)
                .map(|i| pb::VehicleState {
                    id: format!("v{i}"),
                    lane: (i % 3) as u32 + 1,
                    x: i as f64 * 7.25,
                    y: if i % 5 == 0 { 0.0 } else { -3.5 * (i % 3) as f64 },
                    speed: 20.0 + (i % 11) as f64,
                    icol: if i % 7 == 0 { 0.0 } else { 1.0 / (i as f64) },
                    ..Default::default()
                })
                .collect(),
        }
    }

    #[test]
    fn the_bytes_are_prosts_on_one_thread_and_on_several() {
        let mut enc = ListEncoder::default();
        let mut buf = Vec::new();
        // Pools of two threads (the calling thread's path) and of four (the halving).
        for pool in [2, 4] {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(pool).build().unwrap();
            pool.install(|| {
                for n in [0, 1, 127, 128, 129, 1000, 5003] {
                    let msg = states(n);
                    let head = pb::VehicleStates {
                        vehicles: Vec::new(),
                        ..msg.clone()
                    };
                    for threads in [Threads::Serial, Threads::Ambient] {
                        enc.encode(threads, &head, 3, &msg.vehicles, &mut buf).unwrap();
                        assert_eq!(buf, msg.encode_to_vec(), "{n} vehicles on {threads:?}");
                    }
                }
            });
        }
    }
}
