//! Derivative nodes (`Graph::grad`, `Graph::jvp`) against central finite
//! differences, on random expression DAGs and on tanh-network shapes
//! (encoder Φ, quadratic and MLP CLFs, the decrease terms a and b).

mod common;

use common::*;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use rand::RngExt;
use symbolic::nn::{mat_vec, ClfTerms};
use symbolic::{Graph, Id, Tape};

/// Tolerance on the mixed relative error of derivatives.
const TOL: f64 = 1e-6;

fn check_grad_and_jvp(
    g: &mut Graph,
    root: Id,
    x: &[f64],
    dir: &[f64],
) -> Result<(), TestCaseError> {
    let vars = g.vars();
    let grad = g.grad(root, &vars);
    let dir_ids: Vec<Id> = dir.iter().map(|&d| g.constant(d)).collect();
    let jvp = g.jvp(&[root], &vars, &dir_ids)[0];
    let tape = Tape::new(g, &[root]);
    let f = |y: &[f64]| tape.eval(y)[0];
    let fx = f(x);
    prop_assume!(fx.is_finite() && fx.abs() < 1e6);
    let gv = g.eval(&grad, x);
    for (i, &gi) in gv.iter().enumerate() {
        let mut e = vec![0.0; x.len()];
        e[i] = 1.0;
        let fd = fd5(&f, x, &e, 1e-3);
        prop_assert!(
            rel_err(gi, fd) < TOL,
            "d/dx{i}: grad {gi} vs fd {fd} (rel {:e}) for {}",
            rel_err(gi, fd),
            g.to_infix(root)
        );
    }
    let jv = g.eval(&[jvp], x)[0];
    let fd = fd5(&f, x, dir, 1e-3);
    prop_assert!(
        rel_err(jv, fd) < TOL,
        "jvp {jv} vs fd {fd} for {}",
        g.to_infix(root)
    );
    let dot: f64 = gv.iter().zip(dir).map(|(a, b)| a * b).sum();
    prop_assert!(rel_err(jv, dot) < 1e-12, "jvp {jv} vs grad·dir {dot}");
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, rng_seed: RngSeed::Fixed(1802465137), ..ProptestConfig::default() })]

    #[test]
    fn random_expressions_grad_and_jvp_match_finite_differences(
        s in steps(), x in point(), dir in prop::collection::vec(-1.0f64..1.0, NV)
    ) {
        let (mut g, root) = build(&s);
        check_grad_and_jvp(&mut g, root, &x, &dir)?;
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, rng_seed: RngSeed::Fixed(1802465138), ..ProptestConfig::default() })]

    /// V(Φ(x)) for a 2-state encoder 2×32 → N = 6 and a quadratic CLF 1×6:
    /// gradient and JVP in x-coordinates.
    #[test]
    fn network_composition_grad_matches_finite_differences(
        seed in any::<u64>(), x in prop::collection::vec(-1.0f64..1.0, 2),
        dir in prop::collection::vec(-1.0f64..1.0, 2), biases in any::<bool>()
    ) {
        let mut r = rng(seed);
        let enc = random_encoder(&mut r, 2, 6, 32, 2, biases);
        let clf = random_quadratic_clf(&mut r, 6, 6, 1);
        let mut g = Graph::with_vars(&["x1", "x2"]);
        let xs = g.vars();
        let z = enc.build(&mut g, &xs);
        let v = clf.build(&mut g, &z);
        check_grad_and_jvp(&mut g, v, &x, &dir)?;
    }

    /// `a = ∇V·Az` and `b_i = ∇V·Q_i z` from `ClfTerms` against finite
    /// differences of the reference evaluator `Clf::eval` along `Az`, `Q_i z`.
    #[test]
    fn clf_decrease_terms_match_finite_differences_along_the_flow(
        seed in any::<u64>(), quadratic in any::<bool>(), biases in any::<bool>()
    ) {
        let mut r = rng(seed);
        let nz = 6;
        let clf = if quadratic {
            random_quadratic_clf(&mut r, nz, 6, 1)
        } else {
            random_mlp_clf(&mut r, nz, 32, 2, biases)
        };
        let lifted = random_lifted(&mut r, nz, 2, 0.01);
        let terms = ClfTerms::build(&clf, &lifted);
        let z: Vec<f64> = (0..nz).map(|_| r.random_range(-1.0..1.0)).collect();
        let f = |y: &[f64]| clf.eval(y);
        let az = mat_vec(&lifted.a_matrix(), &z);
        let vals = terms.graph.eval(&[terms.v, terms.a, terms.b[0], terms.b[1]], &z);
        prop_assert!(rel_err(vals[0], clf.eval(&z)) < 1e-12);
        let fd = fd5(&f, &z, &az, 1e-3);
        prop_assert!(rel_err(vals[1], fd) < TOL, "a {} vs fd {fd}", vals[1]);
        for (i, q) in lifted.q_matrices().iter().enumerate() {
            let qz = mat_vec(q, &z);
            let fd = fd5(&f, &z, &qz, 1e-3);
            prop_assert!(rel_err(vals[2 + i], fd) < TOL, "b{i} {} vs fd {fd}", vals[2 + i]);
        }
    }
}

/// The gradient of a 2×32 MLP CLF shares subexpressions: its DAG stays
/// within a small multiple of V's own size (tree expansion would be exponential).
#[test]
fn gradient_dag_of_a_network_stays_linear_in_size() {
    let mut r = rng(7);
    let clf = random_mlp_clf(&mut r, 4, 32, 2, true);
    let mut g = Graph::with_vars(&["z0", "z1", "z2", "z3"]);
    let z = g.vars();
    let v = clf.build(&mut g, &z);
    let nv = g.count_nodes(&[v]);
    let grad = g.grad(v, &z);
    let ng = g.count_nodes(&grad);
    assert!(ng < 6 * nv, "gradient has {ng} nodes for V's {nv}");
}
