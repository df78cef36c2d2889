//! The lowest-W-first closed-loop search ends within its relative tolerance
//! of the level the level-by-level search (the baseline, which refines every
//! box below its estimate of the level) certifies on the same model.
//!
//! Fixture: `tests/fixtures/pendulum_run/model.json`, the model `koopcert run
//! pendulum` shipped at 38a549f. On it the lowest-first search once
//! ratcheted its own refinement limit down: each box left unrefined because
//! its lower bound of W was above the limit lowered the limit by another 1 %,
//! and the level ended at c = 2.0055 (82.72 % of X) where the baseline
//! certifies 2.09 (measured; 86.82 % after the fix).

use std::path::PathBuf;

use symbolic::model::Model;
use symbolic::plant::ControlLaw;
use verify::check::check_closed_loop;
use verify::closed_loop::{
    certify_roa, AffineSteps, ClosedLoopCertificate, ClosedLoopConditions, RoaConfig, RoaVerdict,
    SearchOrder,
};
use verify::Region;

fn fixture() -> Model {
    let path =
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/pendulum_run/model.json");
    koopcert_io::load_model(&path).expect("fixture model").0
}

#[test]
fn lowest_first_level_is_within_rel_tol_of_the_baseline() {
    let model = fixture();
    let spec = frontend::closed_loop::spec_of_model(&model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant");
    let law = ControlLaw::PlantLinSontag;
    let cond = ClosedLoopConditions::build(&model, plant, law).expect("conditions");
    let region = Region::from_model(&model);
    let search = |order: SearchOrder| {
        let mut cfg = RoaConfig::for_region(&region);
        cfg.order = order;
        cfg.samples = 1000;
        cfg.time_limit = None;
        certify_roa(&cond, &region, &cfg, None)
    };
    let rel_tol = RoaConfig::for_region(&region).rel_tol;
    let baseline = search(SearchOrder::LevelByLevel);
    let lowest = search(SearchOrder::LowestW);
    assert_eq!(baseline.verdict, RoaVerdict::Proved);
    assert_eq!(lowest.verdict, RoaVerdict::Proved);
    let (c_base, c) = (baseline.c.expect("a level"), lowest.c.expect("a level"));
    assert!(
        c >= (1.0 - rel_tol) * c_base,
        "lowest-first c = {c} ({} boxes), level-by-level c = {c_base} ({} boxes), rel_tol {rel_tol}",
        lowest.boxes,
        baseline.boxes
    );
    // and the level is a claim the independent checker confirms
    let cert = ClosedLoopCertificate::new(&lowest, law, &region, model.system.u_bar, 1000);
    let chk = check_closed_loop(&cert, &model, plant);
    assert!(chk.confirmed, "{:?}", chk.problems);
}

/// The default second-order search reaches at least the level of the
/// refined first-order one (sessions 19–21) in fewer boxes, and the checker
/// confirms both certificates: the second-order one with its own arithmetic
/// on every leaf, the first-order one with the second-order forms or, leaf
/// by leaf, with the first-order steps it was proved with.
#[test]
fn second_order_search_needs_fewer_boxes_and_first_order_certificates_still_check() {
    let model = fixture();
    let spec = frontend::closed_loop::spec_of_model(&model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant");
    let law = ControlLaw::PlantLinSontag;
    let second = ClosedLoopConditions::build(&model, plant, law).expect("conditions");
    let first = second.clone().with_steps(AffineSteps::Refined);
    let region = Region::from_model(&model);
    let search = |cond: &ClosedLoopConditions| {
        let mut cfg = RoaConfig::for_region(&region);
        cfg.samples = 1000;
        cfg.time_limit = None;
        certify_roa(cond, &region, &cfg, None)
    };
    let (r1, r2) = (search(&first), search(&second));
    assert_eq!(r1.verdict, RoaVerdict::Proved);
    assert_eq!(r2.verdict, RoaVerdict::Proved);
    let (c1, c2) = (r1.c.expect("a level"), r2.c.expect("a level"));
    let rel_tol = RoaConfig::for_region(&region).rel_tol;
    assert!(
        c2 >= (1.0 - rel_tol) * c1,
        "second order c = {c2}, first order {c1}"
    );
    assert!(
        r2.boxes < r1.boxes,
        "second order {} boxes, first order {}",
        r2.boxes,
        r1.boxes
    );
    for (res, own) in [(&r2, true), (&r1, false)] {
        let cert = ClosedLoopCertificate::new(res, law, &region, model.system.u_bar, 1000);
        let chk = check_closed_loop(&cert, &model, plant);
        assert!(chk.confirmed, "{:?}", chk.problems);
        if own {
            assert_eq!(chk.first_order_only, 0);
            assert_eq!(chk.plain_steps_only, 0);
        }
    }
}
