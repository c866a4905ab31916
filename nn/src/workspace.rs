//! Scratch memory for forward and backward, kept between calls so that a training loop
//! allocates nothing once the buffers have reached their largest batch.

/// Per-layer activations of the latest forward pass plus backward scratch. One
/// workspace can serve several networks, but `backward` must follow the `forward` of
/// the same network on the same workspace.
#[derive(Default, Clone)]
pub struct Workspace {
    /// acts[0]: a copy of the input; acts[l + 1]: output of layer l after its activation.
    pub(crate) acts: Vec<Vec<f32>>,
    /// Two ping-pong buffers for dLoss/d(layer output) on the way down.
    pub(crate) delta: [Vec<f32>; 2],
    /// Shape of the latest forward, checked by backward.
    pub(crate) sizes: Vec<usize>,
    pub(crate) batch: usize,
    /// Address of the parameters of the network that ran that forward (identity only,
    /// never dereferenced), so backward can refuse another network's activations.
    pub(crate) owner: usize,
    /// Normalised observation for `PolicyFile::act`.
    pub(crate) input: Vec<f32>,
}

impl Workspace {
    pub fn new() -> Self {
        Self::default()
    }

    /// Makes room for a forward pass of `sizes` at `batch` and records its shape.
    pub(crate) fn prepare(&mut self, sizes: &[usize], batch: usize, owner: usize) {
        self.owner = owner;
        if self.sizes != sizes {
            self.sizes.clear();
            self.sizes.extend_from_slice(sizes);
        }
        self.batch = batch;
        if self.acts.len() < sizes.len() {
            self.acts.resize_with(sizes.len(), Vec::new);
        }
        let widest = sizes.iter().copied().max().unwrap_or(0);
        for (buf, &width) in self.acts.iter_mut().zip(sizes) {
            grow(buf, batch * width);
        }
        for buf in &mut self.delta {
            grow(buf, batch * widest);
        }
    }
}

/// Grows without shrinking, so alternating batch sizes cost no reallocation.
pub(crate) fn grow(buf: &mut Vec<f32>, len: usize) {
    if buf.len() < len {
        buf.resize(len, 0.0);
    }
}
