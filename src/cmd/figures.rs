//! `granflux figures DATA_DIR --out DIR`: the paper's figures from stored results.

use std::path::PathBuf;

/// Arguments of `granflux figures`.
#[derive(Debug, clap::Args)]
pub(crate) struct FiguresArgs {
    /// A coordinator's data directory.
    data: PathBuf,
    /// Output directory for the PNG and SVG files.
    #[arg(long)]
    out: PathBuf,
}

/// Not built yet (issue 7): fails with a clear message.
pub(crate) fn run(args: FiguresArgs) -> anyhow::Result<()> {
    anyhow::bail!("granflux figures {} --out {}: not implemented yet", args.data.display(), args.out.display())
}
