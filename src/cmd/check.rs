//! `koopcert check`: re-check a certificate folder independently of the
//! prover's search code (rebuilds the conditions from the model copy without
//! egg, checks that the leaf boxes cover X, re-proves every leaf); with
//! `--solver z3|cvc5|yices`, also writes the per-box SMT-LIB lemmas of every
//! leaf and has the external solver re-check all of them (streamed to a few
//! solver processes; the files are kept in `DIR/smt/per_box/` with `--keep-smt`).

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use verify::check::CheckedDir;
use verify::solver::lemmas::LemmaFormat;
use verify::solver::recheck::{recheck_proof, CertificateRecheck, RecheckRequest};
use verify::solver::SolverKind;
use verify::VerdictKind;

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

impl Args {
    /// The `--solver` re-check these arguments ask for (`None` without `--solver`).
    fn recheck_request(&self) -> anyhow::Result<Option<RecheckRequest>> {
        let Some(name) = &self.solver else {
            return Ok(None);
        };
        let format = LemmaFormat::from_name(&self.lemmas).with_context(|| {
            format!(
                "--lemmas: unknown format '{}' (ground, quantified)",
                self.lemmas
            )
        })?;
        let solver = SolverKind::from_name(name)
            .filter(|k| *k != SolverKind::DReal)
            .with_context(|| format!("--solver: unknown solver '{name}' (z3, cvc5, yices)"))?;
        Ok(Some(RecheckRequest {
            solver,
            timeout: Duration::from_secs_f64(self.timeout),
            max_refine: self.max_refine,
            format,
            keep_smt: self.keep_smt,
            batch: self.batch,
        }))
    }
}

/// Print a per-box re-check of a certificate (shared by `check` and
/// `verify`); errors unless every check was answered `unsat` and the boxes
/// tile X.
pub fn report_recheck(rep: &CertificateRecheck) -> anyhow::Result<()> {
    let s = &rep.summary;
    println!(
        "{:<30} {} boxes for {} leaves ({} lemmas), {} leaves not written",
        "per-box lemmas",
        s.files_unsat + s.files_other,
        rep.leaves,
        s.lemmas,
        s.leaves_not_written
    );
    super::smt::print_recheck(s);
    anyhow::ensure!(
        rep.confirmed(),
        "{} did not answer unsat on every per-box check: NOT re-checked",
        rep.kind.name()
    );
    println!(
        "{:<30} every per-box check unsat ({})",
        "external re-check",
        rep.kind.name()
    );
    Ok(())
}

/// Confirm that the crate in `dir` prints the certificate's artifact: its
/// `ARTIFACT_SHA256` equals the certificate's `artifact_sha256`, and its
/// `src/lib.rs` holds the artifact's expression functions byte for byte.
fn check_controller(
    dir: &std::path::Path,
    cert: &verify::Certificate,
    art: &symbolic::artifact::CompiledArtifact,
) -> anyhow::Result<()> {
    let Some(hash) = &cert.artifact_sha256 else {
        anyhow::bail!("--controller: the certificate records no artifact hash");
    };
    let lib_path = dir.join("src/lib.rs");
    let lib = std::fs::read_to_string(&lib_path)
        .with_context(|| format!("cannot read {}", lib_path.display()))?;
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
    let recheck = args.recheck_request()?;
    let CheckedDir {
        certificate: cert,
        model,
        model_check,
        report: rep,
    } = verify::check::check_dir(&args.dir)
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
    let mut headline = (rep.verdict, rep.confirmed);
    // the compiled artifact: rebuilt from the model (and the plant), its hash
    // compared, the proved leaves re-proved on its conditions
    // the checker reports a bad model as a problem; the artifact and the plant need a valid one
    model_check.with_context(|| args.dir.join(&cert.model_file).display().to_string())?;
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
        // the artifact check above rebuilt it; no problems means it exists
        let art = arep
            .artifact
            .as_ref()
            .context("--controller: the artifact could not be rebuilt")?;
        check_controller(dir, &cert, art)?;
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
        // the artifact's closed loop (hash checked above) where the raw form
        // does not re-prove: the one the artifact check rebuilt (with the
        // spec's plant and the section's law), not a second egg run
        let art = cert.artifact_sha256.as_ref().and(arep.artifact.as_ref());
        let proved = art.and_then(verify::closed_loop::ClosedLoopConditions::from_artifact);
        let crep = verify::check::check_closed_loop_with(cl, &model, plant, proved.as_ref());
        println!("{:<30} {}", "closed-loop verdict", crep.verdict);
        println!("{:<30} {}", "closed-loop leaves", crep.leaves);
        println!("{:<30} {}", "  re-proved decreasing", crep.proved_ok);
        println!("{:<30} {}", "  confirmed W > c", crep.bounding_ok);
        println!("{:<30} {}", "  confirmed W < c_r", crep.sublevel_ok);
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
        if crep.first_order_only > 0 {
            println!(
                "{:<30} {} (re-proved with the first-order refined steps, the arithmetic of certificates of sessions 19–21)",
                "  first order only", crep.first_order_only
            );
        }
        if crep.plain_steps_only > 0 {
            println!(
                "{:<30} {} (re-proved with the affine pass's plain steps, the arithmetic of certificates before session 19)",
                "  plain steps only", crep.plain_steps_only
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
        headline = (crep.verdict, crep.confirmed);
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
    if headline.0 == VerdictKind::Unknown {
        anyhow::bail!("the certificate's verdict is 'unknown': nothing to confirm");
    }
    anyhow::ensure!(headline.1, "certificate NOT confirmed");
    match &recheck {
        Some(req) if rep.verdict == VerdictKind::Proved => {
            let keep = req.keep_smt.then(|| args.dir.join("smt/per_box"));
            report_recheck(&recheck_proof(&cert, &model, keep, req)?)
        }
        _ => Ok(()),
    }
}
