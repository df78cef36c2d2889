//! The CLF conditions as IR over the state x (docs/method.md "Verification region").
//!
//! For every `x ∈ R = X \ {‖x‖ < r}`, with `z = Φ(x)`:
//! 1. positivity `V(z) > 0`, written as the condition `−V(Φ(x)) < 0`;
//! 2. decrease `a − ū‖b‖₂ < 0`, proved as the disjunction
//!    `a < 0  ∨  a² − ū²·s < 0  ∨  a − ū‖b‖₂ < 0` with `s = Σ_i b_i²`
//!    (on each box one disjunct suffices; the first two are docs/method.md's form,
//!    the third is the condition itself, whose interval and mean-value
//!    enclosures are first order where `b ≠ 0`).
//!
//! Every condition is a root `f` of one graph over `x_0..x_{n-1}` and is
//! proved in the form `f < 0`. `a` and `b_i` come from the symbolic layer's
//! JVP ([`symbolic::nn::ClfTerms`]), composed with Φ by [`Graph::import`].
//! `ū²` is the IR product `ū·ū` of two exact constants (never a rounded f64),
//! so the proved formula is exactly the stated one over the reals.

use symbolic::artifact::CompiledArtifact;
use symbolic::model::Model;
use symbolic::nn::ClfTerms;
use symbolic::plant::ControlLaw;
use symbolic::simplify::SimplifyReport;
use symbolic::{Graph, Id, Interval, Tape};

use crate::affine::AffineTape;

/// Index of the positivity condition `−V < 0`.
pub const POS: usize = 0;
/// Index of the first decrease disjunct `a < 0`.
pub const DEC_A: usize = 1;
/// Index of the second decrease disjunct `a² − ū² s < 0`.
pub const DEC_SQ: usize = 2;
/// Index of the third decrease disjunct `a − ū‖b‖₂ < 0` itself (`‖b‖ = |b_1|` for one input,
/// `sqrt(s)` otherwise): first order near the origin, so its enclosures are much
/// tighter than those of the squared form.
pub const DEC_NORM: usize = 3;
/// Number of condition roots.
pub const NUM_CONDITIONS: usize = 4;
/// Names of the condition roots, by index.
pub const CONDITION_NAMES: [&str; NUM_CONDITIONS] = ["-V", "a", "a^2-ubar^2*s", "a-ubar*|b|"];

/// The verification region `R = X \ {‖x‖ < r}`.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Region {
    /// Lower corner of X.
    pub x_lb: Vec<f64>,
    /// Upper corner of X.
    pub x_ub: Vec<f64>,
    /// Radius of the excluded open ball around the origin.
    pub r: f64,
}

impl Region {
    /// The region recorded in a model file.
    pub fn from_model(m: &Model) -> Self {
        Region {
            x_lb: m.system.x_lb.clone(),
            x_ub: m.system.x_ub.clone(),
            r: m.system.r,
        }
    }

    /// The least width each side of a box may be split down to, for a
    /// minimum width `min_width` stated on X's widest side: side i gets
    /// `min_width · w_i / w_max` (w_i the width of X's side i), so a state
    /// whose range is small is resolved as finely, relative to its range, as
    /// the widest. The same as `min_width` on every side when X's sides are
    /// equal. Why: in absolute units a state spanning 0.09 (an insulin action
    /// in 1/min) beside one spanning 180 (glucose in mg/dL) stopped being
    /// split at an eighth of its range (session 26).
    pub fn min_widths(&self, min_width: f64) -> Vec<f64> {
        let w: Vec<f64> = self
            .x_lb
            .iter()
            .zip(&self.x_ub)
            .map(|(l, h)| h - l)
            .collect();
        let w_max = w.iter().copied().fold(0.0, f64::max);
        w.iter()
            .map(|wi| {
                if w_max > 0.0 {
                    min_width * (wi / w_max)
                } else {
                    min_width
                }
            })
            .collect()
    }

    /// Whether some side of `b` is at least its minimum width
    /// ([`Region::min_widths`] of `min_width`), so the box may still be split.
    pub fn splittable(b: &[Interval], min_widths: &[f64]) -> bool {
        b.iter().zip(min_widths).any(|(iv, m)| iv.hi - iv.lo >= *m)
    }

    /// The state box X as intervals.
    pub fn root_box(&self) -> Vec<Interval> {
        self.x_lb
            .iter()
            .zip(&self.x_ub)
            .map(|(&l, &h)| Interval::new(l, h))
            .collect()
    }

    /// Sound test that the whole box lies inside the open ball `‖x‖ < r`
    /// (an upper bound of `‖x‖²` over the box, rounded up, is below `r²` rounded down).
    pub fn box_inside_ball(&self, b: &[Interval]) -> bool {
        let mut sup = Interval::point(0.0);
        for &bi in b {
            let a = bi.abs();
            sup = sup + a * a;
        }
        let r = Interval::point(self.r);
        sup.hi < (r * r).lo
    }

    /// Sound test that the closed box may meet the closed ball `‖x‖ ≤ r`: false only when a
    /// lower bound of `min ‖x‖²` over the box, rounded down, exceeds `r²` rounded up.
    pub fn box_meets_ball(&self, b: &[Interval]) -> bool {
        let mut lo = Interval::point(0.0);
        for &bi in b {
            let m = if bi.lo > 0.0 {
                bi.lo
            } else if bi.hi < 0.0 {
                -bi.hi
            } else {
                0.0
            };
            let p = Interval::point(m);
            lo = lo + p * p;
        }
        let r = Interval::point(self.r);
        lo.lo <= (r * r).hi
    }

    /// The faces of box `b` that lie on ∂X: `(dimension, value, face box)`
    /// with side `d` of the face fixed at the value.
    pub fn boundary_faces(&self, b: &[Interval]) -> Vec<(usize, f64, Vec<Interval>)> {
        let mut out = Vec::new();
        for d in 0..b.len() {
            for (on, v) in [
                (b[d].lo == self.x_lb[d], self.x_lb[d]),
                (b[d].hi == self.x_ub[d], self.x_ub[d]),
            ] {
                if on {
                    let mut face = b.to_vec();
                    face[d] = Interval::point(v);
                    out.push((d, v, face));
                }
            }
        }
        out
    }

    /// Sound test that the point lies in R: `‖x‖² ≥ r²` (lower bound vs upper bound)
    /// and `x ∈ X`.
    pub fn point_in_region(&self, x: &[f64]) -> bool {
        let inside_x = x
            .iter()
            .zip(self.x_lb.iter().zip(&self.x_ub))
            .all(|(v, (l, h))| l <= v && v <= h);
        let mut sq = Interval::point(0.0);
        for &v in x {
            let p = Interval::point(v);
            sq = sq + p * p;
        }
        let r = Interval::point(self.r);
        inside_x && sq.lo >= (r * r).hi
    }
}

/// The raw (unsimplified) condition expressions of a model.
#[derive(Clone, Debug)]
pub struct RawConditions {
    /// Graph over the state variables (names from the model).
    pub graph: Graph,
    /// The state variables.
    pub x: Vec<Id>,
    /// `z = Φ(x)`.
    pub z: Vec<Id>,
    /// `V(Φ(x))`.
    pub v: Id,
    /// `a(Φ(x))`.
    pub a: Id,
    /// `b_i(Φ(x))`.
    pub b: Vec<Id>,
    /// The condition roots `[−V, a, a² − ū² s, a − ū‖b‖]` (each to be proved `< 0`).
    pub roots: [Id; NUM_CONDITIONS],
}

/// Build the conditions of `model` as IR (no simplification).
pub fn build_raw(model: &Model) -> RawConditions {
    let mut g = Graph::with_vars(&model.system.states);
    let x = g.vars();
    let z = model.encoder.build(&mut g, &x);
    let terms = ClfTerms::build(&model.clf, &model.lifted);
    let mut roots = vec![terms.v, terms.a];
    roots.extend_from_slice(&terms.b);
    let imported = g.import(&terms.graph, &roots, &z);
    let (v, a, b) = (imported[0], imported[1], imported[2..].to_vec());
    let neg_v = g.neg(v);
    let [sq, norm] = symbolic::plant::lifted_decrease(&mut g, a, &b, model.system.u_bar);
    RawConditions {
        graph: g,
        x,
        z,
        v,
        a,
        b,
        roots: [neg_v, a, sq, norm],
    }
}

/// The conditions ready for the prover: values and gradients, compiled.
#[derive(Clone, Debug)]
pub struct Conditions {
    /// State dimension n.
    pub n: usize,
    /// The (simplified) graph holding the roots and their gradients.
    pub graph: Graph,
    /// Condition roots `[−V, a, a² − ū² s, a − ū‖b‖]` in `graph`.
    pub roots: Vec<Id>,
    /// `grads[k][i] = ∂ roots[k] / ∂ x_i` in `graph`.
    pub grads: Vec<Vec<Id>>,
    /// Tape of the condition roots.
    pub value_tape: Tape,
    /// Tape of the `NUM_CONDITIONS · n` gradient entries, condition-major.
    pub grad_tape: Tape,
    /// Affine-arithmetic evaluator of the condition roots.
    pub affine_tape: AffineTape,
    /// The artifact's one egg run (node counts of the conditions), if simplification ran.
    pub simplify_reports: Vec<SimplifyReport>,
    /// DAG size of the raw condition roots.
    pub raw_nodes: usize,
}

impl Conditions {
    /// Build from a model. With `simplify_first`, the conditions of the
    /// model's compiled artifact ([`CompiledArtifact`]: one egg run on the
    /// controller, the conditions composed of the simplified expressions the
    /// crate prints, gradients by differentiation of that DAG); without, the
    /// raw conditions ([`build_raw`]). A model whose shapes do not fit gets
    /// the raw conditions (sound either way).
    pub fn build(model: &Model, simplify_first: bool) -> Self {
        if simplify_first {
            if let Ok(art) = CompiledArtifact::build(model, None, ControlLaw::Sontag) {
                return Self::from_artifact(model, &art);
            }
        }
        let raw = build_raw(model);
        let n = raw.x.len();
        let raw_nodes = raw.graph.count_nodes(&raw.roots);
        let mut graph = raw.graph;
        let x = graph.vars();
        let roots = raw.roots.to_vec();
        let grads: Vec<Vec<Id>> = roots.iter().map(|&r| graph.grad(r, &x)).collect();
        Self::compile(n, graph, roots, grads, Vec::new(), raw_nodes)
    }

    /// The conditions of a compiled artifact (what the certificate's
    /// `artifact_sha256` names), compiled for the prover.
    pub fn from_artifact(model: &Model, art: &CompiledArtifact) -> Self {
        let raw = build_raw(model);
        let raw_nodes = raw.graph.count_nodes(&raw.roots);
        let c = &art.conditions;
        let report = SimplifyReport {
            nodes_before: raw_nodes,
            nodes_after: c.graph.count_nodes(&c.roots),
            ..art.controller.report.clone()
        };
        Self::compile(
            c.x.len(),
            c.graph.clone(),
            c.roots.to_vec(),
            c.grads.clone(),
            vec![report],
            raw_nodes,
        )
    }

    fn compile(
        n: usize,
        graph: Graph,
        roots: Vec<Id>,
        grads: Vec<Vec<Id>>,
        simplify_reports: Vec<SimplifyReport>,
        raw_nodes: usize,
    ) -> Self {
        let value_tape = Tape::new(&graph, &roots);
        let flat: Vec<Id> = grads.iter().flatten().copied().collect();
        let grad_tape = Tape::new(&graph, &flat);
        let affine_tape = AffineTape::new(&graph, &roots, n);
        Conditions {
            n,
            graph,
            roots,
            grads,
            value_tape,
            grad_tape,
            affine_tape,
            simplify_reports,
            raw_nodes,
        }
    }

    /// f64 values of the condition roots at `x`.
    pub fn values(&self, x: &[f64]) -> [f64; NUM_CONDITIONS] {
        let v = self.value_tape.eval(x);
        [v[0], v[1], v[2], v[3]]
    }
}

/// Which conditions fail at a point, judged from the root values
/// `[−V, a, a² − ū² s, a − ū‖b‖]`: positivity fails if `−V ≥ 0`, decrease
/// fails if no disjunct is negative. NaN counts as failing.
pub fn failing(vals: &[f64; NUM_CONDITIONS]) -> (bool, bool) {
    let pos_fails = !(vals[POS] < 0.0);
    let dec_fails = !(vals[DEC_A] < 0.0) && !(vals[DEC_SQ] < 0.0) && !(vals[DEC_NORM] < 0.0);
    (pos_fails, dec_fails)
}
