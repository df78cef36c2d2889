//! The independent checker behind `koopcert check`.
//!
//! It trusts only the symbolic layer's builders, its tape and its interval
//! arithmetic, and the affine evaluator [`crate::affine`] (an evaluation
//! primitive like the interval type, used for leaves proved by `affine`), and re-derives everything else from `model.json` and the leaf
//! boxes: it rebuilds the conditions itself **without egg** (so a wrong
//! rewrite cannot hide a violation), checks that the leaves cover X, and
//! re-proves every leaf. Nothing of the prover's search code is used.
//!
//! Cover argument: the leaves must form a guillotine partition of X. The
//! checker rebuilds the tree top-down: a node box is either exactly one leaf,
//! or there is a cut `x_d = m` strictly inside it such that every leaf inside
//! the node lies on one side; the two closed halves `[lo, m]`, `[m, hi]` then
//! cover the node and the leaves are partitioned between them. Any failure
//! (a gap, an overlap across a cut, a leaf outside X) rejects the certificate.
//! Each leaf is proved (or inside the ball), so every point of R is covered.
//!
//! The compiled artifact ([`check_artifact`]): rebuilt from the model (and the
//! plant), its hash compared with the certificate's `artifact_sha256`, and
//! every proved leaf re-proved on its conditions (the ones the prover proved
//! and the crate ships); this is in addition to the raw re-proof below.
//!
//! Re-proof: for each proved leaf the stated argument (natural interval or
//! mean-value form) is run on the raw conditions. If it fails on the raw
//! form (possible: egg's form can give tighter enclosures), the checker
//! bisects that leaf locally (up to [`LOCAL_SPLIT_DEPTH`] levels) and proves
//! the pieces with either argument; such leaves are counted, not hidden.

use std::path::Path;

use rayon::prelude::*;

use symbolic::model::Model;
use symbolic::nn::{ClfTerms, ShapeError};
use symbolic::{Graph, Id, Interval, Tape};

use crate::affine::{AffineScratch, AffineTape};
use crate::certificate::{read_certificate, Certificate};
use crate::error::VerifyError;
use crate::hash::sha256_hex;
use crate::prover::{Argument, Disjunct, Leaf, LeafStatus, VerdictKind};

/// Maximum depth of the checker's own local bisection of a leaf.
pub const LOCAL_SPLIT_DEPTH: usize = 10;

/// The outcome of re-checking a certificate.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CheckReport {
    /// The certificate's verdict.
    pub verdict: VerdictKind,
    /// True if the verdict was confirmed.
    pub confirmed: bool,
    /// Leaves checked.
    pub leaves: usize,
    /// Proved leaves re-proved with exactly the stated argument.
    pub stated_argument_ok: usize,
    /// Proved leaves that needed the checker's local bisection.
    pub needed_local_split: usize,
    /// Excluded leaves confirmed inside the ball.
    pub excluded_ok: usize,
    /// Counterexamples confirmed.
    pub counterexamples_ok: usize,
    /// Everything that failed (empty when confirmed).
    pub problems: Vec<String>,
}

/// The checker's own copy of the conditions `[−V, a, a² − ū² s, a − ū‖b‖]` and gradients.
struct Raw {
    n: usize,
    values: Tape,
    grads: Tape,
    affine: AffineTape,
}

fn build(model: &Model) -> Raw {
    let mut g = Graph::with_vars(&model.system.states);
    let x = g.vars();
    let z = model.encoder.build(&mut g, &x);
    let t = ClfTerms::build(&model.clf, &model.lifted);
    let mut r = vec![t.v, t.a];
    r.extend_from_slice(&t.b);
    let imp = g.import(&t.graph, &r, &z);
    let neg_v = g.neg(imp[0]);
    let a = imp[1];
    let a2 = g.mul(a, a);
    let bb: Vec<Id> = imp[2..].iter().map(|&b| g.mul(b, b)).collect();
    let s = g.sum(&bb);
    let u = g.constant(model.system.u_bar);
    let u2 = g.mul(u, u);
    let us = g.mul(u2, s);
    let sq = g.sub(a2, us);
    let nb = if imp.len() == 3 {
        g.abs(imp[2])
    } else {
        g.sqrt(s)
    };
    let unb = g.mul(u, nb);
    let norm = g.sub(a, unb);
    let roots = [neg_v, a, sq, norm];
    let mut flat = Vec::new();
    for &root in &roots {
        flat.extend(g.grad(root, &x));
    }
    Raw {
        n: x.len(),
        values: Tape::new(&g, &roots),
        affine: AffineTape::new(&g, &roots, x.len()),
        grads: Tape::new(&g, &flat),
    }
}

impl Raw {
    /// Upper bound of root `k` over `b` by the given argument.
    fn upper(&self, k: usize, b: &[Interval], arg: Argument) -> f64 {
        match arg {
            Argument::Interval => self.values.eval_interval(b)[k].hi,
            Argument::Affine => {
                let mut out = [Interval::ENTIRE; 4];
                self.affine.eval(b, &mut AffineScratch::default(), &mut out);
                out[k].hi
            }
            Argument::MeanValue => {
                let c: Vec<f64> = b
                    .iter()
                    .map(|i| (0.5 * i.lo + 0.5 * i.hi).clamp(i.lo, i.hi))
                    .collect();
                let pc: Vec<Interval> = c.iter().map(|&v| Interval::point(v)).collect();
                let fc = self.values.eval_interval(&pc)[k];
                let g = self.grads.eval_interval(b);
                let mut acc = fc;
                for i in 0..self.n {
                    acc = acc + g[k * self.n + i] * (b[i] - Interval::point(c[i]));
                }
                acc.hi
            }
        }
    }

    fn proves(&self, k: usize, b: &[Interval], arg: Argument) -> bool {
        self.upper(k, b, arg) < 0.0
    }

    /// Both conditions on `b` with any argument, bisecting up to `depth` levels.
    fn prove_split(&self, b: &[Interval], depth: usize) -> bool {
        let any = |k: usize| {
            self.proves(k, b, Argument::Interval)
                || self.proves(k, b, Argument::Affine)
                || self.proves(k, b, Argument::MeanValue)
        };
        if any(0) && (any(1) || any(2) || any(3)) {
            return true;
        }
        if depth == 0 {
            return false;
        }
        let d = (0..b.len())
            .max_by(|&i, &j| {
                (b[i].hi - b[i].lo)
                    .total_cmp(&(b[j].hi - b[j].lo))
                    .then(j.cmp(&i))
            })
            .unwrap_or(0);
        let m = b[d].mid();
        let mut l = b.to_vec();
        let mut r = b.to_vec();
        l[d].hi = m;
        r[d].lo = m;
        self.prove_split(&l, depth - 1) && self.prove_split(&r, depth - 1)
    }
}

/// Sound: the whole box lies in the open ball of radius r.
fn inside_ball(lo: &[f64], hi: &[f64], r: f64) -> bool {
    let mut sup = Interval::point(0.0);
    for (&l, &h) in lo.iter().zip(hi) {
        let m = Interval::point(l.abs().max(h.abs()));
        sup = sup + m * m;
    }
    let rr = Interval::point(r) * Interval::point(r);
    sup.hi < rr.lo
}

/// Guillotine cover check of X by the leaves (see the module docs).
fn cover(leaves: &[Leaf], x_lb: &[f64], x_ub: &[f64]) -> Result<(), String> {
    let boxes: Vec<(&[f64], &[f64])> = leaves
        .iter()
        .map(|l| (l.lo.as_slice(), l.hi.as_slice()))
        .collect();
    cover_boxes(&boxes, x_lb, x_ub)
}

/// A leaf's corners.
struct Corners<'a> {
    lo: &'a [f64],
    hi: &'a [f64],
}

/// Guillotine cover check of X by boxes `(lo, hi)`.
fn cover_boxes(boxes: &[(&[f64], &[f64])], x_lb: &[f64], x_ub: &[f64]) -> Result<(), String> {
    let leaves: Vec<Corners> = boxes.iter().map(|&(lo, hi)| Corners { lo, hi }).collect();
    let n = x_lb.len();
    for (i, l) in leaves.iter().enumerate() {
        if l.lo.len() != n || l.hi.len() != n {
            return Err(format!("leaf {i}: dimension differs from X"));
        }
        for d in 0..n {
            if !(l.lo[d] < l.hi[d]) || l.lo[d] < x_lb[d] || l.hi[d] > x_ub[d] {
                return Err(format!(
                    "leaf {i}: side {d} [{}, {}] empty or outside X",
                    l.lo[d], l.hi[d]
                ));
            }
        }
    }
    // explicit stack of (node lo, node hi, leaf indices)
    let mut stack = vec![(
        x_lb.to_vec(),
        x_ub.to_vec(),
        (0..leaves.len()).collect::<Vec<usize>>(),
    )];
    while let Some((lo, hi, idx)) = stack.pop() {
        if idx.is_empty() {
            return Err(format!("the box {lo:?}..{hi:?} is covered by no leaf"));
        }
        if idx.len() == 1 {
            let l = &leaves[idx[0]];
            if l.lo == lo.as_slice() && l.hi == hi.as_slice() {
                continue;
            }
            return Err(format!(
                "leaf {} does not fill the box {lo:?}..{hi:?}",
                idx[0]
            ));
        }
        let separates = |d: usize, m: f64| {
            idx.iter()
                .all(|&i| leaves[i].hi[d] <= m || leaves[i].lo[d] >= m)
        };
        let mut cut = None;
        // try midpoints first (what a bisection produces), then any leaf boundary
        'dims: for d in 0..n {
            let m = 0.5 * lo[d] + 0.5 * hi[d];
            if lo[d] < m && m < hi[d] && separates(d, m) {
                cut = Some((d, m));
                break 'dims;
            }
        }
        if cut.is_none() {
            'any: for d in 0..n {
                for &i in &idx {
                    let m = leaves[i].lo[d];
                    if lo[d] < m && m < hi[d] && separates(d, m) {
                        cut = Some((d, m));
                        break 'any;
                    }
                }
            }
        }
        let Some((d, m)) = cut else {
            return Err(format!(
                "the leaves in the box {lo:?}..{hi:?} do not form a guillotine partition"
            ));
        };
        let (left, right): (Vec<usize>, Vec<usize>) =
            idx.iter().partition(|&&i| leaves[i].hi[d] <= m);
        let mut lhi = hi.clone();
        lhi[d] = m;
        let mut rlo = lo.clone();
        rlo[d] = m;
        stack.push((lo, lhi, left));
        stack.push((rlo, hi, right));
    }
    Ok(())
}

/// Re-check a certificate against a model and the model file's bytes (the
/// model is checked as a model file must be: [`koopcert_io::model::validate`]).
pub fn check_certificate(cert: &Certificate, model: &Model, model_bytes: &[u8]) -> CheckReport {
    check_certificate_of(
        cert,
        model,
        model_bytes,
        koopcert_io::model::validate(model),
    )
}

/// [`check_certificate`] with the model's file-level check already done
/// (`model_check`; an error is a problem, and ends the check there).
fn check_certificate_of(
    cert: &Certificate,
    model: &Model,
    model_bytes: &[u8],
    model_check: Result<(), ShapeError>,
) -> CheckReport {
    let mut rep = CheckReport {
        verdict: cert.verdict,
        leaves: cert.leaves.len(),
        ..CheckReport::default()
    };
    let hash = sha256_hex(model_bytes);
    if hash != cert.model_sha256 {
        rep.problems.push(format!(
            "model hash {hash} differs from the certificate's {}",
            cert.model_sha256
        ));
    }
    let s = &model.system;
    if cert.region.x_lb != s.x_lb
        || cert.region.x_ub != s.x_ub
        || cert.region.r != s.r
        || cert.u_bar != s.u_bar
    {
        rep.problems
            .push("region or u_bar differs from the model's".into());
    }
    if cert.system != s.name || cert.states != s.states {
        rep.problems
            .push("system or states differ from the model's".into());
    }
    if let Err(e) = model_check {
        rep.problems.push(format!("model: {e}"));
        return rep;
    }
    let raw = build(model);
    match cert.verdict {
        VerdictKind::Proved => {
            if let Err(e) = cover(&cert.leaves, &s.x_lb, &s.x_ub) {
                rep.problems.push(format!("cover: {e}"));
            }
            for (i, l) in cert.leaves.iter().enumerate() {
                let b: Vec<Interval> =
                    l.lo.iter()
                        .zip(&l.hi)
                        .map(|(&a, &c)| Interval { lo: a, hi: c })
                        .collect();
                match l.status {
                    LeafStatus::Excluded => {
                        if inside_ball(&l.lo, &l.hi, s.r) {
                            rep.excluded_ok += 1;
                        } else {
                            rep.problems
                                .push(format!("leaf {i}: marked excluded but not inside the ball"));
                        }
                    }
                    LeafStatus::Proved(p) => {
                        let k = match p.dec {
                            Disjunct::A => 1,
                            Disjunct::Sq => 2,
                            Disjunct::Norm => 3,
                        };
                        if raw.proves(0, &b, p.pos) && raw.proves(k, &b, p.dec_arg) {
                            rep.stated_argument_ok += 1;
                        } else if raw.prove_split(&b, LOCAL_SPLIT_DEPTH) {
                            rep.needed_local_split += 1;
                        } else {
                            rep.problems.push(format!(
                                "leaf {i}: {:?}..{:?} could not be re-proved",
                                l.lo, l.hi
                            ));
                        }
                    }
                    LeafStatus::Counterexample | LeafStatus::Unresolved => {
                        rep.problems.push(format!(
                            "leaf {i}: status {:?} in a proved certificate",
                            l.status
                        ));
                    }
                }
            }
        }
        VerdictKind::Counterexample => {
            if cert.counterexamples.is_empty() {
                rep.problems
                    .push("verdict counterexample without counterexamples".into());
            }
            for (i, cx) in cert.counterexamples.iter().enumerate() {
                let in_x =
                    cx.x.iter()
                        .zip(s.x_lb.iter().zip(&s.x_ub))
                        .all(|(v, (l, h))| l <= v && v <= h);
                let mut nn = Interval::point(0.0);
                for &v in &cx.x {
                    nn = nn + Interval::point(v) * Interval::point(v);
                }
                let outside_ball = nn.lo >= (Interval::point(s.r) * Interval::point(s.r)).hi;
                let p: Vec<Interval> = cx.x.iter().map(|&v| Interval::point(v)).collect();
                let f = raw.values.eval_interval(&p);
                let pos = f[0].lo >= 0.0;
                let dec = f[3].lo >= 0.0 || (f[1].lo >= 0.0 && f[2].lo >= 0.0);
                if in_x && outside_ball && (pos || dec) {
                    rep.counterexamples_ok += 1;
                } else {
                    rep.problems
                        .push(format!("counterexample {i} at {:?} is not confirmed", cx.x));
                }
            }
        }
        VerdictKind::Unknown => {}
    }
    rep.confirmed = rep.problems.is_empty() && cert.verdict != VerdictKind::Unknown;
    rep
}

/// A certificate folder as [`check_dir`] read it, and the check's report.
#[derive(Clone, Debug, PartialEq)]
pub struct CheckedDir {
    /// `certificate.json`.
    pub certificate: Certificate,
    /// The model copy it names (parsed, not validated: a bad shape is a
    /// problem in the report).
    pub model: Model,
    /// The model copy's file-level check (format tag, then
    /// [`koopcert_io::model::validate`]): the artifact and the plant need a
    /// model that passes it.
    pub model_check: Result<(), ShapeError>,
    /// The re-check.
    pub report: CheckReport,
}

/// Re-check the certificate folder `dir` (reads `certificate.json` and the
/// model copy it names, and returns both with the report so a caller does
/// not read them again).
pub fn check_dir(dir: &Path) -> Result<CheckedDir, VerifyError> {
    let cert = read_certificate(dir)?;
    let model_path = dir.join(&cert.model_file);
    let bytes = koopcert_io::read(&model_path)?;
    let file = koopcert_io::parse_model_file(&model_path, &bytes)?;
    // a wrong format tag is a problem in the report, as a bad shape is
    let format = file.check_format();
    let model = file.into_model_unchecked();
    let model_check = format.and_then(|()| koopcert_io::model::validate(&model));
    let report = check_certificate_of(&cert, &model, &bytes, model_check.clone());
    Ok(CheckedDir {
        certificate: cert,
        model,
        model_check,
        report,
    })
}

/// The outcome of re-checking the closed-loop section.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClosedLoopCheck {
    /// The section's verdict.
    pub verdict: VerdictKind,
    /// True if the verdict was confirmed.
    pub confirmed: bool,
    /// Leaves re-checked.
    pub leaves: usize,
    /// Proved leaves re-proved.
    pub proved_ok: usize,
    /// Bounding leaves confirmed `W > c`.
    pub bounding_ok: usize,
    /// Leaves confirmed inside `Ω_{c_r}` (`W < c_r` on the leaf).
    pub sublevel_ok: usize,
    /// Counterexamples confirmed.
    pub counterexamples_ok: usize,
    /// Leaves whose obligations were confirmed only on the artifact's
    /// (simplified) conditions, not on the raw ones.
    pub artifact_only: usize,
    /// Leaves re-proved only with the first-order refined steps (the
    /// arithmetic of sessions 19–21's certificates), not the second-order forms.
    pub first_order_only: usize,
    /// Leaves re-proved only with the affine pass's plain steps and the
    /// centre-direction bound (the arithmetic before session 19).
    pub plain_steps_only: usize,
    /// Everything that failed.
    pub problems: Vec<String>,
}

impl ClosedLoopCheck {
    /// Add one leaf's confirmed obligations to the totals.
    fn add_counts(&mut self, leaf: &ClosedLoopCheck) {
        self.proved_ok += leaf.proved_ok;
        self.bounding_ok += leaf.bounding_ok;
        self.sublevel_ok += leaf.sublevel_ok;
    }

    /// The leaf totals of `self` followed by those of `next` (counts added,
    /// problems in order).
    fn merged(mut self, mut next: ClosedLoopCheck) -> ClosedLoopCheck {
        self.add_counts(&next);
        self.artifact_only += next.artifact_only;
        self.first_order_only += next.first_order_only;
        self.plain_steps_only += next.plain_steps_only;
        self.problems.append(&mut next.problems);
        self
    }
}

/// Re-check the closed-loop section of a certificate against the model and
/// the plant: the leaves tile X; every proved leaf is re-proved (positivity,
/// `Ẇ < 0` in the stated form, the lifted decrease for Lin–Sontag); every
/// sublevel leaf has `W < c_r`; every other leaf outside the ball has
/// `W > c`; every face on ∂X has `W > c`;
/// every leaf meeting the closed ball has `W ≤ c_r`; and `c > c_r`. The
/// conditions are rebuilt from the symbolic builders (no egg, no search code).
pub fn check_closed_loop(
    cl: &crate::closed_loop::ClosedLoopCertificate,
    model: &Model,
    plant: &symbolic::plant::PlantIr,
) -> ClosedLoopCheck {
    check_closed_loop_with(cl, model, plant, None)
}

/// [`check_closed_loop`], and where an obligation is not re-proved on the raw
/// conditions, on `proved` too (the compiled artifact's closed loop, which the
/// search ran on, built from the simplified a, b; its hash is checked by
/// [`check_artifact`]). Obligations confirmed only on `proved` are counted in
/// [`ClosedLoopCheck::artifact_only`]: for those the confirmation relies on
/// egg's rewrites (validated by the audit's `validate_*.smt2` queries), not
/// on the raw builders alone.
pub fn check_closed_loop_with(
    cl: &crate::closed_loop::ClosedLoopCertificate,
    model: &Model,
    plant: &symbolic::plant::PlantIr,
    proved: Option<&crate::closed_loop::ClosedLoopConditions>,
) -> ClosedLoopCheck {
    use crate::closed_loop::{AffineSteps, ClosedLoopConditions};
    let mut rep = ClosedLoopCheck {
        verdict: cl.verdict,
        leaves: cl.leaves.len(),
        ..ClosedLoopCheck::default()
    };
    let s = &model.system;
    // the search may shrink the ball (a stronger claim), never widen it
    if !(cl.r > 0.0 && cl.r <= s.r) || cl.u_bar != s.u_bar {
        rep.problems.push(format!(
            "r = {} is not in (0, {}] (the model's), or u_bar differs from the model's",
            cl.r, s.r
        ));
    }
    if cl.ball_fit.is_some() != (cl.r < s.r) {
        rep.problems
            .push("the ball fit is recorded without a smaller r, or the other way round".into());
    }
    // a scaled law σ·(a, b) is covered by the proof of (a, b) only under a
    // plant law, whose obligations do not read the formula's value
    if let Some(e) = cl.law_scale_error() {
        rep.problems.push(e);
    }
    let cond = match ClosedLoopConditions::build(model, plant, cl.law) {
        Ok(c) => c,
        Err(e) => {
            rep.problems.push(format!("plant: {e}"));
            return rep;
        }
    };
    let first_order = cond.clone().with_steps(AffineSteps::Refined);
    let mut legacy = cond.clone().with_steps(AffineSteps::Plain);
    legacy.norm_bound = crate::closed_loop::NormBound::AlongCentre;
    let region = crate::conditions::Region {
        r: cl.r,
        ..crate::conditions::Region::from_model(model)
    };
    match cl.verdict {
        VerdictKind::Proved => {
            let Some(c) = cl.c else {
                rep.problems.push("verdict proved without a level c".into());
                return rep;
            };
            if !(c > cl.c_r) {
                rep.problems.push(format!(
                    "level c = {c:e} does not exceed c_r = {:e}",
                    cl.c_r
                ));
            }
            let boxes: Vec<(&[f64], &[f64])> = cl
                .leaves
                .iter()
                .map(|l| (l.lo.as_slice(), l.hi.as_slice()))
                .collect();
            if let Err(e) = cover_boxes(&boxes, &s.x_lb, &s.x_ub) {
                rep.problems.push(format!("cover: {e}"));
            }
            // Leaves are independent: re-check them on all cores (a 4-D
            // certificate has ~10⁶). `reduce` joins the partial totals left to
            // right, so the problems come out in leaf order whatever the
            // thread count.
            let totals = cl
                .leaves
                .par_iter()
                .enumerate()
                .map(|(i, l)| {
                    let b = l.intervals();
                    // each leaf into its own report, so that a leaf counts once,
                    // and only when all its obligations hold on one of the forms
                    let mut raw = ClosedLoopCheck::default();
                    check_cl_leaf(&mut raw, cl, c, &region, &cond, i, l, &b);
                    if raw.problems.is_empty() {
                        return raw;
                    }
                    // a certificate of sessions 19–21 was proved with the
                    // refined first-order steps
                    let mut first = ClosedLoopCheck::default();
                    check_cl_leaf(&mut first, cl, c, &region, &first_order, i, l, &b);
                    if first.problems.is_empty() {
                        first.first_order_only = 1;
                        return first;
                    }
                    // a certificate written before session 19 was proved with
                    // the plain affine steps and the centre-direction bound
                    // (sound too): its leaves are re-proved with those
                    let mut plain = ClosedLoopCheck::default();
                    check_cl_leaf(&mut plain, cl, c, &region, &legacy, i, l, &b);
                    if plain.problems.is_empty() {
                        plain.plain_steps_only = 1;
                        return plain;
                    }
                    if let Some(p) = proved {
                        let mut again = ClosedLoopCheck::default();
                        check_cl_leaf(&mut again, cl, c, &region, p, i, l, &b);
                        if again.problems.is_empty() {
                            again.artifact_only = 1;
                            return again;
                        }
                    }
                    // a failed leaf adds its problems and none of its counts
                    ClosedLoopCheck {
                        problems: raw.problems,
                        ..ClosedLoopCheck::default()
                    }
                })
                .reduce(ClosedLoopCheck::default, ClosedLoopCheck::merged);
            rep.add_counts(&totals);
            rep.artifact_only += totals.artifact_only;
            rep.first_order_only += totals.first_order_only;
            rep.plain_steps_only += totals.plain_steps_only;
            rep.problems.extend(totals.problems);
        }
        VerdictKind::Counterexample => {
            if cl.counterexamples.is_empty() {
                rep.problems
                    .push("verdict counterexample without counterexamples".into());
            }
            for (i, cx) in cl.counterexamples.iter().enumerate() {
                let (pos, dec, _) = cond.confirm_at_point(&cx.x);
                if region.point_in_region(&cx.x) && (pos || dec) {
                    rep.counterexamples_ok += 1;
                } else {
                    rep.problems
                        .push(format!("counterexample {i} at {:?} is not confirmed", cx.x));
                }
            }
        }
        VerdictKind::Unknown => {}
    }
    rep.confirmed = rep.problems.is_empty() && cl.verdict != VerdictKind::Unknown;
    rep
}

/// The obligations of one closed-loop leaf on `cond` (see [`check_closed_loop`]).
#[allow(clippy::too_many_arguments)]
fn check_cl_leaf(
    rep: &mut ClosedLoopCheck,
    cl: &crate::closed_loop::ClosedLoopCertificate,
    c: f64,
    region: &crate::conditions::Region,
    cond: &crate::closed_loop::ClosedLoopConditions,
    i: usize,
    l: &crate::closed_loop::ClLeaf,
    b: &[Interval],
) {
    use crate::closed_loop::ClLeafStatus;
    use symbolic::plant::{CL_NEG_W, CL_W};
    let b = b.to_vec();
    let mut scratch = crate::affine::AffineScratch::default();
    let e = cond.enclose_with(&b, &mut scratch);
    let w = e.iv[CL_W];
    // faces on ∂X: W > c
    for (d, v, face) in region.boundary_faces(&b) {
        let fw = cond.enclose_w(&face);
        if !(fw.lo.max(w.lo) > c) {
            rep.problems.push(format!(
                "leaf {i}: W on its face x_{d} = {v} is not proved above c"
            ));
        }
    }
    // the closed ball: W ≤ c_r
    if region.box_meets_ball(&b) && !(w.hi <= cl.c_r) {
        rep.problems.push(format!(
            "leaf {i} meets the ball but W is not proved <= c_r"
        ));
    }
    match l.status {
        ClLeafStatus::Excluded => {
            if !inside_ball(&l.lo, &l.hi, cl.r) {
                rep.problems
                    .push(format!("leaf {i}: marked excluded but not inside the ball"));
            }
        }
        ClLeafStatus::Sublevel => {
            // inside Ω_{c_r}: the claim asks nothing of Ẇ there
            if w.hi < cl.c_r {
                rep.sublevel_ok += 1;
            } else {
                rep.problems.push(format!(
                    "leaf {i}: marked inside Omega_c_r but W is not proved below c_r"
                ));
            }
        }
        ClLeafStatus::Bounding { .. } => {
            if w.lo > c {
                rep.bounding_ok += 1;
            } else {
                rep.problems.push(format!(
                    "leaf {i}: not proved decreasing and W is not proved above c"
                ));
            }
        }
        ClLeafStatus::Proved(p) => {
            if cl.law_scale.is_some() && p.form != crate::closed_loop::ClForm::Implied {
                // Ẇ's own forms are of the unscaled formula; only a decrease
                // disjunct of a, b covers every σ
                rep.problems.push(format!(
                    "leaf {i}: proved through Ẇ's {:?} form, which does not cover the scaled law (law_scale)",
                    p.form
                ));
                return;
            }
            let mut e = e;
            // proved where W ≤ level: that covers the leaf's part of Ω_c
            // only if c ≤ level; proved where W ≥ floor: that covers its part
            // outside Ω_{c_r} only if c_r ≥ floor. Either is re-proved on
            // the band the claim needs, c_r ≤ W ≤ c
            if let Some(level) = p.level {
                if !(c <= level) {
                    rep.problems.push(format!(
                        "leaf {i}: proved decreasing only where W <= {level:e}, below the level c = {c:e}"
                    ));
                    return;
                }
            }
            if let Some(floor) = p.floor {
                if !(cl.c_r >= floor) {
                    rep.problems.push(format!(
                        "leaf {i}: proved decreasing only where W >= {floor:e}, above c_r = {:e}",
                        cl.c_r
                    ));
                    return;
                }
            }
            if p.level.is_some() || p.floor.is_some() {
                let floor = if p.floor.is_some() {
                    cl.c_r
                } else {
                    f64::NEG_INFINITY
                };
                let level = if p.level.is_some() { c } else { f64::INFINITY };
                cond.tighten_to_band(&b, &scratch, &mut e, floor, level);
            }
            let pos = e.iv[CL_NEG_W].hi < 0.0;
            let dec = cond.decrease_holds(p.form, |k| e.iv[k].hi);
            let lifted = cond.lifted_holds(|k| e.iv[k].hi);
            if pos && dec && lifted {
                rep.proved_ok += 1;
            } else {
                rep.problems.push(format!(
                                "leaf {i}: {:?}..{:?} could not be re-proved (W>0: {pos}, Wdot<0: {dec}, lifted decrease: {lifted})",
                                l.lo, l.hi
                            ));
            }
        }
    }
}

/// The outcome of checking a certificate's compiled artifact.
#[derive(Clone, Debug, Default)]
pub struct ArtifactCheck {
    /// The artifact rebuilt from the model (and the plant); `None` when it
    /// could not be rebuilt (then `problems` says why).
    pub artifact: Option<symbolic::artifact::CompiledArtifact>,
    /// The hash the certificate records (`None`: written before artifacts existed).
    pub recorded: Option<String>,
    /// The hash of the artifact rebuilt from the model (and the plant).
    pub rebuilt: String,
    /// Proved leaves re-proved on the artifact's conditions (the ones the prover proved).
    pub leaves_reproved: usize,
    /// Everything that failed (empty when confirmed).
    pub problems: Vec<String>,
}

/// Rebuild the compiled artifact of `model` (with `plant` and the closed-loop
/// section's law when the certificate has one), compare its hash with the
/// certificate's `artifact_sha256`, and re-prove every proved leaf of the
/// lifted-model section on the artifact's conditions (the stated argument,
/// else the local bisection). This complements [`check_certificate`], which
/// re-proves the same leaves on the raw conditions (no egg), so that a
/// certificate is confirmed both on what was proved and shipped and
/// independently of the simplifier.
pub fn check_artifact(
    cert: &Certificate,
    model: &Model,
    plant: Option<&symbolic::plant::PlantIr>,
) -> ArtifactCheck {
    use symbolic::artifact::CompiledArtifact;
    let mut rep = ArtifactCheck {
        recorded: cert.artifact_sha256.clone(),
        ..ArtifactCheck::default()
    };
    let law = cert
        .closed_loop
        .as_ref()
        .map_or(symbolic::plant::ControlLaw::LinSontag, |c| c.law);
    let plant = if cert.closed_loop.is_some() {
        plant
    } else {
        None
    };
    let art = match CompiledArtifact::build(model, plant, law) {
        Ok(a) => a,
        Err(e) => {
            rep.problems
                .push(format!("the artifact cannot be rebuilt: {e}"));
            return rep;
        }
    };
    rep.rebuilt = art.sha256().to_string();
    match &cert.artifact_sha256 {
        Some(h) if *h != rep.rebuilt => rep.problems.push(format!(
            "artifact hash {} (rebuilt from the model{}) differs from the certificate's {h}: the proved conditions or the shipped controller are not the ones this model compiles to",
            rep.rebuilt,
            if plant.is_some() { " and the plant" } else { "" }
        )),
        _ => {}
    }
    // a certificate without the hash was proved on other conditions: the raw
    // re-proof of [`check_certificate`] is all there is to do for it
    if cert.verdict == VerdictKind::Proved && cert.artifact_sha256.is_some() {
        let c = crate::conditions::Conditions::from_artifact(model, &art);
        let proved = Raw {
            n: c.n,
            values: c.value_tape,
            grads: c.grad_tape,
            affine: c.affine_tape,
        };
        for (i, l) in cert.leaves.iter().enumerate() {
            let LeafStatus::Proved(p) = l.status else {
                continue;
            };
            let b: Vec<Interval> =
                l.lo.iter()
                    .zip(&l.hi)
                    .map(|(&a, &c)| Interval { lo: a, hi: c })
                    .collect();
            let k = match p.dec {
                Disjunct::A => 1,
                Disjunct::Sq => 2,
                Disjunct::Norm => 3,
            };
            if (proved.proves(0, &b, p.pos) && proved.proves(k, &b, p.dec_arg))
                || proved.prove_split(&b, LOCAL_SPLIT_DEPTH)
            {
                rep.leaves_reproved += 1;
            } else {
                rep.problems.push(format!(
                    "leaf {i}: {:?}..{:?} could not be re-proved on the artifact's conditions",
                    l.lo, l.hi
                ));
            }
        }
    }
    rep.artifact = Some(art);
    rep
}
