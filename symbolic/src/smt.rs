//! SMT-LIB 2.6 text from the simplified IR.
//!
//! * Constants are printed exactly: every finite f64 is a dyadic rational
//!   `m·2^e`, hence a finite decimal; [`exact_decimal`] prints all of its digits
//!   (plain digits, never exponent notation), negatives as `(- d)`.
//!   `0.0` is printed as `0.0` (an exact zero, never a rounding residue).
//! * Shared subterms are bound once: by `define-fun` (one per shared
//!   interior node, in id order), by nested `let`s around a formula, or
//!   ([`Sharing::Macro`], for dReal) by `define-fun`s that take every state
//!   variable as a parameter, so that dReal expands them as macros instead of
//!   adding a variable and an equality per binding (its treatment of `let`
//!   and of parameterless `define-fun`).
//! * Output is deterministic: it depends only on the graph and the roots.
//!
//! Dialects ([`Dialect`]) differ only in how the non-rational ops are spelt:
//!
//! | op | `DReal` | `Cvc5` | `Uninterpreted` | `Polynomial` |
//! |---|---|---|---|---|
//! | tanh | `(tanh a)` | `(- 1.0 (/ 2.0 (+ (exp (* 2.0 a)) 1.0)))` | `(f_tanh a)` | fresh constant |
//! | sin, cos, exp | native | native (cvc5 transcendental logic) | `f_sin`… | fresh constant |
//! | sqrt | `(sqrt a)` | fresh `s ≥ 0, s·s = a` | `(f_sqrt a)` | fresh `s ≥ 0, s·s = a` |
//! | atan | `(atan a)` | `(arctan a)` | `(f_atan a)` | fresh `\|s\| < π/2` |
//! | log | `(log a)` | fresh `s`, `exp s = a` | `(f_log a)` | fresh `s ≤ a − 1` |
//! | abs | `(ite (>= a 0.0) a (- a))` in every dialect |
//! | `a^k` | repeated `*` (`k < 0`: `(/ 1.0 …)`) in every dialect |
//!
//! The dReal dialect is written with [`Sharing::Macro`] (dReal 4 turns `let`
//! bindings into variables; see `verify::solver::dreal`).
//!
//! In the `Polynomial` dialect a transcendental node becomes a declared
//! constant with no constraint of its own, so a polynomial formula is an
//! over-approximation of the original: its `unsat` implies the original's.
//! The per-box lemma files add the facts about these constants explicitly.

use std::collections::BTreeSet;
use std::fmt::Write as _;

use crate::graph::{Graph, Id};
use crate::op::{Domain, Op};

/// Errors of the SMT-LIB writer.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SmtError {
    /// A constant is NaN or infinite and has no SMT-LIB spelling.
    #[error("node {node}: constant {value} is not finite, it has no exact SMT-LIB value")]
    NonFinite {
        /// The node id.
        node: u32,
        /// The value.
        value: f64,
    },
    /// A root id is not in the graph.
    #[error("root {0} is not a node of the graph")]
    BadRoot(u32),
}

/// How non-rational ops are written (see the module table).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Dialect {
    /// dReal 4: native `tanh`, `sin`, `cos`, `exp`, `atan`, `log`, `sqrt`.
    DReal,
    /// cvc5 transcendental logic: native `exp`, `sin`, `cos`, `arctan`; tanh
    /// through exp, log as a fresh constant `s` with `exp s = a`.
    Cvc5,
    /// Transcendental ops as uninterpreted functions `f_tanh` ... (translation validation).
    Uninterpreted,
    /// Purely polynomial: transcendental nodes are fresh constants `nd_<id>`.
    Polynomial,
}

impl Dialect {
    /// The `set-logic` to use for a quantifier-free formula in this dialect.
    pub fn logic(self) -> &'static str {
        match self {
            Dialect::DReal => "QF_NRA",
            Dialect::Cvc5 => "QF_NRAT",
            Dialect::Uninterpreted => "QF_UFNRA",
            Dialect::Polynomial => "QF_NRA",
        }
    }

    /// Name of the uninterpreted function standing for `op` (Uninterpreted
    /// dialect); declared once in [`Op::uf_name`].
    pub fn uf_name(op: Op) -> Option<&'static str> {
        op.uf_name()
    }
}

/// How shared subterms are bound.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sharing {
    /// `(define-fun nd_17 () Real ...)` commands before the assertions.
    DefineFun,
    /// Nested `(let ((nd_17 ...)) ...)` around the formula.
    Let,
    /// `(define-fun nd_17 ((x1 Real) (x2 Real)) Real ...)` used as
    /// `(nd_17 x1 x2)`: a macro over all variables. dReal 4 substitutes such a
    /// definition at each use, whereas it turns a `let` binding or a
    /// parameterless `define-fun` into a fresh variable plus an equality (one
    /// more search dimension each). Graphs without variables fall back to
    /// inline terms.
    Macro,
}

// ---------------------------------------------------------------- numbers

/// Little big-unsigned in base 10^9 (enough for exact f64 decimals).
struct BigDec(Vec<u32>);

impl BigDec {
    fn from_u64(v: u64) -> Self {
        let mut d = Vec::new();
        let mut v = v;
        while v > 0 {
            d.push((v % 1_000_000_000) as u32);
            v /= 1_000_000_000;
        }
        BigDec(d)
    }
    fn mul_small(&mut self, k: u32) {
        let mut carry: u64 = 0;
        for limb in &mut self.0 {
            let p = *limb as u64 * k as u64 + carry;
            *limb = (p % 1_000_000_000) as u32;
            carry = p / 1_000_000_000;
        }
        while carry > 0 {
            self.0.push((carry % 1_000_000_000) as u32);
            carry /= 1_000_000_000;
        }
    }
    fn to_digits(&self) -> String {
        let mut s = String::new();
        match self.0.split_last() {
            None => s.push('0'),
            Some((top, rest)) => {
                let _ = write!(s, "{top}");
                for limb in rest.iter().rev() {
                    let _ = write!(s, "{limb:09}");
                }
            }
        }
        s
    }
}

/// The exact decimal expansion of a finite f64's magnitude-and-sign, e.g.
/// `0.1` → `0.1000000000000000055511151231257827021181583404541015625`,
/// `-2.0` → `-2.0`, `1e21` → `1000000000000000000000.0`. Plain digits, never
/// exponent notation; `-0.0` prints as `0.0`. Returns `None` for NaN/∞.
pub fn exact_decimal(v: f64) -> Option<String> {
    if !v.is_finite() {
        return None;
    }
    if v == 0.0 {
        return Some("0.0".into());
    }
    let bits = v.to_bits();
    let neg = bits >> 63 == 1;
    let exp_bits = ((bits >> 52) & 0x7ff) as i64;
    let frac = bits & ((1u64 << 52) - 1);
    let (mut m, mut e) = if exp_bits == 0 {
        (frac, -1074i64)
    } else {
        (frac | (1u64 << 52), exp_bits - 1075)
    };
    let tz = m.trailing_zeros() as i64;
    m >>= tz;
    e += tz;
    let mut out = String::new();
    if neg {
        out.push('-');
    }
    if e >= 0 {
        let mut n = BigDec::from_u64(m);
        for _ in 0..e {
            n.mul_small(2);
        }
        out.push_str(&n.to_digits());
        out.push_str(".0");
    } else {
        // m·2^e = m·5^k / 10^k with k = -e
        let k = (-e) as usize;
        let mut n = BigDec::from_u64(m);
        for _ in 0..k {
            n.mul_small(5);
        }
        let digits = n.to_digits();
        let (int, fracd) = if digits.len() > k {
            let (a, b) = digits.split_at(digits.len() - k);
            (a.to_string(), b.to_string())
        } else {
            (
                "0".to_string(),
                format!("{}{}", "0".repeat(k - digits.len()), digits),
            )
        };
        out.push_str(&int);
        out.push('.');
        // m is odd, so the last digit is 5 and never a trailing zero
        out.push_str(&fracd);
    }
    Some(out)
}

/// An f64 as an SMT-LIB real literal: the exact decimal, negatives as `(- d)`.
/// Returns `None` for NaN/∞.
pub fn real_literal(v: f64) -> Option<String> {
    let d = exact_decimal(v)?;
    Some(match d.strip_prefix('-') {
        Some(pos) => format!("(- {pos})"),
        None => d,
    })
}

/// A finite f64 as its odd mantissa and binary exponent: `v = m·2^e` with
/// `m` odd (or `(0, 0)` for zero). Exact; `None` for NaN/∞.
pub fn dyadic_parts(v: f64) -> Option<(i64, i32)> {
    if !v.is_finite() {
        return None;
    }
    if v == 0.0 {
        return Some((0, 0));
    }
    let bits = v.to_bits();
    let exp_bits = ((bits >> 52) & 0x7ff) as i32;
    let frac = bits & ((1u64 << 52) - 1);
    let (mut m, mut e) = if exp_bits == 0 {
        (frac, -1074)
    } else {
        (frac | (1u64 << 52), exp_bits - 1075)
    };
    let tz = m.trailing_zeros();
    m >>= tz;
    e += tz as i32;
    let m = m as i64;
    Some((if bits >> 63 == 1 { -m } else { m }, e))
}

/// The decimal digits of `2^k` for `k = 0 ..= 1074` (computed once).
fn pow2_digits() -> &'static [String] {
    static P: std::sync::OnceLock<Vec<String>> = std::sync::OnceLock::new();
    P.get_or_init(|| {
        let mut n = BigDec::from_u64(1);
        let mut v = Vec::with_capacity(1075);
        for _ in 0..=1074 {
            v.push(n.to_digits());
            n.mul_small(2);
        }
        v
    })
}

/// A finite f64 as the shortest of two exact SMT-LIB spellings: the exact
/// decimal ([`real_literal`]) or the dyadic quotient `(/ m.0 2^k.0)` (`m` odd,
/// `2^k` written in decimal). Both denote exactly the same rational; the
/// dyadic form has at most 17 + ⌈0.302·k⌉ digits where the decimal has `k`
/// fractional digits (`1e-18` is 48 characters instead of 106). Negatives are
/// `(- …)`. Returns `None` for NaN/∞.
pub fn short_literal(v: f64) -> Option<String> {
    let (m, e) = dyadic_parts(v)?;
    if e >= 0 || m == 0 {
        return real_literal(v);
    }
    // decimal: the integer part and exactly -e fractional digits
    let k = (-e) as usize;
    let dec_len = k + 2 + (v.abs().log10().max(0.0) as usize);
    let den = &pow2_digits()[k];
    let num = m.unsigned_abs().to_string();
    let dy_len = num.len() + den.len() + 9;
    if dec_len <= dy_len {
        return real_literal(v);
    }
    let q = format!("(/ {num}.0 {den}.0)");
    Some(if m < 0 { format!("(- {q})") } else { q })
}

/// [`short_literal`] for values known to be finite (panics otherwise; use
/// only for values that were checked).
pub fn short_lit(v: f64) -> String {
    short_literal(v).unwrap_or_else(|| panic!("non-finite value {v} has no SMT-LIB literal"))
}

/// [`real_literal`] for values known to be finite (panics otherwise; use
/// only for end points that were checked).
pub fn lit(v: f64) -> String {
    real_literal(v).unwrap_or_else(|| panic!("non-finite value {v} has no SMT-LIB literal"))
}

// ---------------------------------------------------------------- symbols

/// True if `s` is an SMT-LIB simple symbol made of letters, digits and `_`
/// that does not start with a digit and cannot clash with node names.
fn plain_symbol(s: &str) -> bool {
    let mut cs = s.chars();
    matches!(cs.next(), Some(c) if c.is_ascii_alphabetic())
        && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !is_node_name(s)
        && !matches!(
            s,
            "f_tanh"
                | "f_sin"
                | "f_cos"
                | "f_exp"
                | "f_sqrt"
                | "exp"
                | "sin"
                | "cos"
                | "tanh"
                | "sqrt"
                | "abs"
                | "ite"
                | "let"
                | "and"
                | "or"
                | "not"
        )
}

fn is_node_name(s: &str) -> bool {
    s.strip_prefix("nd_")
        .is_some_and(|r| !r.is_empty() && r.chars().all(|c| c.is_ascii_digit()))
}

/// The SMT-LIB symbol for variable `i` of `g`: its name when that is a plain
/// symbol, else `v_<i>`.
pub fn var_symbol(g: &Graph, i: u32) -> String {
    let n = g.var_name(i);
    if plain_symbol(&n) {
        n
    } else {
        format!("v_{i}")
    }
}

/// The symbol of an interior node.
pub fn node_symbol(id: Id) -> String {
    format!("nd_{}", id.0)
}

// ---------------------------------------------------------------- terms

/// The SMT-LIB text of the roots of a graph: declarations, side assertions
/// and one term per root. Produced by [`emit_terms`].
#[derive(Clone, Debug, PartialEq)]
pub struct SmtTerms {
    /// `(declare-fun x () Real)` for every variable of the graph, in index order.
    pub var_decls: String,
    /// Declarations of uninterpreted functions and fresh constants, and (with
    /// [`Sharing::DefineFun`] or [`Sharing::Macro`]) the `define-fun`s of shared nodes.
    pub decls: String,
    /// Side assertions (`(assert ...)` lines) defining fresh constants (sqrt).
    pub side: String,
    /// With [`Sharing::Let`]: the opening `(let ((..)) ` chain; empty otherwise.
    pub let_open: String,
    /// With [`Sharing::Let`]: the matching closing parentheses.
    pub let_close: String,
    /// One term per root (valid inside the let chain, or after `decls`).
    pub roots: Vec<String>,
}

impl SmtTerms {
    /// Wrap a formula that refers to the root terms in the let chain.
    pub fn wrap(&self, body: &str) -> String {
        format!("{}{}{}", self.let_open, body, self.let_close)
    }
}

/// Emit the roots of `g` in `dialect`. Nodes used more than once (or as the
/// argument of `abs` or `sign`, which repeat their argument) are bound to `nd_<id>`;
/// nodes used once are written inline. Variables are all of `g`'s variables.
pub fn emit_terms(
    g: &Graph,
    roots: &[Id],
    dialect: Dialect,
    sharing: Sharing,
) -> Result<SmtTerms, SmtError> {
    for r in roots {
        if r.index() >= g.len() {
            return Err(SmtError::BadRoot(r.0));
        }
    }
    let order = g.reachable(roots);
    let mut uses = vec![0u32; g.len()];
    for &id in &order {
        let n = g.node(id);
        let k = if matches!(n.op, Op::Abs | Op::Sign) {
            2
        } else {
            1
        };
        for a in &n.args[..n.op.arity()] {
            uses[a.index()] += k;
        }
    }
    for r in roots {
        uses[r.index()] += 2;
    }
    let mut var_decls = String::new();
    for i in 0..g.num_vars() as u32 {
        let _ = writeln!(var_decls, "(declare-fun {} () Real)", var_symbol(g, i));
    }
    let mut decls = String::new();
    let mut side_f: Vec<String> = Vec::new();
    let mut ufs: BTreeSet<&'static str> = BTreeSet::new();
    let mut text: Vec<Option<String>> = vec![None; g.len()];
    let mut let_open = String::new();
    let mut let_close = String::new();
    let mut fresh_decls = String::new();
    let var_syms: Vec<String> = (0..g.num_vars() as u32).map(|i| var_symbol(g, i)).collect();
    // parameters and arguments of a macro (Sharing::Macro): every variable, in index order
    let macro_params: String = var_syms
        .iter()
        .map(|v| format!("({v} Real)"))
        .collect::<Vec<_>>()
        .join(" ");
    let macro_args = var_syms.join(" ");
    for &id in &order {
        let n = g.node(id);
        let args: Vec<String> = n.args[..n.op.arity()]
            .iter()
            .map(|c| text[c.index()].clone().unwrap_or_default())
            .collect();
        let mut dom = SmtTerm {
            g,
            dialect,
            node: id,
            fresh: false,
            non_finite: None,
            fresh_decls: &mut fresh_decls,
            side: &mut side_f,
            ufs: &mut ufs,
        };
        let t = n.op.apply(&mut dom, &args);
        if let Some(value) = dom.non_finite {
            return Err(SmtError::NonFinite { node: id.0, value });
        }
        if dom.fresh {
            // a fresh constant is its own name: never re-bound
            uses[id.index()] = 1;
            text[id.index()] = Some(t);
            continue;
        }
        let bind = uses[id.index()] >= 2 && n.op.arity() > 0;
        if bind {
            let s = node_symbol(id);
            match sharing {
                Sharing::DefineFun => {
                    let _ = writeln!(decls, "(define-fun {s} () Real {t})");
                }
                Sharing::Let => {
                    let _ = write!(let_open, "(let (({s} {t})) ");
                    let_close.push(')');
                }
                Sharing::Macro if var_syms.is_empty() => {
                    // nothing to abstract over: a constant term, written inline
                    text[id.index()] = Some(t);
                    continue;
                }
                Sharing::Macro => {
                    let _ = writeln!(decls, "(define-fun {s} ({macro_params}) Real {t})");
                    text[id.index()] = Some(format!("({s} {macro_args})"));
                    continue;
                }
            }
            text[id.index()] = Some(s);
        } else {
            text[id.index()] = Some(t);
        }
    }
    // side conditions may mention let-bound names: wrap each in the chain
    let side: String = side_f
        .iter()
        .map(|f| format!("(assert {let_open}{f}{let_close})\n"))
        .collect();
    let mut all_decls = String::new();
    for f in &ufs {
        let _ = writeln!(all_decls, "(declare-fun {f} (Real) Real)");
    }
    all_decls.push_str(&fresh_decls);
    all_decls.push_str(&decls);
    let roots_t = roots
        .iter()
        .map(|r| text[r.index()].clone().unwrap_or_default())
        .collect();
    Ok(SmtTerms {
        var_decls,
        decls: all_decls,
        side,
        let_open,
        let_close,
        roots: roots_t,
    })
}

/// SMT-LIB terms of one node as a domain: a value is a term's text. The
/// dialect decides the non-rational ops (see the module table); a node
/// written as a fresh constant (`sqrt` in cvc5/polynomial, transcendental
/// functions in the polynomial dialect) declares it, records its defining
/// facts in `side` and sets `fresh`.
struct SmtTerm<'a> {
    g: &'a Graph,
    dialect: Dialect,
    /// The node being written (names its fresh constant).
    node: Id,
    /// Set when the term is a fresh constant.
    fresh: bool,
    /// A constant that has no SMT-LIB value.
    non_finite: Option<f64>,
    fresh_decls: &'a mut String,
    side: &'a mut Vec<String>,
    ufs: &'a mut BTreeSet<&'static str>,
}

impl SmtTerm<'_> {
    /// `(f a)` with the op's SMT-LIB name (native in the dialect).
    fn native(op: Op, a: &str) -> String {
        format!("({} {a})", op.smt_name().unwrap_or("?"))
    }

    /// `(f_op a)`, declaring the uninterpreted function.
    fn uf(&mut self, op: Op, a: &str) -> String {
        let f = op.uf_name().unwrap_or("f_unknown");
        self.ufs.insert(f);
        format!("({f} {a})")
    }

    /// A fresh constant `nd_<id>` with the fact `fact(s)` about it.
    fn fresh(&mut self, fact: impl FnOnce(&str) -> String) -> String {
        let s = node_symbol(self.node);
        let _ = writeln!(self.fresh_decls, "(declare-fun {s} () Real)");
        self.side.push(fact(&s));
        self.fresh = true;
        s
    }

    /// sin or cos: native in dReal and cvc5, a fresh constant in `[-1, 1]`
    /// in the polynomial dialect.
    fn periodic(&mut self, op: Op, a: &str) -> String {
        match self.dialect {
            Dialect::DReal | Dialect::Cvc5 => Self::native(op, a),
            Dialect::Uninterpreted => self.uf(op, a),
            Dialect::Polynomial => self.fresh(|s| format!("(and (<= (- 1.0) {s}) (<= {s} 1.0))")),
        }
    }
}

impl Domain for SmtTerm<'_> {
    type Val = String;
    fn constant(&mut self, v: f64) -> String {
        real_literal(v).unwrap_or_else(|| {
            self.non_finite = Some(v);
            String::new()
        })
    }
    fn var(&mut self, i: u32) -> String {
        var_symbol(self.g, i)
    }
    fn add(&mut self, a: &String, b: &String) -> String {
        format!("(+ {a} {b})")
    }
    fn sub(&mut self, a: &String, b: &String) -> String {
        format!("(- {a} {b})")
    }
    fn mul(&mut self, a: &String, b: &String) -> String {
        format!("(* {a} {b})")
    }
    fn div(&mut self, a: &String, b: &String) -> String {
        format!("(/ {a} {b})")
    }
    fn neg(&mut self, a: &String) -> String {
        format!("(- {a})")
    }
    fn powi(&mut self, a: &String, k: i32) -> String {
        power(a, k)
    }
    fn sqrt(&mut self, a: &String) -> String {
        match self.dialect {
            Dialect::DReal => Self::native(Op::Sqrt, a),
            Dialect::Uninterpreted => self.uf(Op::Sqrt, a),
            Dialect::Cvc5 | Dialect::Polynomial => {
                self.fresh(|s| format!("(and (>= {s} 0.0) (= (* {s} {s}) {a}))"))
            }
        }
    }
    fn abs(&mut self, a: &String) -> String {
        format!("(ite (>= {a} 0.0) {a} (- {a}))")
    }
    fn sign(&mut self, a: &String) -> String {
        format!("(ite (> {a} 0.0) 1.0 (ite (< {a} 0.0) (- 1.0) 0.0))")
    }
    fn tanh(&mut self, a: &String) -> String {
        match self.dialect {
            Dialect::DReal => Self::native(Op::Tanh, a),
            Dialect::Cvc5 => format!("(- 1.0 (/ 2.0 (+ (exp (* 2.0 {a})) 1.0)))"),
            Dialect::Uninterpreted => self.uf(Op::Tanh, a),
            Dialect::Polynomial => self.fresh(|s| format!("(and (< (- 1.0) {s}) (< {s} 1.0))")),
        }
    }
    fn sin(&mut self, a: &String) -> String {
        self.periodic(Op::Sin, a)
    }
    fn cos(&mut self, a: &String) -> String {
        self.periodic(Op::Cos, a)
    }
    fn exp(&mut self, a: &String) -> String {
        match self.dialect {
            Dialect::DReal | Dialect::Cvc5 => Self::native(Op::Exp, a),
            Dialect::Uninterpreted => self.uf(Op::Exp, a),
            Dialect::Polynomial => self.fresh(|s| format!("(< 0.0 {s})")),
        }
    }
    fn atan(&mut self, a: &String) -> String {
        match self.dialect {
            Dialect::DReal => Self::native(Op::Atan, a),
            // cvc5's transcendental extension spells it `arctan`
            Dialect::Cvc5 => format!("(arctan {a})"),
            Dialect::Uninterpreted => self.uf(Op::Atan, a),
            Dialect::Polynomial => {
                // |atan| < π/2, with π/2 rounded up
                let h = real_literal(std::f64::consts::FRAC_PI_2.next_up()).unwrap_or_default();
                self.fresh(|s| format!("(and (< (- {h}) {s}) (< {s} {h}))"))
            }
        }
    }
    fn log(&mut self, a: &String) -> String {
        match self.dialect {
            Dialect::DReal => Self::native(Op::Log, a),
            // cvc5 has no logarithm: s = log a exactly when exp s = a
            Dialect::Cvc5 => self.fresh(|s| format!("(= (exp {s}) {a})")),
            Dialect::Uninterpreted => self.uf(Op::Log, a),
            // log a ≤ a − 1 wherever log is defined
            Dialect::Polynomial => self.fresh(|s| format!("(<= {s} (- {a} 1.0))")),
        }
    }
}

/// One SMT-LIB comment line `; ...` with its newline: printable ASCII kept,
/// everything else (newlines, `\r`, NUL, non-ASCII) written as `\u{..}`
/// escapes, since a comment ends at the first line break and solvers differ
/// on what else they accept in one.
pub fn smt_comment(s: &str) -> String {
    let mut out = String::from("; ");
    for c in s.chars() {
        if (' '..='~').contains(&c) && c != '\\' {
            out.push(c);
        } else {
            out.extend(c.escape_unicode());
        }
    }
    out.push('\n');
    out
}

/// `a^k` as repeated multiplication (`k < 0` as `1/a^|k|`, `k = 0` as `1.0`).
pub fn power(a: &str, k: i32) -> String {
    let m = k.unsigned_abs();
    let pos = match m {
        0 => "1.0".to_string(),
        1 => a.to_string(),
        _ => format!("(* {})", vec![a; m as usize].join(" ")),
    };
    if k < 0 {
        format!("(/ 1.0 {pos})")
    } else {
        pos
    }
}

/// A variable's bound `lo <= x <= hi` as an SMT-LIB assertion.
pub fn bound_assertion(sym: &str, lo: f64, hi: f64) -> Result<String, SmtError> {
    let l = real_literal(lo).ok_or(SmtError::NonFinite {
        node: u32::MAX,
        value: lo,
    })?;
    let h = real_literal(hi).ok_or(SmtError::NonFinite {
        node: u32::MAX,
        value: hi,
    })?;
    Ok(format!(
        "(assert (<= {l} {sym}))\n(assert (<= {sym} {h}))\n"
    ))
}

/// A complete script: header comments, logic, variable declarations with
/// bounds on every variable, the terms, one assertion, `(check-sat)` and
/// optionally `(get-model)`. `body` is a formula over `terms.roots`.
#[derive(Clone, Debug)]
pub struct Script<'a> {
    /// Comment lines (without `;`), e.g. what the query means; written
    /// through [`smt_comment`], one comment line per line.
    pub comments: Vec<String>,
    /// Dialect (selects the logic).
    pub dialect: Dialect,
    /// `set-option` lines, e.g. `(set-option :precision 0.001)`.
    pub options: Vec<String>,
    /// The graph.
    pub graph: &'a Graph,
    /// Bounds `[lo, hi]` for every variable of the graph, in index order.
    pub bounds: &'a [(f64, f64)],
    /// Ask for a model after `sat`.
    pub get_model: bool,
}

impl Script<'_> {
    /// Render `(assert body)` where `body` is produced from the root terms.
    pub fn render(
        &self,
        roots: &[Id],
        sharing: Sharing,
        body: impl FnOnce(&[String]) -> String,
    ) -> Result<String, SmtError> {
        let t = emit_terms(self.graph, roots, self.dialect, sharing)?;
        let mut s = String::new();
        for c in &self.comments {
            // a comment with line breaks becomes several comment lines
            for line in c.lines() {
                s.push_str(&smt_comment(line));
            }
        }
        for o in &self.options {
            let _ = writeln!(s, "{o}");
        }
        let _ = writeln!(s, "(set-logic {})", self.dialect.logic());
        s.push_str(&t.var_decls);
        for (i, &(lo, hi)) in self.bounds.iter().enumerate() {
            s.push_str(&bound_assertion(&var_symbol(self.graph, i as u32), lo, hi)?);
        }
        s.push_str(&t.decls);
        s.push_str(&t.side);
        let b = body(&t.roots);
        let _ = writeln!(s, "(assert {})", t.wrap(&b));
        s.push_str("(check-sat)\n");
        if self.get_model {
            s.push_str("(get-model)\n");
        }
        s.push_str("(exit)\n");
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_decimals_of_simple_values() {
        assert_eq!(exact_decimal(0.5).unwrap(), "0.5");
        assert_eq!(exact_decimal(-2.0).unwrap(), "-2.0");
        assert_eq!(exact_decimal(0.0).unwrap(), "0.0");
        assert_eq!(exact_decimal(-0.0).unwrap(), "0.0");
        assert_eq!(exact_decimal(1e21).unwrap(), "1000000000000000000000.0");
        assert_eq!(
            exact_decimal(0.1).unwrap(),
            "0.1000000000000000055511151231257827021181583404541015625"
        );
        assert!(!real_literal(-1.5e-5).unwrap().contains('e'));
        assert!(exact_decimal(f64::NAN).is_none());
    }

    /// The value of a literal written by [`short_literal`], rebuilt exactly in
    /// f64 (the denominator's digits are checked to be exactly those of `2^k`).
    fn parse_short(s: &str) -> f64 {
        let (neg, body) = match s.strip_prefix("(- ").and_then(|r| r.strip_suffix(')')) {
            Some(b) => (true, b),
            None => (false, s),
        };
        let v = match body.strip_prefix("(/ ").and_then(|r| r.strip_suffix(')')) {
            Some(q) => {
                let (m, d) = q.split_once(' ').unwrap();
                let m: f64 = m.parse().unwrap();
                let den: f64 = d.parse().unwrap();
                let bits = den.to_bits();
                assert_eq!(bits & ((1u64 << 52) - 1), 0, "{d} is not a power of two");
                let k = ((bits >> 52) & 0x7ff) as i64 - 1023;
                let mut p = BigDec::from_u64(1);
                for _ in 0..k {
                    p.mul_small(2);
                }
                assert_eq!(format!("{}.0", p.to_digits()), d, "2^{k}");
                m / den
            }
            None => body.parse::<f64>().unwrap(),
        };
        if neg {
            -v
        } else {
            v
        }
    }

    #[test]
    fn short_literals_are_exact_and_short() {
        assert_eq!(short_literal(0.5).unwrap(), "0.5");
        assert_eq!(short_literal(-2.0).unwrap(), "(- 2.0)");
        assert_eq!(short_literal(0.0).unwrap(), "0.0");
        assert_eq!(
            short_literal(0.1).unwrap(),
            "(/ 3602879701896397.0 36028797018963968.0)"
        );
        assert!(short_literal(f64::INFINITY).is_none());
        let mut x = 0x1234_5678_9abc_def0u64;
        for _ in 0..2000 {
            // xorshift over all bit patterns of finite values
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            let v = f64::from_bits(x);
            if !v.is_finite() || v.abs() < 1e-290 {
                continue;
            }
            let s = short_literal(v).unwrap();
            assert!(s.len() <= real_literal(v).unwrap().len(), "{v:e}: {s}");
            assert_eq!(parse_short(&s).to_bits(), v.to_bits(), "{v:e}: {s}");
        }
        for v in [
            1e-18,
            3.4276851827961166e-19,
            -0.0048126038831310305,
            1.0 / 3.0,
        ] {
            let s = short_literal(v).unwrap();
            assert_eq!(parse_short(&s), v, "{s}");
            assert!(s.len() < 64, "{v:e}: {s}");
        }
        let (m, e) = dyadic_parts(-0.375).unwrap();
        assert_eq!((m, e), (-3, -3));
    }

    #[test]
    fn shared_nodes_are_bound_once() {
        let mut g = Graph::with_vars(&["x"]);
        let x = g.var(0);
        let t = g.tanh(x);
        let s = g.mul(t, t);
        let r = emit_terms(&g, &[s], Dialect::DReal, Sharing::DefineFun).unwrap();
        assert_eq!(r.decls.matches("(tanh x)").count(), 1);
        assert_eq!(r.roots.len(), 1);
    }

    #[test]
    fn macros_take_every_variable_and_replace_let() {
        let mut g = Graph::with_vars(&["x", "y"]);
        let (x, y) = (g.var(0), g.var(1));
        let s = g.add(x, y);
        let t = g.tanh(s);
        let r = g.mul(t, t);
        let m = emit_terms(&g, &[r], Dialect::DReal, Sharing::Macro).unwrap();
        let (id, root) = (node_symbol(t), node_symbol(r));
        assert_eq!(
            m.decls,
            format!(
                "(define-fun {id} ((x Real) (y Real)) Real (tanh (+ x y)))\n\
                 (define-fun {root} ((x Real) (y Real)) Real (* ({id} x y) ({id} x y)))\n"
            )
        );
        // roots are bound too (they are used by the formula around them)
        assert_eq!(m.roots, vec![format!("({root} x y)")]);
        assert!(m.let_open.is_empty() && m.let_close.is_empty());
        // no variables: nothing to abstract over, shared terms are inlined
        let mut c = Graph::new();
        let one = c.constant(0.5);
        let th = c.tanh(one);
        let sq = c.mul(th, th);
        let m = emit_terms(&c, &[sq], Dialect::DReal, Sharing::Macro).unwrap();
        assert!(m.decls.is_empty());
        assert_eq!(m.roots, vec!["(* (tanh 0.5) (tanh 0.5))".to_string()]);
    }
}
