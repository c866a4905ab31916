//! Multilayer perceptrons over one flat `f32` parameter buffer.
//!
//! # The flat layout (a public contract)
//!
//! An [`MlpSpec`] with `sizes = [n_0, n_1, ..., n_L]` has `L` linear layers. Its
//! parameters are one contiguous `Vec<f32>`, with no gaps, in this order:
//!
//! ```text
//! for l in 0..L:
//!     "layers.{l}.weight"  shape [n_{l+1}, n_l]  row-major: W_l[o][i] at offset_l + o * n_l + i
//!     "layers.{l}.bias"    shape [n_{l+1}]       right after the weight
//! ```
//!
//! This is PyTorch's `nn.Linear` convention (weight is `[out, in]`). The names are in
//! state-dict style, counting linear layers only (an `nn.Sequential` that interleaves
//! activation modules numbers its linears 0, 2, 4..., so a converter renumbers).
//! [`MlpSpec::layout`] lists every tensor with its offset; the total is
//! [`MlpSpec::num_params`].
//!
//! The forward pass, for a row-major batch `X` of shape `[batch, n_0]`:
//!
//! ```text
//! A_0 = X
//! A_{l+1} = f_l(A_l @ W_l.T + b_l)      f_l = hidden for l < L-1, output for l = L-1
//! output  = A_L                         shape [batch, n_L]
//! ```
//!
//! with `relu(x) = max(x, 0)`, `tanh`, and `identity`. In numpy:
//! `a = np.maximum(a @ W.T + b, 0)` per hidden ReLU layer.
//!
//! Initialisation follows PyTorch's `nn.Linear` default: every weight and bias of layer
//! `l` is drawn from `U(-1/sqrt(n_l), 1/sqrt(n_l))`, in buffer order.
//!
//! Numerics: batches of up to 6 rows (forward) and 3 rows (backward) run the crate's own
//! loops, which give the same bits on every x86-64 CPU; larger batches run
//! `matrixmultiply`, whose kernel (and so the last bits) depends on the CPU's features.

use crate::NnError;
use crate::kernels::{act_grad, bias_act, col_sums, dy_w, dyt_x, x_wt};
use rand::Rng;

pub use crate::spec::{Activation, MlpSpec, TensorInfo};
pub use crate::workspace::Workspace;

/// A network: its spec and its parameters in the layout above.
#[derive(Clone, PartialEq)]
pub struct Mlp {
    spec: MlpSpec,
    params: Vec<f32>,
    /// (weight offset, bias offset) per layer, so the passes need not recompute them.
    offsets: Vec<(usize, usize)>,
}

/// Spec and parameter count only: a deep net has 100,609 parameters, too many to print.
impl std::fmt::Debug for Mlp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Mlp")
            .field("spec", &self.spec.describe())
            .field("num_params", &self.params.len())
            .finish_non_exhaustive()
    }
}

impl Mlp {
    /// A freshly initialised network (PyTorch `nn.Linear` default, see the module docs).
    /// Panics if the spec is invalid (no layer, or a zero width).
    pub fn new(spec: MlpSpec, rng: &mut impl Rng) -> Mlp {
        if let Err(e) = spec.validate() {
            panic!("{e}");
        }
        let mut params = vec![0.0f32; spec.num_params()];
        for (l, w) in spec.sizes.windows(2).enumerate() {
            let bound = 1.0 / (w[0] as f32).sqrt();
            let (wo, bo) = spec.layer_offsets(l);
            let end = bo + w[1];
            for p in &mut params[wo..end] {
                *p = rng.random_range(-bound..bound);
            }
        }
        Self::from_params(spec, params).expect("length matches by construction")
    }

    /// Wraps an existing parameter buffer; its length must be `spec.num_params()`.
    pub fn from_params(spec: MlpSpec, params: Vec<f32>) -> Result<Mlp, NnError> {
        spec.validate()?;
        let expected = spec.num_params();
        if params.len() != expected {
            return Err(NnError::ParamLen { sizes: spec.sizes.clone(), expected, found: params.len() });
        }
        let offsets = (0..spec.num_layers()).map(|l| spec.layer_offsets(l)).collect();
        Ok(Mlp { spec, params, offsets })
    }

    pub fn spec(&self) -> &MlpSpec {
        &self.spec
    }

    pub fn params(&self) -> &[f32] {
        &self.params
    }

    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Weight and bias slices of layer `l`.
    fn layer(&self, l: usize) -> (&[f32], &[f32]) {
        self.layer_of(&self.params, l)
    }

    /// Weight and bias slices of layer `l` in a parameter buffer of this layout.
    fn layer_of<'p>(&self, params: &'p [f32], l: usize) -> (&'p [f32], &'p [f32]) {
        let (wo, bo) = self.offsets[l];
        let out = self.spec.sizes[l + 1];
        (&params[wo..bo], &params[bo..bo + out])
    }

    /// Forward pass for `batch` rows of x (row-major batch x inputs); caches what
    /// backward needs in ws; returns batch x outputs.
    pub fn forward<'w>(&self, x: &[f32], batch: usize, ws: &'w mut Workspace) -> &'w [f32] {
        self.forward_with(&self.params, x, batch, ws)
    }

    /// [`Mlp::forward`] with another parameter buffer of this network's layout (a weights
    /// blob in shared memory, read where it lies: no copy). Panics if its length differs
    /// from `spec().num_params()`.
    pub fn forward_with<'w>(&self, params: &[f32], x: &[f32], batch: usize, ws: &'w mut Workspace) -> &'w [f32] {
        self.spec.forward_with(params, x, batch, ws)
    }

    /// Backward after the latest forward with the same ws. `d_out` = dLoss/dOutput
    /// (batch x outputs, after the output activation). Overwrites `grads` (len
    /// num_params, same layout as params) with the parameter gradients; if `d_input` is
    /// given, also writes dLoss/dx (batch x inputs) into it.
    pub fn backward(&self, ws: &mut Workspace, d_out: &[f32], grads: &mut [f32], mut d_input: Option<&mut [f32]>) {
        let sizes = &self.spec.sizes;
        let batch = ws.batch;
        assert!(
            ws.sizes == *sizes && batch > 0 && ws.owner == self.params.as_ptr() as usize,
            "backward: the workspace holds a forward of another network ({:?}), not of this {:?}",
            ws.sizes,
            sizes
        );
        assert_eq!(d_out.len(), batch * self.spec.outputs(), "backward: d_out length");
        assert_eq!(grads.len(), self.params.len(), "backward: grads length");
        if let Some(d) = d_input.as_deref() {
            assert_eq!(d.len(), batch * sizes[0], "backward: d_input length");
        }
        let layers = self.spec.num_layers();
        let Workspace { acts, delta, .. } = ws;
        let [mut cur, mut next] = delta.each_mut();
        cur[..d_out.len()].copy_from_slice(d_out);
        act_grad(&mut cur[..d_out.len()], &acts[layers][..d_out.len()], self.spec.output);
        for l in (0..layers).rev() {
            let (fan_in, out) = (sizes[l], sizes[l + 1]);
            let (w, _) = self.layer(l);
            let (wo, bo) = self.offsets[l];
            let dz = &cur[..batch * out];
            let x = &acts[l][..batch * fan_in];
            let (gw, gb) = grads[wo..bo + out].split_at_mut(bo - wo);
            dyt_x(dz, x, gw, batch, fan_in, out);
            col_sums(dz, gb);
            if l > 0 {
                let dx = &mut next[..batch * fan_in];
                dy_w(dz, w, dx, batch, fan_in, out);
                act_grad(dx, x, self.spec.hidden);
                std::mem::swap(&mut cur, &mut next);
            } else if let Some(dx) = d_input.take() {
                dy_w(dz, w, dx, batch, fan_in, out);
            }
        }
    }

    /// Inference: writes batch x outputs into `out`.
    pub fn predict(&self, x: &[f32], batch: usize, ws: &mut Workspace, out: &mut [f32]) {
        let y = self.forward(x, batch, ws);
        out.copy_from_slice(y);
    }
}

impl MlpSpec {
    /// The forward pass of a network of this shape whose parameters (in [`Mlp`]'s layout)
    /// live elsewhere, e.g. a weights blob in shared memory: no network needs to be built
    /// (or its parameters allocated) to run one. Caches what backward needs in ws. Panics
    /// if `params` is not `num_params()` long or x not `batch` rows of `inputs()`.
    pub fn forward_with<'w>(&self, params: &[f32], x: &[f32], batch: usize, ws: &'w mut Workspace) -> &'w [f32] {
        assert_eq!(params.len(), self.num_params(), "forward_with: parameter buffer of another length");
        let sizes = &self.sizes;
        assert!(batch > 0, "forward needs at least one row");
        assert_eq!(
            x.len(),
            batch * sizes[0],
            "forward: x has {} values, expected batch {batch} x {} inputs",
            x.len(),
            sizes[0]
        );
        ws.prepare(sizes, batch, params.as_ptr() as usize);
        ws.acts[0][..x.len()].copy_from_slice(x);
        let layers = self.num_layers();
        for l in 0..layers {
            let (fan_in, out) = (sizes[l], sizes[l + 1]);
            let (wo, bo) = self.layer_offsets(l);
            let (w, b) = (&params[wo..bo], &params[bo..bo + out]);
            let act = if l + 1 == layers { self.output } else { self.hidden };
            let (done, rest) = ws.acts.split_at_mut(l + 1);
            let y = &mut rest[0][..batch * out];
            x_wt(&done[l][..batch * fan_in], w, y, batch, fan_in, out);
            bias_act(y, b, act);
        }
        &ws.acts[sizes.len() - 1][..batch * self.outputs()]
    }
}
