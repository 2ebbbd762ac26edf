//! `granflux analyze` (issue 4; not implemented yet).

/// Arguments of `granflux analyze`.
#[derive(Debug, clap::Args)]
pub(crate) struct AnalyzeArgs {
    /// Input files.
    files: Vec<std::path::PathBuf>,
}

pub(crate) fn run(_args: AnalyzeArgs) -> anyhow::Result<()> {
    Err(crate::usage::usage("granflux analyze is not implemented yet"))
}
