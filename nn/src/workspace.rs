//! Scratch memory for forward and backward, kept between calls so that a training loop
//! allocates nothing once the buffers have reached their largest batch.
//!
//! Activations are kept feature-major: unit u of a layer holds its values for the whole
//! batch at `acts[l][u * ld..u * ld + batch]`, with `ld` the batch rounded up to whole
//! vectors (`gemm::padded`), so that the products put the batch in the vector lanes and
//! read every weight matrix where it lies. The lanes past the batch are computed like the
//! others (from zero inputs) and never reach an output or a gradient. A single row has
//! `ld` 1: feature-major and row-major are then the same.

use crate::gemm::padded;
use crate::pair::PairWorker;
use std::sync::Arc;

/// Per-layer activations of the latest forward pass plus backward scratch. One
/// workspace can serve several networks, but `backward` must follow the `forward` of
/// the same network on the same workspace.
#[derive(Default, Clone)]
pub struct Workspace {
    /// acts[0]: the input; acts[l + 1]: output of layer l after its activation (feature-major).
    pub(crate) acts: Vec<Vec<f32>>,
    /// Two ping-pong buffers for dLoss/d(layer output) on the way down (feature-major).
    pub(crate) delta: [Vec<f32>; 2],
    /// A layer's input batch-major (batch x padded width), the B of its weight gradient.
    pub(crate) rows: Vec<f32>,
    /// The output batch-major, when the network has more than one output.
    pub(crate) out: Vec<f32>,
    /// The gradient of a strip of parameters on its way into Adam (and the helper
    /// thread's, when the pass is split).
    pub(crate) strip: Vec<f32>,
    pub(crate) strip2: Vec<f32>,
    /// The second thread the passes split their products with, if any.
    pub(crate) team: Option<Arc<PairWorker>>,
    /// Shape of the latest forward, checked by backward.
    pub(crate) sizes: Vec<usize>,
    pub(crate) batch: usize,
    /// Lane stride of the feature-major buffers: `batch` rounded up to whole vectors.
    pub(crate) ld: usize,
    /// Address of the parameters of the network that ran that forward (identity only,
    /// never dereferenced), so backward can refuse another network's activations.
    pub(crate) owner: usize,
    /// Normalised observation for `PolicyFile::act`.
    pub(crate) input: Vec<f32>,
}

impl Workspace {
    /// An empty workspace; it grows to the largest batch it serves.
    pub fn new() -> Self {
        Self::default()
    }

    /// Splits every large enough product of the passes run on this workspace between the
    /// calling thread and `team`'s helper (same bits as one thread); `None` for one thread.
    /// A team may serve several workspaces, but passes on them should not run at the
    /// same time from different threads (they then run on one thread each).
    pub fn set_team(&mut self, team: Option<Arc<PairWorker>>) {
        self.team = team;
    }

    /// The team set by `set_team`.
    pub fn team(&self) -> Option<&Arc<PairWorker>> {
        self.team.as_ref()
    }

    /// Makes room for a forward pass of `sizes` at `batch` and records its shape.
    pub(crate) fn prepare(&mut self, sizes: &[usize], batch: usize, owner: usize) {
        self.owner = owner;
        if self.sizes != sizes {
            self.sizes.clear();
            self.sizes.extend_from_slice(sizes);
        }
        self.batch = batch;
        // A single row is a plain vector (the loops of `loops.rs` take it as it is).
        self.ld = if batch == 1 { 1 } else { padded(batch) };
        if self.acts.len() < sizes.len() {
            self.acts.resize_with(sizes.len(), Vec::new);
        }
        let widest = sizes.iter().copied().max().unwrap_or(0);
        for (buf, &width) in self.acts.iter_mut().zip(sizes) {
            grow(buf, self.ld * width);
        }
        for buf in &mut self.delta {
            grow(buf, self.ld * widest);
        }
        grow(&mut self.rows, batch * padded(widest));
        grow(&mut self.out, batch * sizes.last().copied().unwrap_or(0));
    }
}

/// Grows without shrinking, so alternating batch sizes cost no reallocation.
pub(crate) fn grow(buf: &mut Vec<f32>, len: usize) {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
}

/// Row-major `x` (batch x width) into feature-major `dst` (width x ld), lanes past the
/// batch zeroed.
pub(crate) fn to_feature_major(x: &[f32], batch: usize, width: usize, ld: usize, dst: &mut [f32]) {
    for (u, lane) in dst[..width * ld].chunks_exact_mut(ld).enumerate() {
        for (b, v) in lane[..batch].iter_mut().enumerate() {
            *v = x[b * width + u];
        }
        lane[batch..].fill(0.0);
    }
}

/// Feature-major `src` (width x ld) into row-major `dst` (batch x stride), the columns
/// past `width` (up to `stride`) zeroed.
pub(crate) fn to_row_major(src: &[f32], batch: usize, width: usize, ld: usize, stride: usize, dst: &mut [f32]) {
    for (b, row) in dst[..batch * stride].chunks_exact_mut(stride).enumerate() {
        for (u, v) in row[..width].iter_mut().enumerate() {
            *v = src[u * ld + b];
        }
        row[width..].fill(0.0);
    }
}
