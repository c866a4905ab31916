//! The shape of an MLP and the layout of its flat parameter buffer (see the crate docs
//! in `mlp.rs` for the contract).

use crate::NnError;

/// Elementwise nonlinearity after a layer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Activation {
    Relu,
    Tanh,
    Identity,
}

impl Activation {
    /// The name used in policy files and in `layout_hash`.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
            Activation::Identity => "identity",
        }
    }

    /// Inverse of [`Activation::name`].
    pub fn from_name(name: &str) -> Option<Activation> {
        match name {
            "relu" => Some(Activation::Relu),
            "tanh" => Some(Activation::Tanh),
            "identity" => Some(Activation::Identity),
            _ => None,
        }
    }
}

/// Layer widths `[inputs, hidden..., outputs]` and the activations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MlpSpec {
    pub sizes: Vec<usize>,
    pub hidden: Activation,
    pub output: Activation,
}

/// Where one tensor lives in the flat parameter buffer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TensorInfo {
    pub name: String,
    pub shape: Vec<usize>,
    pub offset: usize,
    pub len: usize,
}

impl MlpSpec {
    /// The deep actor/critic of SPEC.md: `[inputs, 256, 256, 128, 1]`, ReLU hidden.
    pub fn deep(inputs: usize, output: Activation) -> MlpSpec {
        MlpSpec { sizes: vec![inputs, 256, 256, 128, 1], hidden: Activation::Relu, output }
    }

    /// The CACLA net of SPEC.md: `[inputs, 32, 1]`, tanh hidden.
    pub fn cacla(inputs: usize, output: Activation) -> MlpSpec {
        MlpSpec { sizes: vec![inputs, 32, 1], hidden: Activation::Tanh, output }
    }

    pub fn inputs(&self) -> usize {
        self.sizes[0]
    }

    pub fn outputs(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// Number of linear layers (`sizes.len() - 1`).
    pub fn num_layers(&self) -> usize {
        self.sizes.len().saturating_sub(1)
    }

    /// At least one layer and no zero widths.
    pub fn validate(&self) -> Result<(), NnError> {
        if self.sizes.len() < 2 {
            return Err(NnError::InvalidSpec(format!("sizes {:?} must list at least inputs and outputs", self.sizes)));
        }
        if self.sizes.contains(&0) {
            return Err(NnError::InvalidSpec(format!("sizes {:?} contain a zero width", self.sizes)));
        }
        Ok(())
    }

    pub fn num_params(&self) -> usize {
        self.sizes.windows(2).map(|w| w[1] * w[0] + w[1]).sum()
    }

    /// Offsets of (weight, bias) of layer `l` in the flat buffer.
    pub(crate) fn layer_offsets(&self, l: usize) -> (usize, usize) {
        let start: usize = self.sizes[..=l].windows(2).map(|w| w[1] * w[0] + w[1]).sum();
        (start, start + self.sizes[l + 1] * self.sizes[l])
    }

    /// The flat buffer's tensors in order: for each layer, weight `[out, in]` then bias `[out]`.
    pub fn layout(&self) -> Vec<TensorInfo> {
        let mut out = Vec::with_capacity(2 * self.num_layers());
        let mut offset = 0;
        for (l, w) in self.sizes.windows(2).enumerate() {
            let (fan_in, fan_out) = (w[0], w[1]);
            out.push(TensorInfo {
                name: format!("layers.{l}.weight"),
                shape: vec![fan_out, fan_in],
                offset,
                len: fan_out * fan_in,
            });
            offset += fan_out * fan_in;
            out.push(TensorInfo { name: format!("layers.{l}.bias"), shape: vec![fan_out], offset, len: fan_out });
            offset += fan_out;
        }
        out
    }

    /// `"6,256,256,128,1"`: the form stored in policy files.
    pub fn sizes_string(&self) -> String {
        let parts: Vec<String> = self.sizes.iter().map(|s| s.to_string()).collect();
        parts.join(",")
    }

    /// Human-readable form used in error messages: `6-256-256-128-1 relu/tanh`.
    pub fn describe(&self) -> String {
        format!("{} {}/{}", self.sizes_string().replace(',', "-"), self.hidden.name(), self.output.name())
    }

    /// FNV-1a (64 bit) over the ASCII text `sizes=6,256,256,128,1;hidden=relu;output=tanh`.
    /// Text rather than raw bytes so that any language can recompute it.
    pub fn layout_hash(&self) -> u64 {
        let text = format!("sizes={};hidden={};output={}", self.sizes_string(), self.hidden.name(), self.output.name());
        fnv1a64(text.as_bytes())
    }
}

fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}
