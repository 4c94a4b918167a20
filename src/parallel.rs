//! Splitting independent work over the machine's cores.

use std::sync::atomic::{AtomicUsize, Ordering};

/// Threads asked for (`--threads`); 0: all cores.
static THREADS: AtomicUsize = AtomicUsize::new(0);

/// Sets how many threads vti's parallel work and the model's kernels use, before any of them
/// start. candle and rayon read `RAYON_NUM_THREADS` once, at their first parallel call.
pub fn set_threads(n: usize) {
    THREADS.store(n, Ordering::Relaxed);
    // SAFETY: called from `main`'s thread before any other thread exists.
    unsafe { std::env::set_var("RAYON_NUM_THREADS", n.to_string()) };
}

/// The threads to use: `--threads`, else every core.
pub fn threads() -> usize {
    match THREADS.load(Ordering::Relaxed) {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
}

/// Maps `f` over `items` on all cores, keeping the order. The items are handed out in small
/// batches as threads come free, so that a thread with easy items, or a core that other work
/// releases, does not sit idle while another thread finishes a large share.
pub fn map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = threads().min(items.len().max(1));
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let batch = items.len().div_ceil(16 * threads).max(1);
    let batches: Vec<&[T]> = items.chunks(batch).collect();
    let next = AtomicUsize::new(0);
    let work = || {
        let mut done = Vec::new();
        loop {
            let b = next.fetch_add(1, Ordering::Relaxed);
            let Some(chunk) = batches.get(b) else { break };
            done.push((b, chunk.iter().map(&f).collect::<Vec<R>>()));
        }
        done
    };
    let mut done: Vec<(usize, Vec<R>)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|_| s.spawn(work)).collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
            .collect()
    });
    done.sort_unstable_by_key(|(b, _)| *b);
    done.into_iter().flat_map(|(_, r)| r).collect()
}

#[cfg(test)]
mod tests {
    #[test]
    fn results_keep_the_order_of_the_items() {
        for n in [0, 1, 5, 100, 1001] {
            let items: Vec<usize> = (0..n).collect();
            assert_eq!(
                super::map(&items, |x| x * 2),
                items.iter().map(|x| x * 2).collect::<Vec<_>>()
            );
        }
    }
}
