//! Quality metrics of a trained model, stored into `model.metrics`.

use symbolic::model::Model;

use super::eval;
use crate::data::Dataset;

/// Quality metrics of a model, stored into `model.metrics`:
/// `nrmse_1step`, `nrmse_50step` on `held_out` (see
/// [`eval::prediction_nrmse`]), and over `points` seeded uniform samples of R
/// the fractions `clf_violation` (either condition), `clf_decrease_violation`,
/// `clf_positivity_violation` and the worst `(a − ū‖b‖)/‖z‖²`; on the same
/// points, the agreement of the model's `a`, `b` with the true plant's
/// ([`eval::plant_agreement`]): `plant_a_rel_err`, `plant_b_rel_err`,
/// `plant_a_positive`, `model_a_positive`, `plant_a_sign_agreement` and
/// `plant_clf_violation` (the CLF condition checked on the plant).
pub fn evaluate(model: &mut Model, held_out: &Dataset, points: usize, seed: u64) {
    let s = &model.system;
    let xs = eval::sample_region(&s.x_lb, &s.x_ub, s.r, points, seed);
    let rep = eval::clf_violations(&model.encoder, &model.clf, &model.lifted, s.u_bar, &xs);
    let mut put = |k: &str, v: f64| {
        model.metrics.insert(k.to_string(), v);
    };
    put("clf_points", rep.points as f64);
    put("clf_violation", rep.any);
    put("clf_decrease_violation", rep.decrease);
    put("clf_positivity_violation", rep.positivity);
    put("clf_worst_decrease_ratio", rep.worst_decrease);
    // the same points on the true plant (chain rule through Φ), when the
    // model's spec rebuilds
    if let Ok((_, plant)) = crate::closed_loop::plant_of_model(model) {
        let s = &model.system;
        let ag = eval::plant_agreement(
            &model.encoder,
            &model.clf,
            &model.lifted,
            &plant,
            s.u_bar,
            &xs,
        );
        let mut put = |k: &str, v: f64| {
            model.metrics.insert(k.to_string(), v);
        };
        put("plant_a_rel_err", ag.a_rel_err);
        put("plant_b_rel_err", ag.b_rel_err);
        put("plant_a_positive", ag.plant_a_positive);
        put("model_a_positive", ag.model_a_positive);
        put("plant_a_sign_agreement", ag.a_sign_agreement);
        put("plant_clf_violation", ag.plant_violation);
    }
    let one = eval::prediction_nrmse(model, held_out, 1, 1);
    let fifty = eval::prediction_nrmse(model, held_out, 50, 5);
    if let Some(v) = one {
        model.metrics.insert("nrmse_1step".into(), v);
    }
    if let Some(v) = fifty {
        model.metrics.insert("nrmse_50step".into(), v);
    }
}
