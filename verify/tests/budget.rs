//! The run's shared budget (time limit, Ctrl-C) in the prover and the CEGIS
//! loops: a search the budget stops is `unknown`, never `proved`, and stops
//! promptly; a loop the budget stops skips the steps left and says where it
//! was.

mod common;

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use common::{eye, linear_model, lyapunov};
use symbolic::budget::{Budget, StopCause};
use symbolic::model::Model;
use verify::cegis::{run_closed_loop, CegisConfig, Learner};
use verify::closed_loop::{RoaResult, RoaVerdict};
use verify::prover::{LeafStatus, Progress, Verdict};
use verify::{prove, Conditions, ProofResult, ProverConfig, Region};

/// A stable linear plant with its Lyapunov P: provable.
fn provable() -> Model {
    let a = vec![vec![0.0, 1.0], vec![-2.0, -1.0]];
    linear_model(
        &a,
        &lyapunov(&a, &eye(2)),
        &[vec![0.0; 2], vec![0.0; 2]],
        1.0,
        0.1,
    )
}

fn cfg(budget: &Budget) -> ProverConfig {
    ProverConfig {
        max_boxes: 200_000,
        min_width: 1e-4,
        chunk: 16,
        threads: 2,
        budget: budget.clone(),
        ..ProverConfig::default()
    }
}

fn run_prover(
    m: &Model,
    cfg: &ProverConfig,
    progress: Option<&(dyn Fn(&Progress) + Sync)>,
) -> ProofResult {
    prove(
        &Conditions::build(m, true),
        &Region::from_model(m),
        cfg,
        progress,
    )
}

#[test]
fn a_cancelled_proof_is_unknown_not_proved() {
    let m = provable();
    // the same search, not cancelled: proved
    let full = run_prover(&m, &cfg(&Budget::unlimited()), None);
    assert_eq!(full.verdict, Verdict::Proved, "{:?}", full.verdict);

    // interrupted after the fifth chunk (deterministic: from the progress callback)
    let budget = Budget::unlimited();
    let calls = AtomicUsize::new(0);
    let stop = |_: &Progress| {
        if calls.fetch_add(1, Ordering::SeqCst) == 4 {
            budget.interrupt();
        }
    };
    let res = run_prover(&m, &cfg(&budget), Some(&stop));
    let Verdict::Unknown(why) = &res.verdict else {
        panic!("a cancelled search must be unknown, got {:?}", res.verdict)
    };
    assert!(
        why.contains("interrupted") && why.contains("did not finish"),
        "{why}"
    );
    // levels of 1, 2, 4, 8 and 16 boxes (chunks of 16)
    assert_eq!(res.boxes, 31, "stopped after the fifth chunk");
    assert!(res.boxes < full.boxes);
    // what was not processed is an unresolved leaf, so the leaves still tile X
    assert!(res.stats.unresolved_leaves > 0);
    assert_eq!(
        res.leaves.len(),
        res.stats.proved_leaves + res.stats.excluded_leaves + res.stats.unresolved_leaves
    );
    assert!(res
        .leaves
        .iter()
        .any(|l| l.status == LeafStatus::Unresolved));

    // a budget stopped before the search: nothing is processed
    let done = Budget::new(Some(Duration::from_millis(1)));
    std::thread::sleep(Duration::from_millis(5));
    let res = run_prover(&m, &cfg(&done), None);
    assert_eq!(res.boxes, 0);
    match &res.verdict {
        Verdict::Unknown(why) => assert!(why.contains("time limit of 1ms reached"), "{why}"),
        v => panic!("expected unknown, got {v:?}"),
    }
}

/// A search that would run for long (a decrease margin of 2e-4·‖x‖², so
/// boxes must be tiny before intervals prove it; no box or time budget)
/// ends soon after an interrupt from another thread.
#[test]
fn an_interrupt_stops_a_long_search_promptly() {
    let e = 1e-4;
    let a = vec![vec![-e, 1.0], vec![-1.0, -e]];
    let m = linear_model(&a, &eye(2), &[vec![0.0; 2], vec![0.0; 2]], 1.0, 0.1);
    let budget = Budget::unlimited();
    let cfg = ProverConfig {
        max_boxes: usize::MAX / 2,
        min_width: 1e-12,
        max_counterexamples: usize::MAX,
        time_limit: None,
        threads: 2,
        budget: budget.clone(),
        ..ProverConfig::default()
    };
    let b = budget.clone();
    let waker = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(300));
        b.interrupt();
        Instant::now()
    });
    let res = run_prover(&m, &cfg, None);
    let end = Instant::now();
    let stopped_at = waker.join().unwrap();
    let lag = end.saturating_duration_since(stopped_at);
    eprintln!(
        "search returned {lag:?} after the interrupt, {} boxes",
        res.boxes
    );
    assert!(
        matches!(res.verdict, Verdict::Unknown(_)),
        "{:?}",
        res.verdict.name()
    );
    assert!(lag < Duration::from_secs(2), "took {lag:?} to stop");
}

/// A learner whose `train` moves to a new model; the second call is cut by the budget.
struct Cut {
    calls: usize,
    budget: Budget,
}

impl Learner for Cut {
    fn train(&mut self, epochs: usize) -> Result<BTreeMap<String, f64>, String> {
        self.calls += 1;
        let ran = if self.calls == 2 {
            self.budget.interrupt();
            epochs / 3
        } else {
            epochs
        };
        Ok(BTreeMap::from([("epochs".to_string(), ran as f64)]))
    }
    fn add_points(&mut self, _points: &[Vec<f64>]) {}
    fn model(&self) -> Model {
        let mut m = provable();
        m.seed = self.calls as u64;
        m
    }
}

fn scripted_roa() -> RoaResult {
    let mut r = RoaResult::not_run("scripted");
    r.verdict = RoaVerdict::Counterexample;
    r
}

#[test]
fn a_stopped_loop_skips_the_steps_left_and_says_where() {
    let budget = Budget::unlimited();
    let mut learner = Cut {
        calls: 0,
        budget: budget.clone(),
    };
    let cfg = CegisConfig {
        max_rounds: 10,
        epochs_first: 90,
        epochs_per_round: 30,
        budget: budget.clone(),
        ..CegisConfig::default()
    };
    let (proofs, searches) = (AtomicUsize::new(0), AtomicUsize::new(0));
    let out = run_closed_loop(
        &mut learner,
        |m| {
            proofs.fetch_add(1, Ordering::SeqCst);
            ProofResult::not_run(&Region::from_model(m), "scripted")
        },
        |_| {
            searches.fetch_add(1, Ordering::SeqCst);
            scripted_roa()
        },
        &cfg,
        |_| {},
    )
    .unwrap();
    // round 0 ran both searches; round 1's training was cut and nothing else ran
    assert_eq!(proofs.load(Ordering::SeqCst), 1);
    assert_eq!(searches.load(Ordering::SeqCst), 1);
    assert_eq!(learner.calls, 2);
    let stop = out.stopped.expect("stopped");
    assert_eq!(stop.cause, StopCause::Interrupted);
    assert_eq!(stop.round, 1);
    assert_eq!(stop.rounds_finished, 1);
    assert_eq!(stop.step, "training (epoch 10 of 30)");
    assert_eq!(
        stop.describe(),
        "interrupted (Ctrl-C) during round 1: training (epoch 10 of 30)"
    );
    assert_eq!(out.rounds.len(), 2);
    assert_eq!(out.rounds[1].verdict.name(), "unknown");
    // nothing was certified, so the first round is the one shipped, its verdicts as found
    assert_eq!(out.best_round, 0);
    assert_eq!(out.roa.verdict, RoaVerdict::Counterexample);
}

#[test]
fn a_loop_stopped_in_its_first_training_ships_that_model_as_unknown() {
    let budget = Budget::new(Some(Duration::from_millis(1)));
    std::thread::sleep(Duration::from_millis(5));
    let mut learner = Cut {
        calls: 0,
        budget: budget.clone(),
    };
    let cfg = CegisConfig {
        epochs_first: 90,
        budget,
        ..CegisConfig::default()
    };
    let out = run_closed_loop(
        &mut learner,
        |_| panic!("the proof must not run"),
        |_| panic!("the search must not run"),
        &cfg,
        |_| {},
    )
    .unwrap();
    let stop = out.stopped.expect("stopped");
    assert_eq!(stop.cause, StopCause::TimeLimit(Duration::from_millis(1)));
    assert_eq!((stop.round, stop.rounds_finished), (0, 0));
    assert_eq!(stop.step, "the first training (epoch 90 of 90)");
    assert_eq!(out.best_round, 0);
    let Verdict::Unknown(why) = &out.proof.verdict else {
        panic!("{:?}", out.proof.verdict)
    };
    assert!(
        why.starts_with("time limit of 1ms reached during round 0: the first training")
            && why.ends_with("the lifted-model proof was not run"),
        "{why}"
    );
    let RoaVerdict::Unknown(why) = &out.roa.verdict else {
        panic!("{:?}", out.roa.verdict)
    };
    assert!(why.contains("the closed-loop search was not run"), "{why}");
    assert_eq!(out.roa.c, None);
}
