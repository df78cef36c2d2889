//! The learner uses rayon (batched encoder forward, the pair and CLF loss
//! tapes side by side, the violation check): the trained model must be the
//! same bits for the same seed whatever the number of threads, and run after run.

use frontend::data::generate;
use frontend::learn::{net::Net, TrainOptions, Trainer};
use frontend::spec::builtin;
use rand::SeedableRng;
use symbolic::nn::Activation;

/// A few epochs of `name` in a pool of `threads` threads: every parameter
/// and the final EDMD fit, as bits.
fn train_bits(name: &str, threads: usize, epochs: usize) -> Vec<u64> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("pool");
    pool.install(|| {
        let spec = builtin(name).expect("builtin");
        let t = &spec.training;
        let all = generate(&spec, 40, t.horizon, t.data_seed).unwrap();
        let mut opts = TrainOptions::from_spec(&spec);
        let (train, _) = all.split(0.2, opts.seed);
        opts.steps_per_epoch = 6;
        let mut tr = Trainer::new(&spec, &train, opts).expect("trainer");
        tr.train(epochs, &mut |_| {}).expect("train");
        let fit = tr.edmd();
        let mut bits: Vec<u64> = tr.parameters().iter().map(|v| v.to_bits()).collect();
        bits.extend(fit.k_d.iter().flatten().map(|v| v.to_bits()));
        bits.extend(fit.b.iter().flatten().flatten().map(|v| v.to_bits()));
        bits.extend(fit.c.iter().flatten().map(|v| v.to_bits()));
        bits
    })
}

#[test]
fn same_model_bits_for_one_and_two_threads() {
    for name in ["pendulum", "cartpole"] {
        let one = train_bits(name, 1, 3);
        let two = train_bits(name, 2, 3);
        let again = train_bits(name, 2, 3);
        assert_eq!(one.len(), two.len());
        assert!(one == two, "{name}: 1 vs 2 threads differ");
        assert!(two == again, "{name}: two runs with 2 threads differ");
        // and the run did train (the weights moved from their initial values)
        let start = train_bits(name, 1, 0);
        assert!(start != one, "{name}: training changed nothing");
    }
}

/// The batched forward is the per-point forward (to rounding), and the same
/// bits for every thread count.
#[test]
fn eval_rows_is_eval_per_row() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut net = Net::new(&[3, 17, 9, 5], true, Activation::Tanh, &mut rng);
    for (k, l) in net.layers.iter_mut().enumerate() {
        if let Some(b) = &mut l.b {
            b.iter_mut()
                .enumerate()
                .for_each(|(i, v)| *v = 0.1 * (i as f64) - 0.3 * k as f64);
        }
    }
    let rows = 1300; // not a multiple of the chunk size
    let xs: Vec<f64> = (0..rows * 3)
        .map(|i| ((i * 37 % 101) as f64 / 50.0 - 1.0) * 2.5)
        .collect();
    let mut outs = Vec::new();
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let out = pool.install(|| net.eval_rows(&xs));
        assert_eq!(out.len(), rows * 5);
        for r in 0..rows {
            let want = net.eval(&xs[r * 3..r * 3 + 3]);
            for (o, w) in out[r * 5..r * 5 + 5].iter().zip(&want) {
                assert!(
                    (o - w).abs() <= 1e-14 * (1.0 + w.abs()),
                    "row {r}: {o} vs {w}"
                );
            }
        }
        outs.push(out);
    }
    assert!(outs[0] == outs[1], "1 and 2 threads differ");
}

/// The trainer's EDMD (batched encoder, successors shared with the next
/// pair's state) against an independent refit: Φ evaluated point by point
/// by the exported model (libm tanh), then `edmd::fit` on every pair.
#[test]
fn trainer_edmd_matches_a_pointwise_refit() {
    let spec = builtin("pendulum").expect("builtin");
    let t = &spec.training;
    let all = generate(&spec, 30, t.horizon, t.data_seed).unwrap();
    let mut opts = TrainOptions::from_spec(&spec);
    let (train, _) = all.split(0.2, opts.seed);
    opts.steps_per_epoch = 4;
    let mut tr = Trainer::new(&spec, &train, opts.clone()).expect("trainer");
    tr.train(2, &mut |_| {}).expect("train");
    let model = tr.model_file();
    let (mut z, mut u, mut zn) = (Vec::new(), Vec::new(), Vec::new());
    for traj in &train.trajectories {
        for k in 0..traj.inputs.len() {
            z.push(model.encoder.eval(&traj.states[k]));
            u.push(traj.inputs[k].clone());
            zn.push(model.encoder.eval(&traj.states[k + 1]));
        }
    }
    let fit =
        frontend::learn::edmd::fit(&z, &u, &zn, &[], opts.ridge, opts.input_affine).expect("fit");
    let got = tr.edmd();
    let close = |a: &[Vec<f64>], b: &[Vec<f64>]| {
        a.iter()
            .flatten()
            .zip(b.iter().flatten())
            .all(|(x, y)| (x - y).abs() <= 1e-8 * (1.0 + y.abs()))
    };
    assert!(close(&got.k_d, &fit.k_d), "K_d differs");
    assert!(close(&got.b[0], &fit.b[0]), "B differs");
    assert!(close(&got.c, &fit.c), "c differs");
    assert!((got.residual - fit.residual).abs() <= 1e-8 * fit.residual.max(1e-12));
}
