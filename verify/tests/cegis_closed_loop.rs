//! The closed-loop CEGIS loop: it keeps going while nothing is certified,
//! stops once the certified ROA has stopped growing, ships the best round, and
//! hands closed-loop counterexamples to the learner.

mod common;

use std::collections::BTreeMap;

use common::{eye, linear_model};
use symbolic::model::Model;
use verify::cegis::{run_closed_loop, CegisConfig, Learner, LoopEnd, ROA_PATIENCE};
use verify::closed_loop::{ClCounterexample, RoaResult, RoaVerdict};
use verify::prover::{Margins, ProofStats};
use verify::{ProofResult, Verdict};

/// Each training call moves to the next model; `seed` marks the model.
struct Scripted {
    at: u64,
    starts: Vec<Vec<f64>>,
}

impl Scripted {
    /// Before its first training call.
    fn new() -> Self {
        Scripted {
            at: 0,
            starts: Vec::new(),
        }
    }
}

impl Learner for Scripted {
    fn train(&mut self, _epochs: usize) -> Result<BTreeMap<String, f64>, String> {
        self.at += 1;
        Ok(BTreeMap::new())
    }
    fn add_points(&mut self, _points: &[Vec<f64>]) {}
    fn model(&self) -> Model {
        let mut m = linear_model(&eye(2), &eye(2), &eye(2), 1.0, 0.1);
        m.seed = self.at;
        m
    }
    fn add_closed_loop_starts(&mut self, starts: &[Vec<f64>]) {
        self.starts.extend_from_slice(starts);
    }
}

fn proof() -> ProofResult {
    ProofResult {
        verdict: Verdict::Unknown("scripted".into()),
        leaves: Vec::new(),
        boxes: 0,
        candidates: Vec::new(),
        weak_points: Vec::new(),
        stats: ProofStats::default(),
        margins: Margins::default(),
        seconds: 0.0,
    }
}

/// The scripted ROA of round k (`None`: a counterexample, nothing certified).
fn roa(frac: Option<f64>) -> RoaResult {
    let cex = ClCounterexample {
        x: vec![0.5, 0.5],
        w: 0.1,
        wdot: 0.2,
        positivity_fails: false,
    };
    RoaResult {
        verdict: if frac.is_some() {
            RoaVerdict::Proved
        } else {
            RoaVerdict::Counterexample
        },
        c: frac.map(|f| f / 10.0),
        c_r: 0.0,
        c_hi: 1.0,
        limited_by: "a counterexample of the decrease".into(),
        leaves: Vec::new(),
        counterexamples: if frac.is_some() {
            Vec::new()
        } else {
            vec![cex]
        },
        candidates: vec![vec![0.5, 0.5]],
        certified_fraction: frac.unwrap_or(0.0),
        sampled_fraction: frac.unwrap_or(0.0),
        boxes: 1,
        stop_reason: None,
        seconds: 0.0,
        r: 0.1,
        ball_fit: None,
    }
}

#[test]
fn closed_loop_loop_ships_the_best_round_and_stops_when_the_roa_stalls() {
    let script = [
        None,
        None,
        None,
        Some(0.3),
        Some(0.5),
        Some(0.5),
        Some(0.495),
        Some(0.9),
    ];
    let mut learner = Scripted::new();
    let cfg = CegisConfig {
        max_rounds: 20,
        roa_patience: 2,
        ..CegisConfig::default()
    };
    let out = run_closed_loop(
        &mut learner,
        |_| proof(),
        |m| roa(script[(m.seed - 1) as usize]),
        &cfg,
        |_| {},
    )
    .unwrap();
    // three uncertified rounds do not count against the patience
    assert_eq!(out.rounds.len(), 7, "stops two rounds after the best");
    assert_eq!(out.best_round, 4);
    assert_eq!(out.model.seed, 5);
    assert!((out.roa.certified_fraction - 0.5).abs() < 1e-12);
    assert_eq!(out.rounds[0].verdict.name(), "counterexample");
    assert_eq!(out.rounds[4].roa_percent, 50.0);
    // the counterexamples of the first rounds started plant runs
    assert!(learner.starts.contains(&vec![0.5, 0.5]));
}

/// The loop under `cfg` with round k certifying `script[k]` of X (`None`:
/// nothing certified).
fn run_script(script: &[Option<f64>], cfg: &CegisConfig) -> verify::cegis::ClosedLoopOutcome {
    run_script_with_work(script, cfg, &[])
}

/// [`run_script`] with round k's search counting `work[k]` on the budget
/// (0 past the end).
fn run_script_with_work(
    script: &[Option<f64>],
    cfg: &CegisConfig,
    work: &[u64],
) -> verify::cegis::ClosedLoopOutcome {
    let mut learner = Scripted::new();
    run_closed_loop(
        &mut learner,
        |_| proof(),
        |m| {
            let k = (m.seed - 1) as usize;
            cfg.budget.add_work(work.get(k).copied().unwrap_or(0));
            roa(script[k])
        },
        cfg,
        |_| {},
    )
    .unwrap()
}

#[test]
fn the_default_rule_stops_at_the_first_round_without_growth_and_ships_the_largest_roa() {
    let cfg = CegisConfig {
        max_rounds: 20,
        ..CegisConfig::default()
    };
    assert_eq!((cfg.roa_patience, cfg.roa_min_growth), (ROA_PATIENCE, 0.01));
    assert_eq!(ROA_PATIENCE, 1);
    // 0.5 → 0.504 is growth below 1 % of 0.5: stale, the loop stops there
    let out = run_script(&[None, Some(0.3), Some(0.5), Some(0.504), Some(0.9)], &cfg);
    assert_eq!(out.rounds.len(), 4, "stops at the first stale round");
    assert_eq!(out.ended, LoopEnd::NoGrowth);
    // ... and ships it: too little growth to go on, but the largest ROA
    assert_eq!(out.best_round, 3);
    assert_eq!(out.model.seed, 4);
    assert!((out.roa.certified_fraction - 0.504).abs() < 1e-12);
    // a stale round below the best is not shipped
    let out = run_script(&[Some(0.5), Some(0.498)], &cfg);
    assert_eq!((out.rounds.len(), out.best_round), (2, 0));
    // a growth of more than 1 % counts: 0.5 → 0.506 goes on
    let out = run_script(&[Some(0.5), Some(0.506), Some(0.506)], &cfg);
    assert_eq!(out.rounds.len(), 3);
    assert_eq!(out.best_round, 1);
}

#[test]
fn closed_loop_loop_stops_at_the_round_budget_when_nothing_is_certified() {
    let mut learner = Scripted::new();
    let cfg = CegisConfig {
        max_rounds: 4,
        ..CegisConfig::default()
    };
    let out = run_closed_loop(&mut learner, |_| proof(), |_| roa(None), &cfg, |_| {}).unwrap();
    assert_eq!(out.rounds.len(), 4);
    assert_eq!(out.ended, LoopEnd::MaxRounds);
    // the lifted proof's counterexamples too: (0.97, 0) lies within 5 % of
    // X's width of the face x1 = 1, (0.05, 0.05) within 2r of the origin
    let lifted_cex = || {
        let mut p = proof();
        p.verdict = Verdict::Counterexample(
            [vec![0.97, 0.0], vec![0.05, 0.05]]
                .into_iter()
                .map(|x| verify::prover::Counterexample {
                    x,
                    positivity_fails: false,
                    decrease_fails: true,
                    values: [0.0; verify::conditions::NUM_CONDITIONS],
                })
                .collect(),
        );
        p
    };
    let mut learner = Scripted::new();
    let out = run_closed_loop(&mut learner, |_| lifted_cex(), |_| roa(None), &cfg, |_| {}).unwrap();
    let lifted = &out.rounds[0].lifted;
    assert_eq!((lifted.counterexamples, lifted.places), (2, [1, 1, 0]));
    assert!(
        lifted.line().contains(
            "counterexamples=2 (1 near the ball, 1 near the boundary of X, 0 inside) added="
        ),
        "{}",
        lifted.line()
    );
    // each round says where its counterexample lies: (0.5, 0.5) in X = [−1, 1]²
    // with r = 0.1 is neither within 2r of 0 nor within 5 % of X's width of a face
    for r in &out.rounds {
        assert_eq!((r.counterexamples, r.places), (1, [0, 0, 1]));
        assert!(
            r.line()
                .ends_with("cex=1 (0 near the ball, 0 near the boundary of X, 1 inside)"),
            "{}",
            r.line()
        );
    }
    assert_eq!(out.roa.verdict, RoaVerdict::Counterexample);
}

#[test]
fn no_round_starts_that_the_costliest_round_says_would_pass_the_round_budget() {
    // the certified ROA grows every round, so only the budget can stop early
    let growing: Vec<Option<f64>> = (0..40).map(|k| Some(0.1 + 0.02 * k as f64)).collect();
    let cfg = |budget: Option<u64>| CegisConfig {
        max_rounds: 40,
        round_budget: budget,
        budget: symbolic::budget::Budget::unlimited(),
        ..CegisConfig::default()
    };
    let hundred = [100; 40];
    // no budget: every round runs
    let out = run_script_with_work(&growing, &cfg(None), &hundred);
    assert_eq!((out.rounds.len(), out.round_budget_ended), (40, None));
    assert_eq!(out.ended, LoopEnd::MaxRounds);
    // a budget never reached
    let out = run_script_with_work(&growing, &cfg(Some(1_000_000)), &hundred);
    assert_eq!((out.rounds.len(), out.round_budget_ended), (40, None));
    // 100 a round under 450: after round 3 (400 counted) another would pass it
    let out = run_script_with_work(&growing, &cfg(Some(450)), &hundred);
    assert_eq!((out.rounds.len(), out.round_budget_ended), (4, Some(100)));
    assert_eq!(out.ended, LoopEnd::RoundBudget);
    assert_eq!(out.best_round, 3, "the largest ROA, the last round's");
    // the round that took most decides: 100 then 300 under 500 (400 + 300)
    let out = run_script_with_work(&growing, &cfg(Some(500)), &[100, 300, 50, 50]);
    assert_eq!((out.rounds.len(), out.round_budget_ended), (2, Some(300)));
    // a zero budget: round 0 runs (something is shipped), no round after it
    let out = run_script_with_work(&growing, &cfg(Some(0)), &hundred);
    assert_eq!((out.rounds.len(), out.round_budget_ended), (1, Some(100)));
    assert_eq!(out.roa.verdict, RoaVerdict::Proved);
    // the stopping rule still ends the loop first when the ROA stalls
    let stalls = [Some(0.5), Some(0.5), Some(0.9)];
    let out = run_script_with_work(&stalls, &cfg(Some(450)), &hundred);
    assert_eq!((out.rounds.len(), out.round_budget_ended), (2, None));
    assert_eq!(out.ended, LoopEnd::NoGrowth);
}

#[test]
fn the_loop_ends_when_a_level_is_set_by_the_boundary_of_x_and_says_so() {
    let mut learner = Scripted::new();
    let cfg = CegisConfig {
        max_rounds: 10,
        ..CegisConfig::default()
    };
    // growing, but round 1's level is set by ∂X: nothing inside it for round 2
    let out = run_closed_loop(
        &mut learner,
        |_| proof(),
        |m: &Model| {
            let mut r = roa(Some(0.2 + 0.1 * m.seed as f64));
            // round k trains model seed k + 1
            if m.seed == 2 {
                r.limited_by = "the boundary of X".into();
            }
            r
        },
        &cfg,
        |_| {},
    )
    .unwrap();
    assert_eq!((out.rounds.len(), out.best_round), (2, 1));
    assert_eq!(out.ended, LoopEnd::LevelAtBoundary);
    assert!(out.ended.describe().contains("boundary of X"));
    // the same rounds without it go on to the round limit
    let mut learner = Scripted::new();
    let out = run_closed_loop(
        &mut learner,
        |_| proof(),
        |m: &Model| roa(Some(0.2 + 0.05 * m.seed as f64)),
        &cfg,
        |_| {},
    )
    .unwrap();
    assert_eq!((out.rounds.len(), out.ended), (10, LoopEnd::MaxRounds));
}
