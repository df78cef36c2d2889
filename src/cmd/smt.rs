//! `koopcert smt`: write the SMT-LIB query families of a model into a folder
//! (`<out>/smt/`): the whole-region falsification queries (dReal with δ,
//! cvc5 with tanh through exp, polynomial relaxation) and, from a built-in
//! proof, one lemma file per leaf box; optionally re-run them with a solver.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;
use verify::solver::lemmas::LemmaFormat;
use verify::solver::recheck::{recheck_smt_files, write_smt_families, SmtRequest};
use verify::solver::SolverKind;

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
    let format = LemmaFormat::from_name(&args.lemmas).with_context(|| {
        format!(
            "--lemmas: unknown format '{}' (ground, quantified)",
            args.lemmas
        )
    })?;
    let recheck = match &args.recheck {
        Some(name) => Some(
            SolverKind::from_name(name)
                .filter(|k| *k != SolverKind::DReal)
                .with_context(|| format!("--recheck: unknown solver '{name}' (z3, cvc5, yices)"))?,
        ),
        None => None,
    };
    let req = SmtRequest {
        per_box: !args.no_per_box,
        max_refine: args.max_refine,
        simplify: !args.no_simplify,
        format,
        prover_time_limit: Duration::from_secs_f64(args.time_limit),
    };
    let fams = write_smt_families(&model, &args.out, &req)?;
    if let Some(p) = &fams.prover {
        println!(
            "{:<28} {} ({} leaves, {:.3} s)",
            "built-in prover", p.verdict, p.leaves, p.seconds
        );
        if fams.written.per_box.is_none() {
            println!(
                "{:<28} not written: the built-in prover did not prove the model",
                "per-box lemmas"
            );
        }
    }
    let w = &fams.written;
    println!(
        "{:<28} {} (delta = {:e}: {})",
        "falsification (dReal)",
        w.dreal.display(),
        w.delta.delta,
        w.delta.note
    );
    println!("{:<28} {}", "falsification (cvc5)", w.cvc5.display());
    println!(
        "{:<28} {}",
        "falsification (polynomial)",
        fams.polynomial.display()
    );
    if let Some(m) = &w.per_box {
        let checks: usize = m.files.iter().map(|f| f.checks).sum();
        let facts: usize = m.files.iter().map(|f| f.facts).sum();
        println!(
            "{:<28} {} files, {checks} checks ({facts} end-point facts), {} leaves not written, {:.2} s",
            "per-box lemmas",
            m.files.len(),
            m.not_written.len(),
            fams.write_seconds
        );
        for (i, why) in m.not_written.iter().take(5) {
            println!("{:<28} leaf {i}: {why}", "");
        }
    }
    if let Some(kind) = recheck {
        let s = recheck_smt_files(&args.out, kind, Duration::from_secs_f64(args.timeout))?;
        print_recheck(&s);
        if !s.all_rechecked() {
            anyhow::bail!("the per-box files were not all re-checked by {}", s.solver);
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
