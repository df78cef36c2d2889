//! `koopcert check`: re-check a certificate folder independently of the
//! prover's search code (rebuilds the conditions from the model copy without
//! egg, checks that the leaf boxes cover X, re-proves every leaf); with
//! `--solver z3|cvc5|yices`, also writes the per-box SMT-LIB lemmas of every
//! leaf and has the external solver re-check all of them (streamed to a few
//! solver processes; the files are kept in `DIR/smt/per_box/` with `--keep-smt`).

use std::path::PathBuf;

use anyhow::Context;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The certificate folder (holding `certificate.json` and `model.json`).
    pub dir: PathBuf,
    /// Also re-check every leaf box with this external solver (z3, cvc5, yices).
    #[arg(long)]
    pub solver: Option<String>,
    /// Per-box timeout of the external solver, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Bisection levels allowed to refine a leaf the lemmas cannot prove
    /// (capped at `verify::solver::certify::MAX_REFINE_CAP` = 8).
    #[arg(long, default_value_t = verify::solver::certify::MAX_REFINE_CAP)]
    pub max_refine: usize,
    /// Lemma format: `ground` (closed formulas, a few checks per box, streamed
    /// to few processes) or `quantified` (one check per node step and one
    /// process per box, as before; ~12x the CPU on z3).
    #[arg(long, default_value = "ground")]
    pub lemmas: String,
    /// Also keep the lemma files in `DIR/smt/per_box/` (with a manifest that
    /// `koopcert smt`-style re-runs read); by default they are only streamed.
    #[arg(long)]
    pub keep_smt: bool,
    /// Leaf boxes per solver process.
    #[arg(long, default_value_t = verify::solver::certify::RECHECK_BATCH)]
    pub batch: usize,
    /// Also confirm that this controller crate (the folder holding
    /// `src/lib.rs`) prints the certificate's compiled artifact: its
    /// `ARTIFACT_SHA256` is the certificate's and its expression functions are
    /// the artifact's, byte for byte.
    #[arg(long)]
    pub controller: Option<PathBuf>,
}

/// How `--solver` re-checks (shared by `check` and `verify`).
#[derive(Clone, Debug)]
pub struct RecheckArgs {
    /// Solver name.
    pub solver: String,
    /// Per-box timeout, seconds.
    pub timeout: f64,
    /// Refinement levels.
    pub max_refine: usize,
    /// Lemma format name.
    pub lemmas: String,
    /// Keep the files.
    pub keep_smt: bool,
    /// Leaf boxes per process.
    pub batch: usize,
}

impl RecheckArgs {
    /// Defaults for `solver` with a per-box `timeout`.
    pub fn new(solver: &str, timeout: f64) -> Self {
        RecheckArgs {
            solver: solver.into(),
            timeout,
            max_refine: verify::solver::certify::MAX_REFINE_CAP,
            lemmas: "ground".into(),
            keep_smt: false,
            batch: verify::solver::certify::RECHECK_BATCH,
        }
    }
}

/// Write the per-box lemmas of a proved certificate and have `solver`
/// re-check them (streamed; files only with `keep_smt`). Prints the counts,
/// time, bytes sent and written, and errors unless every check was answered
/// `unsat` and the boxes tile X.
pub fn recheck_with_solver(dir: &std::path::Path, a: &RecheckArgs) -> anyhow::Result<()> {
    let cert = verify::certificate::read_certificate(dir)?;
    anyhow::ensure!(
        cert.verdict == "proved",
        "{}: verdict '{}': only a proved certificate can be re-checked box by box",
        dir.display(),
        cert.verdict
    );
    let format = verify::solver::lemmas::LemmaFormat::from_name(&a.lemmas).with_context(|| {
        format!(
            "--lemmas: unknown format '{}' (ground, quantified)",
            a.lemmas
        )
    })?;
    let kind = verify::solver::SolverKind::from_name(&a.solver)
        .filter(|k| *k != verify::solver::SolverKind::DReal)
        .with_context(|| format!("--solver: unknown solver '{}' (z3, cvc5, yices)", a.solver))?;
    let solver = verify::solver::Solver::detect(kind)?;
    let (model, _) = verify::load_model(&dir.join(&cert.model_file))?;
    // the lemmas re-prove the graph the prover proved (egg-simplified when the
    // certificate records egg runs; `koopcert audit` validates that step)
    let c = verify::Conditions::build(&model, !cert.simplify.is_empty());
    let region = verify::Region::from_model(&model);
    let leaves = verify::solver::certify::leaves_from_proof(&cert.leaves)
        .context("the certificate's leaves do not form a proof")?;
    let opts = verify::solver::certify::RecheckOptions {
        timeout: std::time::Duration::from_secs_f64(a.timeout),
        format,
        max_depth: a.max_refine,
        batch: a.batch,
        keep: a.keep_smt.then(|| dir.join("smt/per_box")),
    };
    let s = verify::solver::certify::recheck_leaves(
        &c.graph,
        &c.roots,
        &region.x_lb,
        &region.x_ub,
        region.r,
        &leaves,
        &solver,
        &opts,
    )?;
    println!(
        "{:<30} {} boxes for {} leaves ({} lemmas), {} leaves not written",
        "per-box lemmas",
        s.files_unsat + s.files_other,
        leaves.len(),
        s.lemmas,
        s.leaves_not_written
    );
    super::smt::print_recheck(&s);
    anyhow::ensure!(
        s.all_rechecked(),
        "{} did not answer unsat on every per-box check: NOT re-checked",
        a.solver
    );
    println!(
        "{:<30} every per-box check unsat ({})",
        "external re-check", a.solver
    );
    Ok(())
}

/// Confirm that the crate in `dir` prints the certificate's artifact: its
/// `ARTIFACT_SHA256` equals the certificate's `artifact_sha256`, and its
/// `src/lib.rs` holds the artifact's expression functions byte for byte.
fn check_controller(
    dir: &std::path::Path,
    cert: &verify::Certificate,
    model: &symbolic::nn::ModelFile,
    plant: Option<&symbolic::plant::PlantIr>,
) -> anyhow::Result<()> {
    let Some(hash) = &cert.artifact_sha256 else {
        anyhow::bail!("--controller: the certificate records no artifact hash");
    };
    let lib_path = dir.join("src/lib.rs");
    let lib = std::fs::read_to_string(&lib_path)
        .with_context(|| format!("cannot read {}", lib_path.display()))?;
    let law = cert
        .closed_loop
        .as_ref()
        .map_or(symbolic::plant::ControlLaw::LinSontag, |c| c.law);
    let plant = if cert.closed_loop.is_some() {
        plant
    } else {
        None
    };
    let art = symbolic::artifact::CompiledArtifact::build(model, plant, law)?;
    let expressions = emit::rust::expression_source(&art.controller)?;
    let hash_line = format!("pub const ARTIFACT_SHA256: &str = \"{hash}\";");
    anyhow::ensure!(
        lib.contains(&hash_line),
        "{}: the crate does not record the certificate's artifact hash {hash}: NOT the certified controller",
        lib_path.display()
    );
    anyhow::ensure!(
        lib.contains(&expressions),
        "{}: the crate's expression functions (lift, clf_lifted, decrease_terms) differ from the certificate's artifact: NOT the certified controller",
        lib_path.display()
    );
    println!(
        "{:<30} {} prints the artifact",
        "controller crate",
        dir.display()
    );
    Ok(())
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rep = verify::check::check_dir(&args.dir)
        .with_context(|| format!("checking {}", args.dir.display()))?;
    println!("{:<30} {}", "certificate verdict", rep.verdict);
    println!("{:<30} {}", "leaf boxes", rep.leaves);
    println!(
        "{:<30} {}",
        "re-proved, stated argument", rep.stated_argument_ok
    );
    println!(
        "{:<30} {}",
        "re-proved, local bisection", rep.needed_local_split
    );
    println!("{:<30} {}", "excluded (inside the ball)", rep.excluded_ok);
    println!(
        "{:<30} {}",
        "counterexamples confirmed", rep.counterexamples_ok
    );
    for p in rep.problems.iter().take(20) {
        println!("problem: {p}");
    }
    // the closed-loop section, re-proved on the plant rebuilt from the model's spec
    let cert = verify::certificate::read_certificate(&args.dir)?;
    let mut headline = (rep.verdict.clone(), rep.confirmed);
    // the compiled artifact: rebuilt from the model (and the plant), its hash
    // compared, the proved leaves re-proved on its conditions
    let (model, _) = verify::load_model(&args.dir.join(&cert.model_file))?;
    let plant_spec = match &cert.closed_loop {
        Some(_) => frontend::closed_loop::plant_of_model(&model)
            .ok()
            .map(|(s, _)| s),
        None => None,
    };
    let plant = plant_spec.as_ref().and_then(|s| s.plant.as_ref());
    let arep = verify::check::check_artifact(&cert, &model, plant);
    match &arep.recorded {
        Some(h) if arep.problems.is_empty() => {
            println!("{:<30} {h} (rebuilt: same)", "compiled artifact");
            println!(
                "{:<30} {}",
                "re-proved on the artifact", arep.leaves_reproved
            );
        }
        Some(_) => {}
        None => println!(
            "{:<30} not recorded (certificate written before artifacts or with --no-simplify)",
            "compiled artifact"
        ),
    }
    for p in &arep.problems {
        println!("problem (artifact): {p}");
    }
    if !arep.problems.is_empty() {
        anyhow::bail!(
            "certificate NOT confirmed: its compiled artifact does not match ({} problems)",
            arep.problems.len()
        );
    }
    if let Some(dir) = &args.controller {
        check_controller(dir, &cert, &model, plant)?;
    }
    if cert.closed_loop.is_none() {
        if let Some(why) = &cert.no_closed_loop {
            println!("{:<30} absent: {why}", "closed-loop section");
        }
    }
    if let Some(cl) = &cert.closed_loop {
        let (spec, _) = frontend::closed_loop::plant_of_model(&model).context(
            "the certificate has a closed-loop section but the model's spec does not give the plant",
        )?;
        let plant = spec.require_plant("re-checking the closed-loop section")?;
        // the artifact's closed loop (hash checked above) where the raw form does not re-prove
        let art = cert.artifact_sha256.as_ref().and_then(|_| {
            symbolic::artifact::CompiledArtifact::build(&model, Some(plant), cl.law).ok()
        });
        let proved = art
            .as_ref()
            .and_then(verify::closed_loop::ClosedLoopConditions::from_artifact);
        let crep = verify::check::check_closed_loop_with(cl, &model, plant, proved.as_ref());
        println!("{:<30} {}", "closed-loop verdict", crep.verdict);
        println!("{:<30} {}", "closed-loop leaves", crep.leaves);
        println!("{:<30} {}", "  re-proved decreasing", crep.proved_ok);
        println!("{:<30} {}", "  confirmed W > c", crep.bounding_ok);
        println!(
            "{:<30} {}",
            "  counterexamples confirmed", crep.counterexamples_ok
        );
        if crep.artifact_only > 0 {
            println!(
                "{:<30} {} (confirmed on the artifact's simplified conditions only: these rely on egg's rewrites, validated by the audit's validate_*.smt2)",
                "  not re-proved on raw", crep.artifact_only
            );
        }
        for p in crep.problems.iter().take(20) {
            println!("problem (closed loop): {p}");
        }
        if !crep.problems.is_empty() {
            anyhow::bail!(
                "closed-loop certificate NOT confirmed ({} problems)",
                crep.problems.len()
            );
        }
        if crep.confirmed {
            println!(
                "{:<30} confirmed: {}",
                "closed-loop result",
                super::verify::roa_line(cl)
            );
        }
        headline = (crep.verdict.clone(), crep.confirmed);
    }
    if !rep.problems.is_empty() {
        anyhow::bail!(
            "certificate NOT confirmed ({} problems)",
            rep.problems.len()
        );
    }
    if rep.confirmed {
        println!("{:<30} confirmed", "result");
    }
    if headline.0 == "unknown" {
        anyhow::bail!("the certificate's verdict is 'unknown': nothing to confirm");
    }
    anyhow::ensure!(headline.1, "certificate NOT confirmed");
    match &args.solver {
        Some(solver) if rep.verdict == "proved" => recheck_with_solver(
            &args.dir,
            &RecheckArgs {
                solver: solver.clone(),
                timeout: args.timeout,
                max_refine: args.max_refine,
                lemmas: args.lemmas.clone(),
                keep_smt: args.keep_smt,
                batch: args.batch,
            },
        ),
        _ => Ok(()),
    }
}
