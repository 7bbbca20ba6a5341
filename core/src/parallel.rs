//! Per-agent work spread over a few threads.
//!
//! The learner's PPO updates and the service's discriminator updates are independent per agent
//! (each agent has its own networks, optimiser state and random stream), so an iteration can run
//! them side by side. [`for_each_mut`] hands each thread a contiguous run of agents and returns
//! when every one is done; the result does not depend on the number of threads, because no agent's
//! work reads another's.

use std::num::NonZeroUsize;

/// Threads to use for `tasks` independent tasks when the setting is `setting` (`0` = one per
/// core the process may run on): never more than the tasks, at least one.
pub fn threads_for(setting: u32, tasks: usize) -> usize {
    let wanted = match setting {
        0 => std::thread::available_parallelism().map_or(1, NonZeroUsize::get),
        n => n as usize,
    };
    wanted.min(tasks).max(1)
}

/// Calls `f(index, item)` for every item of `items`, on up to `threads` threads: the calling
/// thread takes the first run of items and scoped threads the others, so with `threads <= 1` (or
/// one item) nothing is spawned. A panic in `f` is propagated to the caller.
pub fn for_each_mut<T, F>(items: &mut [T], threads: usize, f: F)
where
    T: Send,
    F: Fn(usize, &mut T) + Sync,
{
    let threads = threads.min(items.len()).max(1);
    if threads == 1 {
        for (i, item) in items.iter_mut().enumerate() {
            f(i, item);
        }
        return;
    }
    let per_thread = items.len().div_ceil(threads);
    let f = &f;
    std::thread::scope(|scope| {
        let mut runs = items.chunks_mut(per_thread).enumerate();
        let (_, first) = runs.next().expect("at least one item");
        for (run, chunk) in runs {
            scope.spawn(move || {
                for (j, item) in chunk.iter_mut().enumerate() {
                    f(run * per_thread + j, item);
                }
            });
        }
        for (j, item) in first.iter_mut().enumerate() {
            f(j, item);
        }
    });
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_is_visited_once_with_its_index_whatever_the_thread_count() {
        for threads in [0, 1, 2, 3, 7, 20] {
            let mut items: Vec<(usize, u32)> = (0..7).map(|i| (i, 0)).collect();
            for_each_mut(&mut items, threads, |i, item| {
                assert_eq!(i, item.0, "index passed with its item");
                item.1 += 1;
            });
            assert!(items.iter().all(|&(_, visits)| visits == 1), "{threads}");
        }
        let mut empty: Vec<u8> = Vec::new();
        for_each_mut(&mut empty, 4, |_, _| unreachable!("no items"));
    }

    #[test]
    fn work_runs_on_several_threads_when_asked() {
        let mut ids: Vec<Option<std::thread::ThreadId>> = vec![None; 4];
        for_each_mut(&mut ids, 2, |_, id| *id = Some(std::thread::current().id()));
        let first = ids[0];
        assert_eq!(ids[1], first, "the first run stays on the caller");
        assert_eq!(first, Some(std::thread::current().id()));
        assert_ne!(ids[2], first, "the second run on a thread of its own");
        assert_eq!(ids[2], ids[3]);
    }

    #[test]
    fn thread_counts_are_capped_by_the_tasks_and_at_least_one() {
        assert_eq!(threads_for(8, 4), 4);
        assert_eq!(threads_for(2, 4), 2);
        assert_eq!(threads_for(3, 0), 1);
        let auto = threads_for(0, 64);
        assert!((1..=64).contains(&auto));
    }
}
