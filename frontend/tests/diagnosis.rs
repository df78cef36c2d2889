//! The run diagnosis (`frontend::diagnosis`) against independent references:
//! the true Ẇ against central differences of W along the plant's velocity,
//! `min_{|u| ≤ ū} Ẇ` against the two end points of the input interval, and
//! the causes on plants altered so that the answer is known (inputs with the
//! wrong sign: the model is wrong; no actuation: no admissible input).

use std::path::Path;

use frontend::closed_loop::{sample_states, spec_of_model};
use frontend::diagnosis::{diagnose, Cause, Failure, FailurePoint, Place, Probe};
use frontend::sim::Plant;
use symbolic::controller::{deterministic_limits, ControllerIr, ControllerTapes};
use symbolic::model::Model;
use symbolic::Graph;

fn fixture() -> Model {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../verify/benches/fixtures/pendulum/model.json");
    koopcert_io::load_model(&p).expect("pendulum fixture").0
}

/// The model's plant with every input column multiplied by `scale`.
fn plant_with_g_scaled(model: &Model, scale: f64) -> Plant {
    let spec = spec_of_model(model).unwrap();
    let ir = spec.plant.expect("the fixture's spec has f and g");
    let mut g = Graph::with_vars(&model.system.states);
    let vars = g.vars();
    let f = g.import(&ir.graph, &ir.f, &vars);
    let k = g.constant(scale);
    let cols: Vec<Vec<_>> =
        ir.g.iter()
            .map(|col| {
                g.import(&ir.graph, col, &vars)
                    .into_iter()
                    .map(|e| g.mul(k, e))
                    .collect()
            })
            .collect();
    Plant::from_graph(&g, &f, &cols)
}

fn true_plant(model: &Model) -> Plant {
    plant_with_g_scaled(model, 1.0)
}

/// Points of X outside 2r (seeded).
fn points(model: &Model, count: usize, seed: u64) -> Vec<Vec<f64>> {
    let s = &model.system;
    sample_states(&s.x_lb, &s.x_ub, count, seed)
        .into_iter()
        .filter(|x| x.iter().map(|v| v * v).sum::<f64>().sqrt() > 2.0 * s.r)
        .collect()
}

#[test]
fn true_wdot_matches_central_differences_along_the_velocity() {
    let model = fixture();
    let plant = true_plant(&model);
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    let probe = Probe::new(&model, &ir, true, Some(&plant));
    let tapes = ControllerTapes::new(&ir, true);
    let w = |x: &[f64]| tapes.eval(x).v;
    let u_bar = model.system.u_bar;
    let h = 1e-6;
    let fd_wdot = |x: &[f64], u: &[f64]| {
        let v = plant.deriv(x, u);
        let xp: Vec<f64> = x.iter().zip(&v).map(|(a, b)| a + h * b).collect();
        let xm: Vec<f64> = x.iter().zip(&v).map(|(a, b)| a - h * b).collect();
        (w(&xp) - w(&xm)) / (2.0 * h)
    };
    let xs = points(&model, 60, 11);
    assert!(xs.len() > 40);
    for x in &xs {
        let rep = probe.point(&FailurePoint {
            x: x.clone(),
            failure: Failure::ClosedLoopDecrease,
        });
        let scale = 1.0 + rep.wdot_true.unwrap().abs();
        let fd = fd_wdot(x, &rep.u);
        assert!(
            (rep.wdot_true.unwrap() - fd).abs() <= 1e-5 * scale,
            "x = {x:?}: Wdot {} vs central difference {fd}",
            rep.wdot_true.unwrap()
        );
        // m = 1: Ẇ is affine in u, so its minimum over |u| ≤ ū is at ±ū
        let best = fd_wdot(x, &[u_bar]).min(fd_wdot(x, &[-u_bar]));
        assert!(
            (rep.best_true.unwrap() - best).abs() <= 1e-5 * (1.0 + best.abs()),
            "x = {x:?}: min Wdot {} vs end points {best}",
            rep.best_true.unwrap()
        );
        assert!(rep.saturation < 1.0, "Lin–Sontag stays below u_bar");
        assert!((rep.w - w(x)).abs() <= 1e-12 * (1.0 + w(x).abs()));
    }
}

#[test]
fn inputs_with_the_wrong_sign_are_diagnosed_as_the_model() {
    let model = fixture();
    let flipped = plant_with_g_scaled(&model, -1.0);
    let right = true_plant(&model);
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    let probe = Probe::new(&model, &ir, true, Some(&flipped));
    let probe_right = Probe::new(&model, &ir, true, Some(&right));
    // the failing points of the flipped plant: true Ẇ ≥ 0 under k
    let mut failing = Vec::new();
    for x in points(&model, 2000, 5) {
        let p = FailurePoint {
            x,
            failure: Failure::ClosedLoopDecrease,
        };
        let rep = probe.point(&p);
        // min over |u| ≤ ū does not depend on the sign of G
        let other = probe_right.point(&p).best_true.unwrap();
        assert!((rep.best_true.unwrap() - other).abs() <= 1e-9 * (1.0 + other.abs()));
        if rep.wdot_true.unwrap() >= 0.0 {
            failing.push(p);
        }
    }
    assert!(failing.len() >= 50, "{} failing points", failing.len());
    let d = diagnose(&model, &probe, &failing, 1);
    assert_eq!(d.points.len(), failing.len());
    assert_eq!(d.main_cause(), Some(Cause::ModelMismatch), "{:?}", d.causes);
    // where the model predicts a decrease the plant does not have, the
    // model's error in Ẇ is at least the predicted decrease
    for p in d.points.iter().filter(|p| p.cause == Cause::ModelMismatch) {
        assert!(p.wdot_model < 0.0 && p.wdot_true.unwrap() >= 0.0);
    }
    let text = d.lines().join("\n");
    assert!(
        text.contains("the lifted model predicts a decrease"),
        "{text}"
    );
    assert!(text.contains("try: more data"), "{text}");
    // and says how the model's error there compares with its usual one
    assert!(
        text.contains("note: the model is locally worse there")
            || text.contains("note: the model's error in dW/dt there is"),
        "{text}"
    );
    assert!(text.contains("[training] trajectories"), "{text}");
    assert_eq!(d.places.iter().sum::<usize>(), failing.len());
    // the face line says "most" only of most of the points
    let n = failing.len();
    let mut few = d.clone();
    few.faces = vec![(1, false, 1)];
    let text = few.lines().join("\n");
    let state = &model.system.states[1];
    assert!(
        text.contains(&format!(
            "the face most of them lie near: the lower face of {state} (1 of {n})"
        )) && !text.contains("most lie near"),
        "{text}"
    );
    few.faces = vec![(1, true, n / 2 + 1)];
    let text = few.lines().join("\n");
    assert!(
        text.contains(&format!(
            "most lie near the upper face of {state} ({} of {n})",
            n / 2 + 1
        )),
        "{text}"
    );
    let (lo, hi) = d.bbox.clone().unwrap();
    for p in &failing {
        for i in 0..2 {
            assert!(lo[i] <= p.x[i] && p.x[i] <= hi[i]);
        }
    }
}

#[test]
fn a_plant_without_actuation_has_no_admissible_input() {
    let model = fixture();
    let unactuated = plant_with_g_scaled(&model, 0.0);
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    let probe = Probe::new(&model, &ir, true, Some(&unactuated));
    let failing: Vec<FailurePoint> = points(&model, 1000, 9)
        .into_iter()
        .map(|x| FailurePoint {
            x,
            failure: Failure::ClosedLoopDecrease,
        })
        .filter(|p| probe.point(p).wdot_true.unwrap() >= 0.0)
        .collect();
    assert!(failing.len() >= 20, "{} failing points", failing.len());
    let d = diagnose(&model, &probe, &failing, 2);
    assert_eq!(d.causes[1], failing.len(), "{:?}", d.causes);
    assert_eq!(d.main_cause(), Some(Cause::NoAdmissibleInput));
    let text = d.lines().join("\n");
    assert!(text.contains("raise `u_bar`"), "{text}");
}

#[test]
fn positivity_failures_and_lifted_failures_keep_their_kind() {
    let model = fixture();
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    // data-only view: no plant, so no true Ẇ and no model error
    let probe = Probe::new(&model, &ir, true, None);
    let pts = [
        FailurePoint {
            x: vec![0.5, 0.5],
            failure: Failure::LiftedPositivity,
        },
        FailurePoint {
            x: vec![-0.5, 0.25],
            failure: Failure::LiftedDecrease,
        },
        FailurePoint {
            x: vec![0.9, -0.1],
            failure: Failure::LiftedDecrease,
        },
    ];
    let d = diagnose(&model, &probe, &pts, 3);
    assert_eq!(d.points[0].cause, Cause::NotPositive);
    assert_eq!(d.points[1].cause, Cause::ClfOnModel);
    assert_eq!(d.main_cause(), Some(Cause::ClfOnModel));
    assert!(d.points.iter().all(|p| p.wdot_true.is_none()));
    assert_eq!(d.model_error_typical, None);
    assert!(d
        .lines()
        .join("\n")
        .contains("not available (f and g unknown)"));
}

#[test]
fn places_in_x() {
    use frontend::diagnosis::place;
    let (lb, ub) = ([-1.0, -2.0], [1.0, 2.0]);
    assert_eq!(place(&[0.05, 0.1], &lb, &ub, 0.1), Place::NearBall);
    assert_eq!(place(&[0.97, 0.0], &lb, &ub, 0.1), Place::NearBoundary);
    assert_eq!(place(&[0.0, -1.85], &lb, &ub, 0.1), Place::NearBoundary);
    assert_eq!(place(&[0.5, 0.5], &lb, &ub, 0.1), Place::Interior);
}

#[test]
fn no_counterexample_says_so() {
    let model = fixture();
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    let probe = Probe::new(&model, &ir, true, None);
    let d = diagnose(&model, &probe, &[], 0);
    assert_eq!(d.main_cause(), None);
    let text = d.lines().join("\n");
    assert!(text.contains("no re-checked counterexample"), "{text}");
    assert!(text.contains("--prove-time-limit"), "{text}");
}

#[test]
fn a_ball_whose_bound_reaches_w_on_the_boundary_is_named_as_the_limit() {
    use frontend::diagnosis::boundary_min_w;
    let model = fixture();
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    let probe = Probe::new(&model, &ir, true, None);
    let (w, _) = boundary_min_w(&probe, &model.system.x_lb, &model.system.x_ub);
    let mut d = diagnose(&model, &probe, &[], 0);
    // c_r below W on ∂X: a level can fit, the ball is not the limit
    d.set_ball(&probe, &model, 0.1, 0.5 * w);
    assert_eq!(d.ball, None);
    assert!(!d.lines().join("\n").contains("the ball is too large"));
    // c_r at W's least value on ∂X: it is, and the advice is a smaller r
    d.set_ball(&probe, &model, 0.1, w);
    let b = d.ball.clone().expect("the ball as the limit");
    assert_eq!((b.r, b.c_r, b.boundary_w), (0.1, w, w));
    let text = d.lines().join("\n");
    assert!(
        text.starts_with("limit: the ball is too large for W: W on B_r (r = 0.1)"),
        "{text}"
    );
    assert!(text.contains("try: a smaller `r`"), "{text}");
}

#[test]
fn least_w_on_the_boundary_is_on_the_boundary_and_below_the_corners() {
    use frontend::diagnosis::boundary_min_w;
    let model = fixture();
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    let probe = Probe::new(&model, &ir, true, None);
    let tapes = ControllerTapes::new(&ir, true);
    let (lb, ub) = (&model.system.x_lb, &model.system.x_ub);
    let (w, x) = boundary_min_w(&probe, lb, ub);
    assert!((tapes.eval(&x).v - w).abs() <= 1e-12 * (1.0 + w.abs()));
    assert!(
        (0..2).any(|i| x[i] == lb[i] || x[i] == ub[i]),
        "{x:?} is not on the boundary"
    );
    for corner in [
        [lb[0], lb[1]],
        [lb[0], ub[1]],
        [ub[0], lb[1]],
        [ub[0], ub[1]],
    ] {
        assert!(w <= tapes.eval(&corner).v);
    }
    // and not far above dense random sampling of the faces (a 32-point grid
    // per face against 4000 random face points)
    let mut rng = 0x1234_5678_u64;
    let mut next = || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut least = f64::INFINITY;
    for k in 0..4000 {
        let face = k % 2;
        let mut p = [0.0; 2];
        for i in 0..2 {
            p[i] = lb[i] + (ub[i] - lb[i]) * next();
        }
        p[face] = if k % 4 < 2 { lb[face] } else { ub[face] };
        least = least.min(tapes.eval(&p).v);
    }
    assert!(
        w <= least + 0.05 * least.abs(),
        "grid {w} vs random {least}"
    );
}

#[test]
fn limiting_box_sampling_tells_real_failures_from_thin_margins() {
    use frontend::diagnosis::probe_box;
    let model = fixture();
    let ir = ControllerIr::build(&model, &deterministic_limits()).unwrap();
    let right = true_plant(&model);
    let flipped = plant_with_g_scaled(&model, -1.0);
    let r = model.system.r;
    // a box that the flipped plant's failing points hit, found by sampling
    let probe_flipped = Probe::new(&model, &ir, true, Some(&flipped));
    let x = points(&model, 2000, 5)
        .into_iter()
        .find(|x| {
            probe_flipped
                .point(&FailurePoint {
                    x: x.clone(),
                    failure: Failure::ClosedLoopDecrease,
                })
                .wdot_true
                .unwrap()
                > 0.0
        })
        .expect("the flipped plant fails somewhere");
    let (lo, hi): (Vec<f64>, Vec<f64>) = x.iter().map(|v| (v - 1e-3, v + 1e-3)).unzip();
    let b = probe_box(&probe_flipped, &lo, &hi, 0.0, "above-level").unwrap();
    assert!(b.fails() && b.samples == 4096, "{b:?}");
    for i in 0..2 {
        assert!(lo[i] <= b.max_wdot.1[i] && b.max_wdot.1[i] <= hi[i]);
    }
    // with the true plant the same tiny box decreases wherever the fixture's
    // lifted certificate holds and the controller acts; compare with dense
    // evaluation of the same grid's points
    let probe = Probe::new(&model, &ir, true, Some(&right));
    let b = probe_box(&probe, &lo, &hi, 0.0, "unresolved").unwrap();
    let at = probe.point(&FailurePoint {
        x: b.max_wdot.1.clone(),
        failure: Failure::ClosedLoopDecrease,
    });
    assert_eq!(at.wdot_true.unwrap(), b.max_wdot.0);
    assert_eq!(b.fails(), b.max_wdot.0 >= 0.0);
    // a box inside the ball has no sampled point
    let b = probe_box(
        &probe,
        &[-r / 4.0, -r / 4.0],
        &[r / 4.0, r / 4.0],
        0.0,
        "unresolved",
    )
    .unwrap();
    assert_eq!(b.samples, 0);
    assert!(!b.fails());
    // no plant: nothing to sample
    let none = Probe::new(&model, &ir, true, None);
    assert!(probe_box(&none, &lo, &hi, 0.0, "unresolved").is_none());
}
