//! Training runs. The fast one runs in every `cargo test`; the full default
//! runs (minutes in release mode) are `#[ignore]`d — run them with
//! `cargo test --release -p koopcert-frontend --test learn_train -- --ignored`.

use frontend::data::generate;
use frontend::learn::{self, TrainOptions, Trainer};
use frontend::spec::builtin;

/// Train `name` with its spec defaults (optionally fewer epochs) and return the evaluated model.
fn train(name: &str, epochs: Option<usize>, trajectories: Option<usize>) -> symbolic::model::Model {
    let spec = builtin(name).expect("builtin");
    let t = &spec.training;
    let all = generate(
        &spec,
        trajectories.unwrap_or(t.trajectories),
        t.horizon,
        t.data_seed,
    )
    .unwrap();
    let mut opts = TrainOptions::from_spec(&spec);
    let (train, test) = all.split(0.2, opts.seed);
    if let Some(e) = epochs {
        opts.epochs = e;
    }
    let mut tr = Trainer::new(&spec, &train, opts.clone()).expect("trainer");
    tr.train(opts.epochs, &mut |_| {}).expect("train");
    let mut m = tr.model_file();
    learn::evaluate(&mut m, &test, 10_000, 12345);
    m
}

/// A short pendulum run already beats the untrained model by far and keeps
/// the sampled CLF violation rate low (the full bar is in the ignored test).
#[test]
fn short_pendulum_run_learns() {
    let spec = builtin("pendulum").expect("builtin");
    let all = generate(&spec, 40, 100, 1).unwrap();
    let (train, test) = all.split(0.25, 1);
    let mut opts = TrainOptions::from_spec(&spec);
    opts.lyap_uniform = 1000;
    opts.lyap_data = 500;
    let mut tr = Trainer::new(&spec, &train, opts).expect("trainer");
    let mut before = tr.model_file();
    learn::evaluate(&mut before, &test, 2000, 1);
    tr.train(25, &mut |_| {}).expect("train");
    let mut after = tr.model_file();
    learn::evaluate(&mut after, &test, 2000, 1);
    let (b, a) = (
        before.metrics["nrmse_50step"],
        after.metrics["nrmse_50step"],
    );
    // with α4 = 0 the encoder output is linear and the near-identity start is
    // already EDMD on the state (measured 0.049 before, 0.028 after 25 epochs)
    assert!(a < 0.7 * b && a < 0.05, "50-step NRMSE {b} -> {a}");
    assert!(
        after.metrics["clf_violation"] < 0.2,
        "violation {}",
        after.metrics["clf_violation"]
    );
    assert_eq!(after.history.len(), 25);
}

#[test]
#[ignore = "minutes in release mode: the default pendulum training bar"]
fn pendulum_default_training_meets_the_bar() {
    let m = train("pendulum", None, None);
    eprintln!("{:?}", m.metrics);
    assert!(m.metrics["nrmse_50step"] < 0.05);
    assert!(m.metrics["clf_violation"] < 0.01);
}

#[test]
#[ignore = "about 20 s in release mode: HCW prediction bar with the default training"]
fn hcw_prediction_bar() {
    let m = train("hcw", None, None);
    eprintln!("{:?}", m.metrics);
    assert!(m.metrics["nrmse_50step"] < 1e-2);
}

#[test]
#[ignore = "about 15 s in release mode: Van der Pol prediction bar (NOT met: 0.26, see examples/systems/vanderpol.toml)"]
fn vanderpol_prediction_bar() {
    let m = train("vanderpol", None, None);
    eprintln!("{:?}", m.metrics);
    assert!(m.metrics["nrmse_50step"] < 0.05);
}

#[test]
#[ignore = "about 45 s in release mode: cart-pole default training (no NRMSE bar in the issue; measured 0.033, 0.19 %)"]
fn cartpole_default_training() {
    let m = train("cartpole", None, None);
    eprintln!("{:?}", m.metrics);
    assert!(m.metrics["nrmse_50step"] < 0.05);
    assert!(m.metrics["clf_violation"] < 0.01);
}

/// The run's budget ends a training call between epochs: the weights are
/// those after the last full epoch, the report says why, and a budget that
/// had stopped before the call leaves the initial weights (still a model).
#[test]
fn a_stopped_budget_ends_training_between_epochs() {
    use symbolic::budget::{Budget, StopCause};
    let spec = builtin("pendulum").expect("builtin");
    let all = generate(&spec, 10, 50, 1).expect("the pendulum has a plant");
    let mut opts = TrainOptions::from_spec(&spec);
    opts.lyap_uniform = 200;
    opts.lyap_data = 100;
    opts.patience = 0;
    let mut tr = Trainer::new(&spec, &all, opts).expect("trainer");
    let budget = Budget::unlimited();
    let mut seen = 0;
    let rep = tr
        .train_within(
            50,
            &mut |_| {
                seen += 1;
                if seen == 3 {
                    budget.interrupt();
                }
            },
            &budget,
        )
        .expect("train");
    assert_eq!(rep.epochs, 3);
    assert_eq!(rep.stopped, Some(StopCause::Interrupted));
    assert_eq!(tr.model_file().history.len(), 3);
    // already stopped: no epoch runs, the model is the current one
    let rep = tr.train_within(50, &mut |_| {}, &budget).expect("train");
    assert_eq!((rep.epochs, rep.stopped), (0, Some(StopCause::Interrupted)));
    let m = tr.model_file();
    koopcert_io::model::validate(&m).expect("a valid model");
    assert_eq!(m.history.len(), 3);
}
