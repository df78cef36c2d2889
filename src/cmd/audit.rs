//! `koopcert audit`: print Φ, V, a, b and the decrease condition of a model
//! as closed-form expressions after egg simplification (infix and SMT-LIB,
//! node counts before and after), and validate every simplification with z3
//! (`original ≠ simplified` with uninterpreted tanh/sin/cos/exp must be unsat;
//! the queries are sent from memory through the interactive session,
//! `verify::solver::recheck::validate_translation`).

use std::path::PathBuf;
use std::time::Duration;

use symbolic::simplify::Limits;
use verify::solver::recheck::validate_translation;
use verify::solver::{Solver, SolverKind};

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The model file (`model.json`).
    pub model: PathBuf,
    /// Also write the print-out and the validation queries into this folder.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Skip translation validation (no solver needed).
    #[arg(long)]
    pub no_validate: bool,
    /// Solver for translation validation (z3 or cvc5).
    #[arg(long, default_value = "z3")]
    pub solver: String,
    /// Timeout per validation query, seconds.
    #[arg(long, default_value_t = 60.0)]
    pub timeout: f64,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (model, _) = koopcert_io::load_model(&args.model)?;
    let a = emit::audit::audit(&model, &Limits::default());
    let text = a.render()?;
    print!("{text}");
    let queries = a.validation_queries()?;
    if let Some(out) = &args.out {
        koopcert_io::write_atomic(&out.join("audit.txt"), text.as_bytes())?;
        for (name, q) in &queries {
            koopcert_io::write_atomic(&out.join(format!("validate_{name}.smt2")), q.as_bytes())?;
        }
    }
    if args.no_validate {
        return Ok(());
    }
    let kind = SolverKind::from_name(&args.solver)
        .ok_or_else(|| anyhow::anyhow!("--solver: unknown solver '{}'", args.solver))?;
    let solver = Solver::detect(kind)?;
    println!("\n== translation validation with {}", solver.describe());
    let reports = validate_translation(&solver, &queries, Duration::from_secs_f64(args.timeout));
    let mut bad = 0;
    for r in &reports {
        println!("{:<12} {:<10} {:.3} s", r.name, r.answer(), r.seconds);
        if !r.validated() {
            bad += 1;
        }
    }
    if bad > 0 {
        anyhow::bail!(
            "{bad} of {} simplifications were not validated (answer was not unsat)",
            queries.len()
        );
    }
    println!("all {} simplifications validated (unsat)", queries.len());
    Ok(())
}
