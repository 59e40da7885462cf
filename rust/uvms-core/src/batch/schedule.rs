//! The batch's thread schedule: the per-thread scratch slots, guided claims of environment
//! runs, and the keep-warm spin between steps. Without the `parallel` feature only the
//! calling thread's slot and the sequential path remain.
#![cfg_attr(not(feature = "parallel"), allow(dead_code))]

use super::storage::{Chunk, Dims};
use crate::env::step::{Shared, Worker};
use crate::error::TaskError;
use crate::model::Model;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};

/// A worker's scratch on its own cache lines (the threads write theirs constantly).
#[repr(align(128))]
pub(crate) struct Padded(pub(crate) Mutex<Worker>);

/// Batches smaller than this step on the calling thread (a pool hand-off costs more).
pub(crate) const SEQUENTIAL_BELOW: usize = 8;

/// A parallel step's threads claim runs of environments at run time, each a share
/// `1 / (CLAIM_SHARE * threads)` of those not yet claimed and at least `MIN_CLAIM`:
/// large runs first, small ones at the end, so the threads finish within a few
/// environments of each other.
pub(crate) const CLAIM_SHARE: usize = 2;

pub(crate) const MIN_CLAIM: usize = 4;

/// How long a pool worker stays awake after a parallel step, waiting for the next one, when
/// the driver called this step sooner than that after the last one.
pub(crate) const KEEP_WARM: std::time::Duration = std::time::Duration::from_micros(500);

/// Spin until the batch's step counter moves past `epoch` (the next step has started) or
/// [`KEEP_WARM`] has passed.
pub(crate) fn keep_warm(counter: &AtomicUsize, epoch: usize) {
    let start = std::time::Instant::now();
    while counter.load(Ordering::Acquire) == epoch && start.elapsed() < KEEP_WARM {
        std::hint::spin_loop();
    }
}

/// This thread's scratch (each rayon worker has its own; uncontended): `index` is the
/// thread's index in the batch's pool (`ThreadPool::current_thread_index`), `None` for the
/// calling thread, which has the last slot.
pub(crate) fn lock(workers: &[Padded], index: Option<usize>) -> std::sync::MutexGuard<'_, Worker> {
    let i = index.unwrap_or(workers.len() - 1) % workers.len();
    workers[i].0.lock().unwrap_or_else(|e| e.into_inner())
}

/// Counts a claimed run of environments (its length) as finished when dropped (also on a
/// panic).
pub(crate) struct Finished<'a>(pub(crate) &'a AtomicUsize, pub(crate) usize);

impl Drop for Finished<'_> {
    fn drop(&mut self) {
        self.0.fetch_add(self.1, Ordering::AcqRel);
    }
}

/// The batch's threads: a rayon pool, one scratch slot per thread (the last one the
/// calling thread's), and the keep-warm state between parallel steps.
pub(crate) struct Scheduler {
    workers: Vec<Padded>,
    #[cfg(feature = "parallel")]
    pool: rayon::ThreadPool,
    /// Parallel steps started (the workers' keep-warm spin watches it), and when the last
    /// one ended.
    epoch: Arc<AtomicUsize>,
    last_step_end: Option<std::time::Instant>,
    /// The process the pool's threads live in. A `fork` copies the batch but not the
    /// threads: the child finds another id and builds its own pool on first use.
    pid: u32,
}

#[cfg(feature = "parallel")]
fn build_pool(threads: usize) -> Result<rayon::ThreadPool, TaskError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| TaskError::invalid("num_threads", e.to_string()))
}

/// Largest thread count of a batch.
pub const MAX_THREADS: usize = 1024;

impl Scheduler {
    /// `threads` workers (0 = all cores), each with scratch for `model`.
    pub(crate) fn new(threads: usize, model: &Model) -> Result<Self, TaskError> {
        if threads > MAX_THREADS {
            return Err(TaskError::invalid(
                "num_threads",
                format!(
                    "expected an integer in [0, {MAX_THREADS}] (0: one per core), got {threads}"
                ),
            ));
        }
        let threads = if threads == 0 {
            std::thread::available_parallelism().map_or(1, |n| n.get())
        } else {
            threads
        };
        #[cfg(feature = "parallel")]
        let (pool, mut workers) = {
            let pool = build_pool(threads)?;
            // Each worker's scratch is built on its own thread: its heap blocks come from
            // that thread's allocator arena, away from the other workers' (no false
            // sharing). The last scratch is the calling thread's (it steps runs too).
            let workers = pool.broadcast(|_| Padded(Mutex::new(Worker::new(model))));
            (pool, workers)
        };
        #[cfg(not(feature = "parallel"))]
        let mut workers = {
            if threads > 1 {
                return Err(TaskError::invalid(
                    "num_threads",
                    format!(
                        "expected 0 or 1: uvms-core was built without its `parallel` feature, \
                         got {threads}"
                    ),
                ));
            }
            Vec::new()
        };
        workers.push(Padded(Mutex::new(Worker::new(model))));
        Ok(Self {
            workers,
            #[cfg(feature = "parallel")]
            pool,
            epoch: Arc::new(AtomicUsize::new(0)),
            last_step_end: None,
            pid: std::process::id(),
        })
    }

    /// After a `fork`: a pool of the same size for this process. The parent's pool is
    /// leaked, not dropped: its threads do not exist here, and its registry must not be
    /// touched (a job sent to it would wait forever). The scratch slots were copied with
    /// the rest of the memory and stay valid.
    #[cfg(feature = "parallel")]
    fn ensure_own_pool(&mut self) {
        let pid = std::process::id();
        if pid == self.pid {
            return;
        }
        let threads = self.pool.current_num_threads();
        if let Ok(pool) = build_pool(threads) {
            std::mem::forget(std::mem::replace(&mut self.pool, pool));
            self.epoch = Arc::new(AtomicUsize::new(0));
            self.last_step_end = None;
            self.pid = pid;
        }
    }

    pub(crate) fn num_threads(&self) -> usize {
        #[cfg(feature = "parallel")]
        return self.pool.current_num_threads();
        #[cfg(not(feature = "parallel"))]
        return 1;
    }

    /// Run `f(scratch)` for every item of a parallel iterator on the pool (reset,
    /// controller actions: no keep-warm), each with its thread's scratch.
    #[cfg(feature = "parallel")]
    pub(crate) fn for_each<I, F>(&mut self, items: I, f: F)
    where
        I: rayon::iter::IndexedParallelIterator,
        F: Fn(I::Item, &mut Worker) + Sync + Send,
    {
        self.ensure_own_pool();
        // Release workers still spinning after a step.
        self.epoch.fetch_add(1, Ordering::AcqRel);
        let (pool, workers) = (&self.pool, &self.workers);
        self.pool.install(|| {
            items.for_each(|item| {
                let mut w = lock(workers, pool.current_thread_index());
                f(item, &mut w)
            })
        });
    }

    /// Run `f(scratch)` for every item, in order, on the calling thread.
    #[cfg(not(feature = "parallel"))]
    pub(crate) fn for_each<I, F>(&mut self, items: I, f: F)
    where
        I: Iterator,
        F: Fn(I::Item, &mut Worker),
    {
        let mut w = lock(&self.workers, None);
        items.for_each(|item| f(item, &mut w));
    }

    /// Step every environment of `whole`: on the calling thread alone for one thread or a
    /// small batch, else by guided claims of runs shared with the pool's workers.
    pub(crate) fn step(&mut self, whole: Chunk<'_>, sh: &Shared<'_>, dims: Dims) {
        #[cfg(feature = "parallel")]
        if self.num_threads() > 1 && whole.len() >= SEQUENTIAL_BELOW {
            self.step_parallel(whole, sh, dims);
            return;
        }
        // One chunk on the calling thread: no hand-off latency (results are identical).
        let mut w = self.workers[0].0.lock().unwrap_or_else(|e| e.into_inner());
        whole.step(sh, &mut w, dims);
    }

    /// [`Self::step`] on the pool (guided claims, keep-warm).
    #[cfg(feature = "parallel")]
    fn step_parallel(&mut self, whole: Chunk<'_>, sh: &Shared<'_>, dims: Dims) {
        self.ensure_own_pool();
        let n = whole.len();
        // The calling thread and `nw - 1` pool workers claim contiguous runs of
        // environments and step each by the same sequential loop; the caller claims from
        // the front, the workers from the back, so that an environment is usually stepped
        // by the same thread (and its data stays in that core's cache) from step to step.
        // Runs shrink as the unclaimed middle does (guided scheduling), so no thread waits
        // long for another's last run. The caller works instead of sleeping, and the
        // workers are kept awake between steps (`keep_warm`): waking a sleeping thread
        // costs 0.1-1 ms on a virtual machine.
        let nw = self.pool.current_num_threads();
        let unit = if sh.lanes { crate::lanes::LANES } else { 1 };
        let unclaimed = Mutex::new(Some(whole));
        let finished = AtomicUsize::new(0);
        let pool = &self.pool;
        let workers = &self.workers;
        let run = |from_front: bool| loop {
            let claimed = {
                let mut g = unclaimed.lock().unwrap_or_else(|e| e.into_inner());
                let Some(rest) = g.take() else { break };
                let len = rest.len();
                let k = (len / (CLAIM_SHARE * nw)).max(MIN_CLAIM);
                // Whole lane groups where the steps run in them (the results are the same
                // either way; a claim's remainder runs one by one).
                let k = k.next_multiple_of(unit).min(len);
                let (mine, left) = if from_front {
                    rest.split_at(k, dims)
                } else {
                    let (left, mine) = rest.split_at(len - k, dims);
                    (mine, left)
                };
                *g = (left.len() > 0).then_some(left);
                mine
            };
            // Counted even if the run panics, so that the caller's wait below ends and
            // the scope passes the panic on (instead of spinning forever).
            let _done = Finished(&finished, claimed.len());
            let mut w = lock(workers, pool.current_thread_index());
            claimed.step(sh, &mut w, dims);
        };
        let gap = self
            .last_step_end
            .map_or(std::time::Duration::MAX, |t| t.elapsed());
        let epoch_counter = &self.epoch;
        let mut epoch = 0;
        self.pool.in_place_scope(|scope| {
            for _ in 1..nw {
                scope.spawn(|_| run(false));
            }
            // Release the workers spinning in `keep_warm` only now that their jobs are
            // queued: they find them at once instead of going to sleep in between.
            epoch = epoch_counter.fetch_add(1, Ordering::AcqRel) + 1;
            run(true);
            // Wait for the workers' last runs here, awake, rather than asleep in the
            // scope's latch.
            while finished.load(Ordering::Acquire) < n {
                std::hint::spin_loop();
            }
        });
        // Keep the workers awake only for a driver that calls again soon: the gap before
        // this step predicts the next one (a policy update between steps would only be
        // slowed by spinning workers).
        let now = std::time::Instant::now();
        if gap < KEEP_WARM {
            for _ in 1..nw {
                let counter = Arc::clone(&self.epoch);
                self.pool.spawn(move || keep_warm(&counter, epoch));
            }
        }
        self.last_step_end = Some(now);
    }
}
