//! Deterministic fan-out over std threads (no rayon), thread counts and cancellation.

use crate::error::{InputError, Result};
use std::ops::Range;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// The most worker threads a batch uses; more would only cost memory and start-up time.
pub const MAX_THREADS: usize = 1024;

/// A request to stop running work early (the Python bindings set it on Ctrl-C).
///
/// Clones share one flag. The default never fires and costs one branch per check. Work
/// that sees it set stops at the next sample or Newton iteration; what it returns then is
/// incomplete (solves report [`crate::equilibrium::Status::Cancelled`]).
#[derive(Clone, Debug, Default)]
pub struct Cancel(Option<Arc<AtomicBool>>);

impl Cancel {
    /// A flag that [`Cancel::cancel`] can set.
    pub fn new() -> Self {
        Self(Some(Arc::new(AtomicBool::new(false))))
    }

    pub fn cancel(&self) {
        if let Some(flag) = &self.0 {
            flag.store(true, Ordering::Relaxed);
        }
    }

    pub fn is_cancelled(&self) -> bool {
        self.0.as_ref().is_some_and(|f| f.load(Ordering::Relaxed))
    }
}

/// Maps `f` over `0..count` on up to `threads` scoped threads, one workspace per thread.
///
/// Each thread takes one contiguous range and results come back in index order, so the
/// output is the same for every thread count (each item is computed independently). The
/// thread count is clamped to `1..=min(count, MAX_THREADS)`; a thread the OS refuses to
/// start is replaced by running its range on the calling thread.
pub fn map_batch<R, W, I, F>(count: usize, threads: usize, init: I, f: F) -> Vec<R>
where
    R: Send,
    I: Fn() -> W + Sync,
    F: Fn(&mut W, usize) -> R + Sync,
{
    // Never cancelled, so never None.
    try_map_batch(count, threads, &Cancel::default(), init, f).unwrap_or_default()
}

/// [`map_batch`] that checks `cancel` before every item: None once it is set.
pub fn try_map_batch<R, W, I, F>(
    count: usize,
    threads: usize,
    cancel: &Cancel,
    init: I,
    f: F,
) -> Option<Vec<R>>
where
    R: Send,
    I: Fn() -> W + Sync,
    F: Fn(&mut W, usize) -> R + Sync,
{
    try_map_ranges(count, threads, init, |ws, range| {
        let mut out = Vec::with_capacity(range.len());
        for i in range {
            if cancel.is_cancelled() {
                return None;
            }
            out.push(f(ws, i));
        }
        Some(out)
    })
}

/// Maps `f` over contiguous ranges of `0..count`, one range and one workspace per thread;
/// `f` returns one result per index of its range, in order. The ranges are those of
/// [`map_batch`], so a computation whose items are independent of their range gives the
/// same output for every thread count (the lock-step solver uses this to group samples).
pub fn map_ranges<R, W, I, F>(count: usize, threads: usize, init: I, f: F) -> Vec<R>
where
    R: Send,
    I: Fn() -> W + Sync,
    F: Fn(&mut W, Range<usize>) -> Vec<R> + Sync,
{
    try_map_ranges(count, threads, init, |ws, range| Some(f(ws, range))).unwrap_or_default()
}

/// The fan-out itself: `f` over one contiguous range per thread, None if any range is.
fn try_map_ranges<R, W, I, F>(count: usize, threads: usize, init: I, f: F) -> Option<Vec<R>>
where
    R: Send,
    I: Fn() -> W + Sync,
    F: Fn(&mut W, Range<usize>) -> Option<Vec<R>> + Sync,
{
    let run = |lo: usize, hi: usize| -> Option<Vec<R>> {
        let mut ws = init();
        f(&mut ws, lo..hi)
    };
    let threads = threads.clamp(1, count.clamp(1, MAX_THREADS));
    if threads == 1 {
        return run(0, count);
    }
    let bounds: Vec<usize> = (0..=threads).map(|t| t * count / threads).collect();
    std::thread::scope(|scope| {
        let run = &run;
        let handles: Vec<_> = bounds
            .windows(2)
            .map(|w| {
                let (lo, hi) = (w[0], w[1]);
                std::thread::Builder::new()
                    .spawn_scoped(scope, move || run(lo, hi))
                    .map_err(|_| (lo, hi))
            })
            .collect();
        let parts: Vec<Option<Vec<R>>> = handles
            .into_iter()
            .map(|h| match h {
                Ok(h) => h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)),
                Err((lo, hi)) => run(lo, hi),
            })
            .collect();
        parts
            .into_iter()
            .collect::<Option<Vec<_>>>()
            .map(|p| p.into_iter().flatten().collect())
    })
}

/// The number of threads to use when the caller does not say: all available cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// A requested thread count checked: `None` means all cores, otherwise `1..=MAX_THREADS`.
pub fn thread_count(threads: Option<usize>) -> Result<usize> {
    match threads {
        None => Ok(default_threads()),
        Some(t) if (1..=MAX_THREADS).contains(&t) => Ok(t),
        Some(t) => Err(InputError::new(
            "threads",
            format!("must be between 1 and {MAX_THREADS}, got {t} (not given: all cores)"),
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn order_is_kept_for_every_thread_count() {
        let expected: Vec<usize> = (0..103).map(|i| i * i).collect();
        for threads in [1, 2, 3, 7, 200] {
            assert_eq!(map_batch(103, threads, || (), |_, i| i * i), expected);
        }
        assert!(map_batch(0, 4, || (), |_, i| i).is_empty());
    }

    #[test]
    fn huge_thread_counts_are_clamped_or_refused() {
        // Clamped to MAX_THREADS workers, not a million spawned threads.
        let expected: Vec<usize> = (0..5000).collect();
        assert_eq!(map_batch(5000, usize::MAX, || (), |_, i| i), expected);
        assert_eq!(thread_count(Some(MAX_THREADS)), Ok(MAX_THREADS));
        for bad in [0, MAX_THREADS + 1, usize::MAX] {
            let e = thread_count(Some(bad)).unwrap_err();
            assert_eq!(e.argument, "threads");
            assert!(e.problem.contains("between 1 and 1024"), "{e}");
        }
    }

    #[test]
    fn a_cancelled_batch_stops_and_says_so() {
        let cancel = Cancel::new();
        let done = std::sync::atomic::AtomicUsize::new(0);
        let out = try_map_batch(
            10_000,
            2,
            &cancel,
            || (),
            |_, i| {
                if i == 10 {
                    cancel.cancel();
                }
                done.fetch_add(1, Ordering::Relaxed);
            },
        );
        assert!(out.is_none());
        assert!(done.load(Ordering::Relaxed) < 10_000);
        assert!(!Cancel::default().is_cancelled());
    }
}
