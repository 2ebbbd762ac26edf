//! `granflux extrapolate` (issue 4; not implemented yet).

/// Arguments of `granflux extrapolate`.
#[derive(Debug, clap::Args)]
pub(crate) struct ExtrapolateArgs {
    /// Input files.
    files: Vec<std::path::PathBuf>,
}

pub(crate) fn run(_args: ExtrapolateArgs) -> anyhow::Result<()> {
    Err(crate::usage::usage("granflux extrapolate is not implemented yet"))
}
