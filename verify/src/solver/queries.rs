//! The falsification query over all of R (the paper's formula, negated CLF
//! conditions): `x ∈ X ∧ ‖x‖² ≥ r² ∧ (V ≤ 0 ∨ (a ≥ 0 ∧ a² − ū² s ≥ 0))`.
//! `unsat` proves both conditions on R; a model is a candidate counterexample.
//! dReal answers `delta-sat` for a δ-weakening, which is never a proof.

use symbolic::op::Definedness;
use symbolic::smt::{lit, var_symbol, Dialect, Script, Sharing, SmtError};
use symbolic::{Graph, Id};

/// The region and the condition roots `[−V, a, a² − ū² s]` of one graph over x.
#[derive(Clone, Copy, Debug)]
pub struct Falsification<'a> {
    /// Graph over the state variables.
    pub graph: &'a Graph,
    /// `[−V, a, a² − ū² s]`.
    pub roots: [Id; 3],
    /// Lower corner of X.
    pub x_lb: &'a [f64],
    /// Upper corner of X.
    pub x_ub: &'a [f64],
    /// Excluded ball radius.
    pub r: f64,
}

impl Falsification<'_> {
    fn render(
        &self,
        dialect: Dialect,
        options: Vec<String>,
        comments: Vec<String>,
        sharing: Sharing,
    ) -> Result<String, SmtError> {
        let bounds: Vec<(f64, f64)> = self
            .x_lb
            .iter()
            .copied()
            .zip(self.x_ub.iter().copied())
            .collect();
        let script = Script {
            comments,
            dialect,
            options,
            graph: self.graph,
            bounds: &bounds,
            get_model: true,
        };
        let n = self.graph.num_vars() as u32;
        let norm: Vec<String> = (0..n)
            .map(|i| {
                let v = var_symbol(self.graph, i);
                format!("(* {v} {v})")
            })
            .collect();
        let r2 = format!("(* {r} {r})", r = lit(self.r));
        script.render(&self.roots, sharing, |t| {
            format!(
                "(and (>= (+ 0.0 {}) {r2}) (or (>= {} 0.0) (and (>= {} 0.0) (>= {} 0.0))))",
                norm.join(" "),
                t[0],
                t[1],
                t[2]
            )
        })
    }

    /// dReal 4 syntax with native tanh/sin/cos/exp and `:precision δ`.
    /// Shared terms are macros over the state variables ([`Sharing::Macro`]):
    /// dReal makes a `let` binding a new variable with an equality, which
    /// turned the 2-D pendulum query into a 102-dimensional search.
    pub fn dreal(&self, delta: &super::dreal::DeltaChoice) -> Result<String, SmtError> {
        self.render(
            Dialect::DReal,
            vec![format!("(set-option :precision {})", lit(delta.delta))],
            vec![
                "koopcert falsification query over R = X minus the open ball of radius r (dReal 4)".into(),
                format!("delta = {:e}: `delta-sat` means a delta-weakening is satisfiable (never a proof); `unsat` proves the conditions", delta.delta),
                delta.note.clone(),
                "formula: |x|^2 >= r^2 and (-V >= 0 or (a >= 0 and a^2 - ubar^2 s >= 0))".into(),
            ],
            Sharing::Macro,
        )
    }

    /// Purely polynomial relaxation (z3, yices): every tanh/exp value is a
    /// fresh constant constrained only by its range (−1 < tanh < 1, exp > 0).
    /// `unsat` still proves the conditions; a model is only a candidate.
    pub fn polynomial(&self) -> Result<String, SmtError> {
        self.render(
            Dialect::Polynomial,
            vec![],
            vec![
                "koopcert falsification query, polynomial relaxation (transcendental values free within their ranges)".into(),
                "formula: |x|^2 >= r^2 and (-V >= 0 or (a >= 0 and a^2 - ubar^2 s >= 0))".into(),
            ],
            Sharing::DefineFun,
        )
    }

    /// cvc5 syntax: transcendental logic, tanh written through exp.
    pub fn cvc5(&self) -> Result<String, SmtError> {
        self.render(
            Dialect::Cvc5,
            vec![],
            vec![
                "koopcert falsification query over R (cvc5, tanh(t) = 1 - 2/(exp(2t) + 1))".into(),
                "formula: |x|^2 >= r^2 and (-V >= 0 or (a >= 0 and a^2 - ubar^2 s >= 0))".into(),
            ],
            Sharing::DefineFun,
        )
    }
}

/// The falsification query of a closed-loop certificate with level `c`
/// (`docs/closed-loop.md`): a model is a point that breaks the claim,
/// `x ∈ X` with
/// 1. `W ≤ c ∧ ‖x‖² ≥ r² ∧ (W ≤ 0 ∨ Ẇ ≥ 0 ∨ [Lin–Sontag] a − ū‖b‖ ≥ 0)`, where `Ẇ` is the
///    stable form for `a ≤ 0` and the direct form for `a > 0` (the runtime's branches), or
/// 2. `x ∈ ∂X ∧ W ≤ c`, or
/// 3. `‖x‖² ≤ r² ∧ W > c_r`, or
/// 4. `W ≤ c ∧ ‖x‖² ≥ r²` with an argument of a plant `sqrt` below 0 or of a
///    plant `log` at most 0 (`domain`): there the plant has no value, and a
///    solver that prunes undefined points would otherwise skip them.
///
/// `unsat` proves the claim for this `c` (with `c > c_r` checked numerically);
/// SMT-LIB's division is total (a quotient by 0 is an unconstrained value), so
/// the formula over-approximates the failures and `unsat` stays a proof.
#[derive(Clone, Copy, Debug)]
pub struct ClosedLoopFalsification<'a> {
    /// Graph over the state variables.
    pub graph: &'a Graph,
    /// `[W, Ẇ_stable, Ẇ_direct, a, a − ū‖b‖]`.
    pub roots: [Id; 5],
    /// The plant's domain conditions (`ClosedLoopIr::domain`).
    pub domain: &'a [(Id, Definedness)],
    /// Whether the law needs the lifted decrease (Lin–Sontag).
    pub needs_lifted: bool,
    /// Lower corner of X.
    pub x_lb: &'a [f64],
    /// Upper corner of X.
    pub x_ub: &'a [f64],
    /// Ball radius.
    pub r: f64,
    /// The certified level.
    pub c: f64,
    /// The bound of W on the ball.
    pub c_r: f64,
}

impl ClosedLoopFalsification<'_> {
    /// dReal 4 syntax, shared terms as macros over the states, `:precision δ`.
    pub fn dreal(&self, delta: f64) -> Result<String, SmtError> {
        let bounds: Vec<(f64, f64)> = self
            .x_lb
            .iter()
            .copied()
            .zip(self.x_ub.iter().copied())
            .collect();
        let script = Script {
            comments: vec![
                "koopcert closed-loop falsification query (dReal 4): a model breaks the closed-loop claim".into(),
                format!("level c = {:e}, c_r = {:e}, r = {}; delta = {delta:e} (`delta-sat` is never a proof; `unsat` proves the claim for this c)", self.c, self.c_r, self.r),
                "formula: (c_r <= W <= c and |x|^2 >= r^2 and (W <= 0 or Wdot >= 0 or lifted decrease fails)) or (x on the boundary of X and W <= c) or (|x|^2 <= r^2 and W > c_r)".into(),
            ],
            dialect: Dialect::DReal,
            options: vec![format!("(set-option :precision {})", lit(delta))],
            graph: self.graph,
            bounds: &bounds,
            get_model: true,
        };
        let n = self.graph.num_vars() as u32;
        let vars: Vec<String> = (0..n).map(|i| var_symbol(self.graph, i)).collect();
        let norm: Vec<String> = vars.iter().map(|v| format!("(* {v} {v})")).collect();
        let r2 = format!("(* {r} {r})", r = lit(self.r));
        let (c, c_r) = (lit(self.c), lit(self.c_r));
        let on_boundary: Vec<String> = vars
            .iter()
            .enumerate()
            .map(|(i, v)| {
                format!(
                    "(= {v} {}) (= {v} {})",
                    lit(self.x_lb[i]),
                    lit(self.x_ub[i])
                )
            })
            .collect();
        let needs_lifted = self.needs_lifted;
        let mut roots = self.roots.to_vec();
        roots.extend(self.domain.iter().map(|&(arg, _)| arg));
        let needs: Vec<Definedness> = self.domain.iter().map(|&(_, d)| d).collect();
        script.render(&roots, Sharing::Macro, |t| {
            let lifted = if needs_lifted {
                format!(" (>= {} 0.0)", t[4])
            } else {
                String::new()
            };
            let sq = format!("(+ 0.0 {})", norm.join(" "));
            let outside: Vec<String> = needs
                .iter()
                .zip(&t[5..])
                .filter_map(|(need, arg)| match need {
                    Definedness::Everywhere => None,
                    Definedness::NonZero(_) => Some(format!("(= {arg} 0.0)")),
                    Definedness::NonNegative(_) => Some(format!("(< {arg} 0.0)")),
                    Definedness::Positive(_) => Some(format!("(<= {arg} 0.0)")),
                })
                .collect();
            let undefined = if outside.is_empty() {
                String::new()
            } else {
                format!(
                    " (and (<= {w} {c}) (>= {sq} {r2}) (or {}))",
                    outside.join(" "),
                    w = t[0]
                )
            };
            format!(
                "(or (and (<= {w} {c}) (>= {w} {c_r}) (>= {sq} {r2}) (or (<= {w} 0.0) (and (<= {a} 0.0) (>= {ws} 0.0)) (and (> {a} 0.0) (>= {wd} 0.0)){lifted})) \
                 (and (<= {w} {c}) (or {bd})) \
                 (and (<= {sq} {r2}) (> {w} {c_r})){undefined})",
                w = t[0],
                ws = t[1],
                wd = t[2],
                a = t[3],
                bd = on_boundary.join(" ")
            )
        })
    }
}
