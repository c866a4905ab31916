//! The layer passes over feature-major activations (see `workspace.rs`): forward, the
//! input gradient, and the parameter gradient strip by strip into a buffer or straight into
//! Adam. When the workspace has a team (`Workspace::set_team`), each product large enough
//! is split in two by rows of its output (units of a layer, inputs of a layer, rows of a
//! weight matrix), one half on each thread; every output is still the same single chain,
//! so one thread and two give the same bits.

use crate::adam::{AdamStep, update};
use crate::gemm::{Epilogue, MR, Strides, gemm, gemm_then, padded};
use crate::kernels::{act_grad, activate, bias_act, lane_sums};
use crate::loops;
use crate::pair::PairWorker;
use crate::spec::{Activation, MlpSpec};
use crate::workspace::{Workspace, grow, to_feature_major, to_row_major};

/// Rows of a weight matrix whose gradient is formed (and handed to Adam) at a time: small
/// enough that the strip stays in L1 between its product and its update.
const STRIP: usize = 12;

/// Products of fewer multiply-adds than this run on one thread: the hand-over (about a
/// microsecond) would cost more than half of them saves.
const SPLIT_MIN: usize = 32 * 1024;

/// Where `n` rows are cut between the two threads: near the middle, at a multiple of `align`.
fn cut(n: usize, align: usize) -> usize {
    ((n / 2).div_ceil(align) * align).min(n)
}

/// The team, if a product of `macs` multiply-adds over `rows` rows is worth splitting.
fn team_for(team: Option<&PairWorker>, macs: usize, rows: usize, align: usize) -> Option<&PairWorker> {
    team.filter(|_| macs >= SPLIT_MIN && rows >= 2 * align)
}

/// Layer forward: y (out x ld) = act(W x + b), W (out x in) read where it lies.
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward_layer(
    team: Option<&PairWorker>,
    (w, b): (&[f32], &[f32]),
    x: &[f32],
    y: &mut [f32],
    (fan_in, out, ld): (usize, usize, usize),
    act: Activation,
) {
    let units = |w: &[f32], b: &[f32], y: &mut [f32], n: usize| {
        if ld == 1 {
            loops::x_wt(&x[..fan_in], w, y, fan_in, n);
            bias_act(y, b, act);
        } else {
            // The bias (and ReLU) as the product leaves the registers; tanh after.
            let epilogue = Epilogue { bias: Some(b), relu: act == Activation::Relu };
            gemm_then((n, ld, fan_in), w, Strides { row: fan_in, col: 1 }, x, ld, y, ld, epilogue);
            if act == Activation::Tanh {
                activate(y, act);
            }
        }
    };
    match team_for(team, out * ld * fan_in, out, MR).filter(|_| ld > 1) {
        Some(t) => {
            let m = cut(out, MR);
            let ((w1, w2), (b1, b2), (y1, y2)) = (w.split_at(m * fan_in), b.split_at(m), y.split_at_mut(m * ld));
            t.join(|| units(w2, b2, y2, out - m), || units(w1, b1, y1, m));
        }
        None => units(w, b, y, out),
    }
}

/// Layer input gradient: dx (in x ld) = W^T dz, W read in place (transposed), then
/// times the derivative of the activation that produced x, if given.
fn input_gradient(
    team: Option<&PairWorker>,
    w: &[f32],
    dz: &[f32],
    dx: &mut [f32],
    x_act: Option<(&[f32], Activation)>,
    (fan_in, out, ld): (usize, usize, usize),
) {
    // Inputs first..first + n into `dx` (their rows).
    let inputs = |first: usize, n: usize, dx: &mut [f32]| {
        if ld == 1 {
            loops::dy_w(dz, w, dx, fan_in, out);
        } else {
            gemm((n, ld, out), &w[first..], Strides { row: 1, col: fan_in }, dz, ld, dx, ld);
        }
        if let Some((x, act)) = x_act {
            act_grad(dx, &x[first * ld..(first + n) * ld], act);
        }
    };
    match team_for(team, fan_in * ld * out, fan_in, MR).filter(|_| ld > 1) {
        Some(t) => {
            let m = cut(fan_in, MR);
            let (dx1, dx2) = dx.split_at_mut(m * ld);
            t.join(|| inputs(m, fan_in - m, dx2), || inputs(0, m, dx1));
        }
        None => inputs(0, fan_in, dx),
    }
}

/// Where the gradient of a run of parameters goes.
enum Dest<'a> {
    /// Into this buffer (the run's gradient).
    Grads(&'a mut [f32]),
    /// Into an Adam step of these parameters and their moments.
    Adam { p: &'a mut [f32], m: &'a mut [f32], v: &'a mut [f32], step: &'a AdamStep },
}

impl<'a> Dest<'a> {
    fn split_at(self, mid: usize) -> (Dest<'a>, Dest<'a>) {
        match self {
            Dest::Grads(g) => {
                let (a, b) = g.split_at_mut(mid);
                (Dest::Grads(a), Dest::Grads(b))
            }
            Dest::Adam { p, m, v, step } => {
                let ((p1, p2), (m1, m2), (v1, v2)) = (p.split_at_mut(mid), m.split_at_mut(mid), v.split_at_mut(mid));
                (Dest::Adam { p: p1, m: m1, v: v1, step }, Dest::Adam { p: p2, m: m2, v: v2, step })
            }
        }
    }

    /// Writes the gradient of `range` (relative to this run) by `product`, then hands it on.
    fn put(&mut self, range: std::ops::Range<usize>, strip: &mut Vec<f32>, product: impl FnOnce(&mut [f32])) {
        match self {
            Dest::Grads(g) => product(&mut g[range]),
            Dest::Adam { p, m, v, step } => {
                grow(strip, range.len());
                let s = &mut strip[..range.len()];
                product(s);
                update(&mut p[range.clone()], s, &mut m[range.clone()], &mut v[range], step);
            }
        }
    }
}

/// Weight gradient of output rows 0..n of `dest` (n x fan_in): dW = dz X^T, X^T the
/// layer's input batch-major (`rows`, or the single input row when ld is 1).
fn weight_rows(
    mut dest: Dest,
    dz: &[f32],
    rows: &[f32],
    (batch, fan_in, ld): (usize, usize, usize),
    strip: &mut Vec<f32>,
) {
    let n_rows = match &dest {
        Dest::Grads(g) => g.len(),
        Dest::Adam { p, .. } => p.len(),
    } / fan_in;
    // Strips only matter on the way into Adam; a gradient buffer takes all rows at once.
    let strip_rows = if matches!(dest, Dest::Grads(_)) { n_rows.max(1) } else { STRIP };
    for first in (0..n_rows).step_by(strip_rows) {
        let n = strip_rows.min(n_rows - first);
        dest.put(first * fan_in..(first + n) * fan_in, strip, |c| {
            if ld == 1 {
                loops::dyt_x(&dz[first..first + n], rows, c, 1, fan_in, n);
            } else {
                let a = &dz[first * ld..];
                gemm((n, fan_in, batch), a, Strides { row: ld, col: 1 }, rows, padded(fan_in), c, fan_in);
            }
        });
    }
}

/// Where a backward pass's parameter gradient goes.
pub(crate) enum Sink<'a> {
    /// Nowhere: the input gradient only; the parameters the forward pass ran with.
    InputOnly(&'a [f32]),
    /// The parameters, and a buffer of their length for the gradient.
    Grads(&'a [f32], &'a mut [f32]),
    /// Straight into one Adam step of these parameters.
    Adam { params: &'a mut [f32], m: &'a mut [f32], v: &'a mut [f32], step: AdamStep },
}

impl Sink<'_> {
    fn params(&self) -> &[f32] {
        match self {
            Sink::InputOnly(p) | Sink::Grads(p, _) => p,
            Sink::Adam { params, .. } => params,
        }
    }

    /// The destinations of layer weights `wo..bo` and biases `bo..bo + out`.
    fn layer(&mut self, wo: usize, bo: usize, out: usize) -> Option<(Dest<'_>, Dest<'_>)> {
        match self {
            Sink::InputOnly(_) => None,
            Sink::Grads(_, g) => {
                let (w, b) = g[wo..bo + out].split_at_mut(bo - wo);
                Some((Dest::Grads(w), Dest::Grads(b)))
            }
            Sink::Adam { params, m, v, step } => {
                let (pw, pb) = params[wo..bo + out].split_at_mut(bo - wo);
                let (mw, mb) = m[wo..bo + out].split_at_mut(bo - wo);
                let (vw, vb) = v[wo..bo + out].split_at_mut(bo - wo);
                Some((Dest::Adam { p: pw, m: mw, v: vw, step }, Dest::Adam { p: pb, m: mb, v: vb, step }))
            }
        }
    }
}

/// The backward pass from the output layer down. Per layer: first the gradient of its
/// input (from its weights as the forward pass saw them), then its weight and bias
/// gradients strip by strip into `sink` (which may update those weights at once).
pub(crate) fn descend(
    spec: &MlpSpec,
    offsets: &[(usize, usize)],
    ws: &mut Workspace,
    d_out: &[f32],
    mut sink: Sink,
    mut d_input: Option<&mut [f32]>,
) {
    let sizes = &spec.sizes;
    let (batch, ld) = (ws.batch, ws.ld);
    let layers = spec.num_layers();
    let Workspace { acts, delta, rows, strip, strip2, team, .. } = ws;
    let team = team.as_deref();
    let [mut cur, mut next] = delta.each_mut();
    let outputs = spec.outputs();
    to_feature_major(d_out, batch, outputs, ld, cur);
    act_grad(&mut cur[..outputs * ld], &acts[layers][..outputs * ld], spec.output);
    for l in (0..layers).rev() {
        let (fan_in, out) = (sizes[l], sizes[l + 1]);
        let (wo, bo) = offsets[l];
        let dz = &cur[..out * ld];
        let x = &acts[l][..fan_in * ld];
        if l > 0 || d_input.is_some() {
            crate::flops::count(batch, fan_in, out);
            let x_act = (l > 0).then_some((x, spec.hidden));
            input_gradient(team, &sink.params()[wo..bo], dz, &mut next[..fan_in * ld], x_act, (fan_in, out, ld));
        }
        if let Some((weights, bias)) = sink.layer(wo, bo, out) {
            crate::flops::count(batch, fan_in, out);
            let input_rows: &[f32] = if ld == 1 {
                x
            } else {
                to_row_major(x, batch, fan_in, ld, padded(fan_in), rows);
                rows
            };
            let shape = (batch, fan_in, ld);
            match team_for(team, out * fan_in * batch, out, STRIP).filter(|_| ld > 1) {
                Some(t) => {
                    let m = cut(out, STRIP);
                    let (w1, w2) = weights.split_at(m * fan_in);
                    let (s1, s2) = (&mut *strip, &mut *strip2);
                    t.join(
                        || weight_rows(w2, &dz[m * ld..], input_rows, shape, s2),
                        || weight_rows(w1, dz, input_rows, shape, s1),
                    );
                }
                None => weight_rows(weights, dz, input_rows, shape, strip),
            }
            let mut bias = bias;
            bias.put(0..out, strip, |db| lane_sums(dz, batch, ld, db));
        }
        if l > 0 {
            std::mem::swap(&mut cur, &mut next);
        } else if let Some(dx) = d_input.take() {
            to_row_major(&next[..fan_in * ld], batch, fan_in, ld, fan_in, dx);
        }
    }
}
