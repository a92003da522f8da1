//! The network's shape and its flat parameter layout (DESIGN section 4).
//!
//! All parameters of one network live in one flat `f32` buffer. The offset table names each
//! tensor as PyTorch's `state_dict` does, with the same shape and row-major order, in
//! `state_dict` order:
//!
//! model `gru` (`nn.GRU(D, H, L)` then `fc1 = Linear(H, 64)`, ReLU, `fc2 = Linear(64, 8)`):
//!
//! | name | shape |
//! |---|---|
//! | `gru.weight_ih_l{l}` | `[3H, in_l]` (in_0 = D, else H); rows: reset, update, new gate |
//! | `gru.weight_hh_l{l}` | `[3H, H]` |
//! | `gru.bias_ih_l{l}` | `[3H]` |
//! | `gru.bias_hh_l{l}` | `[3H]` |
//! | `fc1.weight`, `fc1.bias` | `[64, H]`, `[64]` |
//! | `fc2.weight`, `fc2.bias` | `[8, 64]`, `[8]` |
//!
//! model `mlp` (the DDQN baseline on the newest observation o_t only):
//! `fc1` `[64, D]`, `fc2` `[64, 64]`, `fc3` `[8, 64]`, each with its bias, ReLU after fc1 and fc2.
//!
//! Dropout with rate p (train forward of the main net only): on the input of every GRU layer
//! above the first (as `nn.GRU(dropout = p)`), and after every ReLU. Its mask comes from the
//! counter hash ([`crate::hash`]) of (seed, iteration, slot, DROPOUT) with slot =
//! sample * [`NetSpec::dropout_sites`] + site; see [`NetSpec::dropout_site_gru`].

use rand::{RngExt, SeedableRng};
use serde::{Deserialize, Serialize};

/// Which Q-network.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// L stacked GRU layers over the window, then FC H->64, ReLU, FC 64->8 (the paper).
    Gru,
    /// FC on the newest observation: D->64, ReLU, 64->64, ReLU, 64->8 (the DDQN baseline).
    Mlp,
}

/// The network's shape.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetSpec {
    pub model: Model,
    /// Observation size D.
    pub obs: usize,
    /// Window length n (the mlp reads only the newest observation, index n - 1).
    pub window: usize,
    /// GRU layers L (ignored by the mlp).
    pub layers: usize,
    /// GRU hidden size H (ignored by the mlp).
    pub hidden: usize,
    /// Width of the dense layers (64).
    pub fc: usize,
    /// Number of actions (8).
    pub actions: usize,
    /// Dropout rate p in [0, 1).
    pub dropout: f32,
}

/// One named tensor of the flat parameter buffer.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TensorInfo {
    /// PyTorch `state_dict` key, e.g. `gru.weight_ih_l0`.
    pub name: String,
    /// Shape, row-major: `[rows, cols]` for weights, `[len]` for biases.
    pub shape: Vec<usize>,
    /// First element in the flat buffer.
    pub offset: usize,
    /// PyTorch's default init draws uniform(-bound, bound).
    pub init_bound: f32,
}

impl TensorInfo {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
}

/// Offsets of one GRU layer's four tensors in the flat buffer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GruOffsets {
    /// Input size of this layer (D for layer 0, else H).
    pub input: usize,
    pub w_ih: usize,
    pub w_hh: usize,
    pub b_ih: usize,
    pub b_hh: usize,
}

/// Offsets and shape of one dense layer `y = W x + b`, W: [out, input].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DenseOffsets {
    pub input: usize,
    pub out: usize,
    pub w: usize,
    pub b: usize,
}

/// A spec that cannot be built.
#[derive(Debug, thiserror::Error)]
#[error("invalid network spec: {0}")]
pub struct SpecError(pub String);

impl NetSpec {
    /// A GRU Q-network with FC width 64, 8 actions and no dropout.
    pub fn gru(obs: usize, window: usize, layers: usize, hidden: usize) -> Self {
        NetSpec { model: Model::Gru, obs, window, layers, hidden, fc: 64, actions: 8, dropout: 0.0 }
    }

    /// The mlp baseline (reads the newest observation of a window of `window`).
    pub fn mlp(obs: usize, window: usize) -> Self {
        NetSpec { model: Model::Mlp, obs, window, layers: 0, hidden: 0, fc: 64, actions: 8, dropout: 0.0 }
    }

    /// The paper's network: D = 11, n = 8, L = 3, H = 8.
    pub fn paper() -> Self {
        Self::gru(11, 8, 3, 8)
    }

    pub fn with_dropout(mut self, p: f32) -> Self {
        self.dropout = p;
        self
    }

    pub fn validate(&self) -> Result<(), SpecError> {
        let bad = |m: &str| Err(SpecError(m.to_string()));
        if self.obs == 0 || self.window == 0 || self.fc == 0 || self.actions == 0 {
            return bad("obs, window, fc and actions must be positive");
        }
        if self.model == Model::Gru && (self.layers == 0 || self.hidden == 0) {
            return bad("a gru model needs layers >= 1 and hidden >= 1");
        }
        if !(0.0..1.0).contains(&self.dropout) {
            return bad("dropout must be in [0, 1)");
        }
        Ok(())
    }

    /// Input size of GRU layer `l`.
    pub fn gru_input(&self, l: usize) -> usize {
        if l == 0 {
            self.obs
        } else {
            self.hidden
        }
    }

    /// Offsets of GRU layer `l` (model `gru`).
    pub fn gru_offsets(&self, l: usize) -> GruOffsets {
        let h3 = 3 * self.hidden;
        let mut off = 0;
        for k in 0..l {
            off += h3 * self.gru_input(k) + h3 * self.hidden + 2 * h3;
        }
        let input = self.gru_input(l);
        let w_hh = off + h3 * input;
        let b_ih = w_hh + h3 * self.hidden;
        GruOffsets { input, w_ih: off, w_hh, b_ih, b_hh: b_ih + h3 }
    }

    /// (out, input) of each dense layer in order.
    pub fn dense_shapes(&self) -> Vec<(usize, usize)> {
        match self.model {
            Model::Gru => vec![(self.fc, self.hidden), (self.actions, self.fc)],
            Model::Mlp => vec![(self.fc, self.obs), (self.fc, self.fc), (self.actions, self.fc)],
        }
    }

    /// Offsets of every dense layer (fc1, fc2[, fc3]).
    pub fn dense_offsets(&self) -> Vec<DenseOffsets> {
        let mut off = match self.model {
            Model::Gru => {
                let last = self.gru_offsets(self.layers - 1);
                last.b_hh + 3 * self.hidden
            }
            Model::Mlp => 0,
        };
        self.dense_shapes()
            .into_iter()
            .map(|(out, input)| {
                let d = DenseOffsets { input, out, w: off, b: off + out * input };
                off += out * input + out;
                d
            })
            .collect()
    }

    /// The offset table, in PyTorch `state_dict` order.
    pub fn tensors(&self) -> Vec<TensorInfo> {
        let mut t = Vec::new();
        let t_of = |name: String, shape: Vec<usize>, offset: usize, init_bound: f32| TensorInfo { name, shape, offset, init_bound };
        if self.model == Model::Gru {
            let (h, h3) = (self.hidden, 3 * self.hidden);
            let k = 1.0 / (h as f32).sqrt();
            for l in 0..self.layers {
                let o = self.gru_offsets(l);
                t.push(t_of(format!("gru.weight_ih_l{l}"), vec![h3, o.input], o.w_ih, k));
                t.push(t_of(format!("gru.weight_hh_l{l}"), vec![h3, h], o.w_hh, k));
                t.push(t_of(format!("gru.bias_ih_l{l}"), vec![h3], o.b_ih, k));
                t.push(t_of(format!("gru.bias_hh_l{l}"), vec![h3], o.b_hh, k));
            }
        }
        for (i, d) in self.dense_offsets().into_iter().enumerate() {
            let bound = 1.0 / (d.input as f32).sqrt();
            t.push(t_of(format!("fc{}.weight", i + 1), vec![d.out, d.input], d.w, bound));
            t.push(t_of(format!("fc{}.bias", i + 1), vec![d.out], d.b, bound));
        }
        t
    }

    /// Number of f32 parameters.
    pub fn num_params(&self) -> usize {
        let d = self.dense_offsets();
        let last = d.last().unwrap();
        last.b + last.out
    }

    /// The tensor called `name`.
    pub fn tensor(&self, name: &str) -> Option<TensorInfo> {
        self.tensors().into_iter().find(|t| t.name == name)
    }

    /// Parameters initialised as PyTorch does by default, from `seed`: every GRU tensor
    /// uniform(-1/sqrt(H), 1/sqrt(H)); every Linear weight and bias uniform(-1/sqrt(fan_in),
    /// 1/sqrt(fan_in)) (kaiming_uniform with a = sqrt(5) gives that bound). The draws come
    /// from `StdRng::seed_from_u64(seed)` in table order (not PyTorch's generator).
    pub fn init(&self, seed: u64) -> Vec<f32> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut w = vec![0.0f32; self.num_params()];
        for t in self.tensors() {
            for x in &mut w[t.offset..t.offset + t.len()] {
                *x = rng.random_range(-t.init_bound..t.init_bound);
            }
        }
        w
    }

    /// Dropout sites per sample: (L-1) * n * H layer inputs and 64 after the ReLU (gru);
    /// 64 after each ReLU (mlp).
    pub fn dropout_sites(&self) -> usize {
        match self.model {
            Model::Gru => (self.layers - 1) * self.window * self.hidden + self.fc,
            Model::Mlp => 2 * self.fc,
        }
    }

    /// Site of the input unit `j` of GRU layer `l >= 1` at step `t`.
    pub fn dropout_site_gru(&self, l: usize, t: usize, j: usize) -> usize {
        ((l - 1) * self.window + t) * self.hidden + j
    }

    /// Site of unit `j` after the ReLU of dense layer `k` (0-based).
    pub fn dropout_site_dense(&self, k: usize, j: usize) -> usize {
        match self.model {
            Model::Gru => (self.layers - 1) * self.window * self.hidden + j,
            Model::Mlp => k * self.fc + j,
        }
    }

    /// floats per sample of one window [n, D].
    pub fn window_len(&self) -> usize {
        self.window * self.obs
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_net_has_torchs_parameter_count() {
        // torch: nn.GRU(11, 8, 3) + Linear(8, 64) + Linear(64, 8)
        let s = NetSpec::paper();
        let gru = 3 * 8 * 11 + 3 * 8 * 8 + 48 + 2 * (3 * 8 * 8 * 2 + 48);
        assert_eq!(s.num_params(), gru + 8 * 64 + 64 + 64 * 8 + 8);
        let t = s.tensors();
        assert_eq!(t.len(), 3 * 4 + 4);
        assert_eq!(t[0].name, "gru.weight_ih_l0");
        assert_eq!(t[0].shape, vec![24, 11]);
        // contiguous, in order
        let mut off = 0;
        for x in &t {
            assert_eq!(x.offset, off, "{}", x.name);
            off += x.len();
        }
        assert_eq!(off, s.num_params());
        let m = NetSpec::mlp(11, 8);
        assert_eq!(m.num_params(), 64 * 11 + 64 + 64 * 64 + 64 + 8 * 64 + 8);
        assert_eq!(m.tensors()[4].name, "fc3.weight");
    }

    #[test]
    fn init_is_seeded_and_bounded() {
        let s = NetSpec::paper();
        assert_eq!(s.init(3), s.init(3));
        assert_ne!(s.init(3), s.init(4));
        let w = s.init(1);
        for t in s.tensors() {
            assert!(w[t.offset..t.offset + t.len()].iter().all(|x| x.abs() <= t.init_bound), "{}", t.name);
        }
    }
}
