//! A time series collected as a log streams past, decimated as it grows because its length is
//! unknown until the end of the file: memory stays bounded however long the log is, and the
//! drawn line keeps every extreme.

/// At most this many points are drawn per series; a longer series is decimated.
pub const MAX_POINTS: usize = 4000;

/// One series being collected, decimated as it streams in because its length is unknown
/// until the end of the file.
///
/// Up to [`MAX_POINTS`] samples every sample is kept, so short runs are drawn exactly. Past
/// that, consecutive samples are grouped into buckets of `per_bucket` (a power of two) and each
/// bucket is drawn as its lowest and its highest sample, in time order: the line keeps its
/// envelope, so a brief I_col spike over the threshold or the start of a lane change is never
/// thinned away, which drawing every k-th sample could do. When the buckets would exceed
/// `MAX_POINTS / 2`, neighbours are merged and `per_bucket` doubles, so memory stays bounded
/// however long the log is. The first and last samples are kept as well, so the line still
/// spans the whole run when they are neither extreme of their bucket.
#[derive(Debug, Clone)]
pub struct Series {
    buckets: Vec<Bucket>,
    per_bucket: usize,
    samples: usize,
    first: Option<(f64, f64)>,
    last: Option<(f64, f64)>,
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    n: usize,
    lo: (f64, f64),
    hi: (f64, f64),
}

impl Bucket {
    fn merge(self, other: Bucket) -> Bucket {
        Bucket {
            n: self.n + other.n,
            lo: if other.lo.1 < self.lo.1 { other.lo } else { self.lo },
            hi: if other.hi.1 > self.hi.1 { other.hi } else { self.hi },
        }
    }
}

impl Default for Series {
    fn default() -> Self {
        Series {
            buckets: Vec::new(),
            per_bucket: 1,
            samples: 0,
            first: None,
            last: None,
        }
    }
}

impl Series {
    pub fn push(&mut self, t: f64, v: f64) {
        if !(t.is_finite() && v.is_finite()) {
            return;
        }
        self.samples += 1;
        self.first.get_or_insert((t, v));
        self.last = Some((t, v));
        match self.buckets.last_mut() {
            Some(b) if b.n < self.per_bucket => {
                *b = b.merge(Bucket {
                    n: 1,
                    lo: (t, v),
                    hi: (t, v),
                })
            }
            _ => {
                self.buckets.push(Bucket {
                    n: 1,
                    lo: (t, v),
                    hi: (t, v),
                });
                if self.per_bucket == 1 && self.buckets.len() > MAX_POINTS {
                    // Raw samples are one point each, buckets two: 4 samples a bucket halves
                    // the points, where 2 would change nothing.
                    self.compact(4);
                } else if self.per_bucket > 1 && self.buckets.len() > MAX_POINTS / 2 {
                    self.compact(2);
                }
            }
        }
    }

    fn compact(&mut self, factor: usize) {
        let merged: Vec<Bucket> = self
            .buckets
            .chunks(factor)
            .map(|group| {
                group
                    .iter()
                    .copied()
                    .reduce(Bucket::merge)
                    .expect("chunks are not empty")
            })
            .collect();
        self.buckets = merged;
        self.per_bucket *= factor;
    }

    /// The points to draw, in time order.
    pub fn points(&self) -> impl Iterator<Item = (f64, f64)> + Clone + '_ {
        let inner = self.buckets.iter().flat_map(|b| {
            let (first, second) = if b.lo.0 <= b.hi.0 {
                (b.lo, b.hi)
            } else {
                (b.hi, b.lo)
            };
            std::iter::once(first).chain((first.0 != second.0).then_some(second))
        });
        let (start, end) = match (self.buckets.first(), self.buckets.last()) {
            (Some(a), Some(b)) => (a.lo.0.min(a.hi.0), b.lo.0.max(b.hi.0)),
            _ => (f64::NAN, f64::NAN),
        };
        // Already among the bucket points when they are an extreme of their bucket.
        let first = self.first.filter(|p| p.0 < start);
        let last = self.last.filter(|p| p.0 > end);
        first.into_iter().chain(inner).chain(last)
    }

    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Whether the series is drawn with fewer points than it has samples.
    pub fn is_decimated(&self) -> bool {
        self.per_bucket > 1
    }

    pub fn value_range(&self) -> Option<(f64, f64)> {
        self.buckets.iter().fold(None, |acc, b| match acc {
            None => Some((b.lo.1, b.hi.1)),
            Some((lo, hi)) => Some((lo.min(b.lo.1), hi.max(b.hi.1))),
        })
    }

    pub fn time_range(&self) -> Option<(f64, f64)> {
        Some((self.first?.0, self.last?.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_series_are_exact() {
        let mut s = Series::default();
        for i in 0..MAX_POINTS {
            s.push(i as f64, (i % 7) as f64);
        }
        let pts: Vec<_> = s.points().collect();
        assert_eq!(pts.len(), MAX_POINTS);
        assert_eq!(pts[10], (10.0, 3.0));
    }

    #[test]
    fn long_series_keep_their_extremes_within_the_cap() {
        let mut s = Series::default();
        let n = 1_000_003;
        for i in 0..n {
            let v = if i == 777_777 {
                0.9
            } else {
                0.1 * ((i as f64) * 0.001).sin()
            };
            s.push(i as f64 * 0.01, v);
        }
        assert_eq!(s.samples(), n);
        let pts: Vec<_> = s.points().collect();
        assert!(pts.len() <= MAX_POINTS, "{} points", pts.len());
        assert!(pts.len() > MAX_POINTS / 4, "{} points", pts.len());
        assert!(pts.windows(2).all(|w| w[0].0 < w[1].0), "time order");
        assert!(pts.contains(&(777_777.0 * 0.01, 0.9)), "the spike survives");
        assert_eq!(pts.first().unwrap().0, 0.0);
        assert_eq!(pts.last().unwrap().0, (n - 1) as f64 * 0.01);
    }
}
