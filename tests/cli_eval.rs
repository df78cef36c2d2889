//! `koopcert eval MODEL --x …` against independent computations: Φ and V by
//! the networks' own f64 evaluation (`Mlp::eval`, no IR), ∇V, ∇ₓ(V∘Φ), a and
//! b by central differences, u by Sontag's formula on those and bit for bit
//! by the in-tool controller, the true Ẇ from the plant's f and g.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{mat_vec, Activation, Clf, Dense, Encoder, LiftedModel, Mlp};

fn koopcert(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .args(args)
        .output()
        .expect("run koopcert")
}

fn dense(rng: &mut ChaCha8Rng, out: usize, inp: usize, scale: f64, act: Activation) -> Dense {
    Dense {
        weight: (0..out)
            .map(|_| (0..inp).map(|_| rng.random_range(-scale..scale)).collect())
            .collect(),
        bias: (0..out).map(|_| rng.random_range(-scale..scale)).collect(),
        activation: act,
    }
}

/// A pendulum-shaped tanh model (n = 2, m = 1, N = 3) carrying the built-in
/// pendulum spec, input-affine lifted model.
fn model(with_spec: bool) -> Model {
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    let t = 0.005;
    let nz = 3;
    let k_d = (0..nz)
        .map(|i| {
            (0..nz)
                .map(|j| (if i == j { 1.0 - t } else { 0.0 }) + t * rng.random_range(-0.2..0.2))
                .collect()
        })
        .collect();
    let b1 = (0..nz)
        .map(|_| (0..nz).map(|_| t * rng.random_range(-0.3..0.3)).collect())
        .collect();
    let c = vec![(0..nz).map(|_| t * rng.random_range(-0.5..0.5)).collect()];
    Model {
        system: SystemSummary {
            name: "pendulum".into(),
            states: vec!["theta".into(), "omega".into()],
            inputs: vec!["u".into()],
            t,
            x_lb: vec![-1.0, -1.0],
            x_ub: vec![1.0, 1.0],
            u_bar: 2.0,
            r: 0.1,
            spec_toml: if with_spec {
                frontend::spec::builtin_source("pendulum")
                    .unwrap()
                    .to_string()
            } else {
                String::new()
            },
        },
        encoder: Encoder {
            net: Mlp {
                layers: vec![
                    dense(&mut rng, 4, 2, 1.0, Activation::Tanh),
                    dense(&mut rng, nz, 4, 0.8, Activation::Linear),
                ],
            },
            input_scale: vec![1.0, 0.5],
        },
        decoder: Mlp {
            layers: vec![dense(&mut rng, 2, nz, 0.5, Activation::Linear)],
        },
        clf: Clf::Quadratic {
            origin: None,
            gamma: 0.1,
            n_w: 2,
            net: Mlp {
                layers: vec![
                    dense(&mut rng, 4, nz, 0.5, Activation::Tanh),
                    dense(&mut rng, 2 * nz, 4, 0.3, Activation::Linear),
                ],
            },
        },
        lifted: LiftedModel {
            c,
            k_d,
            b: vec![b1],
            t,
        },
        seed: 21,
        metrics: BTreeMap::new(),
        history: Vec::new(),
    }
}

fn write_model(dir: &Path, m: &Model) -> PathBuf {
    let p = dir.join("model.json");
    std::fs::write(
        &p,
        serde_json::to_string_pretty(&koopcert_io::model::ModelFile::from(m)).unwrap(),
    )
    .unwrap();
    p
}

/// The printed rows: label (first 28 columns, trimmed) → text after it.
fn rows(stdout: &str) -> BTreeMap<String, String> {
    stdout
        .lines()
        .filter(|l| l.len() > 28)
        .map(|l| (l[..28].trim().to_string(), l[28..].trim().to_string()))
        .collect()
}

/// `koopcert eval` of `m` (written to a temporary model.json) with `args`;
/// it must succeed; its rows.
fn eval_rows(m: &Model, args: &[&str]) -> BTreeMap<String, String> {
    let d = tempfile::tempdir().unwrap();
    let mp = write_model(d.path(), m);
    let mut all = vec!["eval", mp.to_str().unwrap()];
    all.extend_from_slice(args);
    let o = koopcert(&all);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    rows(&stdout)
}

fn nums(rows: &BTreeMap<String, String>, label: &str) -> Vec<f64> {
    rows.get(label)
        .unwrap_or_else(|| panic!("no row '{label}' in {rows:?}"))
        .split(", ")
        .map(|v| v.parse().unwrap_or_else(|_| panic!("{label}: '{v}'")))
        .collect()
}

fn close(got: &[f64], want: &[f64], tol: f64, what: &str) {
    assert_eq!(got.len(), want.len(), "{what}");
    for (g, w) in got.iter().zip(want) {
        assert!(
            (g - w).abs() <= tol * (1.0 + w.abs()),
            "{what}: {got:?} vs {want:?}"
        );
    }
}

/// Central differences of `f` at `x`.
fn fd_grad(f: impl Fn(&[f64]) -> f64, x: &[f64]) -> Vec<f64> {
    let h = 1e-6;
    (0..x.len())
        .map(|i| {
            let (mut p, mut m) = (x.to_vec(), x.to_vec());
            p[i] += h;
            m[i] -= h;
            (f(&p) - f(&m)) / (2.0 * h)
        })
        .collect()
}

#[test]
fn eval_matches_independent_computations() {
    let m = model(true);
    let x = [0.4, -0.3];
    let r = eval_rows(&m, &["--x", "0.4,-0.3", "--law", "sontag"]);
    close(&nums(&r, "x"), &x, 0.0, "x");

    let z = m.encoder.eval(&x);
    close(&nums(&r, "z = Phi(x)"), &z, 1e-12, "Phi");
    close(&nums(&r, "V"), &[m.clf.eval(&z)], 1e-12, "V");
    let grad_z = fd_grad(|z| m.clf.eval(z), &z);
    close(&nums(&r, "grad_z V"), &grad_z, 1e-6, "grad_z V");
    let w = |x: &[f64]| m.clf.eval(&m.encoder.eval(x));
    let grad_x = fd_grad(w, &x);
    close(
        &nums(&r, "grad_x W (W = V o Phi)"),
        &grad_x,
        1e-6,
        "grad_x W",
    );

    // a = ∇V·Az, b = ∇V·(Q z + q), with A = (K_d − I)/T, Q = B/T, q = c/T
    let l = &m.lifted;
    let az = mat_vec(&l.a_matrix(), &z);
    let qz: Vec<f64> = mat_vec(&l.q_matrices()[0], &z)
        .iter()
        .zip(&l.q_offsets()[0])
        .map(|(p, q)| p + q)
        .collect();
    let dot = |a: &[f64], b: &[f64]| a.iter().zip(b).map(|(p, q)| p * q).sum::<f64>();
    let (a, b) = (dot(&grad_z, &az), dot(&grad_z, &qz));
    close(&nums(&r, "a = grad V . A z"), &[a], 1e-6, "a");
    close(&nums(&r, "b = grad V . (Q z + q)"), &[b], 1e-6, "b");

    // Sontag's formula on the independent a, b; and the in-tool controller bit for bit
    let s = b * b;
    let u_indep = -b * (a + (a * a + s * s).sqrt()) / s;
    let u = nums(&r, "u (Sontag)");
    close(&u, &[u_indep], 1e-5, "u vs Sontag(a, b)");
    let ctrl = frontend::closed_loop::Controller::from_model(&m, false).unwrap();
    assert_eq!(u, ctrl.eval(&x).0, "u is the deployed controller's");

    close(
        &nums(&r, "Wdot lifted (a + b . u)"),
        &[a + b * u[0]],
        1e-5,
        "lifted Wdot",
    );
    // pendulum: θ' = ω, ω' = −(m g / l) sin θ + u
    let xdot = [x[1], -(0.15 * 9.81 / 2.0) * x[0].sin() + u[0]];
    close(&nums(&r, "xdot = f(x) + g(x) u"), &xdot, 1e-12, "xdot");
    close(
        &nums(&r, "Wdot true"),
        &[dot(&grad_x, &xdot)],
        1e-6,
        "true Wdot",
    );
}

/// `--law plant-lin-sontag`: the printed plant terms are ∇W·f and ∇W·g
/// (finite differences of W, the pendulum's f and g written out), u is
/// Lin–Sontag on them (written out here), and Ẇ true = a_plant + b_plant·u.
#[test]
fn eval_plant_law_matches_independent_computations() {
    let m = model(true);
    let x = [0.4, -0.3];
    let r = eval_rows(&m, &["--x", "0.4,-0.3", "--law", "plant-lin-sontag"]);
    let w = |x: &[f64]| m.clf.eval(&m.encoder.eval(x));
    let grad_x = fd_grad(w, &x);
    // pendulum: f = (ω, −(m g / l) sin θ), g = (0, 1)
    let f = [x[1], -(0.15 * 9.81 / 2.0) * x[0].sin()];
    let a = grad_x[0] * f[0] + grad_x[1] * f[1];
    let b = grad_x[1];
    close(&nums(&r, "a_plant = grad W . f"), &[a], 1e-6, "a_plant");
    close(&nums(&r, "b_plant = grad W . G"), &[b], 1e-6, "b_plant");
    // Lin–Sontag, written out (m = 1), then projected onto |u| <= ū
    let ub = m.system.u_bar;
    let beta = ub * b;
    let s = beta * beta;
    let rr = (a * a + s * s).sqrt();
    let dd = 1.0 + (1.0 + s).sqrt();
    let k = if a <= 0.0 {
        s / ((rr - a) * dd)
    } else {
        (a + rr) / (s * dd)
    };
    let u_indep = (-ub * beta * k).clamp(-ub, ub);
    let u = nums(&r, "u (plant Lin-Sontag)");
    close(&u, &[u_indep], 1e-5, "u vs Lin–Sontag(a_plant, b_plant)");
    let ctrl =
        frontend::closed_loop::Controller::for_law(&m, symbolic::plant::ControlLaw::PlantLinSontag)
            .unwrap();
    assert_eq!(u, ctrl.eval(&x).0, "u is the deployed controller's");
    close(&nums(&r, "Wdot true"), &[a + b * u[0]], 1e-6, "true Wdot");
}

#[test]
fn eval_without_spec_and_bad_input() {
    let d = tempfile::tempdir().unwrap();
    let mp = write_model(d.path(), &model(false));
    let p = mp.to_str().unwrap();
    let o = koopcert(&["eval", p, "--x=-0.2,0.1"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{stdout}");
    assert!(rows(&stdout)["Wdot true"].contains("no spec"), "{stdout}");

    for (x, want) in [
        (
            "0.1,0.2,0.3",
            "3 values given, the model has n = 2 states (theta, omega)",
        ),
        ("0.1", "1 value given"),
        ("0.1,abc", "entry 2 'abc' of '0.1,abc' is not a number"),
        ("0.1,", "entry 2 '' of '0.1,' is not a number"),
        ("nan,0", "is not finite"),
    ] {
        let o = koopcert(&["eval", p, "--x", x]);
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "--x {x}: {stderr}");
        assert!(stderr.contains(want), "--x {x}: {stderr}");
        assert_eq!(stderr.trim().lines().count(), 1, "one line: {stderr}");
    }
}

/// Without `--law`, eval prints the law `koopcert run` deploys: the plant's
/// Lin–Sontag when the model's spec gives f and g, the lifted one otherwise.
#[test]
fn eval_defaults_to_the_deployed_law() {
    let with = eval_rows(&model(true), &["--x", "0.4,-0.3"]);
    let deployed = eval_rows(
        &model(true),
        &["--x", "0.4,-0.3", "--law", "plant-lin-sontag"],
    );
    assert_eq!(
        with.get("u (plant Lin-Sontag)"),
        deployed.get("u (plant Lin-Sontag)")
    );
    assert!(with.contains_key("u (plant Lin-Sontag)"), "{with:?}");
    let without = eval_rows(&model(false), &["--x", "0.4,-0.3"]);
    assert!(without.contains_key("u (Lin-Sontag)"), "{without:?}");
}
