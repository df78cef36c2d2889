//! System specs: TOML files with symbolic dynamics, parsed into the IR.
//!
//! # Schema (full reference with examples: `docs/spec-format.md`)
//!
//! ```toml
//! name   = "pendulum"                  # required, a slug: letters, digits, '_', '-' (≤ 64 bytes)
//! states = ["theta", "omega"]          # required, n ≥ 1 distinct identifiers
//! inputs = ["u"]                       # required, m ≥ 1 distinct identifiers
//! T      = 0.005                       # required, sample time > 0
//! f      = ["omega", "-(m*g/l)*sin(theta)"]   # n expressions over states and params
//! g      = [["0", "1"]]                # m columns; g[i] (n expressions) multiplies input i
//!                                      # f and g: both or neither (neither = a data-only system)
//! data   = "logs.csv"                  # optional, training data CSV (relative to the spec file)
//! x_lb   = [-1, -1]                    # state box X (n numbers, x_lb < x_ub, 0 ∈ X); a data-only
//! x_ub   = [1, 1]                      # spec may leave X out: then it is the data's range
//! u_lb   = [-2]                        # required, input box U for data (m numbers, u_lb ≤ u_ub)
//! u_ub   = [2]
//! u_bar  = 2.0                         # optional, certified bound ‖u‖₂ ≤ ū; default min |U bound|
//! r      = 0.1                         # optional, excluded ball radius; default 0.1
//! closed_loop_horizon = 20.0          # optional, seconds of the run report's closed-loop runs; default 20
//!
//! [params]                             # optional: name = number | "expression over other params"
//! m = 0.15
//! n = "sqrt(mu / a^3)"
//!
//! [network]   # lifted_dim, encoder_hidden, encoder_zero_bias, decoder_hidden,
//!             # clf ("quadratic" | "mlp"), clf_hidden, clf_rows, clf_gamma,
//!             # clf_origin ("free" | "riccati"),
//!             # input_affine (bool: z⁺ = K_d z + Σ (B_i z + c_i) u_i)
//! [loss]      # alpha1, alpha2, alpha3, alpha4, eta, gamma4, dyn_steps (S-step L_dyn),
//!             # dyn_weight ("uniform" | "relative"), alpha_pred (decoded prediction loss)
//! [training]  # epochs, batch_size, learning_rate, ridge, trajectories, horizon, data_seed, train_seed
//! ```
//!
//! Expressions use the infix syntax of [`symbolic::parse::parse_expr`]; an
//! entry may also be a plain TOML number. Parameters are evaluated in f64
//! (in dependency order) and enter f and g as constants. Inputs may not
//! appear in f or g (the system is control-affine: the coefficient of input
//! i is the column `g[i]`). Unknown keys, wrong types, wrong lengths and bad
//! expressions are errors that name the origin, the line and column in the
//! TOML text, and the field (`f[1]`, `g[0][1]`, `network.clf_rows`; indices
//! are 0-based).
//!
//! After parsing, the load-time checks (`checks`, rules in
//! `docs/spec-format.md`) refuse plants no CLF about the origin can make
//! sense of (f(0) ≠ 0, a division by 0 or `sqrt` of a negative in X, an
//! input acting on nothing, a frozen state, ū beyond U) and collect
//! warnings in [`SystemSpec::warnings`].
//!
//! # Data-only systems
//!
//! A spec without `f` and `g` describes a plant known only through logged
//! data: [`SystemSpec::plant`] is `None`, and everything that needs the plant
//! asks for it through [`SystemSpec::require_plant`], which says plainly that
//! it is not available. Its data come from the `data` key (resolved against
//! the spec file's folder and checked to be readable by [`SystemSpec::from_file`]
//! and [`load`]) or from the command line ([`SystemSpec::data_source`] refuses
//! a data-only spec with neither). It may leave out X; then
//! [`SystemSpec::box_from_data`] takes X from the data's range. The Riccati CLF
//! origin term needs the plant, so a data-only spec defaults to
//! `clf_origin = "free"` (noted in [`SystemSpec::settings_notes`]) and refuses an
//! explicit `"riccati"`.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::{Path, PathBuf};

use symbolic::nn::SystemSummary;
use symbolic::plant::PlantIr;
use symbolic::{Graph, Id};
use toml::de::{DeTable, DeValue};
use toml::Spanned;

mod checks;
pub use checks::SpecWarning;

/// Network sizes and kinds (docs/method.md "Networks").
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
    /// How the quadratic CLF behaves at the origin (`network.clf_origin`).
    pub clf_origin: ClfOrigin,
    /// Lifted model with input-affine columns, `z⁺ = K_d z + Σ_i (B_i z + c_i) u_i`,
    /// instead of docs/method.md's pure bilinear form (default `false`).
    pub input_affine: bool,
}

impl NetworkSettings {
    /// The paper's sizes for a system with `n` states: 1×6 encoder and CLF
    /// for n ≤ 2 (pendulum, Van der Pol), 2×32 otherwise (cart-pole, HCW);
    /// decoder 2×16; lifted dimension 2n; quadratic CLF with 2 rows, γ = 0.1.
    pub fn paper_default(n: usize) -> Self {
        let hidden = if n <= 2 { vec![6] } else { vec![32, 32] };
        NetworkSettings {
            lifted_dim: 2 * n,
            encoder_hidden: hidden.clone(),
            encoder_zero_bias: false,
            decoder_hidden: vec![16, 16],
            clf_kind: ClfKind::Quadratic,
            clf_hidden: hidden,
            clf_rows: 2,
            clf_gamma: 0.1,
            clf_origin: ClfOrigin::Free,
            input_affine: false,
        }
    }
}

/// The quadratic CLF's behaviour at the origin.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClfOrigin {
    /// `zᵀ(γI + W(z)ᵀW(z))z`: the learned W(0) shapes V at the origin.
    Free,
    /// `γ‖z‖² + ‖Mz‖² + ‖(W(z) − W(0))z‖²` with `γI + MᵀM` from the Riccati
    /// equation of the plant's linearisation carried through Φ′(0) (needs f, g).
    Riccati,
}

impl ClfOrigin {
    /// The spelling used in spec files.
    pub fn name(self) -> &'static str {
        match self {
            ClfOrigin::Free => "free",
            ClfOrigin::Riccati => "riccati",
        }
    }
}

/// The settings a spec gets for the keys it does not give (top-level key
/// `preset`; every key given in the spec wins over the preset).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Preset {
    /// The tool's measured defaults (docs/defaults.md): input-affine lifted
    /// model, N = 2n + 2, the Riccati CLF origin term, α = (1, 2, 0.01, 0),
    /// α_level = 0.01, 200 epochs.
    Koopcert,
    /// The paper's settings (docs/method.md): pure bilinear model, N = 2n,
    /// α = (0.001, 2, 0.001, 1) for n ≤ 2, 900 epochs. Known not to certify
    /// the built-ins (docs/design-notes.md); kept for comparison.
    Paper,
}

impl Preset {
    /// The spelling used in spec files.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Koopcert => "koopcert",
            Preset::Paper => "paper",
        }
    }

    /// Network settings of this preset for n states.
    pub fn network(self, n: usize) -> NetworkSettings {
        match self {
            Preset::Paper => NetworkSettings::paper_default(n),
            Preset::Koopcert => {
                let hidden = if n <= 2 { vec![6] } else { vec![16] };
                NetworkSettings {
                    lifted_dim: 2 * n + 2,
                    encoder_hidden: hidden.clone(),
                    encoder_zero_bias: false,
                    decoder_hidden: vec![16, 16],
                    clf_kind: ClfKind::Quadratic,
                    clf_hidden: hidden,
                    clf_rows: 2,
                    clf_gamma: 0.1,
                    clf_origin: ClfOrigin::Riccati,
                    input_affine: true,
                }
            }
        }
    }

    /// Loss weights of this preset for n states.
    pub fn loss(self, n: usize) -> LossWeights {
        match self {
            Preset::Paper => LossWeights::paper_default(n),
            Preset::Koopcert => LossWeights {
                recons: 1.0,
                dynamics: 2.0,
                lyap: 0.01,
                roa: 0.0,
                eta: 0.01,
                gamma4: 0.1,
                dyn_steps: 1,
                pred: 0.0,
                level: 0.01,
                dyn_relative: false,
            },
        }
    }

    /// Training settings of this preset.
    pub fn training(self) -> TrainingSettings {
        match self {
            Preset::Paper => TrainingSettings::default(),
            Preset::Koopcert => TrainingSettings {
                epochs: 200,
                ..TrainingSettings::default()
            },
        }
    }
}

/// Which CLF form.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClfKind {
    /// `zᵀ(γI + W(z)ᵀW(z))z`
    Quadratic,
    /// `N(z) − N(0)`
    Mlp,
}

impl ClfKind {
    /// The spelling used in spec files (`quadratic` or `mlp`).
    pub fn name(self) -> &'static str {
        match self {
            ClfKind::Quadratic => "quadratic",
            ClfKind::Mlp => "mlp",
        }
    }
}

/// Loss weights and loss parameters (docs/method.md "Losses").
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
    /// Prediction steps S of L_dyn (default 1 = docs/method.md's one-step loss):
    /// the lifted model is rolled S steps from `Φ(x_k)` and compared with
    /// `Φ(x_{k+1}) … Φ(x_{k+S})`.
    pub dyn_steps: usize,
    /// Weight of the decoded prediction loss `L_pred` (`alpha_pred`, default
    /// 0 = off): `mean_j ‖x̃_{k+j} − Φ⁻¹(ẑ_j)‖²` over the same S-step windows
    /// as L_dyn.
    pub pred: f64,
    /// Weight of the level-shape loss `L_level` (`alpha_level`, default 0
    /// = off): the variance of `ln V(Φ(x))` over points on ∂X.
    pub level: f64,
    /// `"relative"` weighting of L_dyn and EDMD (`dyn_weight`): pair k gets
    /// `w_k ∝ 1/(‖x̃_k‖² + δ²)` (x̃ the scaled state, δ the excluded radius
    /// r in scaled units), so the one-step error counts relative to the
    /// state's size; `false` = uniform (the paper's).
    pub dyn_relative: bool,
}

impl LossWeights {
    /// The paper's weights for a system with `n` states: α1 = α3 = 0.001,
    /// α2 = 2, α4 = 1 for n ≤ 2; α1 = α3 = 0.05, α2 = 3, α4 = 1 otherwise.
    /// η = 0.01 and γ4 = 0.1 are ours (the paper gives no values).
    pub fn paper_default(n: usize) -> Self {
        let (a13, a2) = if n <= 2 { (0.001, 2.0) } else { (0.05, 3.0) };
        LossWeights {
            recons: a13,
            dynamics: a2,
            lyap: a13,
            roa: 1.0,
            eta: 0.01,
            gamma4: 0.1,
            dyn_steps: 1,
            pred: 0.0,
            level: 0.0,
            dyn_relative: false,
        }
    }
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

impl Default for TrainingSettings {
    /// Paper: 900 epochs of Adam with learning rate 1e-3. Ours: batch 256,
    /// ridge 1e-6, 200 trajectories × 100 steps, seeds 0 and 0.
    fn default() -> Self {
        TrainingSettings {
            epochs: 900,
            batch_size: 256,
            learning_rate: 1e-3,
            ridge: 1e-6,
            trajectories: 200,
            horizon: 100,
            data_seed: 0,
            train_seed: 0,
        }
    }
}

/// The spec's `data` key.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DataKey {
    /// The path as written in the spec.
    pub written: String,
    /// The path to read: `written` resolved against the spec file's folder
    /// when the spec was loaded from a file ([`SystemSpec::from_file`],
    /// [`load`]), else `written` as it is.
    pub path: PathBuf,
    /// 1-based line of the value in the TOML text.
    pub line: usize,
    /// 1-based column of the value in the TOML text.
    pub column: usize,
}

/// Where the training data of a run come from ([`SystemSpec::data_source`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum DataSource {
    /// Generated from the plant (`frontend::data::generate`).
    Generate,
    /// Read from a CSV file given on the command line (`--data`).
    Cli(PathBuf),
    /// Read from the CSV file of the spec's `data` key.
    SpecKey(PathBuf),
}

impl DataSource {
    /// The file to read, if the data are not generated.
    pub fn path(&self) -> Option<&Path> {
        match self {
            DataSource::Generate => None,
            DataSource::Cli(p) | DataSource::SpecKey(p) => Some(p),
        }
    }

    /// Where the data come from, in words.
    pub fn describe(&self) -> String {
        match self {
            DataSource::Generate => "generated from the spec's plant".into(),
            DataSource::Cli(p) => format!("read from {} (--data)", p.display()),
            DataSource::SpecKey(p) => format!("read from {} (the spec's `data` key)", p.display()),
        }
    }
}

/// A parsed system spec: `ẋ = f(x) + Σ_i g_i(x) u_i`, or a data-only system
/// whose plant is known only through logged data (`plant` is `None`).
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
    /// The plant `f`, `g` as IR over the states `x_0..x_{n-1}`; `None` for a
    /// data-only spec (no `f` and `g`: the plant is known only through
    /// logged data). Ask with [`SystemSpec::require_plant`] where it is needed.
    pub plant: Option<PlantIr>,
    /// The `data` key: a training data CSV, if the spec names one.
    pub data: Option<DataKey>,
    /// Sample time T.
    pub t: f64,
    /// State box X lower corner (empty while [`SystemSpec::x_from_data`] has
    /// not been filled in by [`SystemSpec::box_from_data`]).
    pub x_lb: Vec<f64>,
    /// State box X upper corner (see `x_lb`).
    pub x_ub: Vec<f64>,
    /// The spec leaves out `x_lb` and `x_ub` (data-only specs only): X is the
    /// data's range, set by [`SystemSpec::box_from_data`].
    pub x_from_data: bool,
    /// Input box U used to excite the plant for data, lower corner.
    pub u_lb: Vec<f64>,
    /// Input box U upper corner.
    pub u_ub: Vec<f64>,
    /// Certified input bound ū (‖u‖₂ ≤ ū).
    pub u_bar: f64,
    /// Radius r of the excluded ball around the origin.
    pub r: f64,
    /// Closed-loop horizon in seconds for the run report
    /// (`closed_loop_horizon`, default 20).
    pub closed_loop_horizon: f64,
    /// The preset that filled the keys the spec does not give.
    pub preset: Preset,
    /// Settings that differ from the preset for a reason the parser found
    /// (e.g. `clf_origin` free for a data-only spec), one sentence each;
    /// printed by [`SystemSpec::settings_report`].
    pub settings_notes: Vec<String>,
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
    /// Findings of the load-time checks that do not refuse the spec (a
    /// denominator interval arithmetic cannot keep away from 0, a state no
    /// input reaches, ...; `docs/spec-format.md`, "Load-time checks").
    pub warnings: Vec<SpecWarning>,
}

/// Errors from reading a spec. Every message names the origin (file path or
/// `builtin:NAME`), and, where there is one, the line and column (1-based)
/// in the TOML text and the field.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// Something needs the plant (f and g), which a data-only spec does not give.
    #[error("{origin}: {what} needs the plant's dynamics f and g, which this spec does not give: it is a data-only system, known only through its logged data")]
    NoPlant {
        /// File path or `builtin:NAME`.
        origin: String,
        /// What needed the plant, e.g. `the closed-loop certificate`.
        what: String,
    },
    /// The file could not be read.
    #[error("{path}: cannot read: {error}")]
    Io {
        /// The path.
        path: String,
        /// The I/O error.
        error: std::io::Error,
    },
    /// [`load`] got something that is neither a built-in name nor a readable file.
    #[error("'{name}' is neither a built-in system ({}) nor a readable file: {error}", builtin_names().join(", "))]
    NotFound {
        /// What was asked for.
        name: String,
        /// The I/O error from trying it as a path.
        error: std::io::Error,
    },
    /// The text is not valid TOML.
    #[error("{origin}: line {line}, column {column}: malformed TOML: {message}")]
    Syntax {
        /// File path or `builtin:NAME`.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The TOML parser's message (one line).
        message: String,
    },
    /// A field is missing, unknown, of the wrong type or length, or has a bad value or expression.
    #[error("{origin}: line {line}, column {column}: field `{field}`: {message}")]
    Field {
        /// File path or `builtin:NAME`.
        origin: String,
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// The field, e.g. `f[1]`, `x_lb`, `network.clf_rows`.
        field: String,
        /// What is wrong.
        message: String,
    },
}

const TOP_KEYS: [&str; 20] = [
    "name",
    "data",
    "preset",
    "states",
    "inputs",
    "params",
    "f",
    "g",
    "T",
    "x_lb",
    "x_ub",
    "u_lb",
    "u_ub",
    "u_bar",
    "r",
    "closed_loop_horizon",
    "network",
    "loss",
    "training",
    "description",
];
const NETWORK_KEYS: [&str; 10] = [
    "lifted_dim",
    "encoder_hidden",
    "encoder_zero_bias",
    "decoder_hidden",
    "clf",
    "clf_hidden",
    "clf_rows",
    "clf_gamma",
    "clf_origin",
    "input_affine",
];
const LOSS_KEYS: [&str; 10] = [
    "alpha1",
    "alpha2",
    "alpha3",
    "alpha4",
    "eta",
    "gamma4",
    "dyn_steps",
    "dyn_weight",
    "alpha_pred",
    "alpha_level",
];
const TRAINING_KEYS: [&str; 8] = [
    "epochs",
    "batch_size",
    "learning_rate",
    "ridge",
    "trajectories",
    "horizon",
    "data_seed",
    "train_seed",
];

/// 1-based (line, column) of byte `offset` in `src`; columns count characters.
fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let mut off = offset.min(src.len());
    while !src.is_char_boundary(off) {
        off -= 1;
    }
    let before = &src[..off];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map_or(before.chars().count(), |p| before[p + 1..].chars().count())
        + 1;
    (line, col)
}

type Val<'i> = Spanned<DeValue<'i>>;

/// Reads typed values out of the spanned TOML tree, producing positioned errors.
struct Reader<'s> {
    src: &'s str,
    origin: &'s str,
}

impl<'s> Reader<'s> {
    fn err(&self, offset: usize, field: &str, message: impl Into<String>) -> SpecError {
        let (line, column) = line_col(self.src, offset);
        SpecError::Field {
            origin: self.origin.to_string(),
            line,
            column,
            field: field.to_string(),
            message: message.into(),
        }
    }

    fn check_keys(
        &self,
        table: &DeTable<'_>,
        allowed: &[&str],
        prefix: &str,
    ) -> Result<(), SpecError> {
        for (k, _) in table.iter() {
            let key: &str = k.get_ref();
            if !allowed.contains(&key) {
                let field = if prefix.is_empty() {
                    key.to_string()
                } else {
                    format!("{prefix}.{key}")
                };
                let place = if prefix.is_empty() {
                    "at the top level".to_string()
                } else {
                    format!("in [{prefix}]")
                };
                return Err(self.err(
                    k.span().start,
                    &field,
                    format!(
                        "unknown key `{key}` {place} (known keys: {})",
                        allowed.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    fn get<'t, 'i>(table: &'t DeTable<'i>, key: &str) -> Option<&'t Val<'i>> {
        table.get(key)
    }

    fn require<'t, 'i>(
        &self,
        table: &'t DeTable<'i>,
        span: &Range<usize>,
        key: &str,
    ) -> Result<&'t Val<'i>, SpecError> {
        Self::get(table, key)
            .ok_or_else(|| self.err(span.start, key, "missing (this field is required)"))
    }

    fn number(&self, v: &Val<'_>, field: &str) -> Result<f64, SpecError> {
        let x = match v.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                .map(|x| x as f64)
                .map_err(|_| {
                    self.err(v.span().start, field, format!("integer {i} out of range"))
                })?,
            DeValue::Float(fl) => {
                let s = fl.as_str();
                s.parse::<f64>()
                    .map_err(|_| self.err(v.span().start, field, format!("bad float '{s}'")))?
            }
            other => {
                return Err(self.err(
                    v.span().start,
                    field,
                    format!("expected a number, found {}", other.type_str()),
                ))
            }
        };
        if !x.is_finite() {
            return Err(self.err(
                v.span().start,
                field,
                format!("expected a finite number, found {x}"),
            ));
        }
        Ok(x)
    }

    fn uint(&self, v: &Val<'_>, field: &str) -> Result<u64, SpecError> {
        match v.get_ref() {
            DeValue::Integer(i) => u64::from_str_radix(i.as_str(), i.radix()).map_err(|_| {
                self.err(
                    v.span().start,
                    field,
                    format!("expected a non-negative integer, found {i}"),
                )
            }),
            other => Err(self.err(
                v.span().start,
                field,
                format!(
                    "expected a non-negative integer, found {}",
                    other.type_str()
                ),
            )),
        }
    }

    fn positive_usize(&self, v: &Val<'_>, field: &str) -> Result<usize, SpecError> {
        let x = self.uint(v, field)?;
        if x == 0 {
            return Err(self.err(v.span().start, field, "must be at least 1"));
        }
        usize::try_from(x).map_err(|_| self.err(v.span().start, field, "too large"))
    }

    fn boolean(&self, v: &Val<'_>, field: &str) -> Result<bool, SpecError> {
        v.get_ref().as_bool().ok_or_else(|| {
            self.err(
                v.span().start,
                field,
                format!("expected true or false, found {}", v.get_ref().type_str()),
            )
        })
    }

    fn string<'a>(&self, v: &'a Val<'_>, field: &str) -> Result<&'a str, SpecError> {
        v.get_ref().as_str().ok_or_else(|| {
            self.err(
                v.span().start,
                field,
                format!("expected a string, found {}", v.get_ref().type_str()),
            )
        })
    }

    /// One of the spellings in `options`, mapped to its value; anything else
    /// is an error listing the spellings (`expected "a" or "b", found "c"`).
    fn choice<T: Copy>(
        &self,
        v: &Val<'_>,
        field: &str,
        options: &[(&str, T)],
    ) -> Result<T, SpecError> {
        let got = self.string(v, field)?;
        if let Some((_, value)) = options.iter().find(|(name, _)| *name == got) {
            return Ok(*value);
        }
        let quoted: Vec<String> = options.iter().map(|(n, _)| format!("\"{n}\"")).collect();
        let listed = match quoted.split_last() {
            Some((last, [])) => last.clone(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
            None => String::new(),
        };
        Err(self.err(
            v.span().start,
            field,
            format!("expected {listed}, found \"{got}\""),
        ))
    }

    fn array<'t, 'i>(&self, v: &'t Val<'i>, field: &str) -> Result<&'t [Val<'i>], SpecError> {
        match v.get_ref() {
            DeValue::Array(a) => Ok(a),
            other => Err(self.err(
                v.span().start,
                field,
                format!("expected an array, found {}", other.type_str()),
            )),
        }
    }

    /// An array of exactly `len` entries (`what` says why, e.g. "one per state").
    fn array_len<'t, 'i>(
        &self,
        v: &'t Val<'i>,
        field: &str,
        len: usize,
        what: &str,
    ) -> Result<&'t [Val<'i>], SpecError> {
        let a = self.array(v, field)?;
        if a.len() != len {
            let s = if len == 1 { "entry" } else { "entries" };
            return Err(self.err(
                v.span().start,
                field,
                format!("expected {len} {s} ({what}), found {}", a.len()),
            ));
        }
        Ok(a)
    }

    fn numbers(
        &self,
        v: &Val<'_>,
        field: &str,
        len: usize,
        what: &str,
    ) -> Result<Vec<f64>, SpecError> {
        self.array_len(v, field, len, what)?
            .iter()
            .enumerate()
            .map(|(i, e)| self.number(e, &format!("{field}[{i}]")))
            .collect()
    }

    fn widths(&self, v: &Val<'_>, field: &str) -> Result<Vec<usize>, SpecError> {
        self.array(v, field)?
            .iter()
            .enumerate()
            .map(|(i, e)| self.positive_usize(e, &format!("{field}[{i}]")))
            .collect()
    }

    fn names(
        &self,
        v: &Val<'_>,
        field: &str,
        reserved: &[String],
    ) -> Result<Vec<String>, SpecError> {
        let a = self.array(v, field)?;
        if a.is_empty() {
            return Err(self.err(v.span().start, field, "expected at least one name"));
        }
        let mut out: Vec<String> = Vec::new();
        for (i, e) in a.iter().enumerate() {
            let f = format!("{field}[{i}]");
            let s = self.string(e, &f)?;
            self.identifier(s, e.span().start, &f)?;
            if out.iter().any(|o| o == s) || reserved.iter().any(|o| o == s) {
                return Err(self.err(e.span().start, &f, format!("name '{s}' is used twice")));
            }
            out.push(s.to_string());
        }
        Ok(out)
    }

    fn identifier(&self, s: &str, offset: usize, field: &str) -> Result<(), SpecError> {
        // the rule lives in symbolic, shared with the model file loaders
        symbolic::names::check_identifier(s).map_err(|e| self.err(offset, field, e.to_string()))
    }

    /// Byte offset in the source where the decoded body of the string value
    /// `v` starts, if the body appears verbatim (no escapes).
    fn string_body_start(&self, v: &Val<'_>, decoded: &str) -> Option<usize> {
        let span = v.span();
        let raw = self.src.get(span.clone())?;
        let open = if raw.starts_with("\"\"\"") || raw.starts_with("'''") {
            3
        } else if raw.starts_with('"') || raw.starts_with('\'') {
            1
        } else {
            return None;
        };
        let mut start = open;
        if open == 3 {
            if raw[start..].starts_with("\r\n") {
                start += 2;
            } else if raw[start..].starts_with('\n') {
                start += 1;
            }
        }
        let body = raw.get(start..raw.len().checked_sub(open)?)?;
        (body == decoded).then_some(span.start + start)
    }

    /// Byte offset where the text of an expression entry starts (inside the
    /// quotes when the string has no escapes), for messages about the whole
    /// expression.
    fn expression_start(&self, v: &Val<'_>) -> usize {
        match v.get_ref().as_str() {
            Some(text) => self.string_body_start(v, text).unwrap_or(v.span().start),
            None => v.span().start,
        }
    }

    /// Parse an expression entry (a string or a number) into `graph`.
    fn expression<F>(
        &self,
        v: &Val<'_>,
        field: &str,
        graph: &mut Graph,
        mut resolve: F,
    ) -> Result<Id, SpecError>
    where
        F: FnMut(&mut Graph, &str) -> Result<Option<Id>, String>,
    {
        if matches!(v.get_ref(), DeValue::Integer(_) | DeValue::Float(_)) {
            let x = self.number(v, field)?;
            return Ok(graph.constant(x));
        }
        let text = self.string(v, field).map_err(|_| {
            self.err(
                v.span().start,
                field,
                format!(
                    "expected an expression string or a number, found {}",
                    v.get_ref().type_str()
                ),
            )
        })?;
        let mut special: Option<String> = None;
        let result = symbolic::parse::parse_expr(graph, text, |g, name| match resolve(g, name) {
            Ok(id) => id,
            Err(msg) => {
                special.get_or_insert(msg);
                None
            }
        });
        result.map_err(|e| {
            let message = match (&special, e.message.starts_with("unknown symbol")) {
                (Some(s), true) => s.clone(),
                _ => e.message.clone(),
            };
            match self.string_body_start(v, text) {
                Some(start) => {
                    // byte offset of (line, column) inside the expression text
                    let mut off = 0;
                    for (i, l) in text.split('\n').enumerate() {
                        if i + 1 == e.line {
                            off += l
                                .char_indices()
                                .nth(e.column - 1)
                                .map_or(l.len(), |(b, _)| b);
                            break;
                        }
                        off += l.len() + 1;
                    }
                    self.err(start + off, field, message)
                }
                None => self.err(
                    v.span().start,
                    field,
                    format!(
                        "{message} (at line {}, column {} of the expression)",
                        e.line, e.column
                    ),
                ),
            }
        })
    }
}

impl SystemSpec {
    /// Parse a spec from TOML text. `origin` (a path or `builtin:NAME`) is
    /// used in error messages and stored in [`SystemSpec::origin`]. No file
    /// is touched: the `data` key is kept as written ([`SystemSpec::from_file`]
    /// and [`load`] resolve and check it).
    pub fn from_toml_str(src: &str, origin: &str) -> Result<SystemSpec, SpecError> {
        let doc = DeTable::parse(src).map_err(|e| {
            let (line, column) = line_col(src, e.span().map_or(0, |s| s.start));
            let message = e
                .message()
                .trim()
                .lines()
                .map(str::trim)
                .collect::<Vec<_>>()
                .join("; ");
            SpecError::Syntax {
                origin: origin.to_string(),
                line,
                column,
                message,
            }
        })?;
        let rd = Reader { src, origin };
        let root_span = doc.span();
        let root = doc.get_ref();
        rd.check_keys(root, &TOP_KEYS, "")?;

        let name_v = rd.require(root, &root_span, "name")?;
        let name = rd.string(name_v, "name")?.to_string();
        symbolic::names::check_system_name(&name)
            .map_err(|e| rd.err(name_v.span().start, "name", e.to_string()))?;
        if let Some(d) = Reader::get(root, "description") {
            rd.string(d, "description")?;
        }
        let states_v = rd.require(root, &root_span, "states")?;
        let states = rd.names(states_v, "states", &[])?;
        let inputs = rd.names(rd.require(root, &root_span, "inputs")?, "inputs", &states)?;
        let (n, m) = (states.len(), inputs.len());

        // parameters
        let mut params: BTreeMap<String, f64> = BTreeMap::new();
        if let Some(pv) = Reader::get(root, "params") {
            let DeValue::Table(pt) = pv.get_ref() else {
                return Err(rd.err(
                    pv.span().start,
                    "params",
                    format!("expected a table, found {}", pv.get_ref().type_str()),
                ));
            };
            let entries: Vec<(String, &Val<'_>, usize)> = pt
                .iter()
                .map(|(k, v)| (k.get_ref().to_string(), v, k.span().start))
                .collect();
            for (k, _, at) in &entries {
                let field = format!("params.{k}");
                rd.identifier(k, *at, &field)?;
                if states.contains(k) || inputs.contains(k) {
                    return Err(rd.err(
                        *at,
                        &field,
                        format!("'{k}' is also a state or input name"),
                    ));
                }
            }
            let all: BTreeSet<String> = entries.iter().map(|(k, _, _)| k.clone()).collect();
            let mut pending: Vec<&(String, &Val<'_>, usize)> = entries.iter().collect();
            while !pending.is_empty() {
                let mut progress = false;
                let mut still = Vec::new();
                for entry in pending {
                    let (k, v, _) = entry;
                    let field = format!("params.{k}");
                    let mut waiting = false;
                    let mut g = Graph::new();
                    let id = rd.expression(v, &field, &mut g, |g, name| {
                        if let Some(x) = params.get(name) {
                            Ok(Some(g.constant(*x)))
                        } else if all.contains(name) {
                            waiting = true;
                            Ok(Some(g.constant(0.0)))
                        } else if states.iter().any(|s| s == name) || inputs.iter().any(|s| s == name) {
                            Err(format!("parameters may only use other parameters, not the state or input '{name}'"))
                        } else {
                            Ok(None)
                        }
                    })?;
                    if waiting {
                        still.push(entry);
                    } else {
                        let x = g.eval(&[id], &[])[0];
                        if !x.is_finite() {
                            return Err(rd.err(
                                v.span().start,
                                &field,
                                format!("evaluates to {x}, not a finite number"),
                            ));
                        }
                        params.insert(k.clone(), x);
                        progress = true;
                    }
                }
                if !progress {
                    let (k, v, _) = still[0];
                    return Err(rd.err(
                        v.span().start,
                        &format!("params.{k}"),
                        "circular definition (the parameters refer to each other)",
                    ));
                }
                pending = still;
            }
        }

        // dynamics
        let mut graph = Graph::with_vars(&states);
        let resolver = |g: &mut Graph, name: &str| -> Result<Option<Id>, String> {
            if let Some(i) = states.iter().position(|s| s == name) {
                Ok(Some(g.var(i as u32)))
            } else if let Some(x) = params.get(name) {
                Ok(Some(g.constant(*x)))
            } else if inputs.iter().any(|s| s == name) {
                Err(format!(
                    "input '{name}' may not appear in f or g (the system is control-affine: put the coefficient of '{name}' in its column of g)"
                ))
            } else {
                Err(format!(
                    "unknown symbol '{name}' (not a state or parameter)"
                ))
            }
        };
        let mut sites = checks::Sites {
            states: rd
                .array(states_v, "states")?
                .iter()
                .map(|v| v.span().start)
                .collect(),
            ..checks::Sites::default()
        };
        // f and g: both (a plant) or neither (a data-only system)
        let plant = match (Reader::get(root, "f"), Reader::get(root, "g")) {
            (None, None) => None,
            (Some(fv), None) => {
                return Err(rd.err(
                    fv.span().start,
                    "g",
                    "missing: f is given, so g is needed too (give both f and g, or neither for a \
                     data-only system whose data come from the `data` key or --data)",
                ))
            }
            (None, Some(gv)) => {
                return Err(rd.err(
                    gv.span().start,
                    "f",
                    "missing: g is given, so f is needed too (give both f and g, or neither for a \
                     data-only system whose data come from the `data` key or --data)",
                ))
            }
            (Some(fv), Some(gv)) => {
                let mut f = Vec::with_capacity(n);
                for (i, e) in rd
                    .array_len(fv, "f", n, "one per state")?
                    .iter()
                    .enumerate()
                {
                    f.push(rd.expression(e, &format!("f[{i}]"), &mut graph, resolver)?);
                    sites.f.push(rd.expression_start(e));
                }
                let mut g = Vec::with_capacity(m);
                for (i, col) in rd
                    .array_len(gv, "g", m, "one column per input")?
                    .iter()
                    .enumerate()
                {
                    let field = format!("g[{i}]");
                    let mut c = Vec::with_capacity(n);
                    let mut at = Vec::with_capacity(n);
                    for (j, e) in rd
                        .array_len(col, &field, n, "one per state")?
                        .iter()
                        .enumerate()
                    {
                        c.push(rd.expression(e, &format!("g[{i}][{j}]"), &mut graph, resolver)?);
                        at.push(rd.expression_start(e));
                    }
                    g.push(c);
                    sites.g.push(at);
                    sites.g_cols.push(col.span().start);
                }
                Some(PlantIr { graph, f, g })
            }
        };

        // the data file (resolved against the spec's folder by `from_file` / `load`)
        let data = match Reader::get(root, "data") {
            None => None,
            Some(v) => {
                let written = rd.string(v, "data")?;
                if written.trim().is_empty() {
                    return Err(rd.err(
                        v.span().start,
                        "data",
                        "empty path: expected a CSV file name",
                    ));
                }
                let (line, column) = line_col(src, v.span().start);
                Some(DataKey {
                    written: written.to_string(),
                    path: PathBuf::from(written),
                    line,
                    column,
                })
            }
        };

        // sample time and boxes
        let tv = rd.require(root, &root_span, "T")?;
        let t = rd.number(tv, "T")?;
        if t <= 0.0 {
            return Err(rd.err(
                tv.span().start,
                "T",
                format!("sample time must be > 0, found {t}"),
            ));
        }
        let (lbv, ubv) = (Reader::get(root, "x_lb"), Reader::get(root, "x_ub"));
        let (x_lb, x_ub, x_from_data) = match (lbv, ubv) {
            // a data-only spec may leave X out: it is then the data's range
            (None, None) if plant.is_none() => (Vec::new(), Vec::new(), true),
            (None, None) => {
                return Err(rd.err(
                    root_span.start,
                    "x_lb",
                    "missing (this field is required when f and g are given: the load-time \
                     checks work over X; only a data-only spec may leave X out and take it from \
                     its data)",
                ))
            }
            (Some(v), None) => {
                return Err(rd.err(
                    v.span().start,
                    "x_ub",
                    "missing: x_lb is given, so x_ub is needed too (give both, or neither to \
                     take X from the data of a data-only spec)",
                ))
            }
            (None, Some(v)) => {
                return Err(rd.err(
                    v.span().start,
                    "x_lb",
                    "missing: x_ub is given, so x_lb is needed too (give both, or neither to \
                     take X from the data of a data-only spec)",
                ))
            }
            (Some(lbv), Some(xubv)) => {
                let x_lb = rd.numbers(lbv, "x_lb", n, "one per state")?;
                let x_ub = rd.numbers(xubv, "x_ub", n, "one per state")?;
                for i in 0..n {
                    if x_lb[i] >= x_ub[i] {
                        return Err(rd.err(
                            xubv.span().start,
                            &format!("x_ub[{i}]"),
                            format!("the box X must satisfy x_lb < x_ub, found x_lb[{i}] = {} and x_ub[{i}] = {}", x_lb[i], x_ub[i]),
                        ));
                    }
                    if x_lb[i] > 0.0 || x_ub[i] < 0.0 {
                        return Err(rd.err(
                            xubv.span().start,
                            &format!("x_ub[{i}]"),
                            format!(
                                "the box X must contain the origin, found [{}, {}] for state {i}",
                                x_lb[i], x_ub[i]
                            ),
                        ));
                    }
                }
                (x_lb, x_ub, false)
            }
        };
        let u_lb = rd.numbers(
            rd.require(root, &root_span, "u_lb")?,
            "u_lb",
            m,
            "one per input",
        )?;
        let uubv = rd.require(root, &root_span, "u_ub")?;
        let u_ub = rd.numbers(uubv, "u_ub", m, "one per input")?;
        for i in 0..m {
            if u_lb[i] > u_ub[i] {
                return Err(rd.err(
                    uubv.span().start,
                    &format!("u_ub[{i}]"),
                    format!("the box U must satisfy u_lb ≤ u_ub, found u_lb[{i}] = {} and u_ub[{i}] = {}", u_lb[i], u_ub[i]),
                ));
            }
        }
        sites.u_ub = uubv.span().start;
        let u_bar = match Reader::get(root, "u_bar") {
            Some(v) => {
                sites.u_bar = Some(v.span().start);
                let x = rd.number(v, "u_bar")?;
                if x <= 0.0 {
                    return Err(rd.err(v.span().start, "u_bar", format!("must be > 0, found {x}")));
                }
                x
            }
            None => {
                let x = u_lb
                    .iter()
                    .chain(&u_ub)
                    .map(|b| b.abs())
                    .fold(f64::INFINITY, f64::min);
                if x <= 0.0 {
                    return Err(rd.err(
                        uubv.span().start,
                        "u_bar",
                        "cannot default to min |U bound| because a bound of U is 0; set u_bar explicitly",
                    ));
                }
                x
            }
        };
        let r = match Reader::get(root, "r") {
            Some(v) => {
                let x = rd.number(v, "r")?;
                if x < 0.0 {
                    return Err(rd.err(v.span().start, "r", format!("must be ≥ 0, found {x}")));
                }
                x
            }
            None => 0.1,
        };
        let closed_loop_horizon = match Reader::get(root, "closed_loop_horizon") {
            Some(v) => {
                let x = rd.number(v, "closed_loop_horizon")?;
                if !(x > 0.0 && x.is_finite()) {
                    return Err(rd.err(
                        v.span().start,
                        "closed_loop_horizon",
                        format!("must be a positive number of seconds, found {x}"),
                    ));
                }
                x
            }
            None => 20.0,
        };

        let preset = match Reader::get(root, "preset") {
            None => Preset::Koopcert,
            Some(v) => rd.choice(
                v,
                "preset",
                &[Preset::Koopcert, Preset::Paper].map(|p| (p.name(), p)),
            )?,
        };

        // [network]
        let mut network = preset.network(n);
        let mut origin_span: Option<usize> = None;
        if let Some(tv) = Reader::get(root, "network") {
            let tab = sub_table(&rd, tv, "network")?;
            rd.check_keys(tab, &NETWORK_KEYS, "network")?;
            for (k, v) in tab.iter() {
                let field = format!("network.{}", k.get_ref());
                match k.get_ref().as_ref() {
                    "lifted_dim" => network.lifted_dim = rd.positive_usize(v, &field)?,
                    "encoder_hidden" => network.encoder_hidden = rd.widths(v, &field)?,
                    "encoder_zero_bias" => network.encoder_zero_bias = rd.boolean(v, &field)?,
                    "input_affine" => network.input_affine = rd.boolean(v, &field)?,
                    "decoder_hidden" => network.decoder_hidden = rd.widths(v, &field)?,
                    "clf" => {
                        network.clf_kind = rd.choice(
                            v,
                            &field,
                            &[ClfKind::Quadratic, ClfKind::Mlp].map(|k| (k.name(), k)),
                        )?
                    }
                    "clf_origin" => {
                        origin_span = Some(v.span().start);
                        network.clf_origin = rd.choice(
                            v,
                            &field,
                            &[ClfOrigin::Free, ClfOrigin::Riccati].map(|o| (o.name(), o)),
                        )?
                    }
                    "clf_hidden" => network.clf_hidden = rd.widths(v, &field)?,
                    "clf_rows" => network.clf_rows = rd.positive_usize(v, &field)?,
                    _ => {
                        let x = rd.number(v, &field)?;
                        if x <= 0.0 {
                            return Err(rd.err(
                                v.span().start,
                                &field,
                                format!("must be > 0, found {x}"),
                            ));
                        }
                        network.clf_gamma = x;
                    }
                }
            }
        }

        if network.clf_kind == ClfKind::Mlp && network.clf_origin == ClfOrigin::Riccati {
            match origin_span {
                // the preset's Riccati origin term is for the quadratic CLF only
                None => network.clf_origin = ClfOrigin::Free,
                Some(at) => {
                    return Err(rd.err(
                        at,
                        "network.clf_origin",
                        "\"riccati\" needs clf = \"quadratic\"".to_string(),
                    ))
                }
            }
        }
        let mut settings_notes = Vec::new();
        if plant.is_none() && network.clf_origin == ClfOrigin::Riccati {
            match origin_span {
                // the preset's Riccati origin term linearises the plant, which is not given
                None => {
                    network.clf_origin = ClfOrigin::Free;
                    settings_notes.push(format!(
                        "clf_origin free, not the {} preset's \"riccati\": the Riccati term needs \
                         the plant's f and g, which this data-only spec does not give",
                        preset.name()
                    ));
                }
                Some(at) => {
                    return Err(rd.err(
                        at,
                        "network.clf_origin",
                        "\"riccati\" needs the plant's f and g (the Riccati equation of its \
                         linearisation at 0), which this data-only spec does not give: use \"free\"",
                    ))
                }
            }
        }

        // [loss]
        let mut loss = preset.loss(n);
        if let Some(tv) = Reader::get(root, "loss") {
            let tab = sub_table(&rd, tv, "loss")?;
            rd.check_keys(tab, &LOSS_KEYS, "loss")?;
            for (k, v) in tab.iter() {
                let field = format!("loss.{}", k.get_ref());
                if k.get_ref() == "dyn_steps" {
                    loss.dyn_steps = rd.positive_usize(v, &field)?;
                    continue;
                }
                if k.get_ref() == "dyn_weight" {
                    loss.dyn_relative =
                        rd.choice(v, &field, &[("uniform", false), ("relative", true)])?;
                    continue;
                }
                let x = rd.number(v, &field)?;
                if x < 0.0 {
                    return Err(rd.err(v.span().start, &field, format!("must be ≥ 0, found {x}")));
                }
                match k.get_ref().as_ref() {
                    "alpha1" => loss.recons = x,
                    "alpha2" => loss.dynamics = x,
                    "alpha3" => loss.lyap = x,
                    "alpha4" => loss.roa = x,
                    "eta" => loss.eta = x,
                    "alpha_pred" => loss.pred = x,
                    "alpha_level" => loss.level = x,
                    _ => loss.gamma4 = x,
                }
            }
        }

        // [training]
        let mut training = preset.training();
        if let Some(tv) = Reader::get(root, "training") {
            let tab = sub_table(&rd, tv, "training")?;
            rd.check_keys(tab, &TRAINING_KEYS, "training")?;
            for (k, v) in tab.iter() {
                let field = format!("training.{}", k.get_ref());
                match k.get_ref().as_ref() {
                    "epochs" => training.epochs = rd.positive_usize(v, &field)?,
                    "batch_size" => training.batch_size = rd.positive_usize(v, &field)?,
                    "trajectories" => training.trajectories = rd.positive_usize(v, &field)?,
                    "horizon" => training.horizon = rd.positive_usize(v, &field)?,
                    "data_seed" => training.data_seed = rd.uint(v, &field)?,
                    "train_seed" => training.train_seed = rd.uint(v, &field)?,
                    key => {
                        let x = rd.number(v, &field)?;
                        let ok = if key == "ridge" { x >= 0.0 } else { x > 0.0 };
                        if !ok {
                            return Err(rd.err(
                                v.span().start,
                                &field,
                                format!("out of range: {x}"),
                            ));
                        }
                        if key == "ridge" {
                            training.ridge = x;
                        } else {
                            training.learning_rate = x;
                        }
                    }
                }
            }
        }

        let mut spec = SystemSpec {
            preset,
            settings_notes,
            name,
            states,
            inputs,
            params,
            plant,
            data,
            t,
            x_lb,
            x_ub,
            x_from_data,
            u_lb,
            u_ub,
            u_bar,
            r,
            closed_loop_horizon,
            network,
            loss,
            training,
            source: src.to_string(),
            origin: origin.to_string(),
            warnings: Vec::new(),
        };
        spec.warnings = checks::check(&spec, &sites, &rd)?;
        Ok(spec)
    }

    /// Read and parse a spec file; the path is the origin in error messages.
    /// The `data` key is resolved against the file's folder and must name a
    /// readable file.
    pub fn from_file(path: &Path) -> Result<SystemSpec, SpecError> {
        let origin = path.display().to_string();
        let src = std::fs::read_to_string(path).map_err(|error| SpecError::Io {
            path: origin.clone(),
            error,
        })?;
        let mut spec = Self::from_toml_str(&src, &origin)?;
        spec.resolve_data(path)?;
        Ok(spec)
    }

    /// Resolve the `data` key against the folder of the spec file at
    /// `spec_path` and check that it names a readable file (an error names
    /// the spec file, the line, the column and the field `data`).
    fn resolve_data(&mut self, spec_path: &Path) -> Result<(), SpecError> {
        let Some(key) = &mut self.data else {
            return Ok(());
        };
        let written = Path::new(&key.written);
        let resolved = if written.is_absolute() {
            written.to_path_buf()
        } else {
            match spec_path.parent() {
                Some(dir) if !dir.as_os_str().is_empty() => dir.join(written),
                _ => written.to_path_buf(),
            }
        };
        let problem = match std::fs::metadata(&resolved) {
            Err(e) => Some(e.to_string()),
            Ok(md) if !md.is_file() => Some("not a regular file".to_string()),
            Ok(_) => std::fs::File::open(&resolved).err().map(|e| e.to_string()),
        };
        if let Some(why) = problem {
            let place = if resolved.as_path() == written {
                String::new()
            } else {
                format!(
                    " (resolved against the spec file's folder: {})",
                    resolved.display()
                )
            };
            return Err(SpecError::Field {
                origin: self.origin.clone(),
                line: key.line,
                column: key.column,
                field: "data".into(),
                message: format!("cannot read the data file '{}'{place}: {why}", key.written),
            });
        }
        key.path = resolved;
        Ok(())
    }

    /// True if the spec gives the plant (f and g).
    pub fn has_plant(&self) -> bool {
        self.plant.is_some()
    }

    /// The plant's f and g as IR, or [`SpecError::NoPlant`] naming `what`
    /// needed it (e.g. `"the closed-loop certificate"`) for a data-only spec.
    pub fn require_plant(&self, what: &str) -> Result<&PlantIr, SpecError> {
        self.plant.as_ref().ok_or_else(|| SpecError::NoPlant {
            origin: self.origin.clone(),
            what: what.to_string(),
        })
    }

    /// Where the training data come from: `cli` (a `--data` file) wins over
    /// the spec's `data` key; without either, data are generated from the
    /// plant. A data-only spec with neither is refused (field `f`, naming
    /// both ways to give the data).
    pub fn data_source(&self, cli: Option<&Path>) -> Result<DataSource, SpecError> {
        if let Some(p) = cli {
            return Ok(DataSource::Cli(p.to_path_buf()));
        }
        if let Some(k) = &self.data {
            return Ok(DataSource::SpecKey(k.path.clone()));
        }
        if self.plant.is_some() {
            return Ok(DataSource::Generate);
        }
        Err(SpecError::Field {
            origin: self.origin.clone(),
            line: 1,
            column: 1,
            field: "f".into(),
            message: "missing, and no data are given: a spec without f and g (a data-only \
                      system) is learned from its logged data, so give them with \
                      `data = \"file.csv\"` in the spec or --data FILE (or write f and g)"
                .into(),
        })
    }

    /// For a spec that leaves out X ([`SystemSpec::x_from_data`]): set X to
    /// the data's range, per state `[min(min_k x_k, 0), max(max_k x_k, 0)]`
    /// (the per-state minimum and maximum over every state of `data`,
    /// enlarged so that 0 ∈ X), and return the warning to print, which
    /// gives the box. A state that is 0 throughout the data gives an empty
    /// side and is refused. Specs that give X are left as they are (`None`).
    pub fn box_from_data(
        &mut self,
        data: &crate::data::Dataset,
    ) -> Result<Option<String>, SpecError> {
        if !self.x_from_data || !self.x_lb.is_empty() {
            return Ok(None);
        }
        let n = self.n();
        let no_box = |message: String| SpecError::Field {
            origin: self.origin.clone(),
            line: 1,
            column: 1,
            field: "x_lb".into(),
            message,
        };
        if data.n != n {
            return Err(no_box(format!(
                "not given, and the data have n = {} states, not {n}: X cannot be taken from them",
                data.n
            )));
        }
        let (lb, ub) = data.state_range().ok_or_else(|| {
            no_box("not given, and the data have no states to take X from".into())
        })?;
        let lb: Vec<f64> = lb.iter().map(|v| v.min(0.0)).collect();
        let ub: Vec<f64> = ub.iter().map(|v| v.max(0.0)).collect();
        if let Some(i) = (0..n).find(|&i| lb[i] >= ub[i]) {
            return Err(no_box(format!(
                "not given, and state '{}' is 0 throughout the data, so its side of X would be \
                 empty: give x_lb and x_ub",
                self.states[i]
            )));
        }
        let shown: Vec<String> = lb
            .iter()
            .zip(&ub)
            .map(|(l, u)| format!("[{l}, {u}]"))
            .collect();
        self.x_lb = lb;
        self.x_ub = ub;
        Ok(Some(format!(
            "{}: warning: x_lb, x_ub not given: X is taken from the data's range (per-state \
             min and max of {} logged states, enlarged to contain 0): X = {}",
            self.origin,
            data.trajectories
                .iter()
                .map(|t| t.states.len())
                .sum::<usize>(),
            shown.join(" × ")
        )))
    }

    /// State dimension n.
    pub fn n(&self) -> usize {
        self.states.len()
    }

    /// Input dimension m.
    pub fn m(&self) -> usize {
        self.inputs.len()
    }

    /// The settings in force, one line per table, for the start of a run
    /// (keys the spec does not give come from [`SystemSpec::preset`]).
    pub fn settings_report(&self) -> String {
        let nw = &self.network;
        let l = &self.loss;
        let t = &self.training;
        format!(
            "settings (preset {}; keys in the spec win):\n  \
             network: N = {}, encoder {:?}{}, decoder {:?}, clf {} {:?} rows {} gamma {}, clf_origin {}, input_affine {}\n  \
             loss: alpha = ({}, {}, {}, {}), alpha_level {}, eta {}, gamma4 {}, dyn_steps {}, dyn_weight {}\n  \
             training: epochs {}, batch {}, lr {}, ridge {}, {} trajectories x {} steps, data_seed {}, train_seed {}",
            self.preset.name(),
            nw.lifted_dim,
            nw.encoder_hidden,
            if nw.encoder_zero_bias { " zero-bias" } else { "" },
            nw.decoder_hidden,
            nw.clf_kind.name(),
            nw.clf_hidden,
            nw.clf_rows,
            nw.clf_gamma,
            nw.clf_origin.name(),
            nw.input_affine,
            l.recons,
            l.dynamics,
            l.lyap,
            l.roa,
            l.level,
            l.eta,
            l.gamma4,
            l.dyn_steps,
            if l.dyn_relative { "relative" } else { "uniform" },
            t.epochs,
            t.batch_size,
            t.learning_rate,
            t.ridge,
            t.trajectories,
            t.horizon,
            t.data_seed,
            t.train_seed,
        ) + &self
            .settings_notes
            .iter()
            .map(|note| format!("\n  note: {note}"))
            .collect::<String>()
    }

    /// What `model.json` records of the system (including the full spec text).
    pub fn summary(&self) -> SystemSummary {
        SystemSummary {
            name: self.name.clone(),
            states: self.states.clone(),
            inputs: self.inputs.clone(),
            t: self.t,
            x_lb: self.x_lb.clone(),
            x_ub: self.x_ub.clone(),
            u_bar: self.u_bar,
            r: self.r,
            spec_toml: self.source.clone(),
        }
    }

    /// `f[i]` printed in infix over the state names (`None`: data-only spec).
    pub fn f_infix(&self) -> Option<Vec<String>> {
        let p = self.plant.as_ref()?;
        Some(p.f.iter().map(|&id| p.graph.to_infix(id)).collect())
    }

    /// `g[i][j]` printed in infix over the state names (`None`: data-only spec).
    pub fn g_infix(&self) -> Option<Vec<Vec<String>>> {
        let p = self.plant.as_ref()?;
        Some(
            p.g.iter()
                .map(|c| c.iter().map(|&id| p.graph.to_infix(id)).collect())
                .collect(),
        )
    }
}

fn sub_table<'t, 'i>(
    rd: &Reader<'_>,
    v: &'t Val<'i>,
    field: &str,
) -> Result<&'t DeTable<'i>, SpecError> {
    match v.get_ref() {
        DeValue::Table(t) => Ok(t),
        other => Err(rd.err(
            v.span().start,
            field,
            format!("expected a table, found {}", other.type_str()),
        )),
    }
}

const BUILTIN_NAMES: [&str; 5] = ["pendulum", "vanderpol", "cartpole", "cartpole_paper", "hcw"];

/// Names of the built-in benchmark systems.
pub fn builtin_names() -> &'static [&'static str] {
    &BUILTIN_NAMES
}

/// The TOML text of a built-in system (embedded from `examples/systems/NAME.toml`).
pub fn builtin_source(name: &str) -> Option<&'static str> {
    Some(match name {
        "pendulum" => include_str!("../../examples/systems/pendulum.toml"),
        "vanderpol" => include_str!("../../examples/systems/vanderpol.toml"),
        "cartpole" => include_str!("../../examples/systems/cartpole.toml"),
        "cartpole_paper" => include_str!("../../examples/systems/cartpole_paper.toml"),
        "hcw" => include_str!("../../examples/systems/hcw.toml"),
        _ => return None,
    })
}

/// A built-in benchmark spec (origin `builtin:NAME`), or `None` for an unknown name.
///
/// # Panics
/// If an embedded spec does not parse (a test checks that all do).
pub fn builtin(name: &str) -> Option<SystemSpec> {
    let src = builtin_source(name)?;
    Some(
        SystemSpec::from_toml_str(src, &format!("builtin:{name}"))
            .unwrap_or_else(|e| panic!("built-in spec '{name}' is invalid: {e}")),
    )
}

/// A built-in system by name, otherwise the spec file at that path.
pub fn load(name_or_path: &str) -> Result<SystemSpec, SpecError> {
    if let Some(s) = builtin(name_or_path) {
        return Ok(s);
    }
    let path = Path::new(name_or_path);
    match std::fs::read_to_string(path) {
        Ok(src) => {
            let mut spec = SystemSpec::from_toml_str(&src, name_or_path)?;
            spec.resolve_data(path)?;
            Ok(spec)
        }
        Err(error) => Err(SpecError::NotFound {
            name: name_or_path.to_string(),
            error,
        }),
    }
}
