//! The closed-loop decrease root `a − ū‖b‖₂` is enclosed soundly on random
//! boxes, with and without the bound along the direction of b at the box's
//! centre (`ClosedLoopConditions::norm_upper_along_centre`): every upper
//! bound is at least the largest f64 value of the root at dense samples of
//! the box, and the directional bound is tighter than the root's own affine
//! form on many boxes (so it is used, not just sound).
//!
//! Fixtures: `verify/benches/fixtures/hcw` (4 states, 2 inputs, so
//! `‖b‖ = sqrt(b₁² + b₂²)`) and `verify/benches/fixtures/pendulum` (2 states,
//! 1 input, `‖b‖ = |b|`), each on its own plant with the default law (the
//! plant's a, b), and HCW with the lifted model's a, b (`--law lin-sontag`).

use std::path::PathBuf;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::plant::{ControlLaw, CL_LIFT_NORM};
use symbolic::Interval;
use verify::affine::{form_range, AffineScratch};
use verify::closed_loop::ClosedLoopConditions;

fn conditions(fixture: &str, law: ControlLaw) -> (ClosedLoopConditions, Vec<f64>, Vec<f64>) {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("verify/benches/fixtures")
        .join(fixture)
        .join("model.json");
    let model = koopcert_io::load_model(&path).expect("fixture model").0;
    let spec = frontend::closed_loop::spec_of_model(&model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant");
    let cond = ClosedLoopConditions::build(&model, plant, law).expect("conditions");
    (cond, model.system.x_lb.clone(), model.system.x_ub.clone())
}

/// Over `boxes` random boxes of X (side 2⁻ᵏ of X's, k = 2 … 7), returns how
/// many had a finite directional bound and how many of those were tighter
/// than the root's own affine range; panics on any unsound bound.
fn check(fixture: &str, law: ControlLaw, boxes: usize, seed: u64) -> (usize, usize) {
    let (cond, lo, hi) = conditions(fixture, law);
    let n = lo.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut finite, mut tighter) = (0, 0);
    let mut s = AffineScratch::default();
    for _ in 0..boxes {
        let k = rng.random_range(2..8);
        let b: Vec<Interval> = (0..n)
            .map(|i| {
                let w = (hi[i] - lo[i]) / f64::from(1u32 << k);
                let a = rng.random_range(lo[i]..hi[i] - w);
                Interval { lo: a, hi: a + w }
            })
            .collect();
        let enc = cond.enclose_with(&b, &mut s);
        let along = cond.norm_upper_along_centre(&s);
        let own = form_range(cond.affine_tape.root_form(&s, CL_LIFT_NORM)).hi;
        // the largest value of a − ū‖b‖ at 400 points of the box (corners
        // of a grid and uniform points), f64
        let mut max = f64::NEG_INFINITY;
        for p in 0..400 {
            let x: Vec<f64> = b
                .iter()
                .enumerate()
                .map(|(d, i)| match p {
                    // the box's corners (all 2ⁿ of them for n ≤ 4)
                    0..16 if (p >> d) & 1 == 0 => i.lo,
                    0..16 => i.hi,
                    _ => rng.random_range(i.lo..=i.hi),
                })
                .collect();
            let v = cond.values(&x)[CL_LIFT_NORM];
            if v.is_finite() {
                max = max.max(v);
            }
        }
        let slack = 1e-9 * (1.0 + max.abs());
        assert!(
            enc.iv[CL_LIFT_NORM].hi >= max - slack,
            "{fixture}: enclosure {:?} below the sampled max {max} on {b:?}",
            enc.iv[CL_LIFT_NORM]
        );
        if along.is_finite() {
            finite += 1;
            assert!(
                along >= max - slack,
                "{fixture}: directional bound {along} below the sampled max {max} on {b:?}"
            );
            if along < own {
                tighter += 1;
            }
        }
    }
    (finite, tighter)
}

#[test]
fn two_input_decrease_bound_is_sound_and_used() {
    let (finite, tighter) = check("hcw", ControlLaw::PlantLinSontag, 300, 13);
    assert!(
        finite > 250,
        "finite directional bounds on {finite} of 300 boxes"
    );
    assert!(
        tighter > finite / 2,
        "tighter than the root's own form on {tighter} of {finite} boxes"
    );
}

#[test]
fn one_input_decrease_bound_is_sound_and_used() {
    let (finite, tighter) = check("pendulum", ControlLaw::PlantLinSontag, 300, 14);
    assert!(
        finite > 250,
        "finite directional bounds on {finite} of 300 boxes"
    );
    assert!(
        tighter > 0,
        "tighter than the root's own form on {tighter} of {finite} boxes"
    );
}

#[test]
fn lifted_law_decrease_bound_is_sound() {
    let (finite, tighter) = check("hcw", ControlLaw::LinSontag, 200, 15);
    assert!(
        finite > 150,
        "finite directional bounds on {finite} of 200 boxes"
    );
    assert!(
        tighter > 0,
        "tighter than the root's own form on {tighter} of {finite} boxes"
    );
}
