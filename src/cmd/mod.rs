//! One module per subcommand, and the spec + data loading that `run` and
//! `train` share.

pub mod audit;
pub mod bench_pipeline;
pub mod bench_verify;
pub mod check;
pub mod check_spec;
pub mod data;
pub mod emit;
pub mod eval;
pub mod new;
pub mod run;
pub mod simulate;
pub mod smt;
pub mod systems;
pub mod train;
pub mod verify;

use std::path::Path;

use anyhow::Context as _;
use frontend::data::Dataset;
use frontend::spec::{DataSource, SystemSpec};

/// A spec with its training data: read from `--data` (which wins over the
/// spec's `data` key, with a note), from the `data` key, or generated from the
/// plant. A data-only spec without data is refused. When the spec leaves X
/// out, X is taken from the data (a printed warning gives the box).
pub fn spec_and_data(
    system: &str,
    cli_data: Option<&Path>,
) -> anyhow::Result<(SystemSpec, Dataset, DataSource)> {
    let mut spec =
        frontend::spec::load(system).with_context(|| format!("loading system '{system}'"))?;
    let source = spec.data_source(cli_data)?;
    if let (DataSource::Cli(p), Some(key)) = (&source, &spec.data) {
        eprintln!(
            "note: --data {} is used instead of the spec's `data = \"{}\"` (line {})",
            p.display(),
            key.written,
            key.line
        );
    }
    let ds = match source.path() {
        Some(p) => {
            let what = match &source {
                DataSource::SpecKey(_) => format!(
                    "reading the data of {} (its `data` key, line {})",
                    spec.origin,
                    spec.data.as_ref().map_or(0, |k| k.line)
                ),
                _ => format!("reading --data {}", p.display()),
            };
            Dataset::read_csv(p, spec.n(), spec.m()).context(what)?
        }
        None => frontend::data::generate(
            &spec,
            spec.training.trajectories,
            spec.training.horizon,
            spec.training.data_seed,
        )?,
    };
    if let Some(warning) = spec.box_from_data(&ds)? {
        eprintln!("{warning}");
    }
    Ok((spec, ds, source))
}

/// The law of a command that takes `--law NAME` beside the older `--saturate`
/// switch: `--law` when given; else Lin–Sontag on the lifted model with
/// `--saturate` (as before `--law` existed); else the law `koopcert run`
/// deploys ([`run::choose_law`]: Lin–Sontag on the plant when `plant_known`,
/// on the lifted model otherwise), so `simulate`, `emit` and `eval` run what
/// a run ships unless told otherwise.
pub fn law_of_args(
    law: Option<&str>,
    saturate: bool,
    plant_known: bool,
) -> anyhow::Result<symbolic::plant::ControlLaw> {
    use symbolic::plant::ControlLaw;
    match law {
        Some(n) => {
            let l = run::choose_law(Some(n), plant_known)?;
            anyhow::ensure!(
                !saturate || l.bounded(),
                "--saturate asks for the bounded formula, but --law {n} is unbounded"
            );
            Ok(l)
        }
        None if saturate => Ok(ControlLaw::LinSontag),
        None => run::choose_law(None, plant_known),
    }
}

/// A `--law-scale σ` value: finite and positive (σ = 1 is the formula itself).
pub fn law_scale_of_args(scale: f64) -> anyhow::Result<f64> {
    anyhow::ensure!(
        scale.is_finite() && scale > 0.0,
        "--law-scale {scale}: σ must be a finite number > 0 (the law of σW; 1 = the formula itself)"
    );
    Ok(scale)
}

/// σ of a command's law: `--law-scale` when given; else the σ `koopcert run`
/// chose, read from the certificate of the run folder the model sits in
/// (`DIR/cert/certificate.json` beside `DIR/model.json`), when that
/// certificate is of this model file (its `model_sha256`) and its closed-loop
/// section certifies `law`; else 1. So `simulate`, `emit` and `eval` of a
/// run's model give the controller the run shipped (the crate's
/// `LAW_SCALE`). The second value, when σ came from a certificate, names it
/// for the command to say so. An unreadable certificate is an error naming
/// the file, never a silent σ = 1. `model_bytes`: the model file as loaded.
pub fn law_scale_for_model(
    given: Option<f64>,
    (model_path, model_bytes): (&Path, &[u8]),
    law: symbolic::plant::ControlLaw,
) -> anyhow::Result<(f64, Option<String>)> {
    if let Some(scale) = given {
        return Ok((law_scale_of_args(scale)?, None));
    }
    let Some(dir) = model_path.parent() else {
        return Ok((1.0, None));
    };
    let cert_path = dir.join("cert").join("certificate.json");
    if !cert_path.is_file() {
        return Ok((1.0, None));
    }
    let bad = |why: &str| {
        anyhow::anyhow!(
            "{}: {why} (give --law-scale to choose σ without it)",
            cert_path.display()
        )
    };
    let cert: serde_json::Value = serde_json::from_slice(
        &std::fs::read(&cert_path).with_context(|| format!("reading {}", cert_path.display()))?,
    )
    .map_err(|e| bad(&format!("not a certificate: {e}")))?;
    let same_model =
        cert["model_sha256"].as_str() == Some(symbolic::hash::sha256_hex(model_bytes).as_str());
    let cl = &cert["closed_loop"];
    if !same_model || cl["law"].as_str() != Some(law.name()) {
        return Ok((1.0, None));
    }
    match &cl["law_scale"] {
        serde_json::Value::Null => Ok((1.0, None)),
        v => {
            let scale = v
                .as_f64()
                .filter(|s| s.is_finite() && *s > 0.0)
                .ok_or_else(|| bad(&format!("closed_loop.law_scale {v} is not a number > 0")))?;
            Ok((
                scale,
                Some(format!(
                    "law scale σ = {scale} from {} (the run's choice for this model and law; --law-scale 1 for the formula itself)",
                    cert_path.display()
                )),
            ))
        }
    }
}

/// A `--law NAME` value, or an error that lists the laws.
pub fn parse_law(name: &str) -> anyhow::Result<symbolic::plant::ControlLaw> {
    use symbolic::plant::ControlLaw;
    ControlLaw::from_name(name)
        .ok_or_else(|| anyhow::anyhow!("--law: unknown law '{name}' ({})", ControlLaw::names()))
}
