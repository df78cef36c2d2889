//! The run report (`report.md` in a run folder) and the closed-loop runs
//! behind it and behind `koopcert simulate --controller`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use emit::escape::{md_cell_code, md_code, md_text};
use frontend::closed_loop::{check_fit, sample_states, spec_of_model, Controller, Summary};
use frontend::evidence::DataEvidence;
use frontend::sim::Plant;
use symbolic::model::Model;

mod certificate;
mod closed_loop;
mod diagnosis;
mod evidence;
mod simulate;

pub use certificate::{
    certificate_head, certificate_markdown_of, closed_loop_markdown, crate_certificate_summary,
    crate_certificate_summary_of_file, ReportCertificate, HEADLINE_TITLE, LIFTED_TITLE,
};
pub use simulate::simulate_closed_loop;

use closed_loop::{
    closed_loop_figures, law_short_name, recheck, roa_study, starts_that_fit, study,
    study_summaries, Recheck, RoaStudy, Study, SummaryStudy, FINER_HOLD, LONGER_HORIZON,
};
use diagnosis::run_diagnosis;
use evidence::evidence_markdown;

/// Random initial states over X in the run report (issue 6 asks for 1000).
pub const DEFAULT_REPORT_SAMPLES: usize = 1000;

/// At most this many random initial states in the report of a run that was
/// stopped early (`--time-limit`, Ctrl-C), so the outputs follow the stop
/// within seconds. Measured on the pendulum just after its first epochs
/// (release, 2 busy cores): the report takes 0.6 s with 1 start, 1.1 s with
/// 25, 3.9 s with 100 (and the 1000 of a full report about 25 s in debug).
pub const STOPPED_REPORT_SAMPLES: usize = 25;

/// What [`write_run_artifacts`] returns: the run's diagnosis (if any), the
/// wall-clock seconds of the report's parts and the lines of the closed-loop
/// study for the run's terminal summary (empty without a certified level).
pub type ReportOutcome = (
    Option<frontend::diagnosis::Diagnosis>,
    Vec<(String, f64)>,
    Vec<String>,
);

/// The closed-loop part of a report: the two studies, the figures and the
/// certified level they are compared with.
struct ClosedLoopPart {
    paper: Study,
    wide: SummaryStudy,
    figs: Vec<PathBuf>,
    level: Option<(f64, f64)>,
    /// The starts inside Ω_c that misbehaved under the hold at T, run again
    /// with a [`FINER_HOLD`]× faster hold: `(how many, their study)`.
    finer: Option<(usize, RoaStudy)>,
    /// The starts inside Ω_c that stayed in Ω_c but had not reached
    /// Ω_(c_r) by the horizon, run [`LONGER_HORIZON`]× longer at the same
    /// hold: `(how many, their study)`.
    longer: Option<(usize, RoaStudy)>,
    /// The two re-runs above were skipped: the run's time was up.
    rechecks_skipped: bool,
    law: symbolic::plant::ControlLaw,
    law_name: &'static str,
    /// σ of the law (1: the formula itself).
    law_scale: f64,
    dt: f64,
    horizon: f64,
}

/// The closed-loop CEGIS loop of a run, for the report's rounds table.
#[derive(Clone, Debug)]
pub struct CegisRounds<'a> {
    /// One entry per round, in order.
    pub rounds: &'a [verify::cegis::ClosedLoopRound],
    /// Why the loop ended.
    pub ended: verify::cegis::LoopEnd,
    /// Which model was shipped, in words (a trained round or a post-loop
    /// candidate built from one).
    pub shipped: String,
}

/// The rounds as a Markdown table (verdicts, level, ROA, counterexamples and
/// where they lie) and the line saying why the loop ended.
fn rounds_markdown(r: &CegisRounds<'_>) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "### CEGIS rounds\n\nCounterexamples as near the ball (‖x‖ ≤ 2r) / near the boundary of X / inside.\n\n\
         | round | lifted model | its counterexamples | closed loop | level c | certified ROA | its counterexamples |\n\
         |---|---|---|---|---|---|---|"
    );
    for round in r.rounds {
        let l = &round.lifted;
        let [a, b, c] = l.places;
        let [d, e, f] = round.places;
        let _ = writeln!(
            s,
            "| {} | {} | {} ({a} / {b} / {c}) | {} | {} | {:.2} % | {} ({d} / {e} / {f}) |",
            l.round,
            l.verdict.name(),
            l.counterexamples,
            round.verdict.name(),
            round.c.map_or("–".into(), |c| format!("{c:.4e}")),
            round.roa_percent,
            round.counterexamples,
        );
    }
    let _ = writeln!(
        s,
        "\nThe loop ended after round {}: {}. Shipped: {}.\n",
        r.rounds.len().saturating_sub(1),
        r.ended.describe(),
        md_text(&r.shipped)
    );
    s
}

/// Write the run's report artefacts into `dir`: closed-loop runs from the
/// paper-style 10 random initial states (seeded by the model's seed) and
/// `samples` more over X (horizon: the spec's `closed_loop_horizon`) when the
/// model's spec gives the plant (a data-only spec has none: the report says
/// so), the figures (PNG + SVG), the training curves, and `report.md` with
/// the certificate verdict (if `cert` gives a `certificate.json`'s path and
/// JSON: a run passes the certificate it wrote, not a re-read), training
/// curves, model error, what the held-out data show (`evidence`, if given:
/// prediction error by region, W along the logged transitions), the
/// wall-clock `timings` of the run's steps (a table, omitted when empty) and
/// closed-loop figures. With `controller` (the run's compiled artifact's),
/// the closed loop runs exactly what the crate prints, without another egg run.
/// Returns the diagnosis (see below) and the wall-clock seconds of its own
/// parts (closed loop, figures, the whole report) for `timings.json`.
/// With `time_left` (what the run's `--time-limit` leaves), the closed-loop
/// study runs as many of the `samples` random starts as fit in it.
#[allow(clippy::too_many_arguments)]
pub fn write_run_artifacts(
    dir: &Path,
    model: &Model,
    controller: Option<&symbolic::controller::ControllerIr>,
    cert: Option<ReportCertificate<'_>>,
    samples: usize,
    timings: &[(String, f64)],
    evidence: Option<&DataEvidence>,
    rounds: Option<CegisRounds<'_>>,
    time_left: Option<std::time::Duration>,
) -> anyhow::Result<ReportOutcome> {
    let start = std::time::Instant::now();
    let deadline = time_left.map(|t| start + t);
    let mut parts: Vec<(String, f64)> = Vec::new();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let sys = &model.system;
    let spec = spec_of_model(model)?;
    // the closed-loop section of the certificate names the deployed law and Ω_c
    let cert_json = cert.map(|c| (c.path, c.head));
    let stopped: Option<verify::certificate::StopRecord> = match cert_json
        .as_ref()
        .and_then(|(p, v)| v.get("stopped").map(|st| (p, st)))
    {
        Some((p, st)) => Some(
            serde_json::from_value(st.clone())
                .with_context(|| format!("{}: field `stopped`", p.display()))?,
        ),
        None => None,
    };
    // a stopped run's report follows the stop within seconds
    let requested = samples;
    let mut samples = if stopped.is_some() {
        samples.min(STOPPED_REPORT_SAMPLES)
    } else {
        samples
    };
    let closed = cert.and_then(|c| c.closed_loop);
    let r_goal = sys.r;
    let diagnosis = run_diagnosis(model, controller, &spec, cert_json, closed)?;
    let failures: Vec<Vec<f64>> = diagnosis
        .as_ref()
        .map(|(_, d)| d.points.iter().map(|p| p.point.x.clone()).collect())
        .unwrap_or_default();
    let closed_part = match &spec.plant {
        None => None,
        Some(plant_ir) => {
            let plant = Plant::new(plant_ir);
            check_fit(model, &plant)?;
            let law = closed
                .as_ref()
                .map_or(symbolic::plant::ControlLaw::LinSontag, |c| c.law);
            let law_name = law_short_name(law);
            let ctrl = match controller {
                Some(ir) => Controller::from_ir(ir, law.bounded()),
                None => Controller::for_law(model, law)?,
            }
            .with_law_scale(closed.as_ref().and_then(|c| c.law_scale).unwrap_or(1.0));
            let dt = spec.t;
            let horizon = spec.closed_loop_horizon;
            let steps = (horizon / dt).ceil() as usize;
            let t = std::time::Instant::now();
            let x0s = sample_states(&sys.x_lb, &sys.x_ub, 10, model.seed);
            let paper = study(&plant, &ctrl, &x0s, steps, dt, r_goal);
            let level = closed
                .as_ref()
                .filter(|c| c.verdict == verify::VerdictKind::Proved)
                .and_then(|c| c.c.map(|l| (l, c.c_r)));
            let mut wide_x0 = sample_states(&sys.x_lb, &sys.x_ub, samples, model.seed ^ 0x5eed);
            let wide = match deadline {
                // under the run's time limit: a pilot of the first starts
                // gives the rate, and as many more run as fit in the time
                // left (the first `samples` of the same seeded stream); the
                // report says how many ran
                Some(d) if samples > STOPPED_REPORT_SAMPLES => {
                    let tp = std::time::Instant::now();
                    let (head, tail) = wide_x0.split_at(STOPPED_REPORT_SAMPLES);
                    let pilot = study_summaries(&plant, &ctrl, head, steps, dt, r_goal, level);
                    let per_start = tp.elapsed().as_secs_f64() / head.len() as f64;
                    let left = d.saturating_duration_since(std::time::Instant::now());
                    let fit = starts_that_fit(
                        samples,
                        per_start,
                        left.as_secs_f64() + per_start * head.len() as f64,
                    );
                    let rest = &tail[..fit - head.len()];
                    let more = study_summaries(&plant, &ctrl, rest, steps, dt, r_goal, level);
                    let mut runs = pilot.runs;
                    runs.extend(more.runs);
                    samples = fit;
                    wide_x0.truncate(fit);
                    let summary = Summary::of_summaries(&runs, dt, steps, r_goal);
                    SummaryStudy { runs, summary }
                }
                _ => study_summaries(&plant, &ctrl, &wide_x0, steps, dt, r_goal, level),
            };
            parts.push((
                format!("report: closed loop (10 + {samples} starts × {steps} steps)"),
                t.elapsed().as_secs_f64(),
            ));
            // the re-runs of the misbehaving and the slow starts (up to 200
            // each, 10× the steps): skipped once the run's time is up
            let t = std::time::Instant::now();
            let late =
                stopped.is_some() || deadline.is_some_and(|d| std::time::Instant::now() >= d);
            let rerun = |kind| {
                let runs = &wide.runs;
                (!late)
                    .then(|| {
                        recheck(
                            kind, &plant, &ctrl, &wide_x0, runs, steps, dt, r_goal, level,
                        )
                    })
                    .flatten()
            };
            let (finer, longer) = (rerun(Recheck::FinerHold), rerun(Recheck::LongerHorizon));
            parts.push((
                "report: faster-hold and longer-horizon re-runs".into(),
                t.elapsed().as_secs_f64(),
            ));
            let t = std::time::Instant::now();
            let figs = closed_loop_figures(
                dir,
                model,
                &ctrl,
                &paper.runs,
                r_goal,
                law_name,
                level.map(|l| l.0),
                &failures,
            )?;
            parts.push((
                "report: closed-loop figures".into(),
                t.elapsed().as_secs_f64(),
            ));
            Some(ClosedLoopPart {
                paper,
                wide,
                figs,
                level,
                finer,
                longer,
                rechecks_skipped: late,
                law,
                law_name,
                law_scale: ctrl.law_scale(),
                dt,
                horizon,
            })
        }
    };
    let training = if model.history.is_empty() {
        None
    } else {
        Some(
            crate::plots::training_curves(
                &dir.join("training_curves"),
                &format!("{}: training losses", sys.name),
                &model.history,
            )?[0]
                .clone(),
        )
    };

    let mut s = String::new();
    let _ = writeln!(s, "# koopcert run report: {}\n", md_code(&sys.name));
    let _ = writeln!(
        s,
        "n = {}, m = {}, N = {}, T = {} s, X = {}, ū = {}, r = {}, seed {}.\n",
        sys.states.len(),
        sys.inputs.len(),
        model.encoder.lifted_dim(),
        sys.t,
        sys.x_lb
            .iter()
            .zip(&sys.x_ub)
            .map(|(l, u)| format!("[{l}, {u}]"))
            .collect::<Vec<_>>()
            .join(" × "),
        sys.u_bar,
        sys.r,
        model.seed
    );
    if let Some(op) = &spec.operating_point {
        let _ = writeln!(
            s,
            "Operating point x_eq = {:?}, u_eq = {:?} (the spec's): X, the states, inputs and \
             figures below are deviations from it; the crate's `control_plant` takes and returns \
             the plant's own coordinates.\n",
            op.x_eq, op.u_eq
        );
    }
    if let Some(st) = &stopped {
        let _ = writeln!(s, "## Run stopped early\n");
        let _ = writeln!(
            s,
            "{} The files hold the best model so far (round {}; {} rounds finished their searches). \
             A search the stop cut short, or did not run, is `unknown`; a verdict of a search that \
             finished before the stop stands.",
            md_text(&format!("{}.", st.reason)),
            st.shipped_round,
            st.rounds_finished
        );
        if let Some(cl) = closed_part.as_ref().filter(|_| samples < requested) {
            let steps = (cl.horizon / cl.dt).ceil() as usize;
            let _ = writeln!(
                s,
                "\nThe closed-loop study below uses {samples} of the {requested} random initial states asked \
                 for, to end soon after the stop; {} runs that many.",
                md_code(&format!(
                    "koopcert simulate {} --controller model.json --law {}{} --samples {requested} --steps {steps} --out closed_loop.csv",
                    sys.name,
                    cl.law.name(),
                    law_scale_arg(cl.law_scale)
                ))
            );
        }
        let _ = writeln!(s);
    } else if let Some(cl) = closed_part.as_ref().filter(|_| samples < requested) {
        let steps = (cl.horizon / cl.dt).ceil() as usize;
        let _ = writeln!(
            s,
            "The closed-loop study below uses {samples} of the {requested} random initial states asked \
             for: that many fitted in the run's time limit; {} runs them all.\n",
            md_code(&format!(
                "koopcert simulate {} --controller model.json --law {}{} --samples {requested} --steps {steps} --out closed_loop.csv",
                sys.name,
                cl.law.name(),
                law_scale_arg(cl.law_scale)
            ))
        );
    }
    if spec.x_from_data {
        let _ = writeln!(
            s,
            "X is not given by the spec (no `x_lb`, `x_ub`): it is the data's range, the per-state \
             minimum and maximum of the logged states, enlarged to contain 0.\n"
        );
    }
    if !spec.has_plant() {
        let _ = writeln!(
            s,
            "A data-only system: the spec gives no f and g, so everything here is about the learned \
             lifted model and the logged data; nothing is claimed about the true closed loop.\n"
        );
    }
    if let Some(cl) = cert.and_then(|c| c.closed_loop) {
        let _ = writeln!(s, "## {HEADLINE_TITLE}\n");
        s.push_str(&closed_loop_markdown(cl));
        let _ = writeln!(
            s,
            "\n## {LIFTED_TITLE}\n\n\
             About the learned lifted model on all of X outside the ball, not about the plant.\n"
        );
    } else {
        let _ = writeln!(s, "## Lifted-model certificate\n");
    }
    match cert_json {
        Some((p, v)) => s.push_str(&certificate_markdown_of(p, v)?),
        None => {
            let _ = writeln!(
                s,
                "No certificate given: the CLF conditions are **not verified**."
            );
        }
    }
    if let Some((proved, d)) = &diagnosis {
        let _ = writeln!(
            s,
            "\n## {}\n",
            if *proved {
                "What limits the certified region"
            } else {
                "Why this run is not proved"
            }
        );
        let _ = writeln!(
            s,
            "Every re-checked counterexample of the headline certificate, evaluated in f64 on the \
             model, the deployed controller and (when f and g are known) the true plant; the \
             phase portrait marks them. Advice, not a claim (`docs/diagnosis.md`).\n"
        );
        s.push_str(&d.markdown());
        let _ = writeln!(s);
    }
    let _ = writeln!(s, "\n## Training\n");
    match &training {
        Some(p) => {
            let _ = writeln!(s, "![training curves]({})\n", file_name(p));
            if let Some(last) = model.history.last() {
                let terms: Vec<String> = last
                    .losses
                    .iter()
                    .map(|(k, v)| format!("{} = {v:.3e}", md_code(k)))
                    .collect();
                let _ = writeln!(s, "Last epoch ({}): {}.\n", last.epoch, terms.join(", "));
            }
        }
        None => {
            let _ = writeln!(s, "The model has no training history.\n");
        }
    }
    if let Some(r) = rounds {
        s.push_str(&rounds_markdown(&r));
    }
    let _ = writeln!(s, "## Model error and metrics\n");
    if model.metrics.is_empty() {
        let _ = writeln!(s, "No metrics recorded.");
    } else {
        let _ = writeln!(s, "| metric | value |\n|---|---|");
        for (k, v) in &model.metrics {
            let _ = writeln!(s, "| {} | {v:.6e} |", md_cell_code(k));
        }
    }
    if !spec.has_plant() {
        let _ = writeln!(
            s,
            "\nThe agreement of the model's a, b with the true plant's (`plant_*` metrics) needs f \
             and g: not available for a data-only system."
        );
    }
    if let Some(ev) = evidence {
        s.push_str(&evidence_markdown(ev));
    }
    if !timings.is_empty() {
        // wall-clock times live here (and in timings.json), not in the hashed files
        let _ = writeln!(
            s,
            "\n## Timings (wall clock)\n\n| step | seconds |\n|---|---|"
        );
        for (k, v) in timings {
            let _ = writeln!(s, "| {k} | {v:.2} |");
        }
    }
    let _ = writeln!(s, "\n## Closed loop on the true plant\n");
    let Some(cp) = closed_part else {
        let _ = writeln!(
            s,
            "Not available: {}. The certificate above is the lifted-model one only; what the \
             logged data can show is in \"What the held-out data show\".",
            crate::cmd::run::NO_PLANT_REASON
        );
        koopcert_io::write_atomic(&dir.join("report.md"), s.as_bytes())?;
        parts.push(("report: total".into(), start.elapsed().as_secs_f64()));
        return Ok((diagnosis.map(|d| d.1), parts, Vec::new()));
    };
    let (law_name, dt, horizon) = (cp.law_name, cp.dt, cp.horizon);
    let scaled = if cp.law_scale == 1.0 {
        String::new()
    } else {
        format!(
            " of σW with σ = {} (the certificate's `law_scale`, the crate's `LAW_SCALE`: the formula on σa, σb, whose decrease set is that of a, b, so the certificate covers it; the run chose σ for the loop under the hold at T)",
            cp.law_scale
        )
    };
    let _ = writeln!(s, "RK4 at T = {dt} s with zero-order hold, the {law_name} controller{scaled} evaluated in-tool (what the crate computes), horizon {horizon} s; a run converges if it stays in ‖x‖ < {r_goal} from some time on.\n");
    match (&closed, cp.level) {
        (Some(cl), Some((c, c_r))) => {
            let roa = roa_study(&cp.wide.runs);
            let _ = writeln!(
                s,
                "- certified region of attraction Ω_c = {{W ≤ {c:.4e}}} (c_r = {c_r:.4e}): {:.2} % of X certified (lower bound), {:.2} % sampled",
                cl.certified_roa_percent, cl.sampled_roa_percent
            );
            if let Some(fit) = &cl.ball_fit {
                let _ = writeln!(s, "- excluded ball: {}", fit.describe(cl.r));
            }
            let _ = writeln!(
                s,
                "- sampled starts inside Ω_c: {} of {samples}; of these {} converge to ‖x‖ < {r_goal} and {} enter and stay in Ω_(c_r) within the horizon, {} leave Ω_c (ZOH at T, not the continuous-time loop of the claim; the claim gives no rate, so a start that has not reached Ω_(c_r) by the horizon is slow, not a contradiction — one that leaves Ω_c is a sampled-data effect)",
                roa.inside, roa.converged, roa.reached, roa.left
            );
            if let Some((k, f)) = &cp.finer {
                let _ = writeln!(
                    s,
                    "- sampled-data check: the {k} start{} inside Ω_c that left Ω_c or did not stay in Ω_(c_r) under the hold at T were run again with the hold {FINER_HOLD}× faster (T/{FINER_HOLD} = {:e} s, same horizon): {} then enter and stay in Ω_(c_r), {} still leave Ω_c.{}",
                    if *k == 1 { "" } else { "s" },
                    dt / FINER_HOLD as f64,
                    f.reached,
                    f.left,
                    if faster_hold_helps(*k, f.reached) {
                        " The certificate is for the continuous-time loop; at T this controller does not realise it from these starts. Call `control` faster than T, or lower ū (a smaller gain) to shrink the hold's effect."
                    } else {
                        ""
                    }
                );
            }
            if cp.rechecks_skipped && roa.reached < roa.inside {
                let _ = writeln!(
                    s,
                    "- the faster-hold and longer-horizon re-runs of the starts that had not arrived were skipped: the run's time was up."
                );
            }
            if let Some((k, l)) = &cp.longer {
                let _ = writeln!(
                    s,
                    "- slow starts: the {k} start{} inside Ω_c that stayed in Ω_c but had not entered and stayed in Ω_(c_r) by the horizon were run {LONGER_HORIZON}× longer ({} s, the same hold at T): {} then enter and stay in Ω_(c_r), {} leave Ω_c.{}",
                    if *k == 1 { "" } else { "s" },
                    horizon * LONGER_HORIZON as f64,
                    l.reached,
                    l.left,
                    if !all_slow(*k, l.reached) {
                        " The others are not slow but stuck: under the hold at T they stay between Ω_(c_r) and the edge of Ω_c, which the continuous-time loop of the claim cannot do (W decreases there at a proved rate). That is the sampled-data loop's doing (a high gain of the law against T); the sampled-data check above shows what a faster call of `control` gives."
                    } else {
                        ""
                    },
                );
            }
        }
        (Some(cl), None) => {
            let _ = writeln!(
                s,
                "- closed-loop certificate: **{}** ({}): no region of attraction is certified",
                cl.verdict, cl.reason
            );
        }
        (None, _) => {
            let _ = writeln!(s, "- no closed-loop certificate: the controller's effect on the plant is measured here, not proved");
        }
    }
    let _ = writeln!(
        s,
        "- 10 random initial states (seed {}): {}",
        model.seed, cp.paper.summary
    );
    let _ = writeln!(
        s,
        "- {samples} random initial states over X: {}\n",
        cp.wide.summary
    );
    for p in &cp.figs {
        let _ = writeln!(s, "![{}]({})\n", file_name(p), file_name(p));
    }
    let _ = writeln!(s, "Figures are also written as SVG next to the PNGs.");
    koopcert_io::write_atomic(&dir.join("report.md"), s.as_bytes())?;
    parts.push(("report: total".into(), start.elapsed().as_secs_f64()));
    let lines = cp.level.map_or_else(Vec::new, |_| study_lines(&cp));
    Ok((diagnosis.map(|d| d.1), parts, lines))
}

/// ` --law-scale σ` for a command line, when σ is not 1.
fn law_scale_arg(scale: f64) -> String {
    if scale == 1.0 {
        String::new()
    } else {
        format!(" --law-scale {scale}")
    }
}

/// The closed-loop study in a few terminal lines: how the sampled starts
/// inside Ω_c behave under the hold at T, and what the slow-start and
/// sampled-data checks found (what report.md says at length).
fn study_lines(cp: &ClosedLoopPart) -> Vec<String> {
    let roa = roa_study(&cp.wide.runs);
    let mut out = vec![format!(
        "{} of {} sampled starts inside Ω_c enter and stay in Ω_(c_r) within {} s under the hold at T = {} s; {} leave Ω_c",
        roa.reached, roa.inside, cp.horizon, cp.dt, roa.left
    )];
    if let Some((k, l)) = &cp.longer {
        out.push(format!(
            "{} of the first {k} that had not arrived get there in {}× the horizon{}",
            l.reached,
            LONGER_HORIZON,
            if !all_slow(*k, l.reached) {
                "; the others are stuck under the hold, not slow"
            } else {
                ""
            }
        ));
    }
    if let Some((k, f)) = &cp.finer {
        out.push(format!(
            "with the hold {FINER_HOLD}× faster, {} of the first {k} that misbehaved enter and stay in Ω_(c_r)",
            f.reached
        ));
    }
    if cp.rechecks_skipped && roa.reached < roa.inside {
        out.push(
            "the faster-hold and longer-horizon re-runs were skipped: the run's time was up".into(),
        );
    }
    if roa.reached < roa.inside {
        out.push(
            study_advice(
                cp.longer.as_ref().map(|(k, l)| (*k, l.reached)),
                cp.finer.as_ref().map(|(k, f)| (*k, f.reached)),
            )
            .into(),
        );
    }
    out
}

/// The last terminal line of the study when some starts inside Ω_c did not
/// arrive, from the re-runs (`(re-run, arrived)` of the longer horizon and of
/// the faster hold): the advice report.md gives. Why not one line for all:
/// "call `control` faster" is wrong where the faster hold brings none and the
/// longer horizon brings every one (a low-gain law is slow, not stuck).
fn study_advice(longer: Option<(usize, usize)>, finer: Option<(usize, usize)>) -> &'static str {
    if finer.is_some_and(|(k, reached)| faster_hold_helps(k, reached)) {
        "the certificate is for the continuous-time loop: call `control` faster than T where starts misbehave (report.md, docs/closed-loop.md \"Not claimed\")"
    } else if longer.is_some_and(|(k, reached)| k > 0 && all_slow(k, reached)) {
        "the re-run starts are slow, not stuck: the claim gives no rate, and a longer `closed_loop_horizon` shows them arrive (report.md)"
    } else {
        "the certificate is for the continuous-time loop; starts that misbehave under the hold at T are a sampled-data effect (report.md, docs/closed-loop.md \"Not claimed\")"
    }
}

/// The faster-hold re-run brought more than half of its `k` starts: the
/// hold at T is what kept them (report.md's advice and the summary's).
fn faster_hold_helps(k: usize, reached: usize) -> bool {
    reached > k / 2
}

/// The longer-horizon re-run brought every one of its `k` starts: they were
/// slow, not stuck (report.md and the summary).
fn all_slow(k: usize, reached: usize) -> bool {
    reached >= k
}

/// The last component of `p` (the figures sit beside report.md).
fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::certificate::read_json;
    use super::*;

    /// The run artifacts of `m` with an `unknown` certificate, written into a
    /// temporary folder (kept alive by the returned handle), and `report.md`.
    fn report_of(
        m: &Model,
        samples: usize,
        time_left: Option<std::time::Duration>,
    ) -> (tempfile::TempDir, String) {
        let tmp = tempfile::tempdir().unwrap();
        let cert = tmp.path().join("certificate.json");
        std::fs::write(&cert, r#"{"verdict": "unknown", "r": 0.1}"#).unwrap();
        let json = read_json(&cert).unwrap();
        write_run_artifacts(
            tmp.path(),
            m,
            None,
            Some(ReportCertificate {
                path: &cert,
                head: &json,
                closed_loop: None,
            }),
            samples,
            &[],
            None,
            None,
            time_left,
        )
        .unwrap();
        let md = std::fs::read_to_string(tmp.path().join("report.md")).unwrap();
        (tmp, md)
    }

    #[test]
    fn run_artifacts_have_the_report_sections_and_figures() {
        let mut m = test_support::synthetic_model(&test_support::benchmark_sized_specs()[0]);
        // the summary must agree with the spec it records
        m.system = frontend::spec::builtin("pendulum").unwrap().summary();
        m.history = (0..5)
            .map(|e| symbolic::model::EpochRecord {
                epoch: e,
                losses: [("total".to_string(), 1.0 / (e + 1) as f64)]
                    .into_iter()
                    .collect(),
            })
            .collect();
        m.metrics.insert("nrmse_1step".into(), 0.01);
        let (tmp, md) = report_of(&m, 20, None);
        for needle in [
            "verdict: **unknown**",
            "## Training",
            "training_curves.png",
            "nrmse_1step",
            "## Closed loop on the true plant",
            "10 random initial states",
            "phase_portrait.png",
            "closed_loop_inputs.png",
        ] {
            assert!(md.contains(needle), "report.md lacks {needle}:\n{md}");
        }
        for f in [
            "training_curves",
            "closed_loop_states",
            "closed_loop_inputs",
            "phase_portrait",
        ] {
            assert!(
                tmp.path().join(format!("{f}.png")).exists()
                    && tmp.path().join(format!("{f}.svg")).exists()
            );
        }
    }

    /// The report of the pendulum fixture under a certificate whose closed
    /// loop is `proved` with Ω_c all of X (c = 1e6) and a goal level no run
    /// can reach (c_r = 1e-300): every start inside is one that has not
    /// arrived. With time to spare both re-runs happen and, as none arrives
    /// in 10× the horizon either, the report calls them stuck; with no time
    /// left the re-runs are skipped and the report says so.
    #[test]
    fn the_rerun_checks_run_and_are_skipped_when_time_is_up() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("verify/benches/fixtures/pendulum/model.json");
        let (m, _) = koopcert_io::load_model(&path).unwrap();
        let report = |left: Option<std::time::Duration>| {
            let tmp = tempfile::tempdir().unwrap();
            let cert = tmp.path().join("certificate.json");
            let json = serde_json::json!({
                "verdict": "proved",
                "r": m.system.r,
                "closed_loop": {
                    "verdict": "proved", "reason": "", "claim": "", "law": "plant-lin-sontag",
                    "c": 1e6, "c_r": 1e-300, "r": m.system.r, "u_bar": m.system.u_bar,
                    "limited_by": "", "certified_roa_percent": 100.0,
                    "sampled_roa_percent": 100.0, "samples": 1, "wdot_upper_max": null,
                    "boxes": 0, "counterexamples": [], "leaves": []
                }
            });
            std::fs::write(&cert, json.to_string()).unwrap();
            let closed: verify::closed_loop::ClosedLoopCertificate =
                serde_json::from_value(json["closed_loop"].clone()).unwrap();
            let (_, _, lines) = write_run_artifacts(
                tmp.path(),
                &m,
                None,
                Some(ReportCertificate {
                    path: &cert,
                    head: &json,
                    closed_loop: Some(&closed),
                }),
                3,
                &[],
                None,
                None,
                left,
            )
            .unwrap();
            let md = std::fs::read_to_string(tmp.path().join("report.md")).unwrap();
            (md, lines)
        };
        let (md, lines) = report(None);
        assert!(
            md.contains("- slow starts: the 3 starts inside Ω_c")
                && md.contains("0 then enter and stay in Ω_(c_r)")
                && md.contains("The others are not slow but stuck")
                && md.contains("- sampled-data check: the 3 starts"),
            "{md}"
        );
        assert!(!md.contains("were skipped"), "{md}");
        assert!(
            lines[0].starts_with("0 of 3 sampled starts inside Ω_c"),
            "{lines:?}"
        );
        assert!(
            lines.iter().any(|l| l.contains("stuck under the hold")),
            "{lines:?}"
        );
        let (md, lines) = report(Some(std::time::Duration::ZERO));
        assert!(
            md.contains("re-runs of the starts that had not arrived were skipped")
                && !md.contains("- slow starts:")
                && !md.contains("- sampled-data check:"),
            "{md}"
        );
        assert!(
            lines.iter().any(|l| l.contains("were skipped")),
            "{lines:?}"
        );
    }

    /// The study's last line follows the re-runs: a faster call of `control`
    /// only where the faster hold brought most of them; "slow" where the
    /// longer horizon brought every one and the faster hold did not help.
    #[test]
    fn the_study_advice_follows_the_re_runs() {
        let faster = study_advice(Some((200, 10)), Some((200, 150)));
        assert!(faster.contains("call `control` faster"), "{faster}");
        let slow = study_advice(Some((200, 200)), Some((200, 0)));
        assert!(
            slow.contains("slow, not stuck") && !slow.contains("faster"),
            "{slow}"
        );
        for (longer, finer) in [
            (Some((200, 120)), Some((200, 0))),
            (None, None),
            (Some((0, 0)), None),
        ] {
            let other = study_advice(longer, finer);
            assert!(
                other.contains("sampled-data effect") && !other.contains("call `control`"),
                "{other}"
            );
        }
    }

    /// Under a run's time limit the closed-loop study runs the starts that
    /// fit: with no time left, the pilot's 25 of the 60 asked for, and the
    /// report says so; with an hour left, all 60 and no such line.
    #[test]
    fn the_study_fits_the_time_left() {
        let mut m = test_support::synthetic_model(&test_support::benchmark_sized_specs()[0]);
        m.system = frontend::spec::builtin("pendulum").unwrap().summary();
        let report = |left: std::time::Duration| report_of(&m, 60, Some(left)).1;
        let none_left = report(std::time::Duration::ZERO);
        assert!(
            none_left.contains("uses 25 of the 60 random initial states")
                && none_left.contains("fitted in the run's time limit")
                && none_left.contains("- 25 random initial states over X"),
            "{none_left}"
        );
        let hour = report(std::time::Duration::from_secs(3600));
        assert!(
            !hour.contains("fitted in the run's time limit")
                && hour.contains("- 60 random initial states over X"),
            "{hour}"
        );
    }
}
