//! Fixtures for koopcert's tests and benchmarks: models with pseudo-random
//! weights and the paper's network sizes ([`synthetic_model`],
//! [`benchmark_sized_specs`]). Dev-only: crates use it through
//! `[dev-dependencies]`, so no shipped library carries test fixtures.

use symbolic::model::Model;

/// Sizes of a [`synthetic_model`].
#[derive(Clone, Debug, PartialEq)]
pub struct SyntheticSpec {
    /// System name.
    pub name: String,
    /// n.
    pub n_state: usize,
    /// m.
    pub n_input: usize,
    /// N.
    pub n_lifted: usize,
    /// Hidden widths of the encoder and of the CLF network.
    pub hidden: Vec<usize>,
    /// Rows n_w of W(z) (quadratic CLF).
    pub clf_rows: usize,
    /// State box half-width (X = [−w, w]^n).
    pub half_width: f64,
    /// Sample time T.
    pub t: f64,
    /// Seed of the weights.
    pub seed: u64,
    /// Give the lifted model input-affine columns `c_i` (drawn after all
    /// other weights, so the rest of the model does not change).
    pub input_affine: bool,
}

/// A model with pseudo-random weights (SplitMix64 from `seed`) and the
/// shapes of `spec`: for tests, benchmarks and demos of the writers. It is
/// not trained and claims nothing; `K_d` is a contraction near the identity
/// and the `B_i` are small, so the closed loop is well defined.
pub fn synthetic_model(spec: &SyntheticSpec) -> Model {
    use symbolic::model::SystemSummary;
    use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};
    let mut state = spec.seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let mlp = |sizes: &[usize], last: Activation, next: &mut dyn FnMut() -> f64| -> Mlp {
        let layers = sizes
            .windows(2)
            .enumerate()
            .map(|(k, w)| {
                let scale = 1.0 / (w[0] as f64).sqrt();
                Dense {
                    weight: (0..w[1])
                        .map(|_| (0..w[0]).map(|_| scale * next()).collect())
                        .collect(),
                    bias: (0..w[1]).map(|_| 0.3 * next()).collect(),
                    activation: if k + 2 == sizes.len() {
                        last
                    } else {
                        Activation::Tanh
                    },
                }
            })
            .collect();
        Mlp { layers }
    };
    let (n, m, nz) = (spec.n_state, spec.n_input, spec.n_lifted);
    let mut enc_sizes = vec![n];
    enc_sizes.extend(&spec.hidden);
    enc_sizes.push(nz);
    let encoder = Encoder {
        net: mlp(&enc_sizes, Activation::Linear, &mut next),
        input_scale: vec![1.0 / spec.half_width; n],
    };
    let decoder = mlp(&[nz, 16, n], Activation::Linear, &mut next);
    let mut clf_sizes = vec![nz];
    clf_sizes.extend(&spec.hidden);
    clf_sizes.push(spec.clf_rows * nz);
    let clf = Clf::Quadratic {
        origin: None,
        gamma: 0.1,
        n_w: spec.clf_rows,
        net: mlp(&clf_sizes, Activation::Linear, &mut next),
    };
    let k_d = (0..nz)
        .map(|i| {
            (0..nz)
                .map(|j| if i == j { 1.0 - 0.5 * spec.t } else { 0.0 } + 0.2 * spec.t * next())
                .collect()
        })
        .collect();
    let b = (0..m)
        .map(|_| {
            (0..nz)
                .map(|_| (0..nz).map(|_| spec.t * next()).collect())
                .collect()
        })
        .collect();
    let c = if spec.input_affine {
        (0..m)
            .map(|_| (0..nz).map(|_| spec.t * next()).collect())
            .collect()
    } else {
        Vec::new()
    };
    Model {
        system: SystemSummary {
            name: spec.name.clone(),
            states: (1..=n).map(|i| format!("x{i}")).collect(),
            inputs: (1..=m).map(|i| format!("u{i}")).collect(),
            t: spec.t,
            x_lb: vec![-spec.half_width; n],
            x_ub: vec![spec.half_width; n],
            u_bar: 1.0,
            r: 0.1,
            spec_toml: String::new(),
        },
        encoder,
        decoder,
        clf,
        lifted: LiftedModel {
            k_d,
            b,
            c,
            t: spec.t,
        },
        seed: spec.seed,
        metrics: Default::default(),
        history: Vec::new(),
    }
}

/// [`SyntheticSpec`]s with the paper's network sizes: pendulum and Van der
/// Pol (n = 2, 1×6 networks), cart-pole and HCW (n = 4, 2×32 networks).
/// `lifted` is N (the paper leaves it to the user; 6 and 8 here).
pub fn benchmark_sized_specs() -> Vec<SyntheticSpec> {
    let s = |name: &str, n, m, nz, hidden: Vec<usize>, w, t| SyntheticSpec {
        name: name.into(),
        n_state: n,
        n_input: m,
        n_lifted: nz,
        hidden,
        clf_rows: 2,
        half_width: w,
        t,
        seed: 7,
        input_affine: false,
    };
    vec![
        s("pendulum", 2, 1, 6, vec![6], 1.0, 0.005),
        s("vanderpol", 2, 1, 6, vec![6], 10.0, 0.01),
        s("cartpole", 4, 1, 8, vec![32, 32], 1.0, 0.005),
        s("hcw", 4, 2, 8, vec![32, 32], 10.0, 0.005),
    ]
}
