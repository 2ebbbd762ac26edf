//! `granflux pull`: one or more tables of a sweep, from a coordinator or
//! a data directory, written as Parquet or CSV.

use std::path::PathBuf;

use crate::cmd::client::{Conn, connect, pull_bytes, runtime};
use crate::cmd::results::{Out, out_for, write_table};

/// Arguments of `granflux pull`.
#[derive(Debug, clap::Args)]
pub(crate) struct PullArgs {
    /// Sweep id.
    id: u64,
    #[command(flatten)]
    conn: Conn,
    /// Read the tables from this data directory instead of asking a
    /// coordinator (a coordinator serving it may keep running).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Which table (repeat for several).
    #[arg(long, required = true, value_parser = ["runs", "points", "correlations", "extrapolations", "timeseries", "shells"])]
    table: Vec<String>,
    /// Output file, written atomically: Parquet for `.parquet`, CSV for
    /// `.csv`, `-` for CSV on stdout; with several tables the path holds
    /// `{table}` (e.g. `{table}.parquet`).
    #[arg(long)]
    out: String,
}

pub(crate) fn pull(args: PullArgs) -> anyhow::Result<()> {
    let several = args.table.len() > 1;
    // Every output is checked before anything is fetched or written.
    let outs = args.table.iter().map(|t| out_for(&args.out, t, several)).collect::<anyhow::Result<Vec<Out>>>()?;
    let tables = match &args.data {
        Some(dir) => crate::cmd::results::local_tables(dir, args.id, &args.table)?,
        None => runtime()?.block_on(async {
            let mut client = connect(&args.conn).await?;
            let mut tables = Vec::new();
            for t in &args.table {
                tables.push(pull_bytes(&mut client, args.id, t).await?);
            }
            anyhow::Ok(tables)
        })?,
    };
    for ((table, bytes), out) in args.table.iter().zip(tables).zip(&outs) {
        let written = write_table(bytes, out)?;
        let to = match out {
            Out::Parquet(p) | Out::Csv(p) => p.display().to_string(),
            Out::Stdout => "stdout".into(),
        };
        eprintln!("{table} of sweep {}: {written} bytes -> {to}", args.id);
    }
    Ok(())
}
