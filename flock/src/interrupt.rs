//! Ctrl-C and SIGTERM for the commands that start processes.
//!
//! Two ways to stop. `flock fly` and the other launchers stop at once: every child is
//! killed, what they leave in shared memory is removed, and `flock` exits with 130.
//! `flock train` stops gracefully: the first signal only sets a flag, the supervisor (or
//! the in-process trainer) sees it, lets the learner write its checkpoint and the policy,
//! and then exits with 130; a second signal stops at once.

use std::process::Command;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::time::Duration;

/// Exit status of a run stopped by a signal (128 + SIGINT, as a shell reports Ctrl-C).
pub const EXIT_INTERRUPTED: i32 = 130;

/// PIDs of the children of this `flock`, for a stop at once.
static CHILDREN: Mutex<Vec<u32>> = Mutex::new(Vec::new());
static SIGNALS: AtomicU32 = AtomicU32::new(0);
/// The command stops its children itself on the first signal.
static GRACEFUL: AtomicBool = AtomicBool::new(false);

/// Installs the handler (once per process). With `graceful`, the first signal only sets the
/// flag that [`requested`] reads.
pub fn install(graceful: bool) {
    if graceful {
        GRACEFUL.store(true, Ordering::SeqCst);
    }
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let _ = ctrlc::set_handler(|| {
            let n = SIGNALS.fetch_add(1, Ordering::SeqCst) + 1;
            if n == 1 && GRACEFUL.load(Ordering::SeqCst) {
                eprintln!("flock: stopping: the learner writes its checkpoint and the policy (again to stop at once)");
                return;
            }
            stop_at_once();
        });
    });
}

/// The training is written: from now on a signal stops at once (and one that came while
/// the learner finished does so now).
pub fn stop_at_once_from_now() {
    GRACEFUL.store(false, Ordering::SeqCst);
    if requested() {
        stop_at_once();
    }
}

/// Whether Ctrl-C or SIGTERM came.
pub fn requested() -> bool {
    SIGNALS.load(Ordering::SeqCst) > 0
}

/// Remembers a child for a stop at once.
pub fn register_child(pid: u32) {
    if let Ok(mut v) = CHILDREN.lock() {
        v.push(pid);
    }
}

/// Kills every child, removes the dead nodes' shared memory and exits with 130.
pub fn stop_at_once() -> ! {
    let pids = CHILDREN.lock().map(|v| v.clone()).unwrap_or_default();
    for pid in &pids {
        let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
    }
    // Let the kernel reap them, then clean the dead nodes' shared memory.
    std::thread::sleep(Duration::from_millis(100));
    let cleaned = messages::Bus::clean_dead_nodes();
    eprintln!("flock: interrupted: stopped {} process(es), cleaned {cleaned} dead node(s)", pids.len());
    std::process::exit(EXIT_INTERRUPTED);
}

/// When the children failed because a signal is stopping them at once, leave the exit to
/// the handler (status 130) instead of reporting their failure.
pub fn defer_to_interrupt() {
    if requested() && !GRACEFUL.load(Ordering::SeqCst) {
        loop {
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}
