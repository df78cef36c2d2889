//! The lemma behind the plant laws (docs/closed-loop.md, "The plant laws"):
//! when Sontag's or Lin–Sontag's formula is applied to the plant's own Lie
//! derivatives `a = ∇W·f`, `b = ∇W·G`, then `Ẇ = a + b·u` exactly, and each
//! decrease disjunct (`a < 0`, `a² − ū² s < 0`, `a − ū‖b‖ < 0`) implies
//! `Ẇ < 0`. Checked on the runtime's own f64 helpers (what the crate runs),
//! at seeded random `(a, b, ū)` and at the IR forms of [`ControlLaw`].

use proptest::prelude::*;
use symbolic::plant::ControlLaw;
use symbolic::{Graph, Tape};

fn norm(b: &[f64]) -> f64 {
    b.iter().map(|t| t * t).sum::<f64>().sqrt()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p * q).sum()
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 4000, ..ProptestConfig::default() })]

    /// Lin–Sontag: wherever `a < ū‖b‖` (with a margin far above rounding),
    /// `a + b·u < 0` and `‖u‖ ≤ ū`.
    #[test]
    fn lin_sontag_decreases_wherever_a_disjunct_holds(
        a in -10.0f64..10.0,
        b in proptest::collection::vec(-5.0f64..5.0, 1..4),
        u_bar in 0.05f64..20.0,
    ) {
        let nb = norm(&b);
        prop_assume!(a < u_bar * nb - 1e-9 * (1.0 + a.abs() + u_bar * nb));
        let mut u = vec![0.0; b.len()];
        runtime::lin_sontag_into(a, &b, u_bar, &mut u);
        let wdot = a + dot(&b, &u);
        prop_assert!(wdot < 0.0, "a = {a}, b = {b:?}, ū = {u_bar}: Ẇ = {wdot}, u = {u:?}");
        prop_assert!(norm(&u) <= u_bar * (1.0 + 1e-12), "‖u‖ = {} > ū = {u_bar}", norm(&u));
    }

    /// Sontag: wherever `a < 0` or `b ≠ 0`, `a + b·u < 0`; the plant law's
    /// disjuncts imply one of the two for any ū > 0.
    #[test]
    fn sontag_decreases_wherever_a_is_negative_or_b_nonzero(
        a in -10.0f64..10.0,
        b in proptest::collection::vec(-5.0f64..5.0, 1..4),
    ) {
        let nb = norm(&b);
        prop_assume!(a < -1e-12 || nb > 1e-3);
        let mut u = vec![0.0; b.len()];
        runtime::sontag_into(a, &b, &mut u);
        let wdot = a + dot(&b, &u);
        prop_assert!(wdot < 0.0, "a = {a}, b = {b:?}: Ẇ = {wdot}");
    }

    /// Where `a ≥ ū‖b‖`, no input with `‖u‖ ≤ ū` decreases W (the
    /// confirmation of a plant law's counterexample), the deployed one included.
    #[test]
    fn no_admissible_input_decreases_where_a_exceeds_the_bound(
        excess in 0.0f64..10.0,
        b in proptest::collection::vec(-5.0f64..5.0, 1..4),
        u_bar in 0.05f64..20.0,
    ) {
        let a = u_bar * norm(&b) + excess;
        let mut u = vec![0.0; b.len()];
        runtime::lin_sontag_into(a, &b, u_bar, &mut u);
        let wdot = a + dot(&b, &u);
        prop_assert!(wdot >= -1e-12 * (1.0 + a), "Ẇ = {wdot}");
    }
}

/// The IR forms that the prover reads for a plant law equal the runtime's
/// helpers: `Ẇ = a + b·k(a, b)` evaluated from [`ControlLaw::build_forms`]
/// on the plant law is negative wherever `a < ū‖b‖`.
#[test]
fn ir_forms_of_the_plant_law_match_the_runtime() {
    let mut g = Graph::with_vars(&["a", "b0", "b1"]);
    let v = g.vars();
    let forms = ControlLaw::PlantLinSontag.build_forms(&mut g, v[0], &v[1..], 1.5);
    let mut roots = forms[0].clone();
    roots.extend(&forms[1]);
    let tape = Tape::new(&g, &roots);
    let mut checked = 0;
    for i in 0..41 {
        for j in 0..41 {
            let a = -4.0 + 0.2 * i as f64;
            let b = [-2.0 + 0.1 * j as f64, 0.3];
            let out = tape.eval(&[a, b[0], b[1]]);
            let k = if a <= 0.0 { &out[..2] } else { &out[2..] };
            let mut u = [0.0; 2];
            runtime::lin_sontag_into(a, &b, 1.5, &mut u);
            if a < 1.5 * norm(&b) - 1e-9 {
                for (p, q) in k.iter().zip(&u) {
                    assert!(
                        (p - q).abs() <= 1e-12 * (1.0 + q.abs()),
                        "a = {a}, b = {b:?}: IR {p}, runtime {q}"
                    );
                }
                assert!(a + dot(&b, k) < 0.0);
                checked += 1;
            }
        }
    }
    assert!(checked > 500, "{checked}");
}
