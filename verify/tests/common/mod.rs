//! Shared helpers for the verify tests: hand-built linear models and an
//! independent f64 reference for the CLF conditions (network evaluation by
//! `Mlp::eval`, gradients by central differences — no IR, no JVP).

#![allow(dead_code)]

use std::collections::BTreeMap;

use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};

/// Solve `AᵀP + PA = −Q` by the Kronecker form and Gaussian elimination with partial pivoting.
pub fn lyapunov(a: &[Vec<f64>], q: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let n = a.len();
    let nn = n * n;
    // unknown p[i][j] at index i*n+j; equation (i,j): Σ_k a[k][i] p[k][j] + p[i][k] a[k][j] = -q[i][j]
    let mut m = vec![vec![0.0; nn + 1]; nn];
    for i in 0..n {
        for j in 0..n {
            let row = i * n + j;
            for k in 0..n {
                m[row][k * n + j] += a[k][i];
                m[row][i * n + k] += a[k][j];
            }
            m[row][nn] = -q[i][j];
        }
    }
    for col in 0..nn {
        let piv = (col..nn)
            .max_by(|&x, &y| m[x][col].abs().total_cmp(&m[y][col].abs()))
            .unwrap();
        m.swap(col, piv);
        let pivot_row = m[col].clone();
        let d = pivot_row[col];
        assert!(d.abs() > 1e-12, "singular Lyapunov system");
        for (r, row) in m.iter_mut().enumerate() {
            if r != col {
                let f = row[col] / d;
                for (v, p) in row.iter_mut().zip(&pivot_row).skip(col) {
                    *v -= f * p;
                }
            }
        }
    }
    (0..n)
        .map(|i| {
            (0..n)
                .map(|j| m[i * n + j][nn] / m[i * n + j][i * n + j])
                .collect()
        })
        .collect()
}

/// Upper Cholesky-like factor of a symmetric positive definite 2×2 matrix: `M = RᵀR`.
pub fn chol2(m: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let r11 = m[0][0].sqrt();
    let r12 = m[0][1] / r11;
    let r22 = (m[1][1] - r12 * r12).sqrt();
    vec![vec![r11, r12], vec![0.0, r22]]
}

fn linear_layer(weight: Vec<Vec<f64>>, bias: Vec<f64>) -> Mlp {
    Mlp {
        layers: vec![Dense {
            weight,
            bias,
            activation: Activation::Linear,
        }],
    }
}

/// Identity matrix.
pub fn eye(n: usize) -> Vec<Vec<f64>> {
    (0..n)
        .map(|i| (0..n).map(|j| if i == j { 1.0 } else { 0.0 }).collect())
        .collect()
}

/// A 2-D model: identity encoder, lifted model `K_d = I + T·A`, `B_1 = T·Q1`,
/// quadratic CLF with constant `W = L` so `V = zᵀ(γI + LᵀL)z = zᵀPz`.
pub fn linear_model(a: &[Vec<f64>], p: &[Vec<f64>], q1: &[Vec<f64>], u_bar: f64, r: f64) -> Model {
    let t = 0.01;
    // γ = λ_min(P)/2, P − γI = LᵀL
    let tr = p[0][0] + p[1][1];
    let det = p[0][0] * p[1][1] - p[0][1] * p[1][0];
    let lmin = tr / 2.0 - ((tr / 2.0).powi(2) - det).max(0.0).sqrt();
    assert!(lmin > 0.0, "P must be positive definite");
    let gamma = lmin / 2.0;
    let shifted = vec![
        vec![p[0][0] - gamma, p[0][1]],
        vec![p[1][0], p[1][1] - gamma],
    ];
    let l = chol2(&shifted);
    let clf_net = linear_layer(vec![vec![0.0; 2]; 4], l.iter().flatten().copied().collect());
    let k_d: Vec<Vec<f64>> = (0..2)
        .map(|i| {
            (0..2)
                .map(|j| if i == j { 1.0 } else { 0.0 } + t * a[i][j])
                .collect()
        })
        .collect();
    let b1: Vec<Vec<f64>> = q1
        .iter()
        .map(|row| row.iter().map(|v| t * v).collect())
        .collect();
    Model {
        system: SystemSummary {
            name: "linear".into(),
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["u".into()],
            t,
            x_lb: vec![-1.0, -1.0],
            x_ub: vec![1.0, 1.0],
            u_bar,
            r,
            spec_toml: String::new(),
        },
        encoder: Encoder {
            net: linear_layer(eye(2), vec![0.0; 2]),
            input_scale: vec![1.0, 1.0],
        },
        decoder: linear_layer(eye(2), vec![0.0; 2]),
        clf: Clf::Quadratic {
            origin: None,
            gamma,
            n_w: 2,
            net: clf_net,
        },
        lifted: LiftedModel {
            c: Vec::new(),
            k_d,
            b: vec![b1],
            t,
        },
        seed: 0,
        metrics: BTreeMap::new(),
        history: Vec::new(),
    }
}

/// Independent f64 reference: `(V(Φ(x)), a − ū‖b‖₂)` with `∇V` by central
/// differences and `b_i = ∇V·(Q_i z + q_i)`.
pub fn reference(m: &Model, x: &[f64]) -> (f64, f64) {
    let z = m.encoder.eval(x);
    let v = m.clf.eval(&z);
    let nz = z.len();
    let mut grad = vec![0.0; nz];
    for i in 0..nz {
        let h = 1e-5 * (1.0 + z[i].abs());
        let mut zp = z.clone();
        let mut zm = z.clone();
        zp[i] += h;
        zm[i] -= h;
        grad[i] = (m.clf.eval(&zp) - m.clf.eval(&zm)) / (2.0 * h);
    }
    let dot = |mat: &[Vec<f64>]| -> f64 {
        mat.iter()
            .zip(&grad)
            .map(|(row, g)| g * row.iter().zip(&z).map(|(a, b)| a * b).sum::<f64>())
            .sum()
    };
    let a = dot(&m.lifted.a_matrix());
    // b_i = ∇V·(Q_i z + q_i), q_i = c_i/T (zero without input-affine columns)
    let offsets = m.lifted.q_offsets();
    let s: f64 = m
        .lifted
        .q_matrices()
        .iter()
        .zip(&offsets)
        .map(|(q, q0)| {
            let b = dot(q) + grad.iter().zip(q0).map(|(g, o)| g * o).sum::<f64>();
            b * b
        })
        .sum();
    (v, a - m.system.u_bar * s.sqrt())
}

/// True if x ∈ R (X minus the open r-ball), in plain f64.
pub fn in_region(m: &Model, x: &[f64]) -> bool {
    let nn: f64 = x.iter().map(|v| v * v).sum();
    nn >= m.system.r * m.system.r
        && x.iter()
            .zip(m.system.x_lb.iter().zip(&m.system.x_ub))
            .all(|(v, (l, h))| l <= v && v <= h)
}
