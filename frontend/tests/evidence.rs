//! `frontend::evidence::model_evidence` on a fixed model: its overall
//! one-step and H-step errors equal the learner's own prediction NRMSE
//! (`learn::eval::prediction_nrmse`, a separate implementation), the shells
//! partition the starts, and the W figures follow from V∘Φ and one lifted
//! step evaluated directly. (The region and W arithmetic is checked against
//! hand-computed cases in the module's unit tests.)

use frontend::evidence::{model_evidence, DEFAULT_SHELL_EDGES};
use frontend::learn::eval::prediction_nrmse;
use symbolic::model::Model;
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};

fn dense(weight: Vec<Vec<f64>>, bias: Vec<f64>, activation: Activation) -> Dense {
    Dense {
        weight,
        bias,
        activation,
    }
}

/// A pendulum-shaped model with fixed weights (N = 3).
fn model() -> Model {
    let spec = frontend::spec::builtin("pendulum").unwrap();
    let t = 0.005;
    Model {
        system: spec.summary(),
        encoder: Encoder {
            net: Mlp {
                layers: vec![dense(
                    vec![vec![1.0, 0.0], vec![0.0, 1.0], vec![0.4, -0.3]],
                    vec![0.0, 0.0, 0.1],
                    Activation::Tanh,
                )],
            },
            input_scale: vec![1.0, 1.0],
        },
        decoder: Mlp {
            layers: vec![dense(
                vec![vec![1.0, 0.0, 0.1], vec![0.0, 1.0, -0.1]],
                vec![0.0, 0.0],
                Activation::Linear,
            )],
        },
        clf: Clf::Quadratic {
            origin: None,
            gamma: 0.5,
            n_w: 1,
            net: Mlp {
                layers: vec![dense(
                    vec![vec![0.3, -0.1, 0.2]; 3],
                    vec![0.1, 0.0, -0.1],
                    Activation::Tanh,
                )],
            },
        },
        lifted: LiftedModel {
            k_d: vec![
                vec![1.0, t, 0.0],
                vec![-2.0 * t, 1.0 - 0.1 * t, 0.0],
                vec![0.0, 0.0, 1.0 - t],
            ],
            b: vec![vec![
                vec![0.0, 0.0, 0.0],
                vec![0.0, 0.0, 0.0],
                vec![0.0, 0.0, 0.0],
            ]],
            c: vec![vec![0.0, t, 0.0]],
            t,
        },
        seed: 3,
        metrics: Default::default(),
        history: Vec::new(),
    }
}

#[test]
fn model_evidence_agrees_with_the_learners_nrmse_and_a_direct_w() {
    let m = model();
    koopcert_io::model::validate(&m).unwrap();
    let spec = frontend::spec::builtin("pendulum").unwrap();
    let data = frontend::data::generate(&spec, 6, 30, 11).unwrap();
    let ev = model_evidence(&m, &data, 0.2, 7);
    assert_eq!(
        (
            ev.held_out_trajectories,
            ev.held_out_fraction,
            ev.split_seed
        ),
        (6, 0.2, 7)
    );
    // H = 50 is capped at the trajectories' 30 steps
    assert_eq!(ev.prediction.horizon, 30);
    let close =
        |a: f64, b: f64| assert!((a - b).abs() <= 1e-12 * b.abs().max(1e-300), "{a} vs {b}");
    close(
        ev.prediction.one_step.nrmse.unwrap(),
        prediction_nrmse(&m, &data, 1, 1).unwrap(),
    );
    close(
        ev.prediction.multi_step.nrmse.unwrap(),
        prediction_nrmse(&m, &data, 30, 1).unwrap(),
    );
    // the shells partition the starts: 6 × 30 one-step, 6 × 1 thirty-step
    let p = &ev.prediction;
    assert_eq!(p.regions.len(), DEFAULT_SHELL_EDGES.len() + 1);
    assert_eq!(p.one_step.starts, 180);
    assert_eq!(p.multi_step.starts, 6);
    assert_eq!(
        p.regions.iter().map(|r| r.one_step.starts).sum::<usize>(),
        180
    );
    assert_eq!(
        p.regions.iter().map(|r| r.multi_step.starts).sum::<usize>(),
        6
    );
    // W directly: V∘Φ, the predicted change through one lifted step
    let w = |x: &[f64]| m.clf.eval(&m.encoder.eval(x));
    let (mut used, mut dec, mut pdec, mut err) = (0usize, 0usize, 0usize, 0.0);
    for (x, u, xn) in data.pairs() {
        let sys = &m.system;
        let in_x = (0..2).all(|i| sys.x_lb[i] <= x[i] && x[i] <= sys.x_ub[i]);
        if !in_x || x.iter().map(|v| v * v).sum::<f64>().sqrt() < sys.r {
            continue;
        }
        used += 1;
        let z = m.encoder.eval(x);
        let predicted = m.clf.eval(&m.lifted.step(&z, u)) - m.clf.eval(&z);
        let measured = w(xn) - w(x);
        dec += usize::from(measured < 0.0);
        pdec += usize::from(predicted < 0.0);
        err += (predicted - measured).abs();
    }
    let e = &ev.w;
    assert_eq!(e.transitions, used);
    assert_eq!(e.transitions + e.excluded, 180);
    close(e.measured_decrease.unwrap(), dec as f64 / used as f64);
    close(e.predicted_decrease.unwrap(), pdec as f64 / used as f64);
    close(e.mean_abs_error.unwrap(), err / used as f64);
    assert!(e.correlation.unwrap().abs() <= 1.0);
}
