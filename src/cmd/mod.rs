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

/// A `--law NAME` value, or an error that lists the laws.
pub fn parse_law(name: &str) -> anyhow::Result<symbolic::plant::ControlLaw> {
    use symbolic::plant::ControlLaw;
    ControlLaw::from_name(name)
        .ok_or_else(|| anyhow::anyhow!("--law: unknown law '{name}' ({})", ControlLaw::names()))
}
