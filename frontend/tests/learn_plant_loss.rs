//! `[loss] alpha_plant`: the value of L_plant against an independent f64
//! reference (the plant's `a_p`, `b_p` from central finite differences of
//! W = V∘Φ along f̃ and g̃, no forward mode), determinism with the term on,
//! and the spec key (refused in a data-only spec, at the key).

use frontend::data::generate;
use frontend::learn::{eval, TrainOptions, Trainer};
use frontend::sim::Plant;
use frontend::spec::{builtin, ClfKind, ClfOrigin, SystemSpec};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn tiny_spec(origin: ClfOrigin) -> SystemSpec {
    let mut s = builtin("pendulum").expect("builtin pendulum");
    s.network.input_affine = true;
    s.network.lifted_dim = 4;
    s.network.encoder_hidden = vec![4];
    s.network.decoder_hidden = vec![4];
    s.network.clf_kind = ClfKind::Quadratic;
    s.network.clf_origin = origin;
    s.network.clf_hidden = vec![3];
    s.network.clf_rows = 2;
    s.loss.level = 0.0;
    s.loss.plant = 0.5;
    s.loss.clf_on_plant = Some(false);
    // a box with unequal sides, so the learner's scale s ≠ 1 is exercised
    s.x_lb = vec![-2.0, -0.5];
    s.x_ub = vec![2.0, 0.5];
    s
}

fn tiny_trainer(spec: &SystemSpec, seed: u64) -> Trainer {
    let data = generate(spec, 3, 8, 7).unwrap();
    let mut opts = TrainOptions::from_spec(spec);
    opts.lyap_uniform = 10;
    opts.lyap_data = 5;
    opts.seed = seed;
    opts.steps_per_epoch = 2;
    opts.batch_size = 8;
    let mut t = Trainer::new(spec, &data, opts).expect("trainer");
    // move off the near-identity start so every weight matters
    let mut p = t.parameters();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 11);
    for v in &mut p {
        *v += 0.3 * (rng.random::<f64>() - 0.5);
    }
    t.set_parameters(&p);
    t.refit().expect("refit");
    t
}

/// W(x̃) = V(E(x̃) − E(0)) in f64 from the exported model.
fn w_of(model: &symbolic::model::Model, xs: &[f64]) -> f64 {
    let (e, _) = eval::mlp_jvp(&model.encoder.net, xs, &[]);
    let (e0, _) = eval::mlp_jvp(&model.encoder.net, &vec![0.0; xs.len()], &[]);
    let z: Vec<f64> = e.iter().zip(&e0).map(|(a, b)| a - b).collect();
    eval::clf_jvp(&model.clf, &z, &[]).0
}

/// At x: z = Φ(s ⊙ x) and the plant's `a_p`, `b_p` (one input) as central
/// finite differences (h = 1e-5) of W at x̃ = s ⊙ x along `s ⊙ f(x)`, `s ⊙ g(x)`.
fn plant_terms_fd(
    model: &symbolic::model::Model,
    plant: &Plant,
    x: &[f64],
) -> (Vec<f64>, f64, f64) {
    let s = &model.encoder.input_scale;
    let h = 1e-5;
    let xs: Vec<f64> = x.iter().zip(s).map(|(a, b)| a * b).collect();
    let (e, _) = eval::mlp_jvp(&model.encoder.net, &xs, &[]);
    let (e0, _) = eval::mlp_jvp(&model.encoder.net, &vec![0.0; xs.len()], &[]);
    let z: Vec<f64> = e.iter().zip(&e0).map(|(a, b)| a - b).collect();
    let f = plant.deriv(x, &[0.0]);
    let g: Vec<f64> = plant
        .deriv(x, &[1.0])
        .iter()
        .zip(&f)
        .map(|(u, v)| u - v)
        .collect();
    let dir = |v: &[f64]| -> f64 {
        let step = |sgn: f64| -> Vec<f64> {
            xs.iter()
                .zip(v.iter().zip(s))
                .map(|(x, (v, s))| x + sgn * h * v * s)
                .collect()
        };
        (w_of(model, &step(1.0)) - w_of(model, &step(-1.0))) / (2.0 * h)
    };
    (z, dir(&f), dir(&g))
}

#[test]
fn plant_term_matches_finite_differences_of_w() {
    for (origin, relative) in [
        (ClfOrigin::Free, false),
        (ClfOrigin::Riccati, false),
        (ClfOrigin::Riccati, true),
    ] {
        let mut spec = tiny_spec(origin);
        // dyn_weight = "relative" also normalises L_plant per point
        spec.loss.dyn_relative = relative;
        let plant = Plant::new(spec.plant.as_ref().unwrap());
        let mut t = tiny_trainer(&spec, 5);
        let pts = vec![
            vec![1.3, -0.4],
            vec![-0.7, 0.3],
            vec![1.8, 0.45],
            vec![-1.9, -0.1],
        ];
        let first = t.lyapunov_points();
        t.add_lyapunov_points(&pts);
        let idx: Vec<usize> = (first..first + pts.len()).collect();
        let (terms, _) = t.loss_and_gradient(&[], &idx, [0.0; 4]);

        let model = t.model_file();
        let s = &model.encoder.input_scale;
        assert_eq!(s, &vec![0.5, 2.0]);
        let (a_m, q_m, q0) = (
            model.lifted.a_matrix(),
            model.lifted.q_matrices(),
            model.lifted.q_offsets(),
        );
        let mut per_point = Vec::new();
        for x in &pts {
            let (z, ap, bp) = plant_terms_fd(&model, &plant, x);
            let (_, a, b) = eval::clf_terms(&model.clf, &a_m, &q_m, &q0, &z);
            per_point.push(((a - ap).powi(2) + (b[0] - bp).powi(2), ap * ap + bp * bp));
        }
        let k = per_point.len() as f64;
        let mean_p = per_point.iter().map(|(_, p)| p).sum::<f64>() / k;
        let reference = if relative {
            let floor = frontend::learn::loss::PLANT_REL_FLOOR * mean_p;
            per_point.iter().map(|(e, p)| e / (p + floor)).sum::<f64>() / k
        } else {
            per_point.iter().map(|(e, _)| e).sum::<f64>() / k / mean_p
        };
        assert!(
            reference > 1e-4,
            "a trained-from-noise model should disagree with the plant: {reference}"
        );
        let rel = (terms.plant - reference).abs() / reference;
        assert!(
            rel < 1e-6,
            "{origin:?} relative {relative}: L_plant {} vs finite differences {reference} (rel {rel:e})",
            terms.plant
        );
        // and the weighted term is in the total (α1..α4 = 0, L_level off)
        assert!((terms.total - 0.5 * terms.plant).abs() <= 1e-12 * terms.total.abs());
    }
}

#[test]
fn plant_term_off_is_absent_and_on_is_deterministic() {
    let mut spec = tiny_spec(ClfOrigin::Riccati);
    spec.loss.plant = 0.0;
    let mut off = tiny_trainer(&spec, 2);
    let idx: Vec<usize> = (0..off.lyapunov_points()).collect();
    let (terms, _) = off.loss_and_gradient(&[], &idx, [0.0; 4]);
    assert_eq!(terms.plant, 0.0);
    assert_eq!(terms.total, 0.0);
    off.train(2, &mut |_| {}).unwrap();
    assert!(!off.model_file().history[0].losses.contains_key("plant"));

    spec.loss.plant = 0.1;
    let run = || {
        let mut t = tiny_trainer(&spec, 2);
        t.train(3, &mut |_| {}).unwrap();
        t.model_file()
    };
    let (m1, m2) = (run(), run());
    assert!(m1.history[0].losses["plant"] > 0.0);
    assert_eq!(
        serde_json::to_string(&koopcert_io::model::ModelFile::from(&m1)).unwrap(),
        serde_json::to_string(&koopcert_io::model::ModelFile::from(&m2)).unwrap()
    );
    // the term changes the training
    let off_model = {
        let mut s0 = spec.clone();
        s0.loss.plant = 0.0;
        let mut t = tiny_trainer(&s0, 2);
        t.train(3, &mut |_| {}).unwrap();
        t.model_file()
    };
    assert_ne!(off_model.encoder, m1.encoder);
}

const DATA_ONLY: &str = "name = \"logged\"\nstates = [\"p\", \"q\"]\ninputs = [\"u\"]\nT = 0.01\n\
                         u_lb = [-2]\nu_ub = [2]\n";

#[test]
fn alpha_plant_key() {
    let with_plant = "name = \"p\"\nstates = [\"x\", \"v\"]\ninputs = [\"u\"]\nT = 0.01\n\
                      f = [\"v\", \"-x\"]\ng = [[\"0\", \"1\"]]\nx_lb = [-1, -1]\nx_ub = [1, 1]\n\
                      u_lb = [-1]\nu_ub = [1]\nr = 0.1\n\n[loss]\nalpha_plant = 0.25\n";
    let spec = SystemSpec::from_toml_str(with_plant, "x.toml").expect("accepted");
    assert_eq!(spec.loss.plant, 0.25);
    assert!(spec.settings_report().contains("alpha_plant 0.25"));
    // default: off, and not in the settings line
    let spec = builtin("pendulum").unwrap();
    assert_eq!(spec.loss.plant, 0.0);
    assert!(!spec.settings_report().contains("alpha_plant"));

    let text = format!("{DATA_ONLY}\n[loss]\nalpha_plant = 0.1\n");
    let msg = match SystemSpec::from_toml_str(&text, "x.toml") {
        Ok(_) => panic!("a data-only spec with alpha_plant > 0 was accepted"),
        Err(e) => e.to_string(),
    };
    let line = text[..text.find("0.1").unwrap()].matches('\n').count() + 1;
    assert!(msg.contains(&format!("line {line},")), "{msg}");
    assert!(
        msg.contains("loss.alpha_plant") && msg.contains("f and g"),
        "{msg}"
    );
    // 0 is fine without a plant
    let text = format!("{DATA_ONLY}\n[loss]\nalpha_plant = 0\n");
    assert!(SystemSpec::from_toml_str(&text, "x.toml").is_ok());
}

/// `[loss] clf_decrease = "plant"`: L_lyap on the plant's decrease terms
/// equals `mean relu(a_p − ū|b_p| + η‖z‖²)` with `a_p`, `b_p` from central
/// finite differences of W along f̃ and g̃ (no forward mode), and the
/// training violation check counts the same condition.
#[test]
fn lyap_on_plant_matches_finite_differences_of_w() {
    for origin in [ClfOrigin::Free, ClfOrigin::Riccati] {
        let mut spec = tiny_spec(origin);
        spec.loss.plant = 0.0;
        spec.loss.clf_on_plant = Some(true);
        // every point counts (the level-set mask is tests/learn.rs's)
        spec.loss.lyap_in_level = Some(false);
        // a small input bound, so that some points violate and others do not
        spec.u_bar = 0.05;
        let plant = Plant::new(spec.plant.as_ref().unwrap());
        let mut t = tiny_trainer(&spec, 9);
        assert!(t.options().loss.lyap_on_plant);
        let pts = vec![
            vec![1.3, -0.4],
            vec![-0.7, 0.3],
            vec![1.8, 0.45],
            vec![-1.9, -0.1],
            vec![0.4, 0.2],
            vec![-1.2, 0.4],
        ];
        let first = t.lyapunov_points();
        t.add_lyapunov_points(&pts);
        let idx: Vec<usize> = (first..first + pts.len()).collect();
        let (terms, _) = t.loss_and_gradient(&[], &idx, [0.0, 0.0, 1.0, 0.0]);
        let lp = t.options().loss;
        let model = t.model_file();
        let mut reference = 0.0;
        let mut positive = 0;
        for x in &pts {
            let (z, ap, bp) = plant_terms_fd(&model, &plant, x);
            let zz: f64 = z.iter().map(|v| v * v).sum();
            let viol = ap - lp.u_bar * (bp * bp + 1e-12).sqrt() + lp.eta * zz;
            if viol > 0.0 {
                positive += 1;
            }
            reference += viol.max(0.0);
        }
        reference /= pts.len() as f64;
        assert!(
            positive > 0 && positive < pts.len(),
            "{origin:?}: {positive} of {} points violate; the test needs both kinds",
            pts.len()
        );
        let rel = (terms.lyap - reference).abs() / reference;
        assert!(
            rel < 1e-6,
            "{origin:?}: L_lyap {} vs finite differences {reference} (rel {rel:e})",
            terms.lyap
        );
    }
}
