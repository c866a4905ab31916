//! Ctrl-C and SIGTERM for a process of a run, however it was started (by `flock`, by hand,
//! by systemd, in a container or by a cluster manager: all stop a process with SIGTERM).
//!
//! The first signal only sets the process's stop flag: its loop sees it at its next wake-up
//! (waits are cut short by the signal, [`crate::bus::wait`]), ends what it was doing, writes
//! what it owes (a report, a flushed outbox, a checkpoint), drops its iceoryx2 ports and node
//! (which removes their shared memory) and exits with 128 + the signal's number, as a shell
//! reports a process ended by it (130 for SIGINT, 143 for SIGTERM). A second signal changes
//! nothing (a terminal's Ctrl-C reaches every process of its group, and `flock train` then
//! sends its learner SIGTERM: the learner must still write its training); SIGKILL stops a
//! process at once, and the runtime loses nothing to it either.

use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, OnceLock};

use signal_hook::consts::{SIGINT, SIGTERM};

/// The signal that asked the process to stop (0: none yet).
static RECEIVED: OnceLock<Arc<AtomicUsize>> = OnceLock::new();

/// Exit status for a stop by SIGINT (128 + 2).
pub const EXIT_SIGINT: u8 = 130;
/// Exit status for a stop by SIGTERM (128 + 15).
pub const EXIT_SIGTERM: u8 = 143;

/// A fresh stop flag, set by SIGINT or SIGTERM (the one that came last is remembered).
pub fn install() -> std::io::Result<Arc<AtomicBool>> {
    let stop = Arc::new(AtomicBool::new(false));
    let received = RECEIVED.get_or_init(|| Arc::new(AtomicUsize::new(0)));
    for sig in [SIGINT, SIGTERM] {
        signal_hook::flag::register(sig, stop.clone())?;
        signal_hook::flag::register_usize(sig, received.clone(), sig as usize)?;
    }
    Ok(stop)
}

/// The signal that came (SIGINT = 2, SIGTERM = 15), if one did.
pub fn received() -> Option<i32> {
    RECEIVED.get().map(|r| r.load(Ordering::SeqCst) as i32).filter(|&s| s != 0)
}

/// The exit status of a process stopped by the signal that came: [`exit_status`] of it.
pub fn exit_code() -> u8 {
    exit_status(received())
}

/// 128 + the signal's number, as a shell reports a process it ended (130 when there is
/// none, as for a stop asked in-process).
pub fn exit_status(signal: Option<i32>) -> u8 {
    match signal {
        Some(s) if (1..=127).contains(&s) => 128 + s as u8,
        _ => EXIT_SIGINT,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigterm_sets_the_flag_and_gives_143() {
        let stop = install().unwrap();
        assert!(!stop.load(Ordering::SeqCst));
        assert_eq!(received(), None);
        signal_hook::low_level::raise(SIGTERM).unwrap();
        assert!(stop.load(Ordering::SeqCst), "the first signal only sets the flag");
        assert_eq!(received(), Some(SIGTERM));
        assert_eq!(exit_code(), EXIT_SIGTERM);
    }
}
