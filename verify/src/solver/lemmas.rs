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

use emit::smt::{lit, real_literal};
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
        val[id.index()] = match n.op {
            Op::Var(i) => bx[i as usize],
            op => op.interval(val[n.args[0].index()], val[n.args[1].index()]),
        };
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

/// A fact `f(p) ≥ q` (lower) or `f(p) ≤ q` (upper) for `f` = tanh or exp.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
struct Fact {
    op: Op,
    p: f64,
    q: f64,
    lower: bool,
}

impl Fact {
    fn key(&self) -> (u8, u64, u64, bool) {
        let o = match self.op {
            Op::Tanh => 0,
            _ => 1,
        };
        (o, self.p.to_bits(), self.q.to_bits(), self.lower)
    }

    fn uf(&self) -> &'static str {
        match self.op {
            Op::Tanh => "f_tanh",
            _ => "f_exp",
        }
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

    /// The query that justifies it (unsat = the fact holds).
    fn query(&self) -> String {
        let rel = if self.lower { ">=" } else { "<=" };
        let (x, value, slack) = match self.op {
            Op::Tanh => (
                2.0 * self.p,
                "(- 1.0 (/ 2.0 (+ e 1.0)))",
                (self.p.tanh() - self.q).abs(),
            ),
            _ => (self.p, "e", (self.p.exp() - self.q).abs()),
        };
        // x = 2p is exact (doubling an f64 is exact below overflow)
        let slack = slack.max(f64::MIN_POSITIVE * 1e10);
        let e = x.exp();
        let g = x.abs().exp();
        // precision needed on G = exp(|x|): d tanh/dE = 2/(E+1)^2, dE/dG = 1 or 1/G^2
        let per_e = match self.op {
            Op::Tanh => slack * (e + 1.0) * (e + 1.0) / 16.0,
            _ => slack / 8.0,
        };
        let tol = if x < 0.0 { per_e * g * g } else { per_e };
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

fn check_bounded(g: &Graph, id: Id, iv: Interval) -> Result<(), LemmaError> {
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
        let v = emit::smt::var_symbol(g, i as u32);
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
    let mut checks = 0usize;
    // a child as a term: a constant's exact literal, or the generic constant `sym`
    let child = |c: Id, sym: &str, out: &mut String| -> Result<String, LemmaError> {
        let n = g.node(c);
        if let Op::Const(bits) = n.op {
            return Ok(lit(f64::from_bits(bits)));
        }
        check_bounded(g, c, iv[c.index()])?;
        out.push_str(&bounds_on(sym, iv[c.index()]));
        Ok(sym.to_string())
    };
    for &id in &order {
        let n = g.node(id);
        let y = iv[id.index()];
        let expr: String;
        let mut hyp = String::new();
        match n.op {
            Op::Const(_) | Op::Var(_) => continue,
            Op::Add | Op::Sub | Op::Mul | Op::Div => {
                check_bounded(g, id, y)?;
                let a = child(n.args[0], "c0", &mut hyp)?;
                let b = child(n.args[1], "c1", &mut hyp)?;
                expr = format!("({} {a} {b})", n.op.smt_name().unwrap_or("?"));
            }
            Op::Neg => {
                check_bounded(g, id, y)?;
                let a = child(n.args[0], "c0", &mut hyp)?;
                expr = format!("(- {a})");
            }
            Op::Powi(k) => {
                check_bounded(g, id, y)?;
                let a = child(n.args[0], "c0", &mut hyp)?;
                expr = emit::smt::power(&a, k);
            }
            Op::Abs => {
                check_bounded(g, id, y)?;
                let a = child(n.args[0], "c0", &mut hyp)?;
                expr = format!("(ite (>= {a} 0.0) {a} (- {a}))");
            }
            Op::Sqrt => {
                check_bounded(g, id, y)?;
                let cv = iv[n.args[0].index()];
                if !(cv.lo >= 0.0) {
                    return Err(LemmaError::Unsupported {
                        node: id.0,
                        op: "sqrt",
                    });
                }
                let a = child(n.args[0], "c0", &mut hyp)?;
                let _ = writeln!(hyp, "(assert (>= s 0.0))\n(assert (= (* s s) {a}))");
                expr = "s".into();
            }
            Op::Tanh | Op::Exp => {
                check_bounded(g, id, y)?;
                let c = n.args[0];
                let cv = iv[c.index()];
                check_bounded(g, c, cv)?;
                let a = child(c, "c0", &mut hyp)?;
                let f = if n.op == Op::Tanh { "f_tanh" } else { "f_exp" };
                // Facts are stated at p_lo <= cv.lo and p_hi >= cv.hi. For tanh,
                // an end beyond ±40 uses the fact at ±40 (monotonicity carries it)
                // or, on the far side, only the range fact -1 < tanh < 1.
                if n.op == Op::Exp && (cv.lo.abs() > 700.0 || cv.hi.abs() > 700.0) {
                    return Err(LemmaError::Unsupported {
                        node: id.0,
                        op: "exp",
                    });
                }
                let range = if n.op == Op::Tanh {
                    format!("(assert (< (- 1.0) ({f} {a})))\n(assert (< ({f} {a}) 1.0))\n")
                } else {
                    format!("(assert (< 0.0 ({f} {a})))\n")
                };
                hyp.push_str(&range);
                let clamp = |p: f64| {
                    if n.op == Op::Tanh {
                        p.clamp(-TANH_CLAMP, TANH_CLAMP)
                    } else {
                        p
                    }
                };
                let lower_needed = !(n.op == Op::Tanh && cv.lo < -TANH_CLAMP);
                let upper_needed = !(n.op == Op::Tanh && cv.hi > TANH_CLAMP);
                if lower_needed {
                    let p = clamp(cv.lo);
                    let fact = Fact {
                        op: n.op,
                        p,
                        q: y.lo,
                        lower: true,
                    };
                    hyp.push_str(&fact.axiom());
                    let l = lit(p);
                    let _ = writeln!(hyp, "(assert (=> (<= {l} {a}) (<= ({f} {l}) ({f} {a}))))");
                    facts.insert(fact.key(), fact);
                }
                if upper_needed {
                    let p = clamp(cv.hi);
                    let fact = Fact {
                        op: n.op,
                        p,
                        q: y.hi,
                        lower: false,
                    };
                    hyp.push_str(&fact.axiom());
                    let h = lit(p);
                    let _ = writeln!(hyp, "(assert (=> (<= {a} {h}) (<= ({f} {a}) ({f} {h}))))");
                    facts.insert(fact.key(), fact);
                }
                expr = format!("({f} {a})");
            }
            Op::Sin | Op::Cos => {
                return Err(LemmaError::Unsupported {
                    node: id.0,
                    op: n.op.name(),
                });
            }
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
    let mut s = header(comments);
    for i in 0..g.num_vars() as u32 {
        // variables only appear through c0/c1 bounds; declared for readability
        let _ = writeln!(s, "; variable {} = {}", i, emit::smt::var_symbol(g, i));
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

/// Split a box along its widest side.
pub fn bisect(b: &[Interval]) -> (Vec<Interval>, Vec<Interval>) {
    let (k, _) = b.iter().enumerate().fold((0, -1.0), |(bk, bw), (i, iv)| {
        if iv.hi - iv.lo > bw {
            (i, iv.hi - iv.lo)
        } else {
            (bk, bw)
        }
    });
    let m = b[k].mid();
    let mut l = b.to_vec();
    let mut r = b.to_vec();
    l[k] = Interval { lo: b[k].lo, hi: m };
    r[k] = Interval { lo: m, hi: b[k].hi };
    (l, r)
}

/// `real_literal` re-exported for callers writing their own lemmas.
pub fn literal(v: f64) -> Option<String> {
    real_literal(v)
}
