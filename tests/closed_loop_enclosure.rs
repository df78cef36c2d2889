//! The closed-loop decrease root `a − ū‖b‖₂` is enclosed soundly on random
//! boxes, with and without the bound along the direction of b at the box's
//! centre (`ClosedLoopConditions::norm_upper_along_centre`): every upper
//! bound is at least the largest f64 value of the root at dense samples of
//! the box, and the directional bound is tighter than the root's own affine
//! form on many boxes (so it is used, not just sound). The same for the
//! default bound, the least over multipliers `‖t‖ ≤ ū`
//! (`norm_upper_best_multiplier`), which must also be at most the centre
//! direction's bound and `a`'s own upper bound, and lower than the centre
//! direction's on some boxes; with one input it must be the least over a
//! dense grid of multipliers.
//!
//! Fixtures: `verify/benches/fixtures/hcw` (4 states, 2 inputs, so
//! `‖b‖ = sqrt(b₁² + b₂²)`) and `verify/benches/fixtures/pendulum` (2 states,
//! 1 input, `‖b‖ = |b|`), each on its own plant with the default law (the
//! plant's a, b), and HCW with the lifted model's a, b (`--law lin-sontag`).

use std::path::PathBuf;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::plant::{ControlLaw, CL_LIFT_A, CL_LIFT_NORM, CL_NUM};
use symbolic::Interval;
use verify::affine::{combination_upper, form_range, AffineScratch};
use verify::closed_loop::{form_range_on_parts, ClosedLoopConditions};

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

/// A random box of X with sides `2⁻ᵏ` of X's (all of X when `k = 0`).
fn random_box(rng: &mut ChaCha8Rng, lo: &[f64], hi: &[f64], k: u32) -> Vec<Interval> {
    (0..lo.len())
        .map(|i| {
            let w = (hi[i] - lo[i]) / f64::from(1u32 << k);
            let a = if k == 0 {
                lo[i]
            } else {
                rng.random_range(lo[i]..hi[i] - w)
            };
            Interval { lo: a, hi: a + w }
        })
        .collect()
}

/// Over `boxes` random boxes of X (side 2⁻ᵏ of X's, k = 2 … 7), returns how
/// many had a finite directional bound, how many of those were tighter
/// than the root's own affine range, and on how many the best multiplier's
/// bound was below the centre direction's; panics on any unsound bound.
fn check(fixture: &str, law: ControlLaw, boxes: usize, seed: u64) -> (usize, usize, usize) {
    let (cond, lo, hi) = conditions(fixture, law);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (mut finite, mut tighter, mut below_centre) = (0, 0, 0);
    let mut s = AffineScratch::default();
    for _ in 0..boxes {
        let k = rng.random_range(2..8);
        let b = random_box(&mut rng, &lo, &hi, k);
        let enc = cond.enclose_with(&b, &mut s);
        let along = cond.norm_upper_along_centre(&s);
        let best = cond.norm_upper_best_multiplier(&s);
        let own = form_range(cond.affine_tape.root_form(&s, CL_LIFT_NORM)).hi;
        let own_a = form_range(cond.affine_tape.root_form(&s, CL_LIFT_A)).hi;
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
        if best.is_finite() {
            assert!(
                best >= max - slack,
                "{fixture}: best-multiplier bound {best} below the sampled max {max} on {b:?}"
            );
            // (`t = 0` adds the rounding of `a_k − 0·b_k` to a's own range)
            let ulps = 1e-12 * (1.0 + best.abs());
            assert!(
                (along.is_nan() || best <= along) && best <= own_a + ulps,
                "{fixture}: best-multiplier bound {best} above the centre direction's {along} or a's {own_a}"
            );
            if best < along {
                below_centre += 1;
            }
        }
    }
    (finite, tighter, below_centre)
}

#[test]
fn two_input_decrease_bound_is_sound_and_used() {
    let (finite, tighter, below_centre) = check("hcw", ControlLaw::PlantLinSontag, 300, 13);
    assert!(
        below_centre > 100,
        "best multiplier below the centre direction's bound on only {below_centre} boxes"
    );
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
    let (finite, tighter, below_centre) = check("pendulum", ControlLaw::PlantLinSontag, 300, 14);
    assert!(
        below_centre > 50,
        "best multiplier below the centre direction's bound on only {below_centre} boxes"
    );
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
    let (finite, tighter, below_centre) = check("hcw", ControlLaw::LinSontag, 200, 15);
    assert!(
        below_centre > 50,
        "best multiplier below the centre direction's bound on only {below_centre} boxes"
    );
    assert!(
        finite > 150,
        "finite directional bounds on {finite} of 200 boxes"
    );
    assert!(
        tighter > 0,
        "tighter than the root's own form on {tighter} of {finite} boxes"
    );
}

/// With one input the bound is convex and piecewise linear in the scalar
/// multiplier, so the line search over its kinks must find the least value
/// over a dense grid of multipliers in `[−ū, ū]` (up to rounding), on boxes
/// of every size, including ones that straddle `b = 0`.
#[test]
fn one_input_best_multiplier_is_the_least_over_a_grid() {
    let (cond, lo, hi) = conditions("pendulum", ControlLaw::PlantLinSontag);
    let u_bar = cond.ir.u_bar;
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    let mut s = AffineScratch::default();
    let mut below_both_ends = 0;
    for _ in 0..200 {
        let k = rng.random_range(2..9);
        let b = random_box(&mut rng, &lo, &hi, k);
        cond.enclose_with(&b, &mut s);
        let best = cond.norm_upper_best_multiplier(&s);
        let a = cond.affine_tape.root_form(&s, CL_LIFT_A);
        let bj = cond.affine_tape.root_form(&s, CL_NUM);
        let reach = u_bar * (1.0 - 1e-12);
        let grid: Vec<f64> = (0..=4000)
            .map(|i| {
                let t = -reach + 2.0 * reach * f64::from(i) / 4000.0;
                combination_upper(a, &[bj], &[t])
            })
            .collect();
        let least = grid.iter().copied().fold(f64::INFINITY, f64::min);
        assert!(
            best <= least + 1e-12 * (1.0 + least.abs()),
            "line search {best} above the grid's least {least} on {b:?}"
        );
        if best < grid[0].min(grid[4000]) - 1e-9 * (1.0 + best.abs()) {
            below_both_ends += 1;
        }
    }
    // the multipliers inside (−ū, ū) are used: 75 of 200 boxes when written
    assert!(
        below_both_ends > 20,
        "below both ends of the grid on only {below_both_ends} boxes"
    );
}

/// `enclose` no longer runs a separate natural interval pass (the affine
/// pass meets each node with its natural step on tighter operands): on
/// random boxes of both fixtures, from wide to narrow, every root's
/// enclosure and W's alone must lie within the old `natural ∩ affine`, and
/// the upper ends the proofs read must be no higher.
#[test]
fn enclosures_are_within_the_natural_pass() {
    for (fixture, law) in [
        ("hcw", ControlLaw::PlantLinSontag),
        ("hcw", ControlLaw::LinSontag),
        ("pendulum", ControlLaw::PlantLinSontag),
    ] {
        let (cond, lo, hi) = conditions(fixture, law);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut s = AffineScratch::default();
        let mut below = 0;
        for _ in 0..300 {
            let k = rng.random_range(0..8);
            let b = random_box(&mut rng, &lo, &hi, k);
            let enc = cond.enclose_with(&b, &mut s);
            let nat = cond.value_tape.eval_interval(&b);
            for (r, (e, v)) in enc.iv.iter().zip(&nat).enumerate() {
                if v.lo.is_nan() || v.hi.is_nan() {
                    continue;
                }
                // NaN ends in e fail too
                let within = e.hi <= v.hi && e.lo >= v.lo;
                assert!(
                    within,
                    "{fixture} {law:?} root {r} on {b:?}: {e:?} is not within the natural {v:?}"
                );
            }
            let w = cond.enclose_w(&b);
            let wn = cond.w_tape.eval_interval(&b)[0];
            assert!(
                w.hi <= wn.hi && w.lo >= wn.lo,
                "{fixture}: W {w:?} not within the natural {wn:?} on {b:?}"
            );
            below += usize::from(w.hi < wn.hi);
        }
        // the affine pass is not the natural one in disguise
        assert!(
            below > 30,
            "{fixture}: W tighter than natural on only {below} boxes"
        );
    }
}

/// The volume bound reads W on parts of a leaf from W's affine form on the
/// leaf with the noise symbols restricted to the part
/// (`verify::affine::noise_range`). On random boxes of both fixtures and
/// random parts of them, that bound must contain W at sampled points of the
/// part, and be narrower than the box's own range on many parts.
#[test]
fn restricted_w_form_contains_the_samples_of_its_parts() {
    use verify::affine::noise_range;
    for fixture in ["hcw", "pendulum"] {
        let (cond, lo, hi) = conditions(fixture, ControlLaw::PlantLinSontag);
        let n = lo.len();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut s = AffineScratch::default();
        let (mut narrower, mut tighter) = (0, 0);
        for _ in 0..200 {
            let k = rng.random_range(1..6);
            let b = random_box(&mut rng, &lo, &hi, k);
            let whole = cond.enclose_w_with(&b, &mut s);
            let form = cond.w_affine.root_form(&s, 0).to_vec();
            // a random part: each side a random sub-interval
            let part: Vec<Interval> = b
                .iter()
                .map(|i| {
                    let (x, y) = (rng.random_range(i.lo..=i.hi), rng.random_range(i.lo..=i.hi));
                    Interval {
                        lo: x.min(y),
                        hi: x.max(y),
                    }
                })
                .collect();
            let (mut w_lo, mut w_hi) = (form[0], form[0]);
            for i in 0..n {
                let (t_lo, t_hi) = noise_range(b[i], part[i]);
                assert!(-1.0 <= t_lo && t_lo <= t_hi && t_hi <= 1.0);
                let g = form[1 + i];
                w_lo += (g * t_lo).min(g * t_hi);
                w_hi += (g * t_lo).max(g * t_hi);
            }
            let e = form[n + 1];
            let (w_lo, w_hi) = (w_lo - e, w_hi + e);
            // the volume bound's own restriction, of the second-order form
            let t: Vec<(f64, f64)> = (0..n).map(|i| noise_range(b[i], part[i])).collect();
            let quadratic = cond
                .w_affine
                .root_quadratic_form(&s, 0)
                .expect("the closed-loop pass is second order")
                .to_vec();
            assert_eq!(quadratic.len(), 2 + n + n * (n + 1) / 2);
            let q = form_range_on_parts(&quadratic, &t);
            let slack = 1e-12 * (w_lo.abs() + w_hi.abs() + 1.0);
            for _ in 0..200 {
                let x: Vec<f64> = part.iter().map(|i| rng.random_range(i.lo..=i.hi)).collect();
                let v = cond.values(&x)[symbolic::plant::CL_W];
                assert!(
                    v >= w_lo - slack && v <= w_hi + slack,
                    "{fixture}: W({x:?}) = {v} outside [{w_lo}, {w_hi}] on the part {part:?} of {b:?}"
                );
                assert!(
                    v >= q.lo - slack && v <= q.hi + slack,
                    "{fixture}: W({x:?}) = {v} outside the second-order {q:?} on the part {part:?} of {b:?}"
                );
            }
            narrower += usize::from(w_hi - w_lo < 0.5 * (whole.hi - whole.lo));
            tighter += usize::from(q.hi - q.lo < w_hi - w_lo);
        }
        assert!(
            narrower > 40,
            "{fixture}: narrower on only {narrower} parts"
        );
        assert!(
            tighter > 100,
            "{fixture}: the second-order restriction narrower than the first-order one on only {tighter} of 200 parts"
        );
    }
}
