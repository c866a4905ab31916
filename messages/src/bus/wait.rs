//! Waiting on an event service, in slices (a lost wake-up costs one slice, never a stall).

use super::{BusError, Ipc, iox};
use iceoryx2::port::listener::Listener;
use std::time::Duration;

/// The longest a reader sleeps on an event before it looks at its buffers anyway.
///
/// Seen here: after a process of a run was killed with SIGKILL and another process on the
/// machine created a node (which cleans up dead nodes), a live listener could miss a
/// notification while the sample sat in its subscriber's buffer. Readers therefore wait in
/// slices and check their buffers after each: a lost wake-up costs at most one slice,
/// never a stalled flock, and an idle reader still wakes only 20 times a second.
pub const WAIT_SLICE: Duration = Duration::from_millis(50);

/// Blocks until the listener is notified or `timeout` (at most [`WAIT_SLICE`]) passes;
/// true if notified. Callers check their subscribers either way.
pub fn wait(l: &Listener<Ipc>, timeout: Duration) -> Result<bool, BusError> {
    match l.timed_wait(|_| {}, timeout.min(WAIT_SLICE)) {
        Ok(n) => Ok(n > 0),
        // A signal cut the wait short: not a failure of the bus. A process that handles the
        // signal has set its stop flag, and its loop looks at it (and at its buffers) as
        // after any wake-up; one that does not was ended by the signal already.
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(false),
        Err(e) => Err(iox("wait for an event")(e)),
    }
}
