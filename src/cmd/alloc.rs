//! `granflux alloc slurm ...`: submits worker arrays while jobs are queued.

/// Cluster schedulers `alloc` can place workers through.
#[derive(Debug, clap::Subcommand)]
pub(crate) enum AllocCommand {
    /// Submit worker job arrays through `sbatch`.
    Slurm,
}

/// Not built yet (issue 8): fails with a clear message.
pub(crate) fn run(cmd: AllocCommand) -> anyhow::Result<()> {
    anyhow::bail!("granflux alloc {cmd:?}: not implemented yet")
}
