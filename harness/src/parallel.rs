//! Running one computation on rayon's pool with the pool's other workers kept awake.
//!
//! A flow method's call is a few hundred parallel steps, many of them short, with gaps
//! between them (a serial step, a join waiting for the last task). A rayon worker that finds
//! no work for about 30 µs goes to sleep, and on the 2-vCPU VM these figures come from a
//! sleeping worker takes 50–100 µs to wake again (its vCPU halts): `perf` counted some twenty
//! sleeps in a 1280x720 DIS call on 2 threads and as many in a Farneback call, many of them
//! on the call's critical path. [`with_workers_awake`] runs the computation with one helper
//! job per other worker that runs the pool's jobs as they appear and spins between them, so
//! the workers stay awake for the call and no longer. Results do not change: the helpers only
//! run jobs the computation would have run anyway.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// How long a helper goes without finding a job before it gives up and lets its worker sleep.
/// It bounds what a helper can cost: a helper that a worker picked up while waiting inside a
/// job of its own keeps that job from resuming until the helper returns.
const IDLE_LIMIT: Duration = Duration::from_micros(500);

/// Runs `f` on a thread of rayon's current pool (from outside the pool, the calling thread
/// waits for it), with the pool's other workers kept looking for its jobs while it runs.
/// On a one-thread pool, `f` runs as it is.
pub fn with_workers_awake<R: Send>(f: impl FnOnce() -> R + Send) -> R {
    let done = AtomicBool::new(false);
    let done = &done;
    rayon::scope(move |scope| {
        // Set also when `f` panics, so that the helpers stop and the scope can end.
        let _stop = SetOnDrop(done);
        let home = rayon::current_thread_index();
        for _ in 1..rayon::current_num_threads() {
            scope.spawn(move |_| keep_looking_for_work(done, home));
        }
        f()
    })
}

/// Sets its flag when dropped.
struct SetOnDrop<'a>(&'a AtomicBool);

impl Drop for SetOnDrop<'_> {
    fn drop(&mut self) {
        self.0.store(true, Ordering::Release);
    }
}

/// Runs pool jobs as they appear until `done`, or until none has appeared for
/// [`IDLE_LIMIT`].
fn keep_looking_for_work(done: &AtomicBool, home: Option<usize>) {
    // On the computation's own thread (it found this job while waiting inside the
    // computation), spinning would hold the computation up: return at once.
    if rayon::current_thread_index() == home {
        return;
    }
    let mut idle_since = Instant::now();
    while !done.load(Ordering::Acquire) {
        if rayon::yield_now() == Some(rayon::Yield::Executed) {
            idle_since = Instant::now();
            continue;
        }
        if idle_since.elapsed() > IDLE_LIMIT {
            return;
        }
        // A short pause between polls, so that polling the other workers' queues does not
        // keep their cache lines away from them.
        for _ in 0..32 {
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn runs_the_computation_and_returns_its_result_on_any_pool() {
        for threads in [1, 2, 3] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let sum: u64 =
                pool.install(|| with_workers_awake(|| (0..10_000u64).into_par_iter().sum::<u64>()));
            assert_eq!(sum, 49_995_000, "{threads} threads");
            // From outside the pool too, and nested.
            let nested = pool.install(|| {
                with_workers_awake(|| {
                    (0..8u64)
                        .into_par_iter()
                        .map(|k| with_workers_awake(|| (0..k).sum::<u64>()))
                        .sum::<u64>()
                })
            });
            assert_eq!(
                nested,
                (0..8u64).map(|k| k * k.saturating_sub(1) / 2).sum::<u64>(),
                "{threads} threads"
            );
        }
    }

    #[test]
    fn a_panic_in_the_computation_reaches_the_caller_and_stops_the_helpers() {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let caught = pool.install(|| std::panic::catch_unwind(|| with_workers_awake(|| panic!("inside"))));
        assert!(caught.is_err());
        // The pool still works afterwards.
        assert_eq!(pool.install(|| with_workers_awake(|| 7)), 7);
    }
}
