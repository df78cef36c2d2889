//! `koopcert data SYSTEM|FILE`: generate random-input trajectories as CSV.

use std::path::PathBuf;

use anyhow::Context as _;
use frontend::data::generate;
use frontend::spec::load;

/// Arguments.
#[derive(clap::Args)]
pub struct Args {
    /// Built-in system name (see `koopcert systems`) or spec file.
    pub system: String,
    /// Number of trajectories (default: the spec's `training.trajectories`).
    #[arg(long)]
    pub trajectories: Option<usize>,
    /// Steps per trajectory (default: the spec's `training.horizon`).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Seed of the ChaCha8 generator (default: the spec's `training.data_seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Output CSV (header `traj,x1..xn,u1..um`), written atomically.
    #[arg(long)]
    pub out: PathBuf,
}

/// Generate and write the data set.
pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = load(&args.system)?;
    // a data-only spec has no plant to generate data from: say so before anything else
    spec.require_plant("`koopcert data` (generating trajectories)")?;
    let trajectories = args.trajectories.unwrap_or(spec.training.trajectories);
    let horizon = args.horizon.unwrap_or(spec.training.horizon);
    let seed = args.seed.unwrap_or(spec.training.data_seed);
    anyhow::ensure!(trajectories > 0, "--trajectories must be at least 1");
    anyhow::ensure!(horizon > 0, "--horizon must be at least 1");
    let d = generate(&spec, trajectories, horizon, seed)?;
    if d.num_pairs() < trajectories * horizon {
        eprintln!(
            "warning: {} of {} pairs kept: some trajectories left {}·X or became non-finite and \
             were cut there",
            d.num_pairs(),
            trajectories * horizon,
            frontend::data::ESCAPE_FACTOR
        );
    }
    d.write_csv(&args.out)
        .context("cannot write the data set")?;
    println!(
        "wrote {} trajectories × {} steps ({} pairs) of {} to {} (seed {seed}, T = {})",
        d.trajectories.len(),
        horizon,
        d.num_pairs(),
        spec.name,
        args.out.display(),
        spec.t
    );
    Ok(())
}
