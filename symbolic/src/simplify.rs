//! egg simplification with sound real-arithmetic rules.
//!
//! The IR is copied into an e-graph node by node (one `add` per reachable IR
//! node, so the DAG's sharing is kept and nothing is tree-expanded), the
//! rules of [`rules`] run under the [`Limits`] (always set), and the result is
//! extracted back into a fresh [`Graph`] with one IR node per e-class, so
//! sharing is restored. The result is never larger than the input: if
//! extraction gives more DAG nodes, the input is copied unchanged and the
//! report says so ([`SimplifyReport::kept_input`]).
//!
//! Soundness rules (docs/method.md):
//! * every rewrite holds over the reals; rewrites that drop a subterm
//!   (`x·0 → 0`, `x − x → 0`, `x^0 → 1`) are guarded so they only fire when
//!   the dropped term is defined everywhere (no division by a possibly-zero
//!   term, no `sqrt`, no negative power), so they never enlarge the domain of
//!   definition of an expression;
//! * constants are folded only when the f64 result equals the real result
//!   exactly (checked with error-free transformations: TwoSum for `+ −`, an
//!   fma residual for `· / sqrt`); transcendental functions are never folded
//!   except at the points the rules name (`tanh 0 = 0`, `sin 0 = 0`,
//!   `cos 0 = 1`, `exp 0 = 1`);
//! * `-0.0` is never produced as a constant distinct from `0.0`.

use std::collections::HashMap;
use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

use egg::{
    rewrite as rw, Analysis, CostFunction, DidMerge, EGraph, Extractor, Id as EId, Language,
    RecExpr, Rewrite, Runner, Subst, Var,
};

use crate::graph::{Graph, Id};
use crate::op::{Domain, Op};

/// Runner limits (always set; egg's defaults are not relied upon).
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    /// Maximum rewrite iterations.
    pub iterations: usize,
    /// Maximum e-graph nodes.
    pub nodes: usize,
    /// Maximum wall-clock time in seconds.
    pub seconds: f64,
}

impl Default for Limits {
    /// Iteration and node limits only, the time limit out of reach: a run
    /// stopped by the clock would make the simplified DAG — and with it the
    /// certificate, the SMT files and the audit — depend on the machine's
    /// speed (issue 15, reproducible bytes). 8 iterations and 50 000
    /// e-nodes bound the work.
    fn default() -> Self {
        Limits {
            iterations: 8,
            nodes: 50_000,
            seconds: 1.0e6,
        }
    }
}

/// What the runner did.
#[derive(Clone, Debug, PartialEq)]
pub struct SimplifyReport {
    /// egg's stop reason, printed (`Saturated`, `IterationLimit(8)`, ...).
    pub stop_reason: String,
    /// Iterations run.
    pub iterations: usize,
    /// DAG nodes reachable from the roots before.
    pub nodes_before: usize,
    /// DAG nodes reachable from the roots after.
    pub nodes_after: usize,
    /// E-graph nodes when the runner stopped.
    pub egraph_nodes: usize,
    /// E-graph classes when the runner stopped.
    pub egraph_classes: usize,
    /// True if extraction gave a larger DAG than the input, so the input was
    /// copied unchanged instead (then `nodes_after == nodes_before`).
    pub kept_input: bool,
    /// Wall-clock seconds for the whole call (conversion, run, extraction).
    pub seconds: f64,
}

/// A simplified copy: a fresh graph (same variable names) and the new roots.
#[derive(Clone, Debug)]
pub struct Simplified {
    /// The new graph.
    pub graph: Graph,
    /// The roots, in the order given.
    pub roots: Vec<Id>,
    /// Runner report.
    pub report: SimplifyReport,
}

/// An f64 constant read as an exact rational; ordered and hashed by its bits.
/// `-0.0` is normalised to `0.0` on construction, so the two are one constant.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Num(u64);

impl Num {
    /// The constant `v` (`-0.0` becomes `0.0`).
    pub fn new(v: f64) -> Num {
        let v = if v == 0.0 { 0.0 } else { v };
        Num(v.to_bits())
    }

    /// The value.
    pub fn value(self) -> f64 {
        f64::from_bits(self.0)
    }
}

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // `{:?}` of an f64 is the shortest string that parses back to the same bits.
        write!(f, "{:?}", self.value())
    }
}

impl FromStr for Num {
    type Err = std::num::ParseFloatError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        s.parse::<f64>().map(Num::new)
    }
}

/// Variable index, written `v3`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct VarIdx(pub u32);

impl fmt::Display for VarIdx {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "v{}", self.0)
    }
}

impl FromStr for VarIdx {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        s.strip_prefix('v')
            .and_then(|d| d.parse::<u32>().ok())
            .map(VarIdx)
            .ok_or_else(|| format!("not a variable: {s}"))
    }
}

/// Integer exponent of `powi`, written `#3` (a leaf child of `powi`, never a real value).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Exponent(pub i32);

impl fmt::Display for Exponent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "#{}", self.0)
    }
}

impl FromStr for Exponent {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        s.strip_prefix('#')
            .and_then(|d| d.parse::<i32>().ok())
            .map(Exponent)
            .ok_or_else(|| format!("not an exponent: {s}"))
    }
}

mod lang {
    // The variants mirror `Op` one to one; `define_language!` accepts no
    // per-variant doc comments, so they are documented on the enum.
    #![allow(missing_docs)]
    use super::{Exponent, Num, VarIdx};
    use egg::{define_language, Id as EId};

    define_language! {
        /// The IR's ops as an egg language, one variant per [`crate::Op`]:
        /// `+ - * /`, `neg`, `powi` (second child an [`Exponent`] leaf `#k`),
        /// `sqrt abs tanh sin cos exp atan log sign`, constants [`Num`], variables
        /// [`VarIdx`] (`v3`) and the exponent leaves `Int`.
        pub enum Math {
            "+" = Add([EId; 2]),
            "-" = Sub([EId; 2]),
            "*" = Mul([EId; 2]),
            "/" = Div([EId; 2]),
            "neg" = Neg(EId),
            "powi" = Powi([EId; 2]),
            "sqrt" = Sqrt(EId),
            "abs" = Abs(EId),
            "tanh" = Tanh(EId),
            "sin" = Sin(EId),
            "cos" = Cos(EId),
            "exp" = Exp(EId),
            "atan" = Atan(EId),
            "log" = Log(EId),
            "sign" = Sign(EId),
            Const(Num),
            Var(VarIdx),
            Int(Exponent),
        }
    }
}
pub use lang::Math;

/// Per-class facts: an exact constant value, and whether the class holds a
/// term defined at every real point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Facts {
    /// The class's exact value, if it is a constant (folded only when exact).
    pub value: Option<Num>,
    /// The class contains a term defined for all real values of the variables.
    pub total: bool,
}

/// Constant folding (exact only) and definedness.
#[derive(Default, Clone, Copy, Debug)]
pub struct ConstFold;

/// `2^-400` and `2^400`: inside this range (or at 0) a nonzero product or
/// quotient residual cannot underflow, so a zero fma residual proves exactness.
const SAFE_LO: f64 = 3.872591914849318e-121;
const SAFE_HI: f64 = 2.5822498780869086e120;

fn safe(x: f64) -> bool {
    x == 0.0 || (x.abs() >= SAFE_LO && x.abs() <= SAFE_HI)
}

/// `a + b` if the f64 sum is exact (TwoSum residual is zero).
pub fn exact_add(a: f64, b: f64) -> Option<f64> {
    let s = a + b;
    if !s.is_finite() || !a.is_finite() || !b.is_finite() {
        return None;
    }
    // Knuth's TwoSum: s + err == a + b exactly.
    let bb = s - a;
    let err = (a - (s - bb)) + (b - bb);
    (err == 0.0).then_some(s)
}

/// `a · b` if the f64 product is exact (fma residual is zero, no underflow).
pub fn exact_mul(a: f64, b: f64) -> Option<f64> {
    let p = a * b;
    if !p.is_finite() || !safe(a) || !safe(b) || !safe(p) {
        return None;
    }
    if p == 0.0 {
        return (a == 0.0 || b == 0.0).then_some(0.0);
    }
    (a.mul_add(b, -p) == 0.0).then_some(p)
}

/// `a / b` if the f64 quotient is exact (`q·b − a == 0` by fma, no underflow).
pub fn exact_div(a: f64, b: f64) -> Option<f64> {
    if b == 0.0 {
        return None;
    }
    let q = a / b;
    if !q.is_finite() || !safe(a) || !safe(b) || !safe(q) {
        return None;
    }
    if q == 0.0 {
        return (a == 0.0).then_some(0.0);
    }
    (q.mul_add(b, -a) == 0.0).then_some(q)
}

/// `a^k` by exact multiplications (and one exact division for `k < 0`).
pub fn exact_powi(a: f64, k: i32) -> Option<f64> {
    if k == 0 {
        return Some(1.0);
    }
    if k.unsigned_abs() > 64 {
        return None;
    }
    let mut p = a;
    for _ in 1..k.unsigned_abs() {
        p = exact_mul(p, a)?;
    }
    if k < 0 {
        exact_div(1.0, p)
    } else {
        Some(p)
    }
}

/// `sqrt(a)` if it is exact (`s·s − a == 0` by fma).
pub fn exact_sqrt(a: f64) -> Option<f64> {
    if a < 0.0 || !a.is_finite() || !safe(a) {
        return None;
    }
    let s = a.sqrt();
    if !safe(s) {
        return None;
    }
    (s.mul_add(s, -a) == 0.0).then_some(s)
}

impl Analysis<Math> for ConstFold {
    type Data = Facts;

    fn make(egraph: &mut EGraph<Math, Self>, enode: &Math, _id: EId) -> Facts {
        let d = |i: &EId| egraph[*i].data;
        let v = |i: &EId| egraph[*i].data.value.map(Num::value);
        let both = |a: &EId, b: &EId| Some((v(a)?, v(b)?));
        let value = match enode {
            Math::Const(c) => Some(c.value()),
            Math::Var(_) | Math::Int(_) => None,
            Math::Add([a, b]) => both(a, b).and_then(|(x, y)| exact_add(x, y)),
            Math::Sub([a, b]) => both(a, b).and_then(|(x, y)| exact_add(x, -y)),
            Math::Mul([a, b]) => both(a, b).and_then(|(x, y)| exact_mul(x, y)),
            Math::Div([a, b]) => both(a, b).and_then(|(x, y)| exact_div(x, y)),
            Math::Neg(a) => v(a).map(|x| -x),
            Math::Abs(a) => v(a).map(f64::abs),
            Math::Sign(a) => v(a).map(crate::op::sign_f64),
            Math::Sqrt(a) => v(a).and_then(exact_sqrt),
            Math::Powi([a, k]) => match (v(a), exponent_of(egraph, *k)) {
                (Some(x), Some(k)) => exact_powi(x, k),
                _ => None,
            },
            // never folded (only the rules' points: tanh 0, sin 0, cos 0,
            // exp 0, atan 0, log 1)
            Math::Tanh(_)
            | Math::Sin(_)
            | Math::Cos(_)
            | Math::Exp(_)
            | Math::Atan(_)
            | Math::Log(_) => None,
        };
        let value = value.filter(|x| x.is_finite()).map(Num::new);
        let total = match enode {
            Math::Const(c) => c.value().is_finite(),
            Math::Var(_) | Math::Int(_) => true,
            Math::Add([a, b]) | Math::Sub([a, b]) | Math::Mul([a, b]) => d(a).total && d(b).total,
            Math::Div([a, b]) => d(a).total && d(b).total && v(b).is_some_and(|y| y != 0.0),
            Math::Sqrt(a) => d(a).total && v(a).is_some_and(|x| x >= 0.0),
            Math::Log(a) => d(a).total && v(a).is_some_and(|x| x > 0.0),
            Math::Powi([a, k]) => {
                d(a).total
                    && match exponent_of(egraph, *k) {
                        Some(k) if k >= 0 => true,
                        _ => v(a).is_some_and(|x| x != 0.0),
                    }
            }
            Math::Neg(a)
            | Math::Abs(a)
            | Math::Tanh(a)
            | Math::Sin(a)
            | Math::Cos(a)
            | Math::Exp(a)
            | Math::Atan(a)
            | Math::Sign(a) => d(a).total,
        };
        Facts {
            value,
            total: total || value.is_some(),
        }
    }

    fn merge(&mut self, to: &mut Facts, from: Facts) -> DidMerge {
        let mut changed_to = false;
        let mut changed_from = false;
        match (to.value, from.value) {
            (None, Some(_)) => {
                to.value = from.value;
                changed_to = true;
            }
            (Some(_), None) => changed_from = true,
            // Two exact values of real-equal terms are the same real, hence the
            // same f64; keep `to` if this were ever violated.
            _ => {}
        }
        if from.total && !to.total {
            to.total = true;
            changed_to = true;
        } else if to.total && !from.total {
            changed_from = true;
        }
        DidMerge(changed_to, changed_from)
    }

    fn modify(egraph: &mut EGraph<Math, Self>, id: EId) {
        if let Some(c) = egraph[id].data.value {
            let added = egraph.add(Math::Const(c));
            egraph.union(id, added);
            // a constant class needs nothing but its constant
            egraph[id].nodes.retain(|n| n.is_leaf());
        }
    }
}

fn exponent_of(egraph: &EGraph<Math, ConstFold>, id: EId) -> Option<i32> {
    egraph[id].nodes.iter().find_map(|n| match n {
        Math::Int(Exponent(k)) => Some(*k),
        _ => None,
    })
}

fn is_total(var: &str) -> impl Fn(&mut EGraph<Math, ConstFold>, EId, &Subst) -> bool {
    let var: Var = var.parse().expect("pattern variable");
    move |egraph, _, subst| egraph[subst[var]].data.total
}

/// The rewrite rules; all hold over the reals. Rules that drop a subterm
/// are guarded by `is_total` (the dropped term is defined everywhere).
#[rustfmt::skip]
pub fn rules() -> Vec<Rewrite<Math, ConstFold>> {
    vec![
        rw!("add-zero";     "(+ ?a 0)"              => "?a"),
        rw!("zero-add";     "(+ 0 ?a)"              => "?a"),
        rw!("sub-zero";     "(- ?a 0)"              => "?a"),
        rw!("zero-sub";     "(- 0 ?a)"              => "(neg ?a)"),
        rw!("sub-self";     "(- ?a ?a)"             => "0" if is_total("?a")),
        rw!("mul-one";      "(* ?a 1)"              => "?a"),
        rw!("one-mul";      "(* 1 ?a)"              => "?a"),
        rw!("mul-zero";     "(* ?a 0)"              => "0" if is_total("?a")),
        rw!("zero-mul";     "(* 0 ?a)"              => "0" if is_total("?a")),
        rw!("mul-neg-one";  "(* ?a -1)"             => "(neg ?a)"),
        rw!("neg-one-mul";  "(* -1 ?a)"             => "(neg ?a)"),
        rw!("div-one";      "(/ ?a 1)"              => "?a"),
        rw!("div-neg-one";  "(/ ?a -1)"             => "(neg ?a)"),
        rw!("neg-neg";      "(neg (neg ?a))"        => "?a"),
        rw!("neg-sub";      "(neg (- ?a ?b))"       => "(- ?b ?a)"),
        rw!("add-neg";      "(+ ?a (neg ?b))"       => "(- ?a ?b)"),
        rw!("neg-add";      "(+ (neg ?a) ?b)"       => "(- ?b ?a)"),
        rw!("sub-neg";      "(- ?a (neg ?b))"       => "(+ ?a ?b)"),
        rw!("neg-mul";      "(* (neg ?a) ?b)"       => "(neg (* ?a ?b))"),
        rw!("mul-neg";      "(* ?a (neg ?b))"       => "(neg (* ?a ?b))"),
        rw!("neg-mul-neg";  "(* (neg ?a) (neg ?b))" => "(* ?a ?b)"),
        rw!("neg-div";      "(/ (neg ?a) ?b)"       => "(neg (/ ?a ?b))"),
        rw!("powi-one";     "(powi ?a #1)"          => "?a"),
        rw!("powi-zero";    "(powi ?a #0)"          => "1" if is_total("?a")),
        rw!("abs-neg";      "(abs (neg ?a))"        => "(abs ?a)"),
        rw!("abs-abs";      "(abs (abs ?a))"        => "(abs ?a)"),
        rw!("cos-neg";      "(cos (neg ?a))"        => "(cos ?a)"),
        // sign is odd and idempotent, and |a|·sign(a) = a, at 0 too (0 = 0);
        // nothing drops or adds a term (no rule turns `0 / a`, the
        // derivative of sign, into 0: there is no `0 / ?a` rule, and `0 / a`
        // is not total unless `a` is a nonzero constant)
        rw!("sign-neg";     "(sign (neg ?a))"       => "(neg (sign ?a))"),
        rw!("sign-sign";    "(sign (sign ?a))"      => "(sign ?a)"),
        rw!("abs-sign";     "(* (abs ?a) (sign ?a))" => "?a"),
        rw!("tanh-zero";    "(tanh 0)"              => "0"),
        rw!("sin-zero";     "(sin 0)"               => "0"),
        rw!("cos-zero";     "(cos 0)"               => "1"),
        rw!("exp-zero";     "(exp 0)"               => "1"),
        rw!("atan-zero";    "(atan 0)"              => "0"),
        rw!("log-one";      "(log 1)"               => "0"),
        rw!("comm-add";     "(+ ?a ?b)"             => "(+ ?b ?a)"),
        rw!("comm-mul";     "(* ?a ?b)"             => "(* ?b ?a)"),
    ]
}

/// egg's `Math` language as a domain: a value is the id of an added node,
/// and `add` is the container's own (an e-graph's or a `RecExpr`'s) `add`.
struct EggNodes<F: FnMut(Math) -> EId>(F);

impl<F: FnMut(Math) -> EId> Domain for EggNodes<F> {
    type Val = EId;
    fn constant(&mut self, v: f64) -> EId {
        (self.0)(Math::Const(Num::new(v)))
    }
    fn var(&mut self, i: u32) -> EId {
        (self.0)(Math::Var(VarIdx(i)))
    }
    fn add(&mut self, a: &EId, b: &EId) -> EId {
        (self.0)(Math::Add([*a, *b]))
    }
    fn sub(&mut self, a: &EId, b: &EId) -> EId {
        (self.0)(Math::Sub([*a, *b]))
    }
    fn mul(&mut self, a: &EId, b: &EId) -> EId {
        (self.0)(Math::Mul([*a, *b]))
    }
    fn div(&mut self, a: &EId, b: &EId) -> EId {
        (self.0)(Math::Div([*a, *b]))
    }
    fn neg(&mut self, a: &EId) -> EId {
        (self.0)(Math::Neg(*a))
    }
    fn powi(&mut self, a: &EId, k: i32) -> EId {
        let e = (self.0)(Math::Int(Exponent(k)));
        (self.0)(Math::Powi([*a, e]))
    }
    fn sqrt(&mut self, a: &EId) -> EId {
        (self.0)(Math::Sqrt(*a))
    }
    fn abs(&mut self, a: &EId) -> EId {
        (self.0)(Math::Abs(*a))
    }
    fn tanh(&mut self, a: &EId) -> EId {
        (self.0)(Math::Tanh(*a))
    }
    fn sin(&mut self, a: &EId) -> EId {
        (self.0)(Math::Sin(*a))
    }
    fn cos(&mut self, a: &EId) -> EId {
        (self.0)(Math::Cos(*a))
    }
    fn exp(&mut self, a: &EId) -> EId {
        (self.0)(Math::Exp(*a))
    }
    fn atan(&mut self, a: &EId) -> EId {
        (self.0)(Math::Atan(*a))
    }
    fn log(&mut self, a: &EId) -> EId {
        (self.0)(Math::Log(*a))
    }
    fn sign(&mut self, a: &EId) -> EId {
        (self.0)(Math::Sign(*a))
    }
}

/// Copy the sub-DAG of `roots` node by node through `add` (memoised, so
/// shared nodes are added once); returns the roots' ids.
fn copy_to_egg(g: &Graph, roots: &[Id], add: impl FnMut(Math) -> EId) -> Vec<EId> {
    let mut dom = EggNodes(add);
    let mut map: HashMap<Id, EId> = HashMap::new();
    for id in g.reachable(roots) {
        let n = g.node(id);
        let args: Vec<EId> = n.args[..n.op.arity()].iter().map(|c| map[c]).collect();
        let e = n.op.apply(&mut dom, &args);
        map.insert(id, e);
    }
    roots.iter().map(|r| map[r]).collect()
}

/// Add the sub-DAG of `roots` to `egraph`, one `add` per reachable IR node
/// (memoised, so shared nodes are added once). Returns the roots' classes.
pub fn add_to_egraph<N: Analysis<Math>>(
    egraph: &mut EGraph<Math, N>,
    g: &Graph,
    roots: &[Id],
) -> Vec<EId> {
    copy_to_egg(g, roots, |m| egraph.add(m))
}

/// The sub-DAG of `root` as a `RecExpr` (shared IR nodes appear once; a
/// `RecExpr` refers to earlier entries by index, so it is itself a DAG).
pub fn to_rec_expr(g: &Graph, root: Id) -> RecExpr<Math> {
    let mut expr = RecExpr::default();
    copy_to_egg(g, &[root], |m| expr.add(m));
    expr
}

/// Errors converting a `RecExpr` back to IR.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FromRecExprError {
    /// The expression is empty.
    #[error("empty expression")]
    Empty,
    /// An exponent leaf appears where a real value is expected, or `powi`'s
    /// second child is not an exponent leaf.
    #[error("entry {index}: exponent misplaced")]
    Exponent {
        /// Index of the offending entry.
        index: usize,
    },
}

/// Add a `RecExpr` (its last entry is the root) to `g`; returns the root's id.
pub fn from_rec_expr(g: &mut Graph, expr: &RecExpr<Math>) -> Result<Id, FromRecExprError> {
    let nodes = expr.as_ref();
    if nodes.is_empty() {
        return Err(FromRecExprError::Empty);
    }
    let mut ids: Vec<Option<Id>> = Vec::with_capacity(nodes.len());
    for (index, node) in nodes.iter().enumerate() {
        let c = |k: EId| ids[usize::from(k)].ok_or(FromRecExprError::Exponent { index });
        let new = match node {
            Math::Int(_) => None,
            Math::Powi([a, k]) => {
                let Math::Int(Exponent(k)) = nodes[usize::from(*k)] else {
                    return Err(FromRecExprError::Exponent { index });
                };
                let a = c(*a)?;
                Some(g.powi(a, k))
            }
            other => {
                let op = op_of(other).expect("not an exponent or powi");
                let ch = other.children();
                let a = if !ch.is_empty() { c(ch[0])? } else { Id(0) };
                let b = if ch.len() > 1 { c(ch[1])? } else { Id(0) };
                Some(match op {
                    Op::Var(i) => g.var(i),
                    op => g.add_node(op, [a, b]),
                })
            }
        };
        ids.push(new);
    }
    ids[nodes.len() - 1].ok_or(FromRecExprError::Exponent {
        index: nodes.len() - 1,
    })
}

/// The IR op of an e-node (`None` for exponent leaves; `Powi` needs its exponent
/// child, so it is handled by callers).
fn op_of(n: &Math) -> Option<Op> {
    Some(match n {
        Math::Const(c) => Op::constant(c.value()),
        Math::Var(VarIdx(i)) => Op::Var(*i),
        Math::Add(_) => Op::Add,
        Math::Sub(_) => Op::Sub,
        Math::Mul(_) => Op::Mul,
        Math::Div(_) => Op::Div,
        Math::Neg(_) => Op::Neg,
        Math::Sqrt(_) => Op::Sqrt,
        Math::Abs(_) => Op::Abs,
        Math::Tanh(_) => Op::Tanh,
        Math::Sin(_) => Op::Sin,
        Math::Cos(_) => Op::Cos,
        Math::Exp(_) => Op::Exp,
        Math::Atan(_) => Op::Atan,
        Math::Log(_) => Op::Log,
        Math::Sign(_) => Op::Sign,
        Math::Powi(_) | Math::Int(_) => return None,
    })
}

/// Extraction cost: tree size as an f64 (does not saturate like an integer
/// on heavily shared DAGs; the DAG is rebuilt with one node per class, so
/// this only chooses among e-nodes, it is not the result's size).
/// Exponent leaves are free.
pub struct TreeSize;

impl CostFunction<Math> for TreeSize {
    type Cost = f64;
    fn cost<C>(&mut self, enode: &Math, mut costs: C) -> f64
    where
        C: FnMut(EId) -> f64,
    {
        let own = if matches!(enode, Math::Int(_)) {
            0.0
        } else {
            1.0
        };
        enode.fold(own, |sum, i| sum + costs(i))
    }
}

/// Rebuild the chosen e-nodes of `roots` into `out`, one IR node per e-class.
/// Returns `None` if the choice has a cycle (possible only if tree costs lost
/// precision) or refers to a class without a choice.
fn rebuild(
    egraph: &EGraph<Math, ConstFold>,
    ex: &Extractor<'_, TreeSize, Math, ConstFold>,
    roots: &[EId],
    out: &mut Graph,
) -> Option<Vec<Id>> {
    let mut done: HashMap<EId, Id> = HashMap::new();
    let mut on_stack: HashMap<EId, bool> = HashMap::new();
    let mut result = Vec::with_capacity(roots.len());
    for &r in roots {
        let r = egraph.find(r);
        // explicit stack: (class, children pushed?)
        let mut stack = vec![(r, false)];
        while let Some((c, expanded)) = stack.pop() {
            if done.contains_key(&c) {
                continue;
            }
            let node = ex.find_best_node(c);
            if !ex.find_best_cost(c).is_finite() {
                return None;
            }
            let real_children: Vec<EId> = match node {
                Math::Powi([a, _]) => vec![egraph.find(*a)],
                n => n.children().iter().map(|&k| egraph.find(k)).collect(),
            };
            if !expanded {
                if on_stack.get(&c).copied().unwrap_or(false) {
                    return None; // cycle
                }
                on_stack.insert(c, true);
                stack.push((c, true));
                for &k in &real_children {
                    if !done.contains_key(&k) {
                        if on_stack.get(&k).copied().unwrap_or(false) {
                            return None;
                        }
                        stack.push((k, false));
                    }
                }
                continue;
            }
            let id = match node {
                Math::Powi([_, k]) => {
                    let k = exponent_of(egraph, *k)?;
                    out.powi(done[&real_children[0]], k)
                }
                Math::Int(_) => return None,
                n => match op_of(n)? {
                    Op::Var(i) => out.var(i),
                    op => {
                        let a = real_children.first().map_or(Id(0), |k| done[k]);
                        let b = real_children.get(1).map_or(Id(0), |k| done[k]);
                        out.add_node(op, [a, b])
                    }
                },
            };
            on_stack.insert(c, false);
            done.insert(c, id);
        }
        result.push(done[&r]);
    }
    Some(result)
}

/// Simplify `roots` of `g` with [`rules`] under `limits`. The result is a
/// fresh graph with the same variable names, never larger (in DAG nodes
/// reachable from the roots) than the input.
pub fn simplify(g: &Graph, roots: &[Id], limits: &Limits) -> Simplified {
    let start = Instant::now();
    let nodes_before = g.count_nodes(roots);
    let mut egraph: EGraph<Math, ConstFold> = EGraph::new(ConstFold);
    let classes = add_to_egraph(&mut egraph, g, roots);
    egraph.rebuild();
    let runner = Runner::default()
        .with_iter_limit(limits.iterations)
        .with_node_limit(limits.nodes)
        .with_time_limit(Duration::from_secs_f64(limits.seconds.max(0.0)))
        .with_egraph(egraph)
        .run(&rules());
    let stop_reason = match &runner.stop_reason {
        Some(r) => format!("{r:?}"),
        None => "None".into(),
    };
    let iterations = runner.iterations.len();
    let egraph = &runner.egraph;
    let ex = Extractor::new(egraph, TreeSize);
    let mut out = Graph::with_vars(g.var_names());
    let extracted = rebuild(egraph, &ex, &classes, &mut out);
    let (graph, new_roots, kept_input) = match extracted {
        Some(r) if out.count_nodes(&r) <= nodes_before => {
            // rebuild into a graph holding only reachable nodes
            let mut clean = Graph::with_vars(g.var_names());
            let vars = clean.vars();
            let r = clean.import(&out, &r, &vars);
            (clean, r, false)
        }
        _ => {
            let mut copy = Graph::with_vars(g.var_names());
            let vars = copy.vars();
            let r = copy.import(g, roots, &vars);
            (copy, r, true)
        }
    };
    let nodes_after = graph.count_nodes(&new_roots);
    Simplified {
        report: SimplifyReport {
            stop_reason,
            iterations,
            nodes_before,
            nodes_after,
            egraph_nodes: egraph.total_number_of_nodes(),
            egraph_classes: egraph.number_of_classes(),
            kept_input,
            seconds: start.elapsed().as_secs_f64(),
        },
        graph,
        roots: new_roots,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exact_folds() {
        assert_eq!(exact_add(0.5, 0.25), Some(0.75));
        assert_eq!(exact_add(0.1, 0.2), None);
        assert_eq!(exact_add(1e16, 1.0), None);
        assert_eq!(exact_mul(3.0, 0.5), Some(1.5));
        assert_eq!(exact_mul(0.1, 3.0), None);
        assert_eq!(exact_mul(1e-300, 1e-300), None);
        assert_eq!(exact_div(1.0, 4.0), Some(0.25));
        assert_eq!(exact_div(1.0, 3.0), None);
        assert_eq!(exact_div(1.0, 0.0), None);
        assert_eq!(exact_sqrt(2.25), Some(1.5));
        assert_eq!(exact_sqrt(2.0), None);
        assert_eq!(exact_powi(3.0, 3), Some(27.0));
        assert_eq!(exact_powi(2.0, -2), Some(0.25));
        assert_eq!(exact_powi(3.0, -1), None);
        assert_eq!(Num::new(-0.0), Num::new(0.0));
    }

    #[test]
    fn rec_expr_round_trip() {
        let mut g = Graph::with_vars(&["x", "y"]);
        let x = g.var(0);
        let y = g.var(1);
        let p = g.powi(x, 3);
        let s = g.add(p, y);
        let t = g.tanh(s);
        let r = g.mul(t, t);
        let e = to_rec_expr(&g, r);
        let mut h = Graph::with_vars(&["x", "y"]);
        let r2 = from_rec_expr(&mut h, &e).unwrap();
        assert_eq!(h.to_infix(r2), g.to_infix(r));
        assert_eq!(h.count_nodes(&[r2]), g.count_nodes(&[r]));
    }
}
