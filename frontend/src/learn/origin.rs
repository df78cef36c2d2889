//! The plant's side of the trainer: the plant's tangents at the Lyapunov
//! points (read by L_plant and by L_lyap on the plant) and the CLF's Riccati
//! origin term from the plant's linearisation.

use crate::sim::Plant;
use crate::spec::{ClfKind, ClfOrigin, RiccatiWeights, SystemSpec};
use symbolic::model::Model;
use symbolic::nn::{Clf, Mlp};

/// States sampled in X to choose the Riccati weights.
const WEIGHT_SAMPLES: usize = 20_000;

use super::net::ClfNet;
use super::{eval, riccati, LearnError, Trainer};

impl Trainer {
    /// The plant's tangent vectors at the scaled state `xs = s ⊙ x`, in
    /// scaled coordinates: `[s ⊙ f(x), s ⊙ g_1(x), …]`, with `f = deriv(x, 0)`
    /// and `g_i = deriv(x, e_i) − f` (the plant is input-affine).
    pub(super) fn plant_tangents(plant: &Plant, scale: &[f64], xs: &[f64]) -> Vec<Vec<f64>> {
        let m = plant.m();
        let x: Vec<f64> = xs.iter().zip(scale).map(|(v, s)| v / s).collect();
        let f = plant.deriv(&x, &vec![0.0; m]);
        let mut out = Vec::with_capacity(m + 1);
        out.push(f.iter().zip(scale).map(|(v, s)| v * s).collect());
        for i in 0..m {
            let mut ei = vec![0.0; m];
            ei[i] = 1.0;
            let col = plant.deriv(&x, &ei);
            out.push(
                col.iter()
                    .zip(&f)
                    .zip(scale)
                    .map(|((c, f), s)| (c - f) * s)
                    .collect(),
            );
        }
        out
    }

    /// Bring the plant tangents of the Lyapunov points up to date when
    /// L_plant is on (they are constants per point, computed once).
    pub(super) fn fill_plant_tangents(&mut self) -> Result<(), LearnError> {
        if !self.needs_plant_tangents() {
            return Ok(());
        }
        let Some(plant) = &self.plant else {
            return Err(LearnError::PlantLoss(
                "L_plant and L_lyap on the plant need the plant's f and g, which the spec does not give".into(),
            ));
        };
        for x in &self.lyap[self.lyap_plant.len()..] {
            self.lyap_plant
                .push(Self::plant_tangents(plant, &self.scale, x));
        }
        Ok(())
    }

    /// Whether a loss term reads the plant's tangents (L_plant, or L_lyap on the plant).
    pub(super) fn needs_plant_tangents(&self) -> bool {
        self.opts.loss.alpha_plant > 0.0 || self.opts.loss.lyap_on_plant
    }

    /// The Riccati solution `P` of the scaled linearisation for the origin
    /// term, with its weights chosen as the spec asks, if it asks for the
    /// term. The weights depend on the spec alone (fixed sample seed), not on
    /// the training seed or the encoder, so they are chosen once.
    pub(super) fn origin_riccati(
        spec: &SystemSpec,
        plant: Option<&Plant>,
        scale: &[f64],
        u_bar: f64,
    ) -> Result<Option<riccati::WeightChoice>, LearnError> {
        if spec.network.clf_origin != ClfOrigin::Riccati {
            return Ok(None);
        }
        if spec.network.clf_kind != ClfKind::Quadratic {
            return Err(LearnError::RiccatiSetup(
                "needs network.clf = \"quadratic\"".into(),
            ));
        }
        let plant_ir = spec
            .require_plant("the Riccati origin term")
            .map_err(|e| LearnError::RiccatiSetup(format!("{e}; set clf_origin = \"free\"")))?;
        let (a_s, b_s) = riccati::scaled_linearisation(&plant_ir.linearisation(), scale);
        let choice = match spec.network.riccati_weights {
            RiccatiWeights::Bryson => {
                let p = riccati::bryson_care(&a_s, &b_s, u_bar)?;
                riccati::WeightChoice {
                    log10_q: vec![0.0; scale.len()],
                    p,
                    fraction: f64::NAN,
                    bryson_fraction: f64::NAN,
                    samples: 0,
                }
            }
            RiccatiWeights::Sampled => {
                // the trainer's compiled plant when it has one (it does
                // whenever the spec gives f and g)
                let compiled;
                let plant = match plant {
                    Some(p) => p,
                    None => {
                        compiled = Plant::new(plant_ir);
                        &compiled
                    }
                };
                let samples = Self::weight_samples(spec, plant, scale, u_bar);
                riccati::choose_weights(&a_s, &b_s, &samples)?
            }
        };
        Ok(Some(choice))
    }

    /// States sampled uniformly in X (a fixed seed) and the plant there.
    pub(super) fn weight_samples(
        spec: &SystemSpec,
        plant: &Plant,
        scale: &[f64],
        u_bar: f64,
    ) -> riccati::PlantSamples {
        let xs = eval::sample_region(&spec.x_lb, &spec.x_ub, 0.0, WEIGHT_SAMPLES, 0x051c_ca71);
        let outside = xs
            .iter()
            .map(|x| x.iter().map(|v| v * v).sum::<f64>().sqrt() >= spec.r)
            .collect();
        let sc = |x: &[f64]| -> Vec<f64> { x.iter().zip(scale).map(|(a, s)| a * s).collect() };
        let xs: Vec<Vec<f64>> = xs.iter().map(|x| sc(x)).collect();
        let tangents = xs
            .iter()
            .map(|x| Self::plant_tangents(plant, scale, x))
            .collect();
        riccati::PlantSamples {
            xs,
            tangents,
            outside,
            x_lo: sc(&spec.x_lb),
            x_hi: sc(&spec.x_ub),
            scale: scale.to_vec(),
            r: spec.r,
            u_bar,
        }
    }

    /// How the Riccati origin term's weights were chosen (`None` without the term).
    pub fn origin_weights(&self) -> Option<&riccati::WeightChoice> {
        self.origin_riccati.as_ref()
    }

    /// Recompute the CLF's Riccati origin term for the current encoder:
    /// `P` of the scaled linearisation `Ã = S A S⁻¹`, `B̃ = S B`, carried
    /// through `J = E′(0)` (z = E(x̃) − E(0), x̃ = S x).
    pub(super) fn refresh_origin_term(&mut self) -> Result<(), LearnError> {
        let Some(choice) = &self.origin_riccati else {
            return Ok(());
        };
        let j = encoder_jacobian(&self.nets.enc.to_mlp(None), self.n);
        let p = &choice.p;
        if let ClfNet::Quadratic { gamma, origin, .. } = &mut self.nets.clf {
            *origin = Some(riccati::origin_term(&j, p, *gamma)?);
        }
        Ok(())
    }
}

/// `J = E′(0)` (N × n) of the encoder network E (on scaled states).
fn encoder_jacobian(enc: &Mlp, n: usize) -> nalgebra::DMatrix<f64> {
    let units: Vec<Vec<f64>> = (0..n)
        .map(|i| (0..n).map(|k| f64::from(u8::from(i == k))).collect())
        .collect();
    let (_, cols) = eval::mlp_jvp(enc, &vec![0.0; n], &units);
    nalgebra::DMatrix::from_fn(enc.output_dim(), n, |r, c| cols[c][r])
}

/// A quadratic CLF candidate beside the trained ones: `model`'s Φ with the
/// CLF's learned term off and its Riccati origin term solved with the wider
/// weight search [`riccati::raised_weights`] (`chosen`: the trainer's
/// weights, [`Trainer::origin_weights`], whose quadratic the run already
/// tries). `None` when the model's CLF has no Riccati origin term, the spec
/// gives no plant, or the wider search does not clearly beat `chosen` on the
/// same samples. The weights depend on the spec alone (the samples have a
/// fixed seed); M on the model's Φ′(0).
pub fn raised_weights_candidate(
    spec: &SystemSpec,
    model: &Model,
    u_bar: f64,
    chosen: &riccati::WeightChoice,
) -> Result<Option<(riccati::WeightChoice, Clf)>, LearnError> {
    let Some(plant_ir) = &spec.plant else {
        return Ok(None);
    };
    let Some(Clf::Quadratic {
        gamma,
        n_w,
        net,
        origin: Some(_),
    }) = model.clf.origin_term_only()
    else {
        return Ok(None);
    };
    let scale = &model.encoder.input_scale;
    let plant = Plant::new(plant_ir);
    let samples = Trainer::weight_samples(spec, &plant, scale, u_bar);
    let (a_s, b_s) = riccati::scaled_linearisation(&plant_ir.linearisation(), scale);
    let Some(choice) = riccati::raised_weights(&a_s, &b_s, &samples, chosen)? else {
        return Ok(None);
    };
    let j = encoder_jacobian(&model.encoder.net, scale.len());
    let origin = riccati::origin_term(&j, &choice.p, gamma)?;
    let clf = Clf::Quadratic {
        gamma,
        n_w,
        net,
        origin: Some(origin),
    };
    Ok(Some((choice, clf)))
}
