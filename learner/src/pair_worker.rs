//! Runs two closures at once, one of them always on the same helper thread.
//!
//! CACER-DP's actor and critic halves take about half a millisecond each. Measured on the
//! 2-core VM: a fresh thread per update, or rayon's pool (which hands the halves to
//! whichever worker is free, and puts idle workers to sleep), cost 100-150 us per update
//! in wake-ups and lost cache, most of what the parallelism saves. This worker stays on
//! one thread (so the actor's weights stay in that core's cache) and spins for a short
//! while between jobs before it sleeps (so a back-to-back update finds it awake).

use std::any::Any;
use std::cell::UnsafeCell;
use std::panic::{AssertUnwindSafe, catch_unwind, resume_unwind};
use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

const IDLE: u8 = 0;
const JOB: u8 = 1;
const DONE: u8 = 2;
const EXIT: u8 = 3;

/// How long the helper spins for the next job before it parks.
const SPIN: Duration = Duration::from_millis(2);

/// A job: a borrowed closure whose lifetime `join` erases and guarantees.
struct Job(*mut (dyn FnMut() + Send));

struct Shared {
    state: AtomicU8,
    /// Written by the caller before `state = JOB`, read by the helper after it sees JOB.
    job: UnsafeCell<Option<Job>>,
    /// Written by the helper before `state = DONE`, read by the caller after it sees DONE.
    panic: UnsafeCell<Option<Box<dyn Any + Send>>>,
}

// SAFETY: `job` and `panic` are only touched by one side at a time, handed over through
// `state` with Release stores and Acquire loads (see `join` and `helper_loop`).
unsafe impl Sync for Shared {}
unsafe impl Send for Shared {}

/// A second thread that runs one half of an update while the caller runs the other.
pub struct PairWorker {
    shared: Arc<Shared>,
    handle: Option<JoinHandle<()>>,
}

impl Default for PairWorker {
    fn default() -> Self {
        Self::new()
    }
}

impl PairWorker {
    /// Starts the helper thread (it sleeps until a job comes).
    pub fn new() -> Self {
        let shared =
            Arc::new(Shared { state: AtomicU8::new(IDLE), job: UnsafeCell::new(None), panic: UnsafeCell::new(None) });
        let s = shared.clone();
        let handle = thread::Builder::new()
            .name("flock-pair-worker".into())
            .spawn(move || helper_loop(&s))
            .expect("spawn the pair worker thread");
        PairWorker { shared, handle: Some(handle) }
    }

    /// Runs `a` on the helper thread and `b` on this one; returns when both are done.
    /// A panic in either is propagated here after both have finished.
    pub fn join<RA: Send, RB>(&self, a: impl FnOnce() -> RA + Send, b: impl FnOnce() -> RB) -> (RA, RB) {
        let mut a = Some(a);
        let mut ra: Option<RA> = None;
        let mut job = || ra = Some((a.take().expect("job runs once"))());
        let ptr: *mut (dyn FnMut() + Send + '_) = &mut job;
        // SAFETY: the lifetime is erased only for the hand-over; this function does not
        // return (nor unwind) before the helper has set DONE, after which it no longer
        // touches the closure.
        let ptr: *mut (dyn FnMut() + Send + 'static) = unsafe { std::mem::transmute(ptr) };
        unsafe { *self.shared.job.get() = Some(Job(ptr)) };
        self.shared.state.store(JOB, Ordering::Release);
        self.handle.as_ref().expect("worker alive").thread().unpark();

        let rb = catch_unwind(AssertUnwindSafe(b));
        let mut spins = 0u32;
        while self.shared.state.load(Ordering::Acquire) != DONE {
            spins += 1;
            if spins < 1 << 20 { std::hint::spin_loop() } else { thread::yield_now() }
        }
        // SAFETY: DONE was stored with Release after the helper wrote `panic`.
        let panic_a = unsafe { (*self.shared.panic.get()).take() };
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
        let idle_since = Instant::now();
        let state = loop {
            match s.state.load(Ordering::Acquire) {
                JOB => break JOB,
                EXIT => break EXIT,
                _ if idle_since.elapsed() < SPIN => std::hint::spin_loop(),
                _ => thread::park_timeout(Duration::from_millis(50)),
            }
        };
        if state == EXIT {
            return;
        }
        // SAFETY: the caller stored the job before JOB (Release; we loaded Acquire) and
        // keeps the closure alive until we store DONE.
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
            assert_eq!(a.as_deref(), Some("flock-pair-worker"));
            assert_eq!(b, 7);
        }
        let s: u64 = (0..200).sum();
        assert!(left.iter().all(|x| *x == s) && right.iter().all(|x| *x == 2 * s));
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
