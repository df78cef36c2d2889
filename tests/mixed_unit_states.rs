//! States of very different ranges (a glucose level over 180 mg/dL beside an
//! insulin action over 0.09 1/min): the closed-loop search resolves each
//! state relative to its own range (`Region::min_widths`). Before, the
//! minimum box width was one absolute number, a ten-thousandth of X's widest
//! side, so the small-range state stopped being split at an eighth of its
//! range and the search ended `unknown` on this model (session 26; the model
//! is `koopcert run` of a Bergman minimal-model spec, its round 0, written
//! from the physics only).

use std::path::PathBuf;

use symbolic::model::Model;
use symbolic::plant::ControlLaw;
use verify::closed_loop::{certify_roa, ClosedLoopConditions, RoaConfig, RoaVerdict};
use verify::Region;

fn model_at(path: &str) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(path);
    koopcert_io::load_model(&path).expect("fixture model").0
}

#[test]
fn min_widths_follow_each_states_range() {
    let region = Region {
        x_lb: vec![-30.0, -0.0224, -43.0],
        x_ub: vec![150.0, 0.0672, 150.0],
        r: 0.004,
    };
    // X's widest side is the third (193): it keeps the minimum, the others
    // get their share of it
    let m = region.min_widths(0.018);
    assert_eq!(m[2], 0.018);
    assert!((m[0] - 0.018 * 180.0 / 193.0).abs() < 1e-15, "{m:?}");
    assert!((m[1] - 0.018 * 0.0896 / 193.0).abs() < 1e-15, "{m:?}");
    // equal sides: the one minimum on each
    let square = Region {
        x_lb: vec![-1.0; 3],
        x_ub: vec![1.0; 3],
        r: 0.1,
    };
    assert_eq!(square.min_widths(2e-4), vec![2e-4; 3]);
}

#[test]
fn a_small_range_state_is_refined_and_the_closed_loop_is_certified() {
    let model = model_at("tests/fixtures/bergman/model.json");
    let spec = frontend::closed_loop::spec_of_model(&model).expect("the model's spec");
    let plant = spec.require_plant("the test").expect("a plant");
    let cond =
        ClosedLoopConditions::build(&model, plant, ControlLaw::PlantLinSontag).expect("conditions");
    let region = Region::from_model(&model);
    let cfg = RoaConfig {
        threads: 1,
        ..RoaConfig::for_region(&region)
    };
    let r = certify_roa(&cond, &region, &cfg, None);
    assert_eq!(r.verdict, RoaVerdict::Proved, "{:?}", r.verdict);
    // measured: 1.15 % of X certified, 1.45 % sampled, limited by ∂X
    assert!(r.certified_fraction > 0.005, "{}", r.certified_fraction);
    assert!(r.certified_fraction <= r.sampled_fraction + 1e-9);
    // on the spec's ball: the level was not bought by shrinking it
    assert_eq!(r.r, region.r);
}
