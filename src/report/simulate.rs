//! `koopcert simulate --controller`: closed-loop runs of a trained model's
//! controller on the true plant, summarised, written as CSV and drawn.

use std::path::Path;

use anyhow::Context as _;
use frontend::closed_loop::{check_fit, sample_states, simulate, Controller, Run};
use frontend::sim::Plant;
use symbolic::model::Model;

use super::closed_loop::{closed_loop_figures, law_short_name, study, study_summaries};

/// `koopcert simulate SYSTEM --controller model.json`: closed-loop runs from
/// `x0` (if given), else from `samples` states over X (default: the paper's
/// 10), printed as a summary; with `out`, all trajectories go to `out` as CSV
/// (without it the runs are only summarised, through the batched tapes, and
/// not kept), figures to `plots`. `law_scale`: `--law-scale`, else the
/// run's σ beside the model ([`crate::cmd::law_scale_for_model`]).
#[allow(clippy::too_many_arguments)]
pub fn simulate_closed_loop(
    spec: &frontend::spec::SystemSpec,
    model_path: &Path,
    x0: &[f64],
    samples: Option<usize>,
    steps: usize,
    seed: Option<u64>,
    law: symbolic::plant::ControlLaw,
    law_scale: Option<f64>,
    out: Option<&Path>,
    plots: Option<&Path>,
) -> anyhow::Result<()> {
    let (model, model_bytes) = koopcert_io::load_model(model_path)?;
    let (law_scale, from) =
        crate::cmd::law_scale_for_model(law_scale, (model_path, &model_bytes), law)?;
    if let Some(from) = from {
        eprintln!("note: {from}");
    }
    let plant = Plant::new(spec.require_plant("closed-loop simulation")?);
    check_fit(&model, &plant)?;
    anyhow::ensure!(steps > 0, "--steps must be at least 1");
    if model.system.name != spec.name {
        eprintln!(
            "warning: the model was trained for '{}', simulating '{}'",
            model.system.name, spec.name
        );
    }
    let ctrl = Controller::for_law(&model, law)?.with_law_scale(law_scale);
    let seed = seed.unwrap_or(model.seed);
    let x0s = if !x0.is_empty() {
        anyhow::ensure!(
            x0.len() == spec.n(),
            "--x0 has {} values, expected n = {}",
            x0.len(),
            spec.n()
        );
        vec![x0.to_vec()]
    } else {
        sample_states(&spec.x_lb, &spec.x_ub, samples.unwrap_or(10), seed)
    };
    let r_goal = model.system.r;
    let law_text = law.describe();
    if out.is_none() && x0s.len() > 20 {
        // no trajectories asked for: summaries only (the figures need runs)
        let st = study_summaries(&plant, &ctrl, &x0s, steps, spec.t, r_goal, None);
        println!(
            "closed loop of {} under {} ({law_text}, seed {seed}): {}",
            spec.name,
            model_path.display(),
            st.summary
        );
        if plots.is_some() {
            let runs: Vec<Run> = x0s
                .iter()
                .take(20)
                .map(|x| simulate(&plant, &ctrl, x, steps, spec.t, r_goal))
                .collect();
            write_sim_figures(plots, &model, &ctrl, &runs, r_goal, law)?;
        }
        return Ok(());
    }
    let st = study(&plant, &ctrl, &x0s, steps, spec.t, r_goal);
    if let Some(out) = out {
        let data = frontend::data::Dataset {
            n: spec.n(),
            m: spec.m(),
            trajectories: st
                .runs
                .iter()
                .map(|r| frontend::data::Trajectory {
                    states: r.x.clone(),
                    inputs: r.u.clone(),
                })
                .collect(),
        };
        data.write_csv(out)
            .context("cannot write the trajectories")?;
    }
    println!(
        "closed loop of {} under {} ({law_text}, seed {seed}): {}",
        spec.name,
        model_path.display(),
        st.summary
    );
    if st.runs.len() <= 20 {
        for (k, r) in st.runs.iter().enumerate() {
            let x0: Vec<String> = r.x[0].iter().map(|v| format!("{v:.3}")).collect();
            let xe: Vec<String> =
                r.x.last()
                    .map(|x| x.iter().map(|v| format!("{v:.2e}")).collect())
                    .unwrap_or_default();
            println!(
                "  run {:>2} from [{}]: {} (final [{}], max |u| {:.3})",
                k + 1,
                x0.join(", "),
                match r.settled_at {
                    Some(s) => format!("settled at {:.3} s", s as f64 * spec.t),
                    None if r.diverged => "diverged".to_string(),
                    None => "did not settle".to_string(),
                },
                xe.join(", "),
                r.max_abs_u()
            );
        }
    }
    if let Some(out) = out {
        println!("wrote {}", out.display());
    }
    let runs: Vec<Run> = st.runs.iter().take(20).cloned().collect();
    write_sim_figures(plots, &model, &ctrl, &runs, r_goal, law)
}

/// The figures of `koopcert simulate --plots DIR` (when `plots` is given).
fn write_sim_figures(
    plots: Option<&Path>,
    model: &Model,
    ctrl: &Controller,
    runs: &[Run],
    r_goal: f64,
    law: symbolic::plant::ControlLaw,
) -> anyhow::Result<()> {
    if let Some(dir) = plots {
        let pngs = closed_loop_figures(
            dir,
            model,
            ctrl,
            runs,
            r_goal,
            law_short_name(law),
            None,
            &[],
        )?;
        for p in pngs {
            println!("wrote {} (and .svg)", p.display());
        }
    }
    Ok(())
}
