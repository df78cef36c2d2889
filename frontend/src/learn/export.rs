//! The trained networks as a model file: the contents of `model.json`
//! (encoder, decoder, CLF, lifted model and the EDMD figures).

use std::collections::BTreeMap;

use symbolic::model::Model;
use symbolic::nn::{Clf, LiftedModel};

use super::net::ClfNet;
use super::Trainer;

impl Trainer {
    pub(super) fn export_clf(&self) -> Clf {
        match &self.nets.clf {
            ClfNet::Quadratic {
                gamma,
                n_w,
                net,
                origin,
            } => Clf::Quadratic {
                origin: origin.clone(),
                gamma: *gamma,
                n_w: *n_w,
                net: net.to_mlp(None),
            },
            ClfNet::Mlp { net } => Clf::Mlp {
                net: net.to_mlp(None),
            },
        }
    }

    /// The trained model as `model.json` contents (metrics: EDMD figures only;
    /// see [`evaluate`](super::evaluate) for the prediction and CLF metrics).
    pub fn model_file(&self) -> Model {
        let fit = self.edmd();
        let inv: Vec<f64> = self.scale.iter().map(|s| 1.0 / s).collect();
        let mut metrics = BTreeMap::new();
        metrics.insert("edmd_rank".to_string(), fit.rank as f64);
        metrics.insert("edmd_rows".to_string(), fit.rows as f64);
        metrics.insert(
            "edmd_condition".to_string(),
            if fit.condition.is_finite() {
                fit.condition
            } else {
                f64::MAX
            },
        );
        metrics.insert("edmd_residual".to_string(), fit.residual);
        metrics.insert("edmd_relative_residual".to_string(), fit.relative_residual);
        metrics.insert("lifted_dim".to_string(), self.lifted_dim as f64);
        metrics.insert("epochs".to_string(), self.epoch as f64);
        metrics.insert("excluded_radius".to_string(), self.r);
        metrics.insert("inputs".to_string(), self.m as f64);
        if let Some(w) = &self.origin_riccati {
            // the Riccati weights of the CLF's origin term, for the audit
            for (i, l) in w.log10_q.iter().enumerate() {
                metrics.insert(format!("riccati_log10_q{i}"), *l);
            }
        }
        Model {
            system: self.summary.clone(),
            encoder: symbolic::nn::Encoder {
                net: self.nets.enc.to_mlp(None),
                input_scale: self.scale.clone(),
            },
            decoder: self.nets.dec.to_mlp(Some(&inv)),
            clf: self.export_clf(),
            lifted: LiftedModel {
                k_d: fit.k_d.clone(),
                b: fit.b.clone(),
                c: fit.c.clone(),
                t: self.summary.t,
            },
            seed: self.opts.seed,
            metrics,
            history: self.history.clone(),
        }
    }
}
