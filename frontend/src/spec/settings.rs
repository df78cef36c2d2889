//! The learner's settings: network sizes, loss weights, training, the
//! presets that fill what a spec does not give, and the `[network]`,
//! `[loss]` and `[training]` tables that override them.

use toml::de::DeTable;

use super::reader::{sub_table, Reader};
use super::SpecError;

/// Network sizes and kinds (docs/method.md "Networks").
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkSettings {
    /// Lifted dimension N.
    pub lifted_dim: usize,
    /// Hidden layer widths of the encoder E (paper: `[6]` or `[32, 32]`).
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
    /// How the Riccati origin term's weights are chosen (`network.riccati_weights`).
    pub riccati_weights: RiccatiWeights,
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
            riccati_weights: RiccatiWeights::Bryson,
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

/// The weights `Q` of the Riccati origin term (`R = I/ū²` always).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RiccatiWeights {
    /// Chosen from `Q = diag(10^k)` by the region the quadratic covers on
    /// states sampled in X (`frontend::learn::riccati::choose_weights`).
    Sampled,
    /// Bryson's `Q = I` on the scaled states.
    Bryson,
}

impl RiccatiWeights {
    /// The spelling used in spec files.
    pub fn name(self) -> &'static str {
        match self {
            RiccatiWeights::Sampled => "sampled",
            RiccatiWeights::Bryson => "bryson",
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
                    riccati_weights: RiccatiWeights::Sampled,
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
                // with more than 2 states the level term made every trained
                // round worse (docs/defaults.md, "When L_level costs ROA")
                level: if n <= 2 { 0.01 } else { 0.0 },
                plant: 0.0,
                clf_on_plant: None,
                dyn_relative: false,
                lyap_in_level: None,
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
    /// Weight of the plant-agreement loss `L_plant` (`alpha_plant`, default
    /// 0 = off; needs the plant's f and g): the squared mismatch between the
    /// lifted model's `a, b_i` and the plant's `∇V·J_Φ f̃, ∇V·J_Φ g̃_i` on the
    /// Lyapunov points, relative to the plant's own size.
    pub plant: f64,
    /// Where L_lyap takes the CLF's decrease terms (`clf_decrease`):
    /// `Some(true)` = `"plant"`, the plant's `∇V·J_Φ f̃, ∇V·J_Φ g̃_i` (what a
    /// plant law applies Sontag's formula to); `Some(false)` = `"model"`, the
    /// lifted model's `a, b_i` (the paper's); `None` = not given: the plant's
    /// when the run deploys a plant law (the default with f and g), else the model's.
    pub clf_on_plant: Option<bool>,
    /// `"relative"` weighting of L_dyn and EDMD (`dyn_weight`): pair k gets
    /// `w_k ∝ 1/(‖x̃_k‖² + δ²)` (x̃ the scaled state, δ the excluded radius
    /// r in scaled units), so the one-step error counts relative to the
    /// state's size; `false` = uniform (the paper's).
    pub dyn_relative: bool,
    /// `lyap_region`: `Some(true)` = `"level"`, L_lyap counts only the
    /// points where V is at most its least value on the ∂X points of
    /// L_level, the only states a closed-loop level set can contain;
    /// `Some(false)` = `"all"`, every point; `None` = not given: `"level"`
    /// when L_lyap takes the plant's decrease terms (the closed-loop
    /// certificate is the target), else `"all"`.
    pub lyap_in_level: Option<bool>,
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
            plant: 0.0,
            clf_on_plant: None,
            dyn_relative: false,
            lyap_in_level: None,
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

const NETWORK_KEYS: [&str; 11] = [
    "lifted_dim",
    "encoder_hidden",
    "encoder_zero_bias",
    "decoder_hidden",
    "clf",
    "clf_hidden",
    "clf_rows",
    "clf_gamma",
    "clf_origin",
    "riccati_weights",
    "input_affine",
];
const LOSS_KEYS: [&str; 13] = [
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
    "alpha_plant",
    "clf_decrease",
    "lyap_region",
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

/// `[network]` over the preset's networks; also the notes on settings that
/// differ from the preset for a reason (a data-only spec has no Riccati term).
pub(super) fn read_network(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    preset: Preset,
    n: usize,
    has_plant: bool,
) -> Result<(NetworkSettings, Vec<String>), SpecError> {
    let mut network = preset.network(n);
    let mut origin_span: Option<usize> = None;
    if let Some(tv) = Reader::get(root, "network") {
        let tab = sub_table(rd, tv, "network")?;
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
                "riccati_weights" => {
                    network.riccati_weights = rd.choice(
                        v,
                        &field,
                        &[RiccatiWeights::Sampled, RiccatiWeights::Bryson].map(|w| (w.name(), w)),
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
    if !has_plant && network.clf_origin == ClfOrigin::Riccati {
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
    Ok((network, settings_notes))
}

/// `[loss]` over the preset's weights.
pub(super) fn read_loss(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    preset: Preset,
    n: usize,
    has_plant: bool,
) -> Result<LossWeights, SpecError> {
    let mut loss = preset.loss(n);
    if let Some(tv) = Reader::get(root, "loss") {
        let tab = sub_table(rd, tv, "loss")?;
        rd.check_keys(tab, &LOSS_KEYS, "loss")?;
        for (k, v) in tab.iter() {
            let field = format!("loss.{}", k.get_ref());
            if k.get_ref() == "dyn_steps" {
                loss.dyn_steps = rd.positive_usize(v, &field)?;
                continue;
            }
            if k.get_ref() == "clf_decrease" {
                let on_plant = rd.choice(v, &field, &[("model", false), ("plant", true)])?;
                if on_plant && !has_plant {
                    return Err(rd.err(
                        v.span().start,
                        &field,
                        "\"plant\" takes the CLF's decrease from the plant's f and g, which \
                         this data-only spec does not give: use \"model\"",
                    ));
                }
                loss.clf_on_plant = Some(on_plant);
                continue;
            }
            if k.get_ref() == "lyap_region" {
                loss.lyap_in_level =
                    Some(rd.choice(v, &field, &[("all", false), ("level", true)])?);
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
                "alpha_plant" => {
                    if x > 0.0 && !has_plant {
                        return Err(rd.err(
                            v.span().start,
                            &field,
                            "L_plant compares the lifted model with the plant's f and g, \
                             which this data-only spec does not give (set alpha_plant = 0)",
                        ));
                    }
                    loss.plant = x;
                }
                _ => loss.gamma4 = x,
            }
        }
    }
    Ok(loss)
}

/// `[training]` over the preset's training settings.
pub(super) fn read_training(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    preset: Preset,
) -> Result<TrainingSettings, SpecError> {
    let mut training = preset.training();
    if let Some(tv) = Reader::get(root, "training") {
        let tab = sub_table(rd, tv, "training")?;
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
                        return Err(rd.err(v.span().start, &field, format!("out of range: {x}")));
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
    Ok(training)
}
