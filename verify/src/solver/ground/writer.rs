//! The writer of one box's text: the numbers it defines once, its sections
//! and their rendering.

use std::fmt::Write as _;

use symbolic::smt::short_lit as lit;
use symbolic::{Graph, Id};

use super::facts::fact_conjunct;
use super::terms::{is_zero, Aff, ZERO};
use crate::solver::lemmas::{Fact, FactMap, LemmaError};

/// One section: a title and its conjuncts.
pub(super) struct Section {
    pub(super) title: String,
    pub(super) conj: Vec<String>,
}

pub(super) struct Writer<'a> {
    pub(super) g: &'a Graph,
    pub(super) defs: String,
    pub(super) facts: FactMap,
    pub(super) sections: Vec<Section>,
    /// Interval end points written so far, by node id.
    pub(super) ivt: Vec<Option<(String, String)>>,
    /// Affine forms written so far, by node id.
    pub(super) aff: Vec<Option<Aff>>,
    /// Constants defined by name (`k<id>`) so far.
    pub(super) consts: Vec<bool>,
}

impl<'a> Writer<'a> {
    pub(super) fn new(g: &'a Graph) -> Self {
        Writer {
            g,
            defs: String::new(),
            facts: FactMap::new(),
            sections: Vec::new(),
            ivt: vec![None; g.len()],
            aff: vec![None; g.len()],
            consts: vec![false; g.len()],
        }
    }

    /// A constant node as a term: `k<id>`, defined once (zero: `0.0`).
    pub(super) fn konst(&mut self, id: Id, v: f64) -> String {
        if v == 0.0 {
            return ZERO.into();
        }
        if !self.consts[id.index()] {
            self.consts[id.index()] = true;
            let _ = writeln!(self.defs, "(define-fun k{} () Real {})", id.0, lit(v));
        }
        format!("k{}", id.0)
    }

    /// A node's interval end points as terms: a constant's literal, or what
    /// its own step wrote. A node with neither is an error (never a guess).
    pub(super) fn iv_terms(&mut self, id: Id) -> Result<(String, String), LemmaError> {
        let op = self.g.node(id).op;
        if let Some(v) = op.const_value() {
            let v = self.konst(id, v);
            return Ok((v.clone(), v));
        }
        self.ivt[id.index()].clone().ok_or(LemmaError::Unsupported {
            node: id.0,
            op: op.name(),
        })
    }

    /// A node's affine form as terms (a constant: its value, no ε, no noise).
    pub(super) fn aff_terms(&mut self, id: Id, nv: usize) -> Result<Aff, LemmaError> {
        let op = self.g.node(id).op;
        if let Some(v) = op.const_value() {
            return Ok(Aff {
                c: self.konst(id, v),
                g: vec![ZERO.into(); nv],
                e: ZERO.into(),
            });
        }
        self.aff[id.index()]
            .clone()
            .ok_or(LemmaError::AffineFallback {
                node: id.0,
                op: op.name(),
            })
    }
}

impl Writer<'_> {
    /// Define `name` as the exact value `v` (or return the literal `0.0`).
    pub(super) fn def(&mut self, name: String, v: f64) -> String {
        if v == 0.0 {
            return ZERO.to_string();
        }
        let _ = writeln!(self.defs, "(define-fun {name} () Real {})", lit(v));
        name
    }

    /// Define `name` as a ground term (used to avoid writing a long term twice).
    pub(super) fn def_term(&mut self, name: String, t: String) -> String {
        if is_zero(&t) || !t.starts_with('(') {
            return t;
        }
        let _ = writeln!(self.defs, "(define-fun {name} () Real {t})");
        name
    }

    pub(super) fn section(&mut self, title: impl Into<String>, conj: Vec<String>) {
        if !conj.is_empty() {
            self.sections.push(Section {
                title: title.into(),
                conj,
            });
        }
    }

    pub(super) fn fact(&mut self, f: Fact) {
        self.facts.insert(f.key(), f);
    }

    /// The body: helpers, definitions, one check per section.
    pub(super) fn render(mut self, comments: &[String]) -> (String, usize, usize) {
        // end-point facts (their own section, first)
        let mut taylor = 0usize;
        let facts: Vec<String> = self
            .facts
            .values()
            .map(|f| fact_conjunct(f, &mut taylor))
            .collect();
        let nfacts = facts.len();
        if !facts.is_empty() {
            let title = format!(
                "{nfacts} end-point facts about tanh/exp at exact points (Taylor facts E1-E3)"
            );
            self.sections.insert(0, Section { title, conj: facts });
        }
        let mut s = String::with_capacity(self.defs.len() * 2 + 1024);
        for c in comments {
            let _ = writeln!(s, "; {c}");
        }
        s.push_str(
            "; ground lemmas: closed formulas, every (check-sat) must answer unsat (verify::solver docs)\n",
        );
        if taylor > 0 {
            s.push_str(
                "(define-fun tq0 ((x Real)) Real 1.0)\n(define-fun tt0 ((x Real)) Real 1.0)\n",
            );
            for k in 1..=taylor {
                let _ = writeln!(
                    s,
                    "(define-fun tq{k} ((x Real)) Real (* (tq{} x) (/ x {k}.0)))\n(define-fun tt{k} ((x Real)) Real (+ (tt{} x) (tq{k} x)))",
                    k - 1,
                    k - 1
                );
            }
        }
        s.push_str(&self.defs);
        let checks = self.sections.len();
        for sec in &self.sections {
            let _ = writeln!(s, "; {} ({} conjuncts)", sec.title, sec.conj.len());
            s.push_str("(push 1)\n(assert (not (and\n");
            for c in &sec.conj {
                s.push_str(c);
                s.push('\n');
            }
            s.push_str(")))\n(check-sat)\n(pop 1)\n");
        }
        (s, checks, nfacts)
    }
}
