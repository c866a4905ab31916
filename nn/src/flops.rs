//! A count of the floating-point operations the products have done in this process, so a
//! benchmark can say what fraction of the machine's peak (`peak.rs`) an update reaches.
//! Only the products of the passes count (2 per multiply-add, the batch's real rows, not
//! the padding lanes); bias, activations and Adam are left out, as in the usual FLOP
//! figure of a network. Off until `start_counting` (a benchmark's call): a training run
//! pays one relaxed load per layer pass, a counting one an atomic add.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};

static COUNTING: AtomicBool = AtomicBool::new(false);
static PRODUCT_FLOPS: AtomicU64 = AtomicU64::new(0);

/// From now on, the products of this process are counted.
pub fn start_counting() {
    COUNTING.store(true, Ordering::Relaxed);
}

/// Counts a product of `rows` x `inner` x `cols` multiply-adds.
#[inline]
pub(crate) fn count(rows: usize, inner: usize, cols: usize) {
    if COUNTING.load(Ordering::Relaxed) {
        PRODUCT_FLOPS.fetch_add(2 * (rows * inner * cols) as u64, Ordering::Relaxed);
    }
}

/// Floating-point operations of every product since `start_counting`, on every thread.
pub fn product_flops() -> u64 {
    PRODUCT_FLOPS.load(Ordering::Relaxed)
}
