//! `koopcert verify`: prove the CLF conditions of a trained model with the
//! built-in branch-and-bound prover and write a certificate folder.
//!
//! Exit status: 0 when `proved`, 2 for `counterexample`, 3 for `unknown`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Context;
use symbolic::artifact::CompiledArtifact;
use symbolic::model::Model;
use verify::certificate::write_certificate_dir;
use verify::closed_loop::ClosedLoopConditions;
use verify::prover::{Progress, Verdict};
use verify::{prove, Certificate, Conditions, ProofResult, ProverConfig, Region};

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The model file (`model.json`).
    pub model: PathBuf,
    /// Output certificate folder.
    #[arg(long, required_unless_present = "bench")]
    pub out: Option<PathBuf>,
    /// Wall-clock limit of the search, seconds (with `--bench`, of each
    /// search the benchmark runs, closed-loop ones included).
    #[arg(long, default_value_t = 600.0)]
    pub time_limit: f64,
    /// Box budget.
    #[arg(long, default_value_t = 2_000_000)]
    pub max_boxes: usize,
    /// Minimum box width on X's widest side, scaled to each side's range
    /// (a side i below `min_width · w_i / w_max` is not split).
    #[arg(long, default_value_t = 1e-6)]
    pub min_width: f64,
    /// Worker threads (0 = all cores).
    #[arg(long, default_value_t = 0)]
    pub threads: usize,
    /// Skip egg simplification of the conditions.
    #[arg(long)]
    pub no_simplify: bool,
    /// Solver: `builtin` (the branch-and-bound prover), or `z3`/`cvc5`/`yices`
    /// (built-in proof, then every leaf box re-checked by that solver through
    /// per-box lemma files), or `dreal` (built-in proof plus dReal on the
    /// whole-region falsification query; δ-sat models are re-checked in f64).
    #[arg(long, default_value = "builtin")]
    pub solver: String,
    /// Per-query timeout of an external solver, seconds.
    #[arg(long, default_value_t = 60.0)]
    pub solver_timeout: f64,
    /// The deployed law of the closed-loop certificate: `plant-lin-sontag`,
    /// `lin-sontag`, `plant-sontag` or `sontag` (docs/closed-loop.md).
    /// Default: `plant-lin-sontag` when the model's spec gives f and g (what
    /// `koopcert run` ships), else `lin-sontag`.
    #[arg(long)]
    pub law: Option<String>,
    /// Measure the prover (boxes/s, time to the verdict) with 1 and 2 threads,
    /// then the split rules and the closed-loop search orders against the
    /// previous ones (widest side, level by level) in the same run; writes nothing.
    #[arg(long)]
    pub bench: bool,
}

impl Args {
    fn config(&self) -> ProverConfig {
        ProverConfig {
            time_limit: Some(Duration::from_secs_f64(self.time_limit.max(0.0))),
            max_boxes: self.max_boxes,
            min_width: self.min_width,
            threads: self.threads,
            ..ProverConfig::default()
        }
    }
}

/// Print the summary of a proof attempt.
pub fn print_summary(res: &ProofResult) {
    let s = &res.stats;
    println!("{:<28} {}", "verdict", res.verdict.name());
    match &res.verdict {
        Verdict::Unknown(r) => println!("{:<28} {r}", "reason"),
        Verdict::Counterexample(c) => {
            for cx in c.iter().take(5) {
                println!(
                    "{:<28} x = {:?} (positivity fails: {}, decrease fails: {})",
                    "counterexample", cx.x, cx.positivity_fails, cx.decrease_fails
                );
            }
            if c.len() > 5 {
                println!("{:<28} … {} more", "", c.len() - 5);
            }
        }
        Verdict::Proved => {}
    }
    println!("{:<28} {}", "boxes processed", res.boxes);
    println!(
        "{:<28} {} (proved {}, excluded {}, unresolved {}, counterexample {})",
        "leaf boxes",
        res.leaves.len(),
        s.proved_leaves,
        s.excluded_leaves,
        s.unresolved_leaves,
        s.counterexample_leaves
    );
    for (k, v) in &s.arguments {
        println!("{:<28} {v}", k);
    }
    println!("{:<28} {}", "tree depth", s.max_depth);
    let m = &res.margins;
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4e}"));
    println!(
        "{:<28} min V >= {}, max a <= {}, max a-ubar|b| <= {}, max a^2-ubar^2 s <= {}",
        "margins (proved bounds)",
        f(m.v_lower_min),
        f(m.a_upper_max),
        f(m.norm_upper_max),
        f(m.sq_upper_max)
    );
    println!("{:<28} {:.2}", "search time (s)", res.seconds);
}

/// One line on a closed-loop certificate: verdict, level and ROA.
pub fn roa_line(cl: &verify::closed_loop::ClosedLoopCertificate) -> String {
    match cl.c {
        Some(c) => format!(
            "{}: c = {c:.4e} (limited by {}), c_r = {:.4e}{}, certified ROA {:.2} % of X (sampled {:.2} %)",
            cl.verdict,
            cl.limited_by,
            cl.c_r,
            if cl.ball_fit.is_some() {
                format!(" on the fitted ball r = {:.4e}", cl.r)
            } else {
                String::new()
            },
            cl.certified_roa_percent,
            cl.sampled_roa_percent
        ),
        None => format!("{}: no level ({})", cl.verdict, cl.reason),
    }
}

/// Print the summary of a closed-loop certificate.
pub fn print_closed_loop(cl: &verify::closed_loop::ClosedLoopCertificate) {
    println!("{:<28} {}", "closed-loop verdict", cl.verdict);
    if !cl.reason.is_empty() {
        println!("{:<28} {}", "reason", cl.reason);
    }
    println!("{:<28} {}", "controller", cl.law.describe());
    if let Some(sigma) = cl.law_scale {
        println!(
            "{:<28} σ = {sigma}: the formula on σa, σb (the law of σW; the same proof), chosen for the hold at T",
            "law scale"
        );
    }
    let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4e}"));
    println!(
        "{:<28} {} (limited by {})",
        "level c",
        f(cl.c),
        cl.limited_by
    );
    println!("{:<28} {:.4e}", "c_r (W on the ball)", cl.c_r);
    match &cl.ball_fit {
        Some(fit) => println!("{:<28} {}", "ball B_r", fit.describe(cl.r)),
        None => println!("{:<28} r = {} (the spec's)", "ball B_r", cl.r),
    }
    println!(
        "{:<28} {:.2} % of X certified, {:.2} % sampled ({} points)",
        "region of attraction", cl.certified_roa_percent, cl.sampled_roa_percent, cl.samples
    );
    let wdot_note = if cl.law.decrease_implies_wdot() {
        " (the interval bound of dW/dt itself; the decrease is proved through a < ubar |b| of the plant's a, b)"
    } else {
        ""
    };
    println!(
        "{:<28} {}{wdot_note}",
        "max dW/dt on Omega_c",
        f(cl.wdot_upper_max)
    );
    if let (Some(w), Some(c)) = (cl.wdot_upper_max.filter(|w| *w < 0.0), cl.c) {
        // W falls at least |w| per second on Omega_c \ B_r: the claim's only rate
        println!(
            "{:<28} {:.3e} s ((c - c_r) / |max dW/dt|; the claim's worst case, not a typical time)",
            "time to reach Omega_c_r <=",
            (c - cl.c_r) / w.abs()
        );
    }
    println!(
        "{:<28} {} ({} leaves)",
        "closed-loop boxes",
        cl.boxes,
        cl.leaves.len()
    );
    for cx in cl.counterexamples.iter().take(3) {
        println!(
            "{:<28} x = {:?}: W = {:.4e}, dW/dt = {:.4e}",
            "closed-loop counterexample", cx.x, cx.w, cx.wdot
        );
    }
}

/// The closed-loop certificate of a model on a plant (search with default settings).
pub fn closed_loop_certificate(
    model: &Model,
    plant: &symbolic::plant::PlantIr,
    law: symbolic::plant::ControlLaw,
    threads: usize,
) -> anyhow::Result<(
    verify::closed_loop::ClosedLoopCertificate,
    verify::closed_loop::RoaResult,
)> {
    use verify::closed_loop::ClosedLoopConditions;
    let cond = ClosedLoopConditions::build(model, plant, law)?;
    Ok(closed_loop_certificate_on(model, &cond, law, threads))
}

/// The closed-loop certificate on given conditions (the compiled artifact's,
/// or the raw ones), searched with default settings.
pub fn closed_loop_certificate_on(
    model: &Model,
    cond: &verify::closed_loop::ClosedLoopConditions,
    law: symbolic::plant::ControlLaw,
    threads: usize,
) -> (
    verify::closed_loop::ClosedLoopCertificate,
    verify::closed_loop::RoaResult,
) {
    use verify::closed_loop::{certify_roa, ClosedLoopCertificate, RoaConfig};
    let region = Region::from_model(model);
    let mut cfg = RoaConfig::for_region(&region);
    cfg.threads = threads;
    cfg.seed = model.seed;
    let res = certify_roa(cond, &region, &cfg, None);
    let cert = ClosedLoopCertificate::new(&res, law, &region, model.system.u_bar, cfg.samples);
    (cert, res)
}

/// Prove a model and write its certificate folder into `out`. Returns the
/// result and the certificate written.
pub fn verify_model(
    model: &Model,
    model_bytes: &[u8],
    out: &Path,
    cfg: &ProverConfig,
    simplify: bool,
    quiet: bool,
    law: symbolic::plant::ControlLaw,
) -> anyhow::Result<(ProofResult, Certificate)> {
    let t0 = Instant::now();
    // the plant, when the model's spec gives it
    let spec = frontend::closed_loop::spec_of_model(model);
    let plant = match &spec {
        Ok(s) if s.has_plant() => Some(s.require_plant("the closed-loop certificate")?),
        _ => None,
    };
    // with simplification, the one compiled artifact (one egg run): the
    // lifted conditions and the closed loop are proved on it, and the
    // certificate records its hash; without, the raw conditions
    let art = if simplify {
        Some(CompiledArtifact::build(model, plant, law)?)
    } else {
        None
    };
    let c = match &art {
        Some(a) => Conditions::from_artifact(model, a),
        None => Conditions::build(model, false),
    };
    let build_s = t0.elapsed().as_secs_f64();
    if !quiet {
        eprintln!(
            "conditions: {} raw nodes; tapes: {} value / {} gradient instructions ({:.2} s)",
            c.raw_nodes,
            c.value_tape.len(),
            c.grad_tape.len(),
            build_s
        );
    }
    let last = std::sync::Mutex::new(Instant::now());
    let progress = |p: &Progress| {
        let mut l = last.lock().expect("progress lock");
        if !quiet && l.elapsed() > Duration::from_secs(2) {
            *l = Instant::now();
            eprintln!(
                "  {:.1} s: {} boxes, queue {}, {} leaves, {} counterexamples",
                p.elapsed, p.boxes_done, p.queue, p.leaves, p.counterexamples
            );
        }
    };
    let res = prove(&c, &Region::from_model(model), cfg, Some(&progress));
    let mut cert = Certificate::new(model, model_bytes, &c, &res, cfg);
    if let Some(a) = &art {
        cert = cert.with_artifact(a);
    }
    // the closed-loop section whenever the model's spec gives the plant;
    // otherwise the certificate (and the printout) says why there is none
    match (&spec, plant) {
        (Ok(_), Some(plant)) => {
            let (cl, r) = match art.as_ref().and_then(ClosedLoopConditions::from_artifact) {
                Some(cond) => closed_loop_certificate_on(model, &cond, law, cfg.threads),
                None => closed_loop_certificate(model, plant, law, cfg.threads)?,
            };
            if !quiet {
                eprintln!(
                    "closed loop: {} boxes in {:.1} s, {}",
                    r.boxes,
                    r.seconds,
                    roa_line(&cl)
                );
            }
            cert = cert.with_closed_loop(cl);
        }
        (other, _) => {
            let why = match other {
                Ok(_) => super::run::NO_PLANT_REASON.to_string(),
                Err(_) if model.system.spec_toml.trim().is_empty() => {
                    "model.json stores no spec, so the plant (f and g) is unknown".to_string()
                }
                Err(e) => format!("the model's stored spec does not give the plant: {e}"),
            };
            if !quiet {
                eprintln!("closed loop: not available: {why}");
            }
            cert = cert.lifted_only(&why);
        }
    }
    write_certificate_dir(out, &cert, model_bytes)?;
    Ok((res, cert))
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (model, bytes) = koopcert_io::load_model(&args.model)
        .with_context(|| format!("loading {}", args.model.display()))?;
    if args.bench {
        return bench(&model, &args);
    }
    let out = args.out.clone().expect("clap requires --out");
    let external = match args.solver.as_str() {
        "builtin" => None,
        name => Some(
            verify::solver::SolverKind::from_name(name).with_context(|| {
                format!("--solver: unknown solver '{name}' (builtin, z3, cvc5, yices, dreal)")
            })?,
        ),
    };
    // a missing binary is an error before any work is done
    let external = match external {
        Some(kind) => Some(verify::solver::Solver::detect(kind)?),
        None => None,
    };
    let plant_known = frontend::closed_loop::spec_of_model(&model)
        .map(|s| s.plant.is_some())
        .unwrap_or(false);
    let law = super::run::choose_law(args.law.as_deref(), plant_known)?;
    let (res, cert) = verify_model(
        &model,
        &bytes,
        &out,
        &args.config(),
        !args.no_simplify,
        false,
        law,
    )?;
    print_summary(&res);
    println!(
        "{:<28} {}",
        "certificate",
        out.join(verify::certificate::CERT_FILE).display()
    );
    if let Some(solver) = &external {
        external_check(&model, &cert, &out, &res, solver, &args)?;
    }
    match res.verdict {
        Verdict::Proved => Ok(()),
        Verdict::Counterexample(_) => std::process::exit(2),
        Verdict::Unknown(_) => std::process::exit(3),
    }
}

/// The external solver's part of `verify --solver`.
fn external_check(
    model: &Model,
    cert: &Certificate,
    out: &Path,
    res: &ProofResult,
    solver: &verify::solver::Solver,
    args: &Args,
) -> anyhow::Result<()> {
    use verify::solver::SolverKind;
    if solver.kind != SolverKind::DReal {
        if !matches!(res.verdict, Verdict::Proved) {
            println!(
                "{:<28} skipped: per-box re-check needs a proved certificate",
                solver.describe()
            );
            return Ok(());
        }
        // the certificate just written, passed as a value (not read back)
        let req = verify::solver::recheck::RecheckRequest::new(
            solver.kind,
            Duration::from_secs_f64(args.solver_timeout),
        );
        let rep = verify::solver::recheck::recheck_proof(cert, model, None, &req)?;
        return super::check::report_recheck(&rep);
    }
    let c = Conditions::build(model, !args.no_simplify);
    let region = Region::from_model(model);
    // δ below the proved margins only when there is a proof to re-check
    let margins = matches!(res.verdict, Verdict::Proved).then_some(&res.margins);
    let w = verify::solver::certify::write_queries(
        out,
        &c,
        &region,
        None,
        0,
        margins,
        verify::solver::lemmas::LemmaFormat::Ground,
    )?;
    println!("{:<28} {}", "dReal", solver.version);
    println!("{:<28} {}", "dReal delta", w.delta.note);
    let rec = verify::solver::dreal::run_falsification(
        solver,
        &w.dreal,
        &w.delta,
        &c,
        &region,
        &model.system.states,
        Duration::from_secs_f64(args.solver_timeout),
    );
    verify::solver::certify::write_dreal_record(&out.join("smt"), &rec)?;
    let outcome = rec.outcome.as_ref().map_or("none", |o| o.name());
    println!(
        "{:<28} {outcome} on {} ({:.2} s)",
        "dReal (whole region)",
        w.dreal.display(),
        rec.seconds.unwrap_or(0.0),
    );
    use verify::solver::dreal::DRealVerdict;
    match &rec.verdict {
        Some(DRealVerdict::Proved) => println!(
            "{:<28} proved: unsat on the over-approximating falsification query",
            "dReal verdict"
        ),
        Some(DRealVerdict::Counterexample(cx)) => println!(
            "{:<28} counterexample re-checked in f64 and intervals: x = {:?} (positivity fails: {}, decrease fails: {})",
            "dReal verdict", cx.x, cx.positivity_fails, cx.decrease_fails
        ),
        Some(DRealVerdict::Unknown { reason }) => {
            println!("{:<28} unknown: {reason}", "dReal verdict")
        }
        None => println!("{:<28} unknown: no answer", "dReal verdict"),
    }
    Ok(())
}

fn bench(model: &Model, args: &Args) -> anyhow::Result<()> {
    use verify::closed_loop::{
        certify_roa, AffineSteps, ClLeafStatus, NormBound, RoaConfig, SearchOrder,
    };
    use verify::prover::SplitRule;
    let t0 = Instant::now();
    let c = Conditions::build(model, !args.no_simplify);
    println!("system              {}", model.system.name);
    println!("build conditions    {:.3} s", t0.elapsed().as_secs_f64());
    println!(
        "tape sizes          {} value / {} gradient",
        c.value_tape.len(),
        c.grad_tape.len()
    );
    let region = Region::from_model(model);
    for threads in [1usize, 2] {
        let cfg = ProverConfig {
            threads,
            ..args.config()
        };
        let mut times = Vec::new();
        let mut last = None;
        // three runs (their median), or one when a run takes over 5 s
        for _ in 0..3 {
            let r = prove(&c, &region, &cfg, None);
            times.push(r.seconds);
            let slow = r.seconds > 5.0;
            last = Some(r);
            if slow {
                break;
            }
        }
        times.sort_by(f64::total_cmp);
        let r = last.expect("a run");
        let med = times[times.len() / 2];
        println!(
            "threads {threads}: verdict {}, {} boxes, {} leaves, median {:.3} s of {} (min {:.3}), {:.0} boxes/s",
            r.verdict.name(),
            r.boxes,
            r.leaves.len(),
            med,
            times.len(),
            times[0],
            r.boxes as f64 / med
        );
    }
    // the split rules, baseline (widest side) first, in the same run
    let rules = [
        ("widest", SplitRule::Widest),
        ("scaled", SplitRule::Scaled),
        ("smear", SplitRule::Smear),
    ];
    println!(
        "split rule (lifted-model conditions, threads {}):",
        args.threads
    );
    let mut lifted = Vec::new();
    for (name, rule) in rules {
        let cfg = ProverConfig {
            split: rule,
            ..args.config()
        };
        let r = prove(&c, &region, &cfg, None);
        println!(
            "  {name:<7} verdict {:<15} {:>9} boxes {:>9} leaves {:>8.3} s",
            r.verdict.name(),
            r.boxes,
            r.leaves.len(),
            r.seconds
        );
        lifted.push((name, r.verdict.name(), r.boxes, r.seconds));
    }
    let spec = frontend::closed_loop::spec_of_model(model);
    let plant = match &spec {
        Ok(s) if s.has_plant() => Some(s.require_plant("the closed-loop benchmark")?),
        _ => None,
    };
    let mut closed = Vec::new();
    if let Some(plant) = plant {
        let law = super::run::choose_law(args.law.as_deref(), true)?;
        let art = CompiledArtifact::build(model, Some(plant), law)?;
        let cond = ClosedLoopConditions::from_artifact(&art).expect("built with the plant");
        println!(
            "split rule (closed-loop search, law {}, threads {}):",
            law.name(),
            args.threads
        );
        // the last row is the default search; the others are the baselines
        // it was measured against (docs/closed-loop.md, "The search"): the
        // rows before the last two use the affine pass's plain steps
        // (before session 19), the two of those last the same search without
        // the decrease bound along b and with it along b's centre direction
        // only (session 17); then the centre direction with the refined
        // steps (chord linearisation, diagonal products), then the best
        // multiplier with them (sessions 19–21), then the default (best
        // multiplier, second-order forms)
        let mut plain = cond.clone().with_steps(AffineSteps::Plain);
        plain.norm_bound = NormBound::Own;
        let mut centre = plain.clone();
        centre.norm_bound = NormBound::AlongCentre;
        let first_order = cond.clone().with_steps(AffineSteps::Refined);
        let mut centre_refined = first_order.clone();
        centre_refined.norm_bound = NormBound::AlongCentre;
        let searches = [
            (
                "level-by-level, widest",
                SearchOrder::LevelByLevel,
                SplitRule::Widest,
                false,
                &plain,
            ),
            (
                "lowest-W first, widest",
                SearchOrder::LowestW,
                SplitRule::Widest,
                false,
                &plain,
            ),
            (
                "lowest-W first, scaled",
                SearchOrder::LowestW,
                SplitRule::Scaled,
                false,
                &plain,
            ),
            (
                "lowest-W first, smear",
                SearchOrder::LowestW,
                SplitRule::Smear,
                false,
                &plain,
            ),
            (
                "lowest-W, scaled, W<c_r, no direction",
                SearchOrder::LowestW,
                SplitRule::Scaled,
                true,
                &plain,
            ),
            (
                "lowest-W, scaled, W<c_r, direction",
                SearchOrder::LowestW,
                SplitRule::Scaled,
                true,
                &centre,
            ),
            (
                "lowest-W, scaled, W<c_r, direction, refined",
                SearchOrder::LowestW,
                SplitRule::Scaled,
                true,
                &centre_refined,
            ),
            (
                "lowest-W, scaled, W<c_r, best multiplier, refined",
                SearchOrder::LowestW,
                SplitRule::Scaled,
                true,
                &first_order,
            ),
            (
                "lowest-W, scaled, W<c_r, best mult., 2nd order",
                SearchOrder::LowestW,
                SplitRule::Scaled,
                true,
                &cond,
            ),
        ];
        for (name, order, rule, exclude_sublevel, cond) in searches {
            let mut cfg = RoaConfig::for_region(&region);
            cfg.threads = args.threads;
            cfg.seed = model.seed;
            cfg.split = rule;
            cfg.order = order;
            cfg.exclude_sublevel = exclude_sublevel;
            cfg.time_limit = Some(Duration::from_secs_f64(args.time_limit.max(0.0)));
            cfg.max_boxes = args.max_boxes;
            let r = certify_roa(cond, &region, &cfg, None);
            let count =
                |f: fn(&ClLeafStatus) -> bool| r.leaves.iter().filter(|l| f(&l.status)).count();
            println!(
                "  {name:<50} verdict {:<15} {:>9} boxes {:>9} leaves {:>8.3} s  c {}  certified ROA {:.2} %",
                r.verdict.name(),
                r.boxes,
                r.leaves.len(),
                r.seconds,
                r.c.map_or("-".to_string(), |c| format!("{c:.6}")),
                100.0 * r.certified_fraction
            );
            println!(
                "  {:<50} leaves: {} proved, {} in the ball, {} below c_r, {} bounding; c_r {:.4e}; limited by {}",
                "",
                count(|s| matches!(s, ClLeafStatus::Proved(_))),
                count(|s| matches!(s, ClLeafStatus::Excluded)),
                count(|s| matches!(s, ClLeafStatus::Sublevel)),
                count(|s| matches!(s, ClLeafStatus::Bounding { .. })),
                r.c_r,
                r.limited_by
            );
            closed.push((name, r.verdict.name().to_string(), r.boxes, r.seconds, r.c));
        }
    } else {
        println!("closed-loop search: not run (the model's spec gives no plant)");
    }
    let json = serde_json::json!({
        "system": model.system.name,
        "lifted": lifted.iter().map(|(n, v, b, s)| serde_json::json!({"split": n, "verdict": v, "boxes": b, "seconds": s})).collect::<Vec<_>>(),
        "closed_loop": closed.iter().map(|(n, v, b, s, c)| serde_json::json!({"split": n, "verdict": v, "boxes": b, "seconds": s, "c": c})).collect::<Vec<_>>(),
    });
    println!("bench-prover {json}");
    Ok(())
}
