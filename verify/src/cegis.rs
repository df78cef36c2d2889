//! The counterexample-guided loop: train → prove → add counterexamples (with
//! seeded jitter) to the training set → continue training → … until proved
//! or the budget ends.
//!
//! The learner and the prover are parameters (a trait and a closure), so this
//! crate needs no learner; the CLI plugs in `frontend`'s trainer.
//!
//! The run's shared [`Budget`] (`CegisConfig::budget`: a time limit, Ctrl-C)
//! is checked after every step — training, the lifted-model proof, the
//! closed-loop search — and the learner and the searches check the same
//! handle inside their loops. Once it stops, the steps left in the round are
//! not run (their results are `unknown`, saying why), the loop ends with the
//! best model so far, and the outcome's `stopped` says where it was.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::budget::{Budget, StopCause};
use symbolic::model::Model;

use crate::conditions::Region;
use crate::prover::{ProofResult, Verdict};

/// What the loop needs from a learner.
pub trait Learner {
    /// Train for `epochs` more epochs; returns the last epoch's losses by name.
    fn train(&mut self, epochs: usize) -> Result<BTreeMap<String, f64>, String>;
    /// Add points of x-space to the Lyapunov training set.
    fn add_points(&mut self, points: &[Vec<f64>]);
    /// The current model.
    fn model(&self) -> Model;
    /// Closed-loop counterexamples of the plant: a learner that knows the
    /// plant can run it from these states under the current controller and
    /// add the trajectories to its data (default: nothing).
    fn add_closed_loop_starts(&mut self, _starts: &[Vec<f64>]) {}
}

/// Budgets and settings of the loop.
#[derive(Clone, Debug, PartialEq)]
pub struct CegisConfig {
    /// Maximum rounds (a round = one proof attempt).
    pub max_rounds: usize,
    /// Epochs before the first proof attempt.
    pub epochs_first: usize,
    /// Epochs after each failed attempt.
    pub epochs_per_round: usize,
    /// Jittered copies per counterexample.
    pub jitter_copies: usize,
    /// Jitter half-width as a fraction of each side of X.
    pub jitter_scale: f64,
    /// At most this many counterexamples are used per round.
    pub max_points_per_round: usize,
    /// Wall-clock budget of the whole loop.
    pub time_limit: Option<Duration>,
    /// Seed of the jitter.
    pub seed: u64,
    /// The run's shared budget (time limit, Ctrl-C). The learner and the
    /// prover closures should check the same handle to stop promptly.
    pub budget: Budget,
    /// Closed-loop loop: rounds in a row without ROA growth (see
    /// `roa_min_growth`) after which it stops, counted once a level is
    /// certified ([`ROA_PATIENCE`] by default).
    pub roa_patience: usize,
    /// Closed-loop loop: a round grows the certified ROA when it exceeds the
    /// best so far by more than this fraction of it ([`ROA_MIN_GROWTH`] by
    /// default).
    pub roa_min_growth: f64,
    /// Closed-loop loop: no round starts once the work counted on `budget`
    /// so far plus the most one round added would pass this; the best round
    /// so far is shipped. The work is what the closures count
    /// ([`Budget::add_work`]; `koopcert run` counts every closed-loop search's
    /// boxes), so the rule gives the same rounds on any machine. `None`: no
    /// such budget (the default here; `koopcert run` sets `--cegis-boxes`).
    pub round_budget: Option<u64>,
}

impl Default for CegisConfig {
    fn default() -> Self {
        CegisConfig {
            max_rounds: 10,
            epochs_first: 200,
            epochs_per_round: 50,
            jitter_copies: 8,
            jitter_scale: 0.02,
            max_points_per_round: 256,
            time_limit: Some(Duration::from_secs(1800)),
            seed: 0,
            budget: Budget::unlimited(),
            roa_patience: ROA_PATIENCE,
            roa_min_growth: ROA_MIN_GROWTH,
            round_budget: None,
        }
    }
}

/// One line of progress.
#[derive(Clone, Debug, PartialEq)]
pub struct RoundReport {
    /// Round number (0-based).
    pub round: usize,
    /// Losses after the training that preceded this round's proof attempt.
    pub losses: BTreeMap<String, f64>,
    /// `proved`, `counterexample` or `unknown`.
    pub verdict: crate::prover::VerdictKind,
    /// Boxes processed by the prover.
    pub boxes: usize,
    /// Leaves of the proof tree.
    pub leaves: usize,
    /// Re-checked counterexamples.
    pub counterexamples: usize,
    /// Where they lie: near the ball (‖x‖ ≤ 2r), near ∂X, inside
    /// ([`symbolic::model::place`]).
    pub places: [usize; 3],
    /// Points handed to the learner after this round (with jitter).
    pub points_added: usize,
    /// Seconds since the loop started.
    pub seconds: f64,
}

/// ` (a near the ball, b near the boundary of X, c inside)` after a
/// count of counterexamples, or nothing when there are none.
fn where_they_lie(count: usize, [ball, edge, inside]: [usize; 3]) -> String {
    if count == 0 {
        return String::new();
    }
    format!(" ({ball} near the ball, {edge} near the boundary of X, {inside} inside)")
}

/// [`RoundReport::places`] of a proof's counterexamples.
fn lifted_places(proof: &ProofResult, region: &Region) -> [usize; 3] {
    match &proof.verdict {
        Verdict::Counterexample(c) => symbolic::model::places(
            c.iter().map(|c| c.x.as_slice()),
            &region.x_lb,
            &region.x_ub,
            region.r,
        ),
        _ => [0; 3],
    }
}

impl RoundReport {
    /// The one-line summary printed per round.
    pub fn line(&self) -> String {
        let losses: Vec<String> = self
            .losses
            .iter()
            .map(|(k, v)| format!("{k}={v:.3e}"))
            .collect();
        format!(
            "round {:>2}  {}  verdict={} boxes={} leaves={} counterexamples={}{} added={}  t={:.1}s",
            self.round,
            losses.join(" "),
            self.verdict,
            self.boxes,
            self.leaves,
            self.counterexamples,
            where_they_lie(self.counterexamples, self.places),
            self.points_added,
            self.seconds
        )
    }
}

/// The loop's result.
#[derive(Debug)]
pub struct CegisOutcome {
    /// The last model.
    pub model: Model,
    /// The last proof attempt (on `model`).
    pub proof: ProofResult,
    /// One report per round.
    pub rounds: Vec<RoundReport>,
    /// Where the run's budget stopped the loop, if it did.
    pub stopped: Option<Stop>,
}

/// Where the run's budget (time limit, Ctrl-C) stopped a loop.
#[derive(Clone, Debug, PartialEq)]
pub struct Stop {
    /// Why.
    pub cause: StopCause,
    /// The round in progress (0-based).
    pub round: usize,
    /// The step in progress when the stop was seen: `the first training
    /// (epoch 37 of 900)`, `training (epoch 12 of 100)`, `the lifted-model
    /// proof`, `the closed-loop search`.
    pub step: String,
    /// Rounds whose searches all finished before the stop.
    pub rounds_finished: usize,
}

impl Stop {
    /// `time limit of 90s reached during round 2: the closed-loop search`.
    pub fn describe(&self) -> String {
        format!("{} during round {}: {}", self.cause, self.round, self.step)
    }
}

/// The training step of a round in words, with the epochs it ran when the
/// learner reports them (`epochs` in its losses).
fn training_step(round: usize, losses: &BTreeMap<String, f64>, budget: usize) -> String {
    let what = if round == 0 {
        "the first training"
    } else {
        "training"
    };
    match losses.get("epochs") {
        Some(e) => format!("{what} (epoch {} of {budget})", *e as usize),
        None => what.to_string(),
    }
}

/// Record a stop of the budget (once) as happening during `step`.
fn note_stop(
    budget: &Budget,
    stop: &mut Option<Stop>,
    round: usize,
    rounds_finished: usize,
    step: impl FnOnce() -> String,
) -> bool {
    if stop.is_none() {
        if let Some(cause) = budget.stop_cause() {
            *stop = Some(Stop {
                cause,
                round,
                step: step(),
                rounds_finished,
            });
            return true;
        }
    }
    false
}

/// The lifted-model proof of a round under the budget: not run once the
/// budget has stopped; an `unknown` verdict of a proof the stop cut short
/// says where.
fn budgeted_proof(
    prove: &mut impl FnMut(&Model) -> ProofResult,
    model: &Model,
    region: &Region,
    budget: &Budget,
    stop: &mut Option<Stop>,
    round: usize,
) -> ProofResult {
    if let Some(s) = stop {
        return ProofResult::not_run(
            region,
            format!("{}; the lifted-model proof was not run", s.describe()),
        );
    }
    let mut proof = prove(model);
    if note_stop(budget, stop, round, round, || {
        "the lifted-model proof".into()
    }) {
        if let Verdict::Unknown(r) = &proof.verdict {
            proof.verdict = Verdict::Unknown(format!("round {round}, the lifted-model proof: {r}"));
        }
    }
    proof
}

/// The points plus `copies` jittered copies of each, uniformly within
/// `± scale·(x_ub − x_lb)`, clamped to X; only points in R are kept. Seeded.
pub fn jitter(
    points: &[Vec<f64>],
    copies: usize,
    scale: f64,
    region: &Region,
    rng: &mut ChaCha8Rng,
) -> Vec<Vec<f64>> {
    let mut out = Vec::with_capacity(points.len() * (copies + 1));
    for p in points {
        if region.point_in_region(p) {
            out.push(p.clone());
        }
        for _ in 0..copies {
            let q: Vec<f64> = p
                .iter()
                .enumerate()
                .map(|(i, &v)| {
                    let w = scale * (region.x_ub[i] - region.x_lb[i]);
                    let d: f64 = rng.random_range(-1.0..=1.0);
                    (v + d * w).clamp(region.x_lb[i], region.x_ub[i])
                })
                .collect();
            if region.point_in_region(&q) {
                out.push(q);
            }
        }
    }
    out
}

/// Run the loop. `prove` runs one proof attempt on a model; `on_round` gets one report per round.
pub fn run<L: Learner>(
    learner: &mut L,
    mut prove: impl FnMut(&Model) -> ProofResult,
    cfg: &CegisConfig,
    mut on_round: impl FnMut(&RoundReport),
) -> Result<CegisOutcome, String> {
    let start = Instant::now();
    let budget = &cfg.budget;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut stop: Option<Stop> = None;
    let mut losses = learner.train(cfg.epochs_first)?;
    let mut rounds = Vec::new();
    let mut round = 0;
    let mut epochs = cfg.epochs_first;
    loop {
        note_stop(budget, &mut stop, round, round, || {
            training_step(round, &losses, epochs)
        });
        let model = learner.model();
        let region = Region::from_model(&model);
        let proof = budgeted_proof(&mut prove, &model, &region, budget, &mut stop, round);
        let n_cex = match &proof.verdict {
            Verdict::Counterexample(c) => c.len(),
            _ => 0,
        };
        let done = matches!(proof.verdict, Verdict::Proved)
            || stop.is_some()
            || round + 1 >= cfg.max_rounds
            || cfg.time_limit.is_some_and(|t| start.elapsed() > t);
        let points = if done {
            Vec::new()
        } else {
            // failures first, then the thinnest-margin points of unresolved boxes
            let take: Vec<Vec<f64>> = proof
                .candidates
                .iter()
                .chain(&proof.weak_points)
                .take(cfg.max_points_per_round)
                .cloned()
                .collect();
            jitter(
                &take,
                cfg.jitter_copies,
                cfg.jitter_scale,
                &region,
                &mut rng,
            )
        };
        let report = RoundReport {
            round,
            losses: losses.clone(),
            verdict: proof.verdict.kind(),
            boxes: proof.boxes,
            leaves: proof.leaves.len(),
            counterexamples: n_cex,
            places: lifted_places(&proof, &region),
            points_added: points.len(),
            seconds: start.elapsed().as_secs_f64(),
        };
        on_round(&report);
        rounds.push(report);
        if done {
            return Ok(CegisOutcome {
                model,
                proof,
                rounds,
                stopped: stop,
            });
        }
        if !points.is_empty() {
            learner.add_points(&points);
        }
        epochs = cfg.epochs_per_round;
        losses = learner.train(epochs)?;
        round += 1;
    }
}

/// One round of the closed-loop loop.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosedLoopRound {
    /// The lifted-model part of the round.
    pub lifted: RoundReport,
    /// The closed-loop verdict.
    pub verdict: crate::prover::VerdictKind,
    /// The certified level, if any.
    pub c: Option<f64>,
    /// Certified ROA, % of X.
    pub roa_percent: f64,
    /// Closed-loop counterexamples.
    pub counterexamples: usize,
    /// Where they lie: near the ball (‖x‖ ≤ 2r), near ∂X, inside
    /// ([`symbolic::model::place`]).
    pub places: [usize; 3],
}

impl ClosedLoopRound {
    /// The one-line summary printed per round.
    pub fn line(&self) -> String {
        format!(
            "{}  | closed loop: {} c={} ROA={:.2}% cex={}{}",
            self.lifted.line(),
            self.verdict,
            self.c.map_or("-".into(), |c| format!("{c:.3e}")),
            self.roa_percent,
            self.counterexamples,
            where_they_lie(self.counterexamples, self.places)
        )
    }
}

/// The closed-loop loop's result: the round with the largest certified ROA.
#[derive(Debug)]
pub struct ClosedLoopOutcome {
    /// The best model.
    pub model: Model,
    /// Its lifted-model proof attempt.
    pub proof: ProofResult,
    /// Its closed-loop search.
    pub roa: crate::closed_loop::RoaResult,
    /// Round index of the best model.
    pub best_round: usize,
    /// One report per round.
    pub rounds: Vec<ClosedLoopRound>,
    /// Where the run's budget stopped the loop, if it did.
    pub stopped: Option<Stop>,
    /// The most work one round added, when [`CegisConfig::round_budget`]
    /// kept the next round from starting (and nothing else ended the loop).
    pub round_budget_ended: Option<u64>,
    /// Why the loop ended after its last round.
    pub ended: LoopEnd,
}

/// Why the closed-loop CEGIS loop ended after its last round (the first of
/// these that held, in this order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LoopEnd {
    /// The round's level was set by W on ∂X: this W's level set reaches the
    /// edge of X, which the stopping rule takes as nothing left to grow
    /// (measured on a 4-state plant, session 27: one more round certified
    /// 2.17 % against 2.18 %).
    LevelAtBoundary,
    /// The run's budget stopped it ([`ClosedLoopOutcome::stopped`]).
    Stopped,
    /// [`CegisConfig::roa_patience`] rounds in a row did not grow the
    /// certified ROA by more than [`CegisConfig::roa_min_growth`].
    NoGrowth,
    /// [`CegisConfig::max_rounds`] rounds ran.
    MaxRounds,
    /// [`CegisConfig::time_limit`] passed.
    TimeLimit,
    /// The next round would pass [`CegisConfig::round_budget`]
    /// ([`ClosedLoopOutcome::round_budget_ended`]).
    RoundBudget,
}

impl LoopEnd {
    /// The reason in words, for the run's output.
    pub fn describe(self) -> &'static str {
        match self {
            LoopEnd::LevelAtBoundary => {
                "its certified level is set by W on the boundary of X (this W's level set reaches the edge of X; the stopping rule takes that as nothing left for another round to grow)"
            }
            LoopEnd::Stopped => "the run's budget stopped it",
            LoopEnd::NoGrowth => "its certified ROA did not grow by more than the stopping rule's threshold",
            LoopEnd::MaxRounds => "the round limit (`--max-rounds`)",
            LoopEnd::TimeLimit => "the loop's time limit",
            LoopEnd::RoundBudget => {
                "another round would take the closed-loop searches past their box budget (`--cegis-boxes`)"
            }
        }
    }
}

/// Default of [`CegisConfig::roa_patience`]: the closed-loop loop stops at
/// the first round (after a level is certified) whose certified ROA did not
/// grow by more than [`ROA_MIN_GROWTH`] of the best so far.
///
/// The stopping rule, stated once (printed by `koopcert run`, explained in
/// `docs/closed-loop.md`): a round costs a retraining and both searches, and
/// what it can change is the certificate's level; when a round's
/// counterexamples (plant runs, CLF points) did not move the certified ROA
/// beyond the growth threshold, the next round starts from the same
/// situation with more of the same data, so one stale round ends the loop
/// and the best round is shipped. Measured on the built-in defaults
/// (docs/closed-loop.md): pendulum seed 1 stops after round 1 with its best
/// round 0 (79.85 %), Van der Pol seed 2 after round 4 with its best round
/// 3 (18.22 %) — the same certificates as a patience of 2, one round sooner.
pub const ROA_PATIENCE: usize = 1;

/// Default of [`CegisConfig::roa_min_growth`]: growth of the certified ROA
/// below 1 % of its value is noise of the search (the box grid), not
/// progress.
pub const ROA_MIN_GROWTH: f64 = 0.01;

/// The counterexample-guided loop with the plant in it: each round proves the
/// lifted model (a reported step) and searches the closed-loop certificate;
/// lifted candidates and closed-loop failures (jittered) go to the CLF loss,
/// closed-loop counterexamples to the learner's plant runs. Stops when the
/// certified ROA has not grown (by more than `cfg.roa_min_growth` of the
/// best) for `cfg.roa_patience` rounds (counted once a level is certified),
/// when it is certified up to the boundary of X, or when the budget ends;
/// returns the round with the largest certified ROA (the first round while
/// none is certified). When the run's budget stops mid-round, the round's
/// remaining searches are not run and that round counts like any other: with
/// nothing certified before, the model so far (after the epochs that ran) is
/// shipped.
pub fn run_closed_loop<L: Learner>(
    learner: &mut L,
    mut prove: impl FnMut(&Model) -> ProofResult,
    mut certify: impl FnMut(&Model) -> crate::closed_loop::RoaResult,
    cfg: &CegisConfig,
    mut on_round: impl FnMut(&ClosedLoopRound),
) -> Result<ClosedLoopOutcome, String> {
    let start = Instant::now();
    let budget = &cfg.budget;
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut stop: Option<Stop> = None;
    let mut losses = learner.train(cfg.epochs_first)?;
    let mut epochs = cfg.epochs_first;
    let mut rounds = Vec::new();
    let mut best: Option<(
        f64,
        Model,
        ProofResult,
        crate::closed_loop::RoaResult,
        usize,
    )> = None;
    let mut stale = 0;
    let mut round = 0;
    // the work of a round: from the end of the one before
    let mut work_before = budget.work();
    let mut most_work = 0;
    loop {
        note_stop(budget, &mut stop, round, round, || {
            training_step(round, &losses, epochs)
        });
        let model = learner.model();
        let region = Region::from_model(&model);
        let proof = budgeted_proof(&mut prove, &model, &region, budget, &mut stop, round);
        let roa = match &stop {
            Some(s) => crate::closed_loop::RoaResult::not_run(format!(
                "{}; the closed-loop search was not run",
                s.describe()
            )),
            None => {
                let mut roa = certify(&model);
                if note_stop(budget, &mut stop, round, round, || {
                    "the closed-loop search".into()
                }) {
                    if let crate::closed_loop::RoaVerdict::Unknown(r) = &roa.verdict {
                        roa.verdict = crate::closed_loop::RoaVerdict::Unknown(format!(
                            "round {round}, the closed-loop search: {r}"
                        ));
                    }
                }
                roa
            }
        };
        let score = if roa.verdict == crate::closed_loop::RoaVerdict::Proved {
            roa.certified_fraction
        } else {
            -1.0
        };
        let improved = match &best {
            None => true,
            Some((b, ..)) => score > *b + cfg.roa_min_growth * b.abs().max(1e-3),
        };
        let complete = roa.verdict == crate::closed_loop::RoaVerdict::Proved
            && roa.limited_by == "the boundary of X";
        // patience counts only once something is certified: before that,
        // every round until the budget is a chance to get a first level
        let certified_before = best.as_ref().is_some_and(|(b, ..)| *b >= 0.0);
        if improved {
            stale = 0;
        } else if certified_before {
            stale += 1;
        }
        let work = budget.work();
        most_work = most_work.max(work - work_before);
        work_before = work;
        let mut ended = if complete {
            Some(LoopEnd::LevelAtBoundary)
        } else if stop.is_some() {
            Some(LoopEnd::Stopped)
        } else if stale >= cfg.roa_patience.max(1) {
            Some(LoopEnd::NoGrowth)
        } else if round + 1 >= cfg.max_rounds {
            Some(LoopEnd::MaxRounds)
        } else if cfg.time_limit.is_some_and(|t| start.elapsed() > t) {
            Some(LoopEnd::TimeLimit)
        } else {
            None
        };
        let mut round_budget_ended = None;
        if ended.is_none()
            && cfg
                .round_budget
                .is_some_and(|b| work.saturating_add(most_work) > b)
        {
            ended = Some(LoopEnd::RoundBudget);
            round_budget_ended = Some(most_work);
        }
        let done = ended.is_some();
        let (points, starts) = if done {
            (Vec::new(), Vec::new())
        } else {
            let take: Vec<Vec<f64>> = roa
                .candidates
                .iter()
                .chain(&proof.candidates)
                .chain(&proof.weak_points)
                .take(cfg.max_points_per_round)
                .cloned()
                .collect();
            let starts: Vec<Vec<f64>> = roa
                .counterexamples
                .iter()
                .map(|c| c.x.clone())
                .chain(roa.candidates.iter().cloned())
                .take(64)
                .collect();
            (
                jitter(
                    &take,
                    cfg.jitter_copies,
                    cfg.jitter_scale,
                    &region,
                    &mut rng,
                ),
                starts,
            )
        };
        let n_cex = match &proof.verdict {
            Verdict::Counterexample(c) => c.len(),
            _ => 0,
        };
        let report = ClosedLoopRound {
            lifted: RoundReport {
                round,
                losses: losses.clone(),
                verdict: proof.verdict.kind(),
                boxes: proof.boxes,
                leaves: proof.leaves.len(),
                counterexamples: n_cex,
                places: lifted_places(&proof, &region),
                points_added: points.len(),
                seconds: start.elapsed().as_secs_f64(),
            },
            verdict: (&roa.verdict).into(),
            c: roa.c,
            roa_percent: 100.0 * roa.certified_fraction.max(0.0),
            counterexamples: roa.counterexamples.len(),
            places: symbolic::model::places(
                roa.counterexamples.iter().map(|c| c.x.as_slice()),
                &region.x_lb,
                &region.x_ub,
                region.r,
            ),
        };
        on_round(&report);
        rounds.push(report);
        // the largest certified ROA is shipped even when its growth was
        // below the threshold that counts as progress for the stopping rule
        if best.as_ref().is_none_or(|(b, ..)| score > *b) {
            best = Some((score, model, proof, roa, round));
        }
        if let Some(ended) = ended {
            let (_, model, proof, roa, best_round) = best.expect("at least one round");
            return Ok(ClosedLoopOutcome {
                model,
                proof,
                roa,
                best_round,
                rounds,
                stopped: stop,
                round_budget_ended,
                ended,
            });
        }
        if !points.is_empty() {
            learner.add_points(&points);
        }
        if !starts.is_empty() {
            learner.add_closed_loop_starts(&starts);
        }
        epochs = cfg.epochs_per_round;
        losses = learner.train(epochs)?;
        round += 1;
    }
}
