//! The closed-loop certificate on the true plant: a certified region of
//! attraction of the deployed controller, found in one branch-and-bound pass.
//!
//! With `W = V∘Φ`, the deployed law `k` (the emitted crate's `control`) and
//! `Ẇ = ∇ₓW·(f + G k)` ([`symbolic::plant::ClosedLoopIr`]), the certificate
//! states the largest level `c` found such that, with `Ω_c = {x ∈ X : W(x) ≤ c}`:
//! 1. `W > c` on the boundary ∂X;
//! 2. `W > 0` and `Ẇ < 0` on `Ω_c \ B_r` (for Lin–Sontag also the lifted decrease
//!    `a < ū‖b‖₂`, which makes the runtime's projection onto `‖u‖ ≤ ū` the identity);
//! 3. `c > c_r`, where `c_r` is a proved upper bound of W over the closed ball `B_r`.
//!
//! Then every trajectory of `ẋ = f(x) + G(x) k(x)` from Ω_c stays in Ω_c and
//! enters `Ω_{c_r}` in finite time, and stays there (docs/closed-loop.md).
//!
//! Search: boxes of X are processed level by level. A box on which the
//! obligations of 2 are proved needs nothing more; a box that is not proved
//! bounds `c` from above by its proved lower bound of W (Ω_c must miss it), and
//! a box that touches ∂X bounds `c` by its lower bound of W on the touching
//! faces. An upper estimate `c_hi` of the achievable level (W at re-checked
//! counterexamples and at face centres) tells which boxes can still raise `c`:
//! an unproved box is refined only while its lower bound of W is below
//! `(1 − rel_tol)·c_hi`. Boxes meeting `B_r` are refined to `ball_width` so the
//! bound `c_r` is tight. The result is sound whatever the budget: a box left
//! when the budget ends is a bounding box with its proved lower bound of W.
//! The run's shared budget (time limit, Ctrl-C) is different: it stops the
//! search before the next box without enclosing what is left, and the verdict
//! is then `unknown` with no level (the leaves so far do not cover X).
//!
//! Every enclosure is the intersection of natural interval evaluation and
//! first-order affine arithmetic (both outward rounded), on the compiled
//! artifact's closed loop ([`ClosedLoopConditions::from_artifact`]: W, k and Ẇ
//! built from the simplified V, a, b the crate prints) in `koopcert run` and
//! `verify`, or on the raw IR ([`ClosedLoopConditions::build`]) that the
//! independent checker re-proves first.

use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use symbolic::artifact::CompiledArtifact;
use symbolic::budget::Budget;
use symbolic::nn::ModelFile;
use symbolic::plant::{
    ClosedLoopIr, ControlLaw, PlantIr, PlantMismatch, CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ,
    CL_NEG_W, CL_NUM, CL_W, CL_WDOT_DIRECT, CL_WDOT_STABLE,
};
use symbolic::{Interval, Tape};

use crate::affine::{AffineScratch, AffineTape};
use crate::conditions::Region;
use crate::prover::{bisect, Argument};

/// The compiled closed-loop conditions of a model on a plant.
#[derive(Clone, Debug)]
pub struct ClosedLoopConditions {
    /// State dimension n.
    pub n: usize,
    /// The deployed law.
    pub law: ControlLaw,
    /// The IR: the artifact's (built from the simplified a, b) or the raw one.
    pub ir: ClosedLoopIr,
    /// Tape of the [`CL_NUM`] roots.
    pub value_tape: Tape,
    /// Affine evaluator of the roots.
    pub affine_tape: AffineTape,
    /// Tape of W alone (faces, sampling).
    pub w_tape: Tape,
    /// Affine evaluator of W alone.
    pub w_affine: AffineTape,
    /// Tape of the controller in the stable and direct forms (2·m outputs) and the lifted a.
    pub control_tape: Tape,
}

/// Enclosures of the closed-loop roots on a box, with the argument that gave each upper bound.
#[derive(Clone, Copy, Debug)]
pub struct Enclosure {
    /// Natural ∩ affine enclosure per root.
    pub iv: [Interval; CL_NUM],
    /// The argument whose upper bound is `iv[k].hi`.
    pub arg: [Argument; CL_NUM],
}

/// Intersection of two enclosures of the same real set. A NaN end point in
/// either (an expression undefined somewhere on the box, e.g. a square root
/// of a negative enclosure) makes the result NaN, which proves nothing.
fn meet(a: Interval, b: Interval) -> Interval {
    if a.lo.is_nan() || a.hi.is_nan() || b.lo.is_nan() || b.hi.is_nan() {
        return Interval {
            lo: f64::NAN,
            hi: f64::NAN,
        };
    }
    Interval {
        lo: a.lo.max(b.lo),
        hi: a.hi.min(b.hi),
    }
}

impl ClosedLoopConditions {
    /// Build and compile the raw closed-loop conditions (no egg; the checker's form).
    pub fn build(
        model: &ModelFile,
        plant: &PlantIr,
        law: ControlLaw,
    ) -> Result<Self, PlantMismatch> {
        Ok(Self::compile(ClosedLoopIr::build(model, plant, law)?))
    }

    /// The closed-loop conditions of a compiled artifact (built from the
    /// simplified a, b the crate prints), or `None` when it was built without a plant.
    pub fn from_artifact(art: &CompiledArtifact) -> Option<Self> {
        art.closed_loop.clone().map(Self::compile)
    }

    /// Compile the tapes of a closed-loop IR.
    pub fn compile(ir: ClosedLoopIr) -> Self {
        let law = ir.law;
        let n = ir.x.len();
        let value_tape = Tape::new(&ir.graph, &ir.roots);
        let affine_tape = AffineTape::new(&ir.graph, &ir.roots, n);
        let w_tape = Tape::new(&ir.graph, &[ir.roots[CL_W]]);
        let w_affine = AffineTape::new(&ir.graph, &[ir.roots[CL_W]], n);
        let mut ctl: Vec<_> = ir.control[0].clone();
        ctl.extend(&ir.control[1]);
        ctl.push(ir.roots[CL_LIFT_A]);
        let control_tape = Tape::new(&ir.graph, &ctl);
        ClosedLoopConditions {
            n,
            law,
            ir,
            value_tape,
            affine_tape,
            w_tape,
            w_affine,
            control_tape,
        }
    }

    /// f64 values of the roots at `x`.
    pub fn values(&self, x: &[f64]) -> [f64; CL_NUM] {
        let v = self.value_tape.eval(x);
        let mut out = [0.0; CL_NUM];
        out.copy_from_slice(&v);
        out
    }

    /// The deployed controller's value at `x` in f64, from the IR form the
    /// runtime uses at this point (stable for `a ≤ 0`, direct otherwise; `u = 0`
    /// when both forms are undefined, i.e. `b = 0`), before any projection.
    pub fn control(&self, x: &[f64]) -> Vec<f64> {
        let v = self.control_tape.eval(x);
        let m = (v.len() - 1) / 2;
        let a = v[2 * m];
        let u = if a <= 0.0 { &v[..m] } else { &v[m..2 * m] };
        if u.iter().all(|t| t.is_finite()) {
            u.to_vec()
        } else {
            vec![0.0; m]
        }
    }

    /// `Ẇ` at `x` in f64 with the form the runtime uses at this point.
    pub fn wdot(&self, vals: &[f64; CL_NUM]) -> f64 {
        if vals[CL_LIFT_A] <= 0.0 {
            vals[CL_WDOT_STABLE]
        } else {
            vals[CL_WDOT_DIRECT]
        }
    }

    /// Enclosures of every root on the box (natural ∩ affine).
    pub fn enclose(&self, b: &[Interval]) -> Enclosure {
        let mut nat = [Interval::ENTIRE; CL_NUM];
        let mut scratch = Vec::with_capacity(self.value_tape.len());
        self.value_tape
            .eval_interval_with(b, &mut scratch, &mut nat);
        let mut aff = [Interval::ENTIRE; CL_NUM];
        self.affine_tape
            .eval(b, &mut AffineScratch::default(), &mut aff);
        let mut iv = [Interval::ENTIRE; CL_NUM];
        let mut arg = [Argument::Interval; CL_NUM];
        for k in 0..CL_NUM {
            iv[k] = meet(nat[k], aff[k]);
            if aff[k].hi < nat[k].hi || nat[k].hi.is_nan() {
                arg[k] = Argument::Affine;
            }
        }
        Enclosure { iv, arg }
    }

    /// Enclosure of W alone on a box (natural ∩ affine).
    pub fn enclose_w(&self, b: &[Interval]) -> Interval {
        let nat = self.w_tape.eval_interval(b)[0];
        let mut aff = [Interval::ENTIRE];
        self.w_affine
            .eval(b, &mut AffineScratch::default(), &mut aff);
        meet(nat, aff[0])
    }

    /// The lifted decrease `a < ū‖b‖₂` from upper bounds of the closed-loop
    /// roots (any of its three disjuncts below 0); always true for laws that do
    /// not need it. With Lin–Sontag it makes the runtime's projection the identity.
    pub fn lifted_holds(&self, upper: impl Fn(usize) -> f64) -> bool {
        !self.law.needs_lifted_decrease()
            || [CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ]
                .into_iter()
                .any(|k| upper(k) < 0.0)
    }

    /// Re-check a failure at a point by interval evaluation there: returns
    /// `(W ≤ 0 confirmed, Ẇ ≥ 0 confirmed)`, the decrease judged with the form
    /// the runtime uses at the point and only where (Lin–Sontag) no
    /// projection applies, and the upper bound of W at the point.
    pub fn confirm_at_point(&self, x: &[f64]) -> (bool, bool, f64) {
        let p: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
        let pe = self.value_tape.eval_interval(&p);
        let pos_sure = pe[CL_NEG_W].lo >= 0.0;
        let form = if pe[CL_LIFT_A].hi <= 0.0 {
            Some(CL_WDOT_STABLE)
        } else if pe[CL_LIFT_A].lo > 0.0 {
            Some(CL_WDOT_DIRECT)
        } else {
            None
        };
        let dec_sure = self.lifted_holds(|k| pe[k].hi) && form.is_some_and(|k| pe[k].lo >= 0.0);
        (pos_sure, dec_sure, pe[CL_W].hi)
    }

    /// Which obligations hold on a box with enclosure `e`, if all do.
    pub fn obligations(&self, e: &Enclosure) -> Option<ClProof> {
        let pos = e.iv[CL_NEG_W].hi < 0.0;
        let form = if e.iv[CL_WDOT_STABLE].hi < 0.0 {
            Some(ClForm::Stable)
        } else if e.iv[CL_WDOT_DIRECT].hi < 0.0 {
            Some(ClForm::Direct)
        } else {
            None
        };
        let lifted = if self.law.needs_lifted_decrease() {
            [CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ]
                .into_iter()
                .find(|&k| e.iv[k].hi < 0.0)
                .map(|k| (LiftedDisjunct::of_root(k), e.arg[k]))
        } else {
            None
        };
        let lifted_ok = !self.law.needs_lifted_decrease() || lifted.is_some();
        match (pos, form, lifted_ok) {
            (true, Some(form), true) => Some(ClProof {
                pos: e.arg[CL_NEG_W],
                form,
                dec_arg: e.arg[form.root()],
                dec_upper: e.iv[form.root()].hi,
                lifted,
            }),
            _ => None,
        }
    }
}

/// Which algebraic form of the controller proved the decrease on a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum ClForm {
    /// `s/((r − a)d)`.
    #[serde(rename = "stable")]
    Stable,
    /// `(a + r)/(s d)`.
    #[serde(rename = "direct")]
    Direct,
}

impl ClForm {
    /// The root index of `Ẇ` in this form.
    pub fn root(self) -> usize {
        match self {
            ClForm::Stable => CL_WDOT_STABLE,
            ClForm::Direct => CL_WDOT_DIRECT,
        }
    }
}

/// The lifted-decrease disjunct that holds on a box (Lin–Sontag only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum LiftedDisjunct {
    /// `a < 0`.
    #[serde(rename = "a<0")]
    A,
    /// `a − ū‖b‖ < 0`.
    #[serde(rename = "a-ubar*|b|<0")]
    Norm,
    /// `a² − ū² s < 0`.
    #[serde(rename = "a^2-ubar^2*s<0")]
    Sq,
}

impl LiftedDisjunct {
    fn of_root(k: usize) -> Self {
        if k == CL_LIFT_A {
            LiftedDisjunct::A
        } else if k == CL_LIFT_NORM {
            LiftedDisjunct::Norm
        } else {
            LiftedDisjunct::Sq
        }
    }

    /// The root index.
    pub fn root(self) -> usize {
        match self {
            LiftedDisjunct::A => CL_LIFT_A,
            LiftedDisjunct::Norm => CL_LIFT_NORM,
            LiftedDisjunct::Sq => CL_LIFT_SQ,
        }
    }
}

/// How the obligations were proved on a leaf.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClProof {
    /// Argument for `W > 0`.
    pub pos: Argument,
    /// The controller form of the decrease proof.
    pub form: ClForm,
    /// Argument for `Ẇ < 0`.
    pub dec_arg: Argument,
    /// Proved upper bound of `Ẇ` on the leaf (< 0).
    pub dec_upper: f64,
    /// The lifted-decrease disjunct and its argument (Lin–Sontag only).
    pub lifted: Option<(LiftedDisjunct, Argument)>,
}

/// Why a leaf was not proved (it then bounds the level `c` by its lower bound of W).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum BoundReason {
    /// A re-checked counterexample lies at its centre.
    #[serde(rename = "counterexample")]
    Counterexample,
    /// Its lower bound of W is high enough that proving it cannot raise `c` much.
    #[serde(rename = "above-level")]
    AboveLevel,
    /// Below the minimum width, neither proved nor refuted.
    #[serde(rename = "unresolved")]
    Unresolved,
    /// The budget ended before it was processed.
    #[serde(rename = "budget")]
    Budget,
}

/// The status of a leaf.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum ClLeafStatus {
    /// The obligations hold on the whole leaf.
    Proved(ClProof),
    /// The leaf lies inside the open ball `B_r`.
    Excluded,
    /// Not proved: `W > c` must hold on it.
    Bounding {
        /// Why.
        reason: BoundReason,
    },
}

/// A leaf box of the closed-loop search.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClLeaf {
    /// Lower corner.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// Proved lower bound of W on the leaf.
    pub w_lo: f64,
    /// Proved upper bound of W on the leaf.
    pub w_hi: f64,
    /// Proved lower bound of W on the faces of the leaf that lie on ∂X, if any.
    pub face_lo: Option<f64>,
    /// Status and proof.
    #[serde(flatten)]
    pub status: ClLeafStatus,
}

/// A re-checked closed-loop counterexample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClCounterexample {
    /// The point (outside B_r, in X).
    pub x: Vec<f64>,
    /// `W(x)` in f64.
    pub w: f64,
    /// `Ẇ(x)` in f64 under the deployed law.
    pub wdot: f64,
    /// `W ≤ 0` here (positivity fails) rather than `Ẇ ≥ 0`.
    pub positivity_fails: bool,
}

/// Budgets and settings of the closed-loop search.
#[derive(Clone, Debug, PartialEq)]
pub struct RoaConfig {
    /// Wall-clock limit.
    pub time_limit: Option<Duration>,
    /// Maximum boxes processed.
    pub max_boxes: usize,
    /// Boxes whose widest side is below this are not split.
    pub min_width: f64,
    /// Boxes meeting the closed ball `B_r` are split until their widest side is below this.
    pub ball_width: f64,
    /// An unproved box is refined while its lower bound of W is below `c_hi − rel_tol·|c_hi|`.
    pub rel_tol: f64,
    /// Worker threads (0 = rayon's default).
    pub threads: usize,
    /// Boxes per parallel chunk.
    pub chunk: usize,
    /// At most this many counterexamples are kept.
    pub max_counterexamples: usize,
    /// Uniform samples of X for the sampled volume of Ω_c.
    pub samples: usize,
    /// Seed of those samples.
    pub seed: u64,
    /// The run's shared budget (time limit, Ctrl-C), checked before every box.
    pub budget: Budget,
}

impl RoaConfig {
    /// Defaults for a region: `min_width = 1e-4·widest side`, `ball_width = r/8`
    /// (`r/4` from 4 states on, where the ball's surface holds many more boxes).
    pub fn for_region(region: &Region) -> Self {
        let widest = region
            .x_lb
            .iter()
            .zip(&region.x_ub)
            .map(|(l, h)| h - l)
            .fold(0.0, f64::max);
        let n = region.x_lb.len();
        RoaConfig {
            time_limit: Some(Duration::from_secs(300)),
            max_boxes: 2_000_000,
            min_width: 1e-4 * widest,
            ball_width: if n >= 4 {
                region.r / 4.0
            } else {
                region.r / 8.0
            },
            rel_tol: 0.01,
            threads: 0,
            chunk: 4096,
            max_counterexamples: 256,
            samples: 100_000,
            seed: 0,
            budget: Budget::unlimited(),
        }
    }
}

/// Verdict of the closed-loop search.
#[derive(Clone, Debug, PartialEq)]
pub enum RoaVerdict {
    /// A level `c > c_r` was certified.
    Proved,
    /// No level above `c_r`, and re-checked counterexamples exist.
    Counterexample,
    /// No level above `c_r`; the reason.
    Unknown(String),
}

impl RoaVerdict {
    /// `proved`, `counterexample` or `unknown`.
    pub fn name(&self) -> &'static str {
        match self {
            RoaVerdict::Proved => "proved",
            RoaVerdict::Counterexample => "counterexample",
            RoaVerdict::Unknown(_) => "unknown",
        }
    }
}

/// Everything the closed-loop search found.
#[derive(Clone, Debug)]
pub struct RoaResult {
    /// The verdict.
    pub verdict: RoaVerdict,
    /// The certified level c (strictly below every bound; `None` if no bound is finite).
    pub c: Option<f64>,
    /// Proved upper bound of W over the closed ball `B_r`.
    pub c_r: f64,
    /// Upper estimate of the achievable level (W at counterexamples and face centres).
    pub c_hi: f64,
    /// What limits c, in words.
    pub limited_by: String,
    /// Leaves in a deterministic order.
    pub leaves: Vec<ClLeaf>,
    /// Re-checked counterexamples (lowest W first).
    pub counterexamples: Vec<ClCounterexample>,
    /// Points where an obligation fails in f64 (counterexamples first), for the learner.
    pub candidates: Vec<Vec<f64>>,
    /// Certified volume of Ω_c (leaves with `W ≤ c` proved), fraction of X.
    pub certified_fraction: f64,
    /// Sampled volume of Ω_c, fraction of X.
    pub sampled_fraction: f64,
    /// Boxes processed.
    pub boxes: usize,
    /// Why the search stopped early, if it did.
    pub stop_reason: Option<String>,
    /// Wall-clock seconds.
    pub seconds: f64,
}

struct Processed {
    enc: Enclosure,
    inside: bool,
    meets_ball: bool,
    face_lo: Option<f64>,
    /// Upper bound of W at the centres of the faces on ∂X.
    face_point_hi: f64,
    proof: Option<ClProof>,
    cex: Option<(ClCounterexample, f64)>,
    candidate: Option<Vec<f64>>,
}

struct Worker<'a> {
    c: &'a ClosedLoopConditions,
    region: &'a Region,
}

impl Worker<'_> {
    fn process(&self, b: &[Interval]) -> Processed {
        let inside = self.region.box_inside_ball(b);
        let enc = self.c.enclose(b);
        let meets = inside || self.region.box_meets_ball(b);
        // faces on ∂X
        let mut face_lo: Option<f64> = None;
        let mut face_point_hi = f64::INFINITY;
        for (_, _, face) in self.region.boundary_faces(b) {
            let w = self.c.enclose_w(&face);
            face_lo = Some(face_lo.map_or(w.lo, |f| f.min(w.lo)));
            let centre: Vec<Interval> = face.iter().map(|i| Interval::point(i.mid())).collect();
            let wc = self.c.w_tape.eval_interval(&centre)[0];
            face_point_hi = face_point_hi.min(wc.hi);
        }
        if inside {
            return Processed {
                enc,
                inside,
                meets_ball: meets,
                face_lo,
                face_point_hi,
                proof: None,
                cex: None,
                candidate: None,
            };
        }
        let proof = self.c.obligations(&enc);
        let (mut cex, mut candidate) = (None, None);
        if proof.is_none() {
            let centre: Vec<f64> = b.iter().map(|i| i.mid()).collect();
            if self.region.point_in_region(&centre) {
                let vals = self.c.values(&centre);
                let wdot = self.c.wdot(&vals);
                let lifted_fails = !self.c.lifted_holds(|k| vals[k]);
                let pos_fails = !(vals[CL_NEG_W] < 0.0);
                let dec_fails = !(wdot < 0.0);
                if pos_fails || dec_fails || lifted_fails {
                    candidate = Some(centre.clone());
                }
                let (pos_sure, dec_sure, w_hi) = self.c.confirm_at_point(&centre);
                if pos_sure || dec_sure {
                    cex = Some((
                        ClCounterexample {
                            x: centre,
                            w: vals[CL_W],
                            wdot,
                            positivity_fails: pos_sure,
                        },
                        w_hi,
                    ));
                }
            }
        }
        Processed {
            enc,
            inside,
            meets_ball: meets,
            face_lo,
            face_point_hi,
            proof,
            cex,
            candidate,
        }
    }
}

fn to_leaf(b: &[Interval], p: &Processed, status: ClLeafStatus) -> ClLeaf {
    ClLeaf {
        lo: b.iter().map(|i| i.lo).collect(),
        hi: b.iter().map(|i| i.hi).collect(),
        w_lo: p.enc.iv[CL_W].lo,
        w_hi: p.enc.iv[CL_W].hi,
        face_lo: p.face_lo,
        status,
    }
}

/// The bound a leaf puts on c: W must exceed c on it (unproved) or on its faces on ∂X.
pub fn leaf_bound(l: &ClLeaf) -> f64 {
    let own = match l.status {
        ClLeafStatus::Bounding { .. } => l.w_lo,
        ClLeafStatus::Proved(_) | ClLeafStatus::Excluded => f64::INFINITY,
    };
    let face = l.face_lo.map_or(f64::INFINITY, |f| f.max(l.w_lo));
    let b = own.min(face);
    if b.is_nan() {
        f64::NEG_INFINITY
    } else {
        b
    }
}

/// Volume of a leaf.
fn volume(lo: &[f64], hi: &[f64]) -> f64 {
    lo.iter().zip(hi).map(|(l, h)| h - l).product()
}

/// Search the certified region of attraction; see the module docs.
pub fn certify_roa(
    c: &ClosedLoopConditions,
    region: &Region,
    cfg: &RoaConfig,
    progress: Option<&(dyn Fn(usize, usize, f64) + Sync)>,
) -> RoaResult {
    crate::prover::with_threads(cfg.threads, || certify_inner(c, region, cfg, progress))
}

fn certify_inner(
    c: &ClosedLoopConditions,
    region: &Region,
    cfg: &RoaConfig,
    progress: Option<&(dyn Fn(usize, usize, f64) + Sync)>,
) -> RoaResult {
    let start = Instant::now();
    let worker = Worker { c, region };
    let mut leaves: Vec<ClLeaf> = Vec::new();
    let mut cexs: Vec<(ClCounterexample, f64)> = Vec::new();
    let mut cands: Vec<Vec<f64>> = Vec::new();
    let mut c_hi = f64::INFINITY;
    let mut boxes = 0usize;
    let mut stop_reason: Option<String> = None;
    let mut level: Vec<Vec<Interval>> = vec![region.root_box()];
    let chunk = cfg.chunk.max(1);
    let threshold = |c_hi: f64| c_hi - cfg.rel_tol * c_hi.abs();
    'outer: while !level.is_empty() {
        let mut next: Vec<Vec<Interval>> = Vec::new();
        let mut pos = 0;
        while pos < level.len() {
            if cfg.time_limit.is_some_and(|t| start.elapsed() > t) {
                stop_reason = Some("time limit reached".into());
            }
            if boxes >= cfg.max_boxes {
                stop_reason = Some(format!("box budget of {} reached", cfg.max_boxes));
            }
            if let Some(cause) = cfg.budget.stop_cause() {
                // the run is stopping: no more enclosures, no level
                let reason = format!("stopped: {cause}, after {boxes} boxes");
                return cancelled(region, leaves, cexs, cands, c_hi, boxes, &reason, start);
            }
            if stop_reason.is_some() {
                // every box left bounds c by its proved lower bound of W
                let rest: Vec<Vec<Interval>> = level.drain(pos..).chain(next.drain(..)).collect();
                let done: Option<Vec<Processed>> = rest
                    .par_iter()
                    .map(|b| (!cfg.budget.is_stopped()).then(|| worker.process(b)))
                    .collect();
                let Some(done) = done else {
                    let cause = cfg.budget.stop_cause().expect("stopped");
                    let reason = format!("stopped: {cause}, after {boxes} boxes");
                    return cancelled(region, leaves, cexs, cands, c_hi, boxes, &reason, start);
                };
                for (b, p) in rest.iter().zip(&done) {
                    let status = if p.inside {
                        ClLeafStatus::Excluded
                    } else {
                        ClLeafStatus::Bounding {
                            reason: BoundReason::Budget,
                        }
                    };
                    leaves.push(to_leaf(b, p, status));
                }
                break 'outer;
            }
            let end = (pos + chunk)
                .min(level.len())
                .min(pos + cfg.max_boxes - boxes);
            // a box seen after the budget stopped is skipped, and then the
            // chunk stays unprocessed (the check above ends the search)
            let done: Option<Vec<Processed>> = level[pos..end]
                .par_iter()
                .map(|b| (!cfg.budget.is_stopped()).then(|| worker.process(b)))
                .collect();
            let Some(done) = done else {
                continue;
            };
            // upper estimates first (in order), then the decisions
            for p in &done {
                c_hi = c_hi.min(p.face_point_hi);
                if let Some((_, w_hi)) = &p.cex {
                    c_hi = c_hi.min(*w_hi);
                }
            }
            for (b, p) in level[pos..end].iter().zip(done) {
                let widest = b.iter().map(|i| i.hi - i.lo).fold(0.0, f64::max);
                let can_split = widest >= cfg.min_width;
                if p.inside {
                    if p.face_lo.is_some_and(|f| f < threshold(c_hi)) && can_split {
                        let (l, r) = bisect(b);
                        next.push(l);
                        next.push(r);
                    } else {
                        leaves.push(to_leaf(b, &p, ClLeafStatus::Excluded));
                    }
                    continue;
                }
                if p.meets_ball && widest > cfg.ball_width && can_split {
                    let (l, r) = bisect(b);
                    next.push(l);
                    next.push(r);
                    continue;
                }
                let w_lo = p.enc.iv[CL_W].lo;
                match p.proof {
                    Some(proof) => {
                        let face_bound = p.face_lo.map(|f| f.max(w_lo));
                        if face_bound.is_some_and(|f| !(f >= threshold(c_hi))) && can_split {
                            let (l, r) = bisect(b);
                            next.push(l);
                            next.push(r);
                        } else {
                            leaves.push(to_leaf(b, &p, ClLeafStatus::Proved(proof)));
                        }
                    }
                    None => {
                        let high = w_lo >= threshold(c_hi);
                        if high || !can_split {
                            let reason = if p.cex.is_some() {
                                BoundReason::Counterexample
                            } else if high {
                                BoundReason::AboveLevel
                            } else {
                                BoundReason::Unresolved
                            };
                            leaves.push(to_leaf(b, &p, ClLeafStatus::Bounding { reason }));
                            if let Some(cx) = p.cex {
                                cexs.push(cx);
                            }
                            cands.extend(p.candidate);
                        } else {
                            let (l, r) = bisect(b);
                            next.push(l);
                            next.push(r);
                        }
                    }
                }
            }
            boxes += end - pos;
            pos = end;
            if let Some(pr) = progress {
                pr(
                    boxes,
                    level.len() - pos + next.len(),
                    start.elapsed().as_secs_f64(),
                );
            }
        }
        level = next;
    }
    finish(
        c,
        region,
        cfg,
        leaves,
        cexs,
        cands,
        c_hi,
        boxes,
        stop_reason,
        start,
    )
}

/// The result of a search stopped by the run's budget: `unknown`, no level,
/// the leaves and counterexamples found so far.
#[allow(clippy::too_many_arguments)]
fn cancelled(
    region: &Region,
    leaves: Vec<ClLeaf>,
    mut cexs: Vec<(ClCounterexample, f64)>,
    cands: Vec<Vec<f64>>,
    c_hi: f64,
    boxes: usize,
    reason: &str,
    start: Instant,
) -> RoaResult {
    cexs.sort_by(|a, b| a.0.w.total_cmp(&b.0.w));
    let counterexamples: Vec<ClCounterexample> = cexs.into_iter().map(|(c, _)| c).collect();
    let mut candidates: Vec<Vec<f64>> = counterexamples.iter().map(|c| c.x.clone()).collect();
    candidates.extend(cands);
    let found = if counterexamples.is_empty() {
        String::new()
    } else {
        format!(
            " ({} re-checked counterexamples found before the stop)",
            counterexamples.len()
        )
    };
    // c_r over the leaves so far that meet the ball (0 if none yet): the
    // certificate needs a finite number, and without a level it claims nothing
    let c_r = ball_w_hi(&leaves, region)
        .filter(|w| w.is_finite())
        .fold(0.0, f64::max);
    RoaResult {
        verdict: RoaVerdict::Unknown(format!(
            "{reason}; the search did not finish{found}; no level is certified"
        )),
        c: None,
        c_r,
        c_hi,
        limited_by: "the run's budget".into(),
        leaves,
        counterexamples,
        candidates,
        certified_fraction: 0.0,
        sampled_fraction: 0.0,
        boxes,
        stop_reason: Some(reason.to_string()),
        seconds: start.elapsed().as_secs_f64(),
    }
}

impl RoaResult {
    /// A search that was not run because the run's budget had stopped (time
    /// limit, Ctrl-C): `unknown` for `reason`, no leaves, no level.
    pub fn not_run(reason: impl Into<String>) -> Self {
        let reason = reason.into();
        RoaResult {
            verdict: RoaVerdict::Unknown(format!("{reason}; no level is certified")),
            c: None,
            c_r: 0.0,
            c_hi: f64::INFINITY,
            limited_by: "the run's budget".into(),
            leaves: Vec::new(),
            counterexamples: Vec::new(),
            candidates: Vec::new(),
            certified_fraction: 0.0,
            sampled_fraction: 0.0,
            boxes: 0,
            stop_reason: Some(reason),
            seconds: 0.0,
        }
    }
}

/// The proved upper bounds of W on the leaves that meet the closed ball B_r.
fn ball_w_hi<'a>(leaves: &'a [ClLeaf], region: &'a Region) -> impl Iterator<Item = f64> + 'a {
    leaves
        .iter()
        .filter(|l| {
            let b: Vec<Interval> =
                l.lo.iter()
                    .zip(&l.hi)
                    .map(|(&a, &h)| Interval { lo: a, hi: h })
                    .collect();
            region.box_meets_ball(&b)
        })
        .map(|l| l.w_hi)
}

#[allow(clippy::too_many_arguments)]
fn finish(
    c: &ClosedLoopConditions,
    region: &Region,
    cfg: &RoaConfig,
    leaves: Vec<ClLeaf>,
    mut cexs: Vec<(ClCounterexample, f64)>,
    cands: Vec<Vec<f64>>,
    c_hi: f64,
    boxes: usize,
    stop_reason: Option<String>,
    start: Instant,
) -> RoaResult {
    // the level: strictly below every leaf's bound
    let mut bound = f64::INFINITY;
    let mut limiting = "nothing";
    for l in &leaves {
        let b = leaf_bound(l);
        if b < bound {
            bound = b;
            limiting = match l.status {
                ClLeafStatus::Bounding { reason } => match reason {
                    BoundReason::Counterexample => "a counterexample of the decrease",
                    BoundReason::AboveLevel => "a box not proved decreasing",
                    BoundReason::Unresolved => "a box neither proved nor refuted",
                    BoundReason::Budget => "the search budget",
                },
                ClLeafStatus::Proved(_) | ClLeafStatus::Excluded => "the boundary of X",
            };
        }
    }
    let level = bound.is_finite().then(|| bound.next_down());
    // c_r: W over every leaf that meets the closed ball
    let c_r = ball_w_hi(&leaves, region)
        .map(|w| if w.is_nan() { f64::INFINITY } else { w })
        .fold(f64::NEG_INFINITY, f64::max)
        .max(0.0);
    // tighten the certified volume: proved leaves that straddle the level set
    // are split where every piece is still proved and keeps the leaf's bounds
    let leaves = match level {
        Some(cl) => refine_straddling(c, region, cfg, leaves, cl, c_r),
        None => leaves,
    };
    let vol_x = volume(&region.x_lb, &region.x_ub);
    let certified_fraction = match level {
        Some(cl) => {
            leaves
                .iter()
                .filter(|l| {
                    matches!(l.status, ClLeafStatus::Proved(_) | ClLeafStatus::Excluded)
                        && l.w_hi <= cl
                })
                .map(|l| volume(&l.lo, &l.hi))
                .fold(0.0, |a, b| a + b)
                / vol_x
        }
        None => 0.0,
    };
    let sampled_fraction = match level {
        Some(cl) => sampled_fraction(c, region, cl, cfg.samples, cfg.seed),
        None => 0.0,
    };
    cexs.sort_by(|a, b| a.0.w.total_cmp(&b.0.w));
    cexs.truncate(cfg.max_counterexamples);
    let counterexamples: Vec<ClCounterexample> = cexs.into_iter().map(|(c, _)| c).collect();
    let mut candidates: Vec<Vec<f64>> = counterexamples.iter().map(|c| c.x.clone()).collect();
    candidates.extend(cands);
    // then the centres of the unproved leaves that limit c most (lowest W first):
    // where the learner should make the decrease provable
    let mut limiting_leaves: Vec<&ClLeaf> = leaves
        .iter()
        .filter(|l| {
            matches!(
                l.status,
                ClLeafStatus::Bounding {
                    reason: BoundReason::Unresolved | BoundReason::AboveLevel
                }
            )
        })
        .collect();
    limiting_leaves.sort_by(|a, b| a.w_lo.total_cmp(&b.w_lo));
    candidates.extend(
        limiting_leaves
            .iter()
            .take(LIMITING_POINTS)
            .map(|l| {
                l.lo.iter()
                    .zip(&l.hi)
                    .map(|(a, b)| 0.5 * a + 0.5 * b)
                    .collect::<Vec<f64>>()
            })
            .filter(|x| region.point_in_region(x)),
    );
    let certified = level.is_some_and(|cl| cl > c_r);
    let verdict = if certified {
        RoaVerdict::Proved
    } else if !counterexamples.is_empty() {
        RoaVerdict::Counterexample
    } else {
        RoaVerdict::Unknown(match level {
            Some(cl) => format!(
                "the certified level c = {cl:.4e} (limited by {limiting}) does not exceed \
                 c_r = {c_r:.4e}, the bound of W on the ball r = {}",
                region.r
            ),
            None => format!("no finite level (limited by {limiting})"),
        })
    };
    RoaResult {
        verdict,
        c: level,
        c_r,
        c_hi,
        limited_by: limiting.into(),
        leaves,
        counterexamples,
        candidates,
        certified_fraction,
        sampled_fraction,
        boxes,
        stop_reason,
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// Centres of limiting unproved leaves handed to the learner per search.
pub const LIMITING_POINTS: usize = 64;

/// Levels of local bisection of a proved leaf that straddles `W = c` (for the volume bound).
pub const VOLUME_REFINE_DEPTH: usize = 4;

fn refine_straddling(
    c: &ClosedLoopConditions,
    region: &Region,
    cfg: &RoaConfig,
    leaves: Vec<ClLeaf>,
    level: f64,
    c_r: f64,
) -> Vec<ClLeaf> {
    let worker = Worker { c, region };
    let pieces: Vec<Option<Vec<ClLeaf>>> = leaves
        .par_iter()
        .map(|l| {
            let straddles =
                matches!(l.status, ClLeafStatus::Proved(_)) && l.w_lo <= level && l.w_hi > level;
            if !straddles {
                return None;
            }
            let b: Vec<Interval> =
                l.lo.iter()
                    .zip(&l.hi)
                    .map(|(&a, &h)| Interval { lo: a, hi: h })
                    .collect();
            split_proved(&worker, cfg, &b, VOLUME_REFINE_DEPTH, level, c_r)
        })
        .collect();
    let mut out = Vec::with_capacity(leaves.len());
    for (l, p) in leaves.into_iter().zip(pieces) {
        match p {
            Some(ps) => out.extend(ps),
            None => out.push(l),
        }
    }
    out
}

/// Bisect a proved box; `None` unless every piece is proved, bounds `c` no
/// lower than `level`, and (meeting the ball) keeps `W ≤ c_r`.
fn split_proved(
    worker: &Worker,
    cfg: &RoaConfig,
    b: &[Interval],
    depth: usize,
    level: f64,
    c_r: f64,
) -> Option<Vec<ClLeaf>> {
    let widest = b.iter().map(|i| i.hi - i.lo).fold(0.0, f64::max);
    if depth == 0 || widest < cfg.min_width {
        return None;
    }
    let (l, r) = bisect(b);
    let mut out = Vec::new();
    for child in [l, r] {
        let p = worker.process(&child);
        let proof = p.proof?;
        let leaf = to_leaf(&child, &p, ClLeafStatus::Proved(proof));
        if !(leaf_bound(&leaf) > level) || (p.meets_ball && !(leaf.w_hi <= c_r)) {
            return None;
        }
        if leaf.w_lo <= level && leaf.w_hi > level {
            match split_proved(worker, cfg, &child, depth - 1, level, c_r) {
                Some(ps) => out.extend(ps),
                None => out.push(leaf),
            }
        } else {
            out.push(leaf);
        }
    }
    Some(out)
}

/// Fraction of `samples` uniform points of X (seeded) with `W(x) ≤ level`.
pub fn sampled_fraction(
    c: &ClosedLoopConditions,
    region: &Region,
    level: f64,
    samples: usize,
    seed: u64,
) -> f64 {
    if samples == 0 {
        return 0.0;
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = region.x_lb.len();
    let mut xs = Vec::with_capacity(samples * n);
    for _ in 0..samples {
        for d in 0..n {
            xs.push(rng.random_range(region.x_lb[d]..=region.x_ub[d]));
        }
    }
    let w = c.w_tape.eval_batch(&xs, n);
    w.iter().filter(|&&v| v <= level).count() as f64 / samples as f64
}

/// The closed-loop section of `certificate.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ClosedLoopCertificate {
    /// `proved` (a level `c > c_r` is certified), `counterexample` or `unknown`.
    pub verdict: crate::prover::VerdictKind,
    /// Why the verdict is not `proved` (empty otherwise).
    pub reason: String,
    /// The claim in words.
    pub claim: String,
    /// The deployed law (the controller crate's `control`).
    pub law: ControlLaw,
    /// The certified level c of `Ω_c = {x ∈ X : W(x) ≤ c}`.
    pub c: Option<f64>,
    /// Proved upper bound of W over the closed ball `‖x‖ ≤ r`.
    pub c_r: f64,
    /// Radius of the ball.
    pub r: f64,
    /// The input bound ū.
    pub u_bar: f64,
    /// What limits c.
    pub limited_by: String,
    /// Certified volume of Ω_c (leaves proved inside it) in % of X, a lower bound.
    pub certified_roa_percent: f64,
    /// Sampled volume of Ω_c in % of X.
    pub sampled_roa_percent: f64,
    /// Number of uniform samples behind `sampled_roa_percent`.
    pub samples: usize,
    /// Largest proved upper bound of Ẇ over proved leaves with `W ≤ c` (< 0).
    pub wdot_upper_max: Option<f64>,
    /// Boxes processed.
    pub boxes: usize,
    /// Re-checked counterexamples (points outside B_r where W ≤ 0 or Ẇ ≥ 0).
    pub counterexamples: Vec<ClCounterexample>,
    /// Every leaf with its status and argument.
    pub leaves: Vec<ClLeaf>,
}

impl ClosedLoopCertificate {
    /// The certificate section of a search result.
    pub fn new(
        res: &RoaResult,
        law: ControlLaw,
        region: &Region,
        u_bar: f64,
        samples: usize,
    ) -> Self {
        let reason = match &res.verdict {
            RoaVerdict::Proved => String::new(),
            RoaVerdict::Counterexample => format!(
                "no level above c_r = {:.4e}: {} re-checked counterexamples (lowest W = {:.4e})",
                res.c_r,
                res.counterexamples.len(),
                res.counterexamples.first().map_or(f64::NAN, |c| c.w)
            ),
            RoaVerdict::Unknown(r) => r.clone(),
        };
        let wdot_upper_max = res.c.and_then(|c| {
            res.leaves
                .iter()
                .filter(|l| l.w_lo <= c)
                .filter_map(|l| match l.status {
                    ClLeafStatus::Proved(p) => Some(p.dec_upper),
                    ClLeafStatus::Excluded | ClLeafStatus::Bounding { .. } => None,
                })
                .reduce(f64::max)
        });
        ClosedLoopCertificate {
            verdict: (&res.verdict).into(),
            reason,
            claim: closed_loop_claim(law, res.c, res.c_r, region.r, u_bar),
            law,
            c: res.c,
            c_r: res.c_r,
            r: region.r,
            u_bar,
            limited_by: res.limited_by.clone(),
            certified_roa_percent: 100.0 * res.certified_fraction,
            sampled_roa_percent: 100.0 * res.sampled_fraction,
            samples,
            wdot_upper_max,
            boxes: res.boxes,
            counterexamples: res.counterexamples.clone(),
            leaves: res.leaves.clone(),
        }
    }
}

/// The closed-loop claim in words.
pub fn closed_loop_claim(law: ControlLaw, c: Option<f64>, c_r: f64, r: f64, u_bar: f64) -> String {
    let bound = match law {
        ControlLaw::LinSontag => format!(", |u|_2 < ubar = {u_bar} on Omega_c \\ B_r"),
        ControlLaw::Sontag => String::new(),
    };
    match c {
        Some(c) => format!(
            "for the true plant xdot = f(x) + G(x) k(x) in continuous time, with W = V(Phi(x)) \
             and k the deployed controller ({law}){bound}: W > {c:e} on the boundary of X, \
             W > 0 and dW/dt < 0 on Omega_c \\ B_r where Omega_c = {{x in X : W(x) <= {c:e}}} \
             and B_r = {{|x|_2 <= {r}}}, and W <= {c_r:e} < c on B_r. Hence every trajectory \
             starting in Omega_c stays in Omega_c, enters Omega_{{c_r}} in finite time and \
             stays there. Not claimed: the sampled-data (zero-order hold) loop; behaviour inside B_r.",
            law = law.name()
        ),
        None => "no level certified".into(),
    }
}

/// The closed-loop dReal query of a proved section (`None` without a level).
pub fn closed_loop_dreal_query(
    cond: &ClosedLoopConditions,
    region: &Region,
    cl: &ClosedLoopCertificate,
) -> Option<Result<(String, f64), symbolic::smt::SmtError>> {
    let c = cl.c?;
    let r = &cond.ir.roots;
    // δ a tenth of the smallest margin (decrease, level above c_r), as for the lifted query
    let margin = cl
        .wdot_upper_max
        .map_or(f64::INFINITY, f64::abs)
        .min(c - cl.c_r)
        .min(c);
    let delta = if margin.is_finite() && margin > 0.0 {
        let d = margin / 10.0;
        10f64.powf(d.log10().floor()).max(1e-12)
    } else {
        1e-3
    };
    let q = crate::solver::queries::ClosedLoopFalsification {
        graph: &cond.ir.graph,
        roots: [
            r[CL_W],
            r[CL_WDOT_STABLE],
            r[CL_WDOT_DIRECT],
            r[CL_LIFT_A],
            r[CL_LIFT_NORM],
        ],
        needs_lifted: cond.law.needs_lifted_decrease(),
        x_lb: &region.x_lb,
        x_ub: &region.x_ub,
        r: region.r,
        c,
        c_r: cl.c_r,
    };
    Some(q.dreal(delta).map(|s| (s, delta)))
}
