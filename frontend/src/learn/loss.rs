//! The four loss terms on dfdx tensors, with the networks taped at runtime shapes.
//!
//! dfdx 0.13's `Linear<I, O>` is const-generic, so the networks here are raw
//! tensors with runtime shapes (`Tensor<(usize, usize), f64, Cpu>`). Every
//! parameter lives as a flat `Vec<f64>` (row-major `(n_in, n_out)` weights);
//! each gradient step turns them into fresh tensors, traces them, builds the
//! loss with dfdx ops and calls `backward()`.
//!
//! Reuse of an intermediate: dfdx moves the tape with the tensor, so a value
//! used several times is split once (`Ctx::keep2`, `Ctx::keep1`): its tape goes into a bank
//! that is merged into the final loss, and every use takes a freshly retaped
//! copy with the same id. dfdx keys gradients by tensor id and sorts backward
//! operations by creation order, so the merged tape is the exact reverse pass.

use dfdx::prelude::{
    Axis, Backward, BroadcastTo, Cpu, HasShape, Merge, OwnedTape, PutTape, ReshapeTo, SplitTape,
    SumTo, Tensor, TensorFromVec, TryMatMul, ZerosTensor,
};
use symbolic::nn::Activation;

use super::fastmath;
use super::net::{ClfNet, Net, Nets};

type Tp = OwnedTape<f64, Cpu>;
type T2 = Tensor<(usize, usize), f64, Cpu, Tp>;
type C2 = Tensor<(usize, usize), f64, Cpu>;
type T1 = Tensor<(usize,), f64, Cpu, Tp>;
type C1 = Tensor<(usize,), f64, Cpu>;
type T0 = Tensor<(), f64, Cpu, Tp>;

/// Loss weights and parameters used by [`loss`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LossParams {
    /// α1..α4 (recons, dyn, lyap, roa).
    pub alpha: [f64; 4],
    /// Weight of the decoded prediction loss `L_pred` (0 = off).
    pub alpha_pred: f64,
    /// Weight of the level-shape loss `L_level` (0 = off).
    pub alpha_level: f64,
    /// Weight of the plant-agreement loss `L_plant` (0 = off: the term is
    /// then neither computed nor added, so the weights are those without it).
    /// Needs [`Batch::plant`].
    pub alpha_plant: f64,
    /// Normalise L_plant per point (each point's squared mismatch relative
    /// to its own `a_p² + Σ_i b_p,i²`) instead of over the batch; set from
    /// `loss.dyn_weight = "relative"`, the spec's choice that errors count
    /// relative to the state's size.
    pub plant_relative: bool,
    /// η.
    pub eta: f64,
    /// γ4.
    pub gamma4: f64,
    /// ū.
    pub u_bar: f64,
    /// Stop the gradients of L_lyap and L_ROA at z = Φ(x): those terms then
    /// train the CLF only, and Φ is shaped by L_recons and L_dyn alone (so
    /// the CLF cannot make the lifted model look more stable than the plant;
    /// see the module docs of [`crate::learn`]). The reported loss values are
    /// unchanged; the gradient is no longer the gradient of the total loss
    /// with respect to the encoder weights.
    pub detach_encoder: bool,
    /// L_lyap on the plant's decrease terms: `a_p = ∇V·J_Φ f̃`,
    /// `b_p,i = ∇V·J_Φ g̃_i` (the plant's tangents pushed through the
    /// encoder; with `detach_encoder`, as constants) in place of the lifted
    /// model's `a, b_i`, so the CLF is trained to be one of the plant (needs
    /// the batch's plant tangents).
    pub lyap_on_plant: bool,
    /// L_lyap only at the points where V is at most its least value on the
    /// batch's ∂X points ([`Batch::level`]; every point when there are none):
    /// a closed-loop level set `{W ≤ c}` has `c` below W on ∂X, so a decrease
    /// asked above that level cannot enter the closed-loop certificate, and
    /// on an under-actuated X it asks for the impossible (`lyap_region`).
    pub lyap_in_level: bool,
}

/// One later step of every row's L_dyn window: (`u_{k+j}` rows, `x_{k+j+1}` rows).
pub type LaterStep = (Vec<Vec<f64>>, Vec<Vec<f64>>);

/// A minibatch (all states already scaled).
#[derive(Clone, Debug, Default)]
pub struct Batch {
    /// `x_k` (rows).
    pub x: Vec<Vec<f64>>,
    /// `u_k`.
    pub u: Vec<Vec<f64>>,
    /// `x_{k+1}`.
    pub x_next: Vec<Vec<f64>>,
    /// Weight of each row in L_dyn (1 for uniform weighting).
    pub w: Vec<f64>,
    /// For an S-step L_dyn, steps j = 1..S−1 of each row's window:
    /// (`u_{k+j}`, `x_{k+j+1}`); empty for the one-step loss.
    pub later: Vec<LaterStep>,
    /// Lyapunov sample points (scaled).
    pub lyap: Vec<Vec<f64>>,
    /// Points on ∂X (scaled) for `L_level`; empty when it is off.
    pub level: Vec<Vec<f64>>,
    /// The plant's tangent vectors at the Lyapunov points, in scaled
    /// coordinates, for `L_plant`: `plant[j][0] = f̃(x̃_j)` and
    /// `plant[j][i] = g̃_i(x̃_j)` (`x̃ = s ⊙ x`, so `f̃ = s ⊙ f(x)`,
    /// `g̃_i = s ⊙ g_i(x)`). Constants of the batch (computed in f64 off the
    /// tape); empty when `L_plant` is off.
    pub plant: Vec<Vec<Vec<f64>>>,
}

/// Values of the loss terms.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LossTerms {
    /// Weighted total.
    pub total: f64,
    /// L_recons.
    pub recons: f64,
    /// L_dyn.
    pub dyn_: f64,
    /// L_lyap.
    pub lyap: f64,
    /// L_ROA.
    pub roa: f64,
    /// L_pred, the decoded S-step prediction error
    /// `mean_j w_k ‖x̃_{k+j} − Φ⁻¹(ẑ_j)‖²`, j = 1..S.
    pub pred: f64,
    /// L_level, the variance of `ln V(Φ(x))` over the points on ∂X.
    pub level: f64,
    /// L_plant, the model-vs-plant mismatch of `a, b_i` on the Lyapunov
    /// points, relative to the plant's `mean(a_p² + Σ_i b_p,i²)`.
    pub plant: f64,
}

/// Constant inputs of the loss: the lifted model (from EDMD).
#[derive(Clone, Debug)]
pub struct LiftedConsts {
    /// K_d (N×N, row-major rows).
    pub k_d: Vec<Vec<f64>>,
    /// B_i.
    pub b: Vec<Vec<Vec<f64>>>,
    /// A = (K_d − I)/T.
    pub a: Vec<Vec<f64>>,
    /// Q_i = B_i/T.
    pub q: Vec<Vec<Vec<f64>>>,
    /// Input-affine columns c_i (empty for the pure bilinear model).
    pub c: Vec<Vec<f64>>,
    /// q_i = c_i/T (empty for the pure bilinear model).
    pub q0: Vec<Vec<f64>>,
}

struct Ctx {
    dev: Cpu,
    bank: Vec<Tp>,
}

struct LayerT {
    w: C2,
    b: Option<C1>,
    act: Activation,
    n_out: usize,
}

impl Ctx {
    /// A context on the same device whose tapes are dropped with it: what is
    /// computed on it enters the loss as constants.
    fn scratch(&self) -> Ctx {
        Ctx {
            dev: self.dev.clone(),
            bank: Vec::new(),
        }
    }
    fn keep2(&mut self, t: T2) -> C2 {
        let (v, tape) = t.split_tape();
        self.bank.push(tape);
        v
    }
    fn keep1(&mut self, t: T1) -> C1 {
        let (v, tape) = t.split_tape();
        self.bank.push(tape);
        v
    }
    fn mat(&self, rows: &[Vec<f64>], ncols: usize) -> C2 {
        let data: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        self.dev.tensor_from_vec(data, (rows.len(), ncols))
    }
    /// `Mᵀ` as a constant tensor, so `z Mᵀ` has rows `M z`.
    fn mat_t(&self, m: &[Vec<f64>]) -> C2 {
        let r = m.len();
        let c = m.first().map_or(0, Vec::len);
        let mut data = vec![0.0; r * c];
        for (i, row) in m.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                data[j * r + i] = *v;
            }
        }
        self.dev.tensor_from_vec(data, (c, r))
    }
    fn net(&self, net: &Net) -> Vec<LayerT> {
        net.layers
            .iter()
            .map(|l| LayerT {
                w: self.dev.tensor_from_vec(l.w.clone(), (l.n_in, l.n_out)),
                b: l.b
                    .as_ref()
                    .map(|b| self.dev.tensor_from_vec(b.clone(), (l.n_out,))),
                act: l.act,
                n_out: l.n_out,
            })
            .collect()
    }
}

fn tr2(c: &C2) -> T2 {
    c.retaped::<Tp>()
}

fn row_sum(t: T2) -> T1 {
    t.sum::<(usize,), Axis<1>>()
}

/// `tanh(p)` on the tape without dfdx's scalar libm `tanh`: the values
/// `h = tanh(p)` come from [`fastmath::tanh`] (SIMD), and the tape records
/// `p ⊙ d + (h − p ⊙ d)` with the constants `d = 1 − h²` and `h − p ⊙ d`:
/// the same value (to rounding) and the same derivative `1 − h²` that
/// dfdx's tanh uses, at the price of two cheap element-wise ops.
fn fast_tanh(dev: &Cpu, pre: T2) -> T2 {
    let shape = *pre.shape();
    let p = pre.as_vec();
    let mut h = p.clone();
    fastmath::tanh_in_place(&mut h);
    let d: Vec<f64> = h.iter().map(|h| 1.0 - h * h).collect();
    let off: Vec<f64> = h
        .iter()
        .zip(&p)
        .zip(&d)
        .map(|((h, p), d)| h - p * d)
        .collect();
    let d: C2 = dev.tensor_from_vec(d, shape);
    let off: C2 = dev.tensor_from_vec(off, shape);
    pre * d + off
}

/// MLP forward with forward-mode tangents: returns the output and, for each
/// tangent `ẋ`, the JVP `J(x) ẋ` (for `h = tanh(p)`, `ḣ = (1 − h²) ⊙ ṗ`).
fn mlp_fwd(ctx: &mut Ctx, net: &[LayerT], x: &C2, tans: &[C2]) -> (C2, Vec<C2>) {
    let bsz = x.shape().0;
    let mut h = x.clone();
    let mut ts: Vec<C2> = tans.to_vec();
    for l in net {
        let mut pre = tr2(&h).matmul(l.w.retaped::<Tp>());
        if let Some(b) = &l.b {
            pre = pre
                + b.retaped::<Tp>()
                    .broadcast_like::<(usize, usize), Axis<0>>(&(bsz, l.n_out));
        }
        let tpre: Vec<C2> = ts
            .iter()
            .map(|t| {
                let p = tr2(t).matmul(l.w.retaped::<Tp>());
                ctx.keep2(p)
            })
            .collect();
        match l.act {
            Activation::Tanh => {
                let hn = ctx.keep2(fast_tanh(&ctx.dev, pre));
                let d = ctx.keep2(-tr2(&hn).square() + 1.0);
                ts = tpre.iter().map(|t| ctx.keep2(tr2(t) * tr2(&d))).collect();
                h = hn;
            }
            Activation::Linear => {
                h = ctx.keep2(pre);
                ts = tpre;
            }
        }
    }
    (h, ts)
}

/// `E(0)` (or `N(0)`) as a kept `(N,)` tensor.
fn net_at_zero(ctx: &mut Ctx, net: &[LayerT], n_in: usize) -> C1 {
    let zero: C2 = ctx.dev.zeros_like(&(1usize, n_in));
    let (o, _) = mlp_fwd(ctx, net, &zero, &[]);
    let n = o.shape().1;
    let flat = tr2(&o).reshape_like(&(n,));
    ctx.keep1(flat)
}

/// `N(0)` of a scalar-output network as a kept `()` tensor.
fn scalar_at_zero(ctx: &mut Ctx, net: &[LayerT], n_in: usize) -> Tensor<(), f64, Cpu> {
    let zero: C2 = ctx.dev.zeros_like(&(1usize, n_in));
    let (o, _) = mlp_fwd(ctx, net, &zero, &[]);
    let (v, tape) = tr2(&o).reshape_like(&()).split_tape();
    ctx.bank.push(tape);
    v
}

fn encode(ctx: &mut Ctx, enc: &[LayerT], e0: &Option<C1>, x: &C2) -> C2 {
    let (e, _) = mlp_fwd(ctx, enc, x, &[]);
    match e0 {
        Some(e0) => {
            let shape = *e.shape();
            let z = tr2(&e)
                - e0.retaped::<Tp>()
                    .broadcast_like::<(usize, usize), Axis<0>>(&shape);
            ctx.keep2(z)
        }
        None => e,
    }
}

/// V(z) and the JVPs `∇V(z)·v_k` for each tangent batch `v_k`.
fn clf_fwd(ctx: &mut Ctx, clf: &ClfNet, clf_t: &[LayerT], z: &C2, tans: &[C2]) -> (C1, Vec<C1>) {
    let (bsz, nz) = *z.shape();
    match clf {
        ClfNet::Quadratic {
            gamma, n_w, origin, ..
        } => {
            let n_w = *n_w;
            // tile T (N × n_w N): (z T)[r N + j] = z_j ; group sum S (n_w N × n_w).
            let mut tile = vec![0.0; nz * n_w * nz];
            let mut group = vec![0.0; n_w * nz * n_w];
            for r in 0..n_w {
                for j in 0..nz {
                    tile[j * (n_w * nz) + r * nz + j] = 1.0;
                    group[(r * nz + j) * n_w + r] = 1.0;
                }
            }
            let tile: C2 = ctx.dev.tensor_from_vec(tile, (nz, n_w * nz));
            let group: C2 = ctx.dev.tensor_from_vec(group, (n_w * nz, n_w));
            let (mut w, wdots) = mlp_fwd(ctx, clf_t, z, tans);
            // the origin term's M z (M a constant of the epoch)
            let mut mz: Option<(C2, C2)> = None;
            if let Some(o) = origin {
                let w0 = net_at_zero(ctx, clf_t, nz);
                let nw = n_w * nz;
                let centred = tr2(&w)
                    - w0.retaped::<Tp>()
                        .broadcast_like::<(usize, usize), Axis<0>>(&(bsz, nw));
                w = ctx.keep2(centred);
                let m_t = ctx.mat_t(&o.m);
                mz = Some((ctx.keep2(tr2(z).matmul(m_t.clone())), m_t));
            }
            let zt = ctx.keep2(tr2(z).matmul(tile.clone()));
            let wz = ctx.keep2((tr2(&w) * tr2(&zt)).matmul(group.clone()));
            let mut v = row_sum(tr2(z).square()) * *gamma + row_sum(tr2(&wz).square());
            if let Some((mz, _)) = &mz {
                v = v + row_sum(tr2(mz).square());
            }
            let v = ctx.keep1(v);
            let vdots = tans
                .iter()
                .zip(&wdots)
                .map(|(t, wd)| {
                    let vt = tr2(t).matmul(tile.clone());
                    let inner = (tr2(wd) * tr2(&zt) + tr2(&w) * vt).matmul(group.clone());
                    let mut d =
                        row_sum(tr2(z) * tr2(t)) * (2.0 * gamma) + row_sum(tr2(&wz) * inner) * 2.0;
                    if let Some((mz, m_t)) = &mz {
                        d = d + row_sum(tr2(mz) * tr2(t).matmul(m_t.clone())) * 2.0;
                    }
                    ctx.keep1(d)
                })
                .collect();
            let _ = bsz;
            (v, vdots)
        }
        ClfNet::Mlp { .. } => {
            let n0 = scalar_at_zero(ctx, clf_t, nz);
            let (o, odots) = mlp_fwd(ctx, clf_t, z, tans);
            let v = tr2(&o).reshape_like(&(bsz,))
                - n0.retaped::<Tp>()
                    .broadcast_like::<(usize,), Axis<0>>(&(bsz,));
            let v = ctx.keep1(v);
            let vdots = odots
                .iter()
                .map(|d| {
                    let r = tr2(d).reshape_like(&(bsz,));
                    ctx.keep1(r)
                })
                .collect();
            (v, vdots)
        }
    }
}

/// `z = Φ(x)` for the (scaled) points `xs`: a constant when `detach` (no
/// gradient reaches the encoder), else on the tape.
/// The lifted model's tangents at the rows of `z`: `A z` and `Q_i z + q_i`
/// (the directions whose derivatives of V are `a`, `b_i`).
fn model_tangents(ctx: &mut Ctx, lifted: &LiftedConsts, z: &C2, rows: usize, nz: usize) -> Vec<C2> {
    let mut tans = vec![ctx.keep2(tr2(z).matmul(ctx.mat_t(&lifted.a)))];
    for (i, q) in lifted.q.iter().enumerate() {
        let mut t = tr2(z).matmul(ctx.mat_t(q));
        if let Some(q0) = lifted.q0.get(i) {
            // Q_i z + q_i
            t = t + ctx.mat(&vec![q0.clone(); rows], nz);
        }
        tans.push(ctx.keep2(t));
    }
    tans
}

/// The Lyapunov points and the plant's tangents `f̃`, `g̃_i` there (scaled
/// coordinates, one matrix per tangent) as constant tensors, for forward
/// mode through the encoder.
fn plant_inputs(ctx: &Ctx, batch: &Batch, n: usize, nk: usize) -> (C2, Vec<C2>) {
    let xm = ctx.mat(&batch.lyap, n);
    let xtans = (0..nk)
        .map(|k| {
            let rows: Vec<Vec<f64>> = batch.plant.iter().map(|p| p[k].clone()).collect();
            ctx.mat(&rows, n)
        })
        .collect();
    (xm, xtans)
}

fn lifted_points(
    ctx: &mut Ctx,
    nets: &Nets,
    enc_t: &[LayerT],
    e0: &Option<C1>,
    xs: &[Vec<f64>],
    detach: bool,
) -> C2 {
    if detach {
        let e0v = if e0.is_some() { nets.e0() } else { Vec::new() };
        let flat: Vec<f64> = xs.iter().flat_map(|x| x.iter().copied()).collect();
        let zs = nets.encode_rows(&flat, &e0v);
        let nz = nets.enc.layers.last().map_or(0, |l| l.n_out);
        ctx.dev.tensor_from_vec(zs, (xs.len(), nz))
    } else {
        let xm = ctx.mat(xs, nets.enc.layers[0].n_in);
        encode(ctx, enc_t, e0, &xm)
    }
}

/// Floor of the per-point normaliser of L_plant with
/// [`LossParams::plant_relative`], as a fraction of the batch's mean
/// `a_p² + Σ_i b_p,i²`.
pub const PLANT_REL_FLOOR: f64 = 1e-2;

/// Smoothing constant inside `‖b‖ = sqrt(Σ b_i² + SMOOTH)` and `‖z‖` in the loss only.
pub const SMOOTH: f64 = 1e-12;

/// The loss on one batch, and (if `grad`) its gradient in the order of
/// [`Nets::params`]. K_d, B_i enter as constants (envelope theorem).
///
/// The pair terms (L_recons, L_dyn, L_pred), the Lyapunov terms (L_lyap,
/// L_ROA) and L_level are three separate tapes built as rayon tasks
/// (`rayon::join`); the loss is their sum, so its gradient is the sum of the
/// three gradients, added in a fixed order (pairs + Lyapunov + level): the
/// result does not depend on the number of threads.
pub fn loss(
    nets: &Nets,
    lifted: &LiftedConsts,
    lp: &LossParams,
    batch: &Batch,
    grad: bool,
) -> (LossTerms, Option<Vec<Vec<f64>>>) {
    let ((tp, gp), ((tc, gc), (tl, gl))) = rayon::join(
        || loss_part(nets, lifted, lp, batch, grad, Part::Pairs),
        || {
            rayon::join(
                || loss_part(nets, lifted, lp, batch, grad, Part::Lyapunov),
                || loss_part(nets, lifted, lp, batch, grad, Part::Level),
            )
        },
    );
    let mut terms = LossTerms {
        total: 0.0,
        recons: tp.recons,
        dyn_: tp.dyn_,
        lyap: tc.lyap,
        roa: tc.roa,
        pred: tp.pred,
        level: tl.level,
        plant: tl.plant,
    };
    terms.total = [terms.recons, terms.dyn_, terms.lyap, terms.roa]
        .iter()
        .zip(&lp.alpha)
        .map(|(v, a)| v * a)
        .sum::<f64>()
        + lp.alpha_pred * terms.pred
        + lp.alpha_level * terms.level;
    if lp.alpha_plant > 0.0 {
        terms.total += lp.alpha_plant * terms.plant;
    }
    let g = match (gp, gc, gl) {
        (Some(mut a), Some(b), Some(c)) => {
            for ((x, y), z) in a.iter_mut().zip(&b).zip(&c) {
                x.iter_mut()
                    .zip(y)
                    .zip(z)
                    .for_each(|((x, y), z)| *x = *x + y + z);
            }
            Some(a)
        }
        _ => None,
    };
    (terms, g)
}

/// Which terms one tape of [`loss`] carries.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Part {
    /// L_recons, L_dyn, L_pred.
    Pairs,
    /// L_lyap, L_ROA.
    Lyapunov,
    /// L_level and (when on) L_plant.
    Level,
}

/// The terms of `part` of [`loss`] on one tape.
fn loss_part(
    nets: &Nets,
    lifted: &LiftedConsts,
    lp: &LossParams,
    batch: &Batch,
    grad: bool,
    part: Part,
) -> (LossTerms, Option<Vec<Vec<f64>>>) {
    let pairs = part == Part::Pairs;
    let mut ctx = Ctx {
        dev: Cpu::default(),
        bank: Vec::new(),
    };
    let n = nets.enc.layers[0].n_in;
    let nz = lifted.k_d.len();
    let enc_t = ctx.net(&nets.enc);
    let dec_t = ctx.net(&nets.dec);
    let clf_t = ctx.net(nets.clf.net());
    let has_bias = nets.enc.layers.iter().any(|l| l.b.is_some());
    let e0 = has_bias.then(|| net_at_zero(&mut ctx, &enc_t, n));
    let zero_t0 = || -> T0 {
        let z: Tensor<(), f64, Cpu> = Cpu::default().zeros();
        z.retaped::<Tp>()
    };

    // ---- pair terms: L_recons and L_dyn
    let bp = batch.x.len();
    let (recons_t, dyn_t, pred_t) = if pairs && bp > 0 {
        let x = ctx.mat(&batch.x, n);
        let xn = ctx.mat(&batch.x_next, n);
        let z = encode(&mut ctx, &enc_t, &e0, &x);
        let zn = encode(&mut ctx, &enc_t, &e0, &xn);
        let (xr, _) = mlp_fwd(&mut ctx, &dec_t, &z, &[]);
        let recons =
            row_sum((tr2(&xr) - x.clone()).square()).sum::<(), Axis<0>>() * (1.0 / bp as f64);
        // one lifted step from `from`: K_d z + Σ_i (B_i z + c_i) u_i
        // K_dᵀ and B_iᵀ once per batch, not once per roll-out step
        let k_t = ctx.mat_t(&lifted.k_d);
        let b_t: Vec<C2> = lifted.b.iter().map(|bi| ctx.mat_t(bi)).collect();
        let step = |ctx: &mut Ctx, from: &C2, u: &[Vec<f64>]| -> C2 {
            let mut pred = tr2(from).matmul(k_t.clone());
            for (i, bi) in b_t.iter().enumerate() {
                let ui: Vec<f64> = u.iter().map(|u| u[i]).collect();
                let ui: C1 = ctx.dev.tensor_from_vec(ui, (bp,));
                let term = tr2(from).matmul(bi.clone())
                    * ui.broadcast_like::<(usize, usize), Axis<1>>(&(bp, nz));
                pred = pred + term;
                if let Some(ci) = lifted.c.get(i) {
                    // u_i c_iᵀ for every row: a constant of the batch
                    let rows: Vec<Vec<f64>> = u
                        .iter()
                        .map(|u| ci.iter().map(|c| c * u[i]).collect())
                        .collect();
                    pred = pred + ctx.mat(&rows, nz);
                }
            }
            ctx.keep2(pred)
        };
        let mut pred = step(&mut ctx, &z, &batch.u);
        let w: C1 = ctx.dev.tensor_from_vec(batch.w.clone(), (bp,));
        let mut dynl = (row_sum((tr2(&zn) - tr2(&pred)).square()) * w.clone()).sum::<(), Axis<0>>();
        // decoded prediction: Φ⁻¹(ẑ_j) against x̃_{k+j}
        let decoded = |ctx: &mut Ctx, pred: &C2, target: &C2| -> T0 {
            let (xh, _) = mlp_fwd(ctx, &dec_t, pred, &[]);
            (row_sum((tr2(&xh) - target.clone()).square()) * w.clone()).sum::<(), Axis<0>>()
        };
        let mut predl = if lp.alpha_pred > 0.0 {
            decoded(&mut ctx, &pred, &xn)
        } else {
            zero_t0()
        };
        // S-step loss: keep rolling the model (K_d, B_i, c_i constant)
        for (u, x_target) in &batch.later {
            pred = step(&mut ctx, &pred, u);
            let xt = ctx.mat(x_target, n);
            let zt = encode(&mut ctx, &enc_t, &e0, &xt);
            dynl =
                dynl + (row_sum((tr2(&zt) - tr2(&pred)).square()) * w.clone()).sum::<(), Axis<0>>();
            if lp.alpha_pred > 0.0 {
                predl = predl + decoded(&mut ctx, &pred, &xt);
            }
        }
        let per_row = 1.0 / (bp * (batch.later.len() + 1)) as f64;
        let dynl = dynl * per_row;
        let predl = predl * per_row;
        (recons, dynl, predl)
    } else {
        (zero_t0(), zero_t0(), zero_t0())
    };

    // ---- Lyapunov terms: L_lyap and L_ROA
    let bl = batch.lyap.len();
    let (lyap_t, roa_t) = if part == Part::Lyapunov && bl > 0 {
        let z = lifted_points(&mut ctx, nets, &enc_t, &e0, &batch.lyap, lp.detach_encoder);
        let nk = lifted.q.len() + 1;
        let tans = if lp.lyap_on_plant && batch.plant.len() == bl && batch.plant[0].len() == nk {
            // the plant's J_Φ f̃, J_Φ g̃_i by forward mode through the encoder
            let (xm, xtans) = plant_inputs(&ctx, batch, n, nk);
            if lp.detach_encoder {
                // constants, as z is (L_lyap trains the CLF only)
                let mut scratch = ctx.scratch();
                mlp_fwd(&mut scratch, &enc_t, &xm, &xtans).1
            } else {
                mlp_fwd(&mut ctx, &enc_t, &xm, &xtans).1
            }
        } else {
            model_tangents(&mut ctx, lifted, &z, bl, nz)
        };
        let (v, d) = clf_fwd(&mut ctx, &nets.clf, &clf_t, &z, &tans);
        let zz = ctx.keep1(row_sum(tr2(&z).square()));
        let mut s = d[1].retaped::<Tp>().square();
        for bi in &d[2..] {
            s = s + bi.retaped::<Tp>().square();
        }
        let bnorm = (s + SMOOTH).sqrt();
        let viol = d[0].retaped::<Tp>() - bnorm * lp.u_bar + zz.retaped::<Tp>() * lp.eta;
        let mut lyap = viol.relu();
        if lp.lyap_in_level && !batch.level.is_empty() {
            // the level W takes on ∂X (sampled), from V on a scratch tape
            let mut scratch = ctx.scratch();
            let zl = lifted_points(&mut scratch, nets, &enc_t, &e0, &batch.level, true);
            let (vl, _) = clf_fwd(&mut scratch, &nets.clf, &clf_t, &zl, &[]);
            let level = vl.as_vec().into_iter().fold(f64::INFINITY, f64::min);
            let inside: Vec<f64> = v
                .as_vec()
                .iter()
                .map(|&vj| f64::from(u8::from(vj <= level)))
                .collect();
            let inside: C1 = ctx.dev.tensor_from_vec(inside, (bl,));
            lyap = lyap * inside;
        }
        if matches!(nets.clf, ClfNet::Mlp { .. }) {
            // V > 0 is a condition to prove for the mlp CLF: penalise V < η‖z‖².
            lyap = lyap + (zz.retaped::<Tp>() * lp.eta - v.retaped::<Tp>()).relu();
        }
        let lyap = lyap.sum::<(), Axis<0>>() * (1.0 / bl as f64);
        let roa = ((zz.retaped::<Tp>() + SMOOTH).sqrt() - v.retaped::<Tp>() * lp.gamma4)
            .sum::<(), Axis<0>>()
            * (1.0 / bl as f64);
        (lyap, roa)
    } else {
        (zero_t0(), zero_t0())
    };

    // ---- L_level: var ln V over ∂X (z detached like L_lyap: shapes the CLF only).
    // Why: the certified region is {W ≤ c} with c ≤ min of W on ∂X, so the
    // closer W is to constant on ∂X the more of X the level set fills.
    let bb = batch.level.len();
    let level_t = if part == Part::Level && bb > 1 && lp.alpha_level > 0.0 {
        let z = lifted_points(&mut ctx, nets, &enc_t, &e0, &batch.level, lp.detach_encoder);
        let (v, _) = clf_fwd(&mut ctx, &nets.clf, &clf_t, &z, &[]);
        let lv = ctx.keep1(v.retaped::<Tp>().ln());
        let mean = lv.retaped::<Tp>().sum::<(), Axis<0>>() * (1.0 / bb as f64);
        let dev = lv.retaped::<Tp>() - mean.broadcast_like::<(usize,), Axis<0>>(&(bb,));
        dev.square().sum::<(), Axis<0>>() * (1.0 / bb as f64)
    } else {
        zero_t0()
    };

    // ---- L_plant: the lifted model's a, b_i against the plant's, both as
    // directional derivatives of V at z = Φ(x̃): a = ∇V·A z, b_i = ∇V·(Q_i z + q_i)
    // against a_p = ∇V·J_Φ f̃, b_p,i = ∇V·J_Φ g̃_i (J_Φ f̃ by forward mode through
    // the encoder). z is on the tape: this term only makes the model agree
    // with the plant, so it may shape Φ (unlike L_lyap, it cannot make the
    // model look more stable than the plant). Normalised by the plant's
    // mean(a_p² + Σ_i b_p,i²) on the batch, or per point with
    // `plant_relative`, held constant (detached).
    let plant_on = part == Part::Level
        && lp.alpha_plant > 0.0
        && bl > 0
        && batch.plant.len() == bl
        && batch.plant[0].len() == lifted.q.len() + 1;
    let plant_t = if plant_on {
        let nk = lifted.q.len() + 1;
        let (xm, xtans) = plant_inputs(&ctx, batch, n, nk);
        let (e, jtans) = mlp_fwd(&mut ctx, &enc_t, &xm, &xtans);
        let z = match &e0 {
            Some(e0) => {
                let shape = *e.shape();
                let z = tr2(&e)
                    - e0.retaped::<Tp>()
                        .broadcast_like::<(usize, usize), Axis<0>>(&shape);
                ctx.keep2(z)
            }
            None => e,
        };
        let mut tans = model_tangents(&mut ctx, lifted, &z, bl, nz);
        tans.extend(jtans);
        let (_, d) = clf_fwd(&mut ctx, &nets.clf, &clf_t, &z, &tans);
        // p_j = a_p² + Σ_i b_p,i² per point (constants)
        let mut pj = vec![0.0; bl];
        for dp in &d[nk..] {
            for (p, v) in pj.iter_mut().zip(dp.as_vec()) {
                *p += v * v;
            }
        }
        let mean_p = pj.iter().sum::<f64>() / bl as f64;
        let mut sq = (d[0].retaped::<Tp>() - d[nk].retaped::<Tp>()).square();
        for k in 1..nk {
            sq = sq + (d[k].retaped::<Tp>() - d[nk + k].retaped::<Tp>()).square();
        }
        if lp.plant_relative {
            // mean_j e_j / (p_j + ε), ε = PLANT_REL_FLOOR · mean p (no division by ~0)
            let floor = PLANT_REL_FLOOR * mean_p.max(1e-300);
            let w: Vec<f64> = pj.iter().map(|p| 1.0 / (bl as f64 * (p + floor))).collect();
            let w: C1 = ctx.dev.tensor_from_vec(w, (bl,));
            (sq * w).sum::<(), Axis<0>>()
        } else {
            sq.sum::<(), Axis<0>>() * (1.0 / (bl as f64 * mean_p.max(1e-12)))
        }
    } else {
        zero_t0()
    };

    let vals = [
        recons_t.as_vec()[0],
        dyn_t.as_vec()[0],
        lyap_t.as_vec()[0],
        roa_t.as_vec()[0],
    ];
    let pred_v = pred_t.as_vec()[0];
    let level_v = level_t.as_vec()[0];
    let plant_v = plant_t.as_vec()[0];
    let mut terms = LossTerms {
        total: vals.iter().zip(&lp.alpha).map(|(v, a)| v * a).sum::<f64>()
            + lp.alpha_pred * pred_v
            + lp.alpha_level * level_v,
        recons: vals[0],
        dyn_: vals[1],
        lyap: vals[2],
        roa: vals[3],
        pred: pred_v,
        level: level_v,
        plant: plant_v,
    };
    if plant_on {
        terms.total += lp.alpha_plant * plant_v;
    }
    if !grad {
        return (terms, None);
    }
    let total = recons_t * lp.alpha[0]
        + dyn_t * lp.alpha[1]
        + lyap_t * lp.alpha[2]
        + roa_t * lp.alpha[3]
        + pred_t * lp.alpha_pred
        + level_t * lp.alpha_level;
    // added only when on, so that alpha_plant = 0 leaves the tape (and the
    // weights) exactly as without the term
    let total = if plant_on {
        total + plant_t * lp.alpha_plant
    } else {
        total
    };
    let (tv, mut tape) = total.split_tape();
    for t in ctx.bank.drain(..) {
        tape = tape.merge(t);
    }
    let mut grads = tv.put_tape(tape).backward();
    // parameters that did not enter this batch's loss (e.g. the decoder when
    // there are no pairs) get a zero gradient
    let mut out = Vec::new();
    for layers in [&enc_t, &dec_t, &clf_t] {
        for l in layers.iter() {
            out.push(grads.get_or_alloc_mut(&l.w).expect("cpu alloc").to_vec());
            if let Some(b) = &l.b {
                out.push(grads.get_or_alloc_mut(b).expect("cpu alloc").to_vec());
            }
        }
    }
    (terms, Some(out))
}
