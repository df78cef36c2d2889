//! Ground per-box lemmas: the argument of one leaf box as a few closed
//! formulas of rational arithmetic (no free variables), each decided by
//! exact evaluation.
//!
//! See the [module docs](super) ("Ground lemma format") for the soundness
//! argument. A box's text is
//!
//! 1. [`PRELUDE`] (`(set-logic QF_NRA)` and `ab`, the absolute value as a macro), then `(push 1)`;
//! 2. the Taylor helpers `tq_k(x) = x^k/k!` and `tt_k(x) = Σ_{i≤k} x^i/i!`
//!    (macros, up to the degree the box needs);
//! 3. one parameterless `define-fun` per stated number: `l<id>`, `u<id>` (a
//!    node's interval), `c<id>`, `g<id>_<j>`, `e<id>` (its affine form), each
//!    written once as an exact literal ([`symbolic::smt::short_literal`]);
//! 4. per section (end-point facts, interval steps, affine steps, conditions)
//!    one `(assert (not (and C_1 … C_k)))` between `(push 1)` and `(pop 1)`
//!    followed by `(check-sat)`: `unsat` means every `C_i` is true;
//! 5. `(pop 1)`, `(exit)`.
//!
//! A file is [`file_text`] of a body; [`body_of`] gives the body back, so
//! that many boxes can be sent to one solver process, each between its own
//! `push`/`pop` ([`super::stream`]).

// negated comparisons are deliberate: a NaN bound must never count as proved
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::fmt::Write as _;

use symbolic::op::LemmaStep;
use symbolic::smt::short_lit as lit;
use symbolic::{Graph, Id, Interval, Op};

use super::lemmas::{
    check_bounded, form_finite, node_intervals, BoxLemmas, Fact, FactFn, FactMap, LemmaError,
    LinearStep, RootArgument, TANH_CLAMP,
};

/// Logic and shared macros, sent once per solver process.
pub const PRELUDE: &str =
    "(set-logic QF_NRA)\n(define-fun ab ((x Real)) Real (ite (>= x 0.0) x (- x)))\n";
const OPEN: &str = "(push 1)\n";
const CLOSE: &str = "(pop 1)\n(exit)\n";

/// A whole file: [`PRELUDE`], `(push 1)`, the body, `(pop 1)`, `(exit)`.
pub fn file_text(body: &str) -> String {
    let mut s = String::with_capacity(PRELUDE.len() + OPEN.len() + body.len() + CLOSE.len());
    s.push_str(PRELUDE);
    s.push_str(OPEN);
    s.push_str(body);
    s.push_str(CLOSE);
    s
}

/// The body of a ground file (`None` if `text` is not one). A body must be
/// closed: its `push`/`pop` commands balanced (depth never below 0, every
/// `pop` of one level) and no command that could reach outside its box in a
/// batch (`reset`, `exit`, `echo`, `set-logic`, `set-option`); a text that
/// is not runs on its own, never in a batch.
pub fn body_of(text: &str) -> Option<&str> {
    let body = text
        .strip_prefix(PRELUDE)?
        .strip_prefix(OPEN)?
        .strip_suffix(CLOSE)?;
    closed(body).then_some(body)
}

fn closed(body: &str) -> bool {
    const FORBIDDEN: [&str; 5] = ["(reset", "(exit", "(echo", "(set-logic", "(set-option"];
    if FORBIDDEN.iter().any(|f| body.contains(f)) {
        return false;
    }
    let mut depth = 0i64;
    let mut rest = body;
    while let Some(i) = rest.find("(p") {
        let r = &rest[i..];
        if r.starts_with("(push") {
            if !r.starts_with("(push 1)") {
                return false;
            }
            depth += 1;
        } else if r.starts_with("(pop") {
            if !r.starts_with("(pop 1)") || depth == 0 {
                return false;
            }
            depth -= 1;
        }
        rest = &r[2..];
    }
    depth == 0
}

/// One section: a title and its conjuncts.
struct Section {
    title: String,
    conj: Vec<String>,
}

/// The terms of a node's affine form: names, literals, or `0.0`.
#[derive(Clone, Debug)]
struct Aff {
    c: String,
    g: Vec<String>,
    e: String,
}

const ZERO: &str = "0.0";

fn is_zero(t: &str) -> bool {
    t == ZERO
}

/// `(+ a b)` with exact-zero operands dropped.
fn add(a: &str, b: &str) -> String {
    match (is_zero(a), is_zero(b)) {
        (true, _) => b.to_string(),
        (_, true) => a.to_string(),
        _ => format!("(+ {a} {b})"),
    }
}

/// `(- a b)` with exact-zero operands dropped.
fn sub(a: &str, b: &str) -> String {
    match (is_zero(a), is_zero(b)) {
        (true, true) => ZERO.to_string(),
        (_, true) => a.to_string(),
        (true, _) => format!("(- {b})"),
        _ => format!("(- {a} {b})"),
    }
}

/// `(- a)` (`0.0` stays `0.0`).
fn neg(a: &str) -> String {
    if is_zero(a) {
        ZERO.to_string()
    } else {
        format!("(- {a})")
    }
}

/// `(* a b)`, `0.0` if either operand is an exact zero.
fn mul(a: &str, b: &str) -> String {
    if is_zero(a) || is_zero(b) {
        ZERO.to_string()
    } else {
        format!("(* {a} {b})")
    }
}

/// `(+ t_1 … t_k)` of the non-zero terms.
fn sum(terms: &[String]) -> String {
    let t: Vec<&String> = terms.iter().filter(|t| !is_zero(t)).collect();
    match t.len() {
        0 => ZERO.to_string(),
        1 => t[0].clone(),
        _ => {
            let parts: Vec<&str> = t.iter().map(|s| s.as_str()).collect();
            format!("(+ {})", parts.join(" "))
        }
    }
}

/// `(ab t)`, or `t` itself for a literal that is not negative.
fn abs_term(t: &str) -> String {
    if is_zero(t) {
        ZERO.to_string()
    } else {
        format!("(ab {t})")
    }
}

struct Writer<'a> {
    g: &'a Graph,
    defs: String,
    facts: FactMap,
    sections: Vec<Section>,
    /// Interval end points written so far, by node id.
    ivt: Vec<Option<(String, String)>>,
    /// Affine forms written so far, by node id.
    aff: Vec<Option<Aff>>,
    /// Constants defined by name (`k<id>`) so far.
    consts: Vec<bool>,
}

impl<'a> Writer<'a> {
    fn new(g: &'a Graph) -> Self {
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
    fn konst(&mut self, id: Id, v: f64) -> String {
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
    fn iv_terms(&mut self, id: Id) -> Result<(String, String), LemmaError> {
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
    fn aff_terms(&mut self, id: Id, nv: usize) -> Result<Aff, LemmaError> {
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
    fn def(&mut self, name: String, v: f64) -> String {
        if v == 0.0 {
            return ZERO.to_string();
        }
        let _ = writeln!(self.defs, "(define-fun {name} () Real {})", lit(v));
        name
    }

    /// Define `name` as a ground term (used to avoid writing a long term twice).
    fn def_term(&mut self, name: String, t: String) -> String {
        if is_zero(&t) || !t.starts_with('(') {
            return t;
        }
        let _ = writeln!(self.defs, "(define-fun {name} () Real {t})");
        name
    }

    fn section(&mut self, title: impl Into<String>, conj: Vec<String>) {
        if !conj.is_empty() {
            self.sections.push(Section {
                title: title.into(),
                conj,
            });
        }
    }

    fn fact(&mut self, f: Fact) {
        self.facts.insert(f.key(), f);
    }

    /// The body: helpers, definitions, one check per section.
    fn render(mut self, comments: &[String]) -> (String, usize, usize) {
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

/// Smallest `n` with `R_n(z) = z^{n+1}/(n+1)! < rel` (an f64 estimate, capped at 800).
fn degree_for(z: f64, rel: f64) -> usize {
    let mut r = 1.0f64;
    for n in 0..800usize {
        r *= z / (n as f64 + 1.0);
        if r < rel || r == 0.0 {
            return n;
        }
    }
    800
}

/// Grid of the reduction point: `x0` is `|x|` rounded down to a multiple of 2^-10.
const REDUCTION_GRID: f64 = 1024.0;

/// The conjunct proving one end-point fact `f(p) ≥ q` or `f(p) ≤ q`.
///
/// With `x = 2p` (tanh) or `x = p` (exp), `|x| = x0 + y` split exactly into
/// a short dyadic `x0` (a multiple of 2^-10, so its powers stay small) and a
/// small rest `0 ≤ y < 2^-10`; the split is part of the conjunct. Then
/// `G = exp(|x|) = exp(x0)·exp(y)` (E4) with each factor in `[T, T/(1 − R)]`
/// (E1, E2; `R < 1` is part of the conjunct), `exp(x) = G` or `1/G` (E3), and
/// `tanh(p) = 1 − 2/(exp(2p) + 1)` is increasing in `exp(2p)` (T1).
fn fact_conjunct(f: &Fact, taylor: &mut usize) -> String {
    let (x, tol) = f.plan();
    let ax = x.abs();
    let x0 = (ax * REDUCTION_GRID).floor() / REDUCTION_GRID;
    let y = ax - x0;
    let rel = tol / (4.0 * ax.exp());
    let mut parts = Vec::new();
    // the factors' Taylor terms (T, R) for z = x0 and z = y (skipped when z = 0)
    let mut factors = Vec::new();
    for z in [x0, y] {
        if z == 0.0 {
            continue;
        }
        let n = degree_for(z, rel);
        *taylor = (*taylor).max(n + 1);
        let zl = lit(z);
        let t = format!("(tt{n} {zl})");
        let r = format!("(tq{} {zl})", n + 1);
        parts.push(format!("(< {r} 1.0)"));
        factors.push((t, r));
    }
    if x0 != 0.0 && y != 0.0 {
        parts.push(format!("(= (+ {} {}) {})", lit(x0), lit(y), lit(ax)));
    }
    // the point itself: |x| = 2|p| (tanh) or |p| (exp), checked too
    let two = match f.op {
        FactFn::Tanh => "2.0",
        FactFn::Exp => "1.0",
    };
    let ap = if f.p < 0.0 {
        format!("(- {})", lit(f.p))
    } else {
        lit(f.p)
    };
    parts.push(format!("(= {} (* {two} {ap}))", lit(ax)));
    let prod = |ts: Vec<String>| -> String {
        match ts.len() {
            0 => "1.0".into(),
            1 => ts[0].clone(),
            _ => format!("(* {})", ts.join(" ")),
        }
    };
    // G ∈ [lo_g, hi_g]; 1/G ∈ [1/hi_g, 1/lo_g]
    let lo_g = || prod(factors.iter().map(|(t, _)| t.clone()).collect());
    let hi_g = || {
        prod(
            factors
                .iter()
                .map(|(t, r)| format!("(/ {t} (- 1.0 {r}))"))
                .collect(),
        )
    };
    let inv_hi_g = || {
        prod(
            factors
                .iter()
                .map(|(t, r)| format!("(/ (- 1.0 {r}) {t})"))
                .collect(),
        )
    };
    let e = match (x >= 0.0, f.lower) {
        (true, true) => lo_g(),
        (true, false) => hi_g(),
        (false, true) => inv_hi_g(),
        (false, false) => format!("(/ 1.0 {})", lo_g()),
    };
    let value = match f.op {
        FactFn::Tanh => format!("(- 1.0 (/ 2.0 (+ {e} 1.0)))"),
        FactFn::Exp => e,
    };
    let q = lit(f.q);
    parts.push(if f.lower {
        format!("(<= {q} {value})")
    } else {
        format!("(<= {value} {q})")
    });
    format!("(and {})", parts.join(" "))
}

/// A node whose value is a linear function of its operands: `+ − neg`, or
/// `×` with exactly one constant operand ([`LinearStep::Scale`]).
fn linear(g: &Graph, id: Id) -> Option<LinearStep> {
    let n = g.node(id);
    let is_const = |i: Id| g.node(i).op.const_value().is_some();
    LinearStep::of(n.op.lemma_step(), || {
        (n.args[0] != n.args[1] && is_const(n.args[1]) != is_const(n.args[0])).then(|| {
            if is_const(n.args[0]) {
                0
            } else {
                1
            }
        })
    })
}

/// Nodes of `order` whose enclosure is stated (with its literals) and
/// checked: the roots, every node that is not linear, and every operand of
/// such a node. A linear node in between is defined exactly from its
/// operands (no literal, no check). The stated enclosures come from the
/// prover's steps (on the prover's or on rounded numbers), so each check
/// passes by their rounding slack: an exact linear image of enclosures lies
/// in the same image of any enclosures that contain them.
fn anchored(g: &Graph, order: &[Id], roots: &[Id]) -> Vec<bool> {
    let mut a = vec![false; g.len()];
    for &r in roots {
        a[r.index()] = true;
    }
    for &id in order {
        let n = g.node(id);
        if matches!(n.op, Op::Const(_) | Op::Var(_)) || linear(g, id).is_some() {
            continue;
        }
        a[id.index()] = true;
        for &c in &n.args[..n.op.arity()] {
            a[c.index()] = true;
        }
    }
    a
}

/// How often each node of `order` is an operand of another node of `order`.
fn uses(g: &Graph, order: &[Id]) -> Vec<u32> {
    let mut u = vec![0u32; g.len()];
    for &id in order {
        let n = g.node(id);
        for &c in &n.args[..n.op.arity()] {
            u[c.index()] += 1;
        }
    }
    u
}

/// The natural-interval steps of the nodes `order` (intervals `iv`).
fn interval_section(
    w: &mut Writer,
    order: &[Id],
    iv: &[Interval],
    roots: &[Id],
) -> Result<Vec<String>, LemmaError> {
    let g = w.g;
    let anchor = anchored(g, order, roots);
    let used = uses(g, order);
    let mut conj = Vec::new();
    for &id in order {
        let n = g.node(id);
        let y = iv[id.index()];
        if matches!(n.op, Op::Const(_)) {
            continue;
        }
        if matches!(n.op, Op::Var(_)) {
            check_bounded(g, id, y)?;
            let lo = w.def(format!("l{}", id.0), y.lo);
            let hi = w.def(format!("u{}", id.0), y.hi);
            w.ivt[id.index()] = Some((lo, hi));
            continue;
        }
        check_bounded(g, id, y)?;
        for &c in &n.args[..n.op.arity()] {
            if !matches!(g.node(c).op, Op::Const(_)) {
                check_bounded(g, c, iv[c.index()])?;
            }
        }
        // the node's own end points are written as literals here (a zero stays `0.0`)
        let (la, ua) = w.iv_terms(n.args[0])?;
        let (lb, ub) = if n.op.arity() >= 2 {
            w.iv_terms(n.args[1])?
        } else {
            (ZERO.into(), ZERO.into())
        };
        if !anchor[id.index()] {
            if let Some(k) = linear(g, id) {
                // exact interval image of a linear step (no literal, no check)
                let (l, u) = match k {
                    LinearStep::Add => (add(&la, &lb), add(&ua, &ub)),
                    LinearStep::Sub => (sub(&la, &ub), sub(&ua, &lb)),
                    LinearStep::Neg => (neg(&ua), neg(&la)),
                    LinearStep::Scale(ci) => {
                        let (kv, (xl, xu)) = if ci == 0 {
                            (g.node(n.args[0]).op.const_value(), (lb.clone(), ub.clone()))
                        } else {
                            (g.node(n.args[1]).op.const_value(), (la.clone(), ua.clone()))
                        };
                        let kv = kv.unwrap_or(f64::NAN);
                        let kt = if ci == 0 { la.clone() } else { lb.clone() };
                        if kv >= 0.0 {
                            (mul(&kt, &xl), mul(&kt, &xu))
                        } else if kv < 0.0 {
                            (mul(&kt, &xu), mul(&kt, &xl))
                        } else {
                            return Err(LemmaError::Unsupported {
                                node: id.0,
                                op: "non-finite constant",
                            });
                        }
                    }
                };
                // used once (by a linear step, which uses each operand once): inline
                w.ivt[id.index()] = Some(if used[id.index()] == 1 {
                    (l, u)
                } else {
                    (
                        w.def_term(format!("l{}", id.0), l),
                        w.def_term(format!("u{}", id.0), u),
                    )
                });
                continue;
            }
        }
        let lo = w.def(format!("l{}", id.0), y.lo);
        let hi = w.def(format!("u{}", id.0), y.hi);
        w.ivt[id.index()] = Some((lo.clone(), hi.clone()));
        let (ca, cb) = (n.args[0], n.args[1]);
        let operand = |c: Id, (lo, hi): (String, String)| Operand {
            lo,
            hi,
            iv: iv[c.index()],
            konst: g.node(c).op.const_value(),
        };
        let a = operand(ca, (la, ua));
        let b = if n.op.arity() >= 2 {
            operand(cb, (lb, ub))
        } else {
            Operand {
                lo: lb,
                hi: ub,
                iv: Interval::point(0.0),
                konst: None,
            }
        };
        let mut step = IntervalStep {
            node: id.0,
            lo,
            hi,
            y,
            linear: linear(g, id).is_some(),
            facts: Vec::new(),
            out: Ok(None),
        };
        n.op.apply(&mut step, &[a, b]);
        for f in step.facts {
            w.fact(f);
        }
        if let Some(c) = step.out? {
            conj.push(c);
        }
    }
    Ok(conj)
}

/// An operand of an interval step: its stated interval as SMT terms (`lo`,
/// `hi`: names or, for a constant, its literal), the prover's enclosure of it
/// (`iv`) and its value if it is a constant.
#[derive(Clone, Debug)]
struct Operand {
    lo: String,
    hi: String,
    iv: Interval,
    konst: Option<f64>,
}

/// The interval step of one node as a [`symbolic::op::Domain`]: the node's
/// stated interval (`lo`, `hi` its names, `y` its end points) is given, each
/// op's primitive writes the conjuncts `operands in their intervals ⇒ node in
/// its interval` into `out` (`None`: the end-point facts alone are the step)
/// and the end-point facts it needs into `facts`, or an error. The value
/// returned is the node itself as an operand.
struct IntervalStep {
    node: u32,
    lo: String,
    hi: String,
    y: Interval,
    /// The node is `κ·x` with `κ` a constant ([`linear`]).
    linear: bool,
    facts: Vec<Fact>,
    out: Result<Option<String>, LemmaError>,
}

impl IntervalStep {
    /// `lo <= t <= hi`.
    fn within(&self, t: &str) -> String {
        format!("(<= {} {t}) (<= {t} {})", self.lo, self.hi)
    }

    /// `lo <= l` and `u <= hi`.
    fn ends(&self, l: &str, u: &str) -> String {
        format!("(<= {} {l}) (<= {u} {})", self.lo, self.hi)
    }

    /// Records the step's conjuncts (or error) and returns the node as an operand.
    fn put(&mut self, c: Result<Option<String>, LemmaError>) -> Operand {
        self.out = c;
        Operand {
            lo: self.lo.clone(),
            hi: self.hi.clone(),
            iv: self.y,
            konst: None,
        }
    }

    /// The error for an op (or an operand range) the format does not handle.
    fn unsupported(&self, op: &'static str) -> Result<Option<String>, LemmaError> {
        Err(LemmaError::Unsupported {
            node: self.node,
            op,
        })
    }

    /// `x·y` on a rectangle: `κ·x` by the sign of `κ`, else the four corners.
    fn product(&self, a: &Operand, b: &Operand) -> Result<Option<String>, LemmaError> {
        if !self.linear {
            // x·y on a rectangle: its extremes are at the corners
            let corners = [
                mul(&a.lo, &b.lo),
                mul(&a.lo, &b.hi),
                mul(&a.hi, &b.lo),
                mul(&a.hi, &b.hi),
            ];
            return Ok(Some(
                corners
                    .iter()
                    .map(|t| self.within(t))
                    .collect::<Vec<_>>()
                    .join(" "),
            ));
        }
        // κ·x with κ a constant: [κ lo, κ hi] or [κ hi, κ lo] by the sign of κ
        let (k, x) = if a.konst.is_some() { (a, b) } else { (b, a) };
        let kv = k.konst.unwrap_or(f64::NAN);
        if kv >= 0.0 {
            Ok(Some(self.ends(&mul(&k.lo, &x.lo), &mul(&k.lo, &x.hi))))
        } else if kv < 0.0 {
            Ok(Some(self.ends(&mul(&k.lo, &x.hi), &mul(&k.lo, &x.lo))))
        } else {
            self.unsupported("non-finite constant")
        }
    }

    /// `a^k`: increasing for odd `k > 0`, monotone on an interval without 0,
    /// minimum 0 across 0 for even `k > 0`.
    fn power(&self, a: &Operand, k: i32) -> Result<Option<String>, LemmaError> {
        let cv = a.iv;
        let (pa, pb) = (
            symbolic::smt::power(&a.lo, k),
            symbolic::smt::power(&a.hi, k),
        );
        Ok(Some(if k == 0 {
            self.within("1.0")
        } else if k % 2 != 0 && k > 0 {
            // odd positive powers are increasing
            self.ends(&pa, &pb)
        } else if cv.lo > 0.0 || cv.hi < 0.0 {
            // monotone on an interval without 0: extremes at the ends
            let sign = if cv.lo > 0.0 {
                format!("(< 0.0 {})", a.lo)
            } else {
                format!("(< {} 0.0)", a.hi)
            };
            format!("{sign} {} {}", self.within(&pa), self.within(&pb))
        } else if k > 0 {
            // even power across 0: minimum 0, maximum at an end
            let (lo, hi) = (&self.lo, &self.hi);
            format!("(<= {lo} 0.0) (<= {pa} {hi}) (<= {pb} {hi})")
        } else {
            return self.unsupported("powi (negative, across 0)");
        }))
    }

    /// `tanh` or `exp` (`op`): increasing, so each end follows from an
    /// end-point fact at (a clamp of) the operand's end; `None` if the facts
    /// alone are the step.
    fn monotone(&mut self, op: Op, a: &Operand) -> Result<Option<String>, LemmaError> {
        let fact_fn = op.exp_based().expect("tanh and exp state facts");
        let cv = a.iv;
        let tanh = op == Op::Tanh;
        if !tanh && (cv.lo.abs() > 700.0 || cv.hi.abs() > 700.0) {
            return self.unsupported("exp");
        }
        let clamp = |p: f64| {
            if tanh {
                p.clamp(-TANH_CLAMP, TANH_CLAMP)
            } else {
                p
            }
        };
        let mut parts = Vec::new();
        // lower end: f(p) >= l with p <= the child's lower end (monotone),
        // or, for tanh far left, l <= -1 < tanh
        if tanh && cv.lo < -TANH_CLAMP {
            parts.push(format!("(<= {} (- 1.0))", self.lo));
        } else {
            let p = clamp(cv.lo);
            if p != cv.lo {
                parts.push(format!("(<= {} {})", lit(p), a.lo));
            }
            self.facts.push(Fact {
                op: fact_fn,
                p,
                q: self.y.lo,
                lower: true,
            });
        }
        if tanh && cv.hi > TANH_CLAMP {
            parts.push(format!("(<= 1.0 {})", self.hi));
        } else {
            let p = clamp(cv.hi);
            if p != cv.hi {
                parts.push(format!("(<= {} {})", a.hi, lit(p)));
            }
            self.facts.push(Fact {
                op: fact_fn,
                p,
                q: self.y.hi,
                lower: false,
            });
        }
        if parts.is_empty() {
            return Ok(None); // the facts alone are the step
        }
        Ok(Some(parts.join(" ")))
    }
}

impl symbolic::op::Domain for IntervalStep {
    type Val = Operand;
    fn constant(&mut self, v: f64) -> Operand {
        let e = self.unsupported(Op::constant(v).name());
        self.put(e)
    }
    fn var(&mut self, i: u32) -> Operand {
        let e = self.unsupported(Op::Var(i).name());
        self.put(e)
    }
    fn add(&mut self, a: &Operand, b: &Operand) -> Operand {
        let c = self.ends(&add(&a.lo, &b.lo), &add(&a.hi, &b.hi));
        self.put(Ok(Some(c)))
    }
    fn sub(&mut self, a: &Operand, b: &Operand) -> Operand {
        let c = self.ends(&sub(&a.lo, &b.hi), &sub(&a.hi, &b.lo));
        self.put(Ok(Some(c)))
    }
    fn mul(&mut self, a: &Operand, b: &Operand) -> Operand {
        let c = self.product(a, b);
        self.put(c)
    }
    fn div(&mut self, a: &Operand, b: &Operand) -> Operand {
        // x/y with y of one sign is monotone in each argument: corners
        let (la, ua, lb, ub) = (&a.lo, &a.hi, &b.lo, &b.hi);
        let cs = [
            format!("(/ {la} {lb})"),
            format!("(/ {la} {ub})"),
            format!("(/ {ua} {lb})"),
            format!("(/ {ua} {ub})"),
        ];
        let mut s = format!("(or (< 0.0 {lb}) (< {ub} 0.0))");
        for t in &cs {
            s.push(' ');
            s.push_str(&self.within(t));
        }
        self.put(Ok(Some(s)))
    }
    fn neg(&mut self, a: &Operand) -> Operand {
        let c = self.ends(&format!("(- {})", a.hi), &format!("(- {})", a.lo));
        self.put(Ok(Some(c)))
    }
    fn powi(&mut self, a: &Operand, k: i32) -> Operand {
        let c = self.power(a, k);
        self.put(c)
    }
    fn sqrt(&mut self, a: &Operand) -> Operand {
        if !(a.iv.lo >= 0.0) {
            let e = self.unsupported("sqrt");
            return self.put(e);
        }
        // sqrt is increasing; sqrt(a) >= l  <=  l <= 0 or l^2 <= a
        let (la, ua, lo, hi) = (&a.lo, &a.hi, &self.lo, &self.hi);
        let c = format!(
            "(<= 0.0 {la}) (or (<= {lo} 0.0) (<= (* {lo} {lo}) {la})) (<= 0.0 {hi}) (<= {ua} (* {hi} {hi}))"
        );
        self.put(Ok(Some(c)))
    }
    fn abs(&mut self, a: &Operand) -> Operand {
        let (cv, la, ua, lo, hi) = (a.iv, &a.lo, &a.hi, &self.lo, &self.hi);
        let c = if cv.lo >= 0.0 {
            format!("(<= 0.0 {la}) (<= {lo} {la}) (<= {ua} {hi})")
        } else if cv.hi <= 0.0 {
            format!("(<= {ua} 0.0) (<= {lo} (- {ua})) (<= (- {la}) {hi})")
        } else {
            format!("(<= {lo} 0.0) (<= (- {la}) {hi}) (<= {ua} {hi})")
        };
        self.put(Ok(Some(c)))
    }
    fn tanh(&mut self, a: &Operand) -> Operand {
        let c = self.monotone(Op::Tanh, a);
        self.put(c)
    }
    fn sin(&mut self, _: &Operand) -> Operand {
        let e = self.unsupported(Op::Sin.name());
        self.put(e)
    }
    fn cos(&mut self, _: &Operand) -> Operand {
        let e = self.unsupported(Op::Cos.name());
        self.put(e)
    }
    fn exp(&mut self, a: &Operand) -> Operand {
        let c = self.monotone(Op::Exp, a);
        self.put(c)
    }
}

/// One affine step's deviation `value − L_k = A0 + Σ_j D_j ε_j + noise + w`:
/// `A0`, the `D_j`, the noise bounds (`|noise| ≤ Σ extra`) and `w ∈ [wl, wh]` if any.
type Step = (String, Vec<String>, Vec<String>, Option<(String, String)>);

/// The affine-form steps of every node reachable from `targets`.
fn affine_section(
    w: &mut Writer,
    targets: &[Id],
    bx: &[Interval],
    forms: &[Option<crate::affine::NodeForm>],
    arith: Arith,
) -> Result<Vec<String>, LemmaError> {
    let g = w.g;
    let nv = bx.len();
    let mut conj = Vec::new();
    let form_of = |id: Id| -> Result<&crate::affine::NodeForm, LemmaError> {
        match forms[id.index()].as_ref() {
            Some(f) if !f.fallback && form_finite(&f.form) && f.form.len() == nv + 2 => Ok(f),
            _ => Err(LemmaError::AffineFallback {
                node: id.0,
                op: g.node(id).op.name(),
            }),
        }
    };
    // ε_i = (x_i − m_i)/r_i ∈ [−1, 1] on the box
    let mut var_form = Vec::with_capacity(nv);
    for b in bx {
        let (m, r) = crate::affine::centre_radius(*b);
        conj.push(format!(
            "(<= (- {m} {r}) {}) (<= {} (+ {m} {r}))",
            lit(b.lo),
            lit(b.hi),
            m = lit(m),
            r = lit(r)
        ));
        var_form.push((m, r));
    }
    // Σ|g_j| + e
    let radius = |a: &Aff| -> String {
        let mut t: Vec<String> = a.g.iter().map(|x| abs_term(x)).collect();
        t.push(a.e.clone());
        sum(&t)
    };
    let order = g.reachable(targets);
    let anchor = anchored(g, &order, targets);
    let used = uses(g, &order);
    for id in order {
        let n = g.node(id);
        let rule = n.op.lemma_step();
        match rule {
            LemmaStep::Constant => continue,
            LemmaStep::Variable(i) => {
                let i = i as usize;
                if i >= nv {
                    return Err(LemmaError::Unsupported {
                        node: id.0,
                        op: "variable",
                    });
                }
                let (m, r) = var_form[i];
                let mut gs = vec![ZERO.to_string(); nv];
                let c = w.def(format!("c{}", id.0), m);
                gs[i] = w.def(format!("g{}_{i}", id.0), r);
                w.aff[id.index()] = Some(Aff {
                    c,
                    g: gs,
                    e: ZERO.into(),
                });
                continue;
            }
            LemmaStep::Add
            | LemmaStep::Sub
            | LemmaStep::Neg
            | LemmaStep::Mul
            | LemmaStep::Square
            | LemmaStep::Abs
            | LemmaStep::Tanh
            | LemmaStep::Unsupported => {}
        }
        let fk = form_of(id)?;
        let a = w.aff_terms(n.args[0], nv)?;
        let same = n.op.arity() >= 2 && n.args[0] == n.args[1];
        let b = if n.op.arity() >= 2 {
            w.aff_terms(n.args[1], nv)?
        } else {
            a.clone()
        };
        if !anchor[id.index()] {
            if let Some(lin) = linear(g, id) {
                // exact form of a linear step (no literal, no check):
                // (L_a + h_a) ± (L_b + h_b) = (L_a ± L_b) + (h_a ± h_b), |h_a ± h_b| ≤ e_a + e_b;
                // κ(L_a + h_a) = κL_a + κh_a, |κh_a| ≤ |κ|e_a
                let (c, gs, e) = match lin {
                    LinearStep::Add => (
                        add(&a.c, &b.c),
                        (0..nv).map(|j| add(&a.g[j], &b.g[j])).collect::<Vec<_>>(),
                        add(&a.e, &b.e),
                    ),
                    LinearStep::Sub => (
                        sub(&a.c, &b.c),
                        (0..nv).map(|j| sub(&a.g[j], &b.g[j])).collect(),
                        add(&a.e, &b.e),
                    ),
                    LinearStep::Neg => (
                        neg(&a.c),
                        (0..nv).map(|j| neg(&a.g[j])).collect(),
                        a.e.clone(),
                    ),
                    LinearStep::Scale(ci) => {
                        let (kf, x) = if ci == 0 { (&a, &b) } else { (&b, &a) };
                        let kt = kf.c.clone();
                        (
                            mul(&kt, &x.c),
                            (0..nv).map(|j| mul(&kt, &x.g[j])).collect(),
                            mul(&abs_term(&kt), &x.e),
                        )
                    }
                };
                // used once (by a linear step, which uses each term once): inline
                let k = if used[id.index()] == 1 {
                    Aff { c, g: gs, e }
                } else {
                    Aff {
                        c: w.def_term(format!("c{}", id.0), c),
                        g: gs
                            .into_iter()
                            .enumerate()
                            .map(|(j, t)| w.def_term(format!("g{}_{j}", id.0), t))
                            .collect(),
                        e: w.def_term(format!("e{}", id.0), e),
                    }
                };
                w.aff[id.index()] = Some(k);
                continue;
            }
        }
        let k = Aff {
            c: w.def(format!("c{}", id.0), fk.form[0]),
            g: (0..nv)
                .map(|j| w.def(format!("g{}_{j}", id.0), fk.form[1 + j]))
                .collect(),
            e: w.def(format!("e{}", id.0), fk.form[nv + 1]),
        };
        // value − L_k = A0 + Σ_j D_j ε_j + (noise terms, |·| ≤ extra) + w, w ∈ [wl, wh]
        // a product of a node with itself is its square
        let rule = if same && rule == LemmaStep::Mul {
            LemmaStep::Square
        } else {
            rule
        };
        let (a0, d, extra, wrange): Step = match rule {
            LemmaStep::Add | LemmaStep::Sub => {
                let op = |x: &str, y: &str| {
                    if rule == LemmaStep::Add {
                        add(x, y)
                    } else {
                        sub(x, y)
                    }
                };
                (
                    sub(&op(&a.c, &b.c), &k.c),
                    (0..nv)
                        .map(|j| sub(&op(&a.g[j], &b.g[j]), &k.g[j]))
                        .collect(),
                    vec![a.e.clone(), b.e.clone()],
                    None,
                )
            }
            LemmaStep::Neg => (
                sub(&format!("(- {})", a.c), &k.c),
                (0..nv)
                    .map(|j| {
                        let na = if is_zero(&a.g[j]) {
                            ZERO.to_string()
                        } else {
                            format!("(- {})", a.g[j])
                        };
                        sub(&na, &k.g[j])
                    })
                    .collect(),
                vec![a.e.clone()],
                None,
            ),
            LemmaStep::Square => {
                // y² = c² + 2c·p + p², p = Σ g ε + h, p² ∈ [0, r²]
                let ra = radius(&a);
                let wh = mul(&ra, &ra);
                (
                    sub(&mul(&a.c, &a.c), &k.c),
                    (0..nv)
                        .map(|j| sub(&mul(&mul("2.0", &a.c), &a.g[j]), &k.g[j]))
                        .collect(),
                    vec![mul(&mul("2.0", &abs_term(&a.c)), &a.e)],
                    (!is_zero(&wh)).then(|| (ZERO.to_string(), wh)),
                )
            }
            LemmaStep::Mul => {
                // y_a y_b = c_a c_b + c_a q + c_b p + p q, |p q| ≤ r_a r_b
                let (ra, rb) = (radius(&a), radius(&b));
                let m = mul(&ra, &rb);
                (
                    sub(&mul(&a.c, &b.c), &k.c),
                    (0..nv)
                        .map(|j| sub(&add(&mul(&a.c, &b.g[j]), &mul(&b.c, &a.g[j])), &k.g[j]))
                        .collect(),
                    vec![mul(&abs_term(&a.c), &b.e), mul(&abs_term(&b.c), &a.e)],
                    (!is_zero(&m)).then(|| (format!("(- {m})"), m)),
                )
            }
            LemmaStep::Abs => {
                // only with the child's range on one side of 0 (else the form fell back)
                let fa = form_of(n.args[0])?;
                let rng = crate::affine::form_range(&fa.form);
                let ra = radius(&a);
                let (sign, neg) = if rng.lo > 0.0 {
                    (format!("(< 0.0 {})", sub(&a.c, &ra)), false)
                } else if rng.hi < 0.0 {
                    (format!("(< {} 0.0)", add(&a.c, &ra)), true)
                } else {
                    return Err(LemmaError::AffineFallback {
                        node: id.0,
                        op: "abs",
                    });
                };
                conj.push(sign);
                let s = |t: &str| {
                    if neg && !is_zero(t) {
                        format!("(- {t})")
                    } else {
                        t.to_string()
                    }
                };
                (
                    sub(&s(&a.c), &k.c),
                    (0..nv).map(|j| sub(&s(&a.g[j]), &k.g[j])).collect(),
                    vec![a.e.clone()],
                    None,
                )
            }
            LemmaStep::Tanh => {
                let fa = form_of(n.args[0])?;
                let st = arith.tanh_step(&fa.form);
                let ca = fa.form[0];
                let ok = [
                    st.range.lo,
                    st.range.hi,
                    st.t.lo,
                    st.t.hi,
                    st.fc.lo,
                    st.fc.hi,
                    st.alpha,
                    st.delta,
                ]
                .iter()
                .all(|v| v.is_finite());
                if !ok || ca.abs() > TANH_CLAMP {
                    return Err(LemmaError::Unsupported {
                        node: id.0,
                        op: "tanh (affine)",
                    });
                }
                let ra = w.def_term(format!("r{}", id.0), radius(&a));
                // (range) the argument's values lie in R
                conj.push(format!(
                    "(<= {} {}) (<= {} {})",
                    lit(st.range.lo),
                    sub(&a.c, &ra),
                    add(&a.c, &ra),
                    lit(st.range.hi)
                ));
                // (D) 1 − u² ∈ [α − δ, α + δ] for u = tanh(s), s ∈ R, u ∈ [tl, th]
                let tl = if st.range.lo < -TANH_CLAMP {
                    "(- 1.0)".to_string()
                } else {
                    w.fact(Fact {
                        op: FactFn::Tanh,
                        p: st.range.lo,
                        q: st.t.lo,
                        lower: true,
                    });
                    lit(st.t.lo)
                };
                let th = if st.range.hi > TANH_CLAMP {
                    "1.0".to_string()
                } else {
                    w.fact(Fact {
                        op: FactFn::Tanh,
                        p: st.range.hi,
                        q: st.t.hi,
                        lower: false,
                    });
                    lit(st.t.hi)
                };
                let (al, de) = (lit(st.alpha), lit(st.delta));
                let min_sq = if !(st.range.lo < -TANH_CLAMP) && st.t.lo >= 0.0 {
                    format!("(<= 0.0 {tl}) (<= (- 1.0 (* {tl} {tl})) (+ {al} {de}))")
                } else if !(st.range.hi > TANH_CLAMP) && st.t.hi <= 0.0 {
                    format!("(<= {th} 0.0) (<= (- 1.0 (* {th} {th})) (+ {al} {de}))")
                } else {
                    format!("(<= 1.0 (+ {al} {de}))")
                };
                conj.push(format!(
                        "(<= (- {al} {de}) (- 1.0 (* {tl} {tl}))) (<= (- {al} {de}) (- 1.0 (* {th} {th}))) {min_sq}"
                    ));
                // tanh(c_a) ∈ fc (facts at the centre)
                for (q, lower) in [(st.fc.lo, true), (st.fc.hi, false)] {
                    w.fact(Fact {
                        op: FactFn::Tanh,
                        p: ca,
                        q,
                        lower,
                    });
                }
                // (MVT) tanh(y) − L_k ∈ [fc.lo − c_k, fc.hi − c_k] + Σ (α g_a − g_k) ε
                //        + α h_a + θ p, |θ| ≤ δ, |p| ≤ r_a
                let d: Vec<String> = (0..nv).map(|j| sub(&mul(&al, &a.g[j]), &k.g[j])).collect();
                let mut t: Vec<String> = d.iter().map(|x| abs_term(x)).collect();
                t.push(mul(&lit(st.alpha.abs()), &a.e));
                t.push(mul(&de, &ra));
                let s = w.def_term(format!("s{}", id.0), sum(&t));
                conj.push(format!(
                    "(<= {} {}) (<= (- {}) {})",
                    add(&sub(&lit(st.fc.hi), &k.c), &s),
                    k.e,
                    k.e,
                    sub(&sub(&lit(st.fc.lo), &k.c), &s)
                ));
                w.aff[id.index()] = Some(k);
                continue;
            }
            // leaves were handled above
            LemmaStep::Constant | LemmaStep::Variable(_) | LemmaStep::Unsupported => {
                return Err(LemmaError::Unsupported {
                    node: id.0,
                    op: n.op.name(),
                });
            }
        };
        let mut t: Vec<String> = d.iter().map(|x| abs_term(x)).collect();
        t.extend(extra);
        match wrange {
            None => {
                // |A0| + Σ|D_j| + extra ≤ e_k
                t.push(abs_term(&a0));
                conj.push(format!("(<= {} {})", sum(&t), k.e));
            }
            Some((wl, wh)) => {
                // A0 + S + wh ≤ e_k and −e_k ≤ A0 − S + wl
                let s = w.def_term(format!("s{}", id.0), sum(&t));
                let a0 = w.def_term(format!("d{}", id.0), a0);
                conj.push(format!(
                    "(<= {} {}) (<= (- {}) {})",
                    sum(&[a0.clone(), s.clone(), wh]),
                    k.e,
                    k.e,
                    add(&sub(&a0, &s), &wl)
                ));
            }
        }
        w.aff[id.index()] = Some(k);
    }
    Ok(conj)
}

/// Where the stated numbers come from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Arith {
    /// The prover's own intervals and affine forms (53-bit numbers).
    Prover,
    /// Re-evaluated with numbers rounded to this many bits ([`super::quantized`]).
    Short(u32),
}

impl Arith {
    fn tanh_step(self, x: &[f64]) -> crate::affine::TanhStep {
        match self {
            Arith::Prover => crate::affine::tanh_step(x),
            Arith::Short(b) => super::quantized::tanh_step(x, b),
        }
    }

    fn intervals(self, g: &Graph, targets: &[Id], bx: &[Interval]) -> Vec<Interval> {
        match self {
            Arith::Prover => node_intervals(g, targets, bx).1,
            Arith::Short(b) => super::quantized::intervals(g, targets, bx, b),
        }
    }

    fn forms(
        self,
        g: &Graph,
        targets: &[Id],
        bx: &[Interval],
    ) -> Vec<Option<crate::affine::NodeForm>> {
        match self {
            Arith::Prover => super::lemmas::forms_by_id(g, targets, bx),
            Arith::Short(b) => super::quantized::forms(g, targets, bx, b),
        }
    }
}

/// Ground lemmas proving `roots[k] < 0` for every `k` in `need` on the box,
/// each root by natural intervals if they prove it, else by its affine form;
/// with short numbers ([`Arith::Short`]) where they prove every root, else
/// with the prover's own. Fails (so the caller refines) if neither proves a root.
pub fn box_lemmas(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    bx: &[Interval],
    comments: &[String],
) -> Result<(BoxLemmas, Vec<RootArgument>), LemmaError> {
    match box_lemmas_with(
        g,
        roots,
        need,
        bx,
        comments,
        Arith::Short(super::quantized::BITS),
    ) {
        Ok(l) => Ok(l),
        Err(_) => box_lemmas_with(g, roots, need, bx, comments, Arith::Prover),
    }
}

/// [`box_lemmas`] with the numbers from `arith` only.
pub fn box_lemmas_with(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    bx: &[Interval],
    comments: &[String],
    arith: Arith,
) -> Result<(BoxLemmas, Vec<RootArgument>), LemmaError> {
    let targets: Vec<Id> = need.iter().map(|&k| roots[k]).collect();
    let iv = arith.intervals(g, &targets, bx);
    let mut how = Vec::new();
    let mut forms: Option<Vec<Option<crate::affine::NodeForm>>> = None;
    for &k in need {
        let r = roots[k];
        if iv[r.index()].hi < 0.0 {
            how.push(RootArgument::Interval);
            continue;
        }
        let fs = forms.get_or_insert_with(|| arith.forms(g, &targets, bx));
        let hi = match fs[r.index()].as_ref() {
            Some(f) if !f.fallback && form_finite(&f.form) => crate::affine::form_range(&f.form).hi,
            _ => f64::NAN,
        };
        if !(hi < 0.0) {
            return Err(LemmaError::NotProved {
                root: k,
                upper: iv[r.index()].hi.min(hi),
            });
        }
        how.push(RootArgument::Affine);
    }
    let l = assemble(
        g,
        roots,
        need,
        &how,
        &iv,
        forms.as_deref(),
        bx,
        comments,
        arith,
    )?;
    Ok((l, how))
}

/// Ground lemma text for `roots[k] < 0`, `k` in `need`, each root by natural
/// intervals or by affine forms as `how` says (`iv`: the stated intervals by
/// node id; `forms`: the stated affine forms by node id; `arith`: where they
/// come from, for the tanh steps).
#[allow(clippy::too_many_arguments)]
pub(super) fn assemble(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    how: &[RootArgument],
    iv: &[Interval],
    forms: Option<&[Option<crate::affine::NodeForm>]>,
    bx: &[Interval],
    comments: &[String],
    arith: Arith,
) -> Result<BoxLemmas, LemmaError> {
    let pick = |want: RootArgument| -> Vec<Id> {
        need.iter()
            .zip(how)
            .filter(|(_, h)| **h == want)
            .map(|(&k, _)| roots[k])
            .collect()
    };
    let (iv_roots, af_roots) = (pick(RootArgument::Interval), pick(RootArgument::Affine));
    let mut w = Writer::new(g);
    let mut cond = Vec::new();
    if !iv_roots.is_empty() {
        let order = g.reachable(&iv_roots);
        let c = interval_section(&mut w, &order, iv, &iv_roots)?;
        w.section(
            "interval steps: children in their intervals => node in its interval",
            c,
        );
        for &r in &iv_roots {
            cond.push(format!("(< {} 0.0)", w.iv_terms(r)?.1));
        }
    }
    if !af_roots.is_empty() {
        let Some(fs) = forms else {
            return Err(LemmaError::AffineFallback {
                node: af_roots[0].0,
                op: "root",
            });
        };
        let c = affine_section(&mut w, &af_roots, bx, fs, arith)?;
        w.section(
            "affine steps: eps in [-1, 1]; children within their forms => node within its form",
            c,
        );
        for &r in &af_roots {
            // value ≤ c + Σ|g_j| + e < 0
            let a = w.aff_terms(r, bx.len())?;
            let mut t: Vec<String> = a.g.iter().map(|x| abs_term(x)).collect();
            t.push(a.e.clone());
            cond.push(format!("(< {} 0.0)", add(&a.c, &sum(&t))));
        }
    }
    w.section(format!("conditions: roots {need:?} < 0 on the box"), cond);
    let (body, checks, facts) = w.render(comments);
    let names: Vec<&str> = how
        .iter()
        .map(|h| match h {
            RootArgument::Interval => "interval",
            RootArgument::Affine => "affine",
        })
        .collect();
    let numbers = match arith {
        Arith::Prover => "the prover's numbers".to_string(),
        Arith::Short(b) => format!("{b}-bit numbers"),
    };
    Ok(BoxLemmas {
        text: file_text(&body),
        checks,
        facts,
        claim: format!("condition roots {need:?} < 0 on the box (by {names:?}, {numbers})"),
    })
}

/// Ground lemma text for a box inside the excluded ball: `Σ max(lo², hi²) < r²`.
pub fn excluded_box(bx: &[Interval], r: f64, comments: &[String]) -> BoxLemmas {
    let terms: Vec<String> = bx
        .iter()
        .map(|b| {
            let (l, h) = (lit(b.lo), lit(b.hi));
            format!("(ite (<= (* {l} {l}) (* {h} {h})) (* {h} {h}) (* {l} {l}))")
        })
        .collect();
    let rr = lit(r);
    let mut s = String::new();
    for c in comments {
        let _ = writeln!(s, "; {c}");
    }
    let _ = writeln!(
        s,
        "; the box lies inside the excluded ball: sum of max(lo^2, hi^2) < r^2\n(push 1)\n(assert (not (< {} (* {rr} {rr}))))\n(check-sat)\n(pop 1)",
        sum(&terms)
    );
    BoxLemmas {
        text: file_text(&s),
        checks: 1,
        facts: 0,
        claim: format!("box inside the open ball of radius {r}"),
    }
}

/// Ground lemmas proving `roots[k] < 0` for `k` in `need` by the given affine
/// forms alone, taken as given (no check in Rust that they prove anything):
/// for tests, where wrong forms must be refuted by the solver. `arith` says
/// how the forms were made (its tanh steps are re-derived from the operands'
/// forms the same way).
pub fn box_lemmas_affine(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    bx: &[Interval],
    forms: &[Option<crate::affine::NodeForm>],
    comments: &[String],
    arith: Arith,
) -> Result<BoxLemmas, LemmaError> {
    let how = vec![RootArgument::Affine; need.len()];
    assemble(g, roots, need, &how, &[], Some(forms), bx, comments, arith)
}

/// Ground lemmas proving `roots[k] < 0` for `k` in `need` by the given
/// natural intervals (by node id), taken as given: for tests, where wrong
/// intervals must be refuted by the solver.
pub fn box_lemmas_intervals(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    bx: &[Interval],
    iv: &[Interval],
    comments: &[String],
) -> Result<BoxLemmas, LemmaError> {
    let targets: Vec<Id> = need.iter().map(|&k| roots[k]).collect();
    let order = g.reachable(&targets);
    let mut w = Writer::new(g);
    let c = interval_section(&mut w, &order, iv, &targets)?;
    w.section("interval steps (given intervals)", c);
    let cond = targets
        .iter()
        .map(|&r| Ok(format!("(< {} 0.0)", w.iv_terms(r)?.1)))
        .collect::<Result<Vec<String>, LemmaError>>()?;
    w.section("conditions", cond);
    let _ = bx;
    let (body, checks, facts) = w.render(comments);
    Ok(BoxLemmas {
        text: file_text(&body),
        checks,
        facts,
        claim: format!("condition roots {need:?} < 0 on the box (by given intervals)"),
    })
}
