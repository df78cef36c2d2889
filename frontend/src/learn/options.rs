//! The trainer's options (from the spec, with our defaults for the rest) and
//! the report of one training call.

use symbolic::budget::StopCause;

use super::edmd::EdmdFit;
use symbolic::nn::Activation;

use super::loss::{LossParams, LossTerms};
use crate::spec::SystemSpec;

/// Input gain ε of the near-identity encoder initialisation (see
/// [`Net::identity_init`](super::net::Net::identity_init)): `tanh(ε x̃)/ε` deviates from `x̃` by < 0.4 % on |x̃| ≤ 1.
pub const IDENTITY_INIT_GAIN: f64 = 0.1;

/// Points on ∂X used by L_level (sampled once per trainer, seeded).
pub const LEVEL_POINTS: usize = 256;

/// Options of the trainer (defaults from the spec; the rest are ours).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainOptions {
    /// Epoch budget of one [`Trainer::train`](super::Trainer::train) call made by the CLI.
    pub epochs: usize,
    /// Minibatch size (pairs, and Lyapunov points).
    pub batch_size: usize,
    /// Adam learning rate.
    pub learning_rate: f64,
    /// EDMD ridge λ (relative to the mean Gram matrix).
    pub ridge: f64,
    /// Seed for initialisation, minibatches and Lyapunov samples.
    pub seed: u64,
    /// Loss weights and parameters.
    pub loss: LossParams,
    /// Uniform samples of R in the Lyapunov set.
    pub lyap_uniform: usize,
    /// Data states (in R) added to the Lyapunov set (at most).
    pub lyap_data: usize,
    /// Stopping rule: epochs over which the loss must have plateaued.
    pub patience: usize,
    /// Stopping rule: relative improvement counted as a plateau.
    pub plateau_tol: f64,
    /// Max Adam steps per epoch (0 = one pass over the pairs).
    pub steps_per_epoch: usize,
    /// Activation of the encoder's output layer (hidden layers are tanh).
    pub encoder_output: Activation,
    /// Initialise the encoder so that its first `n` outputs are ≈ the scaled
    /// state (needs every encoder width ≥ n, and a linear output layer).
    pub identity_init: bool,
    /// Learning rate at the end of a [`Trainer::train`](super::Trainer::train) call, as a fraction
    /// of `learning_rate` (exponential decay over the call; 1 = constant).
    pub lr_final: f64,
    /// Fit the input-affine lifted model `z⁺ = K_d z + Σ_i (B_i z + c_i) u_i`
    /// (spec `network.input_affine`) instead of the pure bilinear one.
    pub input_affine: bool,
    /// Prediction steps S of L_dyn (spec `loss.dyn_steps`; 1 = one-step).
    pub dyn_steps: usize,
    /// Relative weighting of L_dyn and EDMD (spec `loss.dyn_weight`).
    pub dyn_relative: bool,
}

impl TrainOptions {
    /// Options from a spec's `[loss]` and `[training]` sections.
    pub fn from_spec(spec: &SystemSpec) -> Self {
        let l = &spec.loss;
        let t = &spec.training;
        let lyap_on_plant = l.clf_on_plant.unwrap_or(spec.plant.is_some());
        TrainOptions {
            epochs: t.epochs,
            batch_size: t.batch_size.max(1),
            learning_rate: t.learning_rate,
            ridge: t.ridge,
            seed: t.train_seed,
            loss: LossParams {
                alpha: [l.recons, l.dynamics, l.lyap, l.roa],
                alpha_pred: l.pred,
                alpha_level: l.level,
                alpha_plant: l.plant,
                plant_relative: l.dyn_relative,
                eta: l.eta,
                gamma4: l.gamma4,
                u_bar: spec.u_bar,
                detach_encoder: true,
                lyap_on_plant,
                // asked where the closed-loop level set can reach, when that
                // certificate is the target
                lyap_in_level: l.lyap_in_level.unwrap_or(lyap_on_plant),
            },
            lyap_uniform: 4000,
            lyap_data: 2000,
            patience: 100,
            plateau_tol: 1e-4,
            steps_per_epoch: 0,
            // a linear output makes L_ROA = mean(‖z‖ − γ4 V) unbounded below
            // (V grows like ‖z‖²), so it is used only without the ROA term
            encoder_output: if l.roa == 0.0 {
                Activation::Linear
            } else {
                Activation::Tanh
            },
            identity_init: true,
            lr_final: 0.05,
            input_affine: spec.network.input_affine,
            dyn_steps: l.dyn_steps.max(1),
            dyn_relative: l.dyn_relative,
        }
    }
}

/// Outcome of one [`Trainer::train`](super::Trainer::train) call.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainReport {
    /// Epochs run in this call.
    pub epochs: usize,
    /// Whether the stopping rule ended the call before the budget.
    pub converged: bool,
    /// Why the run's budget ended the call before its epochs, if it did
    /// ([`Trainer::train_within`](super::Trainer::train_within); the weights are those after the last full epoch).
    pub stopped: Option<StopCause>,
    /// Final loss terms (means over the last epoch).
    pub last: LossTerms,
    /// Final EDMD fit (refitted after the last step).
    pub edmd: EdmdFit,
}
