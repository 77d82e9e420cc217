//! Deterministic fan-out over std threads (no rayon).

/// Maps `f` over `0..count` on up to `threads` scoped threads, one workspace per thread.
///
/// Each thread takes one contiguous range and results come back in index order, so the
/// output is the same for every thread count (each item is computed independently).
pub fn map_batch<R, W, I, F>(count: usize, threads: usize, init: I, f: F) -> Vec<R>
where
    R: Send,
    I: Fn() -> W + Sync,
    F: Fn(&mut W, usize) -> R + Sync,
{
    let threads = threads.clamp(1, count.max(1));
    if threads == 1 {
        let mut ws = init();
        return (0..count).map(|i| f(&mut ws, i)).collect();
    }
    let bounds: Vec<usize> = (0..=threads).map(|t| t * count / threads).collect();
    std::thread::scope(|scope| {
        let handles: Vec<_> = bounds
            .windows(2)
            .map(|w| {
                let (lo, hi) = (w[0], w[1]);
                let (init, f) = (&init, &f);
                scope.spawn(move || {
                    let mut ws = init();
                    (lo..hi).map(|i| f(&mut ws, i)).collect::<Vec<R>>()
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|e| std::panic::resume_unwind(e)))
            .collect()
    })
}

/// The number of threads to use when the caller does not say: all available cores.
pub fn default_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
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
}
