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
    /// Use the Lin–Sontag bounded formula (‖u‖₂ ≤ ū) on the lifted model's a, b.
    #[arg(long)]
    pub saturate: bool,
    /// The law: `plant-lin-sontag`, `lin-sontag`, `plant-sontag` or `sontag`
    /// (the plant laws apply the formula to ∇W·f, ∇W·G of the plant in the
    /// model's spec; `koopcert run` ships `plant-lin-sontag` when f and g are
    /// known). Without it: the law `koopcert run` deploys for this model
    /// (`plant-lin-sontag` when its spec gives f and g, else `lin-sontag`);
    /// `lin-sontag` with --saturate.
    #[arg(long)]
    pub law: Option<String>,
    /// σ of the law, applied to (σa, σb): the law of the CLF σW. Without it:
    /// the σ `koopcert run` chose (the certificate's `law_scale`), read from
    /// `DIR/cert/certificate.json` beside `DIR/model.json` when that
    /// certificate is of this model and law, so the crate is the one the run
    /// wrote; else 1.
    #[arg(long)]
    pub law_scale: Option<f64>,
    /// A `certificate.json` whose summary goes into the crate's README.
    #[arg(long)]
    pub certificate: Option<PathBuf>,
}

/// Run the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    let (model, model_bytes) = koopcert_io::load_model(&args.model)?;
    // the model's spec, read once: the default law, the operating point and
    // the plant of the artifact come from it
    let spec = frontend::closed_loop::spec_of_model(&model).ok();
    let plant = spec.as_ref().and_then(|s| s.plant.as_ref());
    // a plant law without f and g is refused here (run::choose_law)
    let law = super::law_of_args(args.law.as_deref(), args.saturate, plant.is_some())?;
    let (law_scale, from) =
        super::law_scale_for_model(args.law_scale, (&args.model, &model_bytes), law)?;
    if let Some(from) = from {
        eprintln!("note: {from}");
    }
    let certificate_summary = match &args.certificate {
        Some(p) => Some(crate::report::crate_certificate_summary_of_file(p)?),
        None => None,
    };
    let opts = emit::rust::EmitOptions {
        saturate: law.bounded(),
        certificate_summary,
        source_name: args
            .model
            .file_name()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "model.json".into()),
        operating_point: spec.as_ref().and_then(|s| s.operating_point.clone()),
        law_scale: (law_scale != 1.0).then_some(law_scale),
    };
    // the model's compiled artifact (with the plant of its spec, when given,
    // and the chosen law): the hash the crate records is the one a certificate
    // of the same model and law records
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
        law.name(),
        if args.certificate.is_some() {
            ", certificate summary in README.md"
        } else {
            ", no certificate"
        },
        args.out.display()
    );
    Ok(())
}
