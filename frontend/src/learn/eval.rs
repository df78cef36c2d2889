//! f64 evaluation of a trained model (independent of dfdx): forward-mode JVPs
//! of the exported networks, the CLF decrease terms `a`, `b`, prediction NRMSE
//! and the sampled CLF violation rate.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::model::Model;
use symbolic::nn::{mat_vec, Activation, Clf, Encoder, LiftedModel, Mlp};

use crate::data::Dataset;

/// `y = N(x)` and, for each tangent `t`, the JVP `J_N(x) t`.
pub fn mlp_jvp(net: &Mlp, x: &[f64], tangents: &[Vec<f64>]) -> (Vec<f64>, Vec<Vec<f64>>) {
    let mut h = x.to_vec();
    let mut ts: Vec<Vec<f64>> = tangents.to_vec();
    for l in &net.layers {
        let pre: Vec<f64> = l
            .weight
            .iter()
            .zip(&l.bias)
            .map(|(row, b)| row.iter().zip(&h).map(|(w, v)| w * v).sum::<f64>() + b)
            .collect();
        let tp: Vec<Vec<f64>> = ts.iter().map(|t| mat_vec(&l.weight, t)).collect();
        match l.activation {
            Activation::Tanh => {
                h = pre.iter().map(|p| p.tanh()).collect();
                ts = tp
                    .iter()
                    .map(|t| t.iter().zip(&h).map(|(d, y)| (1.0 - y * y) * d).collect())
                    .collect();
            }
            Activation::Linear => {
                h = pre;
                ts = tp;
            }
        }
    }
    (h, ts)
}

#[allow(clippy::needless_range_loop)]
/// `V(z)` and the JVPs `∇V(z)·v` for each `v` in `tangents`.
pub fn clf_jvp(clf: &Clf, z: &[f64], tangents: &[Vec<f64>]) -> (f64, Vec<f64>) {
    match clf {
        Clf::Quadratic {
            gamma,
            n_w,
            net,
            origin,
        } => {
            let nz = z.len();
            let (mut w, wd) = mlp_jvp(net, z, tangents);
            // W(0) is a constant: centring changes W, not its JVPs
            let fixed = origin.as_ref().map(|o| {
                let w0 = net.eval(&vec![0.0; nz]);
                w.iter_mut().zip(&w0).for_each(|(a, b)| *a -= b);
                o.jvp(z, tangents)
            });
            let wz: Vec<f64> = (0..*n_w)
                .map(|r| {
                    w[r * nz..(r + 1) * nz]
                        .iter()
                        .zip(z)
                        .map(|(a, b)| a * b)
                        .sum()
                })
                .collect();
            let mut v = gamma * z.iter().map(|a| a * a).sum::<f64>()
                + wz.iter().map(|a| a * a).sum::<f64>();
            if let Some((fv, _)) = &fixed {
                v += fv;
            }
            let mut d: Vec<f64> = tangents
                .iter()
                .zip(&wd)
                .map(|(t, wdk)| {
                    let mut s = 2.0 * gamma * z.iter().zip(t).map(|(a, b)| a * b).sum::<f64>();
                    for r in 0..*n_w {
                        let row = r * nz..(r + 1) * nz;
                        let inner: f64 = wdk[row.clone()]
                            .iter()
                            .zip(z)
                            .map(|(a, b)| a * b)
                            .sum::<f64>()
                            + w[row].iter().zip(t).map(|(a, b)| a * b).sum::<f64>();
                        s += 2.0 * wz[r] * inner;
                    }
                    s
                })
                .collect();
            if let Some((_, fd)) = &fixed {
                d.iter_mut().zip(fd).for_each(|(a, b)| *a += b);
            }
            (v, d)
        }
        Clf::Mlp { net } => {
            let (o, od) = mlp_jvp(net, z, tangents);
            let o0 = net.eval(&vec![0.0; z.len()]);
            (o[0] - o0[0], od.iter().map(|d| d[0]).collect())
        }
    }
}

/// `V`, `a = ∇V·A z` and `b_i = ∇V·(Q_i z + q_i)` at `z`, with `A`, `Q_i`
/// and the offsets `q_i = c_i/T` from the lifted model (`q0` empty for the
/// pure bilinear model).
pub fn clf_terms(
    clf: &Clf,
    a: &[Vec<f64>],
    q: &[Vec<Vec<f64>>],
    q0: &[Vec<f64>],
    z: &[f64],
) -> (f64, f64, Vec<f64>) {
    let mut tans = vec![mat_vec(a, z)];
    tans.extend(q.iter().enumerate().map(|(i, qi)| {
        let mut t = mat_vec(qi, z);
        if let Some(o) = q0.get(i) {
            t.iter_mut().zip(o).for_each(|(t, o)| *t += o);
        }
        t
    }));
    let (v, d) = clf_jvp(clf, z, &tans);
    (v, d[0], d[1..].to_vec())
}

/// `n` points uniform on the boundary of the box `[lb, ub]` (a face chosen
/// with probability proportional to its area, then a uniform point on it), seeded.
pub fn sample_boundary(lb: &[f64], ub: &[f64], n: usize, seed: u64) -> Vec<Vec<f64>> {
    let d = lb.len();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let width: Vec<f64> = lb.iter().zip(ub).map(|(l, u)| u - l).collect();
    // face pair k (x_k = lb_k or ub_k) has area Π_{j≠k} width_j
    let area: Vec<f64> = (0..d)
        .map(|k| (0..d).filter(|&j| j != k).map(|j| width[j]).product())
        .collect();
    let total: f64 = area.iter().sum();
    (0..n)
        .map(|_| {
            let mut pick = rng.random::<f64>() * total;
            let mut k = d - 1;
            for (j, a) in area.iter().enumerate() {
                if pick < *a {
                    k = j;
                    break;
                }
                pick -= a;
            }
            let mut x: Vec<f64> = (0..d)
                .map(|j| lb[j] + rng.random::<f64>() * width[j])
                .collect();
            x[k] = if rng.random::<bool>() { ub[k] } else { lb[k] };
            x
        })
        .collect()
}

/// `n` points uniform in the box `[lb, ub]` with `‖x‖₂ ≥ r` (rejection sampling), seeded.
pub fn sample_region(lb: &[f64], ub: &[f64], r: f64, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    let mut tries = 0usize;
    while out.len() < n && tries < 1000 * n.max(1) {
        tries += 1;
        let x: Vec<f64> = lb
            .iter()
            .zip(ub)
            .map(|(l, u)| l + (u - l) * rng.random::<f64>())
            .collect();
        if x.iter().map(|v| v * v).sum::<f64>().sqrt() >= r {
            out.push(x);
        }
    }
    out
}

/// Result of the sampled CLF check.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ViolationReport {
    /// Points checked.
    pub points: usize,
    /// Fraction with `a − ū‖b‖₂ ≥ 0`.
    pub decrease: f64,
    /// Fraction with `V ≤ 0` (always 0 for the quadratic CLF up to rounding).
    pub positivity: f64,
    /// Fraction violating either condition.
    pub any: f64,
    /// Largest `(a − ū‖b‖₂)/‖z‖²` seen (negative means every point decreases with that margin).
    pub worst_decrease: f64,
}

// NaN must count as a violation, hence the negated comparisons.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
/// Check `V(Φ(x)) > 0` and `a − ū‖b‖₂ < 0` at the given states (f64, not a proof).
pub fn clf_violations(
    encoder: &Encoder,
    clf: &Clf,
    lifted: &LiftedModel,
    u_bar: f64,
    xs: &[Vec<f64>],
) -> ViolationReport {
    let a = lifted.a_matrix();
    let q = lifted.q_matrices();
    let q0 = lifted.q_offsets();
    let (mut dec, mut pos, mut any) = (0usize, 0usize, 0usize);
    let mut worst = f64::NEG_INFINITY;
    for x in xs {
        let z = encoder.eval(x);
        let (v, av, b) = clf_terms(clf, &a, &q, &q0, &z);
        let cond = av - u_bar * b.iter().map(|t| t * t).sum::<f64>().sqrt();
        let zz: f64 = z.iter().map(|t| t * t).sum();
        if zz > 0.0 {
            worst = worst.max(cond / zz);
        }
        let d = !(cond < 0.0);
        let p = !(v > 0.0);
        dec += d as usize;
        pos += p as usize;
        any += (d || p) as usize;
    }
    let n = xs.len().max(1) as f64;
    ViolationReport {
        points: xs.len(),
        decrease: dec as f64 / n,
        positivity: pos as f64 / n,
        any: any as f64 / n,
        worst_decrease: worst,
    }
}

/// H-step prediction NRMSE of the decoded lifted model on `data`:
/// from every `stride`-th start `x_k` of each trajectory, roll
/// `z ← K_d z + Σ B_i z u_i` H times from `z = Φ(x_k)`, decode `x̂ = Φ⁻¹(z)`
/// and compare with `x_{k+H}`. `NRMSE = sqrt((1/n) Σ_i MSE_i / Var_i)`, Var_i
/// the variance of state i over all states of `data`. `None` if no trajectory
/// is long enough.
pub fn prediction_nrmse(
    model: &Model,
    data: &Dataset,
    horizon: usize,
    stride: usize,
) -> Option<f64> {
    let n = data.n;
    let mut mean = vec![0.0; n];
    let mut cnt = 0usize;
    for tr in &data.trajectories {
        for x in &tr.states {
            mean.iter_mut().zip(x).for_each(|(m, v)| *m += v);
            cnt += 1;
        }
    }
    if cnt == 0 {
        return None;
    }
    mean.iter_mut().for_each(|m| *m /= cnt as f64);
    let mut var = vec![0.0; n];
    for tr in &data.trajectories {
        for x in &tr.states {
            var.iter_mut()
                .zip(x.iter().zip(&mean))
                .for_each(|(s, (v, m))| *s += (v - m) * (v - m));
        }
    }
    var.iter_mut()
        .for_each(|s| *s = (*s / cnt as f64).max(1e-300));
    let mut mse = vec![0.0; n];
    let mut samples = 0usize;
    for tr in &data.trajectories {
        let len = tr.inputs.len();
        if len < horizon {
            continue;
        }
        let mut k = 0;
        while k + horizon <= len {
            let mut z = model.encoder.eval(&tr.states[k]);
            for j in 0..horizon {
                z = model.lifted.step(&z, &tr.inputs[k + j]);
            }
            let xh = model.decoder.eval(&z);
            for i in 0..n {
                let e = xh[i] - tr.states[k + horizon][i];
                mse[i] += e * e;
            }
            samples += 1;
            k += stride.max(1);
        }
    }
    if samples == 0 {
        return None;
    }
    let s: f64 = mse
        .iter()
        .zip(&var)
        .map(|(e, v)| e / samples as f64 / v)
        .sum();
    Some((s / n as f64).sqrt())
}

/// Agreement of the lifted model's CLF decrease terms with the true plant's,
/// from [`plant_agreement`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlantAgreement {
    /// Number of states checked.
    pub points: usize,
    /// `sqrt(Σ (a_model − a_plant)² / Σ a_plant²)`.
    pub a_rel_err: f64,
    /// The same for `b` (all inputs pooled).
    pub b_rel_err: f64,
    /// Fraction of states where the plant's natural drift increases V (`a_plant > 0`).
    pub plant_a_positive: f64,
    /// Fraction of states where the model's natural drift increases V (`a_model > 0`).
    pub model_a_positive: f64,
    /// Fraction of states where `a_model` and `a_plant` have the same sign.
    pub a_sign_agreement: f64,
    /// Fraction of states where the CLF condition fails on the true plant:
    /// `a_plant − ū‖b_plant‖₂ ≥ 0` (or NaN).
    pub plant_violation: f64,
}

// NaN must count as a violation, hence the negated comparison.
#[allow(clippy::neg_cmp_op_on_partial_ord)]
/// Compare the lifted model's `a(z) = ∇V·A z`, `b_i(z) = ∇V·(Q_i z + q_i)` with the
/// true plant's `a_plant = ∇V(Φ(x))·J_Φ(x) f(x)` and
/// `b_plant,i = ∇V(Φ(x))·J_Φ(x) g_i(x)` (chain rule through Φ; `J_Φ v` by a
/// central difference with step `1e-6`, `f`, `g_i` from `plant.deriv`) at
/// the states `xs`. A diagnostic, not a proof: it says whether the CLF learned
/// for the lifted model is a CLF of the plant.
pub fn plant_agreement(
    encoder: &Encoder,
    clf: &Clf,
    lifted: &LiftedModel,
    plant: &crate::sim::Plant,
    u_bar: f64,
    xs: &[Vec<f64>],
) -> PlantAgreement {
    const H: f64 = 1e-6;
    let a = lifted.a_matrix();
    let q = lifted.q_matrices();
    let q0 = lifted.q_offsets();
    let m = plant.m();
    let (mut ea, mut na, mut eb, mut nb) = (0.0, 0.0, 0.0, 0.0);
    let (mut pa, mut ma, mut agree, mut viol) = (0usize, 0usize, 0usize, 0usize);
    let dir = |x: &[f64], v: &[f64]| -> Vec<f64> {
        let xp: Vec<f64> = x.iter().zip(v).map(|(a, b)| a + H * b).collect();
        let xm: Vec<f64> = x.iter().zip(v).map(|(a, b)| a - H * b).collect();
        let (zp, zm) = (encoder.eval(&xp), encoder.eval(&xm));
        zp.iter()
            .zip(&zm)
            .map(|(p, q)| (p - q) / (2.0 * H))
            .collect()
    };
    for x in xs {
        let z = encoder.eval(x);
        let (_, am, bm) = clf_terms(clf, &a, &q, &q0, &z);
        let f = plant.deriv(x, &vec![0.0; m]);
        let mut tans = vec![dir(x, &f)];
        for i in 0..m {
            let mut e = vec![0.0; m];
            e[i] = 1.0;
            let gi: Vec<f64> = plant
                .deriv(x, &e)
                .iter()
                .zip(&f)
                .map(|(p, q)| p - q)
                .collect();
            tans.push(dir(x, &gi));
        }
        let (_, d) = clf_jvp(clf, &z, &tans);
        let at = d[0];
        ea += (am - at) * (am - at);
        na += at * at;
        for (bmi, bti) in bm.iter().zip(&d[1..]) {
            eb += (bmi - bti) * (bmi - bti);
            nb += bti * bti;
        }
        pa += usize::from(at > 0.0);
        ma += usize::from(am > 0.0);
        agree += usize::from((at > 0.0) == (am > 0.0));
        let bt = d[1..].iter().map(|t| t * t).sum::<f64>().sqrt();
        viol += usize::from(!(at - u_bar * bt < 0.0));
    }
    let n = xs.len().max(1) as f64;
    PlantAgreement {
        points: xs.len(),
        a_rel_err: (ea / na).sqrt(),
        b_rel_err: (eb / nb).sqrt(),
        plant_a_positive: pa as f64 / n,
        model_a_positive: ma as f64 / n,
        a_sign_agreement: agree as f64 / n,
        plant_violation: viol as f64 / n,
    }
}
