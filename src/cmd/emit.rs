//! `koopcert emit model.json --out controller/ [--saturate] [--certificate cert/certificate.json]`:
//! write a standalone `no_std` Rust controller crate (Sontag's formula on
//! the model's CLF, from the simplified IR that the verifier reads).

use std::path::PathBuf;

use anyhow::Context as _;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// The trained model (`model.json`).
    pub model: PathBuf,
    /// Output folder of the crate (created if needed; files are replaced).
    #[arg(long)]
    pub out: PathBuf,
    /// Use the Lin–Sontag bounded formula (‖u‖₂ ≤ ū) instead of Sontag's.
    #[arg(long)]
    pub saturate: bool,
    /// A `certificate.json` whose summary goes into the crate's README.
    #[arg(long)]
    pub certificate: Option<PathBuf>,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (model, _) = koopcert_io::load_model(&args.model)?;
    let certificate_summary = match &args.certificate {
        Some(p) => Some(crate::report::certificate_markdown(p)?),
        None => None,
    };
    let opts = emit::rust::EmitOptions {
        saturate: args.saturate,
        certificate_summary,
        source_name: args
            .model
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model.json".into()),
    };
    // the model's compiled artifact (with the plant of its spec, when given,
    // and the chosen law): the hash the crate records is the one a certificate
    // of the same model and law records
    let spec = frontend::closed_loop::spec_of_model(&model).ok();
    let plant = spec.as_ref().and_then(|s| s.plant.as_ref());
    let law = if args.saturate {
        symbolic::plant::ControlLaw::LinSontag
    } else {
        symbolic::plant::ControlLaw::Sontag
    };
    let art = symbolic::artifact::CompiledArtifact::build(&model, plant, law)
        .context("cannot compile the model's artifact")?;
    let krate = emit::rust::generate_from_artifact(&model, &art, &opts)
        .context("cannot generate the controller crate")?;
    krate
        .write_to(&args.out)
        .with_context(|| format!("cannot write the crate to {}", args.out.display()))?;
    let lines = krate.file("src/lib.rs").map_or(0, |s| s.lines().count());
    println!(
        "wrote crate '{}' ({} law, {lines} lines of src/lib.rs{}) to {}",
        krate.package,
        if args.saturate {
            "Lin–Sontag"
        } else {
            "Sontag"
        },
        if args.certificate.is_some() {
            ", certificate summary in README.md"
        } else {
            ", no certificate"
        },
        args.out.display()
    );
    Ok(())
}
