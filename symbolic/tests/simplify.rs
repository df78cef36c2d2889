//! egg simplification: the simplified expression evaluates to the original's
//! value at random points (bit-for-bit: every rule and fold is exact in f64
//! where the original is finite), never grows, and a zero-bias tanh network
//! loses its `+ 0` and `tanh(0)` terms.

mod common;

use common::*;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use symbolic::nn::{Clf, ClfTerms};
use symbolic::simplify::{from_rec_expr, simplify, to_rec_expr, Limits, Simplified};
use symbolic::{Graph, Id, Op};

fn same(a: f64, b: f64) -> bool {
    a == b || (a.is_nan() && b.is_nan())
}

/// No constant-0 addend or subtrahend, no factor 0 or 1, no tanh/sin/cos/exp
/// of 0 (of any constant if `no_fn_of_const`).
fn assert_clean(g: &Graph, roots: &[Id], no_fn_of_const: bool) {
    let is_c = |id: Id, v: f64| g.node(id).op == Op::constant(v);
    for id in g.reachable(roots) {
        let n = g.node(id);
        let [a, b] = n.args;
        match n.op {
            Op::Add => assert!(
                !is_c(a, 0.0) && !is_c(b, 0.0),
                "x + 0 left: {}",
                g.to_infix(id)
            ),
            Op::Sub => assert!(
                !is_c(a, 0.0) && !is_c(b, 0.0),
                "x - 0 left: {}",
                g.to_infix(id)
            ),
            Op::Mul => assert!(
                !is_c(a, 0.0) && !is_c(b, 0.0) && !is_c(a, 1.0) && !is_c(b, 1.0),
                "x * 0 or x * 1 left: {}",
                g.to_infix(id)
            ),
            Op::Tanh | Op::Sin | Op::Cos | Op::Exp => assert!(
                !(is_c(a, 0.0) || no_fn_of_const && g.node(a).op.const_value().is_some()),
                "function of a constant left: {}",
                g.to_infix(id)
            ),
            _ => {}
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 200, rng_seed: RngSeed::Fixed(1802465137), ..ProptestConfig::default() })]

    #[test]
    fn simplified_expression_has_the_same_values(
        s in steps(), pts in prop::collection::vec(point(), 8)
    ) {
        let (g, root) = build(&s);
        let out = simplify(&g, &[root], &Limits::default());
        prop_assert!(out.report.nodes_after <= out.report.nodes_before);
        for x in &pts {
            let a = g.eval(&[root], x)[0];
            let b = out.graph.eval(&out.roots, x)[0];
            if a.is_finite() {
                prop_assert!(same(a, b), "{a} vs {b} at {x:?}: {} => {}",
                    g.to_infix(root), out.graph.to_infix(out.roots[0]));
            }
        }
    }

    /// Expressions with explicit `+ 0`, `* 1`, `* 0`, `x - x`, `tanh(0)`:
    /// every such term is gone and values are unchanged.
    #[test]
    fn identities_are_removed(s in steps(), x in point()) {
        let (mut g, root) = build(&s);
        let zero = g.constant(0.0);
        let one = g.constant(1.0);
        let t0 = g.tanh(zero);
        let s0 = g.sin(zero);
        let c0 = g.cos(zero);
        let e0 = g.exp(zero);
        let a = g.add(root, t0);
        let b = g.mul(a, c0);
        let c = g.sub(b, s0);
        let d = g.mul(e0, c);
        // x − x of a term defined everywhere (a division by a non-constant
        // would block the rule: the guard cannot see that it never vanishes)
        let x0 = g.var(0);
        let x1 = g.var(1);
        let sx = g.sin(x0);
        let w = g.mul(sx, x1);
        let xx = g.sub(w, w);
        let e = g.add(d, xx);
        let f = g.mul(one, e);
        let h = g.add(zero, f);
        let out = simplify(&g, &[h], &Limits::default());
        assert_clean(&out.graph, &out.roots, false);
        // never larger than the input; not "never larger than `root` alone":
        // tree-cost extraction can split a shared node into `x1*b` and `-x1*b`
        // (seen in CI: 16 nodes for a 15-node root), which costs sharing
        prop_assert!(out.report.nodes_after <= g.count_nodes(&[h]));
        let v0 = g.eval(&[h], &x)[0];
        let v1 = out.graph.eval(&out.roots, &x)[0];
        if v0.is_finite() {
            prop_assert!(same(v0, v1), "{v0} vs {v1}");
        }
    }
}

#[test]
fn inexact_constants_are_not_folded_and_exact_ones_are() {
    let mut g = Graph::with_vars(&["x"]);
    let x = g.var(0);
    let a = g.constant(0.1);
    let b = g.constant(0.2);
    let s = g.add(a, b); // 0.1 + 0.2 is not exact in f64
    let h = g.constant(0.5);
    let q = g.constant(0.25);
    let t = g.add(h, q); // exact: 0.75
    let th = g.tanh(h); // never folded
    let y1 = g.mul(s, x);
    let y2 = g.mul(t, x);
    let y = g.add(y1, y2);
    let r = g.add(y, th);
    let out = simplify(&g, &[r], &Limits::default());
    let consts: Vec<f64> = out
        .graph
        .reachable(&out.roots)
        .iter()
        .filter_map(|&i| out.graph.node(i).op.const_value())
        .collect();
    assert!(consts.contains(&0.75), "0.5 + 0.25 folded: {consts:?}");
    assert!(
        !consts.contains(&(0.1 + 0.2)),
        "0.1 + 0.2 must stay a sum: {consts:?}"
    );
    assert!(consts.contains(&0.1) && consts.contains(&0.2));
    let tanh_kept = out
        .graph
        .reachable(&out.roots)
        .iter()
        .any(|&i| out.graph.node(i).op == Op::Tanh);
    assert!(tanh_kept);
    assert!(!out.report.stop_reason.is_empty());
}

#[test]
fn division_by_a_possibly_zero_term_is_not_dropped() {
    // (1/x) * 0 is undefined at x = 0: the guard keeps it
    let mut g = Graph::with_vars(&["x"]);
    let x = g.var(0);
    let one = g.constant(1.0);
    let zero = g.constant(0.0);
    let inv = g.div(one, x);
    let r = g.mul(inv, zero);
    let out = simplify(&g, &[r], &Limits::default());
    assert!(out
        .graph
        .reachable(&out.roots)
        .iter()
        .any(|&i| out.graph.node(i).op == Op::Div));
    // while (tanh x) * 0 is 0
    let t = g.tanh(x);
    let r2 = g.mul(t, zero);
    let out = simplify(&g, &[r2], &Limits::default());
    assert_eq!(out.graph.node(out.roots[0]).op, Op::constant(0.0));
}

fn encoder_phi_and_e(biases: bool, seed: u64) -> (Graph, Id, Id, Id) {
    let mut r = rng(seed);
    let enc = random_encoder(&mut r, 2, 6, 32, 2, biases);
    let mut g = Graph::with_vars(&["x1", "x2"]);
    let x = g.vars();
    let phi = enc.build(&mut g, &x)[0];
    // E(s ⊙ x) and E(0) built directly
    let scaled: Vec<Id> = x
        .iter()
        .zip(&enc.input_scale)
        .map(|(&xi, &s)| {
            let c = g.constant(s);
            g.mul(c, xi)
        })
        .collect();
    let e_x = enc.net.build(&mut g, &scaled)[0];
    let zeros = vec![g.constant(0.0); 2];
    let e_0 = enc.net.build(&mut g, &zeros)[0];
    (g, phi, e_x, e_0)
}

#[test]
fn zero_bias_encoder_loses_its_zero_terms() {
    let (g, phi, e_x, e_0) = encoder_phi_and_e(false, 11);
    // E(0) of a zero-bias tanh network is exactly 0
    let out = simplify(&g, &[e_0], &Limits::default());
    assert_eq!(out.graph.node(out.roots[0]).op, Op::constant(0.0));
    assert_eq!(out.report.nodes_after, 1);
    // Φ(x) = E(x) − E(0) simplifies to (the simplification of) E(x)
    let sp = simplify(&g, &[phi], &Limits::default());
    let se = simplify(&g, &[e_x], &Limits::default());
    assert_clean(&sp.graph, &sp.roots, true);
    assert_eq!(sp.report.nodes_after, se.report.nodes_after);
    assert!(sp.report.nodes_after < sp.report.nodes_before);
    assert!(!matches!(sp.graph.node(sp.roots[0]).op, Op::Sub));
    for x in [[0.3, -0.7], [1.0, 1.0], [-0.2, 0.05]] {
        let a = g.eval(&[phi], &x)[0];
        assert_eq!(sp.graph.eval(&sp.roots, &x)[0], a);
        assert_eq!(se.graph.eval(&se.roots, &x)[0], a);
    }
}

#[test]
fn zero_bias_mlp_clf_loses_n_of_zero() {
    let mut r = rng(5);
    let clf = random_mlp_clf(&mut r, 4, 6, 1, false);
    let Clf::Mlp { net } = &clf else {
        unreachable!()
    };
    let mut g = Graph::with_vars(&["z0", "z1", "z2", "z3"]);
    let z = g.vars();
    let v = clf.build(&mut g, &z);
    let n_z = net.build(&mut g, &z)[0];
    let sv = simplify(&g, &[v], &Limits::default());
    let sn = simplify(&g, &[n_z], &Limits::default());
    assert_clean(&sv.graph, &sv.roots, true);
    assert_eq!(sv.report.nodes_after, sn.report.nodes_after);
}

#[test]
fn rec_expr_round_trip_keeps_the_dag() {
    let (g, phi, _, _) = encoder_phi_and_e(true, 3);
    let e = to_rec_expr(&g, phi);
    assert_eq!(e.as_ref().len(), g.count_nodes(&[phi]));
    let mut h = Graph::with_vars(g.var_names());
    let r = from_rec_expr(&mut h, &e).unwrap();
    assert_eq!(h.count_nodes(&[r]), g.count_nodes(&[phi]));
    assert_eq!(h.eval(&[r], &[0.4, -0.3]), g.eval(&[phi], &[0.4, -0.3]));
}

/// The CLF decrease condition of a pendulum-size model, in x-coordinates:
/// `V(Φ(x))`, `a(Φ(x))`, `b(Φ(x))` with encoder and CLF 1×6 (N = 6, m = 1).
fn pendulum_condition(biases: bool) -> (Graph, Vec<Id>) {
    let mut r = rng(2024);
    let enc = random_encoder(&mut r, 2, 6, 6, 1, biases);
    let clf = random_quadratic_clf(&mut r, 6, 6, 1);
    let lifted = random_lifted(&mut r, 6, 1, 0.005);
    let terms = ClfTerms::build(&clf, &lifted);
    let mut g = Graph::with_vars(&["x1", "x2"]);
    let x = g.vars();
    let z = enc.build(&mut g, &x);
    let mut roots = vec![terms.v, terms.a];
    roots.extend(&terms.b);
    let roots = g.import(&terms.graph, &roots, &z);
    (g, roots)
}

fn check_values(g: &Graph, roots: &[Id], out: &Simplified) {
    for x in [[0.3, -0.7], [0.9, 0.1], [-0.5, -0.5]] {
        let a = g.eval(roots, &x);
        let b = out.graph.eval(&out.roots, &x);
        for (p, q) in a.iter().zip(&b) {
            assert!(rel_err(*p, *q) < 1e-12, "{p} vs {q}");
        }
    }
}

#[test]
fn pendulum_size_decrease_condition_simplifies() {
    for biases in [true, false] {
        let (g, roots) = pendulum_condition(biases);
        let out = simplify(&g, &roots, &Limits::default());
        eprintln!("pendulum condition (biases {biases}): {:?}", out.report);
        assert!(out.report.nodes_after <= out.report.nodes_before);
        check_values(&g, &roots, &out);
    }
}

/// Figures for the report: a 2×32 network's gradient condition (~20k nodes).
/// `cargo test -p koopcert-symbolic --test simplify -- --ignored --nocapture`
#[test]
#[ignore]
fn scale_figures() {
    let mut r = rng(99);
    let enc = random_encoder(&mut r, 4, 8, 32, 2, true);
    let clf = random_mlp_clf(&mut r, 8, 32, 2, true);
    let lifted = random_lifted(&mut r, 8, 2, 0.005);
    let terms = ClfTerms::build(&clf, &lifted);
    let mut g = Graph::with_vars(&["x1", "x2", "x3", "x4"]);
    let x = g.vars();
    let z = enc.build(&mut g, &x);
    let mut roots = vec![terms.v, terms.a];
    roots.extend(&terms.b);
    let roots = g.import(&terms.graph, &roots, &z);
    for limits in [
        Limits::default(),
        Limits {
            iterations: 3,
            ..Limits::default()
        },
    ] {
        let out = simplify(&g, &roots, &limits);
        eprintln!("cartpole-size condition, {limits:?}: {:?}", out.report);
        for xv in [[0.3, -0.7, 0.1, 0.2], [0.9, 0.1, -0.4, 0.0]] {
            let a = g.eval(&roots, &xv);
            let b = out.graph.eval(&out.roots, &xv);
            for (p, q) in a.iter().zip(&b) {
                assert!(rel_err(*p, *q) < 1e-12, "{p} vs {q}");
            }
        }
    }
}
