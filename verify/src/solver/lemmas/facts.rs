//! End-point facts `f(p) ≥ q` / `f(p) ≤ q` about tanh and exp, and the
//! Taylor enclosures of `exp` (E1-E3) that justify them.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use symbolic::smt::lit;

/// Degree `n` of the Taylor polynomial for `G = exp(x)`, `x ≥ 0`, such that
/// the remainder bound `x^{n+1}/(n+1)!·G` is below `tol/2` (estimated in
/// f64; the SMT check is what decides). Capped at 800.
pub(crate) fn taylor_degree(x: f64, tol: f64) -> usize {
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
pub(crate) fn taylor_term(x: &str, n: usize) -> String {
    // 1 + x(1 + x/2(1 + x/3(...)))
    let mut s = "1.0".to_string();
    for k in (1..=n).rev() {
        s = format!("(+ 1.0 (* (/ {x} {k}.0) {s}))");
    }
    s
}

/// `x^{n+1}/(n+1)!` over the exact literal `x`.
pub(crate) fn remainder_term(x: &str, n: usize) -> String {
    let factors: Vec<String> = (1..=n + 1).map(|k| format!("(/ {x} {k}.0)")).collect();
    if factors.len() == 1 {
        factors[0].clone()
    } else {
        format!("(* {})", factors.join(" "))
    }
}

/// Hypotheses enclosing `E = exp(x)` for the exact f64 `x` (using `F = exp(-x)`
/// when `x < 0`), from the written-down facts (E1), (E2), (E3). `tol` sets the degree.
pub(crate) fn exp_enclosure(x: f64, tol: f64) -> String {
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
pub(crate) use symbolic::op::ExpBased as FactFn;

/// A fact `f(p) ≥ q` (lower) or `f(p) ≤ q` (upper) for `f` = tanh or exp.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub(crate) struct Fact {
    pub(crate) op: FactFn,
    pub(crate) p: f64,
    pub(crate) q: f64,
    pub(crate) lower: bool,
}

impl Fact {
    pub(crate) fn key(&self) -> (u8, u64, u64, bool) {
        let o = match self.op {
            FactFn::Tanh => 0,
            FactFn::Exp => 1,
        };
        (o, self.p.to_bits(), self.q.to_bits(), self.lower)
    }

    pub(crate) fn uf(&self) -> &'static str {
        self.op.op().uf_name().unwrap_or("f_unknown")
    }

    /// As an assertion about the uninterpreted function.
    pub(crate) fn axiom(&self) -> String {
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
    pub(crate) fn plan(&self) -> (f64, f64) {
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
    pub(crate) fn query(&self) -> String {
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

pub(crate) type FactMap = BTreeMap<(u8, u64, u64, bool), Fact>;
