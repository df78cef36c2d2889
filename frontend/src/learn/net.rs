//! The trainable networks in f64: the encoder and the CLF as flat parameter
//! vectors (row-major `(n_in, n_out)` weights), evaluated point by point or
//! in batches of rows; their loss and its gradient are taped in
//! [`super::loss`].

use nalgebra::DMatrix;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use symbolic::nn::{Activation, Dense, Mlp, OriginQuadratic};

use super::fastmath;

/// Rows per rayon task in [`Net::eval_rows`].
pub const ROW_CHUNK: usize = 512;

/// One dense layer `y = act(x W + b)` with `W` stored row-major as `(n_in, n_out)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Layer {
    /// Inputs.
    pub n_in: usize,
    /// Outputs.
    pub n_out: usize,
    /// Weights, `w[i * n_out + o]`.
    pub w: Vec<f64>,
    /// Biases (absent for zero-bias layers).
    pub b: Option<Vec<f64>>,
    /// Activation.
    pub act: Activation,
}

/// A multilayer perceptron of [`Layer`]s.
#[derive(Clone, Debug, PartialEq)]
pub struct Net {
    /// Layers, input first.
    pub layers: Vec<Layer>,
}

impl Net {
    /// Xavier/Glorot-uniform weights from `rng`, zero biases; tanh on hidden
    /// layers and `out_act` on the last.
    pub fn new(sizes: &[usize], bias: bool, out_act: Activation, rng: &mut ChaCha8Rng) -> Self {
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(k, io)| {
                let (n_in, n_out) = (io[0], io[1]);
                let lim = (6.0 / (n_in + n_out) as f64).sqrt();
                let w = (0..n_in * n_out)
                    .map(|_| rng.random_range(-lim..lim))
                    .collect();
                Layer {
                    n_in,
                    n_out,
                    w,
                    b: bias.then(|| vec![0.0; n_out]),
                    act: if k + 2 == sizes.len() {
                        out_act
                    } else {
                        Activation::Tanh
                    },
                }
            })
            .collect();
        Net { layers }
    }

    /// Near-identity initialisation mapping the first `n` inputs to the first
    /// `n` outputs (every width, inputs included, ≥ n): unit `i < n` of the
    /// first layer gets weight `gain` from input `i` only, unit `i` of each further
    /// hidden layer weight 1 from unit `i` only, and output `i` weight `1/gain`
    /// (linear output) or 1 (tanh output) from unit `i` only; biases of those
    /// units are 0. So `z_i = tanh(…tanh(gain x_i)…)/gain ≈ x_i` for a linear
    /// output. The remaining units keep their random weights (they still read
    /// units `< n`). Returns false (and changes nothing) if a width is < n.
    /// Used for the encoder (`x̃ → z`, so `z_{1..n} ≈ x̃`) and the decoder
    /// (`z → x̃`, so the decoder starts as the projection on `z_{1..n}`).
    pub fn identity_init(&mut self, n: usize, gain: f64) -> bool {
        if self.layers.iter().any(|l| l.n_out < n || l.n_in < n) {
            return false;
        }
        let nl = self.layers.len();
        for (k, l) in self.layers.iter_mut().enumerate() {
            let g = if k == 0 {
                gain
            } else if k + 1 == nl && l.act == Activation::Linear {
                1.0 / gain
            } else {
                1.0
            };
            for o in 0..n {
                for i in 0..l.n_in {
                    l.w[i * l.n_out + o] = if i == o { g } else { 0.0 };
                }
                if let Some(b) = &mut l.b {
                    b[o] = 0.0;
                }
            }
        }
        true
    }

    /// Parameter count.
    pub fn num_params(&self) -> usize {
        self.layers
            .iter()
            .map(|l| l.w.len() + l.b.as_ref().map_or(0, Vec::len))
            .sum()
    }

    /// All parameter vectors, in a fixed order.
    pub fn params_mut(&mut self) -> Vec<&mut Vec<f64>> {
        let mut out = Vec::new();
        for l in &mut self.layers {
            out.push(&mut l.w);
            if let Some(b) = &mut l.b {
                out.push(b);
            }
        }
        out
    }

    /// All parameter vectors, in the order of [`Net::params_mut`].
    pub fn params(&self) -> Vec<&Vec<f64>> {
        let mut out = Vec::new();
        for l in &self.layers {
            out.push(&l.w);
            if let Some(b) = &l.b {
                out.push(b);
            }
        }
        out
    }

    /// Evaluate in f64 (one input vector).
    pub fn eval(&self, x: &[f64]) -> Vec<f64> {
        let mut h = x.to_vec();
        for l in &self.layers {
            let mut y = l.b.clone().unwrap_or_else(|| vec![0.0; l.n_out]);
            for (i, hi) in h.iter().enumerate() {
                let row = &l.w[i * l.n_out..(i + 1) * l.n_out];
                for (yo, w) in y.iter_mut().zip(row) {
                    *yo += hi * w;
                }
            }
            if l.act == Activation::Tanh {
                fastmath::tanh_in_place(&mut y);
            }
            h = y;
        }
        h
    }

    /// Evaluate on many inputs at once: `xs` holds the inputs row after row
    /// (`rows × n_in`), the result the outputs row after row. Each layer is
    /// one matrix product (nalgebra, blocked SIMD kernels) per chunk of
    /// [`ROW_CHUNK`] rows, the chunks on rayon's pool. The chunks are fixed
    /// by the row count alone, so the result does not depend on the number
    /// of threads. Equal to [`Net::eval`] up to rounding (the sums run in
    /// another order, and nalgebra picks its kernel by the chunk's size).
    pub fn eval_rows(&self, xs: &[f64]) -> Vec<f64> {
        let n_in = self.layers.first().map_or(0, |l| l.n_in);
        let n_out = self.layers.last().map_or(n_in, |l| l.n_out);
        let rows = xs.len().checked_div(n_in).unwrap_or(0);
        let mut out = vec![0.0; rows * n_out];
        if rows == 0 {
            return out;
        }
        out.par_chunks_mut(ROW_CHUNK * n_out)
            .zip(xs.par_chunks(ROW_CHUNK * n_in))
            .for_each(|(o, x)| self.eval_chunk(x, o));
        out
    }

    fn eval_chunk(&self, xs: &[f64], out: &mut [f64]) {
        // row-major (rows × n) is column-major (n × rows): with W row-major
        // (n_in × n_out), i.e. Wᵀ column-major, each layer is Yᵀ = Wᵀ Xᵀ
        let n_in = self.layers.first().map_or(1, |l| l.n_in).max(1);
        let rows = xs.len() / n_in;
        let mut h = DMatrix::from_column_slice(n_in, rows, xs);
        for l in &self.layers {
            let wt = DMatrix::from_column_slice(l.n_out, l.n_in, &l.w);
            let mut y = wt * &h;
            if let Some(b) = &l.b {
                for mut col in y.column_iter_mut() {
                    col.iter_mut().zip(b).for_each(|(v, b)| *v += b);
                }
            }
            if l.act == Activation::Tanh {
                fastmath::tanh_in_place(y.as_mut_slice());
            }
            h = y;
        }
        out.copy_from_slice(h.as_slice());
    }

    /// Export as the IR's plain-data network (`weight[o][i]`), with the rows of
    /// the last layer multiplied by `out_scale` (if given).
    pub fn to_mlp(&self, out_scale: Option<&[f64]>) -> Mlp {
        let nl = self.layers.len();
        let layers = self
            .layers
            .iter()
            .enumerate()
            .map(|(k, l)| {
                let sc = |o: usize| match out_scale {
                    Some(s) if k + 1 == nl => s[o],
                    _ => 1.0,
                };
                Dense {
                    weight: (0..l.n_out)
                        .map(|o| (0..l.n_in).map(|i| l.w[i * l.n_out + o] * sc(o)).collect())
                        .collect(),
                    bias: (0..l.n_out)
                        .map(|o| l.b.as_ref().map_or(0.0, |b| b[o]) * sc(o))
                        .collect(),
                    activation: l.act,
                }
            })
            .collect();
        Mlp { layers }
    }

    /// Import from the IR's plain-data network (inverse of [`Net::to_mlp`]
    /// without scaling). `bias` false drops the (then all-zero) biases.
    pub fn from_mlp(mlp: &Mlp, bias: bool) -> Self {
        let layers = mlp
            .layers
            .iter()
            .map(|d| {
                let n_out = d.bias.len();
                let n_in = d.weight.first().map_or(0, Vec::len);
                let mut w = vec![0.0; n_in * n_out];
                for (o, row) in d.weight.iter().enumerate() {
                    for (i, v) in row.iter().enumerate() {
                        w[i * n_out + o] = *v;
                    }
                }
                Layer {
                    n_in,
                    n_out,
                    w,
                    b: bias.then(|| d.bias.clone()),
                    act: d.activation,
                }
            })
            .collect();
        Net { layers }
    }
}

/// The CLF parameters.
#[derive(Clone, Debug, PartialEq)]
pub enum ClfNet {
    /// `V = γ‖z‖² + ‖W(z) z‖²`.
    Quadratic {
        /// γ.
        gamma: f64,
        /// Rows of W.
        n_w: usize,
        /// N → n_w·N.
        net: Net,
        /// The fixed origin term (`W(z) − W(0)` and `‖M z‖²`), a constant
        /// of each epoch (recomputed at every EDMD refit).
        origin: Option<OriginQuadratic>,
    },
    /// `V = N(z) − N(0)`.
    Mlp {
        /// N → 1.
        net: Net,
    },
}

impl ClfNet {
    /// The network inside.
    pub fn net(&self) -> &Net {
        match self {
            ClfNet::Quadratic { net, .. } | ClfNet::Mlp { net } => net,
        }
    }
    /// The network inside, mutably.
    pub fn net_mut(&mut self) -> &mut Net {
        match self {
            ClfNet::Quadratic { net, .. } | ClfNet::Mlp { net } => net,
        }
    }
}

/// All trainable networks.
#[derive(Clone, Debug, PartialEq)]
pub struct Nets {
    /// Encoder E (n → N), applied to scaled states.
    pub enc: Net,
    /// Decoder (N → n), producing scaled states.
    pub dec: Net,
    /// CLF.
    pub clf: ClfNet,
}

impl Nets {
    /// Every parameter vector in a fixed order (encoder, decoder, CLF).
    pub fn params_mut(&mut self) -> Vec<&mut Vec<f64>> {
        let mut v = self.enc.params_mut();
        v.extend(self.dec.params_mut());
        v.extend(self.clf.net_mut().params_mut());
        v
    }
    /// Every parameter vector in the order of [`Nets::params_mut`].
    pub fn params(&self) -> Vec<&Vec<f64>> {
        let mut v = self.enc.params();
        v.extend(self.dec.params());
        v.extend(self.clf.net().params());
        v
    }
    /// Φ(x̃) = E(x̃) − E(0) in f64 (x̃ already scaled).
    pub fn encode(&self, xs: &[f64], e0: &[f64]) -> Vec<f64> {
        let mut z = self.enc.eval(xs);
        z.iter_mut().zip(e0).for_each(|(a, b)| *a -= b);
        z
    }
    /// Φ of many scaled states at once (`xs` row after row, `n` per row):
    /// the rows of `Φ(x̃) = E(x̃) − E(0)`, the same bits as [`Nets::encode`] per row.
    pub fn encode_rows(&self, xs: &[f64], e0: &[f64]) -> Vec<f64> {
        let mut z = self.enc.eval_rows(xs);
        if !e0.is_empty() {
            for r in z.chunks_exact_mut(e0.len()) {
                r.iter_mut().zip(e0).for_each(|(a, b)| *a -= b);
            }
        }
        z
    }
    /// E(0).
    pub fn e0(&self) -> Vec<f64> {
        self.enc.eval(&vec![0.0; self.enc.layers[0].n_in])
    }
}

/// A seeded RNG for initialisation.
pub fn init_rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}
