//! Per-box lemma files: the natural-interval argument of one leaf box,
//! written as many tiny SMT queries whose `unsat` answers together prove the box.
//!
//! See the [module docs](super) for the soundness argument. One file per box:
//!
//! 1. header: `(set-logic QF_UFNRA)`, the generic constants `c0 c1 s e f`,
//!    the uninterpreted functions `f_tanh f_exp`;
//! 2. per end-point fact (tanh/exp at a rational point): a ground query whose
//!    hypotheses are the Taylor facts (E1)/(E2) and whose negated goal is the fact;
//! 3. per IR node reachable from the proved roots: "children in their
//!    intervals ⇒ node in its interval" (one operation; for tanh/exp the
//!    end-point facts and two monotonicity instances are hypotheses);
//! 4. per proved condition: "root in its interval ⇒ root < 0";
//!    or, for an excluded box, "x in box ⇒ ‖x‖² < r²".
//!
//! Each query sits between `(push 1)` and `(pop 1)` and ends with `(check-sat)`.

// negated comparisons are deliberate: a NaN bound must never count as proved
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use symbolic::op::{IntervalBox, LemmaStep};
use symbolic::smt::lit;
use symbolic::{Graph, Id, Interval, Op};

/// Why a box has no lemma file.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LemmaError {
    /// Natural interval evaluation does not prove the box (refine it).
    #[error(
        "natural interval evaluation does not prove the box (root {root}: upper bound {upper})"
    )]
    NotProved {
        /// Index of the failing condition root.
        root: usize,
        /// Its interval's upper bound.
        upper: f64,
    },
    /// A node's interval is unbounded or NaN.
    #[error("node {node} ({op}): interval [{lo}, {hi}] is not bounded")]
    Unbounded {
        /// Node id.
        node: u32,
        /// Op name.
        op: &'static str,
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
    /// The affine form of a node fell back to an interval enclosure (no affine lemma form).
    #[error("node {node} ({op}): affine form fell back to its interval enclosure")]
    AffineFallback {
        /// Node id.
        node: u32,
        /// Op name.
        op: &'static str,
    },
    /// An op with no lemma form (sin, cos; sqrt of a possibly negative argument).
    #[error("node {node}: no lemma form for '{op}' on this box")]
    Unsupported {
        /// Node id.
        node: u32,
        /// Op name.
        op: &'static str,
    },
}

/// The natural interval of every node reachable from `roots` over the box
/// (same evaluation as [`Graph::eval_interval`], all nodes kept).
pub fn node_intervals(g: &Graph, roots: &[Id], bx: &[Interval]) -> (Vec<Id>, Vec<Interval>) {
    let order = g.reachable(roots);
    let mut val = vec![Interval::ENTIRE; g.len()];
    for &id in &order {
        let n = g.node(id);
        let args = [val[n.args[0].index()], val[n.args[1].index()]];
        val[id.index()] = n.op.apply(&mut IntervalBox(bx), &args);
    }
    (order, val)
}

/// A lemma file for one box.
#[derive(Clone, Debug, PartialEq)]
pub struct BoxLemmas {
    /// The SMT-LIB text.
    pub text: String,
    /// Number of `(check-sat)` commands (all must answer `unsat`).
    pub checks: usize,
    /// Number of end-point facts among them.
    pub facts: usize,
    /// What the file proves, in words.
    pub claim: String,
}

/// Degree `n` of the Taylor polynomial for `G = exp(x)`, `x ≥ 0`, such that
/// the remainder bound `x^{n+1}/(n+1)!·G` is below `tol/2` (estimated in
/// f64; the SMT check is what decides). Capped at 800.
fn taylor_degree(x: f64, tol: f64) -> usize {
    // Lagrange: 0 <= G - T_n(x) <= G·R_n(x); stop when G·R_n(x) < tol/2
    let g = x.exp();
    let mut r = 1.0f64; // R_{n}(x) = x^{n+1}/(n+1)!, starting at n = -1
    for n in 0..800usize {
        r *= x / (n as f64 + 1.0);
        if r * g < tol * 0.5 || r == 0.0 {
            return n;
        }
    }
    800
}

/// `T_n(x) = Σ_{k≤n} x^k/k!` in Horner form over the exact literal `x`.
fn taylor_term(x: &str, n: usize) -> String {
    // 1 + x(1 + x/2(1 + x/3(...)))
    let mut s = "1.0".to_string();
    for k in (1..=n).rev() {
        s = format!("(+ 1.0 (* (/ {x} {k}.0) {s}))");
    }
    s
}

/// `x^{n+1}/(n+1)!` over the exact literal `x`.
fn remainder_term(x: &str, n: usize) -> String {
    let factors: Vec<String> = (1..=n + 1).map(|k| format!("(/ {x} {k}.0)")).collect();
    if factors.len() == 1 {
        factors[0].clone()
    } else {
        format!("(* {})", factors.join(" "))
    }
}

/// Hypotheses enclosing `E = exp(x)` for the exact f64 `x` (using `F = exp(-x)`
/// when `x < 0`), from the written-down facts (E1), (E2), (E3). `tol` sets the degree.
fn exp_enclosure(x: f64, tol: f64) -> String {
    let ax = x.abs();
    let n = taylor_degree(ax, tol);
    let xs = lit(ax);
    let t = taylor_term(&xs, n);
    let r = remainder_term(&xs, n);
    // G = exp(|x|): T_n ≤ G, G(1 − R) ≤ T_n
    let g = if x >= 0.0 { "e" } else { "f" };
    let mut s = format!("(assert (<= {t} {g}))\n(assert (<= (* {g} (- 1.0 {r})) {t}))\n");
    if x < 0.0 {
        s.push_str("(assert (= (* e f) 1.0))\n(assert (> f 0.0))\n");
    }
    s
}

/// The functions facts are stated about: the increasing transcendental ops
/// whose lemmas go through `exp` (tanh and exp itself).
pub(super) use symbolic::op::ExpBased as FactFn;

/// A fact `f(p) ≥ q` (lower) or `f(p) ≤ q` (upper) for `f` = tanh or exp.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub(super) struct Fact {
    pub(super) op: FactFn,
    pub(super) p: f64,
    pub(super) q: f64,
    pub(super) lower: bool,
}

impl Fact {
    pub(super) fn key(&self) -> (u8, u64, u64, bool) {
        let o = match self.op {
            FactFn::Tanh => 0,
            FactFn::Exp => 1,
        };
        (o, self.p.to_bits(), self.q.to_bits(), self.lower)
    }

    pub(super) fn uf(&self) -> &'static str {
        self.op.op().uf_name().unwrap_or("f_unknown")
    }

    /// As an assertion about the uninterpreted function.
    fn axiom(&self) -> String {
        let rel = if self.lower { ">=" } else { "<=" };
        format!(
            "(assert ({rel} ({} {}) {}))\n",
            self.uf(),
            lit(self.p),
            lit(self.q)
        )
    }

    /// `(x, tol)`: the exponent `x` with `f(p)` a function of `exp(x)`
    /// (`x = 2p` for tanh, exact: doubling an f64 is exact below overflow;
    /// `x = p` for exp) and the precision needed on `G = exp(|x|)` for the
    /// fact to follow from the Taylor enclosure of `G` (an f64 estimate; the
    /// solver's check is what decides).
    pub(super) fn plan(&self) -> (f64, f64) {
        let (x, slack) = match self.op {
            FactFn::Tanh => (2.0 * self.p, (self.p.tanh() - self.q).abs()),
            FactFn::Exp => (self.p, (self.p.exp() - self.q).abs()),
        };
        let slack = slack.max(f64::MIN_POSITIVE * 1e10);
        let e = x.exp();
        let g = x.abs().exp();
        // precision needed on G = exp(|x|): d tanh/dE = 2/(E+1)^2, dE/dG = 1 or 1/G^2
        let per_e = match self.op {
            FactFn::Tanh => slack * (e + 1.0) * (e + 1.0) / 16.0,
            FactFn::Exp => slack / 8.0,
        };
        (x, if x < 0.0 { per_e * g * g } else { per_e })
    }

    /// The query that justifies it (unsat = the fact holds).
    fn query(&self) -> String {
        let rel = if self.lower { ">=" } else { "<=" };
        let value = match self.op {
            FactFn::Tanh => "(- 1.0 (/ 2.0 (+ e 1.0)))",
            FactFn::Exp => "e",
        };
        let (x, tol) = self.plan();
        let mut s = String::new();
        let _ = writeln!(
            s,
            "; fact: {}({:e}) {rel} {:e}  (Taylor facts E1-E3 at x = {:e})",
            self.uf(),
            self.p,
            self.q,
            x
        );
        s.push_str("(push 1)\n");
        s.push_str(&exp_enclosure(x, tol));
        let _ = writeln!(s, "(assert (not ({rel} {value} {})))", lit(self.q));
        s.push_str("(check-sat)\n(pop 1)\n");
        s
    }
}

/// Largest |argument| at which a tanh end-point fact is stated; beyond it the
/// fact is taken at ±TANH_CLAMP and carried over by monotonicity.
pub const TANH_CLAMP: f64 = 40.0;

fn bounds_on(sym: &str, iv: Interval) -> String {
    format!(
        "(assert (<= {} {sym}))\n(assert (<= {sym} {}))\n",
        lit(iv.lo),
        lit(iv.hi)
    )
}

pub(super) fn check_bounded(g: &Graph, id: Id, iv: Interval) -> Result<(), LemmaError> {
    if iv.lo.is_finite() && iv.hi.is_finite() && iv.lo <= iv.hi {
        Ok(())
    } else {
        Err(LemmaError::Unbounded {
            node: id.0,
            op: g.node(id).op.name(),
            lo: iv.lo,
            hi: iv.hi,
        })
    }
}

/// File header shared by all lemma files.
fn header(comments: &[String]) -> String {
    let mut s = String::new();
    for c in comments {
        let _ = writeln!(s, "; {c}");
    }
    s.push_str("(set-logic QF_UFNRA)\n");
    for c in ["c0", "c1", "s", "e", "f"] {
        let _ = writeln!(s, "(declare-fun {c} () Real)");
    }
    s.push_str("(declare-fun f_tanh (Real) Real)\n(declare-fun f_exp (Real) Real)\n");
    s
}

/// Lemma file for a box inside the excluded ball: `x ∈ box ⇒ ‖x‖² < r²`.
pub fn excluded_box_lemmas(g: &Graph, bx: &[Interval], r: f64, comments: &[String]) -> BoxLemmas {
    let mut s = header(comments);
    let mut decl = String::new();
    let mut body = String::new();
    let mut sq = Vec::new();
    for (i, iv) in bx.iter().enumerate() {
        let v = symbolic::smt::var_symbol(g, i as u32);
        let _ = writeln!(decl, "(declare-fun {v} () Real)");
        body.push_str(&bounds_on(&v, *iv));
        sq.push(format!("(* {v} {v})"));
    }
    s.push_str(&decl);
    s.push_str("; lemma: the box lies inside the excluded ball\n(push 1)\n");
    s.push_str(&body);
    let _ = writeln!(
        s,
        "(assert (>= (+ 0.0 {}) (* {r} {r})))",
        sq.join(" "),
        r = lit(r)
    );
    s.push_str("(check-sat)\n(pop 1)\n(exit)\n");
    BoxLemmas {
        text: s,
        checks: 1,
        facts: 0,
        claim: format!("box inside the open ball of radius {r}"),
    }
}

/// Lemma file proving `roots[k] < 0` for every `k` in `need` on the box by
/// natural interval evaluation. Fails (so the caller refines) if the
/// intervals do not prove it.
#[allow(clippy::needless_late_init)]
pub fn box_lemmas(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    bx: &[Interval],
    comments: &[String],
) -> Result<BoxLemmas, LemmaError> {
    let targets: Vec<Id> = need.iter().map(|&k| roots[k]).collect();
    let (order, iv) = node_intervals(g, &targets, bx);
    for &k in need {
        let hi = iv[roots[k].index()].hi;
        if !(hi < 0.0) {
            return Err(LemmaError::NotProved { root: k, upper: hi });
        }
    }
    let mut facts: BTreeMap<(u8, u64, u64, bool), Fact> = BTreeMap::new();
    let mut lemmas = String::new();
    let mut checks = interval_section(g, &order, &iv, &mut facts, &mut lemmas)?;
    let mut s = header(comments);
    for i in 0..g.num_vars() as u32 {
        // variables only appear through c0/c1 bounds; declared for readability
        let _ = writeln!(s, "; variable {} = {}", i, symbolic::smt::var_symbol(g, i));
    }
    let nfacts = facts.len();
    if nfacts > 0 {
        s.push_str("; ---- end-point facts about tanh/exp (justified by Taylor facts E1-E3)\n");
        for f in facts.values() {
            s.push_str(&f.query());
        }
    }
    s.push_str("; ---- node lemmas (children in their intervals => node in its interval)\n");
    s.push_str(&lemmas);
    s.push_str("; ---- conditions\n");
    for &k in need {
        let r = iv[roots[k].index()];
        let _ = writeln!(
            s,
            "; condition root {k} < 0 from its interval [{}, {}]",
            r.lo, r.hi
        );
        s.push_str("(push 1)\n");
        s.push_str(&bounds_on("c0", r));
        s.push_str("(assert (not (< c0 0.0)))\n(check-sat)\n(pop 1)\n");
        checks += 1;
    }
    s.push_str("(exit)\n");
    Ok(BoxLemmas {
        text: s,
        checks: checks + nfacts,
        facts: nfacts,
        claim: format!("condition roots {need:?} < 0 on the box"),
    })
}

pub(super) type FactMap = BTreeMap<(u8, u64, u64, bool), Fact>;

/// An operand of a node query: the child's id and the generic constant
/// (`c0`, `c1`) that stands for it in the query.
#[derive(Clone, Copy, Debug)]
struct Child {
    id: Id,
    sym: &'static str,
}

/// The natural-interval query of one node as a [`symbolic::op::Domain`]:
/// each op's primitive writes the hypotheses (the children in their
/// intervals, the end-point facts it uses) into `hyp`, the node's value as a
/// term of its children into `expr`, the facts it states into `facts`, or an
/// error. The value returned is the node itself as an operand.
struct NodeQuery<'a> {
    g: &'a Graph,
    iv: &'a [Interval],
    node: Id,
    hyp: String,
    facts: Vec<Fact>,
    expr: Result<String, LemmaError>,
}

impl NodeQuery<'_> {
    /// A child as a term: a constant's exact literal, or the generic constant
    /// `sym` with its interval as hypotheses.
    fn child(&mut self, c: &Child) -> Result<String, LemmaError> {
        if let Op::Const(bits) = self.g.node(c.id).op {
            return Ok(lit(f64::from_bits(bits)));
        }
        let cv = self.iv[c.id.index()];
        check_bounded(self.g, c.id, cv)?;
        self.hyp.push_str(&bounds_on(c.sym, cv));
        Ok(c.sym.to_string())
    }

    /// The node's own interval must be bounded.
    fn bounded(&self) -> Result<(), LemmaError> {
        check_bounded(self.g, self.node, self.iv[self.node.index()])
    }

    /// The error for an op (or an operand range) the format does not handle.
    fn unsupported(&self, op: &'static str) -> Result<String, LemmaError> {
        Err(LemmaError::Unsupported {
            node: self.node.0,
            op,
        })
    }

    /// Records the node's term (or error) and returns the node as an operand.
    fn put(&mut self, e: Result<String, LemmaError>) -> Child {
        self.expr = e;
        Child {
            id: self.node,
            sym: "",
        }
    }

    /// `(op a b)` for the arithmetic ops.
    fn binary(&mut self, op: Op, a: &Child, b: &Child) -> Result<String, LemmaError> {
        self.bounded()?;
        let a = self.child(a)?;
        let b = self.child(b)?;
        Ok(format!("({} {a} {b})", op.smt_name().unwrap_or("?")))
    }

    /// A unary op whose term is `f(a)` of the child's term.
    fn unary(&mut self, a: &Child, f: impl Fn(&str) -> String) -> Result<String, LemmaError> {
        self.bounded()?;
        let a = self.child(a)?;
        Ok(f(&a))
    }

    /// `sqrt(a)` as the non-negative `s` with `s² = a`.
    fn root(&mut self, a: &Child) -> Result<String, LemmaError> {
        self.bounded()?;
        let cv = self.iv[a.id.index()];
        if !(cv.lo >= 0.0) {
            return self.unsupported("sqrt");
        }
        let a = self.child(a)?;
        let _ = writeln!(self.hyp, "(assert (>= s 0.0))\n(assert (= (* s s) {a}))");
        Ok("s".into())
    }

    /// `tanh` or `exp` (`op`) as an uninterpreted function with its range and
    /// the end-point facts at (a clamp of) the child's ends, carried by
    /// monotonicity.
    fn monotone(&mut self, op: Op, c: &Child) -> Result<String, LemmaError> {
        let fact_fn = op.exp_based().expect("tanh and exp state facts");
        let tanh = op == Op::Tanh;
        self.bounded()?;
        let y = self.iv[self.node.index()];
        let cv = self.iv[c.id.index()];
        check_bounded(self.g, c.id, cv)?;
        let a = self.child(c)?;
        let f = if tanh { "f_tanh" } else { "f_exp" };
        // Facts are stated at p_lo <= cv.lo and p_hi >= cv.hi. For tanh,
        // an end beyond ±40 uses the fact at ±40 (monotonicity carries it)
        // or, on the far side, only the range fact -1 < tanh < 1.
        if !tanh && (cv.lo.abs() > 700.0 || cv.hi.abs() > 700.0) {
            return self.unsupported("exp");
        }
        let range = if tanh {
            format!("(assert (< (- 1.0) ({f} {a})))\n(assert (< ({f} {a}) 1.0))\n")
        } else {
            format!("(assert (< 0.0 ({f} {a})))\n")
        };
        self.hyp.push_str(&range);
        let clamp = |p: f64| {
            if tanh {
                p.clamp(-TANH_CLAMP, TANH_CLAMP)
            } else {
                p
            }
        };
        let lower_needed = !(tanh && cv.lo < -TANH_CLAMP);
        let upper_needed = !(tanh && cv.hi > TANH_CLAMP);
        if lower_needed {
            let p = clamp(cv.lo);
            let fact = Fact {
                op: fact_fn,
                p,
                q: y.lo,
                lower: true,
            };
            self.hyp.push_str(&fact.axiom());
            let l = lit(p);
            let _ = writeln!(
                self.hyp,
                "(assert (=> (<= {l} {a}) (<= ({f} {l}) ({f} {a}))))"
            );
            self.facts.push(fact);
        }
        if upper_needed {
            let p = clamp(cv.hi);
            let fact = Fact {
                op: fact_fn,
                p,
                q: y.hi,
                lower: false,
            };
            self.hyp.push_str(&fact.axiom());
            let h = lit(p);
            let _ = writeln!(
                self.hyp,
                "(assert (=> (<= {a} {h}) (<= ({f} {a}) ({f} {h}))))"
            );
            self.facts.push(fact);
        }
        Ok(format!("({f} {a})"))
    }
}

impl symbolic::op::Domain for NodeQuery<'_> {
    type Val = Child;
    fn constant(&mut self, v: f64) -> Child {
        let e = self.unsupported(Op::constant(v).name());
        self.put(e)
    }
    fn var(&mut self, i: u32) -> Child {
        let e = self.unsupported(Op::Var(i).name());
        self.put(e)
    }
    fn add(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Add, a, b);
        self.put(e)
    }
    fn sub(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Sub, a, b);
        self.put(e)
    }
    fn mul(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Mul, a, b);
        self.put(e)
    }
    fn div(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Div, a, b);
        self.put(e)
    }
    fn neg(&mut self, a: &Child) -> Child {
        let e = self.unary(a, |a| format!("(- {a})"));
        self.put(e)
    }
    fn powi(&mut self, a: &Child, k: i32) -> Child {
        let e = self.unary(a, |a| symbolic::smt::power(a, k));
        self.put(e)
    }
    fn sqrt(&mut self, a: &Child) -> Child {
        let e = self.root(a);
        self.put(e)
    }
    fn abs(&mut self, a: &Child) -> Child {
        let e = self.unary(a, |a| format!("(ite (>= {a} 0.0) {a} (- {a}))"));
        self.put(e)
    }
    fn tanh(&mut self, a: &Child) -> Child {
        let e = self.monotone(Op::Tanh, a);
        self.put(e)
    }
    fn sin(&mut self, _: &Child) -> Child {
        let e = self.unsupported(Op::Sin.name());
        self.put(e)
    }
    fn cos(&mut self, _: &Child) -> Child {
        let e = self.unsupported(Op::Cos.name());
        self.put(e)
    }
    fn exp(&mut self, a: &Child) -> Child {
        let e = self.monotone(Op::Exp, a);
        self.put(e)
    }
}

/// The natural-interval node lemmas for the nodes `order` with intervals
/// `iv` (appended to `lemmas`, end-point facts collected in `facts`);
/// returns the number of checks written.
fn interval_section(
    g: &Graph,
    order: &[Id],
    iv: &[Interval],
    facts: &mut FactMap,
    lemmas: &mut String,
) -> Result<usize, LemmaError> {
    let mut checks = 0usize;
    for &id in order {
        let n = g.node(id);
        let y = iv[id.index()];
        if matches!(n.op, Op::Const(_) | Op::Var(_)) {
            continue;
        }
        let second = if n.op.arity() >= 2 {
            n.args[1]
        } else {
            n.args[0]
        };
        let args = [
            Child {
                id: n.args[0],
                sym: "c0",
            },
            Child {
                id: second,
                sym: "c1",
            },
        ];
        let mut q = NodeQuery {
            g,
            iv,
            node: id,
            hyp: String::new(),
            facts: Vec::new(),
            expr: Ok(String::new()),
        };
        n.op.apply(&mut q, &args);
        let expr = q.expr?;
        let hyp = q.hyp;
        for fact in q.facts {
            facts.insert(fact.key(), fact);
        }
        let _ = writeln!(
            lemmas,
            "; node {} ({}) in [{}, {}]",
            id.0,
            n.op.name(),
            y.lo,
            y.hi
        );
        lemmas.push_str("(push 1)\n");
        lemmas.push_str(&hyp);
        let _ = writeln!(
            lemmas,
            "(assert (not (and (<= {} {expr}) (<= {expr} {}))))",
            lit(y.lo),
            lit(y.hi)
        );
        lemmas.push_str("(check-sat)\n(pop 1)\n");
        checks += 1;
    }
    Ok(checks)
}

// ------------------------------------------------------------ affine lemmas

/// How a condition root is re-proved on a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RootArgument {
    /// Natural interval lemmas.
    Interval,
    /// Affine-form lemmas ([`crate::affine`]).
    Affine,
}

/// `c + Σ g_i ε_i` over the noise symbols `eps0 …` (exact literals; zero terms left out).
fn lin_term(form: &[f64]) -> String {
    let n = form.len() - 2;
    let mut parts = vec![lit(form[0])];
    for i in 0..n {
        let gi = form[1 + i];
        if gi != 0.0 {
            parts.push(format!("(* {} eps{i})", lit(gi)));
        }
    }
    if parts.len() == 1 {
        parts.pop().unwrap_or_default()
    } else {
        format!("(+ {})", parts.join(" "))
    }
}

/// A step that is linear in its operands, so both lemma writers state it
/// exactly (see [`LemmaStep`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum LinearStep {
    /// `a + b`.
    Add,
    /// `a - b`.
    Sub,
    /// `-a`.
    Neg,
    /// `κ·x`: a product whose operand at this position is a constant.
    Scale(usize),
}

impl LinearStep {
    /// The linear step of an op with this [`LemmaStep`], if it is one: a
    /// product only where `scale` gives its constant operand's position.
    pub(super) fn of(step: LemmaStep, scale: impl FnOnce() -> Option<usize>) -> Option<Self> {
        match step {
            LemmaStep::Add => Some(LinearStep::Add),
            LemmaStep::Sub => Some(LinearStep::Sub),
            LemmaStep::Neg => Some(LinearStep::Neg),
            LemmaStep::Mul => scale().map(LinearStep::Scale),
            LemmaStep::Constant
            | LemmaStep::Variable(_)
            | LemmaStep::Square
            | LemmaStep::Abs
            | LemmaStep::Tanh
            | LemmaStep::Unsupported => None,
        }
    }
}

/// The node's linear step, if it is linear in its operands: `+ − neg`, or
/// `×` with a constant operand (so its lemma is a linear query).
fn linear_node(g: &Graph, op: Op, a: Id, b: Id) -> Option<LinearStep> {
    let is_const = |i: Id| g.node(i).op.const_value().is_some();
    LinearStep::of(op.lemma_step(), || {
        (a != b && (is_const(a) || is_const(b))).then(|| if is_const(a) { 0 } else { 1 })
    })
}

/// The noise hypothesis `h ∈ [−e, e]` of a child form (appended to `out`),
/// or `None` if `e = 0`.
fn child_noise(form: &[f64], h: &str, out: &mut String) -> Option<String> {
    let e = form[form.len() - 1];
    if e == 0.0 {
        return None;
    }
    let _ = writeln!(
        out,
        "(assert (<= (- {e}) {h}))\n(assert (<= {h} {e}))",
        e = lit(e)
    );
    Some(h.to_string())
}

pub(super) fn form_finite(f: &[f64]) -> bool {
    f.iter().all(|v| v.is_finite())
}

/// The affine node lemmas for every node reachable from `targets` (forms
/// by node id in `forms`), appended to `lemmas`; end-point facts go to
/// `facts`. Returns the number of checks written.
#[allow(clippy::needless_late_init, clippy::needless_range_loop)]
fn affine_section(
    g: &Graph,
    targets: &[Id],
    bx: &[Interval],
    forms: &[Option<crate::affine::NodeForm>],
    facts: &mut FactMap,
    lemmas: &mut String,
) -> Result<usize, LemmaError> {
    let mut checks = 0usize;
    let form_of = |id: Id| -> Result<&crate::affine::NodeForm, LemmaError> {
        match forms[id.index()].as_ref() {
            Some(f) if !f.fallback && form_finite(&f.form) => Ok(f),
            _ => Err(LemmaError::AffineFallback {
                node: id.0,
                op: g.node(id).op.name(),
            }),
        }
    };
    // a child as a term: const/var forms are exact (e = 0); others get a noise h ∈ [−e, e]
    let child = |c: Id, h: &str, out: &mut String| -> Result<String, LemmaError> {
        let f = form_of(c)?;
        let e = f.form[f.form.len() - 1];
        let l = lin_term(&f.form);
        if e == 0.0 {
            return Ok(l);
        }
        let _ = writeln!(
            out,
            "(assert (<= (- {e}) {h}))\n(assert (<= {h} {e}))",
            e = lit(e)
        );
        Ok(format!("(+ {l} {h})"))
    };
    // the noise symbols: x_i = m_i + r_i eps_i covers the box
    for (i, b) in bx.iter().enumerate() {
        let (m, r) = crate::affine::centre_radius(*b);
        let _ = writeln!(lemmas, "; eps{i} = (x{i} - m)/r lies in [-1, 1] on the box");
        let _ = writeln!(
            lemmas,
            "(push 1)\n(assert (not (and (<= (- {m} {r}) {lo}) (<= {hi} (+ {m} {r})))))\n(check-sat)\n(pop 1)",
            m = lit(m),
            r = lit(r),
            lo = lit(b.lo),
            hi = lit(b.hi)
        );
        checks += 1;
    }
    for id in g.reachable(targets) {
        let n = g.node(id);
        let fk = form_of(id)?;
        let mut hyp = String::new();
        let expr: String;
        let rule = n.op.lemma_step();
        if let Some(lin) = linear_node(g, n.op, n.args[0], n.args[1]) {
            // linear: write the difference op(children) − L_k with its
            // coefficients per symbol as ground terms (z3 folds them: a linear query)
            let fa = form_of(n.args[0])?;
            let fb = if n.op.arity() >= 2 {
                Some(form_of(n.args[1])?)
            } else {
                None
            };
            let w = fk.form.len();
            let ha = child_noise(&fa.form, "h0", &mut hyp);
            let hb = match (fb, n.args[1] == n.args[0]) {
                (Some(f), false) => child_noise(&f.form, "h1", &mut hyp),
                (Some(_), true) => ha.clone(),
                _ => None,
            };
            let coef = |j: usize| -> String {
                let a = lit(fa.form[j]);
                let b = fb.map(|f| lit(f.form[j]));
                match (lin, b) {
                    (LinearStep::Add, Some(b)) => format!("(+ {a} {b})"),
                    (LinearStep::Sub, Some(b)) => format!("(- {a} {b})"),
                    (LinearStep::Neg, _) => format!("(- {a})"),
                    // Mul with a constant operand: c_a c_b, and c_a g_b + c_b g_a per ε
                    (LinearStep::Scale(_), Some(b)) if j == 0 => format!("(* {a} {b})"),
                    (LinearStep::Scale(_), Some(_)) => {
                        let (f, h) = (fa, fb.unwrap_or(fa));
                        format!(
                            "(+ (* {} {}) (* {} {}))",
                            lit(f.form[0]),
                            lit(h.form[j]),
                            lit(h.form[0]),
                            lit(f.form[j])
                        )
                    }
                    // a binary step always has its second operand's form
                    (LinearStep::Add | LinearStep::Sub | LinearStep::Scale(_), None) => a,
                }
            };
            let mut parts = vec![format!("(- {} {})", coef(0), lit(fk.form[0]))];
            for j in 1..w - 1 {
                let gk = fk.form[j];
                let (ga, gb) = (fa.form[j], fb.map_or(0.0, |f| f.form[j]));
                if ga == 0.0 && gb == 0.0 && gk == 0.0 {
                    continue;
                }
                if matches!(lin, LinearStep::Scale(_)) && ga == 0.0 && gb == 0.0 {
                    parts.push(format!("(* (- {}) eps{})", lit(gk), j - 1));
                    continue;
                }
                parts.push(format!("(* (- {} {}) eps{})", coef(j), lit(gk), j - 1));
            }
            // noise symbols: +h (Add, or first of Sub), −h, or scaled by the constant
            let ca = lit(fa.form[0]);
            let cb = fb.map(|f| lit(f.form[0]));
            if let Some(h) = &ha {
                parts.push(match (lin, &cb) {
                    (LinearStep::Neg, _) => format!("(- {h})"),
                    (LinearStep::Scale(_), Some(cb)) => format!("(* {cb} {h})"),
                    (LinearStep::Add | LinearStep::Sub, _) | (LinearStep::Scale(_), None) => {
                        h.clone()
                    }
                });
            }
            if let Some(h) = &hb {
                if n.args[1] != n.args[0] {
                    parts.push(match lin {
                        LinearStep::Sub => format!("(- {h})"),
                        LinearStep::Scale(_) => format!("(* {ca} {h})"),
                        LinearStep::Add | LinearStep::Neg => h.clone(),
                    });
                } else if lin == LinearStep::Add {
                    parts.push(h.clone());
                } else if lin == LinearStep::Sub {
                    parts.push(format!("(- {h})"));
                }
            }
            let dk = format!("(+ {})", parts.join(" "));
            let ek = lit(fk.form[w - 1]);
            let _ = writeln!(
                lemmas,
                "; node {} ({}) affine, linear: |value - L| <= {:e}",
                id.0,
                n.op.name(),
                fk.form[w - 1]
            );
            lemmas.push_str("(push 1)\n");
            lemmas.push_str(&hyp);
            let _ = writeln!(
                lemmas,
                "(assert (not (and (<= {dk} {ek}) (<= (- {ek}) {dk}))))\n(check-sat)\n(pop 1)"
            );
            checks += 1;
            continue;
        }
        match rule {
            LemmaStep::Constant | LemmaStep::Variable(_) => continue,
            // (`+ − neg` are linear and written above; these are their general lemmas)
            LemmaStep::Mul | LemmaStep::Square => {
                // y_a y_b = (c_a + p)(c_b + q) = c_a c_b + c_a q + c_b p + w with
                // w = p q; (R) |p| ≤ r_a, |q| ≤ r_b (linear checks) and (N) the
                // product bound on w (a two-variable check) make the lemma linear.
                let same = rule == LemmaStep::Square || n.args[0] == n.args[1];
                let fa = form_of(n.args[0])?;
                let fb = if same { fa } else { form_of(n.args[1])? };
                let w = fk.form.len();
                let ha = child_noise(&fa.form, "h0", &mut hyp);
                let hb = if same {
                    ha.clone()
                } else {
                    child_noise(&fb.form, "h1", &mut hyp)
                };
                // p = L_a − c_a + h_a as a linear term
                let dev = |f: &[f64], h: &Option<String>| -> String {
                    let mut parts = vec!["0.0".to_string()];
                    for j in 1..w - 1 {
                        if f[j] != 0.0 {
                            parts.push(format!("(* {} eps{})", lit(f[j]), j - 1));
                        }
                    }
                    if let Some(h) = h {
                        parts.push(h.clone());
                    }
                    format!("(+ {})", parts.join(" "))
                };
                // Σ|g| + e rounded up in the prover's order (start at e), so the
                // product bound matches the one in the prover's error term
                let rad = |f: &[f64]| -> f64 {
                    f[1..w - 1]
                        .iter()
                        .fold(f[w - 1], |r, v| (r + v.abs()).next_up())
                };
                let (pa, pb) = (dev(&fa.form, &ha), dev(&fb.form, &hb));
                let (ra, rb) = (rad(&fa.form), rad(&fb.form));
                let (ca, cb) = (lit(fa.form[0]), lit(fb.form[0]));
                // (R) checks, under the noise hypotheses
                for (pterm, r) in [(&pa, ra), (&pb, rb)]
                    .into_iter()
                    .take(if same { 1 } else { 2 })
                {
                    let _ = writeln!(lemmas, "; node {} (R): |deviation| <= {r:e}", id.0);
                    lemmas.push_str("(push 1)\n");
                    lemmas.push_str(&hyp);
                    let _ = writeln!(
                        lemmas,
                        "(assert (not (and (<= {pterm} {r}) (<= (- {r}) {pterm}))))\n(check-sat)\n(pop 1)",
                        r = lit(r)
                    );
                    checks += 1;
                }
                // (N) the product bound
                let (wl, wh) = if same {
                    (0.0, (ra * ra).next_up())
                } else {
                    let m = (ra * rb).next_up();
                    (-m, m)
                };
                let _ = writeln!(
                    lemmas,
                    "; node {} (N): product of deviations in [{wl:e}, {wh:e}]",
                    id.0
                );
                lemmas.push_str("(push 1)\n");
                let _ = writeln!(
                    lemmas,
                    "(assert (<= (- {ra}) c0))\n(assert (<= c0 {ra}))\n(assert (<= (- {rb}) c1))\n(assert (<= c1 {rb}))",
                    ra = lit(ra),
                    rb = lit(rb)
                );
                let q = if same { "c0" } else { "c1" };
                let _ = writeln!(
                    lemmas,
                    "(assert (not (and (<= {wl} (* c0 {q})) (<= (* c0 {q}) {wh}))))\n(check-sat)\n(pop 1)",
                    wl = lit(wl),
                    wh = lit(wh)
                );
                checks += 1;
                let _ = writeln!(
                    hyp,
                    "(assert (<= {} w))\n(assert (<= w {}))",
                    lit(wl),
                    lit(wh)
                );
                expr = format!("(+ (* {ca} {cb}) (* {ca} {pb}) (* {cb} {pa}) w)");
            }
            LemmaStep::Add | LemmaStep::Sub => {
                let a = child(n.args[0], "h0", &mut hyp)?;
                let b = if n.args[1] == n.args[0] {
                    a.clone()
                } else {
                    child(n.args[1], "h1", &mut hyp)?
                };
                expr = format!("({} {a} {b})", n.op.smt_name().unwrap_or("?"));
            }
            LemmaStep::Neg => {
                let a = child(n.args[0], "h0", &mut hyp)?;
                expr = format!("(- {a})");
            }
            LemmaStep::Abs => {
                let a = child(n.args[0], "h0", &mut hyp)?;
                expr = format!("(ite (>= {a} 0.0) {a} (- {a}))");
            }
            LemmaStep::Tanh => {
                let fa = form_of(n.args[0])?;
                let st = crate::affine::tanh_step(&fa.form);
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
                let a = child(n.args[0], "h0", &mut hyp)?;
                // (D) the derivative enclosure over R, as its own check
                let mut d = String::new();
                let _ = writeln!(
                    d,
                    "; node {} tanh: (D) 1 - tanh(s)^2 in alpha +- delta for s in [{}, {}]",
                    id.0, st.range.lo, st.range.hi
                );
                d.push_str("(push 1)\n");
                d.push_str(&bounds_on("s", st.range));
                d.push_str("(assert (< (- 1.0) (f_tanh s)))\n(assert (< (f_tanh s) 1.0))\n");
                if !(st.range.lo < -TANH_CLAMP) {
                    let fact = Fact {
                        op: FactFn::Tanh,
                        p: st.range.lo,
                        q: st.t.lo,
                        lower: true,
                    };
                    d.push_str(&fact.axiom());
                    let l = lit(st.range.lo);
                    let _ = writeln!(d, "(assert (=> (<= {l} s) (<= (f_tanh {l}) (f_tanh s))))");
                    facts.insert(fact.key(), fact);
                }
                if !(st.range.hi > TANH_CLAMP) {
                    let fact = Fact {
                        op: FactFn::Tanh,
                        p: st.range.hi,
                        q: st.t.hi,
                        lower: false,
                    };
                    d.push_str(&fact.axiom());
                    let h = lit(st.range.hi);
                    let _ = writeln!(d, "(assert (=> (<= s {h}) (<= (f_tanh s) (f_tanh {h}))))");
                    facts.insert(fact.key(), fact);
                }
                let (al, de) = (lit(st.alpha), lit(st.delta));
                let _ = writeln!(
                    d,
                    "(assert (not (and (<= (- {al} {de}) (- 1.0 (* (f_tanh s) (f_tanh s)))) (<= (- 1.0 (* (f_tanh s) (f_tanh s))) (+ {al} {de})))))\n(check-sat)\n(pop 1)"
                );
                lemmas.push_str(&d);
                checks += 1;
                // the centre value tanh(c_a) ∈ fc, and the mean-value instance (MVT)
                let cl = lit(ca);
                for (q, lower) in [(st.fc.lo, true), (st.fc.hi, false)] {
                    let fact = Fact {
                        op: FactFn::Tanh,
                        p: ca,
                        q,
                        lower,
                    };
                    hyp.push_str(&fact.axiom());
                    facts.insert(fact.key(), fact);
                }
                let dy = format!("(- {a} {cl})");
                let ady = format!("(ite (>= {dy} 0.0) {dy} (- {dy}))");
                let t = format!("(- (f_tanh {a}) (f_tanh {cl}) (* {al} {dy}))");
                let _ = writeln!(
                    hyp,
                    "(assert (=> (and (<= {lo} {a}) (<= {a} {hi})) (and (<= {t} (* {de} {ady})) (<= (- (* {de} {ady})) {t}))))",
                    lo = lit(st.range.lo),
                    hi = lit(st.range.hi)
                );
                expr = format!("(f_tanh {a})");
            }
            LemmaStep::Unsupported => {
                return Err(LemmaError::Unsupported {
                    node: id.0,
                    op: n.op.name(),
                });
            }
        }
        let ek = lit(fk.form[fk.form.len() - 1]);
        let lk = lin_term(&fk.form);
        let _ = writeln!(
            lemmas,
            "; node {} ({}) affine: |value - L| <= {:e}",
            id.0,
            n.op.name(),
            fk.form[fk.form.len() - 1]
        );
        lemmas.push_str("(push 1)\n");
        lemmas.push_str(&hyp);
        let _ = writeln!(
            lemmas,
            "(assert (not (and (<= (- {expr} {lk}) {ek}) (<= (- {ek}) (- {expr} {lk})))))\n(check-sat)\n(pop 1)"
        );
        checks += 1;
    }
    Ok(checks)
}

/// How the per-box lemmas are written.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LemmaFormat {
    /// A few closed formulas per box, decided by exact rational evaluation
    /// ([`super::ground`]): small, fast, batched into few solver processes.
    #[default]
    Ground,
    /// Many tiny quantifier-free lemmas per box (one `(check-sat)` per node
    /// step), each with its own variables: the solver also proves the affine
    /// rules. About 12x the bytes and 12x the z3 CPU of the ground format on
    /// the pendulum certificate (`docs/design-notes.md`).
    Quantified,
}

impl LemmaFormat {
    /// `ground` or `quantified`.
    pub fn name(self) -> &'static str {
        match self {
            LemmaFormat::Ground => "ground",
            LemmaFormat::Quantified => "quantified",
        }
    }

    /// Parse a name as written on the command line.
    pub fn from_name(s: &str) -> Option<LemmaFormat> {
        match s {
            "ground" => Some(LemmaFormat::Ground),
            "quantified" => Some(LemmaFormat::Quantified),
            _ => None,
        }
    }
}

/// Lemma file proving `roots[k] < 0` for every `k` in `need` on the box,
/// each root by natural intervals if they prove it, else by its affine
/// form (see the [module docs](super)), written in `format`. Fails (so the
/// caller refines) if neither proves a root.
pub fn box_lemmas_mixed(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    bx: &[Interval],
    comments: &[String],
    format: LemmaFormat,
) -> Result<(BoxLemmas, Vec<RootArgument>), LemmaError> {
    if format == LemmaFormat::Ground {
        return super::ground::box_lemmas(g, roots, need, bx, comments);
    }
    let targets: Vec<Id> = need.iter().map(|&k| roots[k]).collect();
    let (_, iv) = node_intervals(g, &targets, bx);
    let mut how = Vec::new();
    let mut forms: Option<Vec<Option<crate::affine::NodeForm>>> = None;
    for &k in need {
        let r = roots[k];
        if iv[r.index()].hi < 0.0 {
            how.push(RootArgument::Interval);
            continue;
        }
        let fs = forms.get_or_insert_with(|| forms_by_id(g, &targets, bx));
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
    assemble(g, roots, need, &how, &iv, forms.as_deref(), bx, comments).map(|l| (l, how))
}

/// The affine forms of the nodes reachable from `targets` over `bx`, indexed by node id.
pub fn forms_by_id(
    g: &Graph,
    targets: &[Id],
    bx: &[Interval],
) -> Vec<Option<crate::affine::NodeForm>> {
    let mut v = vec![None; g.len()];
    for f in crate::affine::node_forms(g, targets, bx) {
        let i = f.id.index();
        v[i] = Some(f);
    }
    v
}

/// Lemma file proving `roots[k] < 0` for every `k` in `need` by the given
/// affine forms alone (by node id, as from [`forms_by_id`]); for tests and
/// for callers that want the affine argument even where intervals suffice.
/// The forms are taken as given: wrong forms give lemmas the solver refutes.
pub fn box_lemmas_affine(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    bx: &[Interval],
    forms: &[Option<crate::affine::NodeForm>],
    comments: &[String],
) -> Result<BoxLemmas, LemmaError> {
    let how = vec![RootArgument::Affine; need.len()];
    assemble(g, roots, need, &how, &[], Some(forms), bx, comments)
}

#[allow(clippy::too_many_arguments)]
fn assemble(
    g: &Graph,
    roots: &[Id],
    need: &[usize],
    how: &[RootArgument],
    iv: &[Interval],
    forms: Option<&[Option<crate::affine::NodeForm>]>,
    bx: &[Interval],
    comments: &[String],
) -> Result<BoxLemmas, LemmaError> {
    let iv_roots: Vec<Id> = need
        .iter()
        .zip(how)
        .filter(|(_, h)| **h == RootArgument::Interval)
        .map(|(&k, _)| roots[k])
        .collect();
    let af_roots: Vec<Id> = need
        .iter()
        .zip(how)
        .filter(|(_, h)| **h == RootArgument::Affine)
        .map(|(&k, _)| roots[k])
        .collect();
    let mut facts = FactMap::new();
    let mut lemmas = String::new();
    let mut checks = 0;
    if !iv_roots.is_empty() {
        let (order, ivr) = node_intervals(g, &iv_roots, bx);
        lemmas.push_str(
            "; ---- interval node lemmas (children in their intervals => node in its interval)\n",
        );
        checks += interval_section(g, &order, &ivr, &mut facts, &mut lemmas)?;
    }
    if let Some(fs) = forms {
        if !af_roots.is_empty() {
            lemmas.push_str("; ---- affine node lemmas (children within their affine forms => node within its form)\n");
            checks += affine_section(g, &af_roots, bx, fs, &mut facts, &mut lemmas)?;
        }
    }
    let mut s = header(comments);
    for i in 0..bx.len() {
        let _ = writeln!(
            s,
            "; variable {} = {}; eps{i} = (x - m)/r",
            i,
            symbolic::smt::var_symbol(g, i as u32)
        );
    }
    if !af_roots.is_empty() {
        for i in 0..bx.len() {
            let _ = writeln!(
                s,
                "(declare-fun eps{i} () Real)\n(assert (<= (- 1.0) eps{i}))\n(assert (<= eps{i} 1.0))"
            );
        }
        s.push_str("(declare-fun h0 () Real)\n(declare-fun h1 () Real)\n(declare-fun w () Real)\n");
    }
    let nfacts = facts.len();
    if nfacts > 0 {
        s.push_str("; ---- end-point facts about tanh/exp (justified by Taylor facts E1-E3)\n");
        for f in facts.values() {
            s.push_str(&f.query());
        }
    }
    s.push_str(&lemmas);
    s.push_str("; ---- conditions\n");
    for (&k, h) in need.iter().zip(how) {
        let r = roots[k];
        s.push_str("(push 1)\n");
        match h {
            RootArgument::Interval => {
                let ri = iv[r.index()];
                let _ = writeln!(
                    s,
                    "; condition root {k} < 0 from its interval [{}, {}]",
                    ri.lo, ri.hi
                );
                s.push_str(&bounds_on("c0", ri));
                s.push_str("(assert (not (< c0 0.0)))\n");
            }
            RootArgument::Affine => {
                let f = forms
                    .as_ref()
                    .and_then(|v| v[r.index()].as_ref())
                    .map(|f| &f.form);
                let Some(f) = f else {
                    return Err(LemmaError::AffineFallback {
                        node: r.0,
                        op: "root",
                    });
                };
                let e = f[f.len() - 1];
                let _ = writeln!(s, "; condition root {k} < 0 from its affine form");
                let _ = writeln!(
                    s,
                    "(assert (<= (- {e}) h0))\n(assert (<= h0 {e}))\n(assert (not (< (+ {} h0) 0.0)))",
                    lin_term(f),
                    e = lit(e)
                );
            }
        }
        s.push_str("(check-sat)\n(pop 1)\n");
        checks += 1;
    }
    s.push_str("(exit)\n");
    let names: Vec<&str> = how
        .iter()
        .map(|h| match h {
            RootArgument::Interval => "interval",
            RootArgument::Affine => "affine",
        })
        .collect();
    Ok(BoxLemmas {
        text: s,
        checks: checks + nfacts,
        facts: nfacts,
        claim: format!("condition roots {need:?} < 0 on the box (by {names:?})"),
    })
}
