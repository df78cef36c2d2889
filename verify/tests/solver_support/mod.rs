//! Helpers for the solver tests: pendulum-size models with random tanh
//! weights (seeded), and solver lookup that skips or fails by
//! `KOOPCERT_REQUIRE_SOLVERS`.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::PathBuf;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};

fn dense(rng: &mut ChaCha8Rng, out: usize, inp: usize, scale: f64, act: Activation) -> Dense {
    Dense {
        weight: (0..out)
            .map(|_| (0..inp).map(|_| rng.random_range(-scale..scale)).collect())
            .collect(),
        bias: (0..out).map(|_| rng.random_range(-scale..scale)).collect(),
        activation: act,
    }
}

/// A pendulum-size model (n = 2, encoder 2→`hidden` tanh→`nz`, quadratic CLF
/// with a `hidden`-unit tanh W network), lifted generator `A = −I + small`,
/// so the CLF conditions hold on [−1,1]² minus the r-ball (checked by the prover).
pub fn tanh_model(seed: u64, hidden: usize, nz: usize, r: f64) -> Model {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let t = 0.005;
    let encoder = Encoder {
        net: Mlp {
            layers: vec![
                dense(&mut rng, hidden, 2, 1.0, Activation::Tanh),
                dense(&mut rng, nz, hidden, 0.8, Activation::Linear),
            ],
        },
        input_scale: vec![1.0, 1.0],
    };
    let n_w = 1;
    let clf_net = Mlp {
        layers: vec![
            dense(&mut rng, hidden, nz, 0.5, Activation::Tanh),
            dense(&mut rng, n_w * nz, hidden, 0.2, Activation::Linear),
        ],
    };
    let k_d: Vec<Vec<f64>> = (0..nz)
        .map(|i| {
            (0..nz)
                .map(|j| {
                    let a = if i == j {
                        -1.0
                    } else {
                        rng.random_range(-0.1..0.1)
                    };
                    (if i == j { 1.0 } else { 0.0 }) + t * a
                })
                .collect()
        })
        .collect();
    let b1: Vec<Vec<f64>> = (0..nz)
        .map(|_| (0..nz).map(|_| t * rng.random_range(-0.3..0.3)).collect())
        .collect();
    Model {
        system: SystemSummary {
            name: "pendulum-like".into(),
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["u".into()],
            t,
            x_lb: vec![-1.0, -1.0],
            x_ub: vec![1.0, 1.0],
            u_bar: 1.0,
            r,
            spec_toml: String::new(),
        },
        encoder,
        decoder: Mlp {
            layers: vec![dense(&mut rng, 2, nz, 0.5, Activation::Linear)],
        },
        clf: Clf::Quadratic {
            origin: None,
            gamma: 0.1,
            n_w,
            net: clf_net,
        },
        lifted: LiftedModel {
            c: Vec::new(),
            k_d,
            b: vec![b1],
            t,
        },
        seed,
        metrics: BTreeMap::new(),
        history: Vec::new(),
    }
}

/// The same model with the lifted generator made unstable (`A = +I`): the
/// decrease condition fails, so the CLF is wrong.
pub fn wrong_clf(m: &Model) -> Model {
    let mut w = m.clone();
    let nz = w.lifted.k_d.len();
    for i in 0..nz {
        for j in 0..nz {
            w.lifted.k_d[i][j] = if i == j { 1.0 + w.lifted.t } else { 0.0 };
        }
    }
    w
}

/// Path of a fake solver script.
pub fn fake(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../tests/fake_solvers")
        .join(name)
}
