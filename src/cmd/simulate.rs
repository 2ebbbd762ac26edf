//! `granflux simulate`.

/// Arguments of `granflux simulate`.
#[derive(Debug, clap::Args)]
pub(crate) struct SimulateArgs {}

pub(crate) fn run(_args: SimulateArgs) -> anyhow::Result<()> {
    Ok(())
}
