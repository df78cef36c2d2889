//! Tape batch evaluation against `Graph::eval` (bit-for-bit); the network
//! reference evaluators against the IR builders; Φ(0) = 0 exactly; a
//! zero-bias tanh MLP CLF is odd (never positive definite); model
//! shape validation names the field.

mod common;

use common::*;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use rand::RngExt;
use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{Clf, ClfTerms, Encoder, LiftedModel};
use symbolic::{Graph, Tape};

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, rng_seed: RngSeed::Fixed(1802465137), ..ProptestConfig::default() })]

    #[test]
    fn tape_batch_equals_graph_eval_bit_for_bit(
        s in steps(), pts in prop::collection::vec(point(), 1..150)
    ) {
        let (mut g, root) = build(&s);
        // several outputs, one of them a derivative
        let vars = g.vars();
        let d = g.grad(root, &vars);
        let roots = [root, d[0], d[2]];
        let tape = Tape::new(&g, &roots);
        let xs: Vec<f64> = pts.iter().flatten().copied().collect();
        let batch = tape.eval_batch(&xs, NV);
        prop_assert_eq!(batch.len(), pts.len() * roots.len());
        for (p, x) in pts.iter().enumerate() {
            let want = g.eval(&roots, x);
            let single = tape.eval(x);
            for o in 0..roots.len() {
                let b = batch[p * roots.len() + o];
                prop_assert_eq!(b.to_bits(), want[o].to_bits(), "point {} output {}", p, o);
                prop_assert_eq!(single[o].to_bits(), want[o].to_bits());
            }
        }
    }

    #[test]
    fn network_evaluators_agree_with_the_ir(seed in any::<u64>(), biases in any::<bool>()) {
        let mut r = rng(seed);
        let enc = random_encoder(&mut r, 3, 5, 8, 2, biases);
        let q = random_quadratic_clf(&mut r, 5, 6, 1);
        let m = random_mlp_clf(&mut r, 5, 8, 2, biases);
        let mut g = Graph::with_vars(&["a", "b", "c"]);
        let x = g.vars();
        let e = enc.net.build(&mut g, &x);
        let z = enc.build(&mut g, &x);
        let vq = q.build(&mut g, &z);
        let vm = m.build(&mut g, &z);
        for _ in 0..5 {
            let xv: Vec<f64> = (0..3).map(|_| r.random_range(-2.0..2.0)).collect();
            let ev = enc.net.eval(&xv);
            let zv = enc.eval(&xv);
            // same operations in the same order: equal bit for bit
            prop_assert_eq!(g.eval(&e, &xv), ev);
            prop_assert_eq!(g.eval(&z, &xv), zv.clone());
            prop_assert_eq!(g.eval(&[vq], &xv)[0], q.eval(&zv));
            prop_assert_eq!(g.eval(&[vm], &xv)[0], m.eval(&zv));
        }
    }

    /// Φ(0) = E(s ⊙ 0) − E(0) is exactly 0.0 in the IR for weights with biases.
    #[test]
    fn phi_of_zero_is_exactly_zero(seed in any::<u64>()) {
        let mut r = rng(seed);
        let enc = random_encoder(&mut r, 4, 6, 16, 2, true);
        let mut g = Graph::with_vars(&["a", "b", "c", "d"]);
        let x = g.vars();
        let z = enc.build(&mut g, &x);
        let z0 = g.eval(&z, &[0.0; 4]);
        prop_assert!(z0.iter().all(|&v| v == 0.0), "{:?}", z0);
        prop_assert!(enc.eval(&[0.0; 4]).iter().all(|&v| v == 0.0));
        // and the interval at the point 0 contains 0
        let iz = g.eval_interval(&z, &[symbolic::Interval::point(0.0); 4]);
        prop_assert!(iz.iter().all(|i| i.contains(0.0)));
    }

    /// A zero-bias tanh MLP is odd, so `V(z) = N(z) − N(0)` has V(−z) = −V(z)
    /// and takes negative values: it is never positive definite (docs/method.md).
    #[test]
    fn zero_bias_mlp_clf_is_odd_and_never_positive_definite(seed in any::<u64>()) {
        let mut r = rng(seed);
        let clf = random_mlp_clf(&mut r, 4, 16, 2, false);
        let mut g = Graph::with_vars(&["z0", "z1", "z2", "z3"]);
        let z = g.vars();
        let v = clf.build(&mut g, &z);
        let mut negative = false;
        for _ in 0..20 {
            let zv: Vec<f64> = (0..4).map(|_| r.random_range(-1.0..1.0)).collect();
            let mz: Vec<f64> = zv.iter().map(|a| -a).collect();
            let (a, b) = (g.eval(&[v], &zv)[0], g.eval(&[v], &mz)[0]);
            prop_assert!((a + b).abs() <= 1e-14 * (1.0 + a.abs()), "V(z) = {a}, V(-z) = {b}");
            prop_assert_eq!(clf.eval(&zv), a);
            negative |= a < 0.0 || b < 0.0;
        }
        prop_assert!(negative, "an odd, nonzero V must be negative somewhere");
    }
}

fn model(seed: u64) -> Model {
    let mut r = rng(seed);
    let (n, m, nz) = (2, 1, 6);
    let encoder: Encoder = random_encoder(&mut r, n, nz, 6, 1, true);
    let decoder = random_mlp(&mut r, &[nz, 16, 16, n], true, false);
    let clf = random_quadratic_clf(&mut r, nz, 6, 1);
    let lifted: LiftedModel = random_lifted(&mut r, nz, m, 0.005);
    Model {
        system: SystemSummary {
            name: "pendulum".into(),
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["u".into()],
            t: 0.005,
            x_lb: vec![-1.0, -1.0],
            x_ub: vec![1.0, 1.0],
            u_bar: 1.0,
            r: 0.1,
            spec_toml: String::new(),
        },
        encoder,
        decoder,
        clf,
        lifted,
        seed,
        metrics: Default::default(),
        history: vec![],
    }
}

#[test]
fn model_validation_names_the_field() {
    let good = model(1);
    assert_eq!(good.validate(), Ok(()));
    let check = |f: &dyn Fn(&mut Model), field: &str, detail: &str| {
        let mut bad = good.clone();
        f(&mut bad);
        let msg = bad.validate().expect_err(field).to_string();
        assert!(msg.starts_with(field), "{msg:?} should name {field}");
        assert!(msg.contains(detail), "{msg:?} should say {detail}");
    };
    // the format tag is the file's: koopcert-io's tests check it
    check(
        &|m| m.system.x_lb.pop().map_or((), |_| ()),
        "system.x_lb",
        "2 entries",
    );
    check(
        &|m| m.encoder.net.layers[0].weight[1].push(0.5),
        "encoder.net",
        "layer 0 row 1: 3 inputs, expected 2",
    );
    check(
        &|m| m.encoder.net.layers[0].bias.pop().map_or((), |_| ()),
        "encoder.net",
        "biases",
    );
    check(
        &|m| m.encoder.net.layers[1].weight[0][0] = f64::NAN,
        "encoder.net",
        "non-finite",
    );
    check(
        &|m| m.encoder.input_scale[0] = 0.0,
        "encoder.input_scale",
        "positive",
    );
    check(
        &|m| m.decoder.layers.pop().map_or((), |_| ()),
        "decoder",
        "output size 16, expected 2",
    );
    check(
        &|m| {
            if let Clf::Quadratic { n_w, .. } = &mut m.clf {
                *n_w = 3
            }
        },
        "clf.net",
        "expected 18",
    );
    check(
        &|m| {
            if let Clf::Quadratic { gamma, .. } = &mut m.clf {
                *gamma = 0.0
            }
        },
        "clf.gamma",
        "> 0",
    );
    check(
        &|m| m.lifted.k_d[2].pop().map_or((), |_| ()),
        "lifted.k_d",
        "6×6",
    );
    check(
        &|m| m.lifted.b.push(m.lifted.k_d.clone()),
        "lifted.b",
        "2 matrices, expected 1",
    );
    check(
        &|m| m.lifted.b[0][0][0] = f64::INFINITY,
        "lifted.b[0]",
        "finite",
    );
    check(&|m| m.lifted.t = 0.0, "lifted.t", "positive");
    check(&|m| m.system.x_ub[1] = -2.0, "system.x_lb/x_ub", "below");
}

/// The decrease terms of a built CLF agree with the batch tape evaluation.
#[test]
fn clf_terms_on_the_tape() {
    let mut r = rng(8);
    let clf = random_mlp_clf(&mut r, 6, 32, 2, true);
    let lifted = random_lifted(&mut r, 6, 2, 0.005);
    let t = ClfTerms::build(&clf, &lifted);
    let roots = [t.v, t.a, t.b[0], t.b[1]];
    let tape = Tape::new(&t.graph, &roots);
    let xs: Vec<f64> = (0..6 * 200).map(|_| r.random_range(-1.0..1.0)).collect();
    let out = tape.eval_batch(&xs, 6);
    for p in 0..200 {
        let want = t.graph.eval(&roots, &xs[p * 6..p * 6 + 6]);
        assert_eq!(&out[p * 4..p * 4 + 4], &want[..]);
    }
}

/// A random quadratic CLF over `nz` lifted variables with a random origin
/// term M, and its γ and M.
fn clf_with_origin_term(
    rng: &mut rand_chacha::ChaCha8Rng,
    nz: usize,
    width: usize,
) -> (Clf, f64, Vec<Vec<f64>>) {
    use symbolic::nn::OriginQuadratic;
    let Clf::Quadratic {
        gamma, n_w, net, ..
    } = random_quadratic_clf(rng, nz, width, 1)
    else {
        unreachable!("a quadratic CLF")
    };
    let m: Vec<Vec<f64>> = (0..nz)
        .map(|_| (0..nz).map(|_| rng.random_range(-1.0..1.0)).collect())
        .collect();
    let clf = Clf::Quadratic {
        gamma,
        n_w,
        net,
        origin: Some(OriginQuadratic { m: m.clone() }),
    };
    (clf, gamma, m)
}

/// `γ‖z‖² + ‖Mz‖²` computed by hand (the reference for the origin term).
fn origin_quadratic(gamma: f64, m: &[Vec<f64>], z: &[f64]) -> f64 {
    let mz: f64 = m
        .iter()
        .map(|row| row.iter().zip(z).map(|(a, b)| a * b).sum::<f64>().powi(2))
        .sum();
    gamma * z.iter().map(|v| v * v).sum::<f64>() + mz
}

/// `Clf::origin_term_only`: V with the learned term off equals
/// `γ‖z‖² + ‖Mz‖²` computed by hand at random points (and differs from the
/// full V there); the IR builder agrees; CLFs without an origin term have no
/// such part.
#[test]
fn origin_term_only_is_the_riccati_quadratic() {
    let mut rng = rng(71);
    let nz = 4;
    let (full, gamma, m) = clf_with_origin_term(&mut rng, nz, 5);
    let off = full
        .origin_term_only()
        .expect("a quadratic CLF with an origin term");
    let mut g = Graph::with_vars(&["z0", "z1", "z2", "z3"]);
    let zs = g.vars();
    let root = off.build(&mut g, &zs);
    let mut differs = 0;
    for _ in 0..200 {
        let z: Vec<f64> = (0..nz).map(|_| rng.random_range(-2.0..2.0)).collect();
        let want = origin_quadratic(gamma, &m, &z);
        let got = off.eval(&z);
        assert!(
            (got - want).abs() <= 1e-12 * (1.0 + want),
            "{got} vs {want}"
        );
        let ir = g.eval(&[root], &z)[0];
        assert!((ir - want).abs() <= 1e-12 * (1.0 + want), "{ir} vs {want}");
        if (full.eval(&z) - want).abs() > 1e-9 {
            differs += 1;
        }
    }
    assert!(
        differs > 100,
        "the learned term mattered at {differs} of 200 points"
    );
    assert!(random_quadratic_clf(&mut rng, nz, 5, 1)
        .origin_term_only()
        .is_none());
    assert!(random_mlp_clf(&mut rng, nz, 5, 1, true)
        .origin_term_only()
        .is_none());
}

/// `Clf::with_learned_term_scaled`: s = 1 is the CLF itself and s = 0 the
/// learned-term-off CLF, bit for bit; in between only the last layer of the
/// learned term's network changes (by exactly s), the IR builder agrees
/// with the f64 evaluation, and V stays at least γ‖z‖² + ‖Mz‖² (positive
/// definite, the origin term untouched).
#[test]
fn learned_term_scaled_is_a_path_from_the_quadratic_to_v() {
    let mut rng = rng(72);
    let nz = 3;
    let (full, gamma, m) = clf_with_origin_term(&mut rng, nz, 4);
    let Clf::Quadratic { net, .. } = &full else {
        unreachable!("a quadratic CLF")
    };
    assert_eq!(full.with_learned_term_scaled(1.0).as_ref(), Some(&full));
    assert_eq!(
        full.with_learned_term_scaled(0.0),
        full.origin_term_only(),
        "s = 0 is the learned-term-off CLF"
    );
    let s = 0.5;
    let half = full.with_learned_term_scaled(s).expect("an origin term");
    let Clf::Quadratic { net: hnet, .. } = &half else {
        unreachable!("still quadratic")
    };
    let k = net.layers.len() - 1;
    assert_eq!(&hnet.layers[..k], &net.layers[..k], "hidden layers kept");
    for (a, b) in hnet.layers[k]
        .weight
        .iter()
        .flatten()
        .zip(net.layers[k].weight.iter().flatten())
    {
        assert_eq!(*a, s * b);
    }
    for (a, b) in hnet.layers[k].bias.iter().zip(&net.layers[k].bias) {
        assert_eq!(*a, s * b);
    }
    let mut g = Graph::with_vars(&["z0", "z1", "z2"]);
    let zs = g.vars();
    let root = half.build(&mut g, &zs);
    let mut differs = 0;
    for _ in 0..200 {
        let z: Vec<f64> = (0..nz).map(|_| rng.random_range(-2.0..2.0)).collect();
        let quad = origin_quadratic(gamma, &m, &z);
        let v = half.eval(&z);
        assert!(v >= quad - 1e-12 * (1.0 + quad), "{v} < {quad}");
        let ir = g.eval(&[root], &z)[0];
        assert!((ir - v).abs() <= 1e-12 * (1.0 + v), "{ir} vs {v}");
        if (v - full.eval(&z)).abs() > 1e-9 && (v - quad).abs() > 1e-9 {
            differs += 1;
        }
    }
    assert!(
        differs > 100,
        "V_s differed from both ends at {differs} of 200 points"
    );
}
