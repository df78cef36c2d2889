//! The Riccati origin term of the quadratic CLF (spec `network.clf_origin =
//! "riccati"`).
//!
//! The plant's linearisation `ẋ̃ = Ã x̃ + B̃ u` in scaled states gives the
//! stabilising solution `P` of the continuous-time algebraic Riccati equation
//! `ÃᵀP + PÃ − P B̃ R⁻¹ B̃ᵀ P + Q = 0` with Bryson's weights (`Q = I` on the
//! scaled box, `R = I/ū²`). Then `x̃ᵀ P x̃` is a CLF of the linearisation: where
//! `B̃ᵀ P x̃ = 0`, `d/dt x̃ᵀPx̃ = −x̃ᵀQx̃ < 0`. [`origin_term`] carries P through
//! the encoder's Jacobian `J = Φ′(0)` so that `V(Φ(x)) = x̃ᵀ P x̃ + O(‖x‖³)`.

use nalgebra::DMatrix;
use symbolic::nn::OriginQuadratic;

/// Why no origin term could be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RiccatiError {
    /// The Riccati equation has no stabilising solution (the linearisation is
    /// not stabilisable, or has modes on the imaginary axis that Q cannot see).
    #[error(
        "the Riccati equation of the plant's linearisation at 0 has no stabilising solution: {0}"
    )]
    NoSolution(String),
    /// `Φ′(0)` does not have full column rank, so the lifted state does not see
    /// every direction of x near the origin.
    #[error("the encoder's Jacobian Φ′(0) has rank < n (singular values {0:?})")]
    RankDeficient(Vec<f64>),
}

fn sign_scale(z: &DMatrix<f64>) -> Option<f64> {
    // |det Z|^(−1/k) from the LU diagonal, in logs (no overflow)
    let lu = z.clone().lu();
    let u = lu.u();
    let k = z.nrows() as f64;
    let mut log_det = 0.0;
    for i in 0..z.nrows() {
        let d = u[(i, i)].abs();
        if d == 0.0 || !d.is_finite() {
            return None;
        }
        log_det += d.ln();
    }
    Some((-log_det / k).exp())
}

/// The stabilising solution of `AᵀP + PA − P B R⁻¹ Bᵀ P + Q = 0`, by the
/// matrix sign function of the Hamiltonian `[[A, −BR⁻¹Bᵀ], [−Q, −Aᵀ]]`
/// (determinant-scaled Newton iteration), then checked: the residual must be
/// small and `A − BR⁻¹BᵀP` Hurwitz.
pub fn care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DMatrix<f64>, RiccatiError> {
    let n = a.nrows();
    let fail = |why: &str| RiccatiError::NoSolution(why.to_string());
    let r_inv = r
        .clone()
        .try_inverse()
        .ok_or_else(|| fail("R is singular"))?;
    let g = b * &r_inv * b.transpose();
    let mut h = DMatrix::zeros(2 * n, 2 * n);
    h.view_mut((0, 0), (n, n)).copy_from(a);
    h.view_mut((0, n), (n, n)).copy_from(&(-&g));
    h.view_mut((n, 0), (n, n)).copy_from(&(-q));
    h.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));
    let mut z = h;
    let mut converged = false;
    for _ in 0..200 {
        let c = sign_scale(&z).ok_or_else(|| fail("the Hamiltonian is singular"))?;
        let zi = z
            .clone()
            .try_inverse()
            .ok_or_else(|| fail("the Hamiltonian has an eigenvalue on the imaginary axis"))?;
        let next = (&z * c + zi / c) * 0.5;
        let step = (&next - &z).norm() / next.norm().max(1.0);
        z = next;
        if !step.is_finite() {
            return Err(fail("the sign iteration diverged"));
        }
        if step < 1e-13 {
            converged = true;
            break;
        }
    }
    if !converged {
        return Err(fail(
            "the sign iteration did not converge (eigenvalues near the imaginary axis)",
        ));
    }
    // the stable subspace is range [I; P]: (sign(H) + I)[I; P] = 0
    let eye = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n))
        .copy_from(&z.view((0, n), (n, n)));
    lhs.view_mut((n, 0), (n, n))
        .copy_from(&(z.view((n, n), (n, n)) + &eye));
    let mut rhs = DMatrix::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n))
        .copy_from(&(-(z.view((0, 0), (n, n)) + &eye)));
    rhs.view_mut((n, 0), (n, n))
        .copy_from(&(-z.view((n, 0), (n, n))));
    let p = lhs.svd(true, true).solve(&rhs, 1e-12).map_err(fail)?;
    let p = (&p + p.transpose()) * 0.5;
    let residual = a.transpose() * &p + &p * a - &p * &g * &p + q;
    let scale = (a.transpose() * &p).norm() + q.norm() + (&p * &g * &p).norm();
    let res = residual.norm();
    if !(res.is_finite() && res <= 1e-8 * scale.max(1.0)) {
        return Err(fail(&format!(
            "residual {:.2e} (the linearisation is not stabilisable)",
            residual.norm()
        )));
    }
    let closed = a - &g * &p;
    let worst = closed
        .complex_eigenvalues()
        .iter()
        .map(|l| l.re)
        .fold(f64::NEG_INFINITY, f64::max);
    if !(worst.is_finite() && worst < 0.0) {
        return Err(fail(&format!(
            "A − BR⁻¹BᵀP has an eigenvalue with real part {worst:.3e} ≥ 0 (not stabilisable)"
        )));
    }
    Ok(p)
}

/// The linearisation in the scaled states `x̃ = S x`, `S = diag(scale)`:
/// `Ã = S A S⁻¹`, `B̃ = S B`.
pub fn scaled_linearisation(
    lin: &symbolic::plant::Linearisation,
    scale: &[f64],
) -> (DMatrix<f64>, DMatrix<f64>) {
    let n = scale.len();
    let m = lin.b.first().map_or(0, Vec::len);
    let a = DMatrix::from_fn(n, n, |r, c| lin.a[r][c]);
    let b = DMatrix::from_fn(n, m, |r, c| lin.b[r][c]);
    let s = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(scale.to_vec()));
    let s_inv = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        n,
        scale.iter().map(|v| 1.0 / v),
    ));
    (&s * a * &s_inv, &s * b)
}

/// The Riccati solution of a scaled linearisation with Bryson's weights
/// `Q = I`, `R = I/ū²`.
pub fn bryson_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    u_bar: f64,
) -> Result<DMatrix<f64>, RiccatiError> {
    weighted_care(a, b, &vec![0.0; a.nrows()], u_bar)
}

/// The Riccati solution of a scaled linearisation with `Q = diag(10^log10_q)`
/// and `R = I/ū²` (all zeros: Bryson's weights).
pub fn weighted_care(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    log10_q: &[f64],
    u_bar: f64,
) -> Result<DMatrix<f64>, RiccatiError> {
    let m = b.ncols();
    let q = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        log10_q.len(),
        log10_q.iter().map(|l| 10f64.powf(*l)),
    ));
    let r = DMatrix::identity(m, m) / (u_bar * u_bar);
    care(a, b, &q, &r)
}

/// The plant seen at states sampled uniformly in X, for [`choose_weights`].
#[derive(Clone, Debug)]
pub struct PlantSamples {
    /// Scaled states `x̃ = s ⊙ x`.
    pub xs: Vec<Vec<f64>>,
    /// The plant's scaled tangents at each state: `[s ⊙ f(x), s ⊙ g_1(x), …]`.
    pub tangents: Vec<Vec<Vec<f64>>>,
    /// Whether `‖x‖ ≥ r` (outside the excluded ball).
    pub outside: Vec<bool>,
    /// X in scaled coordinates.
    pub x_lo: Vec<f64>,
    /// X in scaled coordinates.
    pub x_hi: Vec<f64>,
    /// The state scale `s`.
    pub scale: Vec<f64>,
    /// Radius of the excluded ball (unscaled).
    pub r: f64,
    /// The certified input bound ū.
    pub u_bar: f64,
}

/// The fraction of the samples (so of X) inside the region the quadratic
/// `W = x̃ᵀPx̃` would certify on the plant if the samples were all of X: the
/// largest level `c` with `W > c` on ∂X (`c_edge = min_i b_i² / (P⁻¹)_ii`
/// over X's faces `x̃_i = b_i`) and no sample outside the ball with
/// `∇W·f ≥ ū‖∇W·G‖₂` (no admissible input decreases W there) at `W ≤ c`.
/// 0 when that level does not exceed W's maximum on the ball. A sampled
/// estimate that chooses weights, never a claim.
pub fn quadratic_region_fraction(p: &DMatrix<f64>, s: &PlantSamples) -> f64 {
    let n = p.nrows();
    let Some(p_inv) = p.clone().cholesky().map(|c| c.inverse()) else {
        return 0.0;
    };
    let mut c = f64::INFINITY;
    for i in 0..n {
        let b2 = (s.x_lo[i] * s.x_lo[i]).min(s.x_hi[i] * s.x_hi[i]);
        c = c.min(b2 / p_inv[(i, i)]);
    }
    let sd = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(s.scale.clone()));
    let w_x = &sd * p * &sd;
    let lam_max = w_x
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .copied()
        .fold(0.0, f64::max);
    let c_r = s.r * s.r * lam_max;
    let mut w = Vec::with_capacity(s.xs.len());
    let mut grad = vec![0.0; n];
    for (k, x) in s.xs.iter().enumerate() {
        for (i, g) in grad.iter_mut().enumerate() {
            *g = 2.0 * (0..n).map(|j| p[(i, j)] * x[j]).sum::<f64>();
        }
        let wk = 0.5 * grad.iter().zip(x).map(|(g, x)| g * x).sum::<f64>();
        w.push(wk);
        if !s.outside[k] || wk > c {
            continue;
        }
        let dot = |t: &[f64]| grad.iter().zip(t).map(|(g, t)| g * t).sum::<f64>();
        let tangents = &s.tangents[k];
        let alpha = dot(&tangents[0]);
        let beta = tangents[1..]
            .iter()
            .map(|t| dot(t).powi(2))
            .sum::<f64>()
            .sqrt();
        // NaN counts as no decrease
        let decreases = alpha < s.u_bar * beta;
        if !decreases {
            c = wk;
        }
    }
    let above_ball = c > c_r;
    if !above_ball || s.xs.is_empty() {
        return 0.0;
    }
    w.iter().filter(|&&v| v <= c).count() as f64 / s.xs.len() as f64
}

/// The Riccati weights the origin term uses, and how they were chosen.
#[derive(Clone, Debug, PartialEq)]
pub struct WeightChoice {
    /// `log10` of Q's diagonal (all 0: Bryson's `Q = I`); `R = I/ū²` always.
    pub log10_q: Vec<f64>,
    /// The Riccati solution for these weights.
    pub p: DMatrix<f64>,
    /// [`quadratic_region_fraction`] of `p`.
    pub fraction: f64,
    /// The same for Bryson's `Q = I`.
    pub bryson_fraction: f64,
    /// How many sampled states the fractions count (0: not sampled).
    pub samples: usize,
}

/// The Riccati solution for `Q = diag(10^lq)` and its sampled figure
/// ([`quadratic_region_fraction`]).
fn solve_weights(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    samples: &PlantSamples,
    lq: &[f64],
) -> Result<(DMatrix<f64>, f64), RiccatiError> {
    let p = weighted_care(a, b, lq, samples.u_bar)?;
    let f = quadratic_region_fraction(&p, samples);
    Ok((p, f))
}

/// The move rule of both weight searches: a figure `f` gains on `over` when
/// it is 1 % and one sample (`step`) more (false when either is NaN).
fn gains(f: f64, over: f64, step: f64) -> bool {
    f > over * 1.01 && f > over + step
}

/// Bryson's `Q = I` with its figure, where both weight searches start.
fn bryson_choice(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    samples: &PlantSamples,
) -> Result<WeightChoice, RiccatiError> {
    let bryson = vec![0.0; a.nrows()];
    let (p, f) = solve_weights(a, b, samples, &bryson)?;
    Ok(WeightChoice {
        log10_q: bryson,
        p,
        fraction: f,
        bryson_fraction: f,
        samples: samples.xs.len(),
    })
}

/// Q's diagonal entries tried, as powers of ten: `1, 10^-0.5, …, 10^-6`.
const LOG10_Q_GRID: [f64; 13] = [
    0.0, -0.5, -1.0, -1.5, -2.0, -2.5, -3.0, -3.5, -4.0, -4.5, -5.0, -5.5, -6.0,
];

/// Choose `Q = diag(q)` for the Riccati origin term: start from Bryson's
/// `Q = I` and move to weights whose quadratic covers more of the sampled
/// plant ([`quadratic_region_fraction`]; a move must gain 1 % of its
/// figure and one sample): first one q for every state, then one state at a
/// time, over `LOG10_Q_GRID`, until a sweep gains nothing (at most 3).
/// The weights found are kept only if they cover at least 10 % more than
/// Bryson's (and one sample); otherwise the result is Bryson's.
/// Why: Bryson's unit cost everywhere ignores the input bound, so its
/// quadratic asks for more than ū away from the origin (Van der Pol:
/// about 40 % of X sampled for Q = I against 78 % for q = (10⁻², 10⁻²)). Smaller
/// weights give lower-gain laws. The result is deterministic in the samples.
pub fn choose_weights(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    samples: &PlantSamples,
) -> Result<WeightChoice, RiccatiError> {
    let n = a.nrows();
    let solve = |lq: &[f64]| solve_weights(a, b, samples, lq);
    let bryson_choice = bryson_choice(a, b, samples)?;
    let mut best = bryson_choice.clone();
    let step = 1.0 / samples.xs.len().max(1) as f64;
    let try_move = |best: &mut WeightChoice, lq: Vec<f64>| -> bool {
        match solve(&lq) {
            Ok((p, f)) if gains(f, best.fraction, step) => {
                *best = WeightChoice {
                    log10_q: lq,
                    p,
                    fraction: f,
                    bryson_fraction: best.bryson_fraction,
                    samples: best.samples,
                };
                true
            }
            _ => false,
        }
    };
    for &v in &LOG10_Q_GRID[1..] {
        try_move(&mut best, vec![v; n]);
    }
    for _ in 0..3 {
        let mut moved = false;
        for i in 0..n {
            for &v in &LOG10_Q_GRID {
                if v != best.log10_q[i] {
                    let mut lq = best.log10_q.clone();
                    lq[i] = v;
                    moved |= try_move(&mut best, lq);
                }
            }
        }
        if !moved {
            break;
        }
    }
    // the figure is a sampled estimate for the quadratic, not for the trained
    // W: leave Bryson's weights only for a clear gain (motor_pendulum: 7.43 %
    // against 7.13 % estimated, then 5.19 % certified against 5.73 %)
    if best.fraction < ADOPT_GAIN * best.bryson_fraction + step {
        return Ok(bryson_choice);
    }
    Ok(best)
}

/// How much more of the samples other weights must cover than Bryson's to be
/// adopted (a factor).
const ADOPT_GAIN: f64 = 1.1;

/// Exponents above Bryson's that [`raised_weights`] tries, with one weight for
/// every state and in pair moves.
const LOG10_Q_RAISED: [f64; 6] = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0];

/// The exponent shifts of [`raised_weights`]' pair moves (two states'
/// weights scaled by the same factor).
const PAIR_SHIFTS: [f64; 12] = [
    -0.5, 0.5, -1.0, 1.0, -1.5, 1.5, -2.0, 2.0, -2.5, 2.5, -3.0, 3.0,
];

/// The largest ratio of two states' weights [`raised_weights`] tries, as a
/// power of ten. The figure counts W's region, not how fast W falls in it:
/// weights 10⁵–10⁶ apart gave laws under which most sampled starts crawl
/// (session 25: arm_coulomb 115 of 918 starts in Ω_c arrived in 20 s against
/// 949 of 949).
const MAX_LOG10_Q_SPREAD: f64 = 3.0;

/// Weights for a second quadratic CLF candidate, searched more widely than
/// [`choose_weights`]: from Bryson's `Q = I`, one weight for every state over
/// `10^-6 … 10^3`, then in each sweep (at most 3) one state's weight lowered
/// and two states' weights moved by the same factor (`PAIR_SHIFTS`: states
/// on separate axes, such as a spacecraft's two speeds, gain only together,
/// since the region is bounded by the worse axis), never more than
/// `MAX_LOG10_Q_SPREAD` decades apart, each move kept on a gain of 1 % of
/// the figure and one sample. `None` unless the result also gains so on
/// `chosen` (the trainer's weights, on the same samples): its quadratic is
/// then predicted to certify more than the one the run already tries. A
/// gain, not `ADOPT_GAIN`: heater's 42.91 % against 40.54 % sampled
/// (1.06×) certified 42.03 % against the run's 36.00 % (session 26).
///
/// Why not the trainer's choice itself: weights above Bryson's help some
/// plants' quadratics (hcw: 1.62 → 4.67 % of X sampled) but, trained as the
/// origin term, cost others their trained region (weir_tanks 81 → 70 %
/// certified, session 25), so they are only ever a candidate the closed-loop
/// certificate decides on.
pub fn raised_weights(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    samples: &PlantSamples,
    chosen: &WeightChoice,
) -> Result<Option<WeightChoice>, RiccatiError> {
    let n = a.nrows();
    let solve = |lq: &[f64]| solve_weights(a, b, samples, lq);
    let mut best = bryson_choice(a, b, samples)?;
    let step = 1.0 / samples.xs.len().max(1) as f64;
    let spread = |lq: &[f64]| {
        let hi = lq.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lo = lq.iter().copied().fold(f64::INFINITY, f64::min);
        hi - lo
    };
    let (lo, hi) = (LOG10_Q_GRID[LOG10_Q_GRID.len() - 1], LOG10_Q_RAISED[5]);
    let try_move = |best: &mut WeightChoice, lq: Vec<f64>| -> bool {
        if spread(&lq) > MAX_LOG10_Q_SPREAD || lq.iter().any(|l| !(lo..=hi).contains(l)) {
            return false;
        }
        match solve(&lq) {
            Ok((p, f)) if gains(f, best.fraction, step) => {
                *best = WeightChoice {
                    log10_q: lq,
                    p,
                    fraction: f,
                    ..best.clone()
                };
                true
            }
            _ => false,
        }
    };
    for &v in LOG10_Q_GRID[1..].iter().chain(&LOG10_Q_RAISED) {
        try_move(&mut best, vec![v; n]);
    }
    for _ in 0..3 {
        let mut moved = false;
        for i in 0..n {
            // one state alone only lowered: raised alone, one weight skews W
            for &v in &LOG10_Q_GRID {
                if v < best.log10_q[i] {
                    let mut lq = best.log10_q.clone();
                    lq[i] = v;
                    moved |= try_move(&mut best, lq);
                }
            }
        }
        for i in 0..n {
            for j in i + 1..n {
                for &d in &PAIR_SHIFTS {
                    let mut lq = best.log10_q.clone();
                    lq[i] += d;
                    lq[j] += d;
                    moved |= try_move(&mut best, lq);
                }
            }
        }
        if !moved {
            break;
        }
    }
    // NaN (weights not sampled) never passes
    let better = gains(best.fraction, chosen.fraction, step);
    Ok((better && best.log10_q != chosen.log10_q).then_some(best))
}

/// The origin term `M` with `γI + MᵀM = P_z`, where
/// `P_z = J⁺ᵀ P J⁺ + μ (I − J J⁺)` carries the state-space form `P` (n × n)
/// to the lifted space through `J = Φ′(0)` (N × n): `Jᵀ P_z J = P`, and the
/// directions the linear part of Φ does not reach get the weight
/// `μ = λ_min(P)/σ_max(J)²`, a lower bound of P_z's eigenvalues on range J.
/// If `μ ≤ 2γ`, P_z is scaled up so that `P_z − γI ⪰ (μ/2) I` stays positive
/// (a positive multiple of a CLF is a CLF).
pub fn origin_term(
    j: &DMatrix<f64>,
    p: &DMatrix<f64>,
    gamma: f64,
) -> Result<OriginQuadratic, RiccatiError> {
    let nz = j.nrows();
    let svd = j.clone().svd(true, true);
    let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    let s_max = sv.iter().copied().fold(0.0, f64::max);
    let s_min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    if !(s_min.is_finite() && s_min > 1e-9 * s_max) || sv.len() < j.ncols() {
        return Err(RiccatiError::RankDeficient(sv));
    }
    let j_pinv = svd
        .pseudo_inverse(1e-12 * s_max)
        .map_err(|_| RiccatiError::RankDeficient(sv.clone()))?;
    let lam_min = p
        .clone()
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min);
    if !(lam_min.is_finite() && lam_min > 0.0) {
        return Err(RiccatiError::NoSolution(format!(
            "P is not positive definite (λ_min = {lam_min:.3e})"
        )));
    }
    let mu = lam_min / (s_max * s_max);
    let projector = j * &j_pinv;
    let eye = DMatrix::<f64>::identity(nz, nz);
    let mut p_z = j_pinv.transpose() * p * &j_pinv + (&eye - &projector) * mu;
    p_z = (&p_z + p_z.transpose()) * 0.5;
    if mu <= 2.0 * gamma {
        p_z *= 2.0 * gamma / mu;
    }
    let shifted = &p_z - &eye * gamma;
    let chol = shifted
        .cholesky()
        .ok_or_else(|| RiccatiError::NoSolution("P_z − γI is not positive definite".to_string()))?;
    let m = chol.l().transpose();
    Ok(OriginQuadratic {
        m: (0..nz)
            .map(|r| (0..nz).map(|c| m[(r, c)]).collect())
            .collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn double_integrator_matches_the_closed_form() {
        // ẍ = u, Q = I, R = 1: P = [[√3, 1], [1, √3]]
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let p = care(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1)).unwrap();
        let s3 = 3f64.sqrt();
        let want = DMatrix::from_row_slice(2, 2, &[s3, 1.0, 1.0, s3]);
        assert!((&p - &want).norm() < 1e-10, "{p}");
    }

    #[test]
    fn scalar_unstable_plant_matches_the_closed_form() {
        // ẋ = a x + b u, q = 1, r = 1: p = (a + sqrt(a² + b²)) / b²
        let (a0, b0) = (2.0, 0.5);
        let p = care(
            &DMatrix::from_element(1, 1, a0),
            &DMatrix::from_element(1, 1, b0),
            &DMatrix::identity(1, 1),
            &DMatrix::identity(1, 1),
        )
        .unwrap();
        let want = (a0 + (a0 * a0 + b0 * b0).sqrt()) / (b0 * b0);
        assert!((p[(0, 0)] - want).abs() < 1e-10 * want);
    }

    #[test]
    fn an_uncontrollable_unstable_mode_is_refused() {
        // ẋ1 = x1 (no input), ẋ2 = u
        let a = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let e = care(&a, &b, &DMatrix::identity(2, 2), &DMatrix::identity(1, 1));
        assert!(matches!(e, Err(RiccatiError::NoSolution(_))), "{e:?}");
    }

    #[test]
    fn the_origin_term_restricts_to_p_on_the_range_of_j() {
        let p = DMatrix::from_row_slice(2, 2, &[3.0, 1.0, 1.0, 2.0]);
        let j = DMatrix::from_row_slice(4, 2, &[1.0, 0.2, -0.3, 0.9, 0.5, 0.1, 0.0, 0.4]);
        let gamma = 0.05;
        let o = origin_term(&j, &p, gamma).unwrap();
        let m = DMatrix::from_fn(4, 4, |r, c| o.m[r][c]);
        let p_z = m.transpose() * &m + DMatrix::<f64>::identity(4, 4) * gamma;
        let back = j.transpose() * &p_z * &j;
        assert!((&back - &p).norm() < 1e-9, "{back}");
        let lam = p_z.symmetric_eigen().eigenvalues.min();
        assert!(lam > gamma, "P_z must stay above γI, λ_min = {lam}");
    }

    #[test]
    fn a_rank_deficient_jacobian_is_refused() {
        let p = DMatrix::identity(2, 2);
        let j = DMatrix::from_row_slice(3, 2, &[1.0, 2.0, 2.0, 4.0, 0.5, 1.0]);
        assert!(matches!(
            origin_term(&j, &p, 0.1),
            Err(RiccatiError::RankDeficient(_))
        ));
    }

    /// 1-D samples of `ẋ = a x + u` on X = [−x_max, x_max], r = 0.1, ū = 1
    /// (scale 1/x_max).
    fn line_samples(a: f64, x_max: f64, count: usize) -> PlantSamples {
        let s = 1.0 / x_max;
        let xs: Vec<f64> = (0..count)
            .map(|k| -x_max + 2.0 * x_max * (k as f64 + 0.5) / count as f64)
            .collect();
        PlantSamples {
            xs: xs.iter().map(|x| vec![s * x]).collect(),
            tangents: xs.iter().map(|x| vec![vec![s * a * x], vec![s]]).collect(),
            outside: xs.iter().map(|x| x.abs() >= 0.1).collect(),
            x_lo: vec![-1.0],
            x_hi: vec![1.0],
            scale: vec![s],
            r: 0.1,
            u_bar: 1.0,
        }
    }

    #[test]
    fn region_fraction_matches_the_analytic_regions() {
        let p = DMatrix::from_element(1, 1, 0.7);
        // stable: W decreases everywhere, so the level is X's edge: all of X
        let all = quadratic_region_fraction(&p, &line_samples(-1.0, 2.0, 1000));
        assert_eq!(all, 1.0);
        // ẋ = x + u, |u| ≤ 1: a input decreases W iff x² < |x|, i.e. |x| < 1,
        // so the region is [−1, 1], half of X = [−2, 2]
        let half = quadratic_region_fraction(&p, &line_samples(1.0, 2.0, 1000));
        assert!((half - 0.5).abs() <= 2e-3, "{half}");
        // ẋ = 20 x + u: W decreases only at |x| < 0.05, inside the ball
        // (r = 0.1), so the level stops at the first sample outside the ball:
        // the ball's 5 % of X and nothing beyond
        let ball = quadratic_region_fraction(&p, &line_samples(20.0, 2.0, 1000));
        assert!(ball <= 0.05 + 2e-3, "{ball}");
        // and a plant that no input moves: the same, the ball and nothing beyond
        let mut none = line_samples(1.0, 2.0, 1000);
        for t in &mut none.tangents {
            t[1][0] = 0.0;
        }
        let ball_only = quadratic_region_fraction(&p, &none);
        assert!(ball_only <= 0.05 + 2e-3, "{ball_only}");
        // a level at or below W's maximum on the ball is no region: the same
        // plant with the ball's edge sampled exactly gives c = c_r
        none.xs.push(vec![0.05]);
        none.tangents.push(vec![vec![0.05], vec![0.0]]);
        none.outside.push(true);
        assert_eq!(quadratic_region_fraction(&p, &none), 0.0);
    }

    #[test]
    fn weights_stay_brysons_when_no_quadratic_covers_more() {
        // in 1-D every P > 0 gives the same level sets
        let a = DMatrix::from_element(1, 1, 0.5);
        let b = DMatrix::from_element(1, 1, 0.5);
        let w = choose_weights(&a, &b, &line_samples(1.0, 2.0, 1000)).unwrap();
        assert_eq!(w.log10_q, vec![0.0]);
        assert_eq!(w.fraction, w.bryson_fraction);
        let bryson = bryson_care(&a, &b, 1.0).unwrap();
        assert!((&w.p - bryson).norm() < 1e-12);
    }
}
