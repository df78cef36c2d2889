//! Known answers of the closed-loop certificate (certified region of
//! attraction on the true plant), and rejection of wrong controllers.

use std::collections::BTreeMap;

use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};
use symbolic::parse::parse_expr;
use symbolic::plant::{ControlLaw, PlantIr, CL_W};
use symbolic::Graph;
use verify::closed_loop::{
    certify_roa, ClLeafStatus, ClosedLoopCertificate, ClosedLoopConditions, RoaConfig, RoaResult,
    RoaVerdict,
};
use verify::Region;

fn linear(weight: Vec<Vec<f64>>, bias: Vec<f64>) -> Mlp {
    Mlp {
        layers: vec![Dense {
            weight,
            bias,
            activation: Activation::Linear,
        }],
    }
}

/// A scalar model with `Φ(x) = x`, `V = γ z²`, lifted `A = a0`, input column `q = q0`
/// (so `a = 2γ a0 z²`, `b = 2γ q0 z`).
fn scalar_model(gamma: f64, a0: f64, q0: f64, x_max: f64, u_bar: f64, r: f64) -> Model {
    let t = 0.01;
    Model {
        system: SystemSummary {
            name: "scalar".into(),
            states: vec!["x".into()],
            inputs: vec!["u".into()],
            t,
            x_lb: vec![-x_max],
            x_ub: vec![x_max],
            u_bar,
            r,
            spec_toml: String::new(),
        },
        encoder: Encoder {
            net: linear(vec![vec![1.0]], vec![0.0]),
            input_scale: vec![1.0],
        },
        decoder: linear(vec![vec![1.0]], vec![0.0]),
        clf: Clf::Quadratic {
            origin: None,
            gamma,
            n_w: 1,
            net: linear(vec![vec![0.0]], vec![0.0]),
        },
        lifted: LiftedModel {
            k_d: vec![vec![1.0 + t * a0]],
            b: vec![vec![vec![0.0]]],
            c: vec![vec![t * q0]],
            t,
        },
        seed: 0,
        metrics: BTreeMap::new(),
        history: Vec::new(),
    }
}

fn plant(states: &[&str], f: &[&str], g: &[&[&str]]) -> PlantIr {
    let mut graph = Graph::with_vars(states);
    let vars = graph.vars();
    let parse = |graph: &mut Graph, s: &str| {
        parse_expr(graph, s, |_, name| {
            states.iter().position(|v| *v == name).map(|i| vars[i])
        })
        .expect("test expression parses")
    };
    let f = f.iter().map(|s| parse(&mut graph, s)).collect();
    let g = g
        .iter()
        .map(|col| col.iter().map(|s| parse(&mut graph, s)).collect())
        .collect();
    PlantIr { graph, f, g }
}

fn run(m: &Model, p: &PlantIr, law: ControlLaw, tweak: impl Fn(&mut RoaConfig)) -> RoaResult {
    let c = ClosedLoopConditions::build(m, p, law).expect("model and plant fit");
    let region = Region::from_model(m);
    let mut cfg = RoaConfig::for_region(&region);
    cfg.threads = 2;
    tweak(&mut cfg);
    certify_roa(&c, &region, &cfg, None)
}

/// ẋ = −x + x³ with W = x² and no input: Ẇ = 2x²(x² − 1) < 0 exactly for
/// 0 < |x| < 1, so the largest certified level approaches 1 from below.
#[test]
fn cubic_basin_level_approaches_one_from_below() {
    let m = scalar_model(1.0, -1.0, 1.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["-x + x^3"], &[&["0"]]);
    let res = run(&m, &p, ControlLaw::Sontag, |c| c.rel_tol = 1e-3);
    assert_eq!(res.verdict, RoaVerdict::Proved, "{res:?}");
    let c = res.c.expect("a level");
    assert!(c < 1.0, "c = {c} must stay below the true basin level 1");
    assert!(c >= 0.99, "c = {c} should approach 1 with refinement");
    assert!(res.c_r <= 0.05f64.powi(2) * 1.5, "c_r = {}", res.c_r);
    // Ω_c = [−√c, √c] is a fraction √c/2 of X = [−2, 2]
    assert!(res.certified_fraction <= c.sqrt() / 2.0 + 1e-12);
    assert!(res.certified_fraction > 0.45, "{}", res.certified_fraction);
    assert!((res.sampled_fraction - c.sqrt() / 2.0).abs() < 0.01);
    // the failing set |x| ≥ 1 was found: re-checked counterexamples there
    assert!(res
        .counterexamples
        .iter()
        .all(|cx| cx.x[0].abs() >= 1.0 - 1e-9 && cx.wdot >= 0.0));
    assert!(!res.counterexamples.is_empty());
    // every leaf with W ≤ c is proved decreasing; every bounding leaf has W > c
    for l in &res.leaves {
        if let ClLeafStatus::Bounding { .. } = l.status {
            assert!(l.w_lo > c);
        }
    }
    // the stricter tolerance never certifies more than the truth either
    let coarse = run(&m, &p, ControlLaw::Sontag, |c| c.rel_tol = 0.05);
    let cc = coarse.c.expect("a level");
    assert!(cc < 1.0 && cc <= c + 1e-12 && cc > 0.9, "coarse c = {cc}");
}

/// ẋ = x + u with the lifted model matching the plant: Sontag's law
/// stabilises it and the whole box is certified up to the boundary level.
#[test]
fn matching_controller_certifies_up_to_the_boundary() {
    for law in [ControlLaw::Sontag, ControlLaw::LinSontag] {
        let m = scalar_model(1.0, 1.0, 1.0, 1.0, 5.0, 0.05);
        let p = plant(&["x"], &["x"], &[&["1"]]);
        let res = run(&m, &p, law, |_| {});
        assert_eq!(res.verdict, RoaVerdict::Proved, "{law:?}: {res:?}");
        let c = res.c.unwrap();
        // W = x² on X = [−1, 1] reaches 1 on ∂X
        assert!(c < 1.0 && c > 0.97, "{law:?}: c = {c}");
        assert_eq!(res.limited_by, "the boundary of X");
        assert!(res.counterexamples.is_empty());
    }
}

/// The same controller on a plant whose input acts the other way: every
/// point outside the ball is a re-checked counterexample.
#[test]
fn sign_flipped_controller_is_refuted() {
    for law in [ControlLaw::Sontag, ControlLaw::LinSontag] {
        let m = scalar_model(1.0, 1.0, 1.0, 1.0, 5.0, 0.05);
        let p = plant(&["x"], &["x"], &[&["-1"]]);
        let res = run(&m, &p, law, |_| {});
        assert_eq!(res.verdict, RoaVerdict::Counterexample, "{law:?}: {res:?}");
        assert!(!res.counterexamples.is_empty());
        let cl = ClosedLoopConditions::build(&m, &p, law).unwrap();
        for cx in &res.counterexamples {
            // independent f64 check: W = x², u from the law, Ẇ = 2x(x − u)
            let x = cx.x[0];
            let u = cl.control(&cx.x)[0];
            let wdot = 2.0 * x * (x - u);
            assert!(wdot >= 0.0, "x = {x}: Ẇ = {wdot}");
            assert!(x.abs() >= 0.05);
        }
    }
}

/// Lin–Sontag is bounded by ū: with ū too small for the unstable plant
/// ẋ = 3x + u the lifted decrease fails far out, and so does the plant's;
/// the level is limited, never certified beyond the truth.
#[test]
fn input_bound_limits_the_level() {
    // a = 2·3 z², b = 2 z: a < ū|b| ⟺ 3|x| < ū; with ū = 1.5: |x| < 0.5
    let m = scalar_model(1.0, 3.0, 1.0, 1.0, 1.5, 0.05);
    let p = plant(&["x"], &["3*x"], &[&["1"]]);
    let res = run(&m, &p, ControlLaw::LinSontag, |c| c.rel_tol = 1e-3);
    let c = res.c.expect("a level");
    assert!(c < 0.25, "c = {c} must stay below 0.5² = 0.25");
    assert!(c > 0.2, "c = {c}");
    assert_eq!(res.verdict, RoaVerdict::Proved);
}

/// Sampling check of a certificate: at 10⁴ points of Ω_c \ B_r the f64 Ẇ is negative.
#[test]
fn sampled_points_of_the_certified_set_decrease() {
    let m = scalar_model(1.0, -1.0, 1.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["-x + x^3 + 0.3*sin(x)*x"], &[&["0"]]);
    let res = run(&m, &p, ControlLaw::Sontag, |_| {});
    let c = res.c.unwrap();
    let cl = ClosedLoopConditions::build(&m, &p, ControlLaw::Sontag).unwrap();
    let mut inside = 0;
    for k in 0..10_000 {
        let x = -2.0 + 4.0 * (k as f64 + 0.5) / 10_000.0;
        let vals = cl.values(&[x]);
        if vals[CL_W] <= c && x.abs() >= 0.05 {
            inside += 1;
            let wdot = 2.0 * x * (-x + x.powi(3) + 0.3 * x.sin() * x);
            assert!(wdot < 0.0, "x = {x} in Ω_c but Ẇ = {wdot}");
        }
    }
    assert!(inside > 1000);
}

/// The verdict, level and leaves do not depend on the number of threads.
#[test]
fn result_does_not_depend_on_threads() {
    let m = scalar_model(1.0, -1.0, 1.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["-x + x^3"], &[&["0"]]);
    let one = run(&m, &p, ControlLaw::Sontag, |c| {
        c.threads = 1;
        c.chunk = 7;
    });
    let two = run(&m, &p, ControlLaw::Sontag, |c| {
        c.threads = 2;
        c.chunk = 7;
    });
    assert_eq!(one.c, two.c);
    assert_eq!(one.leaves, two.leaves);
}

/// `check_closed_loop` confirms an honest certificate and rejects tampered ones.
#[test]
fn checker_confirms_and_rejects_tampering() {
    use verify::check::check_closed_loop;
    use verify::closed_loop::{ClForm, ClProof, ClosedLoopCertificate};
    let m = scalar_model(1.0, -1.0, 1.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["-x + x^3"], &[&["0"]]);
    let res = run(&m, &p, ControlLaw::Sontag, |_| {});
    let region = Region::from_model(&m);
    let cert = ClosedLoopCertificate::new(&res, ControlLaw::Sontag, &region, 1.0, 1000);
    let ok = check_closed_loop(&cert, &m, &p);
    assert!(ok.confirmed, "{:?}", ok.problems);
    assert!(ok.proved_ok > 0 && ok.bounding_ok > 0);
    // each leaf is counted once, under its own status
    let count = |f: fn(&verify::closed_loop::ClLeafStatus) -> bool| {
        cert.leaves.iter().filter(|l| f(&l.status)).count()
    };
    use verify::closed_loop::ClLeafStatus as S;
    assert_eq!(ok.proved_ok, count(|s| matches!(s, S::Proved(_))));
    assert_eq!(ok.bounding_ok, count(|s| matches!(s, S::Bounding { .. })));
    assert_eq!(ok.sublevel_ok, count(|s| matches!(s, S::Sublevel)));

    // a level beyond the true basin
    let mut high = cert.clone();
    high.c = Some(1.05);
    assert!(!check_closed_loop(&high, &m, &p).confirmed);

    // a failing leaf relabelled as proved
    let mut relabel = cert.clone();
    let k = relabel
        .leaves
        .iter()
        .position(|l| matches!(l.status, ClLeafStatus::Bounding { .. }) && l.lo[0] >= 1.0)
        .expect("a bounding leaf beyond x = 1");
    relabel.leaves[k].status = ClLeafStatus::Proved(ClProof {
        pos: verify::prover::Argument::Interval,
        form: ClForm::Stable,
        dec_arg: verify::prover::Argument::Interval,
        dec_upper: -1.0,
        lifted: None,
        level: None,
        floor: None,
    });
    relabel.c = Some(3.9);
    assert!(!check_closed_loop(&relabel, &m, &p).confirmed);

    // a missing leaf (gap in the cover)
    let mut gap = cert.clone();
    gap.leaves.remove(gap.leaves.len() / 2);
    assert!(!check_closed_loop(&gap, &m, &p).confirmed);

    // a different plant: the same certificate does not hold for ẋ = −x + 2x³
    let p2 = plant(&["x"], &["-x + 2*x^3"], &[&["0"]]);
    assert!(!check_closed_loop(&cert, &m, &p2).confirmed);

    // c_r understated
    let mut small_cr = cert.clone();
    small_cr.c_r = 1e-9;
    assert!(!check_closed_loop(&small_cr, &m, &p).confirmed);
}

/// A closed-loop search stopped by the run's budget (here from its progress
/// callback, after the first chunk) certifies no level: `unknown`, even
/// where the finished search proves one.
#[test]
fn a_cancelled_closed_loop_search_certifies_nothing() {
    let m = scalar_model(1.0, -1.0, 1.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["-x + x^3"], &[&["0"]]);
    let full = run(&m, &p, ControlLaw::Sontag, |c| c.chunk = 4);
    assert_eq!(full.verdict, RoaVerdict::Proved);
    let c = ClosedLoopConditions::build(&m, &p, ControlLaw::Sontag).unwrap();
    let region = Region::from_model(&m);
    let mut cfg = RoaConfig::for_region(&region);
    cfg.chunk = 4;
    let budget = symbolic::budget::Budget::unlimited();
    cfg.budget = budget.clone();
    let stop = |_: usize, _: usize, _: f64| {
        budget.interrupt();
    };
    let res = certify_roa(&c, &region, &cfg, Some(&stop));
    let RoaVerdict::Unknown(why) = &res.verdict else {
        panic!("a cancelled search must be unknown, got {:?}", res.verdict)
    };
    assert!(
        why.contains("interrupted") && why.contains("did not finish"),
        "{why}"
    );
    assert_eq!(res.c, None);
    assert_eq!(res.certified_fraction, 0.0);
    assert!(res.boxes < full.boxes, "{} of {}", res.boxes, full.boxes);
    // the certificate section says so, and the checker does not confirm it
    let cl = verify::closed_loop::ClosedLoopCertificate::new(
        &res,
        ControlLaw::Sontag,
        &region,
        1.0,
        cfg.samples,
    );
    assert_eq!(cl.verdict.name(), "unknown");
    assert!(cl.reason.contains("interrupted"));
    let json = serde_json::to_string(&cl).unwrap();
    let back: verify::closed_loop::ClosedLoopCertificate = serde_json::from_str(&json).unwrap();
    assert_eq!(back, cl);
    assert!(!verify::check::check_closed_loop(&cl, &m, &p).confirmed);
}

/// The plant law on a wrong model: the lifted model says ẋ = −x with no
/// input (`a = −2z²`, `b = 0`), the plant is ẋ = x + u. The model's law gives
/// u = 0 and is refuted; the plant law applies Lin–Sontag to `a = 2x²`,
/// `b = 2x`, whose decrease `a < ū|b|` holds exactly for `|x| < ū`: with
/// ū = 1 the certified level approaches ū² = 1 from below and never reaches it.
#[test]
fn plant_law_certifies_what_the_plant_allows_on_a_wrong_model() {
    let m = scalar_model(1.0, -1.0, 0.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["x"], &[&["1"]]);
    let model_law = run(&m, &p, ControlLaw::LinSontag, |_| {});
    assert_eq!(
        model_law.verdict,
        RoaVerdict::Counterexample,
        "{model_law:?}"
    );
    let res = run(&m, &p, ControlLaw::PlantLinSontag, |c| c.rel_tol = 1e-3);
    assert_eq!(res.verdict, RoaVerdict::Proved, "{res:?}");
    let c = res.c.expect("a level");
    assert!(c < 1.0, "c = {c} must stay below the true level 1");
    assert!(c > 0.98, "c = {c} should approach 1");
    // the decrease was proved through a disjunct alone, and the counterexamples lie at |x| ≥ ū
    let proved = res
        .leaves
        .iter()
        .filter(|l| matches!(l.status, ClLeafStatus::Proved(p) if p.form == verify::closed_loop::ClForm::Implied))
        .count();
    assert!(proved > 0);
    assert!(res
        .counterexamples
        .iter()
        .all(|cx| cx.x[0].abs() >= 1.0 - 1e-9));
    assert!(!res.counterexamples.is_empty());
    // independent f64 check of the deployed law inside Ω_c: Ẇ = 2x(x + u) < 0
    let cl = ClosedLoopConditions::build(&m, &p, ControlLaw::PlantLinSontag).unwrap();
    for k in 0..2000 {
        let x = -2.0 + 4.0 * (k as f64 + 0.5) / 2000.0;
        if x * x <= c && x.abs() >= 0.05 {
            let u = cl.control(&[x])[0];
            assert!(u.abs() <= 1.0 + 1e-12, "x = {x}: |u| = {}", u.abs());
            assert!(2.0 * x * (x + u) < 0.0, "x = {x}: u = {u}");
        }
    }
}

/// The unbounded plant law on ẋ = −x + x³ (no input): `a = 2x(x³ − x)`,
/// `b = 0`, so the decrease holds exactly for `0 < |x| < 1`, as for the model
/// law on the matching model: c approaches 1 from below.
#[test]
fn plant_sontag_cubic_basin() {
    let m = scalar_model(1.0, 5.0, 3.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["-x + x^3"], &[&["0"]]);
    let res = run(&m, &p, ControlLaw::PlantSontag, |c| c.rel_tol = 1e-3);
    assert_eq!(res.verdict, RoaVerdict::Proved, "{res:?}");
    let c = res.c.unwrap();
    assert!((0.99..1.0).contains(&c), "c = {c}");
}

/// A plant-law certificate is confirmed by the checker under its own law and
/// rejected when its law is relabelled as the lifted model's (whose `Ẇ` is
/// not implied by the plant's decrease).
#[test]
fn plant_law_certificate_is_checked_under_its_law() {
    use verify::check::check_closed_loop;
    use verify::closed_loop::ClosedLoopCertificate;
    let m = scalar_model(1.0, -1.0, 0.0, 2.0, 1.0, 0.05);
    let p = plant(&["x"], &["x"], &[&["1"]]);
    let res = run(&m, &p, ControlLaw::PlantLinSontag, |_| {});
    let region = Region::from_model(&m);
    let cert = ClosedLoopCertificate::new(&res, ControlLaw::PlantLinSontag, &region, 1.0, 1000);
    let ok = check_closed_loop(&cert, &m, &p);
    assert!(ok.confirmed, "{:?}", ok.problems);
    assert!(ok.proved_ok > 0);
    let mut relabelled = cert.clone();
    relabelled.law = ControlLaw::LinSontag;
    assert!(!check_closed_loop(&relabelled, &m, &p).confirmed);
}

/// A 2-state model with `Φ(x) = x`, `V = ‖x‖²` on X = [−2, 2]², no lifted
/// dynamics (the plant laws do not use them).
fn planar_identity_model(u_bar: f64, r: f64) -> Model {
    let mut m = scalar_model(1.0, -1.0, 1.0, 2.0, u_bar, r);
    let eye = vec![vec![1.0, 0.0], vec![0.0, 1.0]];
    m.system.states = vec!["x".into(), "y".into()];
    m.system.x_lb = vec![-2.0, -2.0];
    m.system.x_ub = vec![2.0, 2.0];
    m.encoder = Encoder {
        net: linear(eye.clone(), vec![0.0, 0.0]),
        input_scale: vec![1.0, 1.0],
    };
    m.decoder = linear(eye.clone(), vec![0.0, 0.0]);
    m.clf = Clf::Quadratic {
        origin: None,
        gamma: 1.0,
        n_w: 1,
        net: linear(vec![vec![0.0, 0.0], vec![0.0, 0.0]], vec![0.0, 0.0]),
    };
    m.lifted = LiftedModel {
        k_d: eye,
        b: vec![vec![vec![0.0, 0.0], vec![0.0, 0.0]]],
        c: vec![vec![0.0, 0.01]],
        t: 0.01,
    };
    m
}

/// The lowest-W-first search (the default) and the level-by-level baseline
/// on a known answer. Plant (no input): `ẋ = −x + x³`, `ẏ = −y`,
/// W = x² + y², X = [−2, 2]²: on the circle W = ρ² the largest
/// Ẇ = 2x²(x² − 1) − 2y² is 2ρ²(ρ² − 1) (at y = 0), negative exactly for
/// ρ < 1, so the true level is c = 1 (inside X, where W ≥ 4 on ∂X).
/// Within 200,000 boxes the lowest-first search certifies c ∈ (0.95, 1)
/// with `rel_tol` 5 % and c ∈ (0.99, 1) with 0.1 % (measured: 0.99951 in
/// 120,703 boxes), both confirmed by the independent checker; the
/// level-by-level one ends the same budget with a lower level (measured:
/// none above c_r at either tolerance; with 2,000,000 boxes, 0.99610).
#[test]
fn search_orders_agree_and_both_certificates_check() {
    use verify::check::check_closed_loop;
    use verify::closed_loop::{ClosedLoopCertificate, SearchOrder};
    let m = planar_identity_model(1.0, 0.05);
    let p = plant(&["x", "y"], &["-x + x^3", "-y"], &[&["0", "0"]]);
    let region = Region::from_model(&m);
    let search = |order: SearchOrder, rel_tol: f64| {
        run(&m, &p, ControlLaw::PlantSontag, |c| {
            c.order = order;
            c.rel_tol = rel_tol;
            c.samples = 1000;
            c.max_boxes = 200_000;
        })
    };
    let claim_holds = |c: f64| {
        // sampled check of the claim: Ẇ < 0 at points of Ω_c \ B_r
        for i in 0..=200 {
            for j in 0..=200 {
                let (x, y) = (-2.0 + 0.02 * i as f64, -2.0 + 0.02 * j as f64);
                let w = x * x + y * y;
                if w <= c && w > 0.05 * 0.05 {
                    let wdot = 2.0 * x * (-x + x * x * x) - 2.0 * y * y;
                    assert!(wdot < 0.0, "c = {c} contains ({x}, {y}) with Wdot = {wdot}");
                }
            }
        }
    };
    let (mut c, mut fine_boxes) = (0.0, 0);
    for (rel_tol, at_least) in [(0.05, 0.95), (1e-3, 0.99)] {
        let res = search(SearchOrder::LowestW, rel_tol);
        assert_eq!(res.verdict, RoaVerdict::Proved, "rel_tol {rel_tol}");
        c = res.c.expect("a level");
        fine_boxes = res.boxes;
        assert!(
            c > at_least && c < 1.0,
            "rel_tol {rel_tol}: c = {c}, the true level is 1"
        );
        claim_holds(c);
        // the certified volume is a lower bound of Ω_c's (the disc W ≤ c,
        // π c of X's 16), and the W-only refinement of the straddling leaves
        // brings it close
        let disc = std::f64::consts::PI * c / 16.0;
        assert!(
            res.certified_fraction <= disc && res.certified_fraction > 0.9 * disc,
            "rel_tol {rel_tol}: certified {} of X, the disc W <= c is {disc}",
            res.certified_fraction
        );
        let cert = ClosedLoopCertificate::new(&res, ControlLaw::PlantSontag, &region, 1.0, 1000);
        let chk = check_closed_loop(&cert, &m, &p);
        assert!(chk.confirmed, "rel_tol {rel_tol}: {:?}", chk.problems);
    }
    let baseline = search(SearchOrder::LevelByLevel, 1e-3);
    assert!(
        baseline.c.is_none_or(|b| b < c),
        "level-by-level c = {:?} in {} boxes, lowest-first c = {c} in {}",
        baseline.c,
        baseline.boxes,
        fine_boxes
    );
}

/// Boxes inside `Ω_{c_r}` need no proof, and that is what the claim needs.
/// Plant (no input): `ẋ = x(0.0225 − x²)`, `ẏ = −y`, with W = x² + 4y²
/// (Φ = (x, 2y)), r = 0.1, X = [−2, 2]². W rises along the x axis for
/// 0 < |x| < 0.15, inside `Ω_{c_r}` (c_r ≥ 4r² = 0.04, W ≤ 0.0225 there), and
/// falls wherever W ≥ 0.04 outside B_r (there `8y² ≥ 2(0.04 − x²)`, so
/// `Ẇ ≤ 2.045x² − 2x⁴ − 0.08 < 0` for x² < 0.04, and `2x²(0.0225 − x²) < 0`
/// beyond). With the exclusion off, every box outside B_r must decrease,
/// which fails at 0.1 < |x| < 0.15 (W < c_r): no level above c_r. With it on (the default) the level reaches the
/// boundary of X (min W on ∂X is 4), the checker confirms the sublevel
/// leaves, and a proved leaf relabelled as sublevel is rejected.
#[test]
fn boxes_inside_the_ball_level_need_no_proof() {
    use verify::check::check_closed_loop;
    use verify::closed_loop::ClosedLoopCertificate;
    let mut m = planar_identity_model(1.0, 0.1);
    m.encoder = Encoder {
        net: linear(vec![vec![1.0, 0.0], vec![0.0, 2.0]], vec![0.0, 0.0]),
        input_scale: vec![1.0, 1.0],
    };
    let p = plant(&["x", "y"], &["x * (0.0225 - x^2)", "-y"], &[&["0", "0"]]);
    let region = Region::from_model(&m);
    let search = |exclude: bool| {
        run(&m, &p, ControlLaw::PlantSontag, |c| {
            c.exclude_sublevel = exclude;
            c.samples = 1000;
            c.max_boxes = 200_000;
        })
    };
    let off = search(false);
    assert_ne!(off.verdict, RoaVerdict::Proved, "c = {:?}", off.c);
    assert!(
        off.c.is_none_or(|c| c <= off.c_r),
        "c = {:?}, c_r = {}",
        off.c,
        off.c_r
    );
    let on = search(true);
    assert_eq!(on.verdict, RoaVerdict::Proved);
    let c = on.c.expect("a level");
    assert!(on.c_r >= 0.04 && on.c_r < 0.05, "c_r = {}", on.c_r);
    assert!(
        c > 3.8 && c < 4.0,
        "c = {c}; W > c on the boundary of X needs c < 4"
    );
    // the claim at a grid of points: Ẇ < 0 where c_r ≤ W ≤ c outside B_r
    for i in 0..=400 {
        for j in 0..=400 {
            let (x, y) = (-2.0 + 0.01 * i as f64, -2.0 + 0.01 * j as f64);
            let w = x * x + 4.0 * y * y;
            if w >= on.c_r && w <= c && x * x + y * y > 0.01 {
                let wdot = 2.0 * x * x * (0.0225 - x * x) - 8.0 * y * y;
                assert!(wdot < 0.0, "({x}, {y}): W = {w}, Wdot = {wdot}");
            }
        }
    }
    let sub = on
        .leaves
        .iter()
        .filter(|l| l.status == ClLeafStatus::Sublevel)
        .count();
    assert!(sub > 0);
    let cert = ClosedLoopCertificate::new(&on, ControlLaw::PlantSontag, &region, 1.0, 1000);
    let chk = check_closed_loop(&cert, &m, &p);
    assert!(chk.confirmed, "{:?}", chk.problems);
    assert_eq!(chk.sublevel_ok, sub);

    // a proved leaf above c_r relabelled as sublevel
    let mut relabel = cert.clone();
    let k = relabel
        .leaves
        .iter()
        .position(|l| matches!(l.status, ClLeafStatus::Proved(_)) && l.w_lo > 2.0 * on.c_r)
        .expect("a proved leaf well above c_r");
    relabel.leaves[k].status = ClLeafStatus::Sublevel;
    let bad = check_closed_loop(&relabel, &m, &p);
    assert!(!bad.confirmed);
    assert!(
        bad.problems.iter().any(|p| p.contains("inside Omega_c_r")),
        "{:?}",
        bad.problems
    );
}

/// A ball too large for W's level sets is fitted to W. W = x² + 100y²
/// (encoder diag(1, 10)), plant ẋ = −x, ẏ = −y (Ẇ < 0 off the origin),
/// X = [−2, 2]², spec r = 0.3: W reaches 9 on B_r but only 4 on ∂X (at
/// (±2, 0)), so no level c with c_r < c < 4 exists for that ball. Without
/// the fit the search certifies nothing; with it the ball shrinks until its
/// bound of W is below half the sampled level (4), the level approaches 4,
/// the certificate records the smaller r and why, the checker confirms it,
/// and rejects it with the spec's r put back or the fit record removed.
#[test]
fn a_ball_too_large_for_w_is_fitted() {
    use verify::check::check_closed_loop;
    use verify::closed_loop::ClosedLoopCertificate;
    let mut m = planar_identity_model(1.0, 0.3);
    m.encoder = Encoder {
        net: linear(vec![vec![1.0, 0.0], vec![0.0, 10.0]], vec![0.0, 0.0]),
        input_scale: vec![1.0, 1.0],
    };
    let p = plant(&["x", "y"], &["-x", "-y"], &[&["0", "0"]]);
    let region = Region::from_model(&m);
    let search = |fit: bool| {
        run(&m, &p, ControlLaw::PlantSontag, |c| {
            c.fit_ball = fit;
            c.samples = 1000;
        })
    };
    let spec_ball = search(false);
    assert_ne!(
        spec_ball.verdict,
        RoaVerdict::Proved,
        "c = {:?}",
        spec_ball.c
    );
    assert!(spec_ball.c_r >= 9.0, "c_r = {}", spec_ball.c_r);
    assert_eq!(spec_ball.r, 0.3);
    assert!(spec_ball.ball_fit.is_none());

    let fitted = search(true);
    assert_eq!(fitted.verdict, RoaVerdict::Proved, "{:?}", fitted.verdict);
    let fit = fitted.ball_fit.clone().expect("the ball was fitted");
    assert_eq!(fit.spec_r, 0.3);
    assert!(fit.spec_c_r >= 9.0);
    // the sampled estimate is the least W on ∂X (no failing points)
    assert!(
        fit.level_estimate >= 4.0 && fit.level_estimate < 4.1,
        "{fit:?}"
    );
    let (r, c, c_r) = (fitted.r, fitted.c.expect("a level"), fitted.c_r);
    assert!(r < 0.3 && r > 0.0, "r = {r}");
    assert!(c_r <= 0.5 * fit.level_estimate, "c_r = {c_r}");
    assert!(c > 3.9 && c < 4.0, "c = {c}");
    // c_r bounds W on the fitted ball: dense samples of its boundary circle
    for k in 0..10_000 {
        let t = k as f64 * std::f64::consts::TAU / 10_000.0;
        let (x, y) = (r * t.cos(), r * t.sin());
        assert!(x * x + 100.0 * y * y <= c_r, "W({x}, {y}) > c_r = {c_r}");
    }
    let cert = ClosedLoopCertificate::new(&fitted, ControlLaw::PlantSontag, &region, 1.0, 1000);
    assert_eq!(cert.r, r);
    assert!(
        cert.claim.contains(&format!("|x|_2 <= {r}")),
        "{}",
        cert.claim
    );
    let chk = check_closed_loop(&cert, &m, &p);
    assert!(chk.confirmed, "{:?}", chk.problems);

    // the spec's r put back: leaves meeting the larger ball have W above c_r
    let mut widened = cert.clone();
    widened.r = 0.3;
    widened.ball_fit = None;
    let bad = check_closed_loop(&widened, &m, &p);
    assert!(!bad.confirmed);
    assert!(
        bad.problems.iter().any(|p| p.contains("meets the ball")),
        "{:?}",
        bad.problems
    );
    // a smaller r without the record of why
    let mut unrecorded = cert.clone();
    unrecorded.ball_fit = None;
    let bad = check_closed_loop(&unrecorded, &m, &p);
    assert!(!bad.confirmed);
    // a larger r than the model's
    let mut larger = cert;
    larger.r = 0.5;
    assert!(!check_closed_loop(&larger, &m, &p).confirmed);
}

/// ẋ = −x − x·sqrt(x + 0.5) (W = x², no input) is undefined for x < −0.5.
/// The interval sqrt encloses only the defined part of a box (there `f`
/// looks like −x, decreasing), so without the plant's domain condition the
/// whole box would be certified; with it no level reaches x = −0.5, where W
/// is 0.25. The same plant shifted to sqrt(x + 1.5), defined on all of X,
/// certifies up to the boundary: the condition costs nothing where it holds.
#[test]
fn no_decrease_is_proved_where_the_plant_is_undefined() {
    let m = scalar_model(1.0, -1.0, 1.0, 1.0, 1.0, 0.05);
    let partial = plant(&["x"], &["-x - x * sqrt(x + 0.5)"], &[&["0"]]);
    let c = ClosedLoopConditions::build(&m, &partial, ControlLaw::PlantSontag).unwrap();
    assert!(!c.plant_defined_on(&[symbolic::Interval::new(-0.8, -0.6)]));
    assert!(!c.plant_defined_on(&[symbolic::Interval::new(-0.6, 0.2)]));
    assert!(c.plant_defined_on(&[symbolic::Interval::new(-0.49, 1.0)]));
    // on a box left of −0.5 the decrease enclosures say nothing
    let e = c.enclose(&[symbolic::Interval::new(-0.8, -0.6)]);
    assert!(e.iv[symbolic::plant::CL_WDOT_STABLE].hi.is_infinite());
    let res = run(&m, &partial, ControlLaw::PlantSontag, |c| c.rel_tol = 1e-3);
    let level = res.c.expect("a level");
    assert!(level <= 0.25, "c = {level}: certified where f is undefined");
    assert!(level > 0.2, "c = {level}");
    assert_eq!(res.verdict, RoaVerdict::Proved, "{res:?}");
    // the dReal query asks for the undefined points too (dReal prunes them
    // where the sqrt is evaluated): W ≤ c outside the ball with x + 0.5 < 0
    let region = Region::from_model(&m);
    let cert = ClosedLoopCertificate::new(&res, ControlLaw::PlantSontag, &region, 1.0, 1000);
    let (query, _) = verify::closed_loop::closed_loop_dreal_query(&c, &region, &cert)
        .expect("a level")
        .expect("query");
    let last = query
        .lines()
        .rev()
        .find(|l| l.contains("(assert"))
        .expect("an assert");
    // the argument is a shared term (a macro over x): find its definition
    let (_, tail) = last
        .rsplit_once("(or (< (")
        .unwrap_or_else(|| panic!("no domain disjunct in: {last}"));
    let name = tail.split_whitespace().next().expect("a macro name");
    let def = query
        .lines()
        .find(|l| l.starts_with(&format!("(define-fun {name} ")))
        .unwrap_or_else(|| panic!("{name} not defined"));
    assert!(def.contains("(+ x 0.5)"), "{def}");
    let plain = plant(&["x"], &["-x - x^3"], &[&["0"]]);
    let pc = ClosedLoopConditions::build(&m, &plain, ControlLaw::PlantSontag).unwrap();
    let pres = run(&m, &plain, ControlLaw::PlantSontag, |_| {});
    let pcert = ClosedLoopCertificate::new(&pres, ControlLaw::PlantSontag, &region, 1.0, 1000);
    let (pquery, _) = verify::closed_loop::closed_loop_dreal_query(&pc, &region, &pcert)
        .expect("a level")
        .expect("query");
    assert!(
        !pquery.contains("(< ("),
        "a domain disjunct without sqrt: {pquery}"
    );
    let defined = plant(&["x"], &["-x - x * sqrt(x + 1.5)"], &[&["0"]]);
    let res = run(&m, &defined, ControlLaw::PlantSontag, |c| c.rel_tol = 1e-3);
    let level = res.c.expect("a level");
    assert!(level > 0.97, "c = {level}");
    // log's condition is strict: log(x + 0.5) needs x > −0.5
    let log_plant = plant(&["x"], &["-x + 0 * log(x + 0.5)"], &[&["0"]]);
    let c = ClosedLoopConditions::build(&m, &log_plant, ControlLaw::PlantSontag).unwrap();
    assert!(!c.plant_defined_on(&[symbolic::Interval::new(-0.5, 0.0)]));
    assert!(c.plant_defined_on(&[symbolic::Interval::new(-0.49, 0.0)]));
}
