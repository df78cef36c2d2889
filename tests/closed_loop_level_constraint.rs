//! Decrease bounds on the part of a box where `W ≤ L`
//! (`ClosedLoopConditions::tighten_to_level`, weak duality: `D ≤ (D − λW) + λL`
//! there for every `λ ≥ 0`), and the certificates whose leaves use them
//! (`ClProof::level`).
//!
//! - Soundness against dense sampling on the hcw and pendulum fixtures: at
//!   every sampled point of a random box with `W ≤ L`, each decrease root is
//!   at most its tightened upper bound; the bounds must also be below the
//!   whole box's sampled maximum on many boxes, so they use the constraint.
//! - The checker: a certificate with level-constrained leaves is confirmed; a
//!   leaf whose level is removed (claimed on the whole leaf), or whose level
//!   lies below the certificate's c, is refused.

use std::path::PathBuf;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::Model;
use symbolic::plant::{
    ControlLaw, CL_LIFT_A, CL_LIFT_NORM, CL_LIFT_SQ, CL_W, CL_WDOT_DIRECT, CL_WDOT_STABLE,
};
use symbolic::Interval;
use verify::affine::AffineScratch;
use verify::check::check_closed_loop;
use verify::closed_loop::{
    certify_roa, ClLeafStatus, ClProof, ClosedLoopCertificate, ClosedLoopConditions, RoaConfig,
    RoaVerdict,
};
use verify::Region;

const DECREASE_ROOTS: [usize; 5] = [
    CL_LIFT_A,
    CL_LIFT_SQ,
    CL_LIFT_NORM,
    CL_WDOT_STABLE,
    CL_WDOT_DIRECT,
];

fn model_at(path: &str) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path);
    koopcert_io::load_model(&path).expect("fixture model").0
}

fn conditions(model: &Model) -> ClosedLoopConditions {
    let spec = frontend::closed_loop::spec_of_model(model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant");
    ClosedLoopConditions::build(model, plant, ControlLaw::PlantLinSontag).expect("conditions")
}

/// A random box of X with sides `2⁻ᵏ` of X's.
fn random_box(rng: &mut ChaCha8Rng, lo: &[f64], hi: &[f64], k: u32) -> Vec<Interval> {
    (0..lo.len())
        .map(|i| {
            let w = (hi[i] - lo[i]) / f64::from(1u32 << k);
            let a = rng.random_range(lo[i]..hi[i] - w);
            Interval { lo: a, hi: a + w }
        })
        .collect()
}

/// Over `boxes` random boxes (side 2⁻ᵏ of X's, k = 2 … 6), each with a level
/// L = W at a random point of it (so the level set crosses the box): panics
/// at a sampled point with `W ≤ L` where a decrease root exceeds its
/// tightened bound; returns on how many boxes some tightened bound was below
/// that root's largest sampled value on the whole box (a bound the box
/// without the constraint cannot have).
fn sound_and_used(fixture: &str, boxes: usize, seed: u64) -> usize {
    let model = model_at(fixture);
    let cond = conditions(&model);
    let (lo, hi) = (&model.system.x_lb, &model.system.x_ub);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = AffineScratch::default();
    let mut used = 0;
    for _ in 0..boxes {
        let k = rng.random_range(2..7);
        let b = random_box(&mut rng, lo, hi, k);
        let point = |rng: &mut ChaCha8Rng| -> Vec<f64> {
            b.iter().map(|i| rng.random_range(i.lo..=i.hi)).collect()
        };
        let level = cond.values(&point(&mut rng))[CL_W];
        let whole = cond.enclose_with(&b, &mut s);
        let mut within = whole;
        cond.tighten_to_level(&b, &s, &mut within, level);
        let mut box_max = [f64::NEG_INFINITY; DECREASE_ROOTS.len()];
        for _ in 0..400 {
            let x = point(&mut rng);
            let v = cond.values(&x);
            // f64 values: keep clear of the level by more than their rounding
            let below = v[CL_W] <= level - 1e-9 * level.abs().max(1e-300);
            for (j, &r) in DECREASE_ROOTS.iter().enumerate() {
                if !v[r].is_finite() {
                    continue;
                }
                box_max[j] = box_max[j].max(v[r]);
                if below {
                    let hi = within.iv[r].hi;
                    assert!(
                        v[r] <= hi + 1e-9 * v[r].abs().max(1.0),
                        "{fixture}: root {r} = {} > its bound {hi} where W = {} <= L = {level} at {x:?} (box {b:?})",
                        v[r],
                        v[CL_W]
                    );
                }
            }
        }
        if DECREASE_ROOTS
            .iter()
            .zip(&box_max)
            .any(|(&r, &m)| within.iv[r].hi < m && within.iv[r].hi < whole.iv[r].hi)
        {
            used += 1;
        }
    }
    used
}

#[test]
fn level_bounds_hold_where_w_is_below_the_level_hcw() {
    let used = sound_and_used("verify/benches/fixtures/hcw/model.json", 150, 7);
    assert!(
        used >= 15,
        "the constraint tightened only {used} of 150 boxes"
    );
}

#[test]
fn level_bounds_hold_where_w_is_below_the_level_pendulum() {
    let used = sound_and_used("verify/benches/fixtures/pendulum/model.json", 300, 11);
    assert!(
        used >= 30,
        "the constraint tightened only {used} of 300 boxes"
    );
}

#[test]
fn checker_reproves_level_constrained_leaves_and_refuses_them_without_their_level() {
    let model = model_at("verify/benches/fixtures/pendulum/model.json");
    let cond = conditions(&model);
    let spec = frontend::closed_loop::spec_of_model(&model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant");
    let region = Region::from_model(&model);
    let mut cfg = RoaConfig::for_region(&region);
    cfg.samples = 1000;
    cfg.time_limit = None;
    let res = certify_roa(&cond, &region, &cfg, None);
    assert_eq!(res.verdict, RoaVerdict::Proved);
    let c = res.c.expect("a level");
    let cert = ClosedLoopCertificate::new(
        &res,
        ControlLaw::PlantLinSontag,
        &region,
        model.system.u_bar,
        1000,
    );
    let chk = check_closed_loop(&cert, &model, plant);
    assert!(chk.confirmed, "{:?}", chk.problems);
    let constrained: Vec<(usize, f64)> = cert
        .leaves
        .iter()
        .enumerate()
        .filter_map(|(i, l)| match l.status {
            ClLeafStatus::Proved(ClProof {
                level: Some(lv), ..
            }) => Some((i, lv)),
            _ => None,
        })
        .collect();
    assert!(
        !constrained.is_empty(),
        "the search proved no leaf below a level"
    );
    for &(i, lv) in &constrained {
        assert!(c < lv, "leaf {i}: level {lv} not above c = {c}");
    }
    let with_level = |i: usize, level: Option<f64>| {
        let mut t = cert.clone();
        if let ClLeafStatus::Proved(p) = &mut t.leaves[i].status {
            p.level = level;
        }
        t
    };
    let (i, lv) = constrained[0];
    // claimed on the whole leaf: the decrease fails on its part above the level
    let whole = check_closed_loop(&with_level(i, None), &model, plant);
    assert!(!whole.confirmed, "leaf {i} re-proved without its level");
    assert!(
        whole
            .problems
            .iter()
            .any(|p| p.contains(&format!("leaf {i}:"))),
        "{:?}",
        whole.problems
    );
    // a level below c covers only part of the leaf's piece of Ω_c
    let below = check_closed_loop(&with_level(i, Some(c * 0.999)), &model, plant);
    assert!(!below.confirmed);
    assert!(
        below
            .problems
            .iter()
            .any(|p| p.contains("proved decreasing only where")),
        "{:?}",
        below.problems
    );
    // and the recorded level itself is never needed beyond c: c is enough
    let at_c = check_closed_loop(&with_level(i, Some(c)), &model, plant);
    assert!(at_c.confirmed, "{:?} (level {lv})", at_c.problems);
}
