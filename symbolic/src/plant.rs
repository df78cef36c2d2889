//! The true plant and the deployed feedback law as IR, and the closed-loop
//! expressions built from them.
//!
//! * [`PlantIr`]: `ẋ = f(x) + Σ_i g_i(x) u_i` over the states (built by the
//!   spec parser; this crate only holds it).
//! * [`ControlLaw`]: Sontag's universal formula or Lin–Sontag's bounded one,
//!   written as IR in the two algebraic forms of the runtime helpers
//!   (`runtime::sontag`, `runtime::lin_sontag`): the *stable* form that the
//!   runtime uses for `a ≤ 0` and the *direct* form it uses for `a > 0`.
//! * [`ClosedLoopIr`]: `W = V∘Φ`, `∇ₓW`, the controller `k(x)` and
//!   `Ẇ = ∇ₓW · (f + G k)` in both forms, plus the lifted-model decrease terms.
//!
//! Why two forms: over the reals both equal the runtime's gain wherever they
//! are defined (the stable form `s/((r − a)d)` wherever `r ≠ a`, which
//! includes the runtime's `s = 0, a < 0 → u = 0` case; the direct form
//! `(a + r)/(s d)` wherever `s ≠ 0`, because `(r − a)(r + a) = s²`). Each
//! form has a region where its interval enclosure is tight (stable for
//! `a < 0`, direct for `a > 0`), so a box is proved with whichever form gives
//! a finite enclosure below zero; a finite enclosure of a division implies its
//! denominator has no zero on the box, i.e. the form is defined and equals
//! the deployed law there.

use serde::{Deserialize, Serialize};

use crate::graph::{Graph, Id};
use crate::model::Model;
use crate::nn::ClfTerms;
use crate::op::Definedness;

/// The operating point a plant's equations are written around, in the
/// plant's own coordinates (a spec's `x_eq`, `u_eq`): the tool's states and
/// inputs are the deviations `x − x_eq`, `u − u_eq` from it.
#[derive(Clone, Debug, PartialEq)]
pub struct OperatingPoint {
    /// The equilibrium state x_eq (one per state).
    pub x_eq: Vec<f64>,
    /// The input that holds it, u_eq (one per input).
    pub u_eq: Vec<f64>,
}

/// The plant `ẋ = f(x) + Σ_i g_i(x) u_i` as IR over the states.
#[derive(Clone, Debug)]
pub struct PlantIr {
    /// Graph whose variables are the states `x_0..x_{n-1}`.
    pub graph: Graph,
    /// `f(x)`, n nodes.
    pub f: Vec<Id>,
    /// `g[i]` is the column `g_i(x)` (n nodes) multiplying input i.
    pub g: Vec<Vec<Id>>,
}

/// The linearisation of a plant at the origin, `ẋ ≈ A x + B u`.
#[derive(Clone, Debug, PartialEq)]
pub struct Linearisation {
    /// `A = ∂f/∂x (0)`, n × n (row i is ∇f_i).
    pub a: Vec<Vec<f64>>,
    /// `B = G(0)`, n × m (column i is g_i(0)).
    pub b: Vec<Vec<f64>>,
}

impl PlantIr {
    /// The argument of every `sqrt` and `log` reachable from f and g (in
    /// node order, each once), with its condition: where these hold, the
    /// plant is defined.
    pub fn domain_conditions(&self) -> Vec<(Id, Definedness)> {
        let mut roots = self.f.clone();
        for col in &self.g {
            roots.extend_from_slice(col);
        }
        let mut out: Vec<(Id, Definedness)> = Vec::new();
        for id in self.graph.reachable(&roots) {
            let node = self.graph.node(id);
            let d = node.op.definedness();
            if let Definedness::NonNegative(k) | Definedness::Positive(k) = d {
                let arg = node.args[k];
                if !out.contains(&(arg, d)) {
                    out.push((arg, d));
                }
            }
        }
        out
    }

    /// `∂f/∂x` and `G` at x = 0, by DAG differentiation (exact up to f64
    /// rounding of the evaluation; no finite differences).
    pub fn linearisation(&self) -> Linearisation {
        let mut g = self.graph.clone();
        let n = self.f.len();
        let vars: Vec<Id> = (0..n as u32).map(|i| g.var(i)).collect();
        let mut roots = Vec::with_capacity(n * n + n * self.g.len());
        for &fi in &self.f {
            roots.extend(g.grad(fi, &vars));
        }
        for col in &self.g {
            roots.extend_from_slice(col);
        }
        let tape = crate::tape::Tape::new(&g, &roots);
        let vals = tape.eval(&vec![0.0; g.num_vars().max(n)]);
        let a = (0..n).map(|i| vals[i * n..(i + 1) * n].to_vec()).collect();
        let m = self.g.len();
        let b = (0..n)
            .map(|row| (0..m).map(|i| vals[n * n + i * n + row]).collect())
            .collect();
        Linearisation { a, b }
    }
}

/// The deployed feedback law `u = k(a, b)`: a formula (Sontag's or
/// Lin–Sontag's) and where its inputs `a, b` come from.
///
/// * The lifted-model laws (`sontag`, `lin-sontag`, the paper's controller):
///   `a = ∇V·A z`, `b_i = ∇V·(Q_i z + q_i)` at `z = Φ(x)`, the decrease that
///   the learned bilinear model predicts.
/// * The plant laws (`plant-sontag`, `plant-lin-sontag`, only when f and g
///   are known): `a = ∇ₓW·f(x)`, `b_i = ∇ₓW·g_i(x)` with `W = V∘Φ`, the
///   true Lie derivatives of the learned CLF. Then `Ẇ = a + b·k(a, b)` exactly,
///   so the formula's own property gives the decrease: `Ẇ < 0` wherever
///   `a < ū‖b‖₂` (Lin–Sontag; also where `a < 0`) or wherever `a < 0` or
///   `b ≠ 0` (Sontag). The closed-loop condition becomes "W is a CLF of the
///   plant with inputs within ū", independent of the lifted model's error
///   (docs/closed-loop.md, "The plant laws").
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Hash)]
pub enum ControlLaw {
    /// Sontag's universal formula (unbounded) on the lifted model's a, b.
    #[serde(rename = "sontag")]
    Sontag,
    /// Lin–Sontag's bounded formula on the lifted model's a, b: `‖u‖₂ < ū`
    /// where `a < ū‖b‖₂`, then projected onto the ball `‖u‖₂ ≤ ū`.
    #[serde(rename = "lin-sontag")]
    LinSontag,
    /// Sontag's universal formula on the plant's `∇ₓW·f`, `∇ₓW·G`.
    #[serde(rename = "plant-sontag")]
    PlantSontag,
    /// Lin–Sontag's bounded formula on the plant's `∇ₓW·f`, `∇ₓW·G`.
    #[serde(rename = "plant-lin-sontag")]
    PlantLinSontag,
}

impl ControlLaw {
    /// Every law, in the order the CLI lists them.
    pub const ALL: [ControlLaw; 4] = [
        ControlLaw::PlantLinSontag,
        ControlLaw::LinSontag,
        ControlLaw::PlantSontag,
        ControlLaw::Sontag,
    ];

    /// The name used in certificates and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            ControlLaw::Sontag => "sontag",
            ControlLaw::LinSontag => "lin-sontag",
            ControlLaw::PlantSontag => "plant-sontag",
            ControlLaw::PlantLinSontag => "plant-lin-sontag",
        }
    }

    /// The law from its name.
    pub fn from_name(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|l| l.name() == s)
    }

    /// The names of every law, comma-separated (for error messages).
    pub fn names() -> String {
        Self::ALL.map(ControlLaw::name).join(", ")
    }

    /// The law in words.
    pub fn describe(self) -> &'static str {
        match self {
            ControlLaw::Sontag => "Sontag's universal formula (unbounded) on the lifted model",
            ControlLaw::LinSontag => "Lin–Sontag's bounded formula (‖u‖₂ < ū) on the lifted model",
            ControlLaw::PlantSontag => {
                "Sontag's universal formula (unbounded) on the plant's ∇W·f, ∇W·G"
            }
            ControlLaw::PlantLinSontag => {
                "Lin–Sontag's bounded formula (‖u‖₂ < ū) on the plant's ∇W·f, ∇W·G"
            }
        }
    }

    /// The bounded formula (Lin–Sontag): the runtime projects its output
    /// onto `‖u‖₂ ≤ ū`.
    pub fn bounded(self) -> bool {
        match self {
            ControlLaw::Sontag | ControlLaw::PlantSontag => false,
            ControlLaw::LinSontag | ControlLaw::PlantLinSontag => true,
        }
    }

    /// Whether the law's `a, b` are the plant's Lie derivatives of W (it then
    /// needs f and g, and the decrease disjuncts imply `Ẇ < 0`).
    pub fn on_plant(self) -> bool {
        match self {
            ControlLaw::Sontag | ControlLaw::LinSontag => false,
            ControlLaw::PlantSontag | ControlLaw::PlantLinSontag => true,
        }
    }

    /// The same formula on the plant (`true`) or on the lifted model.
    pub fn with_plant(self, on_plant: bool) -> Self {
        match (self.bounded(), on_plant) {
            (false, false) => ControlLaw::Sontag,
            (true, false) => ControlLaw::LinSontag,
            (false, true) => ControlLaw::PlantSontag,
            (true, true) => ControlLaw::PlantLinSontag,
        }
    }

    /// Whether a box needs one of the decrease disjuncts `a < 0`,
    /// `a² − ū² s < 0`, `a − ū‖b‖₂ < 0` (of the law's a, b) besides `Ẇ < 0`:
    /// the runtime projects Lin–Sontag's output onto `‖u‖ ≤ ū`, and the
    /// projection is the identity exactly where `a ≤ ū‖b‖₂`.
    pub fn needs_lifted_decrease(self) -> bool {
        self.bounded()
    }

    /// Whether one decrease disjunct alone proves `Ẇ < 0` (the plant laws,
    /// where `Ẇ = a + b·k(a, b)` exactly: Lin–Sontag gives `Ẇ < 0` wherever
    /// `a < ū‖b‖₂`, Sontag wherever `a < 0` or `b ≠ 0`, and each disjunct
    /// implies both; docs/closed-loop.md).
    pub fn decrease_implies_wdot(self) -> bool {
        self.on_plant()
    }

    /// The inputs `u_i` in the stable and the direct form (see the module
    /// docs), as IR over `a` and `b` with the certified bound `u_bar`.
    pub fn build_forms(self, g: &mut Graph, a: Id, b: &[Id], u_bar: f64) -> [Vec<Id>; 2] {
        let ub = g.constant(u_bar);
        // the runtime's β: b itself for Sontag, ū b for Lin–Sontag
        let beta: Vec<Id> = if self.bounded() {
            b.iter().map(|&bi| g.mul(ub, bi)).collect()
        } else {
            b.to_vec()
        };
        let sq: Vec<Id> = beta.iter().map(|&x| g.mul(x, x)).collect();
        let s = g.sum(&sq);
        let a2 = g.mul(a, a);
        let s2 = g.mul(s, s);
        let rr = g.add(a2, s2);
        let r = g.sqrt(rr);
        let r_minus_a = g.sub(r, a);
        let a_plus_r = g.add(a, r);
        let (den_stable, den_direct) = if self.bounded() {
            let one = g.constant(1.0);
            let one_s = g.add(one, s);
            let sq1 = g.sqrt(one_s);
            let d = g.add(one, sq1);
            (g.mul(r_minus_a, d), g.mul(s, d))
        } else {
            (r_minus_a, s)
        };
        let k_stable = g.div(s, den_stable);
        let k_direct = g.div(a_plus_r, den_direct);
        let scale: Vec<Id> = if self.bounded() {
            beta.iter().map(|&x| g.mul(ub, x)).collect()
        } else {
            b.to_vec()
        };
        let mut forms = [Vec::new(), Vec::new()];
        for (form, k) in forms.iter_mut().zip([k_stable, k_direct]) {
            for &sc in &scale {
                let p = g.mul(sc, k);
                form.push(g.neg(p));
            }
        }
        forms
    }
}

/// The lifted decrease disjuncts `[a² − ū² s, a − ū‖b‖₂]` (`s = Σ b_i²`;
/// `‖b‖ = |b_1|` for one input, `sqrt(s)` otherwise), shared by the
/// lifted-model conditions and the closed-loop ones. `ū²` is the IR product
/// of two exact constants, never a rounded f64.
pub fn lifted_decrease(g: &mut Graph, a: Id, b: &[Id], u_bar: f64) -> [Id; 2] {
    let a2 = g.mul(a, a);
    let bb: Vec<Id> = b.iter().map(|&bi| g.mul(bi, bi)).collect();
    let s = g.sum(&bb);
    let ub = g.constant(u_bar);
    let ub2 = g.mul(ub, ub);
    let us = g.mul(ub2, s);
    let sq = g.sub(a2, us);
    let norm_b = if b.len() == 1 { g.abs(b[0]) } else { g.sqrt(s) };
    let un = g.mul(ub, norm_b);
    [sq, g.sub(a, un)]
}

/// Index of `W = V(Φ(x))` among [`ClosedLoopIr::roots`].
pub const CL_W: usize = 0;
/// Index of `−W` (positivity, proved `< 0`).
pub const CL_NEG_W: usize = 1;
/// Index of `Ẇ` with the controller in the stable form (proved `< 0`).
pub const CL_WDOT_STABLE: usize = 2;
/// Index of `Ẇ` with the controller in the direct form (proved `< 0`).
pub const CL_WDOT_DIRECT: usize = 3;
/// Index of the law's `a` (the disjunct `a < 0`): the lifted model's `a`,
/// or the plant's `∇ₓW·f` under a plant law. Likewise for the next two.
pub const CL_LIFT_A: usize = 4;
/// Index of the lifted `a² − ū² s` (the disjunct `a² − ū² s < 0`).
pub const CL_LIFT_SQ: usize = 5;
/// Index of the lifted `a − ū‖b‖₂` (the disjunct `a − ū‖b‖ < 0`).
pub const CL_LIFT_NORM: usize = 6;
/// Number of closed-loop roots.
pub const CL_NUM: usize = 7;
/// Names of the closed-loop roots, by index.
pub const CL_NAMES: [&str; CL_NUM] = [
    "W",
    "-W",
    "Wdot(stable form)",
    "Wdot(direct form)",
    "a",
    "a^2-ubar^2*s",
    "a-ubar*|b|",
];

/// The closed-loop expressions of a model on a plant, over the states.
#[derive(Clone, Debug)]
pub struct ClosedLoopIr {
    /// Graph over the states.
    pub graph: Graph,
    /// The state variables.
    pub x: Vec<Id>,
    /// `∂W/∂x_j`.
    pub grad_w: Vec<Id>,
    /// The plant's `α = ∇ₓW·f` (the law's `a` under a plant law).
    pub alpha: Id,
    /// The plant's `β_i = ∇ₓW·g_i` (the law's `b` under a plant law).
    pub beta: Vec<Id>,
    /// The controller `k(x)` in the stable and the direct form.
    pub control: [Vec<Id>; 2],
    /// The roots, indexed by the `CL_*` constants.
    pub roots: [Id; CL_NUM],
    /// The law's `b` (the lifted model's `b_i`, or the plant's `β_i` under
    /// a plant law): what `‖b‖` in [`CL_LIFT_NORM`] is the norm of.
    pub law_b: Vec<Id>,
    /// The input bound ū of the decrease disjuncts.
    pub u_bar: f64,
    /// The deployed law.
    pub law: ControlLaw,
    /// The plant's domain conditions: the argument of every `sqrt` and `log`
    /// in f and g, with what it needs. Their interval extensions enclose the
    /// defined part of a box only (`sqrt [−1, 4] = [0, 2]`), so a box is
    /// proved decreasing only where these hold on all of it. Division needs
    /// no entry: its enclosure over a denominator that may be 0 is the whole
    /// line, which proves nothing.
    pub domain: Vec<(Id, Definedness)>,
}

/// Why a model and a plant do not fit together.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum PlantMismatch {
    /// Different state or input counts.
    #[error(
        "the plant has {plant_n} states and {plant_m} inputs, the model {model_n} and {model_m}"
    )]
    Dimensions {
        /// Plant states.
        plant_n: usize,
        /// Plant inputs.
        plant_m: usize,
        /// Model states.
        model_n: usize,
        /// Model inputs.
        model_m: usize,
    },
}

impl ClosedLoopIr {
    /// Build `W`, `∇W`, `k` and `Ẇ` (no simplification: this is the raw form
    /// the prover and the independent checker both evaluate).
    pub fn build(model: &Model, plant: &PlantIr, law: ControlLaw) -> Result<Self, PlantMismatch> {
        Self::check_dimensions(model.system.states.len(), model.system.inputs.len(), plant)?;
        let mut g = Graph::with_vars(&model.system.states);
        let x = g.vars();
        let z = model.encoder.build(&mut g, &x);
        let terms = ClfTerms::build(&model.clf, &model.lifted);
        let mut tr = vec![terms.v, terms.a];
        tr.extend_from_slice(&terms.b);
        let imp = g.import(&terms.graph, &tr, &z);
        let (w, a, b) = (imp[0], imp[1], imp[2..].to_vec());
        Ok(Self::compose(
            g,
            x,
            [w, a],
            &b,
            plant,
            law,
            model.system.u_bar,
        ))
    }

    /// Check that the plant has the model's `n` states and `m` inputs.
    pub fn check_dimensions(n: usize, m: usize, plant: &PlantIr) -> Result<(), PlantMismatch> {
        if plant.f.len() != n || plant.g.len() != m || plant.g.iter().any(|c| c.len() != n) {
            return Err(PlantMismatch::Dimensions {
                plant_n: plant.f.len(),
                plant_m: plant.g.len(),
                model_n: n,
                model_m: m,
            });
        }
        Ok(())
    }

    /// Build `∇W`, `k` and `Ẇ` on `g` (over the states `x`) from given
    /// `[W, a]` and `b`: the raw ones ([`ClosedLoopIr::build`]) or the
    /// simplified ones the controller crate prints (`crate::artifact`).
    /// Rewrites nothing. The plant's dimensions must fit (checked by the callers).
    pub fn compose(
        mut g: Graph,
        x: Vec<Id>,
        [w, a]: [Id; 2],
        b: &[Id],
        plant: &PlantIr,
        law: ControlLaw,
        u_bar: f64,
    ) -> Self {
        let n = x.len();
        let grad_w = g.grad(w, &x);

        let mut pr: Vec<Id> = plant.f.clone();
        for col in &plant.g {
            pr.extend_from_slice(col);
        }
        let pimp = g.import(&plant.graph, &pr, &x);
        let domain = plant.domain_conditions();
        let args: Vec<Id> = domain.iter().map(|&(a, _)| a).collect();
        let domain: Vec<(Id, Definedness)> = g
            .import(&plant.graph, &args, &x)
            .into_iter()
            .zip(domain.iter().map(|&(_, d)| d))
            .collect();
        let f = pimp[..n].to_vec();
        let cols: Vec<Vec<Id>> = pimp[n..].chunks(n.max(1)).map(<[Id]>::to_vec).collect();
        // α = ∇W·f, β_i = ∇W·g_i
        let alpha = g.dot(&grad_w, &f);
        let beta: Vec<Id> = cols.iter().map(|c| g.dot(&grad_w, c)).collect();
        // the law's inputs: the lifted model's a, b, or the plant's α, β
        let (law_a, law_b) = if law.on_plant() {
            (alpha, beta.clone())
        } else {
            (a, b.to_vec())
        };
        let control = law.build_forms(&mut g, law_a, &law_b, u_bar);
        let mut wdot = [w, w];
        for (k, form) in control.iter().enumerate() {
            let mut terms = vec![alpha];
            for (&bi, &ui) in beta.iter().zip(form) {
                terms.push(g.mul(bi, ui));
            }
            wdot[k] = g.sum(&terms);
        }
        let neg_w = g.neg(w);
        let [sq, norm] = lifted_decrease(&mut g, law_a, &law_b, u_bar);
        ClosedLoopIr {
            graph: g,
            x,
            grad_w,
            alpha,
            beta,
            control,
            roots: [w, neg_w, wdot[0], wdot[1], law_a, sq, norm],
            law_b,
            u_bar,
            law,
            domain,
        }
    }
}
