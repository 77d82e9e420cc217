//! Shards: contiguous parts of a job's global indices, so a job can run on many machines.

use crate::error::{InputError, Result};
use std::ops::Range;

/// Shard `index` of `count` (0-based): a contiguous range of the job's global indices.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Parses `I/N` with `0 <= I < N`.
    pub fn parse(spec: &str) -> Result<Self> {
        let bad = |why: &str| {
            InputError::new(
                "shard",
                format!("{spec:?} {why} (expected I/N with 0 <= I < N, e.g. 0/4)"),
            )
        };
        let (i, n) = spec.split_once('/').ok_or_else(|| bad("has no '/'"))?;
        let index: usize = i.trim().parse().map_err(|_| bad("has a bad index"))?;
        let count: usize = n.trim().parse().map_err(|_| bad("has a bad shard count"))?;
        if count == 0 {
            return Err(bad("has zero shards"));
        }
        if index >= count {
            return Err(bad("has an index past the last shard"));
        }
        Ok(Self { index, count })
    }

    /// This shard's part of `0..total`: shards are disjoint and together cover it.
    pub fn range(&self, total: usize) -> Range<usize> {
        let edge = |k: usize| ((k as u128 * total as u128) / self.count as u128) as usize;
        edge(self.index)..edge(self.index + 1)
    }

    pub fn spec(&self) -> String {
        format!("{}/{}", self.index, self.count)
    }
}

/// The global indices a job of `total` items covers, sharded or not.
pub fn job_range(total: usize, shard: Option<Shard>) -> Range<usize> {
    shard.map_or(0..total, |s| s.range(total))
}

/// The part of a job of `count` items that `shard` does: an error naming `count` for an
/// empty job and `shard` for an empty shard (more shards than items).
pub fn checked_range(count: usize, shard: Option<Shard>) -> Result<Range<usize>> {
    if count == 0 {
        return Err(InputError::new("count", "must be at least 1"));
    }
    let range = job_range(count, shard);
    if let (true, Some(s)) = (range.is_empty(), shard) {
        return Err(InputError::new(
            "shard",
            format!("{:?} of a job of {count} is empty", s.spec()),
        ));
    }
    Ok(range)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_cover_the_job_disjointly() {
        for total in [0, 1, 7, 100, 101] {
            for count in [1, 2, 3, 8] {
                let mut next = 0;
                for index in 0..count {
                    let r = Shard { index, count }.range(total);
                    assert_eq!(r.start, next);
                    next = r.end;
                }
                assert_eq!(next, total);
            }
        }
        assert_eq!(Shard::parse("1/4"), Ok(Shard { index: 1, count: 4 }));
        for bad in ["3/2", "2/2", "0/0", "x/2", "1", "-1/2", "1/2/3"] {
            let e = Shard::parse(bad).unwrap_err();
            assert_eq!(e.argument, "shard", "{bad}");
        }
    }

    #[test]
    fn empty_jobs_and_shards_are_named() {
        assert_eq!(checked_range(5, None), Ok(0..5));
        assert_eq!(checked_range(0, None).unwrap_err().argument, "count");
        let e = checked_range(2, Some(Shard { index: 0, count: 3 })).unwrap_err();
        assert_eq!(e.to_string(), "shard: \"0/3\" of a job of 2 is empty");
    }
}
