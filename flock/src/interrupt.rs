//! Ctrl-C and SIGTERM for the commands that start processes.
//!
//! Two ways to stop. `flock fly` and the other launchers stop at once: every child is
//! killed, what they leave in shared memory is removed, and `flock` exits with 128 + the
//! signal's number (130 for Ctrl-C, 143 for SIGTERM, as a shell reports them).
//! `flock train` stops gracefully: the first signal only sets a flag, the supervisor (or
//! the in-process trainer) sees it, lets the learner write its checkpoint and the policy,
//! and then exits the same way; a second signal stops at once.

use std::process::Command;
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, Ordering};
use std::time::Duration;

use signal_hook::consts::{SIGINT, SIGTERM};

/// PIDs of the children of this `flock`, for a stop at once.
static CHILDREN: Mutex<Vec<u32>> = Mutex::new(Vec::new());
static SIGNALS: AtomicU32 = AtomicU32::new(0);
/// The last signal that came (0: none).
static LAST: AtomicI32 = AtomicI32::new(0);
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
        // The handler only queues the signal; this thread acts on it (it may print, kill
        // and exit, which a signal handler may not).
        let Ok(mut signals) = signal_hook::iterator::Signals::new([SIGINT, SIGTERM]) else {
            eprintln!("flock: warning: cannot handle Ctrl-C and SIGTERM; they stop flock without cleaning up");
            return;
        };
        std::thread::spawn(move || {
            for sig in signals.forever() {
                LAST.store(sig, Ordering::SeqCst);
                let n = SIGNALS.fetch_add(1, Ordering::SeqCst) + 1;
                if n == 1 && GRACEFUL.load(Ordering::SeqCst) {
                    eprintln!(
                        "flock: stopping: the learner writes its checkpoint and the policy (again to stop at once)"
                    );
                    continue;
                }
                stop_at_once();
            }
        });
    });
}

/// A command that Ctrl-C or SIGTERM stopped after it wrote what it owed (a checkpoint, the
/// policy): `flock` exits with `code` (128 + the signal) and no error line. Commands return
/// it as their error; only the signal thread of a stop at once exits the process itself.
#[derive(Debug)]
pub struct Interrupted {
    /// The exit status.
    pub code: u8,
}

impl std::fmt::Display for Interrupted {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "interrupted (exit status {})", self.code)
    }
}

impl std::error::Error for Interrupted {}

/// The error a command returns once a signal stopped it ([`Interrupted`]).
pub fn interrupted() -> anyhow::Error {
    Interrupted { code: exit_code() as u8 }.into()
}

/// The exit status of a run stopped by the signal that came: 128 + its number (130 when
/// none came).
pub fn exit_code() -> i32 {
    let last = LAST.load(Ordering::SeqCst);
    i32::from(messages::signals::exit_status((last != 0).then_some(last)))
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

/// Kills every child, removes the dead nodes' shared memory and exits with 128 + the signal.
/// (The signal thread calls it while the command's own thread may be blocked anywhere: it
/// is the one place that exits the process from library code.)
pub fn stop_at_once() -> ! {
    let pids = CHILDREN.lock().map(|v| v.clone()).unwrap_or_default();
    for pid in &pids {
        let _ = Command::new("kill").args(["-9", &pid.to_string()]).status();
    }
    // Let the kernel reap them, then clean the dead nodes' shared memory.
    std::thread::sleep(Duration::from_millis(100));
    let cleaned = messages::Bus::clean_dead_nodes();
    eprintln!("flock: interrupted: stopped {} process(es), cleaned {cleaned} dead node(s)", pids.len());
    std::process::exit(exit_code());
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
