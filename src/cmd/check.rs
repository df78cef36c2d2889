//! `koopcert check`: re-check a certificate folder independently of the
//! prover's search code (rebuilds the conditions from the model copy without
//! egg, checks that the leaf boxes cover X, re-proves every leaf).

use std::path::PathBuf;

use anyhow::Context;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The certificate folder (holding `certificate.json` and `model.json`).
    pub dir: PathBuf,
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
    if rep.confirmed {
        println!("{:<30} confirmed", "result");
        Ok(())
    } else if rep.verdict == "unknown" && rep.problems.is_empty() {
        anyhow::bail!("the certificate's verdict is 'unknown': nothing to confirm")
    } else {
        anyhow::bail!(
            "certificate NOT confirmed ({} problems)",
            rep.problems.len()
        )
    }
}
