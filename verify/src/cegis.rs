//! The counterexample-guided loop: train → prove → add counterexamples (with
//! seeded jitter) to the training set → continue training → … until proved
//! or the budget ends.
//!
//! The learner and the prover are parameters (a trait and a closure), so this
//! crate needs no learner; the CLI plugs in `frontend`'s trainer.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::nn::ModelFile;

use crate::conditions::Region;
use crate::prover::{ProofResult, Verdict};

/// What the loop needs from a learner.
pub trait Learner {
    /// Train for `epochs` more epochs; returns the last epoch's losses by name.
    fn train(&mut self, epochs: usize) -> Result<BTreeMap<String, f64>, String>;
    /// Add points of x-space to the Lyapunov training set.
    fn add_points(&mut self, points: &[Vec<f64>]);
    /// The current model.
    fn model(&self) -> ModelFile;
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
    pub verdict: String,
    /// Boxes processed by the prover.
    pub boxes: usize,
    /// Leaves of the proof tree.
    pub leaves: usize,
    /// Re-checked counterexamples.
    pub counterexamples: usize,
    /// Points handed to the learner after this round (with jitter).
    pub points_added: usize,
    /// Seconds since the loop started.
    pub seconds: f64,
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
            "round {:>2}  {}  verdict={} boxes={} leaves={} counterexamples={} added={}  t={:.1}s",
            self.round,
            losses.join(" "),
            self.verdict,
            self.boxes,
            self.leaves,
            self.counterexamples,
            self.points_added,
            self.seconds
        )
    }
}

/// The loop's result.
#[derive(Debug)]
pub struct CegisOutcome {
    /// The last model.
    pub model: ModelFile,
    /// The last proof attempt (on `model`).
    pub proof: ProofResult,
    /// One report per round.
    pub rounds: Vec<RoundReport>,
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
    mut prove: impl FnMut(&ModelFile) -> ProofResult,
    cfg: &CegisConfig,
    mut on_round: impl FnMut(&RoundReport),
) -> Result<CegisOutcome, String> {
    let start = Instant::now();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let mut losses = learner.train(cfg.epochs_first)?;
    let mut rounds = Vec::new();
    let mut round = 0;
    loop {
        let model = learner.model();
        let proof = prove(&model);
        let region = Region::from_model(&model);
        let n_cex = match &proof.verdict {
            Verdict::Counterexample(c) => c.len(),
            _ => 0,
        };
        let done = matches!(proof.verdict, Verdict::Proved)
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
            verdict: proof.verdict.name().into(),
            boxes: proof.boxes,
            leaves: proof.leaves.len(),
            counterexamples: n_cex,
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
            });
        }
        if !points.is_empty() {
            learner.add_points(&points);
        }
        losses = learner.train(cfg.epochs_per_round)?;
        round += 1;
    }
}
