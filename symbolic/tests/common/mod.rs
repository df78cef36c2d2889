//! Shared helpers for the symbolic tests: random expression DAGs (as a
//! proptest strategy), random networks (seeded), finite differences.
#![allow(dead_code)]

use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};
use symbolic::{Graph, Id};

/// One construction step of a random expression: op selector, two child
/// selectors (taken modulo the pool size) and a constant.
pub type Step = (u8, u16, u16, f64);

/// Number of variables in random expressions.
pub const NV: usize = 3;

/// Steps for a random expression DAG.
pub fn steps() -> impl Strategy<Value = Vec<Step>> {
    prop::collection::vec((0u8..16, any::<u16>(), any::<u16>(), -2.0f64..2.0), 1..14)
}

/// A point in `[-1.5, 1.5]^NV`.
pub fn point() -> impl Strategy<Value = Vec<f64>> {
    prop::collection::vec(-1.5f64..1.5, NV)
}

/// Build a random expression over variables `x0..x{NV-1}` from `steps`:
/// every op of the IR occurs, with singular points avoided by construction
/// (`/` and `sqrt` and negative powers see arguments ≥ 0.5, `abs` sees an
/// argument ≥ 0.5). Intermediate results are shared (the pool is a DAG).
/// Returns the graph and the root (the sum of the last two pool entries).
pub fn build(steps: &[Step]) -> (Graph, Id) {
    let names: Vec<String> = (0..NV).map(|i| format!("x{i}")).collect();
    let mut g = Graph::with_vars(&names);
    let mut pool: Vec<Id> = g.vars();
    for &(op, ia, ib, c) in steps {
        let a = pool[ia as usize % pool.len()];
        let b = pool[ib as usize % pool.len()];
        let k = g.constant(c);
        let r = match op {
            0 => g.add(a, b),
            1 => g.sub(a, b),
            2 => g.mul(a, b),
            3 => {
                // a / (1.5 + b^2)
                let b2 = g.mul(b, b);
                let s = g.constant(1.5);
                let d = g.add(s, b2);
                g.div(a, d)
            }
            4 => g.neg(a),
            5 => g.powi(a, 2),
            6 => g.powi(a, 3),
            7 => {
                // (1 + a^2)^-2
                let a2 = g.powi(a, 2);
                let one = g.constant(1.0);
                let s = g.add(one, a2);
                g.powi(s, -2)
            }
            8 => {
                // sqrt(0.5 + a^2)
                let a2 = g.mul(a, a);
                let h = g.constant(0.5);
                let s = g.add(h, a2);
                g.sqrt(s)
            }
            9 => {
                // |1.5 + tanh(a)|, argument in [0.5, 2.5]
                let t = g.tanh(a);
                let s = g.constant(1.5);
                let u = g.add(s, t);
                g.abs(u)
            }
            10 => g.tanh(a),
            11 => g.sin(a),
            12 => g.cos(a),
            13 => {
                // exp(a / 2) keeps values moderate
                let h = g.constant(0.5);
                let m = g.mul(h, a);
                g.exp(m)
            }
            14 => g.mul(k, a),
            _ => g.add(a, k),
        };
        pool.push(r);
    }
    let n = pool.len();
    let root = g.add(pool[n - 1], pool[n - 2]);
    (g, root)
}

/// Central five-point finite difference of `f` at `x` along `dir`:
/// `(f(-2h) - 8 f(-h) + 8 f(h) - f(2h)) / 12h`, error O(h⁴).
pub fn fd5(f: &dyn Fn(&[f64]) -> f64, x: &[f64], dir: &[f64], h: f64) -> f64 {
    let at = |t: f64| {
        let y: Vec<f64> = x.iter().zip(dir).map(|(a, d)| a + t * d).collect();
        f(&y)
    };
    (at(-2.0 * h) - 8.0 * at(-h) + 8.0 * at(h) - at(2.0 * h)) / (12.0 * h)
}

/// Mixed relative error `|a - b| / max(|a|, |b|, 1)`.
pub fn rel_err(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1.0)
}

/// A random MLP `sizes[0] → … → sizes[last]`, tanh hidden layers, linear
/// output; weights ~ U(-s, s) with `s = 1/sqrt(fan_in)`, biases ~ U(-0.5, 0.5)
/// (or zero).
pub fn random_mlp(rng: &mut ChaCha8Rng, sizes: &[usize], biases: bool, tanh_out: bool) -> Mlp {
    let mut layers = Vec::new();
    for w in sizes.windows(2) {
        let (fan_in, fan_out) = (w[0], w[1]);
        let s = 1.5 / (fan_in as f64).sqrt();
        let weight = (0..fan_out)
            .map(|_| (0..fan_in).map(|_| rng.random_range(-s..s)).collect())
            .collect();
        let bias = (0..fan_out)
            .map(|_| {
                if biases {
                    rng.random_range(-0.5..0.5)
                } else {
                    0.0
                }
            })
            .collect();
        let last = layers.len() + 2 == sizes.len();
        let activation = if last && !tanh_out {
            Activation::Linear
        } else {
            Activation::Tanh
        };
        layers.push(Dense {
            weight,
            bias,
            activation,
        });
    }
    Mlp { layers }
}

/// A seeded RNG.
pub fn rng(seed: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed)
}

/// An encoder n → N with `hidden` tanh layers of width `width`.
pub fn random_encoder(
    rng: &mut ChaCha8Rng,
    n: usize,
    nz: usize,
    width: usize,
    hidden: usize,
    biases: bool,
) -> Encoder {
    let mut sizes = vec![n];
    sizes.extend(std::iter::repeat_n(width, hidden));
    sizes.push(nz);
    Encoder {
        net: random_mlp(rng, &sizes, biases, true),
        input_scale: (0..n).map(|_| rng.random_range(0.5..2.0)).collect(),
    }
}

/// A quadratic CLF over N lifted variables, W from a tanh net with `hidden × width`.
pub fn random_quadratic_clf(rng: &mut ChaCha8Rng, nz: usize, width: usize, hidden: usize) -> Clf {
    let n_w = 2;
    let mut sizes = vec![nz];
    sizes.extend(std::iter::repeat_n(width, hidden));
    sizes.push(n_w * nz);
    Clf::Quadratic {
        origin: None,
        gamma: 0.1,
        n_w,
        net: random_mlp(rng, &sizes, true, false),
    }
}

/// An MLP CLF `N(z) − N(0)`.
pub fn random_mlp_clf(
    rng: &mut ChaCha8Rng,
    nz: usize,
    width: usize,
    hidden: usize,
    biases: bool,
) -> Clf {
    let mut sizes = vec![nz];
    sizes.extend(std::iter::repeat_n(width, hidden));
    sizes.push(1);
    Clf::Mlp {
        net: random_mlp(rng, &sizes, biases, false),
    }
}

/// A random lifted model (K_d near I, m input matrices).
pub fn random_lifted(rng: &mut ChaCha8Rng, nz: usize, m: usize, t: f64) -> LiftedModel {
    let mat = |rng: &mut ChaCha8Rng, diag: f64, s: f64| -> Vec<Vec<f64>> {
        (0..nz)
            .map(|i| {
                (0..nz)
                    .map(|j| rng.random_range(-s..s) + if i == j { diag } else { 0.0 })
                    .collect()
            })
            .collect()
    };
    LiftedModel {
        c: Vec::new(),
        k_d: mat(rng, 1.0, 0.01),
        b: (0..m).map(|_| mat(rng, 0.0, 0.01)).collect(),
        t,
    }
}
