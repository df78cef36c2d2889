//! The one-pass branch-and-bound search for the largest certified level c.

use super::*;

pub(super) struct Processed {
    enc: Enclosure,
    inside: bool,
    /// W is proved below the worker's `sublevel` bound on the box (only W was enclosed).
    sublevel: bool,
    meets_ball: bool,
    face_lo: Option<f64>,
    /// Upper bound of W at the centres of the faces on ∂X.
    face_point_hi: f64,
    proof: Option<ClProof>,
    cex: Option<(ClCounterexample, f64)>,
    candidate: Option<Vec<f64>>,
    /// The side to split if the box is refined: for its obligations when
    /// they are open, else for its bound of W (faces, level).
    side: usize,
    /// W's affine form on the box, kept only where the box can become a
    /// proved or excluded leaf (the ones the volume bound reads).
    w_form: Vec<f64>,
}

pub(super) struct Worker<'a> {
    c: &'a ClosedLoopConditions,
    region: &'a Region,
    /// [`Region::min_widths`] of the configured minimum width.
    min_widths: Vec<f64>,
    split: SplitRule,
    /// Boxes with `W < sublevel` need no proof (a lower bound of the final
    /// `c_r`; `−∞` when the exclusion is off).
    sublevel: f64,
}

impl<'a> Worker<'a> {
    fn new(
        c: &'a ClosedLoopConditions,
        region: &'a Region,
        cfg: &RoaConfig,
        sublevel: f64,
    ) -> Self {
        Worker {
            c,
            region,
            min_widths: region.min_widths(cfg.min_width),
            split: cfg.split,
            sublevel,
        }
    }

    /// The faces of `b` on ∂X: the least lower bound of W on them, and the
    /// least upper bound of W at their centres.
    fn faces(&self, b: &[Interval]) -> (Option<f64>, f64) {
        let mut face_lo: Option<f64> = None;
        let mut face_point_hi = f64::INFINITY;
        for (_, _, face) in self.region.boundary_faces(b) {
            let w = self.c.enclose_w(&face);
            face_lo = Some(face_lo.map_or(w.lo, |f| f.min(w.lo)));
            let centre: Vec<Interval> = face.iter().map(|i| Interval::point(i.mid())).collect();
            let wc = self.c.w_tape.eval_interval(&centre)[0];
            face_point_hi = face_point_hi.min(wc.hi);
        }
        (face_lo, face_point_hi)
    }

    /// Enclose `b` and try its obligations. `parent_w_lo` is the lower bound
    /// of W on its parent: only below `sublevel` can the box lie inside
    /// Ω_{c_r}, and only then is W enclosed alone first. `level` is a bound
    /// the certified level will not exceed (`+∞` when none is known yet): a
    /// box whose decrease is not proved on all of it is tried on its part
    /// where `W ≥ sublevel` (the ball's bound, which c_r is at least) and
    /// then where also `W ≤ level`; a proof there records the band it used
    /// ([`ClProof::floor`], [`ClProof::level`]), and a recorded level bounds c.
    fn process(&self, b: &[Interval], parent_w_lo: f64, level: f64) -> Processed {
        let inside = self.region.box_inside_ball(b);
        if !inside && self.sublevel.is_finite() && parent_w_lo < self.sublevel {
            // W alone first: a box inside Ω_{c_r} needs no more
            let w = self.c.enclose_w(b);
            if w.hi < self.sublevel {
                let (face_lo, face_point_hi) = self.faces(b);
                let side = match self.split {
                    SplitRule::Widest | SplitRule::Smear => widest_side(b),
                    SplitRule::Scaled => scaled_side(b, &self.region.x_lb, &self.region.x_ub),
                };
                return Processed {
                    enc: Enclosure::of_w(w),
                    inside,
                    sublevel: true,
                    meets_ball: self.region.box_meets_ball(b),
                    face_lo,
                    face_point_hi,
                    proof: None,
                    cex: None,
                    candidate: None,
                    side,
                    w_form: Vec::new(),
                };
            }
        }
        let mut sc = AffineScratch::default();
        let enc = self.c.enclose_with(b, &mut sc);
        let side_of = |root: usize| match self.split {
            SplitRule::Widest => widest_side(b),
            SplitRule::Scaled => scaled_side(b, &self.region.x_lb, &self.region.x_ub),
            SplitRule::Smear => {
                let smear: Vec<f64> = self
                    .c
                    .root_slopes(&sc, root)
                    .iter()
                    .map(|g| g.abs())
                    .collect();
                smear_side(b, &smear, &self.min_widths)
            }
        };
        let w_side = side_of(CL_W);
        let meets = inside || self.region.box_meets_ball(b);
        let (face_lo, face_point_hi) = self.faces(b);
        if inside {
            return Processed {
                enc,
                inside,
                sublevel: false,
                meets_ball: meets,
                face_lo,
                face_point_hi,
                proof: None,
                cex: None,
                candidate: None,
                side: w_side,
                // an excluded leaf counts in the volume bound
                w_form: self.c.w_form(&sc).to_vec(),
            };
        }
        let mut proof = self.c.obligations(&enc);
        // the part of the box the claim asks about: W at least the floor
        // (below it, inside Ω_{c_r}) and at most the level. A box wholly
        // above the level is better left bounding (its bound is w_lo > level),
        // and the floor alone is tried first (it does not bound c)
        let w_lo = enc.iv[CL_W].lo;
        let use_level = level.is_finite() && w_lo < level;
        let use_floor = self.sublevel.is_finite() && w_lo < self.sublevel;
        if proof.is_none() && (use_level || use_floor) {
            let floor = if use_floor {
                self.sublevel
            } else {
                f64::NEG_INFINITY
            };
            let tries = [
                (use_floor && use_level).then_some((floor, f64::INFINITY)),
                Some((floor, if use_level { level } else { f64::INFINITY })),
            ];
            for (f, l) in tries.into_iter().flatten() {
                let mut within = enc;
                if self.c.tighten_to_band(b, &sc, &mut within, f, l) {
                    proof = self.c.obligations(&within).map(|p| ClProof {
                        level: l.is_finite().then_some(l),
                        floor: f.is_finite().then_some(f),
                        ..p
                    });
                }
                if proof.is_some() {
                    break;
                }
            }
        }
        let side = if proof.is_some() {
            w_side
        } else {
            side_of(self.c.blocking_root(&enc))
        };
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
        // only a proved box can become a leaf that the volume bound reads
        let w_form = if proof.is_some() {
            self.c.w_form(&sc).to_vec()
        } else {
            Vec::new()
        };
        Processed {
            enc,
            inside,
            sublevel: false,
            meets_ball: meets,
            face_lo,
            face_point_hi,
            proof,
            cex,
            candidate,
            side,
            w_form,
        }
    }
}

pub(super) fn to_leaf(b: &[Interval], p: &Processed, status: ClLeafStatus) -> ClLeaf {
    ClLeaf {
        lo: b.iter().map(|i| i.lo).collect(),
        hi: b.iter().map(|i| i.hi).collect(),
        w_lo: p.enc.iv[CL_W].lo,
        w_hi: p.enc.iv[CL_W].hi,
        face_lo: p.face_lo,
        // only proved and excluded leaves can count in the volume bound
        w_form: match status {
            ClLeafStatus::Proved(_) | ClLeafStatus::Excluded => p.w_form.clone(),
            ClLeafStatus::Sublevel | ClLeafStatus::Bounding { .. } => Vec::new(),
        },
        status,
    }
}

/// The bound a leaf puts on c: W must exceed c on it (unproved) or on its faces on ∂X.
pub fn leaf_bound(l: &ClLeaf) -> f64 {
    let own = match l.status {
        ClLeafStatus::Bounding { .. } => l.w_lo,
        // proved only where W ≤ L: the level must not exceed L
        ClLeafStatus::Proved(ClProof { level: Some(l), .. }) => l,
        ClLeafStatus::Proved(_) | ClLeafStatus::Excluded | ClLeafStatus::Sublevel => f64::INFINITY,
    };
    let face = l.face_lo.map_or(f64::INFINITY, |f| f.max(l.w_lo));
    let b = own.min(face);
    if b.is_nan() {
        f64::NEG_INFINITY
    } else {
        b
    }
}

/// Volume of a box from its sides' `(lower, upper)` ends.
pub(super) fn volume(sides: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    sides.into_iter().map(|(l, h)| h - l).product()
}

/// The sides of a box given by its corners, for [`volume`].
fn corners<'a>(lo: &'a [f64], hi: &'a [f64]) -> impl Iterator<Item = (f64, f64)> + 'a {
    lo.iter().copied().zip(hi.iter().copied())
}

/// The sides of a box of intervals, for [`volume`].
fn sides(b: &[Interval]) -> impl Iterator<Item = (f64, f64)> + '_ {
    b.iter().map(|i| (i.lo, i.hi))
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

pub(super) fn certify_inner(
    c: &ClosedLoopConditions,
    region: &Region,
    cfg: &RoaConfig,
    progress: Option<&(dyn Fn(usize, usize, f64) + Sync)>,
) -> RoaResult {
    // both orders search with the same bound of W on the ball, found first
    let start = Instant::now();
    // the run's budget stopped a pre-pass (the ball's bound, its fit)
    let stopped_before = || {
        let cause = cfg.budget.stop_cause().expect("stopped");
        let reason = format!("stopped: {cause}, before the search");
        cancelled(
            region,
            Vec::new(),
            Vec::new(),
            Vec::new(),
            f64::INFINITY,
            0,
            &reason,
            start,
        )
    };
    let Some(sublevel) = sublevel_bound(c, region, cfg) else {
        return stopped_before();
    };
    let fitted = if cfg.fit_ball && cfg.exclude_sublevel {
        fit_ball(c, region, cfg, sublevel)
    } else {
        Some(None)
    };
    let Some(fitted) = fitted else {
        return stopped_before();
    };
    let (region, cfg, sublevel, ball_fit) = match fitted {
        Some((fit_region, fit_cfg, fit_sublevel, fit)) => {
            (fit_region, fit_cfg, fit_sublevel, Some(fit))
        }
        None => (region.clone(), cfg.clone(), sublevel, None),
    };
    let worker = Worker::new(c, &region, &cfg, sublevel);
    let mut res = match cfg.order {
        SearchOrder::LowestW => certify_lowest_first(&worker, &cfg, progress, start),
        SearchOrder::LevelByLevel => certify_level_by_level(&worker, &cfg, progress, start),
    };
    res.ball_fit = ball_fit;
    res
}

/// The share of the sampled level estimate that the ball's bound of W may
/// reach before the ball is shrunk, and the share a shrunk ball aims at.
pub const BALL_FIT_TRIGGER: f64 = 0.5;
/// See [`BALL_FIT_TRIGGER`].
pub const BALL_FIT_TARGET: f64 = 0.125;
/// At most this many shrinking steps, and never below the spec's r over this.
const BALL_FIT_STEPS: usize = 8;
const BALL_FIT_FLOOR: f64 = 1000.0;

/// Shrink the ball when the proved bound `c_r⁰` of W on it (`sublevel`)
/// exceeds [`BALL_FIT_TRIGGER`] of the sampled level estimate: `Some(None)`
/// when it fits, `Some(Some(region, cfg, c_r⁰, fit))` with the smaller ball,
/// `None` when the run's budget stopped. Near the origin W is quadratic
/// (its Riccati term), so `c_r ∝ r²` guides each step; every step's bound is
/// proved anew by [`sublevel_bound`].
#[allow(clippy::type_complexity)]
fn fit_ball(
    c: &ClosedLoopConditions,
    region: &Region,
    cfg: &RoaConfig,
    sublevel: f64,
) -> Option<Option<(Region, RoaConfig, f64, BallFit)>> {
    let est = level_estimate(c, region, cfg.seed, sublevel);
    // the spec ball leaves room for a level only below the boundary's W and
    // the failures above its own level (those inside Ω_{c_r⁰} do not count:
    // that ball asks nothing there) ...
    let room = est.boundary.min(est.failing_above);
    // ... and a smaller ball must stay below every failure, those included
    let estimate = est.boundary.min(est.failing);
    // no ball helps where W fails next to the ball
    if est.fails_nearest
        || !(estimate.is_finite() && estimate > 0.0 && sublevel > BALL_FIT_TRIGGER * room)
    {
        return Some(None);
    }
    let (mut fit_region, mut fit_cfg) = (region.clone(), cfg.clone());
    let mut c_r = sublevel;
    for _ in 0..BALL_FIT_STEPS {
        if c_r <= BALL_FIT_TRIGGER * estimate || fit_region.r <= region.r / BALL_FIT_FLOOR {
            break;
        }
        let factor = if c_r.is_finite() && c_r > 0.0 {
            (BALL_FIT_TARGET * estimate / c_r)
                .sqrt()
                .clamp(1.0 / 16.0, 0.5)
        } else {
            0.5
        };
        fit_region.r = (fit_region.r * factor).max(region.r / BALL_FIT_FLOOR);
        fit_cfg.ball_width = cfg.ball_width * fit_region.r / region.r;
        c_r = sublevel_bound(c, &fit_region, &fit_cfg)?;
    }
    let fit = BallFit {
        spec_r: region.r,
        spec_c_r: sublevel,
        level_estimate: estimate,
    };
    Some(Some((fit_region, fit_cfg, c_r, fit)))
}

/// Seeded samples for [`level_estimate`]: points on ∂X and points of X.
const LEVEL_SAMPLES: usize = 4096;

/// An upper estimate of the level W allows: the least W (f64) at seeded
/// samples on ∂X (W > c is needed there) and at samples of X outside B_r
/// (uniform, scaled towards the origin) where W ≤ 0 or no admissible input
/// decreases W, confirmed by interval
/// evaluation at the point ([`ClosedLoopConditions::confirm_at_point`]).
/// Only used to size the ball; nothing is claimed from it.
/// Only samples with `W < cap = min(boundary, c_r⁰/BALL_FIT_TRIGGER)` (the
/// ones that can decide the fit) and those at the finest scale are evaluated
/// with intervals; `sublevel` is `c_r⁰`.
pub fn level_estimate(
    c: &ClosedLoopConditions,
    region: &Region,
    seed: u64,
    sublevel: f64,
) -> LevelEstimate {
    let n = region.x_lb.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xba11);
    let uniform = |rng: &mut ChaCha8Rng| -> Vec<f64> {
        (0..n)
            .map(|i| rng.random_range(region.x_lb[i]..=region.x_ub[i]))
            .collect()
    };
    let mut best = f64::INFINITY;
    for k in 0..LEVEL_SAMPLES {
        let mut x = uniform(&mut rng);
        let d = k % n;
        x[d] = if (k / n).is_multiple_of(2) {
            region.x_lb[d]
        } else {
            region.x_ub[d]
        };
        let w = c.w_tape.eval(&x)[0];
        if w.is_finite() {
            best = best.min(w);
        }
    }
    // uniform in X scaled towards the origin by 2^-k, k = 0..7: the failures
    // that matter for the ball lie near it, a small share of X's volume
    let points: Vec<(usize, Vec<f64>)> = (0..LEVEL_SAMPLES)
        .map(|k| {
            let s = 0.5f64.powi((k % LEVEL_SCALES) as i32);
            (
                k % LEVEL_SCALES,
                uniform(&mut rng).into_iter().map(|v| v * s).collect(),
            )
        })
        .collect();
    let outside: Vec<&(usize, Vec<f64>)> = points
        .iter()
        .filter(|(_, x)| region.point_in_region(x))
        .collect();
    // the finest scale with samples outside B_r
    let finest = outside.iter().map(|(k, _)| *k).max();
    let cap = best.min(sublevel / BALL_FIT_TRIGGER);
    let failing: Vec<(usize, f64)> = outside
        .par_iter()
        .filter_map(|(k, x)| {
            let w = c.w_tape.eval(x)[0];
            if !(w < cap || Some(*k) == finest) {
                return None;
            }
            let (pos, dec, _) = c.confirm_at_point(x);
            (pos || dec).then_some((*k, w))
        })
        .collect();
    // a failure at W ≥ the boundary's W lies above every level that could be certified
    let failing: Vec<(usize, f64)> = failing.into_iter().filter(|&(_, w)| w < best).collect();
    let nearest = failing.iter().any(|&(k, _)| Some(k) == finest);
    let least = |above: f64| {
        failing
            .iter()
            .map(|&(_, w)| w)
            .filter(|&w| w.is_finite() && w > above)
            .fold(f64::INFINITY, f64::min)
    };
    LevelEstimate {
        boundary: best,
        failing: least(f64::NEG_INFINITY),
        failing_above: least(sublevel),
        fails_nearest: nearest,
    }
}

/// What [`level_estimate`] sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LevelEstimate {
    /// The least W at the samples on ∂X.
    pub boundary: f64,
    /// The least W at the failing samples of X below the cap (∞ if none).
    pub failing: f64,
    /// The same over the failing samples with `W > c_r⁰`.
    pub failing_above: f64,
    /// A failing sample with W below `boundary` lies at the finest scale
    /// that has samples outside B_r (W then fails right next to the ball).
    pub fails_nearest: bool,
}

/// The scales `2^-k`, `k < LEVEL_SCALES`, of [`level_estimate`]'s samples of X.
const LEVEL_SCALES: usize = 8;

/// An open box of the lowest-W-first search, ordered by its key (a lower
/// bound of W on it: its parent's), then by its corner (a total order, so
/// the search is deterministic).
struct Open {
    key: f64,
    b: Vec<Interval>,
}

impl Open {
    fn cmp_key(&self, o: &Open) -> std::cmp::Ordering {
        self.key.total_cmp(&o.key).then_with(|| {
            for (x, y) in self.b.iter().zip(&o.b) {
                let c = x.lo.total_cmp(&y.lo).then(x.hi.total_cmp(&y.hi));
                if c.is_ne() {
                    return c;
                }
            }
            std::cmp::Ordering::Equal
        })
    }
}

impl PartialEq for Open {
    fn eq(&self, o: &Self) -> bool {
        self.cmp_key(o).is_eq()
    }
}
impl Eq for Open {}
impl PartialOrd for Open {
    fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for Open {
    /// Reversed, so that `BinaryHeap` pops the lowest key first.
    fn cmp(&self, o: &Self) -> std::cmp::Ordering {
        o.cmp_key(self)
    }
}

/// The search's own time limit is reached when what it has spent plus what
/// enclosing the `open` boxes once more would take (at the rate so far)
/// exceeds the limit less [`VOLUME_RESERVE`]: the final pass and the volume
/// refinement then end near the limit instead of overrunning it (measured
/// before: 2.5× a 60 s limit in 3 states, and a 77 s search that took 222 s).
fn out_of_time(cfg: &RoaConfig, start: Instant, boxes: usize, open: usize) -> bool {
    let Some(limit) = cfg.time_limit else {
        return false;
    };
    let spent = start.elapsed().as_secs_f64();
    let per_box = if boxes > 0 { spent / boxes as f64 } else { 0.0 };
    spent + per_box * open as f64 > (1.0 - VOLUME_RESERVE) * limit.as_secs_f64()
}

/// The share of a search's time limit kept for the final pass over the open
/// boxes and the volume bound ([`certified_volume`]).
pub const VOLUME_RESERVE: f64 = 0.1;

/// What to do with a processed box.
enum Decision {
    Leaf(ClLeafStatus),
    Split,
}

/// The decision on a processed box `b` given the refinement limit (a box
/// whose lower bound of W is at or above it cannot lower the level further)
/// and whether it may still be split. The same rules as the level-by-level
/// search.
fn decide(
    p: &Processed,
    b: &[Interval],
    min_widths: &[f64],
    cfg: &RoaConfig,
    limit: f64,
    may_split: bool,
) -> Decision {
    let widest = b.iter().map(|i| i.hi - i.lo).fold(0.0, f64::max);
    let can_split = may_split && Region::splittable(b, min_widths);
    if p.inside {
        return if p.face_lo.is_some_and(|f| f < limit) && can_split {
            Decision::Split
        } else {
            Decision::Leaf(ClLeafStatus::Excluded)
        };
    }
    if p.sublevel {
        return if p.face_lo.is_some_and(|f| f < limit) && can_split {
            Decision::Split
        } else {
            Decision::Leaf(ClLeafStatus::Sublevel)
        };
    }
    if p.meets_ball && widest > cfg.ball_width && can_split {
        return Decision::Split;
    }
    let w_lo = p.enc.iv[CL_W].lo;
    match p.proof {
        Some(proof) => {
            let face_bound = p.face_lo.map(|f| f.max(w_lo));
            if face_bound.is_some_and(|f| !(f >= limit)) && can_split {
                Decision::Split
            } else {
                Decision::Leaf(ClLeafStatus::Proved(proof))
            }
        }
        None => {
            let high = w_lo >= limit;
            if high || !can_split {
                let reason = if p.cex.is_some() {
                    BoundReason::Counterexample
                } else if high {
                    BoundReason::AboveLevel
                } else if may_split {
                    BoundReason::Unresolved
                } else {
                    BoundReason::Budget
                };
                Decision::Leaf(ClLeafStatus::Bounding { reason })
            } else {
                Decision::Split
            }
        }
    }
}

/// The side a box that [`decide`] splits is bisected on: the widest one
/// while it meets the ball `B_r` (refined for `c_r`), else the side the
/// worker chose for the obligation or the bound of W that keeps it open.
fn split_side(p: &Processed, b: &[Interval], cfg: &RoaConfig) -> usize {
    let for_ball = p.meets_ball
        && !p.inside
        && !p.sublevel
        && b.iter().map(|i| i.hi - i.lo).fold(0.0, f64::max) > cfg.ball_width;
    if for_ball {
        widest_side(b)
    } else {
        p.side
    }
}

/// The lowest-W-first search: the open boxes with the lowest lower bound of
/// W are processed first (a chunk at a time, in parallel, results taken in
/// order), so the level is found where it is decided, and a box whose lower
/// bound of W is at or above the bound the leaves so far put on the level
/// (less `rel_tol`) is not refined: refining it could not raise the level.
/// The level-by-level search refines every box below the optimistic
/// estimate `c_hi` instead, which in 3 and more states costs far more boxes.
fn certify_lowest_first(
    worker: &Worker,
    cfg: &RoaConfig,
    progress: Option<&(dyn Fn(usize, usize, f64) + Sync)>,
    start: Instant,
) -> RoaResult {
    use std::collections::BinaryHeap;
    let region = worker.region;
    let mut leaves: Vec<ClLeaf> = Vec::new();
    let mut cexs: Vec<(ClCounterexample, f64)> = Vec::new();
    let mut cands: Vec<Vec<f64>> = Vec::new();
    let mut c_hi = f64::INFINITY;
    // the least bound a leaf so far puts on the level
    let mut c_leaves = f64::INFINITY;
    let mut boxes = 0usize;
    let mut stop_reason: Option<String> = None;
    let mut open = BinaryHeap::new();
    open.push(Open {
        key: f64::NEG_INFINITY,
        b: region.root_box(),
    });
    let chunk = cfg.chunk.max(1);
    let threshold = |c: f64| c - cfg.rel_tol * c.abs();
    while !open.is_empty() {
        if out_of_time(cfg, start, boxes, open.len()) {
            stop_reason = Some("time limit reached".into());
        }
        if boxes >= cfg.max_boxes {
            stop_reason = Some(format!("box budget of {} reached", cfg.max_boxes));
        }
        if let Some(cause) = cfg.budget.stop_cause() {
            let reason = format!("stopped: {cause}, after {boxes} boxes");
            return cancelled(region, leaves, cexs, cands, c_hi, boxes, &reason, start);
        }
        let last = stop_reason.is_some();
        // the search's own budget: every open box is processed once more and
        // becomes a leaf (proved where it is, else bounding by its lower bound of W)
        let take = if last {
            open.len()
        } else {
            chunk.min(open.len()).min(cfg.max_boxes - boxes)
        };
        let popped: Vec<Open> = (0..take).filter_map(|_| open.pop()).collect();
        // the level will not exceed this (a proof below it records it)
        let level = c_hi.min(c_leaves);
        let done: Option<Vec<Processed>> = popped
            .par_iter()
            .map(|o| (!cfg.budget.is_stopped()).then(|| worker.process(&o.b, o.key, level)))
            .collect();
        let batch: Vec<Vec<Interval>> = popped.into_iter().map(|o| o.b).collect();
        let Some(done) = done else {
            let cause = cfg.budget.stop_cause().expect("stopped");
            let reason = format!("stopped: {cause}, after {boxes} boxes");
            return cancelled(region, leaves, cexs, cands, c_hi, boxes, &reason, start);
        };
        for p in &done {
            c_hi = c_hi.min(p.face_point_hi);
            if let Some((_, w_hi)) = &p.cex {
                c_hi = c_hi.min(*w_hi);
            }
        }
        for (b, mut p) in batch.into_iter().zip(done) {
            let limit = threshold(c_hi.min(c_leaves));
            match decide(&p, &b, &worker.min_widths, cfg, limit, !last) {
                Decision::Split => {
                    let side = split_side(&p, &b, cfg);
                    let key = p.enc.iv[CL_W].lo;
                    let key = if key.is_nan() { f64::NEG_INFINITY } else { key };
                    let (l, r) = bisect_at(&b, side);
                    open.push(Open { key, b: l });
                    open.push(Open { key, b: r });
                }
                Decision::Leaf(status) => {
                    let leaf = to_leaf(&b, &p, status);
                    if let ClLeafStatus::Bounding { .. } = status {
                        cexs.extend(p.cex.take());
                        cands.extend(p.candidate.take());
                    }
                    // only a bound the box keeps whatever the limit (it
                    // cannot be split further, or fails) lowers the limit; a box
                    // left because its bound is already at or above the limit
                    // must not, or each such leaf would drop the limit by
                    // another rel_tol and the level would ratchet down
                    let bound = leaf_bound(&leaf);
                    if !(bound >= limit) {
                        c_leaves = c_leaves.min(bound);
                    }
                    leaves.push(leaf);
                }
            }
        }
        boxes += take;
        if let Some(pr) = progress {
            pr(boxes, open.len(), start.elapsed().as_secs_f64());
        }
        if last {
            break;
        }
    }
    finish(
        worker,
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

/// The level-by-level (breadth-first) search, the baseline of the
/// lowest-W-first one (`RoaConfig::order`).
fn certify_level_by_level(
    worker: &Worker,
    cfg: &RoaConfig,
    progress: Option<&(dyn Fn(usize, usize, f64) + Sync)>,
    start: Instant,
) -> RoaResult {
    let region = worker.region;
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
            if out_of_time(cfg, start, boxes, level.len() - pos + next.len()) {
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
                    .map(|b| {
                        (!cfg.budget.is_stopped())
                            .then(|| worker.process(b, f64::NEG_INFINITY, c_hi))
                    })
                    .collect();
                let Some(done) = done else {
                    let cause = cfg.budget.stop_cause().expect("stopped");
                    let reason = format!("stopped: {cause}, after {boxes} boxes");
                    return cancelled(region, leaves, cexs, cands, c_hi, boxes, &reason, start);
                };
                for (b, p) in rest.iter().zip(&done) {
                    let status = if p.inside {
                        ClLeafStatus::Excluded
                    } else if p.sublevel {
                        ClLeafStatus::Sublevel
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
                .map(|b| {
                    (!cfg.budget.is_stopped()).then(|| worker.process(b, f64::NEG_INFINITY, c_hi))
                })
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
            for (b, mut p) in level[pos..end].iter().zip(done) {
                match decide(&p, b, &worker.min_widths, cfg, threshold(c_hi), true) {
                    Decision::Split => {
                        let (l, r) = bisect_at(b, split_side(&p, b, cfg));
                        next.push(l);
                        next.push(r);
                    }
                    Decision::Leaf(status) => {
                        if let ClLeafStatus::Bounding { .. } = status {
                            cexs.extend(p.cex.take());
                            cands.extend(p.candidate.take());
                        }
                        leaves.push(to_leaf(b, &p, status));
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
        worker,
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
pub(super) fn cancelled(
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
        r: region.r,
        ball_fit: None,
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
            r: f64::NAN,
            ball_fit: None,
        }
    }
}

/// The proved upper bounds of W on the leaves that meet the closed ball B_r.
pub(super) fn ball_w_hi<'a>(
    leaves: &'a [ClLeaf],
    region: &'a Region,
) -> impl Iterator<Item = f64> + 'a {
    leaves
        .iter()
        .filter(|l| region.box_meets_ball(&l.intervals()))
        .map(|l| l.w_hi)
}

#[allow(clippy::too_many_arguments)]
pub(super) fn finish(
    worker: &Worker,
    cfg: &RoaConfig,
    mut leaves: Vec<ClLeaf>,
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
                ClLeafStatus::Proved(ClProof {
                    level: Some(lv), ..
                }) if lv == b => "a box proved decreasing only below a level",
                ClLeafStatus::Proved(_) | ClLeafStatus::Excluded | ClLeafStatus::Sublevel => {
                    "the boundary of X"
                }
            };
        }
    }
    let level = bound.is_finite().then(|| bound.next_down());
    let (c, region) = (worker.c, worker.region);
    // c_r: W over every leaf that meets the closed ball, and at least the
    // bound the sublevel leaves are below
    let c_r = ball_w_hi(&leaves, region)
        .map(|w| if w.is_nan() { f64::INFINITY } else { w })
        .fold(f64::NEG_INFINITY, f64::max)
        .max(worker.sublevel)
        .max(0.0);
    // the certified volume: leaves wholly inside W ≤ c, and the pieces of
    // the proved leaves that straddle the level set where W is proved at
    // most c (the leaf's proof of the decrease holds on every piece, so the
    // pieces are not proved again)
    let certified_fraction = match level {
        Some(cl) => {
            certified_volume(c, &leaves, cl, boxes) / volume(corners(&region.x_lb, &region.x_ub))
        }
        None => 0.0,
    };
    // the forms served the volume bound only: a run keeps several results
    for l in &mut leaves {
        l.w_form = Vec::new();
    }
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
        r: region.r,
        ball_fit: None,
    }
}

/// Centres of limiting unproved leaves handed to the learner per search.
pub const LIMITING_POINTS: usize = 64;

/// Bisections of a proved leaf that straddles `W = c` (for the volume bound)
/// at least; in n states `3n`, so that every side can be halved three times
/// whatever the dimension (on the hcw fixture 4n bisections with one W
/// enclosure per box took 112 s for 2.45 % of X, against 6.4 s for 2.31 %).
pub const VOLUME_REFINE_DEPTH: usize = 8;

/// Search boxes per W enclosure the volume bound may spend at least
/// (measured on the hcw fixture, 199,065 boxes: 2.31 % of X for 6.4 s after
/// a 45 s search at one enclosure per two boxes, 2.40 % for 16 s at one per
/// box; the session-19 refinement, which proved every piece again, 1.62 %
/// within its time cap).
pub const VOLUME_BOXES_PER_EVAL: usize = 2;

/// W enclosures per straddling leaf the volume bound may spend when that is
/// more than the boxes allow, up to [`VOLUME_MAX_STRADDLING_EVALS`]: a search
/// that reaches its level in few boxes leaves large straddling leaves, on
/// which W's enclosures pay most (`run hcw`, seed 4: 18,593 boxes, 2,771
/// straddling leaves; 0.82 % of X with 9,296 enclosures, 1.10 % with 44,015).
/// In 2 states the form restriction after them is already close (the
/// pendulum fixture, 86 straddling leaves: 51.36 % with 488 enclosures,
/// 51.60 % with 1,268, 51.87 % with 5,792). 32 since the second-order
/// forms of session 22, whose searches end in fewer, larger leaves (`run
/// hcw`, seed 4: 15,223 boxes; 1.02 % of X at 16 per straddling leaf, 1.09 %
/// at 32 and at 64; the pendulum fixture: 51.38, 51.50 and 51.62 %).
pub const VOLUME_EVALS_PER_STRADDLING: usize = 32;

/// The most W enclosures [`VOLUME_EVALS_PER_STRADDLING`] may grant (50,000
/// were about 6 s on one core in 4 states). 100,000 since session 24, whose
/// band proofs leave fewer, larger straddling leaves: measured with
/// `koopcert verify`, nothing else running, 50,000 / 100,000 / 200,000 gave
/// 2.46 / 2.50 / 2.52 % on the hcw fixture (search wall 29.0 / 28.6 / 39.3 s)
/// and 0.76 / 0.78 / 0.80 % on a cart-pole model (62.4 / 63.1 / 77.5 s).
pub const VOLUME_MAX_STRADDLING_EVALS: usize = 100_000;

/// The W enclosures the volume bound may spend after a search of `boxes`
/// boxes that left `straddling` proved or excluded leaves across the level:
/// one per [`VOLUME_BOXES_PER_EVAL`] boxes, or
/// [`VOLUME_EVALS_PER_STRADDLING`] per straddling leaf (at most
/// [`VOLUME_MAX_STRADDLING_EVALS`]) when that is more.
pub fn volume_budget(boxes: usize, straddling: usize) -> usize {
    let per_leaf = straddling
        .saturating_mul(VOLUME_EVALS_PER_STRADDLING)
        .min(VOLUME_MAX_STRADDLING_EVALS);
    (boxes / VOLUME_BOXES_PER_EVAL).max(per_leaf)
}

/// The volume of the leaves proved inside `W ≤ level` (proved, excluded or
/// sublevel leaves with `W ≤ level` on the whole box), plus the pieces of the
/// proved or excluded leaves that straddle the level where W is proved at
/// most the level. The leaf's proof of the decrease holds on each of its
/// pieces, so only W is bounded there:
/// - each straddling leaf starts from W's form the search kept
///   ([`ClLeaf::w_form`]; enclosed again when it has none; counted as an
///   enclosure either way), then rounds
///   bisect every straddling piece and enclose W on both halves, while the W
///   enclosures stay within [`volume_budget`] of `boxes` (a round is skipped
///   whole when it would pass it, so the figure does not depend on the
///   machine);
/// - then each piece left is bisected further, bounded by its last affine
///   form of W with the noise symbols restricted to the part
///   ([`noise_range`]: O(n) per part, no enclosure).
///
/// Every bisection takes the side with the largest coefficient in W's form
/// on the piece; `3n` of them in all (at least [`VOLUME_REFINE_DEPTH`]).
/// Every bound is met with the one of the piece it is part of. A lower bound
/// of the volume of the certified part of `Ω_c`, summed in leaf order (the
/// same for any number of threads).
pub fn certified_volume(
    c: &ClosedLoopConditions,
    leaves: &[ClLeaf],
    level: f64,
    boxes: usize,
) -> f64 {
    let mut total = 0.0;
    let mut open: Vec<(Vec<Interval>, Interval, &[f64])> = Vec::new();
    let mut n = 1;
    for l in leaves {
        let certified = matches!(
            l.status,
            ClLeafStatus::Proved(_) | ClLeafStatus::Excluded | ClLeafStatus::Sublevel
        );
        if !certified || !(l.w_lo <= level) {
            continue;
        }
        if l.w_hi <= level {
            total += volume(corners(&l.lo, &l.hi));
        } else if !matches!(l.status, ClLeafStatus::Sublevel) {
            n = l.lo.len();
            let w = Interval {
                lo: l.w_lo,
                hi: l.w_hi,
            };
            open.push((l.intervals(), w, &l.w_form));
        }
    }
    let max_evals = volume_budget(boxes, open.len());
    // W's enclosure and form on a piece (met with the bound it had)
    let enclose = |s: &mut AffineScratch, b: Vec<Interval>, w: Interval| {
        let wp = meet(c.enclose_w_with(&b, s), w);
        let form = c
            .w_affine
            .root_quadratic_form(s, 0)
            .unwrap_or_else(|| c.w_affine.root_form(s, 0))
            .to_vec();
        (b, wp, form)
    };
    // the straddling leaves count as enclosed, whether their form was kept
    // or not, so the rounds (and the figure) are those of enclosing them all
    let mut evals = open.len();
    if evals > max_evals {
        return total;
    }
    let mut pieces: Vec<WPiece> = open
        .into_par_iter()
        .map_init(AffineScratch::default, |s, (b, w, form)| {
            if form.len() == n + 2 || form.len() == crate::quadratic::width(n) {
                (b, w, form.to_vec())
            } else {
                enclose(s, b, w)
            }
        })
        .collect();
    let mut depth = VOLUME_REFINE_DEPTH.max(3 * n);
    let inside = |w: Interval| w.hi <= level;
    let straddles = |w: Interval| !(w.hi <= level) && w.lo <= level;
    loop {
        // classify (the leaves' own enclosures may already decide)
        let mut next = Vec::with_capacity(pieces.len());
        for (b, w, form) in pieces {
            if inside(w) {
                total += volume(sides(&b));
            } else if straddles(w) {
                next.push((b, w, form));
            }
        }
        pieces = next;
        if pieces.is_empty() || depth == 0 || evals + 2 * pieces.len() > max_evals {
            break;
        }
        evals += 2 * pieces.len();
        depth -= 1;
        let halves: Vec<Vec<WPiece>> = pieces
            .par_iter()
            .map_init(AffineScratch::default, |s, (b, w, form)| {
                let Some(side) = steepest_side(form, n) else {
                    return Vec::new();
                };
                let (l, r) = bisect_at(b, side);
                vec![enclose(s, l, *w), enclose(s, r, *w)]
            })
            .collect();
        pieces = halves.into_iter().flatten().collect();
    }
    let rest: Vec<f64> = pieces
        .par_iter()
        .map(|(b, w, form)| volume_below_level(form, b, *w, depth, level))
        .collect();
    total + rest.iter().sum::<f64>()
}

/// A part of a proved leaf in the volume bound: the box, W's enclosure on
/// it, and W's affine form there.
type WPiece = (Vec<Interval>, Interval, Vec<f64>);

/// The side with the largest coefficient in W's affine `form` on a piece
/// (every noise symbol spans `[−1, 1]` on the box it was computed on, so
/// that side spans most of the form's width); `None` when every coefficient
/// is 0 or NaN.
fn steepest_side(form: &[f64], n: usize) -> Option<usize> {
    let mut side = None;
    let mut most = 0.0;
    for (i, g) in form[1..=n].iter().enumerate() {
        if g.abs() > most {
            (side, most) = (Some(i), g.abs());
        }
    }
    side
}

/// The volume of the parts of `piece` where W is proved at most `level`,
/// from W's affine `form` on `piece` (met with `w`): bisections of the
/// noise symbols' ranges (exact halvings of `[−1, 1]`, the piece's
/// parts as the form sees them), up to `depth` deep.
fn volume_below_level(
    form: &[f64],
    piece: &[Interval],
    w: Interval,
    depth: usize,
    level: f64,
) -> f64 {
    let n = piece.len();
    let mut t: Vec<(f64, f64)> = piece.iter().map(|&p| noise_range(p, p)).collect();
    let root = volume(t.iter().copied());
    if !(root > 0.0) {
        return 0.0;
    }
    let parts = noise_volume_below(form, &mut t, w, depth, level);
    debug_assert_eq!(t.len(), n);
    volume(sides(piece)) * (parts / root).min(1.0)
}

/// The volume, in noise-symbol units, of the parts of the ranges `t` (one
/// per state, restored on return) where `form` is at most `level`.
fn noise_volume_below(
    form: &[f64],
    t: &mut [(f64, f64)],
    w: Interval,
    depth: usize,
    level: f64,
) -> f64 {
    let (own, side) = on_parts(form, t);
    let bound = meet(own, w);
    if bound.hi <= level {
        return volume(t.iter().copied());
    }
    let Some(side) = side else {
        return 0.0;
    };
    if !(bound.lo <= level) || depth == 0 {
        return 0.0;
    }
    let (a, b) = t[side];
    let mid = 0.5 * a + 0.5 * b;
    t[side] = (a, mid);
    let left = noise_volume_below(form, t, bound, depth - 1, level);
    t[side] = (mid, b);
    let right = noise_volume_below(form, t, bound, depth - 1, level);
    t[side] = (a, b);
    left + right
}

/// An outward-rounded enclosure of W over the part of a box whose noise
/// symbols range over `t` (one `(lo, hi)` within `[−1, 1]` per state, from
/// [`crate::affine::noise_range`]), from W's form on the box, first-order
/// (`[c, g, e]`) or second-order ([`crate::quadratic`] layout, as
/// [`ClosedLoopConditions::w_form`] gives it).
pub fn form_range_on_parts(form: &[f64], t: &[(f64, f64)]) -> Interval {
    on_parts(form, t).0
}

/// [`form_range_on_parts`] and the side along which the form varies most.
fn on_parts(form: &[f64], t: &[(f64, f64)]) -> (Interval, Option<usize>) {
    if form.len() == t.len() + 2 {
        linear_on_parts(form, t)
    } else {
        quadratic_on_parts(form, t)
    }
}

/// The range of a first-order form `[c, g, e]` over the noise ranges `t`
/// (outward rounded) and the side along which it varies most.
fn linear_on_parts(form: &[f64], t: &[(f64, f64)]) -> (Interval, Option<usize>) {
    let n = t.len();
    let (mut lo, mut hi) = (form[0], form[0]);
    let (mut side, mut most) = (None, 0.0);
    for (i, &(a, b)) in t.iter().enumerate() {
        let g = form[1 + i];
        if g == 0.0 {
            continue;
        }
        let (x, y) = if g > 0.0 { (a, b) } else { (b, a) };
        lo = (lo + (g * x).next_down()).next_down();
        hi = (hi + (g * y).next_up()).next_up();
        let spread = g.abs() * (b - a);
        if spread > most {
            (side, most) = (Some(i), spread);
        }
    }
    let e = form[n + 1];
    let own = Interval {
        lo: (lo - e).next_down(),
        hi: (hi + e).next_up(),
    };
    (own, side)
}

/// The range of a second-order form ([`crate::quadratic`] layout) over the
/// noise ranges `t`, term by term (`g_i ε_i` over its range, each
/// `q_ii ε_i²` over the square of its range, so the bound shrinks
/// quadratically on small parts, each `q_ij ε_iε_j` over the product of two
/// ranges), in f64 with an a-priori bound of the rounding: at most three
/// roundings per term and one per sum, each within `u` of the magnitudes
/// summed, taken with a margin of 2, plus a subnormal per product for
/// underflow. Also the side along which it varies most (its range's width
/// times a bound of the form's slope along it).
fn quadratic_on_parts(form: &[f64], t: &[(f64, f64)]) -> (Interval, Option<usize>) {
    let n = t.len();
    let e = form.len() - 1;
    let (mut lo, mut hi) = (form[0], form[0]);
    let mut mag = form[0].abs();
    let mut terms = 1usize;
    let mut add = |l: f64, h: f64| {
        lo += l;
        hi += h;
        mag += l.abs().max(h.abs());
        terms += 1;
    };
    let mut k = n + 1;
    for i in 0..n {
        let (a, b) = t[i];
        let g = form[1 + i];
        let (x, y) = (g * a, g * b);
        add(x.min(y), x.max(y));
        for (j, &(c, d)) in t.iter().enumerate().skip(i) {
            let q = form[k];
            k += 1;
            if q == 0.0 {
                continue;
            }
            let (l, h) = if i == j {
                // the square of [a, b]
                let (s_lo, s_hi) = if a >= 0.0 {
                    (a * a, b * b)
                } else if b <= 0.0 {
                    (b * b, a * a)
                } else {
                    (0.0, (a * a).max(b * b))
                };
                (s_lo, s_hi)
            } else {
                let p = [a * c, a * d, b * c, b * d];
                (
                    p.iter().copied().fold(f64::INFINITY, f64::min),
                    p.iter().copied().fold(f64::NEG_INFINITY, f64::max),
                )
            };
            let (x, y) = (q * l, q * h);
            add(x.min(y), x.max(y));
        }
    }
    let err =
        form[e] + mag * (2.4e-16 * (terms as f64 + 4.0)) + f64::from_bits(1) * (4 * terms) as f64;
    let own = if lo.is_finite() && hi.is_finite() && err.is_finite() {
        Interval {
            lo: (lo - err).next_down().next_down(),
            hi: (hi + err).next_up().next_up(),
        }
    } else {
        Interval::ENTIRE
    };
    // the slope bound along side i: |g_i| + Σ_j |q_ij|·max|ε_j| (twice for
    // j = i), summed without a buffer
    let width_of = |i: usize| t[i].1 - t[i].0;
    let reach = |j: usize| t[j].0.abs().max(t[j].1.abs());
    let (mut side, mut most) = (None, 0.0);
    for i in 0..n {
        let mut slope = form[1 + i].abs();
        let mut k = n + 1;
        for r in 0..n {
            for c in r..n {
                if r == i || c == i {
                    let other = if r == i { c } else { r };
                    let factor = if r == c { 2.0 } else { 1.0 };
                    slope += factor * form[k].abs() * reach(other);
                }
                k += 1;
            }
        }
        let spread = slope * width_of(i);
        if spread > most {
            (side, most) = (Some(i), spread);
        }
    }
    (own, side)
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

/// The bound below which a box needs no proof (`RoaConfig::exclude_sublevel`):
/// an upper bound of W over the closed ball `B_r`, by branch and bound on
/// the maximum. Boxes meeting the ball are bisected from X on their widest
/// side (as the search refines the ball) in order of their upper bound of
/// W, highest first, until the highest is no wider than `ball_width`: its
/// bound then bounds W on every box left, so on the ball. A lower bound of
/// the certificate's `c_r`, which also covers the search's own leaves on the
/// ball. `−∞` when the exclusion is off; `None` when the run's budget stopped.
pub(super) fn sublevel_bound(
    c: &ClosedLoopConditions,
    region: &Region,
    cfg: &RoaConfig,
) -> Option<f64> {
    use std::collections::BinaryHeap;
    if !cfg.exclude_sublevel {
        return Some(f64::NEG_INFINITY);
    }
    let enclosed = |b: Vec<Interval>| {
        let w = c.enclose_w(&b).hi;
        // an Open keyed by −W_hi pops the highest bound first
        Open {
            key: if w.is_nan() { f64::NEG_INFINITY } else { -w },
            b,
        }
    };
    let min_widths = region.min_widths(cfg.min_width);
    let mut open = BinaryHeap::new();
    open.push(enclosed(region.root_box()));
    while let Some(top) = open.pop() {
        if cfg.budget.is_stopped() {
            return None;
        }
        let widest = top.b.iter().map(|i| i.hi - i.lo).fold(0.0, f64::max);
        if widest <= cfg.ball_width || !Region::splittable(&top.b, &min_widths) {
            return Some(-top.key);
        }
        let (l, h) = bisect_at(&top.b, widest_side(&top.b));
        for child in [l, h] {
            if region.box_meets_ball(&child) {
                open.push(enclosed(child));
            }
        }
    }
    // X does not meet the ball: nothing to exclude
    Some(f64::NEG_INFINITY)
}
