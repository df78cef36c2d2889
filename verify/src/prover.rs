//! The built-in branch-and-bound prover over boxes in x (dimension n, never z).
//!
//! Per box B (all three conditions are proved in the form `f < 0`):
//! 1. if B lies inside the open ball `‖x‖ < r` (sound upper bound of `‖x‖²`) it is excluded;
//! 2. natural interval evaluation of the compiled value tape over B;
//! 3. for conditions still open, the mean-value (centred) form
//!    `f(c) + ∇f(B)·(B − c)`, with `f(c)` enclosed by interval evaluation at
//!    the point box `[c, c]` and `∇f(B)` by interval evaluation of the symbolic
//!    gradient's tape over B (mean-value theorem: f is smooth, built from
//!    `+ − × tanh` and friends; a gradient op that is not defined on B gives an
//!    unbounded interval and so no proof);
//! 4. positivity needs `−V < 0`; decrease needs `a < 0`, `a − ū‖b‖ < 0` or
//!    `a² − ū² s < 0` on the whole box (one disjunct per box);
//! 5. otherwise the centre is evaluated in f64; if a condition fails there and
//!    interval evaluation at the point confirms it (and the point is soundly in R)
//!    it is a counterexample; otherwise the box is bisected along its widest side,
//!    or left unresolved below the minimum width.
//!
//! The frontier is processed level by level in chunks with a rayon parallel
//! iterator whose results are collected in order, so the leaves (and the
//! verdict) do not depend on the number of threads. Budgets (time, boxes)
//! are checked between chunks; the run's shared [`Budget`] (its time limit,
//! Ctrl-C) also before every box, so a stopped run ends the search within one
//! box's work. A search stopped by the run's budget is `unknown` — never
//! `proved`, and not `counterexample` either: it did not finish.

use std::time::{Duration, Instant};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use symbolic::budget::Budget;
pub use symbolic::interval::{bisect, bisect_at, widest_side};
use symbolic::Interval;

use crate::conditions::{
    failing, Conditions, Region, DEC_A, DEC_NORM, DEC_SQ, NUM_CONDITIONS, POS,
};

/// Which argument proved a condition on a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Argument {
    /// Natural interval evaluation.
    #[serde(rename = "interval")]
    Interval,
    /// The mean-value (centred) form with the symbolic gradient.
    #[serde(rename = "mean-value")]
    MeanValue,
    /// First-order affine arithmetic ([`crate::affine`]).
    #[serde(rename = "affine")]
    Affine,
}

/// Which disjunct of the decrease condition holds on a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Disjunct {
    /// `a < 0`.
    #[serde(rename = "a<0")]
    A,
    /// `a² − ū² s < 0`.
    #[serde(rename = "a^2-ubar^2*s<0")]
    Sq,
    /// `a − ū‖b‖ < 0`.
    #[serde(rename = "a-ubar*|b|<0")]
    Norm,
}

impl Argument {
    /// The name used in certificates.
    pub fn name(self) -> &'static str {
        match self {
            Argument::Interval => "interval",
            Argument::MeanValue => "mean-value",
            Argument::Affine => "affine",
        }
    }
}

impl Disjunct {
    /// The name used in certificates.
    pub fn name(self) -> &'static str {
        match self {
            Disjunct::A => "a<0",
            Disjunct::Sq => "a^2-ubar^2*s<0",
            Disjunct::Norm => "a-ubar*|b|<0",
        }
    }

    /// Index of the disjunct's root among the conditions.
    pub fn index(self) -> usize {
        match self {
            Disjunct::A => DEC_A,
            Disjunct::Sq => DEC_SQ,
            Disjunct::Norm => DEC_NORM,
        }
    }
}

/// How a leaf box was proved.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProvedLeaf {
    /// Argument for positivity (`−V < 0`).
    pub pos: Argument,
    /// A proved lower bound of V on the box (> 0).
    pub v_lower: f64,
    /// The decrease disjunct that holds.
    pub dec: Disjunct,
    /// Argument for that disjunct.
    pub dec_arg: Argument,
    /// A proved upper bound of the disjunct's expression on the box (< 0).
    pub dec_upper: f64,
}

/// The status of a leaf of the bisection tree.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "lowercase")]
pub enum LeafStatus {
    /// Both conditions proved on the whole box.
    Proved(ProvedLeaf),
    /// The box lies inside the excluded ball.
    Excluded,
    /// A re-checked counterexample lies at the box centre.
    Counterexample,
    /// Neither proved nor refuted (budget or minimum width).
    Unresolved,
}

/// A leaf box of the bisection tree of X.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Leaf {
    /// Lower corner.
    pub lo: Vec<f64>,
    /// Upper corner.
    pub hi: Vec<f64>,
    /// Status and proof.
    #[serde(flatten)]
    pub status: LeafStatus,
}

/// A re-checked counterexample.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Counterexample {
    /// The point (in R).
    pub x: Vec<f64>,
    /// Positivity fails here (`V ≤ 0`).
    pub positivity_fails: bool,
    /// Decrease fails here (`a − ū‖b‖ ≥ 0`).
    pub decrease_fails: bool,
    /// f64 values of `[−V, a, a² − ū² s, a − ū‖b‖]`.
    pub values: [f64; NUM_CONDITIONS],
}

/// The verdict of a proof attempt.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Every part of R was covered by a sound argument.
    Proved,
    /// Re-checked counterexamples.
    Counterexample(Vec<Counterexample>),
    /// Neither; the reason.
    Unknown(String),
}

impl Verdict {
    /// `proved`, `counterexample` or `unknown`.
    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// The verdict without its data, as the certificate records it.
    pub fn kind(&self) -> VerdictKind {
        match self {
            Verdict::Proved => VerdictKind::Proved,
            Verdict::Counterexample(_) => VerdictKind::Counterexample,
            Verdict::Unknown(_) => VerdictKind::Unknown,
        }
    }
}

/// A verdict as `certificate.json` and the progress lines spell it (the
/// lifted-model proof and the closed-loop search share the three names;
/// serde spells them `proved`, `counterexample`, `unknown`, so the files'
/// bytes are those of the strings they replace).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VerdictKind {
    /// Proved (soundly: outward-rounded enclosures or a solver's `unsat`).
    Proved,
    /// Re-checked counterexamples exist.
    Counterexample,
    /// Neither (the default: nothing is claimed).
    #[default]
    Unknown,
}

impl VerdictKind {
    /// `proved`, `counterexample` or `unknown`.
    pub fn name(self) -> &'static str {
        match self {
            VerdictKind::Proved => "proved",
            VerdictKind::Counterexample => "counterexample",
            VerdictKind::Unknown => "unknown",
        }
    }
}

impl std::fmt::Display for VerdictKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl From<&crate::closed_loop::RoaVerdict> for VerdictKind {
    fn from(v: &crate::closed_loop::RoaVerdict) -> Self {
        use crate::closed_loop::RoaVerdict;
        match v {
            RoaVerdict::Proved => VerdictKind::Proved,
            RoaVerdict::Counterexample => VerdictKind::Counterexample,
            RoaVerdict::Unknown(_) => VerdictKind::Unknown,
        }
    }
}

/// Budgets and settings of the prover.
#[derive(Clone, Debug, PartialEq)]
pub struct ProverConfig {
    /// Wall-clock limit.
    pub time_limit: Option<Duration>,
    /// Maximum number of boxes processed (internal and leaf).
    pub max_boxes: usize,
    /// Boxes whose widest side is below this are not split further.
    pub min_width: f64,
    /// Worker threads (0 = rayon's default).
    pub threads: usize,
    /// Stop once this many re-checked counterexamples are found.
    pub max_counterexamples: usize,
    /// Boxes per parallel chunk (budgets and progress are checked between chunks).
    pub chunk: usize,
    /// The run's shared budget (time limit, Ctrl-C), checked before every box.
    pub budget: Budget,
    /// Which side of an undecided box is split.
    pub split: SplitRule,
}

impl Default for ProverConfig {
    fn default() -> Self {
        ProverConfig {
            time_limit: Some(Duration::from_secs(600)),
            max_boxes: 2_000_000,
            min_width: 1e-6,
            threads: 0,
            max_counterexamples: 64,
            chunk: 4096,
            budget: Budget::unlimited(),
            split: SplitRule::default(),
        }
    }
}

/// Progress of a running proof.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// Boxes processed so far.
    pub boxes_done: usize,
    /// Boxes waiting.
    pub queue: usize,
    /// Leaves found so far.
    pub leaves: usize,
    /// Re-checked counterexamples so far.
    pub counterexamples: usize,
    /// Seconds since the start.
    pub elapsed: f64,
}

/// Counts of the arguments used on proved leaves.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ProofStats {
    /// Proved leaves.
    pub proved_leaves: usize,
    /// Excluded leaves (inside the ball).
    pub excluded_leaves: usize,
    /// Unresolved leaves.
    pub unresolved_leaves: usize,
    /// Leaves with a counterexample.
    pub counterexample_leaves: usize,
    /// Proved leaves by condition and argument, e.g. `"V>0 by interval"`,
    /// `"a-ubar*|b|<0 by affine"`.
    pub arguments: std::collections::BTreeMap<String, usize>,
    /// Deepest level of the bisection tree.
    pub max_depth: usize,
}

/// Margins: the extreme proved bounds over all proved leaves.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Margins {
    /// Minimum over proved leaves of the proved lower bound of V (> 0 when proved).
    pub v_lower_min: Option<f64>,
    /// Maximum over leaves proved by `a < 0` of the proved upper bound of a (< 0).
    pub a_upper_max: Option<f64>,
    /// Maximum over leaves proved by `a² − ū² s < 0` of its proved upper bound (< 0).
    pub sq_upper_max: Option<f64>,
    /// Maximum over leaves proved by `a − ū‖b‖ < 0` of its proved upper bound (< 0).
    pub norm_upper_max: Option<f64>,
}

/// Everything a proof attempt found.
#[derive(Clone, Debug)]
pub struct ProofResult {
    /// The verdict.
    pub verdict: Verdict,
    /// Every leaf of the bisection tree, in a deterministic order.
    pub leaves: Vec<Leaf>,
    /// Boxes processed.
    pub boxes: usize,
    /// Points where a condition fails in f64 (not necessarily re-checked):
    /// re-checked counterexamples first, then centres of unresolved boxes.
    pub candidates: Vec<Vec<f64>>,
    /// Centres of unresolved boxes where the conditions hold in f64 but with
    /// the thinnest margins relative to `‖x‖²` (at most [`WEAK_POINTS`]),
    /// worst first: where a learner should widen its margins.
    pub weak_points: Vec<Vec<f64>>,
    /// Argument counts.
    pub stats: ProofStats,
    /// Margins.
    pub margins: Margins,
    /// Wall-clock seconds.
    pub seconds: f64,
}

impl ProofResult {
    /// A proof attempt that was not run because the run's budget had stopped
    /// (time limit, Ctrl-C): `unknown` for `reason`, X's box one unresolved leaf.
    pub fn not_run(region: &Region, reason: impl Into<String>) -> Self {
        let root = region.root_box();
        ProofResult {
            verdict: Verdict::Unknown(reason.into()),
            leaves: vec![to_leaf(&root, LeafStatus::Unresolved)],
            boxes: 0,
            candidates: Vec::new(),
            weak_points: Vec::new(),
            stats: ProofStats {
                unresolved_leaves: 1,
                ..ProofStats::default()
            },
            margins: Margins::default(),
            seconds: 0.0,
        }
    }
}

enum Outcome {
    Leaf(LeafStatus),
    Cex(Counterexample),
    Split(Vec<Interval>, Vec<Interval>),
    Unresolved(Option<Vec<f64>>),
}

/// Most weak points reported by [`prove`].
pub const WEAK_POINTS: usize = 256;

/// Mean-value enclosure `f(c) + Σ_i g_i (B_i − c_i)`.
fn mean_value(fc: Interval, grad: &[Interval], b: &[Interval], c: &[f64]) -> Interval {
    let mut acc = fc;
    for ((&gi, &bi), &ci) in grad.iter().zip(b).zip(c) {
        acc = acc + gi * (bi - Interval::point(ci));
    }
    acc
}

/// How a box whose conditions are not decided is split (always at a midpoint,
/// so the leaves are the same kind of guillotine partition the checker's
/// cover test reads, whichever rule made them).
///
/// Measured (`koopcert verify MODEL --bench`, docs/closed-loop.md): the
/// lifted prover splits the widest side, the closed-loop search the scaled
/// one (`RoaConfig::for_region`); smear is kept as the benchmark's
/// alternative (it doubled the boxes on the pendulum's closed loop and on a
/// 3-state lifted proof).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SplitRule {
    /// The widest side (in the state's units), lowest index on ties.
    #[default]
    Widest,
    /// The widest side relative to X's side in that state (the widest in
    /// the learner's scaled coordinates), lowest index on ties.
    Scaled,
    /// The side that accounts for most of the width of the condition that
    /// blocks the proof: the largest `|∂f/∂x_i|·w_i` (the smear rule of
    /// interval solvers), read from the interval gradient or from the linear
    /// part of the affine form; the widest side where neither says anything.
    /// Sides below the minimum width are never chosen while another is wider.
    Smear,
}

/// The side the smear rule picks: the largest finite `smear[i]` (each side's
/// share of the blocking condition's width) among the sides at least
/// `min_widths[i]` wide ([`Region::min_widths`]), lowest index on ties; the
/// widest side when no share is positive and finite.
pub fn smear_side(b: &[Interval], smear: &[f64], min_widths: &[f64]) -> usize {
    let mut best: Option<(usize, f64)> = None;
    for (i, (&s, iv)) in smear.iter().zip(b).enumerate() {
        if !(s.is_finite() && s > 0.0 && iv.hi - iv.lo >= min_widths[i]) {
            continue;
        }
        if best.is_none_or(|(_, v)| s > v) {
            best = Some((i, s));
        }
    }
    best.map_or_else(|| widest_side(b), |(i, _)| i)
}

/// Index of the side of `b` widest relative to the sides `x_lb..x_ub` of X
/// (lowest index on ties).
pub fn scaled_side(b: &[Interval], x_lb: &[f64], x_ub: &[f64]) -> usize {
    let rel = |i: usize| (b[i].hi - b[i].lo) / (x_ub[i] - x_lb[i]);
    let mut k = 0;
    for i in 1..b.len() {
        if rel(i) > rel(k) {
            k = i;
        }
    }
    k
}

struct Worker<'a> {
    c: &'a Conditions,
    region: &'a Region,
    /// [`Region::min_widths`] of the configured minimum width.
    min_widths: Vec<f64>,
    split: SplitRule,
}

impl Worker<'_> {
    fn process(&self, b: &[Interval]) -> Outcome {
        if self.region.box_inside_ball(b) {
            return Outcome::Leaf(LeafStatus::Excluded);
        }
        let n = self.c.n;
        let mut scratch = Vec::with_capacity(self.c.value_tape.len());
        let mut f = [Interval::ENTIRE; NUM_CONDITIONS];
        self.c
            .value_tape
            .eval_interval_with(b, &mut scratch, &mut f);
        let mut bound = f.map(|i| i.hi);
        let mut arg = [Argument::Interval; NUM_CONDITIONS];
        let decided = |bound: &[f64; NUM_CONDITIONS]| {
            bound[POS] < 0.0 && (bound[DEC_A] < 0.0 || bound[DEC_SQ] < 0.0 || bound[DEC_NORM] < 0.0)
        };
        let centre: Vec<f64> = b.iter().map(|i| i.mid()).collect();
        let point: Vec<Interval> = centre.iter().map(|&v| Interval::point(v)).collect();
        let mut fc = [Interval::ENTIRE; NUM_CONDITIONS];
        self.c
            .value_tape
            .eval_interval_with(&point, &mut scratch, &mut fc);
        if !decided(&bound) {
            let mut sc = crate::affine::AffineScratch::default();
            let mut fa = [Interval::ENTIRE; NUM_CONDITIONS];
            self.c.affine_tape.eval(b, &mut sc, &mut fa);
            for k in 0..NUM_CONDITIONS {
                if !(bound[k] < 0.0) && (fa[k].hi < bound[k] || bound[k].is_nan()) {
                    bound[k] = fa[k].hi;
                    arg[k] = Argument::Affine;
                }
            }
        }
        let mut g = vec![Interval::ENTIRE; NUM_CONDITIONS * n];
        if !decided(&bound) {
            let mut gs = Vec::with_capacity(self.c.grad_tape.len());
            self.c.grad_tape.eval_interval_with(b, &mut gs, &mut g);
            for k in 0..NUM_CONDITIONS {
                if bound[k] < 0.0 {
                    continue;
                }
                let mv = mean_value(fc[k], &g[k * n..(k + 1) * n], b, &centre);
                if mv.hi < bound[k] || bound[k].is_nan() {
                    bound[k] = mv.hi;
                    arg[k] = Argument::MeanValue;
                }
            }
        }
        if decided(&bound) {
            let dec = if bound[DEC_A] < 0.0 {
                Disjunct::A
            } else if bound[DEC_NORM] < 0.0 {
                Disjunct::Norm
            } else {
                Disjunct::Sq
            };
            let k = dec.index();
            return Outcome::Leaf(LeafStatus::Proved(ProvedLeaf {
                pos: arg[POS],
                v_lower: -bound[POS],
                dec,
                dec_arg: arg[k],
                dec_upper: bound[k],
            }));
        }
        // Not proved: look at the centre.
        let mut vals = [0.0; NUM_CONDITIONS];
        let mut s = self.c.value_tape.scratch();
        self.c.value_tape.eval_with(&centre, &mut s, &mut vals);
        let (pf, df) = failing(&vals);
        let in_region = self.region.point_in_region(&centre);
        if in_region && (pf || df) {
            let pos_sure = pf && fc[POS].lo >= 0.0;
            let dec_sure =
                df && (fc[DEC_NORM].lo >= 0.0 || (fc[DEC_A].lo >= 0.0 && fc[DEC_SQ].lo >= 0.0));
            if pos_sure || dec_sure {
                return Outcome::Cex(Counterexample {
                    x: centre,
                    positivity_fails: pos_sure,
                    decrease_fails: dec_sure,
                    values: vals,
                });
            }
        }
        if !Region::splittable(b, &self.min_widths) {
            let cand = (in_region && (pf || df)).then_some(centre);
            return Outcome::Unresolved(cand);
        }
        let side = match self.split {
            SplitRule::Widest => widest_side(b),
            SplitRule::Scaled => scaled_side(b, &self.region.x_lb, &self.region.x_ub),
            SplitRule::Smear => {
                // the condition that blocks: positivity, else the decrease
                // disjunct closest to a proof
                let k = if !(bound[POS] < 0.0) {
                    POS
                } else {
                    [DEC_A, DEC_NORM, DEC_SQ]
                        .into_iter()
                        .min_by(|&i, &j| bound[i].total_cmp(&bound[j]))
                        .expect("three disjuncts")
                };
                let smear: Vec<f64> = (0..n)
                    .map(|i| g[k * n + i].mag() * (b[i].hi - b[i].lo))
                    .collect();
                smear_side(b, &smear, &self.min_widths)
            }
        };
        let (l, r) = bisect_at(b, side);
        Outcome::Split(l, r)
    }

    /// f64 failure test at the centre of an unprocessed box (for candidates).
    fn candidate(&self, b: &[Interval]) -> Option<Vec<f64>> {
        let centre: Vec<f64> = b.iter().map(|i| i.mid()).collect();
        if !self.region.point_in_region(&centre) {
            return None;
        }
        let v = self.c.values(&centre);
        let (pf, df) = failing(&v);
        (pf || df).then_some(centre)
    }
}

fn to_leaf(b: &[Interval], status: LeafStatus) -> Leaf {
    Leaf {
        lo: b.iter().map(|i| i.lo).collect(),
        hi: b.iter().map(|i| i.hi).collect(),
        status,
    }
}

/// Prove the conditions on the region; see the module docs.
pub fn prove(
    c: &Conditions,
    region: &Region,
    cfg: &ProverConfig,
    progress: Option<&(dyn Fn(&Progress) + Sync)>,
) -> ProofResult {
    with_threads(cfg.threads, || prove_inner(c, region, cfg, progress))
}

/// Run `f` on a rayon pool of `threads` workers (0: rayon's global pool).
/// Results do not depend on the count: the searches collect in order.
pub(crate) fn with_threads<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    if threads > 0 {
        match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
            Ok(pool) => pool.install(f),
            Err(_) => f(),
        }
    } else {
        f()
    }
}

fn prove_inner(
    c: &Conditions,
    region: &Region,
    cfg: &ProverConfig,
    progress: Option<&(dyn Fn(&Progress) + Sync)>,
) -> ProofResult {
    let start = Instant::now();
    let worker = Worker {
        c,
        region,
        min_widths: region.min_widths(cfg.min_width),
        split: cfg.split,
    };
    let mut leaves: Vec<Leaf> = Vec::new();
    let mut cexs: Vec<Counterexample> = Vec::new();
    let mut cands: Vec<Vec<f64>> = Vec::new();
    let mut stats = ProofStats::default();
    let mut boxes = 0usize;
    let mut level: Vec<Vec<Interval>> = vec![region.root_box()];
    let mut depth = 0usize;
    let mut stop_reason: Option<String> = None;
    // the run's budget stopped the search (the verdict is then `unknown`)
    let mut cancelled = false;
    let chunk = cfg.chunk.max(1);
    'outer: while !level.is_empty() {
        stats.max_depth = depth;
        let mut next: Vec<Vec<Interval>> = Vec::new();
        let mut pos = 0;
        while pos < level.len() {
            if let Some(t) = cfg.time_limit {
                if start.elapsed() > t {
                    stop_reason = Some(format!("time limit of {:.1} s reached", t.as_secs_f64()));
                }
            }
            if boxes >= cfg.max_boxes {
                stop_reason = Some(format!("box budget of {} reached", cfg.max_boxes));
            }
            if cexs.len() >= cfg.max_counterexamples.max(1) {
                stop_reason = Some(format!("{} counterexamples found", cexs.len()));
            }
            if let Some(cause) = cfg.budget.stop_cause() {
                cancelled = true;
                stop_reason = Some(format!("stopped: {cause}, after {boxes} boxes"));
            }
            if stop_reason.is_some() {
                // everything not processed becomes an unresolved leaf (with
                // candidates for the learner, unless the run is stopping)
                let rest: Vec<Vec<Interval>> = level.drain(pos..).chain(next.drain(..)).collect();
                let found: Vec<Option<Vec<f64>>> = if cancelled {
                    vec![None; rest.len()]
                } else {
                    rest.par_iter().map(|b| worker.candidate(b)).collect()
                };
                for (b, cand) in rest.iter().zip(found) {
                    leaves.push(to_leaf(b, LeafStatus::Unresolved));
                    stats.unresolved_leaves += 1;
                    cands.extend(cand);
                }
                break 'outer;
            }
            let end = (pos + chunk)
                .min(level.len())
                .min(pos + cfg.max_boxes - boxes);
            // a box seen after the budget stopped is skipped, and then the
            // whole chunk stays unprocessed (the stop branch above takes it)
            let outcomes: Option<Vec<Outcome>> = level[pos..end]
                .par_iter()
                .map(|b| (!cfg.budget.is_stopped()).then(|| worker.process(b)))
                .collect();
            let Some(outcomes) = outcomes else {
                continue;
            };
            for (b, o) in level[pos..end].iter().zip(outcomes) {
                match o {
                    Outcome::Leaf(status) => {
                        match &status {
                            LeafStatus::Proved(p) => {
                                stats.proved_leaves += 1;
                                *stats
                                    .arguments
                                    .entry(format!("V>0 by {}", p.pos.name()))
                                    .or_default() += 1;
                                *stats
                                    .arguments
                                    .entry(format!("{} by {}", p.dec.name(), p.dec_arg.name()))
                                    .or_default() += 1;
                            }
                            LeafStatus::Excluded => stats.excluded_leaves += 1,
                            LeafStatus::Counterexample | LeafStatus::Unresolved => {}
                        }
                        leaves.push(to_leaf(b, status));
                    }
                    Outcome::Cex(cx) => {
                        stats.counterexample_leaves += 1;
                        leaves.push(to_leaf(b, LeafStatus::Counterexample));
                        cexs.push(cx);
                    }
                    Outcome::Unresolved(cand) => {
                        stats.unresolved_leaves += 1;
                        leaves.push(to_leaf(b, LeafStatus::Unresolved));
                        cands.extend(cand);
                    }
                    Outcome::Split(l, r) => {
                        next.push(l);
                        next.push(r);
                    }
                }
            }
            boxes += end - pos;
            pos = end;
            if let Some(p) = progress {
                p(&Progress {
                    boxes_done: boxes,
                    queue: level.len() - pos + next.len(),
                    leaves: leaves.len(),
                    counterexamples: cexs.len(),
                    elapsed: start.elapsed().as_secs_f64(),
                });
            }
        }
        level = next;
        depth += 1;
    }
    let margins = margins_of(&leaves);
    let weak_points = if cancelled {
        Vec::new()
    } else {
        weak_points(c, region, &leaves)
    };
    let mut candidates: Vec<Vec<f64>> = cexs.iter().map(|c| c.x.clone()).collect();
    candidates.extend(cands);
    let verdict = if cancelled {
        let r = stop_reason.unwrap_or_default();
        Verdict::Unknown(if cexs.is_empty() {
            format!("{r}; the search did not finish")
        } else {
            format!(
                "{r}; the search did not finish ({} re-checked counterexamples found before the stop)",
                cexs.len()
            )
        })
    } else if !cexs.is_empty() {
        Verdict::Counterexample(cexs)
    } else if let Some(r) = stop_reason {
        Verdict::Unknown(r)
    } else if stats.unresolved_leaves > 0 {
        Verdict::Unknown(format!(
            "{} boxes below the minimum width {:e} neither proved nor refuted",
            stats.unresolved_leaves, cfg.min_width
        ))
    } else {
        Verdict::Proved
    };
    ProofResult {
        verdict,
        leaves,
        boxes,
        candidates,
        weak_points,
        stats,
        margins,
        seconds: start.elapsed().as_secs_f64(),
    }
}

/// Centres of unresolved leaves in R ranked by `max(−V, a − ū‖b‖)/‖x‖²`, largest first.
fn weak_points(c: &Conditions, region: &Region, leaves: &[Leaf]) -> Vec<Vec<f64>> {
    let centres: Vec<Vec<f64>> = leaves
        .iter()
        .filter(|l| l.status == LeafStatus::Unresolved)
        .map(|l| {
            l.lo.iter()
                .zip(&l.hi)
                .map(|(a, b)| Interval { lo: *a, hi: *b }.mid())
                .collect()
        })
        .filter(|x: &Vec<f64>| region.point_in_region(x))
        .collect();
    let scores: Vec<f64> = centres
        .par_iter()
        .map(|x| {
            let v = c.values(x);
            let nn: f64 = x.iter().map(|t| t * t).sum();
            let s = v[POS].max(v[DEC_NORM]) / nn;
            if s.is_nan() {
                f64::INFINITY
            } else {
                s
            }
        })
        .collect();
    let mut idx: Vec<usize> = (0..centres.len()).collect();
    idx.sort_by(|&i, &j| scores[j].total_cmp(&scores[i]).then(i.cmp(&j)));
    idx.into_iter()
        .take(WEAK_POINTS)
        .map(|i| centres[i].clone())
        .collect()
}

/// Margins from the proved leaves.
pub fn margins_of(leaves: &[Leaf]) -> Margins {
    let mut m = Margins::default();
    for l in leaves {
        if let LeafStatus::Proved(p) = l.status {
            m.v_lower_min = Some(m.v_lower_min.map_or(p.v_lower, |v: f64| v.min(p.v_lower)));
            let slot = match p.dec {
                Disjunct::A => &mut m.a_upper_max,
                Disjunct::Sq => &mut m.sq_upper_max,
                Disjunct::Norm => &mut m.norm_upper_max,
            };
            *slot = Some(slot.map_or(p.dec_upper, |v: f64| v.max(p.dec_upper)));
        }
    }
    m
}
