//! The CEGIS loop's logic with a scripted learner: models improve only when
//! counterexample points are added; the loop stops at the first `proved`,
//! jitter keeps points in R, and the same seed gives the same points.

mod common;

use std::collections::BTreeMap;

use common::{eye, in_region, linear_model, lyapunov};
use symbolic::model::Model;
use verify::cegis::{self, CegisConfig, Learner};
use verify::prover::Verdict;
use verify::{prove, Conditions, ProverConfig, Region};

/// Advances to its next model each time points are added.
struct Scripted {
    models: Vec<Model>,
    at: usize,
    added: Vec<Vec<f64>>,
    epochs: Vec<usize>,
}

impl Learner for Scripted {
    fn train(&mut self, epochs: usize) -> Result<BTreeMap<String, f64>, String> {
        self.epochs.push(epochs);
        Ok(BTreeMap::from([(
            "total".to_string(),
            1.0 / (1 + self.at) as f64,
        )]))
    }
    fn add_points(&mut self, points: &[Vec<f64>]) {
        self.added.extend_from_slice(points);
        self.at = (self.at + 1).min(self.models.len() - 1);
    }
    fn model(&self) -> Model {
        self.models[self.at].clone()
    }
}

fn models() -> Vec<Model> {
    let a = vec![vec![-1.0, 3.0], vec![0.0, -1.0]];
    let bad = linear_model(&a, &eye(2), &[vec![0.0; 2], vec![0.0; 2]], 1.0, 0.1);
    let good = linear_model(
        &a,
        &lyapunov(&a, &eye(2)),
        &[vec![0.0; 2], vec![0.0; 2]],
        1.0,
        0.1,
    );
    vec![bad.clone(), bad, good]
}

fn run_loop(seed: u64, max_rounds: usize) -> (cegis::CegisOutcome, Scripted, Vec<String>) {
    let mut l = Scripted {
        models: models(),
        at: 0,
        added: Vec::new(),
        epochs: Vec::new(),
    };
    let cfg = CegisConfig {
        max_rounds,
        epochs_first: 30,
        epochs_per_round: 7,
        seed,
        ..CegisConfig::default()
    };
    let pcfg = ProverConfig {
        max_boxes: 100_000,
        min_width: 1e-4,
        ..ProverConfig::default()
    };
    let mut lines = Vec::new();
    let out = cegis::run(
        &mut l,
        |m| {
            prove(
                &Conditions::build(m, true),
                &Region::from_model(m),
                &pcfg,
                None,
            )
        },
        &cfg,
        |r| lines.push(r.line()),
    )
    .unwrap();
    (out, l, lines)
}

#[test]
fn loop_stops_when_proved_and_feeds_counterexamples() {
    let (out, l, lines) = run_loop(5, 10);
    assert_eq!(out.proof.verdict, Verdict::Proved);
    assert_eq!(out.rounds.len(), 3, "{lines:#?}");
    assert_eq!(out.rounds[0].verdict.name(), "counterexample");
    assert_eq!(out.rounds[2].verdict.name(), "proved");
    assert_eq!(l.epochs, vec![30, 7, 7]);
    assert_eq!(lines.len(), 3);
    assert!(lines[0].contains("round  0") && lines[0].contains("verdict=counterexample"));
    assert!(
        out.rounds[0].points_added > out.rounds[0].counterexamples,
        "jitter adds copies"
    );
    assert_eq!(
        l.added.len(),
        out.rounds[0].points_added + out.rounds[1].points_added
    );
    let m = &models()[0];
    assert!(l.added.iter().all(|x| in_region(m, x)));
}

#[test]
fn same_seed_same_points_and_round_budget_is_respected() {
    let (_, a, _) = run_loop(11, 10);
    let (_, b, _) = run_loop(11, 10);
    let (_, c, _) = run_loop(12, 10);
    assert_eq!(a.added, b.added);
    assert_ne!(a.added, c.added);
    let (out, l, _) = run_loop(11, 1);
    assert_eq!(out.rounds.len(), 1);
    assert_ne!(out.proof.verdict, Verdict::Proved);
    assert!(l.added.is_empty());
}
