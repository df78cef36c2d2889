//! The model file format, `model.json` (`koopcert-model/1`): the file
//! structs (serde), their conversions to and from the in-memory
//! [`symbolic::model::Model`], the format tag [`MODEL_FORMAT`] and the
//! file-level checks ([`validate`]: names, agreement with the recorded spec,
//! shapes; each error names the field).
//!
//! The file structs mirror the in-memory types one for one and carry their
//! names (`Mlp`, `Clf`, `SystemSummary`, ...), so serde's messages (which
//! name the type, e.g. `expected struct Dense`) and the field order of the
//! written JSON are those of the format; no `flatten`, so every serde error
//! keeps its line and column ([`crate::IoError::Json`]).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};
use symbolic::model as ir_model;
use symbolic::names::shown;
use symbolic::nn as ir;
use symbolic::nn::ShapeError;

/// The format tag written into every model file.
pub const MODEL_FORMAT: &str = "koopcert-model/1";

/// Activation of a layer (file form of [`symbolic::nn::Activation`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `tanh`
    Tanh,
    /// identity (linear output)
    Linear,
}

/// A dense layer (file form of [`symbolic::nn::Dense`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dense {
    /// Weights, one row per output.
    pub weight: Vec<Vec<f64>>,
    /// Biases, one per output.
    pub bias: Vec<f64>,
    /// Activation applied to the layer's output.
    pub activation: Activation,
}

/// A multi-layer perceptron (file form of [`symbolic::nn::Mlp`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Mlp {
    /// Layers, input first.
    pub layers: Vec<Dense>,
}

/// The encoder (file form of [`symbolic::nn::Encoder`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Encoder {
    /// The network E (n → N).
    pub net: Mlp,
    /// Per-state input scale `s`.
    pub input_scale: Vec<f64>,
}

/// The CLF (file form of [`symbolic::nn::Clf`]), tagged by `kind`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum Clf {
    /// `V = γ‖z‖² + ‖W(z) z‖²` (with the optional origin term).
    Quadratic {
        /// γ > 0.
        gamma: f64,
        /// Rows of W.
        n_w: usize,
        /// The network N → n_w·N.
        net: Mlp,
        /// The fixed quadratic part at the origin, absent when not used.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        origin: Option<OriginQuadratic>,
    },
    /// `V = N(z) − N(0)`.
    Mlp {
        /// The network N → 1.
        net: Mlp,
    },
}

/// The CLF's origin term (file form of [`symbolic::nn::OriginQuadratic`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OriginQuadratic {
    /// M (rows of length N).
    pub m: Vec<Vec<f64>>,
}

/// The lifted model (file form of [`symbolic::nn::LiftedModel`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LiftedModel {
    /// K_d (N × N).
    pub k_d: Vec<Vec<f64>>,
    /// B_i (m matrices, N × N).
    pub b: Vec<Vec<Vec<f64>>>,
    /// Input-affine columns c_i, absent for the pure bilinear model.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub c: Vec<Vec<f64>>,
    /// Sample time T.
    pub t: f64,
}

/// The system summary (file form of [`symbolic::model::SystemSummary`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SystemSummary {
    /// System name.
    pub name: String,
    /// State names (n).
    pub states: Vec<String>,
    /// Input names (m).
    pub inputs: Vec<String>,
    /// Sample time T.
    pub t: f64,
    /// State box lower corner.
    pub x_lb: Vec<f64>,
    /// State box upper corner.
    pub x_ub: Vec<f64>,
    /// Certified input bound ū.
    pub u_bar: f64,
    /// Radius of the excluded ball around the origin.
    pub r: f64,
    /// The spec file's full text.
    pub spec_toml: String,
}

/// One epoch of training history (file form of [`symbolic::model::EpochRecord`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochRecord {
    /// Epoch number.
    pub epoch: usize,
    /// Loss terms by name.
    pub losses: BTreeMap<String, f64>,
}

/// Contents of `model.json`: the format tag and a [`symbolic::model::Model`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ModelFile {
    /// Format tag, [`MODEL_FORMAT`].
    pub format: String,
    /// The system.
    pub system: SystemSummary,
    /// Encoder Φ.
    pub encoder: Encoder,
    /// Decoder Φ⁻¹ (N → n).
    pub decoder: Mlp,
    /// The CLF V.
    pub clf: Clf,
    /// The lifted model.
    pub lifted: LiftedModel,
    /// Seed used for training.
    pub seed: u64,
    /// Named quality metrics.
    pub metrics: BTreeMap<String, f64>,
    /// Training history.
    pub history: Vec<EpochRecord>,
}

impl From<ir::Activation> for Activation {
    fn from(a: ir::Activation) -> Self {
        match a {
            ir::Activation::Tanh => Activation::Tanh,
            ir::Activation::Linear => Activation::Linear,
        }
    }
}

impl From<Activation> for ir::Activation {
    fn from(a: Activation) -> Self {
        match a {
            Activation::Tanh => ir::Activation::Tanh,
            Activation::Linear => ir::Activation::Linear,
        }
    }
}

impl From<&ir::Mlp> for Mlp {
    fn from(n: &ir::Mlp) -> Self {
        Mlp {
            layers: n
                .layers
                .iter()
                .map(|l| Dense {
                    weight: l.weight.clone(),
                    bias: l.bias.clone(),
                    activation: l.activation.into(),
                })
                .collect(),
        }
    }
}

impl From<Mlp> for ir::Mlp {
    fn from(n: Mlp) -> Self {
        ir::Mlp {
            layers: n
                .layers
                .into_iter()
                .map(|l| ir::Dense {
                    weight: l.weight,
                    bias: l.bias,
                    activation: l.activation.into(),
                })
                .collect(),
        }
    }
}

impl From<&ir::Clf> for Clf {
    fn from(c: &ir::Clf) -> Self {
        match c {
            ir::Clf::Quadratic {
                gamma,
                n_w,
                net,
                origin,
            } => Clf::Quadratic {
                gamma: *gamma,
                n_w: *n_w,
                net: net.into(),
                origin: origin.as_ref().map(|o| OriginQuadratic { m: o.m.clone() }),
            },
            ir::Clf::Mlp { net } => Clf::Mlp { net: net.into() },
        }
    }
}

impl From<Clf> for ir::Clf {
    fn from(c: Clf) -> Self {
        match c {
            Clf::Quadratic {
                gamma,
                n_w,
                net,
                origin,
            } => ir::Clf::Quadratic {
                gamma,
                n_w,
                net: net.into(),
                origin: origin.map(|o| ir::OriginQuadratic { m: o.m }),
            },
            Clf::Mlp { net } => ir::Clf::Mlp { net: net.into() },
        }
    }
}

impl From<&ir_model::Model> for ModelFile {
    fn from(m: &ir_model::Model) -> Self {
        let s = &m.system;
        ModelFile {
            format: MODEL_FORMAT.to_string(),
            system: SystemSummary {
                name: s.name.clone(),
                states: s.states.clone(),
                inputs: s.inputs.clone(),
                t: s.t,
                x_lb: s.x_lb.clone(),
                x_ub: s.x_ub.clone(),
                u_bar: s.u_bar,
                r: s.r,
                spec_toml: s.spec_toml.clone(),
            },
            encoder: Encoder {
                net: (&m.encoder.net).into(),
                input_scale: m.encoder.input_scale.clone(),
            },
            decoder: (&m.decoder).into(),
            clf: (&m.clf).into(),
            lifted: LiftedModel {
                k_d: m.lifted.k_d.clone(),
                b: m.lifted.b.clone(),
                c: m.lifted.c.clone(),
                t: m.lifted.t,
            },
            seed: m.seed,
            metrics: m.metrics.clone(),
            history: m
                .history
                .iter()
                .map(|e| EpochRecord {
                    epoch: e.epoch,
                    losses: e.losses.clone(),
                })
                .collect(),
        }
    }
}

impl ModelFile {
    /// Check the format tag ([`MODEL_FORMAT`]); the error names the field `format`.
    pub fn check_format(&self) -> Result<(), ShapeError> {
        if self.format != MODEL_FORMAT {
            return Err(ShapeError::Mismatch {
                what: "format".into(),
                detail: format!("{}, expected '{MODEL_FORMAT}'", shown(&self.format)),
            });
        }
        Ok(())
    }

    /// The in-memory model, without any check (for a reader that reports a
    /// bad model instead of refusing it, like `verify::check::check_dir`;
    /// everything else goes through [`TryFrom`], which checks).
    pub fn into_model_unchecked(self) -> ir_model::Model {
        let s = self.system;
        ir_model::Model {
            system: ir_model::SystemSummary {
                name: s.name,
                states: s.states,
                inputs: s.inputs,
                t: s.t,
                x_lb: s.x_lb,
                x_ub: s.x_ub,
                u_bar: s.u_bar,
                r: s.r,
                spec_toml: s.spec_toml,
            },
            encoder: ir::Encoder {
                net: self.encoder.net.into(),
                input_scale: self.encoder.input_scale,
            },
            decoder: self.decoder.into(),
            clf: self.clf.into(),
            lifted: ir::LiftedModel {
                k_d: self.lifted.k_d,
                b: self.lifted.b,
                c: self.lifted.c,
                t: self.lifted.t,
            },
            seed: self.seed,
            metrics: self.metrics,
            history: self
                .history
                .into_iter()
                .map(|e| ir_model::EpochRecord {
                    epoch: e.epoch,
                    losses: e.losses,
                })
                .collect(),
        }
    }
}

/// A model file's contents as a model: checks the format tag
/// ([`ModelFile::check_format`]), then [`validate`].
impl TryFrom<ModelFile> for ir_model::Model {
    type Error = ShapeError;

    fn try_from(file: ModelFile) -> Result<Self, ShapeError> {
        file.check_format()?;
        let model = file.into_model_unchecked();
        validate(&model)?;
        Ok(model)
    }
}

/// Validate a model as a model file must be: the names
/// ([`symbolic::model::SystemSummary::validate_names`]), their agreement
/// with the recorded spec ([`check_spec`]) and every shape against n, m and
/// N ([`symbolic::model::Model::validate`]). Errors name the field.
pub fn validate(model: &ir_model::Model) -> Result<(), ShapeError> {
    model.system.validate_names()?;
    check_spec(&model.system)?;
    model.validate()
}

/// The fields of a spec file that [`symbolic::model::SystemSummary`]
/// copies verbatim (the rest of the spec is the spec parser's business, in
/// `frontend::spec`).
#[derive(Deserialize)]
struct SpecHead {
    name: String,
    states: Vec<String>,
    inputs: Vec<String>,
    #[serde(rename = "T")]
    t: f64,
    // a data-only spec may leave X out (then X is the data's range); the
    // bounds, u_bar and x_eq may be numbers or constant expressions over
    // [params], which only the spec parser evaluates
    x_lb: Option<Vec<toml::Value>>,
    x_ub: Option<Vec<toml::Value>>,
    // optional in a spec, with defaults that only the spec parser knows
    u_bar: Option<toml::Value>,
    r: Option<f64>,
    // the operating point: X in the spec is in the plant's coordinates, the
    // summary's X in the deviations from x_eq
    x_eq: Option<Vec<toml::Value>>,
}

/// The entries of a spec's list as numbers, or `None` when one of them is
/// an expression (a string) that only the spec parser can evaluate.
fn spec_numbers(values: &[toml::Value]) -> Option<Vec<f64>> {
    values
        .iter()
        .map(|e| e.as_float().or_else(|| e.as_integer().map(|i| i as f64)))
        .collect()
}

fn mismatch(what: &str, detail: String) -> ShapeError {
    ShapeError::Mismatch {
        what: what.to_string(),
        detail,
    }
}

/// Check that a summary agrees with the spec it records: `name`, `states`,
/// `inputs`, `T`, and `x_lb`, `x_ub` (less the spec's `x_eq` when it has one
/// in numbers; a bound is not compared when it or `x_eq` has expressions),
/// `u_bar` (when a number) and `r` where the spec gives them (a data-only spec may leave X out). An empty `spec_toml` records no
/// spec (synthetic models) and passes. A mismatch names the field
/// (`system.name`, ...).
pub fn check_spec(summary: &ir_model::SystemSummary) -> Result<(), ShapeError> {
    if summary.spec_toml.is_empty() {
        return Ok(());
    }
    let spec: SpecHead = toml::from_str(&summary.spec_toml).map_err(|e| {
        let msg = e.message().lines().next().unwrap_or("").trim().to_string();
        mismatch("system.spec_toml", format!("not a spec: {msg}"))
    })?;
    let differ = |field: &str, ours: String, theirs: String| {
        mismatch(
            &format!("system.{field}"),
            format!("{ours} but system.spec_toml has {theirs}"),
        )
    };
    let list = |v: &[String]| {
        let items: Vec<String> = v.iter().map(|s| shown(s)).collect();
        format!("[{}]", items.join(", "))
    };
    if summary.name != spec.name {
        return Err(differ("name", shown(&summary.name), shown(&spec.name)));
    }
    if summary.states != spec.states {
        return Err(differ("states", list(&summary.states), list(&spec.states)));
    }
    if summary.inputs != spec.inputs {
        return Err(differ("inputs", list(&summary.inputs), list(&spec.inputs)));
    }
    // X shifted by x_eq as the spec parser does; a bound or an x_eq with
    // expressions (over the parameters) only the spec parser can evaluate:
    // that bound is then not compared here
    let x_eq: Option<Option<Vec<f64>>> = spec.x_eq.as_deref().map(spec_numbers);
    let shift = |b: Option<Vec<toml::Value>>| {
        let b = spec_numbers(&b?)?;
        match &x_eq {
            None => Some(b),
            Some(None) => None,
            Some(Some(eq)) => Some(b.iter().zip(eq).map(|(x, e)| x - e).collect()),
        }
    };
    let u_bar = spec
        .u_bar
        .as_ref()
        .and_then(|v| spec_numbers(std::slice::from_ref(v)));
    let numbers = [
        ("t", vec![summary.t], Some(vec![spec.t])),
        ("x_lb", summary.x_lb.clone(), shift(spec.x_lb)),
        ("x_ub", summary.x_ub.clone(), shift(spec.x_ub)),
        ("u_bar", vec![summary.u_bar], u_bar),
        ("r", vec![summary.r], spec.r.map(|v| vec![v])),
    ];
    for (field, ours, theirs) in numbers {
        if let Some(theirs) = theirs {
            if ours != theirs {
                return Err(differ(field, format!("{ours:?}"), format!("{theirs:?}")));
            }
        }
    }
    Ok(())
}
