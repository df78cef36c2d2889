//! Learner tests: dfdx gradients vs finite differences, EDMD on a known
//! bilinear system, f64 CLF terms vs the IR, determinism, model files.

use frontend::data::{generate, Dataset, Trajectory};
use frontend::learn::loss::LossParams;
use frontend::learn::{self, edmd, eval, TrainOptions, Trainer};
use frontend::spec::{builtin, ClfKind, ClfOrigin, SystemSpec};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::Model;
use symbolic::nn::{Activation, Clf, ClfTerms, Dense, Mlp};

fn tiny_spec(kind: ClfKind, zero_bias: bool) -> SystemSpec {
    tiny_spec_affine(kind, zero_bias, false)
}

fn tiny_spec_affine(kind: ClfKind, zero_bias: bool, affine: bool) -> SystemSpec {
    let mut s = builtin("pendulum").expect("builtin pendulum");
    s.network.input_affine = affine;
    s.network.lifted_dim = 3;
    s.network.encoder_hidden = vec![3];
    s.network.encoder_zero_bias = zero_bias;
    s.network.decoder_hidden = vec![4];
    s.network.clf_kind = kind;
    s.network.clf_origin = ClfOrigin::Free;
    // L_level off unless a test turns it on (the preset's 0.01 would enter every total)
    s.loss.level = 0.0;
    // L_lyap on the lifted model's a, b (the plant's is tests/learn_plant_loss.rs)
    s.loss.clf_on_plant = Some(false);
    s.network.clf_hidden = vec![3];
    s.network.clf_rows = 2;
    s
}

fn tiny_trainer_out(kind: ClfKind, zero_bias: bool, enc_out: Activation) -> Trainer {
    tiny_trainer_with(kind, zero_bias, enc_out, false)
}

fn tiny_trainer_with(kind: ClfKind, zero_bias: bool, enc_out: Activation, affine: bool) -> Trainer {
    tiny_trainer_steps(kind, zero_bias, enc_out, affine, 1)
}

fn tiny_trainer_steps(
    kind: ClfKind,
    zero_bias: bool,
    enc_out: Activation,
    affine: bool,
    dyn_steps: usize,
) -> Trainer {
    let mut spec = tiny_spec_affine(kind, zero_bias, affine);
    spec.loss.dyn_steps = dyn_steps;
    tiny_trainer_of(spec, enc_out)
}

/// The tiny quadratic-CLF trainer with the Riccati origin term.
fn tiny_trainer_riccati(affine: bool) -> Trainer {
    let mut spec = tiny_spec_affine(ClfKind::Quadratic, false, affine);
    spec.network.clf_origin = ClfOrigin::Riccati;
    tiny_trainer_of(spec, Activation::Tanh)
}

fn tiny_trainer_of(spec: SystemSpec, enc_out: Activation) -> Trainer {
    let data = generate(&spec, 3, 8, 7).unwrap();
    let mut opts = TrainOptions::from_spec(&spec);
    opts.encoder_output = enc_out;
    opts.lyap_uniform = 10;
    opts.lyap_data = 5;
    opts.loss.eta = 0.5; // many active relu terms
                         // finite differences check the gradient of the total loss, which is the
                         // trainer's gradient only without the stop-gradient at z = Φ(x)
    opts.loss.detach_encoder = false;
    opts.seed = 3;
    let mut t = Trainer::new(&spec, &data, opts).expect("trainer");
    // move off the zero-bias initialisation so biases matter
    let mut p = t.parameters();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    for v in &mut p {
        *v += 0.3 * (rng.random::<f64>() - 0.5);
    }
    t.set_parameters(&p);
    t.refit().expect("refit");
    t
}

fn check_gradients(kind: ClfKind, zero_bias: bool) {
    check_gradients_out(kind, zero_bias, Activation::Tanh);
}

fn check_gradients_out(kind: ClfKind, zero_bias: bool, enc_out: Activation) {
    check_gradients_with(tiny_trainer_out(kind, zero_bias, enc_out), kind, zero_bias);
}

fn check_gradients_with(mut t: Trainer, kind: ClfKind, zero_bias: bool) {
    let pairs: Vec<usize> = (0..t.pairs()).step_by(3).collect();
    let lyap: Vec<usize> = (0..t.lyapunov_points()).collect();
    let p0 = t.parameters();
    for term in 0..4 {
        let mut alpha = [0.0; 4];
        alpha[term] = 1.0;
        let (_, g) = t.loss_and_gradient(&pairs, &lyap, alpha);
        assert_eq!(g.len(), p0.len());
        let mut worst: f64 = 0.0;
        let mut nonzero = 0;
        for j in 0..p0.len() {
            let h = 1e-6;
            let mut p = p0.clone();
            p[j] += h;
            t.set_parameters(&p);
            let up = t.loss_and_gradient(&pairs, &lyap, alpha).0.total;
            p[j] -= 2.0 * h;
            t.set_parameters(&p);
            let dn = t.loss_and_gradient(&pairs, &lyap, alpha).0.total;
            t.set_parameters(&p0);
            let fd = (up - dn) / (2.0 * h);
            let err = (fd - g[j]).abs() / (1e-6 + fd.abs().max(g[j].abs()));
            if g[j].abs() > 1e-9 {
                nonzero += 1;
            }
            worst = worst.max(err.min((fd - g[j]).abs() * 1e3));
        }
        assert!(
            worst < 1e-4,
            "{kind:?} zero_bias={zero_bias} term {term}: worst rel err {worst}"
        );
        assert!(nonzero > 0, "term {term}: gradient identically zero");
    }
}

#[test]
fn gradients_match_finite_differences_quadratic() {
    check_gradients(ClfKind::Quadratic, false);
}

#[test]
fn gradients_match_finite_differences_riccati_origin_term() {
    let t = tiny_trainer_riccati(true);
    assert!(
        matches!(
            &t.model_file().clf,
            Clf::Quadratic {
                origin: Some(_),
                ..
            }
        ),
        "the Riccati trainer must carry an origin term"
    );
    let mut t = t;
    // V's scale is set by P: a larger η makes the relu terms active
    t.options_mut().loss.eta = 1e3;
    check_gradients_with(t, ClfKind::Quadratic, false);
}

#[test]
fn gradients_match_finite_differences_mlp_clf() {
    check_gradients(ClfKind::Mlp, false);
}

#[test]
fn gradients_match_finite_differences_zero_bias_encoder() {
    check_gradients(ClfKind::Quadratic, true);
}

#[test]
fn gradients_match_finite_differences_linear_encoder_output() {
    check_gradients_out(ClfKind::Quadratic, false, Activation::Linear);
}

#[test]
fn gradients_match_finite_differences_input_affine_model() {
    let t = tiny_trainer_with(ClfKind::Quadratic, false, Activation::Tanh, true);
    assert!(t.model_file().lifted.is_input_affine());
    check_gradients_with(t, ClfKind::Quadratic, false);
}

#[test]
fn gradients_match_finite_differences_multi_step_dynamics_loss() {
    let t = tiny_trainer_steps(ClfKind::Quadratic, false, Activation::Tanh, true, 3);
    check_gradients_with(t, ClfKind::Quadratic, false);
}

/// The decoded prediction loss alone (α = 0, `alpha_pred` = 1): dfdx
/// gradient vs central differences, through encoder, lifted roll-out and
/// decoder.
#[test]
fn gradients_match_finite_differences_decoded_prediction_loss() {
    let mut t = tiny_trainer_steps(ClfKind::Quadratic, false, Activation::Tanh, true, 3);
    t.options_mut().loss.alpha_pred = 1.0;
    let pairs = t.window_starts();
    let (terms, _) = t.loss_and_gradient(&pairs, &[], [0.0; 4]);
    assert!(terms.pred > 0.0 && (terms.total - terms.pred).abs() < 1e-15);
    check_extra_term_gradient(&mut t, &pairs);
}

/// The gradient of a loss term outside α1..α4 (its weight set in the
/// options, α = 0) against central differences of the total.
fn check_extra_term_gradient(t: &mut Trainer, pairs: &[usize]) {
    let p0 = t.parameters();
    let (_, g) = t.loss_and_gradient(pairs, &[], [0.0; 4]);
    let (mut worst, mut nonzero): (f64, usize) = (0.0, 0);
    for j in 0..p0.len() {
        let h = 1e-6;
        let mut p = p0.clone();
        p[j] += h;
        t.set_parameters(&p);
        let up = t.loss_and_gradient(pairs, &[], [0.0; 4]).0.total;
        p[j] -= 2.0 * h;
        t.set_parameters(&p);
        let dn = t.loss_and_gradient(pairs, &[], [0.0; 4]).0.total;
        t.set_parameters(&p0);
        let fd = (up - dn) / (2.0 * h);
        let err = (fd - g[j]).abs() / (1e-6 + fd.abs().max(g[j].abs()));
        worst = worst.max(err.min((fd - g[j]).abs() * 1e3));
        nonzero += usize::from(g[j].abs() > 1e-9);
    }
    assert!(worst < 1e-4, "worst rel err {worst}");
    assert!(nonzero > 0);
}

#[test]
fn gradients_match_finite_differences_level_shape_loss() {
    let mut t = tiny_trainer_riccati(true);
    t.options_mut().loss.alpha_level = 1.0;
    let (terms, _) = t.loss_and_gradient(&[], &[], [0.0; 4]);
    assert!(terms.level > 0.0 && (terms.total - terms.level).abs() < 1e-15);
    check_extra_term_gradient(&mut t, &[]);
}

/// L_level equals the variance of ln W over the trainer's points on ∂X,
/// computed in f64 on the exported model; the points lie on ∂X.
#[test]
fn level_shape_loss_matches_f64_on_the_boundary() {
    let mut t = tiny_trainer_riccati(true);
    t.options_mut().loss.alpha_level = 1.0;
    let (terms, _) = t.loss_and_gradient(&[], &[], [0.0; 4]);
    let model = t.model_file();
    let s = &model.encoder.input_scale;
    let spec = tiny_spec(ClfKind::Quadratic, false);
    let logs: Vec<f64> =
        t.level_points()
            .iter()
            .map(|xs| {
                let x: Vec<f64> = xs.iter().zip(s).map(|(a, s)| a / s).collect();
                let on_face = x.iter().enumerate().any(|(k, v)| {
                    (v - spec.x_lb[k]).abs() < 1e-12 || (v - spec.x_ub[k]).abs() < 1e-12
                });
                assert!(on_face, "{x:?} is not on ∂X");
                model.clf.eval(&model.encoder.eval(&x)).ln()
            })
            .collect();
    let k = logs.len() as f64;
    let mean = logs.iter().sum::<f64>() / k;
    let var = logs.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / k;
    assert!(
        (terms.level - var).abs() < 1e-10 * (1.0 + var),
        "L_level {} vs f64 {var}",
        terms.level
    );
}

/// The S-step L_dyn (S = 3) and the decoded L_pred equal an independent f64
/// computation on the exported model: means over all full windows of
/// `(1/S) Σ_j ‖Φ(x_{k+j}) − ẑ_j‖²` and `(1/S) Σ_j ‖s ⊙ (x_{k+j} − Φ⁻¹(ẑ_j))‖²`,
/// `ẑ_j` rolled by `LiftedModel::step`.
#[test]
fn multi_step_dynamics_loss_matches_f64_rollout() {
    let steps = 3;
    for affine in [false, true] {
        let mut t = tiny_trainer_steps(ClfKind::Quadratic, false, Activation::Tanh, affine, steps);
        t.options_mut().loss.alpha_pred = 1.0;
        let model = t.model_file();
        let spec = tiny_spec_affine(ClfKind::Quadratic, false, affine);
        let data = generate(&spec, 3, 8, 7).unwrap();
        let starts = t.window_starts();
        // the trainer's pairs run through the trajectories in order
        let mut windows = Vec::new();
        for tr in &data.trajectories {
            for k in 0..tr.inputs.len() {
                if k + steps <= tr.inputs.len() {
                    windows.push((tr, k));
                }
            }
        }
        assert_eq!(starts.len(), windows.len());
        assert_eq!(windows.len(), 3 * (8 - steps + 1));
        let (terms, _) = t.loss_and_gradient(&starts, &[], [0.0, 1.0, 0.0, 0.0]);
        let scale = &model.encoder.input_scale;
        let mut sum = 0.0;
        let mut pred_sum = 0.0;
        for (tr, k) in &windows {
            let mut z = model.encoder.eval(&tr.states[*k]);
            for j in 0..steps {
                z = model.lifted.step(&z, &tr.inputs[k + j]);
                let target = model.encoder.eval(&tr.states[k + j + 1]);
                // L_pred in scaled coordinates x̃ = s ⊙ x
                let xh = model.decoder.eval(&z);
                pred_sum += xh
                    .iter()
                    .zip(&tr.states[k + j + 1])
                    .zip(scale)
                    .map(|((a, b), s)| (s * (a - b)).powi(2))
                    .sum::<f64>();
                sum += z
                    .iter()
                    .zip(&target)
                    .map(|(a, b)| (a - b) * (a - b))
                    .sum::<f64>();
            }
        }
        let expect = sum / (windows.len() * steps) as f64;
        let expect_pred = pred_sum / (windows.len() * steps) as f64;
        assert!(
            (terms.pred - expect_pred).abs() < 1e-10 * (1.0 + expect_pred),
            "affine={affine}: dfdx L_pred {} vs f64 {expect_pred}",
            terms.pred
        );
        assert!(
            (terms.total - (expect + expect_pred)).abs() < 1e-9 * (1.0 + expect + expect_pred),
            "total {}",
            terms.total
        );
        assert!(
            (terms.dyn_ - expect).abs() < 1e-10 * (1.0 + expect),
            "affine={affine}: dfdx {} vs f64 {expect}",
            terms.dyn_
        );
    }
}

/// The dfdx L_dyn over all pairs equals nalgebra's EDMD residual at the
/// fitted K_d, B_i (and c_i): two independent codings of the prediction
/// `K_d z + Σ (B_i z + c_i) u_i`.
#[test]
fn dfdx_dynamics_loss_equals_edmd_residual() {
    for (affine, relative) in [(false, false), (true, false), (true, true)] {
        let mut spec = tiny_spec_affine(ClfKind::Quadratic, false, affine);
        spec.loss.dyn_relative = relative;
        let data = generate(&spec, 3, 8, 7).unwrap();
        let mut opts = TrainOptions::from_spec(&spec);
        opts.seed = 3;
        let t = Trainer::new(&spec, &data, opts).expect("trainer");
        let all: Vec<usize> = (0..t.pairs()).collect();
        let (terms, _) = t.loss_and_gradient(&all, &[], [0.0, 1.0, 0.0, 0.0]);
        let fit = t.edmd();
        assert_eq!(fit.c.len(), if affine { 1 } else { 0 });
        assert_eq!(fit.rows, 3 * 2 + usize::from(affine));
        assert!(
            (terms.dyn_ - fit.residual).abs() < 1e-12 * (1.0 + fit.residual),
            "affine={affine} relative={relative}: L_dyn {} vs EDMD residual {}",
            terms.dyn_,
            fit.residual
        );
    }
}

/// The near-identity start: before any training, z_i equals the analytic
/// `tanh(ε x̃_i)/ε` (one hidden layer, linear output) or `tanh(tanh(ε x̃_i))`
/// (tanh output), Φ(0) = 0, and the linear-output model decodes x back to
/// within the tanh curvature bound.
#[test]
fn identity_init_starts_near_the_state() {
    let eps = learn::IDENTITY_INIT_GAIN;
    for (roa, out) in [(0.0, Activation::Linear), (0.001, Activation::Tanh)] {
        let mut spec = builtin("pendulum").expect("builtin");
        spec.loss.roa = roa;
        let data = generate(&spec, 4, 10, 1).unwrap();
        let opts = TrainOptions::from_spec(&spec);
        assert_eq!(opts.encoder_output, out);
        assert!(opts.identity_init);
        let m = Trainer::new(&spec, &data, opts)
            .expect("trainer")
            .model_file();
        assert_eq!(m.encoder.net.layers.last().unwrap().activation, out);
        assert!(m.encoder.eval(&[0.0, 0.0]).iter().all(|v| *v == 0.0));
        let s = m.encoder.input_scale.clone();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut worst_dec: f64 = 0.0;
        for _ in 0..200 {
            let x: Vec<f64> = (0..2).map(|_| rng.random_range(-1.0..1.0)).collect();
            let z = m.encoder.eval(&x);
            for i in 0..2 {
                let xt = x[i] * s[i];
                let want = match out {
                    Activation::Linear => (eps * xt).tanh() / eps,
                    Activation::Tanh => (eps * xt).tanh().tanh(),
                };
                assert!((z[i] - want).abs() < 1e-12, "z_{i} = {} vs {want}", z[i]);
            }
            if out == Activation::Linear {
                let xr = m.decoder.eval(&z);
                for i in 0..2 {
                    worst_dec = worst_dec.max((xr[i] - x[i]).abs() / s[i].recip());
                }
            }
        }
        // |tanh(ε y)/ε − y| ≤ ε² |y|³ / 3 per tanh layer (3 layers, |y| ≤ 1)
        assert!(
            worst_dec <= 3.0 * eps * eps / 3.0 + 1e-9,
            "decoder {worst_dec}"
        );
    }
}

/// The dfdx loss values agree with an independent f64 computation (exported
/// model, own forward-mode JVPs) of L_lyap and L_ROA.
#[test]
fn dfdx_lyapunov_terms_match_f64() {
    for (kind, affine, riccati) in [
        (ClfKind::Quadratic, false, false),
        (ClfKind::Mlp, false, false),
        (ClfKind::Quadratic, true, false),
        (ClfKind::Quadratic, true, true),
    ] {
        let t = if riccati {
            tiny_trainer_riccati(affine)
        } else {
            tiny_trainer_with(kind, false, Activation::Tanh, affine)
        };
        let model = t.model_file();
        let spec = tiny_spec(kind, false);
        // Lyapunov points of the trainer are scaled; rebuild them in x via a fresh sample
        let xs = eval::sample_region(&spec.x_lb, &spec.x_ub, spec.r, 20, 5);
        let mut t2 = t;
        let before = t2.lyapunov_points();
        t2.add_lyapunov_points(&xs);
        let idx: Vec<usize> = (before..before + xs.len()).collect();
        let (terms, _) = t2.loss_and_gradient(&[], &idx, [0.0, 0.0, 1.0, 1.0]);
        let lp = t2.options().loss;
        let (mut lyap, mut roa) = (0.0, 0.0);
        for x in &xs {
            let (v, zz, hinge) = lyapunov_hinge(&model, &lp, x);
            lyap += hinge;
            if kind == ClfKind::Mlp {
                lyap += (lp.eta * zz - v).max(0.0);
            }
            roa += (zz + 1e-12).sqrt() - lp.gamma4 * v;
        }
        let k = xs.len() as f64;
        assert!(
            (terms.lyap - lyap / k).abs() < 1e-10 * (1.0 + lyap.abs()),
            "{kind:?} lyap {} vs {}",
            terms.lyap,
            lyap / k
        );
        assert!(
            (terms.roa - roa / k).abs() < 1e-10 * (1.0 + roa.abs()),
            "{kind:?} roa"
        );
    }
}

/// The f64 reference of one L_lyap point of the lifted model, from the
/// exported model: `(V, ‖z‖², relu(a − ū‖b‖ + η‖z‖²))` at z = Φ(x), with
/// ‖b‖ smoothed by 1e-12 as the loss does.
fn lyapunov_hinge(model: &Model, lp: &LossParams, x: &[f64]) -> (f64, f64, f64) {
    let (a_m, q_m) = (model.lifted.a_matrix(), model.lifted.q_matrices());
    let z = model.encoder.eval(x);
    let (v, a, b) = eval::clf_terms(&model.clf, &a_m, &q_m, &model.lifted.q_offsets(), &z);
    let zz: f64 = z.iter().map(|v| v * v).sum();
    let bn = (b.iter().map(|v| v * v).sum::<f64>() + 1e-12).sqrt();
    (v, zz, (a - lp.u_bar * bn + lp.eta * zz).max(0.0))
}

/// f64 V, a, b (own JVP code) agree with `ClfTerms::build` + `Encoder::build`
/// on the IR, and b_i with a central difference of V along `Q_i z + q_i`.
#[test]
fn f64_clf_terms_match_ir() {
    for (kind, affine, riccati) in [
        (ClfKind::Quadratic, false, false),
        (ClfKind::Mlp, false, false),
        (ClfKind::Quadratic, true, false),
        (ClfKind::Mlp, true, false),
        (ClfKind::Quadratic, true, true),
    ] {
        let t = if riccati {
            tiny_trainer_riccati(affine)
        } else {
            tiny_trainer_with(kind, false, Activation::Tanh, affine)
        };
        let model = t.model_file();
        let terms = ClfTerms::build(&model.clf, &model.lifted);
        let mut roots = vec![terms.v, terms.a];
        roots.extend(&terms.b);
        let mut g = symbolic::Graph::with_vars(&["x0", "x1"]);
        let xv = g.vars();
        let zi = model.encoder.build(&mut g, &xv);
        let (a_m, q_m) = (model.lifted.a_matrix(), model.lifted.q_matrices());
        for x in eval::sample_region(&[-1.0, -1.0], &[1.0, 1.0], 0.1, 50, 9) {
            let z = model.encoder.eval(&x);
            let z_ir = g.eval(&zi, &x);
            for (p, q) in z.iter().zip(&z_ir) {
                assert!((p - q).abs() < 1e-12);
            }
            let (v, a, b) = eval::clf_terms(&model.clf, &a_m, &q_m, &model.lifted.q_offsets(), &z);
            let ir = terms.graph.eval(&roots, &z);
            let tol = |r: f64| 1e-9 * (1.0 + r.abs());
            assert!((v - ir[0]).abs() < tol(v), "{kind:?} V {v} vs {}", ir[0]);
            assert!((a - ir[1]).abs() < tol(a), "{kind:?} a {a} vs {}", ir[1]);
            assert!(
                (b[0] - ir[2]).abs() < tol(b[0]),
                "{kind:?} b {} vs {}",
                b[0],
                ir[2]
            );
            let mut w = symbolic::nn::mat_vec(&q_m[0], &z);
            if affine {
                let c = &model.lifted.c[0];
                w.iter_mut()
                    .zip(c)
                    .for_each(|(w, c)| *w += c / model.lifted.t);
            }
            let h = 1e-5;
            let at = |s: f64| -> f64 {
                let zs: Vec<f64> = z.iter().zip(&w).map(|(z, w)| z + s * w).collect();
                model.clf.eval(&zs)
            };
            let fd = (at(h) - at(-h)) / (2.0 * h);
            assert!(
                (fd - b[0]).abs() < 1e-6 * (1.0 + b[0].abs()),
                "{kind:?} affine={affine}: b {} vs central difference {fd}",
                b[0]
            );
        }
    }
}

fn random_mat(rng: &mut ChaCha8Rng, n: usize, s: f64) -> Vec<Vec<f64>> {
    (0..n)
        .map(|_| (0..n).map(|_| s * (rng.random::<f64>() - 0.5)).collect())
        .collect()
}

#[test]
fn edmd_recovers_known_bilinear_system() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let nz = 3;
    let k = random_mat(&mut rng, nz, 1.0);
    let b = [random_mat(&mut rng, nz, 1.0), random_mat(&mut rng, nz, 1.0)];
    let (mut zs, mut us, mut zn) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..500 {
        let z: Vec<f64> = (0..nz).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let u: Vec<f64> = (0..2).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let mut next = symbolic::nn::mat_vec(&k, &z);
        for (bi, ui) in b.iter().zip(&u) {
            for (o, v) in next.iter_mut().zip(symbolic::nn::mat_vec(bi, &z)) {
                *o += ui * v;
            }
        }
        zs.push(z);
        us.push(u);
        zn.push(next);
    }
    let fit = edmd::fit(&zs, &us, &zn, &[], 0.0, false).expect("fit");
    assert!(fit.full_rank(), "rank {} of {}", fit.rank, fit.rows);
    assert!(fit.condition.is_finite() && fit.condition > 1.0);
    let mut worst: f64 = 0.0;
    for i in 0..nz {
        for j in 0..nz {
            worst = worst.max((fit.k_d[i][j] - k[i][j]).abs());
            for (bf, bt) in fit.b.iter().zip(&b) {
                worst = worst.max((bf[i][j] - bt[i][j]).abs());
            }
        }
    }
    assert!(worst < 1e-9, "max error {worst}");
    assert!(fit.residual < 1e-20);
}

/// Data from `z⁺ = K z + Σ_i (B_i z + c_i) u_i` (identity lifting): the
/// input-affine fit returns K, B_i and c_i to 1e-9, and the pure bilinear
/// fit of the same data cannot (its residual stays large).
#[test]
fn edmd_recovers_known_input_affine_system() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let nz = 3;
    let k = random_mat(&mut rng, nz, 1.0);
    let b = [random_mat(&mut rng, nz, 1.0), random_mat(&mut rng, nz, 1.0)];
    let c: Vec<Vec<f64>> = (0..2)
        .map(|_| (0..nz).map(|_| rng.random::<f64>() - 0.5).collect())
        .collect();
    let (mut zs, mut us, mut zn) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..500 {
        let z: Vec<f64> = (0..nz).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let u: Vec<f64> = (0..2).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let mut next = symbolic::nn::mat_vec(&k, &z);
        for ((bi, ci), ui) in b.iter().zip(&c).zip(&u) {
            for (o, v) in next.iter_mut().zip(symbolic::nn::mat_vec(bi, &z)) {
                *o += ui * v;
            }
            for (o, v) in next.iter_mut().zip(ci) {
                *o += ui * v;
            }
        }
        zs.push(z);
        us.push(u);
        zn.push(next);
    }
    let fit = edmd::fit(&zs, &us, &zn, &[], 0.0, true).expect("fit");
    assert_eq!(fit.rows, nz * 3 + 2);
    assert!(fit.full_rank(), "rank {} of {}", fit.rank, fit.rows);
    let mut worst: f64 = 0.0;
    for i in 0..nz {
        for (cf, ct) in fit.c.iter().zip(&c) {
            worst = worst.max((cf[i] - ct[i]).abs());
        }
        for j in 0..nz {
            worst = worst.max((fit.k_d[i][j] - k[i][j]).abs());
            for (bf, bt) in fit.b.iter().zip(&b) {
                worst = worst.max((bf[i][j] - bt[i][j]).abs());
            }
        }
    }
    assert!(worst < 1e-9, "max error {worst}");
    assert!(fit.residual < 1e-20);
    let bilinear = edmd::fit(&zs, &us, &zn, &[], 0.0, false).expect("fit");
    assert!(bilinear.c.is_empty());
    assert!(
        bilinear.residual > 1e-3,
        "bilinear residual {}",
        bilinear.residual
    );
}

/// Weighted EDMD with integer weights equals unweighted EDMD on data where
/// pair k is repeated w_k times (ridge 0): the same K_d, B_i, c_i to 1e-9.
#[test]
fn weighted_edmd_equals_repeated_rows() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let nz = 3;
    let (mut zs, mut us, mut zn, mut ws) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let (mut zr, mut ur, mut znr) = (Vec::new(), Vec::new(), Vec::new());
    for k in 0..200 {
        let z: Vec<f64> = (0..nz).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let u = vec![2.0 * rng.random::<f64>() - 1.0];
        // a nonlinear successor, so the fit is not exact and weights matter
        let next: Vec<f64> = z.iter().map(|v| (v + 0.3 * u[0]).sin() + v * v).collect();
        let w = 1 + k % 4;
        for _ in 0..w {
            zr.push(z.clone());
            ur.push(u.clone());
            znr.push(next.clone());
        }
        zs.push(z);
        us.push(u);
        zn.push(next);
        ws.push(w as f64);
    }
    let weighted = edmd::fit(&zs, &us, &zn, &ws, 0.0, true).expect("weighted fit");
    let repeated = edmd::fit(&zr, &ur, &znr, &[], 0.0, true).expect("repeated fit");
    let uniform = edmd::fit(&zs, &us, &zn, &[], 0.0, true).expect("uniform fit");
    let diff = |a: &edmd::EdmdFit, b: &edmd::EdmdFit| -> f64 {
        let mut worst: f64 = 0.0;
        for i in 0..nz {
            worst = worst.max((a.c[0][i] - b.c[0][i]).abs());
            for j in 0..nz {
                worst = worst.max((a.k_d[i][j] - b.k_d[i][j]).abs());
                worst = worst.max((a.b[0][i][j] - b.b[0][i][j]).abs());
            }
        }
        worst
    };
    assert!(
        diff(&weighted, &repeated) < 1e-9,
        "{}",
        diff(&weighted, &repeated)
    );
    assert!(diff(&weighted, &uniform) > 1e-4, "weights had no effect");
    assert!(edmd::fit(&zs, &us, &zn, &ws[1..], 0.0, true).is_err());
}

#[test]
fn edmd_reports_rank_deficiency() {
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let (mut zs, mut us, mut zn) = (Vec::new(), Vec::new(), Vec::new());
    for _ in 0..100 {
        let a = rng.random::<f64>();
        zs.push(vec![a, 2.0 * a]); // second coordinate duplicates the first
        us.push(vec![rng.random::<f64>()]);
        zn.push(vec![a, a]);
    }
    let fit = edmd::fit(&zs, &us, &zn, &[], 1e-8, false).expect("ridge makes it solvable");
    assert_eq!(fit.rows, 4);
    assert_eq!(fit.rank, 2);
    assert!(!fit.full_rank());
    assert!(fit.condition > 1e10);
    assert!(matches!(
        edmd::fit(&zs, &us, &zn, &[], 0.0, false),
        Err(edmd::EdmdError::Singular { .. }) | Ok(_)
    ));
}

/// A tanh MLP without biases is odd, so `N(z) − N(0)` takes both signs: the
/// paper's zero-bias CLF can never be positive definite.
#[test]
fn zero_bias_tanh_clf_is_odd_hence_not_positive_definite() {
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let layer = |rng: &mut ChaCha8Rng, i: usize, o: usize, act| Dense {
        weight: (0..o)
            .map(|_| (0..i).map(|_| rng.random::<f64>() - 0.5).collect())
            .collect(),
        bias: vec![0.0; o],
        activation: act,
    };
    let net = Mlp {
        layers: vec![
            layer(&mut rng, 3, 6, Activation::Tanh),
            layer(&mut rng, 6, 1, Activation::Tanh),
        ],
    };
    let clf = Clf::Mlp { net };
    let mut negative = 0;
    for _ in 0..100 {
        let z: Vec<f64> = (0..3).map(|_| 2.0 * rng.random::<f64>() - 1.0).collect();
        let mz: Vec<f64> = z.iter().map(|v| -v).collect();
        let (v, vm) = (clf.eval(&z), clf.eval(&mz));
        assert!((v + vm).abs() < 1e-15, "V(-z) = -V(z)");
        if v < 0.0 || vm < 0.0 {
            negative += 1;
        }
    }
    assert_eq!(
        negative, 100,
        "one of V(z), V(-z) is negative at every sample"
    );
}

#[test]
fn same_seed_same_bytes_and_model_roundtrip() {
    let spec = tiny_spec(ClfKind::Quadratic, false);
    let data = generate(&spec, 4, 10, 2).unwrap();
    let mut opts = TrainOptions::from_spec(&spec);
    opts.lyap_uniform = 50;
    opts.batch_size = 16;
    let run = || {
        let mut t = Trainer::new(&spec, &data, opts.clone()).expect("trainer");
        t.train(3, &mut |_| {}).expect("train");
        t.add_lyapunov_points(&[vec![0.5, -0.5]]);
        t.train(1, &mut |_| {}).expect("train more");
        let mut m = t.model_file();
        learn::evaluate(&mut m, &data, 200, 1);
        m
    };
    let (a, b) = (run(), run());
    let (ja, jb) = (
        serde_json::to_string_pretty(&koopcert_io::model::ModelFile::from(&a)).unwrap(),
        serde_json::to_string_pretty(&koopcert_io::model::ModelFile::from(&b)).unwrap(),
    );
    assert_eq!(ja, jb);
    assert_eq!(a.history.len(), 4);
    koopcert_io::model::validate(&a).expect("valid");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("model.json");
    koopcert_io::save_model(&path, &a).unwrap();
    let back = koopcert_io::load_model(&path).unwrap().0;
    assert_eq!(back, a);
    // decoder export: Φ⁻¹(Φ(x)) in original units matches the trainer's own scaled decoder
    // (checked indirectly: one-step NRMSE is finite and recorded)
    assert!(a.metrics["nrmse_1step"].is_finite());
    // a wrong shape names the file and the field
    let mut bad = a.clone();
    bad.lifted.k_d.pop();
    koopcert_io::save_model(&path, &bad).unwrap();
    let err = koopcert_io::load_model(&path).unwrap_err().to_string();
    assert!(
        err.contains("model.json") && err.contains("lifted.k_d"),
        "{err}"
    );
    // continuing from a saved model reproduces its weights
    let t = Trainer::from_model(&spec, &data, opts.clone(), &a).expect("from model");
    let m2 = t.model_file();
    for (l1, l2) in m2.decoder.layers.iter().zip(&a.decoder.layers) {
        for (r1, r2) in l1.weight.iter().zip(&l2.weight) {
            for (p, q) in r1.iter().zip(r2) {
                assert!((p - q).abs() < 1e-12 * (1.0 + q.abs()));
            }
        }
    }
    assert_eq!(m2.encoder, a.encoder);
    assert_eq!(m2.clf, a.clf);
}

#[test]
fn data_shape_mismatch_is_an_error() {
    let spec = tiny_spec(ClfKind::Quadratic, false);
    let data = Dataset {
        n: 3,
        m: 1,
        trajectories: vec![Trajectory {
            states: vec![vec![0.0; 3]; 2],
            inputs: vec![vec![0.0]],
        }],
    };
    let err = Trainer::new(&spec, &data, TrainOptions::from_spec(&spec))
        .err()
        .expect("error")
        .to_string();
    assert!(err.contains("n = 3"), "{err}");
}

/// With `detach_encoder`, L_lyap and L_ROA give the encoder no gradient and
/// the CLF the same gradient as without it (z is the same value either way).
#[test]
fn detached_clf_terms_leave_the_encoder_alone() {
    let mut t = tiny_trainer_out(ClfKind::Quadratic, false, Activation::Tanh);
    let pairs: Vec<usize> = (0..t.pairs()).step_by(3).collect();
    let lyap: Vec<usize> = (0..t.lyapunov_points()).collect();
    let n_enc: usize = t.encoder_param_count();
    for term in 2..4 {
        let mut alpha = [0.0; 4];
        alpha[term] = 1.0;
        let (l0, g0) = t.loss_and_gradient(&pairs, &lyap, alpha);
        t.options_mut().loss.detach_encoder = true;
        let (l1, g1) = t.loss_and_gradient(&pairs, &lyap, alpha);
        t.options_mut().loss.detach_encoder = false;
        // z from the f64 encoder vs the tensor one: equal up to rounding
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-12 * (1.0 + a.abs());
        assert!(
            close(l0.lyap, l1.lyap) && close(l0.roa, l1.roa),
            "term {term}: {l0:?} vs {l1:?}"
        );
        assert!(g0[..n_enc].iter().any(|v| v.abs() > 1e-8), "term {term}");
        assert!(g1[..n_enc].iter().all(|v| *v == 0.0), "term {term}");
        for (a, b) in g0[n_enc..].iter().zip(&g1[n_enc..]) {
            assert!(
                (a - b).abs() <= 1e-12 * (1.0 + a.abs()),
                "term {term}: {a} vs {b}"
            );
        }
    }
}

/// With the Riccati origin term, W = V∘Φ is at the origin the LQR form of the
/// plant's linearisation with the trainer's weights: its Hessian H/2 (by
/// central differences of the exported model, in x) solves
/// `AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0` with A, B by central differences of the
/// plant, `Q = diag(q_i/x_max,i²)` (q the reported weights of the scaled
/// states; 1 for Bryson's), `R = I/ū²`, and A − BR⁻¹BᵀP is stable.
#[test]
fn riccati_origin_term_makes_w_the_lqr_form_at_the_origin() {
    let t = tiny_trainer_riccati(true);
    let log10_q = t.origin_weights().unwrap().log10_q.clone();
    let model = t.model_file();
    let spec = {
        let mut s = tiny_spec_affine(ClfKind::Quadratic, false, true);
        s.network.clf_origin = ClfOrigin::Riccati;
        s
    };
    let w = |x: &[f64]| model.clf.eval(&model.encoder.eval(x));
    let h = 1e-3;
    let mut p = [[0.0; 2]; 2];
    for i in 0..2 {
        for j in 0..2 {
            let at = |si: f64, sj: f64| {
                let mut x = [0.0; 2];
                x[i] += si * h;
                x[j] += sj * h;
                w(&x)
            };
            // ∂²W/∂x_i∂x_j / 2
            p[i][j] = (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0))
                / (4.0 * h * h)
                / 2.0;
        }
    }
    let plant = frontend::sim::Plant::new(spec.plant.as_ref().unwrap());
    let eps = 1e-6;
    let mut a = [[0.0; 2]; 2];
    for j in 0..2 {
        let mut xp = [0.0; 2];
        let mut xm = [0.0; 2];
        xp[j] = eps;
        xm[j] = -eps;
        let (fp, fm) = (plant.deriv(&xp, &[0.0]), plant.deriv(&xm, &[0.0]));
        for i in 0..2 {
            a[i][j] = (fp[i] - fm[i]) / (2.0 * eps);
        }
    }
    let f0 = plant.deriv(&[0.0, 0.0], &[0.0]);
    let f1 = plant.deriv(&[0.0, 0.0], &[1.0]);
    let b = [f1[0] - f0[0], f1[1] - f0[1]];
    let xmax: Vec<f64> = spec
        .x_lb
        .iter()
        .zip(&spec.x_ub)
        .map(|(l, u)| l.abs().max(u.abs()))
        .collect();
    let ub2 = spec.u_bar * spec.u_bar;
    // residual of AᵀP + PA − ū² P b bᵀ P + Q
    let pb = [
        p[0][0] * b[0] + p[0][1] * b[1],
        p[1][0] * b[0] + p[1][1] * b[1],
    ];
    let mut worst: f64 = 0.0;
    let mut size: f64 = 0.0;
    for i in 0..2 {
        for j in 0..2 {
            let mut r = -ub2 * pb[i] * pb[j];
            for k in 0..2 {
                r += a[k][i] * p[k][j] + p[i][k] * a[k][j];
            }
            if i == j {
                r += 10f64.powf(log10_q[i]) / (xmax[i] * xmax[i]);
            }
            worst = worst.max(r.abs());
            size = size.max(p[i][j].abs());
        }
    }
    assert!(
        worst < 1e-4 * (1.0 + size),
        "Riccati residual of W's Hessian {worst:.3e} (P = {p:?})"
    );
    // the LQR closed loop A − ū² b bᵀP is Hurwitz: trace < 0 and det > 0
    let k = [ub2 * pb[0], ub2 * pb[1]];
    let acl = [
        [a[0][0] - b[0] * k[0], a[0][1] - b[0] * k[1]],
        [a[1][0] - b[1] * k[0], a[1][1] - b[1] * k[1]],
    ];
    let tr = acl[0][0] + acl[1][1];
    let det = acl[0][0] * acl[1][1] - acl[0][1] * acl[1][0];
    assert!(
        tr < 0.0 && det > 0.0,
        "closed loop not Hurwitz: tr {tr}, det {det}"
    );
}

/// `lyap_region = "level"`: L_lyap counts only the points whose V is at most
/// the least V over the trainer's ∂X points (f64 on the exported model),
/// averaged over all points as before; some points are dropped and some kept,
/// so the check distinguishes the mask from both "all" and "none".
#[test]
fn lyapunov_loss_in_the_level_set_matches_f64() {
    let mut t = tiny_trainer_riccati(true);
    t.options_mut().loss.lyap_in_level = true;
    let model = t.model_file();
    let spec = tiny_spec(ClfKind::Quadratic, false);
    let s = model.encoder.input_scale.clone();
    let level = t
        .level_points()
        .iter()
        .map(|xs| {
            let x: Vec<f64> = xs.iter().zip(&s).map(|(a, s)| a / s).collect();
            model.clf.eval(&model.encoder.eval(&x))
        })
        .fold(f64::INFINITY, f64::min);
    let xs = eval::sample_region(&spec.x_lb, &spec.x_ub, spec.r, 60, 5);
    let before = t.lyapunov_points();
    t.add_lyapunov_points(&xs);
    let idx: Vec<usize> = (before..before + xs.len()).collect();
    let (terms, _) = t.loss_and_gradient(&[], &idx, [0.0, 0.0, 1.0, 0.0]);
    let lp = t.options().loss;
    let (mut inside, mut all, mut kept, mut active_out) = (0.0, 0.0, 0, 0);
    for x in &xs {
        let (v, _, viol) = lyapunov_hinge(&model, &lp, x);
        all += viol;
        if v <= level {
            inside += viol;
            kept += 1;
        } else if viol > 0.0 {
            active_out += 1;
        }
    }
    let k = xs.len() as f64;
    assert!(kept > 0 && kept < xs.len(), "{kept} of {} inside", xs.len());
    assert!(
        active_out > 0,
        "no violated point above the level: the mask is not tested"
    );
    assert!(
        (terms.lyap - inside / k).abs() < 1e-10 * (1.0 + inside.abs()),
        "lyap {} vs f64 in the level set {} (all points: {})",
        terms.lyap,
        inside / k,
        all / k
    );
}
