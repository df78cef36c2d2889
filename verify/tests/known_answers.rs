//! Known answers: linear plants with quadratic Lyapunov functions from the
//! Lyapunov equation are proved; wrong P, singular encoders and odd CLFs are
//! refuted with counterexamples that an independent f64 reference confirms.

mod common;

use std::collections::BTreeMap;

use common::{eye, in_region, linear_model, lyapunov, reference};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::Model;
use symbolic::nn::{Activation, Clf, Dense, Mlp};
use verify::check::check_certificate;
use verify::prover::{LeafStatus, Verdict};
use verify::{prove, Certificate, Conditions, ProverConfig, Region};

fn cfg() -> ProverConfig {
    ProverConfig {
        max_boxes: 200_000,
        min_width: 1e-4,
        ..ProverConfig::default()
    }
}

/// Prove the conditions of `m` over its region with [`cfg`].
fn prove_model(m: &Model) -> verify::ProofResult {
    prove(
        &Conditions::build(m, true),
        &Region::from_model(m),
        &cfg(),
        None,
    )
}

fn stable_a() -> Vec<Vec<f64>> {
    vec![vec![0.0, 1.0], vec![-2.0, -1.0]]
}

fn zero2() -> Vec<Vec<f64>> {
    vec![vec![0.0; 2]; 2]
}

/// Every proved leaf's recorded bounds hold at sampled points (independent reference).
fn assert_leaf_bounds_hold(m: &Model, res: &verify::ProofResult, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut checked = 0;
    for leaf in &res.leaves {
        if let LeafStatus::Proved(p) = leaf.status {
            for _ in 0..4 {
                let x: Vec<f64> = leaf
                    .lo
                    .iter()
                    .zip(&leaf.hi)
                    .map(|(&l, &h)| rng.random_range(l..=h))
                    .collect();
                let (v, dec) = reference(m, &x);
                assert!(
                    v >= p.v_lower - 1e-9,
                    "V = {v} below the proved bound {} at {x:?}",
                    p.v_lower
                );
                assert!(
                    dec < 0.0,
                    "decrease value {dec} >= 0 at {x:?} in a proved leaf"
                );
                checked += 1;
            }
        }
    }
    assert!(checked > 0);
}

#[test]
fn stable_linear_plant_with_lyapunov_p_is_proved_and_rechecked() {
    let a = stable_a();
    let p = lyapunov(&a, &eye(2));
    // independent check of the solve: AᵀP + PA + I = 0
    for i in 0..2 {
        for j in 0..2 {
            let r: f64 = (0..2)
                .map(|k| a[k][i] * p[k][j] + p[i][k] * a[k][j])
                .sum::<f64>()
                + if i == j { 1.0 } else { 0.0 };
            assert!(r.abs() < 1e-12);
        }
    }
    let m = linear_model(&a, &p, &zero2(), 1.0, 0.1);
    koopcert_io::model::validate(&m).unwrap();
    let c = Conditions::build(&m, true);
    let res = prove(&c, &Region::from_model(&m), &cfg(), None);
    assert_eq!(res.verdict, Verdict::Proved, "{:?}", res.verdict);
    assert!(res.stats.proved_leaves > 0 && res.stats.excluded_leaves > 0);
    let margins = &res.margins;
    assert!(margins.v_lower_min.unwrap() > 0.0);
    // a margin can't exceed the sampled minimum of V on R
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..2000 {
        let x = [rng.random_range(-1.0..=1.0), rng.random_range(-1.0..=1.0)];
        if in_region(&m, &x) {
            assert!(reference(&m, &x).0 >= margins.v_lower_min.unwrap() - 1e-12);
        }
    }
    assert_leaf_bounds_hold(&m, &res, 2);

    // the certificate re-checks independently
    let bytes = serde_json::to_vec(&koopcert_io::model::ModelFile::from(&m)).unwrap();
    let cert = Certificate::new(&m, &bytes, &c, &res, &cfg());
    let rep = check_certificate(&cert, &m, &bytes);
    assert!(rep.confirmed, "{:?}", rep.problems);
    assert_eq!(
        rep.stated_argument_ok + rep.needed_local_split + rep.excluded_ok,
        res.leaves.len()
    );
}

#[test]
fn wrong_p_is_refuted_with_a_real_counterexample() {
    // A is stable but P = I is not a Lyapunov matrix: A + Aᵀ has a positive eigenvalue.
    let a = vec![vec![-1.0, 3.0], vec![0.0, -1.0]];
    let m = linear_model(&a, &eye(2), &zero2(), 1.0, 0.1);
    let c = Conditions::build(&m, true);
    let res = prove(&c, &Region::from_model(&m), &cfg(), None);
    let Verdict::Counterexample(cexs) = &res.verdict else {
        panic!("expected a counterexample, got {:?}", res.verdict)
    };
    assert!(!cexs.is_empty());
    for cx in cexs {
        assert!(in_region(&m, &cx.x));
        assert!(cx.decrease_fails);
        // independent: a = xᵀ(A + Aᵀ)x ≥ 0 with B = 0
        let (x1, x2) = (cx.x[0], cx.x[1]);
        let quad = -2.0 * x1 * x1 + 6.0 * x1 * x2 - 2.0 * x2 * x2;
        assert!(quad >= 0.0, "not a violation: {quad}");
        assert!(reference(&m, &cx.x).1 >= -1e-9);
    }
    // the true Lyapunov matrix for the same A is proved
    let p = lyapunov(&a, &eye(2));
    let m2 = linear_model(&a, &p, &zero2(), 1.0, 0.1);
    let res2 = prove_model(&m2);
    assert_eq!(res2.verdict, Verdict::Proved);

    // and a counterexample certificate re-checks
    let bytes = serde_json::to_vec(&koopcert_io::model::ModelFile::from(&m)).unwrap();
    let cert = Certificate::new(&m, &bytes, &c, &res, &cfg());
    let rep = check_certificate(&cert, &m, &bytes);
    assert!(
        rep.confirmed && rep.counterexamples_ok == cexs.len(),
        "{:?}",
        rep.problems
    );
}

#[test]
fn input_bound_matters_unstable_plant_with_bilinear_input() {
    // A unstable (eigenvalues 0.3 ± i); B_1 = T·I so b = 2V and the condition is
    // that A − ū I is stable in the P-norm. P solves the Lyapunov equation of A − I.
    let a = vec![vec![0.3, 1.0], vec![-1.0, 0.3]];
    let shifted = vec![vec![-0.7, 1.0], vec![-1.0, -0.7]];
    let p = lyapunov(&shifted, &eye(2));
    let ok = linear_model(&a, &p, &eye(2), 1.0, 0.1);
    let res = prove_model(&ok);
    assert_eq!(res.verdict, Verdict::Proved, "{:?}", res.verdict);
    assert!(
        res.stats
            .arguments
            .keys()
            .any(|k| !k.starts_with("V>0") && !k.starts_with("a<0")),
        "needs a disjunct other than a < 0: {:?}",
        res.stats.arguments
    );
    assert_leaf_bounds_hold(&ok, &res, 3);

    let weak = linear_model(&a, &p, &eye(2), 0.2, 0.1);
    let res = prove_model(&weak);
    let Verdict::Counterexample(cexs) = &res.verdict else {
        panic!("{:?}", res.verdict)
    };
    for cx in cexs {
        assert!(reference(&weak, &cx.x).1 >= -1e-9 && in_region(&weak, &cx.x));
    }
}

/// Input-affine lifted model `ż = A z + q u` with a saddle A (eigenvalues ±1)
/// and q = e2: the Lyapunov matrix P of the closed loop `A − q K`
/// (K = [3, 2]) is a CLF whenever ū ≥ max_X |Kz| = 5, since
/// `a − ū|b| ≤ a + b·(−Kz) = −‖z‖²`. Proved with ū = 6 (leaf bounds checked
/// by the independent reference, which applies the offset q itself);
/// refuted with real counterexamples when ū = 0.05 or when the input-affine
/// column is dropped (pure bilinear model with B = 0: the saddle's drift
/// must then decrease V on its own).
#[test]
fn input_affine_model_known_answers() {
    let a = vec![vec![0.0, 1.0], vec![1.0, 0.0]];
    let a_cl = vec![vec![0.0, 1.0], vec![-2.0, -2.0]];
    let p = lyapunov(&a_cl, &eye(2));
    let with_offset = |u_bar: f64, affine: bool| -> Model {
        let mut m = linear_model(&a, &p, &zero2(), u_bar, 0.1);
        if affine {
            m.lifted.c = vec![vec![0.0, m.lifted.t]];
        }
        koopcert_io::model::validate(&m).unwrap();
        m
    };
    let ok = with_offset(6.0, true);
    let res = prove_model(&ok);
    assert_eq!(res.verdict, Verdict::Proved, "{:?}", res.verdict);
    assert_leaf_bounds_hold(&ok, &res, 4);
    // the certificate re-checks from the model file, offsets included
    let bytes = serde_json::to_vec(&koopcert_io::model::ModelFile::from(&ok)).unwrap();
    let c = Conditions::build(&ok, true);
    let cert = Certificate::new(&ok, &bytes, &c, &res, &cfg());
    let rep = check_certificate(&cert, &ok, &bytes);
    assert!(rep.confirmed, "{:?}", rep.problems);

    for (u_bar, affine) in [(0.05, true), (6.0, false)] {
        let bad = with_offset(u_bar, affine);
        let res = prove_model(&bad);
        let Verdict::Counterexample(cexs) = &res.verdict else {
            panic!("ū = {u_bar}, affine = {affine}: {:?}", res.verdict)
        };
        assert!(!cexs.is_empty());
        for cx in cexs {
            assert!(in_region(&bad, &cx.x));
            assert!(
                reference(&bad, &cx.x).1 >= -1e-9,
                "ū = {u_bar}, affine = {affine}: not a violation at {:?}",
                cx.x
            );
        }
    }
}

#[test]
fn singular_encoder_is_never_proved() {
    let a = stable_a();
    let p = lyapunov(&a, &eye(2));
    let mut m = linear_model(&a, &p, &zero2(), 1.0, 0.1);
    // z = (x1 + x2, x1 + x2): Φ(x) = 0 on the line x1 = −x2, so V = 0 there.
    // V = 0 exactly cannot be certified as a violation by outward-rounded
    // intervals (the enclosure always contains small positive values), so the
    // honest answer is `unknown` with f64 candidates on that line.
    m.encoder.net.layers[0].weight = vec![vec![1.0, 1.0], vec![1.0, 1.0]];
    let budget = ProverConfig {
        max_boxes: 20_000,
        ..cfg()
    };
    let res = prove(
        &Conditions::build(&m, true),
        &Region::from_model(&m),
        &budget,
        None,
    );
    assert_ne!(res.verdict, Verdict::Proved);
    assert!(!res.candidates.is_empty());
    let on_line = res
        .candidates
        .iter()
        .filter(|x| reference(&m, x).0 <= 0.0)
        .count();
    assert!(on_line > 0, "no candidate with V <= 0");
}

#[test]
fn odd_mlp_clf_is_never_proved() {
    // The paper's trap: a zero-bias tanh MLP is odd, V(−z) = −V(z).
    let a = stable_a();
    let p = lyapunov(&a, &eye(2));
    let mut m = linear_model(&a, &p, &zero2(), 1.0, 0.1);
    m.clf = Clf::Mlp {
        net: Mlp {
            layers: vec![
                Dense {
                    weight: vec![vec![0.7, -0.4], vec![0.2, 0.9], vec![-0.5, 0.3]],
                    bias: vec![0.0; 3],
                    activation: Activation::Tanh,
                },
                Dense {
                    weight: vec![vec![1.0, 0.5, -0.8]],
                    bias: vec![0.0],
                    activation: Activation::Linear,
                },
            ],
        },
    };
    m.metrics = BTreeMap::new();
    let res = prove_model(&m);
    let Verdict::Counterexample(cexs) = &res.verdict else {
        panic!("{:?}", res.verdict)
    };
    for cx in cexs {
        let (v, dec) = reference(&m, &cx.x);
        assert!(in_region(&m, &cx.x));
        assert!((cx.positivity_fails && v <= 1e-12) || (cx.decrease_fails && dec >= -1e-9));
    }
}

#[test]
fn verdict_and_leaves_do_not_depend_on_threads() {
    let a = vec![vec![0.3, 1.0], vec![-1.0, 0.3]];
    let p = lyapunov(&[vec![-0.7, 1.0], vec![-1.0, -0.7]], &eye(2));
    let m = linear_model(&a, &p, &eye(2), 1.0, 0.1);
    let c = Conditions::build(&m, true);
    let r = Region::from_model(&m);
    let one = prove(
        &c,
        &r,
        &ProverConfig {
            threads: 1,
            chunk: 7,
            ..cfg()
        },
        None,
    );
    let two = prove(
        &c,
        &r,
        &ProverConfig {
            threads: 2,
            chunk: 1000,
            ..cfg()
        },
        None,
    );
    assert_eq!(one.verdict, two.verdict);
    assert_eq!(one.leaves, two.leaves);
}

#[test]
fn box_budget_gives_unknown_with_candidates_never_proved() {
    let a = vec![vec![-1.0, 3.0], vec![0.0, -1.0]];
    let p = lyapunov(&a, &eye(2));
    let m = linear_model(&a, &p, &zero2(), 1.0, 0.1);
    let c = Conditions::build(&m, true);
    let res = prove(
        &c,
        &Region::from_model(&m),
        &ProverConfig {
            max_boxes: 3,
            ..cfg()
        },
        None,
    );
    assert!(
        matches!(res.verdict, Verdict::Unknown(_)),
        "{:?}",
        res.verdict
    );
    assert!(res.stats.unresolved_leaves > 0);
}
