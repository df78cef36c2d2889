//! Network weights (plain data) and the builders that turn trained
//! weights into IR: the encoder Φ, the CLF V, and the decrease terms
//! `a = ∇V·A z`, `b_i = ∇V·Q_i z` of the lifted bilinear model.
//!
//! Conventions (docs/method.md): `Φ(x) = E(s ⊙ x) − E(0)` with `s` a per-state
//! scale (never a shift, so Φ(0) = 0); in the IR, `E(0)` is the same network
//! applied to constant-zero inputs, so Φ(0) = 0 holds exactly over the reals.
//! `V = zᵀ(γI + W(z)ᵀW(z))z = γ‖z‖² + ‖W(z) z‖²` (quadratic, default), with
//! an optional origin term (`V = γ‖z‖² + ‖M z‖² + ‖(W(z) − W(0)) z‖²`, see
//! [`OriginQuadratic`]), or `V = N(z) − N(0)` (mlp). `A = (K_d − I)/T`, `Q_i = B_i/T`.

use crate::graph::{Graph, Id};
use crate::names::NameError;

/// Activation of a layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// `tanh`
    Tanh,
    /// identity (linear output)
    Linear,
}

/// A dense layer `y = act(W x + b)`; `weight[o][i]`.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Weights, one row per output.
    pub weight: Vec<Vec<f64>>,
    /// Biases, one per output.
    pub bias: Vec<f64>,
    /// Activation applied to the layer's output.
    pub activation: Activation,
}

/// A multi-layer perceptron.
#[derive(Clone, Debug, PartialEq)]
pub struct Mlp {
    /// Layers, input first.
    pub layers: Vec<Dense>,
}

/// Shape errors found when validating weights.
#[derive(Clone, Debug, thiserror::Error, PartialEq)]
pub enum ShapeError {
    /// A layer's shape does not match its neighbour or the declared size.
    #[error("{what}: {detail}")]
    Mismatch {
        /// Which part of the model.
        what: String,
        /// What is wrong.
        detail: String,
    },
    /// A system, state or input name breaks the rules of [`crate::names`].
    #[error("{field}: {rule}")]
    Name {
        /// The field, e.g. `system.states[1]`.
        field: String,
        /// Which rule (not an error `source`: the message already holds it,
        /// and a source would be printed twice by the CLI's error chain).
        rule: NameError,
    },
}

/// A [`ShapeError::Mismatch`] for the field `what`.
pub(crate) fn mismatch(what: &str, detail: String) -> ShapeError {
    ShapeError::Mismatch {
        what: what.to_string(),
        detail,
    }
}

impl Mlp {
    /// Input dimension (0 for an empty network).
    pub fn input_dim(&self) -> usize {
        self.layers
            .first()
            .and_then(|l| l.weight.first())
            .map_or(0, Vec::len)
    }

    /// Output dimension.
    pub fn output_dim(&self) -> usize {
        self.layers.last().map_or(0, |l| l.bias.len())
    }

    /// Check that consecutive layers fit, that every value is finite, and the in/out sizes.
    pub fn validate(&self, what: &str, input: usize, output: usize) -> Result<(), ShapeError> {
        if self.layers.is_empty() {
            return Err(mismatch(what, "no layers".into()));
        }
        let mut prev = input;
        for (k, l) in self.layers.iter().enumerate() {
            if l.weight.len() != l.bias.len() {
                return Err(mismatch(
                    what,
                    format!(
                        "layer {k}: {} weight rows but {} biases",
                        l.weight.len(),
                        l.bias.len()
                    ),
                ));
            }
            for (r, row) in l.weight.iter().enumerate() {
                if row.len() != prev {
                    return Err(mismatch(
                        what,
                        format!("layer {k} row {r}: {} inputs, expected {prev}", row.len()),
                    ));
                }
                if row.iter().any(|v| !v.is_finite()) {
                    return Err(mismatch(
                        what,
                        format!("layer {k} row {r}: non-finite weight"),
                    ));
                }
            }
            if l.bias.iter().any(|v| !v.is_finite()) {
                return Err(mismatch(what, format!("layer {k}: non-finite bias")));
            }
            prev = l.bias.len();
        }
        if prev != output {
            return Err(mismatch(
                what,
                format!("output size {prev}, expected {output}"),
            ));
        }
        Ok(())
    }

    /// Build the network's outputs as IR over `inputs`.
    pub fn build(&self, g: &mut Graph, inputs: &[Id]) -> Vec<Id> {
        let mut h: Vec<Id> = inputs.to_vec();
        for l in &self.layers {
            let mut next = Vec::with_capacity(l.bias.len());
            for (row, &b) in l.weight.iter().zip(&l.bias) {
                let mut terms: Vec<Id> = row
                    .iter()
                    .zip(&h)
                    .map(|(&w, &x)| {
                        let wc = g.constant(w);
                        g.mul(wc, x)
                    })
                    .collect();
                terms.push(g.constant(b));
                let pre = g.sum(&terms);
                next.push(match l.activation {
                    Activation::Tanh => g.tanh(pre),
                    Activation::Linear => pre,
                });
            }
            h = next;
        }
        h
    }

    /// Evaluate in f64 (reference implementation, used by tests and the learner's checks).
    pub fn eval(&self, x: &[f64]) -> Vec<f64> {
        let mut h = x.to_vec();
        for l in &self.layers {
            h = l
                .weight
                .iter()
                .zip(&l.bias)
                .map(|(row, &b)| {
                    let pre = row.iter().zip(&h).map(|(w, v)| w * v).sum::<f64>() + b;
                    match l.activation {
                        Activation::Tanh => pre.tanh(),
                        Activation::Linear => pre,
                    }
                })
                .collect();
        }
        h
    }
}

/// The encoder `Φ(x) = E(s ⊙ x) − E(0)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Encoder {
    /// The network E (n → N).
    pub net: Mlp,
    /// Per-state input scale `s` (positive; a scale, never a shift).
    pub input_scale: Vec<f64>,
}

impl Encoder {
    /// Lifted dimension N.
    pub fn lifted_dim(&self) -> usize {
        self.net.output_dim()
    }

    /// Build `z = Φ(x)` as IR.
    pub fn build(&self, g: &mut Graph, x: &[Id]) -> Vec<Id> {
        let scaled: Vec<Id> = x
            .iter()
            .zip(&self.input_scale)
            .map(|(&xi, &s)| {
                let sc = g.constant(s);
                g.mul(sc, xi)
            })
            .collect();
        let e_x = self.net.build(g, &scaled);
        let zeros: Vec<Id> = x.iter().map(|_| g.constant(0.0)).collect();
        let e_0 = self.net.build(g, &zeros);
        e_x.iter().zip(&e_0).map(|(&a, &b)| g.sub(a, b)).collect()
    }

    /// Evaluate Φ(x) in f64.
    pub fn eval(&self, x: &[f64]) -> Vec<f64> {
        let scaled: Vec<f64> = x
            .iter()
            .zip(&self.input_scale)
            .map(|(a, s)| a * s)
            .collect();
        let e_x = self.net.eval(&scaled);
        let e_0 = self.net.eval(&vec![0.0; x.len()]);
        e_x.iter().zip(&e_0).map(|(a, b)| a - b).collect()
    }
}

/// The control Lyapunov function candidate.
#[derive(Clone, Debug, PartialEq)]
pub enum Clf {
    /// `V = γ‖z‖² + ‖W(z) z‖²`, `W(z)` the `n_w × N` output (row-major) of `net`.
    Quadratic {
        /// γ > 0.
        gamma: f64,
        /// Rows of W.
        n_w: usize,
        /// The network N → n_w·N.
        net: Mlp,
        /// When present, V's quadratic part at the origin is fixed:
        /// `V = γ‖z‖² + ‖M z‖² + ‖(W(z) − W(0)) z‖²`.
        origin: Option<OriginQuadratic>,
    },
    /// `V = N(z) − N(0)`, a tanh MLP with biases and scalar output.
    Mlp {
        /// The network N → 1.
        net: Mlp,
    },
}

/// The fixed quadratic part of a quadratic CLF at the origin.
///
/// Why: with `W(z) − W(0)` in place of `W(z)` the learned term is
/// `O(‖z‖⁴)`, so near 0 the CLF is exactly `zᵀ(γI + MᵀM)z`. The learner takes
/// `γI + MᵀM` from the Riccati equation of the plant's linearisation carried
/// through `Φ′(0)` (docs/method.md "CLF at the origin"), which makes V a CLF
/// near the origin before training starts. Positivity stays by construction (γ > 0).
#[derive(Clone, Debug, PartialEq)]
pub struct OriginQuadratic {
    /// M (rows of length N).
    pub m: Vec<Vec<f64>>,
}

impl OriginQuadratic {
    /// `‖M z‖²` in f64.
    pub fn eval(&self, z: &[f64]) -> f64 {
        self.jvp(z, &[]).0
    }

    /// `‖M z‖²` and `2 (M z)·(M t)` for each tangent `t`, in f64.
    pub fn jvp(&self, z: &[f64], tangents: &[Vec<f64>]) -> (f64, Vec<f64>) {
        let mz = mat_vec(&self.m, z);
        let v = mz.iter().map(|a| a * a).sum();
        let d = tangents
            .iter()
            .map(|t| {
                let mt = mat_vec(&self.m, t);
                2.0 * mz.iter().zip(&mt).map(|(a, b)| a * b).sum::<f64>()
            })
            .collect();
        (v, d)
    }
}

impl Clf {
    /// The CLF with its learned term switched off: for a quadratic CLF with a
    /// fixed origin term, the last layer of `net` set to zero, so that
    /// `W(z) − W(0) = 0` and `V = γ‖z‖² + ‖M z‖²` (the Riccati quadratic
    /// carried through Φ′(0)); `None` for the other CLFs, which have no such
    /// part to fall back on.
    pub fn origin_term_only(&self) -> Option<Clf> {
        self.with_learned_term_scaled(0.0)
    }

    /// The CLF with the last layer of its learned term's network multiplied
    /// by `s` (weights and bias; `s = 0` gives exactly
    /// [`Clf::origin_term_only`], `s = 1` the CLF itself): for `0 ≤ s ≤ 1` a
    /// path from the Riccati quadratic through Φ to the trained V. Every
    /// point on it is positive definite with the same quadratic at the
    /// origin, so each is a CLF candidate of its own; `None` where
    /// [`Clf::origin_term_only`] is.
    pub fn with_learned_term_scaled(&self, s: f64) -> Option<Clf> {
        // `w * 0.0` is −0.0 for negative w: zero is written as +0.0 so that
        // the learned-term-off model keeps its bytes
        let scale = |v: &mut f64| *v = if s == 0.0 { 0.0 } else { *v * s };
        match self {
            Clf::Quadratic {
                gamma,
                n_w,
                net,
                origin: Some(origin),
            } => {
                let mut net = net.clone();
                let last = net.layers.last_mut()?;
                last.weight.iter_mut().flatten().for_each(scale);
                last.bias.iter_mut().for_each(scale);
                Some(Clf::Quadratic {
                    gamma: *gamma,
                    n_w: *n_w,
                    net,
                    origin: Some(origin.clone()),
                })
            }
            Clf::Quadratic { origin: None, .. } | Clf::Mlp { .. } => None,
        }
    }

    /// Build V over `z` as IR.
    pub fn build(&self, g: &mut Graph, z: &[Id]) -> Id {
        match self {
            Clf::Quadratic {
                gamma,
                n_w,
                net,
                origin,
            } => {
                let nz = z.len();
                let mut w = net.build(g, z);
                let sq: Vec<Id> = z.iter().map(|&zi| g.mul(zi, zi)).collect();
                let zz = g.sum(&sq);
                let gc = g.constant(*gamma);
                let mut terms = vec![g.mul(gc, zz)];
                if let Some(o) = origin {
                    let zeros: Vec<Id> = z.iter().map(|_| g.constant(0.0)).collect();
                    let w0 = net.build(g, &zeros);
                    w = w.iter().zip(&w0).map(|(&a, &b)| g.sub(a, b)).collect();
                    for mz in mat_vec_ir(g, &o.m, z) {
                        terms.push(g.mul(mz, mz));
                    }
                }
                for r in 0..*n_w {
                    let row = &w[r * nz..(r + 1) * nz];
                    let wz = g.dot(row, z);
                    terms.push(g.mul(wz, wz));
                }
                g.sum(&terms)
            }
            Clf::Mlp { net } => {
                let n_z = net.build(g, z)[0];
                let zeros: Vec<Id> = z.iter().map(|_| g.constant(0.0)).collect();
                let n_0 = net.build(g, &zeros)[0];
                g.sub(n_z, n_0)
            }
        }
    }

    /// Evaluate V(z) in f64.
    pub fn eval(&self, z: &[f64]) -> f64 {
        match self {
            Clf::Quadratic {
                gamma,
                n_w,
                net,
                origin,
            } => {
                let nz = z.len();
                let mut w = net.eval(z);
                let mut v = gamma * z.iter().map(|a| a * a).sum::<f64>();
                if let Some(o) = origin {
                    let w0 = net.eval(&vec![0.0; nz]);
                    w.iter_mut().zip(&w0).for_each(|(a, b)| *a -= b);
                    v += o.eval(z);
                }
                for r in 0..*n_w {
                    let wz: f64 = w[r * nz..(r + 1) * nz]
                        .iter()
                        .zip(z)
                        .map(|(a, b)| a * b)
                        .sum();
                    v += wz * wz;
                }
                v
            }
            Clf::Mlp { net } => net.eval(z)[0] - net.eval(&vec![0.0; z.len()])[0],
        }
    }
}

/// The lifted model with sample time T: docs/method.md's bilinear form
/// `z⁺ = K_d z + Σ_i B_i z u_i`, or, when the input-affine columns `c_i` are
/// present, `z⁺ = K_d z + Σ_i (B_i z + c_i) u_i`.
///
/// Why the optional `c_i`: with Φ(0) = 0 the bilinear term `B_i z u_i`
/// vanishes at the origin, so a plant whose input acts additively there
/// (`g(0) ≠ 0`, e.g. the pendulum) cannot be represented near the origin; the
/// column `c_i` is the lifted image of that direct input action (see
/// `docs/design-notes.md`). An empty `c` is the pure bilinear model.
#[derive(Clone, Debug, PartialEq)]
pub struct LiftedModel {
    /// K_d (N × N).
    pub k_d: Vec<Vec<f64>>,
    /// B_i (m matrices, N × N).
    pub b: Vec<Vec<Vec<f64>>>,
    /// Input-affine columns c_i (m vectors of N), or empty for the pure
    /// bilinear model.
    pub c: Vec<Vec<f64>>,
    /// Sample time T.
    pub t: f64,
}

impl LiftedModel {
    /// Continuous-time generator `A = (K_d − I)/T` (f64; these values define the certified model).
    pub fn a_matrix(&self) -> Vec<Vec<f64>> {
        self.k_d
            .iter()
            .enumerate()
            .map(|(i, row)| {
                row.iter()
                    .enumerate()
                    .map(|(j, &k)| (k - if i == j { 1.0 } else { 0.0 }) / self.t)
                    .collect()
            })
            .collect()
    }

    /// `Q_i = B_i / T`.
    pub fn q_matrices(&self) -> Vec<Vec<Vec<f64>>> {
        self.b
            .iter()
            .map(|bi| {
                bi.iter()
                    .map(|row| row.iter().map(|v| v / self.t).collect())
                    .collect()
            })
            .collect()
    }

    /// `q_i = c_i / T` (m vectors of N; zeros for the pure bilinear model).
    pub fn q_offsets(&self) -> Vec<Vec<f64>> {
        let nz = self.k_d.len();
        (0..self.b.len())
            .map(|i| match self.c.get(i) {
                Some(ci) => ci.iter().map(|v| v / self.t).collect(),
                None => vec![0.0; nz],
            })
            .collect()
    }

    /// Whether the model has input-affine columns `c_i`.
    pub fn is_input_affine(&self) -> bool {
        !self.c.is_empty()
    }

    /// One discrete step `K_d z + Σ_i (B_i z + c_i) u_i`.
    pub fn step(&self, z: &[f64], u: &[f64]) -> Vec<f64> {
        let mut out = mat_vec(&self.k_d, z);
        for (i, (bi, &ui)) in self.b.iter().zip(u).enumerate() {
            for (o, v) in out.iter_mut().zip(mat_vec(bi, z)) {
                *o += ui * v;
            }
            if let Some(ci) = self.c.get(i) {
                for (o, v) in out.iter_mut().zip(ci) {
                    *o += ui * v;
                }
            }
        }
        out
    }
}

/// `M v` for a row-major matrix.
pub fn mat_vec(m: &[Vec<f64>], v: &[f64]) -> Vec<f64> {
    m.iter()
        .map(|row| row.iter().zip(v).map(|(a, b)| a * b).sum())
        .collect()
}

/// `M z` as IR with `M`'s entries as constants (zero entries are skipped).
pub fn mat_vec_ir(g: &mut Graph, m: &[Vec<f64>], z: &[Id]) -> Vec<Id> {
    m.iter()
        .map(|row| {
            let terms: Vec<Id> = row
                .iter()
                .zip(z)
                .filter(|(w, _)| **w != 0.0)
                .map(|(&w, &zi)| {
                    let c = g.constant(w);
                    g.mul(c, zi)
                })
                .collect();
            g.sum(&terms)
        })
        .collect()
}

/// The CLF and its decrease terms, as IR over the lifted variables z.
#[derive(Clone, Debug)]
pub struct ClfTerms {
    /// The graph; variables are `z0..z{N-1}`.
    pub graph: Graph,
    /// The lifted variables.
    pub z: Vec<Id>,
    /// V(z).
    pub v: Id,
    /// `a(z) = ∇V(z)·A z` (by JVP).
    pub a: Id,
    /// `b_i(z) = ∇V(z)·(Q_i z + q_i)` (by JVP; `q_i = c_i/T`, zero for the
    /// pure bilinear model).
    pub b: Vec<Id>,
}

impl ClfTerms {
    /// Build V, a, b over fresh lifted variables `z0..z{N-1}`.
    pub fn build(clf: &Clf, lifted: &LiftedModel) -> Self {
        let n = lifted.k_d.len();
        let names: Vec<String> = (0..n).map(|i| format!("z{i}")).collect();
        let mut g = Graph::with_vars(&names);
        let z = g.vars();
        let v = clf.build(&mut g, &z);
        let az = mat_vec_ir(&mut g, &lifted.a_matrix(), &z);
        let a = g.jvp(&[v], &z, &az)[0];
        let offsets = lifted.q_offsets();
        let b = lifted
            .q_matrices()
            .iter()
            .zip(&offsets)
            .map(|(q, q0)| {
                let mut qz = mat_vec_ir(&mut g, q, &z);
                if lifted.is_input_affine() {
                    // Q_i z + q_i, skipping zero entries as mat_vec_ir does
                    for (e, &w) in qz.iter_mut().zip(q0) {
                        if w != 0.0 {
                            let c = g.constant(w);
                            *e = g.add(*e, c);
                        }
                    }
                }
                g.jvp(&[v], &z, &qz)[0]
            })
            .collect();
        ClfTerms {
            graph: g,
            z,
            v,
            a,
            b,
        }
    }
}
