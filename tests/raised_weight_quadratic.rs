//! The raised-weight quadratic CLF candidate of `koopcert run`
//! (`frontend::learn::riccati::raised_weights`,
//! `frontend::learn::raised_weights_candidate`), against independent checks:
//! the weights' P solves its own Riccati equation, the sampled figure is
//! recounted here on other samples with ∂X sampled instead of the closed
//! form, and the candidate's W = V∘Φ is x̃ᵀPx̃ to second order at the origin.

use std::path::PathBuf;

use frontend::learn::riccati::{self, PlantSamples};
use frontend::sim::Plant;
use frontend::spec::SystemSpec;
use nalgebra::{DMatrix, DVector};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::Model;

fn fixture(name: &str) -> Model {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(name);
    koopcert_io::load_model(&path).expect("fixture model").0
}

/// States drawn uniformly in X with their own seed (not the run's samples)
/// and the plant's scaled tangents there, from `Plant::deriv`.
fn random_samples(spec: &SystemSpec, count: usize, seed: u64) -> PlantSamples {
    let scale = spec.state_scale();
    let plant = Plant::new(spec.plant.as_ref().unwrap());
    let (n, m) = (scale.len(), spec.inputs.len());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut s = PlantSamples {
        xs: Vec::new(),
        tangents: Vec::new(),
        outside: Vec::new(),
        x_lo: spec.x_lb.iter().zip(&scale).map(|(v, s)| v * s).collect(),
        x_hi: spec.x_ub.iter().zip(&scale).map(|(v, s)| v * s).collect(),
        scale: scale.clone(),
        r: spec.r,
        u_bar: spec.u_bar,
    };
    for _ in 0..count {
        let x: Vec<f64> = (0..n)
            .map(|i| rng.random_range(spec.x_lb[i]..spec.x_ub[i]))
            .collect();
        let f = plant.deriv(&x, &vec![0.0; m]);
        let mut t = vec![f.iter().zip(&scale).map(|(v, s)| v * s).collect::<Vec<_>>()];
        for i in 0..m {
            let mut e = vec![0.0; m];
            e[i] = 1.0;
            let fu = plant.deriv(&x, &e);
            t.push((0..n).map(|r| (fu[r] - f[r]) * scale[r]).collect());
        }
        s.outside
            .push(x.iter().map(|v| v * v).sum::<f64>().sqrt() >= spec.r);
        s.xs.push(x.iter().zip(&scale).map(|(v, s)| v * s).collect());
        s.tangents.push(t);
    }
    s
}

/// The sampled region of `x̃ᵀPx̃` counted directly, with W's least value on
/// ∂X taken over random points of each face (an over-estimate of the least,
/// so this count is at least the closed-form one, and close to it).
fn recount(p: &DMatrix<f64>, s: &PlantSamples, rng: &mut ChaCha8Rng) -> f64 {
    let n = p.nrows();
    let w = |x: &[f64]| {
        let v = DVector::from_column_slice(x);
        (v.transpose() * p * &v)[(0, 0)]
    };
    let mut c = f64::INFINITY;
    for i in 0..n {
        for bound in [s.x_lo[i], s.x_hi[i]] {
            for _ in 0..20_000 {
                let mut x: Vec<f64> = (0..n)
                    .map(|k| rng.random_range(s.x_lo[k]..s.x_hi[k]))
                    .collect();
                x[i] = bound;
                c = c.min(w(&x));
            }
        }
    }
    for (k, x) in s.xs.iter().enumerate() {
        if !s.outside[k] {
            continue;
        }
        let g = p * DVector::from_column_slice(x) * 2.0;
        let dot = |t: &[f64]| g.iter().zip(t).map(|(a, b)| a * b).sum::<f64>();
        let alpha = dot(&s.tangents[k][0]);
        let beta: f64 = s.tangents[k][1..]
            .iter()
            .map(|t| dot(t).powi(2))
            .sum::<f64>()
            .sqrt();
        if alpha >= s.u_bar * beta {
            c = c.min(w(x));
        }
    }
    s.xs.iter().filter(|x| w(x) <= c).count() as f64 / s.xs.len() as f64
}

/// On hcw (two double integrators, almost) no weight at or below Bryson's
/// beats Q = I, but weights above it do: the wider search raises them, keeps
/// them within 10³ of each other, solves their Riccati equation, and its
/// figure holds on other samples.
#[test]
fn hcw_raised_weights_cover_more_than_brysons_on_other_samples() {
    let spec = frontend::spec::builtin("hcw").unwrap();
    let samples = random_samples(&spec, 20_000, 11);
    let (a, b) = riccati::scaled_linearisation(
        &spec.plant.as_ref().unwrap().linearisation(),
        &spec.state_scale(),
    );
    let narrow = riccati::choose_weights(&a, &b, &samples).unwrap();
    assert!(
        narrow.log10_q.iter().all(|l| *l == 0.0),
        "{:?}",
        narrow.log10_q
    );
    let w = riccati::raised_weights(&a, &b, &samples, &narrow)
        .unwrap()
        .expect("the wider search leaves Q = I");
    assert!(w.log10_q.iter().any(|l| *l > 0.0), "{:?}", w.log10_q);
    let hi = w.log10_q.iter().copied().fold(f64::MIN, f64::max);
    let lo = w.log10_q.iter().copied().fold(f64::MAX, f64::min);
    assert!(hi - lo <= 3.0, "{:?}", w.log10_q);
    // measured on the run's samples: 1.62 % for Q = I, 4.7 % raised
    assert!(
        w.fraction > 2.0 * w.bryson_fraction && w.bryson_fraction > 0.005,
        "{} vs {}",
        w.fraction,
        w.bryson_fraction
    );
    // P solves AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0, and A − B R⁻¹ Bᵀ P is Hurwitz
    let q = DMatrix::from_diagonal(&DVector::from_iterator(
        4,
        w.log10_q.iter().map(|l| 10f64.powf(*l)),
    ));
    let ub2 = spec.u_bar * spec.u_bar;
    let p = &w.p;
    let res = a.transpose() * p + p * &a - p * &b * b.transpose() * p * ub2 + &q;
    assert!(res.norm() <= 1e-8 * (1.0 + p.norm() * p.norm()), "{res}");
    let closed = &a - &b * b.transpose() * p * ub2;
    for ev in closed.complex_eigenvalues().iter() {
        assert!(ev.re < 0.0, "{ev}");
    }
    // the figure on other samples, ∂X sampled
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let other = random_samples(&spec, 20_000, 13);
    let (raised, bryson) = (
        recount(&w.p, &other, &mut rng),
        recount(
            &riccati::bryson_care(&a, &b, spec.u_bar).unwrap(),
            &other,
            &mut rng,
        ),
    );
    assert!(raised > 2.0 * bryson, "{raised} vs {bryson}");
    assert!(
        (raised - w.fraction).abs() <= 0.2 * w.fraction,
        "{raised} vs {}",
        w.fraction
    );
    // the search is deterministic, and names no candidate unless it covers
    // 1 % more than the weights it is compared with
    let again = riccati::raised_weights(&a, &b, &samples, &narrow).unwrap();
    assert_eq!(again.as_ref(), Some(&w));
    assert_eq!(riccati::raised_weights(&a, &b, &samples, &w).unwrap(), None);
    let nearly = riccati::WeightChoice {
        log10_q: vec![0.0; 4],
        fraction: w.fraction / 1.009,
        ..w.clone()
    };
    assert_eq!(
        riccati::raised_weights(&a, &b, &samples, &nearly).unwrap(),
        None
    );
}

/// The candidate keeps the model's Φ and switches the learned term off; its
/// W(x) = V(Φ(x)) agrees with x̃ᵀPx̃ to second order at the origin, and
/// differs from the model's own CLF there.
#[test]
fn the_candidate_is_the_raised_riccati_quadratic_through_the_models_encoder() {
    let model = fixture("verify/benches/fixtures/hcw/model.json");
    let spec = frontend::closed_loop::spec_of_model(&model).expect("the model's spec");
    let scale = &model.encoder.input_scale;
    let (a, b) =
        riccati::scaled_linearisation(&spec.plant.as_ref().unwrap().linearisation(), scale);
    // Bryson's weights, said to cover nothing: any candidate gains on them
    let bryson = riccati::WeightChoice {
        log10_q: vec![0.0; 4],
        p: riccati::bryson_care(&a, &b, spec.u_bar).unwrap(),
        fraction: 0.0,
        bryson_fraction: 0.0,
        samples: 0,
    };
    let (choice, clf) =
        frontend::learn::raised_weights_candidate(&spec, &model, spec.u_bar, &bryson)
            .expect("built")
            .expect("a candidate");
    let quad = |x: &[f64]| {
        let xs = DVector::from_iterator(4, x.iter().zip(scale).map(|(v, s)| v * s));
        (xs.transpose() * &choice.p * &xs)[(0, 0)]
    };
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let mut worst: f64 = 0.0;
    let mut differs = 0;
    for _ in 0..200 {
        let dir: Vec<f64> = (0..4).map(|_| rng.random_range(-1.0..1.0)).collect();
        for t in [1e-3, 1e-4] {
            let x: Vec<f64> = dir.iter().zip(&spec.x_ub).map(|(d, u)| d * u * t).collect();
            let z = model.encoder.eval(&x);
            let (w, q) = (clf.eval(&z), quad(&x));
            // W − x̃ᵀPx̃ = O(‖x‖³): relative error O(t)
            worst = worst.max((w - q).abs() / q);
            if (model.clf.eval(&z) - w).abs() > 1e-3 * q {
                differs += 1;
            }
        }
    }
    assert!(worst < 0.05, "worst relative gap {worst}");
    assert!(
        differs > 100,
        "the candidate is the model's own CLF ({differs})"
    );
}
