//! Both cores within one run, with results identical to the serial order.
//!
//! Within a stage of a step (control and dynamics, the bodies, perception, the narrow phase of
//! the collision test), each vehicle's work reads only the previous stage's shared state and
//! writes only its own entry. So the vehicles can be cut into chunks that run on rayon's
//! threads, and every value comes out bit for bit as the serial loop makes it: nothing is
//! summed across vehicles in parallel, and everything that is gathered (events, pairs) is
//! gathered afterwards in vehicle or pair order. `tests/determinism.rs` checks that a run's log
//! is byte-identical on one thread and on several.
//!
//! The chunks are cut by recursive halving with `rayon::join` (nothing is allocated, so the
//! step stays allocation-free), and a stage runs in parallel only when it has enough vehicles
//! to pay for waking a second thread: a small scenario runs exactly the serial loop.

/// Below this many items a stage runs serially: waking another thread costs a few
/// microseconds, about what 100 vehicles of control and dynamics cost.
pub const MIN_PARALLEL: usize = 256;
/// Items per chunk at the leaves of the halving: enough work per chunk to amortise a steal.
const CHUNK: usize = 128;

/// Where a run's parallel stages run.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Threads {
    /// On the calling thread only (`--threads 1`).
    Serial,
    /// On the rayon pool the run is on: `laneplay run`'s own pool of `--threads N` (the run is
    /// started on one of its threads, so the run's thread does its share instead of waiting), a
    /// sweep's pool, or rayon's global pool for a library caller.
    #[default]
    Ambient,
}

impl Threads {
    /// Whether a stage of `items` runs in parallel chunks.
    pub fn parallel(&self, items: usize) -> bool {
        !matches!(self, Threads::Serial) && items >= MIN_PARALLEL
    }

    /// `f(i, &mut items[i], &mut aligned[k])` for every `i = indices[k]`, in parallel chunks when
    /// there are many. `indices` must be ascending (a vehicle list in index order; when it is
    /// not, the loop runs serially) and `aligned` as long as `indices`.
    pub fn for_each_at<T: Send, A: Send>(
        &self,
        items: &mut [T],
        indices: &[u32],
        aligned: &mut [A],
        f: &(impl Fn(u32, &mut T, &mut A) + Sync),
    ) {
        debug_assert_eq!(indices.len(), aligned.len());
        if !self.parallel(indices.len()) || !indices.is_sorted_by(|a, b| a < b) {
            for (&i, a) in indices.iter().zip(aligned) {
                f(i, &mut items[i as usize], a);
            }
            return;
        }
        halve(items, 0, indices, aligned, f);
    }

    /// `f(i, &mut items[i])` for every `i` in the ascending list `indices`.
    pub fn for_each_of<T: Send>(&self, items: &mut [T], indices: &[u32], f: &(impl Fn(u32, &mut T) + Sync)) {
        // A zero-sized aligned slice costs no allocation.
        let mut none = vec![(); indices.len()];
        self.for_each_at(items, indices, &mut none, &|i, t, _| f(i, t));
    }

    /// `out[k] = f(&input[k])` for every k, in parallel chunks when there are many (`out` is
    /// cleared and refilled, reusing its allocation).
    pub fn map_into<I: Sync, O: Send + Default + Clone>(
        &self,
        input: &[I],
        out: &mut Vec<O>,
        f: &(impl Fn(&I) -> O + Sync),
    ) {
        out.clear();
        out.resize(input.len(), O::default());
        if !self.parallel(input.len()) {
            for (o, i) in out.iter_mut().zip(input) {
                *o = f(i);
            }
            return;
        }
        use rayon::prelude::*;
        out.par_iter_mut()
            .zip(input.par_iter())
            .with_min_len(CHUNK)
            .for_each(|(o, i)| *o = f(i));
    }
}

/// `items` starts at index `base`; cut `indices` (and `aligned`) in two, and `items` where the
/// second half's first index begins, until the chunks are small.
fn halve<T: Send, A: Send>(
    items: &mut [T],
    base: usize,
    indices: &[u32],
    aligned: &mut [A],
    f: &(impl Fn(u32, &mut T, &mut A) + Sync),
) {
    if indices.len() <= CHUNK {
        for (&i, a) in indices.iter().zip(aligned) {
            f(i, &mut items[i as usize - base], a);
        }
        return;
    }
    let mid = indices.len() / 2;
    let cut = indices[mid] as usize - base;
    let (lo, hi) = items.split_at_mut(cut);
    let (lo_idx, hi_idx) = indices.split_at(mid);
    let (lo_al, hi_al) = aligned.split_at_mut(mid);
    rayon::join(
        || halve(lo, base, lo_idx, lo_al, f),
        || halve(hi, base + cut, hi_idx, hi_al, f),
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_listed_item_is_visited_once_with_its_aligned_entry() {
        for threads in [Threads::Serial, Threads::Ambient] {
            let mut items = vec![0u64; 5000];
            let indices: Vec<u32> = (0..5000).filter(|i| i % 3 != 1).collect();
            let mut aligned = vec![0u32; indices.len()];
            threads.for_each_at(&mut items, &indices, &mut aligned, &|i, t, a| {
                *t += u64::from(i) + 1;
                *a = i;
            });
            for (i, t) in items.iter().enumerate() {
                let want = if i % 3 == 1 { 0 } else { i as u64 + 1 };
                assert_eq!(*t, want, "item {i}");
            }
            assert_eq!(aligned, indices);
            let mut out = Vec::new();
            threads.map_into(&indices, &mut out, &|&i| f64::from(i).sqrt());
            assert!(out.iter().zip(&indices).all(|(o, &i)| *o == f64::from(i).sqrt()));
        }
    }

    #[test]
    fn an_unsorted_list_runs_serially_and_still_visits_each_once() {
        let mut items = vec![0u32; 1000];
        let indices: Vec<u32> = (0..1000).rev().collect();
        Threads::Ambient.for_each_of(&mut items, &indices, &|_, t| *t += 1);
        assert!(items.iter().all(|&t| t == 1));
    }
}
