//! `koopcert audit`: print Φ, V, a, b and the decrease condition of a model
//! as closed-form expressions after egg simplification (infix and SMT-LIB,
//! node counts before and after), and validate every simplification with z3
//! (`original ≠ simplified` with uninterpreted tanh/sin/cos/exp must be unsat).

use std::path::PathBuf;
use std::time::Duration;

use symbolic::simplify::Limits;
use verify::solver::certify::write_atomic;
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
    let (model, _) = verify::load_model(&args.model)?;
    let a = emit::audit::audit(&model, &Limits::default());
    let text = a.render()?;
    print!("{text}");
    let queries = a.validation_queries()?;
    if let Some(out) = &args.out {
        write_atomic(&out.join("audit.txt"), &text)?;
        for (name, q) in &queries {
            write_atomic(&out.join(format!("validate_{name}.smt2")), q)?;
        }
    }
    if args.no_validate {
        return Ok(());
    }
    let kind = SolverKind::from_name(&args.solver)
        .ok_or_else(|| anyhow::anyhow!("--solver: unknown solver '{}'", args.solver))?;
    let solver = Solver::detect(kind)?;
    let dir = tempfile_dir()?;
    println!("\n== translation validation with {}", solver.describe());
    let mut bad = 0;
    for (name, q) in &queries {
        let p = dir.join(format!("validate_{name}.smt2"));
        write_atomic(&p, q)?;
        let r = solver.run_file(&p, 1, Duration::from_secs_f64(args.timeout));
        let o = &r.outcomes[0];
        println!("{:<12} {:<10} {:.3} s", name, o.name(), r.seconds);
        if !o.is_unsat() {
            bad += 1;
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    if bad > 0 {
        anyhow::bail!(
            "{bad} of {} simplifications were not validated (answer was not unsat)",
            queries.len()
        );
    }
    println!("all {} simplifications validated (unsat)", queries.len());
    Ok(())
}

fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let d = std::env::temp_dir().join(format!("koopcert-audit-{}", std::process::id()));
    std::fs::create_dir_all(&d)?;
    Ok(d)
}
