//! System specs: TOML files with symbolic dynamics, parsed into the IR.

use std::collections::BTreeMap;

use symbolic::{Graph, Id};

/// Network sizes and kinds (DESIGN.md "Networks").
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkSettings {
    /// Lifted dimension N.
    pub lifted_dim: usize,
    /// Hidden layer widths of the encoder E (paper: [6] or [32, 32]).
    pub encoder_hidden: Vec<usize>,
    /// Zero-bias encoder (odd observables) instead of `E(x) − E(0)` with biases.
    pub encoder_zero_bias: bool,
    /// Hidden layer widths of the decoder (paper: [16, 16]).
    pub decoder_hidden: Vec<usize>,
    /// CLF kind: `quadratic` (default) or `mlp`.
    pub clf_kind: ClfKind,
    /// Hidden layer widths of the CLF network.
    pub clf_hidden: Vec<usize>,
    /// Rows n_w of W(z) for the quadratic CLF.
    pub clf_rows: usize,
    /// γ of the quadratic CLF.
    pub clf_gamma: f64,
}

/// Which CLF form.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClfKind {
    /// `zᵀ(γI + W(z)ᵀW(z))z`
    Quadratic,
    /// `N(z) − N(0)`
    Mlp,
}

/// Loss weights and loss parameters (DESIGN.md "Losses").
#[derive(Clone, Debug, PartialEq)]
pub struct LossWeights {
    /// α1 (reconstruction).
    pub recons: f64,
    /// α2 (lifted dynamics).
    pub dynamics: f64,
    /// α3 (Lyapunov risk).
    pub lyap: f64,
    /// α4 (region of attraction).
    pub roa: f64,
    /// η, the decrease margin in `relu(a − ū‖b‖ + η‖z‖²)`.
    pub eta: f64,
    /// γ4 in `L_ROA`.
    pub gamma4: f64,
}

/// Training and data-generation settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainingSettings {
    /// Epochs of the first training phase.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// Ridge λ of EDMD.
    pub ridge: f64,
    /// Trajectories to generate.
    pub trajectories: usize,
    /// Steps per trajectory.
    pub horizon: usize,
    /// Seed for data generation.
    pub data_seed: u64,
    /// Seed for network initialisation and minibatches.
    pub train_seed: u64,
}

/// A parsed system spec: `ẋ = f(x) + Σ_i g_i(x) u_i`.
#[derive(Clone, Debug)]
pub struct SystemSpec {
    /// System name.
    pub name: String,
    /// State names (n of them).
    pub states: Vec<String>,
    /// Input names (m of them).
    pub inputs: Vec<String>,
    /// Parameter values (substituted as constants into f and g).
    pub params: BTreeMap<String, f64>,
    /// Graph over the state variables `x_0..x_{n-1}` holding f and g.
    pub graph: Graph,
    /// `f(x)`, n nodes.
    pub f: Vec<Id>,
    /// `g[i]` is the column `g_i(x)` (n nodes) multiplying input i.
    pub g: Vec<Vec<Id>>,
    /// Sample time T.
    pub t: f64,
    /// State box X lower corner.
    pub x_lb: Vec<f64>,
    /// State box X upper corner.
    pub x_ub: Vec<f64>,
    /// Input box U used to excite the plant for data, lower corner.
    pub u_lb: Vec<f64>,
    /// Input box U upper corner.
    pub u_ub: Vec<f64>,
    /// Certified input bound ū (‖u‖₂ ≤ ū).
    pub u_bar: f64,
    /// Radius r of the excluded ball around the origin.
    pub r: f64,
    /// Networks.
    pub network: NetworkSettings,
    /// Loss weights.
    pub loss: LossWeights,
    /// Training settings.
    pub training: TrainingSettings,
    /// The TOML text the spec came from.
    pub source: String,
    /// Where it came from (a path or `builtin:NAME`).
    pub origin: String,
}
