//! `koopcert data` (not implemented yet: it fails with a clear message).

/// Arguments.
#[derive(clap::Args)]
pub struct Args {}

/// Run the subcommand.
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("'data' is not implemented yet")
}
