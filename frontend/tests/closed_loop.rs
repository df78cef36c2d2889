//! The closed loop's plumbing against independent references: zero-order
//! hold (each state is one RK4 step of the plant under the controller's
//! output at the previous state), the settling definition, and the
//! dynamic-size Sontag formulas against the runtime's fixed-size ones.

use frontend::closed_loop::{
    sample_states, simulate, simulate_summaries, sontag_into, Controller, RunSummary, Summary,
    SUMMARY_LANES,
};
use frontend::sim::Plant;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};

/// A small pendulum-shaped model with fixed weights.
fn model() -> Model {
    let dense = |w: Vec<Vec<f64>>, b: Vec<f64>, activation| Dense {
        weight: w,
        bias: b,
        activation,
    };
    let enc = Mlp {
        layers: vec![
            dense(
                vec![vec![0.8, -0.3], vec![0.2, 0.9], vec![-0.5, 0.4]],
                vec![0.1, -0.2, 0.05],
                Activation::Tanh,
            ),
            dense(
                vec![
                    vec![1.0, 0.2, -0.3],
                    vec![-0.4, 0.8, 0.5],
                    vec![0.3, -0.2, 0.9],
                ],
                vec![0.0, 0.1, -0.1],
                Activation::Linear,
            ),
        ],
    };
    let clf_net = Mlp {
        layers: vec![dense(
            vec![vec![0.3, -0.1, 0.2]; 3],
            vec![0.1, 0.0, -0.1],
            Activation::Tanh,
        )],
    };
    let t = 0.01;
    let k_d = vec![
        vec![1.0 - t, 0.5 * t, 0.0],
        vec![-0.5 * t, 1.0 - t, 0.1 * t],
        vec![0.0, -0.1 * t, 1.0 - 2.0 * t],
    ];
    let b = vec![vec![
        vec![0.0, t, 0.0],
        vec![-t, 0.0, 0.5 * t],
        vec![0.2 * t, 0.0, 0.0],
    ]];
    let spec_toml = frontend::spec::builtin_source("pendulum")
        .unwrap()
        .to_string();
    let spec = frontend::spec::SystemSpec::from_toml_str(&spec_toml, "builtin:pendulum").unwrap();
    Model {
        system: SystemSummary {
            name: "pendulum".into(),
            states: spec.states.clone(),
            inputs: spec.inputs.clone(),
            t: spec.t,
            x_lb: spec.x_lb.clone(),
            x_ub: spec.x_ub.clone(),
            // the loaders check the summary against spec_toml
            u_bar: spec.u_bar,
            r: spec.r,
            spec_toml,
        },
        encoder: Encoder {
            net: enc,
            input_scale: vec![1.0, 1.0],
        },
        decoder: Mlp {
            layers: vec![dense(
                vec![vec![1.0, 0.0, 0.0], vec![0.0, 1.0, 0.0]],
                vec![0.0, 0.0],
                Activation::Linear,
            )],
        },
        clf: Clf::Quadratic {
            origin: None,
            gamma: 0.5,
            n_w: 1,
            net: clf_net,
        },
        lifted: LiftedModel {
            k_d,
            b,
            c: Vec::new(),
            t,
        },
        seed: 1,
        metrics: Default::default(),
        history: Vec::new(),
    }
}

#[test]
fn each_step_is_rk4_under_the_held_control() {
    let m = model();
    let (spec, plant) = frontend::closed_loop::plant_of_model(&m).unwrap();
    let ctrl = Controller::from_model(&m, false).unwrap();
    let run = simulate(&plant, &ctrl, &[0.6, -0.3], 200, spec.t, 0.1);
    assert_eq!(run.x.len(), 201);
    assert_eq!(run.u.len(), 200);
    for k in 0..200 {
        let (u, v) = ctrl.eval(&run.x[k]);
        assert_eq!(u, run.u[k]);
        assert_eq!(v, run.v[k]);
        let next = Plant::new(spec.plant.as_ref().unwrap()).step(&run.x[k], &u, spec.t);
        assert_eq!(next, run.x[k + 1], "step {k}");
    }
    // V(Φ(0)) = 0 and the lifted origin is an equilibrium of the law
    let (u0, v0) = ctrl.eval(&[0.0, 0.0]);
    assert_eq!(v0, 0.0);
    assert!(u0.iter().all(|u| *u == 0.0));
}

#[test]
fn batched_summaries_are_those_of_the_simulated_runs() {
    let m = model();
    let (spec, plant) = frontend::closed_loop::plant_of_model(&m).unwrap();
    // more starts than one batch, the last batch partial; a NaN start (the
    // control is non-finite at once) and a huge one (the RK4 step overflows)
    let mut x0s = sample_states(&spec.x_lb, &spec.x_ub, SUMMARY_LANES + 13, 3);
    x0s[5] = vec![f64::NAN, 0.0];
    x0s[SUMMARY_LANES + 2] = vec![1e308, 1e308];
    for saturate in [true, false] {
        let ctrl = Controller::from_model(&m, saturate).unwrap();
        let mut w: Vec<f64> = x0s
            .iter()
            .map(|x| ctrl.eval(x).1)
            .filter(|w| w.is_finite())
            .collect();
        w.sort_by(f64::total_cmp);
        let c = w[w.len() / 2];
        for (steps, r, level) in [
            (300, 0.3, Some((c, 0.1 * c))),
            (300, 0.3, None),
            (0, 0.3, Some((c, 0.1 * c))),
            (40, 1e3, Some((c, -1.0))),
        ] {
            let want: Vec<RunSummary> = x0s
                .iter()
                .map(|x| RunSummary::of_run(&simulate(&plant, &ctrl, x, steps, spec.t, r), level))
                .collect();
            let got = simulate_summaries(&plant, &ctrl, &x0s, steps, spec.t, r, level);
            // the same runs: bitwise equal figures (NaN-free but for the NaN start's W)
            assert_eq!(got.len(), want.len());
            for (k, (g, w)) in got.iter().zip(&want).enumerate() {
                assert_eq!(
                    format!("{g:?}"),
                    format!("{w:?}"),
                    "start {k} {:?}, steps {steps}, saturate {saturate}",
                    x0s[k]
                );
            }
            if steps > 0 {
                assert!(got[5].diverged, "{:?}", got[5]);
                assert!(
                    got[SUMMARY_LANES + 2].diverged,
                    "{:?}",
                    got[SUMMARY_LANES + 2]
                );
            }
            if steps == 300 {
                assert!(got.iter().any(|g| g.converged()) && got.iter().any(|g| !g.converged()));
                if let Some(t) = got[0].level {
                    assert_eq!(t.first, Some(ctrl.eval(&x0s[0]).1));
                }
            }
            let runs: Vec<_> = x0s
                .iter()
                .map(|x| simulate(&plant, &ctrl, x, steps, spec.t, r))
                .collect();
            assert_eq!(
                Summary::of_summaries(&got, spec.t, steps, r),
                Summary::of(&runs, spec.t, steps, r)
            );
        }
    }
}

#[test]
fn settling_is_the_last_entry_into_the_ball() {
    let m = model();
    let (spec, plant) = frontend::closed_loop::plant_of_model(&m).unwrap();
    let ctrl = Controller::from_model(&m, true).unwrap();
    for x0 in sample_states(&spec.x_lb, &spec.x_ub, 5, 9) {
        // with a large goal radius every state is inside: settled at 0
        let big = simulate(&plant, &ctrl, &x0, 50, spec.t, 1e3);
        assert_eq!(big.settled_at, Some(0));
        let r = 0.5;
        let run = simulate(&plant, &ctrl, &x0, 300, spec.t, r);
        let norm = |x: &[f64]| x.iter().map(|v| v * v).sum::<f64>().sqrt();
        let expected = (0..run.x.len())
            .rev()
            .take_while(|&k| norm(&run.x[k]) < r)
            .last();
        assert_eq!(run.settled_at, expected);
        // saturated law: ‖u‖ ≤ ū everywhere
        for u in &run.u {
            assert!(norm(u) <= m.system.u_bar * (1.0 + 1e-15));
        }
        let s = Summary::of(std::slice::from_ref(&run), spec.t, 300, r);
        assert_eq!(s.converged, usize::from(expected.is_some()));
    }
}

#[test]
fn dynamic_sontag_equals_the_runtime_bit_for_bit() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    for _ in 0..20_000 {
        let a: f64 = rng.random_range(-2.0..2.0) * 10f64.powi(rng.random_range(-5..3));
        let b = [
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0) * 1e-3,
        ];
        let u_bar: f64 = rng.random_range(0.1..5.0);
        let mut u = [0.0; 2];
        sontag_into(a, &b, u_bar, false, &mut u);
        assert_eq!(u, runtime::sontag(a, &b));
        sontag_into(a, &b, u_bar, true, &mut u);
        assert_eq!(u, runtime::lin_sontag(a, &b, u_bar));
        let mut u1 = [0.0; 1];
        sontag_into(a, &b[..1], u_bar, false, &mut u1);
        assert_eq!(u1, runtime::sontag(a, &[b[0]]));
    }
}

/// Diagnostic (run by hand): `KOOPCERT_MODEL=m.json cargo test -p
/// koopcert-frontend --test closed_loop -- --ignored --nocapture` prints, at
/// random states, the model's closed-loop V̇ = −√(a²+s²) next to the true
/// plant's V̇ (finite difference over one step T under the held control).
#[test]
#[ignore]
fn model_vs_plant_vdot() {
    let Some(path) = std::env::var_os("KOOPCERT_MODEL") else {
        return;
    };
    let m = koopcert_io::load_model(std::path::Path::new(&path))
        .unwrap()
        .0;
    let (spec, plant) = frontend::closed_loop::plant_of_model(&m).unwrap();
    let ctrl = Controller::from_model(&m, false).unwrap();
    let (mut agree, mut total) = (0, 0);
    for x in sample_states(&spec.x_lb, &spec.x_ub, 2000, 1) {
        let (u, v) = ctrl.eval(&x);
        let next = plant.step(&x, &u, spec.t);
        let true_vdot = (ctrl.eval(&next).1 - v) / spec.t;
        let zero_next = plant.step(&x, &vec![0.0; u.len()], spec.t);
        let free_vdot = (ctrl.eval(&zero_next).1 - v) / spec.t;
        total += 1;
        agree += usize::from(true_vdot < 0.0);
        if total <= 12 {
            println!("x = {x:.3?}: u = {u:.3?}, V = {v:.4e}, plant V̇ with u {true_vdot:.3e}, with u = 0 {free_vdot:.3e}");
        }
    }
    println!("true V̇ < 0 under the controller at {agree} of {total} random states");
}

/// Under a plant law the controller reads V from a tape of V alone (the
/// lifted a, b are not needed): its V and u, point by point and in lanes,
/// are those of the full evaluation (`ControllerTapes::eval`, which runs
/// the whole terms tape), bit for bit.
#[test]
fn plant_law_control_reads_the_full_tapes_v() {
    use symbolic::controller::ControllerTapes;
    use symbolic::plant::ControlLaw;
    let m = model();
    for law in [ControlLaw::PlantLinSontag, ControlLaw::PlantSontag] {
        let ir = frontend::closed_loop::controller_ir_for(&m, law).unwrap();
        assert!(ir.plant_terms.is_some(), "{law:?} is a plant law");
        let full = ControllerTapes::new(&ir, law.bounded());
        let ctrl = Controller::from_ir(&ir, law.bounded());
        let x0s = sample_states(&[-1.0, -1.0], &[1.0, 1.0], 40, 7);
        let mut lanes = full.lane_scratch(x0s.len());
        let xs: Vec<f64> = x0s.iter().flatten().copied().collect();
        let mut u_lanes = vec![0.0; x0s.len()];
        let mut v_lanes = vec![0.0; x0s.len()];
        full.control_lanes(&xs, x0s.len(), &mut lanes, &mut u_lanes, &mut v_lanes);
        for (j, x) in x0s.iter().enumerate() {
            let want = full.eval(x);
            let (u, v) = ctrl.eval(x);
            assert_eq!(v.to_bits(), want.v.to_bits(), "{law:?} V at {x:?}");
            assert_eq!(u, want.u, "{law:?} u at {x:?}");
            assert_eq!(v_lanes[j].to_bits(), want.v.to_bits(), "{law:?} lane V");
            assert_eq!(u_lanes[j].to_bits(), want.u[0].to_bits(), "{law:?} lane u");
            assert!(want.v > 0.0 && want.u[0] != 0.0, "a point off the origin");
        }
    }
}
