//! Run ids: the name the processes of one run share (their services on the bus, their run
//! folder's default name).

/// A run id no other run on this machine has: the prefix, this process id, and the time.
pub fn new_run_id(prefix: &str) -> String {
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.subsec_nanos());
    format!("{prefix}-{}-{nanos}", std::process::id())
}
