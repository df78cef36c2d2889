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

mod affine;
mod facts;
mod interval;

use std::fmt::Write as _;

use serde::{Deserialize, Serialize};
use symbolic::op::IntervalBox;
use symbolic::smt::lit;
use symbolic::{Graph, Id, Interval};

use affine::{affine_section, lin_term};
pub(crate) use affine::{form_finite, LinearStep};
pub(crate) use facts::{Fact, FactFn, FactMap};
use interval::interval_section;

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
    let mut facts = FactMap::new();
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

/// How a condition root is re-proved on a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RootArgument {
    /// Natural interval lemmas.
    Interval,
    /// Affine-form lemmas ([`crate::affine`]).
    Affine,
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
