//! Runs two closures at once, one of them on the same helper thread every time, the
//! other on the caller.
//!
//! The jobs are short (a split layer pass takes 5-50 us, half an update about 0.3 ms).
//! Measured on the 2-core VM: a fresh thread per job, or rayon's pool (which hands jobs to
//! whichever worker is free, and puts idle workers to sleep), cost 100-150 us per update in
//! wake-ups and lost cache. This worker stays on one thread (so what it works on stays in
//! that core's cache) and spins for a short while between jobs before it sleeps (so a
//! back-to-back job finds it awake).
//!
//! The helper's job is taken, not handed over: whoever of the two threads claims it first
//! runs it. When the caller finishes its own closure and the helper has not yet claimed
//! the other (asleep, or its core busy with another process), the caller runs it too. A
//! pass then costs what it costs on one thread, never a wait for a descheduled helper;
//! which thread ran a closure never changes what it computes.

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, AtomicU64, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

/// No job posted.
const IDLE: u8 = 0;
/// A caller is writing its job into the slot.
const POSTING: u8 = 6;
/// A job is posted and nobody has claimed it.
const POSTED: u8 = 1;
/// The helper claimed the job and runs it.
const RUNNING: u8 = 2;
/// The helper finished the job (its panic, if any, is stored).
const DONE: u8 = 3;
/// The caller claimed the job itself.
const TAKEN_BACK: u8 = 4;
/// The worker is being dropped.
const EXIT: u8 = 5;

/// Jobs posted and jobs taken back, over every worker of the process (for benchmarks: the
/// share of split work the helpers really did).
static POSTED_ALL: AtomicU64 = AtomicU64::new(0);
static TAKEN_BACK_ALL: AtomicU64 = AtomicU64::new(0);

/// (jobs posted, jobs the caller ran itself) so far, over every worker of the process.
pub fn job_counts() -> (u64, u64) {
    (POSTED_ALL.load(Ordering::Relaxed), TAKEN_BACK_ALL.load(Ordering::Relaxed))
}

/// How long the helper spins for the next job before it parks.
const SPIN: Duration = Duration::from_millis(2);

/// A job: a borrowed closure whose lifetime `join` erases and guarantees.
struct Job(*mut (dyn FnMut() + Send));

struct Shared {
    state: AtomicU8,
    /// Written by the caller before `state = POSTED`, read by whoever claims the job.
    job: UnsafeCell<Option<Job>>,
    /// Written by the helper before `state = DONE`, read by the caller after it sees DONE.
    panic: UnsafeCell<Option<Box<dyn Any + Send>>>,
    /// Jobs the caller ran itself because the helper had not claimed them.
    taken_back: AtomicU64,
    /// Jobs posted so far: a helper woken from its sleep by a new one spins again (more
    /// jobs follow), instead of going back to sleep when that one was taken back.
    posted: AtomicU64,
}

// SAFETY: `job` and `panic` are only touched by one side at a time, handed over through
// `state` (Release stores and Acquire loads; the claim is a compare-exchange, so exactly
// one thread wins it), see `join` and `helper_loop`.
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// A second thread that runs one half of a job while the caller runs the other.
pub struct PairWorker {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

impl Default for PairWorker {
    fn default() -> Self {
        Self::new()
    }
}

impl std::fmt::Debug for PairWorker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PairWorker").field("taken_back", &self.taken_back()).finish()
    }
}

impl PairWorker {
    /// Starts the helper thread (it sleeps until a job comes).
    pub fn new() -> Self {
        let shared = Arc::new(Shared {
            state: AtomicU8::new(IDLE),
            job: UnsafeCell::new(None),
            panic: UnsafeCell::new(None),
            taken_back: AtomicU64::new(0),
            posted: AtomicU64::new(0),
        });
        let s = shared.clone();
        let handle = thread::Builder::new()
            .name("flock-pair-worker".into())
            .spawn(move || helper_loop(&s))
            .expect("spawn the pair worker thread");
        PairWorker { shared, handle: Some(handle) }
    }

    /// How many jobs the caller ran itself because the helper was not there to claim them.
    pub fn taken_back(&self) -> u64 {
        self.shared.taken_back.load(Ordering::Relaxed)
    }

    /// Runs `a` on the helper thread (or on this one, after `b`, if the helper has not
    /// claimed it by then) and `b` on this one; returns when both are done. A panic in
    /// either is propagated here after both have finished. Called while another thread's
    /// join is in flight on the same worker (or from inside a job), it runs `b` then `a`
    /// on this thread.
    pub fn join<RA: Send, RB>(&self, a: impl FnOnce() -> RA + Send, b: impl FnOnce() -> RB) -> (RA, RB) {
        if self.shared.state.compare_exchange(IDLE, POSTING, Ordering::Acquire, Ordering::Relaxed).is_err() {
            let rb = b();
            return (a(), rb);
        }
        let mut a = Some(a);
        let mut ra: Option<RA> = None;
        let mut job = || ra = Some((a.take().expect("job runs once"))());
        let ptr: *mut (dyn FnMut() + Send + '_) = &mut job;
        // SAFETY: the lifetime is erased only for the hand-over; this function does not
        // return (nor unwind) before the job has run to its end (DONE, or run here),
        // after which nobody touches the closure.
        let ptr: *mut (dyn FnMut() + Send + 'static) = unsafe { std::mem::transmute(ptr) };
        unsafe { *self.shared.job.get() = Some(Job(ptr)) };
        self.shared.posted.fetch_add(1, Ordering::Relaxed);
        POSTED_ALL.fetch_add(1, Ordering::Relaxed);
        self.shared.state.store(POSTED, Ordering::Release);
        self.handle.as_ref().expect("worker alive").thread().unpark();

        let rb = catch_unwind(AssertUnwindSafe(b));
        let panic_a =
            if self.shared.state.compare_exchange(POSTED, TAKEN_BACK, Ordering::Acquire, Ordering::Acquire).is_ok() {
                // The helper never claimed it: run it here.
                self.shared.taken_back.fetch_add(1, Ordering::Relaxed);
                TAKEN_BACK_ALL.fetch_add(1, Ordering::Relaxed);
                // SAFETY: we won the claim, so the job is ours alone.
                let Job(ptr) = unsafe { (*self.shared.job.get()).take() }.expect("a job was posted");
                catch_unwind(AssertUnwindSafe(|| unsafe { (*ptr)() })).err()
            } else {
                let mut spins = 0u32;
                while self.shared.state.load(Ordering::Acquire) != DONE {
                    spins += 1;
                    if spins < 1 << 20 { std::hint::spin_loop() } else { thread::yield_now() }
                }
                // SAFETY: DONE was stored with Release after the helper wrote `panic`.
                unsafe { (*self.shared.panic.get()).take() }
            };
        self.shared.state.store(IDLE, Ordering::Release);
        // `job` (and what it borrows) lives on this frame until the function returns.
        match (panic_a, rb) {
            (Some(p), _) => resume_unwind(p),
            (None, Err(p)) => resume_unwind(p),
            (None, Ok(rb)) => (ra.expect("the job ran"), rb),
        }
    }
}

fn helper_loop(s: &Shared) {
    loop {
        let mut idle_since = Instant::now();
        let mut seen = s.posted.load(Ordering::Relaxed);
        loop {
            match s.state.load(Ordering::Acquire) {
                POSTED => {
                    if s.state.compare_exchange(POSTED, RUNNING, Ordering::Acquire, Ordering::Acquire).is_ok() {
                        break;
                    }
                }
                EXIT => return,
                _ if idle_since.elapsed() < SPIN => std::hint::spin_loop(),
                _ => {
                    thread::park_timeout(Duration::from_millis(50));
                    // Woken by jobs (even ones the caller took back before we got here):
                    // more are coming, so spin for the next one.
                    let now = s.posted.load(Ordering::Relaxed);
                    if now != seen {
                        seen = now;
                        idle_since = Instant::now();
                    }
                }
            }
        }
        // SAFETY: the caller stored the job before POSTED (Release; our claim is Acquire)
        // and keeps the closure alive until we store DONE; the claim makes it ours alone.
        let Job(ptr) = unsafe { (*s.job.get()).take() }.expect("a job was posted");
        let result = catch_unwind(AssertUnwindSafe(|| unsafe { (*ptr)() }));
        unsafe { *s.panic.get() = result.err() };
        s.state.store(DONE, Ordering::Release);
    }
}

impl Drop for PairWorker {
    fn drop(&mut self) {
        self.shared.state.store(EXIT, Ordering::Release);
        if let Some(h) = self.handle.take() {
            h.thread().unpark();
            let _ = h.join();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn runs_both_and_returns_both_results() {
        let w = PairWorker::new();
        let mut left = vec![0u64; 1000];
        let mut right = vec![0u64; 1000];
        let mut on_helper = 0;
        for round in 0..200u64 {
            let (a, b) = w.join(
                || {
                    left.iter_mut().for_each(|x| *x += round);
                    thread::current().name().map(str::to_string)
                },
                || {
                    right.iter_mut().for_each(|x| *x += 2 * round);
                    7
                },
            );
            on_helper += (a.as_deref() == Some("flock-pair-worker")) as u64;
            assert_eq!(b, 7);
        }
        let s: u64 = (0..200).sum();
        assert!(left.iter().all(|x| *x == s) && right.iter().all(|x| *x == 2 * s));
        // Every job ran once, on the helper or taken back by the caller.
        assert_eq!(on_helper + w.taken_back(), 200);
    }

    #[test]
    fn a_panic_in_either_half_reaches_the_caller_after_both_finish() {
        let w = PairWorker::new();
        let r = catch_unwind(AssertUnwindSafe(|| w.join(|| panic!("helper half"), || 1)));
        assert!(r.is_err());
        let r = catch_unwind(AssertUnwindSafe(|| w.join(|| 1, || panic!("caller half"))));
        assert!(r.is_err());
        // Still usable afterwards.
        assert_eq!(w.join(|| 2, || 3), (2, 3));
    }
}
