//! Audit print-outs: Φ, V, a, b and the decrease condition of a model as
//! closed-form expressions after egg simplification (the compiled artifact's,
//! `symbolic::artifact`: the ones that are proved and shipped), in infix (let form)
//! and SMT-LIB, with DAG node counts before and after; and the translation
//! validation queries `original ≠ simplified` (tanh/sin/cos/exp/sqrt as
//! uninterpreted functions) that a solver must answer `unsat`.
//!
//! With the transcendental functions uninterpreted, `unsat` shows that the
//! two expressions are equal as terms of real arithmetic over *any*
//! functions in place of tanh etc., which implies equality for the real ones.
//! The query puts no bounds on the variables: the identity is checked on all
//! of R^n (`/` is SMT-LIB's total division, so a rewrite that needs a
//! non-zero denominator can only make the query `sat`, never falsely `unsat`).

use std::fmt::Write as _;

use symbolic::controller::ControllerIr;
use symbolic::model::Model;
use symbolic::nn::ClfTerms;
use symbolic::plant::lifted_decrease;
use symbolic::simplify::{Limits, SimplifyReport};
use symbolic::{Graph, Id};

use crate::escape::{smt_comment, text_line};
use crate::smt::{emit_terms, Dialect, Sharing, SmtError};

/// One audited expression.
#[derive(Clone, Debug)]
pub struct AuditItem {
    /// Name (`phi_0`, `V`, `a`, `b_0`, `decrease`).
    pub name: String,
    /// What it is, in words.
    pub meaning: String,
    /// Index into [`Audit::groups`].
    pub group: usize,
    /// Index of the root within its group.
    pub index: usize,
}

/// One group of roots simplified together over one set of variables.
#[derive(Clone, Debug)]
pub struct AuditGroup {
    /// `x` (state) or `z` (lifted).
    pub over: String,
    /// The graph before simplification.
    pub original: Graph,
    /// Its roots.
    pub original_roots: Vec<Id>,
    /// The simplified graph.
    pub simplified: Graph,
    /// Its roots (same order).
    pub simplified_roots: Vec<Id>,
    /// egg's report.
    pub report: SimplifyReport,
}

/// The whole audit of a model.
#[derive(Clone, Debug)]
pub struct Audit {
    /// Expressions in print order.
    pub items: Vec<AuditItem>,
    /// The groups (Φ over x; V, a, b, decrease over z).
    pub groups: Vec<AuditGroup>,
}

/// Build the audit of a model with its controller IR simplified here (one egg
/// run under `limits`); [`audit_controller`] audits an artifact's controller.
pub fn audit(model: &Model, limits: &Limits) -> Audit {
    audit_controller(model, &ControllerIr::build_unvalidated(model, limits))
}

/// Build the audit of a controller IR (the compiled artifact's, which the
/// crate prints and the prover's conditions are composed of): Φ over x;
/// V, a, b_i and the decrease `a − ū‖b‖₂` over z (the conditions' form:
/// `ū|b_1|` for one input, `ū·sqrt(Σ b_i²)` otherwise). The originals are the
/// raw builders' graphs, so each `validate_*.smt2` query checks the raw
/// expression against exactly the simplified one that is proved and shipped;
/// the conditions and the closed loop are these expressions composed (an
/// import, no rewriting), so validating the pieces validates them.
pub fn audit_controller(model: &Model, ir: &ControllerIr) -> Audit {
    let mut items = Vec::new();
    let mut groups = Vec::new();
    // Φ over x; the state names show in the print-out, so on one line each
    let names: Vec<String> = model.system.states.iter().map(|n| text_line(n)).collect();
    let mut gx = Graph::with_vars(&names);
    let x = gx.vars();
    let phi = model.encoder.build(&mut gx, &x);
    for (i, _) in phi.iter().enumerate() {
        items.push(AuditItem {
            name: format!("phi_{i}"),
            meaning: format!("z{i} = Φ_{i}(x) = E(s·x)_{i} − E(0)_{i}"),
            group: 0,
            index: i,
        });
    }
    // the artifact's Φ under the state names (an import: the same nodes)
    let mut sx = Graph::with_vars(&names);
    let sv = sx.vars();
    let s_phi = sx.import(&ir.phi_graph, &ir.phi, &sv);
    let report = |[before, after]: [usize; 2]| SimplifyReport {
        nodes_before: before,
        nodes_after: after,
        ..ir.report.clone()
    };
    groups.push(AuditGroup {
        over: "x".into(),
        original: gx,
        original_roots: phi,
        simplified: sx,
        simplified_roots: s_phi,
        report: report(ir.phi_nodes),
    });
    // V, a, b, decrease over z
    let mut t = ClfTerms::build(&model.clf, &model.lifted);
    let mut roots = vec![t.v, t.a];
    roots.extend_from_slice(&t.b);
    let [_, dec] = lifted_decrease(&mut t.graph, t.a, &t.b, model.system.u_bar);
    roots.push(dec);
    let mut st = ir.terms_graph.clone();
    let mut s_roots = vec![ir.v, ir.a];
    s_roots.extend(&ir.b);
    let [_, s_dec] = lifted_decrease(&mut st, ir.a, &ir.b, model.system.u_bar);
    s_roots.push(s_dec);
    items.push(AuditItem {
        name: "V".into(),
        meaning: "V(z), the control Lyapunov function".into(),
        group: 1,
        index: 0,
    });
    items.push(AuditItem {
        name: "a".into(),
        meaning: "a(z) = ∇V(z)·A z, A = (K_d − I)/T".into(),
        group: 1,
        index: 1,
    });
    for i in 0..t.b.len() {
        items.push(AuditItem {
            name: format!("b_{i}"),
            meaning: format!("b_{i}(z) = ∇V(z)·Q_{i} z, Q_{i} = B_{i}/T"),
            group: 1,
            index: 2 + i,
        });
    }
    items.push(AuditItem {
        name: "decrease".into(),
        meaning: format!(
            "a(z) − ū·‖b(z)‖₂ with ū = {}; the CLF condition is decrease < 0 at z = Φ(x), x in R",
            model.system.u_bar
        ),
        group: 1,
        index: 2 + t.b.len(),
    });
    groups.push(AuditGroup {
        over: "z".into(),
        original: t.graph,
        original_roots: roots,
        simplified: st,
        simplified_roots: s_roots,
        report: report(ir.terms_nodes),
    });
    Audit { items, groups }
}

impl Audit {
    /// The print-out: per item the node counts before/after, the infix let
    /// form and the SMT-LIB define-fun form of the simplified expression.
    pub fn render(&self) -> Result<String, SmtError> {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "koopcert audit: closed-form expressions after egg simplification"
        );
        for (gi, g) in self.groups.iter().enumerate() {
            let _ =
                writeln!(
                s,
                "\n== group {gi} over {}: egg stop reason {}, {} iterations, DAG nodes {} -> {}{}",
                g.over,
                g.report.stop_reason,
                g.report.iterations,
                g.report.nodes_before,
                g.report.nodes_after,
                if g.report.kept_input { " (input kept)" } else { "" }
            );
        }
        for it in &self.items {
            let g = &self.groups[it.group];
            let ro = g.original_roots[it.index];
            let rs = g.simplified_roots[it.index];
            let before = g.original.count_nodes(&[ro]);
            let after = g.simplified.count_nodes(&[rs]);
            let _ = writeln!(s, "\n## {} — {}", it.name, it.meaning);
            let _ = writeln!(s, "nodes: {before} before, {after} after simplification");
            s.push_str("infix:\n");
            for line in g.simplified.to_let_form(&[rs], &[it.name.as_str()]).lines() {
                let _ = writeln!(s, "  {line}");
            }
            s.push_str("smt-lib:\n");
            let t = emit_terms(
                &g.simplified,
                &[rs],
                Dialect::Uninterpreted,
                Sharing::DefineFun,
            )?;
            for line in t.decls.lines() {
                let _ = writeln!(s, "  {line}");
            }
            let _ = writeln!(s, "  (define-fun {} () Real {})", it.name, t.roots[0]);
        }
        Ok(s)
    }

    /// One translation-validation query per audited expression:
    /// `(assert (not (= original simplified)))`, to be answered `unsat`.
    pub fn validation_queries(&self) -> Result<Vec<(String, String)>, SmtError> {
        let mut out = Vec::new();
        for it in &self.items {
            let g = &self.groups[it.group];
            let q = validation_query(
                &g.original,
                g.original_roots[it.index],
                &g.simplified,
                g.simplified_roots[it.index],
                &it.name,
            )?;
            out.push((it.name.clone(), q));
        }
        Ok(out)
    }
}

/// The query `original(v) ≠ simplified(v)` over unbounded variables, both
/// expressions imported into one graph (so shared subterms are shared), with
/// transcendental functions uninterpreted. `unsat` validates the rewrite.
pub fn validation_query(
    original: &Graph,
    o: Id,
    simplified: &Graph,
    s: Id,
    name: &str,
) -> Result<String, SmtError> {
    let mut g = Graph::with_vars(original.var_names());
    let vars = g.vars();
    let a = g.import(original, &[o], &vars)[0];
    let b = g.import(simplified, &[s], &vars)[0];
    let t = emit_terms(&g, &[a, b], Dialect::Uninterpreted, Sharing::DefineFun)?;
    let mut q = String::new();
    q.push_str(&smt_comment(&format!(
        "koopcert translation validation of '{name}': original != simplified must be unsat"
    )));
    let _ = writeln!(
        q,
        "; tanh/sin/cos/exp/sqrt are uninterpreted; variables unbounded"
    );
    let _ = writeln!(q, "(set-logic {})", Dialect::Uninterpreted.logic());
    q.push_str(&t.var_decls);
    q.push_str(&t.decls);
    let _ = writeln!(q, "(assert (not (= {} {})))", t.roots[0], t.roots[1]);
    q.push_str("(check-sat)\n(exit)\n");
    Ok(q)
}
