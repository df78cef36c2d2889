//! The learner: encoder Φ, decoder Φ⁻¹ and CLF V trained with dfdx (f64,
//! CPU), the bilinear lifted model `z⁺ = K_d z + Σ_i B_i z u_i` (or, with
//! [`TrainOptions::input_affine`], `z⁺ = K_d z + Σ_i (B_i z + c_i) u_i`)
//! refitted by EDMD every epoch (docs/method.md "Networks", "EDMD", "Losses").
//!
//! Choices written down here (docs/method.md leaves them open):
//! * States are scaled before the encoder, `x̃ = s ⊙ x` with
//!   `s_i = 1 / max(|x_lb,i|, |x_ub,i|)` (a scale, never a shift, so Φ(0) = 0).
//!   The decoder is trained to output x̃; on export its last (linear) layer is
//!   multiplied by `1/s` so the stored decoder outputs x. `L_recons` is
//!   therefore measured in scaled coordinates, so every state weighs the same.
//! * Encoder: tanh hidden layers; the output layer is tanh (as in the paper)
//!   when the ROA weight α4 > 0, and linear when α4 = 0: with a linear output,
//!   z is unbounded and `L_ROA = mean(‖z‖ − γ4 V)` is unbounded below
//!   (V ≥ γ‖z‖² grows faster than ‖z‖; measured on HCW: L_ROA → −7·10³ and
//!   the model ruined within 30 epochs), while a tanh output bounds z.
//!   The activation of every layer is recorded in the model file.
//! * Initialisation (docs/method.md leaves it open): Xavier-uniform weights, zero
//!   biases, then a near-identity start ([`TrainOptions::identity_init`],
//!   [`net::Net::identity_init`]): the first n lifted coordinates start as
//!   `z_i = tanh(tanh(ε x̃_i))/ε ≈ x̃_i` (ε = [`IDENTITY_INIT_GAIN`]; with a
//!   tanh output `z_i ≈ ε x̃_i`) and the decoder starts as the projection on
//!   them, so training starts from (extended) DMD on the state instead of from
//!   random features. Φ(0) = 0 is untouched (Φ = E − E(0) whatever the weights).
//!   Measured (HCW, 30 epochs): 50-step NRMSE 0.0174 from Xavier init,
//!   0.0056 from the near-identity start.
//! * Learning rate: Adam's rate decays exponentially over each
//!   [`Trainer::train`] call from `learning_rate` to
//!   `lr_final · learning_rate` (default 0.05); each call (e.g. a CEGIS round)
//!   starts again at `learning_rate`.
//!   CLF `quadratic`: the W-network has tanh hidden layers and a tanh output;
//!   CLF `mlp`: tanh hidden layers, linear scalar output. Decoder: tanh hidden,
//!   linear output.
//! * Losses (per minibatch, means over the batch):
//!   `L_recons = mean ‖x̃ − dec(Φ(x))‖²`,
//!   `L_dyn = mean ‖Φ(x_{k+1}) − K_d Φ(x_k) − Σ_i u_i B_i Φ(x_k)‖²` with K_d, B_i
//!   from the epoch's EDMD as constants (envelope theorem, see [`edmd`]);
//!   options: `+ u_i c_i` for the input-affine model, pair weights `w_k`
//!   ([`TrainOptions::dyn_relative`], the same weights in EDMD so the
//!   envelope argument holds) and an S-step roll-out
//!   ([`TrainOptions::dyn_steps`], mean over the S steps; for S > 1 the
//!   frozen-K_d gradient is no longer the exact total gradient),
//!   `L_pred = mean_j ‖x̃_{k+j} − Φ⁻¹(ẑ_j)‖²` (weight `alpha_pred`, default 0):
//!   the decoded prediction over the same windows. Why: without it the
//!   extra lifted coordinates have no reason to carry information (a zero
//!   observable is perfectly predictable), and the learned model stays at
//!   linear DMD on the state (measured: Van der Pol on [−1, 1]², 50-step
//!   NRMSE 0.10 for the network, 0.102 for EDMD on the state, 0.013 for
//!   EDMD on monomials ≤ 3),
//!   `L_lyap = mean relu(a − ū‖b‖₂ + η‖z‖²)` (for the `mlp` CLF plus
//!   `mean relu(η‖z‖² − V)`, since positivity is not built in),
//!   `L_ROA = mean(‖z‖₂ − γ4 V(z))`. `a` and `b` come from forward-mode JVPs
//!   written as tensor ops, so dfdx differentiates through them. `‖b‖` and
//!   `‖z‖` use `sqrt(· + 1e-12)` in the loss only.
//!   The pair terms run over minibatches of data pairs, the Lyapunov terms
//!   over minibatches (same size) of the Lyapunov sample set: uniform points of
//!   `R = X \ {‖x‖ < r}`, data states in R, and counterexamples added later.
//! * `L_plant` (`[loss] alpha_plant`, default 0 = off; needs the plant's f
//!   and g): on the Lyapunov points, the plant's tangents in scaled
//!   coordinates `f̃ = s ⊙ f(x)`, `g̃_i = s ⊙ g_i(x)` (f64, once per point)
//!   are pushed through the encoder by forward mode, giving the plant's
//!   `a_p = ∇V·J_Φ f̃`, `b_p,i = ∇V·J_Φ g̃_i`, and
//!   `L_plant = mean[(a − a_p)² + Σ_i (b_i − b_p,i)²] / mean(a_p² + Σ_i b_p,i²)`
//!   (the denominator detached, a constant of the batch); with
//!   `dyn_weight = "relative"` per point instead,
//!   `mean_j e_j / (p_j + ε)` with `p_j = a_p² + Σ_i b_p,i²` and
//!   `ε = 0.01 · mean p` (Van der Pol's f grows like x³, so a batch
//!   normaliser lets the stiff corners of X drive the term). z is not detached:
//!   the term makes the model agree with the plant, so it may shape Φ.
//!   It runs on the L_level tape. With `alpha_plant = 0` it is skipped
//!   entirely (the weights are the same bits as without the term).
//! * Adam (β = 0.9, 0.999, ε = 1e-8) applied by hand to the dfdx gradients.
//! * Stop-gradient at z = Φ(x) in L_lyap and L_ROA ([`LossParams::detach_encoder`],
//!   on by default): those terms train the CLF only, Φ is shaped by L_recons
//!   and L_dyn. With gradients into Φ, the CLF terms make the lifted model
//!   look more stable than the plant (the model's `a(z)` < 0 where the true
//!   undamped pendulum's ∇V·f > 0), so Sontag's u ≈ 0 there. Measured on
//!   pendulum (N = 6, α3 = 0.01, α4 = 0): closed loop 9/10 paper states and
//!   978/1000 samples converge with the stop-gradient, 6/10 and 459/1000
//!   without.
//! * Speed (docs/performance.md): the EDMD refit, the detached CLF points
//!   and the violation check encode all their states in one batched forward
//!   ([`net::Net::eval_rows`], nalgebra matrix products, rayon over chunks of rows; each
//!   state once: a pair's successor is the next pair's state); tanh values
//!   come from [`fastmath::tanh`] (branch-free, a few ulp from libm); each
//!   Adam step's loss is three dfdx tapes (pair terms, Lyapunov terms,
//!   L_level) run as rayon tasks and their gradients added in a fixed order.
//!   The trained weights are the same bits for every thread count
//!   (tests/learn_threads.rs).
//! * Stopping rule: stop at the epoch budget, or earlier when no training
//!   Lyapunov point violates `a − ū‖b‖ + η‖z‖² < 0` (and `V > 0`) and the total
//!   loss improved by less than `plateau_tol` (relative) over `patience` epochs;
//!   or between epochs when the run's shared budget stops (time limit, Ctrl-C;
//!   [`Trainer::train_within`]).

mod adam;
pub mod edmd;
pub mod eval;
mod export;
pub mod fastmath;
pub mod loss;
mod metrics;
pub mod net;
mod options;
mod origin;
pub use origin::raised_weights_candidate;
mod points;
pub mod riccati;

use adam::Adam;
pub use metrics::evaluate;
pub use options::{TrainOptions, TrainReport, IDENTITY_INIT_GAIN, LEVEL_POINTS};

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use symbolic::budget::Budget;
use symbolic::model::{EpochRecord, Model, SystemSummary};
use symbolic::nn::{Activation, Clf, LiftedModel};

use crate::data::Dataset;
use crate::sim::Plant;
use crate::spec::{ClfKind, SystemSpec};
use edmd::{EdmdError, EdmdFit};
use loss::{LiftedConsts, LossParams, LossTerms};
use net::{ClfNet, Net, Nets};

/// Errors of the learner.
#[derive(Debug, thiserror::Error)]
pub enum LearnError {
    /// The data set does not fit the spec, or is too small.
    #[error("training data: {0}")]
    Data(String),
    /// EDMD failed.
    #[error(transparent)]
    Edmd(#[from] EdmdError),
    /// Training diverged (a loss or weight became non-finite).
    #[error("training diverged at epoch {epoch}: {what} is not finite")]
    Diverged {
        /// Epoch.
        epoch: usize,
        /// What became non-finite.
        what: String,
    },
    /// `network.clf_origin = "riccati"` cannot be built for this plant.
    #[error("network.clf_origin = \"riccati\": {0} (set clf_origin = \"free\" to learn V at the origin instead)")]
    Riccati(#[from] riccati::RiccatiError),
    /// `network.clf_origin = "riccati"` needs something the spec does not give.
    #[error("network.clf_origin = \"riccati\": {0}")]
    RiccatiSetup(String),
    /// `loss.alpha_plant > 0` needs the plant's f and g.
    #[error("loss.alpha_plant: {0}; set alpha_plant = 0")]
    PlantLoss(String),
}

/// Trains Φ, Φ⁻¹, V and the lifted model on a data set.
pub struct Trainer {
    summary: SystemSummary,
    n: usize,
    m: usize,
    lifted_dim: usize,
    scale: Vec<f64>,
    r: f64,
    opts: TrainOptions,
    nets: Nets,
    pairs_x: Vec<Vec<f64>>,
    pairs_u: Vec<Vec<f64>>,
    pairs_xn: Vec<Vec<f64>>,
    /// Index of the pair that follows pair i in its trajectory.
    pairs_next: Vec<Option<usize>>,
    /// Weight of each pair in L_dyn and EDMD (mean 1; empty = all 1).
    pairs_w: Vec<f64>,
    lyap: Vec<Vec<f64>>,
    /// Points on ∂X (scaled) for L_level.
    level: Vec<Vec<f64>>,
    /// The plant (compiled f and g), when the spec gives it; used by L_plant.
    plant: Option<Plant>,
    /// The plant's scaled tangents `[f̃, g̃_1, …]` at each Lyapunov point
    /// (parallel to `lyap`), filled only while L_plant is on.
    lyap_plant: Vec<Vec<Vec<f64>>>,
    adam: Adam,
    rng: ChaCha8Rng,
    fit: Option<EdmdFit>,
    history: Vec<EpochRecord>,
    epoch: usize,
    lr_now: f64,
    /// The Riccati solution (scaled states) and its weights, when the CLF's
    /// origin term comes from the Riccati equation.
    origin_riccati: Option<riccati::WeightChoice>,
}

impl Trainer {
    /// A trainer with fresh (seeded Xavier) weights, training on `data`.
    pub fn new(spec: &SystemSpec, data: &Dataset, opts: TrainOptions) -> Result<Self, LearnError> {
        let n = spec.states.len();
        let m = spec.inputs.len();
        if data.n != n || data.m != m {
            return Err(LearnError::Data(format!(
                "data has n = {}, m = {}; the spec '{}' has n = {n}, m = {m}",
                data.n, data.m, spec.name
            )));
        }
        let net = &spec.network;
        let nz = net.lifted_dim;
        let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
        let sizes = |first: usize, hidden: &[usize], last: usize| -> Vec<usize> {
            let mut s = vec![first];
            s.extend_from_slice(hidden);
            s.push(last);
            s
        };
        let mut enc = Net::new(
            &sizes(n, &net.encoder_hidden, nz),
            !net.encoder_zero_bias,
            opts.encoder_output,
            &mut rng,
        );
        let mut dec = Net::new(
            &sizes(nz, &net.decoder_hidden, n),
            true,
            Activation::Linear,
            &mut rng,
        );
        if opts.identity_init && enc.identity_init(n, IDENTITY_INIT_GAIN) {
            dec.identity_init(n, IDENTITY_INIT_GAIN);
        }
        let clf = match net.clf_kind {
            ClfKind::Quadratic => ClfNet::Quadratic {
                origin: None,
                gamma: net.clf_gamma,
                n_w: net.clf_rows,
                net: Net::new(
                    &sizes(nz, &net.clf_hidden, net.clf_rows * nz),
                    true,
                    Activation::Tanh,
                    &mut rng,
                ),
            },
            ClfKind::Mlp => ClfNet::Mlp {
                net: Net::new(
                    &sizes(nz, &net.clf_hidden, 1),
                    true,
                    Activation::Linear,
                    &mut rng,
                ),
            },
        };
        let nets = Nets { enc, dec, clf };
        Self::with_nets(spec, data, opts, nets, rng)
    }

    /// A trainer that continues from the weights of a saved model (the
    /// Lyapunov set and Adam state start afresh).
    pub fn from_model(
        spec: &SystemSpec,
        data: &Dataset,
        opts: TrainOptions,
        model: &Model,
    ) -> Result<Self, LearnError> {
        let bias = !spec.network.encoder_zero_bias;
        let scale: Vec<f64> = model.encoder.input_scale.clone();
        let enc = Net::from_mlp(&model.encoder.net, bias);
        // undo the export scaling of the decoder's last layer
        let mut dec = Net::from_mlp(&model.decoder, true);
        if let Some(last) = dec.layers.last_mut() {
            for o in 0..last.n_out {
                for i in 0..last.n_in {
                    last.w[i * last.n_out + o] *= scale[o];
                }
                if let Some(b) = &mut last.b {
                    b[o] *= scale[o];
                }
            }
        }
        let clf = match &model.clf {
            Clf::Quadratic {
                gamma,
                n_w,
                net,
                origin,
            } => ClfNet::Quadratic {
                origin: origin.clone(),
                gamma: *gamma,
                n_w: *n_w,
                net: Net::from_mlp(net, true),
            },
            Clf::Mlp { net } => ClfNet::Mlp {
                net: Net::from_mlp(net, true),
            },
        };
        let rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x5eed);
        let mut opts = opts;
        // the saved model's form wins over the spec's
        opts.input_affine = model.lifted.is_input_affine();
        let mut t = Self::with_nets(spec, data, opts, Nets { enc, dec, clf }, rng)?;
        t.scale = scale;
        t.history = model.history.clone();
        t.epoch = model.history.last().map_or(0, |h| h.epoch + 1);
        t.refit()?;
        Ok(t)
    }

    fn with_nets(
        spec: &SystemSpec,
        data: &Dataset,
        opts: TrainOptions,
        nets: Nets,
        mut rng: ChaCha8Rng,
    ) -> Result<Self, LearnError> {
        let n = spec.states.len();
        let m = spec.inputs.len();
        if spec.x_lb.len() != n || spec.x_ub.len() != n {
            return Err(LearnError::Data(format!(
                "the spec '{}' gives no state box X and it was not taken from the data yet \
                 (SystemSpec::box_from_data)",
                spec.name
            )));
        }
        let scale = spec.state_scale();
        let (mut px, mut pu, mut pxn) = (Vec::new(), Vec::new(), Vec::new());
        let mut pnext = Vec::new();
        for (ti, tr) in data.trajectories.iter().enumerate() {
            if tr.states.len() != tr.inputs.len() + 1 {
                return Err(LearnError::Data(format!(
                    "trajectory {ti}: {} states but {} inputs (expected one more state)",
                    tr.states.len(),
                    tr.inputs.len()
                )));
            }
            for k in 0..tr.inputs.len() {
                pnext.push((k + 1 < tr.inputs.len()).then(|| px.len() + 1));
                px.push(tr.states[k].clone());
                pu.push(tr.inputs[k].clone());
                pxn.push(tr.states[k + 1].clone());
            }
        }
        if px.is_empty() {
            return Err(LearnError::Data("no (x_k, u_k, x_{k+1}) pairs".into()));
        }
        let sc = |x: &[f64]| -> Vec<f64> { x.iter().zip(&scale).map(|(a, s)| a * s).collect() };
        // Lyapunov set: uniform samples of R, then data states in R
        let mut lyap: Vec<Vec<f64>> = eval::sample_region(
            &spec.x_lb,
            &spec.x_ub,
            spec.r,
            opts.lyap_uniform,
            rng.random(),
        )
        .iter()
        .map(|x| sc(x))
        .collect();
        let in_r: Vec<&Vec<f64>> = px
            .iter()
            .filter(|x| x.iter().map(|v| v * v).sum::<f64>().sqrt() >= spec.r)
            .collect();
        if !in_r.is_empty() && opts.lyap_data > 0 {
            let step = (in_r.len() / opts.lyap_data).max(1);
            lyap.extend(
                in_r.iter()
                    .step_by(step)
                    .take(opts.lyap_data)
                    .map(|x| sc(x)),
            );
        }
        let level: Vec<Vec<f64>> =
            eval::sample_boundary(&spec.x_lb, &spec.x_ub, LEVEL_POINTS, opts.seed ^ 0x1e7e1)
                .iter()
                .map(|x| sc(x))
                .collect();
        let pairs_x: Vec<Vec<f64>> = px.iter().map(|x| sc(x)).collect();
        let pairs_w = if opts.dyn_relative {
            // δ: the excluded radius r in scaled units (rms over the axes)
            let d2 = scale.iter().map(|s| (spec.r * s).powi(2)).sum::<f64>() / n as f64;
            let raw: Vec<f64> = pairs_x
                .iter()
                .map(|x| 1.0 / (x.iter().map(|v| v * v).sum::<f64>() + d2.max(1e-12)))
                .collect();
            let mean = raw.iter().sum::<f64>() / raw.len() as f64;
            raw.iter().map(|w| w / mean).collect()
        } else {
            Vec::new()
        };
        let pairs_xn = pxn.iter().map(|x| sc(x)).collect();
        let plant = match &spec.plant {
            Some(p) => Some(Plant::new(p)),
            None if opts.loss.alpha_plant > 0.0 || opts.loss.lyap_on_plant => {
                return Err(LearnError::PlantLoss(format!(
                    "L_plant and L_lyap on the plant need the plant's f and g, which the spec '{}' does not give",
                    spec.name
                )))
            }
            None => None,
        };
        let origin_riccati = Self::origin_riccati(spec, plant.as_ref(), &scale, opts.loss.u_bar)?;
        let opts_lr = opts.learning_rate;
        let adam = Adam::new(&nets.params());
        let mut t = Trainer {
            summary: spec.summary(),
            n,
            m,
            lifted_dim: spec.network.lifted_dim,
            scale,
            r: spec.r,
            opts,
            nets,
            pairs_x,
            pairs_u: pu,
            pairs_xn,
            pairs_next: pnext,
            pairs_w,
            lyap,
            level,
            plant,
            lyap_plant: Vec::new(),
            adam,
            rng,
            fit: None,
            history: Vec::new(),
            epoch: 0,
            lr_now: opts_lr,
            origin_riccati,
        };
        t.fill_plant_tangents()?;
        t.refit()?;
        Ok(t)
    }

    /// The points on ∂X used by L_level (scaled states `s ⊙ x`).
    pub fn level_points(&self) -> &[Vec<f64>] {
        &self.level
    }

    /// The options in use.
    pub fn options(&self) -> &TrainOptions {
        &self.opts
    }

    /// Change the options (e.g. loss weights between CEGIS rounds).
    pub fn options_mut(&mut self) -> &mut TrainOptions {
        &mut self.opts
    }

    /// Number of points in the Lyapunov sample set.
    pub fn lyapunov_points(&self) -> usize {
        self.lyap.len()
    }

    /// Number of training pairs.
    pub fn pairs(&self) -> usize {
        self.pairs_x.len()
    }

    /// The latest EDMD fit.
    pub fn edmd(&self) -> &EdmdFit {
        self.fit.as_ref().expect("EDMD is fitted at construction")
    }

    /// Refit K_d, B_i by EDMD on all training pairs with the current encoder
    /// (and the CLF's Riccati origin term, when the spec asks for it).
    pub fn refit(&mut self) -> Result<&EdmdFit, LearnError> {
        self.refresh_origin_term()?;
        let e0 = self.nets.e0();
        // one batched forward over all states (both cores), not one per point
        // x_{k+1} of a pair is x_k of the next pair of its trajectory
        // (`pairs_next`), so only the trajectories' last states are encoded
        // apart: K + #trajectories rows instead of 2K
        let ends: Vec<usize> = (0..self.pairs_x.len())
            .filter(|&i| self.pairs_next[i].is_none())
            .collect();
        let nz = self.lifted_dim;
        let flat: Vec<f64> = self.pairs_x.iter().flatten().copied().collect();
        let flat_ends: Vec<f64> = ends
            .iter()
            .flat_map(|&i| self.pairs_xn[i].iter().copied())
            .collect();
        let z = self.nets.encode_rows(&flat, &e0);
        let z_ends = self.nets.encode_rows(&flat_ends, &e0);
        let mut zn = vec![0.0; z.len()];
        let mut end_row = 0;
        for (i, row) in zn.chunks_exact_mut(nz).enumerate() {
            match self.pairs_next[i] {
                Some(j) => row.copy_from_slice(&z[j * nz..(j + 1) * nz]),
                None => {
                    row.copy_from_slice(&z_ends[end_row * nz..(end_row + 1) * nz]);
                    end_row += 1;
                }
            }
        }
        let fit = edmd::fit_rows(
            &z,
            &zn,
            self.lifted_dim,
            &self.pairs_u,
            &self.pairs_w,
            self.opts.ridge,
            self.opts.input_affine,
        )?;
        self.fit = Some(fit);
        Ok(self.fit.as_ref().expect("just set"))
    }

    fn consts(&self) -> LiftedConsts {
        let fit = self.edmd();
        let lm = LiftedModel {
            k_d: fit.k_d.clone(),
            b: fit.b.clone(),
            c: fit.c.clone(),
            t: self.summary.t,
        };
        LiftedConsts {
            k_d: fit.k_d.clone(),
            b: fit.b.clone(),
            c: fit.c.clone(),
            a: lm.a_matrix(),
            q: lm.q_matrices(),
            q0: if lm.is_input_affine() {
                lm.q_offsets()
            } else {
                Vec::new()
            },
        }
    }

    /// All trainable parameters, flattened (encoder, decoder, CLF; each layer
    /// weights `(n_in, n_out)` row-major then biases).
    pub fn parameters(&self) -> Vec<f64> {
        self.nets
            .params()
            .iter()
            .flat_map(|p| p.iter().copied())
            .collect()
    }

    /// Number of encoder parameters (the first entries of [`Trainer::parameters`]).
    pub fn encoder_param_count(&self) -> usize {
        self.nets.enc.num_params()
    }

    /// Overwrite the parameters (same layout as [`Trainer::parameters`]).
    pub fn set_parameters(&mut self, flat: &[f64]) {
        let mut it = flat.iter();
        for p in self.nets.params_mut() {
            for v in p.iter_mut() {
                if let Some(x) = it.next() {
                    *v = *x;
                }
            }
        }
    }

    /// Loss terms on the given pairs and Lyapunov points (indices into the
    /// training pairs and the Lyapunov set), with loss weights `alpha`, and
    /// the dfdx gradient of `Σ α_j L_j` (layout of [`Trainer::parameters`]).
    /// K_d, B_i are the current EDMD fit, held constant.
    pub fn loss_and_gradient(
        &self,
        pairs: &[usize],
        lyap: &[usize],
        alpha: [f64; 4],
    ) -> (LossTerms, Vec<f64>) {
        let mut batch = self.batch(pairs, lyap);
        if self.needs_plant_tangents() && batch.plant.is_empty() {
            // tangents not cached yet (e.g. alpha_plant set by options_mut)
            if let Some(p) = &self.plant {
                batch.plant = batch
                    .lyap
                    .iter()
                    .map(|x| Self::plant_tangents(p, &self.scale, x))
                    .collect();
            }
        }
        let lp = LossParams {
            alpha,
            ..self.opts.loss
        };
        let (terms, g) = loss::loss(&self.nets, &self.consts(), &lp, &batch, true);
        (terms, g.expect("requested").into_iter().flatten().collect())
    }

    fn adam_step(&mut self, grads: &[Vec<f64>]) {
        self.adam.step(self.nets.params_mut(), grads, self.lr_now);
    }

    // NaN must count as a violation, hence the negated comparisons.
    #[allow(clippy::neg_cmp_op_on_partial_ord)]
    /// Fraction of the training Lyapunov set violating the margined condition
    /// `a − ū‖b‖ + η‖z‖² < 0` (or `V > η‖z‖²` for the mlp CLF).
    pub fn training_violation_fraction(&self) -> f64 {
        let c = self.consts();
        let model_clf = self.export_clf();
        let e0 = self.nets.e0();
        let lp = &self.opts.loss;
        if lp.lyap_on_plant && self.lyap_plant.len() == self.lyap.len() {
            // the plant's decrease terms ∇V·J_Φ f̃, ∇V·J_Φ g̃_i (what L_lyap trains)
            let enc = self.nets.enc.to_mlp(None);
            let bad = (0..self.lyap.len())
                .into_par_iter()
                .filter(|&i| {
                    let (e, jt) = eval::mlp_jvp(&enc, &self.lyap[i], &self.lyap_plant[i]);
                    let z: Vec<f64> = if e0.is_empty() {
                        e
                    } else {
                        e.iter().zip(&e0).map(|(a, b)| a - b).collect()
                    };
                    let (v, d) = eval::clf_jvp(&model_clf, &z, &jt);
                    let zz: f64 = z.iter().map(|t| t * t).sum();
                    let bn = d[1..].iter().map(|t| t * t).sum::<f64>().sqrt();
                    let cond = d[0] - lp.u_bar * bn + lp.eta * zz;
                    !(cond < 0.0) || !(v > 0.0)
                })
                .count();
            return bad as f64 / self.lyap.len().max(1) as f64;
        }
        let flat: Vec<f64> = self.lyap.iter().flatten().copied().collect();
        let zs = self.nets.encode_rows(&flat, &e0);
        let bad: usize = zs
            .par_chunks(self.lifted_dim * net::ROW_CHUNK)
            .map(|chunk| {
                chunk
                    .chunks_exact(self.lifted_dim)
                    .filter(|z| {
                        let (v, a, b) = eval::clf_terms(&model_clf, &c.a, &c.q, &c.q0, z);
                        let zz: f64 = z.iter().map(|t| t * t).sum();
                        let cond = a - lp.u_bar * b.iter().map(|t| t * t).sum::<f64>().sqrt()
                            + lp.eta * zz;
                        !(cond < 0.0) || !(v > 0.0)
                    })
                    .count()
            })
            .sum();
        bad as f64 / self.lyap.len().max(1) as f64
    }

    /// Train for up to `epochs` epochs from the current weights (EDMD refit at
    /// the start of every epoch and once at the end). `progress` is called
    /// after every epoch with its record.
    pub fn train(
        &mut self,
        epochs: usize,
        progress: &mut dyn FnMut(&EpochRecord),
    ) -> Result<TrainReport, LearnError> {
        self.train_within(epochs, progress, &Budget::unlimited())
    }

    /// [`Trainer::train`] that also ends, between epochs, when the run's
    /// `budget` stops (time limit, Ctrl-C): the weights are then those after
    /// the last full epoch (the initial ones if none ran), refitted by EDMD,
    /// and the report says why in `stopped`.
    pub fn train_within(
        &mut self,
        epochs: usize,
        progress: &mut dyn FnMut(&EpochRecord),
        budget: &Budget,
    ) -> Result<TrainReport, LearnError> {
        let starts = self.window_starts();
        let np = starts.len();
        if np == 0 {
            return Err(LearnError::Data(format!(
                "no trajectory has {} consecutive pairs (loss.dyn_steps)",
                self.opts.dyn_steps
            )));
        }
        self.fill_plant_tangents()?;
        let nl = self.lyap.len();
        let bs = self.opts.batch_size.max(1);
        let mut steps = np.div_ceil(bs);
        if self.opts.steps_per_epoch > 0 {
            steps = steps.min(self.opts.steps_per_epoch);
        }
        let mut last = LossTerms::default();
        let mut totals: Vec<f64> = Vec::new();
        let mut run = 0;
        let mut converged = false;
        let mut lyap_cursor = nl; // forces a shuffle first
        let mut lyap_perm: Vec<usize> = (0..nl).collect();
        let lr_final = self.opts.lr_final.clamp(1e-6, 1.0);
        let mut stopped = None;
        while run < epochs {
            if let Some(cause) = budget.stop_cause() {
                stopped = Some(cause);
                break;
            }
            let frac = if epochs > 1 {
                run as f64 / (epochs - 1) as f64
            } else {
                0.0
            };
            self.lr_now = self.opts.learning_rate * lr_final.powf(frac);
            self.refit()?;
            let consts = self.consts();
            let mut perm: Vec<usize> = starts.clone();
            shuffle(&mut perm, &mut self.rng);
            let mut acc = LossTerms::default();
            for s in 0..steps {
                let pi: Vec<usize> = perm[(s * bs) % np..].iter().take(bs).copied().collect();
                let mut li = Vec::with_capacity(bs);
                while li.len() < bs.min(nl) {
                    if lyap_cursor >= nl {
                        shuffle(&mut lyap_perm, &mut self.rng);
                        lyap_cursor = 0;
                    }
                    li.push(lyap_perm[lyap_cursor]);
                    lyap_cursor += 1;
                }
                let batch = self.batch(&pi, &li);
                let (terms, g) = loss::loss(&self.nets, &consts, &self.opts.loss, &batch, true);
                let g = g.expect("requested");
                if !terms.total.is_finite() || g.iter().flatten().any(|v| !v.is_finite()) {
                    return Err(LearnError::Diverged {
                        epoch: self.epoch,
                        what: "loss or gradient".into(),
                    });
                }
                self.adam_step(&g);
                acc.total += terms.total / steps as f64;
                acc.recons += terms.recons / steps as f64;
                acc.dyn_ += terms.dyn_ / steps as f64;
                acc.lyap += terms.lyap / steps as f64;
                acc.roa += terms.roa / steps as f64;
                acc.pred += terms.pred / steps as f64;
                acc.level += terms.level / steps as f64;
                acc.plant += terms.plant / steps as f64;
            }
            last = acc;
            let viol = self.training_violation_fraction();
            let fit = self.edmd();
            let mut losses = BTreeMap::new();
            losses.insert("total".to_string(), acc.total);
            losses.insert("recons".to_string(), acc.recons);
            losses.insert("dyn".to_string(), acc.dyn_);
            losses.insert("lyap".to_string(), acc.lyap);
            losses.insert("roa".to_string(), acc.roa);
            if self.opts.loss.alpha_pred > 0.0 {
                losses.insert("pred".to_string(), acc.pred);
            }
            if self.opts.loss.alpha_level > 0.0 {
                losses.insert("level".to_string(), acc.level);
            }
            if self.opts.loss.alpha_plant > 0.0 {
                losses.insert("plant".to_string(), acc.plant);
            }
            losses.insert("edmd_residual".to_string(), fit.residual);
            losses.insert("edmd_rank".to_string(), fit.rank as f64);
            losses.insert("edmd_condition".to_string(), fit.condition);
            losses.insert("lyap_violation".to_string(), viol);
            let rec = EpochRecord {
                epoch: self.epoch,
                losses,
            };
            progress(&rec);
            self.history.push(rec);
            self.epoch += 1;
            run += 1;
            totals.push(acc.total);
            let p = self.opts.patience;
            if viol == 0.0 && p > 0 && totals.len() > p {
                let old = totals[totals.len() - 1 - p];
                let now = acc.total;
                if (old - now) <= self.opts.plateau_tol * old.abs().max(1e-12) {
                    converged = true;
                    break;
                }
            }
        }
        let edmd = self.refit()?.clone();
        Ok(TrainReport {
            epochs: run,
            converged,
            stopped,
            last,
            edmd,
        })
    }
}

fn shuffle(v: &mut [usize], rng: &mut ChaCha8Rng) {
    for i in (1..v.len()).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
}
