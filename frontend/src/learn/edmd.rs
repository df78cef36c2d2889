//! EDMD for the bilinear lifted model (docs/method.md "EDMD").
//!
//! With `Ψ = [[1; u_k] ⊗ Φ(x_k)]_k` (N(m+1) × K) and `β = [Φ(x_{k+1})]_k`
//! (N × K), the ridge least-squares solution is
//! `[K_d B_1 … B_m] = β Ψᵀ (Ψ Ψᵀ + λ K I)⁻¹`. For the input-affine model
//! (`z⁺ = K_d z + Σ_i (B_i z + c_i) u_i`, see `LiftedModel`) Ψ gets m more
//! rows `u_k` and the solution is `[K_d B_1 … B_m c_1 … c_m]`. The ridge is scaled by the
//! number of pairs K, i.e. we solve the normal equations
//! `(Ψ Ψᵀ / K + λ I) Mᵀ = Ψ βᵀ / K`, so λ does not depend on the data size.
//! They are solved by a Cholesky factorisation (never an explicit inverse);
//! the numerical rank and the 2-norm condition number of `Ψ` come from an SVD
//! of `Ψᵀ/√K`, and a rank-deficient `Ψ` is reported in [`EdmdFit`].
//!
//! Gradient: for fixed Φ, `M*(Φ)` minimises `L_dyn(Φ, M)`, so by the envelope
//! theorem `d/dθ L_dyn(Φ_θ, M*(Φ_θ)) = ∂/∂θ L_dyn(Φ_θ, M)|_{M = M*}` (the term
//! through `dM*/dθ` vanishes because `∂L_dyn/∂M = 0` at the optimum; with a
//! ridge, the ridge term is part of that objective). The trainer therefore
//! treats K_d and B_i as constants in the gradient step. This is exact for the
//! full-data objective at the point where EDMD was solved; within an epoch the
//! weights move, so minibatch steps use slightly stale K_d, B_i.

use nalgebra::DMatrix;

/// The result of one EDMD solve.
#[derive(Clone, Debug, PartialEq)]
pub struct EdmdFit {
    /// K_d (N × N, rows).
    pub k_d: Vec<Vec<f64>>,
    /// B_i (m matrices, N × N).
    pub b: Vec<Vec<Vec<f64>>>,
    /// Input-affine columns c_i (m vectors of N), empty unless fitted with `affine`.
    pub c: Vec<Vec<f64>>,
    /// Numerical rank of Ψ (tolerance `max(K, p) · ε · σ_max`).
    pub rank: usize,
    /// Number of rows of Ψ, `p = N(m+1)` (`+ m` when affine; full rank means `rank == p`).
    pub rows: usize,
    /// 2-norm condition number `σ_max / σ_min` of Ψ (infinite if σ_min = 0).
    pub condition: f64,
    /// Mean squared residual `(1/K) Σ_k w_k ‖Φ(x_{k+1}) − K_d z_k − Σ_i u_{k,i} (B_i z_k + c_i)‖²`
    /// (`w_k = 1` without weights).
    pub residual: f64,
    /// Residual relative to `(1/K) Σ_k ‖Φ(x_{k+1})‖²`.
    pub relative_residual: f64,
}

impl EdmdFit {
    /// Whether Ψ has full row rank.
    pub fn full_rank(&self) -> bool {
        self.rank == self.rows
    }
}

/// Errors of EDMD.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EdmdError {
    /// No data pairs, or inconsistent sizes.
    #[error("EDMD: {0}")]
    Shape(String),
    /// The normal equations could not be factorised (λ = 0 and Ψ rank deficient).
    #[error("EDMD: normal equations are singular (rank {rank} of {rows}); use a ridge λ > 0")]
    Singular {
        /// Numerical rank.
        rank: usize,
        /// Rows of Ψ.
        rows: usize,
    },
}

/// Fit `[K_d B_1 … B_m]` (and `c_1 … c_m` when `affine`) from lifted pairs:
/// `z[k]`, inputs `u[k]`, `z_next[k]`. `weights` (one per pair, or empty for
/// all 1) turn it into weighted least squares: pair k's row of Ψᵀ and βᵀ is
/// multiplied by `√w_k`, and `residual` is the weighted mean.
pub fn fit(
    z: &[Vec<f64>],
    u: &[Vec<f64>],
    z_next: &[Vec<f64>],
    weights: &[f64],
    ridge: f64,
    affine: bool,
) -> Result<EdmdFit, EdmdError> {
    let k = z.len();
    if k == 0 || u.len() != k || z_next.len() != k {
        return Err(EdmdError::Shape(format!(
            "{} states, {} inputs, {} successors",
            k,
            u.len(),
            z_next.len()
        )));
    }
    let nz = z[0].len();
    if z.iter().chain(z_next).any(|r| r.len() != nz) {
        return Err(EdmdError::Shape("ragged rows".into()));
    }
    let flat = |rows: &[Vec<f64>]| -> Vec<f64> { rows.iter().flatten().copied().collect() };
    fit_rows(&flat(z), &flat(z_next), nz, u, weights, ridge, affine)
}

/// [`fit`] with the lifted states stored row after row: `z` and `z_next`
/// hold K rows of `nz` values each (the trainer's batched encoder output,
/// without one allocation per point).
pub fn fit_rows(
    z: &[f64],
    z_next: &[f64],
    nz: usize,
    u: &[Vec<f64>],
    weights: &[f64],
    ridge: f64,
    affine: bool,
) -> Result<EdmdFit, EdmdError> {
    let k = u.len();
    if k == 0 || nz == 0 || z.len() != k * nz || z_next.len() != k * nz {
        return Err(EdmdError::Shape(format!(
            "{} inputs, {} state values and {} successor values for N = {nz}",
            k,
            z.len(),
            z_next.len()
        )));
    }
    let m = u[0].len();
    let p = nz * (m + 1) + if affine { m } else { 0 };
    if u.iter().any(|r| r.len() != m) {
        return Err(EdmdError::Shape("ragged rows".into()));
    }
    if !weights.is_empty()
        && (weights.len() != k || weights.iter().any(|w| !(w.is_finite() && *w > 0.0)))
    {
        return Err(EdmdError::Shape(format!(
            "{} weights for {k} pairs (each must be finite and > 0)",
            weights.len()
        )));
    }
    let sk = 1.0 / (k as f64).sqrt();
    let row_scale = |r: usize| -> f64 { sk * weights.get(r).map_or(1.0, |w| w.sqrt()) };
    // Ψᵀ / √K (K × p) and βᵀ / √K (K × N)
    let psi_t = DMatrix::from_fn(k, p, |r, c| {
        if c >= nz * (m + 1) {
            return u[r][c - nz * (m + 1)] * row_scale(r);
        }
        let (blk, j) = (c / nz, c % nz);
        let w = if blk == 0 { 1.0 } else { u[r][blk - 1] };
        w * z[r * nz + j] * row_scale(r)
    });
    let beta_t = DMatrix::from_fn(k, nz, |r, c| z_next[r * nz + c] * row_scale(r));
    let sv = psi_t.clone().singular_values();
    let smax = sv.max();
    let smin = sv.min();
    let tol = (k.max(p) as f64) * f64::EPSILON * smax;
    let rank = sv.iter().filter(|s| **s > tol).count();
    let condition = if smin > 0.0 {
        smax / smin
    } else {
        f64::INFINITY
    };
    let mut gram = psi_t.transpose() * &psi_t;
    for i in 0..p {
        gram[(i, i)] += ridge;
    }
    let rhs = psi_t.transpose() * &beta_t;
    let chol = gram
        .cholesky()
        .ok_or(EdmdError::Singular { rank, rows: p })?;
    let mt = chol.solve(&rhs); // p × N, = Mᵀ
    let m_mat = mt.transpose(); // N × p
    let resid = &beta_t - &psi_t * &mt;
    let residual = resid.norm_squared();
    let denom = beta_t.norm_squared();
    let block = |b: usize| -> Vec<Vec<f64>> {
        (0..nz)
            .map(|i| (0..nz).map(|j| m_mat[(i, b * nz + j)]).collect())
            .collect()
    };
    Ok(EdmdFit {
        k_d: block(0),
        b: (1..=m).map(block).collect(),
        c: if affine {
            (0..m)
                .map(|i| (0..nz).map(|r| m_mat[(r, nz * (m + 1) + i)]).collect())
                .collect()
        } else {
            Vec::new()
        },
        rank,
        rows: p,
        condition,
        residual,
        relative_residual: if denom > 0.0 { residual / denom } else { 0.0 },
    })
}
