//! `koopcert smt`: write the SMT-LIB query families of a model into a folder
//! (`<out>/smt/`): the whole-region falsification queries (dReal with δ,
//! cvc5 with tanh through exp, polynomial relaxation) and, from a built-in
//! proof, one lemma file per leaf box; optionally re-run them with a solver.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use verify::prover::Verdict;
use verify::solver::certify::{leaves_from_proof, recheck_per_box, write_queries};
use verify::solver::lemmas::LemmaFormat;
use verify::solver::queries::Falsification;
use verify::solver::{Solver, SolverKind};
use verify::{prove, Conditions, ProverConfig, Region};

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The model file (`model.json`).
    pub model: PathBuf,
    /// Output folder (the files go to `<out>/smt/`).
    #[arg(long)]
    pub out: PathBuf,
    /// Do not run the built-in prover; write only the whole-region queries.
    #[arg(long)]
    pub no_per_box: bool,
    /// Bisection levels allowed to refine a leaf the lemmas cannot prove
    /// (capped at `verify::solver::certify::MAX_REFINE_CAP` = 8).
    #[arg(long, default_value_t = verify::solver::certify::MAX_REFINE_CAP)]
    pub max_refine: usize,
    /// Skip egg simplification of the conditions.
    #[arg(long)]
    pub no_simplify: bool,
    /// Re-run every per-box file with this solver (z3, cvc5, yices).
    #[arg(long)]
    pub recheck: Option<String>,
    /// Per-box timeout in seconds for --recheck.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Lemma format of the per-box files: `ground` (closed formulas, a few
    /// checks per box) or `quantified` (one check per node step).
    #[arg(long, default_value = "ground")]
    pub lemmas: String,
    /// Prover time limit in seconds.
    #[arg(long, default_value_t = 600.0)]
    pub time_limit: f64,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (model, _) = koopcert_io::load_model(&args.model)?;
    let c = Conditions::build(&model, !args.no_simplify);
    let region = Region::from_model(&model);
    let (leaves, margins) = if args.no_per_box {
        (None, None)
    } else {
        let t0 = Instant::now();
        let cfg = ProverConfig {
            time_limit: Some(Duration::from_secs_f64(args.time_limit)),
            ..ProverConfig::default()
        };
        let res = prove(&c, &region, &cfg, None);
        println!(
            "{:<28} {} ({} leaves, {:.3} s)",
            "built-in prover",
            res.verdict.name(),
            res.leaves.len(),
            t0.elapsed().as_secs_f64()
        );
        match (&res.verdict, leaves_from_proof(&res.leaves)) {
            (Verdict::Proved, Some(l)) => (Some(l), Some(res.margins.clone())),
            _ => {
                println!(
                    "{:<28} not written: the built-in prover did not prove the model",
                    "per-box lemmas"
                );
                (None, None)
            }
        }
    };
    let format = LemmaFormat::from_name(&args.lemmas).with_context(|| {
        format!(
            "--lemmas: unknown format '{}' (ground, quantified)",
            args.lemmas
        )
    })?;
    let t1 = Instant::now();
    let w = write_queries(
        &args.out,
        &c,
        &region,
        leaves.as_deref(),
        args.max_refine,
        margins.as_ref(),
        format,
    )?;
    let f = Falsification {
        graph: &c.graph,
        roots: [c.roots[0], c.roots[1], c.roots[2]],
        x_lb: &region.x_lb,
        x_ub: &region.x_ub,
        r: region.r,
    };
    let poly = args.out.join("smt/falsify_polynomial.smt2");
    koopcert_io::write_atomic(&poly, f.polynomial()?.as_bytes())?;
    println!(
        "{:<28} {} (delta = {:e}: {})",
        "falsification (dReal)",
        w.dreal.display(),
        w.delta.delta,
        w.delta.note
    );
    println!("{:<28} {}", "falsification (cvc5)", w.cvc5.display());
    println!("{:<28} {}", "falsification (polynomial)", poly.display());
    if let Some(m) = &w.per_box {
        let checks: usize = m.files.iter().map(|f| f.checks).sum();
        let facts: usize = m.files.iter().map(|f| f.facts).sum();
        println!(
            "{:<28} {} files, {checks} checks ({facts} end-point facts), {} leaves not written, {:.2} s",
            "per-box lemmas",
            m.files.len(),
            m.not_written.len(),
            t1.elapsed().as_secs_f64()
        );
        for (i, why) in m.not_written.iter().take(5) {
            println!("{:<28} leaf {i}: {why}", "");
        }
    }
    if let Some(name) = &args.recheck {
        let kind = SolverKind::from_name(name)
            .with_context(|| format!("--recheck: unknown solver '{name}' (z3, cvc5, yices)"))?;
        let solver = Solver::detect(kind)?;
        let s = recheck_per_box(
            &args.out.join("smt/per_box"),
            &solver,
            Duration::from_secs_f64(args.timeout),
        )?;
        print_recheck(&s);
        if !s.all_rechecked() {
            anyhow::bail!(
                "the per-box files were not all re-checked by {}",
                solver.describe()
            );
        }
    }
    Ok(())
}

/// Print a re-check summary: answers, tiling, time, bytes and solver runs.
pub fn print_recheck(s: &verify::solver::certify::RecheckSummary) {
    let mb = |b: u64| format!("{:.1} MB", b as f64 / 1e6);
    println!("{:<28} {}", "solver", s.solver);
    println!(
        "{:<28} {} unsat, {} other",
        "boxes", s.files_unsat, s.files_other
    );
    println!(
        "{:<28} {} unsat, other {:?}",
        "checks", s.checks_unsat, s.checks_other
    );
    println!(
        "{:<28} {}",
        "leaves tile X",
        if s.tiling_ok {
            "yes".to_string()
        } else {
            format!("no: {}", s.tiling_error.clone().unwrap_or_default())
        }
    );
    println!(
        "{:<28} {:.2} s wall, {:.2} s solver total, {:.2} s writing lemmas",
        "time", s.seconds, s.solver_seconds, s.lemma_seconds
    );
    println!(
        "{:<28} {} sent to the solver, {} of files written",
        "bytes",
        mb(s.bytes_sent),
        mb(s.bytes_written)
    );
    println!(
        "{:<28} {} processes, {} (check-sat), {} boxes re-run alone",
        "solver runs", s.processes, s.check_sats, s.rerun
    );
    if let Some((t, f)) = &s.slowest {
        println!("{:<28} {f} ({t:.3} s)", "slowest box");
    }
    for (f, o) in s.failures.iter().take(5) {
        println!("{:<28} {f}: {o}", "not re-checked");
    }
}
