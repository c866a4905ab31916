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
//! Numerics: every product is the crate's own, with one summation order on every CPU,
//! with or without AVX2, so a pass gives the same bits everywhere: batches of two rows
//! and more run `gemm.rs` (each sum one fused multiply-add chain), a single row runs the
//! dot products of `loops.rs` (policy inference, CACLA's online steps).

use crate::NnError;
use crate::adam::Adam;
use crate::passes::{Sink, descend, forward_layer};
use crate::workspace::{to_feature_major, to_row_major};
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
    pub fn backward(&self, ws: &mut Workspace, d_out: &[f32], grads: &mut [f32], d_input: Option<&mut [f32]>) {
        assert_eq!(grads.len(), self.params.len(), "backward: grads length");
        self.check_backward(ws, d_out, d_input.as_deref());
        descend(&self.spec, &self.offsets, ws, d_out, Sink::Grads(&self.params, grads), d_input);
    }

    /// Backward and one Adam step with step size `lr` in one pass: each strip of
    /// parameters is updated as soon as its gradient is known (while it is still in the
    /// cache), and the gradient is never stored whole. The same bits as `backward` then
    /// `adam.step(params, grads, lr)`. `d_input` as in `backward` (computed from the
    /// weights before the step).
    pub fn backward_adam(
        &mut self,
        ws: &mut Workspace,
        d_out: &[f32],
        adam: &mut Adam,
        lr: f64,
        d_input: Option<&mut [f32]>,
    ) {
        assert_eq!(adam.m.len(), self.params.len(), "backward_adam: Adam of another network");
        self.check_backward(ws, d_out, d_input.as_deref());
        let step = adam.begin_step(lr);
        if self.params.len() <= WHOLE_GRADIENT {
            // A small net (CACLA's): its whole gradient fits in L1, and one Adam pass over
            // it costs less than a call per strip.
            let n = self.params.len();
            let mut grads = std::mem::take(&mut ws.strip2);
            crate::workspace::grow(&mut grads, n);
            descend(&self.spec, &self.offsets, ws, d_out, Sink::Grads(&self.params, &mut grads[..n]), d_input);
            adam.update_range(&step, 0, &mut self.params, &grads[..n]);
            ws.strip2 = grads;
        } else {
            let Adam { m, v, .. } = adam;
            let sink = Sink::Adam { params: &mut self.params, m, v, step };
            descend(&self.spec, &self.offsets, ws, d_out, sink, d_input);
        }
    }

    /// dLoss/dx only (batch x inputs), for a loss that flows through this network into
    /// another one (DDPG's actor step through the critic): no parameter gradient is formed.
    pub fn backward_input(&self, ws: &mut Workspace, d_out: &[f32], d_input: &mut [f32]) {
        self.check_backward(ws, d_out, Some(d_input));
        descend(&self.spec, &self.offsets, ws, d_out, Sink::InputOnly(&self.params), Some(d_input));
    }

    /// Panics unless ws holds this network's latest forward and the buffers fit it.
    fn check_backward(&self, ws: &Workspace, d_out: &[f32], d_input: Option<&[f32]>) {
        let sizes = &self.spec.sizes;
        assert!(
            ws.sizes == *sizes && ws.batch > 0 && ws.owner == self.params.as_ptr() as usize,
            "backward: the workspace holds a forward of another network ({:?}), not of this {:?}",
            ws.sizes,
            sizes
        );
        assert_eq!(d_out.len(), ws.batch * self.spec.outputs(), "backward: d_out length");
        if let Some(d) = d_input {
            assert_eq!(d.len(), ws.batch * sizes[0], "backward: d_input length");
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
        let ld = ws.ld;
        to_feature_major(x, batch, sizes[0], ld, &mut ws.acts[0]);
        let layers = self.num_layers();
        for l in 0..layers {
            let (fan_in, out) = (sizes[l], sizes[l + 1]);
            let (wo, bo) = self.layer_offsets(l);
            let (w, b) = (&params[wo..bo], &params[bo..bo + out]);
            let act = if l + 1 == layers { self.output } else { self.hidden };
            let (done, rest) = ws.acts.split_at_mut(l + 1);
            let y = &mut rest[0][..out * ld];
            crate::flops::count(batch, fan_in, out);
            forward_layer(ws.team.as_deref(), (w, b), &done[l], y, (fan_in, out, ld), act);
        }
        let outputs = self.outputs();
        let last = &ws.acts[layers];
        if outputs == 1 {
            return &last[..batch];
        }
        to_row_major(last, batch, outputs, ld, outputs, &mut ws.out);
        &ws.out[..batch * outputs]
    }
}

/// Networks up to this many parameters take their Adam step after the whole gradient.
const WHOLE_GRADIENT: usize = 4096;
