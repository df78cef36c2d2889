//! The falsification query over all of R (the paper's formula, negated CLF
//! conditions): `x ∈ X ∧ ‖x‖² ≥ r² ∧ (V ≤ 0 ∨ (a ≥ 0 ∧ a² − ū² s ≥ 0))`.
//! `unsat` proves both conditions on R; a model is a candidate counterexample.
//! dReal answers `delta-sat` for a δ-weakening, which is never a proof.

use emit::smt::{lit, var_symbol, Dialect, Script, Sharing, SmtError};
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
