//! The data-evidence section of the run report: what the held-out data show
//! (prediction error by region, W along the logged transitions).

use std::fmt::Write as _;

use frontend::evidence::DataEvidence;

/// The report's section on what the held-out data show (computed by
/// `frontend::evidence`).
pub fn evidence_markdown(ev: &DataEvidence) -> String {
    let f = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.3e}"));
    let pct = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{:.1} %", 100.0 * v));
    let mut s = String::new();
    let _ = writeln!(s, "\n## What the held-out data show\n");
    let _ = writeln!(
        s,
        "{} held-out trajectories ({:.0} % of the data's trajectories, chosen by a shuffle seeded \
         with {}), not used for training.\n",
        ev.held_out_trajectories,
        100.0 * ev.held_out_fraction,
        ev.split_seed
    );
    let p = &ev.prediction;
    let h = p.horizon;
    let _ = writeln!(s, "### Held-out prediction error by region\n");
    let _ = writeln!(
        s,
        "Regions are shells of ρ(x) = max_i |x_i| / max(|x_lb,i|, |x_ub,i|) (0 at the origin, 1 on \
         the farthest face of X); a prediction belongs to the shell of its start x_k. The lifted \
         model is rolled from Φ(x_k) under the logged inputs and decoded; NRMSE = sqrt((1/n) Σ_i \
         MSE_i / Var_i) with Var_i over all held-out states (one normalisation for every region).\n"
    );
    let _ = writeln!(
        s,
        "| region | 1-step starts | 1-step NRMSE | {h}-step starts | {h}-step NRMSE |\n|---|---|---|---|---|"
    );
    for r in &p.regions {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} |",
            r.label(),
            r.one_step.starts,
            f(r.one_step.nrmse),
            r.multi_step.starts,
            f(r.multi_step.nrmse)
        );
    }
    let _ = writeln!(
        s,
        "| all | {} | {} | {} | {} |\n",
        p.one_step.starts,
        f(p.one_step.nrmse),
        p.multi_step.starts,
        f(p.multi_step.nrmse)
    );
    let w = &ev.w;
    let _ = writeln!(
        s,
        "### Decrease of W = V∘Φ along held-out logged transitions\n"
    );
    let _ = writeln!(
        s,
        "Over the {} held-out transitions (x_k, u_k, x_(k+1)) with x_k in R (X without the ball \
         ‖x‖ < r; {} others left out), under their logged inputs; the predicted ΔW is \
         V(ẑ) − V(Φ(x_k)) with ẑ one lifted step from Φ(x_k) under u_k, the measured ΔW is \
         W(x_(k+1)) − W(x_k).\n",
        w.transitions, w.excluded
    );
    let _ = writeln!(s, "| figure | value |\n|---|---|");
    let rows = [
        ("W(x_(k+1)) < W(x_k), measured", pct(w.measured_decrease)),
        ("ΔW < 0, predicted by the model", pct(w.predicted_decrease)),
        ("sign of ΔW agrees", pct(w.sign_agreement)),
        (
            "correlation of predicted and measured ΔW",
            w.correlation.map_or("–".into(), |v| format!("{v:.4}")),
        ),
        ("mean abs error of the predicted ΔW", f(w.mean_abs_error)),
        ("mean abs measured ΔW (scale)", f(w.mean_abs_measured)),
    ];
    for (figure, value) in rows {
        let _ = writeln!(s, "| {figure} | {value} |");
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "The logged inputs are not the controller's, so W need not decrease along them; the \
         comparison shows how well the model predicts W's change, which is what the lifted-model \
         certificate relies on."
    );
    s
}
