//! Model-vs-plant agreement of the CLF decrease terms
//! ([`frontend::learn::eval::plant_agreement`]).

use frontend::learn::eval::{clf_terms, plant_agreement, sample_region};
use frontend::sim::Plant;
use frontend::spec::SystemSpec;
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};

/// Identity lifting Φ(x) = x, V = γ‖z‖², and the lifted model equal to the
/// exact linear plant `ẋ = A x + B u` written as `z⁺ = (I + T A) z + …`: the
/// model's `a` is then the plant's `∇V·f` up to the finite-difference error.
/// (the plant is bilinear, `ẋ = A x + u x`, so Q = I).
#[test]
fn agreement_is_exact_for_an_exact_bilinear_model() {
    let spec = SystemSpec::from_toml_str(
        r#"
name = "bilin"
states = ["x1", "x2"]
inputs = ["u"]
T = 0.01
f = ["x2", "-x1 - 0.5 * x2"]
g = [["x1", "x2"]]
x_lb = [-1.0, -1.0]
x_ub = [1.0, 1.0]
u_lb = [-1.0]
u_ub = [1.0]
u_bar = 1.0
r = 0.1
"#,
        "inline",
    )
    .unwrap();
    let plant = Plant::new(spec.plant.as_ref().unwrap());
    let t = spec.t;
    let a = [[0.0, 1.0], [-1.0, -0.5]];
    let k_d: Vec<Vec<f64>> = (0..2)
        .map(|i| {
            (0..2)
                .map(|j| f64::from(u8::from(i == j)) + t * a[i][j])
                .collect()
        })
        .collect();
    let b = vec![vec![vec![t, 0.0], vec![0.0, t]]];
    let lifted = LiftedModel {
        k_d,
        b,
        c: Vec::new(),
        t,
    };
    let lin = |w: Vec<Vec<f64>>| Dense {
        bias: vec![0.0; w.len()],
        weight: w,
        activation: Activation::Linear,
    };
    let encoder = Encoder {
        net: Mlp {
            layers: vec![lin(vec![vec![1.0, 0.0], vec![0.0, 1.0]])],
        },
        input_scale: vec![1.0, 1.0],
    };
    // quadratic CLF with a zero W network: V = γ‖z‖²
    let clf = Clf::Quadratic {
        origin: None,
        gamma: 0.5,
        n_w: 1,
        net: Mlp {
            layers: vec![lin(vec![vec![0.0, 0.0]; 2])],
        },
    };
    let xs = sample_region(&spec.x_lb, &spec.x_ub, spec.r, 500, 3);
    let ag = plant_agreement(&encoder, &clf, &lifted, &plant, spec.u_bar, &xs);
    assert_eq!(ag.points, 500);
    assert!(ag.a_rel_err < 1e-7, "a rel err {}", ag.a_rel_err);
    assert!(ag.b_rel_err < 1e-7, "b rel err {}", ag.b_rel_err);
    assert_eq!(ag.a_sign_agreement, 1.0);
    // independent reference: V̇ = x·(A x) = −0.5 x2² ≤ 0, b = ‖x‖² > 0
    let pos = xs.iter().filter(|x| -0.5 * x[1] * x[1] > 0.0).count();
    assert_eq!(ag.plant_a_positive, pos as f64 / 500.0);
    let viol = xs
        .iter()
        .filter(|x| -0.5 * x[1] * x[1] - (x[0] * x[0] + x[1] * x[1]) >= 0.0)
        .count();
    assert_eq!(ag.plant_violation, viol as f64 / 500.0);
    // and the model's own terms agree with the closed forms
    let (_, am, bm) = clf_terms(
        &clf,
        &lifted.a_matrix(),
        &lifted.q_matrices(),
        &lifted.q_offsets(),
        &xs[0],
    );
    let x = &xs[0];
    assert!((am + 0.5 * x[1] * x[1]).abs() < 1e-12);
    assert!((bm[0] - (x[0] * x[0] + x[1] * x[1])).abs() < 1e-12);
}

/// Hand-run: `KOOPCERT_MODEL=m.json cargo test -p koopcert-frontend --test
/// learn_plant -- --nocapture` prints the agreement figures of a model.
#[test]
fn model_plant_agreement_of_a_file() {
    let Some(path) = std::env::var_os("KOOPCERT_MODEL") else {
        return;
    };
    let m = koopcert_io::load_model(std::path::Path::new(&path))
        .unwrap()
        .0;
    let (spec, plant) = frontend::closed_loop::plant_of_model(&m).unwrap();
    let xs = sample_region(&spec.x_lb, &spec.x_ub, spec.r, 10_000, 7);
    let ag = plant_agreement(&m.encoder, &m.clf, &m.lifted, &plant, spec.u_bar, &xs);
    println!("{ag:#?}");
}
