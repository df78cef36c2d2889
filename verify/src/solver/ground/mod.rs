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

mod affine;
mod facts;
mod interval;
mod terms;
mod text;
mod writer;

use std::fmt::Write as _;

use symbolic::smt::short_lit as lit;
use symbolic::{Graph, Id, Interval};

use super::lemmas::{form_finite, node_intervals, BoxLemmas, LemmaError, RootArgument};
use affine::affine_section;
use interval::interval_section;
use terms::{abs_term, add, sum};
pub use text::{body_of, file_text, PRELUDE};
use writer::Writer;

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
