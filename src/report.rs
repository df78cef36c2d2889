//! The run report (`report.md` in a run folder) and the closed-loop runs
//! behind it and behind `koopcert simulate --controller`.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;
use emit::escape::{md_cell_code, md_code, md_text};
use frontend::closed_loop::{
    check_fit, sample_states, simulate, simulate_summaries, spec_of_model, Controller, Run,
    RunSummary, Summary, SUMMARY_LANES,
};
use frontend::evidence::DataEvidence;
use frontend::sim::Plant;
use symbolic::model::Model;

/// Random initial states over X in the run report (issue 6 asks for 1000).
pub const DEFAULT_REPORT_SAMPLES: usize = 1000;

/// At most this many random initial states in the report of a run that was
/// stopped early (`--time-limit`, Ctrl-C), so the outputs follow the stop
/// within seconds. Measured on the pendulum just after its first epochs
/// (release, 2 busy cores): the report takes 0.6 s with 1 start, 1.1 s with
/// 25, 3.9 s with 100 (and the 1000 of a full report about 25 s in debug).
pub const STOPPED_REPORT_SAMPLES: usize = 25;

/// The random starts of the closed-loop study that fit in `left` seconds at
/// `per_start` seconds each (the rate of a pilot of the first
/// [`STOPPED_REPORT_SAMPLES`] starts): at most `requested`, at least
/// [`STOPPED_REPORT_SAMPLES`] (or `requested`, if fewer).
pub fn starts_that_fit(requested: usize, per_start: f64, left: f64) -> usize {
    let fit = if per_start > 0.0 {
        (left.max(0.0) / per_start).floor().min(usize::MAX as f64) as usize
    } else {
        usize::MAX
    };
    requested.min(fit.max(STOPPED_REPORT_SAMPLES))
}

/// A certificate's summary as Markdown lines: the verdict first, then every
/// other top-level scalar field of `certificate.json` (the format belongs
/// to the verifier; unknown fields are shown as they are).
pub fn certificate_markdown(path: &Path) -> anyhow::Result<String> {
    certificate_markdown_of(path, &read_json(path)?)
}

/// A file's JSON (the report shows certificates field by field).
fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text = koopcert_io::read_to_string(path)?;
    serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))
}

/// [`certificate_markdown`] of a certificate already in memory as JSON
/// (`path` is where it was written, named in the summary).
pub fn certificate_markdown_of(path: &Path, v: &serde_json::Value) -> anyhow::Result<String> {
    let obj = v
        .as_object()
        .with_context(|| format!("{}: expected a JSON object", path.display()))?;
    let mut s = String::new();
    let verdict = obj
        .get("verdict")
        .and_then(|v| v.as_str())
        .unwrap_or("(no verdict field)");
    // every string here comes from the certificate file: escaped on the way in
    let _ = writeln!(
        s,
        "- verdict: **{}** (from {})",
        md_text(verdict),
        md_code(&path.display().to_string())
    );
    for (k, val) in obj {
        if k == "verdict" {
            continue;
        }
        let shown = match val {
            serde_json::Value::String(x) => Some(x.clone()),
            serde_json::Value::Number(x) => Some(x.to_string()),
            serde_json::Value::Bool(x) => Some(x.to_string()),
            serde_json::Value::Object(o)
                if o.len() <= 8 && o.values().all(|v| !v.is_object() && !v.is_array()) =>
            {
                Some(
                    o.iter()
                        .map(|(a, b)| format!("{a} = {b}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                )
            }
            serde_json::Value::Array(a) if a.len() <= 8 && a.iter().all(|v| v.is_number()) => {
                Some(serde_json::to_string(a).unwrap_or_default())
            }
            _ => None,
        };
        if let Some(x) = shown {
            let _ = writeln!(s, "- {}: {}", md_text(k), md_text(&x));
        }
    }
    Ok(s)
}

/// What a closed-loop study produced.
pub struct Study {
    /// The runs.
    pub runs: Vec<Run>,
    /// Their summary.
    pub summary: Summary,
}

/// Run the closed loop from each initial state.
pub fn study(
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    steps: usize,
    dt: f64,
    r_goal: f64,
) -> Study {
    // one run per start, in parallel, collected in order (same runs whatever the threads)
    use rayon::prelude::*;
    let runs: Vec<Run> = x0s
        .par_iter()
        .map(|x0| simulate(plant, ctrl, x0, steps, dt, r_goal))
        .collect();
    let summary = Summary::of(&runs, dt, steps, r_goal);
    Study { runs, summary }
}

/// What a closed-loop study without trajectories produced.
pub struct SummaryStudy {
    /// One summary per start.
    pub runs: Vec<RunSummary>,
    /// Their summary.
    pub summary: Summary,
}

/// Run the closed loop from each initial state keeping only each run's
/// summary (`level = Some((c, c_r))`: W tracked against Ω_c): batches of
/// [`SUMMARY_LANES`] starts through the batched tapes, the batches in
/// parallel, collected in order (the same summaries as [`study`]'s runs,
/// whatever the threads).
pub fn study_summaries(
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    steps: usize,
    dt: f64,
    r_goal: f64,
    level: Option<(f64, f64)>,
) -> SummaryStudy {
    use rayon::prelude::*;
    let runs: Vec<RunSummary> = x0s
        .par_chunks(SUMMARY_LANES)
        .flat_map_iter(|c| simulate_summaries(plant, ctrl, c, steps, dt, r_goal, level))
        .collect();
    let summary = Summary::of_summaries(&runs, dt, steps, r_goal);
    SummaryStudy { runs, summary }
}

/// What [`write_run_artifacts`] returns: the run's diagnosis (if any) and
/// the wall-clock seconds of the report's parts.
pub type ReportOutcome = (Option<frontend::diagnosis::Diagnosis>, Vec<(String, f64)>);

/// Draw the closed-loop figures of `runs` into `dir` (`closed_loop_states`,
/// `closed_loop_inputs`, and `phase_portrait` for n = 2, or for n > 2 the
/// 2-D slices through the origin `slice_A_B` of at most [`MAX_SLICES`] pairs
/// of states), with `failures` marked; returns the PNG paths.
#[allow(clippy::too_many_arguments)]
pub fn closed_loop_figures(
    dir: &Path,
    model: &Model,
    ctrl: &Controller,
    runs: &[Run],
    r_goal: f64,
    law: &str,
    roa_level: Option<f64>,
    failures: &[Vec<f64>],
) -> anyhow::Result<Vec<PathBuf>> {
    let sys = &model.system;
    let mut pngs = Vec::new();
    let title = format!("{}: closed loop under the {law} controller", sys.name);
    pngs.push(
        crate::plots::states_over_time(&dir.join("closed_loop_states"), &title, &sys.states, runs)?
            [0]
        .clone(),
    );
    pngs.push(
        crate::plots::inputs_over_time(&dir.join("closed_loop_inputs"), &title, &sys.inputs, runs)?
            [0]
        .clone(),
    );
    if sys.states.len() == 2 {
        let v = |x: &[f64]| ctrl.eval(x).1;
        pngs.push(
            crate::plots::phase_portrait(
                &dir.join("phase_portrait"),
                &format!("{}: phase portrait and level sets of V", sys.name),
                &sys.states,
                &sys.x_lb,
                &sys.x_ub,
                r_goal,
                runs,
                &v,
                roa_level,
                failures,
            )?[0]
                .clone(),
        );
    } else if sys.states.len() > 2 {
        // 2-D slices through the origin (the other states 0): level sets of
        // W and Ω_c's boundary in the slice, trajectories and
        // counterexamples projected onto the plane
        let n = sys.states.len();
        let pairs: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| ((i + 1)..n).map(move |j| (i, j)))
            .take(MAX_SLICES)
            .collect();
        for (i, j) in pairs {
            let v = |p: &[f64]| {
                let mut x = vec![0.0; n];
                x[i] = p[0];
                x[j] = p[1];
                ctrl.eval(&x).1
            };
            let projected: Vec<Run> = runs
                .iter()
                .map(|r| Run {
                    x: r.x.iter().map(|x| vec![x[i], x[j]]).collect(),
                    ..r.clone()
                })
                .collect();
            let marks: Vec<Vec<f64>> = failures
                .iter()
                .filter(|x| x.len() == n)
                .map(|x| vec![x[i], x[j]])
                .collect();
            let names = [sys.states[i].clone(), sys.states[j].clone()];
            pngs.push(
                crate::plots::phase_portrait(
                    &dir.join(format!("slice_{}_{}", names[0], names[1])),
                    &format!(
                        "{}: slice {}-{} through 0 (other states 0; runs and counterexamples projected)",
                        sys.name, names[0], names[1]
                    ),
                    &names,
                    &[sys.x_lb[i], sys.x_lb[j]],
                    &[sys.x_ub[i], sys.x_ub[j]],
                    r_goal,
                    &projected,
                    &v,
                    roa_level,
                    &marks,
                )?[0]
                    .clone(),
            );
        }
    }
    Ok(pngs)
}

/// At most this many 2-D slices (pairs of states) for n > 2.
pub const MAX_SLICES: usize = 6;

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
    law: symbolic::plant::ControlLaw,
    law_name: &'static str,
    dt: f64,
    horizon: f64,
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
    cert: Option<(&Path, &serde_json::Value)>,
    samples: usize,
    timings: &[(String, f64)],
    evidence: Option<&DataEvidence>,
    time_left: Option<std::time::Duration>,
) -> anyhow::Result<ReportOutcome> {
    let start = std::time::Instant::now();
    let deadline = time_left.map(|t| start + t);
    let mut parts: Vec<(String, f64)> = Vec::new();
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let sys = &model.system;
    let spec = spec_of_model(model)?;
    // the closed-loop section of the certificate names the deployed law and Ω_c
    let cert_json = cert;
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
    let closed = match cert_json
        .as_ref()
        .and_then(|(p, v)| v.get("closed_loop").map(|c| (p, c)))
    {
        Some((p, cl)) => Some(
            serde_json::from_value::<verify::closed_loop::ClosedLoopCertificate>(cl.clone())
                .with_context(|| format!("{}: field `closed_loop`", p.display()))?,
        ),
        None => None,
    };
    let r_goal = sys.r;
    let diagnosis = run_diagnosis(model, controller, &spec, cert_json, closed.as_ref())?;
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
            };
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
            let finer = finer_hold(
                &plant, &ctrl, &wide_x0, &wide.runs, steps, dt, r_goal, level,
            );
            parts.push((
                format!("report: closed loop (10 + {samples} starts × {steps} steps)"),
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
                law,
                law_name,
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
                    "koopcert simulate {} --controller model.json --law {} --samples {requested} --steps {steps} --out closed_loop.csv",
                    sys.name,
                    cl.law.name()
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
                "koopcert simulate {} --controller model.json --law {} --samples {requested} --steps {steps} --out closed_loop.csv",
                sys.name,
                cl.law.name()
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
    let _ = writeln!(s, "## Certificate\n");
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
        return Ok((diagnosis.map(|d| d.1), parts));
    };
    let (law_name, dt, horizon) = (cp.law_name, cp.dt, cp.horizon);
    let _ = writeln!(s, "RK4 at T = {dt} s with zero-order hold, the {law_name} controller evaluated in-tool (what the crate computes), horizon {horizon} s; a run converges if it stays in ‖x‖ < {r_goal} from some time on.\n");
    match (&closed, cp.level) {
        (Some(cl), Some((c, c_r))) => {
            let roa = roa_study(&cp.wide.runs);
            let _ = writeln!(
                s,
                "- certified region of attraction Ω_c = {{W ≤ {c:.4e}}} (c_r = {c_r:.4e}): {:.2} % of X certified (lower bound), {:.2} % sampled",
                cl.certified_roa_percent, cl.sampled_roa_percent
            );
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
                    if f.reached > k / 2 {
                        " The certificate is for the continuous-time loop; at T this controller does not realise it from these starts. Call `control` faster than T, or lower ū (a smaller gain) to shrink the hold's effect."
                    } else {
                        ""
                    }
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
    Ok((diagnosis.map(|d| d.1), parts))
}

/// The diagnosis of a run's headline certificate: its re-checked
/// counterexamples (the closed-loop ones when the certificate has a
/// closed-loop section, else the lifted model's), with whether the headline
/// is proved. `None` when the headline is proved with no counterexample on
/// record, or there is no certificate.
fn run_diagnosis(
    model: &Model,
    controller: Option<&symbolic::controller::ControllerIr>,
    spec: &frontend::spec::SystemSpec,
    cert: Option<(&Path, &serde_json::Value)>,
    closed: Option<&verify::closed_loop::ClosedLoopCertificate>,
) -> anyhow::Result<Option<(bool, frontend::diagnosis::Diagnosis)>> {
    use frontend::diagnosis::{diagnose, Failure, FailurePoint, Probe};
    let Some((path, json)) = cert else {
        return Ok(None);
    };
    let (proved, points): (bool, Vec<FailurePoint>) = match closed {
        Some(cl) => (
            cl.verdict == verify::VerdictKind::Proved,
            cl.counterexamples
                .iter()
                .map(|c| FailurePoint {
                    x: c.x.clone(),
                    failure: if c.positivity_fails {
                        Failure::ClosedLoopPositivity
                    } else {
                        Failure::ClosedLoopDecrease
                    },
                })
                .collect(),
        ),
        None => {
            let verdict: verify::VerdictKind =
                serde_json::from_value(json.get("verdict").cloned().unwrap_or_default())
                    .with_context(|| format!("{}: field `verdict`", path.display()))?;
            let cex: Vec<verify::prover::Counterexample> = serde_json::from_value(
                json.get("counterexamples")
                    .cloned()
                    .unwrap_or(serde_json::Value::Array(Vec::new())),
            )
            .with_context(|| format!("{}: field `counterexamples`", path.display()))?;
            (
                verdict == verify::VerdictKind::Proved,
                cex.iter()
                    .map(|c| FailurePoint {
                        x: c.x.clone(),
                        failure: if c.positivity_fails {
                            Failure::LiftedPositivity
                        } else {
                            Failure::LiftedDecrease
                        },
                    })
                    .collect(),
            )
        }
    };
    // the unproved leaf that sets the level (lowest proved lower bound of W)
    // the leaf that sets the level: the search's own rule (`leaf_bound`)
    let limiting_leaf = closed
        .and_then(|cl| {
            cl.leaves
                .iter()
                .filter(|l| verify::closed_loop::leaf_bound(l).is_finite())
                .min_by(|a, b| {
                    verify::closed_loop::leaf_bound(a)
                        .total_cmp(&verify::closed_loop::leaf_bound(b))
                })
        })
        .map(|l| {
            let reason = match l.status {
                verify::closed_loop::ClLeafStatus::Bounding { reason }
                    if l.w_lo <= verify::closed_loop::leaf_bound(l) =>
                {
                    serde_json::to_value(reason)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default()
                }
                _ => frontend::diagnosis::ON_BOUNDARY.to_string(),
            };
            (l, reason)
        });
    if proved && points.is_empty() && limiting_leaf.is_none() {
        return Ok(None);
    }
    let law = closed.map_or(symbolic::plant::ControlLaw::LinSontag, |c| c.law);
    let built;
    let ir = match controller {
        Some(ir) => ir,
        None => {
            built = frontend::closed_loop::controller_ir_for(model, law)
                .context("cannot build the controller IR for the diagnosis")?;
            &built
        }
    };
    let plant = spec.plant.as_ref().map(Plant::new);
    let probe = Probe::new(model, ir, law.bounded(), plant.as_ref());
    let mut d = diagnose(model, &probe, &points, model.seed ^ 0xd1a9);
    let limiting = limiting_leaf.and_then(|(l, reason)| {
        frontend::diagnosis::probe_box(
            &probe,
            &l.lo,
            &l.hi,
            verify::closed_loop::leaf_bound(l),
            &reason,
        )
    });
    d.set_limit(&probe, model, limiting);
    Ok(Some((proved, d)))
}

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

/// How the sampled closed-loop runs that start inside Ω_c behave.
pub struct RoaStudy {
    /// Runs starting with `W(x0) ≤ c`.
    pub inside: usize,
    /// Of those, runs that settle in the goal ball.
    pub converged: usize,
    /// Of those, runs that reach `W ≤ c_r` and stay there to the horizon.
    pub reached: usize,
    /// Of those, runs that leave Ω_c (W > c at a sample; this would contradict the claim
    /// for the continuous-time loop, so under ZOH it measures the sampled-data effect).
    pub left: usize,
}

/// How much faster the hold of the report's sampled-data check is than T.
pub const FINER_HOLD: usize = 10;

/// At most this many starts go into the sampled-data check.
pub const FINER_HOLD_MAX_STARTS: usize = 200;

/// The sampled-data check: the starts inside Ω_c whose runs (under the hold at
/// `dt`) left Ω_c or did not reach and stay in Ω_{c_r}, run again with the hold
/// [`FINER_HOLD`]× faster over the same horizon (at most
/// [`FINER_HOLD_MAX_STARTS`] of them, in order). `None` when there is no
/// level or no such start. A start that behaves with the finer hold shows the
/// misbehaviour was the hold's, which the continuous-time claim does not cover.
#[allow(clippy::too_many_arguments)]
pub fn finer_hold(
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    runs: &[RunSummary],
    steps: usize,
    dt: f64,
    r_goal: f64,
    level: Option<(f64, f64)>,
) -> Option<(usize, RoaStudy)> {
    level?;
    let bad: Vec<Vec<f64>> = x0s
        .iter()
        .zip(runs)
        .filter(|(_, r)| {
            r.level
                .is_some_and(|t| t.started_inside() && (r.diverged || t.left || !t.reached_goal()))
        })
        .map(|(x, _)| x.clone())
        .take(FINER_HOLD_MAX_STARTS)
        .collect();
    if bad.is_empty() {
        return None;
    }
    let k = FINER_HOLD;
    let st = study_summaries(plant, ctrl, &bad, steps * k, dt / k as f64, r_goal, level);
    Some((bad.len(), roa_study(&st.runs)))
}

/// Count the runs from inside Ω_c that converge and that do what the
/// certificate claims (runs summarised with the level, [`study_summaries`];
/// a run summarised without one counts nowhere).
pub fn roa_study(runs: &[RunSummary]) -> RoaStudy {
    let mut st = RoaStudy {
        inside: 0,
        converged: 0,
        reached: 0,
        left: 0,
    };
    for r in runs {
        let Some(t) = r.level.filter(|t| t.started_inside()) else {
            continue;
        };
        st.inside += 1;
        if r.converged() {
            st.converged += 1;
        }
        if r.diverged || t.left {
            st.left += 1;
        }
        if !r.diverged && t.reached_goal() {
            st.reached += 1;
        }
    }
    st
}

#[allow(dead_code)]
fn file_name(p: &Path) -> String {
    p.file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// `koopcert simulate SYSTEM --controller model.json`: closed-loop runs from
/// `x0` (if given), else from `samples` states over X (default: the paper's
/// 10), printed as a summary; with `out`, all trajectories go to `out` as CSV
/// (without it the runs are only summarised, through the batched tapes, and
/// not kept), figures to `plots`.
#[allow(clippy::too_many_arguments)]
pub fn simulate_closed_loop(
    spec: &frontend::spec::SystemSpec,
    model_path: &Path,
    x0: &[f64],
    samples: Option<usize>,
    steps: usize,
    seed: Option<u64>,
    law: symbolic::plant::ControlLaw,
    out: Option<&Path>,
    plots: Option<&Path>,
) -> anyhow::Result<()> {
    let (model, _) = koopcert_io::load_model(model_path)?;
    let plant = Plant::new(spec.require_plant("closed-loop simulation")?);
    check_fit(&model, &plant)?;
    anyhow::ensure!(steps > 0, "--steps must be at least 1");
    if model.system.name != spec.name {
        eprintln!(
            "warning: the model was trained for '{}', simulating '{}'",
            model.system.name, spec.name
        );
    }
    let ctrl = Controller::for_law(&model, law)?;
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

/// The law's short name in figure titles and the report.
pub fn law_short_name(law: symbolic::plant::ControlLaw) -> &'static str {
    use symbolic::plant::ControlLaw;
    match law {
        ControlLaw::Sontag => "Sontag",
        ControlLaw::LinSontag => "Lin–Sontag",
        ControlLaw::PlantSontag => "plant Sontag",
        ControlLaw::PlantLinSontag => "plant Lin–Sontag",
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_starts_that_fit_the_time_left() {
        use super::{starts_that_fit, STOPPED_REPORT_SAMPLES};
        // 0.02 s per start: 1000 fit in 25 s, 500 in 10 s, the floor with none left
        assert_eq!(starts_that_fit(1000, 0.02, 25.0), 1000);
        assert_eq!(starts_that_fit(1000, 0.02, 10.0), 500);
        assert_eq!(starts_that_fit(1000, 0.02, 0.0), STOPPED_REPORT_SAMPLES);
        assert_eq!(starts_that_fit(1000, 0.02, -3.0), STOPPED_REPORT_SAMPLES);
        assert_eq!(starts_that_fit(10, 0.02, 0.0), 10);
        assert_eq!(starts_that_fit(1000, 0.0, 0.0), 1000);
    }

    use super::*;

    /// The sampled-data check re-runs exactly the starts inside Ω_c that
    /// misbehaved (here: not yet in a tiny goal level after a short horizon),
    /// with the hold 10× faster over the same horizon; checked against a
    /// run-by-run re-simulation of an independently selected list.
    #[test]
    fn finer_hold_reruns_exactly_the_misbehaving_starts() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("verify/benches/fixtures/pendulum/model.json");
        let (model, _) = koopcert_io::load_model(&path).unwrap();
        let (spec, plant) = frontend::closed_loop::plant_of_model(&model).unwrap();
        let ctrl =
            Controller::for_law(&model, symbolic::plant::ControlLaw::PlantLinSontag).unwrap();
        let x0s = sample_states(&spec.x_lb, &spec.x_ub, 24, 7);
        let (steps, dt, r) = (60, spec.t, model.system.r);
        let level = Some((1e6, 1e-4));
        let wide = study_summaries(&plant, &ctrl, &x0s, steps, dt, r, level);
        let (k, st) = finer_hold(&plant, &ctrl, &x0s, &wide.runs, steps, dt, r, level)
            .expect("some start is not in the goal level after 0.3 s");
        let bad: Vec<Vec<f64>> = x0s
            .iter()
            .zip(&wide.runs)
            .filter(|(_, run)| {
                let t = run.level.unwrap();
                t.started_inside() && (run.diverged || t.left || !t.reached_goal())
            })
            .map(|(x, _)| x.clone())
            .collect();
        assert!(
            k > 0 && k == bad.len(),
            "k = {k}, independent {}",
            bad.len()
        );
        let mut reached = 0;
        for x in &bad {
            let run = simulate(
                &plant,
                &ctrl,
                x,
                steps * FINER_HOLD,
                dt / FINER_HOLD as f64,
                r,
            );
            assert_eq!(
                run.x.len(),
                steps * FINER_HOLD + 1,
                "same horizon at the finer hold"
            );
            let sum = RunSummary::of_run(&run, level);
            if !sum.diverged && sum.level.unwrap().reached_goal() {
                reached += 1;
            }
        }
        assert_eq!(st.inside, k);
        assert_eq!(st.reached, reached);
        // no level, no check
        assert!(finer_hold(&plant, &ctrl, &x0s, &wide.runs, steps, dt, r, None).is_none());
    }

    #[test]
    fn certificate_markdown_escapes_every_field() {
        let tmp = tempfile::tempdir().unwrap();
        let cert = tmp.path().join("certificate.json");
        std::fs::write(
            &cert,
            r#"{"verdict": "x\n# pwned", "a\n- b": "`c`|d", "e": {"f\n": "[g](h)"}}"#,
        )
        .unwrap();
        let md = certificate_markdown(&cert).unwrap();
        assert_eq!(md.lines().count(), 3, "{md}");
        assert!(md.lines().all(|l| l.starts_with("- ")), "{md}");
        assert!(!md.contains("[g](h)") && !md.contains("`c`"), "{md}");
    }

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
            Some((&cert, &json)),
            samples,
            &[],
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
