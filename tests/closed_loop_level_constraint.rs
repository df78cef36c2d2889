//! Decrease bounds on the part of a box where `F ≤ W ≤ L`
//! (`ClosedLoopConditions::tighten_to_band`, weak duality: `D ≤ (D − λW) + λL`
//! where `W ≤ L` and `D ≤ (D + λW) − λF` where `W ≥ F`, for every `λ ≥ 0`),
//! and the certificates whose leaves use them (`ClProof::level`, `ClProof::floor`).
//!
//! - Soundness against dense sampling on the hcw and pendulum fixtures: at
//!   every sampled point of a random box with `W ≤ L`, each decrease root is
//!   at most its tightened upper bound; the bounds must also be below the
//!   whole box's sampled maximum on many boxes, so they use the constraint.
//! - The checker: a certificate with level-constrained leaves is confirmed; a
//!   leaf whose level is removed (claimed on the whole leaf), or whose level
//!   lies below the certificate's c, is refused; the same for a leaf proved
//!   only above a floor (`ClProof::floor`) without it or with a floor above c_r.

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

/// Which side of the band `F ≤ W ≤ L` a trial uses.
#[derive(Clone, Copy, Debug)]
enum Band {
    /// `W ≤ L` only.
    Level,
    /// `W ≥ F` only.
    Floor,
    /// `F ≤ W ≤ L`.
    Both,
}

/// Over `boxes` random boxes (side 2⁻ᵏ of X's, k = 2 … 6), each with a
/// band whose ends are W at random points of it (so its level sets cross
/// the box): panics at a sampled point inside the band where a decrease root
/// exceeds its tightened bound; returns on how many boxes some tightened
/// bound was below that root's largest sampled value on the whole box (a
/// bound the box without the band cannot have).
fn sound_and_used(fixture: &str, band: Band, boxes: usize, seed: u64) -> usize {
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
        let w1 = cond.values(&point(&mut rng))[CL_W];
        let w2 = cond.values(&point(&mut rng))[CL_W];
        let (floor, level) = match band {
            Band::Level => (f64::NEG_INFINITY, w1),
            Band::Floor => (w1, f64::INFINITY),
            Band::Both => (w1.min(w2), w1.max(w2)),
        };
        let whole = cond.enclose_with(&b, &mut s);
        let mut within = whole;
        cond.tighten_to_band(&b, &s, &mut within, floor, level);
        let mut box_max = [f64::NEG_INFINITY; DECREASE_ROOTS.len()];
        for _ in 0..400 {
            let x = point(&mut rng);
            let v = cond.values(&x);
            // f64 values: keep clear of the band's ends by more than their rounding
            let tol = |e: f64| 1e-9 * e.abs().max(1e-300);
            let inside = v[CL_W] <= level - tol(level) && v[CL_W] >= floor + tol(floor);
            for (j, &r) in DECREASE_ROOTS.iter().enumerate() {
                if !v[r].is_finite() {
                    continue;
                }
                box_max[j] = box_max[j].max(v[r]);
                if inside {
                    let hi = within.iv[r].hi;
                    assert!(
                        v[r] <= hi + 1e-9 * v[r].abs().max(1.0),
                        "{fixture} ({band:?}): root {r} = {} > its bound {hi} where {floor} <= W = {} <= {level} at {x:?} (box {b:?})",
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
fn band_bounds_hold_inside_the_band_hcw() {
    for (band, seed) in [(Band::Level, 7), (Band::Floor, 8), (Band::Both, 9)] {
        let used = sound_and_used("verify/benches/fixtures/hcw/model.json", band, 150, seed);
        // the floor is low in W's range on most random boxes, so fewer use it
        let least = if matches!(band, Band::Floor) { 6 } else { 15 };
        assert!(
            used >= least,
            "{band:?}: the band tightened only {used} of 150 boxes"
        );
    }
}

#[test]
fn band_bounds_hold_inside_the_band_pendulum() {
    for (band, seed) in [(Band::Level, 11), (Band::Floor, 12), (Band::Both, 13)] {
        let used = sound_and_used(
            "verify/benches/fixtures/pendulum/model.json",
            band,
            300,
            seed,
        );
        assert!(
            used >= 30,
            "{band:?}: the band tightened only {used} of 300 boxes"
        );
    }
}

/// The fixture's closed-loop certificate from the default search (with the
/// relative tolerance `rel_tol`), confirmed by the checker, with the model
/// and the plant.
fn confirmed_certificate(
    fixture: &str,
    rel_tol: Option<f64>,
) -> (Model, symbolic::plant::PlantIr, ClosedLoopCertificate) {
    let model = model_at(fixture);
    let cond = conditions(&model);
    let spec = frontend::closed_loop::spec_of_model(&model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant").clone();
    let region = Region::from_model(&model);
    let mut cfg = RoaConfig::for_region(&region);
    cfg.samples = 1000;
    cfg.time_limit = None;
    if let Some(t) = rel_tol {
        cfg.rel_tol = t;
    }
    let res = certify_roa(&cond, &region, &cfg, None);
    assert_eq!(res.verdict, RoaVerdict::Proved, "{:?}", res.stop_reason);
    let cert = ClosedLoopCertificate::new(
        &res,
        ControlLaw::PlantLinSontag,
        &region,
        model.system.u_bar,
        1000,
    );
    let chk = check_closed_loop(&cert, &model, &plant);
    assert!(chk.confirmed, "{:?}", chk.problems);
    (model, plant, cert)
}

/// The proved leaves for which `pick` reads a value from the proof.
fn proved_with(
    cert: &ClosedLoopCertificate,
    pick: fn(&ClProof) -> Option<f64>,
) -> Vec<(usize, f64)> {
    cert.leaves
        .iter()
        .enumerate()
        .filter_map(|(i, l)| match &l.status {
            ClLeafStatus::Proved(p) => pick(p).map(|v| (i, v)),
            _ => None,
        })
        .collect()
}

/// `cert` with leaf `i`'s proof changed by `edit`.
fn edited(
    cert: &ClosedLoopCertificate,
    i: usize,
    edit: impl FnOnce(&mut ClProof),
) -> ClosedLoopCertificate {
    let mut t = cert.clone();
    if let ClLeafStatus::Proved(p) = &mut t.leaves[i].status {
        edit(p);
    }
    t
}

/// The problems of `cert`'s check; panics if it is confirmed.
fn refused(
    cert: &ClosedLoopCertificate,
    model: &Model,
    plant: &symbolic::plant::PlantIr,
) -> Vec<String> {
    let chk = check_closed_loop(cert, model, plant);
    assert!(!chk.confirmed, "a tampered certificate was confirmed");
    chk.problems
}

#[test]
fn checker_reproves_level_constrained_leaves_and_refuses_them_without_their_level() {
    let (model, plant, cert) =
        confirmed_certificate("verify/benches/fixtures/pendulum/model.json", None);
    let c = cert.c.expect("a level");
    let constrained = proved_with(&cert, |p| p.level);
    assert!(
        !constrained.is_empty(),
        "the search proved no leaf below a level"
    );
    for &(i, lv) in &constrained {
        assert!(c < lv, "leaf {i}: level {lv} not above c = {c}");
    }
    let (i, lv) = constrained[0];
    // claimed on the whole leaf: the decrease fails on its part above the level
    let whole = refused(&edited(&cert, i, |p| p.level = None), &model, &plant);
    assert!(
        whole.iter().any(|p| p.contains(&format!("leaf {i}:"))),
        "{whole:?}"
    );
    // a level below c covers only part of the leaf's piece of Ω_c
    let below = refused(
        &edited(&cert, i, |p| p.level = Some(c * 0.999)),
        &model,
        &plant,
    );
    assert!(
        below
            .iter()
            .any(|p| p.contains("proved decreasing only where")),
        "{below:?}"
    );
    // and the recorded level itself is never needed beyond c: c is enough
    let at_c = check_closed_loop(&edited(&cert, i, |p| p.level = Some(c)), &model, &plant);
    assert!(at_c.confirmed, "{:?} (level {lv})", at_c.problems);
}

/// On the hcw fixture some leaves next to the ball are proved only where
/// `W ≥ F` (F the ball's bound found before the search; a coarse tolerance,
/// within 80 % of the best level, keeps the search short): the checker
/// re-proves them with `W ≥ c_r`, and refuses them without their floor or
/// with a floor above c_r.
#[test]
fn checker_reproves_floor_constrained_leaves_and_refuses_them_without_their_floor() {
    let (model, plant, cert) =
        confirmed_certificate("verify/benches/fixtures/hcw/model.json", Some(0.8));
    let floored = proved_with(&cert, |p| p.floor);
    assert!(!floored.is_empty(), "no leaf was proved above a floor");
    for &(i, f) in &floored {
        assert!(
            cert.c_r >= f,
            "leaf {i}: floor {f} above c_r = {}",
            cert.c_r
        );
    }
    let (i, f) = floored[0];
    let whole = refused(&edited(&cert, i, |p| p.floor = None), &model, &plant);
    assert!(
        whole.iter().any(|p| p.contains(&format!("leaf {i}:"))),
        "{whole:?}"
    );
    let c_r = cert.c_r;
    let above = refused(
        &edited(&cert, i, |p| p.floor = Some(c_r * 1.5 + f)),
        &model,
        &plant,
    );
    assert!(above.iter().any(|p| p.contains("above c_r")), "{above:?}");
}
