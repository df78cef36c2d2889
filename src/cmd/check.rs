//! `koopcert check`: re-check a certificate folder independently of the
//! prover's search code (rebuilds the conditions from the model copy without
//! egg, checks that the leaf boxes cover X, re-proves every leaf); with
//! `--solver z3|cvc5|yices`, also writes the per-box SMT-LIB lemma files into
//! `DIR/smt/per_box/` and has the external solver re-check every one of them.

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
    /// Per-file timeout of the external solver, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Bisection levels allowed to refine a leaf the lemmas cannot prove
    /// (capped at `verify::solver::certify::MAX_REFINE_CAP` = 8).
    #[arg(long, default_value_t = verify::solver::certify::MAX_REFINE_CAP)]
    pub max_refine: usize,
}

/// Write the per-box lemma files of a proved certificate and re-run them with
/// `solver`. Errors unless every check was answered `unsat`.
pub fn recheck_with_solver(
    dir: &std::path::Path,
    solver: &str,
    timeout: f64,
    max_refine: usize,
) -> anyhow::Result<()> {
    let cert = verify::certificate::read_certificate(dir)?;
    anyhow::ensure!(
        cert.verdict == "proved",
        "{}: verdict '{}': only a proved certificate can be re-checked box by box",
        dir.display(),
        cert.verdict
    );
    let (model, _) = verify::load_model(&dir.join(&cert.model_file))?;
    // the lemmas re-prove the graph the prover proved (egg-simplified when the
    // certificate records egg runs; `koopcert audit` validates that step)
    let c = verify::Conditions::build(&model, !cert.simplify.is_empty());
    let region = verify::Region::from_model(&model);
    let leaves = verify::solver::certify::leaves_from_proof(&cert.leaves)
        .context("the certificate's leaves do not form a proof")?;
    let w = verify::solver::certify::write_queries(
        dir,
        &c,
        &region,
        Some(&leaves),
        max_refine,
        Some(&cert.margins),
    )?;
    if let Some(m) = &w.per_box {
        let checks: usize = m.files.iter().map(|f| f.checks).sum();
        println!(
            "{:<30} {} files, {checks} checks, {} leaves not written",
            "per-box lemma files",
            m.files.len(),
            m.not_written.len()
        );
    }
    let t0 = std::time::Instant::now();
    let ok = super::smt::recheck_certificate(dir, solver, timeout)?;
    println!(
        "{:<30} {:.1}",
        "external re-check time (s)",
        t0.elapsed().as_secs_f64()
    );
    anyhow::ensure!(
        ok,
        "{solver} did not answer unsat on every per-box check: NOT re-checked"
    );
    println!(
        "{:<30} every per-box check unsat ({solver})",
        "external re-check"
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
    if cert.closed_loop.is_none() {
        if let Some(why) = &cert.no_closed_loop {
            println!("{:<30} absent: {why}", "closed-loop section");
        }
    }
    if let Some(cl) = &cert.closed_loop {
        let (model, _) = verify::load_model(&args.dir.join(&cert.model_file))?;
        let (spec, _) = frontend::closed_loop::plant_of_model(&model).context(
            "the certificate has a closed-loop section but the model's spec does not give the plant",
        )?;
        let plant = spec.require_plant("re-checking the closed-loop section")?;
        let crep = verify::check::check_closed_loop(cl, &model, plant);
        println!("{:<30} {}", "closed-loop verdict", crep.verdict);
        println!("{:<30} {}", "closed-loop leaves", crep.leaves);
        println!("{:<30} {}", "  re-proved decreasing", crep.proved_ok);
        println!("{:<30} {}", "  confirmed W > c", crep.bounding_ok);
        println!(
            "{:<30} {}",
            "  counterexamples confirmed", crep.counterexamples_ok
        );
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
        Some(solver) if rep.verdict == "proved" => {
            recheck_with_solver(&args.dir, solver, args.timeout, args.max_refine)
        }
        _ => Ok(()),
    }
}
