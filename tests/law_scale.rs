//! The law's scale σ: Lin–Sontag's formula on `(σa, σb)` is the law of the
//! CLF `σW`, so a closed-loop certificate proved through the plant's decrease
//! disjuncts covers every σ > 0; the run picks σ by the loop under the hold
//! at T (docs/closed-loop.md, "The law's scale").
//!
//! Fixture: `tests/fixtures/pendulum_run/model.json` (the model `koopcert run
//! pendulum` shipped at 38a549f) on its own plant.

use std::path::PathBuf;

use frontend::closed_loop::{choose_law_scale, Controller, LAW_SCALES, LAW_SCALE_STARTS};
use frontend::sim::Plant;
use symbolic::model::Model;
use symbolic::plant::ControlLaw;
use verify::check::check_closed_loop;
use verify::closed_loop::{
    certify_roa, ClForm, ClLeafStatus, ClosedLoopCertificate, ClosedLoopConditions, RoaConfig,
    RoaVerdict,
};
use verify::Region;

fn fixture() -> Model {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pendulum_run/model.json");
    koopcert_io::load_model(&path).expect("fixture model").0
}

/// The fixture's closed-loop certificate under the default plant law.
fn certificate(model: &Model) -> (ClosedLoopCertificate, symbolic::plant::PlantIr) {
    let spec = frontend::closed_loop::spec_of_model(model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant").clone();
    let law = ControlLaw::PlantLinSontag;
    let cond = ClosedLoopConditions::build(model, &plant, law).expect("conditions");
    let region = Region::from_model(model);
    let mut cfg = RoaConfig::for_region(&region);
    cfg.samples = 1000;
    cfg.time_limit = None;
    let res = certify_roa(&cond, &region, &cfg, None);
    assert_eq!(res.verdict, RoaVerdict::Proved);
    (
        ClosedLoopCertificate::new(&res, law, &region, model.system.u_bar, 1000),
        plant,
    )
}

/// A scaled law keeps the certificate: the checker confirms it with σ
/// recorded, and the scaled controller decreases W at points of
/// `{c_r < W ≤ c}` sampled densely, judged by central differences of W and
/// the plant's f, g (an independent reference, not the prover's forms). The
/// checker refuses a σ that is not positive, a σ under a lifted-model law,
/// and a σ over a leaf proved through Ẇ's own (unscaled) form.
#[test]
fn a_scaled_law_keeps_the_certificate_and_the_checker_guards_it() {
    let model = fixture();
    let (cert, plant_ir) = certificate(&model);
    assert!(
        cert.covers_every_law_scale(),
        "every leaf through a disjunct"
    );
    let with = |s: Option<f64>| ClosedLoopCertificate {
        law_scale: s,
        ..cert.clone()
    };
    for sigma in [0.01, 0.1, 10.0] {
        let chk = check_closed_loop(&with(Some(sigma)), &model, &plant_ir);
        assert!(chk.confirmed, "σ = {sigma}: {:?}", chk.problems);
    }
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        let chk = check_closed_loop(&with(Some(bad)), &model, &plant_ir);
        assert!(
            !chk.confirmed && chk.problems.iter().any(|p| p.contains("law_scale")),
            "σ = {bad} accepted: {:?}",
            chk.problems
        );
    }
    let lifted = ClosedLoopCertificate {
        law: ControlLaw::LinSontag,
        ..with(Some(0.1))
    };
    assert!(lifted.law_scale_error().is_some());
    let chk = check_closed_loop(&lifted, &model, &plant_ir);
    assert!(chk.problems.iter().any(|p| p.contains("lifted-model law")));
    // one proved leaf relabelled as proved through Ẇ's stable form
    let mut relabelled = with(Some(0.1));
    let leaf = relabelled
        .leaves
        .iter_mut()
        .find_map(|l| match &mut l.status {
            ClLeafStatus::Proved(p) => Some(p),
            _ => None,
        })
        .expect("a proved leaf");
    leaf.form = ClForm::Stable;
    assert!(!relabelled.covers_every_law_scale());
    let chk = check_closed_loop(&relabelled, &model, &plant_ir);
    assert!(
        !chk.confirmed
            && chk
                .problems
                .iter()
                .any(|p| p.contains("does not cover the scaled law")),
        "{:?}",
        chk.problems
    );

    // the scaled law decreases W on the certified shell (independent reference)
    let plant = Plant::new(&plant_ir);
    let c = cert.c.expect("a level");
    let sys = &model.system;
    let ctrl = Controller::for_law(&model, ControlLaw::PlantLinSontag).expect("controller");
    let starts = frontend::closed_loop::sample_states(&sys.x_lb, &sys.x_ub, 4000, 7);
    let mut checked = 0;
    for sigma in [0.01, 0.1, 10.0] {
        let scaled = ctrl.clone().with_law_scale(sigma);
        let mut differs = 0;
        for x in &starts {
            let (u, w) = scaled.eval(x);
            let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
            if !(w > cert.c_r * 1.01 && w <= c && norm > cert.r) {
                continue;
            }
            differs += usize::from(u != ctrl.eval(x).0);
            let xdot = plant.deriv(x, &u);
            // dW/dt = ∇W·ẋ by central differences of W along ẋ
            let h = 1e-6 / xdot.iter().map(|v| v * v).sum::<f64>().sqrt().max(1e-12);
            let at = |t: f64| {
                let y: Vec<f64> = x.iter().zip(&xdot).map(|(a, d)| a + t * d).collect();
                ctrl.eval(&y).1
            };
            let wdot = (at(h) - at(-h)) / (2.0 * h);
            assert!(
                wdot < 0.0,
                "σ = {sigma}: dW/dt = {wdot:e} ≥ 0 at {x:?} (W = {w:e}, c = {c:e})"
            );
            assert!(
                u.iter().map(|v| v * v).sum::<f64>().sqrt() <= sys.u_bar * (1.0 + 1e-12),
                "σ = {sigma}: ‖u‖ above ū at {x:?}"
            );
            checked += 1;
        }
        assert!(
            differs > 100,
            "σ = {sigma} changed u at only {differs} points"
        );
    }
    assert!(checked > 1000, "only {checked} points in the shell");
}

/// The choice: at the spec's T every seeded start inside Ω_c arrives with
/// σ = 1, so σ = 1 is kept after one try; under a coarse hold σ = 1 fails
/// some starts, and the choice is the first σ of the grid with the most
/// arrivals (deterministic: the same result twice).
#[test]
fn the_law_scale_is_chosen_by_the_loop_under_the_hold() {
    let model = fixture();
    let (cert, plant_ir) = certificate(&model);
    let spec = frontend::closed_loop::spec_of_model(&model).expect("spec");
    let plant = Plant::new(&plant_ir);
    let ctrl = Controller::for_law(&model, ControlLaw::PlantLinSontag).expect("controller");
    let sys = &model.system;
    let level = (cert.c.expect("a level"), cert.c_r);
    let choose = |dt: f64| {
        let steps = (spec.closed_loop_horizon / dt).ceil() as usize;
        choose_law_scale(
            &plant,
            &ctrl,
            (&sys.x_lb, &sys.x_ub),
            level,
            steps,
            dt,
            sys.r,
            11,
            &symbolic::budget::Budget::unlimited(),
        )
        .expect("starts inside Ω_c")
    };
    let at_t = choose(spec.t);
    println!("at T = {}: {:?}", spec.t, at_t);
    assert_eq!(at_t.starts, LAW_SCALE_STARTS);
    assert_eq!(at_t.scale, 1.0);
    assert_eq!(at_t.arrived, vec![(1.0, LAW_SCALE_STARTS)]);

    let coarse = choose(COARSE_HOLD);
    println!("at {COARSE_HOLD} s: {coarse:?}");
    assert_eq!(coarse, choose(COARSE_HOLD), "deterministic");
    let best = coarse.arrived.iter().map(|a| a.1).max().unwrap();
    assert!(
        coarse.arrived[0].1 < coarse.starts,
        "σ = 1 must fail some starts at this hold for the test to mean anything"
    );
    let first_best = coarse.arrived.iter().find(|a| a.1 == best).unwrap();
    assert_eq!(coarse.scale, first_best.0);
    assert!(best > coarse.arrived[0].1, "a σ ≠ 1 brings more starts");
    assert!(LAW_SCALES.contains(&coarse.scale));
}

/// A hold 100× the spec's T = 5 ms (measured: σ = 1 brings 34 of 200 starts, σ = 10^(−1/2) 197),
/// where the unscaled law's gain is too high for most starts.
const COARSE_HOLD: f64 = 0.5;
