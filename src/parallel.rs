//! Splitting independent work over threads: the thread count (`--threads`) and the one bounded
//! worker pool everything uses, for work on the cores (metrics, tokenising) and for work that
//! waits (requests to an API, videos of a batch).

use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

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

/// Runs `work` over `items` on at most `workers` threads, handing out one item at a time as a
/// thread comes free. Each thread first makes its own state with `init` (a speaker that loads a
/// model, say), on that thread; an error there ends the pool and is returned. `done(i, result)`
/// is called on the calling thread for item `i` as each finishes, in the order they finish;
/// when it returns `false` no further item is handed out (the ones under way still finish).
pub fn pool<T, S, R, E>(
    items: &[T],
    workers: usize,
    init: impl Fn() -> Result<S, E> + Sync,
    work: impl Fn(&mut S, &T) -> R + Sync,
    mut done: impl FnMut(usize, R) -> bool,
) -> Result<(), E>
where
    T: Sync,
    R: Send,
    E: Send,
{
    let workers = workers.clamp(1, items.len().max(1));
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let failed: Mutex<Option<E>> = Mutex::new(None);
    std::thread::scope(|scope| {
        // A worker hands over each result before it takes the next item, so that a `done` that
        // says stop leaves at most one item under way per worker.
        let (tx, rx) = mpsc::sync_channel::<(usize, R)>(0);
        for _ in 0..workers {
            let tx = tx.clone();
            let (next, stop, failed, init, work) = (&next, &stop, &failed, &init, &work);
            scope.spawn(move || {
                let mut state = match init() {
                    Ok(s) => s,
                    Err(e) => {
                        stop.store(true, Ordering::SeqCst);
                        failed
                            .lock()
                            .unwrap_or_else(|p| p.into_inner())
                            .get_or_insert(e);
                        return;
                    }
                };
                while !stop.load(Ordering::SeqCst) {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    let Some(item) = items.get(i) else { break };
                    if tx.send((i, work(&mut state, item))).is_err() {
                        break;
                    }
                }
            });
        }
        drop(tx);
        for (i, result) in rx {
            if !done(i, result) {
                stop.store(true, Ordering::SeqCst);
            }
        }
    });
    match failed.into_inner().unwrap_or_else(|p| p.into_inner()) {
        Some(e) => Err(e),
        None => Ok(()),
    }
}

/// `f` of every item on at most `workers` threads, in the items' order.
pub fn map_on<T: Sync, R: Send>(items: &[T], workers: usize, f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let mut done: Vec<(usize, R)> = Vec::with_capacity(items.len());
    let finished = pool(
        items,
        workers,
        || Ok::<(), std::convert::Infallible>(()),
        |_, item| f(item),
        |i, r| {
            done.push((i, r));
            true
        },
    );
    let Ok(()) = finished;
    done.sort_unstable_by_key(|(i, _)| *i);
    done.into_iter().map(|(_, r)| r).collect()
}

/// Maps `f` over `items` on [`threads`] threads, keeping the order. The items are handed out in
/// small batches as threads come free, so that a thread with easy items, or a core that other
/// work releases, does not sit idle while another thread finishes a large share.
pub fn map<T: Sync, R: Send>(items: &[T], f: impl Fn(&T) -> R + Sync) -> Vec<R> {
    let threads = threads().min(items.len().max(1));
    if threads == 1 {
        return items.iter().map(f).collect();
    }
    let batch = items.len().div_ceil(16 * threads).max(1);
    let batches: Vec<&[T]> = items.chunks(batch).collect();
    map_on(&batches, threads, |chunk| {
        chunk.iter().map(&f).collect::<Vec<R>>()
    })
    .into_iter()
    .flatten()
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn results_keep_the_order_of_the_items() {
        for n in [0, 1, 5, 100, 1001] {
            let items: Vec<usize> = (0..n).collect();
            let twice: Vec<usize> = items.iter().map(|x| x * 2).collect();
            assert_eq!(map(&items, |x| x * 2), twice);
            for workers in [1, 3, 64] {
                assert_eq!(map_on(&items, workers, |x| x * 2), twice);
            }
        }
    }

    #[test]
    fn the_pool_runs_at_most_its_workers_at_once_each_with_its_own_state() {
        let busy = AtomicUsize::new(0);
        let most = AtomicUsize::new(0);
        let states = AtomicUsize::new(0);
        let items: Vec<usize> = (0..40).collect();
        let mut seen = Vec::new();
        pool(
            &items,
            3,
            || Ok::<usize, ()>(states.fetch_add(1, Ordering::SeqCst)),
            |_, &i| {
                let now = busy.fetch_add(1, Ordering::SeqCst) + 1;
                most.fetch_max(now, Ordering::SeqCst);
                std::thread::sleep(std::time::Duration::from_millis(2));
                busy.fetch_sub(1, Ordering::SeqCst);
                i
            },
            |i, r| {
                assert_eq!(i, r);
                seen.push(i);
                true
            },
        )
        .unwrap();
        seen.sort_unstable();
        assert_eq!(seen, items);
        assert!(most.load(Ordering::SeqCst) <= 3);
        assert_eq!(states.load(Ordering::SeqCst), 3);
    }

    #[test]
    fn the_pool_stops_handing_out_items_when_told_and_reports_a_failed_start() {
        let items: Vec<usize> = (0..100).collect();
        let mut finished = 0;
        pool(
            &items,
            2,
            || Ok::<(), ()>(()),
            |_, &i| i,
            |_, _| {
                finished += 1;
                finished < 5
            },
        )
        .unwrap();
        // The two workers may each have one item under way when told to stop.
        assert!((5..=7).contains(&finished), "{finished}");
        let started = AtomicUsize::new(0);
        let e = pool(
            &items,
            4,
            || match started.fetch_add(1, Ordering::SeqCst) {
                0 => Err("no model"),
                _ => Ok(()),
            },
            |_, &i| i,
            |_, _| true,
        );
        assert_eq!(e, Err("no model"));
    }
}
