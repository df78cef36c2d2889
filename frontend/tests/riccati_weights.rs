//! The Riccati origin term's weights chosen on the sampled plant
//! (`network.riccati_weights = "sampled"`), against independent checks: the
//! chosen P solves its own Riccati equation, and the quadratics' regions are
//! recounted here from the plant on other samples.

use frontend::learn::riccati::{self, PlantSamples};
use frontend::sim::Plant;
use frontend::spec::SystemSpec;
use nalgebra::DMatrix;

/// States on a regular grid of X (not the trainer's random samples) and the
/// plant's scaled tangents there, from `Plant::deriv`.
fn grid_samples(spec: &SystemSpec, per_axis: usize) -> PlantSamples {
    let scale = spec.state_scale();
    let plant = Plant::new(spec.plant.as_ref().unwrap());
    let n = scale.len();
    let m = spec.inputs.len();
    let mut xs = Vec::new();
    let mut tangents = Vec::new();
    let mut outside = Vec::new();
    let total = per_axis.pow(n as u32);
    for k in 0..total {
        let mut rest = k;
        let x: Vec<f64> = (0..n)
            .map(|i| {
                let j = rest % per_axis;
                rest /= per_axis;
                let t = (j as f64 + 0.5) / per_axis as f64;
                spec.x_lb[i] + t * (spec.x_ub[i] - spec.x_lb[i])
            })
            .collect();
        let f = plant.deriv(&x, &vec![0.0; m]);
        let mut t = vec![f.iter().zip(&scale).map(|(v, s)| v * s).collect::<Vec<_>>()];
        for i in 0..m {
            let mut e = vec![0.0; m];
            e[i] = 1.0;
            let fu = plant.deriv(&x, &e);
            t.push((0..n).map(|r| (fu[r] - f[r]) * scale[r]).collect());
        }
        outside.push(x.iter().map(|v| v * v).sum::<f64>().sqrt() >= spec.r);
        xs.push(x.iter().zip(&scale).map(|(v, s)| v * s).collect());
        tangents.push(t);
    }
    PlantSamples {
        xs,
        tangents,
        outside,
        x_lo: spec.x_lb.iter().zip(&scale).map(|(v, s)| v * s).collect(),
        x_hi: spec.x_ub.iter().zip(&scale).map(|(v, s)| v * s).collect(),
        scale,
        r: spec.r,
        u_bar: spec.u_bar,
    }
}

#[test]
fn van_der_pol_weights_cover_more_than_brysons_and_solve_their_riccati_equation() {
    let spec = frontend::spec::builtin("vanderpol").unwrap();
    let samples = grid_samples(&spec, 150);
    let (a, b) = riccati::scaled_linearisation(
        &spec.plant.as_ref().unwrap().linearisation(),
        &spec.state_scale(),
    );
    let w = riccati::choose_weights(&a, &b, &samples).unwrap();
    // measured: about 40 % for Q = I, 79 % for Q = diag(1e-3, 1)
    assert!(
        w.fraction > 1.5 * w.bryson_fraction && w.bryson_fraction > 0.2,
        "{} vs {}",
        w.fraction,
        w.bryson_fraction
    );
    assert!(w.log10_q.iter().any(|l| *l < 0.0), "{:?}", w.log10_q);
    // P solves AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0 with the reported weights and
    // the LQR closed loop is stable
    let q = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        2,
        w.log10_q.iter().map(|l| 10f64.powf(*l)),
    ));
    let ub2 = spec.u_bar * spec.u_bar;
    let p = &w.p;
    let res = a.transpose() * p + p * &a - p * &b * b.transpose() * p * ub2 + &q;
    assert!(
        res.norm() < 1e-8 * (1.0 + p.norm()),
        "residual {}",
        res.norm()
    );
    let closed = &a - &b * b.transpose() * p * ub2;
    assert!(closed.complex_eigenvalues().iter().all(|l| l.re < 0.0));
    // the figures are recounted on a finer grid, by the test's own loop
    let fine = grid_samples(&spec, 300);
    for (p, want) in [
        (&w.p, w.fraction),
        (
            &riccati::bryson_care(&a, &b, spec.u_bar).unwrap(),
            w.bryson_fraction,
        ),
    ] {
        let got = recount(p, &fine);
        assert!((got - want).abs() < 0.02, "{got} vs {want}");
    }
    // the same samples give the same choice
    assert_eq!(riccati::choose_weights(&a, &b, &samples).unwrap(), w);
}

/// The sampled region of `x̃ᵀPx̃` counted directly: the least W over the
/// samples outside the ball where `∇W·f ≥ ū‖∇W·G‖`, capped by W's least value
/// on a fine sampling of ∂X.
fn recount(p: &DMatrix<f64>, s: &PlantSamples) -> f64 {
    let n = p.nrows();
    let w = |x: &[f64]| {
        let v = nalgebra::DVector::from_column_slice(x);
        (v.transpose() * p * &v)[(0, 0)]
    };
    let mut c = f64::INFINITY;
    // ∂X: 2n faces, 2000 points along each (2-D here)
    assert_eq!(n, 2);
    for i in 0..n {
        for bound in [s.x_lo[i], s.x_hi[i]] {
            for k in 0..=2000 {
                let t = s.x_lo[1 - i] + (s.x_hi[1 - i] - s.x_lo[1 - i]) * k as f64 / 2000.0;
                let mut x = [0.0; 2];
                x[i] = bound;
                x[1 - i] = t;
                c = c.min(w(&x));
            }
        }
    }
    for (k, x) in s.xs.iter().enumerate() {
        if !s.outside[k] {
            continue;
        }
        let g = p * nalgebra::DVector::from_column_slice(x) * 2.0;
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

/// Weights other than Bryson's are adopted only when they cover at least 10 %
/// more of the samples; otherwise the choice is exactly Bryson's P.
#[test]
fn weights_leave_brysons_only_for_a_clear_gain() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../examples/systems/motor_pendulum.toml"
    );
    for spec in [
        frontend::spec::builtin("pendulum").unwrap(),
        frontend::spec::SystemSpec::from_file(std::path::Path::new(path)).unwrap(),
    ] {
        let per_axis = if spec.states.len() == 2 { 150 } else { 28 };
        let samples = grid_samples(&spec, per_axis);
        let (a, b) = riccati::scaled_linearisation(
            &spec.plant.as_ref().unwrap().linearisation(),
            &spec.state_scale(),
        );
        let w = riccati::choose_weights(&a, &b, &samples).unwrap();
        let bryson = riccati::bryson_care(&a, &b, spec.u_bar).unwrap();
        if w.log10_q.iter().all(|l| *l == 0.0) {
            assert_eq!(w.p, bryson, "{}", spec.name);
            assert_eq!(w.fraction, w.bryson_fraction);
        } else {
            assert!(
                w.fraction >= 1.1 * w.bryson_fraction,
                "{}: {} vs {}",
                spec.name,
                w.fraction,
                w.bryson_fraction
            );
        }
    }
}
