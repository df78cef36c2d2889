//! The one compiled artifact of a model: every expression that is proved,
//! printed, evaluated or validated, from ONE egg run.
//!
//! [`CompiledArtifact::build`] simplifies the controller (Φ over x; V, a, b
//! over z: [`ControllerIr::build`], one egg run under iteration and node limits
//! only, no wall clock) and then builds everything else from those simplified
//! expressions by composition and differentiation, which rewrite nothing:
//! - the lifted-model conditions `[−V, a, a² − ū² s, a − ū‖b‖]` over x,
//!   with `V, a, b` the crate's `clf_lifted` / `decrease_terms` at `z = lift(x)`,
//!   and their gradients (reverse mode on that DAG);
//! - with a known plant, the closed loop `W, ∇W, k, Ẇ` ([`ClosedLoopIr::compose`]),
//!   with `k` built from the same simplified `a, b` the crate feeds to the
//!   runtime's Sontag / Lin–Sontag; under a plant law from the plant's
//!   `α = ∇ₓW·f`, `β = ∇ₓW·G`, which the crate then prints as well
//!   ([`crate::controller::PlantTerms`], imported from the closed loop's nodes).
//!
//! So the proved conditions are the shipped expressions composed, node for
//! node. [`CompiledArtifact::bytes`] is a canonical serialisation of every
//! graph and root table, and [`CompiledArtifact::sha256`] its hash, which the
//! certificate records and `koopcert check` recomputes.

use std::fmt::Write as _;

use crate::controller::{deterministic_limits, ControllerIr, PlantTerms};
use crate::graph::{Graph, Id};
use crate::hash::sha256_hex;
use crate::model::Model;
use crate::nn::ShapeError;
use crate::op::Definedness;
use crate::plant::{lifted_decrease, ClosedLoopIr, ControlLaw, PlantIr, PlantMismatch};

/// Format tag at the start of [`CompiledArtifact::bytes`]. `/2`: the op
/// vocabulary has `Sign` (the derivative of `abs`, which `/1` wrote as
/// `a / |a|`), so the gradients of `a − ū|b|` (one input) and of any `|·|`
/// in a plant are spelt differently and every artifact hash changed.
pub const ARTIFACT_FORMAT: &str = "koopcert-artifact/2";

/// Why an artifact could not be built.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactError {
    /// The model's shapes do not fit.
    #[error("model: {0}")]
    Shape(#[from] ShapeError),
    /// The plant does not fit the model.
    #[error("{0}")]
    Plant(#[from] PlantMismatch),
    /// A plant law was asked for without a plant.
    #[error("the law '{0}' uses the plant's f and g, which this build was not given")]
    PlantLawWithoutPlant(&'static str),
}

/// The lifted-model conditions over the states, built from the simplified controller.
#[derive(Clone, Debug)]
pub struct ConditionIr {
    /// Graph over the states (the model's state names).
    pub graph: Graph,
    /// The state variables.
    pub x: Vec<Id>,
    /// `z = lift(x)`.
    pub z: Vec<Id>,
    /// `V(z)`, `a(z)` and the `b_i(z)` at `z = lift(x)`.
    pub v: Id,
    /// `a(lift(x))`.
    pub a: Id,
    /// `b_i(lift(x))`.
    pub b: Vec<Id>,
    /// `[−V, a, a² − ū² s, a − ū‖b‖]`, each proved `< 0` (see `verify::conditions`).
    pub roots: [Id; 4],
    /// `grads[k][i] = ∂ roots[k] / ∂ x_i`.
    pub grads: Vec<Vec<Id>>,
}

/// One model's compiled artifact (see the module docs).
#[derive(Clone, Debug)]
pub struct CompiledArtifact {
    /// What the crate prints and the in-tool controller evaluates.
    pub controller: ControllerIr,
    /// What the lifted-model prover proves.
    pub conditions: ConditionIr,
    /// What the closed-loop search proves (when the plant is known).
    pub closed_loop: Option<ClosedLoopIr>,
    bytes: Vec<u8>,
    sha256: String,
}

/// Compose `V, a, b` of the controller with its lifting on a fresh graph over
/// the states: `(graph, x, [V, a], b)` at `z = lift(x)` (an import, no rewriting).
fn compose_lifted(model: &Model, c: &ControllerIr) -> (Graph, Vec<Id>, Vec<Id>, [Id; 2], Vec<Id>) {
    let mut g = Graph::with_vars(&model.system.states);
    let x = g.vars();
    let z = g.import(&c.phi_graph, &c.phi, &x);
    let mut roots = vec![c.v, c.a];
    roots.extend(&c.b);
    let t = g.import(&c.terms_graph, &roots, &z);
    (g, x, z, [t[0], t[1]], t[2..].to_vec())
}

impl CompiledArtifact {
    /// Build the artifact of a model (and, with `plant`, of its closed loop
    /// under `law`): one egg run, then composition and differentiation.
    pub fn build(
        model: &Model,
        plant: Option<&PlantIr>,
        law: ControlLaw,
    ) -> Result<Self, ArtifactError> {
        if law.on_plant() && plant.is_none() {
            return Err(ArtifactError::PlantLawWithoutPlant(law.name()));
        }
        if let Some(p) = plant {
            ClosedLoopIr::check_dimensions(
                model.system.states.len(),
                model.system.inputs.len(),
                p,
            )?;
        }
        let controller = ControllerIr::build(model, &deterministic_limits())?;
        let u_bar = model.system.u_bar;

        let (mut g, x, z, [v, a], b) = compose_lifted(model, &controller);
        let neg_v = g.neg(v);
        let [sq, norm] = lifted_decrease(&mut g, a, &b, u_bar);
        let roots = [neg_v, a, sq, norm];
        let grads: Vec<Vec<Id>> = roots.iter().map(|&r| g.grad(r, &x)).collect();
        // the gradients are differentiated from the composed, already
        // simplified expressions and not simplified again: one egg run per
        // build (measured on the pendulum fixture: the same boxes, leaves and
        // ROA, prover time within noise, the closed-loop search 15 % faster
        // for the shorter build)
        let conditions = ConditionIr {
            graph: g,
            x,
            z,
            v,
            a,
            b,
            roots,
            grads,
        };

        let closed_loop = plant.map(|p| {
            let (g, x, _, wa, b) = compose_lifted(model, &controller);
            ClosedLoopIr::compose(g, x, wa, &b, p, law, u_bar)
        });
        let mut controller = controller;
        if law.on_plant() {
            // the crate's law inputs are the closed loop's α, β node for node
            // (an import into a graph of their own, which rewrites nothing)
            if let Some(cl) = &closed_loop {
                let names: Vec<String> = (0..cl.x.len()).map(|i| format!("x{i}")).collect();
                let mut pg = Graph::with_vars(&names);
                let xv = pg.vars();
                let mut r = vec![cl.alpha];
                r.extend(&cl.beta);
                let t = pg.import(&cl.graph, &r, &xv);
                controller.plant_terms = Some(PlantTerms {
                    graph: pg,
                    alpha: t[0],
                    beta: t[1..].to_vec(),
                });
            }
        }

        let mut art = CompiledArtifact {
            controller,
            conditions,
            closed_loop,
            bytes: Vec::new(),
            sha256: String::new(),
        };
        art.bytes = art.serialise(u_bar).into_bytes();
        art.sha256 = sha256_hex(&art.bytes);
        Ok(art)
    }

    /// The canonical bytes: every graph (variable names, then one line per
    /// node: op, children) and its root table, in a fixed order.
    pub fn bytes(&self) -> &[u8] {
        &self.bytes
    }

    /// SHA-256 of [`CompiledArtifact::bytes`], 64 lowercase hex digits.
    pub fn sha256(&self) -> &str {
        &self.sha256
    }

    fn serialise(&self, u_bar: f64) -> String {
        let c = &self.controller;
        let mut s = String::new();
        let _ = writeln!(s, "{ARTIFACT_FORMAT}");
        let _ = writeln!(s, "u_bar {:016x}", u_bar.to_bits());
        let _ = writeln!(s, "t {:016x}", c.t.to_bits());
        let _ = writeln!(s, "states {}", c.states.len());
        let _ = writeln!(s, "inputs {}", c.inputs.len());
        let mut terms = vec![("V", c.v), ("a", c.a)];
        let b_names: Vec<String> = (0..c.b.len()).map(|i| format!("b{i}")).collect();
        terms.extend(b_names.iter().map(String::as_str).zip(c.b.iter().copied()));
        let phi_names: Vec<String> = (0..c.phi.len()).map(|i| format!("phi{i}")).collect();
        let phi: Vec<(&str, Id)> = phi_names
            .iter()
            .map(String::as_str)
            .zip(c.phi.iter().copied())
            .collect();
        graph_section(&mut s, "controller.phi", &c.phi_graph, &phi);
        graph_section(&mut s, "controller.terms", &c.terms_graph, &terms);
        if let Some(p) = &c.plant_terms {
            let mut roots = vec![("alpha".to_string(), p.alpha)];
            roots.extend(
                p.beta
                    .iter()
                    .enumerate()
                    .map(|(i, &id)| (format!("beta{i}"), id)),
            );
            let roots: Vec<(&str, Id)> = roots.iter().map(|(n, i)| (n.as_str(), *i)).collect();
            graph_section(&mut s, "controller.plant", &p.graph, &roots);
        }

        let k = &self.conditions;
        let mut roots: Vec<(String, Id)> = ["-V", "a", "a^2-ubar^2*s", "a-ubar*|b|"]
            .iter()
            .map(|n| n.to_string())
            .zip(k.roots)
            .collect();
        for (r, gr) in k.grads.iter().enumerate() {
            for (i, &id) in gr.iter().enumerate() {
                roots.push((format!("d{r}/dx{i}"), id));
            }
        }
        let roots: Vec<(&str, Id)> = roots.iter().map(|(n, i)| (n.as_str(), *i)).collect();
        graph_section(&mut s, "conditions", &k.graph, &roots);

        match &self.closed_loop {
            None => {
                let _ = writeln!(s, "closed_loop none");
            }
            Some(cl) => {
                let _ = writeln!(s, "closed_loop {}", cl.law.name());
                let mut roots: Vec<(String, Id)> = crate::plant::CL_NAMES
                    .iter()
                    .map(|n| n.to_string())
                    .zip(cl.roots)
                    .collect();
                for (i, &id) in cl.grad_w.iter().enumerate() {
                    roots.push((format!("dW/dx{i}"), id));
                }
                for (f, form) in cl.control.iter().enumerate() {
                    for (i, &id) in form.iter().enumerate() {
                        roots.push((format!("k{f}_{i}"), id));
                    }
                }
                // the plant's domain conditions (none for most plants, whose
                // artifact text is then unchanged)
                for (i, &(id, d)) in cl.domain.iter().enumerate() {
                    let need = match d {
                        Definedness::Everywhere => "any",
                        Definedness::NonZero(_) => "nonzero",
                        Definedness::NonNegative(_) => "nonneg",
                        Definedness::Positive(_) => "pos",
                    };
                    roots.push((format!("domain{i}_{need}"), id));
                }
                let roots: Vec<(&str, Id)> = roots.iter().map(|(n, i)| (n.as_str(), *i)).collect();
                graph_section(&mut s, "closed_loop", &cl.graph, &roots);
            }
        }
        s
    }
}

/// One graph in the canonical text: variable names (escaped with `{:?}`),
/// every node in id order (children first), then the named roots.
fn graph_section(s: &mut String, name: &str, g: &Graph, roots: &[(&str, Id)]) {
    let _ = writeln!(s, "graph {name} vars {} nodes {}", g.num_vars(), g.len());
    for v in g.var_names() {
        let _ = writeln!(s, "var {v:?}");
    }
    for (i, n) in g.nodes().iter().enumerate() {
        // `{:?}` of an op spells constants by their bits: exact and stable
        let ar = n.op.arity();
        let args: Vec<String> = n.args[..ar].iter().map(|a| a.index().to_string()).collect();
        let _ = writeln!(s, "{i} {:?} {}", n.op, args.join(" "));
    }
    for (rn, id) in roots {
        let _ = writeln!(s, "root {rn} {}", id.index());
    }
}
